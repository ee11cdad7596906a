//! `log.jsonl` as a training writes it: one JSON line per logged step, with
//! the clocks of its rates; a resumed run first drops the lines after its
//! checkpoint.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use super::{AppearanceActivity, BottleneckScale, Losses};
use crate::run::{file_err, JobError};

/// Keeps the log lines of steps <= `step` (a resumed run rewrites what follows).
pub(crate) fn truncate_log(path: &Path, step: u64) -> Result<(), JobError> {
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

/// `log.jsonl` as the training appends to it, with the clocks of its
/// `steps_per_s` and `elapsed_s` and of the summary's seconds per step.
pub(crate) struct RunLog {
    pub(crate) path: PathBuf,
    file: std::fs::File,
    t0: Instant,
    t_last: Instant,
    s_last: u64,
    /// The first logged step and its time (the summary's timing starts there).
    timed: Option<(Instant, u64)>,
}

impl RunLog {
    pub(crate) fn open(path: PathBuf, start: u64) -> Result<Self, JobError> {
        let file = std::fs::OpenOptions::new().create(true).append(true).open(&path).map_err(|e| file_err(&path, e))?;
        let now = Instant::now();
        Ok(Self { path, file, t0: now, t_last: now, s_last: start, timed: None })
    }

    /// Steps per second since the last call (the first call's interval
    /// includes compiling the kernels).
    pub(crate) fn tick(&mut self, s: u64) -> f64 {
        let now = Instant::now();
        let sps = (s - self.s_last) as f64 / now.duration_since(self.t_last).as_secs_f64().max(1e-9);
        (self.t_last, self.s_last) = (now, s);
        if self.timed.is_none() {
            self.timed = Some((now, s));
        }
        sps
    }

    /// Appends the line of step `s`.
    pub(crate) fn write(
        &mut self,
        s: u64,
        l: &Losses,
        sps: f64,
        appearance: Option<AppearanceActivity>,
        bottleneck: BottleneckScale,
    ) -> Result<(), JobError> {
        let mut line = serde_json::json!({
            "step": s, "loss": l.total, "pixel": l.pixel, "perceptual": l.perceptual,
            "steps_per_s": sps, "elapsed_s": self.t0.elapsed().as_secs_f64(),
        });
        if let Some(a) = appearance {
            line["appearance_active"] = a.active.into();
            line["appearance_alive"] = a.alive.into();
        }
        line["bottleneck_decoder_rms"] = bottleneck.decoder_rms.into();
        if let Some(r) = bottleneck.appearance_rms {
            line["bottleneck_appearance_rms"] = r.into();
        }
        writeln!(self.file, "{line}").map_err(|e| file_err(&self.path, e))
    }

    pub(crate) fn flush(&mut self) -> Result<(), JobError> {
        self.file.flush().map_err(|e| file_err(&self.path, e))
    }

    /// Mean seconds per step from the first logged step to `last` (from the
    /// start when only one step was logged).
    pub(crate) fn seconds_per_step(&self, start: u64, last: u64) -> f64 {
        let Some((t, s0)) = self.timed else { return 0.0 };
        let n = last.saturating_sub(s0);
        if n > 0 {
            self.t_last.duration_since(t).as_secs_f64() / n as f64
        } else {
            self.t0.elapsed().as_secs_f64() / (last - start).max(1) as f64
        }
    }
}
