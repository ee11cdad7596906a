//! Camera math in f64 (vector / matrix helpers from [`crate::geom`]): the pinhole camera of
//! `cameras.json` and the virtual camera of SPEC section 3.
//!
//! Conventions (the dataset format's): `x_cam = R x_world + t` (R world-to-camera,
//! t in mm), pixels `(u, v, 1) ~ K x_cam`, image y axis pointing down, the centre
//! of the top-left pixel at (0, 0) (as `ops::warp`). Matrices are row-major
//! `[[f64; 3]; 3]` (`m[row][col]`).
//!
//! Distortion (`dist`) is ignored by the projection and the crops: the loader
//! treats every camera as an ideal pinhole. `geoaware import rig` undistorts
//! the images of a distorted rig ([`distort`], OpenCV's model) and writes
//! `dist` as zeros; `geoaware validate` warns when `dist` is non-zero.

use super::format::CameraJson;

pub use crate::geom::{
    add, cross, det, dot, inverse, mat_mul, mat_vec, max_abs_diff, norm, rot_z, scale, sub, transpose, IDENTITY, M3, V3,
};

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
        add(&mat_vec(&self.r, p_world), &self.t)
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
        mat_vec(&self.k_inv, &[u, v, 1.0])
    }
}

/// Pinhole projection `(u, v) = (K p)_{xy} / (K p)_z`; `None` when `p_z <= 0`.
pub fn project(k: &M3, p: &V3) -> Option<[f64; 2]> {
    if p[2] <= 0.0 {
        return None;
    }
    let q = mat_vec(k, p);
    Some([q[0] / q[2], q[1] / q[2]])
}

/// OpenCV's lens model on normalised image coordinates `(x, y) = (X/Z, Y/Z)`:
/// `dist` = k1 k2 p1 p2 [k3 [k4 k5 k6]] (missing ones are 0), radial factor
/// `(1 + k1 r^2 + k2 r^4 + k3 r^6) / (1 + k4 r^2 + k5 r^4 + k6 r^6)`, tangential
/// `(2 p1 x y + p2 (r^2 + 2 x^2), p1 (r^2 + 2 y^2) + 2 p2 x y)`.
pub fn distort(dist: &[f64], p: [f64; 2]) -> [f64; 2] {
    let c = |i: usize| dist.get(i).copied().unwrap_or(0.0);
    let [x, y] = p;
    let r2 = x * x + y * y;
    let radial = (1.0 + r2 * (c(0) + r2 * (c(1) + r2 * c(4)))) / (1.0 + r2 * (c(5) + r2 * (c(6) + r2 * c(7))));
    [
        x * radial + 2.0 * c(2) * x * y + c(3) * (r2 + 2.0 * x * x),
        y * radial + c(2) * (r2 + 2.0 * y * y) + 2.0 * c(3) * x * y,
    ]
}

/// Inverse of [`distort`] by fixed-point iteration (as OpenCV's
/// `undistortPoints`, 20 rounds, stopping at 1e-12); `None` when it does not
/// converge (far outside the calibrated field of view).
pub fn undistort(dist: &[f64], q: [f64; 2]) -> Option<[f64; 2]> {
    undistort_with(|p| distort(dist, p), q)
}

/// The inverse of any lens model `distort` near the identity, by the same
/// fixed-point iteration as [`undistort`].
pub fn undistort_with(distort: impl Fn([f64; 2]) -> [f64; 2], q: [f64; 2]) -> Option<[f64; 2]> {
    let mut p = q;
    for _ in 0..50 {
        let d = distort(p);
        let e = [q[0] - d[0], q[1] - d[1]];
        p = [p[0] + e[0], p[1] + e[1]];
        if e[0].abs().max(e[1].abs()) < 1e-12 {
            return Some(p);
        }
        if !p[0].is_finite() || !p[1].is_finite() {
            return None;
        }
    }
    let d = distort(p);
    ((q[0] - d[0]).abs().max((q[1] - d[1]).abs()) < 1e-6).then_some(p)
}
