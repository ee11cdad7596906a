//! Adam optimiser step (`shaders/adam.wgsl`), PyTorch's `torch.optim.Adam`.
//!
//! # Shapes
//! `param`, `grad`, `m`, `v`: one flat chunk of `n` elements each (e.g. an
//! [`crate::gpu::Arena`] chunk). `m` and `v` start at zero.
//!
//! Per element, at step `t >= 1` (bias corrections in f64 on the CPU):
//! `g = grad + weight_decay * param`, `m = b1 m + (1 - b1) g`,
//! `v = b2 v + (1 - b2) g^2`,
//! `param -= lr / (1 - b1^t) * m / (sqrt(v) / sqrt(1 - b2^t) + eps)`.

use bytemuck::{Pod, Zeroable};

use crate::ensure_shape;
use crate::gpu::{Gpu, Grid, Kernel, KernelSpec, Result, Tensor};
use crate::param_struct;
use crate::shaders::ADAM;

use super::WG;

/// Mirrors `AdamParams` in `adam.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct AdamParams {
    pub n: u32,
    pub step: u32,
    pub one_minus_beta1: f32,
    pub one_minus_beta2: f32,
    pub step_size: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    pub weight_decay: f32,
    pub sqrt_bc2: f32,
    pub _pad1: [u32; 2],
}

pub fn param_structs() -> Vec<super::ParamStruct> {
    vec![param_struct!(ADAM, AdamParams)]
}

/// Adam hyper-parameters (PyTorch defaults).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamCfg {
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    pub weight_decay: f64,
}

impl Default for AdamCfg {
    fn default() -> Self {
        Self { lr: 1e-3, beta1: 0.9, beta2: 0.999, eps: 1e-8, weight_decay: 0.0 }
    }
}

impl AdamParams {
    /// Parameters of step `t` (1-based; 0 is treated as 1) over `n` elements.
    pub fn new(n: usize, cfg: &AdamCfg, t: u32) -> Self {
        let t = t.max(1);
        let bc1 = 1.0 - cfg.beta1.powi(t as i32);
        let bc2 = 1.0 - cfg.beta2.powi(t as i32);
        AdamParams {
            n: n as u32,
            step: t,
            one_minus_beta1: (1.0 - cfg.beta1) as f32,
            one_minus_beta2: (1.0 - cfg.beta2) as f32,
            step_size: (cfg.lr / bc1) as f32,
            beta1: cfg.beta1 as f32,
            beta2: cfg.beta2 as f32,
            eps: cfg.eps as f32,
            weight_decay: cfg.weight_decay as f32,
            sqrt_bc2: bc2.sqrt() as f32,
            _pad1: [0; 2],
        }
    }
}

/// Plans one Adam update of a flat chunk, set up for step `t = 1`; call
/// [`adam_set_step`] before each later step.
/// param, grad, m, v: [n] (same number of elements).
pub fn adam_step(gpu: &Gpu, param: &Tensor, grad: &Tensor, m: &Tensor, v: &Tensor, cfg: &AdamCfg) -> Result<Kernel> {
    let op = "adam_step";
    let n = param.numel();
    ensure_shape!(n <= u32::MAX as usize / 2, op, "'{}' is too large", param.name);
    for t in [grad, m, v] {
        ensure_shape!(
            t.numel() == n,
            op,
            "'{}' has shape {:?}, expected {} elements like '{}' {:?}",
            t.name,
            t.shape,
            n,
            param.name,
            param.shape
        );
    }
    // Four elements per invocation when the chunk is whole vec4s (arena
    // chunks are, on every adapter whose storage offset alignment is >= 16).
    let (entry, lanes) = if n % 4 == 0 { ("adam_step4", n / 4) } else { ("adam_step", n) };
    gpu.kernel(KernelSpec {
        label: format!("{op}({}).{entry}", param.name),
        shader: &ADAM,
        entry,
        constants: vec![("WG", WG as f64)],
        params: AdamParams::new(n, cfg, 1),
        tensors: vec![param, grad, m, v],
        grid: Grid::Threads { n: lanes as u64, wg: WG },
    })
}

/// Rewrites the step count (1-based) and hyper-parameters of a planned
/// [`adam_step`] over `n` elements (the chunk's `numel()`); takes effect at
/// the next submit.
pub fn adam_set_step(kernel: &Kernel, gpu: &Gpu, n: usize, cfg: &AdamCfg, t: u32) {
    kernel.set_params(gpu, &AdamParams::new(n, cfg, t));
}

/// CPU reference (f64): one step `t` (1-based) in place.
pub mod cpu {
    use super::AdamCfg;

    pub fn adam_step(param: &mut [f64], grad: &[f64], m: &mut [f64], v: &mut [f64], cfg: &AdamCfg, t: u32) {
        let t = t.max(1) as i32;
        let bc1 = 1.0 - cfg.beta1.powi(t);
        let bc2 = 1.0 - cfg.beta2.powi(t);
        for i in 0..param.len() {
            let g = grad[i] + cfg.weight_decay * param[i];
            m[i] = cfg.beta1 * m[i] + (1.0 - cfg.beta1) * g;
            v[i] = cfg.beta2 * v[i] + (1.0 - cfg.beta2) * g * g;
            let m_hat = m[i] / bc1;
            let v_hat = v[i] / bc2;
            param[i] -= cfg.lr * m_hat / (v_hat.sqrt() + cfg.eps);
        }
    }
}
