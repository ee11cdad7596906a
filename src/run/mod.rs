//! A stage-one run on disk, below the jobs that read or write one (train,
//! eval, views, pose, demo, sweep): its config ([`config`]), loading it
//! with its checkpoint and dataset ([`load`]), the host batch built from
//! dataset crops ([`batch`]), crops given by the user ([`crops`]), a run as
//! a model folder to share ([`export`]), and the error type the jobs share
//! ([`JobError`]).

pub mod batch;
pub mod config;
pub mod crops;
pub mod export;
pub mod load;
pub mod log;

use std::path::Path;

use crate::config::ConfigError;
use crate::data::loader::DataError;
use crate::gpu::GpuError;
use crate::model::forward::StepError;
use crate::nn::checkpoint::CheckpointError;

pub use config::TrainConfig;
pub use crops::{Crop, LoadedRun};
pub use load::{load_run, load_run_with, open_dataset, open_run_dataset};

/// Errors of the training job and of `eval-nvs`.
#[derive(Debug, thiserror::Error)]
pub enum JobError {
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

impl From<DataError> for JobError {
    fn from(e: DataError) -> Self {
        JobError::Data(e)
    }
}

impl From<crate::files::FileError> for JobError {
    fn from(e: crate::files::FileError) -> Self {
        JobError::File { path: e.path, message: e.message }
    }
}

/// A [`JobError::File`] naming `path`.
pub fn file_err(path: &Path, e: impl std::fmt::Display) -> JobError {
    JobError::File { path: path.display().to_string(), message: crate::files::message_about(path, e) }
}

pub const CONFIG_FILE: &str = "config.toml";

pub const CHECKPOINT_FILE: &str = "checkpoint.safetensors";

pub const LOG_FILE: &str = "log.jsonl";

pub const LOSS_PNG: &str = "loss.png";
