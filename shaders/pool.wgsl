// Pooling kernels: max pooling with argmax (forward, gather backward) and
// global average pooling. See src/ops/pool.rs.
//
// Max pooling: x [N*C planes, H, W] -> y, argmax [N*C planes, OH, OW].
// argmax holds the flat index iy * W + ix of the maximum within its input
// plane (PyTorch's convention). Padding counts as -inf: the window scan only
// visits in-image pixels, in row-major order, keeping the first maximum
// (a later value replaces it only when strictly greater, or NaN).

struct PoolParams {
    planes: u32,
    h: u32,
    w: u32,
    oh: u32,
    ow: u32,
    k: u32,
    s: u32,
    pad: u32,
}

override WG: u32 = 256;

@group(0) @binding(0) var<uniform> pp: PoolParams;

// Each invocation handles a segment of 4 consecutive pixels of one row
// (outputs in the forward, inputs in the backward); the `_v4` entries store
// the segment as one vec4 and need a row length that is a multiple of 4.
const LANES = vec4<u32>(0u, 1u, 2u, 3u);

@group(0) @binding(1) var<storage, read> mp_x: array<f32>;
@group(0) @binding(2) var<storage, read_write> mp_y: array<f32>;
@group(0) @binding(3) var<storage, read_write> mp_arg: array<u32>;
@group(0) @binding(2) var<storage, read_write> mp_y4: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> mp_arg4: array<vec4<u32>>;

struct Seg {
    valid: bool,
    row: u32,   // plane * rows + r: the segment's row in the flat tensor
    r: u32,     // row within the plane
    c0: u32,    // first column of the segment
    plane: u32,
}

fn segment(i: u32, rows: u32, cols: u32) -> Seg {
    let segs = (cols + 3u) / 4u;
    let row = i / segs;
    let c0 = (i - row * segs) * 4u;
    let plane = row / rows;
    return Seg(row < pp.planes * rows, row, row - plane * rows, c0, plane);
}

struct MaxOut {
    y: vec4<f32>,
    arg: vec4<u32>,
}

// The max and argmax of output pixel (oy, ox) of plane `plane`.
fn window_max(plane: u32, oy: u32, ox: u32) -> vec2<u32> {
    // Window [y0, y1) x [x0, x1) clipped to the image (padding is -inf).
    let ys = i32(oy * pp.s) - i32(pp.pad);
    let xs = i32(ox * pp.s) - i32(pp.pad);
    let y0 = u32(max(ys, 0));
    let x0 = u32(max(xs, 0));
    let y1 = u32(min(ys + i32(pp.k), i32(pp.h)));
    let x1 = u32(min(xs + i32(pp.k), i32(pp.w)));
    let base = plane * pp.h * pp.w;
    // Start from the first in-image pixel (the same as starting from -inf).
    var arg = y0 * pp.w + x0;
    var best = mp_x[base + arg];
    for (var iy = y0; iy < y1; iy = iy + 1u) {
        for (var ix = x0; ix < x1; ix = ix + 1u) {
            let j = iy * pp.w + ix;
            let v = mp_x[base + j];
            if (v > best || v != v) {
                best = v;
                arg = j;
            }
        }
    }
    return vec2<u32>(bitcast<u32>(best), arg);
}

fn maxpool_segment(s: Seg) -> MaxOut {
    var out: MaxOut;
    for (var k = 0u; k < 4u; k = k + 1u) {
        let ox = min(s.c0 + k, pp.ow - 1u);
        let m = window_max(s.plane, s.r, ox);
        out.y[k] = bitcast<f32>(m.x);
        out.arg[k] = m.y;
    }
    return out;
}

// maxpool_forward: one invocation per segment of 4 output pixels.
@compute @workgroup_size(WG)
fn maxpool_forward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let s = segment(gid.x + gid.y * nwg.x * WG, pp.oh, pp.ow);
    if (!s.valid) { return; }
    let m = maxpool_segment(s);
    let o = s.row * pp.ow + s.c0;
    for (var k = 0u; k < 4u; k = k + 1u) {
        if (s.c0 + k < pp.ow) {
            mp_y[o + k] = m.y[k];
            mp_arg[o + k] = m.arg[k];
        }
    }
}

@compute @workgroup_size(WG)
fn maxpool_forward_v4(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let s = segment(gid.x + gid.y * nwg.x * WG, pp.oh, pp.ow);
    if (!s.valid) { return; }
    let m = maxpool_segment(s);
    let o = (s.row * pp.ow + s.c0) / 4u;
    mp_y4[o] = m.y;
    mp_arg4[o] = m.arg;
}

// maxpool_backward: one invocation per segment of 4 input pixels; each pixel
// gathers d_y from every window covering it (oy, ox ascending) whose argmax
// is that pixel.
@group(0) @binding(1) var<storage, read> mb_dy: array<f32>;
@group(0) @binding(2) var<storage, read> mb_arg: array<u32>;
@group(0) @binding(3) var<storage, read_write> mb_dx: array<f32>;
@group(0) @binding(3) var<storage, read_write> mb_dx4: array<vec4<f32>>;

// First window index o with o*s - pad + k > i, i.e. covering i or later.
fn first_window(i: u32) -> u32 {
    let t = i + pp.pad;
    if (t + 1u > pp.k) { return (t + 1u - pp.k + pp.s - 1u) / pp.s; }
    return 0u;
}

fn maxpool_grad_segment(s: Seg) -> vec4<f32> {
    let oy0 = first_window(s.r);
    let oy1 = min((s.r + pp.pad) / pp.s + 1u, pp.oh);
    let ox0 = first_window(s.c0);
    let last = min(s.c0 + 3u, pp.w - 1u);
    let ox1 = min((last + pp.pad) / pp.s + 1u, pp.ow);
    let j = vec4<u32>(s.r * pp.w + s.c0) + LANES;
    let obase = s.plane * pp.oh * pp.ow;
    var acc = vec4<f32>(0.0);
    for (var oy = oy0; oy < oy1; oy = oy + 1u) {
        for (var ox = ox0; ox < ox1; ox = ox + 1u) {
            let o = obase + oy * pp.ow + ox;
            acc = acc + select(vec4<f32>(0.0), vec4<f32>(mb_dy[o]), vec4<u32>(mb_arg[o]) == j);
        }
    }
    return acc;
}

@compute @workgroup_size(WG)
fn maxpool_backward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let s = segment(gid.x + gid.y * nwg.x * WG, pp.h, pp.w);
    if (!s.valid) { return; }
    let acc = maxpool_grad_segment(s);
    let o = s.row * pp.w + s.c0;
    for (var k = 0u; k < 4u; k = k + 1u) {
        if (s.c0 + k < pp.w) { mb_dx[o + k] = acc[k]; }
    }
}

@compute @workgroup_size(WG)
fn maxpool_backward_v4(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let s = segment(gid.x + gid.y * nwg.x * WG, pp.h, pp.w);
    if (!s.valid) { return; }
    mb_dx4[(s.row * pp.w + s.c0) / 4u] = maxpool_grad_segment(s);
}

// 2x2 / stride 2 / no padding fast paths (W % 8 == 0): vec4 loads and stores
// only; the same scan order and tie rule as the general kernels.
@group(0) @binding(1) var<storage, read> mp2_x4: array<vec4<f32>>;

@compute @workgroup_size(WG)
fn maxpool2_forward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    let segs = pp.ow / 4u;
    let row = i / segs; // plane * oh + oy
    if (row >= pp.planes * pp.oh) { return; }
    let q = i - row * segs;
    let plane = row / pp.oh;
    let oy = row - plane * pp.oh;
    let w4 = pp.w / 4u;
    let r0 = (plane * pp.h + 2u * oy) * w4 + 2u * q;
    let r1 = r0 + w4;
    let a0 = mp2_x4[r0];
    let b0 = mp2_x4[r0 + 1u];
    let a1 = mp2_x4[r1];
    let b1 = mp2_x4[r1 + 1u];
    // Window k of the 4 outputs: columns 8q + 2k, 8q + 2k + 1 of rows 2oy, 2oy + 1.
    let j00 = vec4<u32>(2u * oy * pp.w + 8u * q) + 2u * LANES;
    var best = vec4<f32>(a0.x, a0.z, b0.x, b0.z);
    var arg = j00;
    let v01 = vec4<f32>(a0.y, a0.w, b0.y, b0.w);
    let v10 = vec4<f32>(a1.x, a1.z, b1.x, b1.z);
    let v11 = vec4<f32>(a1.y, a1.w, b1.y, b1.w);
    var take = v01 > best | v01 != v01;
    best = select(best, v01, take);
    arg = select(arg, j00 + vec4<u32>(1u), take);
    take = v10 > best | v10 != v10;
    best = select(best, v10, take);
    arg = select(arg, j00 + vec4<u32>(pp.w), take);
    take = v11 > best | v11 != v11;
    best = select(best, v11, take);
    arg = select(arg, j00 + vec4<u32>(pp.w + 1u), take);
    let o = row * segs + q;
    mp_y4[o] = best;
    mp_arg4[o] = arg;
}

@group(0) @binding(1) var<storage, read> mb2_dy4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> mb2_arg4: array<vec4<u32>>;

// One invocation per 8 input pixels (iy, 8q..8q+7), covered by windows
// (iy / 2, 4q..4q+3) when iy < 2 * OH.
@compute @workgroup_size(WG)
fn maxpool2_backward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    let segs = pp.w / 8u;
    let row = i / segs; // plane * h + iy
    if (row >= pp.planes * pp.h) { return; }
    let q = i - row * segs;
    let plane = row / pp.h;
    let iy = row - plane * pp.h;
    var e = vec4<f32>(0.0);
    var d = vec4<f32>(0.0);
    let oy = iy / 2u;
    if (oy < pp.oh) {
        let o = (plane * pp.oh + oy) * (pp.ow / 4u) + q;
        let g = mb2_dy4[o];
        let a = mb2_arg4[o];
        let je = vec4<u32>(iy * pp.w + 8u * q) + 2u * LANES;
        e = select(vec4<f32>(0.0), g, a == je);
        d = select(vec4<f32>(0.0), g, a == je + vec4<u32>(1u));
    }
    let out = row * (pp.w / 4u) + 2u * q;
    mb_dx4[out] = vec4<f32>(e.x, d.x, e.y, d.y);
    mb_dx4[out + 1u] = vec4<f32>(e.z, d.z, e.w, d.w);
}

// 3x3 / stride 2 / pad 1 fast paths (W % 8 == 0, so OW = W / 2): vec4 loads
// and stores only; the same scan order and tie rule as the general kernels.
// Output ox reads columns 2ox-1, 2ox, 2ox+1 of rows 2oy-1, 2oy, 2oy+1.

fn take_max(best: ptr<function, vec4<f32>>, arg: ptr<function, vec4<u32>>, v: vec4<f32>, j: vec4<u32>, valid: vec4<bool>) {
    let take = valid & ((v > *best) | (v != v));
    *best = select(*best, v, take);
    *arg = select(*arg, j, take);
}

@compute @workgroup_size(WG)
fn maxpool3_forward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    let segs = pp.ow / 4u;
    let row = i / segs; // plane * oh + oy
    if (row >= pp.planes * pp.oh) { return; }
    let q = i - row * segs;
    let plane = row / pp.oh;
    let oy = row - plane * pp.oh;
    let w4 = pp.w / 4u;
    let has_left = q > 0u;
    let left_ok = vec4<bool>(has_left, true, true, true);
    let all_ok = vec4<bool>(true);
    // Column of the middle tap of each lane's window, and the row range.
    let cmid = vec4<u32>(8u * q) + 2u * LANES;
    let y0 = max(i32(2u * oy) - 1, 0);
    let y1 = min(i32(2u * oy) + 2, i32(pp.h));
    var best = vec4<f32>(0.0);
    var arg = vec4<u32>(0u);
    for (var y = y0; y < y1; y = y + 1) {
        let r4 = (plane * pp.h + u32(y)) * w4 + 2u * q;
        let a = mp2_x4[r4];
        let b = mp2_x4[r4 + 1u];
        var lw = a.x; // placeholder for the invalid left tap of lane 0 when q == 0
        if (has_left) { lw = mp2_x4[r4 - 1u].w; }
        let left = vec4<f32>(lw, a.y, a.w, b.y);
        let mid = vec4<f32>(a.x, a.z, b.x, b.z);
        let right = vec4<f32>(a.y, a.w, b.y, b.w);
        let jm = vec4<u32>(u32(y) * pp.w) + cmid;
        if (y == y0) {
            // Start from each lane's first in-image pixel (as from -inf).
            best = select(mid, left, left_ok);
            arg = select(jm, jm - vec4<u32>(1u), left_ok);
        }
        take_max(&best, &arg, left, jm - vec4<u32>(1u), left_ok);
        take_max(&best, &arg, mid, jm, all_ok);
        take_max(&best, &arg, right, jm + vec4<u32>(1u), all_ok);
    }
    let o = row * segs + q;
    mp_y4[o] = best;
    mp_arg4[o] = arg;
}

// One invocation per 8 input pixels (iy, 8q..8q+7). Even columns 8q+2k lie in
// window 4q+k; odd columns 8q+2k+1 in windows 4q+k and 4q+k+1. Even rows lie
// in window row iy/2, odd rows in (iy-1)/2 and (iy+1)/2. Summed in ascending
// (oy, ox) order like the general kernel.
@compute @workgroup_size(WG)
fn maxpool3_backward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    let segs = pp.w / 8u;
    let row = i / segs; // plane * h + iy
    if (row >= pp.planes * pp.h) { return; }
    let q = i - row * segs;
    let plane = row / pp.h;
    let iy = row - plane * pp.h;
    let ow4 = pp.ow / 4u;
    let has_right = 4u * q + 4u < pp.ow;
    let je = vec4<u32>(iy * pp.w + 8u * q) + 2u * LANES;
    let jo = je + vec4<u32>(1u);
    var e = vec4<f32>(0.0);
    var d = vec4<f32>(0.0);
    let oy0 = iy / 2u; // (iy - 1) / 2 for odd iy, iy / 2 for even
    let oy1 = min((iy + 1u) / 2u + 1u, pp.oh);
    for (var oy = oy0; oy < oy1; oy = oy + 1u) {
        let o = (plane * pp.oh + oy) * ow4 + q;
        let g = mb2_dy4[o];
        let a = mb2_arg4[o];
        var gn = 0.0;
        var an = 0xffffffffu;
        if (has_right) {
            gn = mb2_dy4[o + 1u].x;
            an = mb2_arg4[o + 1u].x;
        }
        e = e + select(vec4<f32>(0.0), g, a == je);
        d = d + select(vec4<f32>(0.0), g, a == jo);
        d = d + select(vec4<f32>(0.0), vec4<f32>(g.y, g.z, g.w, gn), vec4<u32>(a.y, a.z, a.w, an) == jo);
    }
    let out = row * (pp.w / 4u) + 2u * q;
    mb_dx4[out] = vec4<f32>(e.x, d.x, e.y, d.y);
    mb_dx4[out + 1u] = vec4<f32>(e.z, d.z, e.w, d.w);
}

// Global average pooling over each plane of hw elements.
struct GapParams {
    planes: u32,
    hw: u32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> gp: GapParams;
@group(0) @binding(1) var<storage, read> gap_in: array<f32>;
@group(0) @binding(2) var<storage, read_write> gap_out: array<f32>;

// gap_forward: y[plane] = (sum_{s < hw} x[plane*hw + s], in order) / hw.
@compute @workgroup_size(WG)
fn gap_forward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= gp.planes) { return; }
    let base = i * gp.hw;
    var acc = 0.0;
    for (var s = 0u; s < gp.hw; s = s + 1u) {
        acc = acc + gap_in[base + s];
    }
    gap_out[i] = acc / f32(gp.hw);
}

// gap_backward: d_x[plane*hw + s] = d_y[plane] / hw; one invocation per d_x element.
@compute @workgroup_size(WG)
fn gap_backward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= gp.planes * gp.hw) { return; }
    gap_out[i] = gap_in[i / gp.hw] / f32(gp.hw);
}

// gap_backward_v4 (hw % 4 == 0): 4 vec4 of d_x per invocation.
@group(0) @binding(2) var<storage, read_write> gap_out4: array<vec4<f32>>;

@compute @workgroup_size(WG)
fn gap_backward_v4(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let b = (gid.x + gid.y * nwg.x * WG) * 4u;
    let n4 = gp.planes * gp.hw / 4u;
    for (var k = 0u; k < 4u; k = k + 1u) {
        let j = b + k;
        if (j < n4) { gap_out4[j] = vec4<f32>(gap_in[(4u * j) / gp.hw] / f32(gp.hw)); }
    }
}
