//! Small synthetic datasets in the dataset format, for tests and the crop
//! benchmark (no renderer needed): a stick figure (discs at the projected
//! joints, thick bones) over a checkered background, seen by cameras on a
//! circle around the origin at chest height, looking at the body.

use std::path::Path;

use super::camera::{self, M3, V3};
use super::format::{self, CameraJson, DatasetInfo, FormatError, SequenceJson, SubjectJson, BONES, JOINTS};

/// What to write.
#[derive(Clone, Debug)]
pub struct FixtureSpec {
    /// (name, split) of each subject; one sequence (`walk`) each.
    pub subjects: Vec<(String, String)>,
    pub cameras: usize,
    pub frames: usize,
    pub width: u32,
    pub height: u32,
    /// Camera distance from the centre, mm.
    pub radius: f64,
}

impl Default for FixtureSpec {
    fn default() -> Self {
        Self {
            subjects: vec![("S1".into(), "train".into()), ("S9".into(), "test".into())],
            cameras: 4,
            frames: 8,
            width: 256,
            height: 256,
            radius: 4000.0,
        }
    }
}

/// The standing pose (world mm, z up), facing -y.
pub fn rest_pose() -> [V3; 17] {
    [
        [0.0, 0.0, 950.0],
        [-120.0, 0.0, 950.0],
        [-120.0, 0.0, 500.0],
        [-120.0, 0.0, 80.0],
        [120.0, 0.0, 950.0],
        [120.0, 0.0, 500.0],
        [120.0, 0.0, 80.0],
        [0.0, 0.0, 1200.0],
        [0.0, 0.0, 1450.0],
        [0.0, 0.0, 1550.0],
        [0.0, -20.0, 1700.0],
        [180.0, 0.0, 1450.0],
        [220.0, -60.0, 1180.0],
        [240.0, -120.0, 930.0],
        [-180.0, 0.0, 1450.0],
        [-220.0, 60.0, 1180.0],
        [-240.0, 120.0, 930.0],
    ]
}

/// Frame `f`'s pose: the rest pose turned about z, shifted, arms swinging.
pub fn pose_at(f: usize, subject: usize) -> [V3; 17] {
    let a = 0.35 * f as f64 + subject as f64;
    let mut p = rest_pose();
    for j in [12, 13, 15, 16] {
        let s = if j < 14 { 1.0 } else { -1.0 };
        p[j][1] += s * 150.0 * (0.7 * f as f64).sin() * (j as f64 - 11.0).min(2.0);
    }
    let r = camera::rot_z(a);
    let shift = [300.0 * (0.2 * f as f64).sin(), 200.0 * (0.3 * f as f64).cos(), 0.0];
    p.map(|q| camera::add(&camera::mat_vec(&r, &q), &shift))
}

/// World-to-camera R, t of a camera at `pos` looking at `target` (z up).
pub fn look_at(pos: V3, target: V3) -> (M3, V3) {
    let fwd = camera::sub(&target, &pos);
    let fwd = camera::scale(&fwd, 1.0 / camera::norm(&fwd));
    let x = camera::cross(&fwd, &[0.0, 0.0, 1.0]);
    let x = camera::scale(&x, 1.0 / camera::norm(&x));
    let y = camera::cross(&fwd, &x);
    let r = [x, y, fwd];
    let t = camera::scale(&camera::mat_vec(&r, &pos), -1.0);
    (r, t)
}

/// The fixture's cameras.
pub fn cameras(spec: &FixtureSpec) -> Vec<CameraJson> {
    (0..spec.cameras)
        .map(|i| {
            let a = std::f64::consts::TAU * (i as f64 + 0.125) / spec.cameras as f64;
            let pos = [spec.radius * a.cos(), spec.radius * a.sin(), 1500.0];
            let (r, t) = look_at(pos, [0.0, 0.0, 1000.0]);
            let f = 1.6 * spec.width.max(spec.height) as f64;
            let k = [
                [f, 0.0, (spec.width as f64 - 1.0) / 2.0 + 3.0],
                [0.0, f, (spec.height as f64 - 1.0) / 2.0 - 2.0],
                [0.0, 0.0, 1.0],
            ];
            CameraJson { name: format!("c{i}"), width: spec.width, height: spec.height, k, r, t, dist: vec![0.0; 5] }
        })
        .collect()
}

/// Encodes RGB8 pixels as PNG bytes.
pub fn png_bytes(w: u32, h: u32, rgb: &[u8]) -> Result<Vec<u8>, String> {
    use image::ImageEncoder;
    let mut out = Vec::new();
    image::codecs::png::PngEncoder::new(&mut out)
        .write_image(rgb, w, h, image::ExtendedColorType::Rgb8)
        .map_err(|e| e.to_string())?;
    Ok(out)
}

fn write_png(path: &Path, w: u32, h: u32, rgb: &[u8]) -> Result<(), FormatError> {
    let bytes = png_bytes(w, h, rgb).map_err(|m| FormatError::File { path: path.display().to_string(), message: m })?;
    Ok(crate::files::write_atomic(path, &bytes)?)
}

/// The camera's background: a coloured checkerboard with a gradient.
pub fn background(cam: usize, w: u32, h: u32) -> Vec<u8> {
    let mut px = vec![0u8; (w * h * 3) as usize];
    for y in 0..h as usize {
        for x in 0..w as usize {
            let check = ((x / 8 + y / 8) % 2) as i32 * 40;
            // Pixel noise (a hash), so the PNGs compress like real images.
            let mut z = (x as u64 * 73_856_093) ^ (y as u64 * 19_349_663) ^ (cam as u64 * 83_492_791);
            z = z.wrapping_mul(0x9E37_79B9_7F4A_7C15);
            let noise = |k: u32| ((z >> (20 + 8 * k)) & 15) as i32;
            let o = (y * w as usize + x) * 3;
            px[o] = (60 + check + (x * 60 / w as usize) as i32 + 10 * cam as i32 + noise(0)).min(255) as u8;
            px[o + 1] = (80 + check + (y * 80 / h as usize) as i32 + noise(1)) as u8;
            px[o + 2] = (100 + check / 2 + noise(2)) as u8;
        }
    }
    px
}

fn disc(px: &mut [u8], w: usize, h: usize, c: [f64; 2], r: f64, col: [u8; 3]) {
    let (x0, x1) = ((c[0] - r).floor().max(0.0) as usize, ((c[0] + r).ceil().max(0.0) as usize).min(w));
    let (y0, y1) = ((c[1] - r).floor().max(0.0) as usize, ((c[1] + r).ceil().max(0.0) as usize).min(h));
    for y in y0..y1 {
        for x in x0..x1 {
            if (x as f64 - c[0]).powi(2) + (y as f64 - c[1]).powi(2) <= r * r {
                px[(y * w + x) * 3..(y * w + x) * 3 + 3].copy_from_slice(&col);
            }
        }
    }
}

/// Draws the stick figure of `pose` seen by `cam` over `bg`.
pub fn draw(cam: &CameraJson, pose: &[V3; 17], bg: &[u8]) -> Vec<u8> {
    let mut px = bg.to_vec();
    let Ok(c) = camera::Camera::from_json(cam) else { return px };
    let (w, h) = (cam.width as usize, cam.height as usize);
    let radius = |p: &V3| 45.0 * cam.k[0][0] / c.to_cam(p)[2].max(1.0);
    for (bi, b) in BONES.iter().enumerate() {
        let col = [200, (40 + 12 * bi) as u8, 60];
        for s in 0..=12 {
            let t = s as f64 / 12.0;
            let p = camera::add(&camera::scale(&pose[b[0]], 1.0 - t), &camera::scale(&pose[b[1]], t));
            if let Some(uv) = c.project(&p) {
                disc(&mut px, w, h, uv, 0.6 * radius(&p), col);
            }
        }
    }
    for (j, p) in pose.iter().enumerate() {
        if let Some(uv) = c.project(p) {
            disc(&mut px, w, h, uv, radius(p), [255, (15 * j) as u8, 255 - (15 * j) as u8]);
        }
    }
    px
}

/// Writes a complete, valid dataset to `dir`.
pub fn write(dir: &Path, spec: &FixtureSpec) -> Result<(), FormatError> {
    let cams = cameras(spec);
    let mut info = DatasetInfo {
        format: format::FORMAT_NAME.into(),
        version: format::FORMAT_VERSION,
        units: "mm".into(),
        subjects: Vec::new(),
        sequences: Vec::new(),
        actions: vec!["walk".into()],
        joints: JOINTS.iter().map(|s| s.to_string()).collect(),
        bones: BONES.to_vec(),
        source: "geoaware data::fixture".into(),
    };
    for (si, (name, split)) in spec.subjects.iter().enumerate() {
        info.subjects.push(SubjectJson { name: name.clone(), split: split.clone() });
        info.sequences.push(SequenceJson {
            subject: name.clone(),
            name: "walk".into(),
            action: "walk".into(),
            frames: spec.frames,
            fps: 50.0,
        });
        let sdir = dir.join(name).join("walk");
        format::write_json(&sdir.join("cameras.json"), &cams)?;
        let poses: Vec<[V3; 17]> = (0..spec.frames).map(|f| pose_at(f, si)).collect();
        let flat: Vec<f32> = poses.iter().flatten().flatten().map(|&v| v as f32).collect();
        format::write_npy_f32(&sdir.join("poses.npy"), &[spec.frames, 17, 3], &flat)?;
        for (ci, cam) in cams.iter().enumerate() {
            let bg = background(ci, cam.width, cam.height);
            write_png(&sdir.join(format::background_path(&cam.name)), cam.width, cam.height, &bg)?;
            for (f, pose) in poses.iter().enumerate() {
                let img = draw(cam, pose, &bg);
                write_png(&sdir.join(format::frame_path(&cam.name, f)), cam.width, cam.height, &img)?;
            }
        }
    }
    format::write_json(&dir.join("dataset.json"), &info)
}
