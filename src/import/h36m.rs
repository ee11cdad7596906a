//! `geoaware import h36m`: Human3.6M as released (it cannot be had on these
//! machines; the tests use a generated fixture in the same layout).
//!
//! ```text
//! ROOT/<S>/Videos/<Action>[ <n>].<camera id>.mp4      per camera, 50 fps
//! ROOT/<S>/MyPoseFeatures/D3_Positions/<Action>[ <n>].cdf   "Pose": [frames, 96]
//! ```
//! S1, S5, S6, S7, S8 are training subjects, S9 and S11 test subjects (the
//! paper's protocol). Cameras: the published parameters ([`CAMERAS_JSON`]:
//! Human3.6M's `metadata.xml`, as transcribed in VideoPose3D's
//! `common/h36m_dataset.py`): intrinsics per camera id, extrinsics per
//! subject as the camera-to-world quaternion (w, x, y, z) and the camera
//! centre in world mm. Frames are undistorted with Human3.6M's own lens model
//! ([`distort`]). Poses: joints 0 1 2 3 6 7 8 12 13 14 15 17 18 19 25 26 27 of
//! the 32 ([`SUBSET`]), the 17 of the dataset format in its order. A sequence
//! `Walking 1` becomes the directory `Walking_1` with action `Walking`.
//!
//! Each sequence is imported like `import rig` (staged, validated, then added
//! to `dataset.json` atomically). Sequences already in `--out` are skipped, so
//! an interrupted import continues where it stopped. `S11/Directions` is left
//! out (its video is known to be corrupt in the release).

use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::calibration::{Calibration, Units};
use super::{cdf, import_capture, ImportError, Lens, RigOptions, RigReport};
use crate::data::format::{self, CameraJson, DatasetInfo};
use crate::geom::{mat_vec, quat_to_mat, scale, transpose};

/// The published camera parameters (see the module docs).
pub const CAMERAS_JSON: &str = include_str!("h36m_cameras.json");

/// Human3.6M's 32-joint indices of the dataset format's 17 joints, in order.
pub const SUBSET: [usize; 17] = [0, 1, 2, 3, 6, 7, 8, 12, 13, 14, 15, 17, 18, 19, 25, 26, 27];

/// (subject, split) of the release.
pub const SUBJECTS: [(&str, &str); 7] = [
    ("S1", "train"),
    ("S5", "train"),
    ("S6", "train"),
    ("S7", "train"),
    ("S8", "train"),
    ("S9", "test"),
    ("S11", "test"),
];

/// The release's frame rate (videos and poses).
pub const RATE: f64 = 50.0;

/// Sequences of the release left out, with why.
pub const LEFT_OUT: [(&str, &str, &str); 1] = [("S11", "Directions", "its video is corrupt in the release")];

#[derive(Deserialize)]
struct Table {
    cameras: Vec<Intrinsics>,
    subjects: std::collections::BTreeMap<String, Vec<Extrinsics>>,
}

#[derive(Deserialize)]
struct Intrinsics {
    id: String,
    center: [f64; 2],
    focal_length: [f64; 2],
    radial_distortion: [f64; 3],
    tangential_distortion: [f64; 2],
    width: u32,
    height: u32,
}

#[derive(Deserialize)]
struct Extrinsics {
    orientation: [f64; 4],
    position: [f64; 3],
}

/// Human3.6M's lens model on normalised coordinates, `dist` = k1 k2 p1 p2
/// k3: radial `1 + k1 r^2 + k2 r^4 + k3 r^6`, then
/// `x' = x (radial + p1 x + p2 y) + p1 r^2`, `y' = y (radial + p1 x + p2 y) + p2 r^2`
/// (not OpenCV's tangential terms).
pub fn distort(dist: &[f64], p: [f64; 2]) -> [f64; 2] {
    let c = |i: usize| dist.get(i).copied().unwrap_or(0.0);
    let [x, y] = p;
    let r2 = x * x + y * y;
    let radial = 1.0 + r2 * (c(0) + r2 * (c(1) + r2 * c(4)));
    let tan = c(2) * x + c(3) * y;
    [x * (radial + tan) + c(2) * r2, y * (radial + tan) + c(3) * r2]
}

/// The four cameras of a subject (names = camera ids; `dist` = k1 k2 p1 p2
/// k3 for [`Lens::Human36m`]), world-to-camera, mm.
pub fn cameras(subject: &str) -> Result<Vec<CameraJson>, String> {
    let t: Table = serde_json::from_str(CAMERAS_JSON).map_err(|e| format!("built-in camera table: {e}"))?;
    let ext = t.subjects.get(subject).ok_or_else(|| {
        format!(
            "no published cameras for subject '{subject}' (they exist for {})",
            t.subjects.keys().cloned().collect::<Vec<_>>().join(", ")
        )
    })?;
    Ok(t.cameras
        .iter()
        .zip(ext)
        .map(|(i, e)| {
            let r = transpose(&quat_to_mat(e.orientation));
            CameraJson {
                name: i.id.clone(),
                width: i.width,
                height: i.height,
                k: [[i.focal_length[0], 0.0, i.center[0]], [0.0, i.focal_length[1], i.center[1]], [0.0, 0.0, 1.0]],
                r,
                t: scale(mat_vec(&r, e.position), -1.0),
                dist: vec![
                    i.radial_distortion[0],
                    i.radial_distortion[1],
                    i.tangential_distortion[0],
                    i.tangential_distortion[1],
                    i.radial_distortion[2],
                ],
            }
        })
        .collect())
}

/// Reads a `D3_Positions` file's 17 joints per frame (world mm).
pub fn read_poses(path: &Path) -> Result<Vec<[[f64; 3]; 17]>, ImportError> {
    let err = |m: String| ImportError::File { path: path.display().to_string(), message: m };
    let bytes = crate::files::read(path)?;
    let v = cdf::read_variable(&bytes, "Pose").map_err(err)?;
    if v.data.len() % 96 != 0 || v.data.is_empty() {
        return Err(err(format!(
            "variable Pose holds {} values ({} record(s) of {:?}); expected [frames, 96] (32 joints x xyz)",
            v.data.len(),
            v.records,
            v.dims
        )));
    }
    Ok(v.data
        .chunks_exact(96)
        .map(|f| std::array::from_fn(|j| std::array::from_fn(|c| f[3 * SUBSET[j] + c])))
        .collect())
}

/// Options of `geoaware import h36m`.
#[derive(Clone, Debug)]
pub struct H36mOptions {
    pub root: PathBuf,
    pub out: PathBuf,
    /// Subjects to import (default: every one of [`SUBJECTS`] under `root`).
    pub subjects: Vec<String>,
    /// Actions to import (default: all).
    pub actions: Vec<String>,
    /// Frame rate to keep (the release is 50 fps).
    pub fps: f64,
    pub scale: f64,
    pub max_frames: Option<usize>,
}

/// What `import h36m` did.
#[derive(Clone, Debug, Default)]
pub struct H36mReport {
    pub imported: Vec<RigReport>,
    /// Sequences already in `--out`.
    pub skipped: Vec<String>,
    /// Sequences left out, with why.
    pub left_out: Vec<(String, String)>,
}

/// Runs `geoaware import h36m` (see the module docs).
pub fn import_h36m(o: &H36mOptions) -> Result<H36mReport, ImportError> {
    let usage = ImportError::Usage;
    if !(o.fps > 0.0 && o.fps <= RATE) {
        return Err(usage(format!("--fps {}: give a rate in (0, 50] (the release is 50 fps)", o.fps)));
    }
    if !o.root.is_dir() {
        return Err(usage(format!("--root {}: not a directory (the one holding S1/, S5/, ...)", o.root.display())));
    }
    let known: Vec<&str> = SUBJECTS.iter().map(|s| s.0).collect();
    for s in &o.subjects {
        if !known.contains(&s.as_str()) {
            return Err(usage(format!(
                "--subjects: '{s}' is not a subject of Human3.6M's protocol ({})",
                known.join(", ")
            )));
        }
    }
    let subjects: Vec<(&str, &str)> = SUBJECTS
        .iter()
        .copied()
        .filter(
            |(s, _)| if o.subjects.is_empty() { o.root.join(s).is_dir() } else { o.subjects.iter().any(|x| x == s) },
        )
        .collect();
    if subjects.is_empty() {
        return Err(usage(format!(
            "{}: holds none of {}; give the directory of the extracted release",
            o.root.display(),
            known.join(", ")
        )));
    }
    let mut report = H36mReport::default();
    // The sequences already in --out (a resumed import skips them); read once:
    // this run only adds new ones.
    let info_path = o.out.join("dataset.json");
    let done: Vec<(String, String)> = if info_path.is_file() {
        let info: DatasetInfo = format::read_json(&info_path)?;
        info.sequences.into_iter().map(|s| (s.subject, s.name)).collect()
    } else {
        Vec::new()
    };
    for (subject, split) in subjects {
        let sdir = o.root.join(subject);
        let pdir = sdir.join("MyPoseFeatures").join("D3_Positions");
        let mut files: Vec<PathBuf> = std::fs::read_dir(&pdir)
            .map_err(|e| usage(format!("{}: {e} (expected the release's D3_Positions folder)", pdir.display())))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "cdf"))
            .collect();
        files.sort();
        let cams = cameras(subject).map_err(usage)?;
        for cdf_path in files {
            let stem = cdf_path.file_stem().map(|s| s.to_string_lossy().to_string()).unwrap_or_default();
            let action = stem.trim_end_matches(|c: char| c.is_ascii_digit()).trim_end().to_string();
            if !o.actions.is_empty() && !o.actions.iter().any(|a| a == &action || a == &stem) {
                continue;
            }
            let label = format!("{subject}/{stem}");
            if let Some((_, _, why)) = LEFT_OUT.iter().find(|(s, a, _)| *s == subject && *a == stem) {
                report.left_out.push((label, why.to_string()));
                continue;
            }
            let seq = stem.replace(' ', "_");
            if done.iter().any(|(s, n)| s == subject && n == &seq) {
                report.skipped.push(label);
                continue;
            }
            let videos: Vec<(Option<String>, PathBuf)> = cams
                .iter()
                .map(|c| (Some(c.name.clone()), sdir.join("Videos").join(format!("{stem}.{}.mp4", c.name))))
                .collect();
            if let Some((_, v)) = videos.iter().find(|(_, v)| !v.is_file()) {
                report.left_out.push((label, format!("no video {}", v.display())));
                continue;
            }
            let poses = read_poses(&cdf_path)?;
            // The videos may run a few frames past the poses: stop with them.
            let with_poses = (poses.len() - 1) as f64 / (RATE / o.fps);
            let max_frames = Some(o.max_frames.unwrap_or(usize::MAX).min(with_poses.floor() as usize + 1));
            let cal = Calibration {
                cameras: cams.clone(),
                notes: Vec::new(),
                origin: format!("Human3.6M {label} from {}, the published cameras", o.root.display()),
            };
            let ro = RigOptions {
                calibration: cdf_path.clone(),
                calibration_format: None,
                units: Units::Mm,
                convention: super::calibration::Convention::WorldToCamera,
                inputs: videos,
                out: o.out.clone(),
                subject: subject.to_string(),
                action,
                sequence: Some(seq),
                split: split.to_string(),
                fps: Some(o.fps),
                source_fps: None,
                offsets: Vec::new(),
                max_frames,
                scale: o.scale,
                backgrounds: Vec::new(),
                threshold: 30,
                poses: None,
                trc_joints: Vec::new(),
                hold_out: 0.0,
                append: info_path.is_file(),
                frame_align: Default::default(),
            };
            report.imported.push(import_capture(&ro, &cal, Lens::Human36m, Some(poses))?);
        }
    }
    Ok(report)
}
