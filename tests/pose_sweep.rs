//! `geoaware sweep` (src/pose/sweep.rs) and `geoaware demo` (src/demo.rs)
//! on a small fixture dataset and a tiny NVS run: the tables, the plot, the
//! reuse of finished runs, the ablation rows, config errors, a demo smoke run.

mod common;
use common::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use geoaware::data::fixture::{self, FixtureSpec};
use geoaware::demo::{run_demo, DemoOptions};
use geoaware::stages::{checkpoint_step, Stage};
use geoaware::sweep::{run_sweep, SweepOptions};
use geoaware::train::{self, TrainOptions};

/// (directory, tiny NVS run) shared by the tests of this binary.
fn trained_run() -> Option<&'static (PathBuf, PathBuf)> {
    static RUN: OnceLock<Option<(PathBuf, PathBuf)>> = OnceLock::new();
    RUN.get_or_init(|| {
        let gpu = gpu()?;
        let dir = std::env::temp_dir().join(format!("geoaware-sweep-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        // 20 frames at 50 fps: 4 frames at the pose stage's 10 fps, x 4 cameras.
        let spec = FixtureSpec { frames: 20, width: 96, height: 96, ..FixtureSpec::default() };
        fixture::write(&dir.join("data"), &spec).unwrap();
        let run = dir.join("nvs");
        let o = TrainOptions {
            config: Some(Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/tiny.toml")),
            overrides: vec![
                format!("data.root={}", dir.join("data").display()),
                "train.steps=100".into(),
                "train.log_every=50".into(),
                "train.preview_every=0".into(),
                "train.checkpoint_every=0".into(),
            ],
            out: run.clone(),
            resume: false,
            quiet: true,
        };
        train::train(gpu, &o).unwrap();
        Some((dir, run))
    })
    .as_ref()
}

/// A sweep config file in `dir` with `extra` lines appended.
fn write_config(dir: &Path, name: &str, nvs: &Path, extra: &str) -> PathBuf {
    let path = dir.join(name);
    let text = format!(
        "nvs_run = {:?}\npose_set = [\"train.steps=30\", \"mlp.hidden=64\", \"train.log_every=10\"]\n{extra}\n",
        nvs.display().to_string()
    );
    std::fs::write(&path, text).unwrap();
    path
}

fn mtime(p: &Path) -> std::time::SystemTime {
    std::fs::metadata(p).unwrap().modified().unwrap()
}

#[test]
fn sweep_writes_tables_and_plot_then_reuses_finished_runs() {
    let Some((dir, nvs)) = trained_run() else { return };
    let gpu = gpu().unwrap();
    let cfg = write_config(dir, "sweep.toml", nvs, "budgets = [\"S1\", \"S1:50%\"]");
    let out = dir.join("sweep");
    let opts = SweepOptions {
        config: Some(cfg),
        overrides: vec![],
        out: out.clone(),
        ablations: false,
        quiet: true,
        binary: None,
    };
    let t = std::time::Instant::now();
    let r = run_sweep(gpu, &opts).unwrap();
    eprintln!("sweep of 4 pose runs: {:.1} s", t.elapsed().as_secs_f64());
    assert_eq!(r.rows.len(), 2);
    assert_eq!((r.rows[0].ours.labelled_frames, r.rows[0].ours.labelled_images), (4, 16));
    assert_eq!((r.rows[1].ours.labelled_frames, r.rows[1].ours.labelled_images), (2, 8));
    for row in &r.rows {
        let u = row.untrained.as_ref().expect("the untrained-encoder row is on by default");
        assert_eq!((row.ours.stage, row.baseline.stage, u.stage), (Stage::Trained, Stage::Trained, Stage::Trained));
        assert_eq!(row.ours.labelled_images, row.baseline.labelled_images);
        assert_eq!(u.labelled_images, row.ours.labelled_images);
        assert_eq!(row.ours.report.overall.frames, 4 * 4, "S9: 4 frames at 10 fps x 4 cameras");
        // The controls are evaluated on the same frames.
        for key in ["mean_pose_labelled", "mean_pose_train"] {
            let c = &row.ours.report.controls[key];
            assert_eq!(c.metrics.frames, 16, "{key}");
            assert!(c.metrics.n_mpjpe.is_finite() && c.metrics.n_mpjpe > 0.0, "{key}");
        }
        assert_eq!(row.baseline.report.controls["mean_pose_train"], row.ours.report.controls["mean_pose_train"]);
    }
    // The untrained run is the NVS run's config with a step-0 checkpoint.
    let unt = out.join("nvs_untrained");
    assert_eq!(
        std::fs::read_to_string(unt.join("config.toml")).unwrap(),
        std::fs::read_to_string(nvs.join("config.toml")).unwrap()
    );
    assert_eq!(checkpoint_step(&unt.join("checkpoint.safetensors")).unwrap(), 0);
    for f in [
        "sweep.md",
        "sweep.csv",
        "sweep.png",
        "sweep_config.toml",
        "ours_S1/eval.json",
        "baseline_S1_50pct/eval.json",
        "untrained_S1/eval.json",
    ] {
        assert!(out.join(f).is_file(), "missing {f}");
    }
    // The baseline run is the end-to-end one.
    let saved = std::fs::read_to_string(out.join("baseline_S1/config.toml")).unwrap();
    assert!(saved.contains("baseline = true"), "{saved}");
    // CSV: the header and one line per budget, every number finite.
    let csv = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 3, "{csv}");
    assert_eq!(
        lines[0],
        "budget,labelled_frames,labelled_images,ours_mpjpe,ours_n_mpjpe,ours_p_mpjpe,baseline_mpjpe,baseline_n_mpjpe,\
         baseline_p_mpjpe,ours_orientation_median_deg,baseline_orientation_median_deg,mean_pose_labelled_n_mpjpe,\
         mean_pose_train_n_mpjpe,untrained_n_mpjpe"
    );
    for (line, budget) in lines[1..].iter().zip(["S1", "S1:50%"]) {
        let cells: Vec<&str> = line.split(',').collect();
        assert_eq!(cells.len(), 14, "{line}");
        assert_eq!(cells[0], budget);
        for c in &cells[1..] {
            let v: f64 = c.parse().unwrap_or_else(|_| panic!("'{c}' in '{line}' is not a number"));
            assert!(v.is_finite() && v >= 0.0, "{line}");
        }
    }
    let md = std::fs::read_to_string(out.join("sweep.md")).unwrap();
    assert!(md.contains("| budget | labelled frames | labelled images | ours MPJPE |"), "{md}");
    assert!(md.contains("mean pose N-MPJPE | untrained encoder N-MPJPE |"), "{md}");
    assert!(md.contains("the mean pose of all training subjects gives MPJPE"), "{md}");
    assert!(md.contains("| S1:50% | 2 | 8 |"), "{md}");
    let png = image::open(out.join("sweep.png")).unwrap();
    assert_eq!((png.width(), png.height()), (900, 560));

    // A second sweep reads every finished run back.
    let evals: Vec<PathBuf> = ["ours_S1", "baseline_S1", "ours_S1_50pct", "baseline_S1_50pct", "untrained_S1"]
        .iter()
        .map(|d| out.join(d).join("eval.json"))
        .collect();
    let before: Vec<_> = evals.iter().map(|p| mtime(p)).collect();
    let t = std::time::Instant::now();
    let again = run_sweep(gpu, &opts).unwrap();
    eprintln!("re-run: {:.1} s", t.elapsed().as_secs_f64());
    for row in &again.rows {
        assert_eq!((row.ours.stage, row.baseline.stage), (Stage::Reused, Stage::Reused));
    }
    assert_eq!(evals.iter().map(|p| mtime(p)).collect::<Vec<_>>(), before);
    assert_eq!(again.markdown, r.markdown);
    // An interrupted run (checkpoint but no eval.json) is evaluated only.
    std::fs::remove_file(&evals[0]).unwrap();
    let third = run_sweep(gpu, &opts).unwrap();
    assert_eq!(third.rows[0].ours.stage, Stage::Evaluated);
    assert_eq!(third.rows[0].baseline.stage, Stage::Reused);
    // A changed pose setting is refused for finished runs, naming the key.
    let o2 = SweepOptions {
        overrides: vec!["pose_set=[\"train.steps=31\", \"mlp.hidden=64\", \"train.log_every=10\"]".into()],
        ..opts.clone()
    };
    let e = run_sweep(gpu, &o2).unwrap_err().to_string();
    assert!(e.contains("ours_S1") && e.contains("train.steps"), "{e}");
}

#[test]
fn sweep_ablation_rows() {
    let Some((dir, nvs)) = trained_run() else { return };
    let gpu = gpu().unwrap();
    let cfg = write_config(
        dir,
        "ablations.toml",
        nvs,
        "budgets = [\"S1:50%\"]\nablation_labels = \"S1:50%\"\n\
         ablation_rows = [\"full\", \"no_appearance\", \"no_background\", \"no_3d_latent\", \"bilinear\", \
         \"no_perceptual\", \"mlp_1_layer\"]",
    );
    let out = dir.join("ablations");
    let opts = SweepOptions {
        config: Some(cfg),
        overrides: vec![],
        out: out.clone(),
        ablations: true,
        quiet: true,
        binary: None,
    };
    let t = std::time::Instant::now();
    let r = run_sweep(gpu, &opts).unwrap();
    eprintln!("sweep with ablations: {:.1} s", t.elapsed().as_secs_f64());
    let keys: Vec<&str> = r.ablations.iter().map(|a| a.key.as_str()).collect();
    assert_eq!(
        keys,
        ["full", "no_appearance", "no_background", "no_3d_latent", "bilinear", "no_perceptual", "mlp_1_layer"]
    );
    let row = |k: &str| r.ablations.iter().find(|a| a.key == k).unwrap();
    let n = |k: &str| row(k).result.as_ref().unwrap_or_else(|e| panic!("{k}: {e}")).report.overall.n_mpjpe;
    // No appearance space: model.appearance = 0 (no appearance head).
    assert!(n("no_appearance").is_finite());
    assert!(r.failed().is_empty(), "{:?}", r.failed());
    let cfg = std::fs::read_to_string(out.join("ablation_no_appearance/nvs/config.toml")).unwrap();
    assert!(cfg.contains("appearance = 0"), "{cfg}");
    // The full row is the budget sweep's own run.
    let full = row("full").result.as_ref().unwrap();
    assert_eq!(full.dir, r.rows[0].ours.dir);
    // Each NVS switch trained its own run with the switch set.
    for (k, needle) in [
        ("no_background", "background = \"none\""),
        ("no_3d_latent", "no_3d_latent = true"),
        ("bilinear", "upsampling = \"bilinear_then_transposed\""),
    ] {
        let cfg = std::fs::read_to_string(out.join(format!("ablation_{k}/nvs/config.toml"))).unwrap();
        assert!(cfg.contains(needle), "{k}: {cfg}");
        assert!(cfg.contains("steps = 100"), "{k}: same steps as the base");
        assert!(n(k).is_finite());
    }
    // tiny.toml is bilinear and has no perceptual weights: the rows say so.
    assert!(row("bilinear").note.contains("already upsamples bilinearly"), "{}", row("bilinear").note);
    assert!(row("no_perceptual").note.contains("equals the full model"));
    assert_eq!(n("no_perceptual"), n("full"));
    assert!(!out.join("ablation_no_perceptual").exists());
    let mlp = std::fs::read_to_string(out.join("ablation_mlp_1_layer/pose/config.toml")).unwrap();
    assert!(mlp.contains("layers = 1"), "{mlp}");
    assert!(n("mlp_1_layer").is_finite());
    let csv = std::fs::read_to_string(out.join("ablations.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 7, "{csv}");
    assert!(csv.lines().next().unwrap().starts_with("row,name,mpjpe,n_mpjpe,p_mpjpe,paper_n_mpjpe,paper_p_mpjpe"));
    let md = std::fs::read_to_string(out.join("ablations.md")).unwrap();
    assert!(md.contains("| no 3D latent |") && md.contains("191.7"), "{md}");
}

#[test]
fn sweep_config_errors_name_the_field() {
    let Some((dir, nvs)) = trained_run() else { return };
    let gpu = gpu().unwrap();
    let err = |name: &str, extra: &str| {
        let cfg = write_config(dir, name, nvs, extra);
        let o = SweepOptions {
            config: Some(cfg),
            overrides: vec![],
            out: dir.join("bad"),
            ablations: false,
            quiet: true,
            binary: None,
        };
        run_sweep(gpu, &o).unwrap_err().to_string()
    };
    let e = err("e1.toml", "budgets = [\"S1\", \"S1:150%\"]");
    assert!(e.contains("budgets[1]") && e.contains("150%"), "{e}");
    let e = err("e2.toml", "budgets = [\"S1:10.5\"]");
    assert!(e.contains("budgets[0]") && e.contains("count of images") && e.contains("percentage"), "{e}");
    let e = err("e3.toml", "budgets = [\"S7\"]");
    assert!(e.contains("budgets[0]") && e.contains("S7"), "{e}");
    let e = err("e4.toml", "budgets = [\"S1\", \"S1\"]");
    assert!(e.contains("budgets[1]") && e.contains("repeats"), "{e}");
    let e = err("e5.toml", "budget = [\"S1\"]");
    assert!(e.contains("budget"), "{e}");
    let e = err("e6.toml", "ablation_rows = [\"no_skip\"]");
    assert!(e.contains("ablation_rows[0]") && e.contains("no_skip"), "{e}");
    // A missing NVS run.
    let o = SweepOptions {
        config: None,
        overrides: vec![format!("nvs_run={:?}", dir.join("no_such_run").display().to_string())],
        out: dir.join("bad"),
        ablations: false,
        quiet: true,
        binary: None,
    };
    let e = run_sweep(gpu, &o).unwrap_err().to_string();
    assert!(e.contains("nvs_run") && e.contains("no_such_run"), "{e}");
    assert!(!dir.join("bad").join("ours_S1").exists(), "nothing trains before the config is checked");
}

/// The whole demo with a small studio render and tiny steps (about half a
/// minute on 2 CPU cores), then a second call that reuses every stage.
#[test]
fn demo_smoke_run_then_reuse() {
    let Some(gpu) = gpu() else { return };
    let dir = std::env::temp_dir().join(format!("geoaware-demo-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let opts = DemoOptions {
        out: dir.clone(),
        nvs_set: vec!["train.steps=20".into(), "train.preview_every=0".into()],
        pose_set: vec!["train.steps=20".into(), "mlp.hidden=64".into(), "train.log_every=10".into()],
        studio_set: [
            "width=96",
            "height=96",
            "frames_per_action=12",
            "subjects=[\"S1\",\"S9\"]",
            "test_subjects=[\"S9\"]",
            "actions=[\"walking\"]",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect(),
        quiet: true,
    };
    let t = std::time::Instant::now();
    let r = run_demo(gpu, &opts).unwrap();
    eprintln!("demo smoke run: {:.1} s\n{}", t.elapsed().as_secs_f64(), r.summary());
    assert_eq!(r.nvs_steps, 20);
    assert_eq!(r.view_reference, "S9/walking/cam0/11");
    assert_eq!(r.test_subjects, ["S9"]);
    assert!(r.pose.report.overall.n_mpjpe.is_finite());
    assert!(r.nvs.psnr.is_finite() && r.nvs.baseline_input_psnr.is_finite());
    for (what, p) in &r.pictures {
        assert!(p.is_file(), "{what}: {} missing", p.display());
    }
    for f in [
        "data/dataset.json",
        "nvs/checkpoint.safetensors",
        "nvs/eval_nvs.json",
        "pose/eval.json",
        "pose_baseline/eval.json",
        "views/turntable.gif",
    ] {
        assert!(dir.join(f).is_file(), "missing {f}");
    }
    let s = r.summary();
    // Ours, the baseline and the mean-pose controls side by side.
    assert!(r.baseline.report.overall.n_mpjpe.is_finite());
    assert!(dir.join("pose_baseline/config.toml").is_file());
    assert!(std::fs::read_to_string(dir.join("pose_baseline/config.toml")).unwrap().contains("baseline = true"));
    for needle in [
        "| total |",
        "MPJPE | N-MPJPE | P-MPJPE | orient. deg",
        "| ours (pose MLP on the NVS encoder) |",
        "| baseline (the same encoder + MLP trained on the labels alone) |",
        "| control: mean pose of the labelled set (S1:10%) |",
        "| control: mean pose of all training subjects |",
        "PSNR dB",
        "turntable",
        "geoaware render --run models/studio_large --data",
    ] {
        assert!(s.contains(needle), "summary lacks '{needle}':\n{s}");
    }
    // Again: data, NVS, pose and eval-nvs are read back.
    let ckpt = dir.join("nvs/checkpoint.safetensors");
    let before = mtime(&ckpt);
    let again = run_demo(gpu, &opts).unwrap();
    let whats: Vec<&str> = again.stages.iter().map(|s| s.what.as_str()).collect();
    assert_eq!(whats, ["reused", "reused", "reused", "reused", "reused", "reused", "rendered"], "{:?}", again.stages);
    assert_eq!(mtime(&ckpt), before);
    assert_eq!(again.pose.report, r.pose.report);
    // More NVS steps: resumed, and the pose run (older than the checkpoint) trained again.
    let o3 = DemoOptions { nvs_set: vec!["train.steps=30".into(), "train.preview_every=0".into()], ..opts.clone() };
    let third = run_demo(gpu, &o3).unwrap();
    assert_eq!(third.nvs_steps, 30);
    assert_eq!(third.stages[1].what, "resumed");
    assert_eq!(third.pose.stage, Stage::Trained);
    assert_eq!(third.baseline.stage, Stage::Trained);
    let _ = std::fs::remove_dir_all(&dir);
}
