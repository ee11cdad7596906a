//! Contact sheets: all views of one frame for the first training and the
//! first test subject of a dataset, each view once plain and once with the
//! projected ground-truth skeleton drawn over it.

use std::path::Path;

use image::{Rgb, RgbImage};

use super::raster::Cam;
use super::StudioError;
use crate::data::format::{self, CameraJson, DatasetInfo, BONES};

fn io(path: &Path, m: impl ToString) -> StudioError {
    StudioError::Io { path: path.display().to_string(), message: m.to_string() }
}

/// Loads `<seq>/<camera>/<frame>.png` as RGB.
pub fn load_rgb(path: &Path) -> Result<RgbImage, StudioError> {
    Ok(image::open(path).map_err(|e| io(path, e))?.to_rgb8())
}

/// The camera of a `cameras.json` entry.
pub fn cam_from_json(c: &CameraJson) -> Cam {
    Cam { name: c.name.clone(), width: c.width, height: c.height, k: c.k, r: c.r, t: c.t }
}

fn draw_line(img: &mut RgbImage, a: (f64, f64), b: (f64, f64), col: [u8; 3]) {
    let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).clamp(1, 4096);
    for i in 0..=n {
        let s = i as f64 / n as f64;
        let (x, y) = (a.0 + (b.0 - a.0) * s, a.1 + (b.1 - a.1) * s);
        let (xi, yi) = (x.round() as i64, y.round() as i64);
        if xi >= 0 && yi >= 0 && (xi as u32) < img.width() && (yi as u32) < img.height() {
            img.put_pixel(xi as u32, yi as u32, Rgb(col));
        }
    }
}

/// Draws the projected skeleton (right side red, left side blue, spine green).
pub fn draw_skeleton(img: &mut RgbImage, cam: &Cam, joints: &[[f64; 3]; 17]) {
    let p: Vec<(f64, f64, f64)> = joints.iter().map(|j| cam.project(*j)).collect();
    for b in BONES {
        let (a, c) = (p[b[0]], p[b[1]]);
        if a.2 <= 0.0 || c.2 <= 0.0 {
            continue;
        }
        let col = match b[1] {
            1..=3 | 14..=16 => [255, 40, 40],
            4..=6 | 11..=13 => [40, 90, 255],
            _ => [40, 230, 40],
        };
        draw_line(img, (a.0, a.1), (c.0, c.1), col);
    }
    for q in &p {
        if q.2 > 0.0 {
            for (dx, dy) in [(0.0, 0.0), (1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)] {
                draw_line(img, (q.0 + dx, q.1 + dy), (q.0 + dx, q.1 + dy), [255, 255, 0]);
            }
        }
    }
}

/// The contact sheet of frame `frame` (clamped to the sequence) of the first
/// sequence (of `action`, when given) of the first training and the first
/// test subject in `dir`:
/// rows = (train plain, train + skeleton, test plain, test + skeleton),
/// columns = cameras.
pub fn contact_sheet(dir: &Path, frame: usize, action: Option<&str>) -> Result<RgbImage, StudioError> {
    let info: DatasetInfo = format::read_json(&dir.join("dataset.json"))?;
    let mut picks = Vec::new();
    for split in ["train", "test"] {
        if let Some(s) = info.subjects.iter().find(|s| s.split == split) {
            if let Some(q) = info.sequences.iter().find(|q| q.subject == s.name && action.is_none_or(|a| q.action == a))
            {
                picks.push(q.clone());
            }
        }
    }
    if picks.is_empty() {
        return Err(io(&dir.join("dataset.json"), format!("no sequences to show (action {action:?})")));
    }
    let mut rows: Vec<Vec<RgbImage>> = Vec::new();
    for q in &picks {
        let seq = dir.join(&q.subject).join(&q.name);
        let cams: Vec<CameraJson> = format::read_json(&seq.join("cameras.json"))?;
        let (shape, data) = format::read_npy_f32(&seq.join("poses.npy"))?;
        let nf = shape.first().copied().unwrap_or(0);
        if nf == 0 || shape.len() != 3 || shape[1] != 17 || shape[2] != 3 {
            return Err(io(&seq.join("poses.npy"), format!("shape {shape:?} is not [F, 17, 3] with F > 0")));
        }
        let f = frame.min(nf - 1);
        let mut joints = [[0.0; 3]; 17];
        for (k, j) in joints.iter_mut().enumerate() {
            for d in 0..3 {
                j[d] = data[(f * 17 + k) * 3 + d] as f64;
            }
        }
        let mut plain = Vec::new();
        let mut over = Vec::new();
        for c in &cams {
            let img = load_rgb(&seq.join(format::frame_path(&c.name, f)))?;
            let mut o = img.clone();
            draw_skeleton(&mut o, &cam_from_json(c), &joints);
            plain.push(img);
            over.push(o);
        }
        rows.push(plain);
        rows.push(over);
    }
    let cw = rows.iter().flatten().map(|i| i.width()).max().unwrap_or(1);
    let ch = rows.iter().flatten().map(|i| i.height()).max().unwrap_or(1);
    let ncol = rows.iter().map(|r| r.len()).max().unwrap_or(1) as u32;
    let gap = 4;
    let mut sheet =
        RgbImage::from_pixel(ncol * (cw + gap) - gap, rows.len() as u32 * (ch + gap) - gap, Rgb([20, 20, 20]));
    for (ri, row) in rows.iter().enumerate() {
        for (ci, img) in row.iter().enumerate() {
            image::imageops::replace(&mut sheet, img, (ci as u32 * (cw + gap)) as i64, (ri as u32 * (ch + gap)) as i64);
        }
    }
    Ok(sheet)
}
