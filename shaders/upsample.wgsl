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

// upsample_forward: one invocation per output element.
@group(0) @binding(1) var<storage, read> uf_x: array<f32>;
@group(0) @binding(2) var<storage, read_write> uf_y: array<f32>;

@compute @workgroup_size(WG)
fn upsample_forward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    let per_plane = up.oh * up.ow;
    if (i >= up.planes * per_plane) { return; }
    let plane = i / per_plane;
    let r = i - plane * per_plane;
    let oy = r / up.ow;
    let ox = r - oy * up.ow;
    let ty = taps(oy, up.h, up.ay, up.by);
    let tx = taps(ox, up.w, up.ax, up.bx);
    let base = plane * up.h * up.w;
    let r0 = base + ty.i0 * up.w;
    let r1 = base + ty.i1 * up.w;
    let top = tx.l0 * uf_x[r0 + tx.i0] + tx.l1 * uf_x[r0 + tx.i1];
    let bot = tx.l0 * uf_x[r1 + tx.i0] + tx.l1 * uf_x[r1 + tx.i1];
    uf_y[i] = ty.l0 * top + ty.l1 * bot;
}

// Weight of output index o on input index i along one axis (0 when untouched;
// l0 + l1 when both taps are i at the last row/column).
fn axis_weight(o: u32, i: u32, n_in: u32, a: f32, b: f32) -> f32 {
    let t = taps(o, n_in, a, b);
    return select(0.0, t.l0, t.i0 == i) + select(0.0, t.l1, t.i1 == i);
}

// First and one-past-last output index that can touch input i, from the
// inverse map with a margin of one (weights are then computed exactly).
fn out_range(i: u32, n_out: u32, a: f32, b: f32) -> vec2<u32> {
    if (a <= 0.0) { return vec2<u32>(0u, n_out); }
    let lo = floor((f32(i) - 1.0 - b) / a) - 1.0;
    let hi = ceil((f32(i) + 1.0 - b) / a) + 2.0;
    return vec2<u32>(u32(max(lo, 0.0)), u32(clamp(hi, 0.0, f32(n_out))));
}

// upsample_backward: one invocation per input element; gathers
// d_x[iy, ix] = sum_oy wy(oy) * sum_ox wx(ox) * d_y[oy, ox], in ascending order.
@group(0) @binding(1) var<storage, read> ub_dy: array<f32>;
@group(0) @binding(2) var<storage, read_write> ub_dx: array<f32>;

@compute @workgroup_size(WG)
fn upsample_backward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    let per_plane = up.h * up.w;
    if (i >= up.planes * per_plane) { return; }
    let plane = i / per_plane;
    let r = i - plane * per_plane;
    let iy = r / up.w;
    let ix = r - iy * up.w;
    let ry = out_range(iy, up.oh, up.ay, up.by);
    let rx = out_range(ix, up.ow, up.ax, up.bx);
    let obase = plane * up.oh * up.ow;
    var acc = 0.0;
    for (var oy = ry.x; oy < ry.y; oy = oy + 1u) {
        let wy = axis_weight(oy, iy, up.h, up.ay, up.by);
        if (wy == 0.0) { continue; }
        let row = obase + oy * up.ow;
        var racc = 0.0;
        for (var ox = rx.x; ox < rx.y; ox = ox + 1u) {
            let wx = axis_weight(ox, ix, up.w, up.ax, up.bx);
            if (wx == 0.0) { continue; }
            racc = racc + wx * ub_dy[row + ox];
        }
        acc = acc + wy * racc;
    }
    ub_dx[i] = acc;
}
