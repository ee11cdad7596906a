// Subgroup twin of `mm_tile` in matmul.wgsl (see src/ops/matmul.rs, "Paths").
// Needs wgpu::Features::SUBGROUP and subgroups of at least 8 lanes (the
// broadcast sources are lanes 0..7 of each subgroup), and WG a multiple of 8
// (the host makes it the adapter's subgroup size, Caps::subgroup_lanes).
//
// C[rows, cols] = A[rows, inner] * B[inner, cols], A and B each stored plainly
// or transposed, exactly as for mm_tile (same parameter struct, same split-K
// partial planes, same preconditions: inner, lda, ldb multiples of 4; rows % 4
// == 0 when A_T; cols % 4 == 0 unless B_T).
//
// Layout: every invocation owns 4 consecutive rows of C and all 32 columns of
// the workgroup's column block (8 vec4 per row: 32 vec4 accumulators). The
// block of B for 4 inner indices (4 x 32 values) is the same for every lane;
// instead of every lane loading it (llvmpipe loads uniform addresses lane by
// lane), lane q < 8 of each subgroup loads the vec4 column q of it and
// `subgroupBroadcast` hands it to the others (one vector permute on
// llvmpipe). Every lane stays active through the loop (indices clamped, no
// early return): only the stores are guarded.
//
// Grid: (ceil(rows / (4 WG)), ceil(cols / 32), splits), the first two
// swapped with COLS_FIRST.

struct MmTileParams {
    rows: u32,
    cols: u32,
    inner: u32,
    lda: u32,
    ldb: u32,
    k_chunk: u32,
    has_bias: u32,
    _pad0: u32,
}

override WG: u32 = 8;
override A_T: bool = false;
override B_T: bool = false;

@group(0) @binding(0) var<uniform> tp: MmTileParams;
@group(0) @binding(1) var<storage, read> ta: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> tb: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> t_bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> tc: array<vec4<f32>>;

// Specialised by the host from the shape (src/ops/matmul.rs): FULL_ROWS when
// every row an invocation owns exists, FULL_COLS when every vec4 column it
// owns exists, BIAS when the kernel adds the bias itself (one split). With
// both FULL flags the stores below are straight-line and unmasked: llvmpipe
// masks every store under a branch lane by lane, and indexing a local array
// with a loop counter (the old store loop) becomes a gather from the stack.
override FULL_ROWS: bool = false;
override FULL_COLS: bool = false;
override BIAS: bool = false;
// mm_sg: grid x counts column blocks and y row blocks (the host's choice for
// short inner dimensions, where the order of the stores is what matters).
override COLS_FIRST: bool = false;
// Clamp every output to [0, 6] (a ReLU6 fused into the product; only with
// one split: after split-K, mm_reduce applies it).
override RELU6: bool = false;
// Multiply every output by [0 < m < 6], m the ReLU6 output at the same
// place (binding 3 holds it instead of a bias; only with one split: after
// split-K, mm_reduce applies it).
override MASK6: bool = false;

// The value stored at row r, vec4 column j4 of C: v + bias[4 j4 .. + 3]
// with BIAS (indices clamped into the row), clamped to [0, 6] with RELU6,
// and with MASK6 multiplied by [0 < m < 6] for m = t_bias[r, 4 j4 .. + 3]
// (a ReLU6's backward fused: t_bias holds the ReLU6 output, [rows, cols]).
fn finish4(v: vec4<f32>, r: u32, j4: u32) -> vec4<f32> {
    var o = v;
    let l = tp.cols - 1u;
    let j = min(j4 * 4u, l);
    if (BIAS) {
        o = v + vec4<f32>(t_bias[j], t_bias[min(j + 1u, l)], t_bias[min(j + 2u, l)], t_bias[min(j + 3u, l)]);
    }
    if (RELU6) { o = clamp(o, vec4<f32>(0.0), vec4<f32>(6.0)); }
    if (MASK6) {
        let b = min(r, tp.rows - 1u) * tp.cols;
        let m = vec4<f32>(t_bias[b + j], t_bias[b + min(j + 1u, l)], t_bias[b + min(j + 2u, l)], t_bias[b + min(j + 3u, l)]);
        o = select(vec4<f32>(0.0), o, m > vec4<f32>(0.0) & m < vec4<f32>(6.0));
    }
    return o;
}

// Row r of the workgroup's column block (vec4 columns c4 .. c4 + 7) into
// split plane `plane`: vq is vec4 column c4 + q.
fn store8(plane: u32, r: u32, c4: u32, v0: vec4<f32>, v1: vec4<f32>, v2: vec4<f32>, v3: vec4<f32>,
          v4: vec4<f32>, v5: vec4<f32>, v6: vec4<f32>, v7: vec4<f32>) {
    let cols4 = (tp.cols + 3u) >> 2u;
    if (!FULL_ROWS && r >= tp.rows) { return; }
    let o = (plane * tp.rows + r) * cols4 + c4;
    if (FULL_COLS) {
        tc[o] = finish4(v0, r, c4);
        tc[o + 1u] = finish4(v1, r, c4 + 1u);
        tc[o + 2u] = finish4(v2, r, c4 + 2u);
        tc[o + 3u] = finish4(v3, r, c4 + 3u);
        tc[o + 4u] = finish4(v4, r, c4 + 4u);
        tc[o + 5u] = finish4(v5, r, c4 + 5u);
        tc[o + 6u] = finish4(v6, r, c4 + 6u);
        tc[o + 7u] = finish4(v7, r, c4 + 7u);
    } else {
        if (c4 < cols4) { tc[o] = finish4(v0, r, c4); }
        if (c4 + 1u < cols4) { tc[o + 1u] = finish4(v1, r, c4 + 1u); }
        if (c4 + 2u < cols4) { tc[o + 2u] = finish4(v2, r, c4 + 2u); }
        if (c4 + 3u < cols4) { tc[o + 3u] = finish4(v3, r, c4 + 3u); }
        if (c4 + 4u < cols4) { tc[o + 4u] = finish4(v4, r, c4 + 4u); }
        if (c4 + 5u < cols4) { tc[o + 5u] = finish4(v5, r, c4 + 5u); }
        if (c4 + 6u < cols4) { tc[o + 6u] = finish4(v6, r, c4 + 6u); }
        if (c4 + 7u < cols4) { tc[o + 7u] = finish4(v7, r, c4 + 7u); }
    }
}

@compute @workgroup_size(WG, 1, 1)
fn mm_sg(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32,
         @builtin(subgroup_invocation_id) sl: u32) {
    let rbk = select(wid.x, wid.y, COLS_FIRST);
    let cbk = select(wid.y, wid.x, COLS_FIRST);
    let r0 = (rbk * WG + lid) * 4u;
    let c4 = cbk * 8u;
    // The column block this lane loads for the broadcast (lanes past 7 load a copy of 7).
    let jq = c4 + min(sl, 7u);
    let k0 = wid.z * tp.k_chunk;
    let k1 = min(k0 + tp.k_chunk, tp.inner);
    let lr = tp.rows - 1u;
    let lc = tp.cols - 1u;
    var c00 = vec4<f32>(0.0);
    var c01 = vec4<f32>(0.0);
    var c02 = vec4<f32>(0.0);
    var c03 = vec4<f32>(0.0);
    var c04 = vec4<f32>(0.0);
    var c05 = vec4<f32>(0.0);
    var c06 = vec4<f32>(0.0);
    var c07 = vec4<f32>(0.0);
    var c10 = vec4<f32>(0.0);
    var c11 = vec4<f32>(0.0);
    var c12 = vec4<f32>(0.0);
    var c13 = vec4<f32>(0.0);
    var c14 = vec4<f32>(0.0);
    var c15 = vec4<f32>(0.0);
    var c16 = vec4<f32>(0.0);
    var c17 = vec4<f32>(0.0);
    var c20 = vec4<f32>(0.0);
    var c21 = vec4<f32>(0.0);
    var c22 = vec4<f32>(0.0);
    var c23 = vec4<f32>(0.0);
    var c24 = vec4<f32>(0.0);
    var c25 = vec4<f32>(0.0);
    var c26 = vec4<f32>(0.0);
    var c27 = vec4<f32>(0.0);
    var c30 = vec4<f32>(0.0);
    var c31 = vec4<f32>(0.0);
    var c32 = vec4<f32>(0.0);
    var c33 = vec4<f32>(0.0);
    var c34 = vec4<f32>(0.0);
    var c35 = vec4<f32>(0.0);
    var c36 = vec4<f32>(0.0);
    var c37 = vec4<f32>(0.0);
    for (var k = k0; k < k1; k += 4u) {
        // a_i = A(r0 + i, k .. k + 3).
        var a0: vec4<f32>;
        var a1: vec4<f32>;
        var a2: vec4<f32>;
        var a3: vec4<f32>;
        if (A_T) {
            let o = min(r0, tp.rows - 4u) >> 2u;
            let s = tp.lda >> 2u;
            let m = transpose(mat4x4<f32>(ta[k * s + o], ta[(k + 1u) * s + o], ta[(k + 2u) * s + o], ta[(k + 3u) * s + o]));
            a0 = m[0]; a1 = m[1]; a2 = m[2]; a3 = m[3];
        } else {
            a0 = ta[(min(r0, lr) * tp.lda + k) >> 2u];
            a1 = ta[(min(r0 + 1u, lr) * tp.lda + k) >> 2u];
            a2 = ta[(min(r0 + 2u, lr) * tp.lda + k) >> 2u];
            a3 = ta[(min(r0 + 3u, lr) * tp.lda + k) >> 2u];
        }
        // bt = B(k + t, 4 jq .. 4 jq + 3) for this lane's column block.
        var bt0: vec4<f32>;
        var bt1: vec4<f32>;
        var bt2: vec4<f32>;
        var bt3: vec4<f32>;
        if (B_T) {
            let j = jq * 4u;
            let m = transpose(mat4x4<f32>(tb[(min(j, lc) * tp.ldb + k) >> 2u], tb[(min(j + 1u, lc) * tp.ldb + k) >> 2u],
                                          tb[(min(j + 2u, lc) * tp.ldb + k) >> 2u], tb[(min(j + 3u, lc) * tp.ldb + k) >> 2u]));
            bt0 = m[0]; bt1 = m[1]; bt2 = m[2]; bt3 = m[3];
        } else {
            let s = tp.ldb >> 2u;
            let o = k * s + min(jq, (tp.cols >> 2u) - 1u);
            bt0 = tb[o]; bt1 = tb[o + s]; bt2 = tb[o + 2u * s]; bt3 = tb[o + 3u * s];
        }
        // The 32 vec4 of B, column block q from lane q; c_iq += sum_t A(r0 + i, k + t) B(k + t, block q).
        let b00 = subgroupBroadcast(bt0, 0u); let b10 = subgroupBroadcast(bt1, 0u); let b20 = subgroupBroadcast(bt2, 0u); let b30 = subgroupBroadcast(bt3, 0u);
        c00 = madd(c00, a0, b00, b10, b20, b30);
        c10 = madd(c10, a1, b00, b10, b20, b30);
        c20 = madd(c20, a2, b00, b10, b20, b30);
        c30 = madd(c30, a3, b00, b10, b20, b30);
        let b01 = subgroupBroadcast(bt0, 1u); let b11 = subgroupBroadcast(bt1, 1u); let b21 = subgroupBroadcast(bt2, 1u); let b31 = subgroupBroadcast(bt3, 1u);
        c01 = madd(c01, a0, b01, b11, b21, b31);
        c11 = madd(c11, a1, b01, b11, b21, b31);
        c21 = madd(c21, a2, b01, b11, b21, b31);
        c31 = madd(c31, a3, b01, b11, b21, b31);
        let b02 = subgroupBroadcast(bt0, 2u); let b12 = subgroupBroadcast(bt1, 2u); let b22 = subgroupBroadcast(bt2, 2u); let b32 = subgroupBroadcast(bt3, 2u);
        c02 = madd(c02, a0, b02, b12, b22, b32);
        c12 = madd(c12, a1, b02, b12, b22, b32);
        c22 = madd(c22, a2, b02, b12, b22, b32);
        c32 = madd(c32, a3, b02, b12, b22, b32);
        let b03 = subgroupBroadcast(bt0, 3u); let b13 = subgroupBroadcast(bt1, 3u); let b23 = subgroupBroadcast(bt2, 3u); let b33 = subgroupBroadcast(bt3, 3u);
        c03 = madd(c03, a0, b03, b13, b23, b33);
        c13 = madd(c13, a1, b03, b13, b23, b33);
        c23 = madd(c23, a2, b03, b13, b23, b33);
        c33 = madd(c33, a3, b03, b13, b23, b33);
        let b04 = subgroupBroadcast(bt0, 4u); let b14 = subgroupBroadcast(bt1, 4u); let b24 = subgroupBroadcast(bt2, 4u); let b34 = subgroupBroadcast(bt3, 4u);
        c04 = madd(c04, a0, b04, b14, b24, b34);
        c14 = madd(c14, a1, b04, b14, b24, b34);
        c24 = madd(c24, a2, b04, b14, b24, b34);
        c34 = madd(c34, a3, b04, b14, b24, b34);
        let b05 = subgroupBroadcast(bt0, 5u); let b15 = subgroupBroadcast(bt1, 5u); let b25 = subgroupBroadcast(bt2, 5u); let b35 = subgroupBroadcast(bt3, 5u);
        c05 = madd(c05, a0, b05, b15, b25, b35);
        c15 = madd(c15, a1, b05, b15, b25, b35);
        c25 = madd(c25, a2, b05, b15, b25, b35);
        c35 = madd(c35, a3, b05, b15, b25, b35);
        let b06 = subgroupBroadcast(bt0, 6u); let b16 = subgroupBroadcast(bt1, 6u); let b26 = subgroupBroadcast(bt2, 6u); let b36 = subgroupBroadcast(bt3, 6u);
        c06 = madd(c06, a0, b06, b16, b26, b36);
        c16 = madd(c16, a1, b06, b16, b26, b36);
        c26 = madd(c26, a2, b06, b16, b26, b36);
        c36 = madd(c36, a3, b06, b16, b26, b36);
        let b07 = subgroupBroadcast(bt0, 7u); let b17 = subgroupBroadcast(bt1, 7u); let b27 = subgroupBroadcast(bt2, 7u); let b37 = subgroupBroadcast(bt3, 7u);
        c07 = madd(c07, a0, b07, b17, b27, b37);
        c17 = madd(c17, a1, b07, b17, b27, b37);
        c27 = madd(c27, a2, b07, b17, b27, b37);
        c37 = madd(c37, a3, b07, b17, b27, b37);
    }
    store8(wid.z, r0 + 0u, c4, c00, c01, c02, c03, c04, c05, c06, c07);
    store8(wid.z, r0 + 1u, c4, c10, c11, c12, c13, c14, c15, c16, c17);
    store8(wid.z, r0 + 2u, c4, c20, c21, c22, c23, c24, c25, c26, c27);
    store8(wid.z, r0 + 3u, c4, c30, c31, c32, c33, c34, c35, c36, c37);
}

// The 4 x 8 block of B per 4 inner indices that a lanes-on-columns
// invocation owns: bth = B(k + t, 4 (j4a + h) .. + 3).
struct BCols {
    b00: vec4<f32>, b01: vec4<f32>,
    b10: vec4<f32>, b11: vec4<f32>,
    b20: vec4<f32>, b21: vec4<f32>,
    b30: vec4<f32>, b31: vec4<f32>,
}

fn load_bcols(k: u32, j4a: u32) -> BCols {
    let lc = tp.cols - 1u;
    if (B_T) {
        let j = j4a * 4u;
        let lo = transpose(mat4x4<f32>(tb[(min(j + 0u, lc) * tp.ldb + k) >> 2u], tb[(min(j + 1u, lc) * tp.ldb + k) >> 2u], tb[(min(j + 2u, lc) * tp.ldb + k) >> 2u], tb[(min(j + 3u, lc) * tp.ldb + k) >> 2u]));
        let hi = transpose(mat4x4<f32>(tb[(min(j + 4u, lc) * tp.ldb + k) >> 2u], tb[(min(j + 5u, lc) * tp.ldb + k) >> 2u], tb[(min(j + 6u, lc) * tp.ldb + k) >> 2u], tb[(min(j + 7u, lc) * tp.ldb + k) >> 2u]));
        return BCols(lo[0], hi[0], lo[1], hi[1], lo[2], hi[2], lo[3], hi[3]);
    }
    let s = tp.ldb >> 2u;
    let ja = min(j4a, (tp.cols >> 2u) - 1u);
    let jb = min(j4a + 1u, (tp.cols >> 2u) - 1u);
    return BCols(tb[k * s + ja], tb[k * s + jb], tb[(k + 1u) * s + ja], tb[(k + 1u) * s + jb],
                 tb[(k + 2u) * s + ja], tb[(k + 2u) * s + jb], tb[(k + 3u) * s + ja], tb[(k + 3u) * s + jb]);
}

// c + sum_t a[t] b_t, as one fma chain in the order t = 0 .. 3.
fn madd(c: vec4<f32>, a: vec4<f32>, b0: vec4<f32>, b1: vec4<f32>, b2: vec4<f32>, b3: vec4<f32>) -> vec4<f32> {
    return fma(vec4<f32>(a.w), b3, fma(vec4<f32>(a.z), b2, fma(vec4<f32>(a.y), b1, fma(vec4<f32>(a.x), b0, c))));
}

// A lanes-on-columns invocation's accumulators for one row: its columns
// 4 j4a .. + 3 (lo) and + 4 .. + 7 (hi).
struct ColPair {
    lo: vec4<f32>,
    hi: vec4<f32>,
}

// Eight rows of them (rows r .. r + 7 of C).
struct Rows8 {
    r0: ColPair,
    r1: ColPair,
    r2: ColPair,
    r3: ColPair,
    r4: ColPair,
    r5: ColPair,
    r6: ColPair,
    r7: ColPair,
}

// A(r + i, k .. k + 3) for eight rows r + i, or before `a8_transposed` the
// eight broadcast vec4 of A as the lanes loaded them.
struct A8 {
    a0: vec4<f32>,
    a1: vec4<f32>,
    a2: vec4<f32>,
    a3: vec4<f32>,
    a4: vec4<f32>,
    a5: vec4<f32>,
    a6: vec4<f32>,
    a7: vec4<f32>,
}

fn madd2(c: ColPair, a: vec4<f32>, bb: BCols) -> ColPair {
    return ColPair(madd(c.lo, a, bb.b00, bb.b10, bb.b20, bb.b30), madd(c.hi, a, bb.b01, bb.b11, bb.b21, bb.b31));
}

// c + A B for eight rows of A and the invocation's 4 x 8 block of B.
fn madd8(c: Rows8, a: A8, bb: BCols) -> Rows8 {
    return Rows8(madd2(c.r0, a.a0, bb), madd2(c.r1, a.a1, bb), madd2(c.r2, a.a2, bb), madd2(c.r3, a.a3, bb),
                 madd2(c.r4, a.a4, bb), madd2(c.r5, a.a5, bb), madd2(c.r6, a.a6, bb), madd2(c.r7, a.a7, bb));
}

// Rows r .. r + 7 of split plane `plane` (each when inside).
fn store_rows8(plane: u32, r: u32, j4a: u32, cols4: u32, c: Rows8) {
    store_pair(plane, r, j4a, cols4, c.r0.lo, c.r0.hi);
    store_pair(plane, r + 1u, j4a, cols4, c.r1.lo, c.r1.hi);
    store_pair(plane, r + 2u, j4a, cols4, c.r2.lo, c.r2.hi);
    store_pair(plane, r + 3u, j4a, cols4, c.r3.lo, c.r3.hi);
    store_pair(plane, r + 4u, j4a, cols4, c.r4.lo, c.r4.hi);
    store_pair(plane, r + 5u, j4a, cols4, c.r5.lo, c.r5.hi);
    store_pair(plane, r + 6u, j4a, cols4, c.r6.lo, c.r6.hi);
    store_pair(plane, r + 7u, j4a, cols4, c.r7.lo, c.r7.hi);
}

// Row 4 b + e of A from four broadcast vec4 that hold rows 4 b .. + 3 at the
// inner indices k .. k + 3 (A stored transposed): component e of each.
fn a_row(p0: vec4<f32>, p1: vec4<f32>, p2: vec4<f32>, p3: vec4<f32>, e: u32) -> vec4<f32> {
    return vec4<f32>(p0[e], p1[e], p2[e], p3[e]);
}

// The zero accumulators.
fn rows8_zero() -> Rows8 {
    let z = ColPair(vec4<f32>(0.0), vec4<f32>(0.0));
    return Rows8(z, z, z, z, z, z, z, z);
}

// ---------------------------------------------------------------------------
// mm_sg_cols: the same product for few rows (rows < 32, e.g. a batch of 8),
// where mm_sg would leave most lanes idle. Every invocation owns 8 columns of
// C (two vec4) for all 8 rows of the workgroup's row block (16 vec4
// accumulators); the 8 x 4 block of A per 4 inner indices is the same for
// every lane: lane i < 8 of each subgroup loads a vec4 of it and broadcasts it.
// Grid: (ceil(rows / 8), ceil(cols / (8 WG)), splits).
@compute @workgroup_size(WG, 1, 1)
fn mm_sg_cols(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32,
              @builtin(subgroup_invocation_id) sl: u32) {
    let r0 = wid.x * 8u;
    let j4a = (wid.y * WG + lid) * 2u;
    let cols4 = (tp.cols + 3u) >> 2u;
    let src = min(sl, 7u);
    let k0 = wid.z * tp.k_chunk;
    let k1 = min(k0 + tp.k_chunk, tp.inner);
    let lr = tp.rows - 1u;
    var c = rows8_zero();
    for (var k = k0; k < k1; k += 4u) {
        // This lane's share of A: row r0 + src, k .. k + 3 (A_T: rows
        // r0 + 4 (src % 2) .. + 3 at inner index k + src / 2).
        var mine: vec4<f32>;
        if (A_T) {
            mine = ta[((k + src / 2u) * tp.lda + min(r0 + 4u * (src & 1u), tp.rows - 4u)) >> 2u];
        } else {
            mine = ta[(min(r0 + src, lr) * tp.lda + k) >> 2u];
        }
        let m = A8(subgroupBroadcast(mine, 0u), subgroupBroadcast(mine, 1u), subgroupBroadcast(mine, 2u),
                   subgroupBroadcast(mine, 3u), subgroupBroadcast(mine, 4u), subgroupBroadcast(mine, 5u),
                   subgroupBroadcast(mine, 6u), subgroupBroadcast(mine, 7u));
        // A(r0 + i, k .. k + 3): lane i's vec4, or (A_T) lane 2 t + b holds
        // rows 4 b .. + 3 at inner index k + t.
        var a = m;
        if (A_T) {
            a = A8(a_row(m.a0, m.a2, m.a4, m.a6, 0u), a_row(m.a0, m.a2, m.a4, m.a6, 1u),
                   a_row(m.a0, m.a2, m.a4, m.a6, 2u), a_row(m.a0, m.a2, m.a4, m.a6, 3u),
                   a_row(m.a1, m.a3, m.a5, m.a7, 0u), a_row(m.a1, m.a3, m.a5, m.a7, 1u),
                   a_row(m.a1, m.a3, m.a5, m.a7, 2u), a_row(m.a1, m.a3, m.a5, m.a7, 3u));
        }
        c = madd8(c, a, load_bcols(k, j4a));
    }
    store_rows8(wid.z, r0, j4a, cols4, c);
}

// ---------------------------------------------------------------------------
// mm_sg_cols16: mm_sg_cols for blocks of 16 rows (a batch of 16, as in
// configs/paper_unet.toml). Every invocation owns 8 columns of C (two vec4)
// for all 16 rows of the workgroup's row block (32 vec4 accumulators); the
// 16 x 4 block of A per 4 inner indices is the same for every lane: lane
// i < 8 loads two vec4 of it and broadcasts them. Per 512 multiply-adds a
// lane loads 10 vec4 (mm_sg_cols: 9 per 256).
// Grid: (ceil(rows / 16), ceil(cols / (8 WG)), splits).
@compute @workgroup_size(WG, 1, 1)
fn mm_sg_cols16(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32,
                @builtin(subgroup_invocation_id) sl: u32) {
    let r0 = wid.x * 16u;
    let j4a = (wid.y * WG + lid) * 2u;
    let cols4 = (tp.cols + 3u) >> 2u;
    let src = min(sl, 7u);
    let k0 = wid.z * tp.k_chunk;
    let k1 = min(k0 + tp.k_chunk, tp.inner);
    let lr = tp.rows - 1u;
    var c_top = rows8_zero();
    var c_bottom = rows8_zero();
    for (var k = k0; k < k1; k += 4u) {
        // This lane's two vec4 of A: rows r0 + src and r0 + 8 + src at
        // k .. k + 3 (A_T: rows r0 + 4 (src % 4) .. + 3 at inner indices
        // k + src / 4 and k + 2 + src / 4).
        var mine: vec4<f32>;
        var mine2: vec4<f32>;
        if (A_T) {
            let rb = min(r0 + 4u * (src & 3u), tp.rows - 4u);
            mine = ta[((k + src / 4u) * tp.lda + rb) >> 2u];
            mine2 = ta[((k + 2u + src / 4u) * tp.lda + rb) >> 2u];
        } else {
            mine = ta[(min(r0 + src, lr) * tp.lda + k) >> 2u];
            mine2 = ta[(min(r0 + 8u + src, lr) * tp.lda + k) >> 2u];
        }
        let m = A8(subgroupBroadcast(mine, 0u), subgroupBroadcast(mine, 1u), subgroupBroadcast(mine, 2u),
                   subgroupBroadcast(mine, 3u), subgroupBroadcast(mine, 4u), subgroupBroadcast(mine, 5u),
                   subgroupBroadcast(mine, 6u), subgroupBroadcast(mine, 7u));
        let n = A8(subgroupBroadcast(mine2, 0u), subgroupBroadcast(mine2, 1u), subgroupBroadcast(mine2, 2u),
                   subgroupBroadcast(mine2, 3u), subgroupBroadcast(mine2, 4u), subgroupBroadcast(mine2, 5u),
                   subgroupBroadcast(mine2, 6u), subgroupBroadcast(mine2, 7u));
        // A(r0 + i, k .. k + 3) for rows 0..7 (top) and 8..15 (bottom):
        // lane i's vec4 of mine and mine2, or (A_T) lane 4 t + b holds rows
        // 4 b .. + 3 at inner index k + t (mine) and k + 2 + t (mine2).
        var top = m;
        var bottom = n;
        if (A_T) {
            top = A8(a_row(m.a0, m.a4, n.a0, n.a4, 0u), a_row(m.a0, m.a4, n.a0, n.a4, 1u),
                     a_row(m.a0, m.a4, n.a0, n.a4, 2u), a_row(m.a0, m.a4, n.a0, n.a4, 3u),
                     a_row(m.a1, m.a5, n.a1, n.a5, 0u), a_row(m.a1, m.a5, n.a1, n.a5, 1u),
                     a_row(m.a1, m.a5, n.a1, n.a5, 2u), a_row(m.a1, m.a5, n.a1, n.a5, 3u));
            bottom = A8(a_row(m.a2, m.a6, n.a2, n.a6, 0u), a_row(m.a2, m.a6, n.a2, n.a6, 1u),
                        a_row(m.a2, m.a6, n.a2, n.a6, 2u), a_row(m.a2, m.a6, n.a2, n.a6, 3u),
                        a_row(m.a3, m.a7, n.a3, n.a7, 0u), a_row(m.a3, m.a7, n.a3, n.a7, 1u),
                        a_row(m.a3, m.a7, n.a3, n.a7, 2u), a_row(m.a3, m.a7, n.a3, n.a7, 3u));
        }
        let bb = load_bcols(k, j4a);
        c_top = madd8(c_top, top, bb);
        c_bottom = madd8(c_bottom, bottom, bb);
    }
    store_rows8(wid.z, r0, j4a, cols4, c_top);
    store_rows8(wid.z, r0 + 8u, j4a, cols4, c_bottom);
}

// Row r, vec4 columns j4 and j4 + 1 of split plane `plane` (each when inside).
fn store_pair(plane: u32, r: u32, j4: u32, cols4: u32, v0: vec4<f32>, v1: vec4<f32>) {
    if (!FULL_ROWS && r >= tp.rows) { return; }
    let o = (plane * tp.rows + r) * cols4 + j4;
    if (FULL_COLS) {
        tc[o] = finish4(v0, r, j4);
        tc[o + 1u] = finish4(v1, r, j4 + 1u);
    } else {
        if (j4 < cols4) { tc[o] = finish4(v0, r, j4); }
        if (j4 + 1u < cols4) { tc[o + 1u] = finish4(v1, r, j4 + 1u); }
    }
}
