//! A small convolutional autoencoder: the engine's end-to-end check (used by
//! `tests/train_autoencoder.rs` and `examples/autoencoder.rs`).
//!
//! # Shapes
//! input `[B, 3, S, S]` -> conv3x3(3->w) BN ReLU maxpool -> `[B, w, S/2, S/2]`
//! -> conv3x3(w->2w) BN ReLU maxpool -> `[B, 2w, S/4, S/4]`
//! -> bilinear x2 -> conv3x3(2w->w) BN ReLU -> `[B, w, S/2, S/2]`
//! -> convT 2x2 s2 (w->w) ReLU -> `[B, w, S, S]` -> conv1x1(w->3) -> `[B, 3, S, S]`.
//! Loss: mean squared error against the input.

use crate::gpu::{Gpu, Plan, Result, Tensor};
use crate::ops::{adam::AdamCfg, loss};
use crate::rng::Rng;

use super::layers::{BatchNorm, Conv2d, ConvTranspose2d, Layer, MaxPool, Relu, Sequential, Upsample};
use super::{Ctx, ParamSet, Params, TrainStep};

#[derive(Clone, Copy, Debug)]
pub struct AutoencoderCfg {
    pub batch: usize,
    /// Image side S (a multiple of 4).
    pub size: usize,
    /// Base width w.
    pub width: usize,
    pub lr: f64,
}

impl Default for AutoencoderCfg {
    fn default() -> Self {
        Self { batch: 4, size: 16, width: 16, lr: 3e-3 }
    }
}

/// The planned autoencoder: parameters, the input tensor (also the target)
/// and the training step.
pub struct Autoencoder {
    pub params: Params,
    pub input: Tensor,
    pub output: Tensor,
    pub step: TrainStep,
}

fn network(ps: &mut ParamSet, w: usize) -> Sequential {
    let mut n = Sequential::new();
    let mut first = Conv2d::new(ps, "enc1", 3, w, 3, 1, 1, true);
    first.no_input_grad = true;
    n.push(first)
        .push(BatchNorm::new(ps, "enc1_bn", w))
        .push(Relu::new("enc1_relu"))
        .push(MaxPool::new("pool1", 2, 2, 0))
        .push(Conv2d::new(ps, "enc2", w, 2 * w, 3, 1, 1, true))
        .push(BatchNorm::new(ps, "enc2_bn", 2 * w))
        .push(Relu::new("enc2_relu"))
        .push(MaxPool::new("pool2", 2, 2, 0))
        .push(Upsample::new("up1", 2, true))
        .push(Conv2d::new(ps, "dec1", 2 * w, w, 3, 1, 1, true))
        .push(BatchNorm::new(ps, "dec1_bn", w))
        .push(Relu::new("dec1_relu"))
        .push(ConvTranspose2d::new(ps, "up2", w, w, 2, 2, 0, true))
        .push(Relu::new("up2_relu"))
        .push(Conv2d::new(ps, "out", w, 3, 1, 1, 0, true));
    n
}

impl Autoencoder {
    /// Plans the whole training step for `cfg` with weights seeded by `seed`.
    pub fn new(gpu: &Gpu, cfg: AutoencoderCfg, seed: u64) -> Result<Self> {
        let mut ps = ParamSet::new();
        let mut net = network(&mut ps, cfg.width);
        let params = Params::allocate(gpu, ps, seed)?;
        let input = gpu.tensor("images", &[cfg.batch, 3, cfg.size, cfg.size])?;
        let mut ctx = Ctx::new(gpu, &params, true);
        let output = net.forward(&mut ctx, &input)?;
        let loss_t = ctx.act("loss", &[1])?;
        let d_out = ctx.act("d_output", &output.shape)?;
        let loss_plan = loss::l2_loss(gpu, &output, &input, &loss_t, &d_out, 1.0)?;
        net.backward(&mut ctx, &d_out)?;
        let mut body = Plan::new();
        body.extend(std::mem::take(&mut ctx.fwd));
        body.add(loss_plan);
        body.extend(std::mem::take(&mut ctx.bwd));
        let adam_cfg = AdamCfg { lr: cfg.lr, ..AdamCfg::default() };
        let reseed = std::mem::take(&mut ctx.reseed);
        let step = TrainStep::new(gpu, &params, body, loss_t, reseed, adam_cfg)?;
        Ok(Self { params, input, output, step })
    }
}

/// Smooth random images `[b, c, s, s]` in [-1, 1]: per channel a sum of three
/// random low-frequency plane waves (compressible, unlike white noise).
pub fn smooth_images(seed: u64, b: usize, c: usize, s: usize) -> Vec<f32> {
    let mut rng = Rng::new(seed);
    let mut out = Vec::with_capacity(b * c * s * s);
    for _ in 0..b * c {
        let waves: Vec<[f64; 4]> = (0..3)
            .map(|_| [rng.range(-3.0, 3.0), rng.range(-3.0, 3.0), rng.range(0.0, 6.3), rng.range(0.2, 0.4)])
            .collect();
        for y in 0..s {
            for x in 0..s {
                let (u, v) = (x as f64 / s as f64, y as f64 / s as f64);
                let val: f64 = waves.iter().map(|w| w[3] * (w[0] * u * 6.3 + w[1] * v * 6.3 + w[2]).sin()).sum();
                out.push(val as f32);
            }
        }
    }
    out
}
