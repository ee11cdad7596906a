//! Layers with planned forward / backward (llm.c style: the forward keeps the
//! tensors its backward needs). `forward` appends kernels to `ctx.fwd` and
//! returns the newly allocated output; `backward` appends kernels to
//! `ctx.bwd`, writes (overwrites) the parameter gradients and returns the
//! newly allocated input gradient `d_x`. Call `backward` in reverse order of
//! `forward`, once per forward.

use crate::ensure_shape;
use crate::gpu::{GpuError, Result, Tensor};
use crate::ops::norm::BnPartials;
use crate::ops::{conv, elementwise as ew, matmul, norm, pool, upsample};

use super::params::{BufferId, Init, ParamId, ParamSet};
use super::{BnRecord, Ctx};

/// A layer of a sequential network.
pub trait Layer {
    /// Plans the forward pass of `x`; returns the output tensor.
    fn forward(&mut self, ctx: &mut Ctx, x: &Tensor) -> Result<Tensor>;
    /// Plans the backward pass from `d_y`; returns `d_x` (allocated here).
    fn backward(&mut self, ctx: &mut Ctx, d_y: &Tensor) -> Result<Tensor>;
}

fn saved<'a>(t: &'a Option<Tensor>, layer: &str) -> Result<&'a Tensor> {
    t.as_ref().ok_or_else(|| GpuError::Shape { op: layer.into(), message: "backward planned before forward".into() })
}

/// 2-D convolution, PyTorch `Conv2d` (weight `[O, C, K, K]`, bias `[O]`).
pub struct Conv2d {
    pub name: String,
    pub w: ParamId,
    pub b: Option<ParamId>,
    pub cfg: conv::Conv2dCfg,
    pub k: usize,
    /// Skip computing `d_x` (first layer of a network): backward returns an
    /// unwritten tensor.
    pub no_input_grad: bool,
    x: Option<Tensor>,
}

impl Conv2d {
    pub fn new(
        ps: &mut ParamSet,
        name: &str,
        cin: usize,
        cout: usize,
        k: usize,
        stride: usize,
        pad: usize,
        bias: bool,
    ) -> Self {
        let fan_in = cin * k * k;
        let w = ps.param(&format!("{name}.weight"), &[cout, cin, k, k], Init::FanIn(fan_in));
        let b = bias.then(|| ps.param(&format!("{name}.bias"), &[cout], Init::FanIn(fan_in)));
        Self { name: name.into(), w, b, cfg: conv::Conv2dCfg { stride, pad }, k, no_input_grad: false, x: None }
    }

    /// The forward; with `bn_stats`, in training, the kernel also writes the
    /// batch statistics of its output where it can
    /// (`conv::conv2d_forward_bn_stats`), returned for the batch norm after it.
    fn forward_stats(&mut self, ctx: &mut Ctx, x: &Tensor, bn_stats: bool) -> Result<(Tensor, Option<BnPartials>)> {
        ensure_shape!(x.shape.len() == 4, &self.name, "input '{}' must be [N,C,H,W], got {:?}", x.name, x.shape);
        let w = ctx.params.value(self.w).clone();
        let (n, h, wd) = (x.shape[0], x.shape[2], x.shape[3]);
        let oh = conv::conv2d_out_size(h, self.k, self.cfg);
        let ow = conv::conv2d_out_size(wd, self.k, self.cfg);
        let y = ctx.act(&format!("{}.out", self.name), &[n, w.shape[0], oh, ow])?;
        let b = self.b.map(|b| ctx.params.value(b).clone());
        let mut stats = None;
        if ctx.train && bn_stats {
            let (k, s) = conv::conv2d_forward_bn_stats(ctx.gpu, x, &w, b.as_ref(), &y, self.cfg)?;
            ctx.fwd.add(k);
            stats = s;
        } else {
            ctx.fwd.add(conv::conv2d_forward(ctx.gpu, x, &w, b.as_ref(), &y, self.cfg)?);
        }
        self.x = Some(x.clone());
        Ok((y, stats))
    }
}

impl Layer for Conv2d {
    fn forward(&mut self, ctx: &mut Ctx, x: &Tensor) -> Result<Tensor> {
        Ok(self.forward_stats(ctx, x, false)?.0)
    }
    fn backward(&mut self, ctx: &mut Ctx, d_y: &Tensor) -> Result<Tensor> {
        let x = saved(&self.x, &self.name)?.clone();
        let (dw, db) = (ctx.params.grad(self.w).clone(), self.b.map(|b| ctx.params.grad(b).clone()));
        let k = conv::conv2d_backward_weight(ctx.gpu, &x, d_y, &dw, db.as_ref(), self.cfg)?;
        ctx.bwd.add(k);
        let d_x = ctx.act(&format!("{}.d_in", self.name), &x.shape)?;
        if !self.no_input_grad {
            let w = ctx.params.value(self.w).clone();
            let k = conv::conv2d_backward_input(ctx.gpu, d_y, &w, &d_x, self.cfg)?;
            ctx.bwd.add(k);
        }
        Ok(d_x)
    }
}

/// Transposed 2-D convolution, PyTorch `ConvTranspose2d` (weight `[C, O, K, K]`).
pub struct ConvTranspose2d {
    pub name: String,
    pub w: ParamId,
    pub b: Option<ParamId>,
    pub cfg: conv::ConvTranspose2dCfg,
    pub k: usize,
    x: Option<Tensor>,
}

impl ConvTranspose2d {
    pub fn new(
        ps: &mut ParamSet,
        name: &str,
        cin: usize,
        cout: usize,
        k: usize,
        stride: usize,
        pad: usize,
        bias: bool,
    ) -> Self {
        // PyTorch computes fan_in of ConvTranspose2d from weight.size(1) * k * k.
        let fan_in = cout * k * k;
        let w = ps.param(&format!("{name}.weight"), &[cin, cout, k, k], Init::FanIn(fan_in));
        let b = bias.then(|| ps.param(&format!("{name}.bias"), &[cout], Init::FanIn(fan_in)));
        let cfg = conv::ConvTranspose2dCfg { stride, pad, output_pad: 0 };
        Self { name: name.into(), w, b, cfg, k, x: None }
    }
}

impl Layer for ConvTranspose2d {
    fn forward(&mut self, ctx: &mut Ctx, x: &Tensor) -> Result<Tensor> {
        ensure_shape!(x.shape.len() == 4, &self.name, "input '{}' must be [N,C,H,W], got {:?}", x.name, x.shape);
        let w = ctx.params.value(self.w).clone();
        let oh = conv::conv_transpose2d_out_size(x.shape[2], self.k, self.cfg);
        let ow = conv::conv_transpose2d_out_size(x.shape[3], self.k, self.cfg);
        let y = ctx.act(&format!("{}.out", self.name), &[x.shape[0], w.shape[1], oh, ow])?;
        let b = self.b.map(|b| ctx.params.value(b).clone());
        ctx.fwd.add(conv::conv_transpose2d_forward(ctx.gpu, x, &w, b.as_ref(), &y, self.cfg)?);
        self.x = Some(x.clone());
        Ok(y)
    }
    fn backward(&mut self, ctx: &mut Ctx, d_y: &Tensor) -> Result<Tensor> {
        let x = saved(&self.x, &self.name)?.clone();
        let (dw, db) = (ctx.params.grad(self.w).clone(), self.b.map(|b| ctx.params.grad(b).clone()));
        ctx.bwd.add(conv::conv_transpose2d_backward_weight(ctx.gpu, &x, d_y, &dw, db.as_ref(), self.cfg)?);
        let d_x = ctx.act(&format!("{}.d_in", self.name), &x.shape)?;
        let w = ctx.params.value(self.w).clone();
        ctx.bwd.add(conv::conv_transpose2d_backward_input(ctx.gpu, d_y, &w, &d_x, self.cfg)?);
        Ok(d_x)
    }
}

/// Fully connected layer, PyTorch `Linear` (weight `[out, in]`). Input
/// `[N, in]` or anything whose trailing dims flatten to `in`.
pub struct Linear {
    pub name: String,
    pub w: ParamId,
    pub b: Option<ParamId>,
    x: Option<Tensor>,
}

impl Linear {
    pub fn new(ps: &mut ParamSet, name: &str, inp: usize, out: usize, bias: bool) -> Self {
        let w = ps.param(&format!("{name}.weight"), &[out, inp], Init::FanIn(inp));
        let b = bias.then(|| ps.param(&format!("{name}.bias"), &[out], Init::FanIn(inp)));
        Self { name: name.into(), w, b, x: None }
    }
}

impl Layer for Linear {
    fn forward(&mut self, ctx: &mut Ctx, x: &Tensor) -> Result<Tensor> {
        let w = ctx.params.value(self.w).clone();
        let (out, inp) = (w.shape[0], w.shape[1]);
        let n = x.shape[0];
        ensure_shape!(
            x.numel() == n * inp,
            &self.name,
            "input '{}' {:?} does not flatten to [{n}, {inp}]",
            x.name,
            x.shape
        );
        let x2 = x.reshape(&[n, inp])?;
        let y = ctx.act(&format!("{}.out", self.name), &[n, out])?;
        let b = self.b.map(|b| ctx.params.value(b).clone());
        ctx.fwd.add(matmul::linear_forward(ctx.gpu, &x2, &w, b.as_ref(), &y)?);
        self.x = Some(x.clone());
        Ok(y)
    }
    fn backward(&mut self, ctx: &mut Ctx, d_y: &Tensor) -> Result<Tensor> {
        let x = saved(&self.x, &self.name)?.clone();
        let x2 = x.reshape(&[x.shape[0], x.numel() / x.shape[0]])?;
        let (dw, db) = (ctx.params.grad(self.w).clone(), self.b.map(|b| ctx.params.grad(b).clone()));
        ctx.bwd.add(matmul::linear_backward_weight(ctx.gpu, &x2, d_y, &dw, db.as_ref())?);
        let d_x = ctx.act(&format!("{}.d_in", self.name), &x2.shape)?;
        let w = ctx.params.value(self.w).clone();
        ctx.bwd.add(matmul::linear_backward_input(ctx.gpu, d_y, &w, &d_x)?);
        d_x.reshape(&x.shape)
    }
}

/// Batch normalisation over channels: `[N, C, H, W]` (2d) or `[N, C]` (1d).
/// Training mode (`ctx.train`): batch statistics, running statistics updated
/// with momentum 0.1 (unbiased variance). Inference: running statistics.
/// [`BatchNorm::with_relu`] fuses a following ReLU into its passes.
pub struct BatchNorm {
    pub name: String,
    pub gamma: ParamId,
    pub beta: ParamId,
    pub running_mean: BufferId,
    pub running_var: BufferId,
    pub cfg: norm::BnCfg,
    x: Option<Tensor>,
    mean: Option<Tensor>,
    rstd: Option<Tensor>,
    /// The output, kept (with the fused ReLU only) for the inference-mode backward.
    y: Option<Tensor>,
    train: bool,
}

impl BatchNorm {
    pub fn new(ps: &mut ParamSet, name: &str, c: usize) -> Self {
        let gamma = ps.param(&format!("{name}.weight"), &[c], Init::Const(1.0));
        let beta = ps.param(&format!("{name}.bias"), &[c], Init::Const(0.0));
        let running_mean = ps.buffer(&format!("{name}.running_mean"), &[c], Init::Const(0.0));
        let running_var = ps.buffer(&format!("{name}.running_var"), &[c], Init::Const(1.0));
        Self {
            name: name.into(),
            gamma,
            beta,
            running_mean,
            running_var,
            cfg: norm::BnCfg::default(),
            x: None,
            mean: None,
            rstd: None,
            y: None,
            train: true,
        }
    }

    /// This batch norm followed by a ReLU, fused (`BnCfg::relu`): the same
    /// result as `BatchNorm` then `Relu`, without the ReLU's passes.
    pub fn with_relu(mut self) -> Self {
        self.cfg.relu = true;
        self
    }
}

impl BatchNorm {
    /// The forward; in training, `partials` (the statistics the convolution
    /// before it wrote of `x`) replace the statistics pass.
    fn forward_partials(&mut self, ctx: &mut Ctx, x: &Tensor, partials: Option<BnPartials>) -> Result<Tensor> {
        let c = ctx.params.value(self.gamma).shape[0];
        let y = ctx.act(&format!("{}.out", self.name), &x.shape)?;
        let (g, b) = (ctx.params.value(self.gamma).clone(), ctx.params.value(self.beta).clone());
        let (rm, rv) = (ctx.params.buffer(self.running_mean).clone(), ctx.params.buffer(self.running_var).clone());
        self.train = ctx.train;
        if ctx.train {
            let mean = ctx.act(&format!("{}.mean", self.name), &[c])?;
            let rstd = ctx.act(&format!("{}.rstd", self.name), &[c])?;
            let cfg = norm::BnCfg { momentum: ctx.bn_momentum.unwrap_or(self.cfg.momentum), ..self.cfg };
            let plan = match partials.filter(|s| s.is_of(x)) {
                Some(s) => {
                    norm::batch_norm_forward_train_partials(ctx.gpu, x, &s, &g, &b, &rm, &rv, &mean, &rstd, &y, &cfg)?
                }
                None => norm::batch_norm_forward_train(ctx.gpu, x, &g, &b, &rm, &rv, &mean, &rstd, &y, &cfg)?,
            };
            ctx.fwd.add(plan);
            ctx.bn_records.push(BnRecord { running_mean: self.running_mean, running_var: self.running_var });
            self.mean = Some(mean);
            self.rstd = Some(rstd);
        } else {
            ctx.fwd.add(norm::batch_norm_forward_eval(ctx.gpu, x, &g, &b, &rm, &rv, &y, &self.cfg)?);
        }
        self.x = Some(x.clone());
        self.y = self.cfg.relu.then(|| y.clone());
        Ok(y)
    }
}

impl Layer for BatchNorm {
    fn forward(&mut self, ctx: &mut Ctx, x: &Tensor) -> Result<Tensor> {
        self.forward_partials(ctx, x, None)
    }
    fn backward(&mut self, ctx: &mut Ctx, d_y: &Tensor) -> Result<Tensor> {
        let x = saved(&self.x, &self.name)?.clone();
        let d_x = ctx.act(&format!("{}.d_in", self.name), &x.shape)?;
        let g = ctx.params.value(self.gamma).clone();
        let (dg, db) = (ctx.params.grad(self.gamma).clone(), ctx.params.grad(self.beta).clone());
        if self.train {
            let (mean, rstd) = (saved(&self.mean, &self.name)?.clone(), saved(&self.rstd, &self.name)?.clone());
            let b = ctx.params.value(self.beta).clone();
            ctx.bwd.add(norm::batch_norm_backward(ctx.gpu, &x, d_y, &mean, &rstd, &g, &b, &d_x, &dg, &db, &self.cfg)?);
        } else {
            let rv = ctx.params.buffer(self.running_var).clone();
            let d_z = if self.cfg.relu {
                let y = saved(&self.y, &self.name)?.clone();
                let d_z = ctx.act(&format!("{}.d_relu", self.name), &x.shape)?;
                ctx.bwd.add(ew::relu_backward(ctx.gpu, &y, d_y, &d_z)?);
                d_z
            } else {
                d_y.clone()
            };
            ctx.bwd.add(norm::batch_norm_backward_eval(ctx.gpu, &d_z, &g, &rv, &d_x, &self.cfg)?);
        }
        Ok(d_x)
    }
}

/// A convolution and the batch norm after it as one layer: in training the
/// convolution's kernel writes the batch statistics of its output where it
/// can (`conv::conv2d_forward_bn_stats`), and the batch norm takes them
/// instead of a statistics pass of its own. In eval mode, and where the
/// kernel cannot write them, the two run as they would apart.
pub struct ConvBn {
    pub conv: Conv2d,
    pub bn: BatchNorm,
}

impl ConvBn {
    pub fn new(conv: Conv2d, bn: BatchNorm) -> Self {
        Self { conv, bn }
    }
}

impl Layer for ConvBn {
    fn forward(&mut self, ctx: &mut Ctx, x: &Tensor) -> Result<Tensor> {
        let (y, stats) = self.conv.forward_stats(ctx, x, true)?;
        self.bn.forward_partials(ctx, &y, stats)
    }
    fn backward(&mut self, ctx: &mut Ctx, d_y: &Tensor) -> Result<Tensor> {
        let d = self.bn.backward(ctx, d_y)?;
        self.conv.backward(ctx, &d)
    }
}

/// ReLU.
pub struct Relu {
    pub name: String,
    y: Option<Tensor>,
}

impl Relu {
    pub fn new(name: &str) -> Self {
        Self { name: name.into(), y: None }
    }
}

impl Layer for Relu {
    fn forward(&mut self, ctx: &mut Ctx, x: &Tensor) -> Result<Tensor> {
        let y = ctx.act(&format!("{}.out", self.name), &x.shape)?;
        ctx.fwd.add(ew::relu_forward(ctx.gpu, x, &y)?);
        self.y = Some(y.clone());
        Ok(y)
    }
    fn backward(&mut self, ctx: &mut Ctx, d_y: &Tensor) -> Result<Tensor> {
        let y = saved(&self.y, &self.name)?.clone();
        let d_x = ctx.act(&format!("{}.d_in", self.name), &y.shape)?;
        ctx.bwd.add(ew::relu_backward(ctx.gpu, &y, d_y, &d_x)?);
        Ok(d_x)
    }
}

/// Max pooling with the argmax kept for the backward.
pub struct MaxPool {
    pub name: String,
    pub cfg: pool::MaxPoolCfg,
    x_shape: Vec<usize>,
    argmax: Option<Tensor>,
}

impl MaxPool {
    pub fn new(name: &str, kernel: usize, stride: usize, pad: usize) -> Self {
        Self { name: name.into(), cfg: pool::MaxPoolCfg { kernel, stride, pad }, x_shape: vec![], argmax: None }
    }
}

impl Layer for MaxPool {
    fn forward(&mut self, ctx: &mut Ctx, x: &Tensor) -> Result<Tensor> {
        ensure_shape!(x.shape.len() == 4, &self.name, "input '{}' must be [N,C,H,W], got {:?}", x.name, x.shape);
        let c = self.cfg;
        let o = |s: usize| (s + 2 * c.pad - c.kernel) / c.stride + 1;
        let shape = [x.shape[0], x.shape[1], o(x.shape[2]), o(x.shape[3])];
        let y = ctx.act(&format!("{}.out", self.name), &shape)?;
        let am = ctx.act(&format!("{}.argmax", self.name), &shape)?;
        ctx.fwd.add(pool::maxpool2d_forward(ctx.gpu, x, &y, &am, self.cfg)?);
        self.x_shape = x.shape.clone();
        self.argmax = Some(am);
        Ok(y)
    }
    fn backward(&mut self, ctx: &mut Ctx, d_y: &Tensor) -> Result<Tensor> {
        let am = saved(&self.argmax, &self.name)?.clone();
        let d_x = ctx.act(&format!("{}.d_in", self.name), &self.x_shape)?;
        ctx.bwd.add(pool::maxpool2d_backward(ctx.gpu, d_y, &am, &d_x, self.cfg)?);
        Ok(d_x)
    }
}

/// Bilinear upsampling by an integer factor.
pub struct Upsample {
    pub name: String,
    pub scale: usize,
    pub align_corners: bool,
    x_shape: Vec<usize>,
}

impl Upsample {
    pub fn new(name: &str, scale: usize, align_corners: bool) -> Self {
        Self { name: name.into(), scale, align_corners, x_shape: vec![] }
    }
}

impl Layer for Upsample {
    fn forward(&mut self, ctx: &mut Ctx, x: &Tensor) -> Result<Tensor> {
        ensure_shape!(x.shape.len() == 4, &self.name, "input '{}' must be [N,C,H,W], got {:?}", x.name, x.shape);
        let s = &x.shape;
        let y = ctx.act(&format!("{}.out", self.name), &[s[0], s[1], s[2] * self.scale, s[3] * self.scale])?;
        ctx.fwd.add(upsample::upsample_bilinear_forward(
            ctx.gpu,
            x,
            &y,
            upsample::UpsampleCfg { scale: self.scale, align_corners: self.align_corners },
        )?);
        self.x_shape = x.shape.clone();
        Ok(y)
    }
    fn backward(&mut self, ctx: &mut Ctx, d_y: &Tensor) -> Result<Tensor> {
        let d_x = ctx.act(&format!("{}.d_in", self.name), &self.x_shape)?;
        ctx.bwd.add(upsample::upsample_bilinear_backward(
            ctx.gpu,
            d_y,
            &d_x,
            upsample::UpsampleCfg { scale: self.scale, align_corners: self.align_corners },
        )?);
        Ok(d_x)
    }
}

/// Dropout (inverted scaling 1/(1-p)); identity in inference (no kernel).
/// The mask is reseeded every step by [`super::TrainStep`] through the
/// [`super::Reseed`] entries this layer registers.
pub struct Dropout {
    pub name: String,
    pub cfg: ew::DropoutCfg,
    active: bool,
    salt: u32,
}

impl Dropout {
    pub fn new(name: &str, p: f32) -> Self {
        Self { name: name.into(), cfg: ew::DropoutCfg { p }, active: false, salt: 0 }
    }
}

impl Layer for Dropout {
    fn forward(&mut self, ctx: &mut Ctx, x: &Tensor) -> Result<Tensor> {
        self.active = ctx.train && self.cfg.p > 0.0;
        if !self.active {
            return Ok(x.clone());
        }
        let y = ctx.act(&format!("{}.out", self.name), &x.shape)?;
        let salt = ctx.new_salt();
        self.salt = salt;
        let k = ew::dropout_forward(ctx.gpu, x, &y, self.cfg, salt)?;
        ctx.reseed.push(super::Reseed { kernel: k.clone(), n: x.numel(), cfg: self.cfg, salt });
        ctx.fwd.add(k);
        Ok(y)
    }
    fn backward(&mut self, ctx: &mut Ctx, d_y: &Tensor) -> Result<Tensor> {
        if !self.active {
            return Ok(d_y.clone());
        }
        let d_x = ctx.act(&format!("{}.d_in", self.name), &d_y.shape)?;
        let salt = self.salt;
        let k = ew::dropout_backward(ctx.gpu, d_y, &d_x, self.cfg, salt)?;
        ctx.reseed.push(super::Reseed { kernel: k.clone(), n: d_y.numel(), cfg: self.cfg, salt });
        ctx.bwd.add(k);
        Ok(d_x)
    }
}

/// Layers applied in order.
#[derive(Default)]
pub struct Sequential {
    pub layers: Vec<Box<dyn Layer>>,
}

impl Sequential {
    pub fn new() -> Self {
        Self::default()
    }
    pub fn push(&mut self, l: impl Layer + 'static) -> &mut Self {
        self.layers.push(Box::new(l));
        self
    }
}

impl Layer for Sequential {
    fn forward(&mut self, ctx: &mut Ctx, x: &Tensor) -> Result<Tensor> {
        let mut h = x.clone();
        for l in &mut self.layers {
            h = l.forward(ctx, &h)?;
        }
        Ok(h)
    }
    fn backward(&mut self, ctx: &mut Ctx, d_y: &Tensor) -> Result<Tensor> {
        let mut d = d_y.clone();
        for l in self.layers.iter_mut().rev() {
            d = l.backward(ctx, &d)?;
        }
        Ok(d)
    }
}
