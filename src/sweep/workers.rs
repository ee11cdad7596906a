//! `geoaware sweep --out DIR --workers N [--adapters a,b]`: the planned
//! cells of DIR run N at a time, each in its own `geoaware sweep --cell`
//! process pinned to an adapter (`--adapter`), a cell started once the
//! cells it reads have finished; finished cells are reused, so running it
//! again carries an interrupted sweep on. Each cell's output goes to
//! `DIR/cells/logs/<id>.log`.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use super::cells::{Plan, CELLS_DIR};
use crate::run::{file_err, JobError};

/// Runs every unfinished cell of the plan in `out` with `n` workers;
/// `adapters` (if any) are given to the workers in turn. Fails naming the
/// cells that failed (with their logs) and those left waiting on them.
pub fn run_workers(out: &Path, n: usize, adapters: &[String], binary: &Path) -> Result<(), JobError> {
    let plan = Plan::load(out)?;
    let _lock = crate::files::claim_dir(&plan.out, crate::files::DirKind::Sweep)?;
    let logs = plan.out.join(CELLS_DIR).join("logs");
    std::fs::create_dir_all(&logs).map_err(|e| file_err(&logs, e))?;
    let n = n.max(1);
    // (cell id, process, worker slot)
    let mut running: Vec<(String, Child, usize)> = Vec::new();
    let mut failed: Vec<String> = Vec::new();
    loop {
        let mut i = 0;
        while i < running.len() {
            match running[i].1.try_wait() {
                Ok(None) => i += 1,
                Ok(Some(status)) => {
                    let (id, _, _) = running.remove(i);
                    if !status.success() || plan.record(&id).is_none() {
                        eprintln!(
                            "cell {id} failed ({status}); its output: {}",
                            logs.join(format!("{id}.log")).display()
                        );
                        failed.push(id);
                    } else {
                        eprintln!("cell {id} finished");
                    }
                }
                Err(e) => return Err(JobError::Usage(format!("waiting for cell {}: {e}", running[i].0))),
            }
        }
        let busy: Vec<usize> = running.iter().map(|r| r.2).collect();
        let mut free = (0..n).filter(|s| !busy.contains(s));
        let ready: Vec<String> = plan
            .cells
            .iter()
            .filter(|c| !failed.contains(&c.id) && !running.iter().any(|r| r.0 == c.id))
            .filter(|c| plan.record(&c.id).is_none() && c.after.iter().all(|a| plan.record(a).is_some()))
            .map(|c| c.id.clone())
            .collect();
        for id in ready {
            let Some(slot) = free.next() else { break };
            let log = logs.join(format!("{id}.log"));
            let f = std::fs::File::create(&log).map_err(|e| file_err(&log, e))?;
            let f2 = f.try_clone().map_err(|e| file_err(&log, e))?;
            let mut cmd = Command::new(binary);
            cmd.args(["sweep", "--out"]).arg(&plan.out).args(["--cell", &id]);
            if !adapters.is_empty() {
                cmd.args(["--adapter", &adapters[slot % adapters.len()]]);
            }
            let child = cmd
                .stdin(Stdio::null())
                .stdout(f)
                .stderr(f2)
                .spawn()
                .map_err(|e| JobError::Usage(format!("cannot start {}: {e}", binary.display())))?;
            let on =
                if adapters.is_empty() { String::new() } else { format!(" on {}", adapters[slot % adapters.len()]) };
            eprintln!("cell {id} started (worker {slot}{on})");
            running.push((id, child, slot));
        }
        if running.is_empty() {
            break;
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    let waiting: Vec<&str> = plan
        .cells
        .iter()
        .filter(|c| plan.record(&c.id).is_none() && !failed.contains(&c.id))
        .map(|c| c.id.as_str())
        .collect();
    if failed.is_empty() && waiting.is_empty() {
        return Ok(());
    }
    Err(JobError::Usage(format!(
        "cells failed: {} (logs in {}){}",
        failed.join(", "),
        logs.display(),
        if waiting.is_empty() {
            String::new()
        } else {
            format!("; not run, as they read a failed cell: {}", waiting.join(", "))
        }
    )))
}
