//! Opening a run: its config text (or the copy in its checkpoint), its
//! parameters and step, and its dataset.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::{file_err, JobError, TrainConfig, CHECKPOINT_FILE, CONFIG_FILE};
use crate::config;
use crate::data::loader::Dataset;
use crate::gpu::Gpu;
use crate::model::nvs::NvsModel;
use crate::nn::checkpoint;
use crate::nn::{ParamSet, Params};

/// Opens the dataset at `root`, which `key` names (e.g. `data.root`, or
/// `data.root of RUN/config.toml`); `fix` says what to do when it holds no
/// `dataset.json`. The error names the key and the absolute path looked for
/// (a relative root is taken from the current directory).
pub fn open_dataset(root: &Path, key: &str, fix: &str) -> Result<Arc<Dataset>, JobError> {
    let info = root.join("dataset.json");
    if let Some(m) = crate::files::not_a_file(&info) {
        let abs = crate::files::absolute(&info);
        let relative = if root.is_relative() {
            format!(" ('{}' is relative: it was looked for from the current directory)", root.display())
        } else {
            String::new()
        };
        return Err(JobError::Field { field: key.into(), message: format!("{} {m}{relative}; {fix}", abs.display()) });
    }
    Ok(Arc::new(Dataset::open(root)?))
}

/// [`open_dataset`] for the `data.root` of the run in `run` (or `data`, the
/// command's `--data`, when given).
pub fn open_run_dataset(cfg: &TrainConfig, run: &Path, data: Option<&Path>) -> Result<Arc<Dataset>, JobError> {
    match data {
        Some(d) => open_dataset(d, "--data", "give the directory that holds the dataset's dataset.json"),
        None => open_dataset(
            Path::new(&cfg.data.root),
            &format!("data.root of {}", run.join(CONFIG_FILE).display()),
            "pass the dataset with --data DIR (or run from the directory the run was made in)",
        ),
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
pub fn run_config_text(run: &Path, quiet: bool) -> Result<(String, PathBuf), JobError> {
    crate::files::expect_kind(run, crate::files::DirKind::StageOne, "this command")?;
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
                None => Err(JobError::Usage(format!(
                    "{} is missing and {} holds no config (metadata key 'config'); put the run's config.toml back",
                    cfg_path.display(),
                    ckpt.display()
                ))),
            }
        }
        CheckpointAt::Unreadable(m) => {
            Err(JobError::Usage(format!("{} is missing, and {} {m}", cfg_path.display(), ckpt.display())))
        }
        CheckpointAt::Missing => Err(JobError::Usage(format!(
            "{} is not a run directory: it has neither {CONFIG_FILE} nor {CHECKPOINT_FILE} (a directory written by \
             `geoaware train --out`)",
            run.display()
        ))),
    }
}

/// Loads a run's config and checkpoint: (config, parameters, step).
pub fn load_run(gpu: &Gpu, run: &Path) -> Result<(TrainConfig, Params, u64), JobError> {
    load_run_with(gpu, run, false)
}

/// [`load_run`]; `untrained`: the run's architecture with freshly initialised
/// weights (seeded by its config; no checkpoint needed), step 0.
pub fn load_run_with(gpu: &Gpu, run: &Path, untrained: bool) -> Result<(TrainConfig, Params, u64), JobError> {
    let (text, from) = run_config_text(run, false)?;
    let cfg: TrainConfig = config::load_text(&text, &from.display().to_string(), &[])?;
    cfg.validate()?;
    let mut ps = ParamSet::new();
    NvsModel::new(&mut ps, &cfg.model, gpu.limits.max_storage_buffer_binding_size)
        .map_err(crate::model::forward::StepError::from)?;
    let params = Params::allocate(gpu, ps, cfg.seed)?;
    if untrained {
        return Ok((cfg, params, 0));
    }
    let ckpt = run.join(CHECKPOINT_FILE);
    match checkpoint_at(run) {
        CheckpointAt::File => {}
        CheckpointAt::Missing => {
            return Err(JobError::Usage(format!(
                "{} does not exist: the run has not written a checkpoint yet (it stopped before \
                 train.checkpoint_every steps); train it again with `geoaware train`",
                ckpt.display()
            )))
        }
        CheckpointAt::Unreadable(m) => return Err(file_err(&ckpt, m)),
    }
    let state = cfg.load_checkpoint(gpu, &ckpt, &params)?;
    Ok((cfg, params, state.step))
}

/// Writes `to` as a run of `from`'s config whose checkpoint holds freshly
/// initialised weights (step 0; seeded by the config): the "untrained
/// encoder" control of the pose stage. Kept when `to` already holds such a
/// run of the same config.
pub fn write_untrained_run(gpu: &Gpu, from: &Path, to: &Path) -> Result<(), JobError> {
    let text = std::fs::read_to_string(from.join(CONFIG_FILE)).map_err(|e| file_err(&from.join(CONFIG_FILE), e))?;
    let ckpt = to.join(CHECKPOINT_FILE);
    if ckpt.is_file() && std::fs::read_to_string(to.join(CONFIG_FILE)).is_ok_and(|t| t == text) {
        return Ok(());
    }
    std::fs::create_dir_all(to).map_err(|e| file_err(to, e))?;
    crate::files::write_atomic(&to.join(CONFIG_FILE), text.as_bytes())
        .map_err(|e| file_err(&to.join(CONFIG_FILE), e))?;
    let (cfg, params, _) = load_run_with(gpu, to, true)?;
    checkpoint::save_checkpoint(gpu, &ckpt, &params, &cfg.train_state(0, &text))?;
    Ok(())
}
