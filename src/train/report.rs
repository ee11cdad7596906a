//! The training job's pictures: the loss curve and the preview sheets.

use std::path::Path;

use super::{HostBatch, JobError};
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
