//! A trained pose run put to use: [`PosePredictor`], `geoaware eval --pose`
//! ([`eval_pose`], with the mean-pose controls) and `geoaware predict`
//! ([`predict_files`]).

use std::path::{Path, PathBuf};

use super::metrics::{self, Pose, PoseReport};
use super::train::{
    apply_encoder_bn, dataset_for, declare_pose_net, plan_mlp_eval, pose_architecture, samples_of, stride_for,
    EncoderBn, PlannedMlp, PoseConfig, TargetStats, K, POSE_CHECKPOINT, POSE_CONFIG,
};
use crate::config;
use crate::data::loader::{Dataset, Loader};
use crate::gpu::{Gpu, Tensor};
use crate::model::forward::NvsPointsEval;
use crate::nn::checkpoint;
use crate::nn::Layer;
use crate::nn::{Ctx, ParamSet, Params};
use crate::run::{file_err as ferr, load_run, JobError, LoadedRun, TrainConfig};

/// A trained pose run, ready to predict.
pub struct PosePredictor {
    pub cfg: PoseConfig,
    pub nvs_cfg: TrainConfig,
    stats: TargetStats,
    /// Batch of every forward.
    pub batch: usize,
    /// Ours: the frozen encoder's eval forward; the MLP reads its points.
    nvs_eval: Option<NvsPointsEval>,
    _nvs_params: Option<Params>,
    /// Baseline: the images tensor of the one plan.
    images: Option<Tensor>,
    mlp: PlannedMlp,
    _params: Params,
}

/// The config of a pose run (`POSE_RUN/config.toml`); the error says what
/// `--pose` must be.
pub fn pose_run_config(pose_run: &Path) -> Result<PoseConfig, JobError> {
    crate::files::expect_kind(pose_run, crate::files::DirKind::Pose, "--pose")?;
    let cpath = pose_run.join(POSE_CONFIG);
    if !crate::files::something_at(&cpath) {
        return Err(JobError::Usage(format!(
            "{} does not exist: --pose must be a directory written by `geoaware train-pose`",
            cpath.display()
        )));
    }
    let cfg: PoseConfig = config::load(Some(&cpath), &[])?;
    cfg.validate()?;
    Ok(cfg)
}

/// Checks that `pose_run` was trained on the NVS run `nvs_run` (reads
/// configs only, so a caller can check before it writes anything).
pub fn check_pose_of_run(pose_run: &Path, nvs_run: &Path) -> Result<(), JobError> {
    let cfg = pose_run_config(pose_run)?;
    let same = Path::new(&cfg.nvs_run).canonicalize().ok().is_some_and(|a| nvs_run.canonicalize().ok() == Some(a));
    if !same {
        return Err(JobError::Usage(format!(
            "--pose {} was trained on the NVS run '{}', not on --run {}",
            pose_run.display(),
            cfg.nvs_run,
            nvs_run.display()
        )));
    }
    Ok(())
}

impl PosePredictor {
    /// Loads `pose_run` (and the NVS run it names), planned for batches of 32.
    pub fn open(gpu: &Gpu, pose_run: &Path) -> Result<Self, JobError> {
        Self::open_with_batch(gpu, pose_run, 32)
    }

    /// [`Self::open`] planned for batches of `batch` (a viewer predicting one
    /// crop at a time takes 1).
    pub fn open_with_batch(gpu: &Gpu, pose_run: &Path, batch: usize) -> Result<Self, JobError> {
        let cfg = pose_run_config(pose_run)?;
        let (nvs_cfg, nvs_params, _) = load_run(gpu, Path::new(&cfg.nvs_run))?;
        let n3 = 3 * nvs_cfg.model.points;
        let batch = batch.max(1);
        let mut ps = ParamSet::new();
        let (mut model, mut mlp) = declare_pose_net(gpu, &mut ps, &cfg, &nvs_cfg)?;
        let params = Params::allocate(gpu, ps, 0)?;
        let ck = pose_run.join(POSE_CHECKPOINT);
        let state = checkpoint::load_checkpoint(gpu, &ck, &params, &pose_architecture(&cfg, &nvs_cfg))?;
        let parse = |k: &str| -> Result<Vec<f64>, JobError> {
            state
                .extra
                .get(k)
                .and_then(|t| serde_json::from_str::<Vec<f64>>(t).ok())
                .filter(|v| v.len() == 3 * K)
                .ok_or_else(|| ferr(&ck, format!("metadata '{k}' is missing or not 51 numbers")))
        };
        let stats = TargetStats { mean: parse("target_mean")?, std: parse("target_std")? };
        let s = nvs_cfg.model.size;
        let (nvs_eval, images, planned) = if let Some(m) = model.as_mut() {
            let images = gpu.tensor("pose.images", &[batch, 3, s, s])?;
            let mut ctx = Ctx::new(gpu, &params, false);
            let pts = m.plan_points(&mut ctx, &images)?.reshape(&[batch, n3])?;
            let output = mlp.forward(&mut ctx, &pts)?;
            (None, Some(images), PlannedMlp { input: pts, output, plan: ctx.fwd })
        } else {
            if let Some(t) = state.extra.get("encoder_bn") {
                apply_encoder_bn(gpu, &nvs_params, t, &ck)?;
            } else if cfg.encoder_bn != EncoderBn::Running {
                return Err(ferr(
                    &ck,
                    format!(
                        "metadata 'encoder_bn' is missing, which encoder_bn = {:?} needs; a pose run trained before \
                         the key existed used stage one's statistics: add encoder_bn = \"running\" to {}",
                        cfg.encoder_bn,
                        pose_run.join(POSE_CONFIG).display()
                    ),
                ));
            }
            let eval = NvsPointsEval::new(gpu, &nvs_cfg.model, &nvs_params, batch)?;
            let planned = plan_mlp_eval(gpu, &params, &cfg.mlp, n3, batch)?;
            (Some(eval), None, planned)
        };
        Ok(Self {
            cfg,
            nvs_cfg,
            stats,
            batch,
            nvs_eval,
            _nvs_params: Some(nvs_params),
            images,
            mlp: planned,
            _params: params,
        })
    }

    /// Poses (mm, root-centred, crop camera frame) of normalised crops
    /// `images` `[n, 3, S, S]` (any n).
    pub fn predict(&self, gpu: &Gpu, images: &[f32]) -> Result<Vec<[[f64; 3]; K]>, JobError> {
        let s = self.nvs_cfg.model.size;
        let per = 3 * s * s;
        let n = images.len() / per;
        let mut out = Vec::with_capacity(n);
        for c in 0..n.div_ceil(self.batch) {
            let lo = c * self.batch;
            let hi = (lo + self.batch).min(n);
            let mut chunk = images[lo * per..hi * per].to_vec();
            chunk.resize(self.batch * per, 0.0);
            if let Some(eval) = &self.nvs_eval {
                let p = eval.run(gpu, &chunk)?;
                gpu.write(&self.mlp.input, &p)?;
            } else if let Some(t) = &self.images {
                gpu.write(t, &chunk)?;
            }
            gpu.run(&self.mlp.plan)?;
            let y = self.stats.denormalise(&gpu.read(&self.mlp.output)?);
            for i in 0..hi - lo {
                let mut p = [[0.0; 3]; K];
                for (j, q) in p.iter_mut().enumerate() {
                    *q = [y[i * 51 + 3 * j], y[i * 51 + 3 * j + 1], y[i * 51 + 3 * j + 2]];
                }
                out.push(p);
            }
        }
        Ok(out)
    }
}

/// `geoaware eval --pose POSE_RUN`: the three metrics on the held-out
/// subjects (every camera of the frames at the run's `fps`), overall and per
/// action.
pub fn eval_pose(gpu: &Gpu, pose_run: &Path, data: Option<&Path>) -> Result<PoseReport, JobError> {
    eval_pose_at(gpu, pose_run, data, None)
}

/// [`eval_pose`] with the held-out frames taken at `fps` instead of the
/// run's rate (`geoaware eval --fps`: a sparser, faster evaluation; the
/// mean-pose controls are scored on the same frames).
pub fn eval_pose_at(gpu: &Gpu, pose_run: &Path, data: Option<&Path>, fps: Option<f64>) -> Result<PoseReport, JobError> {
    if let Some(f) = fps {
        if !(f > 0.0 && f.is_finite()) {
            return Err(JobError::Usage(format!("--fps {f}: give a positive frame rate (the run's is the default)")));
        }
    }
    let pred = PosePredictor::open(gpu, pose_run)?;
    let mut cfg = pred.cfg.clone();
    if let Some(d) = data {
        cfg.data_root = d.display().to_string();
    }
    let test_fps = fps.unwrap_or(cfg.fps);
    let ds = dataset_for(&cfg, &pred.nvs_cfg)?;
    let loader = Loader::new(ds.clone(), pred.nvs_cfg.crop.crop_config(pred.nvs_cfg.model.size))?;
    let test = ds.split_sequences("test");
    if test.is_empty() {
        return Err(JobError::Usage(format!("{}: no subject has split \"test\"", ds.dir.display())));
    }
    let (mut preds, mut gts, mut actions) = (Vec::new(), Vec::new(), Vec::new());
    if let Some(&u) = test.iter().find(|&&s| !ds.sequences[s].labelled()) {
        return Err(JobError::Usage(format!(
            "{}: test sequence {} has no 3D poses (no poses.npy), so the pose metrics cannot be computed on it",
            ds.dir.display(),
            ds.sequences[u].label()
        )));
    }
    for &seq in &test {
        let sq = &ds.sequences[seq];
        let stride = stride_for(sq.fps, test_fps);
        let frames: Vec<(usize, usize)> = (0..sq.frames).step_by(stride).map(|f| (seq, f)).collect();
        let samples = samples_of(&ds, &frames);
        for chunk in samples.chunks(pred.batch) {
            let b = loader.batch(chunk)?;
            preds.extend(pred.predict(gpu, &b.images)?);
            for i in 0..chunk.len() {
                let mut g = [[0.0; 3]; K];
                for (j, q) in g.iter_mut().enumerate() {
                    let o = i * 51 + 3 * j;
                    *q = [b.poses[o] as f64, b.poses[o + 1] as f64, b.poses[o + 2] as f64];
                }
                gts.push(g);
                actions.push(sq.action.clone());
            }
        }
    }
    let mut report = metrics::evaluate(&preds, &gts, Some(&actions)).map_err(|e| JobError::Usage(e.to_string()))?;
    for (key, what, pose) in mean_pose_predictors(&ds, &loader, &cfg, &pred.stats)? {
        let c = metrics::evaluate_constant(&what, &pose, &gts).map_err(|e| JobError::Usage(e.to_string()))?;
        report.controls.insert(key, c);
    }
    report.fps = Some(test_fps);
    Ok(report)
}

/// The mean-pose controls of a pose run: (key, description, pose) for the
/// mean of its labelled set (the training targets' mean) and the mean of
/// every training subject's poses (every camera, frames at `cfg.fps`), both
/// root-centred in the crop cameras' frames.
pub fn mean_pose_predictors(
    ds: &Dataset,
    loader: &Loader,
    cfg: &PoseConfig,
    stats: &TargetStats,
) -> Result<Vec<(String, String, Pose)>, JobError> {
    let to_pose = |v: &[f64]| -> Pose { std::array::from_fn(|j| [v[3 * j], v[3 * j + 1], v[3 * j + 2]]) };
    let mut out = vec![(
        "mean_pose_labelled".to_string(),
        format!("mean pose of the labelled set ({})", cfg.labels),
        to_pose(&stats.mean),
    )];
    let mut poses = Vec::new();
    for seq in ds.split_sequences("train").into_iter().filter(|&s| ds.sequences[s].labelled()) {
        let sq = &ds.sequences[seq];
        let frames: Vec<(usize, usize)> =
            (0..sq.frames).step_by(stride_for(sq.fps, cfg.fps)).map(|f| (seq, f)).collect();
        for smp in samples_of(ds, &frames) {
            let p: Pose = loader.pose(&smp)?.try_into().map_err(|p: Vec<_>| {
                JobError::Usage(format!("{}: a pose of {} joints, expected {K}", ds.dir.display(), p.len()))
            })?;
            poses.push(p);
        }
    }
    if let Some(m) = metrics::mean_pose(&poses) {
        out.push(("mean_pose_train".to_string(), "mean pose of all training subjects".to_string(), m));
    }
    Ok(out)
}

/// `geoaware predict`: poses of crops (files or dataset references) written
/// to `out` as JSON (`{"images", "poses", "units", "frame"}`) or `.npy`
/// (`[F, 17, 3]`); returns the count.
pub fn predict_files(gpu: &Gpu, pose_run: &Path, images: &[String], out: &Path) -> Result<usize, JobError> {
    if !matches!(out.extension().and_then(|e| e.to_str()), Some("npy" | "json")) {
        return Err(JobError::Usage(format!("--out {}: use a .json or .npy file name", out.display())));
    }
    let pred = PosePredictor::open(gpu, pose_run)?;
    // Dataset references read the pose run's dataset (its data_root, or the
    // NVS run's when that is empty), as `eval` does.
    let root = (!pred.cfg.data_root.is_empty()).then(|| PathBuf::from(&pred.cfg.data_root));
    let mut ctx = LoadedRun::open(gpu, Path::new(&pred.cfg.nvs_run), root.as_deref())?;
    let mut data = Vec::new();
    for im in images {
        data.extend(ctx.crop(im)?.image);
    }
    let poses = pred.predict(gpu, &data)?;
    match out.extension().and_then(|e| e.to_str()) {
        Some("npy") => {
            let flat: Vec<f32> = poses.iter().flatten().flatten().map(|&v| v as f32).collect();
            crate::data::format::write_npy_f32(out, &[poses.len(), K, 3], &flat).map_err(|e| ferr(out, e))?;
        }
        Some("json") => {
            let v = serde_json::json!({
                "images": images,
                "poses": poses,
                "units": "mm",
                "frame": "root-centred (pelvis = joint 0), crop camera coordinates (x right, y down, z forward)",
                "joints": crate::data::format::JOINTS,
            });
            let text = serde_json::to_string_pretty(&v).map_err(|e| JobError::Usage(e.to_string()))?;
            crate::files::write_atomic(out, text.as_bytes()).map_err(|e| ferr(out, e))?;
        }
        _ => return Err(JobError::Usage(format!("--out {}: use a .json or .npy file name", out.display()))),
    }
    Ok(poses.len())
}
