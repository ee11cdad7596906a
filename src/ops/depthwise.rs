//! Depthwise convolution (`shaders/depthwise.wgsl`): PyTorch's
//! `Conv2d(C, C, K, stride, pad, groups=C)`, one `K x K` filter per channel
//! (MobileNetV2's 3x3 layers, stride 1 and 2).
//!
//! Shapes: x / d_x `[N, C, H, W]`, w / d_w `[C, 1, K, K]` (K odd or even,
//! at most 7), b / d_b `[C]` (optional), y / d_y `[N, C, OH, OW]` with
//! `OH = conv2d_out_size(H, K, cfg)`; the channels-last twins (the frozen
//! MobileNetV2's) take x `[N, H, W, C]`, w `[K, K, C]`, y `[N, OH, OW, C]`.
//!
//! Kernels: the NCHW layer (forward, input gradient, weight gradient) is
//! general: one invocation per element (the input gradient a gather, no
//! atomics), and for the weights one workgroup per channel with a
//! fixed-order reduction. The channels-last forward and input gradient
//! compute 4 channels (a vec4) per invocation, and for 3x3 pad 1 at stride
//! 1 and 2 fast twins compute 4 channels x 4 pixels (x 4 output rows for the
//! forward and the stride-1 input gradient, `dwc3_tile`). The forwards can clamp
//! to [0, 6] (ReLU6 fused). Every kernel is deterministic and overwrites its
//! outputs.

use bytemuck::{Pod, Zeroable};

use crate::ensure_shape;
use crate::gpu::{Gpu, Grid, Kernel, KernelChoice, KernelSpec, Plan, Result, Tensor};
use crate::param_struct;
use crate::shaders::DEPTHWISE;

pub use super::conv::{conv2d_out_size, Conv2dCfg};

/// Workgroup size of every depthwise kernel (the weight gradient's
/// reduction needs a power of two of at least K*K + 1).
const WG: u32 = 64;
/// Largest kernel side (the weight gradient keeps K*K + 1 sums per lane).
pub const MAX_K: usize = 7;

/// Mirrors `DwParams` in `depthwise.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct DwParams {
    pub n: u32,
    pub c: u32,
    pub h: u32,
    pub w: u32,
    pub oh: u32,
    pub ow: u32,
    pub k: u32,
    pub stride: u32,
    pub pad: u32,
    pub flags: u32,
    pub total: u32,
    pub _pad0: u32,
}

pub fn param_structs() -> Vec<super::ParamStruct> {
    vec![param_struct!(DEPTHWISE, DwParams)]
}

/// Mirrors `FLAG_*` in `depthwise.wgsl`.
const FLAG_BIAS: u32 = 1;
const FLAG_RELU6: u32 = 2;
const FLAG_FLIP: u32 = 4;
const FLAG_MASK6: u32 = 8;

/// The launch parameters of one geometry, after the checks both layouts
/// share: kernel side within `1..=MAX_K`, the output size, u32 indices.
/// `xs` / `ys` are the x-side and y-side tensors (for the messages).
#[allow(clippy::too_many_arguments)]
fn params(
    op: &str,
    xs: &Tensor,
    ys: &Tensor,
    want_y: &[usize],
    (n, c, h, w): (usize, usize, usize, usize),
    k: usize,
    cfg: Conv2dCfg,
) -> Result<DwParams> {
    ensure_shape!((1..=MAX_K).contains(&k), op, "kernel size {k} must be 1..={MAX_K}");
    ensure_shape!(ys.shape == want_y, op, "'{}' is {:?}, expected {:?}", ys.name, ys.shape, want_y);
    ensure_shape!(ys.numel() > 0, op, "'{}' would be {:?}: empty output", ys.name, ys.shape);
    ensure_shape!(xs.numel().max(ys.numel()) <= u32::MAX as usize, op, "'{}' is too large for u32 indices", xs.name);
    let (oh, ow) = (conv2d_out_size(h, k, cfg), conv2d_out_size(w, k, cfg));
    Ok(DwParams {
        n: n as u32,
        c: c as u32,
        h: h as u32,
        w: w as u32,
        oh: oh as u32,
        ow: ow as u32,
        k: k as u32,
        stride: cfg.stride as u32,
        pad: cfg.pad as u32,
        ..Default::default()
    })
}

/// Checks x-side `[N, C, H, W]`, w `[C, 1, K, K]`, y-side `[N, C, OH, OW]`.
fn geometry(op: &str, x: &Tensor, w: &Tensor, y: &Tensor, cfg: Conv2dCfg) -> Result<DwParams> {
    ensure_shape!(cfg.stride >= 1, op, "stride must be >= 1");
    ensure_shape!(x.shape.len() == 4, op, "'{}' must be [N, C, H, W], got {:?}", x.name, x.shape);
    let (n, c, h, wd) = (x.shape[0], x.shape[1], x.shape[2], x.shape[3]);
    ensure_shape!(
        w.shape.len() == 4 && w.shape[0] == c && w.shape[1] == 1 && w.shape[2] == w.shape[3],
        op,
        "'{}' {:?} must be [{c}, 1, K, K] for the {c} channels of '{}' {:?}",
        w.name,
        w.shape,
        x.name,
        x.shape
    );
    let k = w.shape[2];
    let want = [n, c, conv2d_out_size(h, k, cfg), conv2d_out_size(wd, k, cfg)];
    params(op, x, y, &want, (n, c, h, wd), k, cfg)
}

/// Checks the channels-last geometry: x-side `[N, H, W, C]`, w `[K, K, C]`,
/// y-side `[N, OH, OW, C]`, `C % 4 == 0`.
fn geometry_nhwc(op: &str, x: &Tensor, w: &Tensor, y: &Tensor, cfg: Conv2dCfg) -> Result<DwParams> {
    ensure_shape!(cfg.stride >= 1, op, "stride must be >= 1");
    ensure_shape!(x.shape.len() == 4, op, "'{}' must be [N, H, W, C], got {:?}", x.name, x.shape);
    let (n, h, wd, c) = (x.shape[0], x.shape[1], x.shape[2], x.shape[3]);
    ensure_shape!(c % 4 == 0 && c > 0, op, "'{}' {:?}: the channel count must be a multiple of 4", x.name, x.shape);
    ensure_shape!(
        w.shape.len() == 3 && w.shape[2] == c && w.shape[0] == w.shape[1],
        op,
        "'{}' {:?} must be [K, K, {c}] for the {c} channels of '{}' {:?}",
        w.name,
        w.shape,
        x.name,
        x.shape
    );
    let k = w.shape[0];
    let want = [n, conv2d_out_size(h, k, cfg), conv2d_out_size(wd, k, cfg), c];
    params(op, x, y, &want, (n, c, h, wd), k, cfg)
}

/// `b` (checked `[C]`; sets `FLAG_BIAS` in `p`), or a placeholder to bind.
fn bias_or_placeholder(gpu: &Gpu, op: &str, b: Option<&Tensor>, p: &mut DwParams) -> Result<Tensor> {
    match b {
        Some(b) => {
            ensure_shape!(b.shape == [p.c as usize], op, "'{}' {:?} must be [{}]", b.name, b.shape, p.c);
            p.flags |= FLAG_BIAS;
            Ok(b.clone())
        }
        None => gpu.tensor("depthwise.no_bias", &[4]),
    }
}

fn launch(gpu: &Gpu, entry: &str, p: DwParams, ts: Vec<&Tensor>, grid: Grid) -> Result<Kernel> {
    gpu.kernel(KernelSpec {
        label: format!("{entry}({})", ts.last().map(|t| t.name.as_str()).unwrap_or("")),
        shader: &DEPTHWISE,
        entry,
        constants: vec![("WG", WG as f64)],
        params: p,
        tensors: ts,
        grid,
    })
}

/// One invocation per `per` elements of `t`.
fn threads(t: &Tensor, per: usize) -> Grid {
    Grid::Threads { n: (t.numel() / per) as u64, wg: WG }
}

/// `y = depthwise_conv2d(x, w) + b`, clamped to [0, 6] when `relu6` (the
/// activation fused). x: [N, C, H, W], w: [C, 1, K, K], b: [C] (optional),
/// y: [N, C, OH, OW].
pub fn depthwise_forward(
    gpu: &Gpu,
    x: &Tensor,
    w: &Tensor,
    b: Option<&Tensor>,
    y: &Tensor,
    cfg: Conv2dCfg,
    relu6: bool,
) -> Result<Kernel> {
    let op = "depthwise_forward";
    let mut p = geometry(op, x, w, y, cfg)?;
    let bt = bias_or_placeholder(gpu, op, b, &mut p)?;
    if relu6 {
        p.flags |= FLAG_RELU6;
    }
    p.total = y.numel() as u32;
    launch(gpu, "dw_forward", p, vec![x, w, &bt, y], threads(y, 1))
}

/// The input gradient (overwrites `d_x`). d_y: [N, C, OH, OW], w: [C, 1, K, K],
/// d_x: [N, C, H, W].
pub fn depthwise_backward_input(gpu: &Gpu, d_y: &Tensor, w: &Tensor, d_x: &Tensor, cfg: Conv2dCfg) -> Result<Kernel> {
    let mut p = geometry("depthwise_backward_input", d_x, w, d_y, cfg)?;
    p.total = d_x.numel() as u32;
    launch(gpu, "dw_backward_input", p, vec![d_y, w, d_x], threads(d_x, 1))
}

/// Which channels-last kernels a launch uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum DwPath {
    /// The route [`dw_forward_route`] / [`dw_backward_input_route`] choose.
    #[default]
    Auto,
    /// Always the general kernels (the plain twins, for tests).
    General,
    /// The fast 3x3 route; refused where it cannot run the shape.
    Fast,
}

/// The shape a channels-last depthwise route depends on: the input's
/// `h x w`, the kernel side `k`, stride and padding.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DwShape {
    pub h: usize,
    pub w: usize,
    pub k: usize,
    pub stride: usize,
    pub pad: usize,
}

impl DwShape {
    fn of(p: &DwParams) -> Self {
        DwShape { h: p.h as usize, w: p.w as usize, k: p.k as usize, stride: p.stride as usize, pad: p.pad as usize }
    }

    /// Whether the fast 3x3 kernels apply: k 3, pad 1, stride 1 (then the
    /// output has the input's size) or 2 with `W == 2 OW` and `H == 2 OH`,
    /// and `W % 4 == 0`, `OW % 4 == 0`.
    pub fn fast3(&self) -> bool {
        let cfg = Conv2dCfg { stride: self.stride, pad: self.pad };
        let (oh, ow) = (conv2d_out_size(self.h, self.k, cfg), conv2d_out_size(self.w, self.k, cfg));
        self.k == 3
            && self.pad == 1
            && self.w % 4 == 0
            && ow % 4 == 0
            && (self.stride == 1 || (self.stride == 2 && self.w == 2 * ow && self.h == 2 * oh))
    }
}

/// The kernels of a channels-last depthwise pass.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DwRoute {
    /// `dwc3_tile`: 4 channels x 4 pixels x 4 rows an invocation (the
    /// stride-1 input gradient as the forward of the flipped filter).
    Tile3x3,
    /// `dwc3s2_backward_input_x4`: the stride-2 input gradient, 16 floats an invocation.
    Stride2x4,
    /// `dwc_forward` / `dwc_backward_input`: any shape.
    General,
}

/// The forward's route: the tiled 3x3 kernel where [`DwShape::fast3`], else the general one.
pub fn dw_forward_route(s: DwShape) -> DwRoute {
    if s.fast3() {
        DwRoute::Tile3x3
    } else {
        DwRoute::General
    }
}

/// The input gradient's route: the tiled kernel at stride 1, the 4-pixel
/// stride-2 kernel at stride 2 (both where [`DwShape::fast3`]), else the general one.
pub fn dw_backward_input_route(s: DwShape) -> DwRoute {
    match (s.fast3(), s.stride) {
        (true, 1) => DwRoute::Tile3x3,
        (true, _) => DwRoute::Stride2x4,
        _ => DwRoute::General,
    }
}

/// The route of `path` for shape `s` (`chosen` is the automatic one); the
/// fast route forced where it cannot run is refused.
fn route_of(op: &str, path: DwPath, s: DwShape, chosen: DwRoute) -> Result<DwRoute> {
    match path {
        DwPath::Auto => Ok(chosen),
        DwPath::General => Ok(DwRoute::General),
        DwPath::Fast => {
            ensure_shape!(
                s.fast3(),
                op,
                "the fast route needs k 3, pad 1, stride 1 or 2 (halving exactly) and widths a multiple of 4; this \
                 shape is {s:?}"
            );
            Ok(chosen)
        }
    }
}

/// The route of [`DwPath::Auto`]: `table` (the fixed choice), or with
/// autotune (see [`crate::gpu::autotune`]) the faster of it and the general
/// kernel for this shape, each planned by `kernel_of(path, scratch)` on
/// scratch tensors shaped like `tensors`.
fn tuned(
    gpu: &Gpu,
    op: &str,
    tensors: &[&Tensor],
    flags: u32,
    s: DwShape,
    table: DwRoute,
    mut kernel_of: impl FnMut(DwPath, &[Tensor]) -> Result<Kernel>,
) -> DwRoute {
    if table == DwRoute::General || gpu.caps.choice != KernelChoice::Auto {
        return table;
    }
    let shapes: Vec<String> = tensors.iter().map(|t| format!("{:?}", t.shape)).collect();
    let key = format!("{} k{} s{} p{} flags {flags}", shapes.join(" "), s.k, s.stride, s.pad);
    gpu.autotune.choose(gpu, op, &key, &[table, DwRoute::General], |r| {
        let scratch = tensors
            .iter()
            .map(|t| gpu.tensor(&format!("autotune.{}", t.name), &t.shape))
            .collect::<Result<Vec<_>>>()?;
        let path = if r == DwRoute::General { DwPath::General } else { DwPath::Fast };
        let mut plan = Plan::new();
        plan.push(kernel_of(path, &scratch)?);
        Ok(plan)
    })
}

/// Channels-last forward: `y = depthwise_conv2d(x, w) + b`, clamped to
/// [0, 6] when `relu6`. x: [N, H, W, C], w: [K, K, C] (tap-major: element
/// (ky, kx, c) is PyTorch's `weight[c, 0, ky, kx]`), b: [C] (optional),
/// y: [N, OH, OW, C]; C % 4 == 0.
pub fn depthwise_nhwc_forward(
    gpu: &Gpu,
    x: &Tensor,
    w: &Tensor,
    b: Option<&Tensor>,
    y: &Tensor,
    cfg: Conv2dCfg,
    relu6: bool,
) -> Result<Kernel> {
    depthwise_nhwc_forward_with(gpu, x, w, b, y, cfg, relu6, DwPath::Auto)
}

/// [`depthwise_nhwc_forward`] on a chosen path (the fast twin: 4 channels x
/// 4 pixels x 4 rows per invocation, where [`DwPath::Auto`] finds the 3x3 shapes it
/// needs).
#[allow(clippy::too_many_arguments)]
pub fn depthwise_nhwc_forward_with(
    gpu: &Gpu,
    x: &Tensor,
    w: &Tensor,
    b: Option<&Tensor>,
    y: &Tensor,
    cfg: Conv2dCfg,
    relu6: bool,
    path: DwPath,
) -> Result<Kernel> {
    let op = "depthwise_nhwc_forward";
    let mut p = geometry_nhwc(op, x, w, y, cfg)?;
    let bt = bias_or_placeholder(gpu, op, b, &mut p)?;
    if relu6 {
        p.flags |= FLAG_RELU6;
    }
    let s = DwShape::of(&p);
    let route = match (path, b) {
        (DwPath::Auto, None) => tuned(gpu, op, &[x, w, y], p.flags, s, dw_forward_route(s), |path, t| {
            depthwise_nhwc_forward_with(gpu, &t[0], &t[1], None, &t[2], cfg, relu6, path)
        }),
        (DwPath::Auto, Some(b)) => tuned(gpu, op, &[x, w, y, b], p.flags, s, dw_forward_route(s), |path, t| {
            depthwise_nhwc_forward_with(gpu, &t[0], &t[1], Some(&t[3]), &t[2], cfg, relu6, path)
        }),
        _ => route_of(op, path, s, dw_forward_route(s))?,
    };
    if route == DwRoute::Tile3x3 {
        return launch_tile(gpu, p, vec![x, w, &bt, y]);
    }
    p.total = (y.numel() / 4) as u32;
    launch(gpu, "dwc_forward", p, vec![x, w, &bt, y], threads(y, 4))
}

/// `dwc3_tile` (4 channels x 4 pixels x 4 output rows per invocation) for
/// the fast 3x3 forward geometry `p`, specialised to its sizes.
fn launch_tile(gpu: &Gpu, mut p: DwParams, ts: Vec<&Tensor>) -> Result<Kernel> {
    let (c4, segs, rb) = (p.c / 4, p.ow / 4, p.oh.div_ceil(4));
    let total = p.n as u64 * rb as u64 * segs as u64 * c4 as u64;
    p.total = total as u32;
    gpu.kernel(KernelSpec {
        label: format!("dwc3_tile({})", ts.last().map(|t| t.name.as_str()).unwrap_or("")),
        shader: &DEPTHWISE,
        entry: "dwc3_tile",
        constants: vec![
            ("WG", WG as f64),
            ("T_C4", c4 as f64),
            ("T_SEGS", segs as f64),
            ("T_RB", rb as f64),
            ("T_S2", (p.stride == 2) as u32 as f64),
        ],
        params: p,
        tensors: ts,
        grid: Grid::Threads { n: total, wg: WG },
    })
}

/// Channels-last input gradient (overwrites `d_x`). d_y: [N, OH, OW, C],
/// w: [K, K, C], d_x: [N, H, W, C].
pub fn depthwise_nhwc_backward_input(
    gpu: &Gpu,
    d_y: &Tensor,
    w: &Tensor,
    d_x: &Tensor,
    cfg: Conv2dCfg,
) -> Result<Kernel> {
    depthwise_nhwc_backward_input_with(gpu, d_y, w, d_x, cfg, DwPath::Auto)
}

/// [`depthwise_nhwc_backward_input`] on a chosen path.
pub fn depthwise_nhwc_backward_input_with(
    gpu: &Gpu,
    d_y: &Tensor,
    w: &Tensor,
    d_x: &Tensor,
    cfg: Conv2dCfg,
    path: DwPath,
) -> Result<Kernel> {
    backward_input_nhwc(gpu, d_y, w, d_x, cfg, None, path)
}

/// [`depthwise_nhwc_backward_input`] through the ReLU6 before the layer:
/// `d_x *= [0 < m < 6]`, with `m` (`[N, H, W, C]`, like `d_x`) that ReLU6's
/// output, in the same kernel (no separate pass).
pub fn depthwise_nhwc_backward_input_relu6(
    gpu: &Gpu,
    d_y: &Tensor,
    w: &Tensor,
    d_x: &Tensor,
    cfg: Conv2dCfg,
    m: &Tensor,
) -> Result<Kernel> {
    depthwise_nhwc_backward_input_relu6_with(gpu, d_y, w, d_x, cfg, m, DwPath::Auto)
}

/// [`depthwise_nhwc_backward_input_relu6`] on a chosen path.
pub fn depthwise_nhwc_backward_input_relu6_with(
    gpu: &Gpu,
    d_y: &Tensor,
    w: &Tensor,
    d_x: &Tensor,
    cfg: Conv2dCfg,
    m: &Tensor,
    path: DwPath,
) -> Result<Kernel> {
    backward_input_nhwc(gpu, d_y, w, d_x, cfg, Some(m), path)
}

fn backward_input_nhwc(
    gpu: &Gpu,
    d_y: &Tensor,
    w: &Tensor,
    d_x: &Tensor,
    cfg: Conv2dCfg,
    mask: Option<&Tensor>,
    path: DwPath,
) -> Result<Kernel> {
    let op = "depthwise_nhwc_backward_input";
    let mut p = geometry_nhwc(op, d_x, w, d_y, cfg)?;
    // No bias here: the 4th binding holds the ReLU6 output for the mask, or
    // a placeholder.
    let bt = match mask {
        Some(m) => {
            ensure_shape!(
                m.shape == d_x.shape,
                op,
                "ReLU6 output '{}' is {:?}, expected {:?}",
                m.name,
                m.shape,
                d_x.shape
            );
            p.flags |= FLAG_MASK6;
            m.clone()
        }
        None => bias_or_placeholder(gpu, op, None, &mut p)?,
    };
    let s = DwShape::of(&p);
    let table = dw_backward_input_route(s);
    let route = match (path, mask) {
        (DwPath::Auto, None) => tuned(gpu, op, &[d_y, w, d_x], p.flags, s, table, |path, t| {
            backward_input_nhwc(gpu, &t[0], &t[1], &t[2], cfg, None, path)
        }),
        (DwPath::Auto, Some(m)) => tuned(gpu, op, &[d_y, w, d_x, m], p.flags, s, table, |path, t| {
            backward_input_nhwc(gpu, &t[0], &t[1], &t[2], cfg, Some(&t[3]), path)
        }),
        _ => route_of(op, path, s, table)?,
    };
    let (entry, per) = match route {
        DwRoute::Tile3x3 => {
            // The forward of d_y with the flipped filter (same sizes both sides).
            p.flags |= FLAG_FLIP;
            return launch_tile(gpu, p, vec![d_y, w, &bt, d_x]);
        }
        DwRoute::Stride2x4 => ("dwc3s2_backward_input_x4", 16),
        DwRoute::General => ("dwc_backward_input", 4),
    };
    p.total = (d_x.numel() / per) as u32;
    launch(gpu, entry, p, vec![d_y, w, &bt, d_x], threads(d_x, per))
}

/// The weight and bias gradients (overwrite `d_w` and `d_b`; fixed-order
/// sums over N, OH, OW). x: [N, C, H, W], d_y: [N, C, OH, OW], d_w: [C, 1, K, K],
/// d_b: [C] (optional).
pub fn depthwise_backward_weight(
    gpu: &Gpu,
    x: &Tensor,
    d_y: &Tensor,
    d_w: &Tensor,
    d_b: Option<&Tensor>,
    cfg: Conv2dCfg,
) -> Result<Kernel> {
    let op = "depthwise_backward_weight";
    let mut p = geometry(op, x, d_w, d_y, cfg)?;
    let bt = bias_or_placeholder(gpu, op, d_b, &mut p)?;
    ensure_shape!(
        p.c <= gpu.limits.max_compute_workgroups_per_dimension,
        op,
        "{} channels exceed the adapter's workgroup limit",
        p.c
    );
    launch(gpu, "dw_backward_weight", p, vec![x, d_y, d_w, &bt], Grid::Workgroups([p.c, 1, 1]))
}

/// f64 references (direct loops), the ground truth of the tests.
pub mod cpu {
    use super::{conv2d_out_size, Conv2dCfg};

    /// x: [n, c, h, w], w: [c, 1, k, k], b: [c] or empty; returns [n, c, oh, ow].
    pub fn forward(x: &[f64], xs: [usize; 4], w: &[f64], k: usize, b: &[f64], cfg: Conv2dCfg) -> Vec<f64> {
        let [n, c, h, wd] = xs;
        let (oh, ow) = (conv2d_out_size(h, k, cfg), conv2d_out_size(wd, k, cfg));
        let mut y = vec![0.0; n * c * oh * ow];
        for ni in 0..n {
            for ci in 0..c {
                for oy in 0..oh {
                    for ox in 0..ow {
                        let mut acc = if b.is_empty() { 0.0 } else { b[ci] };
                        for ky in 0..k {
                            for kx in 0..k {
                                let iy = (oy * cfg.stride + ky) as isize - cfg.pad as isize;
                                let ix = (ox * cfg.stride + kx) as isize - cfg.pad as isize;
                                if iy < 0 || ix < 0 || iy >= h as isize || ix >= wd as isize {
                                    continue;
                                }
                                acc +=
                                    x[((ni * c + ci) * h + iy as usize) * wd + ix as usize] * w[(ci * k + ky) * k + kx];
                            }
                        }
                        y[((ni * c + ci) * oh + oy) * ow + ox] = acc;
                    }
                }
            }
        }
        y
    }

    /// The input gradient (scatter form): returns d_x [n, c, h, w].
    pub fn backward_input(d_y: &[f64], w: &[f64], k: usize, xs: [usize; 4], cfg: Conv2dCfg) -> Vec<f64> {
        let [n, c, h, wd] = xs;
        let (oh, ow) = (conv2d_out_size(h, k, cfg), conv2d_out_size(wd, k, cfg));
        let mut d_x = vec![0.0; n * c * h * wd];
        for ni in 0..n {
            for ci in 0..c {
                for oy in 0..oh {
                    for ox in 0..ow {
                        let g = d_y[((ni * c + ci) * oh + oy) * ow + ox];
                        for ky in 0..k {
                            for kx in 0..k {
                                let iy = (oy * cfg.stride + ky) as isize - cfg.pad as isize;
                                let ix = (ox * cfg.stride + kx) as isize - cfg.pad as isize;
                                if iy < 0 || ix < 0 || iy >= h as isize || ix >= wd as isize {
                                    continue;
                                }
                                d_x[((ni * c + ci) * h + iy as usize) * wd + ix as usize] +=
                                    g * w[(ci * k + ky) * k + kx];
                            }
                        }
                    }
                }
            }
        }
        d_x
    }

    /// The weight and bias gradients: returns (d_w [c, 1, k, k], d_b [c]).
    pub fn backward_weight(x: &[f64], xs: [usize; 4], d_y: &[f64], k: usize, cfg: Conv2dCfg) -> (Vec<f64>, Vec<f64>) {
        let [n, c, h, wd] = xs;
        let (oh, ow) = (conv2d_out_size(h, k, cfg), conv2d_out_size(wd, k, cfg));
        let mut d_w = vec![0.0; c * k * k];
        let mut d_b = vec![0.0; c];
        for ni in 0..n {
            for ci in 0..c {
                for oy in 0..oh {
                    for ox in 0..ow {
                        let g = d_y[((ni * c + ci) * oh + oy) * ow + ox];
                        d_b[ci] += g;
                        for ky in 0..k {
                            for kx in 0..k {
                                let iy = (oy * cfg.stride + ky) as isize - cfg.pad as isize;
                                let ix = (ox * cfg.stride + kx) as isize - cfg.pad as isize;
                                if iy < 0 || ix < 0 || iy >= h as isize || ix >= wd as isize {
                                    continue;
                                }
                                d_w[(ci * k + ky) * k + kx] +=
                                    g * x[((ni * c + ci) * h + iy as usize) * wd + ix as usize];
                            }
                        }
                    }
                }
            }
        }
        (d_w, d_b)
    }
}
