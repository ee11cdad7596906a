//! Pooling (`shaders/pool.wgsl`): 2-D max pooling with argmax, and global
//! average pooling.
//!
//! # Max pooling
//! PyTorch's `MaxPool2d(kernel, stride, pad)` with `ceil_mode = False`,
//! dilation 1: `OH = (H + 2 pad - kernel) / stride + 1` (floor), same for W.
//! Padding counts as -inf (padded positions are never chosen). The window is
//! scanned in row-major order and the first maximum wins (ties go to the
//! earliest pixel, as in PyTorch; a NaN is taken as the maximum).
//!
//! `argmax[n, c, oy, ox]` (u32) is the flat index `iy * W + ix` of the chosen
//! pixel **within its input plane** `x[n, c]` (PyTorch's `return_indices`
//! convention).
//!
//! The backward is a deterministic gather: each input pixel sums, in
//! ascending `(oy, ox)` order, `d_y` of every window covering it whose argmax
//! is that pixel. No atomics; overwrites `d_x`.
//!
//! Kernels: each invocation handles 4 pixels of a row (vec4 stores when the
//! row length is a multiple of 4); 2x2 / stride 2 and 3x3 / stride 2 / pad 1
//! with `W % 8 == 0` have their own vec4-only kernels.

use bytemuck::{Pod, Zeroable};

use crate::ensure_shape;
use crate::gpu::{Gpu, Grid, Kernel, KernelSpec, Result, Tensor};
use crate::param_struct;
use crate::shaders::POOL;

use super::WG;

/// Mirrors `PoolParams` in `pool.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct PoolParams {
    /// N * C.
    pub planes: u32,
    pub h: u32,
    pub w: u32,
    pub oh: u32,
    pub ow: u32,
    pub k: u32,
    pub s: u32,
    pub pad: u32,
}

/// Mirrors `GapParams` in `pool.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct GapParams {
    /// N * C.
    pub planes: u32,
    /// H * W.
    pub hw: u32,
    pub _pad: [u32; 2],
}

pub fn param_structs() -> Vec<super::ParamStruct> {
    vec![param_struct!(POOL, PoolParams), param_struct!(POOL, GapParams)]
}

/// Max-pooling window: square `kernel` x `kernel`, `stride`, and `pad`
/// pixels of -inf padding on every side (`pad <= kernel / 2`, as PyTorch requires). `2x2 / 2 / 0` is the UNet's pool,
/// `3x3 / 2 / 1` ResNet's stem pool.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MaxPoolCfg {
    pub kernel: usize,
    pub stride: usize,
    pub pad: usize,
}

impl MaxPoolCfg {
    /// 2x2 window, stride 2, no padding.
    pub const K2S2: MaxPoolCfg = MaxPoolCfg { kernel: 2, stride: 2, pad: 0 };
    /// 3x3 window, stride 2, padding 1 (ResNet).
    pub const K3S2P1: MaxPoolCfg = MaxPoolCfg { kernel: 3, stride: 2, pad: 1 };

    /// Output size `(OH, OW)` for an `H x W` input, or `None` when the
    /// window does not fit (`H + 2 pad < kernel`).
    pub fn out_size(&self, h: usize, w: usize) -> Option<(usize, usize)> {
        let f = |n: usize| {
            let padded = n + 2 * self.pad;
            (padded >= self.kernel && self.stride > 0).then(|| (padded - self.kernel) / self.stride + 1)
        };
        Some((f(h)?, f(w)?))
    }
}

fn pool_params(op: &str, x: &Tensor, y: &Tensor, cfg: MaxPoolCfg) -> Result<PoolParams> {
    ensure_shape!(x.shape.len() == 4, op, "'{}' has shape {:?}, expected [N, C, H, W]", x.name, x.shape);
    ensure_shape!(
        cfg.kernel >= 1 && cfg.stride >= 1 && 2 * cfg.pad <= cfg.kernel,
        op,
        "invalid max-pool config {:?}: need kernel >= 1, stride >= 1, pad <= kernel / 2",
        cfg
    );
    let (n, c, h, w) = (x.shape[0], x.shape[1], x.shape[2], x.shape[3]);
    let Some((oh, ow)) = cfg.out_size(h, w) else {
        return Err(crate::gpu::GpuError::Shape {
            op: op.into(),
            message: format!("'{}' {:?} is smaller than the {:?} window", x.name, x.shape, cfg),
        });
    };
    ensure_shape!(
        y.shape == [n, c, oh, ow],
        op,
        "'{}' has shape {:?}, expected [{n}, {c}, {oh}, {ow}] for '{}' {:?} and {:?}",
        y.name,
        y.shape,
        x.name,
        x.shape,
        cfg
    );
    ensure_shape!(x.numel() <= u32::MAX as usize, op, "'{}' is too large for u32 indices", x.name);
    Ok(PoolParams {
        planes: (n * c) as u32,
        h: h as u32,
        w: w as u32,
        oh: oh as u32,
        ow: ow as u32,
        k: cfg.kernel as u32,
        s: cfg.stride as u32,
        pad: cfg.pad as u32,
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

fn launch<P: Pod>(gpu: &Gpu, entry: &str, params: P, ts: &[&Tensor], n: usize) -> Result<Kernel> {
    gpu.kernel(KernelSpec {
        label: format!("{entry}({})", ts.last().map(|t| t.name.as_str()).unwrap_or("")),
        shader: &POOL,
        entry,
        constants: vec![("WG", WG as f64)],
        params,
        tensors: ts.to_vec(),
        grid: Grid::Threads { n: n as u64, wg: WG },
    })
}

/// Max pooling forward.
/// x: [N, C, H, W], y: [N, C, OH, OW], argmax: u32 [N, C, OH, OW] (index
/// `iy * W + ix` within the input plane; see the module docs).
pub fn maxpool2d_forward(gpu: &Gpu, x: &Tensor, y: &Tensor, argmax: &Tensor, cfg: MaxPoolCfg) -> Result<Kernel> {
    let op = "maxpool2d_forward";
    let p = pool_params(op, x, y, cfg)?;
    ensure_shape!(
        argmax.shape == y.shape,
        op,
        "'{}' has shape {:?}, expected {:?} like '{}'",
        argmax.name,
        argmax.shape,
        y.shape,
        y.name
    );
    let (entry, n) = if cfg == MaxPoolCfg::K2S2 && p.w % 8 == 0 {
        ("maxpool2_forward".to_string(), (p.planes * p.oh * p.ow / 4) as usize)
    } else if cfg == MaxPoolCfg::K3S2P1 && p.w % 8 == 0 {
        ("maxpool3_forward".to_string(), (p.planes * p.oh * p.ow / 4) as usize)
    } else {
        segmented("maxpool_forward", p.planes * p.oh, p.ow)
    };
    launch(gpu, &entry, p, &[x, y, argmax], n)
}

/// Max pooling backward (gather; overwrites `d_x`).
/// d_y: [N, C, OH, OW], argmax: u32 [N, C, OH, OW] from the forward,
/// d_x: [N, C, H, W]; `cfg` as in the forward.
pub fn maxpool2d_backward(gpu: &Gpu, d_y: &Tensor, argmax: &Tensor, d_x: &Tensor, cfg: MaxPoolCfg) -> Result<Kernel> {
    let op = "maxpool2d_backward";
    let p = pool_params(op, d_x, d_y, cfg)?;
    ensure_shape!(
        argmax.shape == d_y.shape,
        op,
        "'{}' has shape {:?}, expected {:?} like '{}'",
        argmax.name,
        argmax.shape,
        d_y.shape,
        d_y.name
    );
    let (entry, n) = if cfg == MaxPoolCfg::K2S2 && p.w % 8 == 0 {
        ("maxpool2_backward".to_string(), (p.planes * p.h * p.w / 8) as usize)
    } else if cfg == MaxPoolCfg::K3S2P1 && p.w % 8 == 0 {
        ("maxpool3_backward".to_string(), (p.planes * p.h * p.w / 8) as usize)
    } else {
        segmented("maxpool_backward", p.planes * p.h, p.w)
    };
    launch(gpu, &entry, p, &[d_y, argmax, d_x], n)
}

fn gap_params(op: &str, x: &Tensor, y: &Tensor) -> Result<GapParams> {
    ensure_shape!(x.shape.len() == 4, op, "'{}' has shape {:?}, expected [N, C, H, W]", x.name, x.shape);
    ensure_shape!(
        y.shape == x.shape[..2],
        op,
        "'{}' has shape {:?}, expected [{}, {}] for '{}' {:?}",
        y.name,
        y.shape,
        x.shape[0],
        x.shape[1],
        x.name,
        x.shape
    );
    ensure_shape!(x.shape[2] * x.shape[3] > 0, op, "'{}' {:?} has an empty plane", x.name, x.shape);
    ensure_shape!(x.numel() <= u32::MAX as usize, op, "'{}' is too large for u32 indices", x.name);
    Ok(GapParams { planes: y.numel() as u32, hw: (x.shape[2] * x.shape[3]) as u32, _pad: [0; 2] })
}

/// Global average pooling: `y[n, c] = mean_{h, w} x[n, c, h, w]` (summed in
/// row-major order, then divided by H*W). x: [N, C, H, W], y: [N, C].
pub fn global_avg_pool_forward(gpu: &Gpu, x: &Tensor, y: &Tensor) -> Result<Kernel> {
    let p = gap_params("global_avg_pool_forward", x, y)?;
    launch(gpu, "gap_forward", p, &[x, y], y.numel())
}

/// Global average pooling backward: `d_x[n, c, h, w] = d_y[n, c] / (H*W)`;
/// overwrites `d_x`. d_y: [N, C], d_x: [N, C, H, W].
pub fn global_avg_pool_backward(gpu: &Gpu, d_y: &Tensor, d_x: &Tensor) -> Result<Kernel> {
    let p = gap_params("global_avg_pool_backward", d_x, d_y)?;
    if p.hw % 4 == 0 {
        launch(gpu, "gap_backward_v4", p, &[d_y, d_x], d_x.numel().div_ceil(16))
    } else {
        launch(gpu, "gap_backward", p, &[d_y, d_x], d_x.numel())
    }
}

/// CPU references (f64). Planes are `[n*c][h][w]` flat.
pub mod cpu {
    use super::MaxPoolCfg;

    /// Returns `(y, argmax)` for `planes` planes of `h x w`.
    pub fn maxpool2d_forward(x: &[f64], planes: usize, h: usize, w: usize, cfg: MaxPoolCfg) -> (Vec<f64>, Vec<u32>) {
        let (oh, ow) = cfg.out_size(h, w).expect("window fits");
        let (k, s, pad) = (cfg.kernel as isize, cfg.stride as isize, cfg.pad as isize);
        let mut y = vec![0.0; planes * oh * ow];
        let mut arg = vec![0u32; planes * oh * ow];
        for p in 0..planes {
            let xp = &x[p * h * w..(p + 1) * h * w];
            for oy in 0..oh {
                for ox in 0..ow {
                    let mut best = f64::NEG_INFINITY;
                    let mut bi: Option<usize> = None;
                    for ky in 0..k {
                        for kx in 0..k {
                            let iy = oy as isize * s - pad + ky;
                            let ix = ox as isize * s - pad + kx;
                            if iy < 0 || ix < 0 || iy >= h as isize || ix >= w as isize {
                                continue;
                            }
                            let j = iy as usize * w + ix as usize;
                            if bi.is_none() || xp[j] > best || xp[j].is_nan() {
                                best = xp[j];
                                bi = Some(j);
                            }
                        }
                    }
                    let o = p * oh * ow + oy * ow + ox;
                    y[o] = best;
                    arg[o] = bi.expect("window has an in-image pixel") as u32;
                }
            }
        }
        (y, arg)
    }

    /// Scatters `d_y` to the argmax pixels (summing in output order).
    pub fn maxpool2d_backward(
        d_y: &[f64],
        argmax: &[u32],
        planes: usize,
        h: usize,
        w: usize,
        cfg: MaxPoolCfg,
    ) -> Vec<f64> {
        let (oh, ow) = cfg.out_size(h, w).expect("window fits");
        let mut dx = vec![0.0; planes * h * w];
        for p in 0..planes {
            for o in 0..oh * ow {
                dx[p * h * w + argmax[p * oh * ow + o] as usize] += d_y[p * oh * ow + o];
            }
        }
        dx
    }

    pub fn global_avg_pool_forward(x: &[f64], hw: usize) -> Vec<f64> {
        x.chunks(hw).map(|c| c.iter().sum::<f64>() / hw as f64).collect()
    }

    pub fn global_avg_pool_backward(d_y: &[f64], hw: usize) -> Vec<f64> {
        d_y.iter().flat_map(|&d| std::iter::repeat(d / hw as f64).take(hw)).collect()
    }
}
