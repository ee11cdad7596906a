// Bilinear upsampling by an integer factor (PyTorch F.interpolate
// mode='bilinear' semantics, align_corners true or false). See src/ops/upsample.rs.
//
// Per axis, output index o maps to the source coordinate
//   src = max(a * o + b, 0)      (a, b from Rust: align_corners true:
//                                 a = (in-1)/(out-1), b = 0; false: a = 1/s,
//                                 b = 0.5/s - 0.5)
//   i0 = floor(src), i1 = min(i0 + 1, in - 1), l1 = src - i0, l0 = 1 - l1.

struct UpParams {
    planes: u32,
    h: u32,
    w: u32,
    oh: u32,
    ow: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
    ay: f32,
    by: f32,
    ax: f32,
    bx: f32,
}

override WG: u32 = 256;

@group(0) @binding(0) var<uniform> up: UpParams;

struct Taps {
    i0: u32,
    i1: u32,
    l0: f32,
    l1: f32,
}

fn taps(o: u32, n_in: u32, a: f32, b: f32) -> Taps {
    let src = max(fma(a, f32(o), b), 0.0);
    let i0 = min(u32(src), n_in - 1u);
    let i1 = min(i0 + 1u, n_in - 1u);
    let l1 = src - f32(i0);
    return Taps(i0, i1, 1.0 - l1, l1);
}

// Each invocation handles a segment of 4 consecutive pixels of one row
// (outputs in the forward, inputs in the backward); the `_v4` entries store
// the segment as one vec4 and need a row length that is a multiple of 4.
const LANES = vec4<i32>(0, 1, 2, 3);

struct Seg {
    valid: bool,
    r: u32,      // row within the plane
    c0: u32,     // first column of the segment
    plane: u32,
    out: u32,    // flat index of the segment's first pixel
}

fn segment(i: u32, rows: u32, cols: u32) -> Seg {
    let segs = (cols + 3u) / 4u;
    let row = i / segs;
    let c0 = (i - row * segs) * 4u;
    let plane = row / rows;
    return Seg(row < up.planes * rows, row - plane * rows, c0, plane, row * cols + c0);
}

@group(0) @binding(1) var<storage, read> uf_x: array<f32>;
@group(0) @binding(2) var<storage, read_write> uf_y: array<f32>;
@group(0) @binding(2) var<storage, read_write> uf_y4: array<vec4<f32>>;

fn upsample_segment(s: Seg) -> vec4<f32> {
    let ty = taps(s.r, up.h, up.ay, up.by);
    let base = s.plane * up.h * up.w;
    let r0 = base + ty.i0 * up.w;
    let r1 = base + ty.i1 * up.w;
    var out = vec4<f32>(0.0);
    for (var k = 0u; k < 4u; k = k + 1u) {
        let tx = taps(min(s.c0 + k, up.ow - 1u), up.w, up.ax, up.bx);
        let top = tx.l0 * uf_x[r0 + tx.i0] + tx.l1 * uf_x[r0 + tx.i1];
        let bot = tx.l0 * uf_x[r1 + tx.i0] + tx.l1 * uf_x[r1 + tx.i1];
        out[k] = ty.l0 * top + ty.l1 * bot;
    }
    return out;
}

// upsample_forward: one invocation per segment of 4 output pixels.
@compute @workgroup_size(WG)
fn upsample_forward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let s = segment(gid.x + gid.y * nwg.x * WG, up.oh, up.ow);
    if (!s.valid) { return; }
    let v = upsample_segment(s);
    for (var k = 0u; k < 4u; k = k + 1u) {
        if (s.c0 + k < up.ow) { uf_y[s.out + k] = v[k]; }
    }
}

@compute @workgroup_size(WG)
fn upsample_forward_v4(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let s = segment(gid.x + gid.y * nwg.x * WG, up.oh, up.ow);
    if (!s.valid) { return; }
    uf_y4[s.out / 4u] = upsample_segment(s);
}

// Weight of output index o on input index i along one axis (0 when untouched;
// l0 + l1 when both taps are i at the last row/column).
fn axis_weight(o: u32, i: u32, n_in: u32, a: f32, b: f32) -> f32 {
    let t = taps(o, n_in, a, b);
    return select(0.0, t.l0, t.i0 == i) + select(0.0, t.l1, t.i1 == i);
}

// Output indices [x, y) that can touch inputs lo..=hi: the inverse map of
// src in [i - 1, i + 1) with a margin of one (weights are computed exactly).
fn out_range(lo: u32, hi: u32, n_out: u32, a: f32, b: f32) -> vec2<u32> {
    if (a <= 0.0) { return vec2<u32>(0u, n_out); }
    let first = floor((f32(lo) - 1.0 - b) / a) - 1.0;
    let last = ceil((f32(hi) + 1.0 - b) / a) + 1.0;
    return vec2<u32>(u32(max(first, 0.0)), u32(clamp(last, 0.0, f32(n_out))));
}

// upsample_backward: one invocation per segment of 4 input pixels (iy, ix0..ix0+3):
// d_x[iy, ix] = sum_oy wy(oy) * (sum_ox wx(ox, ix) * d_y[oy, ox]), oy and ox
// ascending, the two taps of each ox added separately.
@group(0) @binding(1) var<storage, read> ub_dy: array<f32>;
@group(0) @binding(2) var<storage, read_write> ub_dx: array<f32>;
@group(0) @binding(2) var<storage, read_write> ub_dx4: array<vec4<f32>>;

fn upsample_grad_segment(s: Seg) -> vec4<f32> {
    let ry = out_range(s.r, s.r, up.oh, up.ay, up.by);
    let rx = out_range(s.c0, min(s.c0 + 3u, up.w - 1u), up.ow, up.ax, up.bx);
    let obase = s.plane * up.oh * up.ow;
    let c0 = i32(s.c0);
    var acc = vec4<f32>(0.0);
    for (var oy = ry.x; oy < ry.y; oy = oy + 1u) {
        let wy = axis_weight(oy, s.r, up.h, up.ay, up.by);
        if (wy == 0.0) { continue; }
        let row = obase + oy * up.ow;
        var racc = vec4<f32>(0.0);
        for (var ox = rx.x; ox < rx.y; ox = ox + 1u) {
            let t = taps(ox, up.w, up.ax, up.bx);
            let g = ub_dy[row + ox];
            let m0 = LANES == vec4<i32>(i32(t.i0) - c0);
            let m1 = LANES == vec4<i32>(i32(t.i1) - c0);
            racc = racc + select(vec4<f32>(0.0), vec4<f32>(t.l0 * g), m0);
            racc = racc + select(vec4<f32>(0.0), vec4<f32>(t.l1 * g), m1);
        }
        acc = acc + wy * racc;
    }
    return acc;
}

@compute @workgroup_size(WG)
fn upsample_backward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let s = segment(gid.x + gid.y * nwg.x * WG, up.h, up.w);
    if (!s.valid) { return; }
    let v = upsample_grad_segment(s);
    for (var k = 0u; k < 4u; k = k + 1u) {
        if (s.c0 + k < up.w) { ub_dx[s.out + k] = v[k]; }
    }
}

@compute @workgroup_size(WG)
fn upsample_backward_v4(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let s = segment(gid.x + gid.y * nwg.x * WG, up.h, up.w);
    if (!s.valid) { return; }
    ub_dx4[s.out / 4u] = upsample_grad_segment(s);
}

// ---------------------------------------------------------------------------
// Scale-2 fast paths (W % 4 == 0, both align_corners modes), vec4 loads only.
// For s = 2 the taps of outputs 8q..8q+7 lie in input columns 4q-1..4q+4, and
// the outputs touching inputs 4q..4q+3 lie in columns 8q-4..8q+11 (checked for
// every W % 4 == 0 up to 600 in f32; both follow from (W-1)/(2W-1) < 1/2).
// Same per-output arithmetic as the general kernels.

@group(0) @binding(1) var<storage, read> u2_x4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> u2_y4: array<vec4<f32>>;

// Column taps of 4 output columns `oxv` as vectors; d = input column - c + 1
// indexes (l, m.x, m.y, m.z, m.w, r) where m.x is input column c.
struct ColTaps {
    d0: vec4<u32>,
    d1: vec4<u32>,
    l0: vec4<f32>,
    l1: vec4<f32>,
}

fn col_taps(oxv: vec4<u32>, c: u32) -> ColTaps {
    let src = max(fma(vec4<f32>(up.ax), vec4<f32>(oxv), vec4<f32>(up.bx)), vec4<f32>(0.0));
    let wm1 = vec4<u32>(up.w - 1u);
    let i0 = min(vec4<u32>(src), wm1);
    let i1 = min(i0 + vec4<u32>(1u), wm1);
    let l1 = src - vec4<f32>(i0);
    let base = vec4<u32>(1u) - vec4<u32>(c); // wraps; d = i + 1 - c
    return ColTaps(i0 + base, i1 + base, vec4<f32>(1.0) - l1, l1);
}

fn pickv(l: f32, m: vec4<f32>, r: f32, d: vec4<u32>) -> vec4<f32> {
    var v = vec4<f32>(l);
    v = select(v, vec4<f32>(m.x), d == vec4<u32>(1u));
    v = select(v, vec4<f32>(m.y), d == vec4<u32>(2u));
    v = select(v, vec4<f32>(m.z), d == vec4<u32>(3u));
    v = select(v, vec4<f32>(m.w), d == vec4<u32>(4u));
    v = select(v, vec4<f32>(r), d == vec4<u32>(5u));
    return v;
}

struct Row8 {
    a: vec4<f32>,
    b: vec4<f32>,
}

// The 8 values along x of input row `row4` (vec4 index of the row start)
// for outputs 8q..8q+7, interpolated with the column taps ta, tb.
fn row8(row4: u32, q: u32, ta: ColTaps, tb: ColTaps) -> Row8 {
    let m = u2_x4[row4 + q];
    var l = m.x;
    if (q > 0u) { l = u2_x4[row4 + q - 1u].w; }
    var r = m.w;
    if (4u * q + 4u < up.w) { r = u2_x4[row4 + q + 1u].x; }
    let a = ta.l0 * pickv(l, m, r, ta.d0) + ta.l1 * pickv(l, m, r, ta.d1);
    let b = tb.l0 * pickv(l, m, r, tb.d0) + tb.l1 * pickv(l, m, r, tb.d1);
    return Row8(a, b);
}

@compute @workgroup_size(WG)
fn upsample2_forward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    let segs = up.w / 4u; // 8-output segments per output row
    let row = i / segs;   // plane * oh + oy
    if (row >= up.planes * up.oh) { return; }
    let q = i - row * segs;
    let plane = row / up.oh;
    let oy = row - plane * up.oh;
    let ty = taps(oy, up.h, up.ay, up.by);
    let ox = vec4<u32>(8u * q) + vec4<u32>(0u, 1u, 2u, 3u);
    let ta = col_taps(ox, 4u * q);
    let tb = col_taps(ox + vec4<u32>(4u), 4u * q);
    let w4 = up.w / 4u;
    let top = row8((plane * up.h + ty.i0) * w4, q, ta, tb);
    let bot = row8((plane * up.h + ty.i1) * w4, q, ta, tb);
    let o = (row * up.ow + 8u * q) / 4u;
    u2_y4[o] = ty.l0 * top.a + ty.l1 * bot.a;
    u2_y4[o + 1u] = ty.l0 * top.b + ty.l1 * bot.b;
}

@group(0) @binding(1) var<storage, read> u2_dy4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> u2_dx4: array<vec4<f32>>;

// Lane weights of output column ox (as i32, maybe outside the image) onto
// inputs c0..c0+3.
fn col_weight(ox: i32, c0: i32) -> vec4<f32> {
    if (ox < 0 || ox >= i32(up.ow)) { return vec4<f32>(0.0); }
    let t = taps(u32(ox), up.w, up.ax, up.bx);
    let v = select(vec4<f32>(0.0), vec4<f32>(t.l0), LANES == vec4<i32>(i32(t.i0) - c0));
    return v + select(vec4<f32>(0.0), vec4<f32>(t.l1), LANES == vec4<i32>(i32(t.i1) - c0));
}

@compute @workgroup_size(WG)
fn upsample2_backward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    let segs = up.w / 4u;
    let row = i / segs; // plane * h + iy
    if (row >= up.planes * up.h) { return; }
    let q = i - row * segs;
    let plane = row / up.h;
    let iy = row - plane * up.h;
    // Lane weights of the 16 output columns 8q-4 .. 8q+11 onto inputs 4q..4q+3
    // (written out so that they stay in registers).
    let c0 = i32(4u * q);
    let o0 = i32(8u * q) - 4;
    let w0 = col_weight(o0, c0);
    let w1 = col_weight(o0 + 1, c0);
    let w2 = col_weight(o0 + 2, c0);
    let w3 = col_weight(o0 + 3, c0);
    let w4 = col_weight(o0 + 4, c0);
    let w5 = col_weight(o0 + 5, c0);
    let w6 = col_weight(o0 + 6, c0);
    let w7 = col_weight(o0 + 7, c0);
    let w8 = col_weight(o0 + 8, c0);
    let w9 = col_weight(o0 + 9, c0);
    let w10 = col_weight(o0 + 10, c0);
    let w11 = col_weight(o0 + 11, c0);
    let w12 = col_weight(o0 + 12, c0);
    let w13 = col_weight(o0 + 13, c0);
    let w14 = col_weight(o0 + 14, c0);
    let w15 = col_weight(o0 + 15, c0);
    let has_left = q > 0u;
    let has_right = 8u * q + 8u < up.ow;
    let ry = out_range(iy, iy, up.oh, up.ay, up.by);
    let ow4 = up.ow / 4u;
    var acc = vec4<f32>(0.0);
    for (var oy = ry.x; oy < ry.y; oy = oy + 1u) {
        let wy = axis_weight(oy, iy, up.h, up.ay, up.by);
        if (wy == 0.0) { continue; }
        let r4 = (plane * up.oh + oy) * ow4 + 2u * q; // vec4 index of column 8q
        var g0 = vec4<f32>(0.0);
        if (has_left) { g0 = u2_dy4[r4 - 1u]; }
        let g1 = u2_dy4[r4];
        let g2 = u2_dy4[r4 + 1u];
        var g3 = vec4<f32>(0.0);
        if (has_right) { g3 = u2_dy4[r4 + 2u]; }
        var racc = w0 * g0.x + w1 * g0.y + w2 * g0.z + w3 * g0.w;
        racc = racc + w4 * g1.x + w5 * g1.y + w6 * g1.z + w7 * g1.w;
        racc = racc + w8 * g2.x + w9 * g2.y + w10 * g2.z + w11 * g2.w;
        racc = racc + w12 * g3.x + w13 * g3.y + w14 * g3.z + w15 * g3.w;
        acc = acc + wy * racc;
    }
    u2_dx4[row * up.w / 4u + q] = acc;
}
