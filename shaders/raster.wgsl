// The studio's rasteriser: every primitive is drawn as an instanced oriented
// box (36 vertices from vertex_index). Room boxes are shaded as the box itself
// (fs_box, rasterised depth); body primitives (round cones = tapered capsules,
// ellipsoids) are ray-traced inside their bounding box in the fragment shader
// and write their exact depth (fs_impostor). World units: mm, z up.

struct Camera {
    // World (mm) -> clip: x_clip = view_proj * (x, 1); pixel centres of the
    // dataset format (integer coordinates) land on the rasteriser's centres.
    view_proj: mat4x4f,
    // Camera centre in world mm (w unused).
    eye: vec4f,
}

struct Scene {
    // Unit direction towards the light (w unused).
    light_dir: vec4f,
    // ambient, diffuse, contact shadow strength, number of shadow points.
    light: vec4f,
    // Shadow casters: xyz world mm, w radius mm.
    pts: array<vec4f, 48>,
}

struct Prim {
    // xyz: bounding box centre (mm); w: kind (0 box, 1 round cone, 2 ellipsoid).
    centre: vec4f,
    // Unit axes of the box; w: half extents (box: the box, ellipsoid: radii).
    ax0: vec4f,
    ax1: vec4f,
    ax2: vec4f,
    // Round cone along ax2: half segment length, radius at the -ax2 end, radius at the +ax2 end (mm).
    cone: vec4f,
    // Colours (linear rgb in [0, 1]); c0.w: pattern id, c1.w: pattern period (mm).
    c0: vec4f,
    c1: vec4f,
    // x: receives the contact shadow (1) or not (0); y: specular strength.
    extra: vec4f,
}

@group(0) @binding(0) var<uniform> scene: Scene;
@group(0) @binding(1) var<uniform> cam: Camera;
@group(0) @binding(2) var<storage, read> prims: array<Prim>;

const CUBE = array<vec3f, 36>(
    vec3f(-1.0, -1.0, 1.0),
    vec3f(-1.0, 1.0, 1.0),
    vec3f(-1.0, 1.0, -1.0),
    vec3f(-1.0, -1.0, 1.0),
    vec3f(-1.0, 1.0, -1.0),
    vec3f(-1.0, -1.0, -1.0),
    vec3f(1.0, -1.0, -1.0),
    vec3f(1.0, 1.0, -1.0),
    vec3f(1.0, 1.0, 1.0),
    vec3f(1.0, -1.0, -1.0),
    vec3f(1.0, 1.0, 1.0),
    vec3f(1.0, -1.0, 1.0),
    vec3f(1.0, -1.0, -1.0),
    vec3f(1.0, -1.0, 1.0),
    vec3f(-1.0, -1.0, 1.0),
    vec3f(1.0, -1.0, -1.0),
    vec3f(-1.0, -1.0, 1.0),
    vec3f(-1.0, -1.0, -1.0),
    vec3f(-1.0, 1.0, -1.0),
    vec3f(-1.0, 1.0, 1.0),
    vec3f(1.0, 1.0, 1.0),
    vec3f(-1.0, 1.0, -1.0),
    vec3f(1.0, 1.0, 1.0),
    vec3f(1.0, 1.0, -1.0),
    vec3f(-1.0, 1.0, -1.0),
    vec3f(1.0, 1.0, -1.0),
    vec3f(1.0, -1.0, -1.0),
    vec3f(-1.0, 1.0, -1.0),
    vec3f(1.0, -1.0, -1.0),
    vec3f(-1.0, -1.0, -1.0),
    vec3f(-1.0, -1.0, 1.0),
    vec3f(1.0, -1.0, 1.0),
    vec3f(1.0, 1.0, 1.0),
    vec3f(-1.0, -1.0, 1.0),
    vec3f(1.0, 1.0, 1.0),
    vec3f(-1.0, 1.0, 1.0)

);

struct VOut {
    @builtin(position) pos: vec4f,
    @location(0) world: vec3f,
    @location(1) @interpolate(flat) inst: u32,
}

@vertex
fn vs(@builtin(vertex_index) vi: u32, @builtin(instance_index) ii: u32) -> VOut {
    let p = prims[ii];
    let c = CUBE[vi];
    let w = p.centre.xyz + p.ax0.xyz * (p.ax0.w * c.x) + p.ax1.xyz * (p.ax1.w * c.y) + p.ax2.xyz * (p.ax2.w * c.z);
    var o: VOut;
    o.pos = cam.view_proj * vec4f(w, 1.0);
    o.world = w;
    o.inst = ii;
    return o;
}

fn hash2(q: vec2f) -> f32 {
    return fract(sin(dot(q, vec2f(127.1, 311.7))) * 43758.5453);
}

// Albedo of pattern `id` at surface coordinates (s, t) in mm.
fn pattern(p: Prim, st: vec2f) -> vec3f {
    let id = i32(p.c0.w + 0.5);
    let per = max(p.c1.w, 1.0);
    let g = st / per;
    var m = 0.0;
    var shade = 1.0;
    switch id {
        case 1: { m = step(0.5, fract(g.y)); }
        case 2: { m = f32((i32(floor(g.x)) + i32(floor(g.y))) & 1); }
        case 3: {
            let f = fract(g);
            m = f32(min(min(f.x, 1.0 - f.x), min(f.y, 1.0 - f.y)) < 0.025);
            shade = 0.9 + 0.2 * hash2(floor(g));
        }
        case 4: {
            let f = fract(g.x);
            m = f32(min(f, 1.0 - f) < 0.03);
            shade = 0.93 + 0.14 * hash2(vec2f(floor(g.x), 3.0));
        }
        case 5: { m = step(0.5, fract((st.x + st.y) / per)); }
        case 6: { m = f32(length(fract(g) - vec2f(0.5)) < 0.28); }
        default: { m = 0.0; }
    }
    return mix(p.c0.rgb, p.c1.rgb, m) * shade;
}

// Soft contact shadow at floor point `x`: each caster is projected along the
// light onto the floor as a Gaussian blob that widens and fades with height.
fn contact_shadow(x: vec3f) -> f32 {
    let n = u32(scene.light.w);
    let l = scene.light_dir.xyz;
    var lit = 1.0;
    for (var i = 0u; i < n; i++) {
        let q = scene.pts[i];
        let h = max(q.z - x.z, 0.0);
        let proj = q.xy - l.xy * (h / max(l.z, 0.2));
        let sigma = q.w + 0.18 * h;
        let d = x.xy - proj;
        let o = exp(-dot(d, d) / (2.0 * sigma * sigma)) * exp(-h / 900.0);
        lit *= 1.0 - 0.45 * o;
    }
    return 1.0 - lit;
}

fn shade(p: Prim, x: vec3f, n: vec3f, st: vec2f) -> vec4f {
    let albedo = pattern(p, st);
    let l = scene.light_dir.xyz;
    var sh = 0.0;
    if p.extra.x > 0.5 {
        sh = contact_shadow(x) * scene.light.z;
    }
    let v = normalize(cam.eye.xyz - x);
    let diff = max(dot(n, l), 0.0);
    let hv = normalize(l + v);
    let spec = p.extra.y * pow(max(dot(n, hv), 0.0), 24.0) * (1.0 - sh);
    let c = albedo * (scene.light.x * (1.0 - 0.6 * sh) + scene.light.y * diff * (1.0 - sh)) + vec3f(spec);
    return vec4f(clamp(c, vec3f(0.0), vec3f(1.0)), 1.0);
}

fn to_local(p: Prim, d: vec3f) -> vec3f {
    return vec3f(dot(d, p.ax0.xyz), dot(d, p.ax1.xyz), dot(d, p.ax2.xyz));
}

fn to_world(p: Prim, d: vec3f) -> vec3f {
    return p.ax0.xyz * d.x + p.ax1.xyz * d.y + p.ax2.xyz * d.z;
}

@fragment
fn fs_box(in: VOut) -> @location(0) vec4f {
    let p = prims[in.inst];
    let lp = to_local(p, in.world - p.centre.xyz);
    let half = vec3f(p.ax0.w, p.ax1.w, p.ax2.w);
    let r = abs(lp) / half;
    var n = vec3f(0.0);
    var st = vec2f(0.0);
    if r.z >= r.x && r.z >= r.y {
        n = vec3f(0.0, 0.0, sign(lp.z));
        st = lp.xy;
    } else if r.x >= r.y {
        n = vec3f(sign(lp.x), 0.0, 0.0);
        st = lp.yz;
    } else {
        n = vec3f(0.0, sign(lp.y), 0.0);
        st = lp.xz;
    }
    return shade(p, in.world, normalize(to_world(p, n)), st);
}

// iq's rounded-cone intersection (spheres of radius ra at pa and rb at pb and
// the cone tangent to both); returns (t, normal) or t < 0 for a miss.
fn round_cone(ro: vec3f, rd: vec3f, pa: vec3f, pb: vec3f, ra: f32, rb: f32) -> vec4f {
    let ba = pb - pa;
    let oa = ro - pa;
    let ob = ro - pb;
    let rr = ra - rb;
    let m0 = dot(ba, ba);
    let m1 = dot(ba, oa);
    let m2 = dot(ba, rd);
    let m3 = dot(rd, oa);
    let m5 = dot(oa, oa);
    let m6 = dot(ob, rd);
    let m7 = dot(ob, ob);
    let d2 = m0 - rr * rr;
    let k2 = d2 - m2 * m2;
    let k1 = d2 * m3 - m1 * m2 + m2 * rr * ra;
    let k0 = d2 * m5 - m1 * m1 + m1 * rr * ra * 2.0 - m0 * ra * ra;
    let h = k1 * k1 - k0 * k2;
    if h < 0.0 {
        return vec4f(-1.0);
    }
    let t = (-sqrt(h) - k1) / k2;
    let y = m1 - ra * rr + t * m2;
    if y > 0.0 && y < d2 {
        return vec4f(t, normalize(d2 * (oa + t * rd) - ba * y));
    }
    let h1 = m3 * m3 - m5 + ra * ra;
    let h2 = m6 * m6 - m7 + rb * rb;
    if max(h1, h2) < 0.0 {
        return vec4f(-1.0);
    }
    var r = vec4f(1e20);
    if h1 > 0.0 {
        let t1 = -m3 - sqrt(h1);
        r = vec4f(t1, (oa + t1 * rd) / ra);
    }
    if h2 > 0.0 {
        let t2 = -m6 - sqrt(h2);
        if t2 < r.x {
            r = vec4f(t2, (ob + t2 * rd) / rb);
        }
    }
    return r;
}

struct FOut {
    @location(0) color: vec4f,
    @builtin(frag_depth) depth: f32,
}

@fragment
fn fs_impostor(in: VOut) -> FOut {
    let p = prims[in.inst];
    let dir = normalize(in.world - cam.eye.xyz);
    let half = vec3f(p.ax0.w, p.ax1.w, p.ax2.w);
    // Start the ray outside the bounding box, in local metres about its centre.
    let back = 2.0 * length(half);
    let ro = to_local(p, in.world - dir * back - p.centre.xyz) * 0.001;
    let rd = to_local(p, dir);
    var hit = vec4f(-1.0);
    var st = vec2f(0.0);
    let kind = i32(p.centre.w + 0.5);
    if kind == 1 {
        let hl = p.cone.x * 0.001;
        hit = round_cone(ro, rd, vec3f(0.0, 0.0, -hl), vec3f(0.0, 0.0, hl), p.cone.y * 0.001, p.cone.z * 0.001);
    } else {
        let rad = half * 0.001;
        let o = ro / rad;
        let d = rd / rad;
        let a = dot(d, d);
        let b = dot(o, d);
        let c = dot(o, o) - 1.0;
        let disc = b * b - a * c;
        if disc >= 0.0 {
            let t = (-b - sqrt(disc)) / a;
            let q = (o + t * d) / rad;
            hit = vec4f(t, normalize(q));
        }
    }
    if hit.x < 0.0 || hit.x > 1e19 {
        discard;
    }
    let lp = ro + hit.x * rd;
    let world = p.centre.xyz + to_world(p, lp) * 1000.0;
    let rmean = 0.5 * (p.ax0.w + p.ax1.w);
    st = vec2f(atan2(lp.y, lp.x) * rmean, lp.z * 1000.0);
    let clip = cam.view_proj * vec4f(world, 1.0);
    var o: FOut;
    o.color = shade(p, world, normalize(to_world(p, hit.yzw)), st);
    o.depth = clip.z / clip.w;
    return o;
}
