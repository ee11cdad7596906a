//! Evaluation: image metrics (PSNR, SSIM) and `geoaware eval-nvs`, the
//! novel-view synthesis quality of a trained run on the held-out subjects.
//!
//! # Protocol of `eval-nvs`
//! For every test sequence, every `stride`-th frame and every ordered pair of
//! distinct cameras (i, j): the crop of camera i (no augmentation) is encoded,
//! its points rotated by `R_ij` and decoded with its own appearance and camera
//! j's background; the output is compared with camera j's real crop. Images
//! are compared in RGB in [0, 1] (the normalisation undone, then clamped).
//! Baselines: the input crop itself, the mean training crop of the target
//! camera (same camera name, training subjects, the same frame stride), and
//! the target camera's background crop (which the decoder is given).
//! The person region: the pixels where the target differs from its background
//! by more than [`PERSON_THRESHOLD`] in some channel; its PSNR (the error over
//! those pixels only) says how well the person is drawn, apart from the
//! background the decoder can copy.
//! `--split train` measures the training subjects instead (underfitting or
//! a gap between subjects); `--same-view` decodes every crop into its own
//! view (pairs (i, i), identity rotation): how well the network reconstructs
//! at all, an upper bound for the novel views.
//! Diagnostics: the figures per angle between the two cameras (30-degree
//! bins), and the latent equivariance error (see [`NvsReport`]).

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::data::crop::{denormalise, Aug};
use crate::data::loader::{Dataset, Loader};
use crate::data::sampler::{Item, Sample};
use crate::geom::{best_rotation, m3_at, mat_mul, rotation_angle_deg, transpose, IDENTITY, M3, V3};
use crate::gpu::Gpu;
use crate::model::forward::{HostBatch, NvsEval};
use crate::run::batch::host_batch;
use crate::run::{file_err, load_run_with, open_run_dataset, JobError};

/// A pixel belongs to the person region when the target and its background
/// differ by more than this in some channel (RGB in [0, 1]).
pub const PERSON_THRESHOLD: f64 = 0.1;

/// Which subjects `eval-nvs` measures.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum EvalSplit {
    /// The held-out subjects (dataset split "test").
    Test,
    /// The training subjects (dataset split "train").
    Train,
}

impl EvalSplit {
    /// The dataset's split name.
    pub fn name(self) -> &'static str {
        match self {
            EvalSplit::Test => "test",
            EvalSplit::Train => "train",
        }
    }
}

/// PSNR over the pixels of `mask` (one flag per pixel, `[S*S]`) of two CHW
/// RGB images in [0, 1]; None when the mask is empty.
pub fn masked_psnr(a: &[f64], b: &[f64], mask: &[bool]) -> Option<f64> {
    let hw = mask.len();
    let (mut se, mut n) = (0.0, 0usize);
    for c in 0..a.len() / hw {
        for (p, _) in mask.iter().enumerate().filter(|(_, &m)| m) {
            let d = a[c * hw + p] - b[c * hw + p];
            se += d * d;
            n += 1;
        }
    }
    (n > 0).then(|| if se == 0.0 { PSNR_CAP_DB } else { (10.0 * (n as f64 / se).log10()).min(PSNR_CAP_DB) })
}

/// The person region of a target: pixels where it differs from its
/// background by more than [`PERSON_THRESHOLD`] in some channel (CHW RGB).
pub fn person_mask(target: &[f64], background: &[f64], hw: usize) -> Vec<bool> {
    (0..hw)
        .map(|p| (0..target.len() / hw).any(|c| (target[c * hw + p] - background[c * hw + p]).abs() > PERSON_THRESHOLD))
        .collect()
}

/// Intersection over union of two masks (one flag per pixel); None when
/// both are empty.
pub fn mask_iou(a: &[bool], b: &[bool]) -> Option<f64> {
    let inter = a.iter().zip(b).filter(|(x, y)| **x && **y).count();
    let union = a.iter().zip(b).filter(|(x, y)| **x || **y).count();
    (union > 0).then(|| inter as f64 / union as f64)
}

/// PSNR is capped here (identical images).
pub const PSNR_CAP_DB: f64 = 100.0;

/// Peak signal-to-noise ratio of two images in [0, 1] (any layout, same
/// length): `10 log10(1 / mse)`, capped at [`PSNR_CAP_DB`].
pub fn psnr(a: &[f64], b: &[f64]) -> f64 {
    let mse = a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>() / a.len().max(1) as f64;
    if mse <= 10f64.powf(-PSNR_CAP_DB / 10.0) {
        PSNR_CAP_DB
    } else {
        -10.0 * mse.log10()
    }
}

/// The 11-tap Gaussian window of SSIM (sigma 1.5), normalised.
fn gauss11() -> [f64; 11] {
    let mut w = [0.0; 11];
    for (i, v) in w.iter_mut().enumerate() {
        let d = i as f64 - 5.0;
        *v = (-d * d / (2.0 * 1.5 * 1.5)).exp();
    }
    let s: f64 = w.iter().sum();
    w.map(|v| v / s)
}

/// Separable 'valid' filtering of an `h x w` plane with the 11-tap window.
fn filter_valid(x: &[f64], h: usize, w: usize, g: &[f64; 11]) -> (Vec<f64>, usize, usize) {
    let (oh, ow) = (h - 10, w - 10);
    let mut tmp = vec![0.0; h * ow];
    for y in 0..h {
        for xo in 0..ow {
            tmp[y * ow + xo] = (0..11).map(|k| g[k] * x[y * w + xo + k]).sum();
        }
    }
    let mut out = vec![0.0; oh * ow];
    for yo in 0..oh {
        for xo in 0..ow {
            out[yo * ow + xo] = (0..11).map(|k| g[k] * tmp[(yo + k) * ow + xo]).sum();
        }
    }
    (out, oh, ow)
}

/// SSIM (Wang et al. 2004: Gaussian window 11 / sigma 1.5, K1 = 0.01,
/// K2 = 0.03, data range 1, mean over the 'valid' windows) of two `[c, h, w]`
/// images in [0, 1], averaged over the channels. `h, w >= 11`.
pub fn ssim(a: &[f64], b: &[f64], c: usize, h: usize, w: usize) -> f64 {
    if h < 11 || w < 11 || a.len() != c * h * w || b.len() != a.len() {
        return f64::NAN;
    }
    let (c1, c2) = (0.01f64 * 0.01, 0.03f64 * 0.03);
    let g = gauss11();
    let mut total = 0.0;
    for ch in 0..c {
        let x = &a[ch * h * w..(ch + 1) * h * w];
        let y = &b[ch * h * w..(ch + 1) * h * w];
        let xx: Vec<f64> = x.iter().map(|v| v * v).collect();
        let yy: Vec<f64> = y.iter().map(|v| v * v).collect();
        let xy: Vec<f64> = x.iter().zip(y).map(|(p, q)| p * q).collect();
        let (mx, _, _) = filter_valid(x, h, w, &g);
        let (my, _, _) = filter_valid(y, h, w, &g);
        let (sxx, _, _) = filter_valid(&xx, h, w, &g);
        let (syy, _, _) = filter_valid(&yy, h, w, &g);
        let (sxy, _, _) = filter_valid(&xy, h, w, &g);
        let n = mx.len();
        let mut s = 0.0;
        for i in 0..n {
            let (ux, uy) = (mx[i], my[i]);
            let vx = sxx[i] - ux * ux;
            let vy = syy[i] - uy * uy;
            let cxy = sxy[i] - ux * uy;
            s += ((2.0 * ux * uy + c1) * (2.0 * cxy + c2)) / ((ux * ux + uy * uy + c1) * (vx + vy + c2));
        }
        total += s / n as f64;
    }
    total / c as f64
}

/// The figures of `eval-nvs` (JSON keys as the field names).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct NvsReport {
    pub run: String,
    pub dataset: String,
    /// The checkpoint's step.
    pub step: u64,
    pub test_subjects: Vec<String>,
    pub stride: usize,
    /// Number of (input, target) pairs.
    pub images: usize,
    pub psnr: f64,
    pub ssim: f64,
    pub baseline_input_psnr: f64,
    pub baseline_input_ssim: f64,
    pub baseline_mean_psnr: f64,
    pub baseline_mean_ssim: f64,
    /// The target view's background crop as the output.
    #[serde(default)]
    pub baseline_background_psnr: f64,
    #[serde(default)]
    pub baseline_background_ssim: f64,
    /// Which subjects were measured ("test" or "train").
    #[serde(default = "default_split")]
    pub split: String,
    /// Each crop decoded into its own view (identity rotation) instead of
    /// the other cameras': the network as an autoencoder, an upper bound.
    #[serde(default)]
    pub same_view: bool,
    /// The mean fraction of a target's pixels in its person region.
    #[serde(default)]
    pub person_fraction: f64,
    /// PSNR over the person region (see the module docs) of the model and of
    /// the background and mean-target baselines.
    #[serde(default)]
    pub person_psnr: f64,
    #[serde(default)]
    pub baseline_background_person_psnr: f64,
    #[serde(default)]
    pub baseline_mean_person_psnr: f64,
    /// The shape of the drawn person apart from its colours: the mean IoU
    /// of the output's person region (where it differs from the target's
    /// background, as [`person_mask`]) with the target's, and the same for
    /// the target camera's mean crop (the control; None without it).
    #[serde(default)]
    pub silhouette_iou: Option<f64>,
    #[serde(default)]
    pub baseline_mean_silhouette_iou: Option<f64>,
    /// The figures per angle between the input and the target camera.
    pub by_angle: Vec<AngleBin>,
    /// Latent equivariance error (degrees): for two views i, j of one moment,
    /// the angle between the rotation best aligning their point sets
    /// (`p_j ~ R p_i`, Procrustes without reflections) and the true `R_ij`.
    pub equivariance_mean_deg: f64,
    pub equivariance_median_deg: f64,
    /// Whether the weights were freshly initialised (`--untrained`) instead of the checkpoint's.
    pub untrained: bool,
    /// Does the decoder use the rotation? The pairs of about 90 degrees
    /// decoded with `R_ij`, its transpose and the identity (None when the
    /// rig has no such pair).
    #[serde(default)]
    pub rotation_control: Option<RotationControl>,
    /// Does the decoder use the appearance? Each pair decoded with its own
    /// input's appearance and with that of a pair of another subject (None
    /// with one subject, or without an appearance space).
    #[serde(default)]
    pub appearance_control: Option<AppearanceControl>,
}

fn default_split() -> String {
    "test".into()
}

/// PSNR of the pairs whose camera angle lies in [[`ROTATION_CONTROL_DEG`]]
/// decoded with the true rotation `R_ij`, with `R_ij^T` and with the identity
/// (the same latent, appearance and background): a decoder that uses the
/// rotation is clearly best with `R_ij`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RotationControl {
    pub pairs: usize,
    pub psnr_rij: f64,
    pub psnr_transposed: f64,
    pub psnr_identity: f64,
}

/// Person-region PSNR of pairs decoded with the appearance of their own
/// input and with the appearance of an input of another subject (the same
/// latent, rotation and background), and the mean absolute change between
/// the two outputs over the person region (RGB in [0, 1]). A decoder that
/// draws a person's clothes from the appearance is clearly best with its own
/// and changes the person with another's; one that ignores the appearance
/// gives the same figure twice and a change near 0.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct AppearanceControl {
    pub pairs: usize,
    pub person_psnr_own: f64,
    pub person_psnr_other: f64,
    pub person_change: f64,
}

/// The camera angles (degrees, `[lo, hi)`) of [`RotationControl`]'s pairs.
pub const ROTATION_CONTROL_DEG: (f64, f64) = (60.0, 120.0);

/// PSNR / SSIM of the pairs whose camera angle lies in `[lo_deg, hi_deg)`,
/// with the target camera's mean crop over the same pairs (the control of
/// the bin: some camera pairs are easier targets than others) and both over
/// the person region.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct AngleBin {
    pub lo_deg: f64,
    pub hi_deg: f64,
    pub pairs: usize,
    pub psnr: f64,
    pub ssim: f64,
    #[serde(default)]
    pub baseline_mean_psnr: Option<f64>,
    #[serde(default)]
    pub person_psnr: Option<f64>,
    #[serde(default)]
    pub baseline_mean_person_psnr: Option<f64>,
}

/// Width of the angle bins of [`NvsReport::by_angle`].
pub const ANGLE_BIN_DEG: f64 = 30.0;

impl NvsReport {
    /// A small text table.
    pub fn table(&self) -> String {
        let mut t = format!(
            "{} pairs of {} (step {}), {} subjects {}\n\
             {}method                      PSNR dB    SSIM   person PSNR dB ({:.1}% of the pixels)\n\
             model                      {:8.2}  {:6.4}  {:8.2}\n\
             baseline: input view       {:8.2}  {:6.4}\n\
             baseline: mean target view {:8.2}  {:6.4}  {:8.2}\n\
             baseline: target background{:8.2}  {:6.4}  {:8.2}",
            self.images,
            self.run,
            self.step,
            self.split,
            self.test_subjects.join(", "),
            if self.same_view { "each crop decoded into its own view (--same-view)\n" } else { "" },
            100.0 * self.person_fraction,
            self.psnr,
            self.ssim,
            self.person_psnr,
            self.baseline_input_psnr,
            self.baseline_input_ssim,
            self.baseline_mean_psnr,
            self.baseline_mean_ssim,
            self.baseline_mean_person_psnr,
            self.baseline_background_psnr,
            self.baseline_background_ssim,
            self.baseline_background_person_psnr,
        );
        t.push_str("\ncamera angle     pairs  PSNR dB    SSIM  mean crop dB  person dB  mean crop person dB");
        for b in &self.by_angle {
            let f = |v: Option<f64>, w: usize| v.map_or(format!("{:>w$}", "-"), |v| format!("{v:w$.2}"));
            t.push_str(&format!(
                "\n{:>4.0}-{:<4.0} deg  {:>6}  {:7.2}  {:6.4}  {}  {}  {}",
                b.lo_deg,
                b.hi_deg,
                b.pairs,
                b.psnr,
                b.ssim,
                f(b.baseline_mean_psnr, 12),
                f(b.person_psnr, 9),
                f(b.baseline_mean_person_psnr, 19)
            ));
        }
        if let Some(iou) = self.silhouette_iou {
            let ctrl = self.baseline_mean_silhouette_iou.map_or(String::new(), |c| format!(", mean crop {c:.3}"));
            t.push_str(&format!(
                "\nsilhouette IoU (where the output and the target differ from the background by > {PERSON_THRESHOLD}): \
                 model {iou:.3}{ctrl}"
            ));
        }
        t.push_str(&format!(
            "\nlatent equivariance error: mean {:.1} deg, median {:.1} deg{}",
            self.equivariance_mean_deg,
            self.equivariance_median_deg,
            if self.untrained { " (untrained weights)" } else { "" }
        ));
        if let Some(c) = &self.appearance_control {
            t.push_str(&format!(
                "\nappearance control ({} pairs, the appearance of another subject): person PSNR with its own {:.2}, \
                 with another subject's {:.2} dB; mean change over the person {:.3} (RGB 0..1)",
                c.pairs, c.person_psnr_own, c.person_psnr_other, c.person_change
            ));
        }
        if let Some(c) = &self.rotation_control {
            t.push_str(&format!(
                "\nrotation control ({} pairs of {:.0}-{:.0} deg): PSNR with R_ij {:.2}, with R_ij^T {:.2}, with the \
                 identity {:.2} dB",
                c.pairs, ROTATION_CONTROL_DEG.0, ROTATION_CONTROL_DEG.1, c.psnr_rij, c.psnr_transposed, c.psnr_identity
            ));
        }
        t
    }
}

/// Writes the report as pretty JSON, atomically.
pub fn write_json(r: &NvsReport, path: &Path) -> Result<(), JobError> {
    let text = serde_json::to_string_pretty(r).map_err(|e| JobError::Usage(e.to_string()))?;
    crate::files::write_atomic(path, text.as_bytes()).map_err(|e| file_err(path, e))
}

#[derive(Default)]
struct Acc {
    psnr: f64,
    ssim: f64,
    n: usize,
}

impl Acc {
    fn add(&mut self, a: &[f64], b: &[f64], s: usize) {
        self.psnr += psnr(a, b);
        self.ssim += ssim(a, b, 3, s, s);
        self.n += 1;
    }
    fn mean(&self) -> (f64, f64) {
        let n = self.n.max(1) as f64;
        (self.psnr / n, self.ssim / n)
    }
}

fn sample(seq: usize, cam: usize, frame: usize) -> Sample {
    Sample { item: Item { seq, cam, frame }, aug: Aug::NONE }
}

/// The mean training crop of each camera name (RGB in [0, 1], `[3, S, S]`),
/// over every `stride`-th frame of the training sequences.
fn mean_training_crops(
    ds: &Dataset,
    loader: &Loader,
    stride: usize,
    size: usize,
) -> Result<BTreeMap<String, Vec<f64>>, JobError> {
    let n = 3 * size * size;
    let mut means: BTreeMap<String, (Vec<f64>, usize)> = BTreeMap::new();
    for &seq in &ds.split_sequences("train") {
        let s = &ds.sequences[seq];
        for frame in (0..s.frames).step_by(stride) {
            let samples: Vec<Sample> = (0..s.cameras.len()).map(|c| sample(seq, c, frame)).collect();
            let b = loader.batch(&samples)?;
            for (c, cam) in s.cameras.iter().enumerate() {
                let e = means.entry(cam.name.clone()).or_insert_with(|| (vec![0.0; n], 0));
                for (acc, v) in e.0.iter_mut().zip(&b.images[c * n..(c + 1) * n]) {
                    *acc += *v as f64;
                }
                e.1 += 1;
            }
        }
    }
    Ok(means
        .into_iter()
        .map(|(k, (sum, cnt))| {
            let m: Vec<f32> = sum.iter().map(|v| (v / cnt.max(1) as f64) as f32).collect();
            (k, denormalise(&m))
        })
        .collect())
}

/// Every (input, target) pair of cameras of the same frame, every
/// `stride`-th frame of `seqs`: the other cameras, or with `same_view` the
/// camera itself.
fn eval_pairs(ds: &Dataset, seqs: &[usize], stride: usize, same_view: bool) -> Vec<(Sample, Sample)> {
    let mut pairs = Vec::new();
    for &seq in seqs {
        let s = &ds.sequences[seq];
        for frame in (0..s.frames).step_by(stride) {
            for i in 0..s.cameras.len() {
                for j in 0..s.cameras.len() {
                    if (i == j) == same_view {
                        pairs.push((sample(seq, i, frame), sample(seq, j, frame)));
                    }
                }
            }
        }
    }
    pairs
}

/// The appearance control (see [`AppearanceControl`]) over `pairs`: pair
/// `i` is decoded in a batch with pair `(i + N/2) mod N` (`N` pairs, ordered
/// by sequence, so mostly another subject's), once with its own appearance
/// and once with its partner's; pairs whose partner is of the same subject
/// are left out. None when fewer than 2 subjects or no appearance space.
fn appearance_control(
    gpu: &Gpu,
    eval: &NvsEval,
    ds: &Dataset,
    loader: &Loader,
    pairs: &[(Sample, Sample)],
    size: usize,
) -> Result<Option<AppearanceControl>, JobError> {
    let (bsz, n, np) = (eval.batch(), 3 * size * size, pairs.len());
    let half = bsz / 2;
    if eval.appearance.is_none() || half == 0 || np < 2 {
        return Ok(None);
    }
    let subject = |s: &Sample| &ds.sequences[s.item.seq].subject;
    let chosen: Vec<(usize, usize)> = (0..np)
        .map(|i| (i, (i + np / 2) % np))
        .filter(|&(i, j)| subject(&pairs[i].0) != subject(&pairs[j].0))
        .collect();
    let (mut own, mut other, mut change, mut count) = (0.0, 0.0, 0.0, 0usize);
    for chunk in chosen.chunks(half) {
        // Samples 0..half are the pairs, half..2 half their partners (a short
        // chunk is padded with its last entry, not counted).
        let last = chunk[chunk.len() - 1];
        let padded = |f: fn(&(usize, usize)) -> usize| {
            let mut v: Vec<usize> = chunk.iter().map(f).collect();
            v.resize(half, f(&last));
            v
        };
        let mut order = padded(|c| c.0);
        order.extend(padded(|c| c.1));
        order.resize(bsz, last.0);
        let samples: Vec<Sample> = order.iter().flat_map(|&i| [pairs[i].0, pairs[i].1]).collect();
        let b = loader.batch(&samples)?;
        let triples: Vec<_> = (0..bsz).map(|k| (2 * k, 2 * k + 1, k)).collect();
        let mut hb = host_batch(&b, &triples);
        let y_own = eval.run(gpu, &hb)?;
        for k in 0..2 * half {
            hb.perm[k] = ((k + half) % (2 * half)) as u32;
        }
        let y_other = eval.run(gpu, &hb)?;
        for k in 0..chunk.len() {
            let r = k * n..(k + 1) * n;
            let target = denormalise(&hb.targets[r.clone()]);
            let bg = denormalise(&hb.backgrounds[r.clone()]);
            let (a, o) = (denormalise(&y_own[r.clone()]), denormalise(&y_other[r]));
            let mask = person_mask(&target, &bg, size * size);
            if let (Some(pa), Some(po)) = (masked_psnr(&a, &target, &mask), masked_psnr(&o, &target, &mask)) {
                let hw = size * size;
                let (mut d, mut m) = (0.0, 0usize);
                for p in (0..hw).filter(|&p| mask[p]) {
                    d += (0..3).map(|c| (a[c * hw + p] - o[c * hw + p]).abs()).sum::<f64>() / 3.0;
                    m += 1;
                }
                own += pa;
                other += po;
                change += d / m.max(1) as f64;
                count += 1;
            }
        }
    }
    Ok((count > 0).then(|| {
        let c = count as f64;
        AppearanceControl {
            pairs: count,
            person_psnr_own: own / c,
            person_psnr_other: other / c,
            person_change: change / c,
        }
    }))
}

/// The sums of every figure of the report, pair by pair.
#[derive(Default)]
struct Tally {
    model: Acc,
    base_in: Acc,
    base_mean: Acc,
    base_bg: Acc,
    /// Person-region PSNR sums (model, background, mean target).
    person: [f64; 3],
    /// The images with a non-empty person region.
    person_n: usize,
    /// The sum of the person region's fractions.
    person_frac: f64,
    bins: Vec<Acc>,
    /// Per angle bin: the mean target crop's PSNR sum and count, and the
    /// Silhouette IoU sums (model, mean target crop) and their counts.
    silhouette: [(f64, usize); 2],
    /// person-region PSNR sums (model, mean target crop) and count.
    bins_mean: Vec<(f64, usize)>,
    bins_person: Vec<(f64, f64, usize)>,
    /// The rotation control's PSNR sums: (R_ij, R_ij^T, identity).
    control: [f64; 3],
    control_n: usize,
    /// (seq, frame, cam) -> (latent points, crop rotation), for the equivariance error.
    latents: BTreeMap<(usize, usize, usize), (Vec<V3>, M3)>,
}

impl Tally {
    fn new() -> Self {
        let nb = (180.0 / ANGLE_BIN_DEG).ceil() as usize;
        let bins = (0..nb).map(|_| Acc::default()).collect();
        Tally { bins, bins_mean: vec![(0.0, 0); nb], bins_person: vec![(0.0, 0.0, 0); nb], ..Default::default() }
    }

    /// The rotation control of the chunk's pairs whose `R_ij` is between
    /// [`ROTATION_CONTROL_DEG`]: the PSNR decoded with `R_ij` (`y`), its
    /// transpose and the identity.
    fn add_rotation_control(
        &mut self,
        gpu: &Gpu,
        eval: &NvsEval,
        hb: &HostBatch,
        y: &[f32],
        targets: &[Vec<f64>],
    ) -> Result<(), JobError> {
        let (chunk, bsz, n) = (targets.len(), eval.batch(), hb.images.len() / eval.batch());
        let in_control: Vec<bool> = (0..chunk)
            .map(|k| {
                let a = rotation_angle_deg(&m3_at(&hb.rotations, k));
                (ROTATION_CONTROL_DEG.0..ROTATION_CONTROL_DEG.1).contains(&a)
            })
            .collect();
        if !in_control.iter().any(|&c| c) {
            return Ok(());
        }
        let mut alt = hb.clone();
        for variant in [1usize, 2] {
            for k in 0..bsz {
                let m = if variant == 1 { transpose(&m3_at(&hb.rotations, k)) } else { IDENTITY };
                for (e, v) in alt.rotations[9 * k..9 * k + 9].iter_mut().zip(m.iter().flatten()) {
                    *e = *v as f32;
                }
            }
            let ya = eval.run(gpu, &alt)?;
            for k in (0..chunk).filter(|&k| in_control[k]) {
                self.control[variant] += psnr(&denormalise(&ya[k * n..(k + 1) * n]), &targets[k]);
            }
        }
        for k in (0..chunk).filter(|&k| in_control[k]) {
            self.control[0] += psnr(&denormalise(&y[k * n..(k + 1) * n]), &targets[k]);
            self.control_n += 1;
        }
        Ok(())
    }

    /// Pair `k` of a chunk: the output `out` against `target`, the three
    /// image controls, the person region, the angle bin and the input's latent.
    #[allow(clippy::too_many_arguments)]
    fn add_pair(
        &mut self,
        k: usize,
        inp: &Sample,
        out: &[f64],
        target: &[f64],
        hb: &HostBatch,
        crop_rotation: M3,
        points: &[f32],
        mean: Option<&Vec<f64>>,
        size: usize,
    ) {
        let n = 3 * size * size;
        let r = k * n..(k + 1) * n;
        self.model.add(out, target, size);
        let rij: M3 = m3_at(&hb.rotations, k);
        let bin = ((rotation_angle_deg(&rij) / ANGLE_BIN_DEG) as usize).min(self.bins.len() - 1);
        self.bins[bin].add(out, target, size);
        let key = (inp.item.seq, inp.item.frame, inp.item.cam);
        self.latents.entry(key).or_insert_with(|| {
            let p: Vec<V3> = points.chunks(3).map(|c| [c[0] as f64, c[1] as f64, c[2] as f64]).collect();
            (p, crop_rotation)
        });
        let bg = denormalise(&hb.backgrounds[r.clone()]);
        self.base_in.add(&denormalise(&hb.images[r]), target, size);
        self.base_bg.add(&bg, target, size);
        if let Some(m) = mean {
            self.base_mean.add(m, target, size);
            self.bins_mean[bin].0 += psnr(m, target);
            self.bins_mean[bin].1 += 1;
        }
        let mask = person_mask(target, &bg, size * size);
        self.person_frac += mask.iter().filter(|&&m| m).count() as f64 / mask.len() as f64;
        for (slot, img) in [Some(out), mean.map(|m| m.as_slice())].into_iter().enumerate() {
            if let Some(iou) = img.and_then(|i| mask_iou(&person_mask(i, &bg, size * size), &mask)) {
                self.silhouette[slot].0 += iou;
                self.silhouette[slot].1 += 1;
            }
        }
        if let (Some(pm), Some(pb)) = (masked_psnr(out, target, &mask), masked_psnr(&bg, target, &mask)) {
            let pmean = mean.and_then(|m| masked_psnr(m, target, &mask)).unwrap_or(0.0);
            self.person[0] += pm;
            self.person[1] += pb;
            self.person[2] += pmean;
            self.person_n += 1;
            let bp = &mut self.bins_person[bin];
            (bp.0, bp.1, bp.2) = (bp.0 + pm, bp.1 + pmean, bp.2 + 1);
        }
    }

    /// The equivariance error of the latents (mean, median; degrees): for
    /// every two cameras of a frame, the angle between the rotation that best
    /// maps one's points onto the other's and the cameras' `R_ij`.
    fn equivariance(&self) -> (f64, f64) {
        let mut equi = Vec::new();
        for (&(seq, frame, ci), (pi, ri)) in &self.latents {
            for (&(seq2, frame2, cj), (pj, rj)) in self.latents.range((seq, frame, 0)..(seq, frame + 1, 0)) {
                if (seq2, frame2) != (seq, frame) || cj == ci {
                    continue;
                }
                let rij = mat_mul(rj, &transpose(ri));
                let fit = best_rotation(pi, pj);
                equi.push(rotation_angle_deg(&mat_mul(&fit, &transpose(&rij))));
            }
        }
        equi.sort_by(|a, b| a.total_cmp(b));
        let mean = equi.iter().sum::<f64>() / equi.len().max(1) as f64;
        (mean, equi.get(equi.len() / 2).copied().unwrap_or(f64::NAN))
    }

    fn by_angle(&self) -> Vec<AngleBin> {
        self.bins
            .iter()
            .enumerate()
            .filter(|(_, a)| a.n > 0)
            .map(|(i, a)| {
                let (p, s) = a.mean();
                let (ms, mn) = self.bins_mean[i];
                let (pm, pmean, pn) = self.bins_person[i];
                let per = |v: f64, n: usize| (n > 0).then(|| v / n as f64);
                AngleBin {
                    lo_deg: i as f64 * ANGLE_BIN_DEG,
                    hi_deg: (i + 1) as f64 * ANGLE_BIN_DEG,
                    pairs: a.n,
                    psnr: p,
                    ssim: s,
                    baseline_mean_psnr: per(ms, mn),
                    person_psnr: per(pm, pn),
                    baseline_mean_person_psnr: per(pmean, pn),
                }
            })
            .collect()
    }
}

/// `geoaware eval-nvs` (see the module docs).
#[allow(clippy::too_many_arguments)]
pub fn eval_nvs(
    gpu: &Gpu,
    run: &Path,
    data_override: Option<&Path>,
    stride: usize,
    split: EvalSplit,
    same_view: bool,
    untrained: bool,
    quiet: bool,
) -> Result<NvsReport, JobError> {
    if stride == 0 {
        return Err(JobError::Usage("--stride 0: give a positive frame stride (1 = every frame)".into()));
    }
    let (cfg, params, step) = load_run_with(gpu, run, untrained)?;
    let root = data_override.map(Path::to_path_buf).unwrap_or_else(|| cfg.data.root.clone().into());
    let ds = open_run_dataset(&cfg, run, data_override)?;
    let size = cfg.model.size;
    let loader = Loader::new(ds.clone(), cfg.crop.crop_config(size))?;
    let test = ds.split_sequences(split.name());
    if test.is_empty() {
        return Err(JobError::Usage(format!(
            "{}: dataset.json marks no subject as split \"{}\"; eval-nvs --split {} needs such subjects",
            root.display(),
            split.name(),
            split.name()
        )));
    }
    let n = 3 * size * size;
    let mean_rgb = mean_training_crops(&ds, &loader, stride, size)?;
    let pairs = eval_pairs(&ds, &test, stride, same_view);
    let bsz = cfg.batch.size.clamp(1, 32);
    let eval = NvsEval::new(gpu, &cfg.model, &params, bsz)?;
    let mut t = Tally::new();
    let bar = if quiet { indicatif::ProgressBar::hidden() } else { indicatif::ProgressBar::new(pairs.len() as u64) };
    for chunk in pairs.chunks(bsz) {
        // A short last chunk is padded with its last pair (not counted).
        let mut samples: Vec<Sample> = chunk.iter().flat_map(|(a, b)| [*a, *b]).collect();
        while samples.len() < 2 * bsz {
            let k = samples.len() - 2;
            samples.push(samples[k]);
            samples.push(samples[k + 1]);
        }
        let b = loader.batch(&samples)?;
        let triples: Vec<_> = (0..bsz).map(|k| (2 * k, 2 * k + 1, k)).collect();
        let hb = host_batch(&b, &triples);
        let y = eval.run(gpu, &hb)?;
        let pts = gpu.read(&eval.points)?;
        // The pairs' targets in RGB, once (the control pairs decode them three times).
        let targets: Vec<Vec<f64>> = (0..chunk.len()).map(|k| denormalise(&hb.targets[k * n..(k + 1) * n])).collect();
        t.add_rotation_control(gpu, &eval, &hb, &y, &targets)?;
        let np3 = 3 * cfg.model.points;
        for (k, (inp, tgt)) in chunk.iter().enumerate() {
            let out = denormalise(&y[k * n..(k + 1) * n]);
            let mean = mean_rgb.get(&ds.sequences[tgt.item.seq].cameras[tgt.item.cam].name);
            let (points, ri) = (&pts[k * np3..(k + 1) * np3], m3_at(&b.rotations, 2 * k));
            t.add_pair(k, inp, &out, &targets[k], &hb, ri, points, mean, size);
        }
        bar.inc(chunk.len() as u64);
    }
    bar.finish_and_clear();
    if t.base_mean.n < t.model.n {
        return Err(JobError::Usage(format!(
            "{}: some test cameras have no training camera of the same name, so the mean-image baseline is undefined",
            root.display()
        )));
    }
    let appearance_control = appearance_control(gpu, &eval, &ds, &loader, &pairs, size)?;
    let (equivariance_mean_deg, equivariance_median_deg) = t.equivariance();
    let subjects = unique_in_order(test.iter().map(|&i| ds.sequences[i].subject.clone()));
    let (p, s) = t.model.mean();
    let (pi, si) = t.base_in.mean();
    let (pm, sm) = t.base_mean.mean();
    let (pb, sb) = t.base_bg.mean();
    let pn = t.person_n.max(1) as f64;
    Ok(NvsReport {
        run: run.display().to_string(),
        dataset: root.display().to_string(),
        step,
        test_subjects: subjects,
        stride,
        images: t.model.n,
        psnr: p,
        ssim: s,
        baseline_input_psnr: pi,
        baseline_input_ssim: si,
        baseline_mean_psnr: pm,
        baseline_mean_ssim: sm,
        baseline_background_psnr: pb,
        baseline_background_ssim: sb,
        split: split.name().into(),
        same_view,
        person_fraction: t.person_frac / t.model.n.max(1) as f64,
        person_psnr: t.person[0] / pn,
        baseline_background_person_psnr: t.person[1] / pn,
        baseline_mean_person_psnr: t.person[2] / pn,
        silhouette_iou: (t.silhouette[0].1 > 0).then(|| t.silhouette[0].0 / t.silhouette[0].1 as f64),
        baseline_mean_silhouette_iou: (t.silhouette[1].1 > 0).then(|| t.silhouette[1].0 / t.silhouette[1].1 as f64),
        by_angle: t.by_angle(),
        equivariance_mean_deg,
        equivariance_median_deg,
        untrained,
        rotation_control: (t.control_n > 0).then(|| RotationControl {
            pairs: t.control_n,
            psnr_rij: t.control[0] / t.control_n as f64,
            psnr_transposed: t.control[1] / t.control_n as f64,
            psnr_identity: t.control[2] / t.control_n as f64,
        }),
        appearance_control,
    })
}

/// The distinct items of `items`, each where it first appears (sequences
/// need not be grouped by subject: S9, S11, S9 gives S9, S11).
fn unique_in_order(items: impl Iterator<Item = String>) -> Vec<String> {
    let mut seen = std::collections::BTreeSet::new();
    items.filter(|s| seen.insert(s.clone())).collect()
}

#[cfg(test)]
mod tests {
    #[test]
    fn subjects_are_listed_once_each_in_first_seen_order() {
        let v = ["S9", "S11", "S9", "S11", "S1"].iter().map(|s| s.to_string());
        assert_eq!(super::unique_in_order(v), ["S9", "S11", "S1"]);
    }
}
