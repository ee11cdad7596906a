// Subgroup twins of the fast 3x3 convolution kernels in conv.wgsl (see
// src/ops/conv.rs). Needs wgpu::Features::SUBGROUP and subgroups of at least
// 8 lanes: the broadcast sources are lanes 0..7 of each subgroup.
//
// Why they are faster on llvmpipe: it loads every address lane by lane, even
// one that is the same for all lanes; a value that one lane loads and
// `subgroupBroadcast` hands to the others costs one vector permute. So each
// kernel has its lanes own what differs between them (output channels, or
// input channels) and shares the rest by broadcast. Every lane stays active
// through the loops (indices clamped, no early return); only stores are
// guarded, because naga checks no uniformity for subgroup operations.
//
// Same parameter struct and flags as conv.wgsl (ConvParams).

struct ConvParams {
    n: u32,
    c: u32,
    h: u32,
    w: u32,
    o: u32,
    oh: u32,
    ow: u32,
    k: u32,
    stride: u32,
    pad: u32,
    flags: u32,
    total: u32,
    parts: u32,
    opad: u32,
    nseg: u32,
    nob: u32,
    nper: u32,
    rows: u32,
    rparts: u32,
    _pad0: u32,
}

override WG: u32 = 8;
// conv3x3_sg: two output channels per lane (see there).
override PAIR: bool = false;

@group(0) @binding(0) var<uniform> p: ConvParams;

const FLAG_BIAS: u32 = 1u;
const FLAG_TRANSPOSE: u32 = 2u;

fn hsum(v: vec4<f32>) -> f32 {
    return (v.x + v.y) + (v.z + v.w);
}

// ---------------------------------------------------------------------------
// conv3x3_sg: 3x3, stride 1, pad 1, w % 4 == 0 (so oh = h, ow = w); the
// forward, and (with flipped, transposed weights) the backward-input.
// Workgroups of 8 lanes, grid (tiles, nob, n) with tiles = ceil(h / 8) *
// nseg, nseg = ceil(w / 8). Lane j owns output channel 8 ob + j and an 8 x 8
// pixel tile (16 vec4 accumulators: two per row), nob = ceil(o / 8). With
// the override PAIR (layers with more than 8 outputs) it owns two, 16 ob + j
// and 16 ob + 8 + j, nob = ceil(o / 16): the block rows broadcast for one
// input channel feed twice the multiply-adds, for 32 vec4 accumulators
// (spilled; a spill is one vector move, a lane-varying load about 8
// instructions on llvmpipe). The constant folds the second channel's work
// away when PAIR is false.
// Weights as they are, OIHW [o][c][3][3]; with FLAG_TRANSPOSE (the input
// gradient: x is dy and the output dx) they are the layer's [c][o][3][3],
// read transposed and flipped. No repack pass: on llvmpipe every lane loads
// its own weights one float at a time whatever their layout. For every input
// channel the 10 x 10 input block around the tile is loaded once per
// subgroup (block row r by lane r % 8) and broadcast.
@group(0) @binding(1) var<storage, read> sx: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> sw: array<f32>;
@group(0) @binding(3) var<storage, read> sb: array<f32>;
@group(0) @binding(4) var<storage, read_write> sy: array<vec4<f32>>;

// One row of the 10 x 10 input block: x[ox0 - 1], x[ox0 .. ox0 + 7] (a, b), x[ox0 + 8].
struct BlockRow {
    l: f32,
    a: vec4<f32>,
    b: vec4<f32>,
    r: f32,
}

// Input row iy (zero outside the image) of channel plane `xc` (vec4 index of
// its first row), columns seg * 8 - 1 .. seg * 8 + 8.
fn load_row(xc: u32, iy: i32, seg: u32, w4: u32) -> BlockRow {
    let inside = iy >= 0 && iy < i32(p.h);
    let yb = xc + u32(clamp(iy, 0, i32(p.h) - 1)) * w4;
    let has2 = seg * 8u + 4u < p.w;
    let hasl = seg > 0u;
    let hasr = seg * 8u + 8u < p.w;
    let i0 = yb + min(seg * 2u, w4 - 1u);
    var row: BlockRow;
    row.a = select(vec4<f32>(0.0), sx[i0], inside);
    row.b = select(vec4<f32>(0.0), sx[yb + min(seg * 2u + 1u, w4 - 1u)], inside && has2);
    row.l = select(0.0, sx[max(i0, 1u) - 1u].w, inside && hasl);
    row.r = select(0.0, sx[yb + min(seg * 2u + 2u, w4 - 1u)].x, inside && hasr);
    return row;
}

// One output row's accumulators: pixels 0..3 (a) and 4..7 (b).
struct RowAcc {
    a: vec4<f32>,
    b: vec4<f32>,
}

// The 8 x 8 output tile of one channel, rows 0..7.
struct Tile {
    y0: RowAcc,
    y1: RowAcc,
    y2: RowAcc,
    y3: RowAcc,
    y4: RowAcc,
    y5: RowAcc,
    y6: RowAcc,
    y7: RowAcc,
}

// The 10 rows of the input block around the tile.
struct Block {
    r0: BlockRow,
    r1: BlockRow,
    r2: BlockRow,
    r3: BlockRow,
    r4: BlockRow,
    r5: BlockRow,
    r6: BlockRow,
    r7: BlockRow,
    r8: BlockRow,
    r9: BlockRow,
}

// The 9 taps of one (output, input) channel pair, row-major.
struct Taps {
    t0: f32,
    t1: f32,
    t2: f32,
    t3: f32,
    t4: f32,
    t5: f32,
    t6: f32,
    t7: f32,
    t8: f32,
}

// acc += the three taps w0, w1, w2 of one kernel row over input row `v`.
fn tap_row(acc: RowAcc, v: BlockRow, w0: f32, w1: f32, w2: f32) -> RowAcc {
    let s00 = vec4<f32>(v.l, v.a.xyz);
    let s01 = vec4<f32>(v.a.w, v.b.xyz);
    let s20 = vec4<f32>(v.a.yzw, v.b.x);
    let s21 = vec4<f32>(v.b.yzw, v.r);
    return RowAcc(fma(vec4<f32>(w2), s20, fma(vec4<f32>(w1), v.a, fma(vec4<f32>(w0), s00, acc.a))),
                  fma(vec4<f32>(w2), s21, fma(vec4<f32>(w1), v.b, fma(vec4<f32>(w0), s01, acc.b))));
}

// acc += the 3 x 3 taps over input rows u, v, w (the output row's row above,
// own row and row below).
fn tap_rows(acc: RowAcc, u: BlockRow, v: BlockRow, w: BlockRow, t: Taps) -> RowAcc {
    return tap_row(tap_row(tap_row(acc, u, t.t0, t.t1, t.t2), v, t.t3, t.t4, t.t5), w, t.t6, t.t7, t.t8);
}

// The tile plus one input channel's contribution.
fn conv_tile(y: Tile, b: Block, t: Taps) -> Tile {
    return Tile(tap_rows(y.y0, b.r0, b.r1, b.r2, t), tap_rows(y.y1, b.r1, b.r2, b.r3, t),
                tap_rows(y.y2, b.r2, b.r3, b.r4, t), tap_rows(y.y3, b.r3, b.r4, b.r5, t),
                tap_rows(y.y4, b.r4, b.r5, b.r6, t), tap_rows(y.y5, b.r5, b.r6, b.r7, t),
                tap_rows(y.y6, b.r6, b.r7, b.r8, t), tap_rows(y.y7, b.r7, b.r8, b.r9, t));
}

// The taps of w[co][c] (OIHW), or, with `wt` (the input gradient), of
// w[c][co] flipped.
fn taps(co: u32, c: u32, wt: bool) -> Taps {
    let wb = select(co * p.c + c, c * p.o + co, wt) * 9u;
    return Taps(sw[wb + select(0u, 8u, wt)], sw[wb + select(1u, 7u, wt)], sw[wb + select(2u, 6u, wt)],
                sw[wb + select(3u, 5u, wt)], sw[wb + 4u], sw[wb + select(5u, 3u, wt)],
                sw[wb + select(6u, 2u, wt)], sw[wb + select(7u, 1u, wt)], sw[wb + select(8u, 0u, wt)]);
}

// Output row oy of channel co (plane n * o + co of y): pixels seg * 8 ..
// seg * 8 + 7 (the second vec4 only when inside the row).
fn store_row(co: u32, plane: u32, oy: u32, seg: u32, w4: u32, v: RowAcc) {
    if (co >= p.o || oy >= p.h) { return; }
    var b = 0.0;
    if ((p.flags & FLAG_BIAS) != 0u) { b = sb[co]; }
    let idx = (plane * p.h + oy) * w4 + seg * 2u;
    sy[idx] = v.a + vec4<f32>(b);
    if (seg * 8u + 4u < p.w) { sy[idx + 1u] = v.b + vec4<f32>(b); }
}

// The tile of channel co from output row oy0.
fn store_tile(co: u32, n: u32, oy0: u32, seg: u32, w4: u32, y: Tile) {
    let plane = n * p.o + co;
    store_row(co, plane, oy0, seg, w4, y.y0);
    store_row(co, plane, oy0 + 1u, seg, w4, y.y1);
    store_row(co, plane, oy0 + 2u, seg, w4, y.y2);
    store_row(co, plane, oy0 + 3u, seg, w4, y.y3);
    store_row(co, plane, oy0 + 4u, seg, w4, y.y4);
    store_row(co, plane, oy0 + 5u, seg, w4, y.y5);
    store_row(co, plane, oy0 + 6u, seg, w4, y.y6);
    store_row(co, plane, oy0 + 7u, seg, w4, y.y7);
}

@compute @workgroup_size(WG)
fn conv3x3_sg(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32,
              @builtin(subgroup_invocation_id) sl: u32) {
    let seg = wid.x % p.nseg;
    let ty = wid.x / p.nseg;
    let oy0 = ty * 8u;
    let n = wid.z;
    let co0 = wid.y * select(8u, 16u, PAIR) + lid;
    let co1 = co0 + 8u;
    let w4 = p.w / 4u;
    let src = min(sl, 7u);
    let cco0 = min(co0, p.o - 1u);
    let cco1 = min(co1, p.o - 1u);
    let wt = (p.flags & FLAG_TRANSPOSE) != 0u;
    let zero = RowAcc(vec4<f32>(0.0), vec4<f32>(0.0));
    var y0 = Tile(zero, zero, zero, zero, zero, zero, zero, zero);
    var y1 = y0;
    for (var c = 0u; c < p.c; c += 1u) {
        let xc = (n * p.c + c) * p.h * w4;
        // Block rows src and src + 8 (rows 8, 9 come from lanes 0, 1; only
        // they load them: llvmpipe skips inactive lanes' loads).
        let mine0 = load_row(xc, i32(oy0 + src) - 1, seg, w4);
        var mine1 = BlockRow(0.0, vec4<f32>(0.0), vec4<f32>(0.0), 0.0);
        if (sl < 2u) {
            mine1 = load_row(xc, i32(oy0 + src + 8u) - 1, seg, w4);
        }
        // The block's rows from the lanes that loaded them (subgroupBroadcast
        // needs a constant lane).
        let blk = Block(
            BlockRow(subgroupBroadcast(mine0.l, 0u), subgroupBroadcast(mine0.a, 0u), subgroupBroadcast(mine0.b, 0u), subgroupBroadcast(mine0.r, 0u)),
            BlockRow(subgroupBroadcast(mine0.l, 1u), subgroupBroadcast(mine0.a, 1u), subgroupBroadcast(mine0.b, 1u), subgroupBroadcast(mine0.r, 1u)),
            BlockRow(subgroupBroadcast(mine0.l, 2u), subgroupBroadcast(mine0.a, 2u), subgroupBroadcast(mine0.b, 2u), subgroupBroadcast(mine0.r, 2u)),
            BlockRow(subgroupBroadcast(mine0.l, 3u), subgroupBroadcast(mine0.a, 3u), subgroupBroadcast(mine0.b, 3u), subgroupBroadcast(mine0.r, 3u)),
            BlockRow(subgroupBroadcast(mine0.l, 4u), subgroupBroadcast(mine0.a, 4u), subgroupBroadcast(mine0.b, 4u), subgroupBroadcast(mine0.r, 4u)),
            BlockRow(subgroupBroadcast(mine0.l, 5u), subgroupBroadcast(mine0.a, 5u), subgroupBroadcast(mine0.b, 5u), subgroupBroadcast(mine0.r, 5u)),
            BlockRow(subgroupBroadcast(mine0.l, 6u), subgroupBroadcast(mine0.a, 6u), subgroupBroadcast(mine0.b, 6u), subgroupBroadcast(mine0.r, 6u)),
            BlockRow(subgroupBroadcast(mine0.l, 7u), subgroupBroadcast(mine0.a, 7u), subgroupBroadcast(mine0.b, 7u), subgroupBroadcast(mine0.r, 7u)),
            BlockRow(subgroupBroadcast(mine1.l, 0u), subgroupBroadcast(mine1.a, 0u), subgroupBroadcast(mine1.b, 0u), subgroupBroadcast(mine1.r, 0u)),
            BlockRow(subgroupBroadcast(mine1.l, 1u), subgroupBroadcast(mine1.a, 1u), subgroupBroadcast(mine1.b, 1u), subgroupBroadcast(mine1.r, 1u)),
        );
        y0 = conv_tile(y0, blk, taps(cco0, c, wt));
        if (PAIR) {
            y1 = conv_tile(y1, blk, taps(cco1, c, wt));
        }
    }
    store_tile(co0, n, oy0, seg, w4, y0);
    if (PAIR) {
        store_tile(co1, n, oy0, seg, w4, y1);
    }
}

// ---------------------------------------------------------------------------
// conv3x3_bwd_weight_sg: the subgroup twin of conv3x3_bwd_weight_col (same
// layout, grid, partial sums and reduce; see conv.wgsl): lanes own input
// channels c, and the dy values, which are the same for all lanes, are loaded
// once per subgroup and broadcast. Unlike the plain kernel, each lane owns 8
// output channels o (grid y = ceil(o / 8)) and each of its 72 (8 x 9 taps)
// accumulators is one scalar: every row step adds the 8-pixel dot product of
// dy and the shifted x row to it (summed as two vec4 products and a
// horizontal add). llvmpipe holds a vec4 per lane in 4 SIMD registers, so
// the plain kernel's 36 vec4 are 144 spilled floats; 72 scalars spill less,
// and each x row loaded (lane by lane, the expensive part) feeds 8 channels. With FLAG_BIAS the kernel also sums dy per channel o over its
// part (the bias gradient; lanes all hold the same sums) and lane 0 of the
// workgroups of the first channel chunk writes them to wb_bpart [parts, o].
// Needs WG >= 8.
@group(0) @binding(1) var<storage, read> wb_x: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> wb_dy: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> wb_part: array<f32>;
@group(0) @binding(4) var<storage, read_write> wb_bpart: array<f32>;

// The 8-pixel dot product of (da, db) and (sa, sb).
fn dot8(da: vec4<f32>, db: vec4<f32>, sa: vec4<f32>, sb: vec4<f32>) -> f32 {
    let q = fma(db, sb, da * sa);
    return (q.x + q.y) + (q.z + q.w);
}

@compute @workgroup_size(WG)
fn conv3x3_bwd_weight_sg(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32,
                         @builtin(subgroup_invocation_id) sl: u32) {
    let c_own = wid.x * WG + lid;
    let c = min(c_own, p.c - 1u);
    let ob = wid.y;
    let q = wid.z;
    let n0 = (q / p.rparts) * p.nper;
    let n1 = min(n0 + p.nper, p.n);
    let y0 = (q % p.rparts) * p.rows;
    let y1 = min(y0 + p.rows, p.h);
    let w4 = p.w / 4u;
    let o0 = ob * 8u;
    let cs = p.h * w4;
    var bs0 = 0.0;
    var bs1 = 0.0;
    var bs2 = 0.0;
    var bs3 = 0.0;
    var bs4 = 0.0;
    var bs5 = 0.0;
    var bs6 = 0.0;
    var bs7 = 0.0;
    var a0_0 = 0.0; var a0_1 = 0.0; var a0_2 = 0.0; var a0_3 = 0.0; var a0_4 = 0.0; var a0_5 = 0.0; var a0_6 = 0.0; var a0_7 = 0.0; var a0_8 = 0.0;
    var a1_0 = 0.0; var a1_1 = 0.0; var a1_2 = 0.0; var a1_3 = 0.0; var a1_4 = 0.0; var a1_5 = 0.0; var a1_6 = 0.0; var a1_7 = 0.0; var a1_8 = 0.0;
    var a2_0 = 0.0; var a2_1 = 0.0; var a2_2 = 0.0; var a2_3 = 0.0; var a2_4 = 0.0; var a2_5 = 0.0; var a2_6 = 0.0; var a2_7 = 0.0; var a2_8 = 0.0;
    var a3_0 = 0.0; var a3_1 = 0.0; var a3_2 = 0.0; var a3_3 = 0.0; var a3_4 = 0.0; var a3_5 = 0.0; var a3_6 = 0.0; var a3_7 = 0.0; var a3_8 = 0.0;
    var a4_0 = 0.0; var a4_1 = 0.0; var a4_2 = 0.0; var a4_3 = 0.0; var a4_4 = 0.0; var a4_5 = 0.0; var a4_6 = 0.0; var a4_7 = 0.0; var a4_8 = 0.0;
    var a5_0 = 0.0; var a5_1 = 0.0; var a5_2 = 0.0; var a5_3 = 0.0; var a5_4 = 0.0; var a5_5 = 0.0; var a5_6 = 0.0; var a5_7 = 0.0; var a5_8 = 0.0;
    var a6_0 = 0.0; var a6_1 = 0.0; var a6_2 = 0.0; var a6_3 = 0.0; var a6_4 = 0.0; var a6_5 = 0.0; var a6_6 = 0.0; var a6_7 = 0.0; var a6_8 = 0.0;
    var a7_0 = 0.0; var a7_1 = 0.0; var a7_2 = 0.0; var a7_3 = 0.0; var a7_4 = 0.0; var a7_5 = 0.0; var a7_6 = 0.0; var a7_7 = 0.0; var a7_8 = 0.0;
    for (var n = n0; n < n1; n += 1u) {
        let xc = (n * p.c + c) * cs;
        let dc = (n * p.o + o0) * cs;
        for (var seg = 0u; seg < p.nseg; seg += 1u) {
            let x0 = seg * 8u;
            let has2 = x0 + 4u < p.w;
            let hasl = x0 > 0u;
            let hasr = x0 + 8u < p.w;
            let xs = xc + seg * 2u;
            var ta: vec4<f32>;
            var tb: vec4<f32>;
            var tl: f32;
            var tr: f32;
            var ma: vec4<f32>;
            var mb: vec4<f32>;
            var ml: f32;
            var mr: f32;
            var ua: vec4<f32>;
            var ub: vec4<f32>;
            var ul: f32;
            var ur: f32;
            let ti = xs + (max(y0, 1u) - 1u) * w4;
            ta = select(vec4<f32>(0.0), wb_x[ti], y0 >= 1u);
            tb = select(vec4<f32>(0.0), wb_x[ti + 1u], y0 >= 1u && has2);
            tl = select(0.0, wb_x[max(ti, 1u) - 1u].w, y0 >= 1u && hasl);
            tr = select(0.0, wb_x[ti + 2u].x, y0 >= 1u && hasr);
            let mi = xs + y0 * w4;
            ma = wb_x[mi];
            mb = select(vec4<f32>(0.0), wb_x[mi + 1u], has2);
            ml = select(0.0, wb_x[max(mi, 1u) - 1u].w, hasl);
            mr = select(0.0, wb_x[mi + 2u].x, hasr);
            for (var y = y0; y < y1; y += 1u) {
                let ui = xs + min(y + 1u, p.h - 1u) * w4;
                ua = select(vec4<f32>(0.0), wb_x[ui], y + 1u < p.h);
                ub = select(vec4<f32>(0.0), wb_x[ui + 1u], y + 1u < p.h && has2);
                ul = select(0.0, wb_x[max(ui, 1u) - 1u].w, y + 1u < p.h && hasl);
                ur = select(0.0, wb_x[ui + 2u].x, y + 1u < p.h && hasr);
                let db = dc + y * w4 + seg * 2u;
                // The 16 dy vec4 of this step are the same for every lane: lane
                // i < 8 loads items i and i + 8 (item j: channel o0 + j / 2, half
                // j % 2) and broadcasts them.
                let it = min(sl, 7u);
                let iok = o0 + it / 2u < p.o && ((it & 1u) == 0u || has2);
                let mine = select(vec4<f32>(0.0), wb_dy[db + (it / 2u) * cs + (it & 1u)], iok);
                let iok2 = o0 + 4u + it / 2u < p.o && ((it & 1u) == 0u || has2);
                let mine2 = select(vec4<f32>(0.0), wb_dy[db + (4u + it / 2u) * cs + (it & 1u)], iok2);
                let d0a = subgroupBroadcast(mine, 0u);
                let d0b = subgroupBroadcast(mine, 1u);
                let d1a = subgroupBroadcast(mine, 2u);
                let d1b = subgroupBroadcast(mine, 3u);
                let d2a = subgroupBroadcast(mine, 4u);
                let d2b = subgroupBroadcast(mine, 5u);
                let d3a = subgroupBroadcast(mine, 6u);
                let d3b = subgroupBroadcast(mine, 7u);
                let d4a = subgroupBroadcast(mine2, 0u);
                let d4b = subgroupBroadcast(mine2, 1u);
                let d5a = subgroupBroadcast(mine2, 2u);
                let d5b = subgroupBroadcast(mine2, 3u);
                let d6a = subgroupBroadcast(mine2, 4u);
                let d6b = subgroupBroadcast(mine2, 5u);
                let d7a = subgroupBroadcast(mine2, 6u);
                let d7b = subgroupBroadcast(mine2, 7u);
                bs0 += hsum(d0a + d0b);
                bs1 += hsum(d1a + d1b);
                bs2 += hsum(d2a + d2b);
                bs3 += hsum(d3a + d3b);
                bs4 += hsum(d4a + d4b);
                bs5 += hsum(d5a + d5b);
                bs6 += hsum(d6a + d6b);
                bs7 += hsum(d7a + d7b);
                let s00a = vec4<f32>(tl, ta.xyz);
                let s00b = vec4<f32>(ta.w, tb.xyz);
                let s02a = vec4<f32>(ta.yzw, tb.x);
                let s02b = vec4<f32>(tb.yzw, tr);
                let s10a = vec4<f32>(ml, ma.xyz);
                let s10b = vec4<f32>(ma.w, mb.xyz);
                let s12a = vec4<f32>(ma.yzw, mb.x);
                let s12b = vec4<f32>(mb.yzw, mr);
                let s20a = vec4<f32>(ul, ua.xyz);
                let s20b = vec4<f32>(ua.w, ub.xyz);
                let s22a = vec4<f32>(ua.yzw, ub.x);
                let s22b = vec4<f32>(ub.yzw, ur);
                a0_0 += dot8(d0a, d0b, s00a, s00b);
                a1_0 += dot8(d1a, d1b, s00a, s00b);
                a2_0 += dot8(d2a, d2b, s00a, s00b);
                a3_0 += dot8(d3a, d3b, s00a, s00b);
                a4_0 += dot8(d4a, d4b, s00a, s00b);
                a5_0 += dot8(d5a, d5b, s00a, s00b);
                a6_0 += dot8(d6a, d6b, s00a, s00b);
                a7_0 += dot8(d7a, d7b, s00a, s00b);
                a0_1 += dot8(d0a, d0b, ta, tb);
                a1_1 += dot8(d1a, d1b, ta, tb);
                a2_1 += dot8(d2a, d2b, ta, tb);
                a3_1 += dot8(d3a, d3b, ta, tb);
                a4_1 += dot8(d4a, d4b, ta, tb);
                a5_1 += dot8(d5a, d5b, ta, tb);
                a6_1 += dot8(d6a, d6b, ta, tb);
                a7_1 += dot8(d7a, d7b, ta, tb);
                a0_2 += dot8(d0a, d0b, s02a, s02b);
                a1_2 += dot8(d1a, d1b, s02a, s02b);
                a2_2 += dot8(d2a, d2b, s02a, s02b);
                a3_2 += dot8(d3a, d3b, s02a, s02b);
                a4_2 += dot8(d4a, d4b, s02a, s02b);
                a5_2 += dot8(d5a, d5b, s02a, s02b);
                a6_2 += dot8(d6a, d6b, s02a, s02b);
                a7_2 += dot8(d7a, d7b, s02a, s02b);
                a0_3 += dot8(d0a, d0b, s10a, s10b);
                a1_3 += dot8(d1a, d1b, s10a, s10b);
                a2_3 += dot8(d2a, d2b, s10a, s10b);
                a3_3 += dot8(d3a, d3b, s10a, s10b);
                a4_3 += dot8(d4a, d4b, s10a, s10b);
                a5_3 += dot8(d5a, d5b, s10a, s10b);
                a6_3 += dot8(d6a, d6b, s10a, s10b);
                a7_3 += dot8(d7a, d7b, s10a, s10b);
                a0_4 += dot8(d0a, d0b, ma, mb);
                a1_4 += dot8(d1a, d1b, ma, mb);
                a2_4 += dot8(d2a, d2b, ma, mb);
                a3_4 += dot8(d3a, d3b, ma, mb);
                a4_4 += dot8(d4a, d4b, ma, mb);
                a5_4 += dot8(d5a, d5b, ma, mb);
                a6_4 += dot8(d6a, d6b, ma, mb);
                a7_4 += dot8(d7a, d7b, ma, mb);
                a0_5 += dot8(d0a, d0b, s12a, s12b);
                a1_5 += dot8(d1a, d1b, s12a, s12b);
                a2_5 += dot8(d2a, d2b, s12a, s12b);
                a3_5 += dot8(d3a, d3b, s12a, s12b);
                a4_5 += dot8(d4a, d4b, s12a, s12b);
                a5_5 += dot8(d5a, d5b, s12a, s12b);
                a6_5 += dot8(d6a, d6b, s12a, s12b);
                a7_5 += dot8(d7a, d7b, s12a, s12b);
                a0_6 += dot8(d0a, d0b, s20a, s20b);
                a1_6 += dot8(d1a, d1b, s20a, s20b);
                a2_6 += dot8(d2a, d2b, s20a, s20b);
                a3_6 += dot8(d3a, d3b, s20a, s20b);
                a4_6 += dot8(d4a, d4b, s20a, s20b);
                a5_6 += dot8(d5a, d5b, s20a, s20b);
                a6_6 += dot8(d6a, d6b, s20a, s20b);
                a7_6 += dot8(d7a, d7b, s20a, s20b);
                a0_7 += dot8(d0a, d0b, ua, ub);
                a1_7 += dot8(d1a, d1b, ua, ub);
                a2_7 += dot8(d2a, d2b, ua, ub);
                a3_7 += dot8(d3a, d3b, ua, ub);
                a4_7 += dot8(d4a, d4b, ua, ub);
                a5_7 += dot8(d5a, d5b, ua, ub);
                a6_7 += dot8(d6a, d6b, ua, ub);
                a7_7 += dot8(d7a, d7b, ua, ub);
                a0_8 += dot8(d0a, d0b, s22a, s22b);
                a1_8 += dot8(d1a, d1b, s22a, s22b);
                a2_8 += dot8(d2a, d2b, s22a, s22b);
                a3_8 += dot8(d3a, d3b, s22a, s22b);
                a4_8 += dot8(d4a, d4b, s22a, s22b);
                a5_8 += dot8(d5a, d5b, s22a, s22b);
                a6_8 += dot8(d6a, d6b, s22a, s22b);
                a7_8 += dot8(d7a, d7b, s22a, s22b);
                ta = ma;
                tb = mb;
                tl = ml;
                tr = mr;
                ma = ua;
                mb = ub;
                ml = ul;
                mr = ur;
            }
        }
    }
    if (c_own >= p.c) { return; }
    if ((p.flags & FLAG_BIAS) != 0u && c_own == 0u) {
        let bb = q * p.o + o0;
        if (o0 + 0u < p.o) { wb_bpart[bb + 0u] = bs0; }
        if (o0 + 1u < p.o) { wb_bpart[bb + 1u] = bs1; }
        if (o0 + 2u < p.o) { wb_bpart[bb + 2u] = bs2; }
        if (o0 + 3u < p.o) { wb_bpart[bb + 3u] = bs3; }
        if (o0 + 4u < p.o) { wb_bpart[bb + 4u] = bs4; }
        if (o0 + 5u < p.o) { wb_bpart[bb + 5u] = bs5; }
        if (o0 + 6u < p.o) { wb_bpart[bb + 6u] = bs6; }
        if (o0 + 7u < p.o) { wb_bpart[bb + 7u] = bs7; }
    }
    let base = ((q * p.o + o0) * p.c + c) * 9u;
    let os = p.c * 9u;
    if (o0 + 0u < p.o) {
        wb_part[base + 0u * os + 0u] = a0_0;
        wb_part[base + 0u * os + 1u] = a0_1;
        wb_part[base + 0u * os + 2u] = a0_2;
        wb_part[base + 0u * os + 3u] = a0_3;
        wb_part[base + 0u * os + 4u] = a0_4;
        wb_part[base + 0u * os + 5u] = a0_5;
        wb_part[base + 0u * os + 6u] = a0_6;
        wb_part[base + 0u * os + 7u] = a0_7;
        wb_part[base + 0u * os + 8u] = a0_8;
    }
    if (o0 + 1u < p.o) {
        wb_part[base + 1u * os + 0u] = a1_0;
        wb_part[base + 1u * os + 1u] = a1_1;
        wb_part[base + 1u * os + 2u] = a1_2;
        wb_part[base + 1u * os + 3u] = a1_3;
        wb_part[base + 1u * os + 4u] = a1_4;
        wb_part[base + 1u * os + 5u] = a1_5;
        wb_part[base + 1u * os + 6u] = a1_6;
        wb_part[base + 1u * os + 7u] = a1_7;
        wb_part[base + 1u * os + 8u] = a1_8;
    }
    if (o0 + 2u < p.o) {
        wb_part[base + 2u * os + 0u] = a2_0;
        wb_part[base + 2u * os + 1u] = a2_1;
        wb_part[base + 2u * os + 2u] = a2_2;
        wb_part[base + 2u * os + 3u] = a2_3;
        wb_part[base + 2u * os + 4u] = a2_4;
        wb_part[base + 2u * os + 5u] = a2_5;
        wb_part[base + 2u * os + 6u] = a2_6;
        wb_part[base + 2u * os + 7u] = a2_7;
        wb_part[base + 2u * os + 8u] = a2_8;
    }
    if (o0 + 3u < p.o) {
        wb_part[base + 3u * os + 0u] = a3_0;
        wb_part[base + 3u * os + 1u] = a3_1;
        wb_part[base + 3u * os + 2u] = a3_2;
        wb_part[base + 3u * os + 3u] = a3_3;
        wb_part[base + 3u * os + 4u] = a3_4;
        wb_part[base + 3u * os + 5u] = a3_5;
        wb_part[base + 3u * os + 6u] = a3_6;
        wb_part[base + 3u * os + 7u] = a3_7;
        wb_part[base + 3u * os + 8u] = a3_8;
    }
    if (o0 + 4u < p.o) {
        wb_part[base + 4u * os + 0u] = a4_0;
        wb_part[base + 4u * os + 1u] = a4_1;
        wb_part[base + 4u * os + 2u] = a4_2;
        wb_part[base + 4u * os + 3u] = a4_3;
        wb_part[base + 4u * os + 4u] = a4_4;
        wb_part[base + 4u * os + 5u] = a4_5;
        wb_part[base + 4u * os + 6u] = a4_6;
        wb_part[base + 4u * os + 7u] = a4_7;
        wb_part[base + 4u * os + 8u] = a4_8;
    }
    if (o0 + 5u < p.o) {
        wb_part[base + 5u * os + 0u] = a5_0;
        wb_part[base + 5u * os + 1u] = a5_1;
        wb_part[base + 5u * os + 2u] = a5_2;
        wb_part[base + 5u * os + 3u] = a5_3;
        wb_part[base + 5u * os + 4u] = a5_4;
        wb_part[base + 5u * os + 5u] = a5_5;
        wb_part[base + 5u * os + 6u] = a5_6;
        wb_part[base + 5u * os + 7u] = a5_7;
        wb_part[base + 5u * os + 8u] = a5_8;
    }
    if (o0 + 6u < p.o) {
        wb_part[base + 6u * os + 0u] = a6_0;
        wb_part[base + 6u * os + 1u] = a6_1;
        wb_part[base + 6u * os + 2u] = a6_2;
        wb_part[base + 6u * os + 3u] = a6_3;
        wb_part[base + 6u * os + 4u] = a6_4;
        wb_part[base + 6u * os + 5u] = a6_5;
        wb_part[base + 6u * os + 6u] = a6_6;
        wb_part[base + 6u * os + 7u] = a6_7;
        wb_part[base + 6u * os + 8u] = a6_8;
    }
    if (o0 + 7u < p.o) {
        wb_part[base + 7u * os + 0u] = a7_0;
        wb_part[base + 7u * os + 1u] = a7_1;
        wb_part[base + 7u * os + 2u] = a7_2;
        wb_part[base + 7u * os + 3u] = a7_3;
        wb_part[base + 7u * os + 4u] = a7_4;
        wb_part[base + 7u * os + 5u] = a7_5;
        wb_part[base + 7u * os + 6u] = a7_6;
        wb_part[base + 7u * os + 7u] = a7_7;
        wb_part[base + 7u * os + 8u] = a7_8;
    }
}
