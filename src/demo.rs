//! `geoaware demo --out DIR`: the main job end to end on the built-in data.
//!
//! Stages (each skipped when its outputs exist, so a second call only
//! prints the summary, and an interrupted one continues):
//! 1. the studio data (the default studio config with [`DEMO_STUDIO_SET`],
//!    then the `--studio-set` overrides) into `DIR/data`, unless `DIR/data/dataset.json` exists; a contact sheet
//!    `DIR/data_sheet.png`;
//! 2. stage one: [`DEMO_NVS_CONFIG`] (`configs/demo.toml`, built into the
//!    binary and written to `DIR/demo.toml`) with `data.root = DIR/data` and
//!    the `--set` overrides into `DIR/nvs`: skipped when its checkpoint is at
//!    the final step, resumed when it is at an earlier one;
//! 3. stage two: the pose MLP on [`DEMO_LABELS`] (10 % of S1) into
//!    `DIR/pose` ([`DEMO_POSE_SET`] then `--pose-set`), and the supervised
//!    baseline on the same labels into `DIR/pose_baseline` (also
//!    [`DEMO_BASELINE_SET`]), both evaluated on
//!    the held-out subjects (S9, S11) into their `eval.json` (with the
//!    mean-pose controls); trained again when their config changed or the
//!    NVS checkpoint is newer;
//! 4. `eval-nvs` into `DIR/nvs/eval_nvs.json` (every
//!    [`DEMO_EVAL_NVS_EVERY`]th frame);
//! 5. a turntable of a held-out crop (the first test subject's `walking`
//!    sequence, camera 0, frame 40) into `DIR/views`.
//!
//! [`DemoOutput::summary`] is the table `geoaware demo` prints: the wall time
//! of each stage, the pose metrics of ours, the baseline and the mean-pose
//! controls side by side, the NVS PSNR / SSIM beside the two trivial
//! baselines, and the pictures.

use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::config;
use crate::data::loader::Dataset;
use crate::gpu::Gpu;
use crate::run::{file_err, JobError, TrainConfig, CHECKPOINT_FILE, CONFIG_FILE};
use crate::stages::{checkpoint_step, ensure_nvs, ensure_pose, toml_str, OnChange, PoseRun, Stage};

pub use crate::run::config::DEMO_NVS_CONFIG;
/// The demo's label budget.
pub const DEMO_LABELS: &str = "S1:10%";
/// The demo's pose settings (before `--pose-set`): the default pose config
/// with a quarter of its steps, so that the whole demo fits 20 minutes on 2
/// CPU cores (docs/experiments.md: 500 against 1000 steps measured).
pub const DEMO_POSE_SET: [&str; 1] = ["train.steps=500"];
/// The supervised baseline's settings (after [`DEMO_POSE_SET`], before
/// `--pose-set`): 500 steps of the encoder and MLP at batch 32, where its
/// test error has levelled off (docs/experiments.md); each of its steps
/// costs about 4 of the pose MLP's.
pub const DEMO_BASELINE_SET: [&str; 1] = ["train.steps=500"];
/// The demo's studio settings (before `--studio-set`): the default capture,
/// its PNGs written with the fast compression (the same pixels, larger
/// files, less time).
pub const DEMO_STUDIO_SET: [&str; 1] = ["png=\"fast\""];
/// `eval-nvs` in the demo: every this many frames of the test sequences.
pub const DEMO_EVAL_NVS_EVERY: usize = 20;

/// Options of `geoaware demo`.
#[derive(Clone, Debug, Default)]
pub struct DemoOptions {
    pub out: PathBuf,
    /// Overrides of the NVS training (`--set`, e.g. `train.steps=50`).
    pub nvs_set: Vec<String>,
    /// Overrides of the pose run (`--pose-set`, e.g. `train.steps=100`).
    pub pose_set: Vec<String>,
    /// Overrides of the studio render (`--studio-set`, e.g. `frames_per_action=20`).
    pub studio_set: Vec<String>,
    /// No progress bars or notices.
    pub quiet: bool,
}

/// One stage's wall time.
#[derive(Clone, Debug)]
pub struct StageTime {
    pub name: String,
    /// `trained`, `reused`, ...
    pub what: String,
    pub seconds: f64,
}

/// What the demo did and measured.
#[derive(Clone, Debug)]
pub struct DemoOutput {
    pub out: PathBuf,
    pub stages: Vec<StageTime>,
    pub total_seconds: f64,
    pub nvs_steps: u64,
    pub pose: PoseRun,
    /// The supervised baseline on the same labels.
    pub baseline: PoseRun,
    pub nvs: crate::eval::NvsReport,
    pub test_subjects: Vec<String>,
    /// The dataset reference of the turntable's crop.
    pub view_reference: String,
    /// (what, path) of every picture.
    pub pictures: Vec<(String, PathBuf)>,
}

impl DemoOutput {
    /// The Markdown summary `geoaware demo` prints.
    pub fn summary(&self) -> String {
        let mut t = format!("# geoaware demo: {}\n\n| stage | | wall time |\n|---|---|---:|\n", self.out.display());
        for s in &self.stages {
            t += &format!("| {} | {} | {:.1} s |\n", s.name, s.what, s.seconds);
        }
        t += &format!("| total | | {:.1} s ({:.1} min) |\n", self.total_seconds, self.total_seconds / 60.0);
        let r = &self.pose.report;
        let tests = self.test_subjects.join(" + ");
        t += &format!(
            "\n| 3D pose on {tests} ({} test images), labels {} ({} frames, {} images), mm | MPJPE | N-MPJPE | \
             P-MPJPE | orient. deg |\n|---|---:|---:|---:|---:|\n",
            r.overall.frames, self.pose.labels, self.pose.labelled_frames, self.pose.labelled_images,
        );
        let row = |name: &str, m: &crate::pose::metrics::PoseMetrics, o: &crate::pose::metrics::Orientation| {
            format!("| {name} | {:.1} | {:.1} | {:.1} | {:.1} |\n", m.mpjpe, m.n_mpjpe, m.p_mpjpe, o.median_deg)
        };
        t += &row("ours (pose MLP on the NVS encoder)", &r.overall, &r.orientation);
        let b = &self.baseline.report;
        t += &row("baseline (the same encoder + MLP trained on the labels alone)", &b.overall, &b.orientation);
        for c in r.controls.values() {
            t += &row(&format!("control: {}", c.what), &c.metrics, &c.orientation);
        }
        t += "\n(orient.: the median angle of the rotation that P-MPJPE's alignment removes; a constant pose \
              gives about 90)\n";
        let n = &self.nvs;
        t += &format!(
            "\n| novel views on {tests} ({} pairs) | PSNR dB | SSIM |\n|---|---:|---:|\n\
             | model ({} steps) | {:.2} | {:.4} |\n| baseline: the input view | {:.2} | {:.4} |\n\
             | baseline: the target camera's mean training crop | {:.2} | {:.4} |\n",
            n.images,
            self.nvs_steps,
            n.psnr,
            n.ssim,
            n.baseline_input_psnr,
            n.baseline_input_ssim,
            n.baseline_mean_psnr,
            n.baseline_mean_ssim
        );
        t += "\npictures:\n";
        for (what, p) in &self.pictures {
            t += &format!("- {what}: {}\n", p.display());
        }
        t
    }
}

/// The newest preview sheet of a run (`previews/step_NNNNNNN.png`).
fn last_preview(run: &Path) -> Option<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(run.join("previews"))
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "png"))
        .collect();
    v.sort();
    v.pop()
}

/// The turntable's crop: the first test subject's `walking` sequence (else
/// its first), its first camera, frame 40 (or the last one).
fn view_reference(ds: &Dataset) -> Result<String, JobError> {
    let test = ds.info.subjects.iter().find(|s| s.split == "test").ok_or_else(|| {
        JobError::Usage(format!("{}: dataset.json marks no subject as split \"test\"", ds.dir.display()))
    })?;
    let seqs: Vec<_> = ds.sequences.iter().filter(|s| s.subject == test.name).collect();
    let seq = seqs
        .iter()
        .find(|s| s.name == "walking")
        .or(seqs.first())
        .ok_or_else(|| JobError::Usage(format!("{}: subject {} has no sequence", ds.dir.display(), test.name)))?;
    let cam = seq.cameras.first().map(|c| c.name.clone()).unwrap_or_else(|| "0".into());
    Ok(format!("{}/{}/{cam}/{}", seq.subject, seq.name, 40.min(seq.frames.saturating_sub(1))))
}

fn older(a: &Path, b: &Path) -> bool {
    let m = |p: &Path| std::fs::metadata(p).and_then(|m| m.modified()).ok();
    matches!((m(a), m(b)), (Some(x), Some(y)) if x < y)
}

/// `geoaware demo` (see the module docs).
pub fn run_demo(gpu: &Gpu, opts: &DemoOptions) -> Result<DemoOutput, JobError> {
    let t_all = Instant::now();
    std::fs::create_dir_all(&opts.out).map_err(|e| file_err(&opts.out, e))?;
    let out = crate::files::absolute(&opts.out);
    let say = |m: &str| {
        if !opts.quiet {
            eprintln!("demo: {m}");
        }
    };
    let mut stages = Vec::new();
    let mut pictures = Vec::new();

    // 1. The studio data.
    let data = out.join("data");
    let t = Instant::now();
    let what = if data.join("dataset.json").is_file() {
        "reused"
    } else {
        let mut set: Vec<String> = DEMO_STUDIO_SET.iter().map(|s| s.to_string()).collect();
        set.extend(opts.studio_set.iter().cloned());
        let cfg: crate::studio::config::StudioConfig = config::load(None, &set)?;
        say(&format!("rendering the studio data into {}", data.display()));
        crate::studio::run_studio(gpu, &cfg, &data, None, !opts.quiet, false).map_err(|e| file_err(&data, e))?;
        "rendered"
    };
    let sheet = out.join("data_sheet.png");
    if !sheet.exists() {
        let img = crate::studio::sheet::contact_sheet(&data, 40, None).map_err(|e| file_err(&data, e))?;
        crate::plot::save_png(&img, &sheet)?;
    }
    pictures.push(("contact sheet of the data (a training and a test subject, with skeletons)".into(), sheet));
    stages.push(StageTime {
        name: format!("studio data ({})", data.display()),
        what: what.into(),
        seconds: t.elapsed().as_secs_f64(),
    });
    let ds = Dataset::open(&data)?;

    // 2. Stage one.
    let nvs = out.join("nvs");
    let nvs_config = out.join("demo.toml");
    crate::files::write_atomic(&nvs_config, DEMO_NVS_CONFIG.as_bytes()).map_err(|e| file_err(&nvs_config, e))?;
    let mut set = vec![format!("data.root={}", toml_str(&data.display().to_string()))];
    set.extend(opts.nvs_set.iter().cloned());
    let t = Instant::now();
    say(&format!("stage one (NVS) into {}", nvs.display()));
    let st = ensure_nvs(gpu, Some(&nvs_config), &set, &nvs, opts.quiet)?;
    let nvs_cfg: TrainConfig = config::load(Some(&nvs.join(CONFIG_FILE)), &[])?;
    let nvs_steps = checkpoint_step(&nvs.join(CHECKPOINT_FILE))?;
    let l = &nvs_cfg.loss;
    let loss = match l.perceptual_file() {
        Some(_) => format!("pixel {:?} + {} x {:?} perceptual", l.pixel, l.perceptual_weight, l.perceptual_net),
        None => format!("pixel {:?} only, no perceptual weights", l.pixel),
    };
    stages.push(StageTime {
        name: format!(
            "NVS training ({nvs_steps} steps, {} x {} crops, {loss})",
            nvs_cfg.model.size, nvs_cfg.model.size
        ),
        what: st.word().into(),
        seconds: t.elapsed().as_secs_f64(),
    });
    pictures.push(("NVS loss curve".into(), nvs.join("loss.png")));
    if let Some(p) = last_preview(&nvs) {
        pictures.push(("NVS preview sheet (input, target, background, output, |error|)".into(), p));
    }

    // 3. Stage two.
    let pose_dir = out.join("pose");
    let pose_set = |extra: &[&str]| {
        let mut v: Vec<String> = DEMO_POSE_SET.iter().chain(extra).map(|s| s.to_string()).collect();
        v.extend(opts.pose_set.iter().cloned());
        v.push(format!("nvs_run={}", toml_str(&nvs.display().to_string())));
        v.push(format!("labels={}", toml_str(DEMO_LABELS)));
        v
    };
    let pset = pose_set(&[]);
    say(&format!("stage two (pose MLP on {DEMO_LABELS}) into {}", pose_dir.display()));
    let pose = ensure_pose(gpu, &ds, None, &pset, &pose_dir, OnChange::Retrain, opts.quiet)?;
    let test_subjects: Vec<String> =
        ds.info.subjects.iter().filter(|s| s.split == "test").map(|s| s.name.clone()).collect();
    let trained = pose.stage == Stage::Trained;
    stages.push(StageTime {
        name: format!("pose training ({}, {} labelled images)", pose.labels, pose.labelled_images),
        what: if trained { "trained" } else { "reused" }.into(),
        seconds: pose.train_seconds,
    });
    stages.push(StageTime {
        name: format!("pose evaluation ({})", test_subjects.join(", ")),
        what: match pose.stage {
            Stage::Reused => "reused",
            _ => "evaluated",
        }
        .into(),
        seconds: pose.seconds - pose.train_seconds,
    });
    pictures.push(("pose loss curve".into(), pose_dir.join("loss.png")));
    let baseline_dir = out.join("pose_baseline");
    let mut bset = pose_set(&DEMO_BASELINE_SET);
    bset.push("baseline=true".into());
    say(&format!("the supervised baseline on {DEMO_LABELS} into {}", baseline_dir.display()));
    let baseline = ensure_pose(gpu, &ds, None, &bset, &baseline_dir, OnChange::Retrain, opts.quiet)?;
    stages.push(StageTime {
        name: format!(
            "baseline training and evaluation ({}, {} labelled images)",
            baseline.labels, baseline.labelled_images
        ),
        what: baseline.stage.word().into(),
        seconds: baseline.seconds,
    });

    // 4. eval-nvs.
    let eval_path = nvs.join("eval_nvs.json");
    let t = Instant::now();
    let reuse = eval_path.is_file() && !older(&eval_path, &nvs.join(CHECKPOINT_FILE));
    if !reuse {
        say("eval-nvs");
        let r = crate::eval::eval_nvs(
            gpu,
            &nvs,
            None,
            DEMO_EVAL_NVS_EVERY,
            crate::eval::EvalSplit::Test,
            false,
            false,
            opts.quiet,
        )?;
        crate::eval::write_json(&r, &eval_path)?;
    }
    let text = std::fs::read_to_string(&eval_path).map_err(|e| file_err(&eval_path, e))?;
    let figures: crate::eval::NvsReport = serde_json::from_str(&text).map_err(|e| file_err(&eval_path, e))?;
    stages.push(StageTime {
        name: format!("NVS evaluation (eval-nvs, every {DEMO_EVAL_NVS_EVERY}th frame)"),
        what: if reuse { "reused" } else { "evaluated" }.into(),
        seconds: t.elapsed().as_secs_f64(),
    });

    // 5. Novel views.
    let reference = view_reference(&ds)?;
    let views = out.join("views");
    let t = Instant::now();
    let args = crate::views::RenderArgs {
        run: nvs.clone(),
        image: reference.clone(),
        blend: 1.0,
        out: views.clone(),
        ..Default::default()
    };
    let r = crate::views::render(gpu, &args)?;
    stages.push(StageTime {
        name: format!("novel views ({reference}, yaw 0..315)"),
        what: "rendered".into(),
        seconds: t.elapsed().as_secs_f64(),
    });
    pictures.push((format!("novel views of {reference} (input, background, 8 yaw angles)"), r.sheet));
    pictures.push(("turntable".into(), r.gif));

    Ok(DemoOutput {
        out,
        stages,
        total_seconds: t_all.elapsed().as_secs_f64(),
        nvs_steps,
        pose,
        baseline,
        nvs: figures,
        test_subjects,
        view_reference: reference,
        pictures,
    })
}
