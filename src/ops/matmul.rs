//! Dense products and linear layers (`shaders/matmul.wgsl`).
//!
//! # Shapes
//! - `linear_forward`: `x: [M, K]`, `w: [N, K]` (PyTorch's `[out, in]`),
//!   `b: [N]` (optional), `y: [M, N]`; `y = x w^T + b`.
//! - `linear_backward_input`: `d_y: [M, N]`, `w: [N, K]`, `d_x: [M, K]`;
//!   `d_x = d_y w` (overwrites `d_x`).
//! - `linear_backward_weight`: `x: [M, K]`, `d_y: [M, N]`, `d_w: [N, K]`,
//!   `d_b: [N]` (optional); `d_w = d_y^T x`, `d_b = sum over rows of d_y`
//!   (overwrites both).
//! - `matmul`: `a: [M, K]`, `b: [K, N]`, `c: [M, N]`; `c = a b`.
//!
//! # Paths
//! Every product is planned as `C[rows, cols] = A[rows, inner] B[inner, cols]`
//! with `A` contiguous along `inner` and `B` contiguous along `cols`. When the
//! row strides and `cols` are multiples of 4 a register-tiled kernel runs
//! (vec4 loads, a block of outputs per invocation, no workgroup memory), with
//! split-K partial planes summed in a fixed order when the output is small
//! and `inner` is long (no atomics: results are bit-identical run to run).
//! Other shapes use a general strided kernel (one output per invocation).
//! The linear forward transposes `x` into a zero-padded scratch `[K, Mp]`
//! and the weight backward transposes `d_y` into `[N, Mp]` (small: `M` is
//! the batch); scratch tensors are allocated at planning time.

use bytemuck::{Pod, Zeroable};

use crate::ensure_shape;
use crate::gpu::{Gpu, Grid, Kernel, KernelSpec, Plan, Result, Tensor};
use crate::param_struct;
use crate::shaders::MATMUL;

use super::WG;

/// Mirrors `MmTileParams` in `matmul.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct MmTileParams {
    pub rows: u32,
    pub cols4: u32,
    pub inner: u32,
    pub lda: u32,
    pub ldb4: u32,
    pub k_chunk: u32,
    pub _pad: [u32; 2],
}

/// Mirrors `MmReduceParams` in `matmul.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct MmReduceParams {
    pub rows: u32,
    pub cols: u32,
    pub colsp: u32,
    pub splits: u32,
    pub sc0: u32,
    pub sc1: u32,
    pub has_bias: u32,
    pub bias_on_rows: u32,
}

/// Mirrors `MmTransposeParams` in `matmul.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct MmTransposeParams {
    pub r: u32,
    pub c: u32,
    pub rp: u32,
    pub _pad: u32,
}

/// Mirrors `MmGeneralParams` in `matmul.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct MmGeneralParams {
    pub rows: u32,
    pub cols: u32,
    pub inner: u32,
    pub sa0: u32,
    pub sa1: u32,
    pub sb0: u32,
    pub sb1: u32,
    pub sc0: u32,
    pub sc1: u32,
    pub has_bias: u32,
    pub bias_on_rows: u32,
    pub _pad: u32,
}

/// Mirrors `MmColSumParams` in `matmul.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct MmColSumParams {
    pub rows: u32,
    pub cols: u32,
    pub _pad: [u32; 2],
}

pub fn param_structs() -> Vec<super::ParamStruct> {
    vec![
        param_struct!(MATMUL, MmTileParams),
        param_struct!(MATMUL, MmReduceParams),
        param_struct!(MATMUL, MmTransposeParams),
        param_struct!(MATMUL, MmGeneralParams),
        param_struct!(MATMUL, MmColSumParams),
    ]
}

/// Which kernels a plan may use (tests force the general path).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum MmPath {
    /// The tiled kernel where the shape allows it, else the general one.
    #[default]
    Auto,
    /// Always the general strided kernel.
    General,
}

/// Tile shapes (rows, vec4 columns) compiled in `matmul.wgsl`.
pub const TILES: &[(u32, u32)] = &[(16, 1), (8, 1), (8, 2), (4, 2), (1, 4), (2, 4), (4, 4)];
/// Tile shapes of the interleaved split-K kernels (`mm_ktile_*`).
pub const KTILES: &[(u32, u32)] = &[(1, 4), (2, 4), (4, 4), (4, 2), (8, 1)];

/// Tile shape and launch choices of the tiled kernel.
#[derive(Clone, Copy, Debug)]
pub struct MmTuning {
    /// (rows, vec4 columns) per invocation when a workgroup's invocations own
    /// consecutive column blocks (chosen when `cols >= rows`).
    pub col_tile: (u32, u32),
    /// (rows, vec4 columns) per invocation when they own consecutive row blocks.
    pub row_tile: (u32, u32),
    /// Tile used instead of `col_tile` when all rows fit one invocation
    /// (`rows <= its row count`), so that `B` is read once (e.g. the
    /// backward-input product of a batch of 16).
    pub small_rows_tile: Option<(u32, u32)>,
    /// When set, products with `rows > cols` use the interleaved split-K
    /// kernel with this (rows, vec4 columns) tile instead of `row_tile`.
    pub k_tile: Option<(u32, u32)>,
    /// Invocations per workgroup.
    pub wg: u32,
    /// Wanted invocations in flight (split-K aims for this many).
    pub target_invocations: u32,
    /// Shortest inner range of one split.
    pub min_k_chunk: u32,
    /// Force a split count (None: chosen from the shape).
    pub splits: Option<u32>,
}

impl Default for MmTuning {
    fn default() -> Self {
        Self {
            col_tile: (8, 2),
            row_tile: (8, 2),
            small_rows_tile: Some((16, 1)),
            k_tile: None,
            wg: 16,
            target_invocations: 2048,
            min_k_chunk: 256,
            splits: None,
        }
    }
}

/// Options of a matmul plan.
#[derive(Clone, Copy, Debug, Default)]
pub struct MmOptions {
    pub path: MmPath,
    pub tuning: MmTuning,
}

const OP: &str = "matmul";

fn u32_of(op: &str, what: &str, v: usize) -> Result<u32> {
    ensure_shape!(v <= u32::MAX as usize / 4, op, "{what} = {v} is too large");
    Ok(v as u32)
}

fn dims2(op: &str, t: &Tensor) -> Result<(usize, usize)> {
    ensure_shape!(t.shape.len() == 2, op, "'{}' must be 2-D, has shape {:?}", t.name, t.shape);
    Ok((t.shape[0], t.shape[1]))
}

fn dims1(op: &str, t: &Tensor, n: usize, what: &str) -> Result<()> {
    ensure_shape!(
        t.shape.len() == 1 && t.shape[0] == n,
        op,
        "'{}' has shape {:?}, expected [{n}] ({what})",
        t.name,
        t.shape
    );
    Ok(())
}

/// Strided description of `A(i, k) = a[i*sa0 + k*sa1]`.
#[derive(Clone, Copy)]
struct Strides {
    s0: usize,
    s1: usize,
}

/// Output description: `out[i*sc0 + j*sc1]`, optional bias by row or column.
struct OutSpec<'a> {
    out: &'a Tensor,
    sc0: usize,
    sc1: usize,
    bias: Option<&'a Tensor>,
    bias_on_rows: bool,
}

#[allow(clippy::too_many_arguments)]
fn general(
    gpu: &Gpu,
    label: &str,
    rows: usize,
    cols: usize,
    inner: usize,
    a: &Tensor,
    sa: Strides,
    b: &Tensor,
    sb: Strides,
    o: &OutSpec<'_>,
    dummy: &Tensor,
) -> Result<Kernel> {
    let p = MmGeneralParams {
        rows: u32_of(label, "rows", rows)?,
        cols: u32_of(label, "cols", cols)?,
        inner: u32_of(label, "inner", inner)?,
        sa0: sa.s0 as u32,
        sa1: sa.s1 as u32,
        sb0: sb.s0 as u32,
        sb1: sb.s1 as u32,
        sc0: o.sc0 as u32,
        sc1: o.sc1 as u32,
        has_bias: o.bias.is_some() as u32,
        bias_on_rows: o.bias_on_rows as u32,
        _pad: 0,
    };
    gpu.kernel(KernelSpec {
        label: format!("{label}.general({})", o.out.name),
        shader: &MATMUL,
        entry: "mm_general",
        constants: vec![("WG", WG as f64)],
        params: p,
        tensors: vec![a, b, o.bias.unwrap_or(dummy), o.out],
        grid: Grid::Threads { n: (rows * cols) as u64, wg: WG },
    })
}

/// Plans the tiled product `C = A B` (A rows contiguous, stride `lda`; B rows
/// contiguous, stride `ldb`; `cols`, `lda`, `ldb` multiples of 4) and the
/// output write. When one split suffices and the output is exactly the plain
/// `[rows, cols]` layout without bias, the tile kernel writes it directly.
#[allow(clippy::too_many_arguments)]
fn tiled(
    gpu: &Gpu,
    label: &str,
    rows: usize,
    cols: usize,
    inner: usize,
    a: &Tensor,
    lda: usize,
    b: &Tensor,
    ldb: usize,
    o: &OutSpec<'_>,
    real_cols: usize,
    t: &MmTuning,
    plan: &mut Plan,
) -> Result<()> {
    debug_assert!(cols % 4 == 0 && lda % 4 == 0 && ldb % 4 == 0);
    let lanes_on_rows = rows > cols;
    if let (true, Some(kt)) = (lanes_on_rows, t.k_tile) {
        return ktiled(gpu, label, rows, cols, inner, a, lda, b, ldb, o, real_cols, t, kt, plan);
    }
    let (tr, tc) = if lanes_on_rows { t.row_tile } else { t.col_tile };
    ensure_shape!(TILES.contains(&(tr, tc)), label, "tile {tr}x{tc} is not compiled; available: {TILES:?}");
    let entry = format!("mm_tile_r{tr}c{tc}");
    let (tr, tc) = (tr as usize, tc as usize);
    let cols4 = cols / 4;
    let rb = rows.div_ceil(tr);
    let cb = cols4.div_ceil(tc);
    let blocks = rb * cb;
    // Split-K: enough invocations to fill the cores, but not too short a range.
    let max_splits = (inner / (t.min_k_chunk.max(4) as usize)).max(1);
    let want = (t.target_invocations as usize).div_ceil(blocks.max(1)).max(1);
    let mut splits = t.splits.map(|s| s as usize).unwrap_or(want.min(max_splits)).clamp(1, inner.max(1));
    let k_chunk = inner.div_ceil(splits).next_multiple_of(4).max(4);
    splits = inner.div_ceil(k_chunk).max(1);
    let direct = splits == 1
        && o.bias.is_none()
        && o.sc1 == 1
        && o.sc0 == cols
        && real_cols == cols
        && o.out.numel() == rows * cols;
    let part;
    let dst = if direct {
        o.out
    } else {
        let bytes = (splits * rows * cols * 4) as u64;
        let cap = gpu.limits.max_storage_buffer_binding_size as u64;
        ensure_shape!(bytes <= cap, label, "split-K partials of '{}' need {bytes} bytes", o.out.name);
        part = gpu.tensor(&format!("{label}.partials({})", o.out.name), &[splits, rows, cols])?;
        &part
    };
    let (lane_blocks, other_blocks) = if lanes_on_rows { (rb, cb) } else { (cb, rb) };
    let wg = (t.wg as usize).min(lane_blocks).max(1);
    let p = MmTileParams {
        rows: u32_of(label, "rows", rows)?,
        cols4: u32_of(label, "cols", cols4)?,
        inner: u32_of(label, "inner", inner)?,
        lda: u32_of(label, "lda", lda)?,
        ldb4: u32_of(label, "ldb", ldb / 4)?,
        k_chunk: k_chunk as u32,
        _pad: [0; 2],
    };
    plan.push(gpu.kernel(KernelSpec {
        label: format!("{label}.{entry}({}, splits {splits})", o.out.name),
        shader: &MATMUL,
        entry: &entry,
        constants: vec![("WG", wg as f64), ("LANES_ON_ROWS", lanes_on_rows as u32 as f64)],
        params: p,
        tensors: vec![a, b, dst],
        grid: Grid::Workgroups([lane_blocks.div_ceil(wg) as u32, other_blocks as u32, splits as u32]),
    })?);
    if !direct {
        let dummy = gpu.tensor(&format!("{label}.nobias"), &[1])?;
        let rp = MmReduceParams {
            rows: rows as u32,
            cols: real_cols as u32,
            colsp: cols as u32,
            splits: splits as u32,
            sc0: o.sc0 as u32,
            sc1: o.sc1 as u32,
            has_bias: o.bias.is_some() as u32,
            bias_on_rows: o.bias_on_rows as u32,
        };
        plan.push(gpu.kernel(KernelSpec {
            label: format!("{label}.reduce({})", o.out.name),
            shader: &MATMUL,
            entry: "mm_reduce",
            constants: vec![("WG", WG as f64)],
            params: rp,
            tensors: vec![dst, o.bias.unwrap_or(&dummy), o.out],
            grid: Grid::Threads { n: (rows * real_cols) as u64, wg: WG },
        })?);
    }
    Ok(())
}

/// The interleaved split-K variant of [`tiled`]: a workgroup's invocations
/// share one output block and split `inner` by vec4 groups.
#[allow(clippy::too_many_arguments)]
fn ktiled(
    gpu: &Gpu,
    label: &str,
    rows: usize,
    cols: usize,
    inner: usize,
    a: &Tensor,
    lda: usize,
    b: &Tensor,
    ldb: usize,
    o: &OutSpec<'_>,
    real_cols: usize,
    t: &MmTuning,
    kt: (u32, u32),
    plan: &mut Plan,
) -> Result<()> {
    ensure_shape!(KTILES.contains(&kt), label, "k-tile {}x{} is not compiled; available: {KTILES:?}", kt.0, kt.1);
    let entry = format!("mm_ktile_r{}c{}", kt.0, kt.1);
    let (tr, tc) = (kt.0 as usize, kt.1 as usize);
    let cols4 = cols / 4;
    let (rb, cb) = (rows.div_ceil(tr), cols4.div_ceil(tc));
    let wg = (t.wg as usize).max(1);
    let max_splits = (inner / (t.min_k_chunk.max(4) as usize)).max(1);
    let want = (t.target_invocations as usize).div_ceil((rb * cb).max(1));
    let groups = t.splits.map(|s| s as usize).unwrap_or(want.min(max_splits)).div_ceil(wg).max(1);
    let splits = groups * wg;
    let bytes = (splits * rows * cols * 4) as u64;
    ensure_shape!(
        bytes <= gpu.limits.max_storage_buffer_binding_size as u64,
        label,
        "split-K partials of '{}' need {bytes} bytes",
        o.out.name
    );
    let part = gpu.tensor(&format!("{label}.partials({})", o.out.name), &[splits, rows, cols])?;
    let p = MmTileParams {
        rows: u32_of(label, "rows", rows)?,
        cols4: u32_of(label, "cols", cols4)?,
        inner: u32_of(label, "inner", inner)?,
        lda: u32_of(label, "lda", lda)?,
        ldb4: u32_of(label, "ldb", ldb / 4)?,
        k_chunk: 0,
        _pad: [0; 2],
    };
    plan.push(gpu.kernel(KernelSpec {
        label: format!("{label}.{entry}({}, splits {splits})", o.out.name),
        shader: &MATMUL,
        entry: &entry,
        constants: vec![("WG", wg as f64)],
        params: p,
        tensors: vec![a, b, &part],
        grid: Grid::Workgroups([groups as u32, rb as u32, cb as u32]),
    })?);
    let dummy = gpu.tensor(&format!("{label}.nobias"), &[1])?;
    let rp = MmReduceParams {
        rows: rows as u32,
        cols: real_cols as u32,
        colsp: cols as u32,
        splits: splits as u32,
        sc0: o.sc0 as u32,
        sc1: o.sc1 as u32,
        has_bias: o.bias.is_some() as u32,
        bias_on_rows: o.bias_on_rows as u32,
    };
    plan.push(gpu.kernel(KernelSpec {
        label: format!("{label}.reduce({})", o.out.name),
        shader: &MATMUL,
        entry: "mm_reduce",
        constants: vec![("WG", WG as f64)],
        params: rp,
        tensors: vec![&part, o.bias.unwrap_or(&dummy), o.out],
        grid: Grid::Threads { n: (rows * real_cols) as u64, wg: WG },
    })?);
    Ok(())
}

/// `out: [c, rp] = x^T` zero-padded, for `x: [r, c]`.
fn transpose_pad(gpu: &Gpu, label: &str, x: &Tensor, r: usize, c: usize, rp: usize, out: &Tensor) -> Result<Kernel> {
    gpu.kernel(KernelSpec {
        label: format!("{label}.transpose({})", x.name),
        shader: &MATMUL,
        entry: "mm_transpose",
        constants: vec![("WG", WG as f64)],
        params: MmTransposeParams { r: r as u32, c: c as u32, rp: rp as u32, _pad: 0 },
        tensors: vec![x, out],
        grid: Grid::Threads { n: (c * rp) as u64, wg: WG },
    })
}

/// `y = x w^T + b`. x: [M, K], w: [N, K], b: [N] (optional), y: [M, N].
pub fn linear_forward(gpu: &Gpu, x: &Tensor, w: &Tensor, b: Option<&Tensor>, y: &Tensor) -> Result<Plan> {
    linear_forward_with(gpu, x, w, b, y, &MmOptions::default())
}

/// [`linear_forward`] with explicit path / tuning options.
pub fn linear_forward_with(
    gpu: &Gpu,
    x: &Tensor,
    w: &Tensor,
    b: Option<&Tensor>,
    y: &Tensor,
    opt: &MmOptions,
) -> Result<Plan> {
    let op = "linear_forward";
    let (m, k) = dims2(op, x)?;
    let (n, k2) = dims2(op, w)?;
    ensure_shape!(k == k2, op, "'{}' {:?} and '{}' {:?} disagree on K (in features)", x.name, x.shape, w.name, w.shape);
    ensure_shape!(y.shape == [m, n], op, "'{}' has shape {:?}, expected [{m}, {n}]", y.name, y.shape);
    if let Some(b) = b {
        dims1(op, b, n, "bias")?;
    }
    let mut plan = Plan::new();
    let o_general = OutSpec { out: y, sc0: n, sc1: 1, bias: b, bias_on_rows: false };
    if opt.path == MmPath::General || k % 4 != 0 {
        let dummy = gpu.tensor("linear_forward.nobias", &[1])?;
        plan.push(general(
            gpu,
            op,
            m,
            n,
            k,
            x,
            Strides { s0: k, s1: 1 },
            w,
            Strides { s0: 1, s1: k },
            &o_general,
            &dummy,
        )?);
        return Ok(plan);
    }
    // C'[N, Mp] = w[N, K] * x^T[K, Mp], written transposed into y.
    let mp = m.next_multiple_of(4);
    let xt = gpu.tensor(&format!("{}^T", x.name), &[k, mp])?;
    plan.push(transpose_pad(gpu, op, x, m, k, mp, &xt)?);
    let o = OutSpec { out: y, sc0: 1, sc1: n, bias: b, bias_on_rows: true };
    tiled(gpu, op, n, mp, k, w, k, &xt, mp, &o, m, &opt.tuning, &mut plan)?;
    Ok(plan)
}

/// `d_x = d_y w` (overwrites d_x). d_y: [M, N], w: [N, K], d_x: [M, K].
pub fn linear_backward_input(gpu: &Gpu, d_y: &Tensor, w: &Tensor, d_x: &Tensor) -> Result<Plan> {
    linear_backward_input_with(gpu, d_y, w, d_x, &MmOptions::default())
}

/// [`linear_backward_input`] with explicit path / tuning options.
pub fn linear_backward_input_with(gpu: &Gpu, d_y: &Tensor, w: &Tensor, d_x: &Tensor, opt: &MmOptions) -> Result<Plan> {
    let op = "linear_backward_input";
    let (m, n) = dims2(op, d_y)?;
    let (n2, k) = dims2(op, w)?;
    ensure_shape!(
        n == n2,
        op,
        "'{}' {:?} and '{}' {:?} disagree on N (out features)",
        d_y.name,
        d_y.shape,
        w.name,
        w.shape
    );
    ensure_shape!(d_x.shape == [m, k], op, "'{}' has shape {:?}, expected [{m}, {k}]", d_x.name, d_x.shape);
    let mut plan = Plan::new();
    let o = OutSpec { out: d_x, sc0: k, sc1: 1, bias: None, bias_on_rows: false };
    if opt.path == MmPath::General || k % 4 != 0 || n % 4 != 0 {
        let dummy = gpu.tensor("linear_backward_input.nobias", &[1])?;
        plan.push(general(gpu, op, m, k, n, d_y, Strides { s0: n, s1: 1 }, w, Strides { s0: k, s1: 1 }, &o, &dummy)?);
        return Ok(plan);
    }
    tiled(gpu, op, m, k, n, d_y, n, w, k, &o, k, &opt.tuning, &mut plan)?;
    Ok(plan)
}

/// `d_w = d_y^T x`, `d_b = column sums of d_y` (both overwritten).
/// x: [M, K], d_y: [M, N], d_w: [N, K], d_b: [N] (optional).
pub fn linear_backward_weight(gpu: &Gpu, x: &Tensor, d_y: &Tensor, d_w: &Tensor, d_b: Option<&Tensor>) -> Result<Plan> {
    linear_backward_weight_with(gpu, x, d_y, d_w, d_b, &MmOptions::default())
}

/// [`linear_backward_weight`] with explicit path / tuning options.
pub fn linear_backward_weight_with(
    gpu: &Gpu,
    x: &Tensor,
    d_y: &Tensor,
    d_w: &Tensor,
    d_b: Option<&Tensor>,
    opt: &MmOptions,
) -> Result<Plan> {
    let op = "linear_backward_weight";
    let (m, k) = dims2(op, x)?;
    let (m2, n) = dims2(op, d_y)?;
    ensure_shape!(m == m2, op, "'{}' {:?} and '{}' {:?} disagree on M (batch)", x.name, x.shape, d_y.name, d_y.shape);
    ensure_shape!(d_w.shape == [n, k], op, "'{}' has shape {:?}, expected [{n}, {k}]", d_w.name, d_w.shape);
    if let Some(d_b) = d_b {
        dims1(op, d_b, n, "bias gradient")?;
    }
    let mut plan = Plan::new();
    let o = OutSpec { out: d_w, sc0: k, sc1: 1, bias: None, bias_on_rows: false };
    if opt.path == MmPath::General || k % 4 != 0 {
        let dummy = gpu.tensor("linear_backward_weight.nobias", &[1])?;
        plan.push(general(gpu, op, n, k, m, d_y, Strides { s0: 1, s1: n }, x, Strides { s0: k, s1: 1 }, &o, &dummy)?);
    } else {
        // d_w[N, K] = d_y^T[N, Mp] * x[M, K] (inner M; the padded columns are never read).
        let mp = m.next_multiple_of(4);
        let dyt = gpu.tensor(&format!("{}^T", d_y.name), &[n, mp])?;
        plan.push(transpose_pad(gpu, op, d_y, m, n, mp, &dyt)?);
        tiled(gpu, op, n, k, m, &dyt, mp, x, k, &o, k, &opt.tuning, &mut plan)?;
    }
    if let Some(d_b) = d_b {
        plan.push(gpu.kernel(KernelSpec {
            label: format!("{op}.colsum({})", d_b.name),
            shader: &MATMUL,
            entry: "mm_colsum",
            constants: vec![("WG", WG as f64)],
            params: MmColSumParams { rows: m as u32, cols: n as u32, _pad: [0; 2] },
            tensors: vec![d_y, d_b],
            grid: Grid::Threads { n: n as u64, wg: WG },
        })?);
    }
    Ok(plan)
}

/// `c = a b`. a: [M, K], b: [K, N], c: [M, N].
pub fn matmul(gpu: &Gpu, a: &Tensor, b: &Tensor, c: &Tensor) -> Result<Plan> {
    matmul_with(gpu, a, b, c, &MmOptions::default())
}

/// [`matmul`] with explicit path / tuning options.
pub fn matmul_with(gpu: &Gpu, a: &Tensor, b: &Tensor, c: &Tensor, opt: &MmOptions) -> Result<Plan> {
    let (m, k) = dims2(OP, a)?;
    let (k2, n) = dims2(OP, b)?;
    ensure_shape!(k == k2, OP, "'{}' {:?} and '{}' {:?} disagree on K", a.name, a.shape, b.name, b.shape);
    ensure_shape!(c.shape == [m, n], OP, "'{}' has shape {:?}, expected [{m}, {n}]", c.name, c.shape);
    let mut plan = Plan::new();
    let o = OutSpec { out: c, sc0: n, sc1: 1, bias: None, bias_on_rows: false };
    if opt.path == MmPath::General || k % 4 != 0 || n % 4 != 0 {
        let dummy = gpu.tensor("matmul.nobias", &[1])?;
        plan.push(general(gpu, OP, m, n, k, a, Strides { s0: k, s1: 1 }, b, Strides { s0: n, s1: 1 }, &o, &dummy)?);
        return Ok(plan);
    }
    tiled(gpu, OP, m, n, k, a, k, b, n, &o, n, &opt.tuning, &mut plan)?;
    Ok(plan)
}

/// CPU references (f64, row-major).
pub mod cpu {
    /// y[M, N] = x[M, K] w[N, K]^T + b[N].
    pub fn linear_forward(x: &[f64], w: &[f64], b: Option<&[f64]>, m: usize, k: usize, n: usize) -> Vec<f64> {
        let mut y = vec![0.0; m * n];
        for i in 0..m {
            for j in 0..n {
                let mut s = b.map(|b| b[j]).unwrap_or(0.0);
                for t in 0..k {
                    s += x[i * k + t] * w[j * k + t];
                }
                y[i * n + j] = s;
            }
        }
        y
    }
    /// d_x[M, K] = d_y[M, N] w[N, K].
    pub fn linear_backward_input(d_y: &[f64], w: &[f64], m: usize, k: usize, n: usize) -> Vec<f64> {
        let mut d_x = vec![0.0; m * k];
        for i in 0..m {
            for j in 0..n {
                let g = d_y[i * n + j];
                for t in 0..k {
                    d_x[i * k + t] += g * w[j * k + t];
                }
            }
        }
        d_x
    }
    /// (d_w[N, K] = d_y^T x, d_b[N] = column sums of d_y).
    pub fn linear_backward_weight(x: &[f64], d_y: &[f64], m: usize, k: usize, n: usize) -> (Vec<f64>, Vec<f64>) {
        let mut d_w = vec![0.0; n * k];
        let mut d_b = vec![0.0; n];
        for i in 0..m {
            for j in 0..n {
                let g = d_y[i * n + j];
                d_b[j] += g;
                for t in 0..k {
                    d_w[j * k + t] += g * x[i * k + t];
                }
            }
        }
        (d_w, d_b)
    }
    /// c[M, N] = a[M, K] b[K, N].
    pub fn matmul(a: &[f64], b: &[f64], m: usize, k: usize, n: usize) -> Vec<f64> {
        let mut c = vec![0.0; m * n];
        for i in 0..m {
            for t in 0..k {
                let av = a[i * k + t];
                for j in 0..n {
                    c[i * n + j] += av * b[t * n + j];
                }
            }
        }
        c
    }
}
