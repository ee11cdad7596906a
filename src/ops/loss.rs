//! Losses and reductions (`shaders/loss.wgsl`).
//!
//! # Shapes
//! `pred`, `target`, `d_pred`: any shape with the same number of elements
//! `n`; `loss`, `out`: `[1]`.
//!
//! Each loss plan writes `loss[0] = weight * mean(...)` and the gradient of
//! that value into `d_pred` in one pass (stage 1 also writes the gradient),
//! then sums the per-part partials in a fixed order (stage 2). `*_acc`
//! variants add the gradient into `d_pred` instead of overwriting it.

use bytemuck::{Pod, Zeroable};

use crate::ensure_shape;
use crate::gpu::{Gpu, Grid, KernelSpec, Plan, Result, Tensor};
use crate::param_struct;
use crate::shaders::LOSS;

use super::WG;

/// Mirrors `LossParams` in `loss.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct LossParams {
    pub n: u32,
    pub parts: u32,
    pub mode: u32,
    pub accumulate: u32,
    pub grad_scale: f32,
    pub _pad: [u32; 3],
}

/// Mirrors `ReduceParams` in `loss.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct ReduceParams {
    pub n: u32,
    pub parts: u32,
    pub scale: f32,
    pub _pad: u32,
}

pub fn param_structs() -> Vec<super::ParamStruct> {
    vec![param_struct!(LOSS, LossParams), param_struct!(LOSS, ReduceParams)]
}

/// Number of first-stage partial sums for `n` elements (depends on `n` only).
pub fn parts_for(n: usize) -> usize {
    n.div_ceil(64).clamp(1, 8192)
}

fn scalar_out(op: &str, t: &Tensor) -> Result<()> {
    ensure_shape!(t.numel() == 1, op, "'{}' has shape {:?}, expected [1]", t.name, t.shape);
    Ok(())
}

fn final_stage(
    gpu: &Gpu,
    op: &str,
    part: &Tensor,
    out: &Tensor,
    n: usize,
    parts: usize,
    scale: f64,
) -> Result<crate::gpu::Kernel> {
    gpu.kernel(KernelSpec {
        label: format!("{op}.final({})", out.name),
        shader: &LOSS,
        entry: "reduce_final",
        constants: vec![],
        params: ReduceParams { n: n as u32, parts: parts as u32, scale: scale as f32, _pad: 0 },
        tensors: vec![part, out],
        grid: Grid::Workgroups([1, 1, 1]),
    })
}

#[allow(clippy::too_many_arguments)]
fn loss(
    gpu: &Gpu,
    op: &str,
    mode: u32,
    accumulate: bool,
    pred: &Tensor,
    target: &Tensor,
    loss: &Tensor,
    d_pred: &Tensor,
    weight: f32,
) -> Result<Plan> {
    let n = pred.numel();
    ensure_shape!(n > 0, op, "'{}' is empty", pred.name);
    ensure_shape!(n <= u32::MAX as usize / 2, op, "'{}' is too large", pred.name);
    for t in [target, d_pred] {
        ensure_shape!(
            t.numel() == n,
            op,
            "'{}' has shape {:?}, expected {} elements like '{}' {:?}",
            t.name,
            t.shape,
            n,
            pred.name,
            pred.shape
        );
    }
    scalar_out(op, loss)?;
    let parts = parts_for(n);
    let part = gpu.tensor(&format!("{op}.partials({})", loss.name), &[parts])?;
    let w = weight as f64;
    let grad_scale = if mode == 0 { w / n as f64 } else { 2.0 * w / n as f64 };
    let mut plan = Plan::new();
    plan.push(gpu.kernel(KernelSpec {
        label: format!("{op}({})", pred.name),
        shader: &LOSS,
        entry: "loss_partial",
        constants: vec![("WG", WG as f64)],
        params: LossParams {
            n: n as u32,
            parts: parts as u32,
            mode,
            accumulate: accumulate as u32,
            grad_scale: grad_scale as f32,
            _pad: [0; 3],
        },
        tensors: vec![pred, target, d_pred, &part],
        grid: Grid::Threads { n: parts as u64, wg: WG },
    })?);
    plan.push(final_stage(gpu, op, &part, loss, n, parts, w / n as f64)?);
    Ok(plan)
}

/// `loss[0] = weight * mean(|pred - target|)`, `d_pred = weight * sign(pred - target) / n`
/// (overwritten; sign(0) = 0 as in PyTorch). pred, target, d_pred: n elements; loss: [1].
pub fn l1_loss(
    gpu: &Gpu,
    pred: &Tensor,
    target: &Tensor,
    loss_out: &Tensor,
    d_pred: &Tensor,
    weight: f32,
) -> Result<Plan> {
    loss(gpu, "l1_loss", 0, false, pred, target, loss_out, d_pred, weight)
}

/// [`l1_loss`] that ADDS its gradient into `d_pred` (`d_pred += grad`).
pub fn l1_loss_acc(
    gpu: &Gpu,
    pred: &Tensor,
    target: &Tensor,
    loss_out: &Tensor,
    d_pred: &Tensor,
    weight: f32,
) -> Result<Plan> {
    loss(gpu, "l1_loss_acc", 0, true, pred, target, loss_out, d_pred, weight)
}

/// Mean squared error: `loss[0] = weight * mean((pred - target)^2)`,
/// `d_pred = 2 * weight * (pred - target) / n` (overwritten).
/// pred, target, d_pred: n elements; loss: [1].
pub fn l2_loss(
    gpu: &Gpu,
    pred: &Tensor,
    target: &Tensor,
    loss_out: &Tensor,
    d_pred: &Tensor,
    weight: f32,
) -> Result<Plan> {
    loss(gpu, "l2_loss", 1, false, pred, target, loss_out, d_pred, weight)
}

/// [`l2_loss`] that ADDS its gradient into `d_pred` (`d_pred += grad`).
pub fn l2_loss_acc(
    gpu: &Gpu,
    pred: &Tensor,
    target: &Tensor,
    loss_out: &Tensor,
    d_pred: &Tensor,
    weight: f32,
) -> Result<Plan> {
    loss(gpu, "l2_loss_acc", 1, true, pred, target, loss_out, d_pred, weight)
}

fn reduce(gpu: &Gpu, op: &str, x: &Tensor, out: &Tensor, mean: bool) -> Result<Plan> {
    let n = x.numel();
    ensure_shape!(n <= u32::MAX as usize / 2, op, "'{}' is too large", x.name);
    scalar_out(op, out)?;
    let parts = parts_for(n);
    let part = gpu.tensor(&format!("{op}.partials({})", x.name), &[parts])?;
    let scale = if mean { 1.0 / n.max(1) as f64 } else { 1.0 };
    let mut plan = Plan::new();
    plan.push(gpu.kernel(KernelSpec {
        label: format!("{op}({})", x.name),
        shader: &LOSS,
        entry: "sum_partial",
        constants: vec![("WG", WG as f64)],
        params: ReduceParams { n: n as u32, parts: parts as u32, scale: 1.0, _pad: 0 },
        tensors: vec![x, &part],
        grid: Grid::Threads { n: parts as u64, wg: WG },
    })?);
    plan.push(final_stage(gpu, op, &part, out, n, parts, scale)?);
    Ok(plan)
}

/// `out[0] = sum(x)` (deterministic two-stage). x: any shape; out: [1].
pub fn sum(gpu: &Gpu, x: &Tensor, out: &Tensor) -> Result<Plan> {
    reduce(gpu, "sum", x, out, false)
}

/// `out[0] = mean(x)` (deterministic two-stage). x: any shape; out: [1].
pub fn mean(gpu: &Gpu, x: &Tensor, out: &Tensor) -> Result<Plan> {
    reduce(gpu, "mean", x, out, true)
}

/// CPU references (f64).
pub mod cpu {
    /// (weight * mean|p - t|, gradient).
    pub fn l1_loss(pred: &[f64], target: &[f64], weight: f64) -> (f64, Vec<f64>) {
        let n = pred.len() as f64;
        let l = pred.iter().zip(target).map(|(p, t)| (p - t).abs()).sum::<f64>() / n * weight;
        let g = pred
            .iter()
            .zip(target)
            .map(|(p, t)| {
                let d = p - t;
                let s = if d > 0.0 {
                    1.0
                } else if d < 0.0 {
                    -1.0
                } else {
                    0.0
                };
                s * weight / n
            })
            .collect();
        (l, g)
    }
    /// (weight * mean (p - t)^2, gradient).
    pub fn l2_loss(pred: &[f64], target: &[f64], weight: f64) -> (f64, Vec<f64>) {
        let n = pred.len() as f64;
        let l = pred.iter().zip(target).map(|(p, t)| (p - t) * (p - t)).sum::<f64>() / n * weight;
        let g = pred.iter().zip(target).map(|(p, t)| 2.0 * (p - t) * weight / n).collect();
        (l, g)
    }
    pub fn sum(x: &[f64]) -> f64 {
        x.iter().sum()
    }
    pub fn mean(x: &[f64]) -> f64 {
        x.iter().sum::<f64>() / x.len().max(1) as f64
    }
}
