//! The procedural motion generator: joint angles from smooth functions of time
//! per action, clamped to joint limits, and forward kinematics on the 17-joint
//! skeleton of [`crate::data::format::JOINTS`] with per-subject bone lengths.
//!
//! World frame: mm, z up, floor at z = 0. The body's own frame is
//! forward `f`, left `l`, up `u` (from the root yaw).

use crate::geom::*;
use crate::rng::Rng;

/// Joint positions of one frame, world mm, in [`crate::data::format::JOINTS`] order.
pub type Pose = [V3; 17];

/// Bone lengths and offsets of one subject (mm).
#[derive(Clone, Debug, PartialEq)]
pub struct Skeleton {
    /// Half the distance between the hips, and how far below the pelvis they sit.
    pub hip_half: f64,
    pub hip_drop: f64,
    pub thigh: f64,
    pub shin: f64,
    /// Height of the ankle joint above the sole.
    pub ankle_height: f64,
    /// pelvis -> spine, spine -> thorax, thorax -> neck, neck -> head (centre of the head).
    pub spine_low: f64,
    pub spine_high: f64,
    pub neck: f64,
    pub head: f64,
    /// Half the distance between the shoulders, and how far below the thorax they sit.
    pub shoulder_half: f64,
    pub shoulder_drop: f64,
    pub upper_arm: f64,
    pub forearm: f64,
}

impl Skeleton {
    /// A 1.75 m adult scaled by `height` (1 = 1.75 m), with leg / arm / shoulder
    /// length factors.
    pub fn new(height: f64, legs: f64, arms: f64, shoulders: f64) -> Self {
        let h = height;
        Self {
            hip_half: 120.0 * h,
            hip_drop: 40.0 * h,
            thigh: 430.0 * h * legs,
            shin: 420.0 * h * legs,
            ankle_height: 80.0 * h,
            spine_low: 220.0 * h,
            spine_high: 250.0 * h,
            neck: 110.0 * h,
            head: 120.0 * h,
            shoulder_half: 160.0 * h * shoulders,
            shoulder_drop: 25.0 * h,
            upper_arm: 290.0 * h * arms,
            forearm: 260.0 * h * arms,
        }
    }
    /// Standing height to the top of the head (mm), with a head radius of 0.95 * `head`.
    pub fn stature(&self) -> f64 {
        self.ankle_height
            + self.shin
            + self.thigh
            + self.hip_drop
            + self.spine_low
            + self.spine_high
            + self.neck
            + self.head * 1.95
    }
}

/// Joint angles of one frame (radians). Sides are indexed 0 = right, 1 = left.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Angles {
    /// Root (pelvis) position on the floor plane (mm) and heading (0 = facing +x).
    pub root_xy: [f64; 2],
    pub yaw: f64,
    /// Forward lean, side bend (towards the left), twist (towards the left) of the spine.
    pub spine_pitch: f64,
    pub spine_roll: f64,
    pub spine_twist: f64,
    pub neck_pitch: f64,
    pub head_yaw: f64,
    /// Hip flexion (leg forward), abduction (leg outward), knee flexion.
    pub hip_flex: [f64; 2],
    pub hip_abd: [f64; 2],
    pub knee: [f64; 2],
    /// Shoulder flexion (arm forward / up), abduction (arm sideways / up), elbow flexion.
    pub shoulder_flex: [f64; 2],
    pub shoulder_abd: [f64; 2],
    pub elbow: [f64; 2],
}

/// Joint limits (degrees, min and max) applied by [`Angles::clamped`].
pub const LIMITS: &[(&str, f64, f64)] = &[
    ("spine_pitch", -20.0, 70.0),
    ("spine_roll", -30.0, 30.0),
    ("spine_twist", -40.0, 40.0),
    ("neck_pitch", -30.0, 40.0),
    ("head_yaw", -60.0, 60.0),
    ("hip_flex", -30.0, 120.0),
    ("hip_abd", -15.0, 45.0),
    ("knee", 0.0, 145.0),
    ("shoulder_flex", -50.0, 170.0),
    ("shoulder_abd", -5.0, 170.0),
    ("elbow", 0.0, 145.0),
];

fn limit(name: &str) -> (f64, f64) {
    let l = LIMITS.iter().find(|l| l.0 == name).expect("limit table covers every angle");
    (deg(l.1), deg(l.2))
}

impl Angles {
    /// The same angles clamped to [`LIMITS`].
    pub fn clamped(&self) -> Angles {
        let c = |v: f64, n: &str| {
            let (lo, hi) = limit(n);
            v.clamp(lo, hi)
        };
        let c2 = |v: [f64; 2], n: &str| [c(v[0], n), c(v[1], n)];
        Angles {
            root_xy: self.root_xy,
            yaw: self.yaw,
            spine_pitch: c(self.spine_pitch, "spine_pitch"),
            spine_roll: c(self.spine_roll, "spine_roll"),
            spine_twist: c(self.spine_twist, "spine_twist"),
            neck_pitch: c(self.neck_pitch, "neck_pitch"),
            head_yaw: c(self.head_yaw, "head_yaw"),
            hip_flex: c2(self.hip_flex, "hip_flex"),
            hip_abd: c2(self.hip_abd, "hip_abd"),
            knee: c2(self.knee, "knee"),
            shoulder_flex: c2(self.shoulder_flex, "shoulder_flex"),
            shoulder_abd: c2(self.shoulder_abd, "shoulder_abd"),
            elbow: c2(self.elbow, "elbow"),
        }
    }
}

/// Forward kinematics: joint positions (world mm) for `a` on skeleton `s`, with
/// the lower ankle at `s.ankle_height` above the floor.
pub fn fk(s: &Skeleton, a: &Angles) -> Pose {
    let (sy, cy) = a.yaw.sin_cos();
    let f = [cy, sy, 0.0];
    let l = [-sy, cy, 0.0];
    let u = [0.0, 0.0, 1.0];
    let mut j = [[0.0; 3]; 17];
    let p = [a.root_xy[0], a.root_xy[1], 0.0];
    j[0] = p;
    // Legs: right = joints 1..3, left = 4..6.
    for side in 0..2 {
        let sg = if side == 0 { -1.0 } else { 1.0 };
        let base = 1 + 3 * side;
        let hip = add(add(p, scale(l, sg * s.hip_half)), scale(u, -s.hip_drop));
        let r_hip = mat_mul(&rot_axis(l, -a.hip_flex[side]), &rot_axis(f, sg * a.hip_abd[side]));
        let thigh = mat_vec(&r_hip, scale(u, -1.0));
        let hinge = mat_vec(&r_hip, l);
        let shin = mat_vec(&rot_axis(hinge, a.knee[side]), thigh);
        j[base] = hip;
        j[base + 1] = add(hip, scale(thigh, s.thigh));
        j[base + 2] = add(j[base + 1], scale(shin, s.shin));
    }
    // Spine: half the bend below the spine joint, all of it above.
    let r1 = mat_mul(&rot_axis(l, a.spine_pitch * 0.5), &rot_axis(f, -a.spine_roll * 0.5));
    let r2 = mat_mul(&mat_mul(&rot_axis(l, a.spine_pitch), &rot_axis(f, -a.spine_roll)), &rot_axis(u, a.spine_twist));
    j[7] = add(p, scale(mat_vec(&r1, u), s.spine_low));
    let (tf, tl, tu) = (mat_vec(&r2, f), mat_vec(&r2, l), mat_vec(&r2, u));
    j[8] = add(j[7], scale(tu, s.spine_high));
    let r_neck = rot_axis(tl, a.neck_pitch);
    j[9] = add(j[8], scale(mat_vec(&r_neck, tu), s.neck));
    let r_head = mat_mul(&rot_axis(tu, a.head_yaw), &rot_axis(tl, a.neck_pitch * 1.5));
    j[10] = add(j[9], scale(mat_vec(&r_head, tu), s.head));
    // Arms: left = 11..13, right = 14..16.
    for side in 0..2 {
        let sg = if side == 0 { -1.0 } else { 1.0 };
        let base = if side == 0 { 14 } else { 11 };
        let sh = add(add(j[8], scale(tl, sg * s.shoulder_half)), scale(tu, -s.shoulder_drop));
        let r_sh = mat_mul(&rot_axis(tl, -a.shoulder_flex[side]), &rot_axis(tf, sg * a.shoulder_abd[side]));
        let upper = mat_vec(&r_sh, scale(tu, -1.0));
        let hinge = mat_vec(&r_sh, tl);
        let fore = mat_vec(&rot_axis(hinge, -a.elbow[side]), upper);
        j[base] = sh;
        j[base + 1] = add(sh, scale(upper, s.upper_arm));
        j[base + 2] = add(j[base + 1], scale(fore, s.forearm));
    }
    let lift = s.ankle_height - j[3][2].min(j[6][2]);
    for q in j.iter_mut() {
        q[2] += lift;
    }
    j
}

/// The procedural actions [`generate`] knows.
pub const ACTIONS: &[&str] = &["walking", "turning", "arm_raises", "crouching", "reaching", "waving"];

/// Per-sequence motion style, drawn from the seed.
#[derive(Clone, Debug)]
struct Style {
    tempo: f64,
    amp: f64,
    phase: f64,
    yaw0: f64,
    dir: f64,
    start: [f64; 2],
}

/// `frames` poses of `action` at `fps` for skeleton `s`; `rng` varies tempo,
/// amplitude, phase, heading and start position. Returns `None` for an unknown action.
pub fn generate(action: &str, s: &Skeleton, frames: usize, fps: f64, rng: &mut Rng) -> Option<Vec<Pose>> {
    if !ACTIONS.contains(&action) {
        return None;
    }
    let st = Style {
        tempo: rng.range(0.85, 1.15),
        amp: rng.range(0.85, 1.15),
        phase: rng.range(0.0, std::f64::consts::TAU),
        yaw0: rng.range(-std::f64::consts::PI, std::f64::consts::PI),
        dir: if rng.uniform() < 0.5 { -1.0 } else { 1.0 },
        start: [rng.range(-250.0, 250.0), rng.range(-250.0, 250.0)],
    };
    Some((0..frames).map(|i| fk(s, &angles(action, s, i as f64 / fps, &st).clamped())).collect())
}

fn angles(action: &str, s: &Skeleton, t: f64, st: &Style) -> Angles {
    use std::f64::consts::{PI, TAU};
    let mut a = Angles { root_xy: st.start, yaw: st.yaw0, ..Default::default() };
    // A relaxed stance: slightly bent knees and elbows, arms a little out.
    a.knee = [deg(4.0); 2];
    a.hip_abd = [deg(3.0); 2];
    a.shoulder_abd = [deg(8.0); 2];
    a.elbow = [deg(12.0); 2];
    a.spine_pitch = deg(3.0);
    let cyc = |period: f64| (TAU * t * st.tempo / period + st.phase).sin();
    // 0 -> 1 -> 0 raised cosine with the given period.
    let bump = |period: f64, offset: f64| 0.5 - 0.5 * (TAU * t * st.tempo / period + st.phase + offset).cos();
    match action {
        "walking" => {
            let radius = 1100.0;
            let speed = 1000.0 * st.tempo;
            let th = st.yaw0 + st.dir * speed * t / radius;
            a.root_xy = [radius * th.cos(), radius * th.sin()];
            a.yaw = th + st.dir * PI / 2.0;
            let stride = 1.3 * (s.thigh + s.shin) / 850.0 * 1000.0;
            let w = TAU * speed / stride * t + st.phase;
            let amp = deg(24.0) * st.amp;
            a.hip_flex = [amp * w.sin(), -amp * w.sin()];
            a.knee = [
                deg(8.0) + deg(45.0) * (0.5 + 0.5 * (w + 1.3).sin()),
                deg(8.0) + deg(45.0) * (0.5 + 0.5 * (w + 1.3 + PI).sin()),
            ];
            a.shoulder_flex = [-deg(20.0) * st.amp * w.sin(), deg(20.0) * st.amp * w.sin()];
            a.elbow = [deg(20.0) + deg(10.0) * (0.5 - 0.5 * w.sin()), deg(20.0) + deg(10.0) * (0.5 + 0.5 * w.sin())];
            a.spine_twist = deg(6.0) * w.sin();
            a.spine_pitch = deg(5.0);
        }
        "turning" => {
            a.yaw = st.yaw0 + st.dir * deg(110.0) * st.amp * cyc(5.0);
            let w = TAU * 1.6 * t * st.tempo + st.phase;
            a.hip_flex = [deg(10.0) * w.sin(), -deg(10.0) * w.sin()];
            a.knee = [
                deg(6.0) + deg(18.0) * (0.5 + 0.5 * (w + 1.3).sin()),
                deg(6.0) + deg(18.0) * (0.5 - 0.5 * (w + 1.3).sin()),
            ];
            a.shoulder_flex = [-deg(8.0) * w.sin(), deg(8.0) * w.sin()];
            // The head leads the turn: proportional to the yaw rate.
            a.head_yaw = st.dir * deg(25.0) * (TAU * t * st.tempo / 5.0 + st.phase).cos();
        }
        "arm_raises" => {
            let r = bump(3.2, 0.0);
            let l = bump(3.2, PI);
            a.shoulder_abd = [deg(8.0) + deg(150.0) * st.amp * r, deg(8.0) + deg(60.0) * l];
            a.shoulder_flex = [deg(10.0) * r, deg(140.0) * st.amp * l];
            a.elbow = [deg(10.0), deg(10.0) + deg(25.0) * l];
            a.spine_roll = deg(6.0) * (l - r);
            a.neck_pitch = -deg(10.0) * (r + l) * 0.5;
        }
        "crouching" => {
            let d = bump(3.6, 0.0) * st.amp.min(1.0);
            a.hip_flex = [deg(5.0) + deg(70.0) * d; 2];
            a.knee = [deg(5.0) + deg(110.0) * d; 2];
            a.hip_abd = [deg(6.0) + deg(8.0) * d; 2];
            a.spine_pitch = deg(5.0) + deg(30.0) * d;
            a.shoulder_flex = [deg(5.0) + deg(75.0) * d; 2];
            a.elbow = [deg(15.0) + deg(15.0) * d; 2];
            a.neck_pitch = -deg(15.0) * d;
        }
        "reaching" => {
            let r = bump(4.0, 0.0);
            let l = bump(4.0, PI);
            let d = r.max(l);
            a.spine_pitch = deg(5.0) + deg(40.0) * d * st.amp;
            a.spine_twist = deg(15.0) * (l - r);
            a.hip_flex = [deg(15.0) * d; 2];
            a.knee = [deg(5.0) + deg(25.0) * d; 2];
            a.shoulder_flex = [deg(10.0) + deg(95.0) * r, deg(10.0) + deg(95.0) * l];
            a.elbow = [deg(35.0) * (1.0 - r) + deg(5.0), deg(35.0) * (1.0 - l) + deg(5.0)];
            a.neck_pitch = deg(10.0) * d;
        }
        "waving" => {
            let up = smoothstep(1.6 * bump(6.0, 0.0));
            a.shoulder_abd[0] = deg(8.0) + deg(120.0) * up;
            a.elbow[0] = deg(20.0) + up * (deg(55.0) + deg(30.0) * (TAU * 2.0 * t * st.tempo).sin());
            a.head_yaw = -deg(20.0) * up;
            a.spine_roll = deg(5.0) * up;
        }
        _ => {}
    }
    a
}
