//! `geoaware render` and `geoaware latent`: novel views from a trained run
//! (SPEC section 5; the paper's figures 5 to 7) and the geometry latent as
//! a point cloud.
//!
//! # Rotations
//! The crop's latent points (input camera frame) are rotated by
//! `R = R_roll(z) R_pitch(x) R_yaw(up)` and decoded: yaw turns the person
//! about the vertical axis (the world's z axis seen from the crop camera for
//! a dataset crop; the image's up direction, camera -y, for a PNG file), pitch
//! about the camera's x axis, roll about its optical axis. The views are the
//! product of the yaw, pitch and roll lists (in that nesting order).

use std::path::{Path, PathBuf};

use image::RgbImage;

use crate::geom::{mat_mul, rot_axis, M3};
use crate::gpu::Gpu;
use crate::model::forward::{HostBatch, NvsEval};
use crate::nn::Params;
use crate::plot;
use crate::run::crops::latent_points;
use crate::run::{file_err, Crop, JobError, LoadedRun, TrainConfig};

/// Largest angle magnitude accepted (degrees).
pub const MAX_ANGLE: f64 = 360.0;

/// Parses an angle list in degrees: `0,90,180`, a range `start:stop:step`
/// (stop excluded, e.g. `0:360:45`), or a mix (`0,10:40:10`). Every angle
/// is in [-360, 360], and no two are closer than the 0.1 degree of the view
/// files' names (each view is one file).
pub fn parse_angles(text: &str) -> Result<Vec<f64>, String> {
    let mut out = Vec::new();
    for part in text.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let nums: Vec<&str> = part.split(':').collect();
        let num = |s: &str| -> Result<f64, String> {
            let v = s
                .trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| format!("'{s}' is not a number"))?;
            if v.abs() > MAX_ANGLE {
                return Err(format!("{s} is not in [-{MAX_ANGLE}, {MAX_ANGLE}] degrees"));
            }
            Ok(v)
        };
        match nums.as_slice() {
            [v] => out.push(num(v)?),
            [a, b, c] => {
                let (a, b, c) = (num(a)?, num(b)?, num(c)?);
                if c <= 0.0 || b < a {
                    return Err(format!("range '{part}': needs start <= stop and step > 0 (e.g. 0:360:45)"));
                }
                let n = ((b - a) / c - 1e-9).ceil().max(0.0) as usize;
                if n > 3600 {
                    return Err(format!("range '{part}' has {n} angles; at most 3600"));
                }
                out.extend((0..n).map(|k| a + c * k as f64));
            }
            _ => return Err(format!("'{part}': use a number or start:stop:step")),
        }
    }
    if out.is_empty() {
        return Err("no angle given (e.g. 0,90,180 or 0:360:45)".into());
    }
    let mut seen: Vec<(i64, f64)> = Vec::new();
    for &a in &out {
        let key = (a * 10.0).round() as i64;
        if let Some((_, b)) = seen.iter().find(|(k, _)| *k == key) {
            return Err(if a == *b {
                format!("angle {a} is given twice; each view is one file")
            } else {
                format!("angles {b} and {a} name the same view file (angles are written to 0.1 degree)")
            });
        }
        seen.push((key, a));
    }
    Ok(out)
}

/// The rotation of one view (degrees) about `up`, the camera x and z axes.
pub fn view_rotation(up: [f64; 3], yaw: f64, pitch: f64, roll: f64) -> M3 {
    let ry = rot_axis(up, yaw.to_radians());
    let rp = rot_axis([1.0, 0.0, 0.0], pitch.to_radians());
    let rr = rot_axis([0.0, 0.0, 1.0], roll.to_radians());
    mat_mul(&rr, &mat_mul(&rp, &ry))
}

/// What to render.
#[derive(Clone, Debug, Default)]
pub struct RenderArgs {
    pub run: PathBuf,
    pub image: String,
    pub yaw: Option<String>,
    pub pitch: Option<String>,
    pub roll: Option<String>,
    pub background: Option<String>,
    pub appearance: Option<String>,
    /// Weight of the other crop's appearance (1: a full swap).
    pub blend: f64,
    pub data: Option<PathBuf>,
    pub out: PathBuf,
}

/// Foreground threshold: a pixel is foreground where some channel differs
/// from the decoded background by more than this (RGB in [0, 1]).
pub const FOREGROUND_THRESHOLD: f64 = 0.1;

/// What an appearance swap kept and what it changed, between the render with
/// the crop's own appearance (`plain`) and the swapped one, both `[3, S, S]`
/// normalised. Foreground = where a render differs from the decoded
/// background (the background crop itself encoded and decoded, i.e. the
/// model's picture of the empty scene) by more than [`FOREGROUND_THRESHOLD`].
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SwapEffect {
    /// IoU of the two foreground masks (the silhouette kept: 1).
    pub iou: f64,
    /// Mean |swapped - plain| (RGB in [0, 1]) over pixels foreground in both.
    pub foreground_change: f64,
    /// The same over pixels foreground in neither.
    pub background_change: f64,
    /// Fraction of the pixels foreground in the plain render.
    pub foreground_fraction: f64,
}

/// Foreground mask `[S*S]` of `x` against `decoded_bg` (both `[3, S, S]` normalised).
pub fn foreground_mask(x: &[f32], decoded_bg: &[f32], threshold: f64) -> Vec<bool> {
    mask_rgb(&crate::data::crop::denormalise(x), &crate::data::crop::denormalise(decoded_bg), threshold)
}

/// [`foreground_mask`] of images already in RGB [0, 1].
fn mask_rgb(a: &[f64], bg: &[f64], threshold: f64) -> Vec<bool> {
    let n = a.len() / 3;
    (0..n).map(|i| (0..3).any(|c| (a[c * n + i] - bg[c * n + i]).abs() > threshold)).collect()
}

/// Measures an appearance swap (see [`SwapEffect`]).
pub fn swap_effect(plain: &[f32], swapped: &[f32], decoded_bg: &[f32]) -> SwapEffect {
    let den = crate::data::crop::denormalise;
    let (a, b, bg) = (den(plain), den(swapped), den(decoded_bg));
    let (mp, ms) = (mask_rgb(&a, &bg, FOREGROUND_THRESHOLD), mask_rgb(&b, &bg, FOREGROUND_THRESHOLD));
    let n = mp.len();
    let (mut inter, mut union, mut fg_sum, mut bg_n, mut bg_sum) = (0usize, 0usize, 0f64, 0usize, 0f64);
    for i in 0..n {
        let d = (0..3).map(|c| (a[c * n + i] - b[c * n + i]).abs()).sum::<f64>() / 3.0;
        match (mp[i], ms[i]) {
            (true, true) => {
                inter += 1;
                union += 1;
                fg_sum += d;
            }
            (false, false) => {
                bg_n += 1;
                bg_sum += d;
            }
            _ => union += 1,
        }
    }
    let ratio = |x: f64, k: usize| if k == 0 { 0.0 } else { x / k as f64 };
    SwapEffect {
        iou: if union == 0 { 1.0 } else { inter as f64 / union as f64 },
        foreground_change: ratio(fg_sum, inter),
        background_change: ratio(bg_sum, bg_n),
        foreground_fraction: ratio(mp.iter().filter(|&&m| m).count() as f64, n),
    }
}

/// The swap measured per view (`swap.json` of a render with `--appearance`).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SwapReport {
    /// Appearance source and blend.
    pub appearance: String,
    pub blend: f64,
    pub threshold: f64,
    /// Means over the views.
    pub mean: SwapEffect,
    /// (yaw, pitch, roll, effect) per view.
    pub views: Vec<(f64, f64, f64, SwapEffect)>,
}

/// What a render wrote.
#[derive(Clone, Debug)]
pub struct RenderOutput {
    /// (yaw, pitch, roll, PNG path) per view.
    pub views: Vec<(f64, f64, f64, PathBuf)>,
    pub sheet: PathBuf,
    pub gif: PathBuf,
    /// The decoded views `[3, S, S]` each, normalised.
    pub images: Vec<Vec<f32>>,
    /// With `--appearance`: the views with the crop's own appearance, and the
    /// swap measured against them (also written to `swap.json`).
    pub plain_images: Vec<Vec<f32>>,
    pub swap: Option<(SwapReport, PathBuf)>,
}

/// Decodes `crop` for each rotation in `rots` with `background` and the
/// appearance mixed as `(1 - blend) a_crop + blend a_other`. Returns the
/// outputs `[3, S, S]` each.
pub fn decode_views(
    gpu: &Gpu,
    cfg: &TrainConfig,
    params: &Params,
    crop: &Crop,
    background: &[f32],
    rots: &[M3],
    other: Option<&Crop>,
    blend: f64,
) -> Result<Vec<Vec<f32>>, JobError> {
    let eval = NvsEval::new(gpu, &cfg.model, params, rots.len() + 1)?;
    decode_views_on(gpu, &eval, crop, background, rots, other, blend)
}

/// [`decode_views`] on a planned forward `eval` of batch `rots.len() + 1`
/// (a viewer keeps one per batch size).
pub fn decode_views_on(
    gpu: &Gpu,
    eval: &NvsEval,
    crop: &Crop,
    background: &[f32],
    rots: &[M3],
    other: Option<&Crop>,
    blend: f64,
) -> Result<Vec<Vec<f32>>, JobError> {
    let k = rots.len();
    let b = k + 1;
    if eval.batch() != b {
        return Err(JobError::Usage(format!("{k} views need a forward of batch {b}, not {}", eval.batch())));
    }
    let mut hb = HostBatch::default();
    for r in rots {
        hb.images.extend_from_slice(&crop.image);
        hb.backgrounds.extend_from_slice(background);
        hb.rotations.extend(r.iter().flatten().map(|&v| v as f32));
    }
    hb.images.extend_from_slice(&other.unwrap_or(crop).image);
    hb.backgrounds.extend_from_slice(background);
    hb.rotations.extend([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
    let t = if other.is_some() { blend as f32 } else { 0.0 };
    let mut m = vec![0f32; b * b];
    for i in 0..k {
        m[i * b + i] = 1.0 - t;
        m[i * b + k] += t;
    }
    m[k * b + k] = 1.0;
    hb.perm = (0..b as u32).collect();
    let y = eval.run_with_appearance(gpu, &hb, &m)?;
    let n = crop.image.len();
    Ok((0..k).map(|i| y[i * n..(i + 1) * n].to_vec()).collect())
}

/// A decoded view `[3, S, S]` (normalised) as the `S x S` picture a view file holds.
pub fn view_image(x: &[f32], s: usize) -> Result<RgbImage, JobError> {
    Ok(plot::tile_from_normalised_chw(x, 3, s, s)?)
}

/// The name of the file of the view at yaw `y`, pitch `p` and roll `r`
/// (degrees, to 0.1), e.g. `view_yawp0030.0_pitchp000.0_rollp000.0.png`.
pub fn view_file_name(y: f64, p: f64, r: f64) -> String {
    format!("view_yaw{:+07.1}_pitch{:+06.1}_roll{:+06.1}.png", y, p, r).replace('+', "p").replace('-', "m")
}

/// Milliseconds a turntable frame is shown.
pub const TURNTABLE_DELAY_MS: u32 = 250;

/// The turntable GIF of `views` (`S x S` each, enlarged by a whole factor
/// to about 256 px, nearest neighbour; looping), as the bytes of the file.
pub fn turntable_gif(views: &[RgbImage], s: usize) -> Result<Vec<u8>, String> {
    use image::codecs::gif::{GifEncoder, Repeat};
    let scale = (256 / s.max(1)).max(1) as u32;
    let mut bytes = Vec::new();
    {
        let mut enc = GifEncoder::new_with_speed(&mut bytes, 10);
        enc.set_repeat(Repeat::Infinite).map_err(|e| e.to_string())?;
        for t in views {
            let big =
                image::imageops::resize(t, t.width() * scale, t.height() * scale, image::imageops::FilterType::Nearest);
            let rgba = image::DynamicImage::ImageRgb8(big).to_rgba8();
            let delay = image::Delay::from_numer_denom_ms(TURNTABLE_DELAY_MS, 1);
            enc.encode_frame(image::Frame::from_parts(rgba, 0, 0, delay)).map_err(|e| e.to_string())?;
        }
    }
    Ok(bytes)
}

/// Decodes `rots` again with the crop's own appearance and measures the swap
/// of `swapped` (the views with `other`'s appearance) against them; writes
/// `swap.json` in `a.out`. Returns the unswapped views, the report and its path.
#[allow(clippy::too_many_arguments)]
fn measure_swap(
    gpu: &Gpu,
    ctx: &LoadedRun,
    crop: &Crop,
    background: &[f32],
    rots: &[M3],
    combos: &[(f64, f64, f64)],
    swapped: &[Vec<f32>],
    other: &Crop,
    a: &RenderArgs,
) -> Result<(Vec<Vec<f32>>, SwapReport, PathBuf), JobError> {
    let plain = decode_views(gpu, &ctx.cfg, &ctx.params, crop, background, rots, None, 0.0)?;
    // The model's picture of the empty scene: the background crop encoded and decoded.
    let empty = Crop { image: background.to_vec(), ..crop.clone() };
    let identity = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let decoded_bg =
        decode_views(gpu, &ctx.cfg, &ctx.params, &empty, background, &[identity], None, 0.0)?.pop().unwrap_or_default();
    let views: Vec<(f64, f64, f64, SwapEffect)> = combos
        .iter()
        .zip(plain.iter().zip(swapped))
        .map(|(&(y, p, r), (pl, sw))| (y, p, r, swap_effect(pl, sw, &decoded_bg)))
        .collect();
    let k = views.len().max(1) as f64;
    let mean_of = |f: fn(&SwapEffect) -> f64| views.iter().map(|v| f(&v.3)).sum::<f64>() / k;
    let mean = SwapEffect {
        iou: mean_of(|e| e.iou),
        foreground_change: mean_of(|e| e.foreground_change),
        background_change: mean_of(|e| e.background_change),
        foreground_fraction: mean_of(|e| e.foreground_fraction),
    };
    let report =
        SwapReport { appearance: other.label.clone(), blend: a.blend, threshold: FOREGROUND_THRESHOLD, mean, views };
    let path = a.out.join("swap.json");
    let text = serde_json::to_string_pretty(&report).map_err(|e| file_err(&path, e))?;
    crate::files::write_atomic(&path, text.as_bytes()).map_err(|e| file_err(&path, e))?;
    Ok((plain, report, path))
}

/// `geoaware render` (see the module docs): one PNG per view, a contact
/// sheet (`sheet.png`) and a turntable GIF (`turntable.gif`) in `out`.
pub fn render(gpu: &Gpu, a: &RenderArgs) -> Result<RenderOutput, JobError> {
    let angles = |v: &Option<String>, what: &str, default: &str| -> Result<Vec<f64>, JobError> {
        parse_angles(v.as_deref().unwrap_or(default)).map_err(|m| JobError::Usage(format!("--{what}: {m}")))
    };
    let none_given = a.yaw.is_none() && a.pitch.is_none() && a.roll.is_none();
    let yaws = angles(&a.yaw, "yaw", if none_given { "0:360:45" } else { "0" })?;
    let pitches = angles(&a.pitch, "pitch", "0")?;
    let rolls = angles(&a.roll, "roll", "0")?;
    let n_views = yaws.len() * pitches.len() * rolls.len();
    if n_views > 360 {
        return Err(JobError::Usage(format!("{n_views} views requested; at most 360")));
    }
    if !(0.0..=1.0).contains(&a.blend) {
        return Err(JobError::Usage(format!("--blend {} is not in [0, 1]", a.blend)));
    }
    let mut ctx = LoadedRun::open(gpu, &a.run, a.data.as_deref())?;
    let s = ctx.cfg.model.size;
    let crop = ctx.crop(&a.image)?;
    let background = match (&a.background, &crop.background) {
        (Some(b), _) => ctx.background(b, &crop)?,
        (None, Some(own)) => own.clone(),
        (None, None) => ctx.background("white", &crop)?,
    };
    let other = a.appearance.as_deref().map(|t| ctx.crop(t)).transpose()?;
    let mut combos = Vec::new();
    for &y in &yaws {
        for &p in &pitches {
            for &r in &rolls {
                combos.push((y, p, r));
            }
        }
    }
    let rots: Vec<M3> = combos.iter().map(|&(y, p, r)| view_rotation(crop.up, y, p, r)).collect();
    let images = decode_views(gpu, &ctx.cfg, &ctx.params, &crop, &background, &rots, other.as_ref(), a.blend)?;
    let _lock = crate::files::claim_dir(&a.out, crate::files::DirKind::Views)?;
    let (plain_images, swap) = match &other {
        Some(o) => {
            let (plain, report, path) = measure_swap(gpu, &ctx, &crop, &background, &rots, &combos, &images, o, a)?;
            (plain, Some((report, path)))
        }
        None => (Vec::new(), None),
    };
    let mut views = Vec::new();
    let mut tiles = Vec::new();
    for (&(y, p, r), img) in combos.iter().zip(&images) {
        let t = view_image(img, s)?;
        let path = a.out.join(view_file_name(y, p, r));
        plot::save_png(&t, &path)?;
        tiles.push(t);
        views.push((y, p, r, path));
    }
    // Sheet: row 1 = input, background (and the appearance source); then the views, 8 per row.
    let mut rows: Vec<Vec<RgbImage>> = vec![vec![view_image(&crop.image, s)?, view_image(&background, s)?]];
    if let Some(o) = &other {
        rows[0].push(view_image(&o.image, s)?);
    }
    for chunk in tiles.chunks(8) {
        rows.push(chunk.to_vec());
    }
    // With a swap: the same views with the crop's own appearance below.
    let plain_tiles = plain_images.iter().map(|x| view_image(x, s)).collect::<Result<Vec<_>, _>>()?;
    for chunk in plain_tiles.chunks(8) {
        rows.push(chunk.to_vec());
    }
    let labels: Vec<String> = if other.is_some() {
        vec!["input".into(), "background".into(), format!("appearance x{}", a.blend)]
    } else {
        vec!["input".into(), "background".into()]
    };
    let label_refs: Vec<&str> = labels.iter().map(String::as_str).collect();
    let sheet_img = plot::image_grid(&rows, &label_refs, (128 / s.max(1)).max(1) as u32);
    let sheet = a.out.join("sheet.png");
    plot::save_png(&sheet_img, &sheet)?;
    let gif = a.out.join("turntable.gif");
    let bytes = turntable_gif(&tiles, s).map_err(|e| file_err(&gif, e))?;
    crate::files::write_atomic(&gif, &bytes).map_err(|e| file_err(&gif, e))?;
    Ok(RenderOutput { views, sheet, gif, images, plain_images, swap })
}

/// `geoaware latent`: the crop's geometry latent (N points, the crop
/// camera's frame) as an ASCII PLY file, points coloured by index.
pub fn latent(gpu: &Gpu, run: &Path, image: &str, data: Option<&Path>, out: &Path) -> Result<Vec<[f32; 3]>, JobError> {
    let mut ctx = LoadedRun::open(gpu, run, data)?;
    let crop = ctx.crop(image)?;
    let pts = latent_points(gpu, &ctx, &crop)?;
    let mut text = format!(
        "ply\nformat ascii 1.0\ncomment geoaware latent of {image} (run {}, step {})\nelement vertex {}\n\
         property float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n",
        run.display(),
        ctx.step,
        pts.len()
    );
    let n = pts.len().max(1);
    for (i, q) in pts.iter().enumerate() {
        let t = i as f64 / n as f64;
        let (r, g, b) = ((255.0 * t) as u8, (255.0 * (1.0 - (2.0 * t - 1.0).abs())) as u8, (255.0 * (1.0 - t)) as u8);
        text.push_str(&format!("{} {} {} {r} {g} {b}\n", q[0], q[1], q[2]));
    }
    crate::files::write_atomic(out, text.as_bytes()).map_err(|e| file_err(out, e))?;
    Ok(pts)
}
