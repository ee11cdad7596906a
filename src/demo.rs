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
use crate::stages::{checkpoint_step, ensure_nvs, ensure_pose, older, toml_str, OnChange, PoseRun, Stage};

pub use crate::run::config::DEMO_NVS_CONFIG;
/// The demo's label budget.
pub const DEMO_LABELS: &str = "S1:10%";
/// The demo's pose settings (before `--pose-set`): the default pose config
/// with a quarter of its steps, so that the whole demo stays short on 2 CPU
/// cores (docs/experiments.md compares 500 against 1000 steps).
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
/// The stage-one model trained long that the repository ships
/// (`models/README.md`), which the summary points at.
pub const REFERENCE_MODEL: &str = "models/studio_large";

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
        t += &format!(
            "\nA stage-one model trained far longer (30,000 steps on the studio of the paper's order) is in the \
             repository's {REFERENCE_MODEL} (models/README.md): geoaware render --run {REFERENCE_MODEL} --data {} \
             --image {} --out DIR\n",
            self.out.join("data").display(),
            self.view_reference
        );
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

/// A demo in progress: its folder, options, and the stage times and
/// pictures the summary lists.
struct Demo<'a> {
    gpu: &'a Gpu,
    opts: &'a DemoOptions,
    out: PathBuf,
    stages: Vec<StageTime>,
    pictures: Vec<(String, PathBuf)>,
}

impl Demo<'_> {
    fn say(&self, m: &str) {
        if !self.opts.quiet {
            eprintln!("demo: {m}");
        }
    }

    fn stage(&mut self, name: String, what: &str, seconds: f64) {
        self.stages.push(StageTime { name, what: what.into(), seconds });
    }

    /// 1. The studio data in `OUT/data` (rendered unless there) and its contact sheet.
    fn studio_data(&mut self) -> Result<Dataset, JobError> {
        let data = self.out.join("data");
        let t = Instant::now();
        let what = if data.join("dataset.json").is_file() {
            "reused"
        } else {
            let mut set: Vec<String> = DEMO_STUDIO_SET.iter().map(|s| s.to_string()).collect();
            set.extend(self.opts.studio_set.iter().cloned());
            let cfg: crate::studio::config::StudioConfig = config::load(None, &set)?;
            self.say(&format!("rendering the studio data into {}", data.display()));
            crate::studio::run_studio(self.gpu, &cfg, &data, None, !self.opts.quiet, false)
                .map_err(|e| file_err(&data, e))?;
            "rendered"
        };
        let sheet = self.out.join("data_sheet.png");
        if !sheet.exists() {
            let img = crate::studio::sheet::contact_sheet(&data, 40, None).map_err(|e| file_err(&data, e))?;
            crate::plot::save_png(&img, &sheet)?;
        }
        self.pictures.push(("contact sheet of the data (a training and a test subject, with skeletons)".into(), sheet));
        self.stage(format!("studio data ({})", data.display()), what, t.elapsed().as_secs_f64());
        Ok(Dataset::open(&data)?)
    }

    /// 2. Stage one in `OUT/nvs` from the built-in demo config; returns its
    /// directory and checkpoint step.
    fn stage_one(&mut self) -> Result<(PathBuf, u64), JobError> {
        let (data, nvs) = (self.out.join("data"), self.out.join("nvs"));
        let nvs_config = self.out.join("demo.toml");
        crate::files::write_atomic(&nvs_config, DEMO_NVS_CONFIG.as_bytes()).map_err(|e| file_err(&nvs_config, e))?;
        let mut set = vec![format!("data.root={}", toml_str(&data.display().to_string()))];
        set.extend(self.opts.nvs_set.iter().cloned());
        let t = Instant::now();
        self.say(&format!("stage one (NVS) into {}", nvs.display()));
        let st = ensure_nvs(self.gpu, Some(&nvs_config), &set, &nvs, self.opts.quiet)?;
        let nvs_cfg: TrainConfig = config::load(Some(&nvs.join(CONFIG_FILE)), &[])?;
        let nvs_steps = checkpoint_step(&nvs.join(CHECKPOINT_FILE))?;
        let l = &nvs_cfg.loss;
        let loss = match l.perceptual_file() {
            Some(_) => format!("pixel {:?} + {} x {:?} perceptual", l.pixel, l.perceptual_weight, l.perceptual_net),
            None => format!("pixel {:?} only, no perceptual weights", l.pixel),
        };
        let size = nvs_cfg.model.size;
        self.stage(
            format!("NVS training ({nvs_steps} steps, {size} x {size} crops, {loss})"),
            st.word(),
            t.elapsed().as_secs_f64(),
        );
        self.pictures.push(("NVS loss curve".into(), nvs.join("loss.png")));
        if let Some(p) = last_preview(&nvs) {
            self.pictures.push(("NVS preview sheet (input, target, background, output, |error|)".into(), p));
        }
        Ok((nvs, nvs_steps))
    }

    /// 3. Stage two on [`DEMO_LABELS`]: ours in `OUT/pose`, the supervised
    /// baseline in `OUT/pose_baseline`.
    fn stage_two(
        &mut self,
        ds: &Dataset,
        nvs: &Path,
        test_subjects: &[String],
    ) -> Result<(PoseRun, PoseRun), JobError> {
        let pose_set = |extra: &[&str]| {
            let mut v: Vec<String> = DEMO_POSE_SET.iter().chain(extra).map(|s| s.to_string()).collect();
            v.extend(self.opts.pose_set.iter().cloned());
            v.push(format!("nvs_run={}", toml_str(&nvs.display().to_string())));
            v.push(format!("labels={}", toml_str(DEMO_LABELS)));
            v
        };
        let pose_dir = self.out.join("pose");
        self.say(&format!("stage two (pose MLP on {DEMO_LABELS}) into {}", pose_dir.display()));
        let pose = ensure_pose(self.gpu, ds, None, &pose_set(&[]), &pose_dir, OnChange::Retrain, self.opts.quiet)?;
        let trained = pose.stage == Stage::Trained;
        let name = format!("pose training ({}, {} labelled images)", pose.labels, pose.labelled_images);
        self.stage(name, if trained { "trained" } else { "reused" }, pose.train_seconds);
        let evaluated = if pose.stage == Stage::Reused { "reused" } else { "evaluated" };
        let name = format!("pose evaluation ({})", test_subjects.join(", "));
        self.stage(name, evaluated, pose.seconds - pose.train_seconds);
        self.pictures.push(("pose loss curve".into(), pose_dir.join("loss.png")));
        let baseline_dir = self.out.join("pose_baseline");
        let mut bset = pose_set(&DEMO_BASELINE_SET);
        bset.push("baseline=true".into());
        self.say(&format!("the supervised baseline on {DEMO_LABELS} into {}", baseline_dir.display()));
        let baseline = ensure_pose(self.gpu, ds, None, &bset, &baseline_dir, OnChange::Retrain, self.opts.quiet)?;
        let name = format!(
            "baseline training and evaluation ({}, {} labelled images)",
            baseline.labels, baseline.labelled_images
        );
        self.stage(name, baseline.stage.word(), baseline.seconds);
        Ok((pose, baseline))
    }

    /// 4. `eval-nvs` of the stage-one run (reused while newer than its checkpoint).
    fn eval_nvs(&mut self, nvs: &Path) -> Result<crate::eval::NvsReport, JobError> {
        let eval_path = nvs.join("eval_nvs.json");
        let t = Instant::now();
        let reuse = eval_path.is_file() && !older(&eval_path, &nvs.join(CHECKPOINT_FILE));
        if !reuse {
            self.say("eval-nvs");
            let r = crate::eval::eval_nvs(
                self.gpu,
                nvs,
                None,
                DEMO_EVAL_NVS_EVERY,
                crate::eval::EvalSplit::Test,
                false,
                false,
                self.opts.quiet,
            )?;
            crate::eval::write_json(&r, &eval_path)?;
        }
        let text = std::fs::read_to_string(&eval_path).map_err(|e| file_err(&eval_path, e))?;
        let figures: crate::eval::NvsReport = serde_json::from_str(&text).map_err(|e| file_err(&eval_path, e))?;
        let name = format!("NVS evaluation (eval-nvs, every {DEMO_EVAL_NVS_EVERY}th frame)");
        self.stage(name, if reuse { "reused" } else { "evaluated" }, t.elapsed().as_secs_f64());
        Ok(figures)
    }

    /// 5. The turntable of a test crop in `OUT/views`; returns the crop's reference.
    fn novel_views(&mut self, ds: &Dataset, nvs: &Path) -> Result<String, JobError> {
        let reference = view_reference(ds)?;
        let t = Instant::now();
        let args = crate::views::RenderArgs {
            run: nvs.to_path_buf(),
            image: reference.clone(),
            blend: 1.0,
            out: self.out.join("views"),
            ..Default::default()
        };
        let r = crate::views::render(self.gpu, &args)?;
        self.stage(format!("novel views ({reference}, yaw 0..315)"), "rendered", t.elapsed().as_secs_f64());
        self.pictures.push((format!("novel views of {reference} (input, background, 8 yaw angles)"), r.sheet));
        self.pictures.push(("turntable".into(), r.gif));
        Ok(reference)
    }
}

/// `geoaware demo` (see the module docs).
pub fn run_demo(gpu: &Gpu, opts: &DemoOptions) -> Result<DemoOutput, JobError> {
    let t_all = Instant::now();
    let _lock = crate::files::claim_dir(&opts.out, crate::files::DirKind::Demo)?;
    let out = crate::files::absolute(&opts.out);
    let mut demo = Demo { gpu, opts, out, stages: Vec::new(), pictures: Vec::new() };
    let ds = demo.studio_data()?;
    let (nvs, nvs_steps) = demo.stage_one()?;
    let test_subjects: Vec<String> =
        ds.info.subjects.iter().filter(|s| s.split == "test").map(|s| s.name.clone()).collect();
    let (pose, baseline) = demo.stage_two(&ds, &nvs, &test_subjects)?;
    let figures = demo.eval_nvs(&nvs)?;
    let reference = demo.novel_views(&ds, &nvs)?;
    Ok(DemoOutput {
        out: demo.out,
        stages: demo.stages,
        total_seconds: t_all.elapsed().as_secs_f64(),
        nvs_steps,
        pose,
        baseline,
        nvs: figures,
        test_subjects,
        view_reference: reference,
        pictures: demo.pictures,
    })
}
