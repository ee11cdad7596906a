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
//! read in place, with `A` and `B` each stored either plainly or transposed
//! (the linear forward reads `w: [N, K]` as `B^T`, the weight backward reads
//! `d_y: [M, N]` as `A^T`). When `inner` and the row strides are multiples
//! of 4 (and `cols` too unless `B` is transposed, `rows` too when `A` is) one
//! register-tiled kernel runs (8 x 8 outputs per invocation, vec4 loads, no
//! workgroup memory), with split-K partial planes summed in a fixed order
//! when the output is small and `inner` is long (no atomics: results are
//! bit-identical run to run). Other shapes use a general strided kernel (one
//! output per invocation). Split-K partials are allocated at planning time.
//!
//! Where `Gpu::caps` allows subgroup kernels (or `MmPath::Subgroup` asks for
//! them), the tiled shapes run the subgroup twins in `matmul_sg.wgsl`
//! instead (same preconditions, partial planes and reduce), each workgroup
//! one subgroup of `Caps::subgroup_lanes` invocations (L: 8 on lavapipe):
//! `mm_sg` (lanes on rows, B broadcast) when C has at least 4 L rows, below
//! that the lanes on columns with A broadcast: `mm_sg_cols16` (16 rows a workgroup) above 8
//! rows, `mm_sg_cols` (8 rows) for 8 rows or fewer. `mm_sg` takes its
//! column blocks first (one row block's neighbouring columns in turn) when
//! `inner <= 64`, where the stores dominate, else its row blocks first.

use bytemuck::{Pod, Zeroable};

use crate::ensure_shape;
use crate::gpu::{Gpu, Grid, KernelChoice, KernelSpec, Plan, Result, Tensor};
use crate::param_struct;
use crate::shaders::{MATMUL, MATMUL_SG};

use super::WG;

/// Mirrors `MmTileParams` in `matmul.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct MmTileParams {
    pub rows: u32,
    pub cols: u32,
    pub inner: u32,
    pub lda: u32,
    pub ldb: u32,
    pub k_chunk: u32,
    pub has_bias: u32,
    pub _pad: u32,
}

/// Mirrors `MmReduceParams` in `matmul.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct MmReduceParams {
    pub rows: u32,
    pub cols: u32,
    pub colsp: u32,
    pub splits: u32,
    pub has_bias: u32,
    pub _pad: [u32; 3],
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
    pub has_bias: u32,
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
        param_struct!(MATMUL_SG, MmTileParams),
        param_struct!(MATMUL, MmReduceParams),
        param_struct!(MATMUL, MmGeneralParams),
        param_struct!(MATMUL, MmColSumParams),
    ]
}

/// Which kernels a plan may use (tests force the general path).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum MmPath {
    /// The tiled kernel where the shape allows it (its subgroup twin when
    /// `Gpu::caps` says so), else the general one.
    #[default]
    Auto,
    /// The plain tiled kernel where the shape allows it, never the subgroup one.
    Tiled,
    /// The subgroup tiled kernel where the shape allows it (an error on an
    /// adapter without usable subgroups).
    Subgroup,
    /// Always the general strided kernel.
    General,
}

/// Launch choices of the tiled kernel.
#[derive(Clone, Copy, Debug)]
pub struct MmTuning {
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
        Self { wg: 16, target_invocations: 2048, min_k_chunk: 256, splits: None }
    }
}

/// Options of a matmul plan.
#[derive(Clone, Copy, Debug, Default)]
pub struct MmOptions {
    pub path: MmPath,
    pub tuning: MmTuning,
}

/// What the kernel that writes a product's output does to it (in that
/// kernel, no separate pass): add a bias per column, clamp to [0, 6] (a
/// ReLU6 after the product), or multiply by [0 < m < 6] with `m` `[rows,
/// cols]` (the backward of a ReLU6 before the layer). The bias and the mask
/// share binding 3, so a product has at most one of them.
#[derive(Clone, Copy, Default)]
struct Epilogue<'a> {
    bias: Option<&'a Tensor>,
    relu6: bool,
    mask: Option<&'a Tensor>,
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

/// One operand of a product: element (i, k) of `A` (or (k, j) of `B`) is
/// `t[i*s0 + k*s1]`.
#[derive(Clone, Copy)]
struct Operand<'a> {
    t: &'a Tensor,
    s0: usize,
    s1: usize,
}

impl Operand<'_> {
    /// (stored transposed, leading dimension) when one stride is 1.
    fn layout(&self) -> Option<(bool, usize)> {
        match (self.s0, self.s1) {
            (ld, 1) => Some((false, ld)),
            (1, ld) => Some((true, ld)),
            _ => None,
        }
    }
}

/// Tile size of `mm_tile`: rows x columns per invocation.
const TILE: (usize, usize) = (8, 8);
/// `mm_sg`: rows per invocation, columns per workgroup.
const SG_ROWS: usize = 4;
const SG_COLS: usize = 32;
/// `mm_sg_cols`: rows per workgroup, columns per invocation
/// (`mm_sg_cols16`: twice the rows).
const SG_COLS_ROWS: usize = 8;
const SG_COLS_COLS: usize = 8;
/// `mm_sg` and `mm_sg_cols`: the workgroups split-K aims for (their
/// workgroups hold `Caps::subgroup_lanes` invocations).
const SG_TARGET_GROUPS: usize = 48;
/// `mm_sg` walks column blocks first (grid x = column blocks) up to this
/// `inner`: there a workgroup's A rows and B columns (at most 8 KB each) stay
/// in the L1 cache whatever the order, and only the order of its stores
/// matters (docs/performance.md, "Choices in the kernels").
const SG_COLS_FIRST_MAX_INNER: usize = 64;

/// The epilogue's operands as the kernels bind them: binding 3 (the bias,
/// or the ReLU6 output whose mask multiplies the result, or a placeholder),
/// whether it is a bias, ReLU6, and the mask.
type EpilogueBinding<'a> = (&'a Tensor, u32, bool, bool);

/// Plans `out[rows, cols] = A B` and its epilogue, `out` row-major: the
/// tiled kernel (or its subgroup twin) when the layout allows it, else the
/// general one.
#[allow(clippy::too_many_arguments)]
fn product(
    gpu: &Gpu,
    label: &str,
    (rows, cols, inner): (usize, usize, usize),
    a: Operand<'_>,
    b: Operand<'_>,
    out: &Tensor,
    epi: Epilogue<'_>,
    opt: &MmOptions,
    plan: &mut Plan,
) -> Result<()> {
    let dummy = gpu.tensor(&format!("{label}.nobias"), &[1])?;
    let bias_t = epi.bias.or(epi.mask).unwrap_or(&dummy);
    let eb: EpilogueBinding = (bias_t, epi.bias.is_some() as u32, epi.relu6, epi.mask.is_some());
    let tiled = match (a.layout(), b.layout()) {
        (Some((a_t, lda)), Some((b_t, ldb)))
            if opt.path != MmPath::General
                && inner % 4 == 0
                && lda % 4 == 0
                && ldb % 4 == 0
                && (!a_t || rows % 4 == 0)
                && (b_t || cols % 4 == 0) =>
        {
            Some((a_t, lda, b_t, ldb))
        }
        _ => None,
    };
    let Some((a_t, lda, b_t, ldb)) = tiled else {
        return product_general(gpu, label, (rows, cols, inner), a, b, out, eb, plan);
    };
    let subgroup = match opt.path {
        MmPath::Subgroup => {
            ensure_shape!(
                gpu.caps.subgroups_usable(),
                label,
                "the subgroup path was asked for, but the adapter has no subgroups of >= 8 lanes"
            );
            true
        }
        MmPath::Auto => auto_family(gpu, (rows, cols, inner), a, b, out, epi, opt),
        _ => false,
    };
    let (a, b) = ((a, a_t, lda), (b, b_t, ldb));
    if subgroup {
        product_sg(gpu, label, (rows, cols, inner), a, b, out, eb, opt, plan)
    } else {
        product_tile(gpu, label, (rows, cols, inner), a, b, out, eb, opt, plan)
    }
}

/// Whether [`MmPath::Auto`] runs a tiled product on the subgroup kernel:
/// the family `Gpu::caps` gives (the fixed table), or with autotune (see
/// [`crate::gpu::autotune`]) whichever of the two tiled kernels is faster
/// for this shape, layout and epilogue on scratch tensors.
fn auto_family(
    gpu: &Gpu,
    (rows, cols, inner): (usize, usize, usize),
    a: Operand<'_>,
    b: Operand<'_>,
    out: &Tensor,
    epi: Epilogue<'_>,
    opt: &MmOptions,
) -> bool {
    let fixed = gpu.caps.subgroup_kernels();
    if gpu.caps.choice != KernelChoice::Auto || !gpu.caps.subgroups_usable() {
        return fixed;
    }
    let candidates = if fixed { [MmPath::Subgroup, MmPath::Tiled] } else { [MmPath::Tiled, MmPath::Subgroup] };
    let shape = format!(
        "{rows}x{inner}x{cols} a({},{}) b({},{}){}{}{}{}",
        a.s0,
        a.s1,
        b.s0,
        b.s1,
        if epi.bias.is_some() { " bias" } else { "" },
        if epi.relu6 { " relu6" } else { "" },
        if epi.mask.is_some() { " mask6" } else { "" },
        opt.tuning.splits.map(|s| format!(" splits {s}")).unwrap_or_default()
    );
    let chosen = gpu.autotune.choose(gpu, OP, &shape, &candidates, |path| {
        let scratch = |t: &Tensor| gpu.tensor(&format!("autotune.{}", t.name), &t.shape);
        let (sa, sb, so) = (scratch(a.t)?, scratch(b.t)?, scratch(out)?);
        let bias = epi.bias.map(scratch).transpose()?;
        let mask = epi.mask.map(scratch).transpose()?;
        let e = Epilogue { bias: bias.as_ref(), relu6: epi.relu6, mask: mask.as_ref() };
        let (sa, sb) = (Operand { t: &sa, ..a }, Operand { t: &sb, ..b });
        let mut plan = Plan::new();
        product(gpu, "autotune", (rows, cols, inner), sa, sb, &so, e, &MmOptions { path, ..*opt }, &mut plan)?;
        Ok(plan)
    });
    chosen == MmPath::Subgroup
}

/// `mm_general`: one invocation per output element, any strides.
#[allow(clippy::too_many_arguments)]
fn product_general(
    gpu: &Gpu,
    label: &str,
    (rows, cols, inner): (usize, usize, usize),
    a: Operand<'_>,
    b: Operand<'_>,
    out: &Tensor,
    (bias_t, has_bias, relu6, masked): EpilogueBinding<'_>,
    plan: &mut Plan,
) -> Result<()> {
    let (rows32, cols32, inner32) =
        (u32_of(label, "rows", rows)?, u32_of(label, "cols", cols)?, u32_of(label, "inner", inner)?);
    let p = MmGeneralParams {
        rows: rows32,
        cols: cols32,
        inner: inner32,
        sa0: u32_of(label, "stride", a.s0)?,
        sa1: u32_of(label, "stride", a.s1)?,
        sb0: u32_of(label, "stride", b.s0)?,
        sb1: u32_of(label, "stride", b.s1)?,
        has_bias,
    };
    plan.push(gpu.kernel(KernelSpec {
        label: format!("{label}.general({})", out.name),
        shader: &MATMUL,
        entry: "mm_general",
        constants: vec![("WG", WG as f64), ("RELU6", relu6 as u32 as f64), ("MASK6", masked as u32 as f64)],
        params: p,
        tensors: vec![a.t, b.t, bias_t, out],
        grid: Grid::Threads { n: (rows * cols) as u64, wg: WG },
    })?);
    Ok(())
}

/// `mm_tile`: 8 x 8 output tiles, split-K when the tiles are too few to fill
/// the adapter, then a reduce of the splits with the epilogue.
#[allow(clippy::too_many_arguments)]
fn product_tile(
    gpu: &Gpu,
    label: &str,
    (rows, cols, inner): (usize, usize, usize),
    (a, a_t, lda): (Operand<'_>, bool, usize),
    (b, b_t, ldb): (Operand<'_>, bool, usize),
    out: &Tensor,
    (bias_t, has_bias, relu6, masked): EpilogueBinding<'_>,
    opt: &MmOptions,
    plan: &mut Plan,
) -> Result<()> {
    let (rows32, cols32, inner32) =
        (u32_of(label, "rows", rows)?, u32_of(label, "cols", cols)?, u32_of(label, "inner", inner)?);
    let t = &opt.tuning;
    let (rb, cb) = (rows.div_ceil(TILE.0), cols.div_ceil(TILE.1));
    // Split-K: enough invocations to fill the cores, but not too short a range.
    let SplitK { splits, k_chunk, colsp, direct } = split_k(inner, cols, rb * cb, t.target_invocations as usize, t);
    let part = partials(gpu, label, out, (splits, rows, colsp), direct)?;
    let dst = part.as_ref().unwrap_or(out);
    // Lanes of a workgroup walk the longer side; the other operand is shared.
    let lanes_on_rows = rows > cols;
    let (lane_blocks, other_blocks) = if lanes_on_rows { (rb, cb) } else { (cb, rb) };
    let wg = (t.wg as usize).min(lane_blocks).max(1);
    let p = MmTileParams {
        rows: rows32,
        cols: cols32,
        inner: inner32,
        lda: u32_of(label, "lda", lda)?,
        ldb: u32_of(label, "ldb", ldb)?,
        k_chunk: k_chunk as u32,
        has_bias: has_bias * direct as u32,
        _pad: 0,
    };
    let flag = |b: bool| b as u32 as f64;
    plan.push(gpu.kernel(KernelSpec {
        label: format!("{label}.tile({}, splits {splits})", out.name),
        shader: &MATMUL,
        entry: "mm_tile",
        constants: vec![
            ("WG", wg as f64),
            ("LANES_ON_ROWS", flag(lanes_on_rows)),
            ("A_T", flag(a_t)),
            ("B_T", flag(b_t)),
            ("RELU6", flag(relu6 && direct)),
            ("MASK6", flag(masked && direct)),
        ],
        params: p,
        tensors: vec![a.t, b.t, bias_t, dst],
        grid: Grid::Workgroups([lane_blocks.div_ceil(wg) as u32, other_blocks as u32, splits as u32]),
    })?);
    if !direct {
        reduce_splits(gpu, label, (rows, cols, colsp, splits), (has_bias, relu6, masked), dst, bias_t, out, plan)?;
    }
    Ok(())
}

/// How a tiled product splits its inner range.
struct SplitK {
    splits: usize,
    /// Inner elements per split (a multiple of 4).
    k_chunk: usize,
    /// Columns of a partial plane (`cols` rounded up to 4).
    colsp: usize,
    /// One split and whole vec4 rows: the kernel writes the output itself.
    direct: bool,
}

/// Enough splits that `blocks` (workgroups or invocations of one split) times
/// the splits reach `target`, but no range shorter than the tuning's
/// `min_k_chunk` (or the tuning's forced count).
fn split_k(inner: usize, cols: usize, blocks: usize, target: usize, t: &MmTuning) -> SplitK {
    let max_splits = (inner / (t.min_k_chunk.max(4) as usize)).max(1);
    let want = target.div_ceil(blocks.max(1)).max(1);
    let splits = t.splits.map(|s| s as usize).unwrap_or(want.min(max_splits)).clamp(1, inner.max(1));
    let k_chunk = inner.div_ceil(splits).next_multiple_of(4).max(4);
    let splits = inner.div_ceil(k_chunk).max(1);
    let colsp = cols.next_multiple_of(4);
    SplitK { splits, k_chunk, colsp, direct: splits == 1 && colsp == cols }
}

/// The split-K partial planes `[splits, rows, colsp]` of `out` (None when
/// the kernel writes `out` directly).
fn partials(
    gpu: &Gpu,
    label: &str,
    out: &Tensor,
    (splits, rows, colsp): (usize, usize, usize),
    direct: bool,
) -> Result<Option<Tensor>> {
    if direct {
        return Ok(None);
    }
    let bytes = (splits * rows * colsp * 4) as u64;
    let cap = gpu.limits.max_storage_buffer_binding_size as u64;
    ensure_shape!(bytes <= cap, label, "split-K partials of '{}' need {bytes} bytes", out.name);
    Ok(Some(gpu.tensor(&format!("{label}.partials({})", out.name), &[splits, rows, colsp])?))
}

/// The subgroup twin of the tiled product (`mm_sg` in `matmul_sg.wgsl`):
/// same preconditions, same split-K partial planes and reduce.
#[allow(clippy::too_many_arguments)]
fn product_sg(
    gpu: &Gpu,
    label: &str,
    (rows, cols, inner): (usize, usize, usize),
    (a, a_t, lda): (Operand<'_>, bool, usize),
    (b, b_t, ldb): (Operand<'_>, bool, usize),
    out: &Tensor,
    (bias_t, has_bias, relu6, masked): EpilogueBinding<'_>,
    opt: &MmOptions,
    plan: &mut Plan,
) -> Result<()> {
    // One subgroup a workgroup (8 lanes on lavapipe, 32 on most GPUs).
    let sg_wg = gpu.caps.subgroup_lanes() as usize;
    // Lanes on rows (4 rows x 32 columns each) unless there are too few rows
    // to keep the lanes busy: then lanes on columns (8 columns x 16 rows
    // each, or x 8 rows for 8 rows or fewer).
    let on_rows = rows >= SG_ROWS * sg_wg;
    let block_rows = if rows > SG_COLS_ROWS { 2 * SG_COLS_ROWS } else { SG_COLS_ROWS };
    let (entry, rb, cb) = if on_rows {
        ("mm_sg", rows.div_ceil(SG_ROWS * sg_wg), cols.div_ceil(SG_COLS))
    } else if block_rows > SG_COLS_ROWS {
        ("mm_sg_cols16", rows.div_ceil(block_rows), cols.div_ceil(SG_COLS_COLS * sg_wg))
    } else {
        ("mm_sg_cols", rows.div_ceil(block_rows), cols.div_ceil(SG_COLS_COLS * sg_wg))
    };
    let SplitK { splits, k_chunk, colsp, direct } = split_k(inner, cols, rb * cb, SG_TARGET_GROUPS, &opt.tuning);
    let part = partials(gpu, label, out, (splits, rows, colsp), direct)?;
    let dst = part.as_ref().unwrap_or(out);
    let p = MmTileParams {
        rows: rows as u32,
        cols: cols as u32,
        inner: inner as u32,
        lda: u32_of(label, "lda", lda)?,
        ldb: u32_of(label, "ldb", ldb)?,
        k_chunk: k_chunk as u32,
        has_bias: has_bias * direct as u32,
        _pad: 0,
    };
    let flag = |b: bool| b as u32 as f64;
    // Short products (the weight gradients, inner = the batch) are bound by
    // their stores: consecutive workgroups then take neighbouring column
    // blocks of the same rows, so C is written row by row rather than down
    // its columns (a new page per row of C when its rows are long).
    let cols_first = on_rows && inner <= SG_COLS_FIRST_MAX_INNER;
    // Whether every row and vec4 column an invocation owns exists (the
    // stores then need no bounds checks), and whether the kernel adds the bias.
    let cols4 = cols.div_ceil(4);
    let (full_rows, full_cols) = if on_rows {
        (rows % (SG_ROWS * sg_wg) == 0, cols4 % (SG_COLS / 4) == 0)
    } else {
        (rows % block_rows == 0, cols4 % (SG_COLS_COLS / 4 * sg_wg) == 0)
    };
    plan.push(gpu.kernel(KernelSpec {
        label: format!(
            "{label}.{}({}, splits {splits}{})",
            &entry[3..],
            out.name,
            if cols_first { ", cols first" } else { "" }
        ),
        shader: &MATMUL_SG,
        entry,
        constants: vec![
            ("WG", sg_wg as f64),
            ("A_T", flag(a_t)),
            ("B_T", flag(b_t)),
            ("FULL_ROWS", flag(full_rows)),
            ("FULL_COLS", flag(full_cols)),
            ("BIAS", flag(has_bias != 0 && direct)),
            ("COLS_FIRST", flag(cols_first)),
            ("RELU6", flag(relu6 && direct)),
            ("MASK6", flag(masked && direct)),
        ],
        params: p,
        tensors: vec![a.t, b.t, bias_t, dst],
        grid: Grid::Workgroups(if cols_first {
            [cb as u32, rb as u32, splits as u32]
        } else {
            [rb as u32, cb as u32, splits as u32]
        }),
    })?);
    if !direct {
        reduce_splits(gpu, label, (rows, cols, colsp, splits), (has_bias, relu6, masked), dst, bias_t, out, plan)?;
    }
    Ok(())
}

/// Sums the split-K partial planes `part: [splits, rows, colsp]` into `out`
/// in a fixed order, adding the bias (and clamping to [0, 6] with `relu6`,
/// or with `masked` multiplying by the ReLU6 mask that `bias` then holds).
#[allow(clippy::too_many_arguments)]
fn reduce_splits(
    gpu: &Gpu,
    label: &str,
    (rows, cols, colsp, splits): (usize, usize, usize, usize),
    (has_bias, relu6, masked): (u32, bool, bool),
    part: &Tensor,
    bias: &Tensor,
    out: &Tensor,
    plan: &mut Plan,
) -> Result<()> {
    let rp = MmReduceParams {
        rows: rows as u32,
        cols: cols as u32,
        colsp: colsp as u32,
        splits: splits as u32,
        has_bias,
        _pad: [0; 3],
    };
    plan.push(gpu.kernel(KernelSpec {
        label: format!("{label}.reduce({})", out.name),
        shader: &MATMUL,
        entry: "mm_reduce",
        constants: vec![("WG", WG as f64), ("RELU6", relu6 as u32 as f64), ("MASK6", masked as u32 as f64)],
        params: rp,
        tensors: vec![part, bias, out],
        grid: Grid::Threads { n: (rows * cols) as u64, wg: WG },
    })?);
    Ok(())
}

/// `y = x w^T + b`. x: [M, K], w: [N, K], b: [N] (optional), y: [M, N].
pub fn linear_forward(gpu: &Gpu, x: &Tensor, w: &Tensor, b: Option<&Tensor>, y: &Tensor) -> Result<Plan> {
    linear_forward_with(gpu, x, w, b, y, &MmOptions::default())
}

/// [`linear_forward`] clamped to [0, 6]: `y = min(max(x w^T + b, 0), 6)`,
/// the ReLU6 in the kernel that writes `y` (MobileNetV2's expansion layers).
pub fn linear_forward_relu6(gpu: &Gpu, x: &Tensor, w: &Tensor, b: Option<&Tensor>, y: &Tensor) -> Result<Plan> {
    linear_forward_relu6_with(gpu, x, w, b, y, &MmOptions::default())
}

/// [`linear_forward_relu6`] with explicit path / tuning options.
pub fn linear_forward_relu6_with(
    gpu: &Gpu,
    x: &Tensor,
    w: &Tensor,
    b: Option<&Tensor>,
    y: &Tensor,
    opt: &MmOptions,
) -> Result<Plan> {
    forward(gpu, x, w, Epilogue { bias: b, relu6: true, mask: None }, y, opt)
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
    forward(gpu, x, w, Epilogue { bias: b, ..Default::default() }, y, opt)
}

fn forward(gpu: &Gpu, x: &Tensor, w: &Tensor, epi: Epilogue<'_>, y: &Tensor, opt: &MmOptions) -> Result<Plan> {
    let b = epi.bias;
    let op = "linear_forward";
    let (m, k) = dims2(op, x)?;
    let (n, k2) = dims2(op, w)?;
    ensure_shape!(k == k2, op, "'{}' {:?} and '{}' {:?} disagree on K (in features)", x.name, x.shape, w.name, w.shape);
    ensure_shape!(y.shape == [m, n], op, "'{}' has shape {:?}, expected [{m}, {n}]", y.name, y.shape);
    if let Some(b) = b {
        dims1(op, b, n, "bias")?;
    }
    // y[M, N] = x[M, K] * w^T (w read as B^T).
    let mut plan = Plan::new();
    let (xa, wb) = (Operand { t: x, s0: k, s1: 1 }, Operand { t: w, s0: 1, s1: k });
    product(gpu, op, (m, n, k), xa, wb, y, epi, opt, &mut plan)?;
    Ok(plan)
}

/// `d_x = d_y w` (overwrites d_x). d_y: [M, N], w: [N, K], d_x: [M, K].
pub fn linear_backward_input(gpu: &Gpu, d_y: &Tensor, w: &Tensor, d_x: &Tensor) -> Result<Plan> {
    linear_backward_input_with(gpu, d_y, w, d_x, &MmOptions::default())
}

/// [`linear_backward_input`] with explicit path / tuning options.
pub fn linear_backward_input_with(gpu: &Gpu, d_y: &Tensor, w: &Tensor, d_x: &Tensor, opt: &MmOptions) -> Result<Plan> {
    backward_input(gpu, d_y, w, d_x, None, opt)
}

/// [`linear_backward_input`] through the ReLU6 before the layer: `d_x =
/// (d_y w) * [0 < m < 6]`, with `m` (`[M, K]`, like `d_x`) that ReLU6's
/// output, in the kernel that writes `d_x` (no separate pass).
pub fn linear_backward_input_relu6(gpu: &Gpu, d_y: &Tensor, w: &Tensor, d_x: &Tensor, m: &Tensor) -> Result<Plan> {
    linear_backward_input_relu6_with(gpu, d_y, w, d_x, m, &MmOptions::default())
}

/// [`linear_backward_input_relu6`] with explicit path / tuning options.
pub fn linear_backward_input_relu6_with(
    gpu: &Gpu,
    d_y: &Tensor,
    w: &Tensor,
    d_x: &Tensor,
    m: &Tensor,
    opt: &MmOptions,
) -> Result<Plan> {
    backward_input(gpu, d_y, w, d_x, Some(m), opt)
}

fn backward_input(
    gpu: &Gpu,
    d_y: &Tensor,
    w: &Tensor,
    d_x: &Tensor,
    mask: Option<&Tensor>,
    opt: &MmOptions,
) -> Result<Plan> {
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
    if let Some(mt) = mask {
        ensure_shape!(
            mt.shape == d_x.shape,
            op,
            "ReLU6 output '{}' has shape {:?}, expected [{m}, {k}]",
            mt.name,
            mt.shape
        );
    }
    let mut plan = Plan::new();
    let (dya, wb) = (Operand { t: d_y, s0: n, s1: 1 }, Operand { t: w, s0: k, s1: 1 });
    product(gpu, op, (m, k, n), dya, wb, d_x, Epilogue { mask, ..Default::default() }, opt, &mut plan)?;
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
    // d_w[N, K] = d_y^T * x[M, K] (d_y read as A^T).
    let mut plan = Plan::new();
    let (dya, xb) = (Operand { t: d_y, s0: 1, s1: n }, Operand { t: x, s0: k, s1: 1 });
    product(gpu, op, (n, k, m), dya, xb, d_w, Epilogue::default(), opt, &mut plan)?;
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
    let (aa, bb) = (Operand { t: a, s0: k, s1: 1 }, Operand { t: b, s0: n, s1: 1 });
    product(gpu, OP, (m, n, k), aa, bb, c, Epilogue::default(), opt, &mut plan)?;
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
