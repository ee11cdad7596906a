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

// The 8 vec4 that lanes 0..7 hold, in lane order, on every lane.
fn bcast8(v: vec4<f32>) -> array<vec4<f32>, 8> {
    return array<vec4<f32>, 8>(
        subgroupBroadcast(v, 0u), subgroupBroadcast(v, 1u), subgroupBroadcast(v, 2u), subgroupBroadcast(v, 3u),
        subgroupBroadcast(v, 4u), subgroupBroadcast(v, 5u), subgroupBroadcast(v, 6u), subgroupBroadcast(v, 7u));
}

// acc[q] += sum_t a[t] * b_t[q], in the order t = 0, 1, 2, 3.
fn row_fma(acc: ptr<function, array<vec4<f32>, 8>>, a: vec4<f32>, b0: array<vec4<f32>, 8>, b1: array<vec4<f32>, 8>,
           b2: array<vec4<f32>, 8>, b3: array<vec4<f32>, 8>) {
    for (var q = 0u; q < 8u; q += 1u) {
        (*acc)[q] = fma(vec4<f32>(a.w), b3[q], fma(vec4<f32>(a.z), b2[q], fma(vec4<f32>(a.y), b1[q], fma(vec4<f32>(a.x), b0[q], (*acc)[q]))));
    }
}

// Row r of the workgroup's column block (vec4 columns c4 .. c4 + 7) into split plane `plane`.
fn store_row(plane: u32, r: u32, c4: u32, acc: ptr<function, array<vec4<f32>, 8>>) {
    let cols4 = (tp.cols + 3u) >> 2u;
    if (r >= tp.rows) { return; }
    let o = (plane * tp.rows + r) * cols4;
    for (var q = 0u; q < 8u; q += 1u) {
        let j4 = c4 + q;
        if (j4 < cols4) {
            var v = (*acc)[q];
            if (tp.has_bias != 0u) {
                let j = j4 * 4u;
                v += vec4<f32>(t_bias[j], t_bias[j + 1u], t_bias[j + 2u], t_bias[j + 3u]);
            }
            tc[o + j4] = v;
        }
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
    var acc0: array<vec4<f32>, 8>;
    var acc1: array<vec4<f32>, 8>;
    var acc2: array<vec4<f32>, 8>;
    var acc3: array<vec4<f32>, 8>;
    for (var q = 0u; q < 8u; q += 1u) {
        acc0[q] = vec4<f32>(0.0);
        acc1[q] = vec4<f32>(0.0);
        acc2[q] = vec4<f32>(0.0);
        acc3[q] = vec4<f32>(0.0);
    }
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
        let b0 = bcast8(bt0);
        let b1 = bcast8(bt1);
        let b2 = bcast8(bt2);
        let b3 = bcast8(bt3);
        row_fma(&acc0, a0, b0, b1, b2, b3);
        row_fma(&acc1, a1, b0, b1, b2, b3);
        row_fma(&acc2, a2, b0, b1, b2, b3);
        row_fma(&acc3, a3, b0, b1, b2, b3);
    }
    store_row(wid.z, r0, c4, &acc0);
    store_row(wid.z, r0 + 1u, c4, &acc1);
    store_row(wid.z, r0 + 2u, c4, &acc2);
    store_row(wid.z, r0 + 3u, c4, &acc3);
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
    if (r >= tp.rows) { return; }
    let o = (plane * tp.rows + r) * cols4;
    for (var h = 0u; h < 2u; h += 1u) {
        let jj = j4 + h;
        if (jj < cols4) {
            var v = select(v0, v1, h == 1u);
            if (tp.has_bias != 0u) {
                let j = jj * 4u;
                v += vec4<f32>(t_bias[j], t_bias[j + 1u], t_bias[j + 2u], t_bias[j + 3u]);
            }
            tc[o + jj] = v;
        }
    }
}
