//! `geoaware train-pose`, `eval`, `predict`, `probe`, `sweep` and `demo`: stage two and the study.

use anyhow::Result;
use geoaware::gpu::{AdapterRequest, Gpu};

#[derive(clap::Args)]
pub struct TrainPoseArgs {
    /// The NVS run (`geoaware train --out RUN`).
    #[arg(long)]
    pub nvs: std::path::PathBuf,
    /// Label subset: S1, S1,S5, all, S1:10%, S1:1%, S1:0.1%, ...
    #[arg(long)]
    pub labels: String,
    /// Output directory.
    #[arg(long)]
    pub out: std::path::PathBuf,
    /// Config file (e.g. configs/pose.toml); default: the built-in defaults.
    #[arg(long)]
    pub config: Option<std::path::PathBuf>,
    /// Config override, e.g. --set train.steps=500 --set mlp.layers=1.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Train the supervised baseline (no NVS pretraining).
    #[arg(long)]
    pub baseline: bool,
}

#[derive(clap::Args)]
pub struct EvalArgs {
    /// A pose run (`geoaware train-pose --out POSE_RUN`).
    #[arg(long, conflicts_with_all = ["pred", "gt"])]
    pub pose: Option<std::path::PathBuf>,
    /// With --pose: the dataset (default: the run's).
    #[arg(long, requires = "pose")]
    pub data: Option<std::path::PathBuf>,
    /// With --pose: take the held-out frames at this rate, frames per second
    /// (default: the run's `fps`, 10); e.g. 1 scores a tenth of them.
    #[arg(long, requires = "pose")]
    pub fps: Option<f64>,
    /// Predicted poses, .npy F x 17 x 3 in mm.
    #[arg(long, requires = "gt")]
    pub pred: Option<std::path::PathBuf>,
    /// Ground-truth poses, .npy F x 17 x 3 in mm.
    #[arg(long, requires = "pred")]
    pub gt: Option<std::path::PathBuf>,
    /// Write the figures as JSON here (default for --pose: POSE_RUN/eval.json).
    #[arg(long)]
    pub out: Option<std::path::PathBuf>,
}

#[derive(clap::Args)]
pub struct PredictArgs {
    /// A pose run.
    #[arg(long)]
    pub pose: std::path::PathBuf,
    /// The crops.
    #[arg(long, num_args = 1.., required = true)]
    pub images: Vec<String>,
    /// poses.json or poses.npy (F x 17 x 3, mm, root-centred, crop camera frame).
    #[arg(long)]
    pub out: std::path::PathBuf,
}

#[derive(clap::Args)]
pub struct ProbeArgs {
    /// The stage-one run (`geoaware train --out RUN`).
    #[arg(long, required_unless_present = "baseline", conflicts_with = "baseline")]
    pub nvs: Option<std::path::PathBuf>,
    /// A supervised baseline's pose run (`train-pose --baseline --out POSE_RUN`):
    /// probe the features its trained encoder feeds its MLP, on the dataset of
    /// the NVS run it names.
    #[arg(long)]
    pub baseline: Option<std::path::PathBuf>,
    /// Probe the run's architecture with freshly initialised weights.
    #[arg(long, conflicts_with = "baseline")]
    pub untrained: bool,
    /// Override the dataset of the run's config (data.root).
    #[arg(long)]
    pub data: Option<std::path::PathBuf>,
    /// Subsample the sequences to this frame rate.
    #[arg(long, default_value_t = 10.0)]
    pub fps: f64,
    /// Batches of 32 training images that re-estimate the encoder's batch norm.
    #[arg(long, default_value_t = 100)]
    pub bn_batches: usize,
    /// Fit on this label subset only (e.g. S1:10%, S1:500), the penalty
    /// chosen by cross-validation within it; default: every training label.
    #[arg(long)]
    pub labels: Option<String>,
    /// Draws the label subset and the batch-norm batches.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// A diagnostic, not a protocol result: centre every latent on its
    /// subject's mean (test subjects: over all their images, unlabelled).
    #[arg(long)]
    pub subject_centred: bool,
    /// Write the figures as JSON here (default: RUN/probe.json, RUN/probe_untrained.json,
    /// or with --labels RUN/probe_LABELS.json; with --baseline in POSE_RUN).
    #[arg(long)]
    pub out: Option<std::path::PathBuf>,
}

#[derive(clap::Args)]
pub struct SweepArgs {
    /// Sweep config (e.g. configs/sweep_demo.toml); default: the built-in defaults.
    #[arg(long)]
    pub config: Option<std::path::PathBuf>,
    /// Output directory (runs, sweep.md, sweep.csv, sweep.png; reruns reuse finished runs).
    #[arg(long)]
    pub out: std::path::PathBuf,
    /// Sweep config override, e.g. --set 'budgets=["S1","S1:10%"]' --set nvs_run=runs/demo.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Also train the ablation rows (ablations.md, ablations.csv).
    #[arg(long)]
    pub ablations: bool,
    /// Only plan: write DIR/cells.tsv (one cell a line: id, the cells it
    /// reads, what it is, its command) and DIR/sweep_config.toml.
    #[arg(long, conflicts_with_all = ["cell", "collect", "workers"])]
    pub plan: bool,
    /// With --plan: also the Slurm scripts (DIR/sweep.sbatch, an array job of
    /// the cells; DIR/collect.sbatch; DIR/submit.sh, which submits them with
    /// their dependencies).
    #[arg(long, requires = "plan")]
    pub slurm: bool,
    /// Run one planned cell of DIR (its runs reused where finished).
    #[arg(long, value_name = "ID", conflicts_with_all = ["config", "set", "ablations", "collect", "workers"])]
    pub cell: Option<String>,
    /// Build the tables from the finished cells of DIR; exits 1 naming the
    /// missing ones, unless --partial.
    #[arg(long, conflicts_with_all = ["config", "set", "ablations", "workers"])]
    pub collect: bool,
    /// With --collect: write the rows of the finished cells even if some are missing.
    #[arg(long, requires = "collect")]
    pub partial: bool,
    /// Run the planned cells of DIR N at a time, each in its own process
    /// (then collect); with --config, plan first.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..=256))]
    pub workers: Option<u64>,
    /// With --workers: the adapters to pin the workers to, one each in turn
    /// (names or parts of names, as --adapter takes them).
    #[arg(long, value_name = "A,B,..", requires = "workers", value_delimiter = ',')]
    pub adapters: Vec<String>,
}

#[derive(clap::Args)]
pub struct DemoArgs {
    /// Output directory (data/, nvs/, pose/, views/).
    #[arg(long)]
    pub out: std::path::PathBuf,
    /// Override of the NVS training, e.g. --set train.steps=50 (a quick smoke run).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Override of the pose run, e.g. --pose-set train.steps=100.
    #[arg(long = "pose-set", value_name = "KEY=VALUE")]
    pub pose_set: Vec<String>,
    /// Override of the studio render, e.g. --studio-set frames_per_action=30.
    #[arg(long = "studio-set", value_name = "KEY=VALUE")]
    pub studio_set: Vec<String>,
}

/// `geoaware train-pose`.
pub fn train_pose(args: TrainPoseArgs, req: &AdapterRequest) -> Result<()> {
    let TrainPoseArgs { nvs, labels, out, config, mut set, baseline } = args;
    let gpu = Gpu::new(req)?;
    set.insert(0, format!("nvs_run={}", geoaware::stages::toml_str(&nvs.display().to_string())));
    set.insert(1, format!("labels={}", geoaware::stages::toml_str(&labels)));
    if baseline {
        set.push("baseline=true".into());
    }
    let opts = geoaware::pose::train::PoseOptions { config, overrides: set, out: out.clone(), quiet: false };
    let s = geoaware::pose::train::train_pose(&gpu, &opts)?;
    let last = s.log.last().map(|x| x.1).unwrap_or(f32::NAN);
    eprintln!(
        "trained on {} labelled images ({} frames) in {:.1} s, final loss {last:.4}; outputs in {}",
        s.labelled_images,
        s.labelled_frames,
        s.seconds,
        out.display()
    );
    Ok(())
}

/// `geoaware eval`.
pub fn eval(args: EvalArgs, req: &AdapterRequest) -> Result<()> {
    let EvalArgs { pose, data, fps, pred, gt, out } = args;
    let (report, default_out) = match (pose, pred, gt) {
        (Some(p), _, _) => {
            let gpu = Gpu::new(req)?;
            (geoaware::pose::predict::eval_pose_at(&gpu, &p, data.as_deref(), fps)?, Some(p.join("eval.json")))
        }
        (None, Some(p), Some(g)) => (geoaware::pose::metrics::eval_npy(&p, &g)?, None),
        _ => anyhow::bail!("give --pose POSE_RUN, or --pred P.npy --gt G.npy"),
    };
    println!("{}", report.table());
    if let Some(path) = out.or(default_out) {
        report.write_json(&path)?;
        eprintln!("wrote {}", path.display());
    }
    Ok(())
}

/// `geoaware predict`.
pub fn predict(args: PredictArgs, req: &AdapterRequest) -> Result<()> {
    let PredictArgs { pose, images, out } = args;
    let gpu = Gpu::new(req)?;
    let n = geoaware::pose::predict::predict_files(&gpu, &pose, &images, &out)?;
    eprintln!("wrote {n} poses to {}", out.display());
    Ok(())
}

/// `geoaware probe`.
pub fn probe(args: ProbeArgs, req: &AdapterRequest) -> Result<()> {
    let ProbeArgs { nvs, baseline, untrained, data, fps, bn_batches, labels, seed, subject_centred, out } = args;
    use geoaware::files::DirKind;
    // The run the report goes into (with --baseline the probe reads the
    // stage-one run that pose run names).
    let (dir, kind, flag) = match (&nvs, &baseline) {
        (_, Some(p)) => (p.clone(), DirKind::Pose, "--baseline"),
        (Some(n), None) => (n.clone(), DirKind::StageOne, "--nvs"),
        (None, None) => anyhow::bail!("give --nvs RUN, or --baseline POSE_RUN"),
    };
    // Writing into the run: one writer at a time.
    geoaware::files::expect_kind(&dir, kind, flag)?;
    let _lock = match (&out, dir.is_dir()) {
        (None, true) => Some(geoaware::files::claim_dir(&dir, kind)?),
        _ => None,
    };
    let gpu = Gpu::new(req)?;
    let opts = geoaware::pose::probe::ProbeOptions {
        nvs: nvs.unwrap_or_default(),
        baseline,
        untrained,
        data,
        fps,
        bn_batches,
        labels: labels.clone(),
        subject_centred,
        seed,
    };
    let r = geoaware::pose::probe::probe(&gpu, &opts)?;
    let path = out.unwrap_or_else(|| {
        let tag: String = labels
            .as_deref()
            .map(|l| {
                format!("_{}", l.chars().map(|c| if c.is_ascii_alphanumeric() { c } else { '_' }).collect::<String>())
            })
            .unwrap_or_default();
        let centred = if subject_centred { "_centred" } else { "" };
        dir.join(format!("probe{}{centred}{tag}.json", if untrained { "_untrained" } else { "" }))
    });
    geoaware::pose::probe::write_json(&r, &path)?;
    println!("{}", r.table());
    eprintln!("wrote {}", path.display());
    Ok(())
}

/// `geoaware sweep`.
pub fn sweep(args: SweepArgs, req: &AdapterRequest) -> Result<()> {
    let SweepArgs { config, out, set, ablations, plan, slurm, cell, collect, partial, workers, adapters } = args;
    let binary = std::env::current_exe().ok();
    let opts = geoaware::sweep::SweepOptions { config, overrides: set, out, ablations, quiet: false, binary };
    if plan {
        let p = geoaware::sweep::plan_sweep(&opts, slurm)?;
        println!("planned {} cells in {}", p.cells.len(), p.out.join(geoaware::sweep::cells::PLAN_FILE).display());
        if slurm {
            println!("submit them: bash {}", p.out.join("submit.sh").display());
        }
        return Ok(());
    }
    if let Some(id) = cell {
        let gpu = Gpu::new(req)?;
        let p = geoaware::sweep::Plan::load(&opts.out)?;
        let o = geoaware::sweep::run_cell(&gpu, &p, &id, false)?;
        if !o.record.error.is_empty() {
            anyhow::bail!("cell {id}: {}", o.record.error);
        }
        eprintln!("cell {id}: {} ({})", o.stage.word(), p.record_path(&id).display());
        return Ok(());
    }
    let r = if collect {
        let (r, missing) = geoaware::sweep::collect_sweep(&opts.out, partial)?;
        if !missing.is_empty() {
            eprintln!("warning: {} cells have not finished (left out): {}", missing.len(), missing.join(", "));
        }
        r
    } else if let Some(n) = workers {
        if opts.config.is_some()
            || !opts.overrides.is_empty()
            || !opts.out.join(geoaware::sweep::cells::PLAN_FILE).is_file()
        {
            geoaware::sweep::plan_sweep(&opts, false)?;
        }
        geoaware::sweep::workers::run_workers(&opts.out, n as usize, &adapters, &opts.binary())?;
        geoaware::sweep::collect_sweep(&opts.out, false)?.0
    } else {
        let gpu = Gpu::new(req)?;
        geoaware::sweep::run_sweep(&gpu, &opts)?
    };
    println!("{}", r.markdown);
    if !r.ablation_markdown.is_empty() {
        println!("{}", r.ablation_markdown);
    }
    for f in &r.files {
        eprintln!("wrote {}", f.display());
    }
    let failed = r.failed();
    if !failed.is_empty() {
        anyhow::bail!("{} ablation row(s) failed:\n  {}", failed.len(), failed.join("\n  "));
    }
    Ok(())
}

/// `geoaware demo`.
pub fn demo(args: DemoArgs, req: &AdapterRequest) -> Result<()> {
    let DemoArgs { out, set, pose_set, studio_set } = args;
    let gpu = Gpu::new(req)?;
    eprintln!("adapter: {}", gpu.info.name);
    let opts = geoaware::demo::DemoOptions { out, nvs_set: set, pose_set, studio_set, quiet: false };
    let r = geoaware::demo::run_demo(&gpu, &opts)?;
    println!("{}", r.summary());
    Ok(())
}
