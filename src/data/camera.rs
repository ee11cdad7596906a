//! Camera math in f64: small 3x3 / 3-vector helpers, the pinhole camera of
//! `cameras.json` and the virtual camera of SPEC section 3.
//!
//! Conventions (the dataset format's): `x_cam = R x_world + t` (R world-to-camera,
//! t in mm), pixels `(u, v, 1) ~ K x_cam`, image y axis pointing down, the centre
//! of the top-left pixel at (0, 0) (as `ops::warp`). Matrices are row-major
//! `[[f64; 3]; 3]` (`m[row][col]`).
//!
//! Distortion (`dist`) is ignored by the projection and the crops: the loader
//! treats every camera as an ideal pinhole. Undistort images (and set `dist` to
//! zeros) before using a rig with noticeable lens distortion; `geoaware
//! validate` warns when `dist` is non-zero.

use super::format::CameraJson;

/// Row-major 3x3 matrix.
pub type M3 = [[f64; 3]; 3];
/// 3-vector.
pub type V3 = [f64; 3];

pub const IDENTITY: M3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

pub fn mul(a: &M3, b: &M3) -> M3 {
    let mut m = [[0.0; 3]; 3];
    for (i, row) in m.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    m
}

pub fn mul_v(a: &M3, x: &V3) -> V3 {
    [0, 1, 2].map(|i| a[i][0] * x[0] + a[i][1] * x[1] + a[i][2] * x[2])
}

pub fn transpose(a: &M3) -> M3 {
    [0, 1, 2].map(|i| [0, 1, 2].map(|j| a[j][i]))
}

pub fn det(a: &M3) -> f64 {
    a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1]) - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
        + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])
}

/// Inverse by the adjugate; `None` when `|det| < 1e-300` or not finite.
pub fn inverse(a: &M3) -> Option<M3> {
    let d = det(a);
    if !d.is_finite() || d.abs() < 1e-300 {
        return None;
    }
    let c = |r0: usize, c0: usize, r1: usize, c1: usize| a[r0][c0] * a[r1][c1] - a[r0][c1] * a[r1][c0];
    let adj = [
        [c(1, 1, 2, 2), -c(0, 1, 2, 2), c(0, 1, 1, 2)],
        [-c(1, 0, 2, 2), c(0, 0, 2, 2), -c(0, 0, 1, 2)],
        [c(1, 0, 2, 1), -c(0, 0, 2, 1), c(0, 0, 1, 1)],
    ];
    Some(adj.map(|r| r.map(|v| v / d)))
}

pub fn dot(a: &V3, b: &V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

pub fn cross(a: &V3, b: &V3) -> V3 {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

pub fn norm(a: &V3) -> f64 {
    dot(a, a).sqrt()
}

pub fn scale(a: &V3, s: f64) -> V3 {
    a.map(|v| v * s)
}

pub fn sub(a: &V3, b: &V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

pub fn add(a: &V3, b: &V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

/// Largest `|a - b|` entry.
pub fn max_abs_diff(a: &M3, b: &M3) -> f64 {
    (0..9).map(|i| (a[i / 3][i % 3] - b[i / 3][i % 3]).abs()).fold(0.0, f64::max)
}

/// Rotation about the z (optical) axis by `theta` radians:
/// `[[cos, -sin, 0], [sin, cos, 0], [0, 0, 1]]`.
pub fn rot_z(theta: f64) -> M3 {
    let (s, c) = theta.sin_cos();
    [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
}

/// The virtual camera of SPEC section 3: the rotation `R_virt` (columns = the
/// virtual camera's axes in the original camera's frame) with
/// `R_virt (0, 0, 1) = c / |c|`, whose y axis is the original y axis (image
/// down) made orthogonal to `c`, so the crop keeps the image's up direction as far
/// as possible; x = y cross z (right-handed). `R_virt = I` for `c` along (0, 0, 1).
/// Points map into the virtual camera as `p_virt = R_virt^T p_cam`.
/// `None` when `c` is zero, not finite, or points backwards (`c_z <= 0`).
pub fn virtual_rotation(c: &V3) -> Option<M3> {
    let n = norm(c);
    if !n.is_finite() || n == 0.0 || c[2] <= 0.0 {
        return None;
    }
    let z = scale(c, 1.0 / n);
    // y = e_y - (e_y . z) z, normalised; c_z > 0 keeps it away from zero.
    let mut y = sub(&[0.0, 1.0, 0.0], &scale(&z, z[1]));
    let ny = norm(&y);
    if ny < 1e-12 {
        return None;
    }
    y = scale(&y, 1.0 / ny);
    let x = cross(&y, &z);
    Some([[x[0], y[0], z[0]], [x[1], y[1], z[1]], [x[2], y[2], z[2]]])
}

/// A calibrated pinhole camera (from `cameras.json`).
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    pub name: String,
    /// Image size in pixels.
    pub width: u32,
    pub height: u32,
    /// Intrinsics (pixels).
    pub k: M3,
    /// `K^-1`.
    pub k_inv: M3,
    /// World-to-camera rotation.
    pub r: M3,
    /// Translation, mm: `x_cam = R x_world + t`.
    pub t: V3,
    /// Distortion coefficients as written (ignored, see the module notes).
    pub dist: Vec<f64>,
}

impl Camera {
    /// From a `cameras.json` entry; `Err` (naming the field) when K is singular.
    pub fn from_json(c: &CameraJson) -> Result<Camera, String> {
        let k_inv = inverse(&c.k).ok_or_else(|| format!("camera '{}': field K is singular", c.name))?;
        Ok(Camera {
            name: c.name.clone(),
            width: c.width,
            height: c.height,
            k: c.k,
            k_inv,
            r: c.r,
            t: c.t,
            dist: c.dist.clone(),
        })
    }

    /// World point (mm) to camera coordinates (mm).
    pub fn to_cam(&self, p_world: &V3) -> V3 {
        add(&mul_v(&self.r, p_world), &self.t)
    }

    /// Camera-frame point to pixel `(u, v)`; `None` when `z <= 0`.
    pub fn project_cam(&self, p_cam: &V3) -> Option<[f64; 2]> {
        project(&self.k, p_cam)
    }

    /// World point to pixel `(u, v)`; `None` behind the camera.
    pub fn project(&self, p_world: &V3) -> Option<[f64; 2]> {
        self.project_cam(&self.to_cam(p_world))
    }

    /// The ray `K^-1 (u, v, 1)` of a pixel (camera frame, not normalised).
    pub fn ray(&self, u: f64, v: f64) -> V3 {
        mul_v(&self.k_inv, &[u, v, 1.0])
    }
}

/// Pinhole projection `(u, v) = (K p)_{xy} / (K p)_z`; `None` when `p_z <= 0`.
pub fn project(k: &M3, p: &V3) -> Option<[f64; 2]> {
    if p[2] <= 0.0 {
        return None;
    }
    let q = mul_v(k, p);
    Some([q[0] / q[2], q[1] / q[2]])
}
