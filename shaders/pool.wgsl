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
