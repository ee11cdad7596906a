// Convolution family (see src/ops/conv.rs). All tensors f32 NCHW, weights OIHW.
//
// Three "core" operations, from which conv2d and conv_transpose2d are built:
//   fwd:         y[n,o,oy,ox]  = b[o] + sum_{c,ky,kx} x[n,c,oy*s-p+ky,ox*s-p+kx] w[o,c,ky,kx]
//   bwd_input:   dx[n,c,iy,ix] = b[c] + sum_{o,ky,kx : iy = oy*s-p+ky, ix = ox*s-p+kx} dy[n,o,oy,ox] w[o,c,ky,kx]
//   bwd_weight:  dw[o,c,ky,kx] = sum_{n,oy,ox} dy[n,o,oy,ox] x[n,c,oy*s-p+ky,ox*s-p+kx]
// Shapes in the params: x / dx is [n, c, h, w], y / dy is [n, o, oh, ow], kernel k.
//
// Every 1-D kernel computes i = gid.x + gid.y * nwg.x * WG and returns when i >= total.
// General kernels: one output per invocation. Fast kernels (vec4 rows, register tiles,
// no workgroup memory, no barriers) for 3x3 stride 1 pad 1 and 2x2 stride 2 pad 0.
// Weight-gradient kernels write partial sums over a range of images / rows; a fixed-order
// reduce (reduce_parts) adds them, so the results are deterministic.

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

override WG: u32 = 64;

@group(0) @binding(0) var<uniform> p: ConvParams;

const FLAG_BIAS: u32 = 1u;
const FLAG_TRANSPOSE: u32 = 2u;
const FLAG_FLIP: u32 = 4u;

fn hsum(v: vec4<f32>) -> f32 {
    return (v.x + v.y) + (v.z + v.w);
}

// ---------------------------------------------------------------------------
// conv_fwd_general: 4 output channels of one y pixel per invocation, any k,
// stride and pad: each x tap is loaded once for the 4 channels, whose weights
// are one vec4 of the repacked wp[c][ky][kx][opad] (opad = p.opad, a
// multiple of 4, zero-padded). total = n * (opad / 4) * oh * ow, in the order
// (n, o-block, oy, ox).
@group(0) @binding(1) var<storage, read> gf_x: array<f32>;
@group(0) @binding(2) var<storage, read> gf_wp: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> gf_b: array<f32>;
@group(0) @binding(4) var<storage, read_write> gf_y: array<f32>;

@compute @workgroup_size(WG)
fn conv_fwd_general(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= p.total) { return; }
    let ox = i % p.ow;
    var r = i / p.ow;
    let oy = r % p.oh;
    r = r / p.oh;
    let nob = p.opad / 4u;
    let ob = r % nob;
    let n = r / nob;
    let k = p.k;
    var acc = vec4<f32>(0.0);
    let iy0 = i32(oy * p.stride) - i32(p.pad);
    let ix0 = i32(ox * p.stride) - i32(p.pad);
    for (var c = 0u; c < p.c; c += 1u) {
        let xb = (n * p.c + c) * p.h;
        let wb = c * k;
        for (var ky = 0u; ky < k; ky += 1u) {
            let iy = iy0 + i32(ky);
            if (iy < 0 || iy >= i32(p.h)) { continue; }
            let xrow = (xb + u32(iy)) * p.w;
            let wrow = ((wb + ky) * k) * nob + ob;
            for (var kx = 0u; kx < k; kx += 1u) {
                let ix = ix0 + i32(kx);
                if (ix < 0 || ix >= i32(p.w)) { continue; }
                acc = fma(vec4<f32>(gf_x[xrow + u32(ix)]), gf_wp[wrow + kx * nob], acc);
            }
        }
    }
    let plane = p.oh * p.ow;
    let pos = oy * p.ow + ox;
    for (var j = 0u; j < 4u; j += 1u) {
        let o = ob * 4u + j;
        if (o < p.o) {
            var v = acc[j];
            if ((p.flags & FLAG_BIAS) != 0u) { v = v + gf_b[o]; }
            gf_y[(n * p.o + o) * plane + pos] = v;
        }
    }
}

// ---------------------------------------------------------------------------
// conv_bwd_input_general: one dx element per invocation (gather form of the
// transposed convolution). total = n*c*h*w. Optional bias indexed by c.
@group(0) @binding(1) var<storage, read> gi_dy: array<f32>;
@group(0) @binding(2) var<storage, read> gi_w: array<f32>;
@group(0) @binding(3) var<storage, read> gi_b: array<f32>;
@group(0) @binding(4) var<storage, read_write> gi_dx: array<f32>;

@compute @workgroup_size(WG)
fn conv_bwd_input_general(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= p.total) { return; }
    let ix = i % p.w;
    var r = i / p.w;
    let iy = r % p.h;
    r = r / p.h;
    let c = r % p.c;
    let n = r / p.c;
    let k = p.k;
    let s = p.stride;
    var acc = 0.0;
    if ((p.flags & FLAG_BIAS) != 0u) { acc = gi_b[c]; }
    // Only the taps with (i + pad - k) a multiple of the stride reach an
    // output: ky = (iy + pad) % s, + s, ...; later taps reach earlier rows.
    let plane = p.oh * p.ow;
    for (var ky = (iy + p.pad) % s; ky < k; ky += s) {
        let ty = i32(iy + p.pad) - i32(ky);
        if (ty < 0) { break; }
        let oy = u32(ty) / s;
        if (oy >= p.oh) { continue; }
        for (var kx = (ix + p.pad) % s; kx < k; kx += s) {
            let tx = i32(ix + p.pad) - i32(kx);
            if (tx < 0) { break; }
            let ox = u32(tx) / s;
            if (ox >= p.ow) { continue; }
            let d0 = n * p.o * plane + oy * p.ow + ox;
            let w0 = (c * k + ky) * k + kx;
            let wstep = p.c * k * k;
            for (var o = 0u; o < p.o; o += 1u) {
                acc = fma(gi_dy[d0 + o * plane], gi_w[w0 + o * wstep], acc);
            }
        }
    }
    gi_dx[i] = acc;
}

// ---------------------------------------------------------------------------
// conv_bwd_weight_general: partial weight gradients over image groups.
// total = parts*o*c*k*k; part q covers images [q*nper, min((q+1)*nper, n)).
// part layout [parts][o][c][k][k].
@group(0) @binding(1) var<storage, read> gw_x: array<f32>;
@group(0) @binding(2) var<storage, read> gw_dy: array<f32>;
@group(0) @binding(3) var<storage, read_write> gw_part: array<f32>;

@compute @workgroup_size(WG)
fn conv_bwd_weight_general(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= p.total) { return; }
    let k = p.k;
    let kx = i % k;
    var r = i / k;
    let ky = r % k;
    r = r / k;
    let c = r % p.c;
    r = r / p.c;
    let o = r % p.o;
    let q = r / p.o;
    let n0 = q * p.nper;
    let n1 = min(n0 + p.nper, p.n);
    var acc = 0.0;
    for (var n = n0; n < n1; n += 1u) {
        for (var oy = 0u; oy < p.oh; oy += 1u) {
            let iy = i32(oy * p.stride + ky) - i32(p.pad);
            if (iy < 0 || iy >= i32(p.h)) { continue; }
            let drow = ((n * p.o + o) * p.oh + oy) * p.ow;
            let xrow = ((n * p.c + c) * p.h + u32(iy)) * p.w;
            for (var ox = 0u; ox < p.ow; ox += 1u) {
                let ix = i32(ox * p.stride + kx) - i32(p.pad);
                if (ix < 0 || ix >= i32(p.w)) { continue; }
                acc = fma(gw_dy[drow + ox], gw_x[xrow + u32(ix)], acc);
            }
        }
    }
    gw_part[i] = acc;
}

// ---------------------------------------------------------------------------
// bias_grad_partial: part[q][o] = sum over images of group q and all pixels of dy.
// dy is [n, o, oh, ow]; total = parts*o.
@group(0) @binding(1) var<storage, read> gb_dy: array<f32>;
@group(0) @binding(2) var<storage, read_write> gb_part: array<f32>;

@compute @workgroup_size(WG)
fn bias_grad_partial(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= p.total) { return; }
    let o = i % p.o;
    let q = i / p.o;
    let n0 = q * p.nper;
    let n1 = min(n0 + p.nper, p.n);
    let hw = p.oh * p.ow;
    var acc = 0.0;
    for (var n = n0; n < n1; n += 1u) {
        let base = (n * p.o + o) * hw;
        for (var j = 0u; j < hw; j += 1u) {
            acc += gb_dy[base + j];
        }
    }
    gb_part[i] = acc;
}

// ---------------------------------------------------------------------------
// reduce_parts: out[i] = sum_{q < parts} part[q*total + i], q ascending.
@group(0) @binding(1) var<storage, read> rd_part: array<f32>;
@group(0) @binding(2) var<storage, read_write> rd_out: array<f32>;

@compute @workgroup_size(WG)
fn reduce_parts(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= p.total) { return; }
    var acc = 0.0;
    for (var q = 0u; q < p.parts; q += 1u) {
        acc += rd_part[q * p.total + i];
    }
    rd_out[i] = acc;
}

// ---------------------------------------------------------------------------
// repack_weight: wp[c'][ky][kx][o'] (o' padded to opad with zeros) from
//   w[o'][c'][ky][kx]                    (no flags; w is [o, c, k, k]),
//   w[c'][o'][ky][kx]                    (FLAG_TRANSPOSE; w is [c, o, k, k]),
// and with FLAG_FLIP the taps mirrored (k-1-ky, k-1-kx).
// Here p.o = o' count, p.c = c' count. total = c*k*k*opad.
@group(0) @binding(1) var<storage, read> rp_w: array<f32>;
@group(0) @binding(2) var<storage, read_write> rp_out: array<f32>;

@compute @workgroup_size(WG)
fn repack_weight(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= p.total) { return; }
    let k = p.k;
    let o = i % p.opad;
    let r = i / p.opad;
    let kk = r % (k * k);
    let c = r / (k * k);
    var ky = kk / k;
    var kx = kk % k;
    if ((p.flags & FLAG_FLIP) != 0u) {
        ky = k - 1u - ky;
        kx = k - 1u - kx;
    }
    var v = 0.0;
    if (o < p.o) {
        var src = (o * p.c + c) * k * k;
        if ((p.flags & FLAG_TRANSPOSE) != 0u) { src = (c * p.o + o) * k * k; }
        v = rp_w[src + ky * k + kx];
    }
    rp_out[i] = v;
}

// ---------------------------------------------------------------------------
// Fast forward kernels (3x3 s1 p1, and 2x2 s2 p0), dispatched as workgroups
// (ceil(oh*nseg / WG), nob, n): the channel block and image come from the workgroup
// id, so weight loads are uniform (scalar loads on lavapipe). Each invocation owns one output
// row segment of 8 pixels (two vec4, the second masked off at a 4-wide tail) for
// 8 output channels (16 vec4 accumulators). Weights are repacked [c][ky][kx][opad]
// so that one vec4 load feeds four output channels.
@group(0) @binding(1) var<storage, read> fx_x: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> fx_w: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> fx_b: array<f32>;
@group(0) @binding(4) var<storage, read_write> fx_y: array<vec4<f32>>;

// acc[2j + h] += w_j * s_h for j in 0..8 (wa holds channels 0..3, wb 4..7).
fn mac8(acc: ptr<function, array<vec4<f32>, 16>>, wa: vec4<f32>, wb: vec4<f32>, s0: vec4<f32>, s1: vec4<f32>) {
    (*acc)[0] = fma(vec4<f32>(wa.x), s0, (*acc)[0]);
    (*acc)[1] = fma(vec4<f32>(wa.x), s1, (*acc)[1]);
    (*acc)[2] = fma(vec4<f32>(wa.y), s0, (*acc)[2]);
    (*acc)[3] = fma(vec4<f32>(wa.y), s1, (*acc)[3]);
    (*acc)[4] = fma(vec4<f32>(wa.z), s0, (*acc)[4]);
    (*acc)[5] = fma(vec4<f32>(wa.z), s1, (*acc)[5]);
    (*acc)[6] = fma(vec4<f32>(wa.w), s0, (*acc)[6]);
    (*acc)[7] = fma(vec4<f32>(wa.w), s1, (*acc)[7]);
    (*acc)[8] = fma(vec4<f32>(wb.x), s0, (*acc)[8]);
    (*acc)[9] = fma(vec4<f32>(wb.x), s1, (*acc)[9]);
    (*acc)[10] = fma(vec4<f32>(wb.y), s0, (*acc)[10]);
    (*acc)[11] = fma(vec4<f32>(wb.y), s1, (*acc)[11]);
    (*acc)[12] = fma(vec4<f32>(wb.z), s0, (*acc)[12]);
    (*acc)[13] = fma(vec4<f32>(wb.z), s1, (*acc)[13]);
    (*acc)[14] = fma(vec4<f32>(wb.w), s0, (*acc)[14]);
    (*acc)[15] = fma(vec4<f32>(wb.w), s1, (*acc)[15]);
}

// Stores channel co of a segment: y vec4 index idx (first half), idx + 1 (second).
fn fx_store(co: u32, idx: u32, has2: bool, v0: vec4<f32>, v1: vec4<f32>) {
    if (co >= p.o) { return; }
    var b = 0.0;
    if ((p.flags & FLAG_BIAS) != 0u) { b = fx_b[co]; }
    fx_y[idx] = v0 + vec4<f32>(b);
    if (has2) { fx_y[idx + 1u] = v1 + vec4<f32>(b); }
}

fn fx_store_all(acc: ptr<function, array<vec4<f32>, 16>>, co0: u32, idx0: u32, cs: u32, has2: bool) {
    fx_store(co0, idx0, has2, (*acc)[0], (*acc)[1]);
    fx_store(co0 + 1u, idx0 + cs, has2, (*acc)[2], (*acc)[3]);
    fx_store(co0 + 2u, idx0 + 2u * cs, has2, (*acc)[4], (*acc)[5]);
    fx_store(co0 + 3u, idx0 + 3u * cs, has2, (*acc)[6], (*acc)[7]);
    fx_store(co0 + 4u, idx0 + 4u * cs, has2, (*acc)[8], (*acc)[9]);
    fx_store(co0 + 5u, idx0 + 5u * cs, has2, (*acc)[10], (*acc)[11]);
    fx_store(co0 + 6u, idx0 + 6u * cs, has2, (*acc)[12], (*acc)[13]);
    fx_store(co0 + 7u, idx0 + 7u * cs, has2, (*acc)[14], (*acc)[15]);
}

// conv3x3_fast: 3x3, stride 1, pad 1, w % 4 == 0 (so oh = h, ow = w).
// nseg = ceil(w/8), nob = ceil(o/8), opad = 8*nob.
// The tap-row loop keeps a runtime trip count (p.k, = 3): with a constant bound
// NIR unrolls it and the straight-line body spills registers. The boundary rows
// use `continue` rather than select-masked loads; 16 named accumulators and all
// six weight vec4s of a row are loaded before the multiply-adds, rather than an
// array of accumulators (llvmpipe indexes a local array through the stack).
// docs/performance.md, "Choices in the kernels", has the measurements.
@compute @workgroup_size(WG)
fn conv3x3_fast(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let pos = wid.x * WG + lid;
    if (pos >= p.h * p.nseg) { return; }
    let seg = pos % p.nseg;
    let oy = pos / p.nseg;
    let ob = wid.y;
    let n = wid.z;
    let w4 = p.w / 4u;
    let has2 = seg * 8u + 4u < p.w;
    let hasl = seg > 0u;
    let hasr = seg * 8u + 8u < p.w;
    let opad4 = p.opad / 4u;
    var a0 = vec4<f32>(0.0);
    var a1 = vec4<f32>(0.0);
    var a2 = vec4<f32>(0.0);
    var a3 = vec4<f32>(0.0);
    var a4 = vec4<f32>(0.0);
    var a5 = vec4<f32>(0.0);
    var a6 = vec4<f32>(0.0);
    var a7 = vec4<f32>(0.0);
    var a8 = vec4<f32>(0.0);
    var a9 = vec4<f32>(0.0);
    var a10 = vec4<f32>(0.0);
    var a11 = vec4<f32>(0.0);
    var a12 = vec4<f32>(0.0);
    var a13 = vec4<f32>(0.0);
    var a14 = vec4<f32>(0.0);
    var a15 = vec4<f32>(0.0);
    for (var c = 0u; c < p.c; c += 1u) {
        let xc = (n * p.c + c) * p.h;
        for (var ky = 0u; ky < p.k; ky += 1u) {
            let iy = i32(oy + ky) - 1;
            if (iy < 0 || iy >= i32(p.h)) { continue; }
            let wk = (c * 9u + ky * 3u) * opad4 + ob * 2u;
            let xb = (xc + u32(iy)) * w4 + seg * 2u;
            // Unconditional loads (indices stay inside the buffer or are clamped by
            // the bounds checks), masked with select.
            let x0 = fx_x[xb];
            let x1 = select(vec4<f32>(0.0), fx_x[xb + 1u], has2);
            let lft = select(0.0, fx_x[max(xb, 1u) - 1u].w, hasl);
            let rgt = select(0.0, fx_x[xb + 2u].x, hasr);
            let s00 = vec4<f32>(lft, x0.xyz);
            let s01 = vec4<f32>(x0.w, x1.xyz);
            let s10 = x0;
            let s11 = x1;
            let s20 = vec4<f32>(x0.yzw, x1.x);
            let s21 = vec4<f32>(x1.yzw, rgt);
            let w00 = fx_w[wk + 0u * opad4 + 0u];
            let w01 = fx_w[wk + 0u * opad4 + 1u];
            let w10 = fx_w[wk + 1u * opad4 + 0u];
            let w11 = fx_w[wk + 1u * opad4 + 1u];
            let w20 = fx_w[wk + 2u * opad4 + 0u];
            let w21 = fx_w[wk + 2u * opad4 + 1u];
            a0 = fma(vec4<f32>(w00.x), s00, a0);
            a1 = fma(vec4<f32>(w00.x), s01, a1);
            a2 = fma(vec4<f32>(w00.y), s00, a2);
            a3 = fma(vec4<f32>(w00.y), s01, a3);
            a4 = fma(vec4<f32>(w00.z), s00, a4);
            a5 = fma(vec4<f32>(w00.z), s01, a5);
            a6 = fma(vec4<f32>(w00.w), s00, a6);
            a7 = fma(vec4<f32>(w00.w), s01, a7);
            a8 = fma(vec4<f32>(w01.x), s00, a8);
            a9 = fma(vec4<f32>(w01.x), s01, a9);
            a10 = fma(vec4<f32>(w01.y), s00, a10);
            a11 = fma(vec4<f32>(w01.y), s01, a11);
            a12 = fma(vec4<f32>(w01.z), s00, a12);
            a13 = fma(vec4<f32>(w01.z), s01, a13);
            a14 = fma(vec4<f32>(w01.w), s00, a14);
            a15 = fma(vec4<f32>(w01.w), s01, a15);
            a0 = fma(vec4<f32>(w10.x), s10, a0);
            a1 = fma(vec4<f32>(w10.x), s11, a1);
            a2 = fma(vec4<f32>(w10.y), s10, a2);
            a3 = fma(vec4<f32>(w10.y), s11, a3);
            a4 = fma(vec4<f32>(w10.z), s10, a4);
            a5 = fma(vec4<f32>(w10.z), s11, a5);
            a6 = fma(vec4<f32>(w10.w), s10, a6);
            a7 = fma(vec4<f32>(w10.w), s11, a7);
            a8 = fma(vec4<f32>(w11.x), s10, a8);
            a9 = fma(vec4<f32>(w11.x), s11, a9);
            a10 = fma(vec4<f32>(w11.y), s10, a10);
            a11 = fma(vec4<f32>(w11.y), s11, a11);
            a12 = fma(vec4<f32>(w11.z), s10, a12);
            a13 = fma(vec4<f32>(w11.z), s11, a13);
            a14 = fma(vec4<f32>(w11.w), s10, a14);
            a15 = fma(vec4<f32>(w11.w), s11, a15);
            a0 = fma(vec4<f32>(w20.x), s20, a0);
            a1 = fma(vec4<f32>(w20.x), s21, a1);
            a2 = fma(vec4<f32>(w20.y), s20, a2);
            a3 = fma(vec4<f32>(w20.y), s21, a3);
            a4 = fma(vec4<f32>(w20.z), s20, a4);
            a5 = fma(vec4<f32>(w20.z), s21, a5);
            a6 = fma(vec4<f32>(w20.w), s20, a6);
            a7 = fma(vec4<f32>(w20.w), s21, a7);
            a8 = fma(vec4<f32>(w21.x), s20, a8);
            a9 = fma(vec4<f32>(w21.x), s21, a9);
            a10 = fma(vec4<f32>(w21.y), s20, a10);
            a11 = fma(vec4<f32>(w21.y), s21, a11);
            a12 = fma(vec4<f32>(w21.z), s20, a12);
            a13 = fma(vec4<f32>(w21.z), s21, a13);
            a14 = fma(vec4<f32>(w21.w), s20, a14);
            a15 = fma(vec4<f32>(w21.w), s21, a15);
        }
    }
    let cs = p.h * w4;
    let co0 = ob * 8u;
    let idx0 = ((n * p.o + co0) * p.h + oy) * w4 + seg * 2u;
    fx_store(co0 + 0u, idx0 + 0u * cs, has2, a0, a1);
    fx_store(co0 + 1u, idx0 + 1u * cs, has2, a2, a3);
    fx_store(co0 + 2u, idx0 + 2u * cs, has2, a4, a5);
    fx_store(co0 + 3u, idx0 + 3u * cs, has2, a6, a7);
    fx_store(co0 + 4u, idx0 + 4u * cs, has2, a8, a9);
    fx_store(co0 + 5u, idx0 + 5u * cs, has2, a10, a11);
    fx_store(co0 + 6u, idx0 + 6u * cs, has2, a12, a13);
    fx_store(co0 + 7u, idx0 + 7u * cs, has2, a14, a15);
}

// down2x2_fast: 2x2, stride 2, pad 0, w == 2*ow, ow % 4 == 0, h >= 2*oh.
// nseg = ceil(ow/8), nob = ceil(o/8), opad = 8*nob.
@compute @workgroup_size(WG)
fn down2x2_fast(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let pos = wid.x * WG + lid;
    if (pos >= p.oh * p.nseg) { return; }
    let seg = pos % p.nseg;
    let oy = pos / p.nseg;
    let ob = wid.y;
    let n = wid.z;
    let w4 = p.w / 4u;
    let ow4 = p.ow / 4u;
    let has2 = seg * 8u + 4u < p.ow;
    let opad4 = p.opad / 4u;
    var acc: array<vec4<f32>, 16>;
    for (var c = 0u; c < p.c; c += 1u) {
        let xc = (n * p.c + c) * p.h;
        for (var a = 0u; a < 2u; a += 1u) {
            let xb = (xc + 2u * oy + a) * w4 + seg * 4u;
            let r0 = fx_x[xb];
            let r1 = fx_x[xb + 1u];
            let r2 = select(vec4<f32>(0.0), fx_x[xb + 2u], has2);
            let r3 = select(vec4<f32>(0.0), fx_x[xb + 3u], has2);
            let wk = (c * 4u + a * 2u) * opad4 + ob * 2u;
            mac8(&acc, fx_w[wk], fx_w[wk + 1u], vec4<f32>(r0.x, r0.z, r1.x, r1.z), vec4<f32>(r2.x, r2.z, r3.x, r3.z));
            mac8(&acc, fx_w[wk + opad4], fx_w[wk + opad4 + 1u], vec4<f32>(r0.y, r0.w, r1.y, r1.w), vec4<f32>(r2.y, r2.w, r3.y, r3.w));
        }
    }
    let cs = p.oh * ow4;
    fx_store_all(&acc, ob * 8u, ((n * p.o + ob * 8u) * p.oh + oy) * ow4 + seg * 2u, cs, has2);
}

// ---------------------------------------------------------------------------
// up2x2_fast: the bwd_input core (transposed conv) for 2x2, stride 2, pad 0 with
// h == 2*oh, w == 2*ow, ow % 4 == 0. Reads dy [n,o,oh,ow] (fx_x), weights repacked
// [o][a][b][cpad] (fx_w, cpad = opad = 4*nob), bias per c (fx_b), writes dx [n,c,h,w]
// (fx_y). Each invocation: 8 input pixels of one dy row, 4 output channels, all 4 taps
// (32 vec4 accumulators, index (t*4 + j)*2 + half).
fn up_mac(acc: ptr<function, array<vec4<f32>, 32>>, t: u32, wv: vec4<f32>, s0: vec4<f32>, s1: vec4<f32>) {
    let b = t * 8u;
    (*acc)[b] = fma(vec4<f32>(wv.x), s0, (*acc)[b]);
    (*acc)[b + 1u] = fma(vec4<f32>(wv.x), s1, (*acc)[b + 1u]);
    (*acc)[b + 2u] = fma(vec4<f32>(wv.y), s0, (*acc)[b + 2u]);
    (*acc)[b + 3u] = fma(vec4<f32>(wv.y), s1, (*acc)[b + 3u]);
    (*acc)[b + 4u] = fma(vec4<f32>(wv.z), s0, (*acc)[b + 4u]);
    (*acc)[b + 5u] = fma(vec4<f32>(wv.z), s1, (*acc)[b + 5u]);
    (*acc)[b + 6u] = fma(vec4<f32>(wv.w), s0, (*acc)[b + 6u]);
    (*acc)[b + 7u] = fma(vec4<f32>(wv.w), s1, (*acc)[b + 7u]);
}

// Stores one output row (tap row a) of channel j: taps (a,0) and (a,1) interleaved.
fn up_store_row(acc: ptr<function, array<vec4<f32>, 32>>, a: u32, j: u32, idx: u32, has2: bool, b: f32) {
    let e0 = (*acc)[((a * 2u) * 4u + j) * 2u];
    let e1 = (*acc)[((a * 2u) * 4u + j) * 2u + 1u];
    let d0 = (*acc)[((a * 2u + 1u) * 4u + j) * 2u];
    let d1 = (*acc)[((a * 2u + 1u) * 4u + j) * 2u + 1u];
    let bv = vec4<f32>(b);
    fx_y[idx] = vec4<f32>(e0.x, d0.x, e0.y, d0.y) + bv;
    fx_y[idx + 1u] = vec4<f32>(e0.z, d0.z, e0.w, d0.w) + bv;
    if (has2) {
        fx_y[idx + 2u] = vec4<f32>(e1.x, d1.x, e1.y, d1.y) + bv;
        fx_y[idx + 3u] = vec4<f32>(e1.z, d1.z, e1.w, d1.w) + bv;
    }
}

fn up_store(acc: ptr<function, array<vec4<f32>, 32>>, j: u32, co: u32, idx: u32, rs: u32, has2: bool) {
    if (co >= p.c) { return; }
    var b = 0.0;
    if ((p.flags & FLAG_BIAS) != 0u) { b = fx_b[co]; }
    up_store_row(acc, 0u, j, idx, has2, b);
    up_store_row(acc, 1u, j, idx + rs, has2, b);
}

@compute @workgroup_size(WG)
fn up2x2_fast(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let pos = wid.x * WG + lid;
    if (pos >= p.oh * p.nseg) { return; }
    let seg = pos % p.nseg;
    let iy = pos / p.nseg;
    let cb = wid.y;
    let n = wid.z;
    let ow4 = p.ow / 4u;
    let w4 = p.w / 4u;
    let has2 = seg * 8u + 4u < p.ow;
    let cpad4 = p.opad / 4u;
    var acc: array<vec4<f32>, 32>;
    for (var o = 0u; o < p.o; o += 1u) {
        let xb = ((n * p.o + o) * p.oh + iy) * ow4 + seg * 2u;
        let xa = fx_x[xb];
        let xv = select(vec4<f32>(0.0), fx_x[xb + 1u], has2);
        let wk = o * 4u * cpad4 + cb;
        up_mac(&acc, 0u, fx_w[wk], xa, xv);
        up_mac(&acc, 1u, fx_w[wk + cpad4], xa, xv);
        up_mac(&acc, 2u, fx_w[wk + 2u * cpad4], xa, xv);
        up_mac(&acc, 3u, fx_w[wk + 3u * cpad4], xa, xv);
    }
    let co0 = cb * 4u;
    let cs = p.h * w4;
    let idx0 = ((n * p.c + co0) * p.h + 2u * iy) * w4 + seg * 4u;
    up_store(&acc, 0u, co0, idx0, w4, has2);
    up_store(&acc, 1u, co0 + 1u, idx0 + cs, w4, has2);
    up_store(&acc, 2u, co0 + 2u, idx0 + 2u * cs, w4, has2);
    up_store(&acc, 3u, co0 + 3u, idx0 + 3u * cs, w4, has2);
}

// ---------------------------------------------------------------------------
// Fast weight-gradient kernels. Each invocation owns a few output channels o (of dy) and
// one input channel c of x (lanes run over c), all taps, for a range of images and rows
// (a part); accumulators are vec4 over 4 pixels, summed horizontally at the end.
// Dispatched as workgroups (ceil(c / WG), nob, parts). Part q = (image group q / rparts,
// row chunk q % rparts); partial layout [parts][o][c][k][k].
@group(0) @binding(1) var<storage, read> wb_x: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> wb_dy: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> wb_part: array<f32>;

// conv3x3_bwd_weight_col: 3x3, stride 1, pad 1, w % 4 == 0 (dy is [n,o,h,w]).
// Each invocation owns 4 channels o of dy and one channel c of x (lanes run over c), all 9
// taps (36 named vec4 accumulators over 4 pixels, summed horizontally at the end), and walks
// a column strip of 8 pixels down the rows of its part: the three x rows y-1, y, y+1 are
// carried from step to step, so each step loads one new x row (2 vec4 + 2 halo scalars)
// and 8 vec4 of dy for 72 multiply-adds (on lavapipe every load inside a loop is done lane
// by lane, so loaded components per multiply-add is what counts). Dispatched as workgroups
// (ceil(c / WG), nob = ceil(o/4), parts); part q = (image group q / rparts, row chunk q % rparts).
@compute @workgroup_size(WG)
fn conv3x3_bwd_weight_col(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let c = wid.x * WG + lid;
    if (c >= p.c) { return; }
    let ob = wid.y;
    let q = wid.z;
    let n0 = (q / p.rparts) * p.nper;
    let n1 = min(n0 + p.nper, p.n);
    let y0 = (q % p.rparts) * p.rows;
    let y1 = min(y0 + p.rows, p.h);
    let w4 = p.w / 4u;
    let o0 = ob * 4u;
    let ok1 = o0 + 1u < p.o;
    let ok2 = o0 + 2u < p.o;
    let ok3 = o0 + 3u < p.o;
    let cs = p.h * w4;
    var a0_0 = vec4<f32>(0.0);
    var a0_1 = vec4<f32>(0.0);
    var a0_2 = vec4<f32>(0.0);
    var a0_3 = vec4<f32>(0.0);
    var a0_4 = vec4<f32>(0.0);
    var a0_5 = vec4<f32>(0.0);
    var a0_6 = vec4<f32>(0.0);
    var a0_7 = vec4<f32>(0.0);
    var a0_8 = vec4<f32>(0.0);
    var a1_0 = vec4<f32>(0.0);
    var a1_1 = vec4<f32>(0.0);
    var a1_2 = vec4<f32>(0.0);
    var a1_3 = vec4<f32>(0.0);
    var a1_4 = vec4<f32>(0.0);
    var a1_5 = vec4<f32>(0.0);
    var a1_6 = vec4<f32>(0.0);
    var a1_7 = vec4<f32>(0.0);
    var a1_8 = vec4<f32>(0.0);
    var a2_0 = vec4<f32>(0.0);
    var a2_1 = vec4<f32>(0.0);
    var a2_2 = vec4<f32>(0.0);
    var a2_3 = vec4<f32>(0.0);
    var a2_4 = vec4<f32>(0.0);
    var a2_5 = vec4<f32>(0.0);
    var a2_6 = vec4<f32>(0.0);
    var a2_7 = vec4<f32>(0.0);
    var a2_8 = vec4<f32>(0.0);
    var a3_0 = vec4<f32>(0.0);
    var a3_1 = vec4<f32>(0.0);
    var a3_2 = vec4<f32>(0.0);
    var a3_3 = vec4<f32>(0.0);
    var a3_4 = vec4<f32>(0.0);
    var a3_5 = vec4<f32>(0.0);
    var a3_6 = vec4<f32>(0.0);
    var a3_7 = vec4<f32>(0.0);
    var a3_8 = vec4<f32>(0.0);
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
            ma = select(vec4<f32>(0.0), wb_x[mi], true);
            mb = select(vec4<f32>(0.0), wb_x[mi + 1u], true && has2);
            ml = select(0.0, wb_x[max(mi, 1u) - 1u].w, true && hasl);
            mr = select(0.0, wb_x[mi + 2u].x, true && hasr);
            for (var y = y0; y < y1; y += 1u) {
                let ui = xs + min(y + 1u, p.h - 1u) * w4;
                ua = select(vec4<f32>(0.0), wb_x[ui], y + 1u < p.h);
                ub = select(vec4<f32>(0.0), wb_x[ui + 1u], y + 1u < p.h && has2);
                ul = select(0.0, wb_x[max(ui, 1u) - 1u].w, y + 1u < p.h && hasl);
                ur = select(0.0, wb_x[ui + 2u].x, y + 1u < p.h && hasr);
                let db = dc + y * w4 + seg * 2u;
                let d0a = select(vec4<f32>(0.0), wb_dy[db + 0u * cs], true);
                let d0b = select(vec4<f32>(0.0), wb_dy[db + 0u * cs + 1u], true && has2);
                let d1a = select(vec4<f32>(0.0), wb_dy[db + 1u * cs], ok1);
                let d1b = select(vec4<f32>(0.0), wb_dy[db + 1u * cs + 1u], ok1 && has2);
                let d2a = select(vec4<f32>(0.0), wb_dy[db + 2u * cs], ok2);
                let d2b = select(vec4<f32>(0.0), wb_dy[db + 2u * cs + 1u], ok2 && has2);
                let d3a = select(vec4<f32>(0.0), wb_dy[db + 3u * cs], ok3);
                let d3b = select(vec4<f32>(0.0), wb_dy[db + 3u * cs + 1u], ok3 && has2);
                let s00a = vec4<f32>(tl, ta.xyz);
                let s00b = vec4<f32>(ta.w, tb.xyz);
                a0_0 = fma(d0a, s00a, fma(d0b, s00b, a0_0));
                a1_0 = fma(d1a, s00a, fma(d1b, s00b, a1_0));
                a2_0 = fma(d2a, s00a, fma(d2b, s00b, a2_0));
                a3_0 = fma(d3a, s00a, fma(d3b, s00b, a3_0));
                let s01a = ta;
                let s01b = tb;
                a0_1 = fma(d0a, s01a, fma(d0b, s01b, a0_1));
                a1_1 = fma(d1a, s01a, fma(d1b, s01b, a1_1));
                a2_1 = fma(d2a, s01a, fma(d2b, s01b, a2_1));
                a3_1 = fma(d3a, s01a, fma(d3b, s01b, a3_1));
                let s02a = vec4<f32>(ta.yzw, tb.x);
                let s02b = vec4<f32>(tb.yzw, tr);
                a0_2 = fma(d0a, s02a, fma(d0b, s02b, a0_2));
                a1_2 = fma(d1a, s02a, fma(d1b, s02b, a1_2));
                a2_2 = fma(d2a, s02a, fma(d2b, s02b, a2_2));
                a3_2 = fma(d3a, s02a, fma(d3b, s02b, a3_2));
                let s10a = vec4<f32>(ml, ma.xyz);
                let s10b = vec4<f32>(ma.w, mb.xyz);
                a0_3 = fma(d0a, s10a, fma(d0b, s10b, a0_3));
                a1_3 = fma(d1a, s10a, fma(d1b, s10b, a1_3));
                a2_3 = fma(d2a, s10a, fma(d2b, s10b, a2_3));
                a3_3 = fma(d3a, s10a, fma(d3b, s10b, a3_3));
                let s11a = ma;
                let s11b = mb;
                a0_4 = fma(d0a, s11a, fma(d0b, s11b, a0_4));
                a1_4 = fma(d1a, s11a, fma(d1b, s11b, a1_4));
                a2_4 = fma(d2a, s11a, fma(d2b, s11b, a2_4));
                a3_4 = fma(d3a, s11a, fma(d3b, s11b, a3_4));
                let s12a = vec4<f32>(ma.yzw, mb.x);
                let s12b = vec4<f32>(mb.yzw, mr);
                a0_5 = fma(d0a, s12a, fma(d0b, s12b, a0_5));
                a1_5 = fma(d1a, s12a, fma(d1b, s12b, a1_5));
                a2_5 = fma(d2a, s12a, fma(d2b, s12b, a2_5));
                a3_5 = fma(d3a, s12a, fma(d3b, s12b, a3_5));
                let s20a = vec4<f32>(ul, ua.xyz);
                let s20b = vec4<f32>(ua.w, ub.xyz);
                a0_6 = fma(d0a, s20a, fma(d0b, s20b, a0_6));
                a1_6 = fma(d1a, s20a, fma(d1b, s20b, a1_6));
                a2_6 = fma(d2a, s20a, fma(d2b, s20b, a2_6));
                a3_6 = fma(d3a, s20a, fma(d3b, s20b, a3_6));
                let s21a = ua;
                let s21b = ub;
                a0_7 = fma(d0a, s21a, fma(d0b, s21b, a0_7));
                a1_7 = fma(d1a, s21a, fma(d1b, s21b, a1_7));
                a2_7 = fma(d2a, s21a, fma(d2b, s21b, a2_7));
                a3_7 = fma(d3a, s21a, fma(d3b, s21b, a3_7));
                let s22a = vec4<f32>(ua.yzw, ub.x);
                let s22b = vec4<f32>(ub.yzw, ur);
                a0_8 = fma(d0a, s22a, fma(d0b, s22b, a0_8));
                a1_8 = fma(d1a, s22a, fma(d1b, s22b, a1_8));
                a2_8 = fma(d2a, s22a, fma(d2b, s22b, a2_8));
                a3_8 = fma(d3a, s22a, fma(d3b, s22b, a3_8));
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
    let base = ((q * p.o + o0) * p.c + c) * 9u;
    let os = p.c * 9u;
    if (o0 + 0u < p.o) {
        wb_part[base + 0u * os + 0u] = hsum(a0_0);
        wb_part[base + 0u * os + 1u] = hsum(a0_1);
        wb_part[base + 0u * os + 2u] = hsum(a0_2);
        wb_part[base + 0u * os + 3u] = hsum(a0_3);
        wb_part[base + 0u * os + 4u] = hsum(a0_4);
        wb_part[base + 0u * os + 5u] = hsum(a0_5);
        wb_part[base + 0u * os + 6u] = hsum(a0_6);
        wb_part[base + 0u * os + 7u] = hsum(a0_7);
        wb_part[base + 0u * os + 8u] = hsum(a0_8);
    }
    if (o0 + 1u < p.o) {
        wb_part[base + 1u * os + 0u] = hsum(a1_0);
        wb_part[base + 1u * os + 1u] = hsum(a1_1);
        wb_part[base + 1u * os + 2u] = hsum(a1_2);
        wb_part[base + 1u * os + 3u] = hsum(a1_3);
        wb_part[base + 1u * os + 4u] = hsum(a1_4);
        wb_part[base + 1u * os + 5u] = hsum(a1_5);
        wb_part[base + 1u * os + 6u] = hsum(a1_6);
        wb_part[base + 1u * os + 7u] = hsum(a1_7);
        wb_part[base + 1u * os + 8u] = hsum(a1_8);
    }
    if (o0 + 2u < p.o) {
        wb_part[base + 2u * os + 0u] = hsum(a2_0);
        wb_part[base + 2u * os + 1u] = hsum(a2_1);
        wb_part[base + 2u * os + 2u] = hsum(a2_2);
        wb_part[base + 2u * os + 3u] = hsum(a2_3);
        wb_part[base + 2u * os + 4u] = hsum(a2_4);
        wb_part[base + 2u * os + 5u] = hsum(a2_5);
        wb_part[base + 2u * os + 6u] = hsum(a2_6);
        wb_part[base + 2u * os + 7u] = hsum(a2_7);
        wb_part[base + 2u * os + 8u] = hsum(a2_8);
    }
    if (o0 + 3u < p.o) {
        wb_part[base + 3u * os + 0u] = hsum(a3_0);
        wb_part[base + 3u * os + 1u] = hsum(a3_1);
        wb_part[base + 3u * os + 2u] = hsum(a3_2);
        wb_part[base + 3u * os + 3u] = hsum(a3_3);
        wb_part[base + 3u * os + 4u] = hsum(a3_4);
        wb_part[base + 3u * os + 5u] = hsum(a3_5);
        wb_part[base + 3u * os + 6u] = hsum(a3_6);
        wb_part[base + 3u * os + 7u] = hsum(a3_7);
        wb_part[base + 3u * os + 8u] = hsum(a3_8);
    }
}

// w2x2_fast: weight gradient for 2x2, stride 2, pad 0 with w == 2*ow, ow % 4 == 0,
// h >= 2*oh: dw[o,c,a,b] = sum dy[n,o,i,j] x[n,c,2i+a,2j+b]. Each invocation owns 8
// channels o (nob = ceil(o/8)) and one c; one vec4 of 4 dy pixels per step (nseg =
// ow/4); accumulators acc[j*4 + a*2 + b] (32 of the 36).
fn w2_ld(d: ptr<function, array<vec4<f32>, 8>>, j: u32, idx: u32, ok: bool) {
    (*d)[j] = select(vec4<f32>(0.0), wb_dy[idx], ok);
}

fn w2_tap(acc: ptr<function, array<vec4<f32>, 36>>, d: ptr<function, array<vec4<f32>, 8>>, t: u32, s: vec4<f32>) {
    (*acc)[t] = fma((*d)[0], s, (*acc)[t]);
    (*acc)[t + 4u] = fma((*d)[1], s, (*acc)[t + 4u]);
    (*acc)[t + 8u] = fma((*d)[2], s, (*acc)[t + 8u]);
    (*acc)[t + 12u] = fma((*d)[3], s, (*acc)[t + 12u]);
    (*acc)[t + 16u] = fma((*d)[4], s, (*acc)[t + 16u]);
    (*acc)[t + 20u] = fma((*d)[5], s, (*acc)[t + 20u]);
    (*acc)[t + 24u] = fma((*d)[6], s, (*acc)[t + 24u]);
    (*acc)[t + 28u] = fma((*d)[7], s, (*acc)[t + 28u]);
}

fn w2_row(acc: ptr<function, array<vec4<f32>, 36>>, d: ptr<function, array<vec4<f32>, 8>>, t: u32, xb: u32) {
    let r0 = wb_x[xb];
    let r1 = wb_x[xb + 1u];
    w2_tap(acc, d, t, vec4<f32>(r0.x, r0.z, r1.x, r1.z));
    w2_tap(acc, d, t + 1u, vec4<f32>(r0.y, r0.w, r1.y, r1.w));
}

fn w2_out(acc: ptr<function, array<vec4<f32>, 36>>, j: u32, o: u32, base: u32) {
    if (o >= p.o) { return; }
    let b = j * 4u;
    wb_part[base] = hsum((*acc)[b]);
    wb_part[base + 1u] = hsum((*acc)[b + 1u]);
    wb_part[base + 2u] = hsum((*acc)[b + 2u]);
    wb_part[base + 3u] = hsum((*acc)[b + 3u]);
}

@compute @workgroup_size(WG)
fn w2x2_fast(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let c = wid.x * WG + lid;
    if (c >= p.c) { return; }
    let ob = wid.y;
    let q = wid.z;
    let n0 = (q / p.rparts) * p.nper;
    let n1 = min(n0 + p.nper, p.n);
    let y0 = (q % p.rparts) * p.rows;
    let y1 = min(y0 + p.rows, p.oh);
    let w4 = p.w / 4u;
    let ow4 = p.nseg;
    let o0 = ob * 8u;
    let cs = p.oh * ow4;
    var acc: array<vec4<f32>, 36>;
    var d: array<vec4<f32>, 8>;
    for (var n = n0; n < n1; n += 1u) {
        let xc = (n * p.c + c) * p.h;
        let dc = (n * p.o + o0) * p.oh;
        for (var y = y0; y < y1; y += 1u) {
            for (var seg = 0u; seg < ow4; seg += 1u) {
                let db = (dc + y) * ow4 + seg;
                w2_ld(&d, 0u, db, true);
                w2_ld(&d, 1u, db + cs, o0 + 1u < p.o);
                w2_ld(&d, 2u, db + 2u * cs, o0 + 2u < p.o);
                w2_ld(&d, 3u, db + 3u * cs, o0 + 3u < p.o);
                w2_ld(&d, 4u, db + 4u * cs, o0 + 4u < p.o);
                w2_ld(&d, 5u, db + 5u * cs, o0 + 5u < p.o);
                w2_ld(&d, 6u, db + 6u * cs, o0 + 6u < p.o);
                w2_ld(&d, 7u, db + 7u * cs, o0 + 7u < p.o);
                let xb = (xc + 2u * y) * w4 + seg * 2u;
                w2_row(&acc, &d, 0u, xb);
                w2_row(&acc, &d, 2u, xb + w4);
            }
        }
    }
    let base = ((q * p.o + o0) * p.c + c) * 4u;
    let os = p.c * 4u;
    w2_out(&acc, 0u, o0, base);
    w2_out(&acc, 1u, o0 + 1u, base + os);
    w2_out(&acc, 2u, o0 + 2u, base + 2u * os);
    w2_out(&acc, 3u, o0 + 3u, base + 3u * os);
    w2_out(&acc, 4u, o0 + 4u, base + 4u * os);
    w2_out(&acc, 5u, o0 + 5u, base + 5u * os);
    w2_out(&acc, 6u, o0 + 6u, base + 6u * os);
    w2_out(&acc, 7u, o0 + 7u, base + 7u * os);
}

// ---------------------------------------------------------------------------
// conv1x1_fast: 1x1, stride 1, pad 0, h * w % 4 == 0 (the forward, and with
// transposed weights the backward-input). Weights repacked [c][opad] (k = 1,
// opad = 4 * nob). Dispatched as workgroups (ceil(hw / 4 / WG), nob, n): each
// invocation owns 4 pixels (one vec4) of 4 output channels; the channel block
// is uniform per workgroup, so one vec4 weight load feeds 4 vec4 multiply-adds.
@group(0) @binding(1) var<storage, read> c1_x: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> c1_w: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> c1_b: array<f32>;
@group(0) @binding(4) var<storage, read_write> c1_y: array<vec4<f32>>;

fn c1_store(co: u32, idx: u32, v: vec4<f32>) {
    if (co >= p.o) { return; }
    var b = 0.0;
    if ((p.flags & FLAG_BIAS) != 0u) { b = c1_b[co]; }
    c1_y[idx] = v + vec4<f32>(b);
}

@compute @workgroup_size(WG)
fn conv1x1_fast(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let hw4 = (p.h * p.w) / 4u;
    let q = wid.x * WG + lid;
    if (q >= hw4) { return; }
    let ob = wid.y;
    let n = wid.z;
    let opad4 = p.opad / 4u;
    var a0 = vec4<f32>(0.0);
    var a1 = vec4<f32>(0.0);
    var a2 = vec4<f32>(0.0);
    var a3 = vec4<f32>(0.0);
    for (var c = 0u; c < p.c; c += 1u) {
        let xv = c1_x[(n * p.c + c) * hw4 + q];
        let wv = c1_w[c * opad4 + ob];
        a0 = fma(vec4<f32>(wv.x), xv, a0);
        a1 = fma(vec4<f32>(wv.y), xv, a1);
        a2 = fma(vec4<f32>(wv.z), xv, a2);
        a3 = fma(vec4<f32>(wv.w), xv, a3);
    }
    let co = ob * 4u;
    let idx = (n * p.o + co) * hw4 + q;
    c1_store(co, idx, a0);
    c1_store(co + 1u, idx + hw4, a1);
    c1_store(co + 2u, idx + 2u * hw4, a2);
    c1_store(co + 3u, idx + 3u * hw4, a3);
}

// ---------------------------------------------------------------------------
// im2col: cols[r][j] with r = (n * oh + oy) * ow + ox and j = (c * k + ky) * k + kx
// (the flattening of OIHW weights), x[n, c, oy*s-p+ky, ox*s-p+kx] or 0 outside;
// columns j >= c*k*k up to p.opad are 0. One invocation writes the k*k
// columns of one (r, c) (and the zero columns, for the last c): four index
// divisions an invocation, where one a column cost five (llvmpipe divides
// lane by lane). Grid: (ceil(n * oh * ow / WG), c, 1).
@group(0) @binding(1) var<storage, read> im_x: array<f32>;
@group(0) @binding(2) var<storage, read_write> im_cols: array<f32>;

@compute @workgroup_size(WG)
fn im2col(@builtin(global_invocation_id) gid: vec3<u32>) {
    let r = gid.x;
    if (r >= p.n * p.oh * p.ow) { return; }
    let c = gid.y;
    let k = p.k;
    let ox = r % p.ow;
    let t = r / p.ow;
    let oy = t % p.oh;
    let n = t / p.oh;
    let xc = (n * p.c + c) * p.h;
    let base = r * p.opad + c * k * k;
    for (var ky = 0u; ky < k; ky += 1u) {
        let iy = i32(oy * p.stride + ky) - i32(p.pad);
        let row_in = iy >= 0 && iy < i32(p.h);
        let xr = (xc + u32(max(iy, 0))) * p.w;
        for (var kx = 0u; kx < k; kx += 1u) {
            let ix = i32(ox * p.stride + kx) - i32(p.pad);
            var v = 0.0;
            if (row_in && ix >= 0 && ix < i32(p.w)) {
                v = im_x[xr + u32(ix)];
            }
            im_cols[base + ky * k + kx] = v;
        }
    }
    if (c + 1u == p.c) {
        for (var j = p.c * k * k; j < p.opad; j += 1u) {
            im_cols[r * p.opad + j] = 0.0;
        }
    }
}

// col2im (gather form of the adjoint of im2col; overwrites dx):
// dx[n, c, iy, ix] = sum over the taps (ky, kx) that reach an output (oy, ox)
// of d_cols[(n * oh + oy) * ow + ox][(c * k + ky) * k + kx], plus b[c] with
// FLAG_BIAS (a transposed convolution's forward). total = n*c*h*w.
@group(0) @binding(1) var<storage, read> ci_cols: array<f32>;
@group(0) @binding(2) var<storage, read_write> ci_dx: array<f32>;
@group(0) @binding(3) var<storage, read> ci_b: array<f32>;

@compute @workgroup_size(WG)
fn col2im(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= p.total) { return; }
    let ix = i % p.w;
    let iy = (i / p.w) % p.h;
    let c = (i / (p.w * p.h)) % p.c;
    let n = i / (p.w * p.h * p.c);
    let k = p.k;
    let s = p.stride;
    var acc = 0.0;
    for (var ky = (iy + p.pad) % s; ky < k; ky += s) {
        let ty = i32(iy + p.pad) - i32(ky);
        if (ty < 0) { break; }
        let oy = u32(ty) / s;
        if (oy >= p.oh) { continue; }
        for (var kx = (ix + p.pad) % s; kx < k; kx += s) {
            let tx = i32(ix + p.pad) - i32(kx);
            if (tx < 0) { break; }
            let ox = u32(tx) / s;
            if (ox >= p.ow) { continue; }
            acc += ci_cols[((n * p.oh + oy) * p.ow + ox) * p.opad + (c * k + ky) * k + kx];
        }
    }
    if ((p.flags & FLAG_BIAS) != 0u) { acc += ci_b[c]; }
    ci_dx[i] = acc;
}

// ---------------------------------------------------------------------------
// The im2col route of a general convolution (see src/ops/conv.rs): the
// unfolded windows times the weights as one product, which takes the tiled
// matmul kernels. These three passes frame the product.

// pad_weight: OIHW weights w [o, c*k*k] -> wp [o, opad], 0 in the columns
// j >= c*k*k (the padding columns of im2col). total = o * opad.
@group(0) @binding(1) var<storage, read> pw_w: array<f32>;
@group(0) @binding(2) var<storage, read_write> pw_wp: array<f32>;

@compute @workgroup_size(WG)
fn pad_weight(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= p.total) { return; }
    let j = i % p.opad;
    let r = i / p.opad;
    let per = p.c * p.k * p.k;
    pw_wp[i] = select(0.0, pw_w[r * per + min(j, per - 1u)], j < per);
}

// nhwc_to_nchw: x [n, hw, c] (channels last) -> y [n, c, hw]; nchw_to_nhwc:
// the inverse. p.n, p.c, hw = p.h; total = n * c * hw (one per element of y).
@group(0) @binding(1) var<storage, read> tp_x: array<f32>;
@group(0) @binding(2) var<storage, read_write> tp_y: array<f32>;

@compute @workgroup_size(WG)
fn nhwc_to_nchw(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= p.total) { return; }
    let s = i % p.h;
    let c = (i / p.h) % p.c;
    let n = i / (p.h * p.c);
    tp_y[i] = tp_x[(n * p.h + s) * p.c + c];
}

@compute @workgroup_size(WG)
fn nchw_to_nhwc(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= p.total) { return; }
    let c = i % p.c;
    let s = (i / p.c) % p.h;
    let n = i / (p.c * p.h);
    tp_y[i] = tp_x[(n * p.c + c) * p.h + s];
}

// ---------------------------------------------------------------------------
// The layout copies of the product routes for whole vec4s: one invocation
// moves a 4 x 4 block with a handful of index divisions (llvmpipe divides
// lane by lane, and the one-element copies above spend most of their time
// there).

// The vec4 indices a 2x2 copy invocation works from: xi of x[n, c, 2 oy,
// 2 ox0] (its rows are w / 4 vec4 apart), ci of cols[(n oh + oy) ow + ox0][4 c]
// (its rows are c vec4 apart).
struct Quad {
    xi: u32,
    ci: u32,
}

fn quad_of(gid: vec3<u32>) -> Quad {
    let q4 = p.ow / 4u;
    let oy = gid.x / q4;
    let ox0 = (gid.x - oy * q4) * 4u;
    let c = gid.y;
    let n = gid.z;
    let xi = ((n * p.c + c) * p.h + 2u * oy) * (p.w / 4u) + ox0 / 2u;
    return Quad(xi, ((n * p.oh + oy) * p.ow + ox0) * p.c + c);
}

// s2d2x2: im2col for 2x2, stride 2, pad 0 (a space-to-depth copy), with
// w == 2 * ow, ow % 4 == 0 and h >= 2 * oh: cols[(n oh + oy) ow + ox][c 4 +
// ky 2 + kx] = x[n, c, 2 oy + ky, 2 ox + kx]. Grid: (ceil(oh * ow / 4 / WG),
// c, n); invocation gid.x takes the 4 outputs from ox = 4 (gid.x % (ow / 4)).
@group(0) @binding(1) var<storage, read> sd_x: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> sd_cols: array<vec4<f32>>;

@compute @workgroup_size(WG)
fn s2d2x2(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x >= p.oh * (p.ow / 4u)) { return; }
    let q = quad_of(gid);
    let w4 = p.w / 4u;
    let a0 = sd_x[q.xi];
    let a1 = sd_x[q.xi + 1u];
    let b0 = sd_x[q.xi + w4];
    let b1 = sd_x[q.xi + w4 + 1u];
    sd_cols[q.ci] = vec4<f32>(a0.x, a0.y, b0.x, b0.y);
    sd_cols[q.ci + p.c] = vec4<f32>(a0.z, a0.w, b0.z, b0.w);
    sd_cols[q.ci + 2u * p.c] = vec4<f32>(a1.x, a1.y, b1.x, b1.y);
    sd_cols[q.ci + 3u * p.c] = vec4<f32>(a1.z, a1.w, b1.z, b1.w);
}

// d2s2x2: col2im for 2x2, stride 2, pad 0 with h == 2 * oh (a depth-to-space
// copy, plus b[c] with FLAG_BIAS): the inverse of s2d2x2, same grid.
@group(0) @binding(1) var<storage, read> ds_cols: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> ds_dx: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> ds_b: array<f32>;

@compute @workgroup_size(WG)
fn d2s2x2(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x >= p.oh * (p.ow / 4u)) { return; }
    let q = quad_of(gid);
    var bias = 0.0;
    if ((p.flags & FLAG_BIAS) != 0u) { bias = ds_b[gid.y]; }
    let v0 = ds_cols[q.ci] + vec4<f32>(bias);
    let v1 = ds_cols[q.ci + p.c] + vec4<f32>(bias);
    let v2 = ds_cols[q.ci + 2u * p.c] + vec4<f32>(bias);
    let v3 = ds_cols[q.ci + 3u * p.c] + vec4<f32>(bias);
    let w4 = p.w / 4u;
    ds_dx[q.xi] = vec4<f32>(v0.x, v0.y, v1.x, v1.y);
    ds_dx[q.xi + 1u] = vec4<f32>(v2.x, v2.y, v3.x, v3.y);
    ds_dx[q.xi + w4] = vec4<f32>(v0.z, v0.w, v1.z, v1.w);
    ds_dx[q.xi + w4 + 1u] = vec4<f32>(v2.z, v2.w, v3.z, v3.w);
}

// permute4: nhwc_to_nchw (FLAG_TRANSPOSE) or nchw_to_nhwc in 4 x 4 blocks,
// for c % 4 == 0 and hw % 4 == 0 (hw = p.h). Grid: (ceil(hw / 4 / WG), c / 4,
// n); invocation gid.x takes the pixels 4 gid.x .. + 3 of channels 4 gid.y ..
// + 3: their vec4 in the channels-last layout start at (n hw + 4 gid.x) c/4 +
// gid.y, one pixel c/4 apart; in NCHW at (n c + 4 gid.y) hw/4 + gid.x, one
// channel hw/4 apart.
@group(0) @binding(1) var<storage, read> tq_x: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> tq_y: array<vec4<f32>>;

@compute @workgroup_size(WG)
fn permute4(@builtin(global_invocation_id) gid: vec3<u32>) {
    let hw4 = p.h / 4u;
    if (gid.x >= hw4) { return; }
    let c4 = p.c / 4u;
    let cl = (gid.z * p.h + gid.x * 4u) * c4 + gid.y;
    let cf = (gid.z * p.c + gid.y * 4u) * hw4 + gid.x;
    let to_nchw = (p.flags & FLAG_TRANSPOSE) != 0u;
    let xi = select(cf, cl, to_nchw);
    let xs = select(hw4, c4, to_nchw);
    let yi = select(cl, cf, to_nchw);
    let ys = select(c4, hw4, to_nchw);
    let m = transpose(mat4x4<f32>(tq_x[xi], tq_x[xi + xs], tq_x[xi + 2u * xs], tq_x[xi + 3u * xs]));
    tq_y[yi] = m[0];
    tq_y[yi + ys] = m[1];
    tq_y[yi + 2u * ys] = m[2];
    tq_y[yi + 3u * ys] = m[3];
}
