//! The frozen ImageNet ResNet-18 of the perceptual loss, in torchvision's
//! layout and parameter names (`conv1.weight`, `bn1.running_var`,
//! `layer1.0.conv1.weight`, `layer2.0.downsample.0.weight`, ...; convolutions
//! without bias), up to `layer2`.
//!
//! The network is frozen: batch norm always runs in inference mode (running
//! statistics, whatever `ctx.train` says), and the backward computes the input
//! gradient only. It calls the conv / batch-norm kernels directly, so it
//! never writes parameter gradients; its parameters are best declared in a
//! [`ParamSet`] of their own (allocate a separate [`Params`] and plan with
//! [`ResNet18::plan_features_with`]) so that the trainer's zero-grad and Adam
//! never touch them. Inputs are in ImageNet-normalised space already (no
//! re-normalisation here).
//!
//! Shapes (input `[B, 3, H, W]`, width `w` = 64 in torchvision):
//! `relu1 = relu(bn1(conv1(x)))` `[B, w, H/2, W/2]`;
//! `layer1 = layer1(maxpool(relu1))` `[B, w, H/4, W/4]`;
//! `layer2` `[B, 2w, H/8, W/8]` (sizes rounded as PyTorch does).

use std::path::Path;

use crate::ensure_shape;
use crate::gpu::{GpuError, Result, Tensor};
use crate::nn::checkpoint::{self, CheckpointError, WeightsReport};
use crate::nn::{BufferId, Ctx, Init, ParamId, ParamSet, Params};
use crate::ops::{conv, elementwise as ew, loss, norm, pool};

/// The deepest stage a [`ResNet18`] builds (later stages are not declared).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum ResNetStage {
    /// `conv1`, `bn1`, relu: only `relu1`.
    Conv1,
    /// Up to `layer1` (after the max-pool).
    Layer1,
    /// Up to `layer2`.
    Layer2,
}

/// Which perceptual loss (SPEC section 1, "Loss").
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PerceptualKind {
    /// The paper: `weight * mean((f_pred - f_target)^2)` of the `layer2` output.
    PaperL2Layer2,
    /// The authors' code: `weight * (1/3) * sum over {relu1, layer1, layer2} of
    /// mean|f_pred - f_target|` (the mean of the three maps' mean L1 differences).
    CodeL1Three,
}

impl PerceptualKind {
    /// The stage a network must reach for this loss.
    pub fn needs(self) -> ResNetStage {
        ResNetStage::Layer2
    }
}

/// A bias-free convolution whose weight is frozen.
#[derive(Clone, Debug)]
struct FrozenConv {
    name: String,
    w: ParamId,
    k: usize,
    cfg: conv::Conv2dCfg,
}

impl FrozenConv {
    fn new(ps: &mut ParamSet, name: &str, cin: usize, cout: usize, k: usize, stride: usize, pad: usize) -> Self {
        let w = ps.param(&format!("{name}.weight"), &[cout, cin, k, k], Init::FanIn(cin * k * k));
        Self { name: name.into(), w, k, cfg: conv::Conv2dCfg { stride, pad } }
    }
    fn forward(&self, ctx: &mut Ctx, p: &Params, x: &Tensor) -> Result<Tensor> {
        ensure_shape!(x.shape.len() == 4, &self.name, "input '{}' must be [N,C,H,W], got {:?}", x.name, x.shape);
        let w = p.value(self.w);
        let (oh, ow) =
            (conv::conv2d_out_size(x.shape[2], self.k, self.cfg), conv::conv2d_out_size(x.shape[3], self.k, self.cfg));
        let y = ctx.act(&format!("{}.out", self.name), &[x.shape[0], w.shape[0], oh, ow])?;
        ctx.fwd.add(conv::conv2d_forward(ctx.gpu, x, w, None, &y, self.cfg)?);
        Ok(y)
    }
    fn backward(&self, ctx: &mut Ctx, p: &Params, x_shape: &[usize], d_y: &Tensor) -> Result<Tensor> {
        let d_x = ctx.act(&format!("{}.d_in", self.name), x_shape)?;
        ctx.bwd.add(conv::conv2d_backward_input(ctx.gpu, d_y, p.value(self.w), &d_x, self.cfg)?);
        Ok(d_x)
    }
}

/// Batch norm in inference mode (running statistics), frozen.
#[derive(Clone, Debug)]
struct FrozenBn {
    name: String,
    gamma: ParamId,
    beta: ParamId,
    mean: BufferId,
    var: BufferId,
    cfg: norm::BnCfg,
}

impl FrozenBn {
    fn new(ps: &mut ParamSet, name: &str, c: usize) -> Self {
        Self {
            name: name.into(),
            gamma: ps.param(&format!("{name}.weight"), &[c], Init::Const(1.0)),
            beta: ps.param(&format!("{name}.bias"), &[c], Init::Const(0.0)),
            mean: ps.buffer(&format!("{name}.running_mean"), &[c], Init::Const(0.0)),
            var: ps.buffer(&format!("{name}.running_var"), &[c], Init::Const(1.0)),
            cfg: norm::BnCfg::default(),
        }
    }
    fn forward(&self, ctx: &mut Ctx, p: &Params, x: &Tensor) -> Result<Tensor> {
        let y = ctx.act(&format!("{}.out", self.name), &x.shape)?;
        let (g, b, m, v) = (p.value(self.gamma), p.value(self.beta), p.buffer(self.mean), p.buffer(self.var));
        ctx.fwd.add(norm::batch_norm_forward_eval(ctx.gpu, x, g, b, m, v, &y, &self.cfg)?);
        Ok(y)
    }
    fn backward(&self, ctx: &mut Ctx, p: &Params, d_y: &Tensor) -> Result<Tensor> {
        let d_x = ctx.act(&format!("{}.d_in", self.name), &d_y.shape)?;
        let (g, v) = (p.value(self.gamma), p.buffer(self.var));
        ctx.bwd.add(norm::batch_norm_backward_eval(ctx.gpu, d_y, g, v, &d_x, &self.cfg)?);
        Ok(d_x)
    }
}

fn relu_fwd(ctx: &mut Ctx, name: &str, x: &Tensor) -> Result<Tensor> {
    let y = ctx.act(&format!("{name}.out"), &x.shape)?;
    ctx.fwd.add(ew::relu_forward(ctx.gpu, x, &y)?);
    Ok(y)
}

fn relu_bwd(ctx: &mut Ctx, name: &str, y: &Tensor, d_y: &Tensor) -> Result<Tensor> {
    let d_x = ctx.act(&format!("{name}.d_in"), &y.shape)?;
    ctx.bwd.add(ew::relu_backward(ctx.gpu, y, d_y, &d_x)?);
    Ok(d_x)
}

/// torchvision's `BasicBlock`: conv3x3-bn-relu-conv3x3-bn, plus the shortcut
/// (identity, or `downsample` = conv1x1 stride s + bn), then relu.
#[derive(Clone, Debug)]
struct BasicBlock {
    name: String,
    conv1: FrozenConv,
    bn1: FrozenBn,
    conv2: FrozenConv,
    bn2: FrozenBn,
    down: Option<(FrozenConv, FrozenBn)>,
}

/// What a block's backward needs from its forward.
#[derive(Clone, Debug)]
struct BlockTape {
    x_shape: Vec<usize>,
    r1: Tensor,
    out: Tensor,
}

impl BasicBlock {
    fn new(ps: &mut ParamSet, name: &str, cin: usize, cout: usize, stride: usize) -> Self {
        let down = (stride != 1 || cin != cout).then(|| {
            (
                FrozenConv::new(ps, &format!("{name}.downsample.0"), cin, cout, 1, stride, 0),
                FrozenBn::new(ps, &format!("{name}.downsample.1"), cout),
            )
        });
        Self {
            name: name.into(),
            conv1: FrozenConv::new(ps, &format!("{name}.conv1"), cin, cout, 3, stride, 1),
            bn1: FrozenBn::new(ps, &format!("{name}.bn1"), cout),
            conv2: FrozenConv::new(ps, &format!("{name}.conv2"), cout, cout, 3, 1, 1),
            bn2: FrozenBn::new(ps, &format!("{name}.bn2"), cout),
            down,
        }
    }
    fn forward(&self, ctx: &mut Ctx, p: &Params, x: &Tensor) -> Result<(Tensor, BlockTape)> {
        let h = self.conv1.forward(ctx, p, x)?;
        let h = self.bn1.forward(ctx, p, &h)?;
        let r1 = relu_fwd(ctx, &format!("{}.relu1", self.name), &h)?;
        let h = self.conv2.forward(ctx, p, &r1)?;
        let main = self.bn2.forward(ctx, p, &h)?;
        let short = match &self.down {
            Some((c, b)) => {
                let s = c.forward(ctx, p, x)?;
                b.forward(ctx, p, &s)?
            }
            None => x.clone(),
        };
        let sum = ctx.act(&format!("{}.sum", self.name), &main.shape)?;
        ctx.fwd.add(ew::add(ctx.gpu, &main, &short, &sum)?);
        let out = relu_fwd(ctx, &format!("{}.relu2", self.name), &sum)?;
        Ok((out.clone(), BlockTape { x_shape: x.shape.clone(), r1, out }))
    }
    /// The gradient fans out to the main path and the shortcut; the two
    /// input gradients are summed with `accumulate`.
    fn backward(&self, ctx: &mut Ctx, p: &Params, t: &BlockTape, d_out: &Tensor) -> Result<Tensor> {
        let d_sum = relu_bwd(ctx, &format!("{}.relu2", self.name), &t.out, d_out)?;
        let d = self.bn2.backward(ctx, p, &d_sum)?;
        let d = self.conv2.backward(ctx, p, &t.r1.shape, &d)?;
        let d = relu_bwd(ctx, &format!("{}.relu1", self.name), &t.r1, &d)?;
        let d = self.bn1.backward(ctx, p, &d)?;
        let d_x = self.conv1.backward(ctx, p, &t.x_shape, &d)?;
        match &self.down {
            Some((c, b)) => {
                let ds = b.backward(ctx, p, &d_sum)?;
                let ds = c.backward(ctx, p, &t.x_shape, &ds)?;
                ctx.bwd.add(ew::accumulate(ctx.gpu, &ds, &d_x)?);
            }
            None => {
                ctx.bwd.add(ew::accumulate(ctx.gpu, &d_sum, &d_x)?);
            }
        }
        Ok(d_x)
    }
}

/// The frozen torchvision ResNet-18 up to a stage (declared names are
/// `prefix + torchvision name`).
#[derive(Clone, Debug)]
pub struct ResNet18 {
    pub prefix: String,
    pub width: usize,
    pub up_to: ResNetStage,
    conv1: FrozenConv,
    bn1: FrozenBn,
    layer1: Vec<BasicBlock>,
    layer2: Vec<BasicBlock>,
}

/// The planned feature maps of one forward, plus what its backward needs.
/// A stage beyond the network's `up_to` is `None`.
#[derive(Clone, Debug)]
pub struct Features {
    /// `relu(bn1(conv1(x)))`: `[B, w, H1, W1]`, `H1 = (H - 1) / 2 + 1`.
    pub relu1: Tensor,
    /// After the max-pool and `layer1`: `[B, w, H2, W2]`, `H2 = (H1 - 1) / 2 + 1`.
    pub layer1: Option<Tensor>,
    /// After `layer2`: `[B, 2w, H3, W3]`, `H3 = (H2 - 1) / 2 + 1`.
    pub layer2: Option<Tensor>,
    x_shape: Vec<usize>,
    pool_argmax: Option<Tensor>,
    tapes1: Vec<BlockTape>,
    tapes2: Vec<BlockTape>,
}

/// Gradients of a loss with respect to the feature maps (`None`: no term).
#[derive(Clone, Debug, Default)]
pub struct FeatureGrads {
    pub d_relu1: Option<Tensor>,
    pub d_layer1: Option<Tensor>,
    pub d_layer2: Option<Tensor>,
}

const POOL: pool::MaxPoolCfg = pool::MaxPoolCfg { kernel: 3, stride: 2, pad: 1 };

impl ResNet18 {
    /// Declares the parameters (`{prefix}conv1.weight`, ...; pass `""` for
    /// torchvision's exact names, or e.g. `"percep."`). `width` = 64 is
    /// torchvision's ResNet-18 (layer2 has `2 * width` channels).
    pub fn new(ps: &mut ParamSet, prefix: &str, width: usize, up_to: ResNetStage) -> Self {
        let w = width;
        let conv1 = FrozenConv::new(ps, &format!("{prefix}conv1"), 3, w, 7, 2, 3);
        let bn1 = FrozenBn::new(ps, &format!("{prefix}bn1"), w);
        let mut layer1 = Vec::new();
        let mut layer2 = Vec::new();
        if up_to >= ResNetStage::Layer1 {
            for i in 0..2 {
                layer1.push(BasicBlock::new(ps, &format!("{prefix}layer1.{i}"), w, w, 1));
            }
        }
        if up_to >= ResNetStage::Layer2 {
            layer2.push(BasicBlock::new(ps, &format!("{prefix}layer2.0"), w, 2 * w, 2));
            layer2.push(BasicBlock::new(ps, &format!("{prefix}layer2.1"), 2 * w, 2 * w, 1));
        }
        Self { prefix: prefix.into(), width, up_to, conv1, bn1, layer1, layer2 }
    }

    /// Loads torchvision-named weights (see `tools/convert_torchvision.py`)
    /// from a safetensors file into `params`; file names map to
    /// `prefix + name`. Tensors of later stages (`layer3.*`, `fc.*`,
    /// `*.num_batches_tracked`) are reported as unused; any parameter of this
    /// network missing from the file is an error.
    pub fn load(&self, gpu: &crate::gpu::Gpu, path: &Path, params: &Params) -> checkpoint::Result<WeightsReport> {
        let report = checkpoint::load_weights(gpu, path, params, &[("", self.prefix.as_str())])?;
        // Only this network's names count (another network may share the prefix "").
        let ours = |n: &String| {
            n.strip_prefix(self.prefix.as_str())
                .is_some_and(|r| ["conv1.", "bn1.", "layer1.", "layer2."].iter().any(|s| r.starts_with(s)))
        };
        let missing: Vec<String> = report.missing.iter().filter(|n| ours(n)).cloned().collect();
        if !missing.is_empty() {
            return Err(CheckpointError::Mismatch {
                path: path.display().to_string(),
                message: format!(
                    "the ResNet-18 weights lack {} tensors ({}...); convert torchvision's resnet18 .pth with tools/convert_torchvision.py",
                    missing.len(),
                    missing[..missing.len().min(4)].join(", ")
                ),
            });
        }
        Ok(report)
    }

    /// [`Self::plan_features_with`] with the parameters of `ctx`.
    pub fn plan_features(&self, ctx: &mut Ctx, x: &Tensor) -> Result<Features> {
        let p = ctx.params;
        self.plan_features_with(ctx, p, x)
    }

    /// Plans the forward of `x` `[B, 3, H, W]` (ImageNet-normalised) into
    /// `ctx.fwd`, with the weights in `params` (may differ from `ctx.params`).
    /// Batch norm runs in inference mode whatever `ctx.train` is.
    pub fn plan_features_with(&self, ctx: &mut Ctx, params: &Params, x: &Tensor) -> Result<Features> {
        let op = format!("{}resnet18", self.prefix);
        ensure_shape!(
            x.shape.len() == 4 && x.shape[1] == 3,
            &op,
            "input '{}' must be [B,3,H,W], got {:?}",
            x.name,
            x.shape
        );
        let h = self.conv1.forward(ctx, params, x)?;
        let h = self.bn1.forward(ctx, params, &h)?;
        let relu1 = relu_fwd(ctx, &format!("{}relu", self.prefix), &h)?;
        let mut f = Features {
            relu1: relu1.clone(),
            layer1: None,
            layer2: None,
            x_shape: x.shape.clone(),
            pool_argmax: None,
            tapes1: vec![],
            tapes2: vec![],
        };
        if self.up_to < ResNetStage::Layer1 {
            return Ok(f);
        }
        let o = |s: usize| (s + 2 * POOL.pad - POOL.kernel) / POOL.stride + 1;
        ensure_shape!(relu1.shape[2] >= 2 && relu1.shape[3] >= 2, &op, "input {:?} is too small", x.shape);
        let shape = [relu1.shape[0], relu1.shape[1], o(relu1.shape[2]), o(relu1.shape[3])];
        let mut h = ctx.act(&format!("{}maxpool.out", self.prefix), &shape)?;
        let am = ctx.act(&format!("{}maxpool.argmax", self.prefix), &shape)?;
        ctx.fwd.add(pool::maxpool2d_forward(ctx.gpu, &relu1, &h, &am, POOL)?);
        f.pool_argmax = Some(am);
        for b in &self.layer1 {
            let (y, t) = b.forward(ctx, params, &h)?;
            f.tapes1.push(t);
            h = y;
        }
        f.layer1 = Some(h.clone());
        if self.up_to < ResNetStage::Layer2 {
            return Ok(f);
        }
        for b in &self.layer2 {
            let (y, t) = b.forward(ctx, params, &h)?;
            f.tapes2.push(t);
            h = y;
        }
        f.layer2 = Some(h);
        Ok(f)
    }

    /// [`Self::backward_features_with`] with the parameters of `ctx`.
    pub fn backward_features(&self, ctx: &mut Ctx, f: &Features, g: &FeatureGrads) -> Result<Tensor> {
        let p = ctx.params;
        self.backward_features_with(ctx, p, f, g)
    }

    /// Plans (into `ctx.bwd`) the input gradient `d_x` `[B, 3, H, W]` (newly
    /// allocated) from the gradients of the feature maps of `f` (at least one;
    /// those given are summed in where their stage is reached). Writes no
    /// parameter gradients.
    pub fn backward_features_with(
        &self,
        ctx: &mut Ctx,
        params: &Params,
        f: &Features,
        g: &FeatureGrads,
    ) -> Result<Tensor> {
        let op = format!("{}resnet18.backward", self.prefix);
        let check = |d: &Option<Tensor>, t: &Option<Tensor>, what: &str| -> Result<()> {
            if let Some(d) = d {
                let t = t.as_ref().ok_or_else(|| GpuError::Shape {
                    op: op.clone(),
                    message: format!("gradient of {what} given but the network stops before {what}"),
                })?;
                ensure_shape!(d.shape == t.shape, &op, "d_{what} is {:?}, {what} is {:?}", d.shape, t.shape);
            }
            Ok(())
        };
        check(&g.d_layer2, &f.layer2, "layer2")?;
        check(&g.d_layer1, &f.layer1, "layer1")?;
        check(&g.d_relu1, &Some(f.relu1.clone()), "relu1")?;
        // `cur`: the gradient flowing down, owned by this plan (so summing
        // into it never changes the caller's tensors).
        let mut cur: Option<Tensor> = None;
        let add_in = |ctx: &mut Ctx, cur: Option<Tensor>, d: &Option<Tensor>, name: &str| -> Result<Option<Tensor>> {
            match (cur, d) {
                (Some(c), Some(d)) => {
                    ctx.bwd.add(ew::accumulate(ctx.gpu, d, &c)?);
                    Ok(Some(c))
                }
                (Some(c), None) => Ok(Some(c)),
                (None, Some(d)) => {
                    let c = ctx.act(&format!("{}{name}.d_total", self.prefix), &d.shape)?;
                    ctx.bwd.add(ew::copy(ctx.gpu, d, &c)?);
                    Ok(Some(c))
                }
                (None, None) => Ok(None),
            }
        };
        cur = add_in(ctx, cur, &g.d_layer2, "layer2")?;
        for (b, t) in self.layer2.iter().zip(&f.tapes2).rev() {
            if let Some(c) = cur {
                cur = Some(b.backward(ctx, params, t, &c)?);
            }
        }
        cur = add_in(ctx, cur, &g.d_layer1, "layer1")?;
        for (b, t) in self.layer1.iter().zip(&f.tapes1).rev() {
            if let Some(c) = cur {
                cur = Some(b.backward(ctx, params, t, &c)?);
            }
        }
        if let (Some(c), Some(am)) = (cur.clone(), &f.pool_argmax) {
            let d = ctx.act(&format!("{}maxpool.d_in", self.prefix), &f.relu1.shape)?;
            ctx.bwd.add(pool::maxpool2d_backward(ctx.gpu, &c, am, &d, POOL)?);
            cur = Some(d);
        }
        cur = add_in(ctx, cur, &g.d_relu1, "relu1")?;
        let c = cur.ok_or_else(|| GpuError::Shape { op: op.clone(), message: "no feature gradient given".into() })?;
        let d = relu_bwd(ctx, &format!("{}relu", self.prefix), &f.relu1, &c)?;
        let d = self.bn1.backward(ctx, params, &d)?;
        self.conv1.backward(ctx, params, &f.x_shape, &d)
    }
}

/// Plans the perceptual loss between two feature sets into `ctx.fwd`
/// (after both forwards): returns the loss `[1]` (weight included) and the
/// gradients with respect to `pred`'s maps (the target gets none), to pass
/// to [`ResNet18::backward_features`].
pub fn perceptual_loss(
    ctx: &mut Ctx,
    pred: &Features,
    target: &Features,
    kind: PerceptualKind,
    weight: f32,
) -> Result<(Tensor, FeatureGrads)> {
    let op = "perceptual_loss";
    let pair = |a: &Option<Tensor>, b: &Option<Tensor>, what: &str| -> Result<(Tensor, Tensor)> {
        match (a, b) {
            (Some(a), Some(b)) => {
                ensure_shape!(a.shape == b.shape, op, "{what}: pred {:?} vs target {:?}", a.shape, b.shape);
                Ok((a.clone(), b.clone()))
            }
            _ => {
                Err(GpuError::Shape { op: op.into(), message: format!("needs {what}: build the ResNet up to layer2") })
            }
        }
    };
    let l2 = pair(&pred.layer2, &target.layer2, "layer2")?;
    let total = ctx.act("perceptual.loss", &[1])?;
    let mut g = FeatureGrads::default();
    match kind {
        PerceptualKind::PaperL2Layer2 => {
            let d = ctx.act("perceptual.d_layer2", &l2.0.shape)?;
            ctx.fwd.add(loss::l2_loss(ctx.gpu, &l2.0, &l2.1, &total, &d, weight)?);
            g.d_layer2 = Some(d);
        }
        PerceptualKind::CodeL1Three => {
            let l1 = pair(&pred.layer1, &target.layer1, "layer1")?;
            let r = (pred.relu1.clone(), target.relu1.clone());
            let w = weight / 3.0;
            let mut terms = Vec::new();
            for (i, ((p, t), name)) in [(r, "relu1"), (l1, "layer1"), (l2, "layer2")].into_iter().enumerate() {
                let d = ctx.act(&format!("perceptual.d_{name}"), &p.shape)?;
                let out = if i == 0 { total.clone() } else { ctx.act(&format!("perceptual.loss_{name}"), &[1])? };
                ctx.fwd.add(loss::l1_loss(ctx.gpu, &p, &t, &out, &d, w)?);
                if i > 0 {
                    terms.push(out);
                }
                match i {
                    0 => g.d_relu1 = Some(d),
                    1 => g.d_layer1 = Some(d),
                    _ => g.d_layer2 = Some(d),
                }
            }
            for t in &terms {
                ctx.fwd.add(ew::accumulate(ctx.gpu, t, &total)?);
            }
        }
    }
    Ok((total, g))
}
