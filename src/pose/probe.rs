//! `geoaware probe`: does a stage-one run's geometry latent contain the pose?
//!
//! A ridge-regression probe is fitted on the frozen latent of *every*
//! labelled image of the training subjects (frames at `fps`, every camera)
//! and evaluated on the held-out subjects with the pose metrics (MPJPE,
//! N-MPJPE, P-MPJPE, the orientation error) and the mean-pose control. With
//! all labels and a linear map, a low error says the pose is in the latent
//! (stage two is then the bottleneck at small budgets); an error near the
//! mean pose's says stage one lost it. `--untrained` probes the same
//! architecture with freshly initialised weights, the reference any
//! training must beat.
//!
//! # Protocol
//! - Features: the unrotated geometry latent `[M, 3N]`; the encoder's
//!   batch-norm statistics are re-estimated on batches of the training
//!   subjects' images (as `train-pose` with `encoder_bn = "training"`), so
//!   an untrained encoder is probed with settled statistics too.
//! - Targets: root-centred poses in the crop camera's frame `[M, 51]`, mm.
//! - Ridge: features standardised by the training set's mean and std,
//!   targets centred; `W = (X^T X + lambda M I)^-1 X^T Y`, solved by Cholesky
//!   in f64. `lambda` is chosen from [`LAMBDAS`] by the error on the last
//!   training subject (by name) with the probe fitted on the others, then
//!   the probe is refitted on every training subject.
//! - `--labels SPEC` fits on a label subset only (the budgets of
//!   `train-pose`): the penalty is then chosen by [`FOLDS`]-fold
//!   cross-validation over the subset's frames, so no label outside the
//!   budget is used. Against `train-pose` at the same budget it says whether
//!   the pose MLP or the latent limits stage two.
//! - `--baseline POSE_RUN` probes the features a supervised baseline's
//!   encoder feeds its MLP (the same `[M, 3N]` head, trained end to end on
//!   that run's labels): what a label-trained encoder carries to new people,
//!   the reference for stage one's latent.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::metrics::{self, Pose, PoseMetrics, PoseReport};
use super::predict::pose_run_config;
use super::train::{declare_pose_net, pose_architecture, POSE_CHECKPOINT};
use super::train::{latents, recalibrate_encoder_bn, samples_of, stride_for, training_pool, EncoderBn, PoseConfig, K};
use crate::data::loader::{Dataset, Loader};
use crate::data::sampler::{label_subset_strided, Sample};
use crate::gpu::Gpu;
use crate::model::forward::NvsPointsEval;
use crate::nn::checkpoint;
use crate::nn::params::{BufferId, ParamId, ParamSet, Params};
use crate::run::{file_err, load_run_with, open_run_dataset, JobError, TrainConfig};

/// The ridge penalties tried (times the number of training rows).
pub const LAMBDAS: [f64; 9] = [1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0];

/// Folds of the cross-validation that chooses the penalty with `--labels`.
pub const FOLDS: usize = 5;

/// Options of `geoaware probe`.
#[derive(Clone, Debug)]
pub struct ProbeOptions {
    /// The stage-one run; with `baseline`, the one that pose run names is
    /// used instead.
    pub nvs: PathBuf,
    /// A supervised baseline's pose run: probe its trained encoder's
    /// features `[M, 3N]` instead of stage one's latent.
    pub baseline: Option<PathBuf>,
    /// Probe the run's architecture with freshly initialised weights.
    pub untrained: bool,
    /// Another dataset than the run's `data.root`.
    pub data: Option<PathBuf>,
    /// Frames per second the sequences are subsampled to (10, as stage two).
    pub fps: f64,
    /// Batches of 32 images that re-estimate the encoder's batch norm.
    pub bn_batches: usize,
    /// Fit on this label subset only (e.g. `S1:10%`, `S1:500`; see
    /// `train-pose --labels`) instead of every training label.
    pub labels: Option<String>,
    /// A diagnostic, not a protocol result: subtract from every latent the
    /// mean latent of its subject's rows (the fitted rows for training
    /// subjects, every test image, unlabelled, for test subjects), which
    /// removes what is constant per person.
    pub subject_centred: bool,
    /// Draws the label subset and the batch-norm batches.
    pub seed: u64,
}

impl Default for ProbeOptions {
    fn default() -> Self {
        Self {
            nvs: PathBuf::new(),
            baseline: None,
            untrained: false,
            data: None,
            fps: 10.0,
            bn_batches: 100,
            labels: None,
            subject_centred: false,
            seed: 1,
        }
    }
}

/// What `geoaware probe` reports (JSON keys as the field names).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ProbeReport {
    pub run: String,
    pub step: u64,
    pub untrained: bool,
    /// The features are a supervised baseline's (`run` is its pose run).
    #[serde(default)]
    pub baseline: bool,
    /// Latent size 3N.
    pub features: usize,
    /// The label subset fitted on ("all": every training label).
    pub labels: String,
    /// Latents centred per subject (see [`ProbeOptions::subject_centred`]).
    #[serde(default)]
    pub subject_centred: bool,
    pub train_images: usize,
    pub test_images: usize,
    /// The chosen penalty (relative to the number of rows) and how it was chosen.
    pub lambda: f64,
    pub validation: String,
    /// The probe on the held-out subjects, with the mean-pose control.
    pub test: PoseReport,
    /// The probe on the rows it was fitted on (how much it can fit at all).
    pub train_fit: PoseMetrics,
}

impl ProbeReport {
    /// A small text table.
    pub fn table(&self) -> String {
        let c = self.test.controls.get("mean_pose_train");
        let row = |what: &str, m: &PoseMetrics, o: Option<f64>| {
            format!(
                "{what:<34} {:8.1} {:8.1} {:8.1} {}",
                m.mpjpe,
                m.n_mpjpe,
                m.p_mpjpe,
                o.map(|v| format!("{v:8.1}")).unwrap_or_default()
            )
        };
        let mut t = format!(
            "ridge probe of {} (step {}{}{}): {} features, fitted on {} training images (labels {}; lambda {:e}, \
             chosen by {}), {} test images; mm\n{:<34} {:>8} {:>8} {:>8} {:>8}\n",
            self.run,
            self.step,
            if self.untrained {
                ", untrained weights"
            } else if self.baseline {
                ", the supervised baseline's encoder"
            } else {
                ""
            },
            if self.subject_centred { ", latents centred per subject" } else { "" },
            self.features,
            self.train_images,
            self.labels,
            self.lambda,
            self.validation,
            self.test_images,
            "",
            "MPJPE",
            "N-MPJPE",
            "P-MPJPE",
            "orient."
        );
        t.push_str(&row("probe, test subjects", &self.test.overall, Some(self.test.orientation.median_deg)));
        t.push('\n');
        t.push_str(&row("probe, its own training rows", &self.train_fit, None));
        if let Some(c) = c {
            t.push('\n');
            t.push_str(&row("control: mean training pose", &c.metrics, Some(c.orientation.median_deg)));
        }
        t
    }
}

/// Ridge regression `Y ~ X W + b` on standardised features (see the module docs).
#[derive(Clone, Debug)]
pub struct Ridge {
    mean_x: Vec<f64>,
    std_x: Vec<f64>,
    mean_y: Vec<f64>,
    /// `[d, k]` row-major.
    w: Vec<f64>,
    d: usize,
    k: usize,
}

impl Ridge {
    /// Fits `x` `[n, d]` to `y` `[n, k]` with penalty `lambda * n`. None when
    /// the system is not positive definite (no rows).
    pub fn fit(x: &[f64], y: &[f64], d: usize, k: usize, lambda: f64) -> Option<Ridge> {
        let n = x.len() / d;
        if n == 0 || x.len() != n * d || y.len() != n * k {
            return None;
        }
        let mean = |v: &[f64], w: usize| -> Vec<f64> {
            let mut m = vec![0.0; w];
            for r in v.chunks(w) {
                for (a, b) in m.iter_mut().zip(r) {
                    *a += b / n as f64;
                }
            }
            m
        };
        let mean_x = mean(x, d);
        let mean_y = mean(y, k);
        let mut std_x = vec![0.0; d];
        for r in x.chunks(d) {
            for ((s, v), m) in std_x.iter_mut().zip(r).zip(&mean_x) {
                *s += (v - m).powi(2) / n as f64;
            }
        }
        for s in std_x.iter_mut() {
            *s = if s.sqrt() > 1e-12 { s.sqrt() } else { 1.0 };
        }
        // A = Z^T Z + lambda n I, B = Z^T Yc.
        let mut a = vec![0.0; d * d];
        let mut b = vec![0.0; d * k];
        let mut z = vec![0.0; d];
        for (r, t) in x.chunks(d).zip(y.chunks(k)) {
            for j in 0..d {
                z[j] = (r[j] - mean_x[j]) / std_x[j];
            }
            for i in 0..d {
                let zi = z[i];
                if zi == 0.0 {
                    continue;
                }
                let row = &mut a[i * d..(i + 1) * d];
                for j in 0..=i {
                    row[j] += zi * z[j];
                }
                for c in 0..k {
                    b[i * k + c] += zi * (t[c] - mean_y[c]);
                }
            }
        }
        for i in 0..d {
            for j in 0..i {
                a[j * d + i] = a[i * d + j];
            }
            a[i * d + i] += lambda * n as f64;
        }
        let w = cholesky_solve(&mut a, &mut b, d, k)?;
        Some(Ridge { mean_x, std_x, mean_y, w, d, k })
    }

    /// Predictions `[n, k]` of `x` `[n, d]`.
    pub fn predict(&self, x: &[f64]) -> Vec<f64> {
        let mut out = Vec::with_capacity(x.len() / self.d * self.k);
        for r in x.chunks(self.d) {
            let mut p = self.mean_y.clone();
            for j in 0..self.d {
                let z = (r[j] - self.mean_x[j]) / self.std_x[j];
                for (c, pc) in p.iter_mut().enumerate() {
                    *pc += z * self.w[j * self.k + c];
                }
            }
            out.extend(p);
        }
        out
    }
}

/// Solves `A X = B` for symmetric positive-definite `A` `[d, d]` (overwritten
/// by its Cholesky factor) and `B` `[d, k]`; None when `A` is not positive definite.
fn cholesky_solve(a: &mut [f64], b: &mut [f64], d: usize, k: usize) -> Option<Vec<f64>> {
    for j in 0..d {
        let mut s = a[j * d + j];
        for p in 0..j {
            s -= a[j * d + p] * a[j * d + p];
        }
        if s <= 0.0 || !s.is_finite() {
            return None;
        }
        let l = s.sqrt();
        a[j * d + j] = l;
        for i in j + 1..d {
            let mut s = a[i * d + j];
            for p in 0..j {
                s -= a[i * d + p] * a[j * d + p];
            }
            a[i * d + j] = s / l;
        }
    }
    // L y = b, then L^T x = y, column by column.
    for c in 0..k {
        for i in 0..d {
            let mut s = b[i * k + c];
            for p in 0..i {
                s -= a[i * d + p] * b[p * k + c];
            }
            b[i * k + c] = s / a[i * d + i];
        }
        for i in (0..d).rev() {
            let mut s = b[i * k + c];
            for p in i + 1..d {
                s -= a[p * d + i] * b[p * k + c];
            }
            b[i * k + c] = s / a[i * d + i];
        }
    }
    Some(b.to_vec())
}

fn to_poses(v: &[f64]) -> Vec<Pose> {
    v.chunks(3 * K).map(|r| std::array::from_fn(|j| [r[3 * j], r[3 * j + 1], r[3 * j + 2]])).collect()
}

fn err_of(pred: &[f64], gt: &[f64]) -> Result<PoseReport, JobError> {
    metrics::evaluate(&to_poses(pred), &to_poses(gt), None).map_err(|e| JobError::Usage(e.to_string()))
}

/// Subtracts from each row of `x` `[M, d]` the mean row of its sample's subject.
fn centre_by_subject(x: &mut [f64], d: usize, samples: &[Sample], ds: &Dataset) {
    let mut sums: std::collections::BTreeMap<&str, (Vec<f64>, usize)> = Default::default();
    for (row, s) in x.chunks(d).zip(samples) {
        let e = sums.entry(ds.sequences[s.item.seq].subject.as_str()).or_insert_with(|| (vec![0.0; d], 0));
        for (a, v) in e.0.iter_mut().zip(row) {
            *a += v;
        }
        e.1 += 1;
    }
    for (row, s) in x.chunks_mut(d).zip(samples) {
        let (sum, n) = &sums[ds.sequences[s.item.seq].subject.as_str()];
        for (v, a) in row.iter_mut().zip(sum) {
            *v -= a / *n as f64;
        }
    }
}

/// Every camera of every frame at `stride` of the labelled sequences `seqs`.
fn frames_of(ds: &Dataset, seqs: &[usize], fps: f64) -> Vec<Sample> {
    let frames: Vec<(usize, usize)> = seqs
        .iter()
        .filter(|&&s| ds.sequences[s].labelled())
        .flat_map(|&s| {
            let sq = &ds.sequences[s];
            (0..sq.frames).step_by(stride_for(sq.fps, fps)).map(move |f| (s, f))
        })
        .collect();
    samples_of(ds, &frames)
}

/// The probe's fitted (training) and evaluated (test) samples, the training
/// subjects, and the fitted rows' frames (a frame's cameras stay in one fold).
struct ProbeSets {
    train: Vec<Sample>,
    test: Vec<Sample>,
    subjects: Vec<String>,
    frame_ids: Vec<(usize, usize)>,
}

/// The samples of a probe; refused when they cannot choose a penalty.
fn probe_sets(ds: &Dataset, opts: &ProbeOptions) -> Result<ProbeSets, JobError> {
    let train_seqs = ds.split_sequences("train");
    let test_seqs = ds.split_sequences("test");
    let train = match &opts.labels {
        None => frames_of(ds, &train_seqs, opts.fps),
        Some(spec) => {
            let stride = stride_for(ds.sequences[train_seqs.first().copied().unwrap_or(0)].fps, opts.fps);
            let frames = label_subset_strided(ds, spec, opts.seed, stride)
                .map_err(|m| JobError::Field { field: "labels".into(), message: m })?;
            samples_of(ds, &frames)
        }
    };
    let test = frames_of(ds, &test_seqs, opts.fps);
    if train.is_empty() || test.is_empty() {
        return Err(JobError::Usage(format!(
            "{}: the probe needs 3D poses (poses.npy) of training and test subjects; found {} labelled training and \
             {} labelled test images",
            ds.dir.display(),
            train.len(),
            test.len()
        )));
    }
    let mut subjects: Vec<String> = train_seqs.iter().map(|&s| ds.sequences[s].subject.clone()).collect();
    subjects.sort();
    subjects.dedup();
    if opts.labels.is_none() && subjects.len() < 2 {
        return Err(JobError::Usage(format!(
            "{}: the probe chooses its penalty on one training subject with the probe fitted on the others, so it \
             needs at least 2 training subjects (found {})",
            ds.dir.display(),
            subjects.len()
        )));
    }
    let mut frame_ids: Vec<(usize, usize)> = train.iter().map(|s| (s.item.seq, s.item.frame)).collect();
    frame_ids.sort_unstable();
    frame_ids.dedup();
    if opts.labels.is_some() && frame_ids.len() < 2 {
        return Err(JobError::Field {
            field: "labels".into(),
            message: format!(
                "the probe chooses its penalty by cross-validation over the labelled frames, so it needs at least 2 \
                 (this subset has {})",
                frame_ids.len()
            ),
        });
    }
    Ok(ProbeSets { train, test, subjects, frame_ids })
}

/// The ridge penalty with the lowest validation MPJPE over [`LAMBDAS`]: the rows
/// of each fold of `folds` are held out in turn (`fold_of`: each row's fold).
fn choose_lambda(xtr: &[f64], ytr: &[f64], d: usize, fold_of: &[usize], folds: &[usize]) -> Result<f64, JobError> {
    let k = 3 * K;
    let pick = |v: &[f64], w: usize, fold: usize, inside: bool| -> Vec<f64> {
        v.chunks(w).zip(fold_of).filter(|(_, &f)| (f == fold) == inside).flat_map(|(r, _)| r.iter().copied()).collect()
    };
    let mut best: Option<(f64, f64)> = None;
    for &lambda in &LAMBDAS {
        let mut e = 0.0;
        for &fold in folds {
            let (xa, ya) = (pick(xtr, d, fold, false), pick(ytr, k, fold, false));
            let (xv, yv) = (pick(xtr, d, fold, true), pick(ytr, k, fold, true));
            match Ridge::fit(&xa, &ya, d, k, lambda) {
                Some(r) => e += err_of(&r.predict(&xv), &yv)?.overall.mpjpe,
                None => e = f64::INFINITY,
            }
        }
        if e.is_finite() && best.is_none_or(|(_, b)| e < b) {
            best = Some((lambda, e));
        }
    }
    Ok(best.map(|b| b.0).unwrap_or(LAMBDAS[LAMBDAS.len() - 1]))
}

/// `geoaware probe` (see the module docs).
pub fn probe(gpu: &Gpu, opts: &ProbeOptions) -> Result<ProbeReport, JobError> {
    if !(opts.fps > 0.0 && opts.fps.is_finite()) {
        return Err(JobError::Usage(format!("--fps {}: give a positive frame rate (10 = the paper's)", opts.fps)));
    }
    if opts.bn_batches == 0 {
        return Err(JobError::Usage("--bn-batches 0: give at least 1 batch (100 is the default)".into()));
    }
    let (nvs_run, (nvs_cfg, nvs_params, step)) = match &opts.baseline {
        None => (opts.nvs.clone(), load_run_with(gpu, &opts.nvs, opts.untrained)?),
        Some(_) if opts.untrained => {
            return Err(JobError::Usage("--untrained and --baseline: give one of them".into()));
        }
        Some(pose_run) => {
            let (nvs_run, cfg, params, step) = baseline_encoder(gpu, pose_run)?;
            (nvs_run, (cfg, params, step))
        }
    };
    let ds = open_run_dataset(&nvs_cfg, &nvs_run, opts.data.as_deref())?;
    let loader = Loader::new(ds.clone(), nvs_cfg.crop.crop_config(nvs_cfg.model.size))?;
    let ProbeSets { train, test, subjects, frame_ids } = probe_sets(&ds, opts)?;
    let validation_subject = subjects.last().cloned().unwrap_or_default();

    // Latents through the encoder with re-estimated batch norm.
    let pose_cfg = PoseConfig {
        seed: opts.seed,
        encoder_bn: EncoderBn::Training,
        bn_batches: opts.bn_batches,
        ..PoseConfig::default()
    };
    let train_seqs = ds.split_sequences("train");
    let pool = training_pool(&ds, stride_for(ds.sequences[train_seqs[0]].fps, opts.fps));
    recalibrate_encoder_bn(gpu, &pose_cfg, &nvs_cfg, &nvs_params, &loader, &pool)?;
    let eval = NvsPointsEval::new(gpu, &nvs_cfg.model, &nvs_params, 32)?;
    let (xtr, ytr) = latents(gpu, &loader, &eval, &train)?;
    let (xte, yte) = latents(gpu, &loader, &eval, &test)?;
    let f64s = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<f64>>();
    let (mut xtr, ytr, mut xte, yte) = (f64s(&xtr), f64s(&ytr), f64s(&xte), f64s(&yte));
    let d = 3 * nvs_cfg.model.points;
    if opts.subject_centred {
        centre_by_subject(&mut xtr, d, &train, &ds);
        centre_by_subject(&mut xte, d, &test, &ds);
    }

    // The penalty: with every label, chosen on the validation subject with
    // the probe fitted on the others; with a label subset, by cross-validation
    // over its frames (no label outside the budget is used).
    let (fold_of, folds): (Vec<usize>, Vec<usize>) = match &opts.labels {
        None => (
            train.iter().map(|s| usize::from(ds.sequences[s.item.seq].subject == validation_subject)).collect(),
            vec![1],
        ),
        Some(_) => {
            let n = FOLDS.min(frame_ids.len());
            let of = train.iter().map(|s| frame_ids.binary_search(&(s.item.seq, s.item.frame)).unwrap_or(0) % n);
            (of.collect(), (0..n).collect())
        }
    };
    let lambda = choose_lambda(&xtr, &ytr, d, &fold_of, &folds)?;
    let ridge = Ridge::fit(&xtr, &ytr, d, 3 * K, lambda)
        .ok_or_else(|| JobError::Usage("the probe's normal equations are singular".into()))?;
    let mut test_report = err_of(&ridge.predict(&xte), &yte)?;
    let train_fit = err_of(&ridge.predict(&xtr), &ytr)?.overall;
    if let Some(m) = metrics::mean_pose(&to_poses(&ytr)) {
        let c = metrics::evaluate_constant("mean pose of all training subjects", &m, &to_poses(&yte))
            .map_err(|e| JobError::Usage(e.to_string()))?;
        test_report.controls.insert("mean_pose_train".into(), c);
    }
    Ok(ProbeReport {
        run: opts.baseline.as_ref().unwrap_or(&opts.nvs).display().to_string(),
        step,
        untrained: opts.untrained,
        baseline: opts.baseline.is_some(),
        features: d,
        labels: opts.labels.clone().unwrap_or_else(|| "all".into()),
        subject_centred: opts.subject_centred,
        train_images: train.len(),
        test_images: test.len(),
        lambda,
        validation: match &opts.labels {
            None => format!("the error on {validation_subject} with the probe fitted on the other training subjects"),
            Some(_) => format!("{}-fold cross-validation over the labelled frames", folds.len()),
        },
        test: test_report,
        train_fit,
    })
}

/// The encoder of the supervised baseline `pose_run` as a stage-one
/// parameter set: the stage-one run its config names (whose architecture it
/// was trained with), that run's config, the encoder's weights and
/// statistics copied from `pose.safetensors`, and the pose run's step. The
/// decoder's weights stay initial (the probe reads the encoder and geometry
/// head only).
pub fn baseline_encoder(gpu: &Gpu, pose_run: &Path) -> Result<(PathBuf, TrainConfig, Params, u64), JobError> {
    let cfg = pose_run_config(pose_run)?;
    if !cfg.baseline {
        return Err(JobError::Usage(format!(
            "--baseline {}: not a supervised baseline (its config.toml has baseline = false); probe ours \
             with --nvs {}",
            pose_run.display(),
            cfg.nvs_run
        )));
    }
    let nvs = PathBuf::from(&cfg.nvs_run);
    let (nvs_cfg, nvs_params, _) = load_run_with(gpu, &nvs, true)?;
    let mut ps = ParamSet::new();
    declare_pose_net(gpu, &mut ps, &cfg, &nvs_cfg)?;
    let params = Params::allocate(gpu, ps, 0)?;
    let ck = pose_run.join(POSE_CHECKPOINT);
    let state = checkpoint::load_checkpoint(gpu, &ck, &params, &pose_architecture(&cfg, &nvs_cfg))?;
    // The baseline's network declares the stage-one model first, so its
    // parameters lead the set in the same order.
    for (i, d) in nvs_params.set.params.iter().enumerate() {
        let src = &params.set.params[i];
        if (&src.name, &src.shape) != (&d.name, &d.shape) {
            return Err(file_err(&ck, format!("parameter {i} is '{}', expected the encoder's '{}'", src.name, d.name)));
        }
        nvs_params.set_value(gpu, ParamId(i), &gpu.read(params.value(ParamId(i)))?)?;
    }
    for (i, d) in nvs_params.set.buffers.iter().enumerate() {
        let src = params
            .buffer_named(&d.name)
            .ok_or_else(|| file_err(&ck, format!("the baseline has no buffer '{}'", d.name)))?;
        gpu.write(nvs_params.buffer(BufferId(i)), &gpu.read(params.buffer(src))?)?;
    }
    Ok((nvs, nvs_cfg, nvs_params, state.step))
}

/// Writes the report as pretty JSON, atomically.
pub fn write_json(r: &ProbeReport, path: &Path) -> Result<(), JobError> {
    let text = serde_json::to_string_pretty(r).map_err(|e| JobError::Usage(e.to_string()))?;
    crate::files::write_atomic(path, text.as_bytes()).map_err(|e| file_err(path, e))
}
