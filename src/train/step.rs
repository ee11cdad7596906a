//! The planned training step of stage one (SPEC section 1, "Loss"): the NVS
//! network, the pixel loss, the optional perceptual loss through a frozen
//! ImageNet network (MobileNetV2 or ResNet-18), the backward and Adam, one
//! submit per step. The eval-mode forward is [`crate::model::forward`].
//!
//! # Shapes (batch B, side S)
//! A step reads [`HostBatch`]: `images`, `targets`, `backgrounds` `[B,3,S,S]`
//! (normalised image space), `rotations` `[B,3,3]` (`R_ij`, input to target
//! view) and `perm` `[B]` (sample i takes the appearance of sample `perm[i]`).
//! Loss `= pixel(output, targets) + w * perceptual(output, targets)`.

use std::path::Path;

use crate::gpu::{Gpu, Plan, Result as GpuResult, Tensor};
use crate::model::forward::{upload_inputs, HostBatch, StepError};
use crate::model::mobilenet::{self, MobileNetV2};
use crate::model::nvs::{NvsConfig, NvsInputs, NvsModel};
use crate::model::resnet::{self, PerceptualKind, ResNet18, ResNetStage};
use crate::nn::checkpoint::CheckpointError;
use crate::nn::{Ctx, ParamSet, Params, TrainStep};
use crate::ops::adam::AdamCfg;
use crate::ops::{elementwise as ew, loss};
use crate::run::config::{LossConfig, Perceptual, PerceptualNetKind, PixelLoss};

/// The losses of one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Losses {
    pub total: f32,
    pub pixel: f32,
    /// Weighted perceptual term (0 when off).
    pub perceptual: f32,
}

/// The frozen network of a [`PerceptualNet`] (its parameters never change).
pub enum FrozenNet {
    ResNet18 { net: ResNet18, params: Params },
    MobileNetV2(MobileNetV2),
}

/// The frozen perceptual network, its loss kind and weight.
pub struct PerceptualNet {
    pub net: FrozenNet,
    pub kind: Perceptual,
    pub weight: f32,
}

impl PerceptualNet {
    /// Loads `cfg.perceptual_net` from `path` (the ResNet's width read from
    /// `conv1.weight`; the MobileNet up to its deepest tap).
    pub fn load(gpu: &Gpu, path: &Path, cfg: &LossConfig) -> Result<Self, StepError> {
        if !path.exists() {
            return Err(StepError::Weights(CheckpointError::File {
                path: path.display().to_string(),
                message: format!(
                    "does not exist; {} (docs/training.md, \"Perceptual network\"), or set loss.perceptual_weights = \"\" to \
                     train with the pixel loss alone",
                    cfg.perceptual_net.how_to_get()
                ),
            }));
        }
        let net = match cfg.perceptual_net {
            PerceptualNetKind::MobileNetV2 => {
                FrozenNet::MobileNetV2(MobileNetV2::load(gpu, path, &cfg.mobilenet_taps).map_err(StepError::Weights)?)
            }
            PerceptualNetKind::ResNet18 => {
                let st = crate::nn::checkpoint::safetensors::read(path).map_err(StepError::Weights)?;
                let width = match st.tensors.get("conv1.weight") {
                    Some((shape, _)) if shape.len() == 4 && shape[1] == 3 => shape[0],
                    _ => {
                        return Err(StepError::Weights(CheckpointError::File {
                            path: path.display().to_string(),
                            message:
                                "no conv1.weight [w, 3, 7, 7]: not a torchvision ResNet-18; convert torchvision's \
                                      resnet18 .pth with tools/convert_torchvision.py (or set \
                                      loss.perceptual_net = \"mobilenet_v2\" for the MobileNetV2 weights)"
                                    .into(),
                        }))
                    }
                };
                let mut ps = ParamSet::new();
                let net = ResNet18::new(&mut ps, "", width, ResNetStage::Layer2);
                let params = Params::allocate(gpu, ps, 0)?;
                net.load(gpu, path, &params).map_err(StepError::Weights)?;
                FrozenNet::ResNet18 { net, params }
            }
        };
        Ok(Self { net, kind: cfg.perceptual, weight: cfg.perceptual_weight })
    }

    /// A randomly initialised `cfg.perceptual_net` (torchvision width for the
    /// ResNet; benchmarks only: the same cost as the real one, meaningless
    /// features).
    pub fn random(gpu: &Gpu, cfg: &LossConfig) -> Result<Self, StepError> {
        let net = match cfg.perceptual_net {
            PerceptualNetKind::MobileNetV2 => FrozenNet::MobileNetV2(MobileNetV2::random(gpu, &cfg.mobilenet_taps, 0)?),
            PerceptualNetKind::ResNet18 => {
                let mut ps = ParamSet::new();
                let net = ResNet18::new(&mut ps, "", 64, ResNetStage::Layer2);
                let params = Params::allocate(gpu, ps, 0)?;
                FrozenNet::ResNet18 { net, params }
            }
        };
        Ok(Self { net, kind: cfg.perceptual, weight: cfg.perceptual_weight })
    }

    /// Plans the term between `output` and `targets` (`[B,3,S,S]`): the
    /// forwards and the loss into `ctx.fwd`, the input gradient into
    /// `ctx.bwd`. Returns (weighted loss `[1]`, d loss / d output).
    pub fn plan(&self, ctx: &mut Ctx, output: &Tensor, targets: &Tensor) -> GpuResult<(Tensor, Tensor)> {
        match &self.net {
            FrozenNet::ResNet18 { net, params } => {
                let fp = net.plan_features_with(ctx, params, output)?;
                let ft = net.plan_features_with(ctx, params, targets)?;
                let (pl, g) = resnet::perceptual_loss(ctx, &fp, &ft, kind_of(self.kind), self.weight)?;
                let d = net.backward_features_with(ctx, params, &fp, &g)?;
                Ok((pl, d))
            }
            FrozenNet::MobileNetV2(net) => {
                let fp = net.plan_features(ctx, output)?;
                let ft = net.plan_features(ctx, targets)?;
                let (pl, g) = mobilenet::perceptual_loss(ctx, &fp, &ft, self.kind == Perceptual::Paper, self.weight)?;
                let d = net.backward_features(ctx, &fp, &g)?;
                Ok((pl, d))
            }
        }
    }
}

fn kind_of(p: Perceptual) -> PerceptualKind {
    match p {
        Perceptual::Code => PerceptualKind::CodeL1Three,
        Perceptual::Paper => PerceptualKind::PaperL2Layer2,
    }
}

/// The planned training step.
pub struct NvsStep {
    pub model: NvsModel,
    pub params: Params,
    pub inputs: NvsInputs,
    /// Target views `[B,3,S,S]`.
    pub targets: Tensor,
    /// The synthesised views of the last step `[B,3,S,S]` (train mode).
    pub output: Tensor,
    pub step: TrainStep,
    pub pixel_loss: Tensor,
    /// Weighted perceptual loss `[1]` (None when off).
    pub perceptual_loss: Option<Tensor>,
    pub perceptual: Option<PerceptualNet>,
    /// The appearance vectors of the last step `[B, A]` (train mode: after
    /// dropout and ReLU; None when A = 0).
    pub appearance: Option<Tensor>,
    /// The last step's bottleneck `[B, w3, s, s]` (see `NvsOutputs::bottleneck`).
    bottleneck: Tensor,
}

/// How much of the appearance space the last batch used (see
/// [`NvsStep::read_appearance_activity`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AppearanceActivity {
    /// Fraction of the `B x A` entries that are positive.
    pub active: f64,
    /// Fraction of the A units positive for at least one sample of the batch.
    pub alive: f64,
}

/// The root-mean-square values of the bottleneck's two parts in the last
/// batch (see [`NvsStep::read_bottleneck_scale`]): the decoder features
/// and the appearance enter the up-blocks side by side, so a ratio far from
/// 1 means one of them is all but invisible to the first convolution.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BottleneckScale {
    /// RMS over the decoder-feature channels.
    pub decoder_rms: f64,
    /// RMS over the appearance channels (None when A = 0).
    pub appearance_rms: Option<f64>,
}

impl BottleneckScale {
    /// Of a bottleneck `z` of `shape` `[B, C, s, s]` (row-major) whose first
    /// `decoder_channels` channels are the decoder features.
    pub fn of(z: &[f32], shape: &[usize], decoder_channels: usize) -> Self {
        let channels = shape.get(1).copied().unwrap_or(1).max(1);
        let hw = shape.iter().skip(2).product::<usize>().max(1);
        // (sum of squares, count) of the decoder part and of the appearance part.
        let mut acc = [(0.0f64, 0usize); 2];
        for (k, plane) in z.chunks(hw).enumerate() {
            let part = &mut acc[usize::from(k % channels >= decoder_channels)];
            part.0 += plane.iter().map(|v| f64::from(*v) * f64::from(*v)).sum::<f64>();
            part.1 += plane.len();
        }
        let rms = |(sum, n): (f64, usize)| (n > 0).then(|| (sum / n as f64).sqrt());
        BottleneckScale { decoder_rms: rms(acc[0]).unwrap_or(0.0), appearance_rms: rms(acc[1]) }
    }
}

impl AppearanceActivity {
    /// Of appearance vectors `a` `[B, A]` (row-major).
    pub fn of(a: &[f32], units: usize) -> Self {
        let units = units.max(1);
        let positive = a.iter().filter(|v| **v > 0.0).count();
        let alive = (0..units).filter(|&u| a.iter().skip(u).step_by(units).any(|v| *v > 0.0)).count();
        AppearanceActivity { active: positive as f64 / a.len().max(1) as f64, alive: alive as f64 / units as f64 }
    }
}

impl NvsStep {
    /// Declares and initialises the network (weights seeded by `seed`) and
    /// plans the whole step for `batch` samples; the perceptual term (when a
    /// net is given) uses `loss_cfg.perceptual` and `loss_cfg.perceptual_weight`.
    /// `lr_scales`: (parameter-name prefix, scale of `lr`), see
    /// [`TrainStep::with_lr_scales`]; a prefix that names no parameter is an
    /// error naming `train.lr_scale`.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        gpu: &Gpu,
        cfg: &NvsConfig,
        loss_cfg: &LossConfig,
        perceptual: Option<PerceptualNet>,
        batch: usize,
        lr: f32,
        lr_scales: &[(String, f64)],
        seed: u64,
    ) -> Result<Self, StepError> {
        // The loss config decides the perceptual kind and weight, whatever the net was loaded with.
        let mut perceptual = perceptual;
        if let Some(p) = perceptual.as_mut() {
            p.kind = loss_cfg.perceptual;
            p.weight = loss_cfg.perceptual_weight;
        }
        let mut ps = ParamSet::new();
        let mut model = NvsModel::new(&mut ps, cfg, gpu.limits.max_storage_buffer_binding_size)?;
        for (prefix, _) in lr_scales {
            if !ps.params.iter().any(|d| d.name.starts_with(prefix.as_str())) {
                let mut heads: Vec<&str> = ps.params.iter().map(|d| d.name.split('.').next().unwrap_or("")).collect();
                heads.dedup();
                return Err(StepError::Usage(format!(
                    "train.lr_scale: \"{prefix}\" is the start of no parameter name of this model; use a prefix \
                     such as {} (docs/training.md, \"Checkpoints\", lists the names)",
                    heads.join(", ")
                )));
            }
        }
        let params = Params::allocate(gpu, ps, seed)?;
        let inputs = NvsInputs::new(gpu, batch, cfg.size)?;
        let targets = gpu.tensor("nvs.targets", &[batch, 3, cfg.size, cfg.size])?;
        let mut ctx = Ctx::new(gpu, &params, true);
        let out = model.plan(&mut ctx, &inputs)?;
        let pixel_loss = ctx.act("loss.pixel", &[1])?;
        let d_out = ctx.act("nvs.d_output", &out.output.shape)?;
        let pixel = match loss_cfg.pixel {
            PixelLoss::L1 => loss::l1_loss(gpu, &out.output, &targets, &pixel_loss, &d_out, 1.0)?,
            PixelLoss::L2 => loss::l2_loss(gpu, &out.output, &targets, &pixel_loss, &d_out, 1.0)?,
        };
        ctx.fwd.add(pixel);
        let total = ctx.act("loss.total", &[1])?;
        ctx.fwd.push(ew::copy(gpu, &pixel_loss, &total)?);
        let mut perceptual_loss = None;
        if let Some(p) = &perceptual {
            let (pl, d_img) = p.plan(&mut ctx, &out.output, &targets)?;
            ctx.fwd.push(ew::accumulate(gpu, &pl, &total)?);
            ctx.bwd.push(ew::accumulate(gpu, &d_img, &d_out)?);
            perceptual_loss = Some(pl);
        }
        model.backward(&mut ctx, &d_out)?;
        let mut body = Plan::new();
        body.extend(std::mem::take(&mut ctx.fwd));
        body.extend(std::mem::take(&mut ctx.bwd));
        let reseed = std::mem::take(&mut ctx.reseed);
        let adam_cfg = AdamCfg { lr: lr as f64, ..AdamCfg::default() };
        let step = TrainStep::with_lr_scales(gpu, &params, body, total, reseed, adam_cfg, lr_scales)?;
        Ok(Self {
            model,
            params,
            inputs,
            targets,
            output: out.output,
            step,
            pixel_loss,
            perceptual_loss,
            perceptual,
            appearance: out.appearance,
            bottleneck: out.bottleneck,
        })
    }

    /// Batch size B.
    pub fn batch(&self) -> usize {
        self.inputs.batch()
    }

    /// Uploads a batch (queued before the next submit).
    pub fn upload(&self, gpu: &Gpu, b: &HostBatch) -> GpuResult<()> {
        upload_inputs(gpu, &self.inputs, b)?;
        gpu.write(&self.targets, &b.targets)
    }

    /// Submits one step (does not wait).
    pub fn run(&mut self, gpu: &Gpu) -> GpuResult<()> {
        self.step.run(gpu)
    }

    /// Waits and reads the losses of the last step.
    pub fn read_losses(&self, gpu: &Gpu) -> GpuResult<Losses> {
        let total = gpu.read(&self.step.loss)?[0];
        let pixel = gpu.read(&self.pixel_loss)?[0];
        let perceptual = match &self.perceptual_loss {
            Some(t) => gpu.read(t)?[0],
            None => 0.0,
        };
        Ok(Losses { total, pixel, perceptual })
    }

    /// Waits and measures the last step's bottleneck (train mode).
    pub fn read_bottleneck_scale(&self, gpu: &Gpu) -> GpuResult<BottleneckScale> {
        let z = gpu.read(&self.bottleneck)?;
        let appearance = self.appearance.as_ref().map_or(0, |a| a.shape[1]);
        Ok(BottleneckScale::of(&z, &self.bottleneck.shape, self.bottleneck.shape[1] - appearance))
    }

    /// Waits and measures the last step's appearance vectors (None when A = 0).
    pub fn read_appearance_activity(&self, gpu: &Gpu) -> GpuResult<Option<AppearanceActivity>> {
        match &self.appearance {
            Some(t) => Ok(Some(AppearanceActivity::of(&gpu.read(t)?, t.shape[1]))),
            None => Ok(None),
        }
    }
}
