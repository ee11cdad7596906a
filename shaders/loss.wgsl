// Losses and reductions (see src/ops/loss.rs). Deterministic two-stage
// reductions: `parts` invocations each sum elements p, p + parts, p + 2*parts,
// ... in order; then one invocation sums the parts in order.

struct LossParams {
    n: u32,
    parts: u32,
    mode: u32,        // 0: L1, 1: L2 (squared error)
    accumulate: u32,  // 0: d_pred = g, 1: d_pred += g
    grad_scale: f32,  // L1: weight / n; L2: 2 * weight / n
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

struct ReduceParams {
    n: u32,
    parts: u32,
    scale: f32,
    _pad0: u32,
}

override WG: u32 = 256;

// ---- loss stage 1: per-part sums of |d| or d^2 and the gradient, d = pred - target
@group(0) @binding(0) var<uniform> lp: LossParams;
@group(0) @binding(1) var<storage, read> l_pred: array<f32>;
@group(0) @binding(2) var<storage, read> l_target: array<f32>;
@group(0) @binding(3) var<storage, read_write> l_dpred: array<f32>;
@group(0) @binding(4) var<storage, read_write> l_part: array<f32>;

@compute @workgroup_size(WG)
fn loss_partial(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let q = gid.x + gid.y * nwg.x * WG;
    if (q >= lp.parts) { return; }
    var acc = 0.0;
    for (var e = q; e < lp.n; e += lp.parts) {
        let d = l_pred[e] - l_target[e];
        var g: f32;
        if (lp.mode == 0u) {
            acc += abs(d);
            g = sign(d) * lp.grad_scale;
        } else {
            acc = fma(d, d, acc);
            g = d * lp.grad_scale;
        }
        if (lp.accumulate != 0u) {
            l_dpred[e] += g;
        } else {
            l_dpred[e] = g;
        }
    }
    l_part[q] = acc;
}

// ---- sum stage 1: per-part sums of x
@group(0) @binding(0) var<uniform> rp: ReduceParams;
@group(0) @binding(1) var<storage, read> s_x: array<f32>;
@group(0) @binding(2) var<storage, read_write> s_part: array<f32>;

@compute @workgroup_size(WG)
fn sum_partial(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let q = gid.x + gid.y * nwg.x * WG;
    if (q >= rp.parts) { return; }
    var acc = 0.0;
    for (var e = q; e < rp.n; e += rp.parts) {
        acc += s_x[e];
    }
    s_part[q] = acc;
}

// ---- stage 2 (all reductions): out[0] = scale * sum of the parts, in order
@group(0) @binding(1) var<storage, read> f_part: array<f32>;
@group(0) @binding(2) var<storage, read_write> f_out: array<f32>;

@compute @workgroup_size(1)
fn reduce_final(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x != 0u) { return; }
    var acc = 0.0;
    for (var q = 0u; q < rp.parts; q += 1u) {
        acc += f_part[q];
    }
    f_out[0] = acc * rp.scale;
}
