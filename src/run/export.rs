//! `geoaware export`: a stage-one run as a small, self-contained model
//! folder to share or commit (`models/NAME`): the run's `config.toml`, a
//! weights-only `checkpoint.safetensors` (no Adam moments: a third of the
//! training checkpoint's size) and the run's result files where they exist.
//! Every command that reads a run reads it (`render`, `latent`, `eval-nvs`,
//! `serve`, `probe`, `train-pose`); `train --resume` refuses it.

use std::path::{Path, PathBuf};

use super::{file_err, load_run, JobError, CHECKPOINT_FILE, CONFIG_FILE};
use crate::files::{DirKind, KIND_FILE};
use crate::gpu::Gpu;
use crate::nn::checkpoint;

/// The run's small result files an export keeps beside the weights, when present.
pub const RESULT_FILES: [&str; 6] =
    ["eval_nvs.json", "eval_nvs.txt", "eval_nvs_train.json", "eval_nvs_train.txt", "probe.json", "probe.txt"];

/// What [`export_run`] wrote.
#[derive(Clone, Debug)]
pub struct Exported {
    /// The model folder.
    pub out: PathBuf,
    /// The stage-one step of the weights.
    pub step: u64,
    /// Bytes of the run's checkpoint and of the exported one.
    pub checkpoint_bytes: u64,
    pub exported_bytes: u64,
    /// The result files copied (names of [`RESULT_FILES`]).
    pub copied: Vec<String>,
}

/// Writes the model folder `out` from the run in `run`: loaded and checked
/// as every reader does (architecture, finite values), then staged in a
/// temporary folder beside `out` and renamed onto it, so `out` is either
/// whole or absent. `out` must not exist yet.
pub fn export_run(gpu: &Gpu, run: &Path, out: &Path) -> Result<Exported, JobError> {
    if crate::files::something_at(out) {
        return Err(JobError::Usage(format!(
            "--out {} already exists; remove it or give another folder (an export never overwrites)",
            out.display()
        )));
    }
    let (cfg, params, step) = load_run(gpu, run)?;
    let ckpt = run.join(CHECKPOINT_FILE);
    // RUN/config.toml, or the copy in the checkpoint when that is missing.
    let (config_text, _) = super::load::run_config_text(run, true)?;
    // The architecture, config and layout of the weights as loaded (the
    // current layout), the step of the run.
    let state = cfg.train_state(step, &config_text);

    let parent = out.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).map_err(|e| file_err(parent, e))?;
    let stage = crate::files::temp_beside(out);
    let result = (|| -> Result<Vec<String>, JobError> {
        std::fs::create_dir(&stage).map_err(|e| file_err(&stage, e))?;
        crate::files::write_atomic(&stage.join(KIND_FILE), format!("{}\n", DirKind::StageOne.tag()).as_bytes())
            .map_err(|e| file_err(&stage.join(KIND_FILE), e))?;
        crate::files::write_atomic(&stage.join(CONFIG_FILE), config_text.as_bytes())
            .map_err(|e| file_err(&stage.join(CONFIG_FILE), e))?;
        checkpoint::save_weights(gpu, &stage.join(CHECKPOINT_FILE), &params, &state)?;
        let mut copied = Vec::new();
        for name in RESULT_FILES {
            let from = run.join(name);
            if crate::files::not_a_file(&from).is_none() {
                let bytes = crate::files::read(&from).map_err(|e| file_err(&from, e))?;
                crate::files::write_atomic(&stage.join(name), &bytes).map_err(|e| file_err(&stage.join(name), e))?;
                copied.push(name.to_string());
            }
        }
        std::fs::rename(&stage, out).map_err(|e| file_err(out, e))?;
        Ok(copied)
    })();
    let copied = match result {
        Ok(c) => c,
        Err(e) => {
            let _ = std::fs::remove_dir_all(&stage);
            return Err(e);
        }
    };
    let size = |p: &Path| std::fs::metadata(p).map(|m| m.len()).unwrap_or(0);
    Ok(Exported {
        out: out.to_path_buf(),
        step,
        checkpoint_bytes: size(&ckpt),
        exported_bytes: size(&out.join(CHECKPOINT_FILE)),
        copied,
    })
}
