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

// relu6_forward: y = min(max(x, 0), 6) (bindings: p, x, y)
@compute @workgroup_size(WG)
fn relu6_forward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= p.n) { return; }
    y[i] = clamp(x[i], 0.0, 6.0);
}

// relu6_backward: d_x = d_y * (0 < y < 6), from the forward output y (the
// same mask as PyTorch's hardtanh_backward on the input). (bindings: p, y_in, d_y, d_x)
@compute @workgroup_size(WG)
fn relu6_backward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= p.n) { return; }
    let v = y_in[i];
    d_x[i] = select(0.0, d_y[i], v > 0.0 && v < 6.0);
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

// ---------------------------------------------------------------------------
// vec4 variants, used when every tensor's element count (for the channel ops:
// the channel run hw) is a multiple of 4: each invocation handles VPI
// consecutive vec4s (16 floats), which amortises the per-invocation cost that
// dominates on lavapipe. Same arithmetic per element as the scalar entries.
// The invocation count is ceil(n / (4 * VPI)).

const VPI: u32 = 4u;

@group(0) @binding(1) var<storage, read> x4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> y4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> d_y4: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> d_x4: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> y_in4: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> add_a4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> add_b4: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> add_y4: array<vec4<f32>>;

fn first_vec(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return (gid.x + gid.y * nwg.x * WG) * VPI;
}

@compute @workgroup_size(WG)
fn sigmoid_forward_v4(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let b = first_vec(gid, nwg);
    let n4 = p.n / 4u;
    for (var k = 0u; k < VPI; k = k + 1u) {
        let j = b + k;
        if (j < n4) {
            let v = x4[j];
            let e = exp(-abs(v));
            let s = 1.0 / (1.0 + e);
            y4[j] = select(e * s, s, v >= vec4<f32>(0.0));
        }
    }
}

@compute @workgroup_size(WG)
fn sigmoid_backward_v4(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let b = first_vec(gid, nwg);
    let n4 = p.n / 4u;
    for (var k = 0u; k < VPI; k = k + 1u) {
        let j = b + k;
        if (j < n4) {
            let s = y_in4[j];
            d_x4[j] = d_y4[j] * (s * (1.0 - s));
        }
    }
}

@compute @workgroup_size(WG)
fn relu_forward_v4(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let b = first_vec(gid, nwg);
    let n4 = p.n / 4u;
    for (var k = 0u; k < VPI; k = k + 1u) {
        let j = b + k;
        if (j < n4) { y4[j] = max(x4[j], vec4<f32>(0.0)); }
    }
}

@compute @workgroup_size(WG)
fn relu_backward_v4(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let b = first_vec(gid, nwg);
    let n4 = p.n / 4u;
    for (var k = 0u; k < VPI; k = k + 1u) {
        let j = b + k;
        if (j < n4) { d_x4[j] = select(vec4<f32>(0.0), d_y4[j], y_in4[j] > vec4<f32>(0.0)); }
    }
}

@compute @workgroup_size(WG)
fn relu6_forward_v4(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let b = first_vec(gid, nwg);
    let n4 = p.n / 4u;
    for (var k = 0u; k < VPI; k = k + 1u) {
        let j = b + k;
        if (j < n4) { y4[j] = clamp(x4[j], vec4<f32>(0.0), vec4<f32>(6.0)); }
    }
}

@compute @workgroup_size(WG)
fn relu6_backward_v4(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let b = first_vec(gid, nwg);
    let n4 = p.n / 4u;
    for (var k = 0u; k < VPI; k = k + 1u) {
        let j = b + k;
        if (j < n4) {
            let v = y_in4[j];
            d_x4[j] = select(vec4<f32>(0.0), d_y4[j], v > vec4<f32>(0.0) & v < vec4<f32>(6.0));
        }
    }
}

@compute @workgroup_size(WG)
fn copy_v4(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let b = first_vec(gid, nwg);
    let n4 = p.n / 4u;
    for (var k = 0u; k < VPI; k = k + 1u) {
        let j = b + k;
        if (j < n4) { y4[j] = x4[j]; }
    }
}

@compute @workgroup_size(WG)
fn add_v4(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let b = first_vec(gid, nwg);
    let n4 = p.n / 4u;
    for (var k = 0u; k < VPI; k = k + 1u) {
        let j = b + k;
        if (j < n4) { add_y4[j] = add_a4[j] + add_b4[j]; }
    }
}

@compute @workgroup_size(WG)
fn scale_v4(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let b = first_vec(gid, nwg);
    let n4 = sp.n / 4u;
    for (var k = 0u; k < VPI; k = k + 1u) {
        let j = b + k;
        if (j < n4) { y4[j] = sp.alpha * x4[j]; }
    }
}

@compute @workgroup_size(WG)
fn axpy_v4(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let b = first_vec(gid, nwg);
    let n4 = sp.n / 4u;
    for (var k = 0u; k < VPI; k = k + 1u) {
        let j = b + k;
        if (j < n4) { y4[j] = fma(vec4<f32>(sp.alpha), x4[j], y4[j]); }
    }
}

@compute @workgroup_size(WG)
fn dropout_apply_v4(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let b = first_vec(gid, nwg);
    let n4 = dp.n / 4u;
    let key = lowbias32(dp.seed + 0x9E3779B9u);
    for (var k = 0u; k < VPI; k = k + 1u) {
        let j = b + k;
        if (j < n4) {
            let i = 4u * j;
            let h = vec4<u32>(
                lowbias32(lowbias32(i) ^ key),
                lowbias32(lowbias32(i + 1u) ^ key),
                lowbias32(lowbias32(i + 2u) ^ key),
                lowbias32(lowbias32(i + 3u) ^ key),
            );
            let keep = (h >> vec4<u32>(8u)) >= vec4<u32>(dp.threshold);
            y4[j] = select(vec4<f32>(0.0), x4[j] * dp.scale, keep);
        }
    }
}

// Channel ops with hw % 4 == 0 (a vec4 never straddles two channels).
@group(0) @binding(1) var<storage, read> cat_a4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> cat_b4: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> cat_y4: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read> split_dy4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> split_da4: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> split_db4: array<vec4<f32>>;

@compute @workgroup_size(WG)
fn concat_channels_v4(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let b = first_vec(gid, nwg);
    let n4 = cp.n / 4u;
    let hw4 = cp.hw / 4u;
    let per_n = (cp.c1 + cp.c2) * hw4;
    let split = cp.c1 * hw4;
    for (var k = 0u; k < VPI; k = k + 1u) {
        let j = b + k;
        if (j < n4) {
            let n = j / per_n;
            let r = j - n * per_n;
            if (r < split) {
                cat_y4[j] = cat_a4[n * split + r];
            } else {
                cat_y4[j] = cat_b4[n * (cp.c2 * hw4) + (r - split)];
            }
        }
    }
}

@compute @workgroup_size(WG)
fn split_channels_v4(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let b = first_vec(gid, nwg);
    let n4 = cp.n / 4u;
    let hw4 = cp.hw / 4u;
    let per_n = (cp.c1 + cp.c2) * hw4;
    let split = cp.c1 * hw4;
    for (var k = 0u; k < VPI; k = k + 1u) {
        let j = b + k;
        if (j < n4) {
            let n = j / per_n;
            let r = j - n * per_n;
            if (r < split) {
                split_da4[n * split + r] = split_dy4[j];
            } else {
                split_db4[n * (cp.c2 * hw4) + (r - split)] = split_dy4[j];
            }
        }
    }
}

// tile_spatial with hw % 4 == 0: tp.n = N*A*hw outputs.
@compute @workgroup_size(WG)
fn tile_spatial_v4(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let b = first_vec(gid, nwg);
    let n4 = tp.n / 4u;
    for (var k = 0u; k < VPI; k = k + 1u) {
        let j = b + k;
        if (j < n4) { y4[j] = vec4<f32>(x[(4u * j) / tp.hw]); }
    }
}
