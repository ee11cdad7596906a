//! The stages the demo and the sweep share: make sure a stage-one run is
//! trained to its steps ([`ensure_nvs`]) and a pose run trained and
//! evaluated ([`ensure_pose`]), reusing, resuming or refusing what is on
//! disk.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;

use crate::config;
use crate::data::loader::Dataset;
use crate::data::sampler::label_subset_strided;
use crate::gpu::Gpu;
use crate::pose::metrics::PoseReport;
use crate::pose::predict::eval_pose;
use crate::pose::train::{stride_for, train_pose, PoseConfig, PoseOptions, POSE_CHECKPOINT, POSE_CONFIG};
use crate::run::{file_err, JobError, TrainConfig, CHECKPOINT_FILE, CONFIG_FILE};
use crate::train::{self, TrainOptions};

/// The evaluation file of a pose run.
pub const EVAL_FILE: &str = "eval.json";

/// A TOML string literal (for a `key=<value>` override built from text).
pub fn toml_str(s: &str) -> String {
    toml::Value::String(s.to_string()).to_string()
}

/// The step a checkpoint was written at (read from its safetensors header
/// alone).
pub fn checkpoint_step(path: &Path) -> Result<u64, JobError> {
    let meta = crate::nn::checkpoint::safetensors::read_header(path)?;
    meta.get("step").and_then(|s| s.parse().ok()).ok_or_else(|| file_err(path, "the header's metadata has no step"))
}

/// The dotted keys whose values differ between two TOML trees.
fn diff_keys(a: &toml::Table, b: &toml::Table, prefix: &str, out: &mut Vec<String>) {
    let keys: BTreeSet<&String> = a.keys().chain(b.keys()).collect();
    for k in keys {
        let name = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
        match (a.get(k), b.get(k)) {
            (Some(toml::Value::Table(x)), Some(toml::Value::Table(y))) => diff_keys(x, y, &name, out),
            (x, y) if x != y => out.push(name),
            _ => {}
        }
    }
}

/// The keys (dotted) in which two configs differ, `ignore`d ones left out.
fn config_diff<T: Serialize>(saved: &T, wanted: &T, ignore: &[&str]) -> Vec<String> {
    let table = |v: &T| match toml::Value::try_from(v) {
        Ok(toml::Value::Table(t)) => t,
        _ => toml::Table::new(),
    };
    let mut out = Vec::new();
    diff_keys(&table(saved), &table(wanted), "", &mut out);
    out.retain(|k| !ignore.contains(&k.as_str()));
    out
}

/// Whether `a` was modified before `b` (false when either has no mtime).
pub(crate) fn older(a: &Path, b: &Path) -> bool {
    let m = |p: &Path| std::fs::metadata(p).and_then(|m| m.modified()).ok();
    matches!((m(a), m(b)), (Some(x), Some(y)) if x < y)
}

/// What a stage did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// Its outputs existed and were read back.
    Reused,
    /// A run at an earlier step was continued.
    Resumed,
    /// A trained pose run had no `eval.json`: evaluated only.
    Evaluated,
    /// Trained (and evaluated) in this call.
    Trained,
}

impl Stage {
    pub fn word(self) -> &'static str {
        match self {
            Stage::Reused => "reused",
            Stage::Resumed => "resumed",
            Stage::Evaluated => "evaluated",
            Stage::Trained => "trained",
        }
    }
}

/// Makes sure `out` holds an NVS run trained to the `train.steps` of
/// `config` + `overrides`: trains it when `out` has no checkpoint, resumes it
/// when the checkpoint is at an earlier step, and leaves it alone otherwise.
/// A run whose saved config differs (besides `train.steps`) is an error
/// naming the keys.
pub fn ensure_nvs(
    gpu: &Gpu,
    config: Option<&Path>,
    overrides: &[String],
    out: &Path,
    quiet: bool,
) -> Result<Stage, JobError> {
    let mut opts = TrainOptions {
        config: config.map(Path::to_path_buf),
        overrides: overrides.to_vec(),
        out: out.into(),
        resume: false,
        quiet,
    };
    let mut want = train::resolve_config(&opts)?;
    // As `train` will: "auto" weights become the path found (or ""), which
    // is what a finished run's config.toml holds.
    let _ = want.loss.resolve_auto();
    let ckpt = out.join(CHECKPOINT_FILE);
    if !ckpt.exists() {
        train::train(gpu, &opts)?;
        return Ok(Stage::Trained);
    }
    let saved_path = out.join(CONFIG_FILE);
    let saved: TrainConfig = config::load(Some(&saved_path), &[])?;
    let diff = config_diff(&saved, &want, &["train.steps"]);
    if !diff.is_empty() {
        return Err(JobError::Usage(format!(
            "{} holds an NVS run trained with another config (keys that differ: {}); delete it to train it again, \
             or choose another --out",
            out.display(),
            diff.join(", ")
        )));
    }
    let step = checkpoint_step(&ckpt)?;
    if step >= want.train.steps {
        return Ok(Stage::Reused);
    }
    if !quiet {
        eprintln!("{}: checkpoint at step {step}; resuming to step {}", out.display(), want.train.steps);
    }
    opts.config = None;
    opts.resume = true;
    opts.overrides.push(format!("train.steps={}", want.train.steps));
    train::train(gpu, &opts)?;
    Ok(Stage::Resumed)
}

/// What to do with a finished pose run whose config (or NVS checkpoint) changed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OnChange {
    /// Stop with an error naming the run and the keys (the sweep).
    Error,
    /// Delete its checkpoint and evaluation and train it again (the demo).
    Retrain,
}

/// One trained and evaluated pose run.
#[derive(Clone, Debug)]
pub struct PoseRun {
    pub dir: PathBuf,
    pub labels: String,
    pub labelled_frames: usize,
    pub labelled_images: usize,
    /// The metrics on the held-out subjects (the run's `eval.json`).
    pub report: PoseReport,
    pub stage: Stage,
    /// Wall time of this call's training and evaluation (0 when reused).
    pub seconds: f64,
    /// Of which training.
    pub train_seconds: f64,
}

/// The labelled frames and images (frames x cameras) of a pose config's label
/// subset on `ds` (as `train-pose` draws them).
pub fn label_counts(ds: &Dataset, cfg: &PoseConfig) -> Result<(usize, usize), JobError> {
    let fps_seq = ds.sequences.first().map(|s| s.fps).unwrap_or(cfg.fps);
    let frames = label_subset_strided(ds, &cfg.labels, cfg.seed, stride_for(fps_seq, cfg.fps))
        .map_err(|m| JobError::Field { field: "labels".into(), message: m })?;
    let images = frames.iter().map(|&(seq, _)| ds.sequences[seq].cameras.len()).sum();
    Ok((frames.len(), images))
}

/// Makes sure `dir` holds a pose run of `config` + `overrides` and its
/// `eval.json`: reads them back when both exist, evaluates a trained run
/// without one, trains and evaluates otherwise. `ds`: the run's dataset (for
/// the label counts).
pub fn ensure_pose(
    gpu: &Gpu,
    ds: &Dataset,
    config: Option<&Path>,
    overrides: &[String],
    dir: &Path,
    on_change: OnChange,
    quiet: bool,
) -> Result<PoseRun, JobError> {
    let want = PoseConfig::load(config, overrides)?;
    let (labelled_frames, labelled_images) = label_counts(ds, &want)?;
    let ckpt = dir.join(POSE_CHECKPOINT);
    let eval_path = dir.join(EVAL_FILE);
    let t0 = Instant::now();
    if ckpt.exists() {
        let saved: PoseConfig = config::load(Some(&dir.join(POSE_CONFIG)), &[])?;
        let diff = config_diff(&saved, &want, &[]);
        let nvs_ckpt = Path::new(&want.nvs_run).join(CHECKPOINT_FILE);
        let problem = if !diff.is_empty() {
            Some(format!("was trained with another config (keys that differ: {})", diff.join(", ")))
        } else if older(&ckpt, &nvs_ckpt) {
            Some(format!("is older than its NVS checkpoint {}", nvs_ckpt.display()))
        } else {
            None
        };
        if let Some(p) = problem {
            match on_change {
                OnChange::Error => {
                    return Err(JobError::Usage(format!(
                        "{} {p}; delete it to train it again, or choose another --out",
                        dir.display()
                    )))
                }
                OnChange::Retrain => {
                    if !quiet {
                        eprintln!("{} {p}: training it again", dir.display());
                    }
                    for f in [&ckpt, &eval_path] {
                        if f.exists() {
                            std::fs::remove_file(f).map_err(|e| file_err(f, e))?;
                        }
                    }
                }
            }
        }
    }
    let mut stage = Stage::Reused;
    if !ckpt.exists() {
        let opts = PoseOptions {
            config: config.map(Path::to_path_buf),
            overrides: overrides.to_vec(),
            out: dir.into(),
            quiet,
        };
        train_pose(gpu, &opts)?;
        stage = Stage::Trained;
    }
    let train_seconds = t0.elapsed().as_secs_f64();
    let report = if stage == Stage::Reused && eval_path.exists() {
        let text = std::fs::read_to_string(&eval_path).map_err(|e| file_err(&eval_path, e))?;
        serde_json::from_str::<PoseReport>(&text)
            .map_err(|e| file_err(&eval_path, format!("{e} (delete it to evaluate the run again)")))?
    } else {
        if stage == Stage::Reused {
            stage = Stage::Evaluated;
        }
        let r = eval_pose(gpu, dir, None)?;
        r.write_json(&eval_path).map_err(|e| file_err(&eval_path, e))?;
        r
    };
    Ok(PoseRun {
        dir: dir.into(),
        labels: want.labels,
        labelled_frames,
        labelled_images,
        report,
        stage,
        seconds: t0.elapsed().as_secs_f64(),
        train_seconds,
    })
}
