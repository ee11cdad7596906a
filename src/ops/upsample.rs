//! Bilinear upsampling by an integer factor (`shaders/upsample.wgsl`), with
//! exactly PyTorch's `F.interpolate(x, scale_factor=s, mode='bilinear',
//! align_corners=...)` semantics.
//!
//! Per axis (`in` input pixels, `out = s * in` output pixels), output index
//! `o` reads the source coordinate
//! - `align_corners = true`: `src = o * (in - 1) / (out - 1)` (0 when `out == 1`);
//! - `align_corners = false`: `src = max((o + 0.5) / s - 0.5, 0)`;
//!
//! then `i0 = floor(src)`, `i1 = min(i0 + 1, in - 1)`, `l1 = src - i0`,
//! `l0 = 1 - l1`, and `y = ly0 (lx0 x[i0y, i0x] + lx1 x[i0y, i1x]) + ly1 (..)`.
//!
//! The backward is a gather over the output pixels that touch each input
//! pixel (deterministic, no atomics), with the forward's exact weights;
//! it overwrites `d_x`.
//!
//! Kernels: every invocation handles 4 pixels of a row (vec4 stores when the
//! row length is a multiple of 4); scale 2 with `W % 4 == 0` has its own
//! kernels that read only vec4s (8 outputs / 4 inputs per invocation).

use bytemuck::{Pod, Zeroable};

use crate::ensure_shape;
use crate::gpu::{Gpu, Grid, Kernel, KernelSpec, Result, Tensor};
use crate::param_struct;
use crate::shaders::UPSAMPLE;

use super::WG;

/// Mirrors `UpParams` in `upsample.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct UpParams {
    /// N * C.
    pub planes: u32,
    pub h: u32,
    pub w: u32,
    pub oh: u32,
    pub ow: u32,
    pub _pad: [u32; 3],
    /// Source coordinate `max(a * o + b, 0)` per axis.
    pub ay: f32,
    pub by: f32,
    pub ax: f32,
    pub bx: f32,
}

pub fn param_structs() -> Vec<super::ParamStruct> {
    vec![param_struct!(UPSAMPLE, UpParams)]
}

/// Bilinear upsampling settings: integer `scale >= 1` and PyTorch's
/// `align_corners` flag.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct UpsampleCfg {
    pub scale: usize,
    pub align_corners: bool,
}

/// `(a, b)` of the axis map `src = max(a * o + b, 0)`, computed in f32 the
/// way PyTorch does (`area_pixel_compute_scale`).
pub fn axis_map(n_in: usize, n_out: usize, cfg: UpsampleCfg) -> (f32, f32) {
    if cfg.align_corners {
        let a = if n_out > 1 { (n_in as f32 - 1.0) / (n_out as f32 - 1.0) } else { 0.0 };
        (a, 0.0)
    } else {
        let a = (1.0 / cfg.scale as f64) as f32;
        (a, 0.5 * a - 0.5)
    }
}

fn up_params(op: &str, x: &Tensor, y: &Tensor, cfg: UpsampleCfg) -> Result<UpParams> {
    ensure_shape!(cfg.scale >= 1, op, "upsample scale must be >= 1, got {}", cfg.scale);
    ensure_shape!(x.shape.len() == 4, op, "'{}' has shape {:?}, expected [N, C, H, W]", x.name, x.shape);
    let (n, c, h, w) = (x.shape[0], x.shape[1], x.shape[2], x.shape[3]);
    let (oh, ow) = (h * cfg.scale, w * cfg.scale);
    ensure_shape!(
        y.shape == [n, c, oh, ow],
        op,
        "'{}' has shape {:?}, expected [{n}, {c}, {oh}, {ow}] ('{}' {:?} upsampled x{})",
        y.name,
        y.shape,
        x.name,
        x.shape,
        cfg.scale
    );
    ensure_shape!(h > 0 && w > 0, op, "'{}' {:?} is empty", x.name, x.shape);
    ensure_shape!(y.numel() <= u32::MAX as usize, op, "'{}' is too large for u32 indices", y.name);
    let (ay, by) = axis_map(h, oh, cfg);
    let (ax, bx) = axis_map(w, ow, cfg);
    Ok(UpParams {
        planes: (n * c) as u32,
        h: h as u32,
        w: w as u32,
        oh: oh as u32,
        ow: ow as u32,
        _pad: [0; 3],
        ay,
        by,
        ax,
        bx,
    })
}

/// Entry and invocation count of a kernel whose invocations each handle a
/// segment of 4 pixels of one of `rows` rows of `cols` pixels; the `_v4`
/// variant (vec4 stores) when `cols % 4 == 0`.
fn segmented(entry: &str, rows: u32, cols: u32) -> (String, usize) {
    let n = rows as usize * (cols as usize).div_ceil(4);
    if cols % 4 == 0 {
        (format!("{entry}_v4"), n)
    } else {
        (entry.to_string(), n)
    }
}

fn launch(gpu: &Gpu, entry: &str, params: UpParams, ts: &[&Tensor], n: usize) -> Result<Kernel> {
    gpu.kernel(KernelSpec {
        label: format!("{entry}({})", ts.last().map(|t| t.name.as_str()).unwrap_or("")),
        shader: &UPSAMPLE,
        entry,
        constants: vec![("WG", WG as f64)],
        params,
        tensors: ts.to_vec(),
        grid: Grid::Threads { n: n as u64, wg: WG },
    })
}

/// Bilinear upsampling forward. x: [N, C, H, W], y: [N, C, s*H, s*W].
pub fn upsample_bilinear_forward(gpu: &Gpu, x: &Tensor, y: &Tensor, cfg: UpsampleCfg) -> Result<Kernel> {
    let p = up_params("upsample_bilinear_forward", x, y, cfg)?;
    let (entry, n) = if cfg.scale == 2 && p.w % 4 == 0 {
        ("upsample2_forward".to_string(), (p.planes * p.oh) as usize * (p.w as usize / 4))
    } else {
        segmented("upsample_forward", p.planes * p.oh, p.ow)
    };
    launch(gpu, &entry, p, &[x, y], n)
}

/// Bilinear upsampling backward (gather; overwrites `d_x`).
/// d_y: [N, C, s*H, s*W], d_x: [N, C, H, W].
pub fn upsample_bilinear_backward(gpu: &Gpu, d_y: &Tensor, d_x: &Tensor, cfg: UpsampleCfg) -> Result<Kernel> {
    let p = up_params("upsample_bilinear_backward", d_x, d_y, cfg)?;
    let (entry, n) = if cfg.scale == 2 && p.w % 4 == 0 {
        ("upsample2_backward".to_string(), (p.planes * p.h) as usize * (p.w as usize / 4))
    } else {
        segmented("upsample_backward", p.planes * p.h, p.w)
    };
    launch(gpu, &entry, p, &[d_y, d_x], n)
}

/// CPU references (f64, with the coordinate map evaluated in f64).
pub mod cpu {
    use super::UpsampleCfg;

    /// `(i0, i1, l0, l1)` for every output index of one axis.
    pub fn axis_taps(n_in: usize, cfg: UpsampleCfg) -> Vec<(usize, usize, f64, f64)> {
        let n_out = n_in * cfg.scale;
        (0..n_out)
            .map(|o| {
                let src = if cfg.align_corners {
                    if n_out > 1 {
                        o as f64 * (n_in as f64 - 1.0) / (n_out as f64 - 1.0)
                    } else {
                        0.0
                    }
                } else {
                    ((o as f64 + 0.5) / cfg.scale as f64 - 0.5).max(0.0)
                };
                let i0 = (src.floor() as usize).min(n_in - 1);
                let i1 = (i0 + 1).min(n_in - 1);
                let l1 = src - i0 as f64;
                (i0, i1, 1.0 - l1, l1)
            })
            .collect()
    }

    /// x: [planes, h, w] -> [planes, s*h, s*w].
    pub fn forward(x: &[f64], planes: usize, h: usize, w: usize, cfg: UpsampleCfg) -> Vec<f64> {
        let (ty, tx) = (axis_taps(h, cfg), axis_taps(w, cfg));
        let mut y = Vec::with_capacity(planes * ty.len() * tx.len());
        for p in 0..planes {
            let xp = &x[p * h * w..(p + 1) * h * w];
            for &(y0, y1, ly0, ly1) in &ty {
                for &(x0, x1, lx0, lx1) in &tx {
                    let top = lx0 * xp[y0 * w + x0] + lx1 * xp[y0 * w + x1];
                    let bot = lx0 * xp[y1 * w + x0] + lx1 * xp[y1 * w + x1];
                    y.push(ly0 * top + ly1 * bot);
                }
            }
        }
        y
    }

    /// d_y: [planes, s*h, s*w] -> d_x: [planes, h, w] (scatter of the forward's weights).
    pub fn backward(d_y: &[f64], planes: usize, h: usize, w: usize, cfg: UpsampleCfg) -> Vec<f64> {
        let (ty, tx) = (axis_taps(h, cfg), axis_taps(w, cfg));
        let (oh, ow) = (ty.len(), tx.len());
        let mut dx = vec![0.0; planes * h * w];
        for p in 0..planes {
            let d = &mut dx[p * h * w..(p + 1) * h * w];
            for (oy, &(y0, y1, ly0, ly1)) in ty.iter().enumerate() {
                for (ox, &(x0, x1, lx0, lx1)) in tx.iter().enumerate() {
                    let g = d_y[p * oh * ow + oy * ow + ox];
                    d[y0 * w + x0] += ly0 * lx0 * g;
                    d[y0 * w + x1] += ly0 * lx1 * g;
                    d[y1 * w + x0] += ly1 * lx0 * g;
                    d[y1 * w + x1] += ly1 * lx1 * g;
                }
            }
        }
        dx
    }
}
