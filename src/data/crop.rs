//! Square person crops seen by a virtual camera (SPEC section 3), their
//! augmentation, and the CPU warps.
//!
//! # Geometry
//! A crop is described by [`CropGeom`]: the virtual camera's rotation `R_virt`
//! (built by [`camera::virtual_rotation`] from the crop centre's ray
//! `c = K^-1 (u, v, 1)`) and the crop's side `side` measured on the virtual
//! camera's `z = 1` plane (dimensionless, `tan`-plane units). It is found from
//! the person's 3D joints (or a box's corners, `boxes.json`): the centre is the
//! middle of their bounding box, re-centred twice in the virtual camera so the
//! person sits in the middle of the crop, and `side = margin * larger side of
//! the joints' bounding box` in the virtual camera.
//!
//! # The crop camera (`K_crop`)
//! For an `S x S` crop (pixel centres at integer coordinates, as `ops::warp`):
//! `K_crop = [[f, 0, (S-1)/2], [0, f, (S-1)/2], [0, 0, 1]]` with
//! `f = S / side * scale` (`scale` = the scale augmentation, 1 without), so the
//! crop's centre is the middle of the image and its S pixels span `side / scale`.
//! With the in-plane rotation `theta` the crop's camera is
//! `cam_to_crop = R_z(theta) R_virt^T` (`R_z` of [`camera::rot_z`]); the crop's
//! world-to-camera rotation is `cam_to_crop R_cam` and its 3D labels are
//! `cam_to_crop (R_cam p_world + t)`, root-centred by subtracting the pelvis.
//! Each crop pixel `x_c` reads the original at
//! `x ~ K R_virt R_z(theta)^T K_crop^-1 x_c` ([`CropView::h`], the dst -> src
//! homography of `ops::warp::warp_homography`). Positive `theta` turns the image
//! content clockwise on screen (y points down).
//!
//! # Two stages (the cache)
//! The loader keeps *prepared* crops: the unaugmented virtual-camera image at
//! `P x P` pixels, `P = prepared_size(S, rotate_deg, scale_jitter)`, with the same
//! focal length as the `S x S` crop and the same centre, so every rotated /
//! scaled `S x S` crop lies inside it. An augmented crop is the prepared crop
//! warped by [`aug_homography`] (a rotation + scale about the centre); the
//! composite is exactly [`CropView::h`]. Both stages sample bilinearly.

use serde::{Deserialize, Serialize};

use super::camera::{self, Camera, M3, V3};

/// ImageNet normalisation (SPEC section 1): `(x / 255 - MEAN) / STD` per channel.
pub const MEAN: [f32; 3] = [0.485, 0.456, 0.406];
pub const STD: [f32; 3] = [0.229, 0.224, 0.225];
/// The colour (u8 RGB) of pixels outside the original image in prepared crops:
/// the ImageNet mean, which normalises to about 0.
pub const FILL_RGB: [u8; 3] = [124, 116, 104];

/// One image of a dataset: sequence index (dataset.json order), camera index
/// (cameras.json order) and frame index.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Item {
    pub seq: usize,
    pub cam: usize,
    pub frame: usize,
}

/// An item with its augmentation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    pub item: Item,
    pub aug: Aug,
}

/// The largest crop side the loader makes (pixels).
pub const MAX_SIDE: usize = 1024;

impl CropConfig {
    /// Checks the ranges: `Err((field, message))` names the field of the
    /// `[crop]` table (`size` is the job's `model.size`).
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        for (field, v, ok, range, what) in [
            ("size", self.size as f64, (2..=MAX_SIDE).contains(&self.size), "2..=1024", "the crop's side, pixels"),
            (
                "margin",
                self.margin,
                self.margin > 0.0 && self.margin <= 10.0,
                "(0, 10]",
                "the crop's side over the person's; the default is 1.3",
            ),
            (
                "rotate_deg",
                self.rotate_deg,
                (0.0..=180.0).contains(&self.rotate_deg),
                "[0, 180]",
                "the largest in-plane rotation, degrees; 0 turns it off",
            ),
            (
                "scale_jitter",
                self.scale_jitter,
                (0.0..=1.0).contains(&self.scale_jitter),
                "[0, 1]",
                "scale = exp(u), |u| <= scale_jitter; 0 turns it off",
            ),
            ("cache_mib", self.cache_mib as f64, self.cache_mib <= 1 << 30, "0..=2^30", "MiB of the crop cache"),
        ] {
            if !ok {
                return Err((field, format!("{v} is not in {range} ({what})")));
            }
        }
        Ok(())
    }
}

/// Crop settings (a `[crop]` table in a job's TOML config).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct CropConfig {
    /// Crop side S in pixels (128 in the paper, 64 in the demo).
    pub size: usize,
    /// Crop side = margin x the larger side of the joints' (or box's) bounding box.
    pub margin: f64,
    /// In-plane rotation augmentation: theta uniform in [-rotate_deg, rotate_deg] degrees.
    pub rotate_deg: f64,
    /// Scale augmentation: scale = exp(u), u uniform in [-scale_jitter, scale_jitter]; 0 = off.
    pub scale_jitter: f64,
    /// Use `boxes.json` when a sequence has one (else boxes come from the projected joints).
    pub use_boxes: bool,
    /// Memory for prepared crops (MiB); beyond it the oldest entries are dropped.
    pub cache_mib: usize,
}

impl Default for CropConfig {
    fn default() -> Self {
        Self { size: 64, margin: 1.3, rotate_deg: 10.0, scale_jitter: 0.0, use_boxes: true, cache_mib: 2048 }
    }
}

/// The augmentation of one crop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aug {
    /// In-plane rotation, radians.
    pub theta: f64,
    /// Zoom factor (> 1 zooms in).
    pub scale: f64,
}

impl Aug {
    pub const NONE: Aug = Aug { theta: 0.0, scale: 1.0 };
}

/// `[[f, 0, (S-1)/2], [0, f, (S-1)/2], [0, 0, 1]]`.
pub fn k_square(size: usize, focal: f64) -> M3 {
    let c = (size as f64 - 1.0) / 2.0;
    [[focal, 0.0, c], [0.0, focal, c], [0.0, 0.0, 1.0]]
}

fn k_square_inv(size: usize, focal: f64) -> M3 {
    let c = (size as f64 - 1.0) / 2.0;
    [[1.0 / focal, 0.0, -c / focal], [0.0, 1.0 / focal, -c / focal], [0.0, 0.0, 1.0]]
}

/// Side P of the prepared crops so that every `S x S` crop rotated by up to
/// `rotate_deg` and zoomed out by up to `exp(scale_jitter)` (plus one pixel for
/// the bilinear taps) lies inside.
pub fn prepared_size(size: usize, rotate_deg: f64, scale_jitter: f64) -> usize {
    let r = rotate_deg.abs().min(45.0).to_radians();
    let grow = (r.cos() + r.sin()) * scale_jitter.abs().exp();
    (size as f64 * grow).ceil() as usize + 2
}

/// The virtual camera of one crop (before augmentation).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CropGeom {
    /// Columns: the virtual camera's axes in the original camera's frame.
    pub r_virt: M3,
    /// Crop side on the virtual camera's z = 1 plane.
    pub side: f64,
}

impl CropGeom {
    /// A crop whose centre is the pixel `(u, v)` of `cam` and whose side is
    /// `side` (z = 1 plane units). `None` for a degenerate ray or side.
    pub fn at_pixel(cam: &Camera, u: f64, v: f64, side: f64) -> Option<CropGeom> {
        let r_virt = camera::virtual_rotation(&cam.ray(u, v))?;
        (side.is_finite() && side > 0.0).then_some(CropGeom { r_virt, side })
    }

    /// The crop around camera-frame points (joints in mm, or box-corner rays):
    /// centred on their bounding box in the virtual camera, side = margin x its
    /// larger side. `Err` when a point is behind the camera or the box is empty.
    pub fn around(points_cam: &[V3], margin: f64) -> Result<CropGeom, String> {
        if points_cam.is_empty() {
            return Err("no points to crop around".into());
        }
        if let Some(i) = points_cam.iter().position(|p| !(p[2] > 0.0) || p.iter().any(|v| !v.is_finite())) {
            return Err(format!("point {i} is behind the camera or not finite ({:?})", points_cam[i]));
        }
        // Start from the original image plane (R = I), then re-centre.
        let mut r = camera::IDENTITY;
        let mut side = 0.0;
        for _ in 0..3 {
            let rt = camera::transpose(&r);
            let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
            for p in points_cam {
                let q = camera::mat_vec(&rt, p);
                if q[2] <= 0.0 {
                    return Err("a point leaves the virtual camera's view (crop wider than 180 degrees)".into());
                }
                for a in 0..2 {
                    let x = q[a] / q[2];
                    lo[a] = lo[a].min(x);
                    hi[a] = hi[a].max(x);
                }
            }
            side = margin * (hi[0] - lo[0]).max(hi[1] - lo[1]);
            let centre = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0, 1.0];
            r = camera::virtual_rotation(&camera::mat_vec(&r, &centre)).ok_or("degenerate crop centre")?;
        }
        if !(side.is_finite() && side > 1e-9) {
            return Err(format!("the bounding box has no extent (side {side})"));
        }
        Ok(CropGeom { r_virt: r, side })
    }

    /// The crop around a pixel box `[x0, y0, x1, y1]` of `cam` (its corners'
    /// rays go through [`CropGeom::around`]).
    pub fn around_box(cam: &Camera, b: &[f64; 4], margin: f64) -> Result<CropGeom, String> {
        let corners = [[b[0], b[1]], [b[2], b[1]], [b[0], b[3]], [b[2], b[3]]];
        let rays: Vec<V3> = corners.iter().map(|c| cam.ray(c[0], c[1])).collect();
        CropGeom::around(&rays, margin)
    }

    /// Focal length (pixels) of the unaugmented `S x S` crop.
    pub fn focal(&self, size: usize) -> f64 {
        size as f64 / self.side
    }

    /// The `size x size` crop with augmentation `aug`.
    pub fn view(&self, cam: &Camera, size: usize, aug: Aug) -> CropView {
        let focal = self.focal(size) * aug.scale;
        let cam_to_crop = camera::mat_mul(&camera::rot_z(aug.theta), &camera::transpose(&self.r_virt));
        let h = camera::mat_mul(&camera::mat_mul(&cam.k, &camera::transpose(&cam_to_crop)), &k_square_inv(size, focal));
        CropView { size, k_crop: k_square(size, focal), cam_to_crop, rot: camera::mat_mul(&cam_to_crop, &cam.r), h }
    }

    /// The prepared (unaugmented, `p x p`) crop for `size x size` crops: focal
    /// length of the `size` crop, centre at `(p-1)/2`.
    pub fn prepared_view(&self, cam: &Camera, size: usize, p: usize) -> CropView {
        let focal = self.focal(size);
        let cam_to_crop = camera::transpose(&self.r_virt);
        let h = camera::mat_mul(&camera::mat_mul(&cam.k, &self.r_virt), &k_square_inv(p, focal));
        CropView { size: p, k_crop: k_square(p, focal), cam_to_crop, rot: camera::mat_mul(&cam_to_crop, &cam.r), h }
    }
}

/// Homography (dst -> src pixels) from an augmented `s x s` crop to its
/// `p x p` prepared crop: `K_p R_z(theta)^T K_s^-1`, where `focal` is the
/// unaugmented `s` crop's focal length.
pub fn aug_homography(p: usize, s: usize, focal: f64, aug: Aug) -> M3 {
    camera::mat_mul(
        &camera::mat_mul(&k_square(p, focal), &camera::transpose(&camera::rot_z(aug.theta))),
        &k_square_inv(s, focal * aug.scale),
    )
}

/// One crop's camera: everything a training sample needs besides pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CropView {
    /// Crop side in pixels.
    pub size: usize,
    /// The crop camera's intrinsics.
    pub k_crop: M3,
    /// Original camera frame -> crop camera frame (`R_z(theta) R_virt^T`).
    pub cam_to_crop: M3,
    /// The crop's world-to-camera rotation (`cam_to_crop R_cam`).
    pub rot: M3,
    /// Crop pixel -> original pixel homography (`K R_virt R_z^T K_crop^-1`).
    pub h: M3,
}

impl CropView {
    /// World joints (mm) in the crop camera's frame (mm, not centred).
    pub fn joints_cam(&self, cam: &Camera, joints_world: &[V3]) -> Vec<V3> {
        joints_world.iter().map(|p| camera::mat_vec(&self.cam_to_crop, &cam.to_cam(p))).collect()
    }

    /// Root-centred pose in the crop camera's frame (mm): joint 0 (pelvis) at 0.
    pub fn pose(&self, cam: &Camera, joints_world: &[V3]) -> Vec<V3> {
        let j = self.joints_cam(cam, joints_world);
        let root = j.first().copied().unwrap_or([0.0; 3]);
        j.iter().map(|p| camera::sub(p, &root)).collect()
    }
}

#[inline]
fn apply(h: &M3, x: f64, y: f64) -> Option<(f64, f64)> {
    let u = h[0][0] * x + h[0][1] * y + h[0][2];
    let v = h[1][0] * x + h[1][1] * y + h[1][2];
    let w = h[2][0] * x + h[2][1] * y + h[2][2];
    let (xs, ys) = (u / w, v / w);
    (w > 0.0 && xs.is_finite() && ys.is_finite()).then_some((xs, ys))
}

/// Bilinear warp of an RGB8 image (`src`, HWC, `sw x sh`) into a `dw x dh`
/// RGB8 image: destination pixel `(x, y)` reads the source at `h (x, y, 1)`;
/// taps outside the source read `fill` (the conventions of `ops::warp`).
pub fn warp_rgb8(src: &[u8], sw: usize, sh: usize, h: &M3, dw: usize, dh: usize, fill: [u8; 3]) -> Vec<u8> {
    let mut out = vec![0u8; dw * dh * 3];
    for y in 0..dh {
        for x in 0..dw {
            let o = (y * dw + x) * 3;
            let at = apply(h, x as f64, y as f64);
            sample_rgb8(src, sw, sh, at, fill, &mut out[o..o + 3]);
        }
    }
    out
}

/// A general remap of an RGB8 image: destination pixel `k` (row-major, `dw`
/// wide) reads the source bilinearly at `map[k]` (source pixel coordinates,
/// pixel centres at integers; `None` or taps outside read `fill`).
pub fn remap_rgb8(src: &[u8], sw: usize, sh: usize, map: &[Option<(f64, f64)>], fill: [u8; 3]) -> Vec<u8> {
    let mut out = vec![0u8; map.len() * 3];
    for (k, at) in map.iter().enumerate() {
        sample_rgb8(src, sw, sh, *at, fill, &mut out[3 * k..3 * k + 3]);
    }
    out
}

/// One bilinear RGB sample of `src` at `at` into `out[..3]`.
fn sample_rgb8(src: &[u8], sw: usize, sh: usize, at: Option<(f64, f64)>, fill: [u8; 3], out: &mut [u8]) {
    let Some((xs, ys)) = at else {
        out.copy_from_slice(&fill);
        return;
    };
    let fillf = fill.map(|v| v as f32);
    let (x0, y0) = (xs.floor(), ys.floor());
    let (lx, ly) = ((xs - x0) as f32, (ys - y0) as f32);
    let tap = |ix: f64, iy: f64, c: usize| -> f32 {
        if ix < 0.0 || iy < 0.0 || ix >= sw as f64 || iy >= sh as f64 {
            fillf[c]
        } else {
            src[(iy as usize * sw + ix as usize) * 3 + c] as f32
        }
    };
    for c in 0..3 {
        let top = (1.0 - lx) * tap(x0, y0, c) + lx * tap(x0 + 1.0, y0, c);
        let bot = (1.0 - lx) * tap(x0, y0 + 1.0, c) + lx * tap(x0 + 1.0, y0 + 1.0, c);
        out[c] = ((1.0 - ly) * top + ly * bot).round().clamp(0.0, 255.0) as u8;
    }
}

/// Per-channel lookup table u8 -> normalised value.
pub fn norm_lut() -> [[f32; 256]; 3] {
    let mut lut = [[0.0f32; 256]; 3];
    for (c, row) in lut.iter_mut().enumerate() {
        for (v, x) in row.iter_mut().enumerate() {
            *x = (v as f32 / 255.0 - MEAN[c]) / STD[c];
        }
    }
    lut
}

/// RGB8 HWC -> normalised f32 CHW (`[3, h, w]`), for uploads.
pub fn normalise_chw(src: &[u8], w: usize, h: usize, out: &mut [f32]) {
    let lut = norm_lut();
    let n = w * h;
    for i in 0..n {
        for c in 0..3 {
            out[c * n + i] = lut[c][src[i * 3 + c] as usize];
        }
    }
}

/// Bilinear warp of an RGB8 image into a normalised f32 CHW `[3, d, d]` crop
/// (`out`): normalises first, taps outside the source read 0 (the mean colour).
/// Equals normalising `src` and running `ops::warp::warp_homography` with fill 0.
pub fn warp_normalised(src: &[u8], sw: usize, sh: usize, h: &M3, d: usize, lut: &[[f32; 256]; 3], out: &mut [f32]) {
    let n = d * d;
    for y in 0..d {
        for x in 0..d {
            let o = y * d + x;
            let Some((xs, ys)) = apply(h, x as f64, y as f64) else {
                for c in 0..3 {
                    out[c * n + o] = 0.0;
                }
                continue;
            };
            let (x0, y0) = (xs.floor(), ys.floor());
            let (lx, ly) = ((xs - x0) as f32, (ys - y0) as f32);
            let idx = |ix: f64, iy: f64| -> Option<usize> {
                (ix >= 0.0 && iy >= 0.0 && ix < sw as f64 && iy < sh as f64)
                    .then(|| (iy as usize * sw + ix as usize) * 3)
            };
            let taps = [idx(x0, y0), idx(x0 + 1.0, y0), idx(x0, y0 + 1.0), idx(x0 + 1.0, y0 + 1.0)];
            let wts = [(1.0 - lx) * (1.0 - ly), lx * (1.0 - ly), (1.0 - lx) * ly, lx * ly];
            for c in 0..3 {
                let mut acc = 0.0f32;
                for (t, wt) in taps.iter().zip(wts) {
                    if let Some(i) = t {
                        acc += wt * lut[c][src[i + c] as usize];
                    }
                }
                out[c * n + o] = acc;
            }
        }
    }
}

/// A normalised `[3, S, S]` image back to RGB in [0, 1] (clamped).
pub fn denormalise(x: &[f32]) -> Vec<f64> {
    let n = x.len() / 3;
    x.iter()
        .enumerate()
        .map(|(i, &v)| {
            let c = (i / n.max(1)).min(2);
            (v as f64 * STD[c] as f64 + MEAN[c] as f64).clamp(0.0, 1.0)
        })
        .collect()
}
