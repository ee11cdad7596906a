// Latent rotation of 3-D points (SPEC section 1). See src/ops/rotate.rs.
// Points P [B, Np, 3] (row-major), rotations R [B, 3, 3] (row-major).
//   forward:  y[b, n, i]  = sum_j R[b, i, j] * P[b, n, j]      (y = P R^T)
//   backward: dP[b, n, j] = sum_i dY[b, n, i] * R[b, i, j]     (dP = dY R)
// One invocation per point.

struct RotParams {
    b: u32,
    np: u32,
    _pad0: u32,
    _pad1: u32,
}

override WG: u32 = 256;

@group(0) @binding(0) var<uniform> rp: RotParams;
@group(0) @binding(1) var<storage, read> rot_in: array<f32>;
@group(0) @binding(2) var<storage, read> rot_r: array<f32>;
@group(0) @binding(3) var<storage, read_write> rot_out: array<f32>;

fn load_r(b: u32) -> mat3x3<f32> {
    // Columns of the WGSL matrix are rows of R, so m[i] = R[i, :].
    let o = b * 9u;
    return mat3x3<f32>(
        vec3<f32>(rot_r[o + 0u], rot_r[o + 1u], rot_r[o + 2u]),
        vec3<f32>(rot_r[o + 3u], rot_r[o + 4u], rot_r[o + 5u]),
        vec3<f32>(rot_r[o + 6u], rot_r[o + 7u], rot_r[o + 8u]),
    );
}

@compute @workgroup_size(WG)
fn rotate_forward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= rp.b * rp.np) { return; }
    let m = load_r(i / rp.np);
    let q = vec3<f32>(rot_in[3u * i], rot_in[3u * i + 1u], rot_in[3u * i + 2u]);
    // y_i = R[i, :] . p  = dot(m[i], p)
    rot_out[3u * i] = dot(m[0], q);
    rot_out[3u * i + 1u] = dot(m[1], q);
    rot_out[3u * i + 2u] = dot(m[2], q);
}

@compute @workgroup_size(WG)
fn rotate_backward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= rp.b * rp.np) { return; }
    let m = load_r(i / rp.np);
    let g = vec3<f32>(rot_in[3u * i], rot_in[3u * i + 1u], rot_in[3u * i + 2u]);
    // dP_j = sum_i g_i R[i, j]
    let d = g.x * m[0] + g.y * m[1] + g.z * m[2];
    rot_out[3u * i] = d.x;
    rot_out[3u * i + 1u] = d.y;
    rot_out[3u * i + 2u] = d.z;
}
