//! The eval-mode forward of the NVS network (batch norm on running
//! statistics, no dropout), used by previews, `eval-nvs` and the views; its
//! encoder alone ([`NvsPointsEval`]), the pose stage's frozen encoder; and the
//! host batch they (and the training step) read.
//!
//! # Shapes (batch B, side S)
//! [`HostBatch`]: `images`, `targets`, `backgrounds` `[B,3,S,S]` (normalised
//! image space), `rotations` `[B,3,3]` (`R_ij`, input to target view) and
//! `perm` `[B]` (sample i takes the appearance of sample `perm[i]`).

use crate::gpu::{Gpu, Plan, Result as GpuResult, Tensor};
use crate::model::nvs::{NvsConfig, NvsConfigError, NvsInputs, NvsModel};
use crate::nn::checkpoint::CheckpointError;
use crate::nn::{Ctx, ParamSet, Params};

/// Errors of planning a step.
#[derive(Debug, thiserror::Error)]
pub enum StepError {
    #[error(transparent)]
    Config(#[from] NvsConfigError),
    #[error(transparent)]
    Gpu(#[from] crate::gpu::GpuError),
    #[error("loss.perceptual_weights: {0}")]
    Weights(CheckpointError),
    #[error("{0}")]
    Usage(String),
}

/// One batch as the host assembles it (see the module docs for the shapes).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct HostBatch {
    pub images: Vec<f32>,
    pub targets: Vec<f32>,
    pub backgrounds: Vec<f32>,
    pub rotations: Vec<f32>,
    pub perm: Vec<u32>,
}

impl HostBatch {
    /// `images` and `backgrounds` (`[B,3,S,S]` each) with identity rotations,
    /// each sample its own appearance and no targets: a forward that only
    /// needs the encoder's latents (or a reconstruction of the input view).
    pub fn unrotated(images: Vec<f32>, backgrounds: Vec<f32>, b: usize) -> Self {
        HostBatch {
            images,
            targets: vec![],
            backgrounds,
            rotations: (0..b).flat_map(|_| [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]).collect(),
            perm: (0..b as u32).collect(),
        }
    }
}

pub(crate) fn upload_inputs(gpu: &Gpu, inputs: &NvsInputs, b: &HostBatch) -> GpuResult<()> {
    gpu.write(&inputs.images, &b.images)?;
    gpu.write(&inputs.backgrounds, &b.backgrounds)?;
    gpu.write(&inputs.rotations, &b.rotations)?;
    inputs.write_perm(gpu, &b.perm)
}

/// The model of `cfg`, checked to declare exactly the parameters of `params`.
fn model_of(gpu: &Gpu, cfg: &NvsConfig, params: &Params, what: &str) -> Result<NvsModel, StepError> {
    let mut ps = ParamSet::new();
    let model = NvsModel::new(&mut ps, cfg, gpu.limits.max_storage_buffer_binding_size)?;
    if ps.params.len() != params.set.params.len()
        || ps.params.iter().zip(&params.set.params).any(|(a, b)| a.name != b.name || a.shape != b.shape)
    {
        return Err(StepError::Usage(format!("{what}: the parameters were declared by another model config")));
    }
    Ok(model)
}

/// The eval-mode encoder and geometry head alone, `images [B,3,S,S] ->
/// points [B,N,3]`: the latents the pose stage and the probe read, without
/// the decoder's work. The same points as [`NvsEval`]'s.
pub struct NvsPointsEval {
    /// `[B,3,S,S]`
    pub images: Tensor,
    /// Geometry latent `[B,N,3]`.
    pub points: Tensor,
    plan: Plan,
}

impl NvsPointsEval {
    /// Plans the encoder for `batch` samples with the parameters of `params`.
    pub fn new(gpu: &Gpu, cfg: &NvsConfig, params: &Params, batch: usize) -> Result<Self, StepError> {
        let mut model = model_of(gpu, cfg, params, "NvsPointsEval")?;
        let images = gpu.tensor("points_eval.images", &[batch, 3, cfg.size, cfg.size])?;
        let mut ctx = Ctx::new(gpu, params, false);
        let points = model.plan_points(&mut ctx, &images)?;
        Ok(Self { images, points, plan: ctx.fwd })
    }

    /// Batch size B.
    pub fn batch(&self) -> usize {
        self.images.shape[0]
    }

    /// The points `[B,N,3]` of `images` `[B,3,S,S]`.
    pub fn run(&self, gpu: &Gpu, images: &[f32]) -> GpuResult<Vec<f32>> {
        gpu.write(&self.images, images)?;
        gpu.run(&self.plan)?;
        gpu.read(&self.points)
    }
}

/// The eval-mode forward (batch norm on running statistics, no dropout) of a
/// network whose parameters live in `params` (declared by the same config).
pub struct NvsEval {
    pub inputs: NvsInputs,
    /// `[B,3,S,S]`
    pub output: Tensor,
    /// Geometry latent `[B,N,3]`.
    pub points: Tensor,
    /// Appearance vectors `[B,A]` (None when A = 0).
    pub appearance: Option<Tensor>,
    plan: Plan,
}

impl NvsEval {
    /// The planned forward.
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// Plans the forward for `batch` samples with the parameters of `params`.
    pub fn new(gpu: &Gpu, cfg: &NvsConfig, params: &Params, batch: usize) -> Result<Self, StepError> {
        let mut model = model_of(gpu, cfg, params, "NvsEval")?;
        let inputs = NvsInputs::new(gpu, batch, cfg.size)?;
        let mut ctx = Ctx::new(gpu, params, false);
        let out = model.plan(&mut ctx, &inputs)?;
        Ok(Self { inputs, output: out.output, points: out.points, appearance: out.appearance, plan: ctx.fwd })
    }

    /// Batch size B.
    pub fn batch(&self) -> usize {
        self.inputs.batch()
    }

    /// Runs the forward on `b` (its `targets` are ignored) and returns the output `[B,3,S,S]`.
    pub fn run(&self, gpu: &Gpu, b: &HostBatch) -> GpuResult<Vec<f32>> {
        upload_inputs(gpu, &self.inputs, b)?;
        gpu.run(&self.plan)?;
        gpu.read(&self.output)
    }

    /// [`Self::run`] with a general appearance mixing matrix `m` `[B, B]`
    /// instead of `b.perm` (see `NvsInputs::write_appearance_matrix`).
    pub fn run_with_appearance(&self, gpu: &Gpu, b: &HostBatch, m: &[f32]) -> GpuResult<Vec<f32>> {
        upload_inputs(gpu, &self.inputs, b)?;
        self.inputs.write_appearance_matrix(gpu, m)?;
        gpu.run(&self.plan)?;
        gpu.read(&self.output)
    }
}
