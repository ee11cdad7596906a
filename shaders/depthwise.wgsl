// Depthwise convolution (groups = channels, one K x K filter per channel),
// square stride and zero padding; see src/ops/depthwise.rs.
//
// x / d_x [N, C, H, W], w / d_w [C, 1, K, K], b / d_b [C],
// y / d_y [N, C, OH, OW], OH = (H + 2 pad - K) / stride + 1.

struct DwParams {
    n: u32,
    c: u32,
    h: u32,
    w: u32,
    oh: u32,
    ow: u32,
    k: u32,
    stride: u32,
    pad: u32,
    flags: u32,   // FLAG_BIAS, FLAG_RELU6 (clamp to [0, 6], forward), FLAG_FLIP (taps mirrored, fast forward), FLAG_MASK6 (input gradients)
    total: u32,   // invocations that do work
    _pad0: u32,
}

override WG: u32 = 64;

@group(0) @binding(0) var<uniform> p: DwParams;

const FLAG_BIAS: u32 = 1u;
const FLAG_RELU6: u32 = 2u;
const FLAG_FLIP: u32 = 4u;
// The input gradients: multiply by [0 < m < 6], m the ReLU6 output at the
// same place of d_x (the bias binding holds it, [N, H, W, C]): the backward
// of the ReLU6 before the layer, fused.
const FLAG_MASK6: u32 = 8u;

fn keep6(v: vec4<f32>, m: vec4<f32>) -> vec4<f32> {
    return select(vec4<f32>(0.0), v, m > vec4<f32>(0.0) & m < vec4<f32>(6.0));
}

fn flat_index(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * WG;
}

// ---------------------------------------------------------------------------
// dw_forward: one invocation per output element (n, c, oy, ox).
@group(0) @binding(1) var<storage, read> fx: array<f32>;
@group(0) @binding(2) var<storage, read> fw: array<f32>;
@group(0) @binding(3) var<storage, read> fb: array<f32>;
@group(0) @binding(4) var<storage, read_write> fy: array<f32>;

@compute @workgroup_size(WG)
fn dw_forward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_index(gid, nwg);
    if (i >= p.total) { return; }
    let ox = i % p.ow;
    let oy = (i / p.ow) % p.oh;
    let plane = i / (p.ow * p.oh);        // n * C + c
    let c = plane % p.c;
    let xb = plane * p.h * p.w;
    let wb = c * p.k * p.k;
    let iy0 = i32(oy * p.stride) - i32(p.pad);
    let ix0 = i32(ox * p.stride) - i32(p.pad);
    var acc = 0.0;
    for (var ky = 0u; ky < p.k; ky = ky + 1u) {
        let iy = iy0 + i32(ky);
        if (iy < 0 || iy >= i32(p.h)) { continue; }
        let row = xb + u32(iy) * p.w;
        for (var kx = 0u; kx < p.k; kx = kx + 1u) {
            let ix = ix0 + i32(kx);
            if (ix < 0 || ix >= i32(p.w)) { continue; }
            acc = fma(fx[row + u32(ix)], fw[wb + ky * p.k + kx], acc);
        }
    }
    if ((p.flags & FLAG_BIAS) != 0u) { acc = acc + fb[c]; }
    if ((p.flags & FLAG_RELU6) != 0u) { acc = clamp(acc, 0.0, 6.0); }
    fy[i] = acc;
}

// ---------------------------------------------------------------------------
// dw_backward_input: one invocation per input element (n, c, iy, ix), a
// gather over the outputs whose window covers it (overwrites d_x):
// d_x[iy, ix] = sum over (ky, kx) with iy + pad - ky = oy * stride of
// d_y[oy, ox] * w[ky, kx].
@group(0) @binding(1) var<storage, read> bdy: array<f32>;
@group(0) @binding(2) var<storage, read> bw: array<f32>;
@group(0) @binding(3) var<storage, read_write> bdx: array<f32>;

@compute @workgroup_size(WG)
fn dw_backward_input(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_index(gid, nwg);
    if (i >= p.total) { return; }
    let ix = i % p.w;
    let iy = (i / p.w) % p.h;
    let plane = i / (p.w * p.h);
    let c = plane % p.c;
    let yb = plane * p.oh * p.ow;
    let wb = c * p.k * p.k;
    let s = i32(p.stride);
    var acc = 0.0;
    for (var ky = 0u; ky < p.k; ky = ky + 1u) {
        let ty = i32(iy + p.pad) - i32(ky);       // oy * stride
        if (ty < 0 || ty % s != 0) { continue; }
        let oy = ty / s;
        if (oy >= i32(p.oh)) { continue; }
        let row = yb + u32(oy) * p.ow;
        for (var kx = 0u; kx < p.k; kx = kx + 1u) {
            let tx = i32(ix + p.pad) - i32(kx);
            if (tx < 0 || tx % s != 0) { continue; }
            let ox = tx / s;
            if (ox >= i32(p.ow)) { continue; }
            acc = fma(bdy[row + u32(ox)], bw[wb + ky * p.k + kx], acc);
        }
    }
    bdx[i] = acc;
}

// ---------------------------------------------------------------------------
// dw_backward_weight: one workgroup per channel c (grid x = C). Each of the
// WG invocations sums a fixed strided subset of the (n, oy, ox) positions
// for all K*K taps and the bias, then a fixed-order tree reduction in
// workgroup memory: deterministic, no atomics. Overwrites d_w and d_b.
//   d_w[c, ky, kx] = sum d_y[n, c, oy, ox] * x[n, c, oy s - pad + ky, ox s - pad + kx]
//   d_b[c]         = sum d_y[n, c, oy, ox]
const MAXT: u32 = 50u;   // K*K + 1 (bias) for K <= 7
@group(0) @binding(1) var<storage, read> gx: array<f32>;
@group(0) @binding(2) var<storage, read> gdy: array<f32>;
@group(0) @binding(3) var<storage, read_write> gdw: array<f32>;
@group(0) @binding(4) var<storage, read_write> gdb: array<f32>;

var<workgroup> red: array<f32, 3200>;  // MAXT * 64 (WG <= 64)

@compute @workgroup_size(WG)
fn dw_backward_weight(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let c = wid.x;
    let kk = p.k * p.k;
    var acc: array<f32, MAXT>;
    for (var t = 0u; t < MAXT; t = t + 1u) { acc[t] = 0.0; }
    let per = p.oh * p.ow;
    let count = p.n * per;
    for (var j = lid; j < count; j = j + WG) {
        let n = j / per;
        let r = j - n * per;
        let oy = r / p.ow;
        let ox = r - oy * p.ow;
        let plane = n * p.c + c;
        let g = gdy[plane * per + r];
        acc[kk] = acc[kk] + g;
        let xb = plane * p.h * p.w;
        let iy0 = i32(oy * p.stride) - i32(p.pad);
        let ix0 = i32(ox * p.stride) - i32(p.pad);
        for (var ky = 0u; ky < p.k; ky = ky + 1u) {
            let iy = iy0 + i32(ky);
            if (iy < 0 || iy >= i32(p.h)) { continue; }
            let row = xb + u32(iy) * p.w;
            for (var kx = 0u; kx < p.k; kx = kx + 1u) {
                let ix = ix0 + i32(kx);
                if (ix < 0 || ix >= i32(p.w)) { continue; }
                let t = ky * p.k + kx;
                acc[t] = fma(g, gx[row + u32(ix)], acc[t]);
            }
        }
    }
    for (var t = 0u; t <= kk; t = t + 1u) { red[t * WG + lid] = acc[t]; }
    workgroupBarrier();
    for (var half = WG / 2u; half > 0u; half = half / 2u) {
        if (lid < half) {
            for (var t = 0u; t <= kk; t = t + 1u) {
                red[t * WG + lid] = red[t * WG + lid] + red[t * WG + lid + half];
            }
        }
        workgroupBarrier();
    }
    if (lid <= kk) {
        let v = red[lid * WG];
        if (lid < kk) {
            gdw[c * kk + lid] = v;
        } else if ((p.flags & FLAG_BIAS) != 0u) {
            gdb[c] = v;
        }
    }
}

// ---------------------------------------------------------------------------
// Channels-last twins: x / d_x [N, H, W, C], y / d_y [N, OH, OW, C], weights
// [K, K, C], bias [C]; C % 4 == 0. One invocation per 4 channels of one
// pixel (vec4 loads of x and w per tap). total = n * rows * cols * (c / 4).
// Flags: FLAG_BIAS, FLAG_RELU6 (forward), FLAG_MASK6 (input gradient).
@group(0) @binding(1) var<storage, read> cx: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> cw: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> cb: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> cy: array<vec4<f32>>;

@compute @workgroup_size(WG)
fn dwc_forward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_index(gid, nwg);
    if (i >= p.total) { return; }
    let c4 = p.c / 4u;
    let cq = i % c4;
    let px = i / c4;
    let ox = px % p.ow;
    let oy = (px / p.ow) % p.oh;
    let n = px / (p.ow * p.oh);
    let iy0 = i32(oy * p.stride) - i32(p.pad);
    let ix0 = i32(ox * p.stride) - i32(p.pad);
    var acc = vec4<f32>(0.0);
    for (var ky = 0u; ky < p.k; ky += 1u) {
        let iy = iy0 + i32(ky);
        if (iy < 0 || iy >= i32(p.h)) { continue; }
        let row = (n * p.h + u32(iy)) * p.w;
        for (var kx = 0u; kx < p.k; kx += 1u) {
            let ix = ix0 + i32(kx);
            if (ix < 0 || ix >= i32(p.w)) { continue; }
            acc = fma(cx[(row + u32(ix)) * c4 + cq], cw[(ky * p.k + kx) * c4 + cq], acc);
        }
    }
    if ((p.flags & FLAG_BIAS) != 0u) { acc = acc + cb[cq]; }
    if ((p.flags & FLAG_RELU6) != 0u) { acc = clamp(acc, vec4<f32>(0.0), vec4<f32>(6.0)); }
    cy[i] = acc;
}

// The input gradient, gathered: only the taps whose stride phase reaches an
// output are visited. vx = d_y, vy = d_x; total = n * h * w * (c / 4).
@compute @workgroup_size(WG)
fn dwc_backward_input(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_index(gid, nwg);
    if (i >= p.total) { return; }
    let c4 = p.c / 4u;
    let cq = i % c4;
    let px = i / c4;
    let ix = px % p.w;
    let iy = (px / p.w) % p.h;
    let n = px / (p.w * p.h);
    let s = p.stride;
    var acc = vec4<f32>(0.0);
    for (var ky = (iy + p.pad) % s; ky < p.k; ky += s) {
        let ty = i32(iy + p.pad) - i32(ky);
        if (ty < 0) { break; }
        let oy = u32(ty) / s;
        if (oy >= p.oh) { continue; }
        let row = (n * p.oh + oy) * p.ow;
        for (var kx = (ix + p.pad) % s; kx < p.k; kx += s) {
            let tx = i32(ix + p.pad) - i32(kx);
            if (tx < 0) { break; }
            let ox = u32(tx) / s;
            if (ox >= p.ow) { continue; }
            acc = fma(cx[(row + ox) * c4 + cq], cw[(ky * p.k + kx) * c4 + cq], acc);
        }
    }
    if ((p.flags & FLAG_MASK6) != 0u) { acc = keep6(acc, cb[i]); }
    cy[i] = acc;
}

// Channels-last 3x3 pad-1 fast twins (dwc3_tile, dwc3s2_backward_input_x4).
// Need the 4-pixel side (OW for the forward, W for the stride-2 input
// gradient) % 4 == 0 and, for stride 2, an exact halving. Flags as
// dwc_forward, plus 4: flip the taps (the stride-1 input gradient is the
// forward of d_y with the flipped filter). With stride 2, the input
// gradient of 4 input pixels ix0..ix0+3 (ix0 % 4 == 0), ox0 = ix0 / 2 and a
// row's weights w0..w2 is
//   dx[ix0]   = d[ox0] w1,            dx[ix0+1] = d[ox0+1] w0 + d[ox0] w2,
//   dx[ix0+2] = d[ox0+1] w1,          dx[ix0+3] = d[ox0+2] w0 + d[ox0+1] w2,
// summed over the rows ky with iy + 1 - ky = 2 oy (d = d_y row oy), 4
// channels x 4 consecutive pixels per invocation;
// total = n * h * (w / 4) * (c / 4).
fn cld(rowb: u32, ix: i32, w: u32, c4: u32, cq: u32) -> vec4<f32> {
    if (ix < 0 || ix >= i32(w)) { return vec4<f32>(0.0); }
    return cx[(rowb + u32(ix)) * c4 + cq];
}

fn ctap(ky: u32, kx: u32, flip: bool, c4: u32, cq: u32) -> vec4<f32> {
    if (flip) { return cw[((2u - ky) * 3u + (2u - kx)) * c4 + cq]; }
    return cw[(ky * 3u + kx) * c4 + cq];
}

// dwc3_tile: the forward at stride 1 or 2 (override T_S2), and with
// FLAG_FLIP the stride-1 input gradient, for 4 channels x 4 pixels x 4
// output rows per invocation: each weight vec4 is loaded once for 16
// outputs and each input vec4 once for the up to 9 outputs it feeds (at
// stride 1, 45 vec4 loads per 16 outputs; 4 pixels of one row took 27 per
// 4). llvmpipe loads lane by lane, so the loads are the cost. The index is
// split by the overrides T_C4 (c / 4), T_SEGS (ow / 4) and T_RB
// (ceil(oh / 4)): constants, which the compiler turns into multiplies
// (llvmpipe divides by a variable lane by lane). No early return: lanes
// past the end compute a clamped copy and only the stores are guarded (a
// lane that returned would put every later load under a mask).
// total = n * T_RB * T_SEGS * T_C4.
override T_C4: u32 = 1u;
override T_SEGS: u32 = 1u;
override T_RB: u32 = 1u;
override T_S2: bool = false;

// 4 consecutive pixels of 4 channels.
struct Px4 {
    p0: vec4<f32>,
    p1: vec4<f32>,
    p2: vec4<f32>,
    p3: vec4<f32>,
}

// The 3 taps of one kernel row for 4 channels.
struct Tap3 {
    w0: vec4<f32>,
    w1: vec4<f32>,
    w2: vec4<f32>,
}

// Input pixels ix0 .. ix0 + 5 (stride 1) or ix0 .. ix0 + 8 (stride 2) of
// one row; zero outside the image.
struct Seg {
    x0: vec4<f32>,
    x1: vec4<f32>,
    x2: vec4<f32>,
    x3: vec4<f32>,
    x4: vec4<f32>,
    x5: vec4<f32>,
    x6: vec4<f32>,
    x7: vec4<f32>,
    x8: vec4<f32>,
}

fn tile_x(rowb: u32, ix: i32, inside: bool, cq: u32) -> vec4<f32> {
    let ok = inside && ix >= 0 && ix < i32(p.w);
    return select(vec4<f32>(0.0), cx[(rowb + u32(clamp(ix, 0, i32(p.w) - 1))) * T_C4 + cq], ok);
}

// Row iy of image n (zero outside) from pixel ix0 on.
fn tile_seg(n: u32, iy: i32, ix0: i32, cq: u32) -> Seg {
    let inside = iy >= 0 && iy < i32(p.h);
    let rowb = (n * p.h + u32(clamp(iy, 0, i32(p.h) - 1))) * p.w;
    var s = Seg(tile_x(rowb, ix0, inside, cq), tile_x(rowb, ix0 + 1, inside, cq), tile_x(rowb, ix0 + 2, inside, cq),
                tile_x(rowb, ix0 + 3, inside, cq), tile_x(rowb, ix0 + 4, inside, cq), tile_x(rowb, ix0 + 5, inside, cq),
                vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0));
    if (T_S2) {
        s.x6 = tile_x(rowb, ix0 + 6, inside, cq);
        s.x7 = tile_x(rowb, ix0 + 7, inside, cq);
        s.x8 = tile_x(rowb, ix0 + 8, inside, cq);
    }
    return s;
}

fn tile_taps(ky: u32, flip: bool, cq: u32) -> Tap3 {
    return Tap3(ctap(ky, 0u, flip, T_C4, cq), ctap(ky, 1u, flip, T_C4, cq), ctap(ky, 2u, flip, T_C4, cq));
}

// a + one kernel row's taps over the input row s (output pixel j reads
// s.x[j + kx] at stride 1, s.x[2 j + kx] at stride 2), in dwc_forward's order.
fn tile_row(a: Px4, s: Seg, t: Tap3) -> Px4 {
    if (T_S2) {
        return Px4(fma(s.x0, t.w0, fma(s.x1, t.w1, fma(s.x2, t.w2, a.p0))),
                   fma(s.x2, t.w0, fma(s.x3, t.w1, fma(s.x4, t.w2, a.p1))),
                   fma(s.x4, t.w0, fma(s.x5, t.w1, fma(s.x6, t.w2, a.p2))),
                   fma(s.x6, t.w0, fma(s.x7, t.w1, fma(s.x8, t.w2, a.p3))));
    }
    return Px4(fma(s.x0, t.w0, fma(s.x1, t.w1, fma(s.x2, t.w2, a.p0))),
               fma(s.x1, t.w0, fma(s.x2, t.w1, fma(s.x3, t.w2, a.p1))),
               fma(s.x2, t.w0, fma(s.x3, t.w1, fma(s.x4, t.w2, a.p2))),
               fma(s.x3, t.w0, fma(s.x4, t.w1, fma(s.x5, t.w2, a.p3))));
}

// The 3 x 3 taps of 4 channels, by kernel row.
struct Taps3 {
    k0: Tap3,
    k1: Tap3,
    k2: Tap3,
}

// The accumulators of the 4 output rows.
struct Rows4 {
    a0: Px4,
    a1: Px4,
    a2: Px4,
    a3: Px4,
}

// a + kernel row ky over input row s, when 0 <= ky <= 2.
fn tile_feed_row(a: Px4, s: Seg, ky: i32, k: Taps3) -> Px4 {
    if (ky == 0) { return tile_row(a, s, k.k0); }
    if (ky == 1) { return tile_row(a, s, k.k1); }
    if (ky == 2) { return tile_row(a, s, k.k2); }
    return a;
}

// Input row r (counted from the tile's first, oy0 s - 1) feeds output row q
// through kernel row r - q s; in increasing r each output adds its kernel
// rows 0, 1, 2 in turn, as dwc_forward does.
fn tile_feed(a: Rows4, s: Seg, r: i32, k: Taps3) -> Rows4 {
    let st = select(1, 2, T_S2);
    return Rows4(tile_feed_row(a.a0, s, r, k), tile_feed_row(a.a1, s, r - st, k),
                 tile_feed_row(a.a2, s, r - 2 * st, k), tile_feed_row(a.a3, s, r - 3 * st, k));
}

// Output row oy of image n, pixels ox0 .. ox0 + 3: bias, ReLU6, store.
fn tile_store(n: u32, oy: u32, ox0: u32, cq: u32, ok: bool, a: Px4) {
    if (!ok || oy >= p.oh) { return; }
    var bias = vec4<f32>(0.0);
    if ((p.flags & FLAG_BIAS) != 0u) { bias = cb[cq]; }
    var y = Px4(a.p0 + bias, a.p1 + bias, a.p2 + bias, a.p3 + bias);
    if ((p.flags & FLAG_RELU6) != 0u) {
        let lo = vec4<f32>(0.0);
        let hi = vec4<f32>(6.0);
        y = Px4(clamp(y.p0, lo, hi), clamp(y.p1, lo, hi), clamp(y.p2, lo, hi), clamp(y.p3, lo, hi));
    }
    let ob = ((n * p.oh + oy) * p.ow + ox0) * T_C4 + cq;
    if ((p.flags & FLAG_MASK6) != 0u) {
        y = Px4(keep6(y.p0, cb[ob]), keep6(y.p1, cb[ob + T_C4]), keep6(y.p2, cb[ob + 2u * T_C4]), keep6(y.p3, cb[ob + 3u * T_C4]));
    }
    cy[ob] = y.p0;
    cy[ob + T_C4] = y.p1;
    cy[ob + 2u * T_C4] = y.p2;
    cy[ob + 3u * T_C4] = y.p3;
}

@compute @workgroup_size(WG)
fn dwc3_tile(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i_own = flat_index(gid, nwg);
    let ok = i_own < p.total;
    let i = min(i_own, p.total - 1u);
    let cq = i % T_C4;
    let t = i / T_C4;
    let ox0 = (t % T_SEGS) * 4u;
    let t2 = t / T_SEGS;
    let oy0 = (t2 % T_RB) * 4u;
    let n = t2 / T_RB;
    let flip = (p.flags & FLAG_FLIP) != 0u;
    let k = Taps3(tile_taps(0u, flip, cq), tile_taps(1u, flip, cq), tile_taps(2u, flip, cq));
    let z = Px4(vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0));
    var a = Rows4(z, z, z, z);
    // Input rows from oy0 s - 1: 6 at stride 1, 9 at stride 2.
    let st = select(1u, 2u, T_S2);
    let iy = i32(oy0 * st) - 1;
    let ix0 = i32(ox0 * st) - 1;
    for (var r = 0; r < i32(3u * st + 3u); r += 1) {
        a = tile_feed(a, tile_seg(n, iy + r, ix0, cq), r, k);
    }
    tile_store(n, oy0, ox0, cq, ok, a.a0);
    tile_store(n, oy0 + 1u, ox0, cq, ok, a.a1);
    tile_store(n, oy0 + 2u, ox0, cq, ok, a.a2);
    tile_store(n, oy0 + 3u, ox0, cq, ok, a.a3);
}

// The stride-2 input gradient, 4 input pixels ix0..ix0+3 (ix0 % 4 == 0) of
// row iy for 4 channels (the formulas above).
// cx = d_y, cy = d_x; total = n * h * (w / 4) * (c / 4).
@compute @workgroup_size(WG)
fn dwc3s2_backward_input_x4(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_index(gid, nwg);
    if (i >= p.total) { return; }
    let c4 = p.c / 4u;
    let cq = i % c4;
    let seg = i / c4;
    let segs = p.w / 4u;
    let ix0 = (seg % segs) * 4u;
    let iy = (seg / segs) % p.h;
    let n = seg / (segs * p.h);
    let ox0 = i32(ix0 / 2u);
    var a0 = vec4<f32>(0.0);
    var a1 = vec4<f32>(0.0);
    var a2 = vec4<f32>(0.0);
    var a3 = vec4<f32>(0.0);
    for (var ky = (iy + 1u) % 2u; ky < 3u; ky += 2u) {
        let ty = i32(iy + 1u) - i32(ky);
        if (ty < 0) { break; }
        let oy = u32(ty) / 2u;
        if (oy >= p.oh) { continue; }
        let rowb = (n * p.oh + oy) * p.ow;
        let d0 = cld(rowb, ox0, p.ow, c4, cq);
        let d1 = cld(rowb, ox0 + 1, p.ow, c4, cq);
        let d2 = cld(rowb, ox0 + 2, p.ow, c4, cq);
        let w0 = ctap(ky, 0u, false, c4, cq);
        let w1 = ctap(ky, 1u, false, c4, cq);
        let w2 = ctap(ky, 2u, false, c4, cq);
        a0 = fma(d0, w1, a0);
        a1 = fma(d1, w0, fma(d0, w2, a1));
        a2 = fma(d1, w1, a2);
        a3 = fma(d2, w0, fma(d1, w2, a3));
    }
    let ob = ((n * p.h + iy) * p.w + ix0) * c4 + cq;
    if ((p.flags & FLAG_MASK6) != 0u) {
        a0 = keep6(a0, cb[ob]);
        a1 = keep6(a1, cb[ob + c4]);
        a2 = keep6(a2, cb[ob + 2u * c4]);
        a3 = keep6(a3, cb[ob + 3u * c4]);
    }
    cy[ob] = a0;
    cy[ob + c4] = a1;
    cy[ob + 2u * c4] = a2;
    cy[ob + 3u * c4] = a3;
}
