//! Layers and the planned training step.
//!
//! A network is planned once for a fixed batch: layers declare parameters
//! ([`ParamSet`]), the parameters are allocated in arenas ([`Params`]), then
//! `forward` / `backward` append kernels to a [`Ctx`]'s plans and allocate
//! every activation and activation gradient. [`TrainStep`] adds zero-grad,
//! the loss and Adam, and submits the whole step as one command buffer.

pub mod autoencoder;
pub mod checkpoint;
pub mod layers;
pub mod params;

pub use layers::Layer;
pub use params::{BufferId, Init, ParamId, ParamSet, Params};

use crate::gpu::{Gpu, Kernel, Plan, Result, Tensor};
use crate::ops::adam::{self, AdamCfg};
use crate::ops::elementwise::{set_dropout_seed, DropoutCfg};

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
    /// Bytes of every tensor allocated while planning (activations and their gradients).
    pub allocated_bytes: u64,
    /// Dropout kernels whose seed changes every step.
    pub reseed: Vec<Reseed>,
    salts: u32,
}

/// A dropout kernel to reseed each step: its seed is a hash of the step and
/// `salt` (one salt per dropout layer, shared by its forward and backward).
#[derive(Clone, Debug)]
pub struct Reseed {
    pub kernel: Kernel,
    pub n: usize,
    pub cfg: DropoutCfg,
    pub salt: u32,
}

impl Reseed {
    /// The seed of this kernel at `step`.
    pub fn seed(&self, step: u64) -> u32 {
        let mut rng = crate::rng::Rng::new(step ^ ((self.salt as u64) << 40));
        rng.next_u64() as u32
    }
}

impl<'a> Ctx<'a> {
    pub fn new(gpu: &'a Gpu, params: &'a Params, train: bool) -> Self {
        Self {
            gpu,
            params,
            fwd: Plan::new(),
            bwd: Plan::new(),
            train,
            allocated_bytes: 0,
            reseed: Vec::new(),
            salts: 0,
        }
    }
    /// A fresh salt for a dropout layer.
    pub fn new_salt(&mut self) -> u32 {
        self.salts += 1;
        self.salts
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
    adam_sizes: Vec<usize>,
    pub adam_cfg: AdamCfg,
    /// The scalar loss tensor `[1]` written by the plan.
    pub loss: Tensor,
    /// Dropout kernels reseeded before every step.
    pub reseed: Vec<Reseed>,
    /// Number of steps run so far (Adam's t before the next step).
    pub step: u64,
}

impl TrainStep {
    /// `body` holds forward, loss and backward (in that order); `loss` is the
    /// `[1]` tensor it writes.
    pub fn new(
        gpu: &Gpu,
        params: &Params,
        body: Plan,
        loss: Tensor,
        reseed: Vec<Reseed>,
        adam_cfg: AdamCfg,
    ) -> Result<Self> {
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
                &adam_cfg,
            )?;
            plan.push(k.clone());
            kernels.push(k);
        }
        let adam_sizes = params.values.chunks.iter().map(|c| c.numel()).collect();
        Ok(Self { plan, adam: kernels, adam_sizes, adam_cfg, loss, reseed, step: 0 })
    }

    /// Submits one step (does not wait).
    pub fn run(&mut self, gpu: &Gpu) -> Result<()> {
        self.step += 1;
        for (k, n) in self.adam.iter().zip(&self.adam_sizes) {
            let n = *n;
            adam::adam_set_step(k, gpu, n, &self.adam_cfg, self.step as u32);
        }
        for r in &self.reseed {
            set_dropout_seed(gpu, &r.kernel, r.n, r.cfg, r.seed(self.step));
        }
        gpu.submit(&self.plan)
    }

    /// Waits for the submitted steps and reads the loss of the last one.
    pub fn read_loss(&self, gpu: &Gpu) -> Result<f32> {
        Ok(gpu.read(&self.loss)?[0])
    }
}
