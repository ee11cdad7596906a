//! The studio's config (`configs/studio.toml`); every field has a default so
//! `geoaware studio --out DIR` works without a file.

use serde::{Deserialize, Serialize};

/// Everything `geoaware studio` needs. Lengths in mm, angles in degrees.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct StudioConfig {
    /// Seed of every random choice (proportions, clothing, rig offsets, motion phases).
    pub seed: u64,
    /// Full-frame size in pixels.
    pub width: u32,
    pub height: u32,
    /// Frames per second of the written sequences.
    pub fps: f64,
    /// Frames rendered per (subject, action) sequence.
    pub frames_per_action: usize,
    /// Subjects to render (any names; appearance is derived from the name and the seed).
    pub subjects: Vec<String>,
    /// Names that are test subjects (they wear test-only colours and patterns);
    /// names not in `subjects` are ignored, so `--set subjects=[...]` needs no change here.
    pub test_subjects: Vec<String>,
    /// Procedural actions: any of walking, turning, arm_raises, crouching, reaching, waving.
    pub actions: Vec<String>,
    /// Real motion: DeepMimic clips (`mocap_dir/humanoid3d_NAME.txt` or
    /// `mocap_dir/NAME.txt`, e.g. walk, run, jump, kick, punch, spin,
    /// dance_a, cartwheel, crawl, getup_faceup) that every subject performs
    /// once each, as sequences `mocap_NAME`, beside the procedural actions.
    pub mocap: Vec<String>,
    /// Where the clips are (`python3 tools/fetch_motions.py` puts them in motions/deepmimic).
    pub mocap_dir: String,
    /// Give the bodies visible front / back cues: eyes and a mouth on the
    /// face and a print on the chest's front (real people are not symmetric
    /// front to back; the default bodies almost are at 64 px).
    pub front_cues: bool,
    /// PNG compression: fast, default (zlib's default level: 2.5x smaller than fast) or best.
    pub png: String,
    pub rig: RigConfig,
    pub light: LightConfig,
    pub bvh: BvhConfig,
}

/// The camera rig: `cameras` cameras on a circle around the origin, looking at
/// a point above it, with seeded random offsets.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct RigConfig {
    pub cameras: usize,
    /// Distance of each camera from the vertical axis through the origin.
    pub distance_mm: f64,
    pub distance_jitter_mm: f64,
    /// Camera centre height above the floor.
    pub height_mm: f64,
    pub height_jitter_mm: f64,
    /// Azimuth of camera 0 (degrees, from +x towards +y); the others follow at 360/cameras.
    pub azimuth0_deg: f64,
    pub azimuth_jitter_deg: f64,
    /// The point the cameras look at: (0, 0, target_height_mm), each with a jitter.
    pub target_height_mm: f64,
    pub target_jitter_mm: f64,
    /// Focal length in units of the image width (fx = fy = focal * width).
    pub focal: f64,
    /// Relative jitter of the focal length (e.g. 0.02 = 2%).
    pub focal_jitter: f64,
    /// Principal point offset from the image centre, jitter in pixels.
    pub principal_jitter_px: f64,
    /// Roll jitter about the optical axis.
    pub roll_jitter_deg: f64,
    /// Draw new random offsets for every subject (as Human3.6M's per-subject
    /// calibrations); false: one rig for the whole dataset.
    pub per_subject: bool,
}

/// Ambient plus one directional light.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct LightConfig {
    pub ambient: f64,
    pub diffuse: f64,
    /// Direction towards the light (world, need not be unit).
    pub direction: [f64; 3],
    /// Darkness of the contact shadow under the body (0 = none, 1 = black).
    pub shadow: f64,
}

/// How a `--bvh` file drives the body.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct BvhConfig {
    /// Millimetres per BVH unit (10 for cm, 25.4 for inches, 1000 for m).
    pub scale: f64,
    /// The BVH's up axis: y (most files, CMU) or z.
    pub up: String,
    /// Use every n-th BVH frame (e.g. 4 takes a 120 Hz CMU file to 30 Hz).
    pub frame_step: usize,
    /// Centre the motion's mean root position over the origin (horizontally).
    pub center: bool,
    /// Put the lowest foot of the whole clip on the floor (ankle at `ankle_height_mm`).
    pub ground: bool,
    pub ankle_height_mm: f64,
}

impl Default for StudioConfig {
    fn default() -> Self {
        let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
        Self {
            seed: 1,
            width: 256,
            height: 256,
            fps: 25.0,
            frames_per_action: 150,
            subjects: s(&["S1", "S5", "S6", "S7", "S8", "S9", "S11"]),
            test_subjects: s(&["S9", "S11"]),
            actions: s(&["walking", "turning", "arm_raises", "crouching", "reaching"]),
            mocap: vec![],
            mocap_dir: "motions/deepmimic".into(),
            front_cues: false,
            png: "default".into(),
            rig: RigConfig::default(),
            light: LightConfig::default(),
            bvh: BvhConfig::default(),
        }
    }
}

impl Default for RigConfig {
    fn default() -> Self {
        Self {
            cameras: 4,
            distance_mm: 4000.0,
            distance_jitter_mm: 250.0,
            height_mm: 1500.0,
            height_jitter_mm: 100.0,
            azimuth0_deg: 45.0,
            azimuth_jitter_deg: 6.0,
            target_height_mm: 900.0,
            target_jitter_mm: 80.0,
            focal: 1.1,
            focal_jitter: 0.03,
            principal_jitter_px: 2.0,
            roll_jitter_deg: 1.0,
            per_subject: true,
        }
    }
}

impl Default for LightConfig {
    fn default() -> Self {
        Self { ambient: 0.45, diffuse: 0.65, direction: [0.35, -0.25, 1.0], shadow: 0.6 }
    }
}

impl Default for BvhConfig {
    fn default() -> Self {
        Self { scale: 10.0, up: "y".into(), frame_step: 1, center: true, ground: true, ankle_height_mm: 80.0 }
    }
}
