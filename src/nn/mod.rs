//! Layers and the planned training step.
//!
//! A network is planned once for a fixed batch: layers declare parameters
//! ([`ParamSet`]), the parameters are allocated in arenas ([`Params`]), then
//! `forward` / `backward` append kernels to a [`Ctx`]'s plans and allocate
//! every activation and activation gradient. [`TrainStep`] adds zero-grad,
//! the loss and Adam, and submits the whole step as one command buffer.

pub mod autoencoder;
pub mod layers;
pub mod params;

pub use layers::Layer;
pub use params::{BufferId, Init, ParamId, ParamSet, Params};

use crate::gpu::{Gpu, Kernel, Plan, Result, Tensor};
use crate::ops::adam::{self, AdamCfg};

/// Planning context: the device, the parameters, and the plans being built.
pub struct Ctx<'a> {
    pub gpu: &'a Gpu,
    pub params: &'a Params,
    /// Forward kernels, in order.
    pub fwd: Plan,
    /// Backward kernels, in order (layers append in reverse layer order).
    pub bwd: Plan,
    /// Training mode (batch-norm batch statistics, dropout active).
    pub train: bool,
    /// Every tensor allocated while planning (activations and their gradients).
    pub allocated_bytes: u64,
}

impl<'a> Ctx<'a> {
    pub fn new(gpu: &'a Gpu, params: &'a Params, train: bool) -> Self {
        Self { gpu, params, fwd: Plan::new(), bwd: Plan::new(), train, allocated_bytes: 0 }
    }
    /// Allocates an activation (or activation gradient) tensor.
    pub fn act(&mut self, name: &str, shape: &[usize]) -> Result<Tensor> {
        let t = self.gpu.tensor(name, shape)?;
        self.allocated_bytes += t.bytes();
        Ok(t)
    }
}

/// One planned training step: zero-grad, forward, loss, backward and Adam in
/// one command buffer. Running it allocates nothing; it only rewrites Adam's
/// step counter (and any per-step uniform) before the submit.
pub struct TrainStep {
    pub plan: Plan,
    adam: Vec<Kernel>,
    pub adam_cfg: AdamCfg,
    /// The scalar loss tensor `[1]` written by the plan.
    pub loss: Tensor,
    /// Number of steps run so far (Adam's t before the next step).
    pub step: u64,
}

impl TrainStep {
    /// `body` holds forward, loss and backward (in that order); `loss` is the
    /// `[1]` tensor it writes.
    pub fn new(gpu: &Gpu, params: &Params, body: Plan, loss: Tensor, adam_cfg: AdamCfg) -> Result<Self> {
        let mut plan = Plan::new();
        for c in &params.grads.chunks {
            plan.clear(c);
        }
        plan.extend(body);
        let mut kernels = Vec::new();
        for i in 0..params.values.chunks.len() {
            let k = adam::adam_step(
                gpu,
                &params.values.chunks[i],
                &params.grads.chunks[i],
                &params.adam_m.chunks[i],
                &params.adam_v.chunks[i],
                adam_cfg,
            )?;
            plan.push(k.clone());
            kernels.push(k);
        }
        Ok(Self { plan, adam: kernels, adam_cfg, loss, step: 0 })
    }

    /// Submits one step (does not wait).
    pub fn run(&mut self, gpu: &Gpu) -> Result<()> {
        self.step += 1;
        for k in &self.adam {
            adam::adam_set_step(k, gpu, self.adam_cfg, self.step);
        }
        gpu.submit(&self.plan)
    }

    /// Waits for the submitted steps and reads the loss of the last one.
    pub fn read_loss(&self, gpu: &Gpu) -> Result<f32> {
        Ok(gpu.read(&self.loss)?[0])
    }
}
