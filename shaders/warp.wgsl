// Homography warp with bilinear sampling (forward only). See src/ops/warp.rs.
// Pixel (x, y) has its centre at the integer coordinates (x, y).
// dst pixel (ox, oy) -> (u, v, w) = H (ox, oy, 1) -> src (u / w, v / w).
// Each of the four bilinear taps outside the source image reads `fill`;
// w <= 0 (or a non-finite coordinate) gives `fill`.

struct WarpParams {
    b: u32,
    c: u32,
    h: u32,
    w: u32,
    oh: u32,
    ow: u32,
    fill: f32,
    _pad0: u32,
}

override WG: u32 = 256;

@group(0) @binding(0) var<uniform> wp: WarpParams;
@group(0) @binding(1) var<storage, read> wsrc: array<f32>;
@group(0) @binding(2) var<storage, read> whom: array<f32>;
@group(0) @binding(3) var<storage, read_write> wdst: array<f32>;

fn tap(base: u32, ix: i32, iy: i32) -> f32 {
    if (ix < 0 || iy < 0 || ix >= i32(wp.w) || iy >= i32(wp.h)) { return wp.fill; }
    return wsrc[base + u32(iy) * wp.w + u32(ix)];
}

// One invocation per destination pixel (b, oy, ox); loops over channels.
@compute @workgroup_size(WG)
fn warp_homography(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    let per_img = wp.oh * wp.ow;
    if (i >= wp.b * per_img) { return; }
    let b = i / per_img;
    let r = i - b * per_img;
    let oy = r / wp.ow;
    let ox = r - oy * wp.ow;
    let o = 9u * b;
    let fx = f32(ox);
    let fy = f32(oy);
    let u = whom[o + 0u] * fx + whom[o + 1u] * fy + whom[o + 2u];
    let v = whom[o + 3u] * fx + whom[o + 4u] * fy + whom[o + 5u];
    let w = whom[o + 6u] * fx + whom[o + 7u] * fy + whom[o + 8u];
    let xs = u / w;
    let ys = v / w;
    // Far outside (or behind, or non-finite): every tap is fill.
    let lim_x = f32(wp.w) + 1.0;
    let lim_y = f32(wp.h) + 1.0;
    let ok = w > 0.0 && xs > -2.0 && xs < lim_x && ys > -2.0 && ys < lim_y;
    let dst_base = b * wp.c * per_img + r;
    if (!ok) {
        for (var c = 0u; c < wp.c; c = c + 1u) {
            wdst[dst_base + c * per_img] = wp.fill;
        }
        return;
    }
    let x0f = floor(xs);
    let y0f = floor(ys);
    let lx = xs - x0f;
    let ly = ys - y0f;
    let x0 = i32(x0f);
    let y0 = i32(y0f);
    let plane = wp.h * wp.w;
    for (var c = 0u; c < wp.c; c = c + 1u) {
        let base = (b * wp.c + c) * plane;
        let top = (1.0 - lx) * tap(base, x0, y0) + lx * tap(base, x0 + 1, y0);
        let bot = (1.0 - lx) * tap(base, x0, y0 + 1) + lx * tap(base, x0 + 1, y0 + 1);
        wdst[dst_base + c * per_img] = (1.0 - ly) * top + ly * bot;
    }
}
