// Dense matmul kernels (see src/ops/matmul.rs).
//
// Every product is C[rows, cols] = A[rows, inner] * B[inner, cols] with
// A rows contiguous along `inner` and B rows contiguous along `cols`:
//   linear forward      C'[N, M] = w[N, K] * x^T[K, Mp]   (x^T a padded scratch copy)
//   linear bwd input    d_x[M, K] = d_y[M, N] * w[N, K]
//   linear bwd weight   d_w[N, K] = d_y^T[N, Mp] * x[M, K]
//
// Fast path (`mm_tile_*`): each invocation owns TR rows x (4*TC) columns,
// reads A as vec4 along inner and B as vec4 along cols, accumulates with
// vec4 fma in registers; no workgroup memory, no barriers (fast on
// llvmpipe). Split-K: gid.z selects an inner range of `k_chunk` and writes
// its own partial plane; `mm_reduce` sums the planes in a fixed order
// (deterministic, no atomics), adds the bias and writes the output with
// arbitrary strides (e.g. transposed). With one split the tile kernel may
// write the output directly.
//
// General path (`mm_general`): one output per invocation, arbitrary strides,
// any shape.

struct MmTileParams {
    rows: u32,
    cols4: u32,    // cols / 4 (cols is a multiple of 4)
    inner: u32,
    lda: u32,      // A row stride in floats (multiple of 4)
    ldb4: u32,     // B row stride in vec4
    k_chunk: u32,  // inner elements per split (multiple of 4)
    _pad0: u32,
    _pad1: u32,
}

override WG: u32 = 16;
// true: the invocations of a workgroup own consecutive row blocks (A is read
// per invocation, B is the same for the whole workgroup); false: consecutive
// column blocks (B per invocation, A shared). The shared operand's loads are
// uniform, which llvmpipe turns into one scalar load instead of a gather.
override LANES_ON_ROWS: bool = false;

@group(0) @binding(0) var<uniform> tp: MmTileParams;
@group(0) @binding(1) var<storage, read> ta: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> tb: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> tc: array<vec4<f32>>;

// 16 rows x 4 columns per invocation.
@compute @workgroup_size(WG, 1, 1)
fn mm_tile_r16c1(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let lane = wid.x * WG + lid.x;
    let j4 = select(lane, wid.y, LANES_ON_ROWS) * 1u;
    let r0 = select(wid.y, lane, LANES_ON_ROWS) * 16u;
    if (j4 >= tp.cols4 || r0 >= tp.rows) { return; }
    let k0 = wid.z * tp.k_chunk;
    let k1 = min(k0 + tp.k_chunk, tp.inner);
    let k4 = k0 + ((k1 - min(k0, k1)) & ~3u);
    let jc0 = min(j4 + 0u, tp.cols4 - 1u);
    let ar0 = min(r0 + 0u, tp.rows - 1u) * tp.lda;
    let ar1 = min(r0 + 1u, tp.rows - 1u) * tp.lda;
    let ar2 = min(r0 + 2u, tp.rows - 1u) * tp.lda;
    let ar3 = min(r0 + 3u, tp.rows - 1u) * tp.lda;
    let ar4 = min(r0 + 4u, tp.rows - 1u) * tp.lda;
    let ar5 = min(r0 + 5u, tp.rows - 1u) * tp.lda;
    let ar6 = min(r0 + 6u, tp.rows - 1u) * tp.lda;
    let ar7 = min(r0 + 7u, tp.rows - 1u) * tp.lda;
    let ar8 = min(r0 + 8u, tp.rows - 1u) * tp.lda;
    let ar9 = min(r0 + 9u, tp.rows - 1u) * tp.lda;
    let ar10 = min(r0 + 10u, tp.rows - 1u) * tp.lda;
    let ar11 = min(r0 + 11u, tp.rows - 1u) * tp.lda;
    let ar12 = min(r0 + 12u, tp.rows - 1u) * tp.lda;
    let ar13 = min(r0 + 13u, tp.rows - 1u) * tp.lda;
    let ar14 = min(r0 + 14u, tp.rows - 1u) * tp.lda;
    let ar15 = min(r0 + 15u, tp.rows - 1u) * tp.lda;
    var c00 = vec4<f32>(0.0);
    var c10 = vec4<f32>(0.0);
    var c20 = vec4<f32>(0.0);
    var c30 = vec4<f32>(0.0);
    var c40 = vec4<f32>(0.0);
    var c50 = vec4<f32>(0.0);
    var c60 = vec4<f32>(0.0);
    var c70 = vec4<f32>(0.0);
    var c80 = vec4<f32>(0.0);
    var c90 = vec4<f32>(0.0);
    var c100 = vec4<f32>(0.0);
    var c110 = vec4<f32>(0.0);
    var c120 = vec4<f32>(0.0);
    var c130 = vec4<f32>(0.0);
    var c140 = vec4<f32>(0.0);
    var c150 = vec4<f32>(0.0);
    for (var k = k0; k < k4; k += 4u) {
        let a0 = ta[(ar0 + k) >> 2u];
        let a1 = ta[(ar1 + k) >> 2u];
        let a2 = ta[(ar2 + k) >> 2u];
        let a3 = ta[(ar3 + k) >> 2u];
        let a4 = ta[(ar4 + k) >> 2u];
        let a5 = ta[(ar5 + k) >> 2u];
        let a6 = ta[(ar6 + k) >> 2u];
        let a7 = ta[(ar7 + k) >> 2u];
        let a8 = ta[(ar8 + k) >> 2u];
        let a9 = ta[(ar9 + k) >> 2u];
        let a10 = ta[(ar10 + k) >> 2u];
        let a11 = ta[(ar11 + k) >> 2u];
        let a12 = ta[(ar12 + k) >> 2u];
        let a13 = ta[(ar13 + k) >> 2u];
        let a14 = ta[(ar14 + k) >> 2u];
        let a15 = ta[(ar15 + k) >> 2u];
        let bo0 = (k + 0u) * tp.ldb4;
        let b00 = tb[bo0 + jc0];
        let bo1 = (k + 1u) * tp.ldb4;
        let b10 = tb[bo1 + jc0];
        let bo2 = (k + 2u) * tp.ldb4;
        let b20 = tb[bo2 + jc0];
        let bo3 = (k + 3u) * tp.ldb4;
        let b30 = tb[bo3 + jc0];
        c00 = fma(vec4<f32>(a0.x), b00, c00);
        c10 = fma(vec4<f32>(a1.x), b00, c10);
        c20 = fma(vec4<f32>(a2.x), b00, c20);
        c30 = fma(vec4<f32>(a3.x), b00, c30);
        c40 = fma(vec4<f32>(a4.x), b00, c40);
        c50 = fma(vec4<f32>(a5.x), b00, c50);
        c60 = fma(vec4<f32>(a6.x), b00, c60);
        c70 = fma(vec4<f32>(a7.x), b00, c70);
        c80 = fma(vec4<f32>(a8.x), b00, c80);
        c90 = fma(vec4<f32>(a9.x), b00, c90);
        c100 = fma(vec4<f32>(a10.x), b00, c100);
        c110 = fma(vec4<f32>(a11.x), b00, c110);
        c120 = fma(vec4<f32>(a12.x), b00, c120);
        c130 = fma(vec4<f32>(a13.x), b00, c130);
        c140 = fma(vec4<f32>(a14.x), b00, c140);
        c150 = fma(vec4<f32>(a15.x), b00, c150);
        c00 = fma(vec4<f32>(a0.y), b10, c00);
        c10 = fma(vec4<f32>(a1.y), b10, c10);
        c20 = fma(vec4<f32>(a2.y), b10, c20);
        c30 = fma(vec4<f32>(a3.y), b10, c30);
        c40 = fma(vec4<f32>(a4.y), b10, c40);
        c50 = fma(vec4<f32>(a5.y), b10, c50);
        c60 = fma(vec4<f32>(a6.y), b10, c60);
        c70 = fma(vec4<f32>(a7.y), b10, c70);
        c80 = fma(vec4<f32>(a8.y), b10, c80);
        c90 = fma(vec4<f32>(a9.y), b10, c90);
        c100 = fma(vec4<f32>(a10.y), b10, c100);
        c110 = fma(vec4<f32>(a11.y), b10, c110);
        c120 = fma(vec4<f32>(a12.y), b10, c120);
        c130 = fma(vec4<f32>(a13.y), b10, c130);
        c140 = fma(vec4<f32>(a14.y), b10, c140);
        c150 = fma(vec4<f32>(a15.y), b10, c150);
        c00 = fma(vec4<f32>(a0.z), b20, c00);
        c10 = fma(vec4<f32>(a1.z), b20, c10);
        c20 = fma(vec4<f32>(a2.z), b20, c20);
        c30 = fma(vec4<f32>(a3.z), b20, c30);
        c40 = fma(vec4<f32>(a4.z), b20, c40);
        c50 = fma(vec4<f32>(a5.z), b20, c50);
        c60 = fma(vec4<f32>(a6.z), b20, c60);
        c70 = fma(vec4<f32>(a7.z), b20, c70);
        c80 = fma(vec4<f32>(a8.z), b20, c80);
        c90 = fma(vec4<f32>(a9.z), b20, c90);
        c100 = fma(vec4<f32>(a10.z), b20, c100);
        c110 = fma(vec4<f32>(a11.z), b20, c110);
        c120 = fma(vec4<f32>(a12.z), b20, c120);
        c130 = fma(vec4<f32>(a13.z), b20, c130);
        c140 = fma(vec4<f32>(a14.z), b20, c140);
        c150 = fma(vec4<f32>(a15.z), b20, c150);
        c00 = fma(vec4<f32>(a0.w), b30, c00);
        c10 = fma(vec4<f32>(a1.w), b30, c10);
        c20 = fma(vec4<f32>(a2.w), b30, c20);
        c30 = fma(vec4<f32>(a3.w), b30, c30);
        c40 = fma(vec4<f32>(a4.w), b30, c40);
        c50 = fma(vec4<f32>(a5.w), b30, c50);
        c60 = fma(vec4<f32>(a6.w), b30, c60);
        c70 = fma(vec4<f32>(a7.w), b30, c70);
        c80 = fma(vec4<f32>(a8.w), b30, c80);
        c90 = fma(vec4<f32>(a9.w), b30, c90);
        c100 = fma(vec4<f32>(a10.w), b30, c100);
        c110 = fma(vec4<f32>(a11.w), b30, c110);
        c120 = fma(vec4<f32>(a12.w), b30, c120);
        c130 = fma(vec4<f32>(a13.w), b30, c130);
        c140 = fma(vec4<f32>(a14.w), b30, c140);
        c150 = fma(vec4<f32>(a15.w), b30, c150);
    }
    for (var k = k4; k < k1; k += 1u) {
        let bo = k * tp.ldb4;
        let b0 = tb[bo + jc0];
        let a0 = ta[(ar0 + k) >> 2u][(ar0 + k) & 3u];
        c00 = fma(vec4<f32>(a0), b0, c00);
        let a1 = ta[(ar1 + k) >> 2u][(ar1 + k) & 3u];
        c10 = fma(vec4<f32>(a1), b0, c10);
        let a2 = ta[(ar2 + k) >> 2u][(ar2 + k) & 3u];
        c20 = fma(vec4<f32>(a2), b0, c20);
        let a3 = ta[(ar3 + k) >> 2u][(ar3 + k) & 3u];
        c30 = fma(vec4<f32>(a3), b0, c30);
        let a4 = ta[(ar4 + k) >> 2u][(ar4 + k) & 3u];
        c40 = fma(vec4<f32>(a4), b0, c40);
        let a5 = ta[(ar5 + k) >> 2u][(ar5 + k) & 3u];
        c50 = fma(vec4<f32>(a5), b0, c50);
        let a6 = ta[(ar6 + k) >> 2u][(ar6 + k) & 3u];
        c60 = fma(vec4<f32>(a6), b0, c60);
        let a7 = ta[(ar7 + k) >> 2u][(ar7 + k) & 3u];
        c70 = fma(vec4<f32>(a7), b0, c70);
        let a8 = ta[(ar8 + k) >> 2u][(ar8 + k) & 3u];
        c80 = fma(vec4<f32>(a8), b0, c80);
        let a9 = ta[(ar9 + k) >> 2u][(ar9 + k) & 3u];
        c90 = fma(vec4<f32>(a9), b0, c90);
        let a10 = ta[(ar10 + k) >> 2u][(ar10 + k) & 3u];
        c100 = fma(vec4<f32>(a10), b0, c100);
        let a11 = ta[(ar11 + k) >> 2u][(ar11 + k) & 3u];
        c110 = fma(vec4<f32>(a11), b0, c110);
        let a12 = ta[(ar12 + k) >> 2u][(ar12 + k) & 3u];
        c120 = fma(vec4<f32>(a12), b0, c120);
        let a13 = ta[(ar13 + k) >> 2u][(ar13 + k) & 3u];
        c130 = fma(vec4<f32>(a13), b0, c130);
        let a14 = ta[(ar14 + k) >> 2u][(ar14 + k) & 3u];
        c140 = fma(vec4<f32>(a14), b0, c140);
        let a15 = ta[(ar15 + k) >> 2u][(ar15 + k) & 3u];
        c150 = fma(vec4<f32>(a15), b0, c150);
    }
    let plane = wid.z * tp.rows;
    if (r0 + 0u < tp.rows) {
        let o = (plane + r0 + 0u) * tp.cols4 + j4;
        tc[o] = c00;
    }
    if (r0 + 1u < tp.rows) {
        let o = (plane + r0 + 1u) * tp.cols4 + j4;
        tc[o] = c10;
    }
    if (r0 + 2u < tp.rows) {
        let o = (plane + r0 + 2u) * tp.cols4 + j4;
        tc[o] = c20;
    }
    if (r0 + 3u < tp.rows) {
        let o = (plane + r0 + 3u) * tp.cols4 + j4;
        tc[o] = c30;
    }
    if (r0 + 4u < tp.rows) {
        let o = (plane + r0 + 4u) * tp.cols4 + j4;
        tc[o] = c40;
    }
    if (r0 + 5u < tp.rows) {
        let o = (plane + r0 + 5u) * tp.cols4 + j4;
        tc[o] = c50;
    }
    if (r0 + 6u < tp.rows) {
        let o = (plane + r0 + 6u) * tp.cols4 + j4;
        tc[o] = c60;
    }
    if (r0 + 7u < tp.rows) {
        let o = (plane + r0 + 7u) * tp.cols4 + j4;
        tc[o] = c70;
    }
    if (r0 + 8u < tp.rows) {
        let o = (plane + r0 + 8u) * tp.cols4 + j4;
        tc[o] = c80;
    }
    if (r0 + 9u < tp.rows) {
        let o = (plane + r0 + 9u) * tp.cols4 + j4;
        tc[o] = c90;
    }
    if (r0 + 10u < tp.rows) {
        let o = (plane + r0 + 10u) * tp.cols4 + j4;
        tc[o] = c100;
    }
    if (r0 + 11u < tp.rows) {
        let o = (plane + r0 + 11u) * tp.cols4 + j4;
        tc[o] = c110;
    }
    if (r0 + 12u < tp.rows) {
        let o = (plane + r0 + 12u) * tp.cols4 + j4;
        tc[o] = c120;
    }
    if (r0 + 13u < tp.rows) {
        let o = (plane + r0 + 13u) * tp.cols4 + j4;
        tc[o] = c130;
    }
    if (r0 + 14u < tp.rows) {
        let o = (plane + r0 + 14u) * tp.cols4 + j4;
        tc[o] = c140;
    }
    if (r0 + 15u < tp.rows) {
        let o = (plane + r0 + 15u) * tp.cols4 + j4;
        tc[o] = c150;
    }
}
// 8 rows x 4 columns per invocation.
@compute @workgroup_size(WG, 1, 1)
fn mm_tile_r8c1(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let lane = wid.x * WG + lid.x;
    let j4 = select(lane, wid.y, LANES_ON_ROWS) * 1u;
    let r0 = select(wid.y, lane, LANES_ON_ROWS) * 8u;
    if (j4 >= tp.cols4 || r0 >= tp.rows) { return; }
    let k0 = wid.z * tp.k_chunk;
    let k1 = min(k0 + tp.k_chunk, tp.inner);
    let k4 = k0 + ((k1 - min(k0, k1)) & ~3u);
    let jc0 = min(j4 + 0u, tp.cols4 - 1u);
    let ar0 = min(r0 + 0u, tp.rows - 1u) * tp.lda;
    let ar1 = min(r0 + 1u, tp.rows - 1u) * tp.lda;
    let ar2 = min(r0 + 2u, tp.rows - 1u) * tp.lda;
    let ar3 = min(r0 + 3u, tp.rows - 1u) * tp.lda;
    let ar4 = min(r0 + 4u, tp.rows - 1u) * tp.lda;
    let ar5 = min(r0 + 5u, tp.rows - 1u) * tp.lda;
    let ar6 = min(r0 + 6u, tp.rows - 1u) * tp.lda;
    let ar7 = min(r0 + 7u, tp.rows - 1u) * tp.lda;
    var c00 = vec4<f32>(0.0);
    var c10 = vec4<f32>(0.0);
    var c20 = vec4<f32>(0.0);
    var c30 = vec4<f32>(0.0);
    var c40 = vec4<f32>(0.0);
    var c50 = vec4<f32>(0.0);
    var c60 = vec4<f32>(0.0);
    var c70 = vec4<f32>(0.0);
    for (var k = k0; k < k4; k += 4u) {
        let a0 = ta[(ar0 + k) >> 2u];
        let a1 = ta[(ar1 + k) >> 2u];
        let a2 = ta[(ar2 + k) >> 2u];
        let a3 = ta[(ar3 + k) >> 2u];
        let a4 = ta[(ar4 + k) >> 2u];
        let a5 = ta[(ar5 + k) >> 2u];
        let a6 = ta[(ar6 + k) >> 2u];
        let a7 = ta[(ar7 + k) >> 2u];
        let bo0 = (k + 0u) * tp.ldb4;
        let b00 = tb[bo0 + jc0];
        let bo1 = (k + 1u) * tp.ldb4;
        let b10 = tb[bo1 + jc0];
        let bo2 = (k + 2u) * tp.ldb4;
        let b20 = tb[bo2 + jc0];
        let bo3 = (k + 3u) * tp.ldb4;
        let b30 = tb[bo3 + jc0];
        c00 = fma(vec4<f32>(a0.x), b00, c00);
        c10 = fma(vec4<f32>(a1.x), b00, c10);
        c20 = fma(vec4<f32>(a2.x), b00, c20);
        c30 = fma(vec4<f32>(a3.x), b00, c30);
        c40 = fma(vec4<f32>(a4.x), b00, c40);
        c50 = fma(vec4<f32>(a5.x), b00, c50);
        c60 = fma(vec4<f32>(a6.x), b00, c60);
        c70 = fma(vec4<f32>(a7.x), b00, c70);
        c00 = fma(vec4<f32>(a0.y), b10, c00);
        c10 = fma(vec4<f32>(a1.y), b10, c10);
        c20 = fma(vec4<f32>(a2.y), b10, c20);
        c30 = fma(vec4<f32>(a3.y), b10, c30);
        c40 = fma(vec4<f32>(a4.y), b10, c40);
        c50 = fma(vec4<f32>(a5.y), b10, c50);
        c60 = fma(vec4<f32>(a6.y), b10, c60);
        c70 = fma(vec4<f32>(a7.y), b10, c70);
        c00 = fma(vec4<f32>(a0.z), b20, c00);
        c10 = fma(vec4<f32>(a1.z), b20, c10);
        c20 = fma(vec4<f32>(a2.z), b20, c20);
        c30 = fma(vec4<f32>(a3.z), b20, c30);
        c40 = fma(vec4<f32>(a4.z), b20, c40);
        c50 = fma(vec4<f32>(a5.z), b20, c50);
        c60 = fma(vec4<f32>(a6.z), b20, c60);
        c70 = fma(vec4<f32>(a7.z), b20, c70);
        c00 = fma(vec4<f32>(a0.w), b30, c00);
        c10 = fma(vec4<f32>(a1.w), b30, c10);
        c20 = fma(vec4<f32>(a2.w), b30, c20);
        c30 = fma(vec4<f32>(a3.w), b30, c30);
        c40 = fma(vec4<f32>(a4.w), b30, c40);
        c50 = fma(vec4<f32>(a5.w), b30, c50);
        c60 = fma(vec4<f32>(a6.w), b30, c60);
        c70 = fma(vec4<f32>(a7.w), b30, c70);
    }
    for (var k = k4; k < k1; k += 1u) {
        let bo = k * tp.ldb4;
        let b0 = tb[bo + jc0];
        let a0 = ta[(ar0 + k) >> 2u][(ar0 + k) & 3u];
        c00 = fma(vec4<f32>(a0), b0, c00);
        let a1 = ta[(ar1 + k) >> 2u][(ar1 + k) & 3u];
        c10 = fma(vec4<f32>(a1), b0, c10);
        let a2 = ta[(ar2 + k) >> 2u][(ar2 + k) & 3u];
        c20 = fma(vec4<f32>(a2), b0, c20);
        let a3 = ta[(ar3 + k) >> 2u][(ar3 + k) & 3u];
        c30 = fma(vec4<f32>(a3), b0, c30);
        let a4 = ta[(ar4 + k) >> 2u][(ar4 + k) & 3u];
        c40 = fma(vec4<f32>(a4), b0, c40);
        let a5 = ta[(ar5 + k) >> 2u][(ar5 + k) & 3u];
        c50 = fma(vec4<f32>(a5), b0, c50);
        let a6 = ta[(ar6 + k) >> 2u][(ar6 + k) & 3u];
        c60 = fma(vec4<f32>(a6), b0, c60);
        let a7 = ta[(ar7 + k) >> 2u][(ar7 + k) & 3u];
        c70 = fma(vec4<f32>(a7), b0, c70);
    }
    let plane = wid.z * tp.rows;
    if (r0 + 0u < tp.rows) {
        let o = (plane + r0 + 0u) * tp.cols4 + j4;
        tc[o] = c00;
    }
    if (r0 + 1u < tp.rows) {
        let o = (plane + r0 + 1u) * tp.cols4 + j4;
        tc[o] = c10;
    }
    if (r0 + 2u < tp.rows) {
        let o = (plane + r0 + 2u) * tp.cols4 + j4;
        tc[o] = c20;
    }
    if (r0 + 3u < tp.rows) {
        let o = (plane + r0 + 3u) * tp.cols4 + j4;
        tc[o] = c30;
    }
    if (r0 + 4u < tp.rows) {
        let o = (plane + r0 + 4u) * tp.cols4 + j4;
        tc[o] = c40;
    }
    if (r0 + 5u < tp.rows) {
        let o = (plane + r0 + 5u) * tp.cols4 + j4;
        tc[o] = c50;
    }
    if (r0 + 6u < tp.rows) {
        let o = (plane + r0 + 6u) * tp.cols4 + j4;
        tc[o] = c60;
    }
    if (r0 + 7u < tp.rows) {
        let o = (plane + r0 + 7u) * tp.cols4 + j4;
        tc[o] = c70;
    }
}
// 8 rows x 8 columns per invocation.
@compute @workgroup_size(WG, 1, 1)
fn mm_tile_r8c2(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let lane = wid.x * WG + lid.x;
    let j4 = select(lane, wid.y, LANES_ON_ROWS) * 2u;
    let r0 = select(wid.y, lane, LANES_ON_ROWS) * 8u;
    if (j4 >= tp.cols4 || r0 >= tp.rows) { return; }
    let k0 = wid.z * tp.k_chunk;
    let k1 = min(k0 + tp.k_chunk, tp.inner);
    let k4 = k0 + ((k1 - min(k0, k1)) & ~3u);
    let jc0 = min(j4 + 0u, tp.cols4 - 1u);
    let jc1 = min(j4 + 1u, tp.cols4 - 1u);
    let ar0 = min(r0 + 0u, tp.rows - 1u) * tp.lda;
    let ar1 = min(r0 + 1u, tp.rows - 1u) * tp.lda;
    let ar2 = min(r0 + 2u, tp.rows - 1u) * tp.lda;
    let ar3 = min(r0 + 3u, tp.rows - 1u) * tp.lda;
    let ar4 = min(r0 + 4u, tp.rows - 1u) * tp.lda;
    let ar5 = min(r0 + 5u, tp.rows - 1u) * tp.lda;
    let ar6 = min(r0 + 6u, tp.rows - 1u) * tp.lda;
    let ar7 = min(r0 + 7u, tp.rows - 1u) * tp.lda;
    var c00 = vec4<f32>(0.0);
    var c01 = vec4<f32>(0.0);
    var c10 = vec4<f32>(0.0);
    var c11 = vec4<f32>(0.0);
    var c20 = vec4<f32>(0.0);
    var c21 = vec4<f32>(0.0);
    var c30 = vec4<f32>(0.0);
    var c31 = vec4<f32>(0.0);
    var c40 = vec4<f32>(0.0);
    var c41 = vec4<f32>(0.0);
    var c50 = vec4<f32>(0.0);
    var c51 = vec4<f32>(0.0);
    var c60 = vec4<f32>(0.0);
    var c61 = vec4<f32>(0.0);
    var c70 = vec4<f32>(0.0);
    var c71 = vec4<f32>(0.0);
    for (var k = k0; k < k4; k += 4u) {
        let a0 = ta[(ar0 + k) >> 2u];
        let a1 = ta[(ar1 + k) >> 2u];
        let a2 = ta[(ar2 + k) >> 2u];
        let a3 = ta[(ar3 + k) >> 2u];
        let a4 = ta[(ar4 + k) >> 2u];
        let a5 = ta[(ar5 + k) >> 2u];
        let a6 = ta[(ar6 + k) >> 2u];
        let a7 = ta[(ar7 + k) >> 2u];
        let bo0 = (k + 0u) * tp.ldb4;
        let b00 = tb[bo0 + jc0];
        let b01 = tb[bo0 + jc1];
        let bo1 = (k + 1u) * tp.ldb4;
        let b10 = tb[bo1 + jc0];
        let b11 = tb[bo1 + jc1];
        let bo2 = (k + 2u) * tp.ldb4;
        let b20 = tb[bo2 + jc0];
        let b21 = tb[bo2 + jc1];
        let bo3 = (k + 3u) * tp.ldb4;
        let b30 = tb[bo3 + jc0];
        let b31 = tb[bo3 + jc1];
        c00 = fma(vec4<f32>(a0.x), b00, c00);
        c01 = fma(vec4<f32>(a0.x), b01, c01);
        c10 = fma(vec4<f32>(a1.x), b00, c10);
        c11 = fma(vec4<f32>(a1.x), b01, c11);
        c20 = fma(vec4<f32>(a2.x), b00, c20);
        c21 = fma(vec4<f32>(a2.x), b01, c21);
        c30 = fma(vec4<f32>(a3.x), b00, c30);
        c31 = fma(vec4<f32>(a3.x), b01, c31);
        c40 = fma(vec4<f32>(a4.x), b00, c40);
        c41 = fma(vec4<f32>(a4.x), b01, c41);
        c50 = fma(vec4<f32>(a5.x), b00, c50);
        c51 = fma(vec4<f32>(a5.x), b01, c51);
        c60 = fma(vec4<f32>(a6.x), b00, c60);
        c61 = fma(vec4<f32>(a6.x), b01, c61);
        c70 = fma(vec4<f32>(a7.x), b00, c70);
        c71 = fma(vec4<f32>(a7.x), b01, c71);
        c00 = fma(vec4<f32>(a0.y), b10, c00);
        c01 = fma(vec4<f32>(a0.y), b11, c01);
        c10 = fma(vec4<f32>(a1.y), b10, c10);
        c11 = fma(vec4<f32>(a1.y), b11, c11);
        c20 = fma(vec4<f32>(a2.y), b10, c20);
        c21 = fma(vec4<f32>(a2.y), b11, c21);
        c30 = fma(vec4<f32>(a3.y), b10, c30);
        c31 = fma(vec4<f32>(a3.y), b11, c31);
        c40 = fma(vec4<f32>(a4.y), b10, c40);
        c41 = fma(vec4<f32>(a4.y), b11, c41);
        c50 = fma(vec4<f32>(a5.y), b10, c50);
        c51 = fma(vec4<f32>(a5.y), b11, c51);
        c60 = fma(vec4<f32>(a6.y), b10, c60);
        c61 = fma(vec4<f32>(a6.y), b11, c61);
        c70 = fma(vec4<f32>(a7.y), b10, c70);
        c71 = fma(vec4<f32>(a7.y), b11, c71);
        c00 = fma(vec4<f32>(a0.z), b20, c00);
        c01 = fma(vec4<f32>(a0.z), b21, c01);
        c10 = fma(vec4<f32>(a1.z), b20, c10);
        c11 = fma(vec4<f32>(a1.z), b21, c11);
        c20 = fma(vec4<f32>(a2.z), b20, c20);
        c21 = fma(vec4<f32>(a2.z), b21, c21);
        c30 = fma(vec4<f32>(a3.z), b20, c30);
        c31 = fma(vec4<f32>(a3.z), b21, c31);
        c40 = fma(vec4<f32>(a4.z), b20, c40);
        c41 = fma(vec4<f32>(a4.z), b21, c41);
        c50 = fma(vec4<f32>(a5.z), b20, c50);
        c51 = fma(vec4<f32>(a5.z), b21, c51);
        c60 = fma(vec4<f32>(a6.z), b20, c60);
        c61 = fma(vec4<f32>(a6.z), b21, c61);
        c70 = fma(vec4<f32>(a7.z), b20, c70);
        c71 = fma(vec4<f32>(a7.z), b21, c71);
        c00 = fma(vec4<f32>(a0.w), b30, c00);
        c01 = fma(vec4<f32>(a0.w), b31, c01);
        c10 = fma(vec4<f32>(a1.w), b30, c10);
        c11 = fma(vec4<f32>(a1.w), b31, c11);
        c20 = fma(vec4<f32>(a2.w), b30, c20);
        c21 = fma(vec4<f32>(a2.w), b31, c21);
        c30 = fma(vec4<f32>(a3.w), b30, c30);
        c31 = fma(vec4<f32>(a3.w), b31, c31);
        c40 = fma(vec4<f32>(a4.w), b30, c40);
        c41 = fma(vec4<f32>(a4.w), b31, c41);
        c50 = fma(vec4<f32>(a5.w), b30, c50);
        c51 = fma(vec4<f32>(a5.w), b31, c51);
        c60 = fma(vec4<f32>(a6.w), b30, c60);
        c61 = fma(vec4<f32>(a6.w), b31, c61);
        c70 = fma(vec4<f32>(a7.w), b30, c70);
        c71 = fma(vec4<f32>(a7.w), b31, c71);
    }
    for (var k = k4; k < k1; k += 1u) {
        let bo = k * tp.ldb4;
        let b0 = tb[bo + jc0];
        let b1 = tb[bo + jc1];
        let a0 = ta[(ar0 + k) >> 2u][(ar0 + k) & 3u];
        c00 = fma(vec4<f32>(a0), b0, c00);
        c01 = fma(vec4<f32>(a0), b1, c01);
        let a1 = ta[(ar1 + k) >> 2u][(ar1 + k) & 3u];
        c10 = fma(vec4<f32>(a1), b0, c10);
        c11 = fma(vec4<f32>(a1), b1, c11);
        let a2 = ta[(ar2 + k) >> 2u][(ar2 + k) & 3u];
        c20 = fma(vec4<f32>(a2), b0, c20);
        c21 = fma(vec4<f32>(a2), b1, c21);
        let a3 = ta[(ar3 + k) >> 2u][(ar3 + k) & 3u];
        c30 = fma(vec4<f32>(a3), b0, c30);
        c31 = fma(vec4<f32>(a3), b1, c31);
        let a4 = ta[(ar4 + k) >> 2u][(ar4 + k) & 3u];
        c40 = fma(vec4<f32>(a4), b0, c40);
        c41 = fma(vec4<f32>(a4), b1, c41);
        let a5 = ta[(ar5 + k) >> 2u][(ar5 + k) & 3u];
        c50 = fma(vec4<f32>(a5), b0, c50);
        c51 = fma(vec4<f32>(a5), b1, c51);
        let a6 = ta[(ar6 + k) >> 2u][(ar6 + k) & 3u];
        c60 = fma(vec4<f32>(a6), b0, c60);
        c61 = fma(vec4<f32>(a6), b1, c61);
        let a7 = ta[(ar7 + k) >> 2u][(ar7 + k) & 3u];
        c70 = fma(vec4<f32>(a7), b0, c70);
        c71 = fma(vec4<f32>(a7), b1, c71);
    }
    let plane = wid.z * tp.rows;
    if (r0 + 0u < tp.rows) {
        let o = (plane + r0 + 0u) * tp.cols4 + j4;
        tc[o] = c00;
        if (j4 + 1u < tp.cols4) { tc[o + 1u] = c01; }
    }
    if (r0 + 1u < tp.rows) {
        let o = (plane + r0 + 1u) * tp.cols4 + j4;
        tc[o] = c10;
        if (j4 + 1u < tp.cols4) { tc[o + 1u] = c11; }
    }
    if (r0 + 2u < tp.rows) {
        let o = (plane + r0 + 2u) * tp.cols4 + j4;
        tc[o] = c20;
        if (j4 + 1u < tp.cols4) { tc[o + 1u] = c21; }
    }
    if (r0 + 3u < tp.rows) {
        let o = (plane + r0 + 3u) * tp.cols4 + j4;
        tc[o] = c30;
        if (j4 + 1u < tp.cols4) { tc[o + 1u] = c31; }
    }
    if (r0 + 4u < tp.rows) {
        let o = (plane + r0 + 4u) * tp.cols4 + j4;
        tc[o] = c40;
        if (j4 + 1u < tp.cols4) { tc[o + 1u] = c41; }
    }
    if (r0 + 5u < tp.rows) {
        let o = (plane + r0 + 5u) * tp.cols4 + j4;
        tc[o] = c50;
        if (j4 + 1u < tp.cols4) { tc[o + 1u] = c51; }
    }
    if (r0 + 6u < tp.rows) {
        let o = (plane + r0 + 6u) * tp.cols4 + j4;
        tc[o] = c60;
        if (j4 + 1u < tp.cols4) { tc[o + 1u] = c61; }
    }
    if (r0 + 7u < tp.rows) {
        let o = (plane + r0 + 7u) * tp.cols4 + j4;
        tc[o] = c70;
        if (j4 + 1u < tp.cols4) { tc[o + 1u] = c71; }
    }
}
// 4 rows x 8 columns per invocation.
@compute @workgroup_size(WG, 1, 1)
fn mm_tile_r4c2(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let lane = wid.x * WG + lid.x;
    let j4 = select(lane, wid.y, LANES_ON_ROWS) * 2u;
    let r0 = select(wid.y, lane, LANES_ON_ROWS) * 4u;
    if (j4 >= tp.cols4 || r0 >= tp.rows) { return; }
    let k0 = wid.z * tp.k_chunk;
    let k1 = min(k0 + tp.k_chunk, tp.inner);
    let k4 = k0 + ((k1 - min(k0, k1)) & ~3u);
    let jc0 = min(j4 + 0u, tp.cols4 - 1u);
    let jc1 = min(j4 + 1u, tp.cols4 - 1u);
    let ar0 = min(r0 + 0u, tp.rows - 1u) * tp.lda;
    let ar1 = min(r0 + 1u, tp.rows - 1u) * tp.lda;
    let ar2 = min(r0 + 2u, tp.rows - 1u) * tp.lda;
    let ar3 = min(r0 + 3u, tp.rows - 1u) * tp.lda;
    var c00 = vec4<f32>(0.0);
    var c01 = vec4<f32>(0.0);
    var c10 = vec4<f32>(0.0);
    var c11 = vec4<f32>(0.0);
    var c20 = vec4<f32>(0.0);
    var c21 = vec4<f32>(0.0);
    var c30 = vec4<f32>(0.0);
    var c31 = vec4<f32>(0.0);
    for (var k = k0; k < k4; k += 4u) {
        let a0 = ta[(ar0 + k) >> 2u];
        let a1 = ta[(ar1 + k) >> 2u];
        let a2 = ta[(ar2 + k) >> 2u];
        let a3 = ta[(ar3 + k) >> 2u];
        let bo0 = (k + 0u) * tp.ldb4;
        let b00 = tb[bo0 + jc0];
        let b01 = tb[bo0 + jc1];
        let bo1 = (k + 1u) * tp.ldb4;
        let b10 = tb[bo1 + jc0];
        let b11 = tb[bo1 + jc1];
        let bo2 = (k + 2u) * tp.ldb4;
        let b20 = tb[bo2 + jc0];
        let b21 = tb[bo2 + jc1];
        let bo3 = (k + 3u) * tp.ldb4;
        let b30 = tb[bo3 + jc0];
        let b31 = tb[bo3 + jc1];
        c00 = fma(vec4<f32>(a0.x), b00, c00);
        c01 = fma(vec4<f32>(a0.x), b01, c01);
        c10 = fma(vec4<f32>(a1.x), b00, c10);
        c11 = fma(vec4<f32>(a1.x), b01, c11);
        c20 = fma(vec4<f32>(a2.x), b00, c20);
        c21 = fma(vec4<f32>(a2.x), b01, c21);
        c30 = fma(vec4<f32>(a3.x), b00, c30);
        c31 = fma(vec4<f32>(a3.x), b01, c31);
        c00 = fma(vec4<f32>(a0.y), b10, c00);
        c01 = fma(vec4<f32>(a0.y), b11, c01);
        c10 = fma(vec4<f32>(a1.y), b10, c10);
        c11 = fma(vec4<f32>(a1.y), b11, c11);
        c20 = fma(vec4<f32>(a2.y), b10, c20);
        c21 = fma(vec4<f32>(a2.y), b11, c21);
        c30 = fma(vec4<f32>(a3.y), b10, c30);
        c31 = fma(vec4<f32>(a3.y), b11, c31);
        c00 = fma(vec4<f32>(a0.z), b20, c00);
        c01 = fma(vec4<f32>(a0.z), b21, c01);
        c10 = fma(vec4<f32>(a1.z), b20, c10);
        c11 = fma(vec4<f32>(a1.z), b21, c11);
        c20 = fma(vec4<f32>(a2.z), b20, c20);
        c21 = fma(vec4<f32>(a2.z), b21, c21);
        c30 = fma(vec4<f32>(a3.z), b20, c30);
        c31 = fma(vec4<f32>(a3.z), b21, c31);
        c00 = fma(vec4<f32>(a0.w), b30, c00);
        c01 = fma(vec4<f32>(a0.w), b31, c01);
        c10 = fma(vec4<f32>(a1.w), b30, c10);
        c11 = fma(vec4<f32>(a1.w), b31, c11);
        c20 = fma(vec4<f32>(a2.w), b30, c20);
        c21 = fma(vec4<f32>(a2.w), b31, c21);
        c30 = fma(vec4<f32>(a3.w), b30, c30);
        c31 = fma(vec4<f32>(a3.w), b31, c31);
    }
    for (var k = k4; k < k1; k += 1u) {
        let bo = k * tp.ldb4;
        let b0 = tb[bo + jc0];
        let b1 = tb[bo + jc1];
        let a0 = ta[(ar0 + k) >> 2u][(ar0 + k) & 3u];
        c00 = fma(vec4<f32>(a0), b0, c00);
        c01 = fma(vec4<f32>(a0), b1, c01);
        let a1 = ta[(ar1 + k) >> 2u][(ar1 + k) & 3u];
        c10 = fma(vec4<f32>(a1), b0, c10);
        c11 = fma(vec4<f32>(a1), b1, c11);
        let a2 = ta[(ar2 + k) >> 2u][(ar2 + k) & 3u];
        c20 = fma(vec4<f32>(a2), b0, c20);
        c21 = fma(vec4<f32>(a2), b1, c21);
        let a3 = ta[(ar3 + k) >> 2u][(ar3 + k) & 3u];
        c30 = fma(vec4<f32>(a3), b0, c30);
        c31 = fma(vec4<f32>(a3), b1, c31);
    }
    let plane = wid.z * tp.rows;
    if (r0 + 0u < tp.rows) {
        let o = (plane + r0 + 0u) * tp.cols4 + j4;
        tc[o] = c00;
        if (j4 + 1u < tp.cols4) { tc[o + 1u] = c01; }
    }
    if (r0 + 1u < tp.rows) {
        let o = (plane + r0 + 1u) * tp.cols4 + j4;
        tc[o] = c10;
        if (j4 + 1u < tp.cols4) { tc[o + 1u] = c11; }
    }
    if (r0 + 2u < tp.rows) {
        let o = (plane + r0 + 2u) * tp.cols4 + j4;
        tc[o] = c20;
        if (j4 + 1u < tp.cols4) { tc[o + 1u] = c21; }
    }
    if (r0 + 3u < tp.rows) {
        let o = (plane + r0 + 3u) * tp.cols4 + j4;
        tc[o] = c30;
        if (j4 + 1u < tp.cols4) { tc[o + 1u] = c31; }
    }
}
// 1 rows x 16 columns per invocation.
@compute @workgroup_size(WG, 1, 1)
fn mm_tile_r1c4(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let lane = wid.x * WG + lid.x;
    let j4 = select(lane, wid.y, LANES_ON_ROWS) * 4u;
    let r0 = select(wid.y, lane, LANES_ON_ROWS) * 1u;
    if (j4 >= tp.cols4 || r0 >= tp.rows) { return; }
    let k0 = wid.z * tp.k_chunk;
    let k1 = min(k0 + tp.k_chunk, tp.inner);
    let k4 = k0 + ((k1 - min(k0, k1)) & ~3u);
    let jc0 = min(j4 + 0u, tp.cols4 - 1u);
    let jc1 = min(j4 + 1u, tp.cols4 - 1u);
    let jc2 = min(j4 + 2u, tp.cols4 - 1u);
    let jc3 = min(j4 + 3u, tp.cols4 - 1u);
    let ar0 = min(r0 + 0u, tp.rows - 1u) * tp.lda;
    var c00 = vec4<f32>(0.0);
    var c01 = vec4<f32>(0.0);
    var c02 = vec4<f32>(0.0);
    var c03 = vec4<f32>(0.0);
    for (var k = k0; k < k4; k += 4u) {
        let a0 = ta[(ar0 + k) >> 2u];
        let bo0 = (k + 0u) * tp.ldb4;
        let b00 = tb[bo0 + jc0];
        let b01 = tb[bo0 + jc1];
        let b02 = tb[bo0 + jc2];
        let b03 = tb[bo0 + jc3];
        let bo1 = (k + 1u) * tp.ldb4;
        let b10 = tb[bo1 + jc0];
        let b11 = tb[bo1 + jc1];
        let b12 = tb[bo1 + jc2];
        let b13 = tb[bo1 + jc3];
        let bo2 = (k + 2u) * tp.ldb4;
        let b20 = tb[bo2 + jc0];
        let b21 = tb[bo2 + jc1];
        let b22 = tb[bo2 + jc2];
        let b23 = tb[bo2 + jc3];
        let bo3 = (k + 3u) * tp.ldb4;
        let b30 = tb[bo3 + jc0];
        let b31 = tb[bo3 + jc1];
        let b32 = tb[bo3 + jc2];
        let b33 = tb[bo3 + jc3];
        c00 = fma(vec4<f32>(a0.x), b00, c00);
        c01 = fma(vec4<f32>(a0.x), b01, c01);
        c02 = fma(vec4<f32>(a0.x), b02, c02);
        c03 = fma(vec4<f32>(a0.x), b03, c03);
        c00 = fma(vec4<f32>(a0.y), b10, c00);
        c01 = fma(vec4<f32>(a0.y), b11, c01);
        c02 = fma(vec4<f32>(a0.y), b12, c02);
        c03 = fma(vec4<f32>(a0.y), b13, c03);
        c00 = fma(vec4<f32>(a0.z), b20, c00);
        c01 = fma(vec4<f32>(a0.z), b21, c01);
        c02 = fma(vec4<f32>(a0.z), b22, c02);
        c03 = fma(vec4<f32>(a0.z), b23, c03);
        c00 = fma(vec4<f32>(a0.w), b30, c00);
        c01 = fma(vec4<f32>(a0.w), b31, c01);
        c02 = fma(vec4<f32>(a0.w), b32, c02);
        c03 = fma(vec4<f32>(a0.w), b33, c03);
    }
    for (var k = k4; k < k1; k += 1u) {
        let bo = k * tp.ldb4;
        let b0 = tb[bo + jc0];
        let b1 = tb[bo + jc1];
        let b2 = tb[bo + jc2];
        let b3 = tb[bo + jc3];
        let a0 = ta[(ar0 + k) >> 2u][(ar0 + k) & 3u];
        c00 = fma(vec4<f32>(a0), b0, c00);
        c01 = fma(vec4<f32>(a0), b1, c01);
        c02 = fma(vec4<f32>(a0), b2, c02);
        c03 = fma(vec4<f32>(a0), b3, c03);
    }
    let plane = wid.z * tp.rows;
    if (r0 + 0u < tp.rows) {
        let o = (plane + r0 + 0u) * tp.cols4 + j4;
        tc[o] = c00;
        if (j4 + 1u < tp.cols4) { tc[o + 1u] = c01; }
        if (j4 + 2u < tp.cols4) { tc[o + 2u] = c02; }
        if (j4 + 3u < tp.cols4) { tc[o + 3u] = c03; }
    }
}
// 2 rows x 16 columns per invocation.
@compute @workgroup_size(WG, 1, 1)
fn mm_tile_r2c4(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let lane = wid.x * WG + lid.x;
    let j4 = select(lane, wid.y, LANES_ON_ROWS) * 4u;
    let r0 = select(wid.y, lane, LANES_ON_ROWS) * 2u;
    if (j4 >= tp.cols4 || r0 >= tp.rows) { return; }
    let k0 = wid.z * tp.k_chunk;
    let k1 = min(k0 + tp.k_chunk, tp.inner);
    let k4 = k0 + ((k1 - min(k0, k1)) & ~3u);
    let jc0 = min(j4 + 0u, tp.cols4 - 1u);
    let jc1 = min(j4 + 1u, tp.cols4 - 1u);
    let jc2 = min(j4 + 2u, tp.cols4 - 1u);
    let jc3 = min(j4 + 3u, tp.cols4 - 1u);
    let ar0 = min(r0 + 0u, tp.rows - 1u) * tp.lda;
    let ar1 = min(r0 + 1u, tp.rows - 1u) * tp.lda;
    var c00 = vec4<f32>(0.0);
    var c01 = vec4<f32>(0.0);
    var c02 = vec4<f32>(0.0);
    var c03 = vec4<f32>(0.0);
    var c10 = vec4<f32>(0.0);
    var c11 = vec4<f32>(0.0);
    var c12 = vec4<f32>(0.0);
    var c13 = vec4<f32>(0.0);
    for (var k = k0; k < k4; k += 4u) {
        let a0 = ta[(ar0 + k) >> 2u];
        let a1 = ta[(ar1 + k) >> 2u];
        let bo0 = (k + 0u) * tp.ldb4;
        let b00 = tb[bo0 + jc0];
        let b01 = tb[bo0 + jc1];
        let b02 = tb[bo0 + jc2];
        let b03 = tb[bo0 + jc3];
        let bo1 = (k + 1u) * tp.ldb4;
        let b10 = tb[bo1 + jc0];
        let b11 = tb[bo1 + jc1];
        let b12 = tb[bo1 + jc2];
        let b13 = tb[bo1 + jc3];
        let bo2 = (k + 2u) * tp.ldb4;
        let b20 = tb[bo2 + jc0];
        let b21 = tb[bo2 + jc1];
        let b22 = tb[bo2 + jc2];
        let b23 = tb[bo2 + jc3];
        let bo3 = (k + 3u) * tp.ldb4;
        let b30 = tb[bo3 + jc0];
        let b31 = tb[bo3 + jc1];
        let b32 = tb[bo3 + jc2];
        let b33 = tb[bo3 + jc3];
        c00 = fma(vec4<f32>(a0.x), b00, c00);
        c01 = fma(vec4<f32>(a0.x), b01, c01);
        c02 = fma(vec4<f32>(a0.x), b02, c02);
        c03 = fma(vec4<f32>(a0.x), b03, c03);
        c10 = fma(vec4<f32>(a1.x), b00, c10);
        c11 = fma(vec4<f32>(a1.x), b01, c11);
        c12 = fma(vec4<f32>(a1.x), b02, c12);
        c13 = fma(vec4<f32>(a1.x), b03, c13);
        c00 = fma(vec4<f32>(a0.y), b10, c00);
        c01 = fma(vec4<f32>(a0.y), b11, c01);
        c02 = fma(vec4<f32>(a0.y), b12, c02);
        c03 = fma(vec4<f32>(a0.y), b13, c03);
        c10 = fma(vec4<f32>(a1.y), b10, c10);
        c11 = fma(vec4<f32>(a1.y), b11, c11);
        c12 = fma(vec4<f32>(a1.y), b12, c12);
        c13 = fma(vec4<f32>(a1.y), b13, c13);
        c00 = fma(vec4<f32>(a0.z), b20, c00);
        c01 = fma(vec4<f32>(a0.z), b21, c01);
        c02 = fma(vec4<f32>(a0.z), b22, c02);
        c03 = fma(vec4<f32>(a0.z), b23, c03);
        c10 = fma(vec4<f32>(a1.z), b20, c10);
        c11 = fma(vec4<f32>(a1.z), b21, c11);
        c12 = fma(vec4<f32>(a1.z), b22, c12);
        c13 = fma(vec4<f32>(a1.z), b23, c13);
        c00 = fma(vec4<f32>(a0.w), b30, c00);
        c01 = fma(vec4<f32>(a0.w), b31, c01);
        c02 = fma(vec4<f32>(a0.w), b32, c02);
        c03 = fma(vec4<f32>(a0.w), b33, c03);
        c10 = fma(vec4<f32>(a1.w), b30, c10);
        c11 = fma(vec4<f32>(a1.w), b31, c11);
        c12 = fma(vec4<f32>(a1.w), b32, c12);
        c13 = fma(vec4<f32>(a1.w), b33, c13);
    }
    for (var k = k4; k < k1; k += 1u) {
        let bo = k * tp.ldb4;
        let b0 = tb[bo + jc0];
        let b1 = tb[bo + jc1];
        let b2 = tb[bo + jc2];
        let b3 = tb[bo + jc3];
        let a0 = ta[(ar0 + k) >> 2u][(ar0 + k) & 3u];
        c00 = fma(vec4<f32>(a0), b0, c00);
        c01 = fma(vec4<f32>(a0), b1, c01);
        c02 = fma(vec4<f32>(a0), b2, c02);
        c03 = fma(vec4<f32>(a0), b3, c03);
        let a1 = ta[(ar1 + k) >> 2u][(ar1 + k) & 3u];
        c10 = fma(vec4<f32>(a1), b0, c10);
        c11 = fma(vec4<f32>(a1), b1, c11);
        c12 = fma(vec4<f32>(a1), b2, c12);
        c13 = fma(vec4<f32>(a1), b3, c13);
    }
    let plane = wid.z * tp.rows;
    if (r0 + 0u < tp.rows) {
        let o = (plane + r0 + 0u) * tp.cols4 + j4;
        tc[o] = c00;
        if (j4 + 1u < tp.cols4) { tc[o + 1u] = c01; }
        if (j4 + 2u < tp.cols4) { tc[o + 2u] = c02; }
        if (j4 + 3u < tp.cols4) { tc[o + 3u] = c03; }
    }
    if (r0 + 1u < tp.rows) {
        let o = (plane + r0 + 1u) * tp.cols4 + j4;
        tc[o] = c10;
        if (j4 + 1u < tp.cols4) { tc[o + 1u] = c11; }
        if (j4 + 2u < tp.cols4) { tc[o + 2u] = c12; }
        if (j4 + 3u < tp.cols4) { tc[o + 3u] = c13; }
    }
}
// 4 rows x 16 columns per invocation.
@compute @workgroup_size(WG, 1, 1)
fn mm_tile_r4c4(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let lane = wid.x * WG + lid.x;
    let j4 = select(lane, wid.y, LANES_ON_ROWS) * 4u;
    let r0 = select(wid.y, lane, LANES_ON_ROWS) * 4u;
    if (j4 >= tp.cols4 || r0 >= tp.rows) { return; }
    let k0 = wid.z * tp.k_chunk;
    let k1 = min(k0 + tp.k_chunk, tp.inner);
    let k4 = k0 + ((k1 - min(k0, k1)) & ~3u);
    let jc0 = min(j4 + 0u, tp.cols4 - 1u);
    let jc1 = min(j4 + 1u, tp.cols4 - 1u);
    let jc2 = min(j4 + 2u, tp.cols4 - 1u);
    let jc3 = min(j4 + 3u, tp.cols4 - 1u);
    let ar0 = min(r0 + 0u, tp.rows - 1u) * tp.lda;
    let ar1 = min(r0 + 1u, tp.rows - 1u) * tp.lda;
    let ar2 = min(r0 + 2u, tp.rows - 1u) * tp.lda;
    let ar3 = min(r0 + 3u, tp.rows - 1u) * tp.lda;
    var c00 = vec4<f32>(0.0);
    var c01 = vec4<f32>(0.0);
    var c02 = vec4<f32>(0.0);
    var c03 = vec4<f32>(0.0);
    var c10 = vec4<f32>(0.0);
    var c11 = vec4<f32>(0.0);
    var c12 = vec4<f32>(0.0);
    var c13 = vec4<f32>(0.0);
    var c20 = vec4<f32>(0.0);
    var c21 = vec4<f32>(0.0);
    var c22 = vec4<f32>(0.0);
    var c23 = vec4<f32>(0.0);
    var c30 = vec4<f32>(0.0);
    var c31 = vec4<f32>(0.0);
    var c32 = vec4<f32>(0.0);
    var c33 = vec4<f32>(0.0);
    for (var k = k0; k < k4; k += 4u) {
        let a0 = ta[(ar0 + k) >> 2u];
        let a1 = ta[(ar1 + k) >> 2u];
        let a2 = ta[(ar2 + k) >> 2u];
        let a3 = ta[(ar3 + k) >> 2u];
        let bo0 = (k + 0u) * tp.ldb4;
        let b00 = tb[bo0 + jc0];
        let b01 = tb[bo0 + jc1];
        let b02 = tb[bo0 + jc2];
        let b03 = tb[bo0 + jc3];
        let bo1 = (k + 1u) * tp.ldb4;
        let b10 = tb[bo1 + jc0];
        let b11 = tb[bo1 + jc1];
        let b12 = tb[bo1 + jc2];
        let b13 = tb[bo1 + jc3];
        let bo2 = (k + 2u) * tp.ldb4;
        let b20 = tb[bo2 + jc0];
        let b21 = tb[bo2 + jc1];
        let b22 = tb[bo2 + jc2];
        let b23 = tb[bo2 + jc3];
        let bo3 = (k + 3u) * tp.ldb4;
        let b30 = tb[bo3 + jc0];
        let b31 = tb[bo3 + jc1];
        let b32 = tb[bo3 + jc2];
        let b33 = tb[bo3 + jc3];
        c00 = fma(vec4<f32>(a0.x), b00, c00);
        c01 = fma(vec4<f32>(a0.x), b01, c01);
        c02 = fma(vec4<f32>(a0.x), b02, c02);
        c03 = fma(vec4<f32>(a0.x), b03, c03);
        c10 = fma(vec4<f32>(a1.x), b00, c10);
        c11 = fma(vec4<f32>(a1.x), b01, c11);
        c12 = fma(vec4<f32>(a1.x), b02, c12);
        c13 = fma(vec4<f32>(a1.x), b03, c13);
        c20 = fma(vec4<f32>(a2.x), b00, c20);
        c21 = fma(vec4<f32>(a2.x), b01, c21);
        c22 = fma(vec4<f32>(a2.x), b02, c22);
        c23 = fma(vec4<f32>(a2.x), b03, c23);
        c30 = fma(vec4<f32>(a3.x), b00, c30);
        c31 = fma(vec4<f32>(a3.x), b01, c31);
        c32 = fma(vec4<f32>(a3.x), b02, c32);
        c33 = fma(vec4<f32>(a3.x), b03, c33);
        c00 = fma(vec4<f32>(a0.y), b10, c00);
        c01 = fma(vec4<f32>(a0.y), b11, c01);
        c02 = fma(vec4<f32>(a0.y), b12, c02);
        c03 = fma(vec4<f32>(a0.y), b13, c03);
        c10 = fma(vec4<f32>(a1.y), b10, c10);
        c11 = fma(vec4<f32>(a1.y), b11, c11);
        c12 = fma(vec4<f32>(a1.y), b12, c12);
        c13 = fma(vec4<f32>(a1.y), b13, c13);
        c20 = fma(vec4<f32>(a2.y), b10, c20);
        c21 = fma(vec4<f32>(a2.y), b11, c21);
        c22 = fma(vec4<f32>(a2.y), b12, c22);
        c23 = fma(vec4<f32>(a2.y), b13, c23);
        c30 = fma(vec4<f32>(a3.y), b10, c30);
        c31 = fma(vec4<f32>(a3.y), b11, c31);
        c32 = fma(vec4<f32>(a3.y), b12, c32);
        c33 = fma(vec4<f32>(a3.y), b13, c33);
        c00 = fma(vec4<f32>(a0.z), b20, c00);
        c01 = fma(vec4<f32>(a0.z), b21, c01);
        c02 = fma(vec4<f32>(a0.z), b22, c02);
        c03 = fma(vec4<f32>(a0.z), b23, c03);
        c10 = fma(vec4<f32>(a1.z), b20, c10);
        c11 = fma(vec4<f32>(a1.z), b21, c11);
        c12 = fma(vec4<f32>(a1.z), b22, c12);
        c13 = fma(vec4<f32>(a1.z), b23, c13);
        c20 = fma(vec4<f32>(a2.z), b20, c20);
        c21 = fma(vec4<f32>(a2.z), b21, c21);
        c22 = fma(vec4<f32>(a2.z), b22, c22);
        c23 = fma(vec4<f32>(a2.z), b23, c23);
        c30 = fma(vec4<f32>(a3.z), b20, c30);
        c31 = fma(vec4<f32>(a3.z), b21, c31);
        c32 = fma(vec4<f32>(a3.z), b22, c32);
        c33 = fma(vec4<f32>(a3.z), b23, c33);
        c00 = fma(vec4<f32>(a0.w), b30, c00);
        c01 = fma(vec4<f32>(a0.w), b31, c01);
        c02 = fma(vec4<f32>(a0.w), b32, c02);
        c03 = fma(vec4<f32>(a0.w), b33, c03);
        c10 = fma(vec4<f32>(a1.w), b30, c10);
        c11 = fma(vec4<f32>(a1.w), b31, c11);
        c12 = fma(vec4<f32>(a1.w), b32, c12);
        c13 = fma(vec4<f32>(a1.w), b33, c13);
        c20 = fma(vec4<f32>(a2.w), b30, c20);
        c21 = fma(vec4<f32>(a2.w), b31, c21);
        c22 = fma(vec4<f32>(a2.w), b32, c22);
        c23 = fma(vec4<f32>(a2.w), b33, c23);
        c30 = fma(vec4<f32>(a3.w), b30, c30);
        c31 = fma(vec4<f32>(a3.w), b31, c31);
        c32 = fma(vec4<f32>(a3.w), b32, c32);
        c33 = fma(vec4<f32>(a3.w), b33, c33);
    }
    for (var k = k4; k < k1; k += 1u) {
        let bo = k * tp.ldb4;
        let b0 = tb[bo + jc0];
        let b1 = tb[bo + jc1];
        let b2 = tb[bo + jc2];
        let b3 = tb[bo + jc3];
        let a0 = ta[(ar0 + k) >> 2u][(ar0 + k) & 3u];
        c00 = fma(vec4<f32>(a0), b0, c00);
        c01 = fma(vec4<f32>(a0), b1, c01);
        c02 = fma(vec4<f32>(a0), b2, c02);
        c03 = fma(vec4<f32>(a0), b3, c03);
        let a1 = ta[(ar1 + k) >> 2u][(ar1 + k) & 3u];
        c10 = fma(vec4<f32>(a1), b0, c10);
        c11 = fma(vec4<f32>(a1), b1, c11);
        c12 = fma(vec4<f32>(a1), b2, c12);
        c13 = fma(vec4<f32>(a1), b3, c13);
        let a2 = ta[(ar2 + k) >> 2u][(ar2 + k) & 3u];
        c20 = fma(vec4<f32>(a2), b0, c20);
        c21 = fma(vec4<f32>(a2), b1, c21);
        c22 = fma(vec4<f32>(a2), b2, c22);
        c23 = fma(vec4<f32>(a2), b3, c23);
        let a3 = ta[(ar3 + k) >> 2u][(ar3 + k) & 3u];
        c30 = fma(vec4<f32>(a3), b0, c30);
        c31 = fma(vec4<f32>(a3), b1, c31);
        c32 = fma(vec4<f32>(a3), b2, c32);
        c33 = fma(vec4<f32>(a3), b3, c33);
    }
    let plane = wid.z * tp.rows;
    if (r0 + 0u < tp.rows) {
        let o = (plane + r0 + 0u) * tp.cols4 + j4;
        tc[o] = c00;
        if (j4 + 1u < tp.cols4) { tc[o + 1u] = c01; }
        if (j4 + 2u < tp.cols4) { tc[o + 2u] = c02; }
        if (j4 + 3u < tp.cols4) { tc[o + 3u] = c03; }
    }
    if (r0 + 1u < tp.rows) {
        let o = (plane + r0 + 1u) * tp.cols4 + j4;
        tc[o] = c10;
        if (j4 + 1u < tp.cols4) { tc[o + 1u] = c11; }
        if (j4 + 2u < tp.cols4) { tc[o + 2u] = c12; }
        if (j4 + 3u < tp.cols4) { tc[o + 3u] = c13; }
    }
    if (r0 + 2u < tp.rows) {
        let o = (plane + r0 + 2u) * tp.cols4 + j4;
        tc[o] = c20;
        if (j4 + 1u < tp.cols4) { tc[o + 1u] = c21; }
        if (j4 + 2u < tp.cols4) { tc[o + 2u] = c22; }
        if (j4 + 3u < tp.cols4) { tc[o + 3u] = c23; }
    }
    if (r0 + 3u < tp.rows) {
        let o = (plane + r0 + 3u) * tp.cols4 + j4;
        tc[o] = c30;
        if (j4 + 1u < tp.cols4) { tc[o + 1u] = c31; }
        if (j4 + 2u < tp.cols4) { tc[o + 2u] = c32; }
        if (j4 + 3u < tp.cols4) { tc[o + 3u] = c33; }
    }
}
// Interleaved split-K, 1 rows x 16 columns per invocation: the
// invocations of a workgroup share one output block and split the inner
// dimension by vec4 groups (k = 4*s, 4*(s + S), ..; S = splits), so that
// neighbouring invocations read neighbouring addresses. Plane s of the
// partials holds split s; split 0 also takes the scalar tail.
@compute @workgroup_size(WG, 1, 1)
fn mm_ktile_r1c4(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let s = wid.x * WG + lid.x;
    let splits = nwg.x * WG;
    let j4 = wid.z * 4u;
    let r0 = wid.y * 1u;
    if (j4 >= tp.cols4 || r0 >= tp.rows) { return; }
    let k4 = tp.inner & ~3u;
    let jc0 = min(j4 + 0u, tp.cols4 - 1u);
    let jc1 = min(j4 + 1u, tp.cols4 - 1u);
    let jc2 = min(j4 + 2u, tp.cols4 - 1u);
    let jc3 = min(j4 + 3u, tp.cols4 - 1u);
    let ar0 = min(r0 + 0u, tp.rows - 1u) * tp.lda;
    var c00 = vec4<f32>(0.0);
    var c01 = vec4<f32>(0.0);
    var c02 = vec4<f32>(0.0);
    var c03 = vec4<f32>(0.0);
    for (var k = 4u * s; k < k4; k += 4u * splits) {
        let a0 = ta[(ar0 + k) >> 2u];
        let bo0 = (k + 0u) * tp.ldb4;
        let b00 = tb[bo0 + jc0];
        let b01 = tb[bo0 + jc1];
        let b02 = tb[bo0 + jc2];
        let b03 = tb[bo0 + jc3];
        let bo1 = (k + 1u) * tp.ldb4;
        let b10 = tb[bo1 + jc0];
        let b11 = tb[bo1 + jc1];
        let b12 = tb[bo1 + jc2];
        let b13 = tb[bo1 + jc3];
        let bo2 = (k + 2u) * tp.ldb4;
        let b20 = tb[bo2 + jc0];
        let b21 = tb[bo2 + jc1];
        let b22 = tb[bo2 + jc2];
        let b23 = tb[bo2 + jc3];
        let bo3 = (k + 3u) * tp.ldb4;
        let b30 = tb[bo3 + jc0];
        let b31 = tb[bo3 + jc1];
        let b32 = tb[bo3 + jc2];
        let b33 = tb[bo3 + jc3];
        c00 = fma(vec4<f32>(a0.x), b00, c00);
        c01 = fma(vec4<f32>(a0.x), b01, c01);
        c02 = fma(vec4<f32>(a0.x), b02, c02);
        c03 = fma(vec4<f32>(a0.x), b03, c03);
        c00 = fma(vec4<f32>(a0.y), b10, c00);
        c01 = fma(vec4<f32>(a0.y), b11, c01);
        c02 = fma(vec4<f32>(a0.y), b12, c02);
        c03 = fma(vec4<f32>(a0.y), b13, c03);
        c00 = fma(vec4<f32>(a0.z), b20, c00);
        c01 = fma(vec4<f32>(a0.z), b21, c01);
        c02 = fma(vec4<f32>(a0.z), b22, c02);
        c03 = fma(vec4<f32>(a0.z), b23, c03);
        c00 = fma(vec4<f32>(a0.w), b30, c00);
        c01 = fma(vec4<f32>(a0.w), b31, c01);
        c02 = fma(vec4<f32>(a0.w), b32, c02);
        c03 = fma(vec4<f32>(a0.w), b33, c03);
    }
    if (s == 0u) {
        for (var k = k4; k < tp.inner; k += 1u) {
            let bo = k * tp.ldb4;
            let b0 = tb[bo + jc0];
            let b1 = tb[bo + jc1];
            let b2 = tb[bo + jc2];
            let b3 = tb[bo + jc3];
            let a0 = ta[(ar0 + k) >> 2u][(ar0 + k) & 3u];
            c00 = fma(vec4<f32>(a0), b0, c00);
            c01 = fma(vec4<f32>(a0), b1, c01);
            c02 = fma(vec4<f32>(a0), b2, c02);
            c03 = fma(vec4<f32>(a0), b3, c03);
        }
    }
    let plane = s * tp.rows;
    if (r0 + 0u < tp.rows) {
        let o = (plane + r0 + 0u) * tp.cols4 + j4;
        tc[o] = c00;
        if (j4 + 1u < tp.cols4) { tc[o + 1u] = c01; }
        if (j4 + 2u < tp.cols4) { tc[o + 2u] = c02; }
        if (j4 + 3u < tp.cols4) { tc[o + 3u] = c03; }
    }
}
// Interleaved split-K, 2 rows x 16 columns per invocation: the
// invocations of a workgroup share one output block and split the inner
// dimension by vec4 groups (k = 4*s, 4*(s + S), ..; S = splits), so that
// neighbouring invocations read neighbouring addresses. Plane s of the
// partials holds split s; split 0 also takes the scalar tail.
@compute @workgroup_size(WG, 1, 1)
fn mm_ktile_r2c4(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let s = wid.x * WG + lid.x;
    let splits = nwg.x * WG;
    let j4 = wid.z * 4u;
    let r0 = wid.y * 2u;
    if (j4 >= tp.cols4 || r0 >= tp.rows) { return; }
    let k4 = tp.inner & ~3u;
    let jc0 = min(j4 + 0u, tp.cols4 - 1u);
    let jc1 = min(j4 + 1u, tp.cols4 - 1u);
    let jc2 = min(j4 + 2u, tp.cols4 - 1u);
    let jc3 = min(j4 + 3u, tp.cols4 - 1u);
    let ar0 = min(r0 + 0u, tp.rows - 1u) * tp.lda;
    let ar1 = min(r0 + 1u, tp.rows - 1u) * tp.lda;
    var c00 = vec4<f32>(0.0);
    var c01 = vec4<f32>(0.0);
    var c02 = vec4<f32>(0.0);
    var c03 = vec4<f32>(0.0);
    var c10 = vec4<f32>(0.0);
    var c11 = vec4<f32>(0.0);
    var c12 = vec4<f32>(0.0);
    var c13 = vec4<f32>(0.0);
    for (var k = 4u * s; k < k4; k += 4u * splits) {
        let a0 = ta[(ar0 + k) >> 2u];
        let a1 = ta[(ar1 + k) >> 2u];
        let bo0 = (k + 0u) * tp.ldb4;
        let b00 = tb[bo0 + jc0];
        let b01 = tb[bo0 + jc1];
        let b02 = tb[bo0 + jc2];
        let b03 = tb[bo0 + jc3];
        let bo1 = (k + 1u) * tp.ldb4;
        let b10 = tb[bo1 + jc0];
        let b11 = tb[bo1 + jc1];
        let b12 = tb[bo1 + jc2];
        let b13 = tb[bo1 + jc3];
        let bo2 = (k + 2u) * tp.ldb4;
        let b20 = tb[bo2 + jc0];
        let b21 = tb[bo2 + jc1];
        let b22 = tb[bo2 + jc2];
        let b23 = tb[bo2 + jc3];
        let bo3 = (k + 3u) * tp.ldb4;
        let b30 = tb[bo3 + jc0];
        let b31 = tb[bo3 + jc1];
        let b32 = tb[bo3 + jc2];
        let b33 = tb[bo3 + jc3];
        c00 = fma(vec4<f32>(a0.x), b00, c00);
        c01 = fma(vec4<f32>(a0.x), b01, c01);
        c02 = fma(vec4<f32>(a0.x), b02, c02);
        c03 = fma(vec4<f32>(a0.x), b03, c03);
        c10 = fma(vec4<f32>(a1.x), b00, c10);
        c11 = fma(vec4<f32>(a1.x), b01, c11);
        c12 = fma(vec4<f32>(a1.x), b02, c12);
        c13 = fma(vec4<f32>(a1.x), b03, c13);
        c00 = fma(vec4<f32>(a0.y), b10, c00);
        c01 = fma(vec4<f32>(a0.y), b11, c01);
        c02 = fma(vec4<f32>(a0.y), b12, c02);
        c03 = fma(vec4<f32>(a0.y), b13, c03);
        c10 = fma(vec4<f32>(a1.y), b10, c10);
        c11 = fma(vec4<f32>(a1.y), b11, c11);
        c12 = fma(vec4<f32>(a1.y), b12, c12);
        c13 = fma(vec4<f32>(a1.y), b13, c13);
        c00 = fma(vec4<f32>(a0.z), b20, c00);
        c01 = fma(vec4<f32>(a0.z), b21, c01);
        c02 = fma(vec4<f32>(a0.z), b22, c02);
        c03 = fma(vec4<f32>(a0.z), b23, c03);
        c10 = fma(vec4<f32>(a1.z), b20, c10);
        c11 = fma(vec4<f32>(a1.z), b21, c11);
        c12 = fma(vec4<f32>(a1.z), b22, c12);
        c13 = fma(vec4<f32>(a1.z), b23, c13);
        c00 = fma(vec4<f32>(a0.w), b30, c00);
        c01 = fma(vec4<f32>(a0.w), b31, c01);
        c02 = fma(vec4<f32>(a0.w), b32, c02);
        c03 = fma(vec4<f32>(a0.w), b33, c03);
        c10 = fma(vec4<f32>(a1.w), b30, c10);
        c11 = fma(vec4<f32>(a1.w), b31, c11);
        c12 = fma(vec4<f32>(a1.w), b32, c12);
        c13 = fma(vec4<f32>(a1.w), b33, c13);
    }
    if (s == 0u) {
        for (var k = k4; k < tp.inner; k += 1u) {
            let bo = k * tp.ldb4;
            let b0 = tb[bo + jc0];
            let b1 = tb[bo + jc1];
            let b2 = tb[bo + jc2];
            let b3 = tb[bo + jc3];
            let a0 = ta[(ar0 + k) >> 2u][(ar0 + k) & 3u];
            c00 = fma(vec4<f32>(a0), b0, c00);
            c01 = fma(vec4<f32>(a0), b1, c01);
            c02 = fma(vec4<f32>(a0), b2, c02);
            c03 = fma(vec4<f32>(a0), b3, c03);
            let a1 = ta[(ar1 + k) >> 2u][(ar1 + k) & 3u];
            c10 = fma(vec4<f32>(a1), b0, c10);
            c11 = fma(vec4<f32>(a1), b1, c11);
            c12 = fma(vec4<f32>(a1), b2, c12);
            c13 = fma(vec4<f32>(a1), b3, c13);
        }
    }
    let plane = s * tp.rows;
    if (r0 + 0u < tp.rows) {
        let o = (plane + r0 + 0u) * tp.cols4 + j4;
        tc[o] = c00;
        if (j4 + 1u < tp.cols4) { tc[o + 1u] = c01; }
        if (j4 + 2u < tp.cols4) { tc[o + 2u] = c02; }
        if (j4 + 3u < tp.cols4) { tc[o + 3u] = c03; }
    }
    if (r0 + 1u < tp.rows) {
        let o = (plane + r0 + 1u) * tp.cols4 + j4;
        tc[o] = c10;
        if (j4 + 1u < tp.cols4) { tc[o + 1u] = c11; }
        if (j4 + 2u < tp.cols4) { tc[o + 2u] = c12; }
        if (j4 + 3u < tp.cols4) { tc[o + 3u] = c13; }
    }
}
// Interleaved split-K, 4 rows x 16 columns per invocation: the
// invocations of a workgroup share one output block and split the inner
// dimension by vec4 groups (k = 4*s, 4*(s + S), ..; S = splits), so that
// neighbouring invocations read neighbouring addresses. Plane s of the
// partials holds split s; split 0 also takes the scalar tail.
@compute @workgroup_size(WG, 1, 1)
fn mm_ktile_r4c4(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let s = wid.x * WG + lid.x;
    let splits = nwg.x * WG;
    let j4 = wid.z * 4u;
    let r0 = wid.y * 4u;
    if (j4 >= tp.cols4 || r0 >= tp.rows) { return; }
    let k4 = tp.inner & ~3u;
    let jc0 = min(j4 + 0u, tp.cols4 - 1u);
    let jc1 = min(j4 + 1u, tp.cols4 - 1u);
    let jc2 = min(j4 + 2u, tp.cols4 - 1u);
    let jc3 = min(j4 + 3u, tp.cols4 - 1u);
    let ar0 = min(r0 + 0u, tp.rows - 1u) * tp.lda;
    let ar1 = min(r0 + 1u, tp.rows - 1u) * tp.lda;
    let ar2 = min(r0 + 2u, tp.rows - 1u) * tp.lda;
    let ar3 = min(r0 + 3u, tp.rows - 1u) * tp.lda;
    var c00 = vec4<f32>(0.0);
    var c01 = vec4<f32>(0.0);
    var c02 = vec4<f32>(0.0);
    var c03 = vec4<f32>(0.0);
    var c10 = vec4<f32>(0.0);
    var c11 = vec4<f32>(0.0);
    var c12 = vec4<f32>(0.0);
    var c13 = vec4<f32>(0.0);
    var c20 = vec4<f32>(0.0);
    var c21 = vec4<f32>(0.0);
    var c22 = vec4<f32>(0.0);
    var c23 = vec4<f32>(0.0);
    var c30 = vec4<f32>(0.0);
    var c31 = vec4<f32>(0.0);
    var c32 = vec4<f32>(0.0);
    var c33 = vec4<f32>(0.0);
    for (var k = 4u * s; k < k4; k += 4u * splits) {
        let a0 = ta[(ar0 + k) >> 2u];
        let a1 = ta[(ar1 + k) >> 2u];
        let a2 = ta[(ar2 + k) >> 2u];
        let a3 = ta[(ar3 + k) >> 2u];
        let bo0 = (k + 0u) * tp.ldb4;
        let b00 = tb[bo0 + jc0];
        let b01 = tb[bo0 + jc1];
        let b02 = tb[bo0 + jc2];
        let b03 = tb[bo0 + jc3];
        let bo1 = (k + 1u) * tp.ldb4;
        let b10 = tb[bo1 + jc0];
        let b11 = tb[bo1 + jc1];
        let b12 = tb[bo1 + jc2];
        let b13 = tb[bo1 + jc3];
        let bo2 = (k + 2u) * tp.ldb4;
        let b20 = tb[bo2 + jc0];
        let b21 = tb[bo2 + jc1];
        let b22 = tb[bo2 + jc2];
        let b23 = tb[bo2 + jc3];
        let bo3 = (k + 3u) * tp.ldb4;
        let b30 = tb[bo3 + jc0];
        let b31 = tb[bo3 + jc1];
        let b32 = tb[bo3 + jc2];
        let b33 = tb[bo3 + jc3];
        c00 = fma(vec4<f32>(a0.x), b00, c00);
        c01 = fma(vec4<f32>(a0.x), b01, c01);
        c02 = fma(vec4<f32>(a0.x), b02, c02);
        c03 = fma(vec4<f32>(a0.x), b03, c03);
        c10 = fma(vec4<f32>(a1.x), b00, c10);
        c11 = fma(vec4<f32>(a1.x), b01, c11);
        c12 = fma(vec4<f32>(a1.x), b02, c12);
        c13 = fma(vec4<f32>(a1.x), b03, c13);
        c20 = fma(vec4<f32>(a2.x), b00, c20);
        c21 = fma(vec4<f32>(a2.x), b01, c21);
        c22 = fma(vec4<f32>(a2.x), b02, c22);
        c23 = fma(vec4<f32>(a2.x), b03, c23);
        c30 = fma(vec4<f32>(a3.x), b00, c30);
        c31 = fma(vec4<f32>(a3.x), b01, c31);
        c32 = fma(vec4<f32>(a3.x), b02, c32);
        c33 = fma(vec4<f32>(a3.x), b03, c33);
        c00 = fma(vec4<f32>(a0.y), b10, c00);
        c01 = fma(vec4<f32>(a0.y), b11, c01);
        c02 = fma(vec4<f32>(a0.y), b12, c02);
        c03 = fma(vec4<f32>(a0.y), b13, c03);
        c10 = fma(vec4<f32>(a1.y), b10, c10);
        c11 = fma(vec4<f32>(a1.y), b11, c11);
        c12 = fma(vec4<f32>(a1.y), b12, c12);
        c13 = fma(vec4<f32>(a1.y), b13, c13);
        c20 = fma(vec4<f32>(a2.y), b10, c20);
        c21 = fma(vec4<f32>(a2.y), b11, c21);
        c22 = fma(vec4<f32>(a2.y), b12, c22);
        c23 = fma(vec4<f32>(a2.y), b13, c23);
        c30 = fma(vec4<f32>(a3.y), b10, c30);
        c31 = fma(vec4<f32>(a3.y), b11, c31);
        c32 = fma(vec4<f32>(a3.y), b12, c32);
        c33 = fma(vec4<f32>(a3.y), b13, c33);
        c00 = fma(vec4<f32>(a0.z), b20, c00);
        c01 = fma(vec4<f32>(a0.z), b21, c01);
        c02 = fma(vec4<f32>(a0.z), b22, c02);
        c03 = fma(vec4<f32>(a0.z), b23, c03);
        c10 = fma(vec4<f32>(a1.z), b20, c10);
        c11 = fma(vec4<f32>(a1.z), b21, c11);
        c12 = fma(vec4<f32>(a1.z), b22, c12);
        c13 = fma(vec4<f32>(a1.z), b23, c13);
        c20 = fma(vec4<f32>(a2.z), b20, c20);
        c21 = fma(vec4<f32>(a2.z), b21, c21);
        c22 = fma(vec4<f32>(a2.z), b22, c22);
        c23 = fma(vec4<f32>(a2.z), b23, c23);
        c30 = fma(vec4<f32>(a3.z), b20, c30);
        c31 = fma(vec4<f32>(a3.z), b21, c31);
        c32 = fma(vec4<f32>(a3.z), b22, c32);
        c33 = fma(vec4<f32>(a3.z), b23, c33);
        c00 = fma(vec4<f32>(a0.w), b30, c00);
        c01 = fma(vec4<f32>(a0.w), b31, c01);
        c02 = fma(vec4<f32>(a0.w), b32, c02);
        c03 = fma(vec4<f32>(a0.w), b33, c03);
        c10 = fma(vec4<f32>(a1.w), b30, c10);
        c11 = fma(vec4<f32>(a1.w), b31, c11);
        c12 = fma(vec4<f32>(a1.w), b32, c12);
        c13 = fma(vec4<f32>(a1.w), b33, c13);
        c20 = fma(vec4<f32>(a2.w), b30, c20);
        c21 = fma(vec4<f32>(a2.w), b31, c21);
        c22 = fma(vec4<f32>(a2.w), b32, c22);
        c23 = fma(vec4<f32>(a2.w), b33, c23);
        c30 = fma(vec4<f32>(a3.w), b30, c30);
        c31 = fma(vec4<f32>(a3.w), b31, c31);
        c32 = fma(vec4<f32>(a3.w), b32, c32);
        c33 = fma(vec4<f32>(a3.w), b33, c33);
    }
    if (s == 0u) {
        for (var k = k4; k < tp.inner; k += 1u) {
            let bo = k * tp.ldb4;
            let b0 = tb[bo + jc0];
            let b1 = tb[bo + jc1];
            let b2 = tb[bo + jc2];
            let b3 = tb[bo + jc3];
            let a0 = ta[(ar0 + k) >> 2u][(ar0 + k) & 3u];
            c00 = fma(vec4<f32>(a0), b0, c00);
            c01 = fma(vec4<f32>(a0), b1, c01);
            c02 = fma(vec4<f32>(a0), b2, c02);
            c03 = fma(vec4<f32>(a0), b3, c03);
            let a1 = ta[(ar1 + k) >> 2u][(ar1 + k) & 3u];
            c10 = fma(vec4<f32>(a1), b0, c10);
            c11 = fma(vec4<f32>(a1), b1, c11);
            c12 = fma(vec4<f32>(a1), b2, c12);
            c13 = fma(vec4<f32>(a1), b3, c13);
            let a2 = ta[(ar2 + k) >> 2u][(ar2 + k) & 3u];
            c20 = fma(vec4<f32>(a2), b0, c20);
            c21 = fma(vec4<f32>(a2), b1, c21);
            c22 = fma(vec4<f32>(a2), b2, c22);
            c23 = fma(vec4<f32>(a2), b3, c23);
            let a3 = ta[(ar3 + k) >> 2u][(ar3 + k) & 3u];
            c30 = fma(vec4<f32>(a3), b0, c30);
            c31 = fma(vec4<f32>(a3), b1, c31);
            c32 = fma(vec4<f32>(a3), b2, c32);
            c33 = fma(vec4<f32>(a3), b3, c33);
        }
    }
    let plane = s * tp.rows;
    if (r0 + 0u < tp.rows) {
        let o = (plane + r0 + 0u) * tp.cols4 + j4;
        tc[o] = c00;
        if (j4 + 1u < tp.cols4) { tc[o + 1u] = c01; }
        if (j4 + 2u < tp.cols4) { tc[o + 2u] = c02; }
        if (j4 + 3u < tp.cols4) { tc[o + 3u] = c03; }
    }
    if (r0 + 1u < tp.rows) {
        let o = (plane + r0 + 1u) * tp.cols4 + j4;
        tc[o] = c10;
        if (j4 + 1u < tp.cols4) { tc[o + 1u] = c11; }
        if (j4 + 2u < tp.cols4) { tc[o + 2u] = c12; }
        if (j4 + 3u < tp.cols4) { tc[o + 3u] = c13; }
    }
    if (r0 + 2u < tp.rows) {
        let o = (plane + r0 + 2u) * tp.cols4 + j4;
        tc[o] = c20;
        if (j4 + 1u < tp.cols4) { tc[o + 1u] = c21; }
        if (j4 + 2u < tp.cols4) { tc[o + 2u] = c22; }
        if (j4 + 3u < tp.cols4) { tc[o + 3u] = c23; }
    }
    if (r0 + 3u < tp.rows) {
        let o = (plane + r0 + 3u) * tp.cols4 + j4;
        tc[o] = c30;
        if (j4 + 1u < tp.cols4) { tc[o + 1u] = c31; }
        if (j4 + 2u < tp.cols4) { tc[o + 2u] = c32; }
        if (j4 + 3u < tp.cols4) { tc[o + 3u] = c33; }
    }
}
// Interleaved split-K, 4 rows x 8 columns per invocation: the
// invocations of a workgroup share one output block and split the inner
// dimension by vec4 groups (k = 4*s, 4*(s + S), ..; S = splits), so that
// neighbouring invocations read neighbouring addresses. Plane s of the
// partials holds split s; split 0 also takes the scalar tail.
@compute @workgroup_size(WG, 1, 1)
fn mm_ktile_r4c2(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let s = wid.x * WG + lid.x;
    let splits = nwg.x * WG;
    let j4 = wid.z * 2u;
    let r0 = wid.y * 4u;
    if (j4 >= tp.cols4 || r0 >= tp.rows) { return; }
    let k4 = tp.inner & ~3u;
    let jc0 = min(j4 + 0u, tp.cols4 - 1u);
    let jc1 = min(j4 + 1u, tp.cols4 - 1u);
    let ar0 = min(r0 + 0u, tp.rows - 1u) * tp.lda;
    let ar1 = min(r0 + 1u, tp.rows - 1u) * tp.lda;
    let ar2 = min(r0 + 2u, tp.rows - 1u) * tp.lda;
    let ar3 = min(r0 + 3u, tp.rows - 1u) * tp.lda;
    var c00 = vec4<f32>(0.0);
    var c01 = vec4<f32>(0.0);
    var c10 = vec4<f32>(0.0);
    var c11 = vec4<f32>(0.0);
    var c20 = vec4<f32>(0.0);
    var c21 = vec4<f32>(0.0);
    var c30 = vec4<f32>(0.0);
    var c31 = vec4<f32>(0.0);
    for (var k = 4u * s; k < k4; k += 4u * splits) {
        let a0 = ta[(ar0 + k) >> 2u];
        let a1 = ta[(ar1 + k) >> 2u];
        let a2 = ta[(ar2 + k) >> 2u];
        let a3 = ta[(ar3 + k) >> 2u];
        let bo0 = (k + 0u) * tp.ldb4;
        let b00 = tb[bo0 + jc0];
        let b01 = tb[bo0 + jc1];
        let bo1 = (k + 1u) * tp.ldb4;
        let b10 = tb[bo1 + jc0];
        let b11 = tb[bo1 + jc1];
        let bo2 = (k + 2u) * tp.ldb4;
        let b20 = tb[bo2 + jc0];
        let b21 = tb[bo2 + jc1];
        let bo3 = (k + 3u) * tp.ldb4;
        let b30 = tb[bo3 + jc0];
        let b31 = tb[bo3 + jc1];
        c00 = fma(vec4<f32>(a0.x), b00, c00);
        c01 = fma(vec4<f32>(a0.x), b01, c01);
        c10 = fma(vec4<f32>(a1.x), b00, c10);
        c11 = fma(vec4<f32>(a1.x), b01, c11);
        c20 = fma(vec4<f32>(a2.x), b00, c20);
        c21 = fma(vec4<f32>(a2.x), b01, c21);
        c30 = fma(vec4<f32>(a3.x), b00, c30);
        c31 = fma(vec4<f32>(a3.x), b01, c31);
        c00 = fma(vec4<f32>(a0.y), b10, c00);
        c01 = fma(vec4<f32>(a0.y), b11, c01);
        c10 = fma(vec4<f32>(a1.y), b10, c10);
        c11 = fma(vec4<f32>(a1.y), b11, c11);
        c20 = fma(vec4<f32>(a2.y), b10, c20);
        c21 = fma(vec4<f32>(a2.y), b11, c21);
        c30 = fma(vec4<f32>(a3.y), b10, c30);
        c31 = fma(vec4<f32>(a3.y), b11, c31);
        c00 = fma(vec4<f32>(a0.z), b20, c00);
        c01 = fma(vec4<f32>(a0.z), b21, c01);
        c10 = fma(vec4<f32>(a1.z), b20, c10);
        c11 = fma(vec4<f32>(a1.z), b21, c11);
        c20 = fma(vec4<f32>(a2.z), b20, c20);
        c21 = fma(vec4<f32>(a2.z), b21, c21);
        c30 = fma(vec4<f32>(a3.z), b20, c30);
        c31 = fma(vec4<f32>(a3.z), b21, c31);
        c00 = fma(vec4<f32>(a0.w), b30, c00);
        c01 = fma(vec4<f32>(a0.w), b31, c01);
        c10 = fma(vec4<f32>(a1.w), b30, c10);
        c11 = fma(vec4<f32>(a1.w), b31, c11);
        c20 = fma(vec4<f32>(a2.w), b30, c20);
        c21 = fma(vec4<f32>(a2.w), b31, c21);
        c30 = fma(vec4<f32>(a3.w), b30, c30);
        c31 = fma(vec4<f32>(a3.w), b31, c31);
    }
    if (s == 0u) {
        for (var k = k4; k < tp.inner; k += 1u) {
            let bo = k * tp.ldb4;
            let b0 = tb[bo + jc0];
            let b1 = tb[bo + jc1];
            let a0 = ta[(ar0 + k) >> 2u][(ar0 + k) & 3u];
            c00 = fma(vec4<f32>(a0), b0, c00);
            c01 = fma(vec4<f32>(a0), b1, c01);
            let a1 = ta[(ar1 + k) >> 2u][(ar1 + k) & 3u];
            c10 = fma(vec4<f32>(a1), b0, c10);
            c11 = fma(vec4<f32>(a1), b1, c11);
            let a2 = ta[(ar2 + k) >> 2u][(ar2 + k) & 3u];
            c20 = fma(vec4<f32>(a2), b0, c20);
            c21 = fma(vec4<f32>(a2), b1, c21);
            let a3 = ta[(ar3 + k) >> 2u][(ar3 + k) & 3u];
            c30 = fma(vec4<f32>(a3), b0, c30);
            c31 = fma(vec4<f32>(a3), b1, c31);
        }
    }
    let plane = s * tp.rows;
    if (r0 + 0u < tp.rows) {
        let o = (plane + r0 + 0u) * tp.cols4 + j4;
        tc[o] = c00;
        if (j4 + 1u < tp.cols4) { tc[o + 1u] = c01; }
    }
    if (r0 + 1u < tp.rows) {
        let o = (plane + r0 + 1u) * tp.cols4 + j4;
        tc[o] = c10;
        if (j4 + 1u < tp.cols4) { tc[o + 1u] = c11; }
    }
    if (r0 + 2u < tp.rows) {
        let o = (plane + r0 + 2u) * tp.cols4 + j4;
        tc[o] = c20;
        if (j4 + 1u < tp.cols4) { tc[o + 1u] = c21; }
    }
    if (r0 + 3u < tp.rows) {
        let o = (plane + r0 + 3u) * tp.cols4 + j4;
        tc[o] = c30;
        if (j4 + 1u < tp.cols4) { tc[o + 1u] = c31; }
    }
}
// Interleaved split-K, 8 rows x 4 columns per invocation: the
// invocations of a workgroup share one output block and split the inner
// dimension by vec4 groups (k = 4*s, 4*(s + S), ..; S = splits), so that
// neighbouring invocations read neighbouring addresses. Plane s of the
// partials holds split s; split 0 also takes the scalar tail.
@compute @workgroup_size(WG, 1, 1)
fn mm_ktile_r8c1(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let s = wid.x * WG + lid.x;
    let splits = nwg.x * WG;
    let j4 = wid.z * 1u;
    let r0 = wid.y * 8u;
    if (j4 >= tp.cols4 || r0 >= tp.rows) { return; }
    let k4 = tp.inner & ~3u;
    let jc0 = min(j4 + 0u, tp.cols4 - 1u);
    let ar0 = min(r0 + 0u, tp.rows - 1u) * tp.lda;
    let ar1 = min(r0 + 1u, tp.rows - 1u) * tp.lda;
    let ar2 = min(r0 + 2u, tp.rows - 1u) * tp.lda;
    let ar3 = min(r0 + 3u, tp.rows - 1u) * tp.lda;
    let ar4 = min(r0 + 4u, tp.rows - 1u) * tp.lda;
    let ar5 = min(r0 + 5u, tp.rows - 1u) * tp.lda;
    let ar6 = min(r0 + 6u, tp.rows - 1u) * tp.lda;
    let ar7 = min(r0 + 7u, tp.rows - 1u) * tp.lda;
    var c00 = vec4<f32>(0.0);
    var c10 = vec4<f32>(0.0);
    var c20 = vec4<f32>(0.0);
    var c30 = vec4<f32>(0.0);
    var c40 = vec4<f32>(0.0);
    var c50 = vec4<f32>(0.0);
    var c60 = vec4<f32>(0.0);
    var c70 = vec4<f32>(0.0);
    for (var k = 4u * s; k < k4; k += 4u * splits) {
        let a0 = ta[(ar0 + k) >> 2u];
        let a1 = ta[(ar1 + k) >> 2u];
        let a2 = ta[(ar2 + k) >> 2u];
        let a3 = ta[(ar3 + k) >> 2u];
        let a4 = ta[(ar4 + k) >> 2u];
        let a5 = ta[(ar5 + k) >> 2u];
        let a6 = ta[(ar6 + k) >> 2u];
        let a7 = ta[(ar7 + k) >> 2u];
        let bo0 = (k + 0u) * tp.ldb4;
        let b00 = tb[bo0 + jc0];
        let bo1 = (k + 1u) * tp.ldb4;
        let b10 = tb[bo1 + jc0];
        let bo2 = (k + 2u) * tp.ldb4;
        let b20 = tb[bo2 + jc0];
        let bo3 = (k + 3u) * tp.ldb4;
        let b30 = tb[bo3 + jc0];
        c00 = fma(vec4<f32>(a0.x), b00, c00);
        c10 = fma(vec4<f32>(a1.x), b00, c10);
        c20 = fma(vec4<f32>(a2.x), b00, c20);
        c30 = fma(vec4<f32>(a3.x), b00, c30);
        c40 = fma(vec4<f32>(a4.x), b00, c40);
        c50 = fma(vec4<f32>(a5.x), b00, c50);
        c60 = fma(vec4<f32>(a6.x), b00, c60);
        c70 = fma(vec4<f32>(a7.x), b00, c70);
        c00 = fma(vec4<f32>(a0.y), b10, c00);
        c10 = fma(vec4<f32>(a1.y), b10, c10);
        c20 = fma(vec4<f32>(a2.y), b10, c20);
        c30 = fma(vec4<f32>(a3.y), b10, c30);
        c40 = fma(vec4<f32>(a4.y), b10, c40);
        c50 = fma(vec4<f32>(a5.y), b10, c50);
        c60 = fma(vec4<f32>(a6.y), b10, c60);
        c70 = fma(vec4<f32>(a7.y), b10, c70);
        c00 = fma(vec4<f32>(a0.z), b20, c00);
        c10 = fma(vec4<f32>(a1.z), b20, c10);
        c20 = fma(vec4<f32>(a2.z), b20, c20);
        c30 = fma(vec4<f32>(a3.z), b20, c30);
        c40 = fma(vec4<f32>(a4.z), b20, c40);
        c50 = fma(vec4<f32>(a5.z), b20, c50);
        c60 = fma(vec4<f32>(a6.z), b20, c60);
        c70 = fma(vec4<f32>(a7.z), b20, c70);
        c00 = fma(vec4<f32>(a0.w), b30, c00);
        c10 = fma(vec4<f32>(a1.w), b30, c10);
        c20 = fma(vec4<f32>(a2.w), b30, c20);
        c30 = fma(vec4<f32>(a3.w), b30, c30);
        c40 = fma(vec4<f32>(a4.w), b30, c40);
        c50 = fma(vec4<f32>(a5.w), b30, c50);
        c60 = fma(vec4<f32>(a6.w), b30, c60);
        c70 = fma(vec4<f32>(a7.w), b30, c70);
    }
    if (s == 0u) {
        for (var k = k4; k < tp.inner; k += 1u) {
            let bo = k * tp.ldb4;
            let b0 = tb[bo + jc0];
            let a0 = ta[(ar0 + k) >> 2u][(ar0 + k) & 3u];
            c00 = fma(vec4<f32>(a0), b0, c00);
            let a1 = ta[(ar1 + k) >> 2u][(ar1 + k) & 3u];
            c10 = fma(vec4<f32>(a1), b0, c10);
            let a2 = ta[(ar2 + k) >> 2u][(ar2 + k) & 3u];
            c20 = fma(vec4<f32>(a2), b0, c20);
            let a3 = ta[(ar3 + k) >> 2u][(ar3 + k) & 3u];
            c30 = fma(vec4<f32>(a3), b0, c30);
            let a4 = ta[(ar4 + k) >> 2u][(ar4 + k) & 3u];
            c40 = fma(vec4<f32>(a4), b0, c40);
            let a5 = ta[(ar5 + k) >> 2u][(ar5 + k) & 3u];
            c50 = fma(vec4<f32>(a5), b0, c50);
            let a6 = ta[(ar6 + k) >> 2u][(ar6 + k) & 3u];
            c60 = fma(vec4<f32>(a6), b0, c60);
            let a7 = ta[(ar7 + k) >> 2u][(ar7 + k) & 3u];
            c70 = fma(vec4<f32>(a7), b0, c70);
        }
    }
    let plane = s * tp.rows;
    if (r0 + 0u < tp.rows) {
        let o = (plane + r0 + 0u) * tp.cols4 + j4;
        tc[o] = c00;
    }
    if (r0 + 1u < tp.rows) {
        let o = (plane + r0 + 1u) * tp.cols4 + j4;
        tc[o] = c10;
    }
    if (r0 + 2u < tp.rows) {
        let o = (plane + r0 + 2u) * tp.cols4 + j4;
        tc[o] = c20;
    }
    if (r0 + 3u < tp.rows) {
        let o = (plane + r0 + 3u) * tp.cols4 + j4;
        tc[o] = c30;
    }
    if (r0 + 4u < tp.rows) {
        let o = (plane + r0 + 4u) * tp.cols4 + j4;
        tc[o] = c40;
    }
    if (r0 + 5u < tp.rows) {
        let o = (plane + r0 + 5u) * tp.cols4 + j4;
        tc[o] = c50;
    }
    if (r0 + 6u < tp.rows) {
        let o = (plane + r0 + 6u) * tp.cols4 + j4;
        tc[o] = c60;
    }
    if (r0 + 7u < tp.rows) {
        let o = (plane + r0 + 7u) * tp.cols4 + j4;
        tc[o] = c70;
    }
}

// Sums the split-K partial planes P[s, rows, colsp] in order s = 0, 1, ..,
// adds the bias (per row or per column) and writes
// out[i * sc0 + j * sc1] for i < rows, j < cols.
struct MmReduceParams {
    rows: u32,
    cols: u32,
    colsp: u32,
    splits: u32,
    sc0: u32,
    sc1: u32,
    has_bias: u32,
    bias_on_rows: u32,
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
        v += r_bias[select(j, i, rp.bias_on_rows != 0u)];
    }
    r_out[i * rp.sc0 + j * rp.sc1] = v;
}

// out[j, i] = x[i, j] for i < r, 0 for r <= i < rp (out is [c, rp]).
struct MmTransposeParams {
    r: u32,
    c: u32,
    rp: u32,
    _pad0: u32,
}

@group(0) @binding(0) var<uniform> xp: MmTransposeParams;
@group(0) @binding(1) var<storage, read> x_in: array<f32>;
@group(0) @binding(2) var<storage, read_write> x_out: array<f32>;

@compute @workgroup_size(WG)
fn mm_transpose(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = gid.x + gid.y * nwg.x * WG;
    if (idx >= xp.c * xp.rp) { return; }
    let j = idx / xp.rp;
    let i = idx % xp.rp;
    var v = 0.0;
    if (i < xp.r) { v = x_in[i * xp.c + j]; }
    x_out[idx] = v;
}

// General strided product, one output per invocation:
// out[i*sc0 + j*sc1] = sum_k a[i*sa0 + k*sa1] * b[k*sb0 + j*sb1] (+ bias).
struct MmGeneralParams {
    rows: u32,
    cols: u32,
    inner: u32,
    sa0: u32,
    sa1: u32,
    sb0: u32,
    sb1: u32,
    sc0: u32,
    sc1: u32,
    has_bias: u32,
    bias_on_rows: u32,
    _pad0: u32,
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
        v += g_bias[select(j, i, gp.bias_on_rows != 0u)];
    }
    g_out[i * gp.sc0 + j * gp.sc1] = v;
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

