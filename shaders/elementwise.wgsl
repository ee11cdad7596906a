// Element-wise kernels over flat f32 arrays of length p.n.
// Index: i = gid.x + gid.y * nwg.x * WG (2-D folded 1-D grid).

struct EwParams {
    n: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

override WG: u32 = 256;

@group(0) @binding(0) var<uniform> p: EwParams;

// relu_forward: y = max(x, 0)
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(WG)
fn relu_forward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= p.n) { return; }
    y[i] = max(x[i], 0.0);
}

// relu_backward: d_x = d_y * (y > 0), reading the forward output y.
@group(0) @binding(1) var<storage, read> y_in: array<f32>;
@group(0) @binding(2) var<storage, read> d_y: array<f32>;
@group(0) @binding(3) var<storage, read_write> d_x: array<f32>;

@compute @workgroup_size(WG)
fn relu_backward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= p.n) { return; }
    d_x[i] = select(0.0, d_y[i], y_in[i] > 0.0);
}

// ---------------------------------------------------------------------------
// sigmoid_forward: y = 1 / (1 + exp(-x)), evaluated stably for both signs.
// (bindings: p, x, y)
@compute @workgroup_size(WG)
fn sigmoid_forward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= p.n) { return; }
    let v = x[i];
    let e = exp(-abs(v));
    let s = 1.0 / (1.0 + e);
    y[i] = select(e * s, s, v >= 0.0);
}

// sigmoid_backward: d_x = d_y * y * (1 - y) from the forward output y.
// (bindings: p, y_in, d_y, d_x)
@compute @workgroup_size(WG)
fn sigmoid_backward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= p.n) { return; }
    let s = y_in[i];
    d_x[i] = d_y[i] * (s * (1.0 - s));
}

// copy: y = x. (bindings: p, x, y)
@compute @workgroup_size(WG)
fn copy(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= p.n) { return; }
    y[i] = x[i];
}

// add: add_y = add_a + add_b (residual add). (bindings: p, add_a, add_b, add_y)
@group(0) @binding(1) var<storage, read> add_a: array<f32>;
@group(0) @binding(2) var<storage, read> add_b: array<f32>;
@group(0) @binding(3) var<storage, read_write> add_y: array<f32>;

@compute @workgroup_size(WG)
fn add(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= p.n) { return; }
    add_y[i] = add_a[i] + add_b[i];
}

// scale: y = alpha * x;  axpy: y = y + alpha * x (in place on y).
struct ScaleParams {
    n: u32,
    alpha: f32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> sp: ScaleParams;

@compute @workgroup_size(WG)
fn scale(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= sp.n) { return; }
    y[i] = sp.alpha * x[i];
}

@compute @workgroup_size(WG)
fn axpy(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= sp.n) { return; }
    y[i] = fma(sp.alpha, x[i], y[i]);
}

// dropout_apply: y = x * scale where keep(seed, i), else 0.
// keep(seed, i) <=> (hash(seed, i) >> 8) >= threshold, threshold = ceil(p * 2^24),
// i.e. u = (hash >> 8) / 2^24 in [0, 1) and keep iff u >= p.
// hash(seed, i) = lowbias32(lowbias32(i) ^ lowbias32(seed + 0x9E3779B9)).
// The same entry serves the forward (x -> y) and the backward (d_y -> d_x).
struct DropoutParams {
    n: u32,
    seed: u32,
    threshold: u32,
    scale: f32,
}

@group(0) @binding(0) var<uniform> dp: DropoutParams;

fn lowbias32(v: u32) -> u32 {
    var h = v;
    h = h ^ (h >> 16u);
    h = h * 0x7feb352du;
    h = h ^ (h >> 15u);
    h = h * 0x846ca68bu;
    h = h ^ (h >> 16u);
    return h;
}

@compute @workgroup_size(WG)
fn dropout_apply(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= dp.n) { return; }
    let k = lowbias32(dp.seed + 0x9E3779B9u);
    let h = lowbias32(lowbias32(i) ^ k);
    y[i] = select(0.0, x[i] * dp.scale, (h >> 8u) >= dp.threshold);
}

// concat_channels: cat_y[n, c] = cat_a[n, c] (c < c1) or cat_b[n, c - c1];
// split_channels is its backward. Each channel is a run of `hw` elements;
// cp.n = N * (c1 + c2) * hw.
struct ConcatParams {
    n: u32,
    c1: u32,
    c2: u32,
    hw: u32,
}

@group(0) @binding(0) var<uniform> cp: ConcatParams;
@group(0) @binding(1) var<storage, read> cat_a: array<f32>;
@group(0) @binding(2) var<storage, read> cat_b: array<f32>;
@group(0) @binding(3) var<storage, read_write> cat_y: array<f32>;

@compute @workgroup_size(WG)
fn concat_channels(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= cp.n) { return; }
    let per_n = (cp.c1 + cp.c2) * cp.hw;
    let n = i / per_n;
    let r = i - n * per_n;
    let split = cp.c1 * cp.hw;
    if (r < split) {
        cat_y[i] = cat_a[n * split + r];
    } else {
        cat_y[i] = cat_b[n * (cp.c2 * cp.hw) + (r - split)];
    }
}

@group(0) @binding(1) var<storage, read> split_dy: array<f32>;
@group(0) @binding(2) var<storage, read_write> split_da: array<f32>;
@group(0) @binding(3) var<storage, read_write> split_db: array<f32>;

@compute @workgroup_size(WG)
fn split_channels(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= cp.n) { return; }
    let per_n = (cp.c1 + cp.c2) * cp.hw;
    let n = i / per_n;
    let r = i - n * per_n;
    let split = cp.c1 * cp.hw;
    if (r < split) {
        split_da[n * split + r] = split_dy[i];
    } else {
        split_db[n * (cp.c2 * cp.hw) + (r - split)] = split_dy[i];
    }
}

// tile_spatial: y[r, s] = x[r] for s < hw (x: [N*A], y: [N*A*hw]); tp.n = N*A*hw.
// tile_spatial_backward: y[r] = sum_{s < hw} x[r*hw + s] in order s = 0, 1, ..
// (x: d_y, y: d_v); tp.n = N*A.
struct TileParams {
    n: u32,
    hw: u32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> tp: TileParams;

@compute @workgroup_size(WG)
fn tile_spatial(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= tp.n) { return; }
    y[i] = x[i / tp.hw];
}

@compute @workgroup_size(WG)
fn tile_spatial_backward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= tp.n) { return; }
    let base = i * tp.hw;
    var acc = 0.0;
    for (var s = 0u; s < tp.hw; s = s + 1u) {
        acc = acc + x[base + s];
    }
    y[i] = acc;
}
