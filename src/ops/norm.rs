//! Batch normalisation, 2d and 1d (`shaders/norm.wgsl`).
//!
//! # Shapes
//! `x`, `y`, `d_y`, `d_x`: `[N, C, H, W]` (BatchNorm2d), `[N, C]` or
//! `[N, C, L]` (BatchNorm1d); statistics per channel `c` over all other
//! axes (`count = N * H * W`). `gamma`, `beta`, `running_mean`,
//! `running_var`, the saved `mean` and `rstd`, `d_gamma`, `d_beta`: `[C]`.
//!
//! # Semantics (PyTorch's)
//! Training forward normalises with the biased batch variance
//! (`rstd = 1 / sqrt(var_biased + eps)`), saves `mean` and `rstd` for the
//! backward, and updates the running statistics in place:
//! `running_mean = (1 - momentum) * running_mean + momentum * mean`,
//! `running_var = (1 - momentum) * running_var + momentum * var_biased * count / (count - 1)`.
//! Inference forward uses the running statistics. Backward kernels overwrite
//! `d_x`, `d_gamma`, `d_beta`. Reductions are two-stage with a fixed order.

use bytemuck::{Pod, Zeroable};

use crate::ensure_shape;
use crate::gpu::{Gpu, Grid, Kernel, KernelSpec, Plan, Result, Tensor};
use crate::param_struct;
use crate::shaders::NORM;

use super::WG;

/// Mirrors `BnParams` in `norm.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct BnParams {
    pub n: u32,
    pub c: u32,
    pub hw: u32,
    pub parts: u32,
    pub len: u32,
    pub count: u32,
    pub total: u32,
    /// `FLAG_RELU`: ReLU fused into the output.
    pub flags: u32,
    pub eps: f32,
    pub momentum: f32,
    pub inv_count: f32,
    pub unbias: f32,
}

pub fn param_structs() -> Vec<super::ParamStruct> {
    vec![param_struct!(NORM, BnParams)]
}

/// Batch-norm settings (PyTorch defaults: eps 1e-5, momentum 0.1).
#[derive(Clone, Copy, Debug)]
pub struct BnCfg {
    pub eps: f32,
    pub momentum: f32,
    /// ReLU fused into the output: the forwards write `max(y, 0)` and the
    /// training backward takes `d_y` only where `y > 0` (recomputed from `x`
    /// bit for bit), so `BatchNorm` + `ReLU` run as the batch norm's passes
    /// alone.
    pub relu: bool,
}

impl Default for BnCfg {
    fn default() -> Self {
        Self { eps: 1e-5, momentum: 0.1, relu: false }
    }
}

/// `BnParams::flags` bit: ReLU fused (`FLAG_RELU` in `norm.wgsl`).
const FLAG_RELU: u32 = 1;

/// Invocations the first reduction stage aims for.
const TARGET_PARTS_TOTAL: usize = 4096;
/// Shortest range one partial sum covers.
const MIN_LEN: usize = 64;

/// (N, C, HW) of an activation tensor of rank 2, 3 or 4.
fn layout(op: &str, x: &Tensor) -> Result<(usize, usize, usize)> {
    ensure_shape!(
        (2..=4).contains(&x.shape.len()),
        op,
        "'{}' has shape {:?}; expected [N, C], [N, C, L] or [N, C, H, W]",
        x.name,
        x.shape
    );
    let hw: usize = x.shape[2..].iter().product();
    ensure_shape!(x.numel() <= u32::MAX as usize / 2, op, "'{}' is too large", x.name);
    Ok((x.shape[0], x.shape[1], hw))
}

fn same_shape(op: &str, a: &Tensor, b: &Tensor) -> Result<()> {
    ensure_shape!(
        a.shape == b.shape,
        op,
        "'{}' has shape {:?}, expected {:?} like '{}'",
        b.name,
        b.shape,
        a.shape,
        a.name
    );
    Ok(())
}

fn per_channel(op: &str, c: usize, ts: &[&Tensor]) -> Result<()> {
    for t in ts {
        ensure_shape!(t.shape == [c], op, "'{}' has shape {:?}, expected [{c}] (one per channel)", t.name, t.shape);
    }
    Ok(())
}

fn params(n: usize, c: usize, hw: usize, cfg: &BnCfg) -> BnParams {
    let count = n * hw;
    let want = TARGET_PARTS_TOTAL.div_ceil(c.max(1));
    let parts = want.clamp(1, count.div_ceil(MIN_LEN).max(1));
    let len = count.div_ceil(parts).max(1);
    let parts = count.div_ceil(len).max(1);
    BnParams {
        n: n as u32,
        c: c as u32,
        hw: hw as u32,
        parts: parts as u32,
        len: len as u32,
        count: count as u32,
        total: (n * c * hw) as u32,
        flags: if cfg.relu { FLAG_RELU } else { 0 },
        eps: cfg.eps,
        momentum: cfg.momentum,
        inv_count: (1.0 / count.max(1) as f64) as f32,
        unbias: if count > 1 { (count as f64 / (count - 1) as f64) as f32 } else { 1.0 },
    }
}

/// Workgroup size of the `*_plane4` kernels (16 elements per invocation).
const WG_PLANE4: u32 = 64;

/// An element-wise stage over all `N * C * HW` elements: one workgroup row
/// per `(n, c)` plane when planes are long (channel loads uniform, no
/// per-element division), with 16 elements per invocation when `HW % 16 == 0`,
/// else a flat 1-D grid.
fn launch_ew(gpu: &Gpu, entry: &str, name: &str, p: BnParams, ts: Vec<&Tensor>) -> Result<Kernel> {
    let planes = (p.n * p.c) as usize;
    let hw = p.hw as usize;
    if hw >= 64 && planes <= gpu.limits.max_compute_workgroups_per_dimension as usize {
        // (entry suffix, workgroup size, elements per invocation)
        let (suffix, wg, per) = if hw % 16 == 0 { ("_plane4", WG_PLANE4, 16) } else { ("_plane", WG, 1) };
        let entry = format!("{entry}{suffix}");
        return gpu.kernel(KernelSpec {
            label: format!("{entry}({name})"),
            shader: &NORM,
            entry: &entry,
            constants: vec![("WG", wg as f64)],
            params: p,
            tensors: ts,
            grid: Grid::Workgroups([(hw / per).div_ceil(wg as usize) as u32, planes as u32, 1]),
        });
    }
    launch(gpu, entry, name, p, ts, planes * hw)
}

fn launch(gpu: &Gpu, entry: &str, name: &str, p: BnParams, ts: Vec<&Tensor>, n: usize) -> Result<Kernel> {
    gpu.kernel(KernelSpec {
        label: format!("{entry}({name})"),
        shader: &NORM,
        entry,
        constants: vec![("WG", WG as f64)],
        params: p,
        tensors: ts,
        grid: Grid::Threads { n: n as u64, wg: WG },
    })
}

/// Training-mode forward: `y = gamma * (x - mean) * rstd + beta` (then
/// `max(y, 0)` with `cfg.relu`) with the batch statistics; writes the saved `mean`, `rstd` and updates
/// `running_mean`, `running_var` in place (unbiased variance, `cfg.momentum`).
/// x, y: [N, C, H, W] or [N, C] or [N, C, L]; gamma, beta, running_mean,
/// running_var, mean, rstd: [C].
#[allow(clippy::too_many_arguments)]
pub fn batch_norm_forward_train(
    gpu: &Gpu,
    x: &Tensor,
    gamma: &Tensor,
    beta: &Tensor,
    running_mean: &Tensor,
    running_var: &Tensor,
    mean: &Tensor,
    rstd: &Tensor,
    y: &Tensor,
    cfg: &BnCfg,
) -> Result<Plan> {
    let op = "batch_norm_forward_train";
    let p = train_params(op, x, y, &[gamma, beta, running_mean, running_var, mean, rstd], cfg)?;
    let c = p.c as usize;
    let part = gpu.tensor(&format!("{}.bn_partials", x.name), &[c * p.parts as usize * 2])?;
    let mut plan = Plan::new();
    plan.push(launch(gpu, "bn_partial_stats", &x.name, p, vec![x, &part], c * p.parts as usize)?);
    plan.push(launch(gpu, "bn_finalize_stats", &x.name, p, vec![&part, x, mean, rstd, running_mean, running_var], c)?);
    plan.push(launch_ew(gpu, "bn_apply", &y.name, p, vec![x, mean, rstd, gamma, beta, y])?);
    Ok(plan)
}

/// Checks a training forward's tensors (as [`batch_norm_forward_train`]
/// takes them; `per_ch` all `[C]`) and gives its parameters.
fn train_params(op: &str, x: &Tensor, y: &Tensor, per_ch: &[&Tensor], cfg: &BnCfg) -> Result<BnParams> {
    let (n, c, hw) = layout(op, x)?;
    same_shape(op, x, y)?;
    per_channel(op, c, per_ch)?;
    ensure_shape!(n * hw > 0, op, "'{}' {:?} has no elements per channel", x.name, x.shape);
    Ok(params(n, c, hw, cfg))
}

/// Floats per part of [`BnPartials`].
pub const PARTIAL_LEN: usize = 4;

/// Batch-norm partial statistics of a tensor `x` `[N, C, H, W]`, written by
/// the kernel that produced `x` (`conv::conv2d_forward_bn_stats`): `tensor`
/// is `[C * parts * PARTIAL_LEN]`, part `q` of channel `c` at
/// `(c * parts + q) * PARTIAL_LEN` as (element count, pivot, sum of
/// `x - pivot`, sum of squared deviations from the part's own mean), the
/// pivot the same in every part of a channel. The parts of a channel cover
/// its `N * H * W` elements once.
#[derive(Clone, Debug)]
pub struct BnPartials {
    /// The tensor the statistics are of.
    pub of: Tensor,
    /// The statistics, `[C * parts * PARTIAL_LEN]`.
    pub tensor: Tensor,
    /// Parts per channel.
    pub parts: usize,
}

impl BnPartials {
    /// Whether these are the statistics of `x` (the same buffer, offset and shape).
    pub fn is_of(&self, x: &Tensor) -> bool {
        self.of.buffer == x.buffer && self.of.offset == x.offset && self.of.shape == x.shape
    }
}

/// [`batch_norm_forward_train`] with the statistics combined from
/// `partials` (of `x`) instead of a pass over `x`: the same outputs, up to
/// rounding (the partials' own order of summation).
#[allow(clippy::too_many_arguments)]
pub fn batch_norm_forward_train_partials(
    gpu: &Gpu,
    x: &Tensor,
    partials: &BnPartials,
    gamma: &Tensor,
    beta: &Tensor,
    running_mean: &Tensor,
    running_var: &Tensor,
    mean: &Tensor,
    rstd: &Tensor,
    y: &Tensor,
    cfg: &BnCfg,
) -> Result<Plan> {
    let op = "batch_norm_forward_train_partials";
    let mut p = train_params(op, x, y, &[gamma, beta, running_mean, running_var, mean, rstd], cfg)?;
    let c = p.c as usize;
    ensure_shape!(
        partials.is_of(x),
        op,
        "the partial statistics are of '{}' {:?}, not of '{}' {:?}",
        partials.of.name,
        partials.of.shape,
        x.name,
        x.shape
    );
    ensure_shape!(
        partials.parts >= 1 && partials.tensor.shape == [c * partials.parts * PARTIAL_LEN],
        op,
        "'{}' has shape {:?}, expected [{}] ({c} channels x {} parts x {PARTIAL_LEN})",
        partials.tensor.name,
        partials.tensor.shape,
        c * partials.parts * PARTIAL_LEN,
        partials.parts
    );
    p.parts = partials.parts as u32;
    let mut plan = Plan::new();
    let ts = vec![&partials.tensor, mean, rstd, running_mean, running_var];
    plan.push(launch(gpu, "bn_finalize_parts", &x.name, p, ts, c)?);
    plan.push(launch_ew(gpu, "bn_apply", &y.name, p, vec![x, mean, rstd, gamma, beta, y])?);
    Ok(plan)
}

/// Inference-mode forward:
/// `y = gamma * (x - running_mean) / sqrt(running_var + eps) + beta` (then
/// `max(y, 0)` with `cfg.relu`).
/// x, y: [N, C, H, W] or [N, C] or [N, C, L]; gamma, beta, running_mean, running_var: [C].
pub fn batch_norm_forward_eval(
    gpu: &Gpu,
    x: &Tensor,
    gamma: &Tensor,
    beta: &Tensor,
    running_mean: &Tensor,
    running_var: &Tensor,
    y: &Tensor,
    cfg: &BnCfg,
) -> Result<Kernel> {
    let op = "batch_norm_forward_eval";
    let (n, c, hw) = layout(op, x)?;
    same_shape(op, x, y)?;
    per_channel(op, c, &[gamma, beta, running_mean, running_var])?;
    let p = params(n, c, hw, cfg);
    launch_ew(gpu, "bn_apply_eval", &y.name, p, vec![x, running_mean, running_var, gamma, beta, y])
}

/// Training-mode backward from the saved `mean` and `rstd`; overwrites
/// `d_x`, `d_gamma` (= sum(d_y * xhat)), `d_beta` (= sum(d_y)). With
/// `cfg.relu` (the forward's), `d_y` is the gradient of the ReLU's output and
/// counts only where `gamma * xhat + beta > 0`; `beta` is read for that only.
/// x, d_y, d_x: [N, C, H, W] or [N, C] or [N, C, L]; mean, rstd, gamma, beta,
/// d_gamma, d_beta: [C].
#[allow(clippy::too_many_arguments)]
pub fn batch_norm_backward(
    gpu: &Gpu,
    x: &Tensor,
    d_y: &Tensor,
    mean: &Tensor,
    rstd: &Tensor,
    gamma: &Tensor,
    beta: &Tensor,
    d_x: &Tensor,
    d_gamma: &Tensor,
    d_beta: &Tensor,
    cfg: &BnCfg,
) -> Result<Plan> {
    let op = "batch_norm_backward";
    let (n, c, hw) = layout(op, x)?;
    same_shape(op, x, d_y)?;
    same_shape(op, x, d_x)?;
    per_channel(op, c, &[mean, rstd, gamma, beta, d_gamma, d_beta])?;
    ensure_shape!(n * hw > 0, op, "'{}' {:?} has no elements per channel", x.name, x.shape);
    let p = params(n, c, hw, cfg);
    let part = gpu.tensor(&format!("{}.bn_grad_partials", d_y.name), &[c * p.parts as usize * 2])?;
    let mut plan = Plan::new();
    let ts = vec![x, d_y, mean, &part, rstd, gamma, beta];
    plan.push(launch(gpu, "bn_partial_grad", &d_y.name, p, ts, c * p.parts as usize)?);
    // The per-channel coefficients of d_x, packed (see `fg_coef` in norm.wgsl).
    let coef = gpu.tensor(&format!("{}.bn_dx_coef", d_y.name), &[6 * c])?;
    let ts = vec![&part, rstd, d_gamma, d_beta, mean, gamma, beta, &coef];
    plan.push(launch(gpu, "bn_finalize_grad", &d_y.name, p, ts, c)?);
    plan.push(launch_ew(gpu, "bn_backward_dx", &d_x.name, p, vec![x, d_y, &coef, d_x])?);
    Ok(plan)
}

/// Inference-mode backward (frozen statistics):
/// `d_x = d_y * gamma / sqrt(running_var + eps)`; overwrites d_x. It ignores
/// `cfg.relu`: mask `d_y` first (`relu_backward` of the output).
/// d_y, d_x: [N, C, H, W] or [N, C] or [N, C, L]; gamma, running_var: [C].
pub fn batch_norm_backward_eval(
    gpu: &Gpu,
    d_y: &Tensor,
    gamma: &Tensor,
    running_var: &Tensor,
    d_x: &Tensor,
    cfg: &BnCfg,
) -> Result<Kernel> {
    let op = "batch_norm_backward_eval";
    let (n, c, hw) = layout(op, d_y)?;
    same_shape(op, d_y, d_x)?;
    per_channel(op, c, &[gamma, running_var])?;
    let p = params(n, c, hw, cfg);
    launch_ew(gpu, "bn_backward_eval", &d_x.name, p, vec![d_y, gamma, running_var, d_x])
}

/// CPU references (f64). `x` is `[N, C, HW]` flattened.
pub mod cpu {
    /// Training forward result.
    #[derive(Clone, Debug)]
    pub struct BnTrain {
        pub y: Vec<f64>,
        pub mean: Vec<f64>,
        pub rstd: Vec<f64>,
        pub running_mean: Vec<f64>,
        pub running_var: Vec<f64>,
    }

    fn idx(n: usize, c: usize, s: usize, ch: usize, hw: usize) -> usize {
        (n * ch + c) * hw + s
    }

    #[allow(clippy::too_many_arguments)]
    pub fn forward_train(
        x: &[f64],
        n: usize,
        c: usize,
        hw: usize,
        gamma: &[f64],
        beta: &[f64],
        running_mean: &[f64],
        running_var: &[f64],
        eps: f64,
        momentum: f64,
    ) -> BnTrain {
        let count = (n * hw) as f64;
        let mut out = BnTrain {
            y: vec![0.0; x.len()],
            mean: vec![0.0; c],
            rstd: vec![0.0; c],
            running_mean: running_mean.to_vec(),
            running_var: running_var.to_vec(),
        };
        for ch in 0..c {
            let mut s = 0.0;
            for b in 0..n {
                for q in 0..hw {
                    s += x[idx(b, ch, q, c, hw)];
                }
            }
            let mean = s / count;
            let mut v = 0.0;
            for b in 0..n {
                for q in 0..hw {
                    let d = x[idx(b, ch, q, c, hw)] - mean;
                    v += d * d;
                }
            }
            let var = v / count;
            let rstd = 1.0 / (var + eps).sqrt();
            for b in 0..n {
                for q in 0..hw {
                    let i = idx(b, ch, q, c, hw);
                    out.y[i] = gamma[ch] * (x[i] - mean) * rstd + beta[ch];
                }
            }
            out.mean[ch] = mean;
            out.rstd[ch] = rstd;
            let unbiased = if count > 1.0 { var * count / (count - 1.0) } else { var };
            out.running_mean[ch] = (1.0 - momentum) * running_mean[ch] + momentum * mean;
            out.running_var[ch] = (1.0 - momentum) * running_var[ch] + momentum * unbiased;
        }
        out
    }

    #[allow(clippy::too_many_arguments)]
    pub fn forward_eval(
        x: &[f64],
        n: usize,
        c: usize,
        hw: usize,
        gamma: &[f64],
        beta: &[f64],
        running_mean: &[f64],
        running_var: &[f64],
        eps: f64,
    ) -> Vec<f64> {
        let mut y = vec![0.0; x.len()];
        for b in 0..n {
            for ch in 0..c {
                for q in 0..hw {
                    let i = idx(b, ch, q, c, hw);
                    y[i] = gamma[ch] * (x[i] - running_mean[ch]) / (running_var[ch] + eps).sqrt() + beta[ch];
                }
            }
        }
        y
    }

    /// (d_x, d_gamma, d_beta) of the training forward (batch statistics).
    #[allow(clippy::too_many_arguments)]
    pub fn backward_train(
        x: &[f64],
        d_y: &[f64],
        n: usize,
        c: usize,
        hw: usize,
        gamma: &[f64],
        eps: f64,
    ) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let count = (n * hw) as f64;
        let ones = vec![0.0; c];
        let f = forward_train(x, n, c, hw, gamma, &ones, &ones, &ones, eps, 0.1);
        let mut d_x = vec![0.0; x.len()];
        let mut d_gamma = vec![0.0; c];
        let mut d_beta = vec![0.0; c];
        for ch in 0..c {
            let (mean, rstd) = (f.mean[ch], f.rstd[ch]);
            let (mut sg, mut sgx) = (0.0, 0.0);
            for b in 0..n {
                for q in 0..hw {
                    let i = idx(b, ch, q, c, hw);
                    sg += d_y[i];
                    sgx += d_y[i] * (x[i] - mean) * rstd;
                }
            }
            d_beta[ch] = sg;
            d_gamma[ch] = sgx;
            for b in 0..n {
                for q in 0..hw {
                    let i = idx(b, ch, q, c, hw);
                    let xhat = (x[i] - mean) * rstd;
                    d_x[i] = gamma[ch] * rstd * (d_y[i] - sg / count - xhat * sgx / count);
                }
            }
        }
        (d_x, d_gamma, d_beta)
    }

    /// d_x of the inference forward.
    pub fn backward_eval(
        d_y: &[f64],
        n: usize,
        c: usize,
        hw: usize,
        gamma: &[f64],
        running_var: &[f64],
        eps: f64,
    ) -> Vec<f64> {
        let mut d_x = vec![0.0; d_y.len()];
        for b in 0..n {
            for ch in 0..c {
                for q in 0..hw {
                    let i = idx(b, ch, q, c, hw);
                    d_x[i] = d_y[i] * gamma[ch] / (running_var[ch] + eps).sqrt();
                }
            }
        }
        d_x
    }
}
