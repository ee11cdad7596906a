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

pub mod prewarm;
pub mod report;
pub mod step;
pub mod step_bench;

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use crate::config::{self};
use crate::data::crop::Aug;
use crate::data::loader::{Batch, Dataset, Loader, Prefetch};
use crate::data::sampler::{Item, Sample, TripletSampler};
use crate::gpu::{Gpu, GpuError};
use crate::model::forward::{HostBatch, NvsEval, StepError};
use crate::nn::checkpoint;
use crate::rng::{stream_seed, Rng};
use crate::run::batch::{host_batch, host_batch_into};
use crate::run::config::ViewSwap;
use crate::run::load::{checkpoint_at, open_dataset, run_config_text, CheckpointAt};
use crate::run::{file_err, JobError, TrainConfig, CHECKPOINT_FILE, CONFIG_FILE, LOG_FILE, LOSS_PNG};
pub use step::{AppearanceActivity, Losses, NvsStep, PerceptualNet};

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

/// The (input, target, appearance) triples of a triplet batch (groups of 4:
/// two cameras at t, two at t'): targets per `view_swap`, the appearance from
/// a random camera of the other time step when `appearance_swap`.
pub fn triplet_triples(
    n: usize,
    view_swap: ViewSwap,
    appearance_swap: bool,
    rng: &mut Rng,
) -> Vec<(usize, usize, usize)> {
    let mut out = Vec::with_capacity(n);
    for g in 0..n / 4 {
        for pair in 0..2 {
            let base = 4 * g + 2 * pair;
            let swap = match view_swap {
                ViewSwap::Always => true,
                ViewSwap::Random => rng.uniform() < 0.5,
                ViewSwap::Never => false,
            };
            for k in 0..2 {
                let i = base + k;
                let j = if swap { base + 1 - k } else { i };
                let a = if appearance_swap { 4 * g + 2 * (1 - pair) + rng.below(2) } else { i };
                out.push((i, j, a));
            }
        }
    }
    out
}

/// Per-channel colour gains of each time step of a batch of `n` samples
/// (`[n / 2][3]`: samples `2p` and `2p + 1` share time step `p`), `exp(u)`,
/// u uniform in +-`jitter` (see [`BatchConfig::appearance_jitter`]).
pub fn jitter_gains(n: usize, jitter: f64, rng: &mut Rng) -> Vec<[f32; 3]> {
    (0..n / 2).map(|_| [0; 3].map(|_| ((2.0 * rng.uniform() - 1.0) * jitter).exp() as f32)).collect()
}

/// Applies the appearance colour jitter to a host batch made by
/// [`host_batch_into`] from `triples`: input `k` (batch image `triples[k].0`)
/// gets its time step's gains, target `k` the gains of the time step of its
/// appearance source's image. The background stays as captured: a jittered
/// background would hand the decoder the target's gains without the
/// appearance vector. Gains act on RGB in [0, 1] (clamped), the tensors
/// staying ImageNet-normalised.
pub fn apply_jitter(h: &mut HostBatch, triples: &[(usize, usize, usize)], gains: &[[f32; 3]], size: usize) {
    let plane = size * size;
    let scale = |x: &mut [f32], g: [f32; 3]| {
        for (c, ch) in x.chunks_exact_mut(plane).enumerate() {
            let (m, sd) = (crate::data::crop::MEAN[c], crate::data::crop::STD[c]);
            for v in ch {
                *v = (((*v * sd + m) * g[c]).clamp(0.0, 1.0) - m) / sd;
            }
        }
    };
    let n = 3 * plane;
    for (k, &(i, _, a)) in triples.iter().enumerate() {
        let own = gains[i / 2];
        let source = gains[triples[a].0 / 2];
        scale(&mut h.images[k * n..(k + 1) * n], own);
        scale(&mut h.targets[k * n..(k + 1) * n], source);
    }
}

/// Fixed preview samples: `rows` (input, target) camera pairs of held-out
/// sequences (training sequences when there are none), spread over the frames.
pub fn preview_pairs(ds: &Dataset, rows: usize) -> Vec<(Sample, Sample)> {
    let mut seqs = ds.split_sequences("test");
    if seqs.is_empty() {
        seqs = ds.split_sequences("train");
    }
    let mut out = Vec::new();
    for r in 0..rows {
        let Some(&seq) = seqs.get(r % seqs.len().max(1)) else { break };
        let s = &ds.sequences[seq];
        if s.cameras.len() < 2 {
            continue;
        }
        let frame = (s.frames * (2 * r + 1) / (2 * rows)).min(s.frames - 1);
        let cam = r % s.cameras.len();
        let other = (cam + 1 + r / s.cameras.len()) % s.cameras.len();
        let other = if other == cam { (cam + 1) % s.cameras.len() } else { other };
        let mk = |cam| Sample { item: Item { seq, cam, frame }, aug: Aug::NONE };
        out.push((mk(cam), mk(other)));
    }
    out
}

fn notice(quiet: bool, msg: &str) {
    if !quiet {
        eprintln!("{msg}");
    }
}

/// Keeps the log lines of steps <= `step` (a resumed run rewrites what follows).
fn truncate_log(path: &Path, step: u64) -> Result<(), JobError> {
    let Ok(text) = std::fs::read_to_string(path) else { return Ok(()) };
    let kept: String = text
        .lines()
        .filter(|l| {
            serde_json::from_str::<serde_json::Value>(l)
                .ok()
                .and_then(|v| v.get("step").and_then(|s| s.as_u64()))
                .is_some_and(|s| s <= step)
        })
        .map(|l| format!("{l}\n"))
        .collect();
    crate::files::write_atomic(path, kept.as_bytes()).map_err(|e| file_err(path, e))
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
/// the lines up to it. Refused: another seed, or nothing left to train.
fn resume_from(gpu: &Gpu, cfg: &TrainConfig, st: &mut NvsStep, out: &Path) -> Result<u64, JobError> {
    let ckpt_path = out.join(CHECKPOINT_FILE);
    let state = cfg.load_checkpoint(gpu, &ckpt_path, &st.params)?;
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

/// The preview sheets: fixed held-out samples, their eval-mode forward and
/// the folder the sheets go to.
struct Previews {
    batch: HostBatch,
    eval: NvsEval,
    dir: PathBuf,
}

impl Previews {
    /// Writes the sheet of step `s`; a failure is a warning, never the end
    /// of the training.
    fn write(&self, gpu: &Gpu, s: u64, size: usize, bar: &indicatif::ProgressBar) {
        let path = self.dir.join(format!("step_{s:07}.png"));
        let written = self.eval.run(gpu, &self.batch).map_err(JobError::from).and_then(|y| {
            report::preview_sheet(&self.batch, &y, size, &path)?;
            Ok(())
        });
        if let Err(e) = written {
            bar.suspend(|| {
                eprintln!("warning: step {s}: the preview {} was not written ({e}); training goes on", path.display())
            });
        }
    }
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

/// `log.jsonl` as the training appends to it, with the clocks of its
/// `steps_per_s` and `elapsed_s` and of the summary's seconds per step.
struct RunLog {
    path: PathBuf,
    file: std::fs::File,
    t0: Instant,
    t_last: Instant,
    s_last: u64,
    /// The first logged step and its time (the summary's timing starts there).
    timed: Option<(Instant, u64)>,
}

impl RunLog {
    fn open(path: PathBuf, start: u64) -> Result<Self, JobError> {
        let file = std::fs::OpenOptions::new().create(true).append(true).open(&path).map_err(|e| file_err(&path, e))?;
        let now = Instant::now();
        Ok(Self { path, file, t0: now, t_last: now, s_last: start, timed: None })
    }

    /// Steps per second since the last call (the first call's interval
    /// includes compiling the kernels).
    fn tick(&mut self, s: u64) -> f64 {
        let now = Instant::now();
        let sps = (s - self.s_last) as f64 / now.duration_since(self.t_last).as_secs_f64().max(1e-9);
        (self.t_last, self.s_last) = (now, s);
        if self.timed.is_none() {
            self.timed = Some((now, s));
        }
        sps
    }

    /// Appends the line of step `s`.
    fn write(&mut self, s: u64, l: &Losses, sps: f64, appearance: Option<AppearanceActivity>) -> Result<(), JobError> {
        let mut line = serde_json::json!({
            "step": s, "loss": l.total, "pixel": l.pixel, "perceptual": l.perceptual,
            "steps_per_s": sps, "elapsed_s": self.t0.elapsed().as_secs_f64(),
        });
        if let Some(a) = appearance {
            line["appearance_active"] = a.active.into();
            line["appearance_alive"] = a.alive.into();
        }
        writeln!(self.file, "{line}").map_err(|e| file_err(&self.path, e))
    }

    fn flush(&mut self) -> Result<(), JobError> {
        self.file.flush().map_err(|e| file_err(&self.path, e))
    }

    /// Mean seconds per step from the first logged step to `last` (from the
    /// start when only one step was logged).
    fn seconds_per_step(&self, start: u64, last: u64) -> f64 {
        let Some((t, s0)) = self.timed else { return 0.0 };
        let n = last.saturating_sub(s0);
        if n > 0 {
            self.t_last.duration_since(t).as_secs_f64() / n as f64
        } else {
            self.t0.elapsed().as_secs_f64() / (last - start).max(1) as f64
        }
    }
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

/// The host batch of step `s` from the loader's `batch`: the triples of the
/// view and appearance swaps, then the colour jitter (both seeded by step).
fn step_batch(cfg: &TrainConfig, batch: &Batch, s: u64, hb: &mut HostBatch) {
    let mut rng = Rng::new(stream_seed(cfg.seed, s, 2));
    let triples = triplet_triples(batch.n, cfg.batch.view_swap, cfg.batch.appearance_swap, &mut rng);
    host_batch_into(batch, &triples, hb);
    if cfg.batch.appearance_jitter > 0.0 {
        let gains = jitter_gains(batch.n, cfg.batch.appearance_jitter, &mut Rng::new(stream_seed(cfg.seed, s, 3)));
        apply_jitter(hb, &triples, &gains, cfg.model.size);
    }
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
            log.write(s, &l, sps, st.read_appearance_activity(gpu)?)?;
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
