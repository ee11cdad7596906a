// Dense matmul kernels (see src/ops/matmul.rs).
//
// Every product is C[rows, cols] = A[rows, inner] * B[inner, cols], read in
// place from the caller's tensors; A and B may each be stored transposed:
//   linear forward      y[M, N]   = x[M, K] * w^T          (B_T: w is [N, K])
//   linear bwd input    d_x[M, K] = d_y[M, N] * w[N, K]
//   linear bwd weight   d_w[N, K] = d_y^T * x[M, K]        (A_T: d_y is [M, N])
//   matmul              c[M, N]   = a[M, K] * b[K, N]
//
// Fast path (`mm_tile`): each invocation owns 8 rows x 8 columns of C,
// reads A and B as vec4 (a 4x4 block of either operand per load group,
// transposed in registers when the operand is stored transposed: free in
// llvmpipe's SoA code), accumulates with vec4 fma in registers; no workgroup
// memory, no barriers (fast on llvmpipe). Split-K: gid.z selects an inner
// range of `k_chunk` and writes its own partial plane; `mm_reduce` sums the
// planes in a fixed order (deterministic, no atomics) and adds the bias.
// With one split the tile kernel writes the output (and bias) directly.
//
// General path (`mm_general`): one output per invocation, arbitrary strides,
// any shape.

struct MmTileParams {
    rows: u32,
    cols: u32,
    inner: u32,    // multiple of 4
    lda: u32,      // A(i, k) = a[i * lda + k], A_T: a[k * lda + i] (multiple of 4)
    ldb: u32,      // B(k, j) = b[k * ldb + j], B_T: b[j * ldb + k] (multiple of 4)
    k_chunk: u32,  // inner elements per split (multiple of 4)
    has_bias: u32, // add bias[j] (only with one split; else mm_reduce adds it)
    _pad0: u32,
}

override WG: u32 = 16;
// true: the invocations of a workgroup own consecutive row blocks (A is read
// per invocation, B is the same for the whole workgroup); false: consecutive
// column blocks (B per invocation, A shared). The shared operand's loads are
// uniform, which llvmpipe turns into one scalar load instead of a gather.
override LANES_ON_ROWS: bool = false;
// A is stored [inner, rows] (requires rows % 4 == 0); B is stored [cols, inner].
override A_T: bool = false;
override B_T: bool = false;
// Clamp every output to [0, 6] (a ReLU6 fused into the product). The host
// sets it only where the final output is written: mm_tile with one split,
// mm_reduce after split-K, mm_general.
override RELU6: bool = false;

fn act(v: f32) -> f32 {
    if (RELU6) { return clamp(v, 0.0, 6.0); }
    return v;
}

fn act4(v: vec4<f32>) -> vec4<f32> {
    if (RELU6) { return clamp(v, vec4<f32>(0.0), vec4<f32>(6.0)); }
    return v;
}

// Multiply every output by [0 < m < 6], m the ReLU6 output at the same place
// (the bias binding holds it, [rows, cols]): a ReLU6's backward fused. The
// host sets it where the final output is written, as RELU6.
override MASK6: bool = false;

fn keep6(m: f32) -> bool {
    return m > 0.0 && m < 6.0;
}

@group(0) @binding(0) var<uniform> tp: MmTileParams;
@group(0) @binding(1) var<storage, read> ta: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> tb: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> t_bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> tc: array<vec4<f32>>;

// Column i is A(r + i, k..k+3); rows past the end repeat the last row.
fn a_block(r: u32, k: u32) -> mat4x4<f32> {
    if (A_T) {
        let o = (k * tp.lda + min(r, tp.rows - 4u)) >> 2u;
        let s = tp.lda >> 2u;
        return transpose(mat4x4<f32>(ta[o], ta[o + s], ta[o + 2u * s], ta[o + 3u * s]));
    }
    let l = tp.rows - 1u;
    return mat4x4<f32>(ta[(min(r, l) * tp.lda + k) >> 2u], ta[(min(r + 1u, l) * tp.lda + k) >> 2u],
                       ta[(min(r + 2u, l) * tp.lda + k) >> 2u], ta[(min(r + 3u, l) * tp.lda + k) >> 2u]);
}

// Column t is B(k + t, 4*j4 .. 4*j4+3); columns past the end repeat the last one.
fn b_block(j4: u32, k: u32) -> mat4x4<f32> {
    if (B_T) {
        let l = tp.cols - 1u;
        let j = j4 * 4u;
        return transpose(mat4x4<f32>(tb[(min(j, l) * tp.ldb + k) >> 2u], tb[(min(j + 1u, l) * tp.ldb + k) >> 2u],
                                     tb[(min(j + 2u, l) * tp.ldb + k) >> 2u], tb[(min(j + 3u, l) * tp.ldb + k) >> 2u]));
    }
    let s = tp.ldb >> 2u;
    let o = k * s + min(j4, (tp.cols >> 2u) - 1u);
    return mat4x4<f32>(tb[o], tb[o + s], tb[o + 2u * s], tb[o + 3u * s]);
}

// c + sum_t a[t] * b[t], in the order t = 0, 1, 2, 3.
fn fma4(c: vec4<f32>, a: vec4<f32>, b: mat4x4<f32>) -> vec4<f32> {
    return fma(vec4<f32>(a.w), b[3], fma(vec4<f32>(a.z), b[2], fma(vec4<f32>(a.y), b[1], fma(vec4<f32>(a.x), b[0], c))));
}

// v masked by the ReLU6 output at row r, columns 4 j4 .. + 3 (MASK6; one
// split, so cols % 4 == 0 or the tail masked by the clamp), else v.
fn mask4(v: vec4<f32>, r: u32, j4: u32) -> vec4<f32> {
    if (!MASK6) { return v; }
    let l = tp.cols - 1u;
    let j = min(j4 * 4u, l);
    let b = r * tp.cols;
    let m = vec4<f32>(t_bias[b + j], t_bias[b + min(j + 1u, l)], t_bias[b + min(j + 2u, l)], t_bias[b + min(j + 3u, l)]);
    return select(vec4<f32>(0.0), v, m > vec4<f32>(0.0) & m < vec4<f32>(6.0));
}

// Writes C row r, vec4 columns j4 and j4 + 1 of split plane `plane`.
fn store2(plane: u32, r: u32, j4: u32, v0_in: vec4<f32>, v1_in: vec4<f32>) {
    let cols4 = (tp.cols + 3u) >> 2u;
    if (r >= tp.rows) { return; }
    let o = (plane * tp.rows + r) * cols4 + j4;
    let v0 = mask4(v0_in, r, j4);
    let v1 = mask4(v1_in, r, j4 + 1u);
    if (tp.has_bias != 0u) {
        let j = j4 * 4u;
        tc[o] = act4(v0 + vec4<f32>(t_bias[j], t_bias[j + 1u], t_bias[j + 2u], t_bias[j + 3u]));
        if (j4 + 1u < cols4) { tc[o + 1u] = act4(v1 + vec4<f32>(t_bias[j + 4u], t_bias[j + 5u], t_bias[j + 6u], t_bias[j + 7u])); }
    } else {
        tc[o] = act4(v0);
        if (j4 + 1u < cols4) { tc[o + 1u] = act4(v1); }
    }
}

@compute @workgroup_size(WG, 1, 1)
fn mm_tile(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let lane = wid.x * WG + lid.x;
    let j4 = select(lane, wid.y, LANES_ON_ROWS) * 2u;
    let r0 = select(wid.y, lane, LANES_ON_ROWS) * 8u;
    if (j4 * 4u >= tp.cols || r0 >= tp.rows) { return; }
    let k0 = wid.z * tp.k_chunk;
    let k1 = min(k0 + tp.k_chunk, tp.inner);
    var c00 = vec4<f32>(0.0); var c01 = vec4<f32>(0.0);
    var c10 = vec4<f32>(0.0); var c11 = vec4<f32>(0.0);
    var c20 = vec4<f32>(0.0); var c21 = vec4<f32>(0.0);
    var c30 = vec4<f32>(0.0); var c31 = vec4<f32>(0.0);
    var c40 = vec4<f32>(0.0); var c41 = vec4<f32>(0.0);
    var c50 = vec4<f32>(0.0); var c51 = vec4<f32>(0.0);
    var c60 = vec4<f32>(0.0); var c61 = vec4<f32>(0.0);
    var c70 = vec4<f32>(0.0); var c71 = vec4<f32>(0.0);
    for (var k = k0; k < k1; k += 4u) {
        let a0 = a_block(r0, k);
        let a1 = a_block(r0 + 4u, k);
        let b0 = b_block(j4, k);
        let b1 = b_block(j4 + 1u, k);
        c00 = fma4(c00, a0[0], b0); c01 = fma4(c01, a0[0], b1);
        c10 = fma4(c10, a0[1], b0); c11 = fma4(c11, a0[1], b1);
        c20 = fma4(c20, a0[2], b0); c21 = fma4(c21, a0[2], b1);
        c30 = fma4(c30, a0[3], b0); c31 = fma4(c31, a0[3], b1);
        c40 = fma4(c40, a1[0], b0); c41 = fma4(c41, a1[0], b1);
        c50 = fma4(c50, a1[1], b0); c51 = fma4(c51, a1[1], b1);
        c60 = fma4(c60, a1[2], b0); c61 = fma4(c61, a1[2], b1);
        c70 = fma4(c70, a1[3], b0); c71 = fma4(c71, a1[3], b1);
    }
    store2(wid.z, r0, j4, c00, c01);
    store2(wid.z, r0 + 1u, j4, c10, c11);
    store2(wid.z, r0 + 2u, j4, c20, c21);
    store2(wid.z, r0 + 3u, j4, c30, c31);
    store2(wid.z, r0 + 4u, j4, c40, c41);
    store2(wid.z, r0 + 5u, j4, c50, c51);
    store2(wid.z, r0 + 6u, j4, c60, c61);
    store2(wid.z, r0 + 7u, j4, c70, c71);
}

// Sums the split-K partial planes P[s, rows, colsp] in order s = 0, 1, ..,
// adds the bias (per column) and writes out[i, j] for i < rows, j < cols.
struct MmReduceParams {
    rows: u32,
    cols: u32,
    colsp: u32,
    splits: u32,
    has_bias: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<uniform> rp: MmReduceParams;
@group(0) @binding(1) var<storage, read> r_part: array<f32>;
@group(0) @binding(2) var<storage, read> r_bias: array<f32>;
@group(0) @binding(3) var<storage, read_write> r_out: array<f32>;

@compute @workgroup_size(WG)
fn mm_reduce(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = gid.x + gid.y * nwg.x * WG;
    if (idx >= rp.rows * rp.cols) { return; }
    let i = idx / rp.cols;
    let j = idx % rp.cols;
    let plane = rp.rows * rp.colsp;
    var v = 0.0;
    for (var s = 0u; s < rp.splits; s += 1u) {
        v += r_part[s * plane + i * rp.colsp + j];
    }
    if (rp.has_bias != 0u) {
        v += r_bias[j];
    }
    if (MASK6 && !keep6(r_bias[idx])) { v = 0.0; }
    r_out[idx] = act(v);
}

// General strided product, one output per invocation:
// out[i, j] = sum_k a[i*sa0 + k*sa1] * b[k*sb0 + j*sb1] (+ bias[j]).
struct MmGeneralParams {
    rows: u32,
    cols: u32,
    inner: u32,
    sa0: u32,
    sa1: u32,
    sb0: u32,
    sb1: u32,
    has_bias: u32,
}

@group(0) @binding(0) var<uniform> gp: MmGeneralParams;
@group(0) @binding(1) var<storage, read> g_a: array<f32>;
@group(0) @binding(2) var<storage, read> g_b: array<f32>;
@group(0) @binding(3) var<storage, read> g_bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> g_out: array<f32>;

@compute @workgroup_size(WG)
fn mm_general(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = gid.x + gid.y * nwg.x * WG;
    if (idx >= gp.rows * gp.cols) { return; }
    let i = idx / gp.cols;
    let j = idx % gp.cols;
    var v = 0.0;
    for (var k = 0u; k < gp.inner; k += 1u) {
        v = fma(g_a[i * gp.sa0 + k * gp.sa1], g_b[k * gp.sb0 + j * gp.sb1], v);
    }
    if (gp.has_bias != 0u) {
        v += g_bias[j];
    }
    if (MASK6 && !keep6(g_bias[idx])) { v = 0.0; }
    g_out[idx] = act(v);
}

// d_b[j] = sum_i d_y[i, j] over the rows of d_y [rows, cols], in order.
struct MmColSumParams {
    rows: u32,
    cols: u32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> sp: MmColSumParams;
@group(0) @binding(1) var<storage, read> s_in: array<f32>;
@group(0) @binding(2) var<storage, read_write> s_out: array<f32>;

@compute @workgroup_size(WG)
fn mm_colsum(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let j = gid.x + gid.y * nwg.x * WG;
    if (j >= sp.cols) { return; }
    var v = 0.0;
    for (var i = 0u; i < sp.rows; i += 1u) {
        v += s_in[i * sp.cols + j];
    }
    s_out[j] = v;
}


