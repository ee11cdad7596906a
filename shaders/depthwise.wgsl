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
    flags: u32,   // FLAG_BIAS, FLAG_RELU6 (clamp to [0, 6], forward), FLAG_FLIP (taps mirrored, fast forward)
    total: u32,   // invocations that do work
    _pad0: u32,
}

override WG: u32 = 64;

@group(0) @binding(0) var<uniform> p: DwParams;

const FLAG_BIAS: u32 = 1u;
const FLAG_RELU6: u32 = 2u;
const FLAG_FLIP: u32 = 4u;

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
// Flags: FLAG_BIAS, FLAG_RELU6 (forward).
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
    if ((p.flags & FLAG_BIAS) != 0u) { acc = acc + cb[cq]; }  // (never set: keeps the 4 bindings of the family)
    cy[i] = acc;
}

// Channels-last 3x3 pad-1 fast twins: 4 channels x 4 consecutive pixels of a
// row per invocation, so each weight vec4 is loaded once for 4 pixels and
// each input vec4 once for the up to 3 outputs it feeds. Need the 4-pixel
// side (OW for the forward, W for the stride-2 input gradient) % 4 == 0 and,
// for stride 2, an exact halving. total = n * rows * (cols / 4) * (c / 4).
// Flags as dwc_forward, plus 4: flip the taps (the stride-1 input gradient
// is this forward of d_y with the flipped filter). With stride 2, the input
// gradient of 4 input pixels ix0..ix0+3 (ix0 % 4 == 0), ox0 = ix0 / 2 and a
// row's weights w0..w2 is
//   dx[ix0]   = d[ox0] w1,            dx[ix0+1] = d[ox0+1] w0 + d[ox0] w2,
//   dx[ix0+2] = d[ox0+1] w1,          dx[ix0+3] = d[ox0+2] w0 + d[ox0+1] w2,
// summed over the rows ky with iy + 1 - ky = 2 oy (d = d_y row oy).
fn cld(rowb: u32, ix: i32, w: u32, c4: u32, cq: u32) -> vec4<f32> {
    if (ix < 0 || ix >= i32(w)) { return vec4<f32>(0.0); }
    return cx[(rowb + u32(ix)) * c4 + cq];
}

fn ctap(ky: u32, kx: u32, flip: bool, c4: u32, cq: u32) -> vec4<f32> {
    if (flip) { return cw[((2u - ky) * 3u + (2u - kx)) * c4 + cq]; }
    return cw[(ky * 3u + kx) * c4 + cq];
}

@compute @workgroup_size(WG)
fn dwc3_forward_x4(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = flat_index(gid, nwg);
    if (i >= p.total) { return; }
    let c4 = p.c / 4u;
    let cq = i % c4;
    let seg = i / c4;
    let segs = p.ow / 4u;
    let ox0 = (seg % segs) * 4u;
    let oy = (seg / segs) % p.oh;
    let n = seg / (segs * p.oh);
    let flip = (p.flags & FLAG_FLIP) != 0u;
    var a0 = vec4<f32>(0.0);
    var a1 = vec4<f32>(0.0);
    var a2 = vec4<f32>(0.0);
    var a3 = vec4<f32>(0.0);
    for (var ky = 0u; ky < 3u; ky += 1u) {
        let iy = i32(oy * p.stride + ky) - 1;
        if (iy < 0 || iy >= i32(p.h)) { continue; }
        let rowb = (n * p.h + u32(iy)) * p.w;
        let w0 = ctap(ky, 0u, flip, c4, cq);
        let w1 = ctap(ky, 1u, flip, c4, cq);
        let w2 = ctap(ky, 2u, flip, c4, cq);
        if (p.stride == 1u) {
            let b = i32(ox0) - 1;
            let x0 = cld(rowb, b, p.w, c4, cq);
            let x1 = cld(rowb, b + 1, p.w, c4, cq);
            let x2 = cld(rowb, b + 2, p.w, c4, cq);
            let x3 = cld(rowb, b + 3, p.w, c4, cq);
            let x4 = cld(rowb, b + 4, p.w, c4, cq);
            let x5 = cld(rowb, b + 5, p.w, c4, cq);
            a0 = fma(x0, w0, fma(x1, w1, fma(x2, w2, a0)));
            a1 = fma(x1, w0, fma(x2, w1, fma(x3, w2, a1)));
            a2 = fma(x2, w0, fma(x3, w1, fma(x4, w2, a2)));
            a3 = fma(x3, w0, fma(x4, w1, fma(x5, w2, a3)));
        } else {
            let b = 2 * i32(ox0) - 1;
            let x0 = cld(rowb, b, p.w, c4, cq);
            let x1 = cld(rowb, b + 1, p.w, c4, cq);
            let x2 = cld(rowb, b + 2, p.w, c4, cq);
            let x3 = cld(rowb, b + 3, p.w, c4, cq);
            let x4 = cld(rowb, b + 4, p.w, c4, cq);
            let x5 = cld(rowb, b + 5, p.w, c4, cq);
            let x6 = cld(rowb, b + 6, p.w, c4, cq);
            let x7 = cld(rowb, b + 7, p.w, c4, cq);
            let x8 = cld(rowb, b + 8, p.w, c4, cq);
            a0 = fma(x0, w0, fma(x1, w1, fma(x2, w2, a0)));
            a1 = fma(x2, w0, fma(x3, w1, fma(x4, w2, a1)));
            a2 = fma(x4, w0, fma(x5, w1, fma(x6, w2, a2)));
            a3 = fma(x6, w0, fma(x7, w1, fma(x8, w2, a3)));
        }
    }
    var bias = vec4<f32>(0.0);
    if ((p.flags & FLAG_BIAS) != 0u) { bias = cb[cq]; }
    let relu6 = (p.flags & FLAG_RELU6) != 0u;
    let ob = ((n * p.oh + oy) * p.ow + ox0) * c4 + cq;
    var y0 = a0 + bias;
    var y1 = a1 + bias;
    var y2 = a2 + bias;
    var y3 = a3 + bias;
    if (relu6) {
        y0 = clamp(y0, vec4<f32>(0.0), vec4<f32>(6.0));
        y1 = clamp(y1, vec4<f32>(0.0), vec4<f32>(6.0));
        y2 = clamp(y2, vec4<f32>(0.0), vec4<f32>(6.0));
        y3 = clamp(y3, vec4<f32>(0.0), vec4<f32>(6.0));
    }
    cy[ob] = y0;
    cy[ob + c4] = y1;
    cy[ob + 2u * c4] = y2;
    cy[ob + 3u * c4] = y3;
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
    if ((p.flags & FLAG_BIAS) != 0u) { a0 = a0 + cb[cq]; }  // (never set: keeps the 4 bindings of the family)
    let ob = ((n * p.h + iy) * p.w + ix0) * c4 + cq;
    cy[ob] = a0;
    cy[ob + c4] = a1;
    cy[ob + 2u * c4] = a2;
    cy[ob + 3u * c4] = a3;
}
