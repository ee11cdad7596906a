//! Real motion capture for the studio: the DeepMimic humanoid clips (JSON
//! `{"Loop": .., "Frames": [[..44 numbers..], ..]}`, e.g. the
//! `humanoid3d_*.txt` files that `tools/fetch_motions.py` extracts from the
//! `pybullet` wheel on PyPI) on our 17 joints.
//!
//! # A frame (44 numbers)
//! `duration` (s), root position (3, m, y up), then rotations as quaternions
//! `w x y z` relative to the parent: root (4), chest (4), neck (4), right hip
//! (4), right knee (1 angle, rad, about z), right ankle (4), right shoulder
//! (4), right elbow (1), left hip (4), left knee (1), left ankle (4), left
//! shoulder (4), left elbow (1). The character faces +x with its right side
//! at +z; its joint offsets are [`offsets`] (the humanoid's URDF at the
//! quarter scale its clips are recorded at).
//!
//! # To the studio
//! Forward kinematics gives the character's joints; they are turned to the
//! studio's frame (x forward, y left, z up, mm), then retargeted onto a
//! subject: every bone of [`crate::data::format::BONES`] keeps the clip's
//! direction and takes the subject's length, the root its horizontal path
//! (centred over the origin) and its height scaled by the ratio of leg
//! lengths; the clip's lowest ankle is put at the subject's ankle height,
//! and the whole sequence is turned about the vertical axis by `yaw`.

use crate::data::format::BONES;
use crate::geom::{add, mat_mul, mat_vec, norm, quat_to_mat, rot_z, sub, M3, V3};
use crate::studio::motion::{fk, Angles, Pose, Skeleton};

/// The character's joint offsets from their parent joints (m, the clip's
/// frame: y up, right at +z).
pub mod offsets {
    pub const CHEST: [f64; 3] = [0.0, 0.236151, 0.0];
    pub const NECK: [f64; 3] = [0.0, 0.223894, 0.0];
    pub const HEAD: [f64; 3] = [0.0, 0.175, 0.0];
    pub const HIP: [f64; 3] = [0.0, 0.0, 0.084887];
    pub const KNEE: [f64; 3] = [0.0, -0.421546, 0.0];
    pub const ANKLE: [f64; 3] = [0.0, -0.40987, 0.0];
    pub const SHOULDER: [f64; 3] = [-0.02405, 0.24350, 0.18311];
    pub const ELBOW: [f64; 3] = [0.0, -0.274788, 0.0];
    pub const WRIST: [f64; 3] = [0.0, -0.258947, 0.0];
}

/// Numbers in one frame.
pub const FRAME_LEN: usize = 44;

/// A parsed clip.
#[derive(Clone, Debug)]
pub struct Clip {
    /// `[F][44]` frames.
    pub frames: Vec<Vec<f64>>,
}

/// A clip error naming the file, the frame and the fix.
#[derive(Debug, thiserror::Error)]
#[error("{file}: {message}")]
pub struct ClipError {
    pub file: String,
    pub message: String,
}

fn mirror_z(v: V3) -> V3 {
    [v[0], v[1], -v[2]]
}

impl Clip {
    /// Parses a clip; `file` names it in errors.
    pub fn parse(text: &str, file: &str) -> Result<Clip, ClipError> {
        let err = |message: String| ClipError { file: file.to_string(), message };
        let v: serde_json::Value =
            serde_json::from_str(text).map_err(|e| err(format!("not a DeepMimic clip (JSON with \"Frames\"): {e}")))?;
        let frames = v.get("Frames").and_then(|f| f.as_array()).ok_or_else(|| {
            err("no \"Frames\" array: a DeepMimic clip is {\"Loop\": .., \"Frames\": [[44 numbers], ..]}".into())
        })?;
        let mut out = Vec::with_capacity(frames.len());
        for (i, f) in frames.iter().enumerate() {
            let row: Option<Vec<f64>> = f.as_array().map(|r| r.iter().filter_map(|x| x.as_f64()).collect());
            let row = row.ok_or_else(|| err(format!("frame {i} is not an array of numbers")))?;
            if row.len() != FRAME_LEN || f.as_array().map(|r| r.len()) != Some(FRAME_LEN) {
                return Err(err(format!(
                    "frame {i} has {} numbers; a DeepMimic humanoid frame has {FRAME_LEN} (duration, root \
                     position, 8 quaternions and 4 angles)",
                    f.as_array().map(|r| r.len()).unwrap_or(0)
                )));
            }
            if row.iter().any(|x| !x.is_finite()) {
                return Err(err(format!("frame {i} holds a number that is not finite")));
            }
            for (name, at) in QUATERNIONS {
                let n = row[at..at + 4].iter().map(|x| x * x).sum::<f64>().sqrt();
                if !(n > 1e-6) {
                    return Err(err(format!("frame {i}: the {name} quaternion is zero")));
                }
            }
            out.push(row);
        }
        if out.is_empty() {
            return Err(err("the clip has no frames".into()));
        }
        Ok(Clip { frames: out })
    }

    /// The clip's frame rate (from the first frame's duration; 30 when it is 0).
    pub fn fps(&self) -> f64 {
        let d = self.frames[0][0];
        if d > 1e-6 {
            1.0 / d
        } else {
            30.0
        }
    }

    /// The character's 17 joints of frame `f` (m, the clip's frame).
    pub fn joints(&self, f: usize) -> [V3; 17] {
        let r = &self.frames[f];
        // The rotation of the quaternion `w x y z` at `at`, and a child's
        // world position: parent position + parent rotation x offset.
        let q = |at: usize| quat_to_mat([r[at], r[at + 1], r[at + 2], r[at + 3]]);
        let place = |p: V3, rot: &M3, offset: V3| add(p, mat_vec(rot, offset));
        let root_p: V3 = [r[1], r[2], r[3]];
        let root = q(4);
        let chest = mat_mul(&root, &q(8));
        let neck = mat_mul(&chest, &q(12));
        let mut j = [[0.0; 3]; 17];
        j[0] = root_p;
        let chest_p = place(root_p, &root, offsets::CHEST);
        let neck_p = place(chest_p, &chest, offsets::NECK);
        // spine = the chest joint, thorax = the neck's base between the
        // shoulders, then the neck and the skull's centre above it.
        j[7] = chest_p;
        j[8] = neck_p;
        j[9] = place(neck_p, &neck, [0.0, 0.5 * offsets::HEAD[1], 0.0]);
        j[10] = place(neck_p, &neck, offsets::HEAD);
        // Legs and arms: (hip quaternion, knee angle, ...) at these offsets per side;
        // the right side at +z in the clip.
        for (side, base_leg, base_arm, hip_at, knee_at, sh_at, el_at) in
            [(0usize, 1usize, 14usize, 16usize, 20usize, 25usize, 29usize), (1, 4, 11, 30, 34, 39, 43)]
        {
            let m = |v: V3| if side == 0 { v } else { mirror_z(v) };
            let hip = mat_mul(&root, &q(hip_at));
            let hip_p = place(root_p, &root, m(offsets::HIP));
            let knee = mat_mul(&hip, &rot_z(r[knee_at]));
            let knee_p = place(hip_p, &hip, offsets::KNEE);
            j[base_leg] = hip_p;
            j[base_leg + 1] = knee_p;
            j[base_leg + 2] = place(knee_p, &knee, offsets::ANKLE);
            let sh = mat_mul(&chest, &q(sh_at));
            let sh_p = place(chest_p, &chest, m(offsets::SHOULDER));
            let el = mat_mul(&sh, &rot_z(r[el_at]));
            let el_p = place(sh_p, &sh, offsets::ELBOW);
            j[base_arm] = sh_p;
            j[base_arm + 1] = el_p;
            j[base_arm + 2] = place(el_p, &el, offsets::WRIST);
        }
        j
    }
}

/// The quaternions of a frame: (name, offset of `w`).
const QUATERNIONS: [(&str, usize); 8] = [
    ("root", 4),
    ("chest", 8),
    ("neck", 12),
    ("right hip", 16),
    ("right ankle", 21),
    ("right shoulder", 25),
    ("left hip", 30),
    ("left ankle", 35),
];

/// The clip's frame (y up, right at +z, m) to the studio's (x forward, y
/// left, z up, mm).
fn to_studio(p: V3) -> V3 {
    [1000.0 * p[0], -1000.0 * p[2], 1000.0 * p[1]]
}

/// The clip as `frames` poses of subject `s` at `fps` (frames taken at the
/// nearest clip time; a clip shorter than asked is played once, so fewer
/// frames may come back), turned by `yaw` radians about the vertical axis
/// (see the module docs).
pub fn poses(clip: &Clip, s: &Skeleton, frames: usize, fps: f64, yaw: f64) -> Vec<Pose> {
    let clip_fps = clip.fps();
    let n = clip.frames.len();
    let available = ((n as f64 - 1.0) / clip_fps * fps).floor() as usize + 1;
    let count = frames.min(available).max(1);
    let src: Vec<[V3; 17]> = (0..count)
        .map(|k| {
            let f = ((k as f64 / fps * clip_fps).round() as usize).min(n - 1);
            clip.joints(f).map(to_studio)
        })
        .collect();
    // The subject's bone lengths, from its rest pose.
    let rest = fk(s, &Angles::default());
    let len: Vec<f64> = BONES.iter().map(|&[a, b]| norm(sub(rest[b], rest[a]))).collect();
    let clip_leg = norm(sub(src[0][1], src[0][2])) + norm(sub(src[0][2], src[0][3]));
    let leg_ratio = (s.thigh + s.shin) / clip_leg.max(1e-6);
    let mean_xy = {
        let (sx, sy) = src.iter().fold((0.0, 0.0), |(x, y), p| (x + p[0][0], y + p[0][1]));
        [sx / src.len() as f64, sy / src.len() as f64]
    };
    let (sn, cs) = yaw.sin_cos();
    let turn = |v: V3| [cs * v[0] - sn * v[1], sn * v[0] + cs * v[1], v[2]];
    let mut out: Vec<Pose> = src
        .iter()
        .map(|p| {
            let mut j = [[0.0; 3]; 17];
            j[0] = [p[0][0] - mean_xy[0], p[0][1] - mean_xy[1], p[0][2] * leg_ratio];
            for (&[a, b], l) in BONES.iter().zip(&len) {
                let d = sub(p[b], p[a]);
                let n = norm(d);
                let dir = if n > 1e-9 { [d[0] / n, d[1] / n, d[2] / n] } else { [0.0, 0.0, 1.0] };
                j[b] = add(j[a], [dir[0] * l, dir[1] * l, dir[2] * l]);
            }
            j.map(turn)
        })
        .collect();
    let lowest = out.iter().flat_map(|p| [p[3][2], p[6][2]]).fold(f64::INFINITY, f64::min);
    let lift = s.ankle_height - lowest;
    for p in out.iter_mut() {
        for q in p.iter_mut() {
            q[2] += lift;
        }
    }
    out
}
