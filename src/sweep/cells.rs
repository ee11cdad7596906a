//! A sweep as a set of cells: `--plan` writes them down (`cells.tsv`), each
//! runs on its own (`--cell ID`, in any process, on any node), and
//! `--collect` builds the tables from the finished ones. The in-process
//! sweep is the same three steps in one process.
//!
//! # Cells
//! - `stage1`: the sweep's NVS run (`DIR/nvs`) when the config names none,
//!   and the untrained-encoder run beside it (`DIR/nvs_untrained`);
//!   `untrained` writes only the latter when the config names an NVS run;
//! - `ours_<slug>`, `baseline_<slug>`, `untrained_<slug>`: one pose run per
//!   budget (`DIR/<id>`), after `stage1` (or `untrained`);
//! - `ablation_<row>` (with `--ablations`): the row's NVS run and pose run
//!   (`DIR/ablation_<row>/`); the full row is `ours_<slug of ablation_labels>`.
//!
//! A cell that finished writes `DIR/cells/<id>.json` last (atomically), so a
//! cell killed mid-way has no record; run again, its runs are reused where
//! finished and resumed (stage one, bit for bit) or trained again where not.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::{budget_slug, field, say, write_text, AblationCtx, AblationRow, PoseSets, SweepConfig, ABLATION_ROWS};
use crate::config;
use crate::data::loader::Dataset;
use crate::gpu::Gpu;
use crate::pose::metrics::PoseReport;
use crate::run::config::DEMO_NVS_CONFIG;
use crate::run::load::write_untrained_run;
use crate::run::{file_err, JobError, TrainConfig, CONFIG_FILE};
use crate::stages::{ensure_nvs, ensure_pose, toml_str, OnChange, PoseRun, Stage, EVAL_FILE};

/// The plan's table: one cell a line, `id`, `after` (ids, comma-separated,
/// `-` for none), `what`, `command`.
pub const PLAN_FILE: &str = "cells.tsv";
/// The folder of the finished cells' records.
pub const CELLS_DIR: &str = "cells";
/// The resolved sweep config of a planned sweep.
pub const CONFIG_NAME: &str = "sweep_config.toml";

/// What a cell does.
#[derive(Clone, Debug, PartialEq)]
pub enum CellKind {
    /// Stage one into `DIR/nvs` (and the untrained run, when asked for).
    Stage1,
    /// The untrained-encoder run only (the config names an NVS run).
    Untrained,
    /// A pose run: `kind` is ours, baseline or untrained; `seed` its pose
    /// seed (None: the pose config's).
    Pose { kind: &'static str, budget: String, seed: Option<u64> },
    /// An ablation row (one of [`ABLATION_ROWS`] but `full`).
    Ablation { key: String },
}

/// One unit of a sweep's work.
#[derive(Clone, Debug, PartialEq)]
pub struct Cell {
    /// Stable across plans of the same config.
    pub id: String,
    /// In words, for the table and the logs.
    pub what: String,
    /// The cells whose outputs it reads.
    pub after: Vec<String>,
    pub kind: CellKind,
}

/// The cells of a sweep config, in an order that runs each after the cells
/// it reads: stage one first, then the budgets (ours, baseline, untrained
/// each), then the ablation rows.
pub fn plan_cells(cfg: &SweepConfig, ablations: bool) -> Vec<Cell> {
    let mut cells = Vec::new();
    let mut first = Vec::new();
    if cfg.nvs_run.is_empty() {
        cells.push(Cell {
            id: "stage1".into(),
            what: "stage one: the NVS run nvs/".to_string()
                + if cfg.untrained_row { " and the untrained run nvs_untrained/" } else { "" },
            after: vec![],
            kind: CellKind::Stage1,
        });
        first.push("stage1".to_string());
    } else if cfg.untrained_row {
        cells.push(Cell {
            id: "untrained".into(),
            what: "the untrained run nvs_untrained/".into(),
            after: vec![],
            kind: CellKind::Untrained,
        });
    }
    let untrained_after: Vec<String> =
        if cfg.nvs_run.is_empty() { first.clone() } else { vec!["untrained".to_string()] };
    let pose = |kind: &'static str, b: &str, seed: Option<u64>| {
        let after = if kind == "untrained" { untrained_after.clone() } else { first.clone() };
        let mut what = match kind {
            "ours" => format!("ours at {b}: the pose MLP on the NVS encoder"),
            "baseline" => format!("the supervised baseline at {b}"),
            _ => format!("the pose MLP on the untrained encoder at {b}"),
        };
        let mut id = format!("{kind}_{}", budget_slug(b));
        if let Some(s) = seed {
            id += &format!("_seed{s}");
            what += &format!(", pose seed {s}");
        }
        Cell { id, what, after, kind: CellKind::Pose { kind, budget: b.into(), seed } }
    };
    for b in &cfg.budgets {
        for seed in pose_seeds(cfg) {
            cells.push(pose("ours", b, seed));
            cells.push(pose("baseline", b, seed));
            if cfg.untrained_row {
                cells.push(pose("untrained", b, seed));
            }
        }
    }
    if ablations {
        let full = pose("ours", &cfg.ablation_labels, None);
        if !cells.iter().any(|c| c.id == full.id) {
            cells.push(full);
        }
        for key in ABLATION_ROWS.iter().filter(|k| **k != "full" && cfg.ablation_rows.iter().any(|r| r == *k)) {
            cells.push(Cell {
                id: format!("ablation_{key}"),
                what: format!("ablation row {key} at {}", cfg.ablation_labels),
                after: first.clone(),
                kind: CellKind::Ablation { key: key.to_string() },
            });
        }
    }
    cells
}

/// The pose seeds of a config: `[None]` (the pose config's own) without `pose_seeds`.
pub fn pose_seeds(cfg: &SweepConfig) -> Vec<Option<u64>> {
    if cfg.pose_seeds.is_empty() {
        vec![None]
    } else {
        cfg.pose_seeds.iter().map(|&s| Some(s)).collect()
    }
}

/// The id of a pose cell.
pub fn pose_id(kind: &str, budget: &str, seed: Option<u64>) -> String {
    match seed {
        None => format!("{kind}_{}", budget_slug(budget)),
        Some(s) => format!("{kind}_{}_seed{s}", budget_slug(budget)),
    }
}

/// A planned sweep: its resolved config and cells.
#[derive(Clone, Debug)]
pub struct Plan {
    pub cfg: SweepConfig,
    pub ablations: bool,
    pub cells: Vec<Cell>,
    /// The sweep directory (absolute).
    pub out: PathBuf,
    /// A fingerprint of the resolved config (the cells' records carry it).
    pub config_hash: String,
}

/// FNV-1a of `text`, as 16 hex digits (stable across builds).
fn fingerprint(text: &str) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// The fingerprint of what a cell computes: the config but the lists of
/// budgets and ablation rows (which say which cells exist, not what one
/// computes) and the Slurm resources, so that adding a budget or moving a
/// sweep to other resources keeps the finished cells.
fn config_hash(cfg: &SweepConfig) -> String {
    let c = SweepConfig { slurm: Default::default(), budgets: Vec::new(), ablation_rows: Vec::new(), ..cfg.clone() };
    fingerprint(&config::to_toml(&c))
}

const PLAN_HEADER: &str = "# geoaware sweep plan";

impl Plan {
    /// Resolves `cfg` for `out` (paths made absolute; the built-in demo
    /// config copied to `DIR/demo.toml` when `nvs_config` is the default and
    /// absent), checks every budget against the dataset, and plans its cells.
    pub fn new(cfg: &SweepConfig, out: &Path, ablations: bool) -> Result<Self, JobError> {
        cfg.validate()?;
        let out = crate::files::absolute(out);
        let mut cfg = cfg.clone();
        let abs = |s: &str| crate::files::absolute(Path::new(s)).display().to_string();
        for p in [&mut cfg.data_root, &mut cfg.nvs_run, &mut cfg.pose_config] {
            if !p.is_empty() {
                *p = abs(p);
            }
        }
        if cfg.nvs_run.is_empty() {
            if Path::new(&cfg.nvs_config).is_file() {
                cfg.nvs_config = abs(&cfg.nvs_config);
            } else {
                // The default config, absent here: the copy built into the binary.
                std::fs::create_dir_all(&out).map_err(|e| file_err(&out, e))?;
                let file = out.join("demo.toml");
                crate::files::write_atomic(&file, DEMO_NVS_CONFIG.as_bytes()).map_err(|e| file_err(&file, e))?;
                cfg.nvs_config = file.display().to_string();
            }
        }
        let plan = Plan { cells: plan_cells(&cfg, ablations), config_hash: config_hash(&cfg), cfg, ablations, out };
        let ds = plan.dataset()?;
        plan.sets().check_budgets(&ds, &plan.nvs_dir(), ablations)?;
        Ok(plan)
    }

    /// Writes `sweep_config.toml` and `cells.tsv` (the command of each cell
    /// runs `binary`).
    pub fn write(&self, binary: &Path) -> Result<(), JobError> {
        write_text(&self.out.join(CONFIG_NAME), &config::to_toml(&self.cfg))?;
        let mut t = format!(
            "{PLAN_HEADER} (ablations={}, config {})\nid\tafter\twhat\tcommand\n",
            self.ablations, self.config_hash
        );
        for c in &self.cells {
            let after = if c.after.is_empty() { "-".to_string() } else { c.after.join(",") };
            t += &format!("{}\t{after}\t{}\t{}\n", c.id, c.what, self.command(binary, &c.id));
        }
        write_text(&self.out.join(PLAN_FILE), &t)
    }

    /// The command line of one cell.
    pub fn command(&self, binary: &Path, id: &str) -> String {
        format!(
            "{} sweep --out {} --cell {id}",
            shell_word(&binary.display().to_string()),
            shell_word(&self.out.display().to_string())
        )
    }

    /// Reads the plan of the sweep directory `out` (written by `--plan`).
    pub fn load(out: &Path) -> Result<Self, JobError> {
        let out = crate::files::absolute(out);
        let tsv = out.join(PLAN_FILE);
        let text = std::fs::read_to_string(&tsv).map_err(|e| {
            file_err(
                &tsv,
                format!("{e}; plan the sweep first: geoaware sweep --config C --out {} --plan", out.display()),
            )
        })?;
        let head = text.lines().next().unwrap_or("");
        let ablations = match head.strip_prefix(PLAN_HEADER) {
            Some(rest) if rest.contains("ablations=true") => true,
            Some(rest) if rest.contains("ablations=false") => false,
            _ => return Err(file_err(&tsv, "line 1 is not a geoaware sweep plan's header (plan it again)")),
        };
        let cpath = out.join(CONFIG_NAME);
        let cfg: SweepConfig = config::load(Some(&cpath), &[])?;
        let cells = plan_cells(&cfg, ablations);
        let ids: Vec<&str> = text.lines().skip(2).filter_map(|l| l.split('\t').next()).collect();
        if ids != cells.iter().map(|c| c.id.as_str()).collect::<Vec<_>>() {
            return Err(file_err(&tsv, format!("its cells are not those of {} (plan it again)", cpath.display())));
        }
        Ok(Plan { cells, config_hash: config_hash(&cfg), cfg, ablations, out })
    }

    /// The cell `id`; the error lists the plan's ids.
    pub fn cell(&self, id: &str) -> Result<&Cell, JobError> {
        self.cells.iter().find(|c| c.id == id).ok_or_else(|| {
            let ids: Vec<&str> = self.cells.iter().map(|c| c.id.as_str()).collect();
            JobError::Usage(format!(
                "--cell {id}: the sweep {} has no such cell (its cells: {})",
                self.out.display(),
                ids.join(", ")
            ))
        })
    }

    /// The NVS run the pose cells read.
    pub fn nvs_dir(&self) -> PathBuf {
        if self.cfg.nvs_run.is_empty() {
            self.out.join("nvs")
        } else {
            PathBuf::from(&self.cfg.nvs_run)
        }
    }

    fn sets(&self) -> PoseSets<'_> {
        PoseSets {
            cfg: &self.cfg,
            file: (!self.cfg.pose_config.is_empty()).then(|| PathBuf::from(&self.cfg.pose_config)),
        }
    }

    /// The dataset: `data_root`, else the NVS run's (or, before stage one,
    /// its config's) `data.root`.
    pub fn dataset(&self) -> Result<Dataset, JobError> {
        let root = if !self.cfg.data_root.is_empty() {
            PathBuf::from(&self.cfg.data_root)
        } else if self.nvs_dir().join(CONFIG_FILE).is_file() {
            let c: TrainConfig = config::load(Some(&self.nvs_dir().join(CONFIG_FILE)), &[])?;
            PathBuf::from(c.data.root)
        } else {
            let c: TrainConfig = config::load(Some(Path::new(&self.cfg.nvs_config)), &self.cfg.nvs_set)?;
            crate::files::absolute(Path::new(&c.data.root))
        };
        if !root.join("dataset.json").is_file() {
            return Err(field(
                "data_root",
                format!("{} has no dataset.json (empty data_root: the NVS run's data.root)", root.display()),
            ));
        }
        Ok(Dataset::open(&root)?)
    }

    /// Where the record of a finished cell is.
    pub fn record_path(&self, id: &str) -> PathBuf {
        self.out.join(CELLS_DIR).join(format!("{id}.json"))
    }

    /// The record of a finished cell of this plan's config (None: not run,
    /// killed, or run for another config).
    pub fn record(&self, id: &str) -> Option<CellRecord> {
        let text = std::fs::read_to_string(self.record_path(id)).ok()?;
        serde_json::from_str::<CellRecord>(&text).ok().filter(|r| r.config == self.config_hash)
    }
}

/// A word for a shell: quoted when it holds anything but `[A-Za-z0-9_./:=-]`.
pub fn shell_word(s: &str) -> String {
    if !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || "_./:=-+%".contains(c)) {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

/// What a finished cell wrote down (`DIR/cells/<id>.json`).
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct CellRecord {
    pub id: String,
    /// The plan's config fingerprint.
    pub config: String,
    /// Pose cells: the run (relative to the sweep directory) and its label counts.
    pub pose_run: String,
    pub labels: String,
    pub labelled_frames: usize,
    pub labelled_images: usize,
    /// Ablation cells: the NVS run the row read, a note, whether the row is
    /// the full model's, or the error that stopped it.
    pub nvs_run: String,
    pub note: String,
    pub same_as_full: bool,
    pub error: String,
    /// Ablation cells: the row's name and the paper's (N-MPJPE, P-MPJPE).
    pub name: String,
    pub paper: (f64, f64),
}

/// What running a cell did.
#[derive(Clone, Debug)]
pub struct CellOutcome {
    pub id: String,
    pub stage: Stage,
    /// Pose cells (and ablation rows with their own run).
    pub pose: Option<PoseRun>,
    pub record: CellRecord,
}

/// `p` relative to the sweep directory `out` when inside it, else as it is.
pub(crate) fn relative(out: &Path, p: &Path) -> String {
    p.strip_prefix(out).map(|r| r.display().to_string()).unwrap_or_else(|_| p.display().to_string())
}

/// Runs one cell of `plan` on `gpu` (its runs reused where finished) and
/// writes its record; a cell whose inputs are not finished is refused.
pub fn run_cell(gpu: &Gpu, plan: &Plan, id: &str, quiet: bool) -> Result<CellOutcome, JobError> {
    let cell = plan.cell(id)?.clone();
    for a in &cell.after {
        if plan.record(a).is_none() {
            return Err(JobError::Usage(format!(
                "cell {id} reads cell {a}, which has not finished; run it first: {}",
                plan.command(Path::new("geoaware"), a)
            )));
        }
    }
    let out = &plan.out;
    let mut rec = CellRecord { id: id.into(), config: plan.config_hash.clone(), ..Default::default() };
    let (stage, pose) = match &cell.kind {
        CellKind::Stage1 | CellKind::Untrained => {
            let mut stage = Stage::Reused;
            if cell.kind == CellKind::Stage1 {
                let mut set = plan.cfg.nvs_set.clone();
                if !plan.cfg.data_root.is_empty() {
                    set.push(format!("data.root={}", toml_str(&plan.cfg.data_root)));
                }
                say(quiet, format!("NVS run {} from {}", plan.nvs_dir().display(), plan.cfg.nvs_config));
                stage = ensure_nvs(gpu, Some(Path::new(&plan.cfg.nvs_config)), &set, &plan.nvs_dir(), quiet)?;
            }
            if plan.cfg.untrained_row {
                write_untrained_run(gpu, &plan.nvs_dir(), &out.join("nvs_untrained"))?;
            }
            (stage, None)
        }
        CellKind::Pose { kind, budget, seed } => {
            let ds = plan.dataset()?;
            let nvs = if *kind == "untrained" { out.join("nvs_untrained") } else { plan.nvs_dir() };
            let dir = out.join(&cell.id);
            let seed_set: Vec<String> = seed.iter().map(|s| format!("seed={s}")).collect();
            let extra: Vec<&str> = seed_set.iter().map(String::as_str).collect();
            let sets = plan.sets().overrides(&nvs, budget, *kind == "baseline", &extra);
            let r = ensure_pose(gpu, &ds, plan.sets().file.as_deref(), &sets, &dir, OnChange::Error, quiet)?;
            rec.pose_run = relative(out, &dir);
            (rec.labels, rec.labelled_frames, rec.labelled_images) =
                (r.labels.clone(), r.labelled_frames, r.labelled_images);
            (r.stage, Some(r))
        }
        CellKind::Ablation { key } => {
            let ds = plan.dataset()?;
            let nvs_cfg: TrainConfig = config::load(Some(&plan.nvs_dir().join(CONFIG_FILE)), &[])?;
            let sets = plan.sets();
            let ctx = AblationCtx {
                gpu,
                ds: &ds,
                out,
                nvs_dir: &plan.nvs_dir(),
                nvs_cfg: &nvs_cfg,
                data_root: &plan.cfg.data_root,
                pose_file: sets.file.as_deref(),
                quiet,
            };
            let labels = plan.cfg.ablation_labels.clone();
            let row = ctx
                .row(key, &Err(String::new()), |nvs: &Path, extra: &[&str]| sets.overrides(nvs, &labels, false, extra));
            rec.nvs_run = relative(out, &row.nvs_run);
            (rec.name, rec.paper) = (row.name.clone(), row.paper);
            rec.note = row.note.clone();
            rec.same_as_full = row.same_as_full;
            match &row.result {
                Ok(r) => {
                    rec.pose_run = relative(out, &r.dir);
                    (rec.labels, rec.labelled_frames, rec.labelled_images) =
                        (r.labels.clone(), r.labelled_frames, r.labelled_images);
                }
                Err(e) if !row.same_as_full => rec.error = e.clone(),
                Err(_) => {}
            }
            (row.result.as_ref().map(|r| r.stage).unwrap_or(Stage::Reused), row.result.ok())
        }
    };
    let path = plan.record_path(id);
    std::fs::create_dir_all(path.parent().expect("cells/")).map_err(|e| file_err(&path, e))?;
    let text = serde_json::to_string_pretty(&rec).map_err(|e| file_err(&path, e))?;
    write_text(&path, &text)?;
    Ok(CellOutcome { id: id.into(), stage, pose, record: rec })
}

/// The pose run a record names, read back (its `eval.json`).
fn pose_of(plan: &Plan, rec: &CellRecord) -> Result<PoseRun, JobError> {
    let dir = plan.out.join(&rec.pose_run);
    let eval = dir.join(EVAL_FILE);
    let text = std::fs::read_to_string(&eval).map_err(|e| file_err(&eval, e))?;
    let report: PoseReport = serde_json::from_str(&text).map_err(|e| file_err(&eval, e))?;
    Ok(PoseRun {
        dir,
        labels: rec.labels.clone(),
        labelled_frames: rec.labelled_frames,
        labelled_images: rec.labelled_images,
        report,
        stage: Stage::Reused,
        seconds: 0.0,
        train_seconds: 0.0,
    })
}

/// The finished cells' results: the budget rows, the ablation rows, and the
/// cells that have not finished (in plan order).
pub struct Collected {
    pub rows: Vec<super::SweepRow>,
    pub ablations: Vec<AblationRow>,
    pub missing: Vec<String>,
}

/// Reads every finished cell of `plan` back; a budget row whose ours or
/// baseline cell is missing is left out (and named in `missing`).
pub fn collect(plan: &Plan) -> Result<Collected, JobError> {
    let missing: Vec<String> =
        plan.cells.iter().filter(|c| plan.record(&c.id).is_none()).map(|c| c.id.clone()).collect();
    let get =
        |id: &str| -> Result<Option<PoseRun>, JobError> { plan.record(id).map(|r| pose_of(plan, &r)).transpose() };
    let mut rows = Vec::new();
    for b in &plan.cfg.budgets {
        // The seeds whose ours and baseline both finished.
        let mut runs = Vec::new();
        for seed in pose_seeds(&plan.cfg) {
            let (ours, baseline) = (get(&pose_id("ours", b, seed))?, get(&pose_id("baseline", b, seed))?);
            let untrained = if plan.cfg.untrained_row { get(&pose_id("untrained", b, seed))? } else { None };
            if let (Some(ours), Some(baseline)) = (ours, baseline) {
                runs.push(super::SeedRuns { seed: seed.unwrap_or(0), ours, baseline, untrained });
            }
        }
        let mut runs = runs.into_iter();
        if let Some(first) = runs.next() {
            rows.push(super::SweepRow {
                budget: b.clone(),
                ours: first.ours,
                baseline: first.baseline,
                untrained: first.untrained,
                more_seeds: runs.collect(),
            });
        }
    }
    let mut ablations = Vec::new();
    if plan.ablations {
        let full_id = format!("ours_{}", budget_slug(&plan.cfg.ablation_labels));
        let full = get(&full_id)?.ok_or_else(|| format!("cell {full_id} has not finished"));
        for key in ABLATION_ROWS.iter().filter(|k| plan.cfg.ablation_rows.iter().any(|r| r == *k)) {
            let mut row = AblationRow::new(key, plan.nvs_dir());
            if *key == "full" {
                row.result = full.clone();
            } else if let Some(rec) = plan.record(&format!("ablation_{key}")) {
                row.note = rec.note.clone();
                (row.name, row.paper) = (rec.name.clone(), rec.paper);
                row.nvs_run = plan.out.join(&rec.nvs_run);
                row.same_as_full = rec.same_as_full;
                row.result = if rec.same_as_full {
                    full.clone()
                } else if !rec.error.is_empty() {
                    Err(rec.error.clone())
                } else {
                    pose_of(plan, &rec).map_err(|e| e.to_string())
                };
            } else {
                continue;
            }
            ablations.push(row);
        }
    }
    Ok(Collected { rows, ablations, missing })
}
