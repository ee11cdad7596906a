//! The training job's preview sheets: the fixed held-out samples and the sheet of a step.

use std::path::{Path, PathBuf};

use super::{HostBatch, JobError};
use crate::data::crop::Aug;
use crate::data::loader::Dataset;
use crate::data::sampler::{Item, Sample};
use crate::gpu::Gpu;
use crate::model::forward::NvsEval;
use crate::plot;

/// A preview sheet (the directory of `path` must exist): one row per sample of `hb`, columns input, target view,
/// target background, output (`output` `[B,3,S,S]`), |error| (mean over the
/// channels, in normalised units, 0..2 mapped to black..white).
pub fn preview_sheet(hb: &HostBatch, output: &[f32], size: usize, path: &Path) -> Result<(), JobError> {
    let n = 3 * size * size;
    let b = hb.perm.len();
    let mut rows = Vec::with_capacity(b);
    for i in 0..b {
        let r = i * n..(i + 1) * n;
        let tile = |d: &[f32]| plot::tile_from_normalised_chw(d, 3, size, size);
        let err: Vec<f32> = (0..size * size)
            .map(|p| {
                (0..3)
                    .map(|c| (output[i * n + c * size * size + p] - hb.targets[i * n + c * size * size + p]).abs())
                    .sum::<f32>()
                    / 3.0
            })
            .collect();
        rows.push(vec![
            tile(&hb.images[r.clone()])?,
            tile(&hb.targets[r.clone()])?,
            tile(&hb.backgrounds[r.clone()])?,
            tile(&output[r])?,
            plot::tile_from_gray(&err, size, size, 0.0, 2.0)?,
        ]);
    }
    let scale = (128 / size.max(1)).max(1) as u32;
    let sheet = plot::image_grid(&rows, &["input", "target view", "background", "output", "|error|"], scale);
    Ok(plot::save_png(&sheet, path)?)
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

/// The preview sheets: fixed held-out samples, their eval-mode forward and
/// the folder the sheets go to.
pub(crate) struct Previews {
    pub(crate) batch: HostBatch,
    pub(crate) eval: NvsEval,
    pub(crate) dir: PathBuf,
}

impl Previews {
    /// Writes the sheet of step `s`; a failure is a warning, never the end
    /// of the training.
    pub(crate) fn write(&self, gpu: &Gpu, s: u64, size: usize, bar: &indicatif::ProgressBar) {
        let path = self.dir.join(format!("step_{s:07}.png"));
        let written = self.eval.run(gpu, &self.batch).map_err(JobError::from).and_then(|y| {
            preview_sheet(&self.batch, &y, size, &path)?;
            Ok(())
        });
        if let Err(e) = written {
            bar.suspend(|| {
                eprintln!("warning: step {s}: the preview {} was not written ({e}); training goes on", path.display())
            });
        }
    }
}
