//! Element-wise ops (`shaders/elementwise.wgsl`).
//!
//! # Shapes
//! All tensors are flat views of `n` elements; shapes must match exactly
//! (element counts), except the channel ops ([`concat_channels`],
//! [`split_channels`]) and [`tile_spatial`], which document their shapes.
//!
//! # Gradients of the simple ops
//! - residual add `y = a + b`: the backward is the identity for both inputs,
//!   `d_a = d_b = d_y`; the layer above passes `d_y` on (no kernel), or plans
//!   [`copy`] when it needs separate buffers.
//! - two gradient branches reaching one tensor are summed with [`add`] into a
//!   third tensor, or accumulated in place with [`accumulate`] (`y += x`).
//! - dropout: [`dropout_forward`] / [`dropout_backward`], both seeded per step
//!   with [`set_dropout_seed`]; in inference dropout is the identity, so the
//!   caller plans no dropout kernel at all and feeds `x` on (or plans [`copy`]
//!   if a separate buffer is needed; a dropout with `p = 0` is also a copy).

use bytemuck::{Pod, Zeroable};

use crate::ensure_shape;
use crate::gpu::{Gpu, Grid, Kernel, KernelSpec, Result, Tensor};
use crate::param_struct;
use crate::shaders::ELEMENTWISE;

use super::WG;

/// Mirrors `EwParams` in `elementwise.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct EwParams {
    pub n: u32,
    pub _pad: [u32; 3],
}

/// Mirrors `ScaleParams` (scale, axpy).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct ScaleParams {
    pub n: u32,
    pub alpha: f32,
    pub _pad: [u32; 2],
}

/// Mirrors `DropoutParams`. Build it with [`DropoutCfg::params`].
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct DropoutParams {
    pub n: u32,
    pub seed: u32,
    /// keep element `i` iff `(hash(seed, i) >> 8) >= threshold`; `ceil(p * 2^24)`.
    pub threshold: u32,
    /// `1 / (1 - p)` (0 when `p = 1`).
    pub scale: f32,
}

/// Mirrors `ConcatParams` (concat_channels, split_channels).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct ConcatParams {
    /// `N * (c1 + c2) * hw`.
    pub n: u32,
    pub c1: u32,
    pub c2: u32,
    pub hw: u32,
}

/// Mirrors `TileParams` (tile_spatial and its backward).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct TileParams {
    /// Number of invocations (outputs of the kernel).
    pub n: u32,
    pub hw: u32,
    pub _pad: [u32; 2],
}

pub fn param_structs() -> Vec<super::ParamStruct> {
    vec![
        param_struct!(ELEMENTWISE, EwParams),
        param_struct!(ELEMENTWISE, ScaleParams),
        param_struct!(ELEMENTWISE, DropoutParams),
        param_struct!(ELEMENTWISE, ConcatParams),
        param_struct!(ELEMENTWISE, TileParams),
    ]
}

fn same_len(op: &str, ts: &[&Tensor]) -> Result<u32> {
    let n = ts[0].numel();
    for t in ts {
        ensure_shape!(
            t.numel() == n,
            op,
            "'{}' has {:?}, expected {} elements like '{}'",
            t.name,
            t.shape,
            n,
            ts[0].name
        );
    }
    Ok(n as u32)
}

fn n_u32(op: &str, name: &str, n: usize) -> Result<u32> {
    ensure_shape!(n <= u32::MAX as usize, op, "'{}' has {} elements, more than a u32 index allows", name, n);
    Ok(n as u32)
}

/// Floats per invocation of the `_v4` entry points (`VPI` vec4s).
const V4_FLOATS: u64 = 16;

/// Plans `entry` over `n` elements; with `vec4` (every element count, or the
/// channel run, a multiple of 4) the `{entry}_v4` variant, each invocation
/// handling 16 consecutive floats as vec4s.
fn launch<P: Pod>(gpu: &Gpu, entry: &str, params: P, ts: &[&Tensor], n: u32, vec4: bool) -> Result<Kernel> {
    let (entry, threads) =
        if vec4 { (format!("{entry}_v4"), (n as u64).div_ceil(V4_FLOATS)) } else { (entry.to_string(), n as u64) };
    gpu.kernel(KernelSpec {
        label: format!("{entry}({})", ts.last().map(|t| t.name.as_str()).unwrap_or("")),
        shader: &ELEMENTWISE,
        entry: &entry,
        constants: vec![("WG", WG as f64)],
        params,
        tensors: ts.to_vec(),
        grid: Grid::Threads { n: threads, wg: WG },
    })
}

/// Same-length element-wise op with a vec4 fast path when `n % 4 == 0`.
fn ew_fast(gpu: &Gpu, entry: &str, ts: &[&Tensor]) -> Result<Kernel> {
    let n = same_len(entry, ts)?;
    launch(gpu, entry, EwParams { n, _pad: [0; 3] }, ts, n, n % 4 == 0)
}

/// `y = max(x, 0)`; `y` must not be `x` (a buffer cannot be bound both
/// read-only and read-write in one dispatch). x, y: same element count.
pub fn relu_forward(gpu: &Gpu, x: &Tensor, y: &Tensor) -> Result<Kernel> {
    ew_fast(gpu, "relu_forward", &[x, y])
}

/// `d_x = d_y * (y > 0)` from the forward output `y`; overwrites `d_x`.
pub fn relu_backward(gpu: &Gpu, y: &Tensor, d_y: &Tensor, d_x: &Tensor) -> Result<Kernel> {
    ew_fast(gpu, "relu_backward", &[y, d_y, d_x])
}

/// `y = min(max(x, 0), 6)` (MobileNetV2's activation); `y` must not be `x`.
pub fn relu6_forward(gpu: &Gpu, x: &Tensor, y: &Tensor) -> Result<Kernel> {
    ew_fast(gpu, "relu6_forward", &[x, y])
}

/// `d_x = d_y * (0 < y < 6)` from the forward output `y`; overwrites `d_x`.
pub fn relu6_backward(gpu: &Gpu, y: &Tensor, d_y: &Tensor, d_x: &Tensor) -> Result<Kernel> {
    ew_fast(gpu, "relu6_backward", &[y, d_y, d_x])
}

/// `y = sigmoid(x) = 1 / (1 + exp(-x))`. x, y: any shape, same element count.
pub fn sigmoid_forward(gpu: &Gpu, x: &Tensor, y: &Tensor) -> Result<Kernel> {
    ew_fast(gpu, "sigmoid_forward", &[x, y])
}

/// `d_x = d_y * y * (1 - y)` from the forward output `y`; overwrites `d_x`.
/// y, d_y, d_x: same element count.
pub fn sigmoid_backward(gpu: &Gpu, y: &Tensor, d_y: &Tensor, d_x: &Tensor) -> Result<Kernel> {
    ew_fast(gpu, "sigmoid_backward", &[y, d_y, d_x])
}

/// `y = x` (a kernel copy; a plan may also use `Step::Copy`). x, y: same element count.
pub fn copy(gpu: &Gpu, x: &Tensor, y: &Tensor) -> Result<Kernel> {
    ew_fast(gpu, "copy", &[x, y])
}

/// Residual add `y = a + b`. a, b, y: same element count. Its backward is the
/// identity for both inputs (`d_a = d_b = d_y`, see the module docs).
pub fn add(gpu: &Gpu, a: &Tensor, b: &Tensor, y: &Tensor) -> Result<Kernel> {
    ew_fast(gpu, "add", &[a, b, y])
}

/// `y = alpha * x`. x, y: same element count.
pub fn scale(gpu: &Gpu, x: &Tensor, y: &Tensor, alpha: f32) -> Result<Kernel> {
    let n = same_len("scale", &[x, y])?;
    launch(gpu, "scale", ScaleParams { n, alpha, _pad: [0; 2] }, &[x, y], n, n % 4 == 0)
}

/// `y += alpha * x` in place on `y` (one fused multiply-add per element).
/// x, y: same element count, different buffers.
pub fn axpy(gpu: &Gpu, x: &Tensor, y: &Tensor, alpha: f32) -> Result<Kernel> {
    let n = same_len("axpy", &[x, y])?;
    launch(gpu, "axpy", ScaleParams { n, alpha, _pad: [0; 2] }, &[x, y], n, n % 4 == 0)
}

/// `y += x` in place on `y`: sums a second gradient branch into the first.
/// (The one accumulating kernel; bit-identical to `axpy` with alpha 1.)
pub fn accumulate(gpu: &Gpu, x: &Tensor, y: &Tensor) -> Result<Kernel> {
    axpy(gpu, x, y, 1.0)
}

/// Dropout settings: each element is dropped with probability `p`, kept ones
/// are scaled by `1 / (1 - p)` (PyTorch's inverted dropout).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DropoutCfg {
    pub p: f32,
}

impl DropoutCfg {
    /// The kernel parameters for a tensor of `n` elements and a step's seed.
    pub fn params(&self, n: usize, seed: u32) -> DropoutParams {
        let p = self.p.clamp(0.0, 1.0) as f64;
        let threshold = (p * (1u64 << 24) as f64).ceil() as u32;
        let scale = if p >= 1.0 { 0.0 } else { (1.0 / (1.0 - p)) as f32 };
        DropoutParams { n: n as u32, seed, threshold, scale }
    }
}

fn dropout(gpu: &Gpu, op: &str, x: &Tensor, y: &Tensor, cfg: DropoutCfg, seed: u32) -> Result<Kernel> {
    let n = same_len(op, &[x, y])?;
    ensure_shape!(cfg.p >= 0.0 && cfg.p <= 1.0, op, "dropout p = {} is outside [0, 1]", cfg.p);
    launch(gpu, "dropout_apply", cfg.params(n as usize, seed), &[x, y], n, n % 4 == 0)
}

/// Training-mode dropout: `y[i] = keep(seed, i) ? x[i] / (1 - p) : 0`, where
/// `keep(seed, i) = (hash(seed, i) >> 8) >= ceil(p * 2^24)`, `hash` =
/// `lowbias32(lowbias32(i) ^ lowbias32(seed + 0x9E3779B9))` (see [`cpu::dropout_keep`]).
/// x, y: same element count. Set each step's seed with [`set_dropout_seed`]
/// (on this kernel and on its backward, with the same seed); layers sharing a
/// step must use different seeds. Inference: plan no dropout (identity).
pub fn dropout_forward(gpu: &Gpu, x: &Tensor, y: &Tensor, cfg: DropoutCfg, seed: u32) -> Result<Kernel> {
    dropout(gpu, "dropout_forward", x, y, cfg, seed)
}

/// Dropout backward: `d_x[i] = keep(seed, i) ? d_y[i] / (1 - p) : 0`, the mask
/// recomputed from the forward's seed (nothing stored); overwrites `d_x`.
/// d_y, d_x: same element count.
pub fn dropout_backward(gpu: &Gpu, d_y: &Tensor, d_x: &Tensor, cfg: DropoutCfg, seed: u32) -> Result<Kernel> {
    dropout(gpu, "dropout_backward", d_y, d_x, cfg, seed)
}

/// Rewrites the seed of a planned dropout kernel (forward or backward) for the
/// next submit. `n` is the element count it was planned with.
pub fn set_dropout_seed(gpu: &Gpu, k: &Kernel, n: usize, cfg: DropoutCfg, seed: u32) {
    k.set_params(gpu, &cfg.params(n, seed));
}

fn channel_dims(op: &str, t: &Tensor) -> Result<(usize, usize, usize)> {
    ensure_shape!(t.shape.len() >= 2, op, "'{}' has shape {:?}, expected [N, C, ...]", t.name, t.shape);
    Ok((t.shape[0], t.shape[1], t.shape[2..].iter().product()))
}

fn concat_params(op: &str, a: &Tensor, b: &Tensor, y: &Tensor) -> Result<ConcatParams> {
    let (na, c1, hwa) = channel_dims(op, a)?;
    let (nb, c2, hwb) = channel_dims(op, b)?;
    let (ny, cy, hwy) = channel_dims(op, y)?;
    ensure_shape!(
        na == nb && a.shape[2..] == b.shape[2..],
        op,
        "'{}' {:?} and '{}' {:?} must agree in all but the channel dimension",
        a.name,
        a.shape,
        b.name,
        b.shape
    );
    ensure_shape!(
        ny == na && cy == c1 + c2 && y.shape[2..] == a.shape[2..],
        op,
        "'{}' has shape {:?}, expected [{}, {}, {:?}] ('{}' channels + '{}' channels)",
        y.name,
        y.shape,
        na,
        c1 + c2,
        &a.shape[2..],
        a.name,
        b.name
    );
    let _ = (hwb, hwy);
    let n = n_u32(op, &y.name, y.numel())?;
    Ok(ConcatParams { n, c1: c1 as u32, c2: c2 as u32, hw: hwa as u32 })
}

/// Channel concatenation `y = cat([a, b], dim 1)`.
/// a: [N, C1, ...], b: [N, C2, ...], y: [N, C1 + C2, ...] (trailing dims equal,
/// e.g. H, W).
pub fn concat_channels(gpu: &Gpu, a: &Tensor, b: &Tensor, y: &Tensor) -> Result<Kernel> {
    let p = concat_params("concat_channels", a, b, y)?;
    launch(gpu, "concat_channels", p, &[a, b, y], p.n, p.hw % 4 == 0)
}

/// The backward of [`concat_channels`]: `d_a = d_y[:, :C1]`, `d_b = d_y[:, C1:]`;
/// overwrites both. d_y: [N, C1 + C2, ...], d_a: [N, C1, ...], d_b: [N, C2, ...].
pub fn split_channels(gpu: &Gpu, d_y: &Tensor, d_a: &Tensor, d_b: &Tensor) -> Result<Kernel> {
    let p = concat_params("split_channels", d_a, d_b, d_y)?;
    launch(gpu, "split_channels", p, &[d_y, d_a, d_b], p.n, p.hw % 4 == 0)
}

fn tile_dims(op: &str, v: &Tensor, y: &Tensor) -> Result<(usize, usize)> {
    ensure_shape!(v.shape.len() == 2, op, "'{}' has shape {:?}, expected [N, A]", v.name, v.shape);
    ensure_shape!(
        y.shape.len() == 4 && y.shape[0] == v.shape[0] && y.shape[1] == v.shape[1],
        op,
        "'{}' has shape {:?}, expected [{}, {}, H, W] like '{}'",
        y.name,
        y.shape,
        v.shape[0],
        v.shape[1],
        v.name
    );
    Ok((v.numel(), y.shape[2] * y.shape[3]))
}

/// Tiles a vector over a spatial map: `y[n, a, h, w] = v[n, a]`.
/// v: [N, A], y: [N, A, H, W].
pub fn tile_spatial(gpu: &Gpu, v: &Tensor, y: &Tensor) -> Result<Kernel> {
    let (_, hw) = tile_dims("tile_spatial", v, y)?;
    let n = n_u32("tile_spatial", &y.name, y.numel())?;
    launch(gpu, "tile_spatial", TileParams { n, hw: hw as u32, _pad: [0; 2] }, &[v, y], n, hw % 4 == 0)
}

/// The backward of [`tile_spatial`]: `d_v[n, a] = sum_{h, w} d_y[n, a, h, w]`,
/// summed in row-major order; overwrites `d_v`. d_y: [N, A, H, W], d_v: [N, A].
pub fn tile_spatial_backward(gpu: &Gpu, d_y: &Tensor, d_v: &Tensor) -> Result<Kernel> {
    let (nv, hw) = tile_dims("tile_spatial_backward", d_v, d_y)?;
    let n = n_u32("tile_spatial_backward", &d_v.name, nv)?;
    launch(gpu, "tile_spatial_backward", TileParams { n, hw: hw as u32, _pad: [0; 2] }, &[d_y, d_v], n, false)
}

/// CPU references (f64).
pub mod cpu {
    pub fn relu_forward(x: &[f64]) -> Vec<f64> {
        x.iter().map(|v| v.max(0.0)).collect()
    }
    pub fn relu_backward(y: &[f64], d_y: &[f64]) -> Vec<f64> {
        y.iter().zip(d_y).map(|(y, d)| if *y > 0.0 { *d } else { 0.0 }).collect()
    }

    pub fn relu6_forward(x: &[f64]) -> Vec<f64> {
        x.iter().map(|&v| v.clamp(0.0, 6.0)).collect()
    }
    pub fn relu6_backward(y: &[f64], d_y: &[f64]) -> Vec<f64> {
        y.iter().zip(d_y).map(|(&y, &d)| if y > 0.0 && y < 6.0 { d } else { 0.0 }).collect()
    }
    pub fn sigmoid_forward(x: &[f64]) -> Vec<f64> {
        x.iter().map(|v| 1.0 / (1.0 + (-v).exp())).collect()
    }
    pub fn sigmoid_backward(y: &[f64], d_y: &[f64]) -> Vec<f64> {
        y.iter().zip(d_y).map(|(y, d)| d * y * (1.0 - y)).collect()
    }
    pub fn add(a: &[f64], b: &[f64]) -> Vec<f64> {
        a.iter().zip(b).map(|(a, b)| a + b).collect()
    }
    pub fn scale(x: &[f64], alpha: f64) -> Vec<f64> {
        x.iter().map(|v| alpha * v).collect()
    }
    /// Returns `y + alpha * x`.
    pub fn axpy(x: &[f64], y: &[f64], alpha: f64) -> Vec<f64> {
        x.iter().zip(y).map(|(x, y)| y + alpha * x).collect()
    }

    /// The 32-bit integer hash of the dropout mask (Chris Wellons' lowbias32).
    pub fn lowbias32(v: u32) -> u32 {
        let mut h = v;
        h ^= h >> 16;
        h = h.wrapping_mul(0x7feb_352d);
        h ^= h >> 15;
        h = h.wrapping_mul(0x846c_a68b);
        h ^= h >> 16;
        h
    }

    /// Whether dropout keeps element `i` for `seed` (the GPU's exact rule).
    pub fn dropout_keep(seed: u32, i: u32, threshold: u32) -> bool {
        let k = lowbias32(seed.wrapping_add(0x9E37_79B9));
        (lowbias32(lowbias32(i) ^ k) >> 8) >= threshold
    }

    /// Dropout (forward, or backward applied to `d_y`) with the GPU's mask.
    pub fn dropout(x: &[f64], cfg: super::DropoutCfg, seed: u32) -> Vec<f64> {
        let prm = cfg.params(x.len(), seed);
        x.iter()
            .enumerate()
            .map(|(i, v)| if dropout_keep(seed, i as u32, prm.threshold) { v * prm.scale as f64 } else { 0.0 })
            .collect()
    }

    /// a: [n, c1, hw], b: [n, c2, hw] flat -> [n, c1 + c2, hw].
    pub fn concat_channels(a: &[f64], b: &[f64], n: usize, c1: usize, c2: usize, hw: usize) -> Vec<f64> {
        let mut y = Vec::with_capacity(n * (c1 + c2) * hw);
        for i in 0..n {
            y.extend_from_slice(&a[i * c1 * hw..(i + 1) * c1 * hw]);
            y.extend_from_slice(&b[i * c2 * hw..(i + 1) * c2 * hw]);
        }
        y
    }
    /// d_y: [n, c1 + c2, hw] -> (d_a, d_b).
    pub fn split_channels(d_y: &[f64], n: usize, c1: usize, c2: usize, hw: usize) -> (Vec<f64>, Vec<f64>) {
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for i in 0..n {
            let base = i * (c1 + c2) * hw;
            a.extend_from_slice(&d_y[base..base + c1 * hw]);
            b.extend_from_slice(&d_y[base + c1 * hw..base + (c1 + c2) * hw]);
        }
        (a, b)
    }
    /// v: [rows] -> [rows, hw].
    pub fn tile_spatial(v: &[f64], hw: usize) -> Vec<f64> {
        v.iter().flat_map(|&x| std::iter::repeat(x).take(hw)).collect()
    }
    /// d_y: [rows, hw] -> [rows].
    pub fn tile_spatial_backward(d_y: &[f64], hw: usize) -> Vec<f64> {
        d_y.chunks(hw.max(1)).map(|c| c.iter().sum()).collect()
    }
}
