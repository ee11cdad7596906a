// Subgroup twin of `mm_tile` in matmul.wgsl (see src/ops/matmul.rs, "Paths").
// Needs wgpu::Features::SUBGROUP and subgroups of at least 8 lanes (the
// broadcast sources are lanes 0..7 of each subgroup).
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
// Grid: (ceil(rows / (4 WG)), ceil(cols / 32), splits).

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

// v + bias[4 j4 .. 4 j4 + 3] with BIAS (indices clamped into the row), else v.
fn bias4(v: vec4<f32>, j4: u32) -> vec4<f32> {
    if (!BIAS) { return v; }
    let l = tp.cols - 1u;
    let j = min(j4 * 4u, l);
    return v + vec4<f32>(t_bias[j], t_bias[min(j + 1u, l)], t_bias[min(j + 2u, l)], t_bias[min(j + 3u, l)]);
}

// Row r of the workgroup's column block (vec4 columns c4 .. c4 + 7) into
// split plane `plane`: vq is vec4 column c4 + q.
fn store8(plane: u32, r: u32, c4: u32, v0: vec4<f32>, v1: vec4<f32>, v2: vec4<f32>, v3: vec4<f32>,
          v4: vec4<f32>, v5: vec4<f32>, v6: vec4<f32>, v7: vec4<f32>) {
    let cols4 = (tp.cols + 3u) >> 2u;
    if (!FULL_ROWS && r >= tp.rows) { return; }
    let o = (plane * tp.rows + r) * cols4 + c4;
    if (FULL_COLS) {
        tc[o] = bias4(v0, c4);
        tc[o + 1u] = bias4(v1, c4 + 1u);
        tc[o + 2u] = bias4(v2, c4 + 2u);
        tc[o + 3u] = bias4(v3, c4 + 3u);
        tc[o + 4u] = bias4(v4, c4 + 4u);
        tc[o + 5u] = bias4(v5, c4 + 5u);
        tc[o + 6u] = bias4(v6, c4 + 6u);
        tc[o + 7u] = bias4(v7, c4 + 7u);
    } else {
        if (c4 < cols4) { tc[o] = bias4(v0, c4); }
        if (c4 + 1u < cols4) { tc[o + 1u] = bias4(v1, c4 + 1u); }
        if (c4 + 2u < cols4) { tc[o + 2u] = bias4(v2, c4 + 2u); }
        if (c4 + 3u < cols4) { tc[o + 3u] = bias4(v3, c4 + 3u); }
        if (c4 + 4u < cols4) { tc[o + 4u] = bias4(v4, c4 + 4u); }
        if (c4 + 5u < cols4) { tc[o + 5u] = bias4(v5, c4 + 5u); }
        if (c4 + 6u < cols4) { tc[o + 6u] = bias4(v6, c4 + 6u); }
        if (c4 + 7u < cols4) { tc[o + 7u] = bias4(v7, c4 + 7u); }
    }
}

@compute @workgroup_size(WG, 1, 1)
fn mm_sg(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32,
         @builtin(subgroup_invocation_id) sl: u32) {
    let r0 = (wid.x * WG + lid) * 4u;
    let c4 = wid.y * 8u;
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
        c00 = fma(vec4<f32>(a0.w), b30, fma(vec4<f32>(a0.z), b20, fma(vec4<f32>(a0.y), b10, fma(vec4<f32>(a0.x), b00, c00))));
        c10 = fma(vec4<f32>(a1.w), b30, fma(vec4<f32>(a1.z), b20, fma(vec4<f32>(a1.y), b10, fma(vec4<f32>(a1.x), b00, c10))));
        c20 = fma(vec4<f32>(a2.w), b30, fma(vec4<f32>(a2.z), b20, fma(vec4<f32>(a2.y), b10, fma(vec4<f32>(a2.x), b00, c20))));
        c30 = fma(vec4<f32>(a3.w), b30, fma(vec4<f32>(a3.z), b20, fma(vec4<f32>(a3.y), b10, fma(vec4<f32>(a3.x), b00, c30))));
        let b01 = subgroupBroadcast(bt0, 1u); let b11 = subgroupBroadcast(bt1, 1u); let b21 = subgroupBroadcast(bt2, 1u); let b31 = subgroupBroadcast(bt3, 1u);
        c01 = fma(vec4<f32>(a0.w), b31, fma(vec4<f32>(a0.z), b21, fma(vec4<f32>(a0.y), b11, fma(vec4<f32>(a0.x), b01, c01))));
        c11 = fma(vec4<f32>(a1.w), b31, fma(vec4<f32>(a1.z), b21, fma(vec4<f32>(a1.y), b11, fma(vec4<f32>(a1.x), b01, c11))));
        c21 = fma(vec4<f32>(a2.w), b31, fma(vec4<f32>(a2.z), b21, fma(vec4<f32>(a2.y), b11, fma(vec4<f32>(a2.x), b01, c21))));
        c31 = fma(vec4<f32>(a3.w), b31, fma(vec4<f32>(a3.z), b21, fma(vec4<f32>(a3.y), b11, fma(vec4<f32>(a3.x), b01, c31))));
        let b02 = subgroupBroadcast(bt0, 2u); let b12 = subgroupBroadcast(bt1, 2u); let b22 = subgroupBroadcast(bt2, 2u); let b32 = subgroupBroadcast(bt3, 2u);
        c02 = fma(vec4<f32>(a0.w), b32, fma(vec4<f32>(a0.z), b22, fma(vec4<f32>(a0.y), b12, fma(vec4<f32>(a0.x), b02, c02))));
        c12 = fma(vec4<f32>(a1.w), b32, fma(vec4<f32>(a1.z), b22, fma(vec4<f32>(a1.y), b12, fma(vec4<f32>(a1.x), b02, c12))));
        c22 = fma(vec4<f32>(a2.w), b32, fma(vec4<f32>(a2.z), b22, fma(vec4<f32>(a2.y), b12, fma(vec4<f32>(a2.x), b02, c22))));
        c32 = fma(vec4<f32>(a3.w), b32, fma(vec4<f32>(a3.z), b22, fma(vec4<f32>(a3.y), b12, fma(vec4<f32>(a3.x), b02, c32))));
        let b03 = subgroupBroadcast(bt0, 3u); let b13 = subgroupBroadcast(bt1, 3u); let b23 = subgroupBroadcast(bt2, 3u); let b33 = subgroupBroadcast(bt3, 3u);
        c03 = fma(vec4<f32>(a0.w), b33, fma(vec4<f32>(a0.z), b23, fma(vec4<f32>(a0.y), b13, fma(vec4<f32>(a0.x), b03, c03))));
        c13 = fma(vec4<f32>(a1.w), b33, fma(vec4<f32>(a1.z), b23, fma(vec4<f32>(a1.y), b13, fma(vec4<f32>(a1.x), b03, c13))));
        c23 = fma(vec4<f32>(a2.w), b33, fma(vec4<f32>(a2.z), b23, fma(vec4<f32>(a2.y), b13, fma(vec4<f32>(a2.x), b03, c23))));
        c33 = fma(vec4<f32>(a3.w), b33, fma(vec4<f32>(a3.z), b23, fma(vec4<f32>(a3.y), b13, fma(vec4<f32>(a3.x), b03, c33))));
        let b04 = subgroupBroadcast(bt0, 4u); let b14 = subgroupBroadcast(bt1, 4u); let b24 = subgroupBroadcast(bt2, 4u); let b34 = subgroupBroadcast(bt3, 4u);
        c04 = fma(vec4<f32>(a0.w), b34, fma(vec4<f32>(a0.z), b24, fma(vec4<f32>(a0.y), b14, fma(vec4<f32>(a0.x), b04, c04))));
        c14 = fma(vec4<f32>(a1.w), b34, fma(vec4<f32>(a1.z), b24, fma(vec4<f32>(a1.y), b14, fma(vec4<f32>(a1.x), b04, c14))));
        c24 = fma(vec4<f32>(a2.w), b34, fma(vec4<f32>(a2.z), b24, fma(vec4<f32>(a2.y), b14, fma(vec4<f32>(a2.x), b04, c24))));
        c34 = fma(vec4<f32>(a3.w), b34, fma(vec4<f32>(a3.z), b24, fma(vec4<f32>(a3.y), b14, fma(vec4<f32>(a3.x), b04, c34))));
        let b05 = subgroupBroadcast(bt0, 5u); let b15 = subgroupBroadcast(bt1, 5u); let b25 = subgroupBroadcast(bt2, 5u); let b35 = subgroupBroadcast(bt3, 5u);
        c05 = fma(vec4<f32>(a0.w), b35, fma(vec4<f32>(a0.z), b25, fma(vec4<f32>(a0.y), b15, fma(vec4<f32>(a0.x), b05, c05))));
        c15 = fma(vec4<f32>(a1.w), b35, fma(vec4<f32>(a1.z), b25, fma(vec4<f32>(a1.y), b15, fma(vec4<f32>(a1.x), b05, c15))));
        c25 = fma(vec4<f32>(a2.w), b35, fma(vec4<f32>(a2.z), b25, fma(vec4<f32>(a2.y), b15, fma(vec4<f32>(a2.x), b05, c25))));
        c35 = fma(vec4<f32>(a3.w), b35, fma(vec4<f32>(a3.z), b25, fma(vec4<f32>(a3.y), b15, fma(vec4<f32>(a3.x), b05, c35))));
        let b06 = subgroupBroadcast(bt0, 6u); let b16 = subgroupBroadcast(bt1, 6u); let b26 = subgroupBroadcast(bt2, 6u); let b36 = subgroupBroadcast(bt3, 6u);
        c06 = fma(vec4<f32>(a0.w), b36, fma(vec4<f32>(a0.z), b26, fma(vec4<f32>(a0.y), b16, fma(vec4<f32>(a0.x), b06, c06))));
        c16 = fma(vec4<f32>(a1.w), b36, fma(vec4<f32>(a1.z), b26, fma(vec4<f32>(a1.y), b16, fma(vec4<f32>(a1.x), b06, c16))));
        c26 = fma(vec4<f32>(a2.w), b36, fma(vec4<f32>(a2.z), b26, fma(vec4<f32>(a2.y), b16, fma(vec4<f32>(a2.x), b06, c26))));
        c36 = fma(vec4<f32>(a3.w), b36, fma(vec4<f32>(a3.z), b26, fma(vec4<f32>(a3.y), b16, fma(vec4<f32>(a3.x), b06, c36))));
        let b07 = subgroupBroadcast(bt0, 7u); let b17 = subgroupBroadcast(bt1, 7u); let b27 = subgroupBroadcast(bt2, 7u); let b37 = subgroupBroadcast(bt3, 7u);
        c07 = fma(vec4<f32>(a0.w), b37, fma(vec4<f32>(a0.z), b27, fma(vec4<f32>(a0.y), b17, fma(vec4<f32>(a0.x), b07, c07))));
        c17 = fma(vec4<f32>(a1.w), b37, fma(vec4<f32>(a1.z), b27, fma(vec4<f32>(a1.y), b17, fma(vec4<f32>(a1.x), b07, c17))));
        c27 = fma(vec4<f32>(a2.w), b37, fma(vec4<f32>(a2.z), b27, fma(vec4<f32>(a2.y), b17, fma(vec4<f32>(a2.x), b07, c27))));
        c37 = fma(vec4<f32>(a3.w), b37, fma(vec4<f32>(a3.z), b27, fma(vec4<f32>(a3.y), b17, fma(vec4<f32>(a3.x), b07, c37))));
    }
    store8(wid.z, r0 + 0u, c4, c00, c01, c02, c03, c04, c05, c06, c07);
    store8(wid.z, r0 + 1u, c4, c10, c11, c12, c13, c14, c15, c16, c17);
    store8(wid.z, r0 + 2u, c4, c20, c21, c22, c23, c24, c25, c26, c27);
    store8(wid.z, r0 + 3u, c4, c30, c31, c32, c33, c34, c35, c36, c37);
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
    let lc = tp.cols - 1u;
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
    for (var k = k0; k < k1; k += 4u) {
        // This lane's share of A: row r0 + src, k .. k + 3 (A_T: rows
        // r0 + 4 (src % 2) .. + 3 at inner index k + src / 2).
        var mine: vec4<f32>;
        if (A_T) {
            mine = ta[((k + src / 2u) * tp.lda + min(r0 + 4u * (src & 1u), tp.rows - 4u)) >> 2u];
        } else {
            mine = ta[(min(r0 + src, lr) * tp.lda + k) >> 2u];
        }
        let m0 = subgroupBroadcast(mine, 0u);
        let m1 = subgroupBroadcast(mine, 1u);
        let m2 = subgroupBroadcast(mine, 2u);
        let m3 = subgroupBroadcast(mine, 3u);
        let m4 = subgroupBroadcast(mine, 4u);
        let m5 = subgroupBroadcast(mine, 5u);
        let m6 = subgroupBroadcast(mine, 6u);
        let m7 = subgroupBroadcast(mine, 7u);
        // ai = A(r0 + i, k .. k + 3).
        var a0: vec4<f32>;
        var a1: vec4<f32>;
        var a2: vec4<f32>;
        var a3: vec4<f32>;
        var a4: vec4<f32>;
        var a5: vec4<f32>;
        var a6: vec4<f32>;
        var a7: vec4<f32>;
        if (A_T) {
            a0 = vec4<f32>(m0.x, m2.x, m4.x, m6.x);
            a1 = vec4<f32>(m0.y, m2.y, m4.y, m6.y);
            a2 = vec4<f32>(m0.z, m2.z, m4.z, m6.z);
            a3 = vec4<f32>(m0.w, m2.w, m4.w, m6.w);
            a4 = vec4<f32>(m1.x, m3.x, m5.x, m7.x);
            a5 = vec4<f32>(m1.y, m3.y, m5.y, m7.y);
            a6 = vec4<f32>(m1.z, m3.z, m5.z, m7.z);
            a7 = vec4<f32>(m1.w, m3.w, m5.w, m7.w);
        } else {
            a0 = m0;
            a1 = m1;
            a2 = m2;
            a3 = m3;
            a4 = m4;
            a5 = m5;
            a6 = m6;
            a7 = m7;
        }
        // bth = B(k + t, 4 (j4a + h) .. + 3) for this lane's 8 columns.
        var b00: vec4<f32>;
        var b01: vec4<f32>;
        var b10: vec4<f32>;
        var b11: vec4<f32>;
        var b20: vec4<f32>;
        var b21: vec4<f32>;
        var b30: vec4<f32>;
        var b31: vec4<f32>;
        if (B_T) {
            let j = j4a * 4u;
            let lo = transpose(mat4x4<f32>(tb[(min(j + 0u, lc) * tp.ldb + k) >> 2u], tb[(min(j + 1u, lc) * tp.ldb + k) >> 2u], tb[(min(j + 2u, lc) * tp.ldb + k) >> 2u], tb[(min(j + 3u, lc) * tp.ldb + k) >> 2u]));
            let hi = transpose(mat4x4<f32>(tb[(min(j + 4u, lc) * tp.ldb + k) >> 2u], tb[(min(j + 5u, lc) * tp.ldb + k) >> 2u], tb[(min(j + 6u, lc) * tp.ldb + k) >> 2u], tb[(min(j + 7u, lc) * tp.ldb + k) >> 2u]));
            b00 = lo[0]; b01 = hi[0];
            b10 = lo[1]; b11 = hi[1];
            b20 = lo[2]; b21 = hi[2];
            b30 = lo[3]; b31 = hi[3];
        } else {
            let s = tp.ldb >> 2u;
            let ja = min(j4a, (tp.cols >> 2u) - 1u);
            let jb = min(j4a + 1u, (tp.cols >> 2u) - 1u);
            b00 = tb[(k + 0u) * s + ja]; b01 = tb[(k + 0u) * s + jb];
            b10 = tb[(k + 1u) * s + ja]; b11 = tb[(k + 1u) * s + jb];
            b20 = tb[(k + 2u) * s + ja]; b21 = tb[(k + 2u) * s + jb];
            b30 = tb[(k + 3u) * s + ja]; b31 = tb[(k + 3u) * s + jb];
        }
        c00 = fma(vec4<f32>(a0.w), b30, fma(vec4<f32>(a0.z), b20, fma(vec4<f32>(a0.y), b10, fma(vec4<f32>(a0.x), b00, c00))));
        c01 = fma(vec4<f32>(a0.w), b31, fma(vec4<f32>(a0.z), b21, fma(vec4<f32>(a0.y), b11, fma(vec4<f32>(a0.x), b01, c01))));
        c10 = fma(vec4<f32>(a1.w), b30, fma(vec4<f32>(a1.z), b20, fma(vec4<f32>(a1.y), b10, fma(vec4<f32>(a1.x), b00, c10))));
        c11 = fma(vec4<f32>(a1.w), b31, fma(vec4<f32>(a1.z), b21, fma(vec4<f32>(a1.y), b11, fma(vec4<f32>(a1.x), b01, c11))));
        c20 = fma(vec4<f32>(a2.w), b30, fma(vec4<f32>(a2.z), b20, fma(vec4<f32>(a2.y), b10, fma(vec4<f32>(a2.x), b00, c20))));
        c21 = fma(vec4<f32>(a2.w), b31, fma(vec4<f32>(a2.z), b21, fma(vec4<f32>(a2.y), b11, fma(vec4<f32>(a2.x), b01, c21))));
        c30 = fma(vec4<f32>(a3.w), b30, fma(vec4<f32>(a3.z), b20, fma(vec4<f32>(a3.y), b10, fma(vec4<f32>(a3.x), b00, c30))));
        c31 = fma(vec4<f32>(a3.w), b31, fma(vec4<f32>(a3.z), b21, fma(vec4<f32>(a3.y), b11, fma(vec4<f32>(a3.x), b01, c31))));
        c40 = fma(vec4<f32>(a4.w), b30, fma(vec4<f32>(a4.z), b20, fma(vec4<f32>(a4.y), b10, fma(vec4<f32>(a4.x), b00, c40))));
        c41 = fma(vec4<f32>(a4.w), b31, fma(vec4<f32>(a4.z), b21, fma(vec4<f32>(a4.y), b11, fma(vec4<f32>(a4.x), b01, c41))));
        c50 = fma(vec4<f32>(a5.w), b30, fma(vec4<f32>(a5.z), b20, fma(vec4<f32>(a5.y), b10, fma(vec4<f32>(a5.x), b00, c50))));
        c51 = fma(vec4<f32>(a5.w), b31, fma(vec4<f32>(a5.z), b21, fma(vec4<f32>(a5.y), b11, fma(vec4<f32>(a5.x), b01, c51))));
        c60 = fma(vec4<f32>(a6.w), b30, fma(vec4<f32>(a6.z), b20, fma(vec4<f32>(a6.y), b10, fma(vec4<f32>(a6.x), b00, c60))));
        c61 = fma(vec4<f32>(a6.w), b31, fma(vec4<f32>(a6.z), b21, fma(vec4<f32>(a6.y), b11, fma(vec4<f32>(a6.x), b01, c61))));
        c70 = fma(vec4<f32>(a7.w), b30, fma(vec4<f32>(a7.z), b20, fma(vec4<f32>(a7.y), b10, fma(vec4<f32>(a7.x), b00, c70))));
        c71 = fma(vec4<f32>(a7.w), b31, fma(vec4<f32>(a7.z), b21, fma(vec4<f32>(a7.y), b11, fma(vec4<f32>(a7.x), b01, c71))));
    }
    store_pair(wid.z, r0 + 0u, j4a, cols4, c00, c01);
    store_pair(wid.z, r0 + 1u, j4a, cols4, c10, c11);
    store_pair(wid.z, r0 + 2u, j4a, cols4, c20, c21);
    store_pair(wid.z, r0 + 3u, j4a, cols4, c30, c31);
    store_pair(wid.z, r0 + 4u, j4a, cols4, c40, c41);
    store_pair(wid.z, r0 + 5u, j4a, cols4, c50, c51);
    store_pair(wid.z, r0 + 6u, j4a, cols4, c60, c61);
    store_pair(wid.z, r0 + 7u, j4a, cols4, c70, c71);
}

// Row r, vec4 columns j4 and j4 + 1 of split plane `plane` (each when inside).
fn store_pair(plane: u32, r: u32, j4: u32, cols4: u32, v0: vec4<f32>, v1: vec4<f32>) {
    if (!FULL_ROWS && r >= tp.rows) { return; }
    let o = (plane * tp.rows + r) * cols4 + j4;
    if (FULL_COLS) {
        tc[o] = bias4(v0, j4);
        tc[o + 1u] = bias4(v1, j4 + 1u);
    } else {
        if (j4 < cols4) { tc[o] = bias4(v0, j4); }
        if (j4 + 1u < cols4) { tc[o + 1u] = bias4(v1, j4 + 1u); }
    }
}
