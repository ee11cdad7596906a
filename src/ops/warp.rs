//! Homography warp with bilinear sampling (`shaders/warp.wgsl`), forward only:
//! the crop resampler of SPEC section 3 (each crop pixel `x_c` reads the
//! original image at `x ~ K R_virt K_crop^-1 x_c`, i.e. `h = K R_virt K_crop^-1`).
//!
//! # Conventions
//! - Pixel `(x, y)` (column x, row y) has its centre at the integer
//!   coordinates `(x, y)` (PyTorch `align_corners = True`-style centres).
//!   Intrinsics written for the OpenCV convention (centre of the top-left pixel
//!   at (0, 0)) fit as they are.
//! - `h` is row-major 3x3 and maps destination homogeneous coordinates to
//!   source ones: `(u, v, w) = h (x_dst, y_dst, 1)`, source point `(u/w, v/w)`.
//! - Bilinear sampling; each of the four taps that falls outside the source
//!   image reads `fill` (so edges blend into `fill` over one pixel, as
//!   `grid_sample(padding_mode='zeros')` does with 0).
//! - `w <= 0` (the ray points behind the source camera) or a non-finite
//!   coordinate gives `fill`. Scale `h` so that `w > 0` for visible points
//!   (`K R K^-1` products do).

use bytemuck::{Pod, Zeroable};

use crate::ensure_shape;
use crate::gpu::{Gpu, Grid, Kernel, KernelSpec, Result, Tensor};
use crate::param_struct;
use crate::shaders::WARP;

use super::WG;

/// Mirrors `WarpParams` in `warp.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct WarpParams {
    pub b: u32,
    pub c: u32,
    pub h: u32,
    pub w: u32,
    pub oh: u32,
    pub ow: u32,
    pub fill: f32,
    pub _pad: u32,
}

pub fn param_structs() -> Vec<super::ParamStruct> {
    vec![param_struct!(WARP, WarpParams)]
}

/// Warps `src` through the per-sample homography `h` (destination -> source).
/// src: [B, C, H, W], h: [B, 3, 3] (row-major), dst: [B, C, OH, OW];
/// samples outside `src` read `fill`. To change `h` per step, write the
/// tensor (`gpu.write`); the kernel need not be re-planned.
pub fn warp_homography(gpu: &Gpu, src: &Tensor, h: &Tensor, dst: &Tensor, fill: f32) -> Result<Kernel> {
    let op = "warp_homography";
    ensure_shape!(src.shape.len() == 4, op, "'{}' has shape {:?}, expected [B, C, H, W]", src.name, src.shape);
    let (b, c, sh, sw) = (src.shape[0], src.shape[1], src.shape[2], src.shape[3]);
    ensure_shape!(h.shape == [b, 3, 3], op, "'{}' has shape {:?}, expected [{b}, 3, 3]", h.name, h.shape);
    ensure_shape!(
        dst.shape.len() == 4 && dst.shape[0] == b && dst.shape[1] == c,
        op,
        "'{}' has shape {:?}, expected [{b}, {c}, OH, OW] like '{}' {:?}",
        dst.name,
        dst.shape,
        src.name,
        src.shape
    );
    ensure_shape!(
        src.numel() <= i32::MAX as usize && dst.numel() <= u32::MAX as usize,
        op,
        "'{}' or '{}' is too large for 32-bit indices",
        src.name,
        dst.name
    );
    let (oh, ow) = (dst.shape[2], dst.shape[3]);
    gpu.kernel(KernelSpec {
        label: format!("warp_homography({})", dst.name),
        shader: &WARP,
        entry: "warp_homography",
        constants: vec![("WG", WG as f64)],
        params: WarpParams {
            b: b as u32,
            c: c as u32,
            h: sh as u32,
            w: sw as u32,
            oh: oh as u32,
            ow: ow as u32,
            fill,
            _pad: 0,
        },
        tensors: vec![src, h, dst],
        grid: Grid::Threads { n: (b * oh * ow) as u64, wg: WG },
    })
}

/// CPU reference (f64).
pub mod cpu {
    /// src: [b, c, h, w], hom: [b, 9] -> [b, c, oh, ow].
    #[allow(clippy::too_many_arguments)]
    pub fn warp_homography(
        src: &[f64],
        hom: &[f64],
        b: usize,
        c: usize,
        h: usize,
        w: usize,
        oh: usize,
        ow: usize,
        fill: f64,
    ) -> Vec<f64> {
        let mut out = vec![0.0; b * c * oh * ow];
        for s in 0..b {
            let m = &hom[9 * s..9 * s + 9];
            for oy in 0..oh {
                for ox in 0..ow {
                    let (fx, fy) = (ox as f64, oy as f64);
                    let u = m[0] * fx + m[1] * fy + m[2];
                    let v = m[3] * fx + m[4] * fy + m[5];
                    let ww = m[6] * fx + m[7] * fy + m[8];
                    let (xs, ys) = (u / ww, v / ww);
                    for ch in 0..c {
                        let o = ((s * c + ch) * oh + oy) * ow + ox;
                        if !(ww > 0.0 && xs.is_finite() && ys.is_finite()) {
                            out[o] = fill;
                            continue;
                        }
                        let base = (s * c + ch) * h * w;
                        let tap = |ix: f64, iy: f64| {
                            if ix < 0.0 || iy < 0.0 || ix >= w as f64 || iy >= h as f64 {
                                fill
                            } else {
                                src[base + iy as usize * w + ix as usize]
                            }
                        };
                        let (x0, y0) = (xs.floor(), ys.floor());
                        let (lx, ly) = (xs - x0, ys - y0);
                        let top = (1.0 - lx) * tap(x0, y0) + lx * tap(x0 + 1.0, y0);
                        let bot = (1.0 - lx) * tap(x0, y0 + 1.0) + lx * tap(x0 + 1.0, y0 + 1.0);
                        out[o] = (1.0 - ly) * top + ly * bot;
                    }
                }
            }
        }
        out
    }
}
