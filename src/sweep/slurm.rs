//! The Slurm scripts of a planned sweep (`geoaware sweep --plan --slurm`):
//!
//! - `slurm/stage1.sbatch`: the cells the others read (`stage1` or
//!   `untrained`), when the plan has any;
//! - `sweep.sbatch`: an array job of every other cell, one a task (task `i`
//!   runs line `i + 1` of `slurm/cells.txt`);
//! - `collect.sbatch`: `geoaware sweep --collect`, on one CPU;
//! - `submit.sh`: submits them in that order, each with `--dependency` on
//!   the one before (`afterok` on stage one; `afterany` on the array, so the
//!   collect runs and names the cells that failed).
//!
//! Logs go to `slurm/logs/`. The scripts run the `geoaware` that planned the
//! sweep (or `slurm.binary`), which must be at the same path on the nodes.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::cells::{shell_word, Plan};
use super::write_text;
use crate::run::{file_err, JobError};

/// The `[slurm]` table of a sweep config: the resources of each cell's task.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SlurmConfig {
    /// `--partition` (empty: the cluster's default).
    pub partition: String,
    /// `--account` (empty: none).
    pub account: String,
    /// `--gres` of a cell (empty: none, e.g. for a CPU adapter).
    pub gres: String,
    /// `--cpus-per-task` of a cell.
    pub cpus_per_task: u32,
    /// `--mem` of a cell.
    pub mem: String,
    /// `--time` of a cell (stage one included).
    pub time: String,
    /// More `#SBATCH` options, each as sbatch takes it (e.g. `--qos=long`).
    pub extra: Vec<String>,
    /// The `geoaware` the scripts run (empty: the one that planned).
    pub binary: String,
}

impl Default for SlurmConfig {
    fn default() -> Self {
        Self {
            partition: String::new(),
            account: String::new(),
            gres: "gpu:1".into(),
            cpus_per_task: 4,
            mem: "16G".into(),
            time: "1-00:00:00".into(),
            extra: Vec::new(),
            binary: String::new(),
        }
    }
}

/// The `#SBATCH` header of a job.
fn header(plan: &Plan, name: &str, array: Option<usize>, gpu: bool) -> String {
    let c = &plan.cfg.slurm;
    let logs = plan.out.join("slurm").join("logs");
    let mut h = format!("#!/bin/bash\n#SBATCH --job-name={name}\n");
    match array {
        Some(n) => {
            h += &format!("#SBATCH --array=0-{}\n#SBATCH --output={}/%x_%A_%a.out\n", n - 1, logs.display());
        }
        None => h += &format!("#SBATCH --output={}/%x_%j.out\n", logs.display()),
    }
    if gpu {
        h += &format!(
            "#SBATCH --cpus-per-task={}\n#SBATCH --mem={}\n#SBATCH --time={}\n",
            c.cpus_per_task, c.mem, c.time
        );
        if !c.gres.is_empty() {
            h += &format!("#SBATCH --gres={}\n", c.gres);
        }
    } else {
        h += "#SBATCH --cpus-per-task=1\n#SBATCH --mem=2G\n#SBATCH --time=1:00:00\n";
    }
    if !c.partition.is_empty() {
        h += &format!("#SBATCH --partition={}\n", c.partition);
    }
    if !c.account.is_empty() {
        h += &format!("#SBATCH --account={}\n", c.account);
    }
    for e in &c.extra {
        h += &format!("#SBATCH {e}\n");
    }
    h + "set -euo pipefail\n"
}

/// Writes the scripts (see the module docs); returns the array's cells.
pub fn write_scripts(plan: &Plan, planned_by: &Path) -> Result<Vec<String>, JobError> {
    let bin = if plan.cfg.slurm.binary.is_empty() {
        crate::files::absolute(planned_by).display().to_string()
    } else {
        plan.cfg.slurm.binary.clone()
    };
    let (bin, out) = (shell_word(&bin), shell_word(&plan.out.display().to_string()));
    let dir = plan.out.join("slurm");
    let logs = dir.join("logs");
    std::fs::create_dir_all(&logs).map_err(|e| file_err(&logs, e))?;
    let read: Vec<&str> = plan.cells.iter().flat_map(|c| c.after.iter().map(String::as_str)).collect();
    let (first, rest): (Vec<&str>, Vec<&str>) =
        plan.cells.iter().map(|c| c.id.as_str()).partition(|id| read.contains(id));
    let cell_task = |list: &str| {
        format!(
            "# One cell a task: line SLURM_ARRAY_TASK_ID + 1 of {list}.\n\
             id=$(sed -n \"$((SLURM_ARRAY_TASK_ID + 1))p\" {})\n\
             exec {bin} sweep --out {out} --cell \"$id\"\n",
            shell_word(&dir.join(list).display().to_string())
        )
    };
    let mut submit = format!(
        "#!/usr/bin/env bash\n# Submits the sweep {} to Slurm: {}the cells ({}), then the collect.\nset -euo pipefail\n",
        plan.out.display(),
        if first.is_empty() { String::new() } else { format!("stage one ({}), ", first.join(", ")) },
        rest.len()
    );
    let mut after = String::new();
    if !first.is_empty() {
        write_text(&dir.join("stage1.txt"), &(first.join("\n") + "\n"))?;
        let s = header(plan, "geoaware-stage1", Some(first.len()), true) + &cell_task("stage1.txt");
        write_text(&dir.join("stage1.sbatch"), &s)?;
        submit +=
            &format!("s1=$(sbatch --parsable {})\n", shell_word(&dir.join("stage1.sbatch").display().to_string()));
        after = "--dependency=afterok:${s1%%;*} ".into();
    }
    let sweep = plan.out.join("sweep.sbatch");
    let collect = plan.out.join("collect.sbatch");
    if rest.is_empty() {
        return Err(JobError::Usage("the plan has no cells to run after stage one".into()));
    }
    write_text(&dir.join("cells.txt"), &(rest.join("\n") + "\n"))?;
    write_text(&sweep, &(header(plan, "geoaware-sweep", Some(rest.len()), true) + &cell_task("cells.txt")))?;
    write_text(
        &collect,
        &(header(plan, "geoaware-collect", None, false) + &format!("exec {bin} sweep --out {out} --collect\n")),
    )?;
    submit += &format!(
        "cells=$(sbatch --parsable {after}{})\n\
         collect=$(sbatch --parsable --dependency=afterany:${{cells%%;*}} {})\n\
         echo \"submitted: cells ${{cells%%;*}}, collect ${{collect%%;*}} (sweep.md when it ends; logs in {})\"\n",
        shell_word(&sweep.display().to_string()),
        shell_word(&collect.display().to_string()),
        logs.display()
    );
    let path = plan.out.join("submit.sh");
    write_text(&path, &submit)?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        for p in [&path, &sweep, &collect] {
            let _ = std::fs::set_permissions(p, std::fs::Permissions::from_mode(0o755));
        }
    }
    Ok(rest.iter().map(|s| s.to_string()).collect())
}
