//! 3D pose metrics of the evaluation protocol (SPEC section 4): MPJPE,
//! N-MPJPE and P-MPJPE, in mm, over the 16 non-root joints of the 17-joint
//! skeleton ([`JOINTS`]), poses root-centred at joint 0 (pelvis).
//!
//! A pose is a [`Pose`] = `[[f64; 3]; 17]`: joint `k` (index into [`JOINTS`])
//! as `[x, y, z]` in mm, in any frame (camera or world) as long as prediction
//! and ground truth share it. Every per-sample function root-centres both
//! poses itself, so a global translation of either pose never matters.
//!
//! - [`mpjpe`]: `1/16 sum_{k=1..16} |p_k - g_k|` of the root-centred poses.
//! - [`n_mpjpe`]: the root-centred prediction scaled by
//!   `s = <p, g> / <p, p>` (least squares over all 17 x 3 coordinates; the
//!   root contributes 0), then MPJPE.
//! - [`p_mpjpe`]: the root-centred prediction aligned to the root-centred
//!   ground truth by the best similarity transform over all 17 joints
//!   (rotation without reflections, scale, translation; see
//!   [`procrustes_align`]), then the mean error over the 16 non-root joints of
//!   the aligned prediction as it stands (no second root-centring).
//!
//! - [`orientation_error_deg`]: the angle of the rotation that
//!   [`procrustes_align`] removes, i.e. how far the prediction's global
//!   orientation is from the truth's; P-MPJPE is then the articulation part of
//!   the error, and N-MPJPE - P-MPJPE roughly the orientation part.
//!
//! Over a test set ([`evaluate`], [`eval_npy`]) each metric is the mean of the
//! per-frame values over all frames; per action, over that action's frames
//! (the overall figure is frame-weighted, not a mean of the action means).
//! [`PoseReport::controls`] holds trivial predictors on the same frames (e.g.
//! one constant mean pose, [`evaluate_constant`]) for a reader to judge the
//! figures against.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::data::format::{self, FormatError, JOINTS};
use crate::geom::{add, best_rotation, dot, mat_vec, norm, rotation_angle_deg, scale, sub, M3, V3};

/// Joints per pose.
pub const NUM_JOINTS: usize = 17;
/// Index of the root joint (pelvis), excluded from every metric.
pub const ROOT: usize = 0;
/// Joints the metrics average over (all but the root).
pub const EVAL_JOINTS: usize = NUM_JOINTS - 1;

/// One pose: 17 joints ([`JOINTS`] order) x `[x, y, z]`, mm.
pub type Pose = [[f64; 3]; NUM_JOINTS];

/// Errors of [`evaluate`], [`eval_npy`] and [`PoseReport::write_json`]; each
/// names the input (file or argument), and for bad values the frame and joint.
#[derive(Debug, thiserror::Error)]
pub enum PoseError {
    #[error("nothing to evaluate: {what} has no frames")]
    Empty { what: String },
    #[error("{preds} predicted poses but {gts} ground-truth poses; they must pair up frame by frame")]
    CountMismatch { preds: usize, gts: usize },
    #[error("{actions} action labels for {frames} frames; give exactly one label per frame")]
    ActionCountMismatch { actions: usize, frames: usize },
    #[error("{what}: frame {frame}, joint {joint} ({joint_name}): coordinate {axis} is {value}, not a finite number")]
    NonFinite { what: String, frame: usize, joint: usize, joint_name: &'static str, axis: char, value: f64 },
    #[error("frame {frame}: the metrics are not finite (coordinates too large for f64 arithmetic?)")]
    Overflow { frame: usize },
    #[error("{path}: shape {shape:?}, expected [F, 17, 3] (F frames x 17 joints x (x, y, z) in mm)")]
    Shape { path: String, shape: Vec<usize> },
    #[error("{pred_path} has {pred_frames} frames but {gt_path} has {gt_frames}; they must pair up frame by frame")]
    FrameMismatch { pred_path: String, pred_frames: usize, gt_path: String, gt_frames: usize },
    /// Reading or writing a file (the message names it).
    #[error(transparent)]
    Format(#[from] FormatError),
}

/// The pose translated so that the root (joint 0) is at the origin.
pub fn root_centre(p: &Pose) -> Pose {
    let r = p[ROOT];
    p.map(|j| sub(j, r))
}

/// Mean Euclidean distance over the 16 non-root joints, as the poses stand.
fn mean_non_root_error(a: &Pose, b: &Pose) -> f64 {
    (1..NUM_JOINTS).map(|k| norm(sub(a[k], b[k]))).sum::<f64>() / EVAL_JOINTS as f64
}

/// MPJPE of one sample (mm): mean Euclidean error of the 16 non-root joints
/// after root-centring both poses.
pub fn mpjpe(pred: &Pose, gt: &Pose) -> f64 {
    mean_non_root_error(&root_centre(pred), &root_centre(gt))
}

/// The N-MPJPE scale `s = <p, g> / <p, p>` of the root-centred poses (all
/// 17 x 3 coordinates; the root's are 0). A prediction with every joint at
/// the root (`<p, p> = 0`) gives 0 (any scale leaves it unchanged).
pub fn n_mpjpe_scale(pred: &Pose, gt: &Pose) -> f64 {
    let (p, g) = (root_centre(pred), root_centre(gt));
    let pp: f64 = p.iter().map(|j| dot(j, j)).sum();
    let pg: f64 = p.iter().zip(&g).map(|(a, b)| dot(a, b)).sum();
    if pp > 0.0 {
        pg / pp
    } else {
        0.0
    }
}

/// N-MPJPE of one sample (mm): MPJPE of the root-centred prediction scaled
/// by [`n_mpjpe_scale`].
pub fn n_mpjpe(pred: &Pose, gt: &Pose) -> f64 {
    let s = n_mpjpe_scale(pred, gt);
    let p = root_centre(pred).map(|j| scale(j, s));
    mean_non_root_error(&p, &root_centre(gt))
}

/// The root-centred prediction aligned to the root-centred ground truth by
/// the similarity transform minimising the squared error over all 17 joints:
/// with `x_k`, `y_k` the two sets centred on their 17-joint means `m_p`,
/// `m_g`, the proper rotation `R` (det +1, reflections excluded) by
/// [`best_rotation`], the scale `s = sum_k <y_k, R x_k> / sum_k |x_k|^2`
/// (0 for a prediction with all joints at one point) and the translation
/// `t = m_g - s R m_p`. Returns `s R p_k + t` for every joint `k`, in the
/// frame of the root-centred ground truth.
pub fn procrustes_align(pred: &Pose, gt: &Pose) -> Pose {
    let (x, y, mg, r) = procrustes_rotation(pred, gt);
    let rx: Vec<V3> = x.iter().map(|j| mat_vec(&r, j)).collect();
    let xx: f64 = x.iter().map(|j| dot(j, j)).sum();
    let yrx: f64 = y.iter().zip(&rx).map(|(a, b)| dot(a, b)).sum();
    let s = if xx > 0.0 { yrx / xx } else { 0.0 };
    let mut out = [[0.0; 3]; NUM_JOINTS];
    for (o, j) in out.iter_mut().zip(&rx) {
        *o = add(scale(j, s), mg);
    }
    out
}

/// The root-centred poses centred on their 17-joint means (`x` of `pred`, `y`
/// of `gt`), the ground truth's mean `m_g` and the best proper rotation `R`
/// taking `x` onto `y` (see [`procrustes_align`]).
fn procrustes_rotation(pred: &Pose, gt: &Pose) -> (Vec<V3>, Vec<V3>, V3, M3) {
    let (p, g) = (root_centre(pred), root_centre(gt));
    let mean = |q: &Pose| scale(q.iter().fold([0.0; 3], add), 1.0 / NUM_JOINTS as f64);
    let (mp, mg) = (mean(&p), mean(&g));
    let x: Vec<V3> = p.iter().map(|j| sub(j, mp)).collect();
    let y: Vec<V3> = g.iter().map(|j| sub(j, mg)).collect();
    let r = best_rotation(&x, &y);
    (x, y, mg, r)
}

/// The angle (degrees, 0..=180) of the rotation [`procrustes_align`] applies:
/// the error of the prediction's global orientation.
pub fn orientation_error_deg(pred: &Pose, gt: &Pose) -> f64 {
    rotation_angle_deg(&procrustes_rotation(pred, gt).3)
}

/// P-MPJPE of one sample (mm): the mean error over the 16 non-root joints of
/// [`procrustes_align`]'s aligned prediction against the root-centred ground
/// truth (no second root-centring).
pub fn p_mpjpe(pred: &Pose, gt: &Pose) -> f64 {
    mean_non_root_error(&procrustes_align(pred, gt), &root_centre(gt))
}

/// The three metrics (mm) and the number of frames they average over.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseMetrics {
    pub mpjpe: f64,
    pub n_mpjpe: f64,
    pub p_mpjpe: f64,
    /// [`orientation_error_deg`] (degrees; a mean over frames).
    #[serde(default)]
    pub orientation_deg: f64,
    pub frames: usize,
}

impl PoseMetrics {
    /// The metrics of one sample (`frames` = 1).
    pub fn of(pred: &Pose, gt: &Pose) -> Self {
        PoseMetrics {
            mpjpe: mpjpe(pred, gt),
            n_mpjpe: n_mpjpe(pred, gt),
            p_mpjpe: p_mpjpe(pred, gt),
            orientation_deg: orientation_error_deg(pred, gt),
            frames: 1,
        }
    }

    fn is_finite(&self) -> bool {
        self.mpjpe.is_finite()
            && self.n_mpjpe.is_finite()
            && self.p_mpjpe.is_finite()
            && self.orientation_deg.is_finite()
    }
}

/// How the per-frame orientation errors ([`orientation_error_deg`]) spread.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Orientation {
    /// Median over the frames (degrees).
    pub median_deg: f64,
    /// Fraction of the frames beyond 90 degrees.
    pub over_90: f64,
}

impl Orientation {
    /// Of per-frame angles (degrees); zeros when empty.
    pub fn of(angles: &[f64]) -> Self {
        if angles.is_empty() {
            return Self::default();
        }
        let mut v = angles.to_vec();
        v.sort_by(f64::total_cmp);
        let n = v.len();
        let median_deg = if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) };
        Orientation { median_deg, over_90: v.iter().filter(|&&a| a > 90.0).count() as f64 / n as f64 }
    }
}

/// A trivial predictor evaluated on the same frames as a report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Control {
    /// What it predicts, in words.
    pub what: String,
    #[serde(flatten)]
    pub metrics: PoseMetrics,
    pub orientation: Orientation,
}

/// Running sums of the per-sample metrics; [`PoseAccumulator::mean`] gives
/// the frame-weighted means.
#[derive(Clone, Debug, Default)]
pub struct PoseAccumulator {
    sum_mpjpe: f64,
    sum_n_mpjpe: f64,
    sum_p_mpjpe: f64,
    sum_orientation: f64,
    frames: usize,
}

impl PoseAccumulator {
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one sample; returns its metrics.
    pub fn add(&mut self, pred: &Pose, gt: &Pose) -> PoseMetrics {
        let m = PoseMetrics::of(pred, gt);
        self.add_metrics(&m);
        m
    }

    /// Adds already computed metrics, weighted by their `frames` (merges
    /// another accumulator's [`PoseAccumulator::mean`]).
    pub fn add_metrics(&mut self, m: &PoseMetrics) {
        let w = m.frames as f64;
        self.sum_mpjpe += m.mpjpe * w;
        self.sum_n_mpjpe += m.n_mpjpe * w;
        self.sum_p_mpjpe += m.p_mpjpe * w;
        self.sum_orientation += m.orientation_deg * w;
        self.frames += m.frames;
    }

    /// Frames added so far.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// The means over the frames added; `None` before any frame.
    pub fn mean(&self) -> Option<PoseMetrics> {
        if self.frames == 0 {
            return None;
        }
        let n = self.frames as f64;
        Some(PoseMetrics {
            mpjpe: self.sum_mpjpe / n,
            n_mpjpe: self.sum_n_mpjpe / n,
            p_mpjpe: self.sum_p_mpjpe / n,
            orientation_deg: self.sum_orientation / n,
            frames: self.frames,
        })
    }
}

/// The metrics of a test set. JSON (see [`PoseReport::write_json`]): the
/// overall `mpjpe`, `n_mpjpe`, `p_mpjpe` (mm), `orientation_deg` (mean) and
/// `frames` at the top level, `orientation` (`{median_deg, over_90}`),
/// `per_action` (action -> `{mpjpe, n_mpjpe, p_mpjpe, orientation_deg,
/// frames}`, empty when no actions were given), `controls` (name -> `{what,
/// mpjpe, ..., orientation}`: trivial predictors on the same frames; empty
/// when none were evaluated), and the protocol: `unit` ("mm"), `root`
/// ("pelvis"), `joints` (16, the joints averaged over), and for a pose
/// run's evaluation `fps`, the rate the held-out frames were taken at.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoseReport {
    #[serde(flatten)]
    pub overall: PoseMetrics,
    #[serde(default)]
    pub orientation: Orientation,
    pub per_action: BTreeMap<String, PoseMetrics>,
    #[serde(default)]
    pub controls: BTreeMap<String, Control>,
    pub unit: String,
    pub root: String,
    pub joints: usize,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fps: Option<f64>,
}

impl PoseReport {
    fn new(overall: PoseMetrics, orientation: Orientation, per_action: BTreeMap<String, PoseMetrics>) -> Self {
        PoseReport {
            overall,
            orientation,
            per_action,
            controls: BTreeMap::new(),
            unit: "mm".into(),
            root: JOINTS[ROOT].into(),
            joints: EVAL_JOINTS,
            fps: None,
        }
    }

    /// A small aligned text table (mm, one decimal): the overall row, one row
    /// per action (sorted by name), then the controls; the last column is
    /// the mean orientation error (degrees).
    pub fn table(&self) -> String {
        let name_w = self
            .per_action
            .keys()
            .map(|k| k.chars().count() + 2)
            .chain(self.controls.values().map(|c| c.what.chars().count() + 2))
            .max()
            .unwrap_or(0)
            .max("overall".len());
        let row = |name: &str, m: &PoseMetrics| {
            format!(
                "{name:<name_w$}  {:>8}  {:>9.1}  {:>9.1}  {:>9.1}  {:>11.1}\n",
                m.frames, m.mpjpe, m.n_mpjpe, m.p_mpjpe, m.orientation_deg
            )
        };
        let mut out = format!(
            "{:<name_w$}  {:>8}  {:>9}  {:>9}  {:>9}  {:>11}\n",
            "", "frames", "MPJPE", "N-MPJPE", "P-MPJPE", "orient. deg"
        );
        out += &row("overall", &self.overall);
        for (action, m) in &self.per_action {
            out += &row(&format!("  {action}"), m);
        }
        if !self.controls.is_empty() {
            out += "controls (the same frames):\n";
            for c in self.controls.values() {
                out += &row(&format!("  {}", c.what), &c.metrics);
            }
        }
        let rate = self.fps.map(|f| format!("frames at {f} fps; ")).unwrap_or_default();
        out += &format!(
            "({rate}mm; {EVAL_JOINTS} non-root joints, poses root-centred at the {}; orient.: the angle of the rotation \
             P-MPJPE's alignment removes, mean; median {:.1} deg, {:.0}% of frames beyond 90 deg)\n",
            self.root,
            self.orientation.median_deg,
            100.0 * self.orientation.over_90
        );
        out
    }

    /// The report as pretty JSON.
    pub fn to_json(&self) -> String {
        // Plain numbers, strings and maps with string keys: serialisation cannot fail.
        serde_json::to_string_pretty(self).unwrap_or_default()
    }

    /// Writes [`PoseReport::to_json`] to `path` atomically (temp file, rename).
    pub fn write_json(&self, path: &Path) -> Result<(), PoseError> {
        crate::files::write_atomic(path, self.to_json().as_bytes()).map_err(FormatError::from)?;
        Ok(())
    }
}

/// The first non-finite coordinate of `poses`, as an error naming `what`.
fn check_finite<'a>(what: &str, poses: impl IntoIterator<Item = &'a Pose>) -> Result<(), PoseError> {
    for (frame, p) in poses.into_iter().enumerate() {
        for (joint, j) in p.iter().enumerate() {
            if let Some(axis) = (0..3).find(|&a| !j[a].is_finite()) {
                return Err(PoseError::NonFinite {
                    what: what.to_string(),
                    frame,
                    joint,
                    joint_name: JOINTS[joint],
                    axis: ['x', 'y', 'z'][axis],
                    value: j[axis],
                });
            }
        }
    }
    Ok(())
}

/// Evaluates predicted poses against ground truth (both `[F]` poses of
/// `[17][3]` mm, paired by index; root-centred here). `actions`, when given,
/// is one label per frame (`[F]`) and fills [`PoseReport::per_action`].
///
/// Errors: different counts of predictions, ground truths or labels; no
/// frames; a non-finite coordinate (naming the input, frame and joint).
pub fn evaluate(preds: &[Pose], gts: &[Pose], actions: Option<&[String]>) -> Result<PoseReport, PoseError> {
    if preds.len() != gts.len() {
        return Err(PoseError::CountMismatch { preds: preds.len(), gts: gts.len() });
    }
    if preds.is_empty() {
        return Err(PoseError::Empty { what: "the prediction list".into() });
    }
    if let Some(a) = actions {
        if a.len() != preds.len() {
            return Err(PoseError::ActionCountMismatch { actions: a.len(), frames: preds.len() });
        }
    }
    check_finite("prediction", preds)?;
    check_finite("ground truth", gts)?;
    let mut overall = PoseAccumulator::new();
    let mut per_action: BTreeMap<String, PoseAccumulator> = BTreeMap::new();
    let mut angles = Vec::with_capacity(preds.len());
    for (frame, (p, g)) in preds.iter().zip(gts).enumerate() {
        let m = PoseMetrics::of(p, g);
        if !m.is_finite() {
            return Err(PoseError::Overflow { frame });
        }
        angles.push(m.orientation_deg);
        overall.add_metrics(&m);
        if let Some(a) = actions {
            per_action.entry(a[frame].clone()).or_default().add_metrics(&m);
        }
    }
    let mean = |acc: &PoseAccumulator| acc.mean().unwrap_or_default();
    Ok(PoseReport::new(
        mean(&overall),
        Orientation::of(&angles),
        per_action.iter().map(|(k, acc)| (k.clone(), mean(acc))).collect(),
    ))
}

/// One constant pose `pose` predicted for every ground truth of `gts`,
/// evaluated as [`evaluate`] does; `what` names it in tables.
pub fn evaluate_constant(what: &str, pose: &Pose, gts: &[Pose]) -> Result<Control, PoseError> {
    let preds = vec![*pose; gts.len()];
    let r = evaluate(&preds, gts, None)?;
    Ok(Control { what: what.to_string(), metrics: r.overall, orientation: r.orientation })
}

/// The mean of root-centred poses (joint by joint); None when empty.
pub fn mean_pose(poses: &[Pose]) -> Option<Pose> {
    if poses.is_empty() {
        return None;
    }
    let mut m = [[0.0; 3]; NUM_JOINTS];
    for p in poses {
        for (mj, j) in m.iter_mut().zip(root_centre(p)) {
            *mj = add(*mj, j);
        }
    }
    Some(m.map(|j| scale(j, 1.0 / poses.len() as f64)))
}

/// Reads a `.npy` array of poses, shape `[F, 17, 3]` (float32 or float64,
/// mm). Errors name the file: unreadable or not a float `.npy`, another
/// shape, no frames, a non-finite value (with frame and joint).
pub fn read_poses_npy(path: &Path) -> Result<Vec<Pose>, PoseError> {
    let (shape, data) = format::read_npy_f32(path)?;
    let name = path.display().to_string();
    if shape.len() != 3 || shape[1] != NUM_JOINTS || shape[2] != 3 {
        return Err(PoseError::Shape { path: name, shape });
    }
    if shape[0] == 0 {
        return Err(PoseError::Empty { what: name });
    }
    let poses: Vec<Pose> = data
        .chunks_exact(NUM_JOINTS * 3)
        .map(|c| std::array::from_fn(|k| [c[3 * k] as f64, c[3 * k + 1] as f64, c[3 * k + 2] as f64]))
        .collect();
    check_finite(&name, &poses)?;
    Ok(poses)
}

/// Evaluates the predictions in `pred` against the ground truth in `gt`, two
/// `.npy` arrays `[F, 17, 3]` (mm, same `F`, paired by frame; root-centred
/// here). No per-action breakdown. Errors name the file (see
/// [`read_poses_npy`]), or both files when their frame counts differ.
pub fn eval_npy(pred: &Path, gt: &Path) -> Result<PoseReport, PoseError> {
    let p = read_poses_npy(pred)?;
    let g = read_poses_npy(gt)?;
    if p.len() != g.len() {
        return Err(PoseError::FrameMismatch {
            pred_path: pred.display().to_string(),
            pred_frames: p.len(),
            gt_path: gt.display().to_string(),
            gt_frames: g.len(),
        });
    }
    evaluate(&p, &g, None)
}
