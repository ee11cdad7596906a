// Adam (PyTorch's torch.optim.Adam, L2 weight decay), one flat chunk.
// The bias corrections are computed on the CPU in f64:
//   step_size = lr / (1 - beta1^t), sqrt_bc2 = sqrt(1 - beta2^t)
//   g = grad + weight_decay * p
//   m = beta1 * m + (1 - beta1) * g;  v = beta2 * v + (1 - beta2) * g^2
//   p -= step_size * m / (sqrt(v) / sqrt_bc2 + eps)

struct AdamParams {
    n: u32,
    step: u32,
    one_minus_beta1: f32,  // 1 - beta1, rounded from f64 (as PyTorch passes it)
    one_minus_beta2: f32,
    step_size: f32,
    beta1: f32,
    beta2: f32,
    eps: f32,
    weight_decay: f32,
    sqrt_bc2: f32,
    _pad2: u32,
    _pad3: u32,
}

override WG: u32 = 256;

@group(0) @binding(0) var<uniform> ap: AdamParams;
@group(0) @binding(1) var<storage, read_write> a_param: array<f32>;
@group(0) @binding(2) var<storage, read> a_grad: array<f32>;
@group(0) @binding(3) var<storage, read_write> a_m: array<f32>;
@group(0) @binding(4) var<storage, read_write> a_v: array<f32>;

@compute @workgroup_size(WG)
fn adam_step(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= ap.n) { return; }
    let p = a_param[i];
    let g = fma(ap.weight_decay, p, a_grad[i]);
    let m = fma(ap.beta1, a_m[i], ap.one_minus_beta1 * g);
    let v = fma(ap.beta2, a_v[i], ap.one_minus_beta2 * g * g);
    a_m[i] = m;
    a_v[i] = v;
    a_param[i] = p - ap.step_size * m / (sqrt(v) / ap.sqrt_bc2 + ap.eps);
}

// The same update on vec4 (n % 4 == 0; ap.n counts floats): identical per
// component, four elements per invocation.
@group(0) @binding(1) var<storage, read_write> a4_param: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> a4_grad: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> a4_m: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> a4_v: array<vec4<f32>>;

@compute @workgroup_size(WG)
fn adam_step4(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= ap.n / 4u) { return; }
    let p = a4_param[i];
    let g = fma(vec4<f32>(ap.weight_decay), p, a4_grad[i]);
    let m = fma(vec4<f32>(ap.beta1), a4_m[i], ap.one_minus_beta1 * g);
    let v = fma(vec4<f32>(ap.beta2), a4_v[i], ap.one_minus_beta2 * g * g);
    a4_m[i] = m;
    a4_v[i] = v;
    a4_param[i] = p - ap.step_size * m / (sqrt(v) / ap.sqrt_bc2 + ap.eps);
}
