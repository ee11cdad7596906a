//! `geoaware train`: stage one of the paper (SPEC section 1) as a job.
//!
//! # A run directory (`--out RUN`)
//! - `config.toml`: the resolved config (file + `--set` overrides + defaults);
//! - `log.jsonl`: one JSON object per logged step: `step`, `loss` (total),
//!   `pixel`, `perceptual` (weighted), `steps_per_s`, `elapsed_s`;
//! - `loss.png`: the loss curve (rewritten at every checkpoint and at the end);
//! - `previews/step_NNNNNNN.png`: preview sheets of held-out samples (rows:
//!   samples; columns: input, target view, target background, output, |error|);
//! - `checkpoint.safetensors`: the model, Adam's moments, the step and the seed
//!   (see `nn::checkpoint`; PyTorch names and layouts), written atomically.
//!
//! Batches are a pure function of (seed, step) (the sampler is reseeded per
//! step), so `--resume` continues to exactly the losses of an uninterrupted run.

pub mod batch;
pub mod log;
pub mod prewarm;
pub mod report;
pub mod step;
pub mod step_bench;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::config::{self};
use crate::data::loader::{Dataset, Loader, Prefetch};
use crate::data::sampler::{Sample, TripletSampler};
use crate::files::{claim_dir, DirKind};
use crate::gpu::{Gpu, GpuError};
use crate::model::forward::{HostBatch, NvsEval, StepError};
use crate::nn::checkpoint;
use crate::rng::stream_seed;
use crate::run::batch::host_batch;
use crate::run::load::{checkpoint_at, open_dataset, run_config_text, CheckpointAt};
use crate::run::{file_err, JobError, TrainConfig, CHECKPOINT_FILE, CONFIG_FILE, LOG_FILE, LOSS_PNG};
use batch::step_batch;
pub use batch::{apply_jitter, jitter_gains, triplet_triples};
use log::{truncate_log, RunLog};
pub use report::preview_pairs;
use report::Previews;
pub use step::{AppearanceActivity, BottleneckScale, Losses, NvsStep, PerceptualNet};

impl TrainConfig {
    /// The training step of this config (see [`NvsStep::new`]).
    pub fn plan_step(&self, gpu: &Gpu, perceptual: Option<PerceptualNet>) -> Result<NvsStep, StepError> {
        let t = &self.train;
        NvsStep::new(gpu, &self.model, &self.loss, perceptual, self.batch.size, t.lr, &t.lr_scales(), self.seed)
    }
}

/// Options of one `geoaware train` call.
#[derive(Clone, Debug, Default)]
pub struct TrainOptions {
    /// The config file (None: the built-in defaults; with `resume`: RUN/config.toml).
    pub config: Option<PathBuf>,
    /// `--set key=value` overrides.
    pub overrides: Vec<String>,
    /// The run directory.
    pub out: PathBuf,
    /// Continue the run in `out` from its checkpoint.
    pub resume: bool,
    /// No progress bar and no notices on stderr (tests).
    pub quiet: bool,
}

/// What a finished run reports.
#[derive(Clone, Debug)]
pub struct TrainSummary {
    pub first_step: u64,
    pub last_step: u64,
    /// (step, losses) of every logged step of this call.
    pub log: Vec<(u64, Losses)>,
    /// Mean seconds per step of this call (the first logged interval excluded when possible).
    pub seconds_per_step: f64,
}

/// Loads the resolved config of a job: `--config` (or the run's saved config
/// with `resume`) plus the overrides, validated.
pub fn resolve_config(opts: &TrainOptions) -> Result<TrainConfig, JobError> {
    let saved = opts.out.join(CONFIG_FILE);
    let cfg: TrainConfig = if opts.resume {
        if opts.config.is_some() {
            return Err(JobError::Usage(format!(
                "--resume reads the run's own config ({}); drop --config (use --set to change e.g. train.steps)",
                saved.display()
            )));
        }
        let (text, from) = run_config_text(&opts.out, opts.quiet)?;
        config::load_text(&text, &from.display().to_string(), &opts.overrides)?
    } else {
        let mut cfg: TrainConfig = config::load(opts.config.as_deref(), &opts.overrides)?;
        // Stored absolute, so that the run works from any directory.
        if !cfg.data.root.is_empty() {
            cfg.data.root = crate::files::absolute(Path::new(&cfg.data.root)).display().to_string();
        }
        cfg
    };
    cfg.validate()?;
    Ok(cfg)
}

/// A network that does not fit the adapter (a tensor over its limits, or an
/// allocation it refused) as an error naming the config keys to lower.
fn too_large(e: StepError, keys: &str, what: &str) -> JobError {
    if matches!(e, StepError::Gpu(GpuError::TooLarge { .. } | GpuError::Allocation { .. })) {
        JobError::Field { field: keys.into(), message: format!("{what} does not fit this adapter: {e}; lower {keys}") }
    } else {
        e.into()
    }
}

fn notice(quiet: bool, msg: &str) {
    if !quiet {
        eprintln!("{msg}");
    }
}

/// Checks `--out` against `--resume` before anything is written: a fresh run
/// must not land on a checkpoint, a resumed one needs a readable one.
fn check_run_dir(opts: &TrainOptions, ckpt_path: &Path) -> Result<(), JobError> {
    let out = &opts.out;
    if !opts.resume && crate::files::something_at(ckpt_path) {
        return Err(JobError::Usage(format!(
            "{} already holds a run ({}); continue it with --resume or choose another --out",
            out.display(),
            ckpt_path.display()
        )));
    }
    if opts.resume {
        match checkpoint_at(out) {
            CheckpointAt::File => {}
            CheckpointAt::Missing => {
                return Err(JobError::Usage(format!(
                    "--resume: {} does not exist: the run stopped before its first checkpoint \
                     (train.checkpoint_every); start it again without --resume",
                    ckpt_path.display()
                )))
            }
            CheckpointAt::Unreadable(m) => return Err(file_err(ckpt_path, format!("{m}; --resume needs it"))),
        }
    }
    Ok(())
}

/// The training data of `cfg`: the dataset, the triplet sampler over its
/// training sequences and the crop loader.
fn open_training_data(cfg: &TrainConfig) -> Result<(Arc<Dataset>, TripletSampler, Arc<Loader>), JobError> {
    let root = PathBuf::from(&cfg.data.root);
    let ds = open_dataset(
        &root,
        "data.root",
        &format!(
            "point data.root at a dataset in the format of docs/dataset.md, or render the synthetic one with `geoaware studio \
             --out {}`",
            root.display()
        ),
    )?;
    let train_seqs = ds.split_sequences("train");
    let sampler =
        TripletSampler::new(&ds, train_seqs, cfg.batch.size, cfg.crop.rotate_deg, cfg.crop.scale_jitter, cfg.seed)
            .map_err(|m| JobError::Field {
                field: "data.root / batch.size".into(),
                message: format!("{}: {m}", root.display()),
            })?;
    let loader = Arc::new(Loader::new(ds.clone(), cfg.crop.crop_config(cfg.model.size))?);
    Ok((ds, sampler, loader))
}

/// The frozen perceptual network of `cfg` (None: no perceptual term, said
/// unless `quiet` when the config weights one; `auto_note` says why).
fn load_perceptual(
    gpu: &Gpu,
    cfg: &TrainConfig,
    auto_note: Option<String>,
    quiet: bool,
) -> Result<Option<PerceptualNet>, JobError> {
    match cfg.loss.perceptual_file() {
        Some(p) => Ok(Some(PerceptualNet::load(gpu, &p, &cfg.loss)?)),
        None => {
            if cfg.loss.perceptual_weight != 0.0 {
                let note = auto_note.unwrap_or_else(|| {
                    "note: no perceptual weights configured (loss.perceptual_weights = \"\"), so training uses the \
                     pixel loss alone; see docs/training.md, \"Perceptual network\""
                        .into()
                });
                notice(quiet, &note);
            }
            Ok(None)
        }
    }
}

/// Loads the run's checkpoint into `st` and returns its step; the log keeps
/// the lines up to it. Refused: a weights-only checkpoint, another seed, or nothing left to train.
fn resume_from(gpu: &Gpu, cfg: &TrainConfig, st: &mut NvsStep, out: &Path) -> Result<u64, JobError> {
    let ckpt_path = out.join(CHECKPOINT_FILE);
    let state = cfg.load_checkpoint(gpu, &ckpt_path, &st.params)?;
    if state.weights_only() {
        return Err(JobError::Usage(format!(
            "{}: holds the weights only (written by `geoaware export`), without the optimizer's state, so the \
             training cannot resume from it; evaluate and use it as it is, or train a new run",
            ckpt_path.display()
        )));
    }
    if state.rng_state != cfg.seed {
        return Err(JobError::Usage(format!(
            "{}: written with seed {}, the config says seed = {}; drop the seed override",
            ckpt_path.display(),
            state.rng_state,
            cfg.seed
        )));
    }
    let start = state.step;
    st.step.step = start;
    if start >= cfg.train.steps {
        return Err(JobError::Usage(format!(
            "{} is at step {start}, train.steps is {}: nothing to do (raise it with --set train.steps=N)",
            out.display(),
            cfg.train.steps
        )));
    }
    truncate_log(&out.join(LOG_FILE), start)?;
    Ok(start)
}

/// The progress bar of a training from `start` to `steps` (hidden when `quiet`).
fn progress_bar(quiet: bool, steps: u64, start: u64) -> indicatif::ProgressBar {
    if quiet {
        return indicatif::ProgressBar::hidden();
    }
    let b = indicatif::ProgressBar::new(steps);
    b.set_style(
        indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} steps  {msg}  [{elapsed_precise}<{eta_precise}]")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    b.set_position(start);
    b
}

/// The error of a non-finite loss at step `s`, naming the checkpoint kept.
fn non_finite(l: &Losses, s: u64, last_good: Option<u64>, ckpt_path: &Path) -> Option<JobError> {
    if l.total.is_finite() && l.pixel.is_finite() && l.perceptual.is_finite() {
        return None;
    }
    let kept = match last_good {
        Some(g) => format!("The last good checkpoint (step {g}) is kept: {}.", ckpt_path.display()),
        None => "No checkpoint was written yet.".to_string(),
    };
    let losses = format!("the loss is {} (pixel {}, perceptual {})", l.total, l.pixel, l.perceptual);
    Some(JobError::NonFinite { step: s, losses, kept })
}

/// Writes the checkpoint of step `s` (the config in its metadata), then the
/// loss curve (a failure there is a warning).
fn save_step(
    gpu: &Gpu,
    cfg: &TrainConfig,
    cfg_text: &str,
    st: &NvsStep,
    s: u64,
    out: &Path,
    log: &mut RunLog,
    bar: &indicatif::ProgressBar,
) -> Result<(), JobError> {
    log.flush()?;
    checkpoint::save_checkpoint(gpu, &out.join(CHECKPOINT_FILE), &st.params, &cfg.train_state(s, cfg_text))?;
    let curve = crate::run::log::read_log(&log.path).and_then(|l| crate::run::log::loss_curve(&l, &out.join(LOSS_PNG)));
    if let Err(e) = curve {
        bar.suspend(|| eprintln!("warning: step {s}: the loss curve was not written ({e}); training goes on"));
    }
    Ok(())
}

/// Runs (or resumes) a training job: checks, data, the planned step, the
/// previews, then one step per batch with its log line, checkpoint and
/// preview as configured.
pub fn train(gpu: &Gpu, opts: &TrainOptions) -> Result<TrainSummary, JobError> {
    let mut cfg = resolve_config(opts)?;
    // "auto" weights become a path (or "") before the config is saved, so a
    // resumed run uses the same perceptual term.
    let auto_note = cfg.loss.resolve_auto();
    let out = &opts.out;
    let _lock = claim_dir(out, DirKind::StageOne)?;
    let ckpt_path = out.join(CHECKPOINT_FILE);
    check_run_dir(opts, &ckpt_path)?;
    let (ds, mut sampler, loader) = open_training_data(&cfg)?;
    let perceptual = load_perceptual(gpu, &cfg, auto_note, opts.quiet)?;
    let mut st = cfg
        .plan_step(gpu, perceptual)
        .map_err(|e| too_large(e, "model.size, batch.size or model.feature_scale", "the training step"))?;
    // The preview network too, before its crops are loaded.
    let pairs = preview_pairs(&ds, cfg.train.preview_samples);
    let preview_eval = if pairs.is_empty() {
        None
    } else {
        Some(
            NvsEval::new(gpu, &cfg.model, &st.params, pairs.len())
                .map_err(|e| too_large(e, "train.preview_samples", "the preview network"))?,
        )
    };
    let start = if opts.resume { resume_from(gpu, &cfg, &mut st, out)? } else { 0 };
    let mut prewarm = prewarm::spawn(gpu, &cfg, pairs.len());
    let previews_dir = out.join("previews");
    std::fs::create_dir_all(&previews_dir).map_err(|e| file_err(&previews_dir, e))?;
    let cfg_text = config::to_toml(&cfg);
    crate::files::write_atomic(&out.join(CONFIG_FILE), cfg_text.as_bytes())
        .map_err(|e| file_err(&out.join(CONFIG_FILE), e))?;
    let previews = match preview_eval {
        None => None,
        Some(eval) => {
            let samples: Vec<Sample> = pairs.iter().flat_map(|(a, b)| [*a, *b]).collect();
            let b = loader.batch(&samples)?;
            let triples: Vec<_> = (0..pairs.len()).map(|k| (2 * k, 2 * k + 1, k)).collect();
            Some(Previews { batch: host_batch(&b, &triples), eval, dir: previews_dir })
        }
    };

    let seed = cfg.seed;
    let mut k = start;
    let prefetch = Prefetch::spawn(
        loader.clone(),
        move || {
            k += 1;
            sampler.reseed(stream_seed(seed, k, 1));
            sampler.next_batch()
        },
        cfg.train.prefetch,
    );
    let mut log = RunLog::open(out.join(LOG_FILE), start)?;
    let bar = progress_bar(opts.quiet, cfg.train.steps, start);
    let ckpt_every = match cfg.train.checkpoint_every {
        0 => cfg.train.steps,
        c => c.div_ceil(cfg.train.log_every) * cfg.train.log_every,
    };
    let mut summary = TrainSummary { first_step: start + 1, last_step: start, log: vec![], seconds_per_step: 0.0 };
    let mut last_good = opts.resume.then_some(start);
    let mut hb = HostBatch::default();
    for s in start + 1..=cfg.train.steps {
        let batch = prefetch.next_batch()?;
        step_batch(&cfg, &batch, s, &mut hb);
        st.upload(gpu, &hb)?;
        st.run(gpu)?;
        let last = s == cfg.train.steps;
        let ckpt_now = last || s % ckpt_every == 0;
        if s % cfg.train.log_every == 0 || last || ckpt_now {
            let l = st.read_losses(gpu)?;
            if prewarm.as_ref().is_some_and(|h| h.is_finished()) {
                let _ = prewarm.take().map(|h| h.join());
            }
            let sps = log.tick(s);
            if let Some(e) = non_finite(&l, s, last_good, &ckpt_path) {
                bar.abandon();
                return Err(e);
            }
            log.write(s, &l, sps, st.read_appearance_activity(gpu)?, st.read_bottleneck_scale(gpu)?)?;
            summary.log.push((s, l));
            bar.set_message(format!("loss {:.4}  {:.2} steps/s", l.total, sps));
        }
        bar.set_position(s);
        // The checkpoint first: a failing picture must never cost training.
        if ckpt_now {
            save_step(gpu, &cfg, &cfg_text, &st, s, out, &mut log, &bar)?;
            last_good = Some(s);
        }
        if let Some(p) = &previews {
            if last || (cfg.train.preview_every > 0 && s % cfg.train.preview_every == 0) {
                p.write(gpu, s, cfg.model.size, &bar);
            }
        }
        summary.last_step = s;
    }
    bar.finish();
    if let Some(h) = prewarm {
        let _ = h.join();
    }
    summary.seconds_per_step = log.seconds_per_step(start, summary.last_step);
    Ok(summary)
}
