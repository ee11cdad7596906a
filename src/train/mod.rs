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

pub mod bench;
pub mod prewarm;
pub mod report;
pub mod step;

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::config::{self, ConfigError};
use crate::data::crop::{Aug, CropConfig};
use crate::data::loader::{Batch, DataError, Dataset, Loader, Prefetch};
use crate::data::sampler::{Item, Sample, TripletSampler};
use crate::geom::{m3_at, mat_mul, transpose};
use crate::gpu::{Gpu, GpuError};
use crate::model::nvs::NvsConfig;
use crate::nn::checkpoint::{self, CheckpointError, TrainState};
use crate::rng::Rng;
pub use step::{AppearanceActivity, HostBatch, LossConfig, Losses, NvsEval, NvsStep, PerceptualNet, StepError};

/// Which view each image is decoded into (SPEC section 1, "Batches").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ViewSwap {
    /// Always the other camera of the pair (the paper).
    Always,
    /// A random shuffle within the pair: half the time the image reconstructs
    /// its own view (the authors' code).
    Random,
    /// Never: every image reconstructs its own view (a control, not the
    /// method: the same network as a plain autoencoder, no rotation to learn).
    Never,
}

/// `[data]`
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DataConfig {
    /// The dataset's directory (with dataset.json), e.g. `data/studio`.
    pub root: String,
}

impl Default for DataConfig {
    fn default() -> Self {
        Self { root: "data/studio".into() }
    }
}

/// `[crop]`: the crop settings besides the side, which is `model.size`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CropSection {
    pub margin: f64,
    pub rotate_deg: f64,
    pub scale_jitter: f64,
    pub use_boxes: bool,
    pub cache_mib: usize,
}

impl Default for CropSection {
    fn default() -> Self {
        let c = CropConfig::default();
        Self {
            margin: c.margin,
            rotate_deg: c.rotate_deg,
            scale_jitter: c.scale_jitter,
            use_boxes: c.use_boxes,
            cache_mib: c.cache_mib,
        }
    }
}

impl CropSection {
    pub fn crop_config(&self, size: usize) -> CropConfig {
        CropConfig {
            size,
            margin: self.margin,
            rotate_deg: self.rotate_deg,
            scale_jitter: self.scale_jitter,
            use_boxes: self.use_boxes,
            cache_mib: self.cache_mib,
        }
    }
}

/// `[batch]`
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BatchConfig {
    /// Samples per step, a multiple of 4 (groups of 2 cameras x 2 frames); the paper: 16.
    pub size: usize,
    pub view_swap: ViewSwap,
    /// Take the appearance from the other time step of the group (false: the
    /// image's own appearance; the "no appearance space" ablation sets
    /// `model.appearance` small instead).
    pub appearance_swap: bool,
    /// Colour jitter that only the appearance can explain (a deviation from
    /// the paper; 0 = off): each time step of a group gets per-channel gains
    /// `exp(u)`, u uniform in +-`appearance_jitter`; an input image carries
    /// its own time step's gains and the target the gains of the appearance
    /// source's time step; the background none (it would give the target's
    /// gains away), so the target's colours must come from the appearance
    /// vector.
    pub appearance_jitter: f64,
}

impl Default for BatchConfig {
    fn default() -> Self {
        Self { size: 16, view_swap: ViewSwap::Random, appearance_swap: true, appearance_jitter: 0.0 }
    }
}

/// `[train]`
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainSection {
    /// Total steps of the run (a resumed run continues up to it).
    pub steps: u64,
    /// Adam's learning rate (betas 0.9, 0.999, no weight decay).
    pub lr: f32,
    /// Read the loss, log it and check it is finite every this many steps.
    pub log_every: u64,
    /// Write a preview sheet every this many steps (0: only at the end).
    pub preview_every: u64,
    /// Write the checkpoint every this many steps (0: only at the end);
    /// rounded up to a multiple of `log_every`.
    pub checkpoint_every: u64,
    /// Rows of a preview sheet (held-out samples).
    pub preview_samples: usize,
    /// Batches prepared ahead on a background thread.
    pub prefetch: usize,
    /// On a CPU adapter, compile the step's pipelines on a second device in
    /// a background thread while the first step compiles them too
    /// ([`prewarm`]); no effect on other adapters or on the results.
    pub prewarm: bool,
    /// Learning-rate scales by parameter-name prefix (`appearance = 0.01`:
    /// the appearance head's Adam steps use `lr * 0.01`); empty: one `lr`.
    pub lr_scale: std::collections::BTreeMap<String, f64>,
}

impl TrainSection {
    /// [`TrainSection::lr_scale`] as (prefix, scale), longest prefix first
    /// (so a longer prefix wins over a shorter one it extends).
    pub fn lr_scales(&self) -> Vec<(String, f64)> {
        let mut v: Vec<(String, f64)> = self.lr_scale.iter().map(|(k, s)| (k.clone(), *s)).collect();
        v.sort_by(|a, b| b.0.len().cmp(&a.0.len()).then(a.0.cmp(&b.0)));
        v
    }
}

impl Default for TrainSection {
    fn default() -> Self {
        Self {
            steps: 1000,
            lr: 1e-3,
            log_every: 10,
            preview_every: 500,
            checkpoint_every: 500,
            preview_samples: 4,
            prefetch: 4,
            prewarm: true,
            lr_scale: Default::default(),
        }
    }
}

/// `[model]` keys newer than the first checkpoints, left out of
/// [`TrainConfig::architecture`] at their default.
pub const ARCHITECTURE_KEYS_SINCE: [&str; 1] = ["appearance_relu"];

/// The stage-one config of the demo and the sweep's default (the text of
/// `configs/demo.toml`, built into the binary).
pub const DEMO_NVS_CONFIG: &str = include_str!("../../configs/demo.toml");

/// Most rows of a preview sheet (`train.preview_samples`).
pub const MAX_PREVIEW_SAMPLES: usize = 64;

/// A training job's config (`configs/*.toml`; unknown keys are errors).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Seeds the weights, the batches, the swaps and dropout.
    pub seed: u64,
    pub data: DataConfig,
    pub crop: CropSection,
    pub model: NvsConfig,
    pub loss: LossConfig,
    pub batch: BatchConfig,
    pub train: TrainSection,
}

impl TrainConfig {
    /// The training step of this config (see [`NvsStep::new`]).
    pub fn plan_step(&self, gpu: &Gpu, perceptual: Option<PerceptualNet>) -> Result<NvsStep, StepError> {
        let t = &self.train;
        NvsStep::new(gpu, &self.model, &self.loss, perceptual, self.batch.size, t.lr, &t.lr_scales(), self.seed)
    }

    /// Checks the fields the types do not; the error names the field and a fix.
    pub fn validate(&self) -> Result<(), TrainError> {
        let bad = |field: &str, message: String| Err(TrainError::Field { field: field.into(), message });
        self.model
            .validate()
            .map_err(|e| TrainError::Field { field: format!("model.{}", e.field), message: e.message })?;
        if self.batch.size == 0 || !self.batch.size.is_multiple_of(4) {
            return bad(
                "batch.size",
                format!("{} is not a positive multiple of 4 (2 cameras x 2 frames)", self.batch.size),
            );
        }
        if self.train.steps == 0 {
            return bad("train.steps", "must be at least 1".into());
        }
        if self.train.log_every == 0 {
            return bad("train.log_every", "must be at least 1".into());
        }
        for (prefix, scale) in &self.train.lr_scale {
            if !(scale.is_finite() && *scale >= 0.0) {
                return bad(
                    &format!("train.lr_scale.{prefix}"),
                    format!("{scale} is not a finite number >= 0 (1 keeps train.lr, 0 freezes the parameters)"),
                );
            }
            if prefix.is_empty() {
                return bad("train.lr_scale", "has an empty prefix; name a parameter prefix, e.g. appearance".into());
            }
        }
        if !(self.train.lr > 0.0 && self.train.lr.is_finite()) {
            return bad("train.lr", format!("{} is not a positive number (the paper uses 1e-3)", self.train.lr));
        }
        if !(1..=MAX_PREVIEW_SAMPLES).contains(&self.train.preview_samples) {
            return bad(
                "train.preview_samples",
                format!(
                    "{} is not in 1..={MAX_PREVIEW_SAMPLES} (one row of the preview sheet per sample)",
                    self.train.preview_samples
                ),
            );
        }
        if !(0.0..=1.0).contains(&self.batch.appearance_jitter) {
            return bad(
                "batch.appearance_jitter",
                format!(
                    "{} is not in [0, 1] (gains exp(u), |u| <= appearance_jitter; 0 turns it off)",
                    self.batch.appearance_jitter
                ),
            );
        }
        if let Err((field, message)) = self.crop.crop_config(self.model.size).check() {
            let field = if field == "size" { "model.size".to_string() } else { format!("crop.{field}") };
            return bad(&field, message);
        }
        if !self.loss.perceptual_weight.is_finite() || self.loss.perceptual_weight < 0.0 {
            return bad("loss.perceptual_weight", "must be a finite number >= 0 (the paper uses 2)".into());
        }
        if let Err(m) = crate::model::mobilenet::check_taps(&self.loss.mobilenet_taps) {
            return bad("loss.mobilenet_taps", m);
        }
        if self.data.root.is_empty() {
            return bad("data.root", "is empty: set it to a dataset directory (e.g. data/studio)".into());
        }
        Ok(())
    }

    /// The string a checkpoint must match to be loaded into this model: the
    /// `[model]` table as JSON. Keys added since checkpoints were first
    /// written ([`ARCHITECTURE_KEYS_SINCE`]) are left out at their default,
    /// so a checkpoint made before them still loads into the same network.
    pub fn architecture(&self) -> String {
        let mut text = serde_json::to_string(&self.model).unwrap_or_default();
        let (mine, defaults) = (serde_json::to_value(&self.model), serde_json::to_value(NvsConfig::default()));
        if let (Ok(m), Ok(d)) = (mine, defaults) {
            for key in ARCHITECTURE_KEYS_SINCE {
                if let (Some(v), true) = (m.get(key), m.get(key) == d.get(key)) {
                    let field = format!("\"{key}\":{v}");
                    text = text.replace(&format!("{field},"), "").replace(&format!(",{field}"), "");
                }
            }
        }
        format!("nvs {text}")
    }

    /// Loads a checkpoint of this architecture into `params`; a checkpoint of
    /// the decoder layout before 2026-12-17 (with `fusion.bn.*`) gets the way
    /// out named.
    pub fn load_checkpoint(
        &self,
        gpu: &Gpu,
        path: &Path,
        params: &crate::nn::Params,
    ) -> Result<TrainState, TrainError> {
        checkpoint::load_checkpoint(gpu, path, params, &self.architecture()).map_err(|e| match e {
            CheckpointError::Mismatch { path, message } if message.contains("fusion.bn.") => {
                let message = format!(
                    "{message}\n  this run was trained before 2026-12-17, when the last decoder block changed to \
                     the authors' layout (docs/training.md); train it again"
                );
                TrainError::Checkpoint(CheckpointError::Mismatch { path, message })
            }
            e => TrainError::Checkpoint(e),
        })
    }
}

/// Errors of the training job and of `eval-nvs`.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("config field '{field}': {message}")]
    Field { field: String, message: String },
    /// (Not a `source`: the text already holds the loader's message, and the
    /// CLI prints the chain of sources.)
    #[error("data.root: {0}")]
    Data(DataError),
    #[error(transparent)]
    Gpu(#[from] GpuError),
    #[error(transparent)]
    Step(#[from] StepError),
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error(transparent)]
    Plot(#[from] crate::plot::PlotError),
    #[error("{path}: {message}")]
    File { path: String, message: String },
    #[error("{0}")]
    Usage(String),
    /// `losses` describes the non-finite loss (and its terms), `kept` what was kept.
    #[error("step {step}: {losses}; training stopped. {kept} Try a lower train.lr.")]
    NonFinite { step: u64, losses: String, kept: String },
}

impl From<DataError> for TrainError {
    fn from(e: DataError) -> Self {
        TrainError::Data(e)
    }
}

/// A [`TrainError::File`] naming `path`.
pub(crate) fn file_err(path: &Path, e: impl std::fmt::Display) -> TrainError {
    TrainError::File { path: path.display().to_string(), message: crate::files::message_about(path, e) }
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

pub const CONFIG_FILE: &str = "config.toml";
pub const CHECKPOINT_FILE: &str = "checkpoint.safetensors";
pub const LOG_FILE: &str = "log.jsonl";
pub const LOSS_PNG: &str = "loss.png";

/// Mixes a seed with a step and a stream number (SplitMix-style).
pub fn stream_seed(seed: u64, step: u64, stream: u64) -> u64 {
    let mut r = Rng::new(seed ^ step.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ stream.wrapping_mul(0xD1B5_4A32_D192_ED03));
    r.next_u64()
}

/// Loads the resolved config of a job: `--config` (or the run's saved config
/// with `resume`) plus the overrides, validated.
pub fn resolve_config(opts: &TrainOptions) -> Result<TrainConfig, TrainError> {
    let saved = opts.out.join(CONFIG_FILE);
    let cfg: TrainConfig = if opts.resume {
        if opts.config.is_some() {
            return Err(TrainError::Usage(format!(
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

/// Opens the dataset at `root`, which `key` names (e.g. `data.root`, or
/// `data.root of RUN/config.toml`); `fix` says what to do when it holds no
/// `dataset.json`. The error names the key and the absolute path looked for
/// (a relative root is taken from the current directory).
pub fn open_dataset(root: &Path, key: &str, fix: &str) -> Result<Arc<Dataset>, TrainError> {
    let info = root.join("dataset.json");
    if let Some(m) = crate::files::not_a_file(&info) {
        let abs = crate::files::absolute(&info);
        let relative = if root.is_relative() {
            format!(" ('{}' is relative: it was looked for from the current directory)", root.display())
        } else {
            String::new()
        };
        return Err(TrainError::Field {
            field: key.into(),
            message: format!("{} {m}{relative}; {fix}", abs.display()),
        });
    }
    Ok(Arc::new(Dataset::open(root)?))
}

/// [`open_dataset`] for the `data.root` of the run in `run` (or `data`, the
/// command's `--data`, when given).
pub fn open_run_dataset(cfg: &TrainConfig, run: &Path, data: Option<&Path>) -> Result<Arc<Dataset>, TrainError> {
    match data {
        Some(d) => open_dataset(d, "--data", "give the directory that holds the dataset's dataset.json"),
        None => open_dataset(
            Path::new(&cfg.data.root),
            &format!("data.root of {}", run.join(CONFIG_FILE).display()),
            "pass the dataset with --data DIR (or run from the directory the run was made in)",
        ),
    }
}

/// A network that does not fit the adapter (a tensor over its limits, or an
/// allocation it refused) as an error naming the config keys to lower.
fn too_large(e: StepError, keys: &str, what: &str) -> TrainError {
    if matches!(e, StepError::Gpu(GpuError::TooLarge { .. } | GpuError::Allocation { .. })) {
        TrainError::Field {
            field: keys.into(),
            message: format!("{what} does not fit this adapter: {e}; lower {keys}"),
        }
    } else {
        e.into()
    }
}

/// The state of a run's checkpoint file.
pub enum CheckpointAt {
    /// A readable regular file (or a link to one).
    File,
    /// Nothing there: the run has no checkpoint yet.
    Missing,
    /// Something unreadable (a directory, a FIFO, a dangling link or a link
    /// loop): the message says what.
    Unreadable(String),
}

/// What is at `RUN/checkpoint.safetensors`.
pub fn checkpoint_at(run: &Path) -> CheckpointAt {
    let p = run.join(CHECKPOINT_FILE);
    match crate::files::not_a_file(&p) {
        None => CheckpointAt::File,
        Some(_) if !crate::files::something_at(&p) => CheckpointAt::Missing,
        Some(m) => CheckpointAt::Unreadable(m),
    }
}

/// The text of a run's config and the file it came from: `RUN/config.toml`,
/// or, when that is missing, the copy every checkpoint keeps in its metadata
/// (key `config`), said on stderr unless `quiet`. The error says which files
/// were looked for.
pub fn run_config_text(run: &Path, quiet: bool) -> Result<(String, PathBuf), TrainError> {
    let cfg_path = run.join(CONFIG_FILE);
    if crate::files::something_at(&cfg_path) {
        let text = crate::files::read_to_string(&cfg_path).map_err(|e| file_err(&cfg_path, e))?;
        return Ok((text, cfg_path));
    }
    let ckpt = run.join(CHECKPOINT_FILE);
    match checkpoint_at(run) {
        CheckpointAt::File => {
            let header = checkpoint::safetensors::read_header(&ckpt)?;
            match header.get("config") {
                Some(text) => {
                    if !quiet {
                        eprintln!(
                            "note: {} is missing; using the config stored in {}",
                            cfg_path.display(),
                            ckpt.display()
                        );
                    }
                    Ok((text.clone(), ckpt))
                }
                None => Err(TrainError::Usage(format!(
                    "{} is missing and {} holds no config (metadata key 'config'); put the run's config.toml back",
                    cfg_path.display(),
                    ckpt.display()
                ))),
            }
        }
        CheckpointAt::Unreadable(m) => {
            Err(TrainError::Usage(format!("{} is missing, and {} {m}", cfg_path.display(), ckpt.display())))
        }
        CheckpointAt::Missing => Err(TrainError::Usage(format!(
            "{} is not a run directory: it has neither {CONFIG_FILE} nor {CHECKPOINT_FILE} (a directory written by \
             `geoaware train --out`)",
            run.display()
        ))),
    }
}

/// The host batch of (input, target, appearance) triples: sample k of the
/// result encodes `b`'s image `input`, is decoded into the view of `b`'s
/// image `target` (its image, background and `R_ij = R_j R_i^T`) and takes
/// the appearance of sample `appearance` OF THE RESULT (an index < triples.len()).
pub fn host_batch(b: &Batch, triples: &[(usize, usize, usize)]) -> HostBatch {
    let mut h = HostBatch::default();
    host_batch_into(b, triples, &mut h);
    h
}

/// [`host_batch`] into `h`, reusing its allocations (the training loop keeps
/// one, so a step allocates nothing for it).
pub fn host_batch_into(b: &Batch, triples: &[(usize, usize, usize)], h: &mut HostBatch) {
    let n = 3 * b.size * b.size;
    h.images.clear();
    h.targets.clear();
    h.backgrounds.clear();
    h.rotations.clear();
    h.perm.clear();
    for &(i, j, a) in triples {
        h.images.extend_from_slice(&b.images[i * n..(i + 1) * n]);
        h.targets.extend_from_slice(&b.images[j * n..(j + 1) * n]);
        h.backgrounds.extend_from_slice(&b.backgrounds[j * n..(j + 1) * n]);
        let r = mat_mul(&m3_at(&b.rotations, j), &transpose(&m3_at(&b.rotations, i)));
        h.rotations.extend(r.iter().flatten().map(|&v| v as f32));
        h.perm.push(a as u32);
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
fn truncate_log(path: &Path, step: u64) -> Result<(), TrainError> {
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

/// Reads (step, total loss) pairs of a run's log.
pub fn read_log(path: &Path) -> Result<Vec<(u64, f64)>, TrainError> {
    let text = std::fs::read_to_string(path).map_err(|e| file_err(path, e))?;
    Ok(text
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter_map(|v| Some((v.get("step")?.as_u64()?, v.get("loss")?.as_f64()?)))
        .collect())
}

/// Runs (or resumes) a training job.
pub fn train(gpu: &Gpu, opts: &TrainOptions) -> Result<TrainSummary, TrainError> {
    let mut cfg = resolve_config(opts)?;
    // "auto" weights become a path (or "") before the config is saved, so a
    // resumed run uses the same perceptual term.
    let auto_note = cfg.loss.resolve_auto();
    let out = &opts.out;
    let ckpt_path = out.join(CHECKPOINT_FILE);
    if !opts.resume && crate::files::something_at(&ckpt_path) {
        return Err(TrainError::Usage(format!(
            "{} already holds a run ({}); continue it with --resume or choose another --out",
            out.display(),
            ckpt_path.display()
        )));
    }
    if opts.resume {
        match checkpoint_at(out) {
            CheckpointAt::File => {}
            CheckpointAt::Missing => {
                return Err(TrainError::Usage(format!(
                    "--resume: {} does not exist: the run stopped before its first checkpoint \
                     (train.checkpoint_every); start it again without --resume",
                    ckpt_path.display()
                )))
            }
            CheckpointAt::Unreadable(m) => return Err(file_err(&ckpt_path, format!("{m}; --resume needs it"))),
        }
    }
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
            .map_err(|m| TrainError::Field {
                field: "data.root / batch.size".into(),
                message: format!("{}: {m}", root.display()),
            })?;
    let loader = Arc::new(Loader::new(ds.clone(), cfg.crop.crop_config(cfg.model.size))?);

    let perceptual = match cfg.loss.perceptual_file() {
        Some(p) => Some(PerceptualNet::load(gpu, &p, &cfg.loss)?),
        None => {
            if cfg.loss.perceptual_weight != 0.0 {
                let note = auto_note.unwrap_or_else(|| {
                    "note: no perceptual weights configured (loss.perceptual_weights = \"\"), so training uses the \
                     pixel loss alone; see docs/training.md, \"Perceptual network\""
                        .into()
                });
                notice(opts.quiet, &note);
            }
            None
        }
    };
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
    let mut start = 0;
    if opts.resume {
        let state = cfg.load_checkpoint(gpu, &ckpt_path, &st.params)?;
        if state.rng_state != cfg.seed {
            return Err(TrainError::Usage(format!(
                "{}: written with seed {}, the config says seed = {}; drop the seed override",
                ckpt_path.display(),
                state.rng_state,
                cfg.seed
            )));
        }
        start = state.step;
        st.step.step = start;
        if start >= cfg.train.steps {
            return Err(TrainError::Usage(format!(
                "{} is at step {start}, train.steps is {}: nothing to do (raise it with --set train.steps=N)",
                out.display(),
                cfg.train.steps
            )));
        }
        truncate_log(&out.join(LOG_FILE), start)?;
    }
    let mut prewarm = prewarm::spawn(gpu, &cfg, pairs.len());
    let previews = out.join("previews");
    std::fs::create_dir_all(&previews).map_err(|e| file_err(&previews, e))?;
    let cfg_text = config::to_toml(&cfg);
    crate::files::write_atomic(&out.join(CONFIG_FILE), cfg_text.as_bytes())
        .map_err(|e| file_err(&out.join(CONFIG_FILE), e))?;

    // Preview samples and their eval-mode forward.
    let preview = match preview_eval {
        None => None,
        Some(eval) => {
            let samples: Vec<Sample> = pairs.iter().flat_map(|(a, b)| [*a, *b]).collect();
            let b = loader.batch(&samples)?;
            let triples: Vec<_> = (0..pairs.len()).map(|k| (2 * k, 2 * k + 1, k)).collect();
            Some((host_batch(&b, &triples), eval))
        }
    };

    let seed = cfg.seed;
    let mut sampler = sampler;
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
    let log_path = out.join(LOG_FILE);
    let mut log_file =
        std::fs::OpenOptions::new().create(true).append(true).open(&log_path).map_err(|e| file_err(&log_path, e))?;
    let bar = if opts.quiet {
        indicatif::ProgressBar::hidden()
    } else {
        let b = indicatif::ProgressBar::new(cfg.train.steps);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:30} {pos}/{len} steps  {msg}  [{elapsed_precise}<{eta_precise}]",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b.set_position(start);
        b
    };
    let ckpt_every = match cfg.train.checkpoint_every {
        0 => cfg.train.steps,
        c => c.div_ceil(cfg.train.log_every) * cfg.train.log_every,
    };
    let mut summary = TrainSummary { first_step: start + 1, last_step: start, log: vec![], seconds_per_step: 0.0 };
    let t0 = Instant::now();
    let (mut t_last, mut s_last) = (Instant::now(), start);
    let mut timed: Option<(Instant, u64)> = None;
    let mut last_good = opts.resume.then_some(start);
    let mut hb = HostBatch::default();
    for s in start + 1..=cfg.train.steps {
        let batch = prefetch.next_batch()?;
        let mut rng = Rng::new(stream_seed(seed, s, 2));
        let triples = triplet_triples(batch.n, cfg.batch.view_swap, cfg.batch.appearance_swap, &mut rng);
        host_batch_into(&batch, &triples, &mut hb);
        if cfg.batch.appearance_jitter > 0.0 {
            let gains = jitter_gains(batch.n, cfg.batch.appearance_jitter, &mut Rng::new(stream_seed(seed, s, 3)));
            apply_jitter(&mut hb, &triples, &gains, cfg.model.size);
        }
        st.upload(gpu, &hb)?;
        st.run(gpu)?;
        let last = s == cfg.train.steps;
        let ckpt_now = last || s % ckpt_every == 0;
        if s % cfg.train.log_every == 0 || last || ckpt_now {
            let l = st.read_losses(gpu)?;
            if prewarm.as_ref().is_some_and(|h| h.is_finished()) {
                let _ = prewarm.take().map(|h| h.join());
            }
            let now = Instant::now();
            let sps = (s - s_last) as f64 / now.duration_since(t_last).as_secs_f64().max(1e-9);
            (t_last, s_last) = (now, s);
            if timed.is_none() {
                timed = Some((now, s));
            }
            if !(l.total.is_finite() && l.pixel.is_finite() && l.perceptual.is_finite()) {
                bar.abandon();
                let kept = match last_good {
                    Some(g) => format!("The last good checkpoint (step {g}) is kept: {}.", ckpt_path.display()),
                    None => "No checkpoint was written yet.".to_string(),
                };
                let losses = format!("the loss is {} (pixel {}, perceptual {})", l.total, l.pixel, l.perceptual);
                return Err(TrainError::NonFinite { step: s, losses, kept });
            }
            let mut line = serde_json::json!({
                "step": s, "loss": l.total, "pixel": l.pixel, "perceptual": l.perceptual,
                "steps_per_s": sps, "elapsed_s": t0.elapsed().as_secs_f64(),
            });
            if let Some(a) = st.read_appearance_activity(gpu)? {
                line["appearance_active"] = a.active.into();
                line["appearance_alive"] = a.alive.into();
            }
            writeln!(log_file, "{line}").map_err(|e| file_err(&log_path, e))?;
            summary.log.push((s, l));
            bar.set_message(format!("loss {:.4}  {:.2} steps/s", l.total, sps));
        }
        bar.set_position(s);
        // The checkpoint first: a failing picture must never cost training.
        if ckpt_now {
            log_file.flush().map_err(|e| file_err(&log_path, e))?;
            let state =
                TrainState { step: s, rng_state: seed, architecture: cfg.architecture(), extra: Default::default() };
            let mut state = state;
            state.extra.insert("config".into(), cfg_text.clone());
            checkpoint::save_checkpoint(gpu, &ckpt_path, &st.params, &state)?;
            last_good = Some(s);
            let curve = read_log(&log_path).and_then(|log| Ok(report::loss_curve(&log, &out.join(LOSS_PNG))?));
            if let Err(e) = curve {
                bar.suspend(|| eprintln!("warning: step {s}: the loss curve was not written ({e}); training goes on"));
            }
        }
        if let Some((hb, eval)) = &preview {
            if last || (cfg.train.preview_every > 0 && s % cfg.train.preview_every == 0) {
                let path = previews.join(format!("step_{s:07}.png"));
                let written = eval.run(gpu, hb).map_err(TrainError::from).and_then(|y| {
                    report::preview_sheet(hb, &y, cfg.model.size, &path)?;
                    Ok(())
                });
                if let Err(e) = written {
                    bar.suspend(|| {
                        eprintln!(
                            "warning: step {s}: the preview {} was not written ({e}); training goes on",
                            path.display()
                        )
                    });
                }
            }
        }
        summary.last_step = s;
    }
    bar.finish();
    if let Some(h) = prewarm {
        let _ = h.join();
    }
    if let Some((t, s0)) = timed {
        let n = summary.last_step.saturating_sub(s0);
        summary.seconds_per_step = if n > 0 {
            t_last.duration_since(t).as_secs_f64() / n as f64
        } else {
            t0.elapsed().as_secs_f64() / (summary.last_step - start).max(1) as f64
        };
    }
    Ok(summary)
}
