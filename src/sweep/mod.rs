//! `geoaware sweep`: the label-budget sweep of the paper's Fig. 4a (ours and
//! the supervised baseline at each budget) and, with `--ablations`, the rows
//! of its Table 1.
//!
//! # A sweep directory (`--out DIR`)
//! - `sweep_config.toml`: the resolved [`SweepConfig`];
//! - `nvs/`: the NVS run, when the config names none (`nvs_run = ""`);
//! - `ours_<slug>/`, `baseline_<slug>/`: one pose run per budget (see
//!   [`crate::pose::train`]), each with its `eval.json` (the held-out subjects);
//!   the slug of `S1:10%` is `S1_10pct`, of `S1,S5` `S1+S5`;
//! - `sweep.md`, `sweep.csv`: budget, labelled frames, labelled images, ours
//!   MPJPE / N-MPJPE / P-MPJPE, baseline MPJPE / N-MPJPE / P-MPJPE (mm);
//! - `sweep.png`: N-MPJPE against the number of labelled images (log x), one
//!   curve for ours and one for the baseline;
//! - with `--ablations`: `ablation_<row>/nvs` and `ablation_<row>/pose`
//!   (the full-model row is `ours_<slug of ablation_labels>`),
//!   `ablations.md`, `ablations.csv`;
//! - `cells.tsv`: the plan, one cell a line, and `cells/<id>.json`, the
//!   record of each finished cell ([`cells`]); with `--plan --slurm` the
//!   scripts of [`slurm`]; with `--workers`, `cells/logs/`.
//!
//! The sweep is a set of cells ([`cells`]): the in-process sweep plans them,
//! runs each in order and collects the tables; `--cell`, `--workers` and
//! Slurm run the same cells elsewhere and `--collect` gives the same bytes.
//!
//! Every stage is skipped when its outputs exist: a pose run with an
//! `eval.json` is read back, an NVS run at its final step is reused (at an
//! earlier step it is resumed), so an interrupted sweep continues where it
//! stopped. A finished run whose saved config differs from the one the sweep
//! would use now (or a pose run older than its NVS checkpoint) is an error
//! naming the run and the keys; delete it to train it again.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::config;
use crate::data::loader::Dataset;
use crate::data::sampler::parse_label_spec;
use crate::gpu::Gpu;
use crate::model::nvs::Upsampling;
use crate::plot::{self, LinePlot, Series};
use crate::pose::metrics::PoseMetrics;
use crate::pose::train::PoseConfig;
use crate::run::{file_err, JobError, TrainConfig, CHECKPOINT_FILE, CONFIG_FILE};
use crate::stages::{ensure_nvs, ensure_pose, label_counts, toml_str, OnChange, PoseRun, Stage};

pub mod cells;
pub mod slurm;
pub mod workers;
pub use cells::{collect, run_cell, CellKind, CellOutcome, Collected, Plan};

/// The rows of the paper's Table 1, in its order (keys of `ablation_rows`).
pub const ABLATION_ROWS: [&str; 7] =
    ["full", "no_appearance", "no_background", "no_3d_latent", "bilinear", "no_perceptual", "mlp_1_layer"];

/// The default `nvs_config`; when no such file exists (the binary run
/// elsewhere than the repository root) the demo config built into the binary
/// ([`DEMO_NVS_CONFIG`]) is used, copied to `DIR/demo.toml`.
pub const DEFAULT_NVS_CONFIG: &str = "configs/demo.toml";

/// A sweep's config (`configs/sweep_demo.toml`; unknown keys are errors).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SweepConfig {
    /// An existing NVS run (`geoaware train --out RUN`); empty: train one from
    /// `nvs_config` and `nvs_set` into `DIR/nvs`.
    pub nvs_run: String,
    /// The NVS config used when `nvs_run` is empty (`configs/demo.toml`).
    pub nvs_config: String,
    /// `--set` overrides of that NVS training, e.g. `["train.steps=600"]`.
    pub nvs_set: Vec<String>,
    /// Label budgets (label subset specs, see `geoaware train-pose --labels`).
    pub budgets: Vec<String>,
    /// A pose config file applied to every pose run (empty: the defaults).
    pub pose_config: String,
    /// `--set` overrides of every pose run, e.g. `["train.steps=1000"]`.
    pub pose_set: Vec<String>,
    /// The budget of the ablation rows (`S1`, as the paper's Table 1).
    pub ablation_labels: String,
    /// Which ablation rows `--ablations` trains (default: all of [`ABLATION_ROWS`]).
    pub ablation_rows: Vec<String>,
    /// The dataset of every run (empty: the NVS run's `data.root`).
    pub data_root: String,
    /// Also the control row of an untrained encoder: the pose MLP on the NVS
    /// run's architecture with freshly initialised weights (`DIR/nvs_untrained`)
    /// at every budget.
    pub untrained_row: bool,
    /// Pose seeds: every pose run once per seed (`seed=N`; the cells
    /// `<kind>_<slug>_seed<N>`), the tables then giving the mean and the
    /// standard deviation over them; empty: one run each with the pose
    /// config's own seed.
    pub pose_seeds: Vec<u64>,
    /// The resources of the Slurm scripts `--plan --slurm` writes.
    pub slurm: slurm::SlurmConfig,
}

impl Default for SweepConfig {
    fn default() -> Self {
        let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
        Self {
            nvs_run: String::new(),
            nvs_config: DEFAULT_NVS_CONFIG.into(),
            nvs_set: Vec::new(),
            budgets: s(&["all", "S1", "S1:50%", "S1:10%", "S1:5%", "S1:1%"]),
            pose_config: String::new(),
            pose_set: Vec::new(),
            ablation_labels: "S1".into(),
            ablation_rows: s(&ABLATION_ROWS),
            data_root: String::new(),
            untrained_row: true,
            pose_seeds: Vec::new(),
            slurm: slurm::SlurmConfig::default(),
        }
    }
}

fn field(field: &str, message: String) -> JobError {
    JobError::Field { field: field.into(), message }
}

impl SweepConfig {
    /// Checks the fields that need no dataset; the error names the field.
    pub fn validate(&self) -> Result<(), JobError> {
        if self.budgets.is_empty() {
            return Err(field("budgets", "is empty; list label subsets, e.g. [\"S1\", \"S1:10%\"]".into()));
        }
        let mut slugs = BTreeSet::new();
        for (i, b) in self.budgets.iter().enumerate() {
            parse_label_spec(b).map_err(|m| field(&format!("budgets[{i}]"), format!("\"{b}\": {m}")))?;
            if !slugs.insert(budget_slug(b)) {
                return Err(field(
                    &format!("budgets[{i}]"),
                    format!("\"{b}\" repeats an earlier budget (run directory {})", budget_slug(b)),
                ));
            }
        }
        for (i, seed) in self.pose_seeds.iter().enumerate() {
            if self.pose_seeds[..i].contains(seed) {
                return Err(field(&format!("pose_seeds[{i}]"), format!("{seed} is given twice")));
            }
        }
        parse_label_spec(&self.ablation_labels)
            .map_err(|m| field("ablation_labels", format!("\"{}\": {m}", self.ablation_labels)))?;
        for (i, r) in self.ablation_rows.iter().enumerate() {
            if !ABLATION_ROWS.contains(&r.as_str()) {
                return Err(field(
                    &format!("ablation_rows[{i}]"),
                    format!("unknown row \"{r}\"; the rows are {}", ABLATION_ROWS.join(", ")),
                ));
            }
        }
        if self.nvs_run.is_empty() {
            if !Path::new(&self.nvs_config).is_file() && self.nvs_config != DEFAULT_NVS_CONFIG {
                return Err(field(
                    "nvs_config",
                    format!(
                        "\"{}\" is not a file (with nvs_run empty the sweep trains an NVS run from it; run from the \
                         repository root or give a path)",
                        self.nvs_config
                    ),
                ));
            }
        } else {
            let run = Path::new(&self.nvs_run);
            for f in [CONFIG_FILE, CHECKPOINT_FILE] {
                if !run.join(f).is_file() {
                    return Err(field(
                        "nvs_run",
                        format!(
                            "{} has no {f}: give a directory written by `geoaware train` (or nvs_run = \"\" to train \
                             one into DIR/nvs)",
                            run.display()
                        ),
                    ));
                }
            }
        }
        if !self.pose_config.is_empty() && !Path::new(&self.pose_config).is_file() {
            return Err(field("pose_config", format!("\"{}\" is not a file", self.pose_config)));
        }
        if !self.data_root.is_empty() && !Path::new(&self.data_root).join("dataset.json").is_file() {
            return Err(field("data_root", format!("{} has no dataset.json", self.data_root)));
        }
        Ok(())
    }
}

/// The directory name part of a budget: `S1:10%` -> `S1_10pct`, `S1,S5` ->
/// `S1+S5`, `all` -> `all`; other characters become `_`.
pub fn budget_slug(spec: &str) -> String {
    spec.trim()
        .replace(' ', "")
        .replace('%', "pct")
        .chars()
        .map(|c| match c {
            ':' => '_',
            ',' => '+',
            c if c.is_ascii_alphanumeric() || c == '.' || c == '_' || c == '-' => c,
            _ => '_',
        })
        .collect()
}

/// Options of `geoaware sweep`.
#[derive(Clone, Debug, Default)]
pub struct SweepOptions {
    /// The sweep config (None: the built-in defaults).
    pub config: Option<PathBuf>,
    /// `--set key=value` overrides of the sweep config.
    pub overrides: Vec<String>,
    pub out: PathBuf,
    /// Also the rows of the paper's Table 1.
    pub ablations: bool,
    /// No notices on stderr.
    pub quiet: bool,
    /// The `geoaware` the plan's commands run (None: `geoaware` on PATH).
    pub binary: Option<PathBuf>,
}

impl SweepOptions {
    /// The binary the plan's commands name.
    pub fn binary(&self) -> PathBuf {
        self.binary.clone().unwrap_or_else(|| PathBuf::from("geoaware"))
    }
}

/// One budget: ours, the baseline and (with `untrained_row`) the pose MLP
/// on an untrained encoder. The mean-pose controls are in each run's
/// `report.controls`.
#[derive(Clone, Debug)]
pub struct SweepRow {
    pub budget: String,
    /// The runs of the first pose seed (of the pose config's seed without `pose_seeds`).
    pub ours: PoseRun,
    pub baseline: PoseRun,
    pub untrained: Option<PoseRun>,
    /// The runs of the other pose seeds, in `pose_seeds` order.
    pub more_seeds: Vec<SeedRuns>,
}

/// The runs of one budget at one more pose seed.
#[derive(Clone, Debug)]
pub struct SeedRuns {
    pub seed: u64,
    pub ours: PoseRun,
    pub baseline: PoseRun,
    pub untrained: Option<PoseRun>,
}

fn labelled_mean_pose(p: &PoseRun) -> Option<f64> {
    p.report.controls.get("mean_pose_labelled").map(|c| c.metrics.n_mpjpe)
}

impl SweepRow {
    /// N-MPJPE of the mean pose of this budget's labelled set (ours' report; the first seed's).
    pub fn mean_pose_labelled(&self) -> Option<f64> {
        labelled_mean_pose(&self.ours)
    }

    /// `f` of ours, the baseline and the untrained run at every seed.
    fn over_seeds(&self, f: impl Fn(&PoseRun) -> Option<f64>) -> [Vec<f64>; 3] {
        let mut v: [Vec<f64>; 3] = Default::default();
        let mut add = |o: &PoseRun, b: &PoseRun, u: &Option<PoseRun>| {
            v[0].extend(f(o));
            v[1].extend(f(b));
            v[2].extend(u.as_ref().and_then(&f));
        };
        add(&self.ours, &self.baseline, &self.untrained);
        for s in &self.more_seeds {
            add(&s.ours, &s.baseline, &s.untrained);
        }
        v
    }

    /// Every value the tables show, over the seeds.
    fn values(&self) -> RowValues {
        let m = |f: fn(&PoseMetrics) -> f64| self.over_seeds(|p| Some(f(&p.report.overall)));
        let [mean_pose, _, _] = self.over_seeds(labelled_mean_pose);
        RowValues {
            mpjpe: m(|x| x.mpjpe),
            n_mpjpe: m(|x| x.n_mpjpe),
            p_mpjpe: m(|x| x.p_mpjpe),
            orient: self.over_seeds(|p| Some(p.report.orientation.median_deg)),
            mean_pose,
        }
    }

    /// The number of pose seeds.
    pub fn seeds(&self) -> usize {
        1 + self.more_seeds.len()
    }
}

/// A row's values over its pose seeds: ours, the baseline, the untrained
/// encoder for each metric (mm; orientation in degrees), and the labelled
/// sets' mean pose.
struct RowValues {
    mpjpe: [Vec<f64>; 3],
    n_mpjpe: [Vec<f64>; 3],
    p_mpjpe: [Vec<f64>; 3],
    orient: [Vec<f64>; 3],
    mean_pose: Vec<f64>,
}

/// Mean and (sample) standard deviation.
fn mean_sd(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = if v.len() > 1 { v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0) } else { 0.0 };
    (m, var.sqrt())
}

/// A table cell of values over seeds: the value for one, `mean ± sd` for more, `-` for none.
fn over(v: &[f64]) -> String {
    match v.len() {
        0 => "-".into(),
        1 => mm(v[0]),
        _ => {
            let (m, sd) = mean_sd(v);
            format!("{} ± {}", mm(m), mm(sd))
        }
    }
}

/// One row of the ablation table.
#[derive(Clone, Debug)]
pub struct AblationRow {
    /// One of [`ABLATION_ROWS`].
    pub key: String,
    /// The row's name in the table.
    pub name: String,
    /// The NVS run its pose MLP reads.
    pub nvs_run: PathBuf,
    /// The pose run and its metrics, or the error that stopped the row.
    pub result: Result<PoseRun, String>,
    /// The paper's (N-MPJPE, P-MPJPE) for this row (Table 1, UNet).
    pub paper: (f64, f64),
    /// Why the row is what it is (e.g. "equals the full model: ...").
    pub note: String,
    /// The row's switch changes nothing: its numbers are the full model's.
    pub same_as_full: bool,
}

impl AblationRow {
    /// A row of `key` on `nvs_run`, not run yet.
    pub fn new(key: &str, nvs_run: PathBuf) -> Self {
        Self {
            key: key.into(),
            name: ablation_name(key).into(),
            nvs_run,
            result: Err(String::new()),
            paper: paper_row(key),
            note: String::new(),
            same_as_full: false,
        }
    }
}

/// What a sweep wrote and measured.
#[derive(Clone, Debug)]
pub struct SweepOutput {
    pub nvs_run: PathBuf,
    pub nvs_stage: Stage,
    pub rows: Vec<SweepRow>,
    /// Empty without `--ablations`.
    pub ablations: Vec<AblationRow>,
    /// `sweep.md`'s table.
    pub markdown: String,
    /// `ablations.md`'s table (empty without `--ablations`).
    pub ablation_markdown: String,
    /// The files written (tables and plot).
    pub files: Vec<PathBuf>,
}

impl SweepOutput {
    /// The ablation rows that failed, as `key: error`.
    pub fn failed(&self) -> Vec<String> {
        self.ablations.iter().filter_map(|r| r.result.as_ref().err().map(|e| format!("{}: {e}", r.key))).collect()
    }
}

fn write_text(path: &Path, text: &str) -> Result<(), JobError> {
    crate::files::write_atomic(path, text.as_bytes()).map_err(|e| file_err(path, e))
}

fn mm(v: f64) -> String {
    format!("{v:.1}")
}

/// `geoaware sweep` (see the module docs): plan, every cell in this
/// process, collect.
pub fn run_sweep(gpu: &Gpu, opts: &SweepOptions) -> Result<SweepOutput, JobError> {
    let cfg: SweepConfig = config::load(opts.config.as_deref(), &opts.overrides)?;
    cfg.validate()?;
    let _lock = crate::files::claim_dir(&opts.out, crate::files::DirKind::Sweep)?;
    let plan = Plan::new(&cfg, &opts.out, opts.ablations)?;
    plan.write(&opts.binary())?;
    let poses = plan.cells.iter().filter(|c| matches!(c.kind, CellKind::Pose { .. })).count();
    let mut outcomes: Vec<CellOutcome> = Vec::new();
    let mut k = 0;
    for c in &plan.cells {
        let o = run_cell(gpu, &plan, &c.id, opts.quiet)?;
        if let (CellKind::Pose { .. }, Some(r)) = (&c.kind, &o.pose) {
            k += 1;
            say(
                opts.quiet,
                format!(
                    "[{k}/{poses}] {}: {} ({} labelled images) in {:.1} s: MPJPE {:.1}, N-MPJPE {:.1}, P-MPJPE {:.1} mm",
                    c.what,
                    r.stage.word(),
                    r.labelled_images,
                    r.seconds,
                    r.report.overall.mpjpe,
                    r.report.overall.n_mpjpe,
                    r.report.overall.p_mpjpe
                ),
            );
        }
        outcomes.push(o);
    }
    let mut col = collect(&plan)?;
    // What this call did to each run (collect reads them all back as reused).
    let fresh = |p: &mut PoseRun| {
        if let Some(r) = outcomes.iter().filter_map(|o| o.pose.as_ref()).find(|r| r.dir == p.dir) {
            *p = r.clone();
        }
    };
    for r in &mut col.rows {
        fresh(&mut r.ours);
        fresh(&mut r.baseline);
        if let Some(u) = r.untrained.as_mut() {
            fresh(u);
        }
        for m in &mut r.more_seeds {
            fresh(&mut m.ours);
            fresh(&mut m.baseline);
            if let Some(u) = m.untrained.as_mut() {
                fresh(u);
            }
        }
    }
    for a in &mut col.ablations {
        if let Ok(p) = a.result.as_mut() {
            fresh(p);
        }
    }
    let nvs_stage = outcomes.iter().find(|o| o.id == "stage1").map(|o| o.stage).unwrap_or(Stage::Reused);
    let (markdown, ablation_markdown, files) = write_tables(&plan, &col)?;
    Ok(SweepOutput {
        nvs_run: plan.nvs_dir(),
        nvs_stage,
        rows: col.rows,
        ablations: col.ablations,
        markdown,
        ablation_markdown,
        files,
    })
}

/// `geoaware sweep --plan`: resolves the config, checks every budget, and
/// writes `cells.tsv` and `sweep_config.toml` (with `slurm`, the Slurm
/// scripts too); trains nothing.
pub fn plan_sweep(opts: &SweepOptions, slurm: bool) -> Result<Plan, JobError> {
    let cfg: SweepConfig = config::load(opts.config.as_deref(), &opts.overrides)?;
    cfg.validate()?;
    let _lock = crate::files::claim_dir(&opts.out, crate::files::DirKind::Sweep)?;
    let plan = Plan::new(&cfg, &opts.out, opts.ablations)?;
    plan.write(&opts.binary())?;
    if slurm {
        slurm::write_scripts(&plan, &opts.binary())?;
    }
    Ok(plan)
}

/// `geoaware sweep --out DIR --collect`: the tables of the finished cells.
/// Fails naming the missing cells unless `partial` (then the rows of the
/// finished ones are written).
pub fn collect_sweep(out: &Path, partial: bool) -> Result<(SweepOutput, Vec<String>), JobError> {
    let plan = Plan::load(out)?;
    let _lock = crate::files::claim_dir(&plan.out, crate::files::DirKind::Sweep)?;
    let col = collect(&plan)?;
    if !col.missing.is_empty() && !partial {
        return Err(JobError::Usage(format!(
            "{} of {} cells have not finished: {} (run them with geoaware sweep --out {} --cell ID, or collect \
             what is there with --partial)",
            col.missing.len(),
            plan.cells.len(),
            col.missing.join(", "),
            plan.out.display()
        )));
    }
    if col.rows.is_empty() {
        return Err(JobError::Usage(format!(
            "no budget of {} has both its ours and baseline cells finished; nothing to tabulate",
            plan.out.display()
        )));
    }
    let (markdown, ablation_markdown, files) = write_tables(&plan, &col)?;
    let missing = col.missing.clone();
    let out = SweepOutput {
        nvs_run: plan.nvs_dir(),
        nvs_stage: Stage::Reused,
        rows: col.rows,
        ablations: col.ablations,
        markdown,
        ablation_markdown,
        files,
    };
    Ok((out, missing))
}

/// Writes `sweep.md`, `sweep.csv`, `sweep.png` (and the ablation tables);
/// paths inside the sweep directory are written relative to it, so the same
/// cells give the same bytes wherever the directory is.
fn write_tables(plan: &Plan, col: &Collected) -> Result<(String, String, Vec<PathBuf>), JobError> {
    let out = &plan.out;
    let rel = |p: &Path| cells::relative(out, p);
    let root = plan.dataset()?.dir.clone();
    let markdown = sweep_markdown(&col.rows);
    let md = format!(
        "# Label-budget sweep\n\nNVS run: `{}`; dataset: `{}`; test frames: {} (every camera of the held-out \
         subjects' frames at the pose config's fps); mm.\n\n{markdown}\n![N-MPJPE against labelled images](sweep.png)\n",
        rel(&plan.nvs_dir()),
        root.display(),
        col.rows.first().map(|r| r.ours.report.overall.frames).unwrap_or(0)
    );
    write_text(&out.join("sweep.md"), &md)?;
    write_text(&out.join("sweep.csv"), &sweep_csv(&col.rows))?;
    let png = out.join("sweep.png");
    plot::save_png(&sweep_plot(&col.rows).render(900, 560), &png)?;
    let mut files = vec![out.join("sweep.md"), out.join("sweep.csv"), png];
    let mut ablation_markdown = String::new();
    if plan.ablations {
        ablation_markdown = ablation_table(&col.ablations);
        let md = format!(
            "# Ablations (paper Table 1)\n\nLabels: `{}`; NVS runs trained with the base run's config (`{}`) and one \
             switch each; mm. Paper: UNet, no rotation augmentation.\n\n{ablation_markdown}",
            plan.cfg.ablation_labels,
            rel(&plan.nvs_dir().join(CONFIG_FILE))
        );
        write_text(&out.join("ablations.md"), &md)?;
        write_text(&out.join("ablations.csv"), &ablation_csv(&col.ablations, out))?;
        files.extend([out.join("ablations.md"), out.join("ablations.csv")]);
    }
    Ok((markdown, ablation_markdown, files))
}

fn say(quiet: bool, m: String) {
    if !quiet {
        eprintln!("{m}");
    }
}

/// The pose runs of a sweep: its pose config file and the overrides of each run.
struct PoseSets<'a> {
    cfg: &'a SweepConfig,
    file: Option<PathBuf>,
}

impl PoseSets<'_> {
    /// The `--set` overrides of a pose run on `nvs` with `labels`.
    fn overrides(&self, nvs: &Path, labels: &str, baseline: bool, extra: &[&str]) -> Vec<String> {
        let mut v = self.cfg.pose_set.clone();
        v.push(format!("nvs_run={}", toml_str(&nvs.display().to_string())));
        v.push(format!("labels={}", toml_str(labels)));
        if !self.cfg.data_root.is_empty() {
            v.push(format!("data_root={}", toml_str(&self.cfg.data_root)));
        }
        v.push(format!("baseline={baseline}"));
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    }

    /// Every budget (and the ablations' labels) must exist in the dataset
    /// before anything trains; the error names the config key.
    fn check_budgets(&self, ds: &Dataset, nvs_dir: &Path, ablations: bool) -> Result<(), JobError> {
        let counts = |labels: &str| -> Result<(usize, usize), JobError> {
            let pc: PoseConfig = config::load(self.file.as_deref(), &self.overrides(nvs_dir, labels, false, &[]))?;
            label_counts(ds, &pc)
        };
        for (i, b) in self.cfg.budgets.iter().enumerate() {
            counts(b).map_err(|e| match e {
                JobError::Field { message, .. } => field(&format!("budgets[{i}]"), format!("\"{b}\": {message}")),
                e => e,
            })?;
        }
        if ablations {
            counts(&self.cfg.ablation_labels).map_err(|e| match e {
                JobError::Field { message, .. } => field("ablation_labels", message),
                e => e,
            })?;
        }
        Ok(())
    }
}

/// The sweep's Markdown table: per budget ours, the baseline, and the
/// controls (the mean pose of the labelled set; the untrained encoder when
/// trained), then the mean pose of all training subjects below.
pub fn sweep_markdown(rows: &[SweepRow]) -> String {
    let untrained = rows.iter().any(|r| r.untrained.is_some());
    let mut t = String::from(
        "| budget | labelled frames | labelled images | ours MPJPE | ours N-MPJPE | ours P-MPJPE | ours orient. deg | \
         baseline MPJPE | baseline N-MPJPE | baseline P-MPJPE | baseline orient. deg | mean pose N-MPJPE |",
    );
    t += if untrained { " untrained encoder N-MPJPE |\n" } else { "\n" };
    t += "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|";
    t += if untrained { "---:|\n" } else { "\n" };
    for r in rows {
        let v = r.values();
        t += &format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            r.budget,
            r.ours.labelled_frames,
            r.ours.labelled_images,
            over(&v.mpjpe[0]),
            over(&v.n_mpjpe[0]),
            over(&v.p_mpjpe[0]),
            over(&v.orient[0]),
            over(&v.mpjpe[1]),
            over(&v.n_mpjpe[1]),
            over(&v.p_mpjpe[1]),
            over(&v.orient[1]),
            over(&v.mean_pose)
        );
        if untrained {
            t += &format!(" {} |", over(&v.n_mpjpe[2]));
        }
        t += "\n";
    }
    let n_means = |r: &SweepRow| {
        let [o, b, _] = r.over_seeds(|p| Some(p.report.overall.n_mpjpe));
        (mean_sd(&o), mean_sd(&b))
    };
    let better = rows.iter().filter(|r| n_means(r).0 .0 < n_means(r).1 .0).count();
    t += &format!("\nOurs has the lower N-MPJPE at {better} of {} budgets.", rows.len());
    let seeds = rows.iter().map(SweepRow::seeds).max().unwrap_or(1);
    if seeds > 1 {
        let clear = rows
            .iter()
            .filter(|r| {
                let ((o, os), (b, bs)) = n_means(r);
                o + os < b - bs
            })
            .count();
        t += &format!(
            " Each cell is the mean ± the standard deviation over {seeds} pose seeds (each draws its own labelled \
             images); ours is lower by more than the two deviations together at {clear}."
        );
    }
    if let Some(c) = rows.first().and_then(|r| r.ours.report.controls.get("mean_pose_train")) {
        t += &format!(
            " Controls: the mean pose of all training subjects gives MPJPE {}, N-MPJPE {}, P-MPJPE {} mm; \
             \"mean pose\" is the mean of each budget's labelled poses; \"orient.\" is the median angle of the \
             rotation P-MPJPE's alignment removes (a constant pose: about 90).",
            mm(c.metrics.mpjpe),
            mm(c.metrics.n_mpjpe),
            mm(c.metrics.p_mpjpe)
        );
    }
    t += "\n";
    t
}

/// The sweep's CSV (header + one line per budget, mm with 3 decimals; with
/// several pose seeds the means, and three more columns: the number of seeds
/// and the standard deviations of ours' and the baseline's N-MPJPE).
pub fn sweep_csv(rows: &[SweepRow]) -> String {
    let seeds = rows.iter().map(SweepRow::seeds).max().unwrap_or(1) > 1;
    let mut t = String::from(
        "budget,labelled_frames,labelled_images,ours_mpjpe,ours_n_mpjpe,ours_p_mpjpe,baseline_mpjpe,baseline_n_mpjpe,\
         baseline_p_mpjpe,ours_orientation_median_deg,baseline_orientation_median_deg,mean_pose_labelled_n_mpjpe,\
         mean_pose_train_n_mpjpe,untrained_n_mpjpe",
    );
    t += if seeds { ",pose_seeds,ours_n_mpjpe_sd,baseline_n_mpjpe_sd\n" } else { "\n" };
    let opt = |v: &[f64]| if v.is_empty() { String::new() } else { format!("{:.3}", mean_sd(v).0) };
    for r in rows {
        let v = r.values();
        let mean = |v: &[f64]| mean_sd(v).0;
        t += &format!(
            "{},{},{},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{},{},{}",
            csv_field(&r.budget),
            r.ours.labelled_frames,
            r.ours.labelled_images,
            mean(&v.mpjpe[0]),
            mean(&v.n_mpjpe[0]),
            mean(&v.p_mpjpe[0]),
            mean(&v.mpjpe[1]),
            mean(&v.n_mpjpe[1]),
            mean(&v.p_mpjpe[1]),
            mean(&v.orient[0]),
            mean(&v.orient[1]),
            opt(&v.mean_pose),
            r.ours
                .report
                .controls
                .get("mean_pose_train")
                .map(|c| format!("{:.3}", c.metrics.n_mpjpe))
                .unwrap_or_default(),
            opt(&v.n_mpjpe[2])
        );
        if seeds {
            t += &format!(",{},{:.3},{:.3}", r.seeds(), mean_sd(&v.n_mpjpe[0]).1, mean_sd(&v.n_mpjpe[1]).1);
        }
        t += "\n";
    }
    t
}

/// Quotes a CSV field when it holds a comma, a quote or a line break.
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// N-MPJPE against the number of labelled images, log x (the paper's Fig. 4a).
pub fn sweep_plot(rows: &[SweepRow]) -> LinePlot {
    let pal = plot::default_palette();
    // One curve: N-MPJPE `f(row)` against the row's labelled images (rows without a value skipped).
    let series = |name: &str, color, f: &dyn Fn(&SweepRow) -> Option<f64>| {
        let mut points: Vec<(f64, f64)> =
            rows.iter().filter_map(|r| f(r).map(|y| (r.ours.labelled_images as f64, y))).collect();
        points.sort_by(|a, b| a.0.total_cmp(&b.0));
        Series { name: name.into(), points, color, markers: true }
    };
    LinePlot {
        title: "N-MPJPE against labelled images (cf. paper Fig. 4a)".into(),
        x_label: "labelled images (log scale)".into(),
        y_label: "N-MPJPE (mm)".into(),
        log_x: true,
        log_y: false,
        series: {
            // Means over the pose seeds.
            let n = |r: &SweepRow, k: usize| {
                let v = r.over_seeds(|p| Some(p.report.overall.n_mpjpe));
                (!v[k].is_empty()).then(|| mean_sd(&v[k]).0)
            };
            let mean_pose = |r: &SweepRow| {
                let v = r.over_seeds(labelled_mean_pose);
                (!v[0].is_empty()).then(|| mean_sd(&v[0]).0)
            };
            let mut v = vec![
                series("ours", pal[0], &|r| n(r, 0)),
                series("baseline", pal[1], &|r| n(r, 1)),
                series("mean pose (control)", pal[2], &mean_pose),
            ];
            if rows.iter().any(|r| r.untrained.is_some()) {
                v.push(series("untrained encoder (control)", pal[3], &|r| n(r, 2)));
            }
            v
        },
    }
}

/// What the ablation rows share.
struct AblationCtx<'a> {
    gpu: &'a Gpu,
    ds: &'a Dataset,
    out: &'a Path,
    nvs_dir: &'a Path,
    nvs_cfg: &'a TrainConfig,
    data_root: &'a str,
    pose_file: Option<&'a Path>,
    quiet: bool,
}

/// The name of an ablation row in the table (`bilinear` on a bilinear base
/// is renamed by the row itself).
fn ablation_name(key: &str) -> &'static str {
    match key {
        "full" => "full model",
        "no_appearance" => "no appearance space",
        "no_background" => "no background handling",
        "no_3d_latent" => "no 3D latent",
        "bilinear" => "bilinear upsampling only",
        "no_perceptual" => "no perceptual loss",
        "mlp_1_layer" => "F with 1 hidden layer",
        _ => "?",
    }
}

/// The paper's Table 1 (UNet): (N-MPJPE, P-MPJPE) per row key.
fn paper_row(key: &str) -> (f64, f64) {
    match key {
        "full" => (145.6, 112.2),
        "no_appearance" => (159.0, 117.1),
        "no_background" => (159.6, 124.6),
        "no_3d_latent" => (191.7, 139.0),
        "bilinear" => (149.2, 114.1),
        "no_perceptual" => (154.1, 118.7),
        "mlp_1_layer" => (157.4, 121.9),
        _ => (f64::NAN, f64::NAN),
    }
}

impl AblationCtx<'_> {
    /// One row: its NVS run (trained with one switch) and pose run, or the
    /// full model's numbers where the switch changes nothing.
    fn row(
        &self,
        key: &str,
        full: &Result<PoseRun, String>,
        pose_overrides: impl Fn(&Path, &[&str]) -> Vec<String>,
    ) -> AblationRow {
        let base = self.nvs_cfg;
        let mut row = AblationRow::new(key, self.nvs_dir.into());
        let (name, nvs_switch): (&str, Option<String>) = match key {
            "full" => ("full model", None),
            "no_appearance" => ("no appearance space", Some("model.appearance=0".into())),
            "no_background" => ("no background handling", Some("model.background=\"none\"".into())),
            "no_3d_latent" => ("no 3D latent", Some("model.no_3d_latent=true".into())),
            "bilinear" if base.model.upsampling == Upsampling::Bilinear => {
                row.note = "the base already upsamples bilinearly (the authors' code), so the full row is the \
                            paper's bilinear ablation and this row trains the paper text's decoder (bilinear, then \
                            transposed convolutions), the paper's full model: read its difference with the sign \
                            reversed"
                    .into();
                row.paper = paper_row("full");
                (
                    "transposed upsampling (paper's decoder)",
                    Some("model.upsampling=\"bilinear_then_transposed\"".into()),
                )
            }
            "bilinear" => ("bilinear upsampling only", Some("model.upsampling=\"bilinear\"".into())),
            "no_perceptual" => ("no perceptual loss", Some("loss.perceptual_weight=0".into())),
            "mlp_1_layer" => ("F with 1 hidden layer", None),
            _ => ("?", None),
        };
        debug_assert!(key == "bilinear" || name == ablation_name(key));
        row.name = name.into();
        if key == "no_perceptual" && base.loss.perceptual_file().is_none() {
            row.note = "equals the full model: the base has no perceptual term (loss.perceptual_weights is empty or \
                        loss.perceptual_weight is 0)"
                .into();
            row.result = full.clone();
            row.same_as_full = true;
            return row;
        }
        let result = match (key, nvs_switch) {
            ("full", _) => full.clone(),
            ("mlp_1_layer", _) => {
                let dir = self.out.join("ablation_mlp_1_layer").join("pose");
                ensure_pose(
                    self.gpu,
                    self.ds,
                    self.pose_file,
                    &pose_overrides(self.nvs_dir, &["mlp.layers=1"]),
                    &dir,
                    OnChange::Error,
                    self.quiet,
                )
                .map_err(|e| e.to_string())
            }
            (_, Some(switch)) => match self.nvs_row(key, &switch, &mut row, &pose_overrides) {
                Ok(Some(r)) => Ok(r),
                Ok(None) => {
                    row.same_as_full = true;
                    full.clone()
                }
                Err(e) => Err(e),
            },
            _ => Err(format!("unknown ablation row '{key}'")),
        };
        row.result = result;
        row
    }

    /// The row of an NVS switch: its own NVS run and pose run, or `None` when
    /// the base config already has the switch (the row is the full model's).
    fn nvs_row(
        &self,
        key: &str,
        switch: &str,
        row: &mut AblationRow,
        pose_overrides: &impl Fn(&Path, &[&str]) -> Vec<String>,
    ) -> Result<Option<PoseRun>, String> {
        let base_file = self.nvs_dir.join(CONFIG_FILE);
        let mut set = Vec::new();
        if !self.data_root.is_empty() {
            set.push(format!("data.root={}", toml_str(self.data_root)));
        }
        let base: TrainConfig = config::load(Some(&base_file), &set).map_err(|e| e.to_string())?;
        set.push(switch.to_string());
        // A switch the base already has: the row is the full model's.
        if let Ok(ablated) = config::load::<TrainConfig>(Some(&base_file), &set) {
            if ablated == base {
                row.note = format!("equals the full model: the base config already has {switch}");
                return Ok(None);
            }
        }
        let dir = self.out.join(format!("ablation_{key}"));
        let nvs = dir.join("nvs");
        if !self.quiet {
            eprintln!("ablation {key}: NVS run {} ({switch})", nvs.display());
        }
        ensure_nvs(self.gpu, Some(&base_file), &set, &nvs, self.quiet).map_err(|e| e.to_string())?;
        row.nvs_run = nvs.clone();
        ensure_pose(
            self.gpu,
            self.ds,
            self.pose_file,
            &pose_overrides(&nvs, &[]),
            &dir.join("pose"),
            OnChange::Error,
            self.quiet,
        )
        .map(Some)
        .map_err(|e| e.to_string())
    }
}

fn metrics_of(r: &AblationRow) -> Option<PoseMetrics> {
    r.result.as_ref().ok().map(|p| p.report.overall)
}

/// The ablation Markdown table: N-MPJPE, P-MPJPE, MPJPE, the difference in
/// N-MPJPE to the full row, the paper's numbers and a note.
pub fn ablation_table(rows: &[AblationRow]) -> String {
    let full = rows.iter().find(|r| r.key == "full").and_then(metrics_of);
    let mut t = String::from(
        "| row | N-MPJPE | P-MPJPE | MPJPE | N-MPJPE - full | paper N-MPJPE | paper P-MPJPE | note |\n\
         |---|---:|---:|---:|---:|---:|---:|---|\n",
    );
    for r in rows {
        let (n, p, m, d) = match metrics_of(r) {
            Some(x) => (
                mm(x.n_mpjpe),
                mm(x.p_mpjpe),
                mm(x.mpjpe),
                full.map(|f| format!("{:+.1}", x.n_mpjpe - f.n_mpjpe)).unwrap_or_default(),
            ),
            None => ("failed".into(), String::new(), String::new(), String::new()),
        };
        let note = match &r.result {
            Err(e) => format!("failed: {}", e.replace('|', "/").replace('\n', " ")),
            Ok(_) => r.note.clone(),
        };
        t += &format!("| {} | {n} | {p} | {m} | {d} | {} | {} | {note} |\n", r.name, mm(r.paper.0), mm(r.paper.1));
    }
    t
}

/// The ablation CSV (header + one line per row; empty numbers for a failed row).
pub fn ablation_csv(rows: &[AblationRow], out: &Path) -> String {
    let rel = |p: &Path| cells::relative(out, p);
    let mut t = String::from("row,name,mpjpe,n_mpjpe,p_mpjpe,paper_n_mpjpe,paper_p_mpjpe,nvs_run,pose_run,note\n");
    for r in rows {
        let (nums, pose_run) = match &r.result {
            Ok(p) => {
                let m = p.report.overall;
                (format!("{:.3},{:.3},{:.3}", m.mpjpe, m.n_mpjpe, m.p_mpjpe), rel(&p.dir))
            }
            Err(_) => (",,".into(), String::new()),
        };
        let note = match &r.result {
            Err(e) => format!("failed: {e}"),
            Ok(_) => r.note.clone(),
        };
        t += &format!(
            "{},{},{nums},{:.1},{:.1},{},{},{}\n",
            r.key,
            csv_field(&r.name),
            r.paper.0,
            r.paper.1,
            csv_field(&rel(&r.nvs_run)),
            csv_field(&pose_run),
            csv_field(&note)
        );
    }
    t
}
