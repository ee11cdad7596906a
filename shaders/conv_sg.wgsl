// Subgroup twins of the fast 3x3 convolution kernels in conv.wgsl (see
// src/ops/conv.rs). Needs wgpu::Features::SUBGROUP and subgroups of at least
// 8 lanes: the broadcast sources are lanes 0..7 of each subgroup; WG is a
// multiple of 8 (the host sizes it from the adapter's subgroup size,
// Caps::subgroup_lanes), so every subgroup of a workgroup has those lanes.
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
// conv3x3_sg: also write each tile's batch-norm partial statistics (see
// `store_stats`).
override STATS: bool = false;

@group(0) @binding(0) var<uniform> p: ConvParams;

const FLAG_BIAS: u32 = 1u;
const FLAG_TRANSPOSE: u32 = 2u;

fn hsum(v: vec4<f32>) -> f32 {
    return (v.x + v.y) + (v.z + v.w);
}

// ---------------------------------------------------------------------------
// conv3x3_sg: 3x3, stride 1, pad 1, w % 4 == 0 (so oh = h, ow = w); the
// forward, and (with flipped, transposed weights) the backward-input.
// Workgroups of WG lanes (a multiple of 8: one subgroup, sized by the host
// from the adapter's subgroup size and the channels), grid (tiles, nob, n)
// with tiles = ceil(h / 8) * nseg, nseg = ceil(w / 8). Lane j owns output
// channel WG ob + j and an 8 x 8 pixel tile (16 vec4 accumulators: two per
// row), nob = ceil(o / WG). With the override PAIR (layers with more than WG
// outputs) it owns two, 2 WG ob + j and 2 WG ob + WG + j, nob = ceil(o /
// (2 WG)): the block rows broadcast for one
// input channel feed twice the multiply-adds, for 32 vec4 accumulators
// (spilled; a spill is one vector move, a lane-varying load about 8
// instructions on llvmpipe). The constant folds the second channel's work
// away when PAIR is false.
// Weights as they are, OIHW [o][c][3][3]; with FLAG_TRANSPOSE (the input
// gradient: x is dy and the output dx) they are the layer's [c][o][3][3],
// read transposed and flipped. No repack pass: on llvmpipe every lane loads
// its own weights one float at a time whatever their layout. For every input
// channel the 10 x 10 input block around the tile is loaded once per
// subgroup (block row r by lane r of 0..7, rows 8 and 9 by lanes 0 and 1)
// and broadcast.
@group(0) @binding(1) var<storage, read> sx: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> sw: array<f32>;
@group(0) @binding(3) var<storage, read> sb: array<f32>;
@group(0) @binding(4) var<storage, read_write> sy: array<vec4<f32>>;
// With STATS: [o, parts, 4] (see `store_stats`); a placeholder otherwise.
@group(0) @binding(5) var<storage, read_write> s_stats: array<f32>;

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

// Sum of output row v's pixels inside the image (the second vec4 only when
// `wide`), and the sum of their squared differences from c.
fn row_sum(v: RowAcc, wide: bool) -> f32 {
    return hsum(v.a) + select(0.0, hsum(v.b), wide);
}

fn row_dev2(v: RowAcc, wide: bool, c: f32) -> f32 {
    let da = v.a - vec4<f32>(c);
    let db = v.b - vec4<f32>(c);
    return dot(da, da) + select(0.0, dot(db, db), wide);
}

// The batch-norm partial statistics of channel co's tile (rows 0 .. rows - 1
// inside the image) of the output as stored (bias b included): its pixel
// count, the pivot b, the sum of (output - b) (the accumulators themselves),
// and the sum of squared deviations from the tile's own mean, into
// s_stats[(co * parts + part) * 4 ..]. `bn_finalize_parts` (norm.wgsl)
// combines the parts in order. Deviations from the tile's mean need no other
// shift against cancellation; the pivot keeps a channel whose inputs are all
// zero (output = b everywhere) exactly constant, as the batch norm's own pass
// does. Rows in a fixed order: deterministic.
fn store_stats(co: u32, part: u32, y: Tile, rows: u32, wide: bool) {
    if (co >= p.o) { return; }
    var b = 0.0;
    if ((p.flags & FLAG_BIAS) != 0u) { b = sb[co]; }
    let cnt = f32(rows * select(4u, 8u, wide));
    var s = row_sum(y.y0, wide);
    s += select(0.0, row_sum(y.y1, wide), rows > 1u);
    s += select(0.0, row_sum(y.y2, wide), rows > 2u);
    s += select(0.0, row_sum(y.y3, wide), rows > 3u);
    s += select(0.0, row_sum(y.y4, wide), rows > 4u);
    s += select(0.0, row_sum(y.y5, wide), rows > 5u);
    s += select(0.0, row_sum(y.y6, wide), rows > 6u);
    s += select(0.0, row_sum(y.y7, wide), rows > 7u);
    let m = s / cnt;
    var q = row_dev2(y.y0, wide, m);
    q += select(0.0, row_dev2(y.y1, wide, m), rows > 1u);
    q += select(0.0, row_dev2(y.y2, wide, m), rows > 2u);
    q += select(0.0, row_dev2(y.y3, wide, m), rows > 3u);
    q += select(0.0, row_dev2(y.y4, wide, m), rows > 4u);
    q += select(0.0, row_dev2(y.y5, wide, m), rows > 5u);
    q += select(0.0, row_dev2(y.y6, wide, m), rows > 6u);
    q += select(0.0, row_dev2(y.y7, wide, m), rows > 7u);
    let o = (co * p.parts + part) * 4u;
    s_stats[o] = cnt;
    s_stats[o + 1u] = b;
    s_stats[o + 2u] = s;
    s_stats[o + 3u] = q;
}

@compute @workgroup_size(WG)
fn conv3x3_sg(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32,
              @builtin(subgroup_invocation_id) sl: u32) {
    let seg = wid.x % p.nseg;
    let ty = wid.x / p.nseg;
    let oy0 = ty * 8u;
    let n = wid.z;
    let co0 = wid.y * select(WG, 2u * WG, PAIR) + lid;
    let co1 = co0 + WG;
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
    if (STATS) {
        // Part n * tiles + tile of each channel (wid.x is the tile).
        let part = n * p.nseg * ((p.h + 7u) / 8u) + wid.x;
        let rows = min(p.h - oy0, 8u);
        let wide = seg * 8u + 4u < p.w;
        store_stats(co0, part, y0, rows, wide);
        if (PAIR) {
            store_stats(co1, part, y1, rows, wide);
        }
    }
}

// ---------------------------------------------------------------------------
// conv3x3_bwd_weight_sg: the subgroup twin of conv3x3_bwd_weight_col (same
// layout, grid, partial sums and reduce; see conv.wgsl): lanes own input
// channels c, and the dy values, which are the same for all lanes, are loaded
// once per subgroup and broadcast. Unlike the plain kernel, each lane owns 8
// output channels o (grid y = ceil(o / 8)), or 16 with the override OB16
// (grid y = ceil(o / 16)), and each of its 72 (8 x 9 taps) or 144
// accumulators is one scalar: every row step adds the 8-pixel dot product of
// dy and the shifted x row to it (summed as two vec4 products and a
// horizontal add). llvmpipe holds a vec4 per lane in 4 SIMD registers, so
// the plain kernel's 36 vec4 are 144 spilled floats; scalars spill less, and
// each x row loaded (lane by lane, the expensive part) feeds 8 or 16
// channels. With FLAG_BIAS the kernel also sums dy per channel o over its
// part (the bias gradient; lanes all hold the same sums) and lane 0 of the
// workgroups of the first channel chunk writes them to wb_bpart [parts, o].
// Needs WG >= 8.
@group(0) @binding(1) var<storage, read> wb_x: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> wb_dy: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> wb_part: array<f32>;
@group(0) @binding(4) var<storage, read_write> wb_bpart: array<f32>;

override OB16: bool = false;

// The 8-pixel dot product of (da, db) and (sa, sb).
fn dot8(da: vec4<f32>, db: vec4<f32>, sa: vec4<f32>, sb: vec4<f32>) -> f32 {
    let q = fma(db, sb, da * sa);
    return (q.x + q.y) + (q.z + q.w);
}

// The 8 pixels of one output channel's dy row segment.
struct DyRow {
    a: vec4<f32>,
    b: vec4<f32>,
}

// dy rows of 8 output channels, broadcast from the lanes that loaded them:
// lane i < 8 holds item i of `lo` and item i + 8 of `hi` (item j: channel
// j / 2, half j % 2).
struct Dy8 {
    d0: DyRow, d1: DyRow, d2: DyRow, d3: DyRow,
    d4: DyRow, d5: DyRow, d6: DyRow, d7: DyRow,
}

fn dy8(lo: vec4<f32>, hi: vec4<f32>) -> Dy8 {
    return Dy8(DyRow(subgroupBroadcast(lo, 0u), subgroupBroadcast(lo, 1u)),
               DyRow(subgroupBroadcast(lo, 2u), subgroupBroadcast(lo, 3u)),
               DyRow(subgroupBroadcast(lo, 4u), subgroupBroadcast(lo, 5u)),
               DyRow(subgroupBroadcast(lo, 6u), subgroupBroadcast(lo, 7u)),
               DyRow(subgroupBroadcast(hi, 0u), subgroupBroadcast(hi, 1u)),
               DyRow(subgroupBroadcast(hi, 2u), subgroupBroadcast(hi, 3u)),
               DyRow(subgroupBroadcast(hi, 4u), subgroupBroadcast(hi, 5u)),
               DyRow(subgroupBroadcast(hi, 6u), subgroupBroadcast(hi, 7u)));
}

// taps + the products of one output channel's dy row d with the shifted x
// rows above (t), at (m) and below (u) it.
fn grad_taps(g: Taps, d: DyRow, t: BlockRow, m: BlockRow, u: BlockRow) -> Taps {
    return Taps(g.t0 + dot8(d.a, d.b, vec4<f32>(t.l, t.a.xyz), vec4<f32>(t.a.w, t.b.xyz)),
                g.t1 + dot8(d.a, d.b, t.a, t.b),
                g.t2 + dot8(d.a, d.b, vec4<f32>(t.a.yzw, t.b.x), vec4<f32>(t.b.yzw, t.r)),
                g.t3 + dot8(d.a, d.b, vec4<f32>(m.l, m.a.xyz), vec4<f32>(m.a.w, m.b.xyz)),
                g.t4 + dot8(d.a, d.b, m.a, m.b),
                g.t5 + dot8(d.a, d.b, vec4<f32>(m.a.yzw, m.b.x), vec4<f32>(m.b.yzw, m.r)),
                g.t6 + dot8(d.a, d.b, vec4<f32>(u.l, u.a.xyz), vec4<f32>(u.a.w, u.b.xyz)),
                g.t7 + dot8(d.a, d.b, u.a, u.b),
                g.t8 + dot8(d.a, d.b, vec4<f32>(u.a.yzw, u.b.x), vec4<f32>(u.b.yzw, u.r)));
}

// The tap sums of 8 output channels for this lane's input channel, and
// their dy sums (the bias gradient: channels 0..3 in lo, 4..7 in hi).
struct Grad8 {
    g0: Taps, g1: Taps, g2: Taps, g3: Taps,
    g4: Taps, g5: Taps, g6: Taps, g7: Taps,
    blo: vec4<f32>,
    bhi: vec4<f32>,
}

fn grad8_zero() -> Grad8 {
    let z = Taps(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    return Grad8(z, z, z, z, z, z, z, z, vec4<f32>(0.0), vec4<f32>(0.0));
}

fn grad8(g: Grad8, d: Dy8, t: BlockRow, m: BlockRow, u: BlockRow) -> Grad8 {
    let blo = vec4<f32>(hsum(d.d0.a + d.d0.b), hsum(d.d1.a + d.d1.b), hsum(d.d2.a + d.d2.b), hsum(d.d3.a + d.d3.b));
    let bhi = vec4<f32>(hsum(d.d4.a + d.d4.b), hsum(d.d5.a + d.d5.b), hsum(d.d6.a + d.d6.b), hsum(d.d7.a + d.d7.b));
    return Grad8(grad_taps(g.g0, d.d0, t, m, u), grad_taps(g.g1, d.d1, t, m, u),
                 grad_taps(g.g2, d.d2, t, m, u), grad_taps(g.g3, d.d3, t, m, u),
                 grad_taps(g.g4, d.d4, t, m, u), grad_taps(g.g5, d.d5, t, m, u),
                 grad_taps(g.g6, d.d6, t, m, u), grad_taps(g.g7, d.d7, t, m, u),
                 g.blo + blo, g.bhi + bhi);
}

// Row y (zero outside the image) of the input channel plane at vec4 index
// `xs` (this lane's channel, offset by its segment), the segment's pixels
// x0 - 1 .. x0 + 8.
fn grad_row(xs: u32, y: u32, inside: bool, w4: u32, has2: bool, hasl: bool, hasr: bool) -> BlockRow {
    let i = xs + min(y, p.h - 1u) * w4;
    return BlockRow(select(0.0, wb_x[max(i, 1u) - 1u].w, inside && hasl),
                    select(vec4<f32>(0.0), wb_x[i], inside),
                    select(vec4<f32>(0.0), wb_x[i + 1u], inside && has2),
                    select(0.0, wb_x[i + 2u].x, inside && hasr));
}

// This lane's share of the dy row segment of output channels o0 .. o0 + 7
// (items `it` and it + 8, see Dy8) at vec4 index db of channel o0's plane.
fn dy_items(db: u32, o0: u32, it: u32, cs: u32, has2: bool) -> DyRow {
    let ok = o0 + it / 2u < p.o && ((it & 1u) == 0u || has2);
    let ok2 = o0 + 4u + it / 2u < p.o && ((it & 1u) == 0u || has2);
    return DyRow(select(vec4<f32>(0.0), wb_dy[db + (it / 2u) * cs + (it & 1u)], ok),
                 select(vec4<f32>(0.0), wb_dy[db + (4u + it / 2u) * cs + (it & 1u)], ok2));
}

// The 9 tap sums of output channel o (plane o of part q) for input channel c.
fn store_taps(q: u32, o: u32, c: u32, g: Taps) {
    if (o >= p.o) { return; }
    let base = ((q * p.o + o) * p.c + c) * 9u;
    wb_part[base] = g.t0;
    wb_part[base + 1u] = g.t1;
    wb_part[base + 2u] = g.t2;
    wb_part[base + 3u] = g.t3;
    wb_part[base + 4u] = g.t4;
    wb_part[base + 5u] = g.t5;
    wb_part[base + 6u] = g.t6;
    wb_part[base + 7u] = g.t7;
    wb_part[base + 8u] = g.t8;
}

fn store_bias(bb: u32, o0: u32, v: vec4<f32>) {
    if (o0 < p.o) { wb_bpart[bb] = v.x; }
    if (o0 + 1u < p.o) { wb_bpart[bb + 1u] = v.y; }
    if (o0 + 2u < p.o) { wb_bpart[bb + 2u] = v.z; }
    if (o0 + 3u < p.o) { wb_bpart[bb + 3u] = v.w; }
}

// Output channels o0 .. o0 + 7 of part q.
fn store_grad8(q: u32, o0: u32, c: u32, first_lane: bool, g: Grad8) {
    if ((p.flags & FLAG_BIAS) != 0u && first_lane) {
        let bb = q * p.o + o0;
        store_bias(bb, o0, g.blo);
        store_bias(bb + 4u, o0 + 4u, g.bhi);
    }
    store_taps(q, o0, c, g.g0);
    store_taps(q, o0 + 1u, c, g.g1);
    store_taps(q, o0 + 2u, c, g.g2);
    store_taps(q, o0 + 3u, c, g.g3);
    store_taps(q, o0 + 4u, c, g.g4);
    store_taps(q, o0 + 5u, c, g.g5);
    store_taps(q, o0 + 6u, c, g.g6);
    store_taps(q, o0 + 7u, c, g.g7);
}

@compute @workgroup_size(WG)
fn conv3x3_bwd_weight_sg(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32,
                         @builtin(subgroup_invocation_id) sl: u32) {
    let c_own = wid.x * WG + lid;
    let c = min(c_own, p.c - 1u);
    let q = wid.z;
    let n0 = (q / p.rparts) * p.nper;
    let n1 = min(n0 + p.nper, p.n);
    let y0 = (q % p.rparts) * p.rows;
    let y1 = min(y0 + p.rows, p.h);
    let w4 = p.w / 4u;
    let o0 = wid.y * select(8u, 16u, OB16);
    let cs = p.h * w4;
    let it = min(sl, 7u);
    var g = grad8_zero();
    var g2 = grad8_zero();
    for (var n = n0; n < n1; n += 1u) {
        let xc = (n * p.c + c) * cs;
        let dc = (n * p.o + o0) * cs;
        for (var seg = 0u; seg < p.nseg; seg += 1u) {
            let x0 = seg * 8u;
            let has2 = x0 + 4u < p.w;
            let hasl = x0 > 0u;
            let hasr = x0 + 8u < p.w;
            let xs = xc + seg * 2u;
            // The rows above and at the first output row of the part.
            var t = grad_row(xs, max(y0, 1u) - 1u, y0 >= 1u, w4, has2, hasl, hasr);
            var m = grad_row(xs, y0, true, w4, has2, hasl, hasr);
            for (var y = y0; y < y1; y += 1u) {
                let u = grad_row(xs, y + 1u, y + 1u < p.h, w4, has2, hasl, hasr);
                let db = dc + y * w4 + seg * 2u;
                let mine = dy_items(db, o0, it, cs, has2);
                g = grad8(g, dy8(mine.a, mine.b), t, m, u);
                if (OB16) {
                    let mine2 = dy_items(db + 8u * cs, o0 + 8u, it, cs, has2);
                    g2 = grad8(g2, dy8(mine2.a, mine2.b), t, m, u);
                }
                t = m;
                m = u;
            }
        }
    }
    if (c_own >= p.c) { return; }
    store_grad8(q, o0, c, c_own == 0u, g);
    if (OB16) {
        store_grad8(q, o0 + 8u, c, c_own == 0u, g2);
    }
}
