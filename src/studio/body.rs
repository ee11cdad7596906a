//! Subjects: body proportions and clothing drawn from the seed and the
//! subject's name, and the body as tapered capsules and ellipsoids on the
//! 17 joints of a pose.

use super::motion::{Pose, Skeleton};
use super::raster::{basis_from, Material, Pattern, Prim};
use crate::geom::*;
use crate::rng::Rng;

/// One subject: name, split, skeleton, girth and clothing.
#[derive(Clone, Debug)]
pub struct Subject {
    pub name: String,
    pub test: bool,
    pub skeleton: Skeleton,
    /// Limb and torso thickness factor (1 = average).
    pub girth: f64,
    pub look: Look,
    /// Cues that tell the front from the back ([`StudioConfig::front_cues`]):
    /// eyes and a mouth on the face, a print on the chest's front.
    ///
    /// [`StudioConfig::front_cues`]: crate::studio::StudioConfig::front_cues
    pub front_cues: bool,
}

/// Clothing, skin and hair.
#[derive(Clone, Debug, PartialEq)]
pub struct Look {
    pub skin: [f64; 3],
    pub hair: [f64; 3],
    pub long_hair: bool,
    pub top: Material,
    pub trousers: Material,
    pub shoes: [f64; 3],
    pub long_sleeves: bool,
    pub shorts: bool,
}

type C = [f64; 3];
/// Top colours worn by training subjects only.
pub const TRAIN_TOPS: &[C] = &[
    [0.78, 0.14, 0.12],
    [0.15, 0.32, 0.78],
    [0.18, 0.62, 0.25],
    [0.92, 0.80, 0.18],
    [0.90, 0.90, 0.88],
    [0.92, 0.50, 0.12],
    [0.10, 0.55, 0.58],
];
/// Top colours worn by test subjects only.
pub const TEST_TOPS: &[C] = &[[0.55, 0.20, 0.70], [0.96, 0.52, 0.72], [0.62, 0.86, 0.20], [0.50, 0.78, 0.96]];
pub const TRAIN_TROUSERS: &[C] = &[[0.18, 0.24, 0.45], [0.10, 0.10, 0.11], [0.62, 0.56, 0.40], [0.32, 0.32, 0.34]];
pub const TEST_TROUSERS: &[C] = &[[0.48, 0.10, 0.14], [0.86, 0.82, 0.70], [0.55, 0.30, 0.12]];
/// Patterns of training and of test tops.
pub const TRAIN_PATTERNS: &[Pattern] = &[Pattern::Solid, Pattern::Stripes, Pattern::Checks];
pub const TEST_PATTERNS: &[Pattern] = &[Pattern::Diagonal, Pattern::Dots];
const SKINS: &[C] =
    &[[0.96, 0.80, 0.68], [0.86, 0.66, 0.50], [0.66, 0.46, 0.32], [0.46, 0.30, 0.20], [0.92, 0.72, 0.60]];
const HAIRS: &[C] =
    &[[0.06, 0.05, 0.05], [0.25, 0.15, 0.08], [0.45, 0.30, 0.15], [0.85, 0.72, 0.40], [0.55, 0.55, 0.55]];
const SHOES: &[C] = &[[0.08, 0.08, 0.08], [0.85, 0.85, 0.85], [0.35, 0.22, 0.12], [0.25, 0.25, 0.3]];

/// FNV-1a of a name (mixes the subject into the seed).
pub fn name_hash(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x100_0000_01b3))
}

fn pick<T: Copy>(rng: &mut Rng, v: &[T]) -> T {
    v[rng.below(v.len())]
}

impl Subject {
    /// The subject `name`; `index` is its position among the subjects of its
    /// split (so that subjects of one split get different top colours).
    pub fn new(name: &str, test: bool, index: usize, seed: u64) -> Subject {
        let mut rng = Rng::new(seed ^ name_hash(name));
        let height = rng.range(0.90, 1.08);
        let legs = rng.range(0.95, 1.05);
        let arms = rng.range(0.95, 1.05);
        let shoulders = rng.range(0.92, 1.10);
        let girth = rng.range(0.85, 1.25);
        let (tops, trousers, patterns) =
            if test { (TEST_TOPS, TEST_TROUSERS, TEST_PATTERNS) } else { (TRAIN_TOPS, TRAIN_TROUSERS, TRAIN_PATTERNS) };
        // Offset by the seed so that different seeds dress subjects differently.
        let off = (seed as usize) % tops.len();
        let top_c = tops[(index + off) % tops.len()];
        let top_c2 = tops[(index + off + 1 + rng.below(tops.len() - 1)) % tops.len()];
        let pattern = patterns[(index + rng.below(patterns.len())) % patterns.len()];
        let top = Material {
            c0: top_c,
            c1: if pattern == Pattern::Solid { top_c } else { top_c2 },
            pattern,
            period: rng.range(70.0, 120.0),
            specular: 0.08,
            shadow: false,
        };
        let tr = trousers[(index + rng.below(trousers.len())) % trousers.len()];
        let look = Look {
            skin: pick(&mut rng, SKINS),
            hair: pick(&mut rng, HAIRS),
            long_hair: rng.uniform() < 0.4,
            top,
            trousers: Material { specular: 0.04, ..Material::solid(tr) },
            shoes: pick(&mut rng, SHOES),
            long_sleeves: rng.uniform() < 0.5,
            shorts: rng.uniform() < 0.2,
        };
        Subject {
            name: name.into(),
            test,
            skeleton: Skeleton::new(height, legs, arms, shoulders),
            girth,
            look,
            front_cues: false,
        }
    }

    /// The body at `pose` (world mm): primitives for the impostor pipeline, and
    /// the contact-shadow casters (xyz, radius).
    pub fn primitives(&self, j: &Pose) -> (Vec<Prim>, Vec<[f32; 4]>) {
        let g = self.girth;
        let s = &self.skeleton;
        let lk = &self.look;
        let skin = Material { specular: 0.12, ..Material::solid(lk.skin) };
        let hair = Material { specular: 0.15, ..Material::solid(lk.hair) };
        let shoes = Material { specular: 0.2, ..Material::solid(lk.shoes) };
        let top = lk.top;
        let trousers = lk.trousers;
        let mut p = Vec::with_capacity(28);
        // Body frame from the hips and the spine.
        let up_t = normalize_or(sub(j[8], j[0]), [0.0, 0.0, 1.0]);
        let left = normalize_or(sub(j[4], j[1]), [0.0, 1.0, 0.0]);
        let fwd = normalize_or(cross(left, [0.0, 0.0, 1.0]), [1.0, 0.0, 0.0]);
        let left_t = normalize_or(sub(j[11], j[14]), left);
        let fwd_t = normalize_or(cross(left_t, up_t), fwd);
        let left_t = cross(up_t, fwd_t);
        // Legs.
        let legs = if lk.shorts { skin } else { trousers };
        for (hip, knee, ankle) in [(1, 2, 3), (4, 5, 6)] {
            p.push(Prim::capsule(j[hip], 85.0 * g, j[knee], 55.0 * g, &trousers));
            p.push(Prim::capsule(j[knee], 52.0 * g, j[ankle], 37.0 * g.sqrt(), &legs));
            let foot_c = add(add(j[ankle], scale(fwd, 55.0 * s.shin / 420.0)), [0.0, 0.0, -40.0]);
            p.push(Prim::ellipsoid(foot_c, (fwd, left, [0.0, 0.0, 1.0]), [115.0 * s.shin / 420.0, 46.0, 40.0], &shoes));
        }
        // Pelvis (trousers) and torso (top).
        p.push(Prim::capsule(j[1], 95.0 * g, j[4], 95.0 * g, &trousers));
        let abdomen = lerp(j[0], j[8], 0.42);
        p.push(Prim::ellipsoid(
            abdomen,
            (fwd_t, left_t, up_t),
            [105.0 * g, (s.hip_half + 45.0) * g.sqrt(), 0.6 * norm(sub(j[8], j[0]))],
            &top,
        ));
        let up_c = normalize_or(sub(j[8], j[7]), up_t);
        let chest = lerp(j[7], j[8], 0.55);
        p.push(Prim::ellipsoid(
            chest,
            (fwd_t, left_t, up_c),
            [115.0 * g, s.shoulder_half * 0.95, 0.62 * norm(sub(j[8], j[7])) + 60.0],
            &top,
        ));
        p.push(Prim::capsule(j[14], 58.0 * g, j[11], 58.0 * g, &top));
        // Neck and head (the head joint is the centre of the skull).
        p.push(Prim::capsule(j[8], 48.0 * g.sqrt(), j[10], 45.0, &skin));
        let up_h = normalize_or(sub(j[10], j[9]), up_t);
        let fwd_h = normalize_or(sub(fwd_t, scale(up_h, dot(fwd_t, up_h))), fwd_t);
        let left_h = cross(up_h, fwd_h);
        let hr = s.head / 120.0;
        p.push(Prim::ellipsoid(j[10], (fwd_h, left_h, up_h), [98.0 * hr, 82.0 * hr, 112.0 * hr], &skin));
        p.push(Prim::ellipsoid(
            add(j[10], scale(fwd_h, 92.0 * hr)),
            (fwd_h, left_h, up_h),
            [22.0 * hr, 14.0 * hr, 24.0 * hr],
            &skin,
        ));
        if self.front_cues {
            // Eyes and a mouth on the face, a print on the chest's front (the
            // top's complementary colour): the back stays plain.
            let eye = Material { specular: 0.3, ..Material::solid([0.04, 0.04, 0.05]) };
            for side in [-1.0, 1.0] {
                let c = add(
                    add(j[10], scale(fwd_h, 84.0 * hr)),
                    add(scale(left_h, side * 34.0 * hr), scale(up_h, 18.0 * hr)),
                );
                p.push(Prim::ellipsoid(c, (fwd_h, left_h, up_h), [14.0 * hr, 13.0 * hr, 11.0 * hr], &eye));
            }
            let mouth = Material::solid([0.55, 0.12, 0.12]);
            let c = add(add(j[10], scale(fwd_h, 80.0 * hr)), scale(up_h, -48.0 * hr));
            p.push(Prim::ellipsoid(c, (fwd_h, left_h, up_h), [14.0 * hr, 26.0 * hr, 8.0 * hr], &mouth));
            let print = Material::solid(top.c0.map(|v| 1.0 - 0.8 * v));
            let c = add(chest, scale(fwd_t, 115.0 * g - 20.0));
            p.push(Prim::ellipsoid(
                c,
                (fwd_t, left_t, up_c),
                [30.0, 0.5 * s.shoulder_half, 0.35 * norm(sub(j[8], j[7])) + 20.0],
                &print,
            ));
        }
        let hair_c = add(add(j[10], scale(up_h, 22.0 * hr)), scale(fwd_h, -14.0 * hr));
        let hair_r = if lk.long_hair { [96.0, 88.0, 118.0] } else { [93.0, 86.0, 104.0] };
        p.push(Prim::ellipsoid(hair_c, (fwd_h, left_h, up_h), scale(hair_r, hr), &hair));
        if lk.long_hair {
            let back = add(add(j[10], scale(fwd_h, -55.0 * hr)), scale(up_h, -60.0 * hr));
            p.push(Prim::ellipsoid(back, (fwd_h, left_h, up_h), scale([55.0, 80.0, 105.0], hr), &hair));
        }
        // Arms.
        let fore = if lk.long_sleeves { top } else { skin };
        for (sh, el, wr) in [(11, 12, 13), (14, 15, 16)] {
            p.push(Prim::capsule(j[sh], 52.0 * g, j[el], 40.0 * g, &top));
            p.push(Prim::capsule(j[el], 39.0 * g, j[wr], 29.0 * g.sqrt(), &fore));
            let d = normalize_or(sub(j[wr], j[el]), [0.0, 0.0, -1.0]);
            let (u, v, _) = basis_from(d);
            p.push(Prim::ellipsoid(add(j[wr], scale(d, 75.0)), (u, v, d), [40.0, 24.0, 80.0], &skin));
        }
        // Shadow casters: joints and bone midpoints.
        let mut pts = Vec::with_capacity(33);
        for q in j.iter() {
            pts.push([q[0] as f32, q[1] as f32, q[2] as f32, (60.0 * g) as f32]);
        }
        for b in crate::data::format::BONES {
            let m = lerp(j[b[0]], j[b[1]], 0.5);
            pts.push([m[0] as f32, m[1] as f32, m[2] as f32, (60.0 * g) as f32]);
        }
        (p, pts)
    }
}
