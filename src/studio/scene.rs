//! The static room (tiled floor, panelled walls, a few boxes) and the camera rig.

use super::config::RigConfig;
use super::raster::{Cam, Material, Pattern, Prim};
use crate::geom::*;
use crate::rng::Rng;

/// Half the side of the square room (mm); walls stand at +-ROOM_HALF.
pub const ROOM_HALF: f64 = 5200.0;
/// Wall height (mm).
pub const WALL_HEIGHT: f64 = 4500.0;

/// The room's boxes: floor, four walls, furniture.
pub fn room() -> Vec<Prim> {
    let x = [1.0, 0.0, 0.0];
    let y = [0.0, 1.0, 0.0];
    let z = [0.0, 0.0, 1.0];
    let axes = (x, y, z);
    let mut v = Vec::new();
    let floor = Material {
        c0: [0.72, 0.68, 0.60],
        c1: [0.35, 0.33, 0.30],
        pattern: Pattern::Tiles,
        period: 600.0,
        specular: 0.06,
        shadow: true,
    };
    v.push(Prim::cuboid([0.0, 0.0, -20.0], axes, [ROOM_HALF + 100.0, ROOM_HALF + 100.0, 20.0], &floor));
    let walls: [([f64; 3], [f64; 3], [f64; 3]); 4] = [
        ([ROOM_HALF + 50.0, 0.0, 0.0], [50.0, ROOM_HALF + 100.0, 0.0], [0.55, 0.62, 0.70]),
        ([-ROOM_HALF - 50.0, 0.0, 0.0], [50.0, ROOM_HALF + 100.0, 0.0], [0.70, 0.66, 0.55]),
        ([0.0, ROOM_HALF + 50.0, 0.0], [ROOM_HALF + 100.0, 50.0, 0.0], [0.62, 0.70, 0.60]),
        ([0.0, -ROOM_HALF - 50.0, 0.0], [ROOM_HALF + 100.0, 50.0, 0.0], [0.72, 0.60, 0.58]),
    ];
    for (i, (c, h, col)) in walls.iter().enumerate() {
        let m = Material {
            c0: *col,
            c1: scale(*col, 0.55),
            pattern: Pattern::Panels,
            period: 700.0 + 150.0 * i as f64,
            specular: 0.02,
            shadow: false,
        };
        v.push(Prim::cuboid([c[0], c[1], WALL_HEIGHT / 2.0], axes, [h[0], h[1], WALL_HEIGHT / 2.0], &m));
    }
    // Furniture near the walls, between the cameras.
    // (floor position, half extents, yaw, colour, pattern)
    type Furniture = ([f64; 2], [f64; 3], f64, [f64; 3], Pattern);
    let boxes: [Furniture; 5] = [
        ([0.0, 4500.0], [450.0, 350.0, 400.0], 0.3, [0.60, 0.42, 0.22], Pattern::Checks),
        ([4500.0, -900.0], [300.0, 500.0, 900.0], -0.2, [0.25, 0.30, 0.45], Pattern::Solid),
        ([-4500.0, 1200.0], [400.0, 400.0, 300.0], 0.6, [0.70, 0.25, 0.20], Pattern::Stripes),
        ([-1200.0, -4500.0], [700.0, 300.0, 450.0], 0.1, [0.30, 0.50, 0.30], Pattern::Checks),
        ([3000.0, 4400.0], [250.0, 250.0, 750.0], 0.8, [0.85, 0.85, 0.80], Pattern::Stripes),
    ];
    for (c, h, yaw, col, pat) in boxes {
        let (s, co) = f64::sin_cos(yaw);
        let m = Material { c0: col, c1: scale(col, 0.6), pattern: pat, period: 200.0, specular: 0.1, shadow: false };
        v.push(Prim::cuboid([c[0], c[1], h[2]], ([co, s, 0.0], [-s, co, 0.0], z), h, &m));
    }
    v
}

/// The rig for one subject (or the whole dataset): cameras named `cam0`, `cam1`, ...
pub fn rig(cfg: &RigConfig, width: u32, height: u32, rng: &mut Rng) -> Vec<Cam> {
    let n = cfg.cameras;
    (0..n)
        .map(|i| {
            let j = |rng: &mut Rng, a: f64| rng.range(-a, a);
            let az = deg(cfg.azimuth0_deg + 360.0 * i as f64 / n as f64 + j(rng, cfg.azimuth_jitter_deg));
            let d = cfg.distance_mm + j(rng, cfg.distance_jitter_mm);
            let c = [d * az.cos(), d * az.sin(), cfg.height_mm + j(rng, cfg.height_jitter_mm)];
            let tj = cfg.target_jitter_mm;
            let target = [j(rng, tj), j(rng, tj), cfg.target_height_mm + j(rng, tj)];
            let fwd = normalize_or(sub(target, c), [1.0, 0.0, 0.0]);
            let right = normalize_or(cross(fwd, [0.0, 0.0, 1.0]), [0.0, -1.0, 0.0]);
            let down = cross(fwd, right);
            let roll = deg(j(rng, cfg.roll_jitter_deg));
            let (s, co) = roll.sin_cos();
            let x = add(scale(right, co), scale(down, s));
            let y = add(scale(right, -s), scale(down, co));
            let r = [x, y, fwd];
            let t = scale(mat_vec(&r, c), -1.0);
            let f = cfg.focal * width as f64 * (1.0 + j(rng, cfg.focal_jitter));
            let pj = cfg.principal_jitter_px;
            let k = [
                [f, 0.0, (width as f64 - 1.0) / 2.0 + j(rng, pj)],
                [0.0, f, (height as f64 - 1.0) / 2.0 + j(rng, pj)],
                [0.0, 0.0, 1.0],
            ];
            Cam { name: format!("cam{i}"), width, height, k, r, t }
        })
        .collect()
}
