//! A run's log (`log.jsonl`: one JSON object per logged step) and its loss
//! curve (`loss.png`), as stage one and stage two write them.

use std::path::Path;

use super::{file_err, JobError};
use crate::plot::{self, LinePlot, Series};

/// Draws the (step, loss) curve (log y axis) to `path`.
pub fn loss_curve(log: &[(u64, f64)], path: &Path) -> Result<(), JobError> {
    let plot = LinePlot {
        title: "training loss".into(),
        x_label: "step".into(),
        y_label: "loss".into(),
        log_x: false,
        log_y: true,
        series: vec![Series {
            name: String::new(),
            points: log.iter().map(|&(s, l)| (s as f64, l)).collect(),
            color: [31, 119, 180],
            markers: false,
        }],
    };
    Ok(plot::save_png(&plot.render(800, 500), path)?)
}

/// Reads (step, total loss) pairs of a run's log.
pub fn read_log(path: &Path) -> Result<Vec<(u64, f64)>, JobError> {
    let text = std::fs::read_to_string(path).map_err(|e| file_err(path, e))?;
    Ok(text
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter_map(|v| Some((v.get("step")?.as_u64()?, v.get("loss")?.as_f64()?)))
        .collect())
}
