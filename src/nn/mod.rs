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
    /// Training mode only: when set, every batch norm planned updates its
    /// running statistics with this momentum instead of its own (1.0: the
    /// running statistics become the batch's, see [`BnRecalibration`]).
    pub bn_momentum: Option<f32>,
    /// Training mode: the running statistics of every batch norm planned, in order.
    pub bn_records: Vec<BnRecord>,
    salts: u32,
}

/// The running statistics of one planned batch norm.
#[derive(Clone, Debug)]
pub struct BnRecord {
    pub running_mean: BufferId,
    pub running_var: BufferId,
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
            bn_momentum: None,
            bn_records: Vec::new(),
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

/// Batch-norm statistics re-estimated over many batches ("precise BN"): a
/// training-mode forward planned with `ctx.bn_momentum = Some(1.0)` leaves
/// each batch's own statistics in the running buffers; [`Self::add`] reads
/// them after every batch and [`Self::finish`] writes the plain average of
/// the batch means and of the (unbiased) batch variances. That is the
/// estimate the running average with momentum 0.1 makes, without its weight
/// on the last few batches.
pub struct BnRecalibration {
    records: Vec<BnRecord>,
    /// Per record: the summed batch means and batch variances, per channel.
    sums: Vec<(Vec<f64>, Vec<f64>)>,
    batches: usize,
}

impl BnRecalibration {
    pub fn new(records: Vec<BnRecord>) -> Self {
        Self { records, sums: Vec::new(), batches: 0 }
    }
    /// Adds the statistics of the batch the plan has just run on.
    pub fn add(&mut self, gpu: &Gpu, params: &Params) -> Result<()> {
        for (i, r) in self.records.iter().enumerate() {
            let m = gpu.read(params.buffer(r.running_mean))?;
            let v = gpu.read(params.buffer(r.running_var))?;
            if self.sums.len() <= i {
                self.sums.push((vec![0.0; m.len()], vec![0.0; v.len()]));
            }
            let (sm, sv) = &mut self.sums[i];
            sm.iter_mut().zip(&m).for_each(|(a, &b)| *a += b as f64);
            sv.iter_mut().zip(&v).for_each(|(a, &b)| *a += b as f64);
        }
        self.batches += 1;
        Ok(())
    }
    /// Writes the averages into the running buffers; returns them by buffer
    /// name (`<layer>.running_mean` / `.running_var`), in record order.
    pub fn finish(self, gpu: &Gpu, params: &Params) -> Result<Vec<(String, Vec<f32>)>> {
        let n = self.batches.max(1) as f64;
        let mut out = Vec::new();
        for (r, (sm, sv)) in self.records.iter().zip(&self.sums) {
            for (id, sum) in [(r.running_mean, sm), (r.running_var, sv)] {
                let avg: Vec<f32> = sum.iter().map(|&x| (x / n) as f32).collect();
                gpu.write(params.buffer(id), &avg)?;
                out.push((params.buffer_name(id).to_string(), avg));
            }
        }
        Ok(out)
    }
}

/// One planned training step: zero-grad, forward, loss, backward and Adam in
/// one command buffer. Running it allocates nothing; it only rewrites Adam's
/// step counter (and any per-step uniform) before the submit.
pub struct TrainStep {
    pub plan: Plan,
    /// Adam kernels: one per run of consecutive parameters of one chunk that
    /// share a learning-rate scale (one per chunk without scales), with their
    /// element counts and scales.
    adam: Vec<Kernel>,
    adam_sizes: Vec<usize>,
    adam_scales: Vec<f64>,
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
        Self::with_lr_scales(gpu, params, body, loss, reseed, adam_cfg, &[])
    }

    /// [`TrainStep::new`] where the parameters whose names start with a
    /// prefix of `lr_scales` (`(prefix, scale)`; the first match counts) take
    /// Adam steps with the learning rate `adam_cfg.lr * scale`. Parameters of
    /// one scale that lie next to each other in a chunk share one kernel.
    pub fn with_lr_scales(
        gpu: &Gpu,
        params: &Params,
        body: Plan,
        loss: Tensor,
        reseed: Vec<Reseed>,
        adam_cfg: AdamCfg,
        lr_scales: &[(String, f64)],
    ) -> Result<Self> {
        let mut plan = Plan::new();
        for c in &params.grads.chunks {
            plan.clear(c);
        }
        plan.extend(body);
        let scale_of = |name: &str| lr_scales.iter().find(|(p, _)| name.starts_with(p.as_str())).map_or(1.0, |x| x.1);
        // Runs (chunk, first byte, scale); each ends where the next of its chunk starts.
        let mut runs: Vec<(usize, u64, f64)> = Vec::new();
        for (d, &(c, off)) in params.set.params.iter().zip(&params.values.placement) {
            let s = scale_of(&d.name);
            match runs.last() {
                Some(&(rc, _, rs)) if rc == c && rs == s => {}
                Some(&(rc, _, _)) if rc == c => runs.push((c, off, s)),
                _ => runs.push((c, 0, s)),
            }
        }
        let (mut kernels, mut adam_sizes, mut adam_scales) = (Vec::new(), Vec::new(), Vec::new());
        for (k, &(c, start, s)) in runs.iter().enumerate() {
            let chunk_bytes = params.values.chunks[c].numel() as u64 * 4;
            let end = match runs.get(k + 1) {
                Some(&(nc, next, _)) if nc == c => next,
                _ => chunk_bytes,
            };
            let view = |a: &crate::gpu::Arena| Tensor {
                name: format!("{}[{start}..{end}]", a.chunks[c].name),
                shape: vec![((end - start) / 4) as usize],
                buffer: a.chunks[c].buffer.clone(),
                offset: start,
            };
            let cfg = AdamCfg { lr: adam_cfg.lr * s, ..adam_cfg };
            let (pv, gv, mv, vv) =
                (view(&params.values), view(&params.grads), view(&params.adam_m), view(&params.adam_v));
            let kern = adam::adam_step(gpu, &pv, &gv, &mv, &vv, &cfg)?;
            plan.push(kern.clone());
            kernels.push(kern);
            adam_sizes.push(pv.numel());
            adam_scales.push(s);
        }
        Ok(Self { plan, adam: kernels, adam_sizes, adam_scales, adam_cfg, loss, reseed, step: 0 })
    }

    /// Submits one step (does not wait).
    pub fn run(&mut self, gpu: &Gpu) -> Result<()> {
        self.step += 1;
        for ((k, n), s) in self.adam.iter().zip(&self.adam_sizes).zip(&self.adam_scales) {
            let cfg = AdamCfg { lr: self.adam_cfg.lr * s, ..self.adam_cfg };
            adam::adam_set_step(k, gpu, *n, &cfg, self.step as u32);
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
