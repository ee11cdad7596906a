//! Convolutions (`shaders/conv.wgsl`): 2-D convolution and transposed
//! convolution, forward and backward, square kernels, square stride / padding.
//!
//! # Shapes
//! - conv2d: `x: [N, C, H, W]`, `w: [O, C, K, K]` (PyTorch OIHW), `b: [O]`,
//!   `y: [N, O, OH, OW]` with `OH = conv2d_out_size(H, K, cfg)`.
//! - conv_transpose2d: `x: [N, Cin, H, W]`, `w: [Cin, Cout, K, K]` (PyTorch
//!   ConvTranspose2d layout), `b: [Cout]`, `y: [N, Cout, OH, OW]` with
//!   `OH = conv_transpose2d_out_size(H, K, cfg)`.
//!
//! # How it is built
//! Three core operations (forward, backward-input = gather-form transposed
//! convolution, backward-weight) serve both families: the transposed
//! convolution's forward is the convolution's backward-input and vice versa.
//! Each core has a general kernel (any K, stride, pad; the forward computes
//! 4 output channels per invocation from repacked weights, the backward-input
//! visits only the taps its stride lets reach an output) and fast register-tiled kernels (vec4 rows, `fma`, no workgroup
//! memory) that are chosen automatically:
//! - 3x3, stride 1, pad 1, `W % 4 == 0`: forward, backward-input (same kernel
//!   with flipped, transposed weights) and backward-weight;
//! - 2x2, stride 2, pad 0, exact halving (`H == 2 OH`, `W == 2 OW`), `OW % 4 == 0`:
//!   the 2x2 stride-2 transposed convolution (up-sampling) and its gradients.
//!
//! With the subgroup kernels, the other geometries' forward and
//! backward-input (without bias) take the im2col route instead of the direct
//! general kernels: `im2col`, one product on the subgroup matmul kernels with
//! the weights padded to the unfolded width, and a copy between channels-last
//! and NCHW (`col2im` closes the backward-input). The weight gradient stays
//! on the general kernel.
//!
//! The choice of each pass is data: a route enum per pass, chosen by the pure
//! functions [`fwd_route`], [`bwd_input_route`], [`bwd_weight_route`] (the
//! fixed table), forced with the `_on` functions; with `--kernels auto` and
//! autotune, the two families' routes for a shape are measured once on the
//! adapter and the faster kept (`pick_fwd` and its twins, `crate::gpu::autotune`).
//!
//! Weight gradients are computed as partial sums over groups of images / rows
//! and reduced in a fixed order: deterministic, no atomics.

use bytemuck::{Pod, Zeroable};

use crate::ensure_shape;
use crate::gpu::{Gpu, Grid, KernelChoice, KernelSpec, Plan, Result, Tensor};
use crate::param_struct;
use crate::shaders::{Shader, CONV, CONV_SG};

use super::{matmul, norm};

/// Workgroup size of every conv kernel (`override WG`).
const WG: u32 = 64;

/// Mirrors `ConvParams` in `conv.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct ConvParams {
    pub n: u32,
    pub c: u32,
    pub h: u32,
    pub w: u32,
    pub o: u32,
    pub oh: u32,
    pub ow: u32,
    pub k: u32,
    pub stride: u32,
    pub pad: u32,
    pub flags: u32,
    pub total: u32,
    pub parts: u32,
    pub opad: u32,
    pub nseg: u32,
    pub nob: u32,
    pub nper: u32,
    pub rows: u32,
    pub rparts: u32,
    pub _pad0: u32,
}

const FLAG_BIAS: u32 = 1;
const FLAG_TRANSPOSE: u32 = 2;
const FLAG_FLIP: u32 = 4;

pub fn param_structs() -> Vec<super::ParamStruct> {
    vec![param_struct!(CONV, ConvParams), param_struct!(CONV_SG, ConvParams)]
}

/// Square stride and zero padding of a convolution.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Conv2dCfg {
    pub stride: usize,
    pub pad: usize,
}

impl Default for Conv2dCfg {
    fn default() -> Self {
        Self { stride: 1, pad: 0 }
    }
}

/// Output size of a convolution along one axis: `(h + 2 pad - k) / stride + 1`,
/// or 0 when the kernel does not fit (or stride is 0).
pub fn conv2d_out_size(h: usize, k: usize, cfg: Conv2dCfg) -> usize {
    if cfg.stride == 0 || k == 0 || h + 2 * cfg.pad < k {
        0
    } else {
        (h + 2 * cfg.pad - k) / cfg.stride + 1
    }
}

/// Stride, padding and output padding of a transposed convolution (PyTorch's
/// `ConvTranspose2d` semantics; `output_pad < stride`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvTranspose2dCfg {
    pub stride: usize,
    pub pad: usize,
    pub output_pad: usize,
}

impl Default for ConvTranspose2dCfg {
    fn default() -> Self {
        Self { stride: 1, pad: 0, output_pad: 0 }
    }
}

/// Output size of a transposed convolution along one axis:
/// `(h - 1) stride - 2 pad + k + output_pad`, or 0 when that is not positive.
pub fn conv_transpose2d_out_size(h: usize, k: usize, cfg: ConvTranspose2dCfg) -> usize {
    if h == 0 || cfg.stride == 0 || k == 0 {
        return 0;
    }
    ((h - 1) * cfg.stride + k + cfg.output_pad).saturating_sub(2 * cfg.pad)
}

/// Geometry of a core operation: x / dx `[n, c, h, w]`, y / dy `[n, o, oh, ow]`,
/// weights `[o, c, k, k]`, stride `s`, padding `p`. A transposed convolution
/// is the core of its gradient (see [`conv_transpose2d_forward`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvGeom {
    pub n: usize,
    pub c: usize,
    pub h: usize,
    pub w: usize,
    pub o: usize,
    pub oh: usize,
    pub ow: usize,
    pub k: usize,
    pub s: usize,
    pub p: usize,
}

impl ConvGeom {
    /// The geometry of a convolution of `x` `[n, c, h, w]` with `o` kernels of
    /// `k x k`, `cfg`'s stride and padding.
    pub fn conv2d(n: usize, c: usize, h: usize, w: usize, o: usize, k: usize, cfg: Conv2dCfg) -> Self {
        let (oh, ow) = (conv2d_out_size(h, k, cfg), conv2d_out_size(w, k, cfg));
        ConvGeom { n, c, h, w, o, oh, ow, k, s: cfg.stride, p: cfg.pad }
    }

    fn params(&self) -> ConvParams {
        ConvParams {
            n: self.n as u32,
            c: self.c as u32,
            h: self.h as u32,
            w: self.w as u32,
            o: self.o as u32,
            oh: self.oh as u32,
            ow: self.ow as u32,
            k: self.k as u32,
            stride: self.s as u32,
            pad: self.p as u32,
            ..Default::default()
        }
    }
    /// 3x3, stride 1, pad 1 on rows that are whole vec4s.
    pub fn fast3(&self) -> bool {
        self.k == 3 && self.s == 1 && self.p == 1 && self.w % 4 == 0 && self.oh == self.h && self.ow == self.w
    }
    /// 1x1, stride 1, pad 0 on planes that are whole vec4s.
    pub fn fast1(&self) -> bool {
        self.k == 1
            && self.s == 1
            && self.p == 0
            && (self.h * self.w) % 4 == 0
            && self.oh == self.h
            && self.ow == self.w
    }
    /// 2x2, stride 2, pad 0, even width, output rows whole vec4s (an odd
    /// last input row is simply unused).
    pub fn fast2(&self) -> bool {
        self.k == 2 && self.s == 2 && self.p == 0 && self.w == 2 * self.ow && self.ow % 4 == 0
    }
    /// `fast2` with exact halving (every input row receives a gradient).
    pub fn fast2_exact(&self) -> bool {
        self.fast2() && self.h == 2 * self.oh
    }
}

fn dims4(op: &str, t: &Tensor) -> Result<[usize; 4]> {
    ensure_shape!(t.shape.len() == 4, op, "'{}' must be 4-D, got {:?}", t.name, t.shape);
    Ok([t.shape[0], t.shape[1], t.shape[2], t.shape[3]])
}

fn check_u32(op: &str, what: &str, n: usize) -> Result<u32> {
    ensure_shape!(n <= u32::MAX as usize, op, "{what} has {n} elements, more than 2^32");
    Ok(n as u32)
}

fn launch(
    gpu: &Gpu,
    plan: &mut Plan,
    label: String,
    entry: &str,
    mut params: ConvParams,
    tensors: Vec<&Tensor>,
    total: usize,
) -> Result<()> {
    params.total = check_u32(&label, "the launch", total)?;
    let k = gpu.kernel(KernelSpec {
        label,
        shader: &CONV,
        entry,
        constants: vec![("WG", WG as f64)],
        params,
        tensors,
        grid: Grid::Threads { n: total as u64, wg: WG },
    })?;
    plan.push(k);
    Ok(())
}

/// A launch on an explicit workgroup grid with workgroup size `wg`.
#[allow(clippy::too_many_arguments)]
fn launch_wg(
    gpu: &Gpu,
    plan: &mut Plan,
    label: String,
    entry: &str,
    params: ConvParams,
    tensors: Vec<&Tensor>,
    wg: u32,
    groups: [usize; 3],
) -> Result<()> {
    launch_with(gpu, plan, &CONV, label, entry, params, tensors, vec![("WG", wg as f64)], groups)
}

/// A launch of a kernel in `shader` on an explicit workgroup grid with the
/// pipeline's override `constants` (`WG` among them).
#[allow(clippy::too_many_arguments)]
fn launch_with(
    gpu: &Gpu,
    plan: &mut Plan,
    shader: &'static Shader,
    label: String,
    entry: &str,
    params: ConvParams,
    tensors: Vec<&Tensor>,
    constants: Vec<(&'static str, f64)>,
    groups: [usize; 3],
) -> Result<()> {
    let mut g = [0u32; 3];
    for i in 0..3 {
        g[i] = check_u32(&label, "the workgroup grid", groups[i])?;
    }
    let k = gpu.kernel(KernelSpec { label, shader, entry, constants, params, tensors, grid: Grid::Workgroups(g) })?;
    plan.push(k);
    Ok(())
}

fn dummy(gpu: &Gpu) -> Result<Tensor> {
    gpu.tensor("conv.no_bias", &[4])
}

/// The tensor to bind for an optional bias (a dummy without one) and the
/// flag that says whether it is real.
fn bias_binding(gpu: &Gpu, b: Option<&Tensor>) -> Result<(Tensor, u32)> {
    match b {
        Some(b) => Ok((b.clone(), FLAG_BIAS)),
        None => Ok((dummy(gpu)?, 0)),
    }
}

/// Repacks `w` into `[c'][k][k][opad]` (see `repack_weight` in the shader).
fn repack(
    gpu: &Gpu,
    plan: &mut Plan,
    label: &str,
    w: &Tensor,
    o: usize,
    c: usize,
    k: usize,
    opad: usize,
    flags: u32,
) -> Result<Tensor> {
    let total = c * k * k * opad;
    let wp = gpu.tensor(&format!("{label}.wpack"), &[total])?;
    let mut pr = ConvParams { o: o as u32, c: c as u32, k: k as u32, opad: opad as u32, flags, ..Default::default() };
    pr.total = total as u32;
    launch(gpu, plan, format!("{label}.repack"), "repack_weight", pr, vec![w, &wp], total)?;
    Ok(wp)
}

/// What the choice of a convolution's kernels depends on besides the shape
/// (a pure function of these and [`ConvGeom`]: [`fwd_route`],
/// [`bwd_input_route`], [`bwd_weight_route`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RouteCaps {
    /// The subgroup kernel family is in use (`--kernels`, and the adapter has
    /// subgroups of at least 8 lanes).
    pub subgroup_kernels: bool,
    /// The adapter has subgroups of at least 8 lanes (a subgroup route can be forced).
    pub subgroups_usable: bool,
    /// The largest storage binding, bytes.
    pub max_binding_bytes: u64,
}

impl RouteCaps {
    pub fn of(gpu: &Gpu) -> Self {
        RouteCaps {
            subgroup_kernels: gpu.caps.subgroup_kernels(),
            subgroups_usable: gpu.caps.subgroups_usable(),
            max_binding_bytes: gpu.limits.max_storage_buffer_binding_size,
        }
    }
}

/// The kernels of a forward (and of a transposed convolution's input gradient).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FwdRoute {
    /// `conv3x3_sg` (subgroups): 3x3 stride 1; also writes batch-norm statistics.
    Subgroup3x3,
    /// `conv1x1_fast`: 1x1 stride 1.
    Fast1x1,
    /// The windows unfolded (`im2col`, or `s2d2x2` for 2x2 stride 2), a
    /// product, then back to NCHW.
    Im2col,
    /// `conv3x3_fast`: 3x3 stride 1.
    Fast3x3,
    /// `down2x2_fast`: 2x2 stride 2.
    Down2x2,
    /// `conv_fwd_general`: any shape.
    General,
}

/// The kernels of an input gradient (and of a transposed convolution's forward).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BwdInputRoute {
    /// `conv3x3_sg` on the transposed, flipped weights.
    Subgroup3x3,
    /// `conv1x1_fast` on the transposed weights.
    Fast1x1,
    /// `conv3x3_fast` on the transposed, flipped weights.
    Fast3x3,
    /// A product, then the windows folded back (`col2im`, or `d2s2x2`).
    Im2col,
    /// `up2x2_fast`: 2x2 stride 2 with exact halving.
    Up2x2,
    /// `conv_bwd_input_general`: any shape.
    General,
}

/// The kernels of a weight gradient.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WeightRoute {
    /// The unfolded windows' product with the output gradient (2x2 stride 2).
    Im2col,
    /// `conv3x3_bwd_weight_sg` (subgroups; the bias gradient fused).
    Subgroup3x3,
    /// `conv3x3_bwd_weight_col`.
    Fast3x3,
    /// `w2x2_fast`.
    Fast2x2,
    /// `conv_bwd_weight_general`, then a reduce: any shape.
    General,
}

/// The unfolded width when the im2col route's two tensors (the windows and
/// the channels-last output side) each fit one binding.
fn im2col_fits(g: ConvGeom, caps: RouteCaps) -> Option<usize> {
    let width = im2col_width(g.c, g.k);
    let rows = g.n * g.oh * g.ow;
    let cap = caps.max_binding_bytes as usize / 4;
    (rows * width <= cap && rows * g.o <= cap).then_some(width)
}

/// The forward's route: the subgroup 3x3 kernel, the 1x1 kernel, the
/// im2col product for the other shapes on the subgroup family (a product
/// beats the direct general kernels on llvmpipe; docs/performance.md), the
/// plain 3x3 and 2x2 kernels, else the general kernel.
pub fn fwd_route(g: ConvGeom, caps: RouteCaps) -> FwdRoute {
    if g.fast3() && caps.subgroup_kernels {
        FwdRoute::Subgroup3x3
    } else if g.fast1() {
        FwdRoute::Fast1x1
    } else if caps.subgroup_kernels && !g.fast3() && im2col_fits(g, caps).is_some() {
        FwdRoute::Im2col
    } else if g.fast3() {
        FwdRoute::Fast3x3
    } else if g.fast2() {
        FwdRoute::Down2x2
    } else {
        FwdRoute::General
    }
}

/// The input gradient's route, in the same spirit as [`fwd_route`].
pub fn bwd_input_route(g: ConvGeom, caps: RouteCaps) -> BwdInputRoute {
    if g.fast3() && caps.subgroup_kernels {
        BwdInputRoute::Subgroup3x3
    } else if g.fast1() {
        BwdInputRoute::Fast1x1
    } else if g.fast3() {
        BwdInputRoute::Fast3x3
    } else if caps.subgroup_kernels && im2col_fits(g, caps).is_some() {
        BwdInputRoute::Im2col
    } else if g.fast2_exact() {
        BwdInputRoute::Up2x2
    } else {
        BwdInputRoute::General
    }
}

/// The weight gradient's route: the product for 2x2 stride 2 on the
/// subgroup family, the 3x3 and 2x2 kernels, else the general kernel.
pub fn bwd_weight_route(g: ConvGeom, caps: RouteCaps) -> WeightRoute {
    if g.fast2() && caps.subgroup_kernels && im2col_fits(g, caps).is_some() {
        WeightRoute::Im2col
    } else if g.fast3() && caps.subgroup_kernels {
        WeightRoute::Subgroup3x3
    } else if g.fast3() {
        WeightRoute::Fast3x3
    } else if g.fast2() {
        WeightRoute::Fast2x2
    } else {
        WeightRoute::General
    }
}

/// Why `route` cannot run `g` on `caps` (None: it can); a forced route is
/// checked with this before it is planned.
pub fn route_refusal(route: Route, g: ConvGeom, caps: RouteCaps) -> Option<String> {
    let sub = caps.subgroups_usable;
    let fits = im2col_fits(g, caps).is_some();
    let (ok, needs) = match route {
        Route::Fwd(FwdRoute::Subgroup3x3)
        | Route::BwdInput(BwdInputRoute::Subgroup3x3)
        | Route::Weight(WeightRoute::Subgroup3x3) => {
            (g.fast3() && sub, "3x3, stride 1, pad 1, width a multiple of 4, and subgroups of >= 8 lanes")
        }
        Route::Fwd(FwdRoute::Fast1x1) | Route::BwdInput(BwdInputRoute::Fast1x1) => {
            (g.fast1(), "1x1, stride 1, pad 0, planes a multiple of 4")
        }
        Route::Fwd(FwdRoute::Fast3x3)
        | Route::BwdInput(BwdInputRoute::Fast3x3)
        | Route::Weight(WeightRoute::Fast3x3) => (g.fast3(), "3x3, stride 1, pad 1, width a multiple of 4"),
        Route::Fwd(FwdRoute::Down2x2) | Route::Weight(WeightRoute::Fast2x2) => {
            (g.fast2(), "2x2, stride 2, pad 0, output width a multiple of 4")
        }
        Route::BwdInput(BwdInputRoute::Up2x2) => (g.fast2_exact(), "2x2, stride 2, pad 0, exact halving"),
        Route::Fwd(FwdRoute::Im2col) | Route::BwdInput(BwdInputRoute::Im2col) => {
            (fits, "the unfolded windows within one binding")
        }
        Route::Weight(WeightRoute::Im2col) => (g.fast2() && fits, "2x2, stride 2, pad 0, within one binding"),
        Route::Fwd(FwdRoute::General)
        | Route::BwdInput(BwdInputRoute::General)
        | Route::Weight(WeightRoute::General) => (true, ""),
    };
    (!ok).then(|| format!("the {route:?} route needs {needs}; this convolution is {g:?}"))
}

/// A route of any pass (for [`route_refusal`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Route {
    Fwd(FwdRoute),
    BwdInput(BwdInputRoute),
    Weight(WeightRoute),
}

/// Scratch tensors of `g`'s canonical roles for the autotune's
/// measurements: x `[n, c, h, w]`, w `[o, c, k, k]`, y `[n, o, oh, ow]`, and
/// biases `[o]` and `[c]`.
struct Scratch {
    x: Tensor,
    w: Tensor,
    y: Tensor,
    bo: Tensor,
    bc: Tensor,
}

impl Scratch {
    fn new(gpu: &Gpu, g: ConvGeom) -> Result<Self> {
        let t = |n: &str, s: &[usize]| gpu.tensor(&format!("autotune.{n}"), s);
        Ok(Scratch {
            x: t("x", &[g.n, g.c, g.h, g.w])?,
            w: t("w", &[g.o, g.c, g.k, g.k])?,
            y: t("y", &[g.n, g.o, g.oh, g.ow])?,
            bo: t("bo", &[g.o])?,
            bc: t("bc", &[g.c])?,
        })
    }
}

/// The route a pass plans: `table`'s choice on this adapter (the fixed
/// table), or with autotune (see [`crate::gpu::autotune`]) the faster of
/// the two families' choices, measured by `plan_of` on scratch tensors.
/// Only with `--kernels auto` on an adapter that can run both families.
fn tuned<R: Copy + std::fmt::Debug + PartialEq>(
    gpu: &Gpu,
    op: &str,
    g: ConvGeom,
    extra: &str,
    table: fn(ConvGeom, RouteCaps) -> R,
    plan_of: impl FnMut(R, &Scratch) -> Result<Plan>,
) -> R {
    let caps = RouteCaps::of(gpu);
    let fixed = table(g, caps);
    if gpu.caps.choice != KernelChoice::Auto || !caps.subgroups_usable {
        return fixed;
    }
    let other = table(g, RouteCaps { subgroup_kernels: !caps.subgroup_kernels, ..caps });
    if other == fixed {
        return fixed;
    }
    let shape = format!("n{} c{} {}x{} o{} k{} s{} p{}{extra}", g.n, g.c, g.h, g.w, g.o, g.k, g.s, g.p);
    let mut plan_of = plan_of;
    let mut scratch: Option<Scratch> = None;
    gpu.autotune.choose(gpu, op, &shape, &[fixed, other], |r| {
        if scratch.is_none() {
            scratch = Some(Scratch::new(gpu, g)?);
        }
        plan_of(r, scratch.as_ref().expect("scratch allocated above"))
    })
}

/// The forward's route for `g` (with a bias: `bias`).
fn pick_fwd(gpu: &Gpu, g: ConvGeom, bias: bool) -> FwdRoute {
    tuned(gpu, "conv_forward", g, if bias { " bias" } else { "" }, fwd_route, |r, s| {
        core_fwd(gpu, "autotune", r, g, &s.x, &s.w, bias.then_some(&s.bo), &s.y, None)
    })
}

/// The forward's route when a training batch norm of its output follows
/// (`conv2d_forward_bn_stats`): each candidate is timed with that batch
/// norm's forward, from the statistics the subgroup 3x3 kernel writes
/// where it runs, else from its own pass over the output.
fn pick_fwd_bn(gpu: &Gpu, g: ConvGeom, bias: bool) -> FwdRoute {
    tuned(gpu, "conv_forward_bn", g, if bias { " bias" } else { "" }, fwd_route, |r, s| {
        let per_ch = |n: &str| gpu.tensor(&format!("autotune.bn.{n}"), &[g.o]);
        let (gamma, beta, rm, rv, mean, rstd) =
            (per_ch("gamma")?, per_ch("beta")?, per_ch("rm")?, per_ch("rv")?, per_ch("mean")?, per_ch("rstd")?);
        let out = gpu.tensor("autotune.bn.out", &s.y.shape)?;
        let cfg = norm::BnCfg::default();
        let b = bias.then_some(&s.bo);
        let mut plan = Plan::new();
        if r == FwdRoute::Subgroup3x3 {
            let parts = stats_parts(g);
            let tensor = gpu.tensor("autotune.bn.stats", &[g.o * parts * norm::PARTIAL_LEN])?;
            plan.extend(core_fwd(gpu, "autotune", r, g, &s.x, &s.w, b, &s.y, Some(&tensor))?);
            let st = norm::BnPartials { of: s.y.clone(), tensor, parts };
            let bn = norm::batch_norm_forward_train_partials;
            plan.extend(bn(gpu, &s.y, &st, &gamma, &beta, &rm, &rv, &mean, &rstd, &out, &cfg)?);
        } else {
            plan.extend(core_fwd(gpu, "autotune", r, g, &s.x, &s.w, b, &s.y, None)?);
            let bn = norm::batch_norm_forward_train;
            plan.extend(bn(gpu, &s.y, &gamma, &beta, &rm, &rv, &mean, &rstd, &out, &cfg)?);
        }
        Ok(plan)
    })
}

/// The input gradient's route for `g` (with a bias of the `c` side: `bias`,
/// a transposed convolution's forward).
fn pick_bwd_input(gpu: &Gpu, g: ConvGeom, bias: bool) -> BwdInputRoute {
    tuned(gpu, "conv_backward_input", g, if bias { " bias" } else { "" }, bwd_input_route, |r, s| {
        core_bwd_input(gpu, "autotune", r, g, &s.y, &s.w, bias.then_some(&s.bc), &s.x)
    })
}

/// The weight gradient's route for `g` (with the bias gradient: `bias`).
fn pick_weight(gpu: &Gpu, g: ConvGeom, bias: bool) -> WeightRoute {
    tuned(gpu, "conv_backward_weight", g, if bias { " bias" } else { "" }, bwd_weight_route, |r, s| {
        let dw = gpu.tensor("autotune.dw", &s.w.shape)?;
        core_bwd_weight(gpu, "autotune", r, g, &s.x, &s.y, &dw, bias.then_some(&s.bo))
    })
}

/// `w` `[o, c, k, k]` as `[o, width]`, zero in the columns past `c k k`
/// (the same buffer, reshaped, when `c k k` is the width already).
fn pad_weight(gpu: &Gpu, plan: &mut Plan, label: &str, w: &Tensor, g: ConvGeom, width: usize) -> Result<Tensor> {
    if width == g.c * g.k * g.k {
        return w.reshape(&[g.o, width]);
    }
    let wp = gpu.tensor(&format!("{label}.wpad"), &[g.o, width])?;
    let pr = ConvParams {
        o: g.o as u32,
        c: g.c as u32,
        k: g.k as u32,
        opad: width as u32,
        total: (g.o * width) as u32,
        ..Default::default()
    };
    launch(gpu, plan, format!("{label}.pad_weight"), "pad_weight", pr, vec![w, &wp], g.o * width)?;
    Ok(wp)
}

/// Copies `x` `[n, hw, c]` (channels last) to `y` `[n, c, hw]`
/// (`to_nchw`), or `x` `[n, c, hw]` to `y` `[n, hw, c]`.
#[allow(clippy::too_many_arguments)]
fn permute_channels(
    gpu: &Gpu,
    plan: &mut Plan,
    label: &str,
    x: &Tensor,
    y: &Tensor,
    n: usize,
    hw: usize,
    c: usize,
    to_nchw: bool,
) -> Result<()> {
    let entry = if to_nchw { "nhwc_to_nchw" } else { "nchw_to_nhwc" };
    let total = n * c * hw;
    let pr = ConvParams { n: n as u32, c: c as u32, h: hw as u32, total: total as u32, ..Default::default() };
    if c % 4 == 0 && hw % 4 == 0 {
        // In 4 x 4 blocks (`permute4`).
        let groups = [(hw / 4).div_ceil(WG as usize), c / 4, n];
        let pr = ConvParams { flags: if to_nchw { FLAG_TRANSPOSE } else { 0 }, ..pr };
        return launch_wg(gpu, plan, format!("{label}.{entry}4"), "permute4", pr, vec![x, y], WG, groups);
    }
    launch(gpu, plan, format!("{label}.{entry}"), entry, pr, vec![x, y], total)
}

/// [`im2col`] of `x` into `cols` `[n oh ow, c 4]` for a 2x2 stride-2 layer
/// (`g.fast2()`): the vec4 space-to-depth copy `s2d2x2`, else `im2col`.
fn unfold(gpu: &Gpu, plan: &mut Plan, label: &str, x: &Tensor, cols: &Tensor, g: ConvGeom) -> Result<()> {
    if !g.fast2() {
        plan.extend(im2col(gpu, x, cols, g.k, Conv2dCfg { stride: g.s, pad: g.p })?);
        return Ok(());
    }
    let groups = [(g.oh * g.ow / 4).div_ceil(WG as usize), g.c, g.n];
    launch_wg(gpu, plan, format!("{label}.s2d2x2"), "s2d2x2", g.params(), vec![x, cols], WG, groups)
}

/// [`col2im`] of `d_cols` into `dx` (plus `b[c]`): the vec4 depth-to-space
/// copy `d2s2x2` for an exact 2x2 stride-2 layer (`g.fast2_exact()`).
fn fold(
    gpu: &Gpu,
    plan: &mut Plan,
    label: &str,
    d_cols: &Tensor,
    dx: &Tensor,
    b: Option<&Tensor>,
    g: ConvGeom,
) -> Result<()> {
    if !g.fast2_exact() {
        plan.extend(col2im_bias(gpu, d_cols, dx, b, g.k, Conv2dCfg { stride: g.s, pad: g.p })?);
        return Ok(());
    }
    let mut pr = g.params();
    let (bt, flags) = bias_binding(gpu, b)?;
    pr.flags = flags;
    let groups = [(g.oh * g.ow / 4).div_ceil(WG as usize), g.c, g.n];
    launch_wg(gpu, plan, format!("{label}.d2s2x2"), "d2s2x2", pr, vec![d_cols, dx, &bt], WG, groups)
}

/// Core forward on `route`: y = conv(x, w) + b; w is OIHW `[o, c, k, k]`.
/// `stats` (only on [`FwdRoute::Subgroup3x3`]): also the batch-norm partial statistics
/// of `y` (see [`conv3x3_sg`]).
#[allow(clippy::too_many_arguments)]
fn core_fwd(
    gpu: &Gpu,
    label: &str,
    route: FwdRoute,
    g: ConvGeom,
    x: &Tensor,
    w: &Tensor,
    b: Option<&Tensor>,
    y: &Tensor,
    stats: Option<&Tensor>,
) -> Result<Plan> {
    let mut plan = Plan::new();
    let (bias_t, flags) = bias_binding(gpu, b)?;
    let bt = &bias_t;
    let mut pr = g.params();
    pr.flags = flags;
    match route {
        FwdRoute::Subgroup3x3 => {
            conv3x3_sg(gpu, &mut plan, label, g, pr, x, w, bt, y, stats)?;
        }
        FwdRoute::Fast1x1 => {
            let wp = repack(gpu, &mut plan, label, w, g.o, g.c, 1, g.o.div_ceil(4) * 4, 0)?;
            conv1x1(gpu, &mut plan, label, g, pr, x, &wp, bt, y)?;
        }
        FwdRoute::Im2col => {
            let width = im2col_width(g.c, g.k);
            // y = im2col(x) · w^T (+ b), channels last, then to NCHW. For the 2x2
            // stride-2 layers (the U-Net's transposed convolutions' input
            // gradient) the unfolding is the space-to-depth copy `s2d2x2`, faster
            // than `down2x2_fast` at the paper's shapes (docs/performance.md).
            let rows = g.n * g.oh * g.ow;
            let cols = gpu.tensor(&format!("{label}.cols"), &[rows, width])?;
            unfold(gpu, &mut plan, label, x, &cols, g)?;
            let wp = pad_weight(gpu, &mut plan, label, w, g, width)?;
            let y_cl = gpu.tensor(&format!("{label}.out_nhwc"), &[rows, g.o])?;
            plan.extend(matmul::linear_forward(gpu, &cols, &wp, b, &y_cl)?);
            permute_channels(gpu, &mut plan, label, &y_cl, y, g.n, g.oh * g.ow, g.o, true)?;
        }
        FwdRoute::Fast3x3 | FwdRoute::Down2x2 => {
            let nob = g.o.div_ceil(8);
            let wp = repack(gpu, &mut plan, label, w, g.o, g.c, g.k, nob * 8, 0)?;
            pr.nob = nob as u32;
            pr.opad = (nob * 8) as u32;
            pr.nseg = g.ow.div_ceil(8) as u32;
            let pos = g.oh * g.ow.div_ceil(8);
            let entry = if g.fast3() { "conv3x3_fast" } else { "down2x2_fast" };
            launch_wg(
                gpu,
                &mut plan,
                format!("{label}.{entry}"),
                entry,
                pr,
                vec![x, &wp, bt, y],
                WG,
                [pos.div_ceil(WG as usize), nob, g.n],
            )?;
        }
        FwdRoute::General => {
            let opad = g.o.div_ceil(4) * 4;
            let wp = repack(gpu, &mut plan, label, w, g.o, g.c, g.k, opad, 0)?;
            pr.opad = opad as u32;
            let total = g.n * (opad / 4) * g.oh * g.ow;
            launch(
                gpu,
                &mut plan,
                format!("{label}.conv_fwd_general"),
                "conv_fwd_general",
                pr,
                vec![x, &wp, bt, y],
                total,
            )?;
        }
    }
    Ok(plan)
}

/// The subgroup 3x3 convolution (`conv3x3_sg` in `conv_sg.wgsl`, or
/// with `PAIR`, two output channels per lane, when `o` exceeds the
/// workgroup) of `x`
/// `[n, c, h, w]` with weights `w` `[o, c, 3, 3]` (or, with `FLAG_TRANSPOSE`
/// in `pr.flags`, `[c, o, 3, 3]` read transposed and flipped) into `y`
/// `[n, o, h, w]` (plus `b[o]` when `pr.flags` has the bias). With `stats`
/// (`[o * stats_parts(g) * norm::PARTIAL_LEN]`) the kernel also writes the batch-norm
/// partial statistics of `y`, one part per 8 x 8 tile (`STATS`; the layout
/// of [`norm::BnPartials`]).
#[allow(clippy::too_many_arguments)]
fn conv3x3_sg(
    gpu: &Gpu,
    plan: &mut Plan,
    label: &str,
    g: ConvGeom,
    mut pr: ConvParams,
    x: &Tensor,
    w: &Tensor,
    b: &Tensor,
    y: &Tensor,
    stats: Option<&Tensor>,
) -> Result<()> {
    // One subgroup a workgroup, a lane an output channel: the adapter's
    // subgroup size, or fewer lanes (a multiple of 8) where there are fewer
    // channels. Two output channels per lane where a second block has work.
    let wg = (g.o.next_multiple_of(8) as u32).min(gpu.caps.subgroup_lanes());
    let pair = g.o > wg as usize;
    let nob = g.o.div_ceil(if pair { 2 * wg as usize } else { wg as usize });
    pr.nob = nob as u32;
    pr.nseg = g.w.div_ceil(8) as u32;
    pr.parts = check_u32(label, "the statistics' parts", stats_parts(g))?;
    let tiles = g.h.div_ceil(8) * g.w.div_ceil(8);
    let mut name = if pair { format!("{label}.conv3x3_sg.pair") } else { format!("{label}.conv3x3_sg") };
    if stats.is_some() {
        name.push_str(".stats");
    }
    let constants = vec![
        ("WG", wg as f64),
        ("PAIR", if pair { 1.0 } else { 0.0 }),
        ("STATS", if stats.is_some() { 1.0 } else { 0.0 }),
    ];
    let placeholder;
    let st = match stats {
        Some(t) => t,
        None => {
            placeholder = dummy(gpu)?;
            &placeholder
        }
    };
    launch_with(gpu, plan, &CONV_SG, name, "conv3x3_sg", pr, vec![x, w, b, y, st], constants, [tiles, nob, g.n])
}

/// Parts per channel of `conv3x3_sg`'s statistics: one per image and 8 x 8 tile.
fn stats_parts(g: ConvGeom) -> usize {
    g.n * g.h.div_ceil(8) * g.w.div_ceil(8)
}

/// The 1x1 convolution (`conv1x1_fast`) of `x` `[n, c, h, w]` with weights
/// repacked `[c][4 ceil(o / 4)]` into `y` `[n, o, h, w]` (plus `b[o]` when
/// `pr.flags` has the bias).
#[allow(clippy::too_many_arguments)]
fn conv1x1(
    gpu: &Gpu,
    plan: &mut Plan,
    label: &str,
    g: ConvGeom,
    mut pr: ConvParams,
    x: &Tensor,
    wp: &Tensor,
    b: &Tensor,
    y: &Tensor,
) -> Result<()> {
    let nob = g.o.div_ceil(4);
    pr.nob = nob as u32;
    pr.opad = (nob * 4) as u32;
    let groups = (g.h * g.w / 4).div_ceil(WG as usize);
    launch_wg(gpu, plan, format!("{label}.conv1x1_fast"), "conv1x1_fast", pr, vec![x, wp, b, y], WG, [groups, nob, g.n])
}

/// Core backward-input (gather-form transposed conv): dx = conv^T(dy, w) + b
/// (b indexed by c); w is OIHW `[o, c, k, k]`.
fn core_bwd_input(
    gpu: &Gpu,
    label: &str,
    route: BwdInputRoute,
    g: ConvGeom,
    dy: &Tensor,
    w: &Tensor,
    b: Option<&Tensor>,
    dx: &Tensor,
) -> Result<Plan> {
    let mut plan = Plan::new();
    let (bias_t, flags) = bias_binding(gpu, b)?;
    let bt = &bias_t;
    match route {
        BwdInputRoute::Subgroup3x3 => {
            let t = ConvGeom { c: g.o, o: g.c, ..g };
            let mut pr = t.params();
            pr.flags = flags | FLAG_TRANSPOSE;
            conv3x3_sg(gpu, &mut plan, label, t, pr, dy, w, bt, dx, None)?;
        }
        BwdInputRoute::Fast1x1 => {
            // dx = conv1x1(dy, w') with w'[c][o] = w[o][c].
            let wp = repack(gpu, &mut plan, label, w, g.c, g.o, 1, g.c.div_ceil(4) * 4, FLAG_TRANSPOSE)?;
            let t = ConvGeom { c: g.o, o: g.c, ..g };
            let mut pr = t.params();
            pr.flags = flags;
            conv1x1(gpu, &mut plan, label, t, pr, dy, &wp, bt, dx)?;
        }
        BwdInputRoute::Fast3x3 => {
            // dx = conv3x3(dy, w') with w'[c][o][ky][kx] = w[o][c][2-ky][2-kx].
            let nob = g.c.div_ceil(8);
            let wp = repack(gpu, &mut plan, label, w, g.c, g.o, 3, nob * 8, FLAG_TRANSPOSE | FLAG_FLIP)?;
            let t = ConvGeom { c: g.o, o: g.c, ..g };
            let mut pr = t.params();
            pr.flags = flags;
            pr.nob = nob as u32;
            pr.opad = (nob * 8) as u32;
            pr.nseg = g.w.div_ceil(8) as u32;
            let pos = g.h * g.w.div_ceil(8);
            launch_wg(
                gpu,
                &mut plan,
                format!("{label}.conv3x3_fast"),
                "conv3x3_fast",
                pr,
                vec![dy, &wp, bt, dx],
                WG,
                [pos.div_ceil(WG as usize), nob, g.n],
            )?;
        }
        BwdInputRoute::Im2col => {
            let width = im2col_width(g.c, g.k);
            // dx = col2im(dy · w) (+ b), dy taken channels last. For the 2x2
            // stride-2 transposed convolutions' forward, col2im is the
            // depth-to-space copy `d2s2x2`, faster than `up2x2_fast` at the
            // paper's shapes (docs/performance.md).
            let rows = g.n * g.oh * g.ow;
            let dy_cl = gpu.tensor(&format!("{label}.d_out_nhwc"), &[rows, g.o])?;
            permute_channels(gpu, &mut plan, label, dy, &dy_cl, g.n, g.oh * g.ow, g.o, false)?;
            let wp = pad_weight(gpu, &mut plan, label, w, g, width)?;
            let d_cols = gpu.tensor(&format!("{label}.d_cols"), &[rows, width])?;
            plan.extend(matmul::linear_backward_input(gpu, &dy_cl, &wp, &d_cols)?);
            fold(gpu, &mut plan, label, &d_cols, dx, b, g)?;
        }
        BwdInputRoute::Up2x2 => {
            // Repack to [o][a][b][c] (c padded to a multiple of 4).
            let nob = g.c.div_ceil(4);
            let wp = repack(gpu, &mut plan, label, w, g.c, g.o, 2, nob * 4, FLAG_TRANSPOSE)?;
            let mut pr = g.params();
            pr.flags = flags;
            pr.nob = nob as u32;
            pr.opad = (nob * 4) as u32;
            pr.nseg = g.ow.div_ceil(8) as u32;
            let pos = g.oh * g.ow.div_ceil(8);
            launch_wg(
                gpu,
                &mut plan,
                format!("{label}.up2x2_fast"),
                "up2x2_fast",
                pr,
                vec![dy, &wp, bt, dx],
                WG,
                [pos.div_ceil(WG as usize), nob, g.n],
            )?;
        }
        BwdInputRoute::General => {
            let mut pr = g.params();
            pr.flags = flags;
            let total = g.n * g.c * g.h * g.w;
            launch(
                gpu,
                &mut plan,
                format!("{label}.conv_bwd_input_general"),
                "conv_bwd_input_general",
                pr,
                vec![dy, w, bt, dx],
                total,
            )?;
        }
    }
    Ok(plan)
}

/// Adds a fixed-order reduce of `part` ([parts, m]) into `out` ([m]).
fn reduce(gpu: &Gpu, plan: &mut Plan, label: &str, part: &Tensor, parts: usize, out: &Tensor) -> Result<()> {
    let m = out.numel();
    let pr = ConvParams { parts: parts as u32, ..Default::default() };
    launch(gpu, plan, format!("{label}.reduce"), "reduce_parts", pr, vec![part, out], m)
}

/// Number of image groups and images per group so that the partial sums
/// (`groups * m` floats) stay within the binding limit and there is enough
/// parallelism: about `want` groups.
fn split_images(gpu: &Gpu, n: usize, m: usize, want: usize) -> (usize, usize) {
    let cap = (gpu.limits.max_storage_buffer_binding_size as usize / 4 / m.max(1)).max(1);
    let groups = want.clamp(1, n.max(1)).min(cap);
    let nper = n.div_ceil(groups).max(1);
    (n.div_ceil(nper).max(1), nper)
}

/// Core backward-weight: dw[o,c,ky,kx] = sum dy[n,o,oy,ox] x[n,c,oy s - p + ky, ..],
/// and, with `db`, db[o] = sum dy[n,o,oy,ox] (fused into the im2col product
/// and the subgroup 3x3 kernel where they run, else its own pass).
fn core_bwd_weight(
    gpu: &Gpu,
    label: &str,
    route: WeightRoute,
    g: ConvGeom,
    x: &Tensor,
    dy: &Tensor,
    dw: &Tensor,
    db: Option<&Tensor>,
) -> Result<Plan> {
    let mut plan = Plan::new();
    let bias_done = match route {
        WeightRoute::Im2col => bwd_weight_im2col(gpu, &mut plan, label, g, im2col_width(g.c, g.k), x, dy, dw, db)?,
        WeightRoute::Subgroup3x3 => bwd_weight_fast(gpu, &mut plan, label, g, true, x, dy, dw, db)?,
        WeightRoute::Fast3x3 | WeightRoute::Fast2x2 => bwd_weight_fast(gpu, &mut plan, label, g, false, x, dy, dw, db)?,
        WeightRoute::General => bwd_weight_general(gpu, &mut plan, label, g, x, dy, dw)?,
    };
    if let (Some(db), false) = (db, bias_done) {
        plan.extend(bias_grad(gpu, label, dy, g.n, g.o, g.oh, g.ow, db)?);
    }
    Ok(plan)
}

/// The 2x2 stride-2 layers as a product: dw = dy_cl^T · s2d2x2(x) and db =
/// the column sums of dy_cl (the unfolded width is c k k itself: dw needs no
/// unpadding). Other shapes keep their kernels (the general im2col divides
/// lane by lane, and the output 1x1 layer's 3 channels suit the general
/// kernel better; docs/performance.md). Returns whether db was written.
#[allow(clippy::too_many_arguments)]
fn bwd_weight_im2col(
    gpu: &Gpu,
    plan: &mut Plan,
    label: &str,
    g: ConvGeom,
    width: usize,
    x: &Tensor,
    dy: &Tensor,
    dw: &Tensor,
    db: Option<&Tensor>,
) -> Result<bool> {
    let rows = g.n * g.oh * g.ow;
    let cols = gpu.tensor(&format!("{label}.cols"), &[rows, width])?;
    unfold(gpu, plan, label, x, &cols, g)?;
    let dy_cl = gpu.tensor(&format!("{label}.d_out_nhwc"), &[rows, g.o])?;
    permute_channels(gpu, plan, label, dy, &dy_cl, g.n, g.oh * g.ow, g.o, false)?;
    plan.extend(matmul::linear_backward_weight(gpu, &cols, &dy_cl, &dw.reshape(&[g.o, width])?, db)?);
    Ok(true)
}

/// How the weight gradient's sum over images and rows is split into parts
/// (each part writes its partial sums, a reduce adds them): `groups` image
/// groups of `nper` images, each in `rparts` parts of `rows` rows.
struct WeightParts {
    nper: usize,
    rows: usize,
    rparts: usize,
    parts: usize,
}

/// Enough parts to keep the adapter busy and, up to 128, as many as leave
/// each about 256 row steps (smaller parts only add partial stores and
/// reduce work); images are split first, then rows; the partial sums stay
/// within the binding limit. `per_part`: workgroups of one part; `m`: dw's size.
fn weight_parts(gpu: &Gpu, g: ConvGeom, per_part: usize, nseg: usize, m: usize) -> WeightParts {
    let busy = gpu.busy_groups();
    let want = (per_part * g.n * g.oh * nseg / 256).clamp(busy.min(128), busy.max(128));
    let (groups, nper) = split_images(gpu, g.n, m, want.div_ceil(per_part));
    let rows_total = g.oh;
    let cap_parts = (gpu.limits.max_storage_buffer_binding_size as usize / 4 / m.max(1)).max(1);
    let want_r = want.div_ceil(per_part * groups).clamp(1, rows_total.max(1));
    let rparts_max = (cap_parts / groups).max(1);
    let rparts0 = want_r.min(rparts_max);
    let rows = rows_total.div_ceil(rparts0).max(1);
    let rparts = rows_total.div_ceil(rows).max(1);
    WeightParts { nper, rows, rparts, parts: groups * rparts }
}

/// The 3x3 stride-1 (plain or subgroup kernel) and 2x2 stride-2 weight
/// gradients: each invocation accumulates several output channels over its
/// lane's input channel; with the subgroup 3x3 kernel db is fused. Returns
/// whether db was written.
#[allow(clippy::too_many_arguments)]
fn bwd_weight_fast(
    gpu: &Gpu,
    plan: &mut Plan,
    label: &str,
    g: ConvGeom,
    sg: bool,
    x: &Tensor,
    dy: &Tensor,
    dw: &Tensor,
    db: Option<&Tensor>,
) -> Result<bool> {
    let m = g.o * g.c * g.k * g.k;
    let mut pr = g.params();
    // Channels o per invocation: 4 for the plain 3x3 (36 vec4
    // accumulators), 8 for the subgroup 3x3 (72 scalars) or 16 from 32
    // output channels on (144 scalars: each x row loaded feeds twice the
    // products), and 8 for the 2x2 (32).
    let ob16 = sg && g.o >= 32;
    let per_invocation = match (g.fast3() && !sg, ob16) {
        (true, _) => 4,
        (false, true) => 16,
        (false, false) => 8,
    };
    let nob = g.o.div_ceil(per_invocation);
    // Lanes run over c; the workgroup size is c rounded up to 8 lanes (the
    // subgroup kernel: to whole subgroups of the adapter, any multiple of 8
    // being correct, see `Caps::subgroup_lanes`), at most WG or one subgroup.
    let (round, cap) = if sg { (gpu.caps.subgroup_lanes(), WG.max(gpu.caps.subgroup_lanes())) } else { (8, WG) };
    let wg = (g.c.next_multiple_of(round as usize) as u32).min(cap);
    let cchunks = g.c.div_ceil(wg as usize);
    let nseg = if g.fast3() { g.ow.div_ceil(8) } else { g.ow / 4 };
    let wp = weight_parts(gpu, g, nob * cchunks, nseg, m);
    pr.nob = nob as u32;
    pr.nseg = nseg as u32;
    pr.nper = wp.nper as u32;
    pr.rows = wp.rows as u32;
    pr.rparts = wp.rparts as u32;
    pr.parts = wp.parts as u32;
    // One part: the kernel writes d_w (and d_b) itself, no reduce.
    let direct = wp.parts == 1;
    let part = if direct { dw.clone() } else { gpu.tensor(&format!("{label}.partial"), &[wp.parts, m])? };
    let (shader, entry) = match (g.fast3(), sg) {
        (true, true) => (&CONV_SG, "conv3x3_bwd_weight_sg"),
        (true, false) => (&CONV, "conv3x3_bwd_weight_col"),
        _ => (&CONV, "w2x2_fast"),
    };
    let bias_part = match (sg, db) {
        (true, Some(db)) => {
            pr.flags = FLAG_BIAS;
            Some(if direct { db.clone() } else { gpu.tensor(&format!("{label}.bias_partial"), &[wp.parts, g.o])? })
        }
        (true, None) => Some(dummy(gpu)?),
        (false, _) => None,
    };
    let mut tensors = vec![x, dy, &part];
    tensors.extend(bias_part.as_ref());
    let mut constants = vec![("WG", wg as f64)];
    if sg {
        constants.push(("OB16", ob16 as u32 as f64));
    }
    let grid = [cchunks, nob, wp.parts];
    launch_with(gpu, plan, shader, format!("{label}.{entry}"), entry, pr, tensors, constants, grid)?;
    if !direct {
        reduce(gpu, plan, label, &part, wp.parts, dw)?;
    }
    match (bias_part.as_ref(), db) {
        (Some(bp), Some(db)) => {
            if !direct {
                reduce(gpu, plan, &format!("{label}.bias"), bp, wp.parts, db)?;
            }
            Ok(true)
        }
        _ => Ok(false),
    }
}

/// Any other shape: one invocation per weight and image group, then a
/// reduce over the groups. db is left to its own pass.
fn bwd_weight_general(
    gpu: &Gpu,
    plan: &mut Plan,
    label: &str,
    g: ConvGeom,
    x: &Tensor,
    dy: &Tensor,
    dw: &Tensor,
) -> Result<bool> {
    let m = g.o * g.c * g.k * g.k;
    let mut pr = g.params();
    let (groups, nper) = split_images(gpu, g.n, m, 2048usize.div_ceil(m));
    pr.nper = nper as u32;
    pr.parts = groups as u32;
    let part = gpu.tensor(&format!("{label}.partial"), &[groups, m])?;
    let entry = "conv_bwd_weight_general";
    launch(gpu, plan, format!("{label}.{entry}"), entry, pr, vec![x, dy, &part], groups * m)?;
    reduce(gpu, plan, label, &part, groups, dw)?;
    Ok(false)
}

/// db[o] = sum over n, oy, ox of dy[n, o, oy, ox].
fn bias_grad(
    gpu: &Gpu,
    label: &str,
    dy: &Tensor,
    n: usize,
    o: usize,
    oh: usize,
    ow: usize,
    db: &Tensor,
) -> Result<Plan> {
    let mut plan = Plan::new();
    let (groups, nper) = split_images(gpu, n, o, 256usize.div_ceil(o.max(1)));
    let pr = ConvParams {
        n: n as u32,
        o: o as u32,
        oh: oh as u32,
        ow: ow as u32,
        nper: nper as u32,
        parts: groups as u32,
        ..Default::default()
    };
    let part = gpu.tensor(&format!("{label}.bias_partial"), &[groups, o])?;
    launch(gpu, &mut plan, format!("{label}.bias_grad_partial"), "bias_grad_partial", pr, vec![dy, &part], groups * o)?;
    reduce(gpu, &mut plan, &format!("{label}.bias"), &part, groups, db)?;
    Ok(plan)
}

fn check_weight(op: &str, w: &Tensor, c_in: usize, c_name: &str, x: &Tensor) -> Result<[usize; 4]> {
    let ws = dims4(op, w)?;
    ensure_shape!(
        ws[2] == ws[3] && ws[2] >= 1,
        op,
        "'{}' {:?} must have a square kernel [.., .., K, K]",
        w.name,
        w.shape
    );
    ensure_shape!(
        ws[1] == c_in || c_name.is_empty(),
        op,
        "'{}' {:?} has {} input channels but '{}' {:?} has {} {c_name}",
        w.name,
        w.shape,
        ws[1],
        x.name,
        x.shape,
        c_in
    );
    Ok(ws)
}

fn check_bias(op: &str, b: Option<&Tensor>, o: usize) -> Result<()> {
    if let Some(b) = b {
        ensure_shape!(b.shape == [o], op, "'{}' {:?} must be [{o}]", b.name, b.shape);
    }
    Ok(())
}

fn check_out(op: &str, t: &Tensor, want: [usize; 4]) -> Result<()> {
    ensure_shape!(t.shape == want, op, "'{}' is {:?}, expected {:?}", t.name, t.shape, want);
    ensure_shape!(want.iter().all(|&d| d > 0), op, "'{}' would be {:?}: empty output", t.name, want);
    Ok(())
}

/// The checked geometry of a convolution forward (shapes as [`conv2d_forward`]).
fn forward_geom(op: &str, x: &Tensor, w: &Tensor, b: Option<&Tensor>, y: &Tensor, cfg: Conv2dCfg) -> Result<ConvGeom> {
    ensure_shape!(cfg.stride >= 1, op, "stride must be >= 1");
    let [n, c, h, wd] = dims4(op, x)?;
    let [o, _, k, _] = check_weight(op, w, c, "channels", x)?;
    check_bias(op, b, o)?;
    let (oh, ow) = (conv2d_out_size(h, k, cfg), conv2d_out_size(wd, k, cfg));
    check_out(op, y, [n, o, oh, ow])?;
    let g = ConvGeom { n, c, h, w: wd, o, oh, ow, k, s: cfg.stride, p: cfg.pad };
    Ok(g)
}

/// Convolution forward: `y = conv2d(x, w) + b`.
///
/// x: [N, C, H, W], w: [O, C, K, K], b: [O] (optional), y: [N, O, OH, OW]
/// with `OH = conv2d_out_size(H, K, cfg)`, `OW = conv2d_out_size(W, K, cfg)`.
pub fn conv2d_forward(
    gpu: &Gpu,
    x: &Tensor,
    w: &Tensor,
    b: Option<&Tensor>,
    y: &Tensor,
    cfg: Conv2dCfg,
) -> Result<Plan> {
    let op = "conv2d_forward";
    let g = forward_geom(op, x, w, b, y, cfg)?;
    core_fwd(gpu, &format!("{op}({})", y.name), pick_fwd(gpu, g, b.is_some()), g, x, w, b, y, None)
}

/// A forced route refused with its reason.
fn forced(op: &str, route: Route, g: ConvGeom, gpu: &Gpu) -> Result<()> {
    match route_refusal(route, g, RouteCaps::of(gpu)) {
        Some(m) => Err(crate::gpu::GpuError::Shape { op: op.into(), message: m }),
        None => Ok(()),
    }
}

/// [`conv2d_forward`] on the route given instead of the one [`fwd_route`]
/// chooses (tests and benchmarks compare routes); a route that cannot run
/// the shape is an error.
pub fn conv2d_forward_on(
    gpu: &Gpu,
    x: &Tensor,
    w: &Tensor,
    b: Option<&Tensor>,
    y: &Tensor,
    cfg: Conv2dCfg,
    route: FwdRoute,
) -> Result<Plan> {
    let op = "conv2d_forward_on";
    let g = forward_geom(op, x, w, b, y, cfg)?;
    forced(op, Route::Fwd(route), g, gpu)?;
    core_fwd(gpu, &format!("{op}({})", y.name), route, g, x, w, b, y, None)
}

/// [`conv2d_forward`] that also gives the batch-norm partial statistics of
/// `y` where its kernel can write them (the subgroup 3x3 kernel: 3x3, stride
/// 1, pad 1, `W % 4 == 0`), so that a batch norm of `y` needs no pass of its
/// own over `y` ([`norm::batch_norm_forward_train_partials`]). Elsewhere the
/// statistics are `None` and the plan is `conv2d_forward`'s.
pub fn conv2d_forward_bn_stats(
    gpu: &Gpu,
    x: &Tensor,
    w: &Tensor,
    b: Option<&Tensor>,
    y: &Tensor,
    cfg: Conv2dCfg,
) -> Result<(Plan, Option<norm::BnPartials>)> {
    let op = "conv2d_forward_bn_stats";
    let g = forward_geom(op, x, w, b, y, cfg)?;
    let parts = stats_parts(g);
    let route = pick_fwd_bn(gpu, g, b.is_some());
    let stats = (route == FwdRoute::Subgroup3x3)
        .then(|| gpu.tensor(&format!("{}.bn_tile_stats", y.name), &[g.o * parts * norm::PARTIAL_LEN]))
        .transpose()?;
    let plan = core_fwd(gpu, &format!("{op}({})", y.name), route, g, x, w, b, y, stats.as_ref())?;
    Ok((plan, stats.map(|tensor| norm::BnPartials { of: y.clone(), tensor, parts })))
}

/// Convolution backward with respect to the input (overwrites `d_x`): the
/// transposed convolution of `d_y` with `w`.
///
/// d_y: [N, O, OH, OW], w: [O, C, K, K], d_x: [N, C, H, W]
/// with `OH = conv2d_out_size(H, K, cfg)`.
pub fn conv2d_backward_input(gpu: &Gpu, d_y: &Tensor, w: &Tensor, d_x: &Tensor, cfg: Conv2dCfg) -> Result<Plan> {
    let op = "conv2d_backward_input";
    ensure_shape!(cfg.stride >= 1, op, "stride must be >= 1");
    let [n, c, h, wd] = dims4(op, d_x)?;
    let [o, _, k, _] = check_weight(op, w, c, "channels", d_x)?;
    let (oh, ow) = (conv2d_out_size(h, k, cfg), conv2d_out_size(wd, k, cfg));
    check_out(op, d_y, [n, o, oh, ow])?;
    let g = ConvGeom { n, c, h, w: wd, o, oh, ow, k, s: cfg.stride, p: cfg.pad };
    core_bwd_input(gpu, &format!("{op}({})", d_x.name), pick_bwd_input(gpu, g, false), g, d_y, w, None, d_x)
}

/// [`conv2d_backward_input`] on the route given (see [`conv2d_forward_on`]).
pub fn conv2d_backward_input_on(
    gpu: &Gpu,
    d_y: &Tensor,
    w: &Tensor,
    d_x: &Tensor,
    cfg: Conv2dCfg,
    route: BwdInputRoute,
) -> Result<Plan> {
    let op = "conv2d_backward_input_on";
    ensure_shape!(cfg.stride >= 1, op, "stride must be >= 1");
    let [n, c, h, wd] = dims4(op, d_x)?;
    let [o, _, k, _] = check_weight(op, w, c, "channels", d_x)?;
    let g = ConvGeom::conv2d(n, c, h, wd, o, k, cfg);
    check_out(op, d_y, [n, o, g.oh, g.ow])?;
    forced(op, Route::BwdInput(route), g, gpu)?;
    core_bwd_input(gpu, &format!("{op}({})", d_x.name), route, g, d_y, w, None, d_x)
}

/// Convolution backward with respect to the weights and bias (overwrites
/// `d_w` and `d_b`; deterministic fixed-order sums over N, OH, OW).
///
/// x: [N, C, H, W], d_y: [N, O, OH, OW], d_w: [O, C, K, K], d_b: [O] (optional).
pub fn conv2d_backward_weight(
    gpu: &Gpu,
    x: &Tensor,
    d_y: &Tensor,
    d_w: &Tensor,
    d_b: Option<&Tensor>,
    cfg: Conv2dCfg,
) -> Result<Plan> {
    let op = "conv2d_backward_weight";
    ensure_shape!(cfg.stride >= 1, op, "stride must be >= 1");
    let [n, c, h, wd] = dims4(op, x)?;
    let [o, _, k, _] = check_weight(op, d_w, c, "channels", x)?;
    check_bias(op, d_b, o)?;
    let (oh, ow) = (conv2d_out_size(h, k, cfg), conv2d_out_size(wd, k, cfg));
    check_out(op, d_y, [n, o, oh, ow])?;
    let g = ConvGeom { n, c, h, w: wd, o, oh, ow, k, s: cfg.stride, p: cfg.pad };
    let label = format!("{op}({})", d_w.name);
    core_bwd_weight(gpu, &label, pick_weight(gpu, g, d_b.is_some()), g, x, d_y, d_w, d_b)
}

/// [`conv2d_backward_weight`] on the route given (see [`conv2d_forward_on`]).
pub fn conv2d_backward_weight_on(
    gpu: &Gpu,
    x: &Tensor,
    d_y: &Tensor,
    d_w: &Tensor,
    d_b: Option<&Tensor>,
    cfg: Conv2dCfg,
    route: WeightRoute,
) -> Result<Plan> {
    let op = "conv2d_backward_weight_on";
    ensure_shape!(cfg.stride >= 1, op, "stride must be >= 1");
    let [n, c, h, wd] = dims4(op, x)?;
    let [o, _, k, _] = check_weight(op, d_w, c, "channels", x)?;
    check_bias(op, d_b, o)?;
    let g = ConvGeom::conv2d(n, c, h, wd, o, k, cfg);
    check_out(op, d_y, [n, o, g.oh, g.ow])?;
    forced(op, Route::Weight(route), g, gpu)?;
    core_bwd_weight(gpu, &format!("{op}({})", d_w.name), route, g, x, d_y, d_w, d_b)
}

fn check_transpose_cfg(op: &str, cfg: ConvTranspose2dCfg) -> Result<()> {
    ensure_shape!(cfg.stride >= 1, op, "stride must be >= 1");
    ensure_shape!(cfg.output_pad < cfg.stride, op, "output_pad {} must be < stride {}", cfg.output_pad, cfg.stride);
    Ok(())
}

/// The core geometry of a transposed convolution: its output is the core's
/// "input" side `[n, cout, oh, ow]`, its input the core's "output" side.
fn transpose_geom(op: &str, xs: [usize; 4], ws: [usize; 4], cfg: ConvTranspose2dCfg) -> Result<ConvGeom> {
    let [n, cin, h, wd] = xs;
    let [_, cout, k, _] = ws;
    let (oh, ow) = (conv_transpose2d_out_size(h, k, cfg), conv_transpose2d_out_size(wd, k, cfg));
    let ccfg = Conv2dCfg { stride: cfg.stride, pad: cfg.pad };
    ensure_shape!(
        conv2d_out_size(oh, k, ccfg) == h && conv2d_out_size(ow, k, ccfg) == wd,
        op,
        "kernel {k}, stride {}, pad {} do not fit an input of {h}x{wd}",
        cfg.stride,
        cfg.pad
    );
    Ok(ConvGeom { n, c: cout, h: oh, w: ow, o: cin, oh: h, ow: wd, k, s: cfg.stride, p: cfg.pad })
}

/// Transposed convolution forward: `y = conv_transpose2d(x, w) + b`.
///
/// x: [N, Cin, H, W], w: [Cin, Cout, K, K], b: [Cout] (optional),
/// y: [N, Cout, OH, OW] with `OH = conv_transpose2d_out_size(H, K, cfg)`.
pub fn conv_transpose2d_forward(
    gpu: &Gpu,
    x: &Tensor,
    w: &Tensor,
    b: Option<&Tensor>,
    y: &Tensor,
    cfg: ConvTranspose2dCfg,
) -> Result<Plan> {
    let op = "conv_transpose2d_forward";
    check_transpose_cfg(op, cfg)?;
    let xs = dims4(op, x)?;
    let ws = check_weight(op, w, 0, "", x)?;
    ensure_shape!(
        ws[0] == xs[1],
        op,
        "'{}' {:?} has {} input channels but '{}' {:?} has {}",
        w.name,
        w.shape,
        ws[0],
        x.name,
        x.shape,
        xs[1]
    );
    check_bias(op, b, ws[1])?;
    let oh = conv_transpose2d_out_size(xs[2], ws[2], cfg);
    let ow = conv_transpose2d_out_size(xs[3], ws[2], cfg);
    check_out(op, y, [xs[0], ws[1], oh, ow])?;
    let g = transpose_geom(op, xs, ws, cfg)?;
    core_bwd_input(gpu, &format!("{op}({})", y.name), pick_bwd_input(gpu, g, b.is_some()), g, x, w, b, y)
}

/// Transposed convolution backward with respect to the input (overwrites
/// `d_x`): the convolution of `d_y` with `w`.
///
/// d_y: [N, Cout, OH, OW], w: [Cin, Cout, K, K], d_x: [N, Cin, H, W].
pub fn conv_transpose2d_backward_input(
    gpu: &Gpu,
    d_y: &Tensor,
    w: &Tensor,
    d_x: &Tensor,
    cfg: ConvTranspose2dCfg,
) -> Result<Plan> {
    let op = "conv_transpose2d_backward_input";
    check_transpose_cfg(op, cfg)?;
    let xs = dims4(op, d_x)?;
    let ws = check_weight(op, w, 0, "", d_x)?;
    ensure_shape!(
        ws[0] == xs[1],
        op,
        "'{}' {:?} has {} input channels but '{}' {:?} has {}",
        w.name,
        w.shape,
        ws[0],
        d_x.name,
        d_x.shape,
        xs[1]
    );
    let oh = conv_transpose2d_out_size(xs[2], ws[2], cfg);
    let ow = conv_transpose2d_out_size(xs[3], ws[2], cfg);
    check_out(op, d_y, [xs[0], ws[1], oh, ow])?;
    let g = transpose_geom(op, xs, ws, cfg)?;
    core_fwd(gpu, &format!("{op}({})", d_x.name), pick_fwd(gpu, g, false), g, d_y, w, None, d_x, None)
}

/// Transposed convolution backward with respect to the weights and bias
/// (overwrites `d_w` and `d_b`; deterministic).
///
/// x: [N, Cin, H, W], d_y: [N, Cout, OH, OW], d_w: [Cin, Cout, K, K], d_b: [Cout] (optional).
pub fn conv_transpose2d_backward_weight(
    gpu: &Gpu,
    x: &Tensor,
    d_y: &Tensor,
    d_w: &Tensor,
    d_b: Option<&Tensor>,
    cfg: ConvTranspose2dCfg,
) -> Result<Plan> {
    let op = "conv_transpose2d_backward_weight";
    check_transpose_cfg(op, cfg)?;
    let xs = dims4(op, x)?;
    let ws = check_weight(op, d_w, 0, "", x)?;
    ensure_shape!(
        ws[0] == xs[1],
        op,
        "'{}' {:?} has {} input channels but '{}' {:?} has {}",
        d_w.name,
        d_w.shape,
        ws[0],
        x.name,
        x.shape,
        xs[1]
    );
    check_bias(op, d_b, ws[1])?;
    let oh = conv_transpose2d_out_size(xs[2], ws[2], cfg);
    let ow = conv_transpose2d_out_size(xs[3], ws[2], cfg);
    check_out(op, d_y, [xs[0], ws[1], oh, ow])?;
    let g = transpose_geom(op, xs, ws, cfg)?;
    let label = format!("{op}({})", d_w.name);
    // The core's x is d_y, its dy is x: dw[ci, co] = sum x[ci] * d_y[co] (shifted).
    let mut plan = core_bwd_weight(gpu, &label, pick_weight(gpu, g, false), g, d_y, x, d_w, None)?;
    if let Some(db) = d_b {
        plan.extend(bias_grad(gpu, &label, d_y, xs[0], ws[1], oh, ow, db)?);
    }
    Ok(plan)
}

/// Width of [`im2col`]'s rows: `c * k * k` rounded up to a multiple of 4
/// (the padding columns are 0), so the product with the flattened weights
/// takes the tiled matmul kernels.
pub fn im2col_width(c: usize, k: usize) -> usize {
    (c * k * k).div_ceil(4) * 4
}

/// Unfolds the convolution windows of `x` into rows:
/// `cols[(n OH + oy) OW + ox][(c K + ky) K + kx] = x[n, c, oy s - p + ky, ox s - p + kx]`
/// (0 outside, and in the padding columns). A convolution is then
/// `cols · W^T` with W the `[O, C K K]` weights zero-padded to the width,
/// giving the output channels-last. x: [N, C, H, W], cols: [N OH OW, im2col_width(C, K)].
pub fn im2col(gpu: &Gpu, x: &Tensor, cols: &Tensor, k: usize, cfg: Conv2dCfg) -> Result<Plan> {
    let pr = col_params("im2col", x, cols, k, cfg)?;
    let mut plan = Plan::new();
    let rows = (pr.n * pr.oh * pr.ow) as usize;
    let groups = [rows.div_ceil(WG as usize), pr.c as usize, 1];
    launch_wg(gpu, &mut plan, format!("im2col({})", cols.name), "im2col", pr, vec![x, cols], WG, groups)?;
    Ok(plan)
}

/// The adjoint of [`im2col`] (gather form, overwrites `d_x`): every input
/// element sums the column entries it was copied to. d_cols:
/// [N OH OW, im2col_width(C, K)], d_x: [N, C, H, W].
pub fn col2im(gpu: &Gpu, d_cols: &Tensor, d_x: &Tensor, k: usize, cfg: Conv2dCfg) -> Result<Plan> {
    col2im_bias(gpu, d_cols, d_x, None, k, cfg)
}

/// [`col2im`] plus `b[c]` on every element of channel `c` (b: [C]): the
/// forward of a transposed convolution with bias on the im2col route.
fn col2im_bias(gpu: &Gpu, d_cols: &Tensor, d_x: &Tensor, b: Option<&Tensor>, k: usize, cfg: Conv2dCfg) -> Result<Plan> {
    let mut pr = col_params("col2im", d_x, d_cols, k, cfg)?;
    let (bt, flags) = bias_binding(gpu, b)?;
    pr.flags = flags;
    let mut plan = Plan::new();
    launch(gpu, &mut plan, format!("col2im({})", d_x.name), "col2im", pr, vec![d_cols, d_x, &bt], d_x.numel())?;
    Ok(plan)
}

/// The geometry of an unfolding of `x` into `cols` (checked), the width in `opad`.
fn col_params(op: &str, x: &Tensor, cols: &Tensor, k: usize, cfg: Conv2dCfg) -> Result<ConvParams> {
    ensure_shape!(cfg.stride >= 1 && k >= 1, op, "stride and kernel size must be >= 1");
    let [n, c, h, w] = dims4(op, x)?;
    let (oh, ow) = (conv2d_out_size(h, k, cfg), conv2d_out_size(w, k, cfg));
    let width = im2col_width(c, k);
    ensure_shape!(
        cols.shape == [n * oh * ow, width] && oh * ow > 0,
        op,
        "'{}' is {:?}, expected [{}, {width}] for '{}' {:?} (k {k}, {cfg:?})",
        cols.name,
        cols.shape,
        n * oh * ow,
        x.name,
        x.shape
    );
    let mut pr = ConvGeom { n, c, h, w, o: 0, oh, ow, k, s: cfg.stride, p: cfg.pad }.params();
    pr.opad = width as u32;
    Ok(pr)
}

/// CPU references (f64), written directly from the definitions (scatter
/// form for the transposed operations), independent of the GPU's mapping.
pub mod cpu {
    use super::{conv2d_out_size, conv_transpose2d_out_size, Conv2dCfg, ConvTranspose2dCfg};

    /// Calls `f(oy, ox, iy, ix, ky, kx)` for every output position and tap
    /// whose input position lies inside the image.
    fn taps(
        h: usize,
        w: usize,
        oh: usize,
        ow: usize,
        k: usize,
        s: usize,
        p: usize,
        mut f: impl FnMut(usize, usize, usize, usize, usize, usize),
    ) {
        for oy in 0..oh {
            for ky in 0..k {
                let iy = (oy * s + ky) as isize - p as isize;
                if iy < 0 || iy >= h as isize {
                    continue;
                }
                for ox in 0..ow {
                    for kx in 0..k {
                        let ix = (ox * s + kx) as isize - p as isize;
                        if ix < 0 || ix >= w as isize {
                            continue;
                        }
                        f(oy, ox, iy as usize, ix as usize, ky, kx);
                    }
                }
            }
        }
    }

    /// x: [N, C, H, W] (shape xs), w: [O, C, K, K] (shape ws), b: [O] -> y: [N, O, OH, OW].
    pub fn conv2d_forward(
        x: &[f64],
        xs: [usize; 4],
        w: &[f64],
        ws: [usize; 4],
        b: Option<&[f64]>,
        cfg: Conv2dCfg,
    ) -> Vec<f64> {
        let [n, c, h, wd] = xs;
        let [o, _, k, _] = ws;
        let (oh, ow) = (conv2d_out_size(h, k, cfg), conv2d_out_size(wd, k, cfg));
        let mut y = vec![0.0; n * o * oh * ow];
        for ni in 0..n {
            for oi in 0..o {
                let yb = (ni * o + oi) * oh * ow;
                if let Some(b) = b {
                    y[yb..yb + oh * ow].iter_mut().for_each(|v| *v = b[oi]);
                }
                for ci in 0..c {
                    let xb = (ni * c + ci) * h * wd;
                    let wb = (oi * c + ci) * k * k;
                    taps(h, wd, oh, ow, k, cfg.stride, cfg.pad, |oy, ox, iy, ix, ky, kx| {
                        y[yb + oy * ow + ox] += x[xb + iy * wd + ix] * w[wb + ky * k + kx];
                    });
                }
            }
        }
        y
    }

    /// d_y: [N, O, OH, OW], w: [O, C, K, K] -> d_x: [N, C, H, W] (shape xs).
    pub fn conv2d_backward_input(d_y: &[f64], w: &[f64], ws: [usize; 4], xs: [usize; 4], cfg: Conv2dCfg) -> Vec<f64> {
        let [n, c, h, wd] = xs;
        let [o, _, k, _] = ws;
        let (oh, ow) = (conv2d_out_size(h, k, cfg), conv2d_out_size(wd, k, cfg));
        let mut dx = vec![0.0; n * c * h * wd];
        for ni in 0..n {
            for oi in 0..o {
                let yb = (ni * o + oi) * oh * ow;
                for ci in 0..c {
                    let xb = (ni * c + ci) * h * wd;
                    let wb = (oi * c + ci) * k * k;
                    taps(h, wd, oh, ow, k, cfg.stride, cfg.pad, |oy, ox, iy, ix, ky, kx| {
                        dx[xb + iy * wd + ix] += d_y[yb + oy * ow + ox] * w[wb + ky * k + kx];
                    });
                }
            }
        }
        dx
    }

    /// x: [N, C, H, W], d_y: [N, O, OH, OW] (shape ys), kernel k
    /// -> (d_w: [O, C, K, K], d_b: [O]).
    pub fn conv2d_backward_weight(
        x: &[f64],
        xs: [usize; 4],
        d_y: &[f64],
        ys: [usize; 4],
        k: usize,
        cfg: Conv2dCfg,
    ) -> (Vec<f64>, Vec<f64>) {
        let [n, c, h, wd] = xs;
        let [_, o, oh, ow] = ys;
        let mut dw = vec![0.0; o * c * k * k];
        let mut db = vec![0.0; o];
        for ni in 0..n {
            for oi in 0..o {
                let yb = (ni * o + oi) * oh * ow;
                db[oi] += d_y[yb..yb + oh * ow].iter().sum::<f64>();
                for ci in 0..c {
                    let xb = (ni * c + ci) * h * wd;
                    let wb = (oi * c + ci) * k * k;
                    taps(h, wd, oh, ow, k, cfg.stride, cfg.pad, |oy, ox, iy, ix, ky, kx| {
                        dw[wb + ky * k + kx] += d_y[yb + oy * ow + ox] * x[xb + iy * wd + ix];
                    });
                }
            }
        }
        (dw, db)
    }

    /// Scatter form: y[n, co, iy s - p + ky, ix s - p + kx] += x[n, ci, iy, ix] w[ci, co, ky, kx];
    /// positions outside [0, OH) x [0, OW) are dropped.
    fn transpose_taps(
        h: usize,
        w: usize,
        oh: usize,
        ow: usize,
        k: usize,
        s: usize,
        p: usize,
        mut f: impl FnMut(usize, usize, usize, usize, usize, usize),
    ) {
        for iy in 0..h {
            for ky in 0..k {
                let oy = (iy * s + ky) as isize - p as isize;
                if oy < 0 || oy >= oh as isize {
                    continue;
                }
                for ix in 0..w {
                    for kx in 0..k {
                        let ox = (ix * s + kx) as isize - p as isize;
                        if ox < 0 || ox >= ow as isize {
                            continue;
                        }
                        f(iy, ix, oy as usize, ox as usize, ky, kx);
                    }
                }
            }
        }
    }

    /// x: [N, Cin, H, W], w: [Cin, Cout, K, K], b: [Cout] -> y: [N, Cout, OH, OW].
    pub fn conv_transpose2d_forward(
        x: &[f64],
        xs: [usize; 4],
        w: &[f64],
        ws: [usize; 4],
        b: Option<&[f64]>,
        cfg: ConvTranspose2dCfg,
    ) -> Vec<f64> {
        let [n, cin, h, wd] = xs;
        let [_, cout, k, _] = ws;
        let (oh, ow) = (conv_transpose2d_out_size(h, k, cfg), conv_transpose2d_out_size(wd, k, cfg));
        let mut y = vec![0.0; n * cout * oh * ow];
        for ni in 0..n {
            for co in 0..cout {
                let yb = (ni * cout + co) * oh * ow;
                if let Some(b) = b {
                    y[yb..yb + oh * ow].iter_mut().for_each(|v| *v = b[co]);
                }
                for ci in 0..cin {
                    let xb = (ni * cin + ci) * h * wd;
                    let wb = (ci * cout + co) * k * k;
                    transpose_taps(h, wd, oh, ow, k, cfg.stride, cfg.pad, |iy, ix, oy, ox, ky, kx| {
                        y[yb + oy * ow + ox] += x[xb + iy * wd + ix] * w[wb + ky * k + kx];
                    });
                }
            }
        }
        y
    }

    /// d_y: [N, Cout, OH, OW], w: [Cin, Cout, K, K] -> d_x: [N, Cin, H, W] (shape xs).
    pub fn conv_transpose2d_backward_input(
        d_y: &[f64],
        w: &[f64],
        ws: [usize; 4],
        xs: [usize; 4],
        cfg: ConvTranspose2dCfg,
    ) -> Vec<f64> {
        let [n, cin, h, wd] = xs;
        let [_, cout, k, _] = ws;
        let (oh, ow) = (conv_transpose2d_out_size(h, k, cfg), conv_transpose2d_out_size(wd, k, cfg));
        let mut dx = vec![0.0; n * cin * h * wd];
        for ni in 0..n {
            for co in 0..cout {
                let yb = (ni * cout + co) * oh * ow;
                for ci in 0..cin {
                    let xb = (ni * cin + ci) * h * wd;
                    let wb = (ci * cout + co) * k * k;
                    transpose_taps(h, wd, oh, ow, k, cfg.stride, cfg.pad, |iy, ix, oy, ox, ky, kx| {
                        dx[xb + iy * wd + ix] += d_y[yb + oy * ow + ox] * w[wb + ky * k + kx];
                    });
                }
            }
        }
        dx
    }

    /// x: [N, Cin, H, W], d_y: [N, Cout, OH, OW] (shape ys), kernel k
    /// -> (d_w: [Cin, Cout, K, K], d_b: [Cout]).
    pub fn conv_transpose2d_backward_weight(
        x: &[f64],
        xs: [usize; 4],
        d_y: &[f64],
        ys: [usize; 4],
        k: usize,
        cfg: ConvTranspose2dCfg,
    ) -> (Vec<f64>, Vec<f64>) {
        let [n, cin, h, wd] = xs;
        let [_, cout, oh, ow] = ys;
        let mut dw = vec![0.0; cin * cout * k * k];
        let mut db = vec![0.0; cout];
        for ni in 0..n {
            for co in 0..cout {
                let yb = (ni * cout + co) * oh * ow;
                db[co] += d_y[yb..yb + oh * ow].iter().sum::<f64>();
                for ci in 0..cin {
                    let xb = (ni * cin + ci) * h * wd;
                    let wb = (ci * cout + co) * k * k;
                    transpose_taps(h, wd, oh, ow, k, cfg.stride, cfg.pad, |iy, ix, oy, ox, ky, kx| {
                        dw[wb + ky * k + kx] += x[xb + iy * wd + ix] * d_y[yb + oy * ow + ox];
                    });
                }
            }
        }
        (dw, db)
    }
}
