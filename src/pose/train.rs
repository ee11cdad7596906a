//! Stage two (SPEC section 2): `geoaware train-pose` (the MLP on the frozen
//! encoder, or the supervised baseline end to end); a trained run is used by
//! [`super::predict`].
//!
//! # A pose run directory (`--out POSE_RUN`)
//! `config.toml` (resolved), `log.jsonl` (`step`, `loss`, `steps_per_s`),
//! `loss.png`, `pose.safetensors` (the MLP, and for the baseline the encoder,
//! with PyTorch names; metadata `target_mean` / `target_std`: the labelled
//! set's per-coordinate statistics, JSON arrays of 51 numbers, mm).
//!
//! Poses are root-centred (pelvis at 0) in the crop camera's frame, in mm,
//! 17 joints in the dataset's order.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::config;
use crate::data::crop::Aug;
use crate::data::loader::{Dataset, Loader};
use crate::data::sampler::{label_subset_strided, Item, Sample};
use crate::gpu::{Gpu, Plan, Tensor};
use crate::model::forward::{NvsPointsEval, StepError};
use crate::model::nvs::NvsModel;
use crate::model::pose_mlp::{pose_mlp, PoseMlpConfig};
use crate::nn::checkpoint::{self, TrainState};
use crate::nn::layers::Sequential;
use crate::nn::{BnRecalibration, Ctx, Layer, ParamSet, Params, TrainStep};
use crate::ops::adam::AdamCfg;
use crate::ops::loss;
use crate::rng::stream_seed;
use crate::rng::Rng;
use crate::run::{file_err as ferr, load_run, open_dataset, open_run_dataset, JobError, TrainConfig};

/// Joints of the skeleton.
pub const K: usize = 17;

/// The `[train]` table of a pose job.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PoseTrainSection {
    pub steps: u64,
    pub lr: f32,
    /// Samples per step (32 in the authors' code).
    pub batch: usize,
    pub log_every: u64,
}

impl Default for PoseTrainSection {
    fn default() -> Self {
        Self { steps: 2000, lr: 1e-3, batch: 32, log_every: 50 }
    }
}

/// A pose job's config (`configs/pose.toml`; `--nvs`, `--labels` and
/// `--baseline` set the first keys).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PoseConfig {
    pub seed: u64,
    /// The NVS run (its encoder, frozen; for the baseline only its architecture).
    pub nvs_run: String,
    /// The label subset: `S1`, `S1,S5`, `all`, `S1:10%`, ...
    pub labels: String,
    /// The dataset (empty: the NVS run's `data.root`).
    pub data_root: String,
    /// Subsample the sequences to this frame rate before taking the labels
    /// and for the evaluation (10 in the paper).
    pub fps: f64,
    /// The supervised baseline: the same encoder (freshly initialised) and MLP
    /// trained end to end on the labelled images only.
    pub baseline: bool,
    /// Ours only (the baseline trains its encoder and ignores it): the
    /// frozen encoder's batch-norm statistics (docs/pose.md).
    pub encoder_bn: EncoderBn,
    /// Batches of `train.batch` images that re-estimate them (`encoder_bn`
    /// other than `running`).
    pub bn_batches: usize,
    pub mlp: PoseMlpConfig,
    pub train: PoseTrainSection,
}

/// Which batch-norm statistics the frozen encoder uses for the latents.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EncoderBn {
    /// Stage one's running averages (momentum 0.1 over its last batches).
    Running,
    /// Re-estimated on random batches of the labelled images: what the
    /// authors' stage two does, which runs the frozen encoder in training
    /// mode on its batches and evaluates with the running averages that leaves.
    Labelled,
    /// Re-estimated on random batches of every training subject's images
    /// (unlabelled ones too).
    Training,
}

impl Default for PoseConfig {
    fn default() -> Self {
        Self {
            seed: 1,
            nvs_run: String::new(),
            labels: "S1".into(),
            data_root: String::new(),
            fps: 10.0,
            baseline: false,
            encoder_bn: EncoderBn::Labelled,
            bn_batches: 100,
            mlp: PoseMlpConfig::default(),
            train: PoseTrainSection::default(),
        }
    }
}

impl PoseConfig {
    /// Loads a pose config (file or defaults, then `--set` overrides),
    /// validates it and makes `nvs_run` and `data_root` absolute, so that the
    /// saved config works from any directory.
    pub fn load(file: Option<&Path>, overrides: &[String]) -> Result<PoseConfig, JobError> {
        let mut cfg: PoseConfig = config::load(file, overrides)?;
        cfg.validate()?;
        for p in [&mut cfg.nvs_run, &mut cfg.data_root] {
            if !p.is_empty() {
                *p = crate::files::absolute(Path::new(p.as_str())).display().to_string();
            }
        }
        Ok(cfg)
    }

    pub fn validate(&self) -> Result<(), JobError> {
        let bad = |field: &str, message: String| Err(JobError::Field { field: field.into(), message });
        self.mlp.validate().map_err(|m| JobError::Field { field: "mlp".into(), message: m })?;
        if self.nvs_run.is_empty() {
            return bad("nvs_run", "is empty: give the NVS run with --nvs RUN".into());
        }
        if !(self.fps > 0.0 && self.fps.is_finite()) {
            return bad("fps", format!("{} is not a positive frame rate (the paper uses 10)", self.fps));
        }
        for (key, v) in
            [("steps", self.train.steps), ("batch", self.train.batch as u64), ("log_every", self.train.log_every)]
        {
            if v == 0 {
                return bad(&format!("train.{key}"), "must be at least 1".into());
            }
        }
        if self.encoder_bn != EncoderBn::Running && self.bn_batches == 0 {
            return bad("bn_batches", "must be at least 1 to re-estimate the encoder's batch norm".into());
        }
        if self.train.batch > 65536 {
            return bad("train.batch", format!("{} is more samples per step than any adapter holds", self.train.batch));
        }
        if !(self.train.lr > 0.0 && self.train.lr.is_finite()) {
            return bad("train.lr", format!("{} is not a positive number", self.train.lr));
        }
        Ok(())
    }
}

/// The frame stride that brings `fps_seq` down to about `fps`.
pub fn stride_for(fps_seq: f64, fps: f64) -> usize {
    ((fps_seq / fps).round() as usize).max(1)
}

/// Normalisation statistics of the targets (per coordinate, 51 each).
#[derive(Clone, Debug, PartialEq)]
pub struct TargetStats {
    pub mean: Vec<f64>,
    pub std: Vec<f64>,
}

impl TargetStats {
    /// Mean and std (population) of `targets` `[M, 51]`; a std below 1e-6
    /// (the root's coordinates, always 0) becomes 1.
    pub fn of(targets: &[f32]) -> Self {
        let d = 3 * K;
        let m = (targets.len() / d).max(1);
        let mut mean = vec![0.0; d];
        for row in targets.chunks(d) {
            for (a, v) in mean.iter_mut().zip(row) {
                *a += *v as f64 / m as f64;
            }
        }
        let mut var = vec![0.0; d];
        for row in targets.chunks(d) {
            for ((a, v), mu) in var.iter_mut().zip(row).zip(&mean) {
                *a += (*v as f64 - mu).powi(2) / m as f64;
            }
        }
        let std = var.iter().map(|v| if v.sqrt() < 1e-6 { 1.0 } else { v.sqrt() }).collect();
        Self { mean, std }
    }
    fn normalise(&self, t: &[f32]) -> Vec<f32> {
        t.iter().enumerate().map(|(i, v)| ((*v as f64 - self.mean[i % 51]) / self.std[i % 51]) as f32).collect()
    }
    pub(crate) fn denormalise(&self, t: &[f32]) -> Vec<f64> {
        t.iter().enumerate().map(|(i, v)| *v as f64 * self.std[i % 51] + self.mean[i % 51]).collect()
    }
}

/// What `train-pose` reports.
#[derive(Clone, Debug)]
pub struct PoseSummary {
    /// Labelled images (frames x cameras).
    pub labelled_images: usize,
    pub labelled_frames: usize,
    pub log: Vec<(u64, f32)>,
    pub seconds: f64,
}

/// Options of `geoaware train-pose`.
#[derive(Clone, Debug, Default)]
pub struct PoseOptions {
    pub config: Option<PathBuf>,
    pub overrides: Vec<String>,
    pub out: PathBuf,
    pub quiet: bool,
}

pub const POSE_CONFIG: &str = "config.toml";
pub const POSE_CHECKPOINT: &str = "pose.safetensors";

pub(crate) fn dataset_for(cfg: &PoseConfig, nvs: &TrainConfig) -> Result<Arc<Dataset>, JobError> {
    if cfg.data_root.is_empty() {
        open_run_dataset(nvs, Path::new(&cfg.nvs_run), None)
    } else {
        open_dataset(Path::new(&cfg.data_root), "data_root", "point data_root at a dataset directory")
    }
}

/// Every camera of the labelled frames, as samples without augmentation.
pub(crate) fn samples_of(ds: &Dataset, frames: &[(usize, usize)]) -> Vec<Sample> {
    frames
        .iter()
        .flat_map(|&(seq, frame)| {
            (0..ds.sequences[seq].cameras.len())
                .map(move |cam| Sample { item: Item { seq, cam, frame }, aug: Aug::NONE })
        })
        .collect()
}

/// Geometry latents `[M, 3N]` of `samples` through the frozen encoder, and
/// the poses `[M, 51]`.
pub(crate) fn latents(
    gpu: &Gpu,
    loader: &Loader,
    eval: &NvsPointsEval,
    samples: &[Sample],
) -> Result<(Vec<f32>, Vec<f32>), JobError> {
    let b = eval.batch();
    let (mut feats, mut poses) = (Vec::new(), Vec::new());
    let n3 = eval.points.numel() / b;
    for chunk in samples.chunks(b) {
        let mut s = chunk.to_vec();
        while s.len() < b {
            s.push(chunk[0]);
        }
        let batch = loader.batch(&s)?;
        let p = eval.run(gpu, &batch.images)?;
        feats.extend_from_slice(&p[..chunk.len() * n3]);
        poses.extend_from_slice(&batch.poses[..chunk.len() * 3 * K]);
    }
    Ok((feats, poses))
}

/// Re-estimates the batch-norm statistics of the frozen encoder of
/// `nvs_params` in place (`cfg.encoder_bn`): `cfg.bn_batches` batches of
/// `cfg.train.batch` images drawn from `pool` (seeded), each through the
/// encoder in training mode; returns the new statistics by buffer name.
pub(crate) fn recalibrate_encoder_bn(
    gpu: &Gpu,
    cfg: &PoseConfig,
    nvs_cfg: &TrainConfig,
    nvs_params: &Params,
    loader: &Loader,
    pool: &[Sample],
) -> Result<Vec<(String, Vec<f32>)>, JobError> {
    if pool.is_empty() {
        return Err(JobError::Field {
            field: "encoder_bn".into(),
            message: "there are no images to re-estimate the encoder's batch norm on".into(),
        });
    }
    let (b, s) = (cfg.train.batch, nvs_cfg.model.size);
    let mut ps = ParamSet::new();
    let mut model =
        NvsModel::new(&mut ps, &nvs_cfg.model, gpu.limits.max_storage_buffer_binding_size).map_err(StepError::from)?;
    let images = gpu.tensor("pose.bn_images", &[b, 3, s, s])?;
    let mut ctx = Ctx::new(gpu, nvs_params, true);
    ctx.bn_momentum = Some(1.0);
    model.plan_points(&mut ctx, &images)?;
    let mut recal = BnRecalibration::new(std::mem::take(&mut ctx.bn_records));
    let mut rng = Rng::new(stream_seed(cfg.seed, 0, 7));
    for _ in 0..cfg.bn_batches {
        let batch: Vec<Sample> = (0..b).map(|_| pool[rng.below(pool.len())]).collect();
        gpu.write(&images, &loader.batch(&batch)?.images)?;
        gpu.run(&ctx.fwd)?;
        recal.add(gpu, nvs_params)?;
    }
    Ok(recal.finish(gpu, nvs_params)?)
}

/// Every camera of every `stride`-th frame of the training subjects' sequences.
pub(crate) fn training_pool(ds: &Dataset, stride: usize) -> Vec<Sample> {
    let frames: Vec<(usize, usize)> = ds
        .split_sequences("train")
        .into_iter()
        .flat_map(|seq| (0..ds.sequences[seq].frames).step_by(stride.max(1)).map(move |f| (seq, f)))
        .collect();
    samples_of(ds, &frames)
}

/// Writes the encoder statistics a pose run saved (`encoder_bn` metadata)
/// into `nvs_params`.
pub(crate) fn apply_encoder_bn(gpu: &Gpu, nvs_params: &Params, text: &str, ck: &Path) -> Result<(), JobError> {
    let stats: std::collections::BTreeMap<String, Vec<f32>> = serde_json::from_str(text)
        .map_err(|e| ferr(ck, format!("metadata 'encoder_bn' is not a map of buffer names to numbers: {e}")))?;
    for (name, v) in &stats {
        let id = nvs_params.buffer_named(name).ok_or_else(|| {
            ferr(ck, format!("metadata 'encoder_bn' names '{name}', which the NVS run's model does not have"))
        })?;
        let t = nvs_params.buffer(id);
        if t.numel() != v.len() || v.iter().any(|x| !x.is_finite()) {
            return Err(ferr(
                ck,
                format!("metadata 'encoder_bn': '{name}' needs {} finite numbers, has {}", t.numel(), v.len()),
            ));
        }
        gpu.write(t, v)?;
    }
    Ok(())
}

/// The planned MLP (train or eval) on an input tensor.
pub(crate) struct PlannedMlp {
    pub(crate) input: Tensor,
    pub(crate) output: Tensor,
    pub(crate) plan: Plan,
}

pub(crate) fn plan_mlp_eval(
    gpu: &Gpu,
    params: &Params,
    cfg: &PoseMlpConfig,
    inp: usize,
    b: usize,
) -> Result<PlannedMlp, JobError> {
    let mut ps = ParamSet::new();
    let mut mlp = pose_mlp(&mut ps, cfg, inp, 3 * K);
    let input = gpu.tensor("pose.input", &[b, inp])?;
    let mut ctx = Ctx::new(gpu, params, false);
    let output = mlp.forward(&mut ctx, &input)?;
    Ok(PlannedMlp { input, output, plan: ctx.fwd })
}

/// The planned pose step: features (the frozen encoder's latents,
/// precomputed) or images (the baseline, its encoder trained) -> F -> MSE,
/// backward and Adam.
struct PoseStep {
    step: TrainStep,
    params: Params,
    /// `[B, 3N]` latents, or `[B, 3, S, S]` images for the baseline.
    input: Tensor,
    /// `[B, 3K]` normalised poses.
    target: Tensor,
}

fn plan_pose_step(gpu: &Gpu, cfg: &PoseConfig, nvs_cfg: &TrainConfig) -> Result<PoseStep, JobError> {
    let (b, n3, s) = (cfg.train.batch, 3 * nvs_cfg.model.points, nvs_cfg.model.size);
    let mut ps = ParamSet::new();
    let (mut nvs_model, mut mlp) = declare_pose_net(gpu, &mut ps, cfg, nvs_cfg)?;
    let params = Params::allocate(gpu, ps, cfg.seed)?;
    let input =
        if cfg.baseline { gpu.tensor("pose.images", &[b, 3, s, s])? } else { gpu.tensor("pose.latent", &[b, n3])? };
    let target = gpu.tensor("pose.target", &[b, 3 * K])?;
    let mut ctx = Ctx::new(gpu, &params, true);
    let feats_t = match nvs_model.as_mut() {
        Some(m) => m.plan_points(&mut ctx, &input)?.reshape(&[b, n3])?,
        None => input.clone(),
    };
    let y = mlp.forward(&mut ctx, &feats_t)?;
    let loss_t = ctx.act("pose.loss", &[1])?;
    let d_y = ctx.act("pose.d_out", &y.shape)?;
    ctx.fwd.add(loss::l2_loss(gpu, &y, &target, &loss_t, &d_y, 1.0)?);
    let d_x = mlp.backward(&mut ctx, &d_y)?;
    if let Some(m) = nvs_model.as_mut() {
        m.backward_points(&mut ctx, &d_x.reshape(&[b, nvs_cfg.model.points, 3])?)?;
    }
    let mut body = Plan::new();
    body.extend(std::mem::take(&mut ctx.fwd));
    body.extend(std::mem::take(&mut ctx.bwd));
    let reseed = std::mem::take(&mut ctx.reseed);
    let adam = AdamCfg { lr: cfg.train.lr as f64, ..AdamCfg::default() };
    let step = TrainStep::new(gpu, &params, body, loss_t, reseed, adam)?;
    Ok(PoseStep { step, params, input, target })
}

/// The poses `[M * 3K]` of the labelled samples.
fn labelled_poses(loader: &Loader, samples: &[Sample]) -> Result<Vec<f32>, JobError> {
    let mut poses = Vec::with_capacity(samples.len() * 3 * K);
    for chunk in samples.chunks(64) {
        let (bm, _, _) = loader.batch_meta(chunk)?;
        poses.extend(bm.poses);
    }
    Ok(poses)
}

/// Ours: the frozen encoder's batch norm re-estimated as `encoder_bn` says
/// (None: its running statistics kept), as the JSON the checkpoint stores.
#[allow(clippy::too_many_arguments)]
fn encoder_bn_stats(
    gpu: &Gpu,
    cfg: &PoseConfig,
    nvs_cfg: &TrainConfig,
    nvs_params: &Params,
    ds: &Dataset,
    loader: &Loader,
    samples: &[Sample],
    stride: usize,
    quiet: bool,
) -> Result<Option<String>, JobError> {
    let pool = match cfg.encoder_bn {
        EncoderBn::Running => return Ok(None),
        EncoderBn::Labelled => samples.to_vec(),
        EncoderBn::Training => training_pool(ds, stride),
    };
    let t = Instant::now();
    let stats = recalibrate_encoder_bn(gpu, cfg, nvs_cfg, nvs_params, loader, &pool)?;
    if !quiet {
        eprintln!(
            "encoder batch norm re-estimated ({:?}) on {} batches of {} from {} images in {:.1} s",
            cfg.encoder_bn,
            cfg.bn_batches,
            cfg.train.batch,
            pool.len(),
            t.elapsed().as_secs_f64()
        );
    }
    let map: std::collections::BTreeMap<String, Vec<f32>> = stats.into_iter().collect();
    Ok(Some(serde_json::to_string(&map).unwrap_or_default()))
}

/// Writes the pose checkpoint (the target statistics, the config and the
/// encoder's batch-norm statistics in its metadata) and the loss curve.
fn save_pose_run(
    gpu: &Gpu,
    out: &Path,
    cfg: &PoseConfig,
    nvs_cfg: &TrainConfig,
    params: &Params,
    stats: &TargetStats,
    extra_items: (String, Option<String>),
    log: &[(u64, f32)],
) -> Result<(), JobError> {
    let (cfg_text, encoder_bn) = extra_items;
    let mut extra = std::collections::BTreeMap::new();
    extra.insert("target_mean".into(), serde_json::to_string(&stats.mean).unwrap_or_default());
    extra.insert("target_std".into(), serde_json::to_string(&stats.std).unwrap_or_default());
    extra.insert("config".into(), cfg_text);
    if let Some(t) = encoder_bn {
        extra.insert("encoder_bn".into(), t);
    }
    let architecture = pose_architecture(cfg, nvs_cfg);
    let state = TrainState { step: cfg.train.steps, rng_state: cfg.seed, architecture, extra };
    checkpoint::save_checkpoint(gpu, &out.join(POSE_CHECKPOINT), params, &state)?;
    let log: Vec<(u64, f64)> = log.iter().map(|&(s, l)| (s, l as f64)).collect();
    crate::run::log::loss_curve(&log, &out.join("loss.png"))
}

/// `geoaware train-pose`: the labelled subset, the planned step, the host
/// data (latents or the baseline's poses), the steps with their log lines,
/// then the checkpoint.
pub fn train_pose(gpu: &Gpu, opts: &PoseOptions) -> Result<PoseSummary, JobError> {
    let cfg = PoseConfig::load(opts.config.as_deref(), &opts.overrides)?;
    let out = &opts.out;
    let _lock = crate::files::claim_dir(out, crate::files::DirKind::Pose)?;
    if out.join(POSE_CHECKPOINT).exists() {
        return Err(JobError::Usage(format!(
            "{} already holds a pose run; choose another --out (or delete it)",
            out.display()
        )));
    }
    let nvs_dir = PathBuf::from(&cfg.nvs_run);
    let (nvs_cfg, nvs_params, _) = load_run(gpu, &nvs_dir)?;
    let ds = dataset_for(&cfg, &nvs_cfg)?;
    let fps_seq = ds.sequences.first().map(|s| s.fps).unwrap_or(cfg.fps);
    let stride = stride_for(fps_seq, cfg.fps);
    let frames = label_subset_strided(&ds, &cfg.labels, cfg.seed, stride)
        .map_err(|m| JobError::Field { field: "labels".into(), message: m })?;
    let samples = samples_of(&ds, &frames);
    let loader = Loader::new(ds.clone(), nvs_cfg.crop.crop_config(nvs_cfg.model.size))?;
    std::fs::create_dir_all(out).map_err(|e| ferr(out, e))?;
    let cfg_text = config::to_toml(&cfg);
    crate::files::write_atomic(&out.join(POSE_CONFIG), cfg_text.as_bytes())
        .map_err(|e| ferr(&out.join(POSE_CONFIG), e))?;
    if !opts.quiet {
        eprintln!(
            "labels '{}': {} frames x cameras = {} images (every {stride} frames of {fps_seq} fps)",
            cfg.labels,
            frames.len(),
            samples.len()
        );
    }
    let (n3, b) = (3 * nvs_cfg.model.points, cfg.train.batch);
    let t0 = Instant::now();
    let log_path = out.join("log.jsonl");
    let mut log_file = std::fs::File::create(&log_path).map_err(|e| ferr(&log_path, e))?;
    let mut summary =
        PoseSummary { labelled_images: samples.len(), labelled_frames: frames.len(), log: vec![], seconds: 0.0 };
    let mut ps = plan_pose_step(gpu, &cfg, &nvs_cfg)?;
    // Host data: latents (ours) or the poses only (baseline; images per step).
    let (feats, poses, encoder_bn) = if cfg.baseline {
        (Vec::new(), labelled_poses(&loader, &samples)?, None)
    } else {
        let bn = encoder_bn_stats(gpu, &cfg, &nvs_cfg, &nvs_params, &ds, &loader, &samples, stride, opts.quiet)?;
        let eval = NvsPointsEval::new(gpu, &nvs_cfg.model, &nvs_params, 32)?;
        let (feats, poses) = latents(gpu, &loader, &eval, &samples)?;
        (feats, poses, bn)
    };
    let stats = TargetStats::of(&poses);
    let targets_n = stats.normalise(&poses);
    let m = samples.len();
    for k in 1..=cfg.train.steps {
        let mut rng = Rng::new(stream_seed(cfg.seed, k, 3));
        let idx: Vec<usize> = (0..b).map(|_| rng.below(m)).collect();
        let tb: Vec<f32> = idx.iter().flat_map(|&i| targets_n[i * 51..(i + 1) * 51].iter().copied()).collect();
        gpu.write(&ps.target, &tb)?;
        if cfg.baseline {
            let ss: Vec<Sample> = idx.iter().map(|&i| samples[i]).collect();
            gpu.write(&ps.input, &loader.batch(&ss)?.images)?;
        } else {
            let xb: Vec<f32> = idx.iter().flat_map(|&i| feats[i * n3..(i + 1) * n3].iter().copied()).collect();
            gpu.write(&ps.input, &xb)?;
        }
        ps.step.run(gpu)?;
        if k % cfg.train.log_every == 0 || k == cfg.train.steps {
            let l = ps.step.read_loss(gpu)?;
            if !l.is_finite() {
                return Err(JobError::NonFinite {
                    step: k,
                    losses: format!("the pose loss is {l}"),
                    kept: "No pose checkpoint was written.".into(),
                });
            }
            let line = serde_json::json!({"step": k, "loss": l, "steps_per_s": k as f64 / t0.elapsed().as_secs_f64()});
            writeln!(log_file, "{line}").map_err(|e| ferr(&log_path, e))?;
            summary.log.push((k, l));
        }
    }
    save_pose_run(gpu, out, &cfg, &nvs_cfg, &ps.params, &stats, (cfg_text, encoder_bn), &summary.log)?;
    summary.seconds = t0.elapsed().as_secs_f64();
    Ok(summary)
}

/// Declares the pose network in `ps`: the encoder (the baseline only,
/// trained end to end) and F `[B, 3N] -> [B, 3K]`, in checkpoint order.
pub(crate) fn declare_pose_net(
    gpu: &Gpu,
    ps: &mut ParamSet,
    cfg: &PoseConfig,
    nvs_cfg: &TrainConfig,
) -> Result<(Option<NvsModel>, Sequential), JobError> {
    let model = if cfg.baseline {
        Some(NvsModel::new(ps, &nvs_cfg.model, gpu.limits.max_storage_buffer_binding_size).map_err(StepError::from)?)
    } else {
        None
    };
    let mlp = pose_mlp(ps, &cfg.mlp, 3 * nvs_cfg.model.points, 3 * K);
    Ok((model, mlp))
}

pub(crate) fn pose_architecture(cfg: &PoseConfig, nvs: &TrainConfig) -> String {
    format!(
        "pose baseline={} mlp={} nvs={}",
        cfg.baseline,
        cfg.mlp.architecture_json(),
        serde_json::to_string(&nvs.model).unwrap_or_default()
    )
}
