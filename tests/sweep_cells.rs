//! A sweep as cells (src/sweep/cells.rs): the plan's ids are stable, a cell
//! refuses to run before the cells it reads and an unknown id is refused,
//! collect names the missing cells, a cell killed mid-way (kill -9) and run
//! again finishes, and the three local routes (in-process, cell by cell,
//! `--workers 2`) give the same tables byte for byte.

mod common;
#[path = "common/sweep.rs"]
mod sweep_fixture;
use common::*;
use sweep_fixture::*;

use std::process::Command;
use std::time::{Duration, Instant};

use geoaware::sweep::{run_sweep, SweepOptions};

fn ok(o: &std::process::Output, what: &str) {
    assert!(
        o.status.success(),
        "{what} failed:\n{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

fn fails(o: &std::process::Output, what: &str, says: &[&str]) {
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{what} should fail: {e}");
    for s in says {
        assert!(e.contains(s), "{what}: '{e}' does not say '{s}'");
    }
}

#[test]
fn the_routes_give_the_same_tables() {
    let Some(gpu) = gpu() else { return };
    let (dir, cfg) = tiny_sweep();
    let s = |p: &std::path::Path| p.display().to_string();

    // In-process.
    let a = dir.join("in_process");
    let opts = SweepOptions {
        config: Some(cfg.clone()),
        overrides: vec![],
        out: a.clone(),
        ablations: false,
        quiet: true,
        binary: None,
    };
    let t = Instant::now();
    let r = run_sweep(gpu, &opts).unwrap();
    eprintln!("in-process: {:.1} s", t.elapsed().as_secs_f64());
    assert_eq!(r.rows.len(), 1);
    let want = tables(&a);

    // By hand: plan, cells, collect.
    let b = dir.join("by_hand");
    ok(&geoaware(&["sweep", "--config", &s(cfg), "--out", &s(&b), "--plan"]), "plan");
    let tsv = std::fs::read_to_string(b.join("cells.tsv")).unwrap();
    let ids: Vec<&str> = tsv.lines().skip(2).map(|l| l.split('\t').next().unwrap()).collect();
    assert_eq!(ids, ["stage1", "ours_S1", "baseline_S1", "untrained_S1"]);
    assert!(tsv.lines().nth(3).unwrap().contains("\tstage1\t"), "ours_S1 reads stage1: {tsv}");
    // Planning again gives the same cells; the plan trained nothing.
    ok(&geoaware(&["sweep", "--config", &s(cfg), "--out", &s(&b), "--plan"]), "plan again");
    assert_eq!(std::fs::read_to_string(b.join("cells.tsv")).unwrap(), tsv);
    assert!(!b.join("nvs").exists() && !b.join("ours_S1").exists());
    fails(
        &geoaware(&["sweep", "--out", &s(&b), "--cell", "ours_S9"]),
        "an unknown cell",
        &["ours_S9", "its cells: stage1, ours_S1"],
    );
    fails(
        &geoaware(&["sweep", "--out", &s(&b), "--cell", "ours_S1"]),
        "a cell before stage one",
        &["stage1", "has not finished"],
    );
    fails(
        &geoaware(&["sweep", "--out", &s(&b), "--collect"]),
        "collect of nothing",
        &["4 of 4 cells have not finished", "stage1"],
    );
    ok(&geoaware(&["sweep", "--out", &s(&b), "--cell", "stage1"]), "stage1");
    // A pose cell killed mid-way, then run again.
    let mut child = command()
        .args(["sweep", "--out", &s(&b), "--cell", "ours_S1"])
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while !b.join("ours_S1").exists() && t0.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(300));
    let _ = child.kill();
    child.wait().unwrap();
    assert!(!b.join("cells/ours_S1.json").exists(), "a killed cell has no record");
    fails(
        &geoaware(&["sweep", "--out", &s(&b), "--collect"]),
        "collect with missing cells",
        &["3 of 4", "ours_S1, baseline_S1, untrained_S1"],
    );
    for id in ["ours_S1", "baseline_S1", "untrained_S1"] {
        ok(&geoaware(&["sweep", "--out", &s(&b), "--cell", id]), id);
    }
    ok(&geoaware(&["sweep", "--out", &s(&b), "--collect"]), "collect");
    assert_eq!(tables(&b), want, "cell by cell vs in-process");
    // A finished cell run again reuses its runs.
    let o = geoaware(&["sweep", "--out", &s(&b), "--cell", "ours_S1"]);
    ok(&o, "ours_S1 again");
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("cell ours_S1: reused"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );

    // Two workers.
    let c = dir.join("workers");
    let t = Instant::now();
    ok(&geoaware(&["sweep", "--config", &s(cfg), "--out", &s(&c), "--workers", "2"]), "--workers 2");
    eprintln!("--workers 2: {:.1} s", t.elapsed().as_secs_f64());
    assert_eq!(tables(&c), want, "--workers 2 vs in-process");
    assert!(c.join("cells/logs/baseline_S1.log").is_file());
}

#[test]
fn a_partial_collect_writes_the_finished_rows() {
    if gpu().is_none() {
        return;
    }
    let (dir, cfg) = tiny_sweep();
    let d = dir.join("partial");
    let s = |p: &std::path::Path| p.display().to_string();
    ok(&geoaware(&["sweep", "--config", &s(cfg), "--out", &s(&d), "--plan", "--set", "untrained_row=false"]), "plan");
    for id in ["stage1", "ours_S1", "baseline_S1"] {
        ok(&geoaware(&["sweep", "--out", &s(&d), "--cell", id]), id);
    }
    ok(&geoaware(&["sweep", "--out", &s(&d), "--collect"]), "collect");
    // A plan of two budgets with one of them run: --partial writes that row.
    ok(
        &geoaware(&[
            "sweep",
            "--config",
            &s(cfg),
            "--out",
            &s(&d),
            "--plan",
            "--set",
            "untrained_row=false",
            "--set",
            "budgets=[\"S1\",\"S1:50%\"]",
        ]),
        "plan two budgets",
    );
    fails(&geoaware(&["sweep", "--out", &s(&d), "--collect"]), "collect", &["ours_S1_50pct, baseline_S1_50pct"]);
    ok(&geoaware(&["sweep", "--out", &s(&d), "--collect", "--partial"]), "collect --partial");
    let (md, csv) = tables(&d);
    assert_eq!(csv.lines().count(), 2, "{csv}");
    assert!(md.contains("| S1 |"), "{md}");
}

#[test]
fn pose_seeds_give_a_mean_and_a_spread() {
    let Some(gpu) = gpu() else { return };
    let (dir, cfg) = tiny_sweep();
    let out = dir.join("seeds");
    let opts = SweepOptions {
        config: Some(cfg.clone()),
        overrides: vec!["pose_seeds=[1, 2]".into(), "untrained_row=false".into()],
        out: out.clone(),
        ablations: false,
        quiet: true,
        binary: None,
    };
    let r = run_sweep(gpu, &opts).unwrap();
    let tsv = std::fs::read_to_string(out.join("cells.tsv")).unwrap();
    let ids: Vec<&str> = tsv.lines().skip(2).map(|l| l.split('\t').next().unwrap()).collect();
    assert_eq!(ids, ["stage1", "ours_S1_seed1", "baseline_S1_seed1", "ours_S1_seed2", "baseline_S1_seed2"]);
    let row = &r.rows[0];
    assert_eq!(row.seeds(), 2);
    let (a, b) = (row.ours.report.overall.n_mpjpe, row.more_seeds[0].ours.report.overall.n_mpjpe);
    assert_ne!(a, b, "two pose seeds gave the same run");
    let saved = std::fs::read_to_string(out.join("ours_S1_seed2/config.toml")).unwrap();
    assert!(saved.contains("seed = 2"), "{saved}");
    let (md, csv) = tables(&out);
    let mean = (a + b) / 2.0;
    let sd = ((a - mean).powi(2) + (b - mean).powi(2)).sqrt();
    assert!(md.contains(&format!("{mean:.1} ± {sd:.1}")), "{md}");
    assert!(md.contains("over 2 pose seeds"), "{md}");
    let lines: Vec<&str> = csv.lines().collect();
    assert!(lines[0].ends_with(",pose_seeds,ours_n_mpjpe_sd,baseline_n_mpjpe_sd"), "{csv}");
    let cells: Vec<&str> = lines[1].split(',').collect();
    assert_eq!(cells[4], format!("{mean:.3}"));
    assert_eq!((cells[14], cells[15]), ("2", format!("{sd:.3}").as_str()));
    // A repeated seed is refused, naming the field.
    let o = SweepOptions { overrides: vec!["pose_seeds=[3, 3]".into()], out: dir.join("seeds_bad"), ..opts };
    let e = run_sweep(gpu, &o).unwrap_err().to_string();
    assert!(e.contains("pose_seeds[1]"), "{e}");
}
