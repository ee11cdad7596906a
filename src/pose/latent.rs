//! `geoaware latent --pose`: a crop, its geometry latent and the pose a pose
//! run predicts from it, side by side in one PNG.

use std::path::Path;

use image::{Rgb, RgbImage};

use super::predict::{check_pose_of_run, PosePredictor};
use crate::gpu::Gpu;
use crate::plot;
use crate::run::crops::latent_points;
use crate::run::{JobError, LoadedRun};

/// Maps (x, y) points into a `side` x `side` panel at `x0` (equal scale on
/// both axes, 10 % margin; camera y points down as in the image).
fn panel_map(pts: &[(f64, f64)], x0: f64, top: f64, side: f64) -> impl Fn((f64, f64)) -> (f64, f64) {
    let (mut lo, mut hi) = ((f64::MAX, f64::MAX), (f64::MIN, f64::MIN));
    for p in pts.iter().filter(|p| p.0.is_finite() && p.1.is_finite()) {
        lo = (lo.0.min(p.0), lo.1.min(p.1));
        hi = (hi.0.max(p.0), hi.1.max(p.1));
    }
    let span = (hi.0 - lo.0).max(hi.1 - lo.1).max(1e-9);
    let (cx, cy) = ((lo.0 + hi.0) / 2.0, (lo.1 + hi.1) / 2.0);
    let s = 0.8 * side / span;
    move |p: (f64, f64)| (x0 + side / 2.0 + s * (p.0 - cx), top + side / 2.0 + s * (p.1 - cy))
}

/// `geoaware latent --pose`: a PNG with the crop, its latent points (x, y
/// of the crop camera's frame, coloured by index as in the PLY) and the pose
/// predicted by `pose_run` (joints and bones, x / y in the crop camera's
/// frame), side by side; returns the predicted pose (mm).
pub fn latent_with_pose(
    gpu: &Gpu,
    run: &Path,
    image: &str,
    data: Option<&Path>,
    pose_run: &Path,
    out_png: &Path,
) -> Result<[[f64; 3]; 17], JobError> {
    check_pose_of_run(pose_run, run)?;
    let pred = PosePredictor::open(gpu, pose_run)?;
    let mut ctx = LoadedRun::open(gpu, run, data)?;
    let crop = ctx.crop(image)?;
    let pts = latent_points(gpu, &ctx, &crop)?;
    let pose = pred.predict(gpu, &crop.image)?.remove(0);
    let side = 256u32;
    let mut img = RgbImage::from_pixel(3 * side, side + 20, Rgb([255, 255, 255]));
    let s = ctx.cfg.model.size;
    let t = image::imageops::resize(
        &plot::tile_from_normalised_chw(&crop.image, 3, s, s)?,
        side,
        side,
        image::imageops::FilterType::Nearest,
    );
    image::imageops::overlay(&mut img, &t, 0, 20);
    let whole = plot::PlotArea::whole(&img);
    let p2: Vec<(f64, f64)> = pts.iter().map(|p| (p[0] as f64, p[1] as f64)).collect();
    let map = panel_map(&p2, side as f64, 20.0, side as f64);
    let n = pts.len().max(1);
    for (i, p) in p2.iter().enumerate() {
        let u = i as f64 / n as f64;
        let c = [(255.0 * u) as u8, (255.0 * (1.0 - (2.0 * u - 1.0).abs())) as u8, (255.0 * (1.0 - u)) as u8];
        let (x, y) = map(*p);
        plot::dot(&mut img, x, y, 5, c, whole);
    }
    let j2: Vec<(f64, f64)> = pose.iter().map(|j| (j[0], j[1])).collect();
    let map = panel_map(&j2, 2.0 * side as f64, 20.0, side as f64);
    for b in crate::data::format::BONES {
        plot::line(&mut img, map(j2[b[0]]), map(j2[b[1]]), [40, 90, 200], whole);
    }
    for j in &j2 {
        let (x, y) = map(*j);
        plot::dot(&mut img, x, y, 7, [200, 40, 40], whole);
    }
    for (k, label) in ["input", "latent points (x, y)", "predicted pose (x, y, mm)"].iter().enumerate() {
        plot::draw_text(&mut img, 4 + (k as u32 * side) as i32, 4, label, [0, 0, 0], 1);
    }
    plot::save_png(&img, out_png)?;
    Ok(pose)
}
