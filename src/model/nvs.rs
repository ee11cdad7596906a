//! The novel-view-synthesis network of stage one (SPEC section 1; the authors'
//! code variant of the up-blocks).
//!
//! # Shapes (batch B, image side S, widths w0..w3 = [64, 128, 256, 512] / feature_scale, s = S / 8)
//! - encoder: 4 stages of 2 x (conv3x3 pad 1 -> BN -> ReLU), 2x2 max-pool after
//!   stages 1-3: `images [B,3,S,S] -> [B,w3,s,s]`, flattened to `[B, w3 s^2]`.
//! - geometry head: Linear(w3 s^2 -> 3N) + Dropout (no activation) -> points `[B,N,3]`.
//! - appearance head: Linear(w3 s^2 -> A) + Dropout + ReLU (`appearance_relu`;
//!   without it the head is linear, so its units cannot die) -> `[B,A]`; sample `i`
//!   uses the appearance vector of sample `perm[i]` (the appearance swap).
//!   A = 0 (the "no appearance" ablation): no head, no swap, no tiling.
//! - latent rotation `P' = P R^T` (`ops::rotate`), flattened to `[B, 3N]`. With
//!   `no_3d_latent` the geometry vector is not rotated; the 9 entries of `R`
//!   (row-major) are concatenated to it instead: `[B, 3N + 9]` (Tatarchenko-style).
//! - decoder: Linear(-> (w3 - A) s^2) + Dropout + ReLU -> `[B, w3-A, s, s]`;
//!   concatenated (decoder features first) with the swapped appearance as a
//!   map `[B,A,s,s]` -> `[B,w3,s,s]`: tiled (`appearance_map = "tile"`, the
//!   paper and the authors' code) or through its own Linear(A -> A s^2) + ReLU
//!   (`"linear"`, `appearance_fc`), so that it can place colours in space.
//!   With `bottleneck_norm`, a BatchNorm over these w3 channels
//!   (`bottleneck.bn`) follows.
//! - 3 up-blocks w3 -> w2 -> w1 -> w0: upsample x2 (bilinear align_corners=true,
//!   or ConvTranspose2d 2x2 stride 2 keeping the channels), conv3x3-BN-ReLU,
//!   2 x (conv3x3-ReLU) -> `[B,w0,S,S]`.
//! - background "fused": background `[B,3,S,S]` -> 2 x (conv3x3-BN-ReLU) (3 -> w0),
//!   concatenated after the last up-block's conv3x3-BN-ReLU (`[B,2 w0,S,S]`);
//!   that block's two conv3x3-ReLU follow the concatenation (2 w0 -> w0 -> w0,
//!   no batch norm; the authors' code, `unetUp`), then conv1x1 (w0 -> 3).
//!   Background "none": the last up-block is complete and the conv1x1 reads
//!   it. No output activation (normalised image space).
//!
//! # Parameter names (PyTorch-style)
//! `encoder.{1..4}.conv{1,2}.{weight,bias}`, `encoder.{1..4}.bn{1,2}.{weight,bias,running_mean,running_var}`,
//! `geometry.*`, `appearance.*`, `decoder_fc.*`, `decoder.{1..3}.up.*` (transposed
//! up-sampling only), `decoder.{1..3}.conv{1,2,3}.*`, `decoder.{1..3}.bn1.*`,
//! `appearance_fc.*` (`appearance_map = "linear"` only), `bottleneck.bn.*` (`bottleneck_norm` only),
//! `background.conv{1,2}.*`, `background.bn{1,2}.*`, `fusion.conv{1,2}.*` (background
//! "fused"; `decoder.3` then has only `conv1` / `bn1`), `output.*`.
//!
//! Row-split Linear layers: a Linear whose weight `[out, in]` would exceed the
//! storage-binding limit (e.g. the geometry head at S = 128: 65536 x 600 floats)
//! is declared as row blocks `NAME.weight.part{k}` `[rows_k, in]` and
//! `NAME.bias.part{k}` `[rows_k]`, k = 0, 1, ..., in row order: PyTorch's
//! `NAME.weight` is `cat([part0, part1, ...], dim 0)` (likewise the bias). A Linear
//! that fits keeps the plain names `NAME.weight` / `NAME.bias`.
//!
//! # Appearance swap
//! Implemented as a product with a one-hot matrix `Pm [B,B]` (`Pm[i, perm[i]] = 1`):
//! `a_swapped = Pm a`, backward `d_a = Pm^T d_a_swapped` (sums when an index is
//! used twice). [`NvsInputs::write_perm`] fills both matrices from `perm: &[u32]`.

use serde::{Deserialize, Serialize};

use crate::ensure_shape;
use crate::gpu::{Gpu, GpuError, Result, Tensor};
use crate::nn::layers::{
    BatchNorm, Conv2d, ConvBn, ConvTranspose2d, Dropout, Layer, MaxPool, Relu, Sequential, Upsample,
};
use crate::nn::{Ctx, Init, ParamId, ParamSet};
use crate::ops::{elementwise as ew, matmul, rotate};

/// How the decoder upsamples.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Upsampling {
    /// Bilinear (align_corners = true) in all three up-blocks (the authors' code).
    Bilinear,
    /// Bilinear in the first up-block, ConvTranspose2d 2x2 stride 2 in the others (paper text).
    BilinearThenTransposed,
}

/// How the (swapped) appearance vector becomes the bottleneck's A channels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AppearanceMap {
    /// The vector repeated at every position (the paper and the authors' code).
    Tile,
    /// Linear(A -> A s^2) + ReLU, reshaped to `[A, s, s]`: a map that can differ
    /// from place to place (e.g. the colour of the shirt where the torso
    /// usually is), learned like the geometry's `decoder_fc`.
    Linear,
}

/// How the target view's background enters the decoder.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Background {
    /// Background through its own block, fused before the output conv.
    Fused,
    /// No background input.
    None,
}

/// The network's configuration (TOML table, unknown keys rejected).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NvsConfig {
    /// Image side S (pixels, a multiple of 8): 64 (demo), 128 (paper).
    pub size: usize,
    /// Divides the widths [64, 128, 256, 512] (must divide 64): 2 -> [32, 64, 128, 256].
    pub feature_scale: usize,
    /// Number of 3-D latent points N.
    pub points: usize,
    /// Appearance vector size A (A < w3; A <= w3 / 2 recommended; 0: no
    /// appearance space, the "no appearance" ablation: no appearance head, the
    /// decoder fills all w3 bottleneck channels).
    pub appearance: usize,
    /// Dropout probability of the three Linear heads, in [0, 1).
    pub dropout: f32,
    /// The appearance head ends in a ReLU (the paper and the authors' code);
    /// false: it is linear, so none of its units can die.
    pub appearance_relu: bool,
    /// A BatchNorm (no ReLU) over the bottleneck's w3 channels after the
    /// appearance is concatenated (neither in the paper nor in the authors'
    /// code), so both parts reach the up-blocks on one scale. Without it
    /// nothing bounds the decoder features' scale (the batch norms after them
    /// make the output blind to it): with the demo config their RMS grows
    /// from about 3 to 50-70 in 2000 steps, 5-7 times the appearance's.
    pub bottleneck_norm: bool,
    /// How the appearance vector enters the bottleneck (`tile` or `linear`).
    pub appearance_map: AppearanceMap,
    pub upsampling: Upsampling,
    pub background: Background,
    /// Ablation: plain latent vector, rotation entries as an extra decoder input.
    pub no_3d_latent: bool,
}

impl Default for NvsConfig {
    fn default() -> Self {
        Self {
            size: 64,
            feature_scale: 2,
            points: 200,
            appearance: 128,
            dropout: 0.3,
            appearance_relu: true,
            bottleneck_norm: false,
            appearance_map: AppearanceMap::Tile,
            upsampling: Upsampling::Bilinear,
            background: Background::Fused,
            no_3d_latent: false,
        }
    }
}

/// A configuration error naming the field and how to fix it.
#[derive(Debug, thiserror::Error)]
#[error("model config: field '{field}': {message}")]
pub struct NvsConfigError {
    pub field: String,
    pub message: String,
}

impl NvsConfig {
    /// Widths [w0, w1, w2, w3] = [64, 128, 256, 512] / feature_scale.
    pub fn widths(&self) -> [usize; 4] {
        let f = self.feature_scale.max(1);
        [64 / f, 128 / f, 256 / f, 512 / f]
    }

    /// Checks every field (not whether the network fits the adapter: the
    /// trainer reports that when it builds it); the error names the field and a fix.
    pub fn validate(&self) -> std::result::Result<(), NvsConfigError> {
        let err = |field: &str, message: String| Err(NvsConfigError { field: field.into(), message });
        if self.size < 8 || !self.size.is_multiple_of(8) || self.size > MAX_SIZE {
            return err(
                "size",
                format!("{} is not a multiple of 8 in 8..={MAX_SIZE} (use e.g. 64 or 128, the paper's)", self.size),
            );
        }
        if self.feature_scale == 0 || 64 % self.feature_scale != 0 {
            return err(
                "feature_scale",
                format!("{} does not divide 64 (use 1, 2, 4, 8, 16, 32 or 64)", self.feature_scale),
            );
        }
        if self.points == 0 {
            return err("points", "must be at least 1 (the paper uses 200)".into());
        }
        let w3 = self.widths()[3];
        if self.appearance >= w3 {
            return err(
                "appearance",
                format!(
                    "{} must be in 0..{w3} (the bottleneck width w3 = 512 / feature_scale = {w3} holds the appearance \
                     and w3 - A decoder channels; 0 = no appearance space); use at most w3 / 2 = {}",
                    self.appearance,
                    w3 / 2
                ),
            );
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return err("dropout", format!("{} is not in [0, 1)", self.dropout));
        }
        Ok(())
    }
}

/// The largest crop side accepted (`model.size`); the paper's is 128.
pub const MAX_SIZE: usize = 1024;

/// Tensors the trainer fills each step (allocated by [`NvsInputs::new`]).
pub struct NvsInputs {
    /// Input view `[B, 3, S, S]`, normalised image space.
    pub images: Tensor,
    /// Background of the target view `[B, 3, S, S]` (unused with background "none").
    pub backgrounds: Tensor,
    /// Rotation from the input to the target view `R_ij` `[B, 3, 3]` row-major.
    pub rotations: Tensor,
    /// One-hot appearance source matrix `[B, B]`: row i has a 1 at column perm[i].
    pub appearance_perm: Tensor,
    /// Its transpose `[B, B]` (for the backward).
    pub appearance_perm_t: Tensor,
}

impl NvsInputs {
    /// Allocates the inputs for `batch` samples of side `size`; the appearance
    /// permutation starts as the identity.
    pub fn new(gpu: &Gpu, batch: usize, size: usize) -> Result<Self> {
        let s = Self {
            images: gpu.tensor("nvs.images", &[batch, 3, size, size])?,
            backgrounds: gpu.tensor("nvs.backgrounds", &[batch, 3, size, size])?,
            rotations: gpu.tensor("nvs.rotations", &[batch, 3, 3])?,
            appearance_perm: gpu.tensor("nvs.appearance_perm", &[batch, batch])?,
            appearance_perm_t: gpu.tensor("nvs.appearance_perm_t", &[batch, batch])?,
        };
        let id: Vec<u32> = (0..batch as u32).collect();
        s.write_perm(gpu, &id)?;
        Ok(s)
    }

    /// Batch size B.
    pub fn batch(&self) -> usize {
        self.images.shape[0]
    }

    /// Sets the appearance source of each sample: sample i uses the appearance
    /// vector of sample `perm[i]` (each entry < B; need not be a permutation).
    pub fn write_perm(&self, gpu: &Gpu, perm: &[u32]) -> Result<()> {
        let b = self.batch();
        ensure_shape!(
            perm.len() == b,
            "nvs.write_perm",
            "perm has {} entries, expected the batch size {b}",
            perm.len()
        );
        let mut m = vec![0f32; b * b];
        for (i, &j) in perm.iter().enumerate() {
            let j = j as usize;
            ensure_shape!(j < b, "nvs.write_perm", "perm[{i}] = {j} is not a batch index (< {b})");
            m[i * b + j] = 1.0;
        }
        self.write_appearance_matrix(gpu, &m)
    }

    /// Sets a general appearance mixing matrix `M [B, B]` (row-major): sample
    /// i uses `sum_j M[i, j] a_j` (e.g. a blend `(1 - t) a_i + t a_k`).
    pub fn write_appearance_matrix(&self, gpu: &Gpu, m: &[f32]) -> Result<()> {
        let b = self.batch();
        ensure_shape!(m.len() == b * b, "nvs.write_appearance_matrix", "{} entries, expected {b} x {b}", m.len());
        let mut mt = vec![0f32; b * b];
        for i in 0..b {
            for j in 0..b {
                mt[j * b + i] = m[i * b + j];
            }
        }
        gpu.write(&self.appearance_perm, m)?;
        gpu.write(&self.appearance_perm_t, &mt)
    }
}

/// Forward results (tensors written by the forward plan).
pub struct NvsOutputs {
    /// Synthesised target view `[B, 3, S, S]`, no output activation.
    pub output: Tensor,
    /// Geometry latent before the rotation `[B, N, 3]`.
    pub points: Tensor,
    /// Appearance vectors before the swap `[B, A]` (None when A = 0).
    pub appearance: Option<Tensor>,
    /// The bottleneck `[B, w3, s, s]` the up-blocks read (before
    /// `bottleneck.bn`): the decoder features (channels `0..w3 - A`) then the
    /// swapped appearance's map (`w3 - A..w3`).
    pub bottleneck: Tensor,
}

/// Input gradients (written by the backward plan only when
/// [`NvsModel::input_grad`] was set before planning; else unwritten).
pub struct NvsGrads {
    /// `[B, 3, S, S]`
    pub d_images: Tensor,
    /// `[B, 3, S, S]` (None with background "none").
    pub d_backgrounds: Option<Tensor>,
}

/// A Linear layer split into row blocks so each weight fits one storage binding.
struct SplitLinear {
    name: String,
    inp: usize,
    parts: Vec<(ParamId, ParamId, usize)>,
    x: Option<Tensor>,
    /// Concatenation intermediates (parts > 1): cat of parts 0..=k, k >= 1.
    cats: Vec<Tensor>,
}

impl SplitLinear {
    fn new(ps: &mut ParamSet, name: &str, inp: usize, out: usize, max_weight_bytes: u64) -> Self {
        let max_rows = ((max_weight_bytes / 4) as usize / inp.max(1)).max(1);
        let nparts = out.div_ceil(max_rows);
        let mut parts = Vec::new();
        if nparts <= 1 {
            let w = ps.param(&format!("{name}.weight"), &[out, inp], Init::FanIn(inp));
            let b = ps.param(&format!("{name}.bias"), &[out], Init::FanIn(inp));
            parts.push((w, b, out));
        } else {
            let rows = out.div_ceil(nparts);
            let mut done = 0;
            let mut k = 0;
            while done < out {
                let r = rows.min(out - done);
                let w = ps.param(&format!("{name}.weight.part{k}"), &[r, inp], Init::FanIn(inp));
                let b = ps.param(&format!("{name}.bias.part{k}"), &[r], Init::FanIn(inp));
                parts.push((w, b, r));
                done += r;
                k += 1;
            }
        }
        Self { name: name.into(), inp, parts, x: None, cats: vec![] }
    }

    fn forward(&mut self, ctx: &mut Ctx, x: &Tensor) -> Result<Tensor> {
        let n = x.shape[0];
        ensure_shape!(
            x.numel() == n * self.inp,
            &self.name,
            "input '{}' {:?} does not flatten to [{n}, {}]",
            x.name,
            x.shape,
            self.inp
        );
        let x2 = x.reshape(&[n, self.inp])?;
        let mut acc: Option<Tensor> = None;
        self.cats.clear();
        for (k, &(w, b, r)) in self.parts.iter().enumerate() {
            let y = ctx.act(&format!("{}.out{k}", self.name), &[n, r])?;
            let (wt, bt) = (ctx.params.value(w).clone(), ctx.params.value(b).clone());
            ctx.fwd.add(matmul::linear_forward(ctx.gpu, &x2, &wt, Some(&bt), &y)?);
            acc = Some(match acc {
                None => y,
                Some(a) => {
                    let c = ctx.act(&format!("{}.cat{k}", self.name), &[n, a.shape[1] + r])?;
                    ctx.fwd.add(ew::concat_channels(ctx.gpu, &a, &y, &c)?);
                    self.cats.push(c.clone());
                    c
                }
            });
        }
        self.x = Some(x2);
        acc.ok_or_else(|| GpuError::Shape { op: self.name.clone(), message: "no rows".into() })
    }

    fn backward(&mut self, ctx: &mut Ctx, d_y: &Tensor) -> Result<Tensor> {
        let x = self.x.clone().ok_or_else(|| GpuError::Shape {
            op: self.name.clone(),
            message: "backward planned before forward".into(),
        })?;
        let n = x.shape[0];
        // Peel the parts off the end of the concatenation.
        let mut d_parts: Vec<Tensor> = vec![d_y.clone(); self.parts.len()];
        let mut d_acc = d_y.clone();
        for k in (1..self.parts.len()).rev() {
            let r = self.parts[k].2;
            let prev = d_acc.shape[1] - r;
            let d_prev = ctx.act(&format!("{}.d_cat{k}", self.name), &[n, prev])?;
            let d_k = ctx.act(&format!("{}.d_out{k}", self.name), &[n, r])?;
            ctx.bwd.add(ew::split_channels(ctx.gpu, &d_acc, &d_prev, &d_k)?);
            d_parts[k] = d_k;
            d_acc = d_prev;
        }
        d_parts[0] = d_acc;
        let d_x = ctx.act(&format!("{}.d_in", self.name), &[n, self.inp])?;
        for (k, &(w, b, _)) in self.parts.iter().enumerate() {
            let (dw, db) = (ctx.params.grad(w).clone(), ctx.params.grad(b).clone());
            ctx.bwd.add(matmul::linear_backward_weight(ctx.gpu, &x, &d_parts[k], &dw, Some(&db))?);
            let wt = ctx.params.value(w).clone();
            if k == 0 {
                ctx.bwd.add(matmul::linear_backward_input(ctx.gpu, &d_parts[k], &wt, &d_x)?);
            } else {
                let t = ctx.act(&format!("{}.d_in{k}", self.name), &[n, self.inp])?;
                ctx.bwd.add(matmul::linear_backward_input(ctx.gpu, &d_parts[k], &wt, &t)?);
                ctx.bwd.add(ew::accumulate(ctx.gpu, &t, &d_x)?);
            }
        }
        Ok(d_x)
    }
}

/// Saved forward state for the backward.
struct Saved {
    inputs_rot: Tensor,
    perm_t: Tensor,
    batch: usize,
}

/// The planned network (one plan per batch size; call [`NvsModel::plan`] once
/// per [`Ctx`], then [`NvsModel::backward`]).
pub struct NvsModel {
    pub cfg: NvsConfig,
    /// Plan the gradients of the images and backgrounds too (tests; the
    /// trainer leaves it off and the first convs skip `d_x`). Set before `plan`.
    pub input_grad: bool,
    /// `encoder.1.conv1` and `bn1`, kept apart so its `d_x` can be skipped.
    encoder_first: ConvBn,
    encoder: Sequential,
    /// `background.conv1` and `bn1`, apart for the same reason.
    background_first: Option<ConvBn>,
    geometry: SplitLinear,
    geometry_drop: Dropout,
    /// None when A = 0.
    appearance: Option<SplitLinear>,
    appearance_drop: Dropout,
    appearance_relu: Relu,
    /// `appearance_fc` and its ReLU (`appearance_map = "linear"`, A > 0).
    appearance_fc: Option<(SplitLinear, Relu)>,
    decoder_fc: SplitLinear,
    decoder_drop: Dropout,
    decoder_relu: Relu,
    /// `bottleneck.bn` (with `bottleneck_norm`).
    bottleneck_bn: Option<BatchNorm>,
    up: Sequential,
    bg: Option<(Sequential, Sequential)>,
    output: Conv2d,
    saved: Option<Saved>,
}

fn conv3(ps: &mut ParamSet, name: &str, cin: usize, cout: usize) -> Conv2d {
    Conv2d::new(ps, name, cin, cout, 3, 1, 1, true)
}

/// `{prefix}.conv{j}` (3x3) then `{prefix}.bn{j}` with its ReLU, declared in that order.
fn conv_bn_relu(ps: &mut ParamSet, prefix: &str, j: usize, cin: usize, cout: usize) -> ConvBn {
    let conv = conv3(ps, &format!("{prefix}.conv{j}"), cin, cout);
    ConvBn::new(conv, BatchNorm::new(ps, &format!("{prefix}.bn{j}"), cout).with_relu())
}

impl NvsModel {
    /// Declares the parameters in `ps` (PyTorch-style names, see the module
    /// docs). `max_weight_bytes`: the largest weight one Linear part may have,
    /// normally `gpu.limits.max_storage_buffer_binding_size`.
    pub fn new(ps: &mut ParamSet, cfg: &NvsConfig, max_weight_bytes: u64) -> std::result::Result<Self, NvsConfigError> {
        cfg.validate()?;
        let w = cfg.widths();
        let s8 = cfg.size / 8;
        let flat = w[3] * s8 * s8;
        let mut encoder = Sequential::new();
        let mut cin = 3;
        let encoder_first = conv_bn_relu(ps, "encoder.1", 1, 3, w[0]);
        for (i, &wi) in w.iter().enumerate() {
            let p = format!("encoder.{}", i + 1);
            if i > 0 {
                encoder.push(conv_bn_relu(ps, &p, 1, cin, wi));
            }
            encoder.push(conv_bn_relu(ps, &p, 2, wi, wi));
            if i < 3 {
                encoder.push(MaxPool::new(&format!("{p}.pool"), 2, 2, 0));
            }
            cin = wi;
        }
        let n3 = 3 * cfg.points;
        let geometry = SplitLinear::new(ps, "geometry", flat, n3, max_weight_bytes);
        let appearance =
            (cfg.appearance > 0).then(|| SplitLinear::new(ps, "appearance", flat, cfg.appearance, max_weight_bytes));
        let dec_in = if cfg.no_3d_latent { n3 + 9 } else { n3 };
        let dec_c = w[3] - cfg.appearance;
        let decoder_fc = SplitLinear::new(ps, "decoder_fc", dec_in, dec_c * s8 * s8, max_weight_bytes);
        let appearance_fc = (cfg.appearance > 0 && cfg.appearance_map == AppearanceMap::Linear).then(|| {
            let fc = SplitLinear::new(ps, "appearance_fc", cfg.appearance, cfg.appearance * s8 * s8, max_weight_bytes);
            (fc, Relu::new("appearance_fc.relu"))
        });
        let bottleneck_bn = cfg.bottleneck_norm.then(|| BatchNorm::new(ps, "bottleneck.bn", w[3]));
        let fused = cfg.background == Background::Fused;
        let mut up = Sequential::new();
        for i in 0..3 {
            let (ci, co) = (w[3 - i], w[2 - i]);
            let p = format!("decoder.{}", i + 1);
            let transposed = cfg.upsampling == Upsampling::BilinearThenTransposed && i > 0;
            if transposed {
                up.push(ConvTranspose2d::new(ps, &format!("{p}.up"), ci, ci, 2, 2, 0, true));
            } else {
                up.push(Upsample::new(&format!("{p}.up"), 2, true));
            }
            up.push(conv_bn_relu(ps, &p, 1, ci, co));
            if i == 2 && fused {
                break; // its two conv-ReLU follow the fusion
            }
            for j in 2..=3 {
                up.push(conv3(ps, &format!("{p}.conv{j}"), co, co)).push(Relu::new(&format!("{p}.relu{j}")));
            }
        }
        let background_first = fused.then(|| conv_bn_relu(ps, "background", 1, 3, w[0]));
        let bg = fused.then(|| {
            let mut b = Sequential::new();
            b.push(conv_bn_relu(ps, "background", 2, w[0], w[0]));
            let mut f = Sequential::new();
            f.push(conv3(ps, "fusion.conv1", 2 * w[0], w[0]))
                .push(Relu::new("fusion.relu1"))
                .push(conv3(ps, "fusion.conv2", w[0], w[0]))
                .push(Relu::new("fusion.relu2"));
            (b, f)
        });
        let output = Conv2d::new(ps, "output", w[0], 3, 1, 1, 0, true);
        Ok(Self {
            cfg: cfg.clone(),
            input_grad: false,
            encoder_first,
            encoder,
            background_first,
            geometry,
            geometry_drop: Dropout::new("geometry.dropout", cfg.dropout),
            appearance,
            appearance_drop: Dropout::new("appearance.dropout", cfg.dropout),
            appearance_relu: Relu::new("appearance.relu"),
            appearance_fc,
            decoder_fc,
            decoder_drop: Dropout::new("decoder_fc.dropout", cfg.dropout),
            decoder_relu: Relu::new("decoder_fc.relu"),
            bottleneck_bn,
            up,
            bg,
            output,
            saved: None,
        })
    }

    /// Plans the forward into `ctx.fwd`. Input shapes must be as allocated by
    /// [`NvsInputs::new`] for `cfg.size`.
    pub fn plan(&mut self, ctx: &mut Ctx, input: &NvsInputs) -> Result<NvsOutputs> {
        let cfg = self.cfg.clone();
        let (b, s) = (input.batch(), cfg.size);
        let op = "nvs.plan";
        ensure_shape!(
            input.images.shape == [b, 3, s, s] && input.backgrounds.shape == [b, 3, s, s],
            op,
            "images {:?} / backgrounds {:?} must be [{b}, 3, {s}, {s}] (config size {s})",
            input.images.shape,
            input.backgrounds.shape
        );
        ensure_shape!(
            input.rotations.shape == [b, 3, 3],
            op,
            "rotations {:?} must be [{b}, 3, 3]",
            input.rotations.shape
        );
        self.encoder_first.conv.no_input_grad = !self.input_grad;
        if let Some(c) = self.background_first.as_mut() {
            c.conv.no_input_grad = !self.input_grad;
        }
        let w = cfg.widths();
        let s8 = s / 8;
        let (n, a) = (cfg.points, cfg.appearance);
        let h = self.encoder_first.forward(ctx, &input.images)?;
        let feat = self.encoder.forward(ctx, &h)?;
        let flat = feat.reshape(&[b, w[3] * s8 * s8])?;
        let g = self.geometry.forward(ctx, &flat)?;
        let g = self.geometry_drop.forward(ctx, &g)?;
        let points = g.reshape(&[b, n, 3])?;
        let app = match self.appearance.as_mut() {
            Some(head) => {
                let app = head.forward(ctx, &flat)?;
                let app = self.appearance_drop.forward(ctx, &app)?;
                Some(if cfg.appearance_relu { self.appearance_relu.forward(ctx, &app)? } else { app })
            }
            None => None,
        };
        let latent = if cfg.no_3d_latent {
            let r9 = input.rotations.reshape(&[b, 9])?;
            let l = ctx.act("nvs.latent", &[b, 3 * n + 9])?;
            ctx.fwd.add(ew::concat_channels(ctx.gpu, &g, &r9, &l)?);
            l
        } else {
            let r = ctx.act("nvs.rotated", &[b, n, 3])?;
            ctx.fwd.add(rotate::rotate_points_forward(ctx.gpu, &points, &input.rotations, &r)?);
            r.reshape(&[b, 3 * n])?
        };
        let d = self.decoder_fc.forward(ctx, &latent)?;
        let d = self.decoder_drop.forward(ctx, &d)?;
        let d = self.decoder_relu.forward(ctx, &d)?;
        let d4 = d.reshape(&[b, w[3] - a, s8, s8])?;
        let z = match &app {
            Some(app) => {
                let app_sw = ctx.act("nvs.appearance_swapped", &[b, a])?;
                ctx.fwd.add(matmul::matmul(ctx.gpu, &input.appearance_perm, app, &app_sw)?);
                let tiled = match self.appearance_fc.as_mut() {
                    Some((fc, relu)) => {
                        let m = fc.forward(ctx, &app_sw)?;
                        relu.forward(ctx, &m)?.reshape(&[b, a, s8, s8])?
                    }
                    None => {
                        let tiled = ctx.act("nvs.appearance_tiled", &[b, a, s8, s8])?;
                        ctx.fwd.add(ew::tile_spatial(ctx.gpu, &app_sw, &tiled)?);
                        tiled
                    }
                };
                let z = ctx.act("nvs.bottleneck", &[b, w[3], s8, s8])?;
                ctx.fwd.add(ew::concat_channels(ctx.gpu, &d4, &tiled, &z)?);
                z
            }
            None => d4,
        };
        let bottleneck = z.clone();
        let z = match self.bottleneck_bn.as_mut() {
            Some(bn) => bn.forward(ctx, &z)?,
            None => z,
        };
        let dec = self.up.forward(ctx, &z)?;
        let pre = match &mut self.bg {
            Some((bgb, fuse)) => {
                let first = self.background_first.as_mut().ok_or_else(|| GpuError::Shape {
                    op: "nvs.plan".into(),
                    message: "background block missing".into(),
                })?;
                let h = first.forward(ctx, &input.backgrounds)?;
                let bf = bgb.forward(ctx, &h)?;
                let c = ctx.act("nvs.fused_in", &[b, 2 * w[0], s, s])?;
                ctx.fwd.add(ew::concat_channels(ctx.gpu, &dec, &bf, &c)?);
                fuse.forward(ctx, &c)?
            }
            None => dec,
        };
        let output = self.output.forward(ctx, &pre)?;
        self.saved =
            Some(Saved { inputs_rot: input.rotations.clone(), perm_t: input.appearance_perm_t.clone(), batch: b });
        Ok(NvsOutputs { output, points, appearance: app, bottleneck })
    }

    /// Plans the encoder and the geometry head only, `images [B,3,S,S] ->
    /// points [B,N,3]`, into `ctx.fwd` (the pose stage's supervised baseline
    /// trains them end to end). A model is planned either this way or with
    /// [`NvsModel::plan`], not both.
    pub fn plan_points(&mut self, ctx: &mut Ctx, images: &Tensor) -> Result<Tensor> {
        let (b, s) = (images.shape[0], self.cfg.size);
        ensure_shape!(
            images.shape == [b, 3, s, s],
            "nvs.plan_points",
            "images {:?} must be [B, 3, {s}, {s}]",
            images.shape
        );
        let w = self.cfg.widths();
        self.encoder_first.conv.no_input_grad = true;
        let h = self.encoder_first.forward(ctx, images)?;
        let feat = self.encoder.forward(ctx, &h)?;
        let flat = feat.reshape(&[b, w[3] * (s / 8) * (s / 8)])?;
        let g = self.geometry.forward(ctx, &flat)?;
        let g = self.geometry_drop.forward(ctx, &g)?;
        g.reshape(&[b, self.cfg.points, 3])
    }

    /// Plans the backward of [`NvsModel::plan_points`] from `d_points [B,N,3]`
    /// into `ctx.bwd` (overwrites the encoder's and the geometry head's gradients).
    pub fn backward_points(&mut self, ctx: &mut Ctx, d_points: &Tensor) -> Result<()> {
        let (b, s) = (d_points.shape[0], self.cfg.size);
        let w = self.cfg.widths();
        let d_g = d_points.reshape(&[b, 3 * self.cfg.points])?;
        let d_g = self.geometry_drop.backward(ctx, &d_g)?;
        let d_flat = self.geometry.backward(ctx, &d_g)?;
        let d_feat = d_flat.reshape(&[b, w[3], s / 8, s / 8])?;
        let d_h = self.encoder.backward(ctx, &d_feat)?;
        self.encoder_first.backward(ctx, &d_h)?;
        Ok(())
    }

    /// Plans the backward into `ctx.bwd` from `d_output` `[B, 3, S, S]`;
    /// overwrites every parameter gradient. Call once after [`NvsModel::plan`].
    pub fn backward(&mut self, ctx: &mut Ctx, d_output: &Tensor) -> Result<NvsGrads> {
        let saved = self.saved.take().ok_or_else(|| GpuError::Shape {
            op: "nvs.backward".into(),
            message: "backward planned before plan (forward)".into(),
        })?;
        let cfg = self.cfg.clone();
        let (b, s) = (saved.batch, cfg.size);
        let w = cfg.widths();
        let s8 = s / 8;
        let (n, a) = (cfg.points, cfg.appearance);
        let d_pre = self.output.backward(ctx, d_output)?;
        let (d_dec, d_backgrounds) = match &mut self.bg {
            Some((bgb, fuse)) => {
                let d_c = fuse.backward(ctx, &d_pre)?;
                let d_dec = ctx.act("nvs.d_decoder_out", &[b, w[0], s, s])?;
                let d_bf = ctx.act("nvs.d_background_features", &[b, w[0], s, s])?;
                ctx.bwd.add(ew::split_channels(ctx.gpu, &d_c, &d_dec, &d_bf)?);
                let d_h = bgb.backward(ctx, &d_bf)?;
                let first = self.background_first.as_mut().ok_or_else(|| GpuError::Shape {
                    op: "nvs.backward".into(),
                    message: "background block missing".into(),
                })?;
                let d_bg = first.backward(ctx, &d_h)?;
                (d_dec, Some(d_bg))
            }
            None => (d_pre, None),
        };
        let d_z = self.up.backward(ctx, &d_dec)?;
        let d_z = match self.bottleneck_bn.as_mut() {
            Some(bn) => bn.backward(ctx, &d_z)?,
            None => d_z,
        };
        let (d_d4, d_app) = if a > 0 {
            let d_d4 = ctx.act("nvs.d_decoder_features", &[b, w[3] - a, s8, s8])?;
            let d_tiled = ctx.act("nvs.d_appearance_tiled", &[b, a, s8, s8])?;
            ctx.bwd.add(ew::split_channels(ctx.gpu, &d_z, &d_d4, &d_tiled)?);
            let d_app_sw = match self.appearance_fc.as_mut() {
                Some((fc, relu)) => {
                    let d_m = relu.backward(ctx, &d_tiled.reshape(&[b, a * s8 * s8])?)?;
                    fc.backward(ctx, &d_m)?
                }
                None => {
                    let d_app_sw = ctx.act("nvs.d_appearance_swapped", &[b, a])?;
                    ctx.bwd.add(ew::tile_spatial_backward(ctx.gpu, &d_tiled, &d_app_sw)?);
                    d_app_sw
                }
            };
            let d_app = ctx.act("nvs.d_appearance", &[b, a])?;
            ctx.bwd.add(matmul::matmul(ctx.gpu, &saved.perm_t, &d_app_sw, &d_app)?);
            (d_d4, Some(d_app))
        } else {
            (d_z, None)
        };
        let d_d = d_d4.reshape(&[b, (w[3] - a) * s8 * s8])?;
        let d_d = self.decoder_relu.backward(ctx, &d_d)?;
        let d_d = self.decoder_drop.backward(ctx, &d_d)?;
        let d_latent = self.decoder_fc.backward(ctx, &d_d)?;
        let d_g = if cfg.no_3d_latent {
            let d_g = ctx.act("nvs.d_geometry", &[b, 3 * n])?;
            let d_r = ctx.act("nvs.d_rotation_input", &[b, 9])?;
            ctx.bwd.add(ew::split_channels(ctx.gpu, &d_latent, &d_g, &d_r)?);
            d_g
        } else {
            let d_r = d_latent.reshape(&[b, n, 3])?;
            let d_p = ctx.act("nvs.d_points", &[b, n, 3])?;
            ctx.bwd.add(rotate::rotate_points_backward(ctx.gpu, &d_r, &saved.inputs_rot, &d_p)?);
            d_p.reshape(&[b, 3 * n])?
        };
        let d_g = self.geometry_drop.backward(ctx, &d_g)?;
        let d_flat = self.geometry.backward(ctx, &d_g)?;
        if let (Some(head), Some(d_app)) = (self.appearance.as_mut(), d_app) {
            let d_app = if cfg.appearance_relu { self.appearance_relu.backward(ctx, &d_app)? } else { d_app };
            let d_app = self.appearance_drop.backward(ctx, &d_app)?;
            let d_flat2 = head.backward(ctx, &d_app)?;
            ctx.bwd.add(ew::accumulate(ctx.gpu, &d_flat2, &d_flat)?);
        }
        let d_feat = d_flat.reshape(&[b, w[3], s8, s8])?;
        let d_h = self.encoder.backward(ctx, &d_feat)?;
        let d_images = self.encoder_first.backward(ctx, &d_h)?;
        Ok(NvsGrads { d_images, d_backgrounds })
    }
}
