// Batch normalisation (see src/ops/norm.rs).
//
// x is [N, C, HW] (batch norm 2d with HW = H*W, 1d with HW = 1). Per channel
// c the statistics run over the N*HW elements t = n*HW + s. Reductions are
// two-stage and deterministic: `parts` invocations per channel each sum a
// contiguous range of `len` elements of t in order, then one invocation per
// channel sums its parts in order. Sums are shifted by a pivot (the
// channel's first element) against cancellation.

struct BnParams {
    n: u32,
    c: u32,
    hw: u32,
    parts: u32,
    len: u32,
    count: u32,      // n * hw
    total: u32,      // n * c * hw
    flags: u32,      // FLAG_RELU: ReLU fused into the output (see below)
    eps: f32,
    momentum: f32,
    inv_count: f32,  // 1 / count
    unbias: f32,     // count / (count - 1) (1 when count == 1)
}

override WG: u32 = 256;

// With FLAG_RELU the forward writes max(z, 0) for the normalised z, and the
// training backward takes dy where z > 0 and 0 elsewhere, recomputing z from
// x with the forward's own expression (so the mask is the forward's, bit for
// bit): no separate ReLU pass, and no ReLU output kept for its backward.
const FLAG_RELU: u32 = 1u;

fn relu_if(z: f32) -> f32 {
    return select(z, max(z, 0.0), (p.flags & FLAG_RELU) != 0u);
}

fn relu_if4(z: vec4<f32>) -> vec4<f32> {
    return select(z, max(z, vec4<f32>(0.0)), (p.flags & FLAG_RELU) != 0u);
}

// dy masked by z > 0 under FLAG_RELU.
fn relu_mask(dy: f32, z: f32) -> f32 {
    return select(dy, 0.0, (p.flags & FLAG_RELU) != 0u && !(z > 0.0));
}

fn relu_mask4(dy: vec4<f32>, z: vec4<f32>) -> vec4<f32> {
    return select(dy, vec4<f32>(0.0), vec4<bool>((p.flags & FLAG_RELU) != 0u) & !(z > vec4<f32>(0.0)));
}

@group(0) @binding(0) var<uniform> p: BnParams;

// ---- training forward, stage 1: part[2i] = sum(x - pivot), part[2i+1] = sum((x - pivot)^2)
@group(0) @binding(1) var<storage, read> ps_x: array<f32>;
@group(0) @binding(2) var<storage, read_write> ps_part: array<f32>;

@compute @workgroup_size(WG)
fn bn_partial_stats(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= p.c * p.parts) { return; }
    let c = i / p.parts;
    let part = i % p.parts;
    let pivot = ps_x[c * p.hw];
    let t0 = min(part * p.len, p.count);
    let t1 = min(t0 + p.len, p.count);
    var s1 = 0.0;
    var s2 = 0.0;
    var nn = t0 / p.hw;
    var s = t0 % p.hw;
    for (var t = t0; t < t1; t += 1u) {
        let d = ps_x[(nn * p.c + c) * p.hw + s] - pivot;
        s1 += d;
        s2 = fma(d, d, s2);
        s += 1u;
        if (s == p.hw) { s = 0u; nn += 1u; }
    }
    ps_part[2u * i] = s1;
    ps_part[2u * i + 1u] = s2;
}

// ---- training forward, stage 2: per channel mean, rstd, running statistics
@group(0) @binding(1) var<storage, read> fs_part: array<f32>;
@group(0) @binding(2) var<storage, read> fs_x: array<f32>;
@group(0) @binding(3) var<storage, read_write> fs_mean: array<f32>;
@group(0) @binding(4) var<storage, read_write> fs_rstd: array<f32>;
@group(0) @binding(5) var<storage, read_write> fs_rmean: array<f32>;
@group(0) @binding(6) var<storage, read_write> fs_rvar: array<f32>;

@compute @workgroup_size(WG)
fn bn_finalize_stats(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let c = gid.x + gid.y * nwg.x * WG;
    if (c >= p.c) { return; }
    var s1 = 0.0;
    var s2 = 0.0;
    for (var q = 0u; q < p.parts; q += 1u) {
        s1 += fs_part[2u * (c * p.parts + q)];
        s2 += fs_part[2u * (c * p.parts + q) + 1u];
    }
    let md = s1 * p.inv_count;
    let var_b = max(s2 * p.inv_count - md * md, 0.0);
    let mean = fs_x[c * p.hw] + md;
    fs_mean[c] = mean;
    fs_rstd[c] = 1.0 / sqrt(var_b + p.eps);
    fs_rmean[c] = (1.0 - p.momentum) * fs_rmean[c] + p.momentum * mean;
    fs_rvar[c] = (1.0 - p.momentum) * fs_rvar[c] + p.momentum * (var_b * p.unbias);
}

// ---- training forward, stage 2 from a convolution's per-tile partials
// (`store_stats` in conv_sg.wgsl): part q of channel c is (count, pivot, sum
// of (x - pivot), sum of squared deviations from the part's mean) at
// fp_part[(c * parts + q) * 4], the pivot the same in every part. Combined in
// order: mean = pivot + sum / count, and the squared deviations from it are
// each part's own plus count_q (mean_q - mean)^2 (two passes).
@group(0) @binding(1) var<storage, read> fp_part: array<f32>;
@group(0) @binding(2) var<storage, read_write> fp_mean: array<f32>;
@group(0) @binding(3) var<storage, read_write> fp_rstd: array<f32>;
@group(0) @binding(4) var<storage, read_write> fp_rmean: array<f32>;
@group(0) @binding(5) var<storage, read_write> fp_rvar: array<f32>;

@compute @workgroup_size(WG)
fn bn_finalize_parts(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let c = gid.x + gid.y * nwg.x * WG;
    if (c >= p.c) { return; }
    let b = c * p.parts * 4u;
    var s = 0.0;
    for (var q = 0u; q < p.parts; q += 1u) {
        s += fp_part[b + 4u * q + 2u];
    }
    let md = s * p.inv_count;
    var m2 = 0.0;
    for (var q = 0u; q < p.parts; q += 1u) {
        let n = fp_part[b + 4u * q];
        let d = fp_part[b + 4u * q + 2u] / n - md;
        m2 += fp_part[b + 4u * q + 3u] + n * d * d;
    }
    let var_b = max(m2 * p.inv_count, 0.0);
    let mean = fp_part[b + 1u] + md;
    fp_mean[c] = mean;
    fp_rstd[c] = 1.0 / sqrt(var_b + p.eps);
    fp_rmean[c] = (1.0 - p.momentum) * fp_rmean[c] + p.momentum * mean;
    fp_rvar[c] = (1.0 - p.momentum) * fp_rvar[c] + p.momentum * (var_b * p.unbias);
}

// ---- training forward, stage 3: y = gamma * (x - mean) * rstd + beta
@group(0) @binding(1) var<storage, read> ap_x: array<f32>;
@group(0) @binding(2) var<storage, read> ap_mean: array<f32>;
@group(0) @binding(3) var<storage, read> ap_rstd: array<f32>;
@group(0) @binding(4) var<storage, read> ap_gamma: array<f32>;
@group(0) @binding(5) var<storage, read> ap_beta: array<f32>;
@group(0) @binding(6) var<storage, read_write> ap_y: array<f32>;

fn bn_apply_at(i: u32, c: u32) {
    let sc = ap_gamma[c] * ap_rstd[c];
    ap_y[i] = relu_if(fma(ap_x[i] - ap_mean[c], sc, ap_beta[c]));
}

@compute @workgroup_size(WG)
fn bn_apply(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= p.total) { return; }
    bn_apply_at(i, (i / p.hw) % p.c);
}

// One workgroup row per (n, c) plane: the channel is uniform per workgroup.
@compute @workgroup_size(WG)
fn bn_apply_plane(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let s = wid.x * WG + lid.x;
    if (s >= p.hw) { return; }
    bn_apply_at(wid.y * p.hw + s, wid.y % p.c);
}

// ---- inference forward: y = gamma * (x - running_mean) / sqrt(running_var + eps) + beta
@group(0) @binding(1) var<storage, read> ev_x: array<f32>;
@group(0) @binding(2) var<storage, read> ev_rmean: array<f32>;
@group(0) @binding(3) var<storage, read> ev_rvar: array<f32>;
@group(0) @binding(4) var<storage, read> ev_gamma: array<f32>;
@group(0) @binding(5) var<storage, read> ev_beta: array<f32>;
@group(0) @binding(6) var<storage, read_write> ev_y: array<f32>;

fn bn_apply_eval_at(i: u32, c: u32) {
    let sc = ev_gamma[c] / sqrt(ev_rvar[c] + p.eps);
    ev_y[i] = relu_if(fma(ev_x[i] - ev_rmean[c], sc, ev_beta[c]));
}

@compute @workgroup_size(WG)
fn bn_apply_eval(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= p.total) { return; }
    bn_apply_eval_at(i, (i / p.hw) % p.c);
}

// One workgroup row per (n, c) plane: the channel is uniform per workgroup.
@compute @workgroup_size(WG)
fn bn_apply_eval_plane(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let s = wid.x * WG + lid.x;
    if (s >= p.hw) { return; }
    bn_apply_eval_at(wid.y * p.hw + s, wid.y % p.c);
}

// ---- training backward, stage 1: part[2i] = sum(dy), part[2i+1] = sum(dy * (x - mean))
@group(0) @binding(1) var<storage, read> pg_x: array<f32>;
@group(0) @binding(2) var<storage, read> pg_dy: array<f32>;
@group(0) @binding(3) var<storage, read> pg_mean: array<f32>;
@group(0) @binding(4) var<storage, read_write> pg_part: array<f32>;
@group(0) @binding(5) var<storage, read> pg_rstd: array<f32>;
@group(0) @binding(6) var<storage, read> pg_gamma: array<f32>;
@group(0) @binding(7) var<storage, read> pg_beta: array<f32>;

@compute @workgroup_size(WG)
fn bn_partial_grad(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= p.c * p.parts) { return; }
    let c = i / p.parts;
    let part = i % p.parts;
    let mean = pg_mean[c];
    let sc = pg_gamma[c] * pg_rstd[c];
    let beta = pg_beta[c];
    let t0 = min(part * p.len, p.count);
    let t1 = min(t0 + p.len, p.count);
    var s1 = 0.0;
    var s2 = 0.0;
    var nn = t0 / p.hw;
    var s = t0 % p.hw;
    for (var t = t0; t < t1; t += 1u) {
        let a = (nn * p.c + c) * p.hw + s;
        let xc = pg_x[a] - mean;
        let g = relu_mask(pg_dy[a], fma(xc, sc, beta));
        s1 += g;
        s2 = fma(g, xc, s2);
        s += 1u;
        if (s == p.hw) { s = 0u; nn += 1u; }
    }
    pg_part[2u * i] = s1;
    pg_part[2u * i + 1u] = s2;
}

// ---- training backward, stage 2: d_beta = sum(dy), d_gamma = rstd * sum(dy * (x - mean)),
// and stage 3's per-channel coefficients packed in one buffer (WebGPU allows 8 storage
// buffers per stage): fg_coef[6c ..] = (mean, rstd, gamma * rstd, beta,
// d_beta / count, d_gamma / count).
@group(0) @binding(1) var<storage, read> fg_part: array<f32>;
@group(0) @binding(2) var<storage, read> fg_rstd: array<f32>;
@group(0) @binding(3) var<storage, read_write> fg_dgamma: array<f32>;
@group(0) @binding(4) var<storage, read_write> fg_dbeta: array<f32>;
@group(0) @binding(5) var<storage, read> fg_mean: array<f32>;
@group(0) @binding(6) var<storage, read> fg_gamma: array<f32>;
@group(0) @binding(7) var<storage, read> fg_beta: array<f32>;
@group(0) @binding(8) var<storage, read_write> fg_coef: array<f32>;

@compute @workgroup_size(WG)
fn bn_finalize_grad(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let c = gid.x + gid.y * nwg.x * WG;
    if (c >= p.c) { return; }
    var s1 = 0.0;
    var s2 = 0.0;
    for (var q = 0u; q < p.parts; q += 1u) {
        s1 += fg_part[2u * (c * p.parts + q)];
        s2 += fg_part[2u * (c * p.parts + q) + 1u];
    }
    let rstd = fg_rstd[c];
    let dgamma = s2 * rstd;
    fg_dbeta[c] = s1;
    fg_dgamma[c] = dgamma;
    fg_coef[6u * c] = fg_mean[c];
    fg_coef[6u * c + 1u] = rstd;
    fg_coef[6u * c + 2u] = fg_gamma[c] * rstd;
    fg_coef[6u * c + 3u] = fg_beta[c];
    fg_coef[6u * c + 4u] = s1 * p.inv_count;
    fg_coef[6u * c + 5u] = dgamma * p.inv_count;
}

// ---- training backward, stage 3:
// d_x = gamma * rstd * (dy - d_beta / count - xhat * d_gamma / count), xhat = (x - mean) * rstd,
// the per-channel values from stage 2's bx_coef (see fg_coef).
@group(0) @binding(1) var<storage, read> bx_x: array<f32>;
@group(0) @binding(2) var<storage, read> bx_dy: array<f32>;
@group(0) @binding(3) var<storage, read> bx_coef: array<f32>;
@group(0) @binding(4) var<storage, read_write> bx_dx: array<f32>;

fn bn_backward_dx_at(i: u32, c: u32) {
    let xc = bx_x[i] - bx_coef[6u * c];
    let xhat = xc * bx_coef[6u * c + 1u];
    let scale = bx_coef[6u * c + 2u];
    let dy = relu_mask(bx_dy[i], fma(xc, scale, bx_coef[6u * c + 3u]));
    let g = dy - bx_coef[6u * c + 4u] - xhat * bx_coef[6u * c + 5u];
    bx_dx[i] = scale * g;
}

@compute @workgroup_size(WG)
fn bn_backward_dx(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= p.total) { return; }
    bn_backward_dx_at(i, (i / p.hw) % p.c);
}

// One workgroup row per (n, c) plane: the channel is uniform per workgroup.
@compute @workgroup_size(WG)
fn bn_backward_dx_plane(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let s = wid.x * WG + lid.x;
    if (s >= p.hw) { return; }
    bn_backward_dx_at(wid.y * p.hw + s, wid.y % p.c);
}

// ---- inference backward: d_x = dy * gamma / sqrt(running_var + eps)
@group(0) @binding(1) var<storage, read> be_dy: array<f32>;
@group(0) @binding(2) var<storage, read> be_gamma: array<f32>;
@group(0) @binding(3) var<storage, read> be_rvar: array<f32>;
@group(0) @binding(4) var<storage, read_write> be_dx: array<f32>;

fn bn_backward_eval_at(i: u32, c: u32) {
    be_dx[i] = be_dy[i] * (be_gamma[c] / sqrt(be_rvar[c] + p.eps));
}

@compute @workgroup_size(WG)
fn bn_backward_eval(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= p.total) { return; }
    bn_backward_eval_at(i, (i / p.hw) % p.c);
}

// One workgroup row per (n, c) plane: the channel is uniform per workgroup.
@compute @workgroup_size(WG)
fn bn_backward_eval_plane(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let s = wid.x * WG + lid.x;
    if (s >= p.hw) { return; }
    bn_backward_eval_at(wid.y * p.hw + s, wid.y % p.c);
}

// ---------------------------------------------------------------------------
// The element-wise stages again for planes of HW % 16 == 0: one workgroup row
// per (n, c) plane, each invocation 16 elements (four vec4) of its plane, the
// channel's values loaded once per invocation (llvmpipe loads a uniform
// address lane by lane, so per-element channel loads cost more than the
// element itself). Same formulas as the *_at functions above, per component.
@group(0) @binding(1) var<storage, read> ap4_x: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> ap4_mean: array<f32>;
@group(0) @binding(3) var<storage, read> ap4_rstd: array<f32>;
@group(0) @binding(4) var<storage, read> ap4_gamma: array<f32>;
@group(0) @binding(5) var<storage, read> ap4_beta: array<f32>;
@group(0) @binding(6) var<storage, read_write> ap4_y: array<vec4<f32>>;

@compute @workgroup_size(WG)
fn bn_apply_plane4(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let q = wid.x * WG + lid.x;
    if (q * 16u >= p.hw) { return; }
    let c = wid.y % p.c;
    let sc = vec4<f32>(ap4_gamma[c] * ap4_rstd[c]);
    let mean = vec4<f32>(ap4_mean[c]);
    let beta = vec4<f32>(ap4_beta[c]);
    let i = (wid.y * p.hw) / 4u + q * 4u;
    for (var j = 0u; j < 4u; j += 1u) {
        ap4_y[i + j] = relu_if4(fma(ap4_x[i + j] - mean, sc, beta));
    }
}

@group(0) @binding(1) var<storage, read> ev4_x: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> ev4_rmean: array<f32>;
@group(0) @binding(3) var<storage, read> ev4_rvar: array<f32>;
@group(0) @binding(4) var<storage, read> ev4_gamma: array<f32>;
@group(0) @binding(5) var<storage, read> ev4_beta: array<f32>;
@group(0) @binding(6) var<storage, read_write> ev4_y: array<vec4<f32>>;

@compute @workgroup_size(WG)
fn bn_apply_eval_plane4(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let q = wid.x * WG + lid.x;
    if (q * 16u >= p.hw) { return; }
    let c = wid.y % p.c;
    let sc = vec4<f32>(ev4_gamma[c] / sqrt(ev4_rvar[c] + p.eps));
    let mean = vec4<f32>(ev4_rmean[c]);
    let beta = vec4<f32>(ev4_beta[c]);
    let i = (wid.y * p.hw) / 4u + q * 4u;
    for (var j = 0u; j < 4u; j += 1u) {
        ev4_y[i + j] = relu_if4(fma(ev4_x[i + j] - mean, sc, beta));
    }
}

@group(0) @binding(1) var<storage, read> bx4_x: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> bx4_dy: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> bx4_coef: array<f32>;
@group(0) @binding(4) var<storage, read_write> bx4_dx: array<vec4<f32>>;

@compute @workgroup_size(WG)
fn bn_backward_dx_plane4(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let q = wid.x * WG + lid.x;
    if (q * 16u >= p.hw) { return; }
    let c = wid.y % p.c;
    let mean = vec4<f32>(bx4_coef[6u * c]);
    let rs = vec4<f32>(bx4_coef[6u * c + 1u]);
    let scale = vec4<f32>(bx4_coef[6u * c + 2u]);
    let beta = vec4<f32>(bx4_coef[6u * c + 3u]);
    let db = vec4<f32>(bx4_coef[6u * c + 4u]);
    let dg = vec4<f32>(bx4_coef[6u * c + 5u]);
    let i = (wid.y * p.hw) / 4u + q * 4u;
    for (var j = 0u; j < 4u; j += 1u) {
        let xc = bx4_x[i + j] - mean;
        let xhat = xc * rs;
        let dy = relu_mask4(bx4_dy[i + j], fma(xc, scale, beta));
        bx4_dx[i + j] = scale * (dy - db - xhat * dg);
    }
}

@group(0) @binding(1) var<storage, read> be4_dy: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> be4_gamma: array<f32>;
@group(0) @binding(3) var<storage, read> be4_rvar: array<f32>;
@group(0) @binding(4) var<storage, read_write> be4_dx: array<vec4<f32>>;

@compute @workgroup_size(WG)
fn bn_backward_eval_plane4(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let q = wid.x * WG + lid.x;
    if (q * 16u >= p.hw) { return; }
    let c = wid.y % p.c;
    let sc = vec4<f32>(be4_gamma[c] / sqrt(be4_rvar[c] + p.eps));
    let i = (wid.y * p.hw) / 4u + q * 4u;
    for (var j = 0u; j < 4u; j += 1u) {
        be4_dx[i + j] = be4_dy[i + j] * sc;
    }
}
