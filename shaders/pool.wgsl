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

// maxpool_forward: one invocation per output element.
@group(0) @binding(1) var<storage, read> mp_x: array<f32>;
@group(0) @binding(2) var<storage, read_write> mp_y: array<f32>;
@group(0) @binding(3) var<storage, read_write> mp_arg: array<u32>;

@compute @workgroup_size(WG)
fn maxpool_forward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    let per_plane = pp.oh * pp.ow;
    if (i >= pp.planes * per_plane) { return; }
    let plane = i / per_plane;
    let r = i - plane * per_plane;
    let oy = r / pp.ow;
    let ox = r - oy * pp.ow;
    // Window [y0, y0 + k) x [x0, x0 + k) in padded coordinates, clipped.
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
    mp_y[i] = best;
    mp_arg[i] = arg;
}

// maxpool_backward: one invocation per input element; gathers d_y from every
// window that covers it (oy, ox ascending) whose argmax is this pixel.
@group(0) @binding(1) var<storage, read> mb_dy: array<f32>;
@group(0) @binding(2) var<storage, read> mb_arg: array<u32>;
@group(0) @binding(3) var<storage, read_write> mb_dx: array<f32>;

@compute @workgroup_size(WG)
fn maxpool_backward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    let per_plane = pp.h * pp.w;
    if (i >= pp.planes * per_plane) { return; }
    let plane = i / per_plane;
    let j = i - plane * per_plane;
    let iy = j / pp.w;
    let ix = j - iy * pp.w;
    // Windows oy with oy*s - pad <= iy < oy*s - pad + k.
    let ty = iy + pp.pad;
    let tx = ix + pp.pad;
    var oy0 = 0u;
    if (ty + 1u > pp.k) { oy0 = (ty + 1u - pp.k + pp.s - 1u) / pp.s; }
    var ox0 = 0u;
    if (tx + 1u > pp.k) { ox0 = (tx + 1u - pp.k + pp.s - 1u) / pp.s; }
    let oy1 = min(ty / pp.s + 1u, pp.oh);
    let ox1 = min(tx / pp.s + 1u, pp.ow);
    let obase = plane * pp.oh * pp.ow;
    var acc = 0.0;
    for (var oy = oy0; oy < oy1; oy = oy + 1u) {
        for (var ox = ox0; ox < ox1; ox = ox + 1u) {
            let o = obase + oy * pp.ow + ox;
            if (mb_arg[o] == j) {
                acc = acc + mb_dy[o];
            }
        }
    }
    mb_dx[i] = acc;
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
