//! The `geoaware` command line.

use anyhow::Result;
use clap::{Parser, Subcommand};

use anyhow::Context as _;
use geoaware::bench;
use geoaware::gpu::{AdapterRequest, Gpu};

#[derive(Parser)]
#[command(name = "geoaware", version, about = "Geometry-aware representation learning on wgpu")]
struct Cli {
    /// Adapter: auto (default), software, hardware, or part of an adapter's name.
    /// Also read from WGPU_ADAPTER_NAME; WGPU_BACKEND picks the backend.
    #[arg(long, global = true)]
    adapter: Option<String>,
    /// Kernel family where a plain kernel and a subgroup twin exist: auto
    /// (subgroup kernels when the adapter has subgroups of >= 8 lanes), plain
    /// or subgroup. Also read from GEOAWARE_KERNELS.
    #[arg(long, global = true)]
    kernels: Option<String>,
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Print the adapter, backend, driver and the limits that matter.
    Info,
    /// Check a dataset (the format of docs/dataset.md): reports
    /// every problem with its file and field; exits non-zero on any.
    Validate {
        /// The dataset's top directory (the one with dataset.json).
        dir: std::path::PathBuf,
        /// Read PNG headers only (faster; misses truncated image data).
        #[arg(long)]
        quick: bool,
    },
    /// Benchmarks.
    Bench {
        #[command(subcommand)]
        what: BenchCmd,
    },
    /// Train the novel-view-synthesis network (stage one); see docs/training.md.
    Train {
        /// Config file (e.g. configs/demo.toml); default: the built-in defaults.
        #[arg(long)]
        config: Option<std::path::PathBuf>,
        /// Run directory (config.toml, log.jsonl, loss.png, previews/, checkpoint.safetensors).
        #[arg(long)]
        out: std::path::PathBuf,
        /// Config override, e.g. --set train.steps=2000 --set data.root=/data/h36m.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Continue the run in --out from its checkpoint (reads its config.toml).
        #[arg(long)]
        resume: bool,
    },
    /// Novel-view PSNR / SSIM of a trained run on the held-out (or training)
    /// subjects, overall and over the person region, with three controls (the
    /// input view; the target camera's mean training image; the target's background).
    EvalNvs {
        /// The run directory written by `geoaware train`.
        #[arg(long)]
        run: std::path::PathBuf,
        /// Write the figures as JSON here (default: RUN/eval_nvs.json).
        #[arg(long)]
        out: Option<std::path::PathBuf>,
        /// Use every this many frames of the test sequences.
        #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
        stride: u64,
        /// Override the dataset of the run's config (data.root).
        #[arg(long)]
        data: Option<std::path::PathBuf>,
        /// Evaluate the run's architecture with freshly initialised weights
        /// instead of its checkpoint (a reference for the diagnostics).
        #[arg(long)]
        untrained: bool,
        /// Which subjects: the held-out ones (test) or the training ones
        /// (train: is the model underfitting, or is the gap between subjects?).
        #[arg(long, value_enum, default_value_t = geoaware::eval::EvalSplit::Test)]
        split: geoaware::eval::EvalSplit,
        /// Decode each crop into its own view instead of the other cameras'
        /// (the network as an autoencoder: an upper bound for the novel views).
        #[arg(long)]
        same_view: bool,
    },
    /// Novel views of a crop from a trained run: rotations of its geometry
    /// latent, appearance swaps or blends, background swaps; one PNG per view,
    /// a contact sheet and a turntable GIF (see docs/novel_views.md).
    Render {
        /// The run directory written by `geoaware train`.
        #[arg(long)]
        run: std::path::PathBuf,
        /// The crop: a PNG file (centre-cropped and resized to the run's size)
        /// or a dataset reference SUBJECT/SEQUENCE/CAMERA/FRAME (e.g. S9/walking/cam0/40).
        #[arg(long)]
        image: String,
        /// Yaw angles in degrees about the vertical axis: a list (0,90,180) or a
        /// range start:stop:step (0:360:45, the default when no angle is given).
        #[arg(long, allow_hyphen_values = true)]
        yaw: Option<String>,
        /// Pitch angles (degrees, about the camera's x axis).
        #[arg(long, allow_hyphen_values = true)]
        pitch: Option<String>,
        /// Roll angles (degrees, about the optical axis).
        #[arg(long, allow_hyphen_values = true)]
        roll: Option<String>,
        /// Background: white, black, an image file, or another camera of the
        /// crop's sequence (default: the crop's own background; white for a file).
        #[arg(long)]
        background: Option<String>,
        /// Take the appearance of this other crop (file or dataset reference).
        #[arg(long)]
        appearance: Option<String>,
        /// With --appearance: its weight in a blend with the crop's own (1 = a full swap).
        #[arg(long, default_value_t = 1.0, requires = "appearance")]
        blend: f64,
        /// Override the run's data.root (for dataset references).
        #[arg(long)]
        data: Option<std::path::PathBuf>,
        /// Output directory.
        #[arg(long)]
        out: std::path::PathBuf,
    },
    /// The geometry latent of a crop (N 3-D points) as a PLY point cloud.
    Latent {
        /// The run directory written by `geoaware train`.
        #[arg(long)]
        run: std::path::PathBuf,
        /// The crop: a PNG file or SUBJECT/SEQUENCE/CAMERA/FRAME.
        #[arg(long)]
        image: String,
        /// Override the run's data.root.
        #[arg(long)]
        data: Option<std::path::PathBuf>,
        /// The PLY file to write.
        #[arg(long)]
        out: std::path::PathBuf,
        /// Also predict the pose with this pose run (trained on --run) and
        /// write OUT with the extension .png: the crop, the latent points and
        /// the predicted skeleton side by side.
        #[arg(long)]
        pose: Option<std::path::PathBuf>,
    },
    /// Stage two: train the pose MLP on a run's frozen encoder from a label
    /// subset (or, with --baseline, the same encoder + MLP end to end on the
    /// labelled images only); see docs/pose.md.
    TrainPose {
        /// The NVS run (`geoaware train --out RUN`).
        #[arg(long)]
        nvs: std::path::PathBuf,
        /// Label subset: S1, S1,S5, all, S1:10%, S1:1%, S1:0.1%, ...
        #[arg(long)]
        labels: String,
        /// Output directory.
        #[arg(long)]
        out: std::path::PathBuf,
        /// Config file (e.g. configs/pose.toml); default: the built-in defaults.
        #[arg(long)]
        config: Option<std::path::PathBuf>,
        /// Config override, e.g. --set train.steps=500 --set mlp.layers=1.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Train the supervised baseline (no NVS pretraining).
        #[arg(long)]
        baseline: bool,
    },
    /// MPJPE, N-MPJPE and P-MPJPE (mm): of a pose run on the held-out
    /// subjects (--pose), or of two .npy arrays F x 17 x 3 (--pred, --gt).
    Eval {
        /// A pose run (`geoaware train-pose --out POSE_RUN`).
        #[arg(long, conflicts_with_all = ["pred", "gt"])]
        pose: Option<std::path::PathBuf>,
        /// With --pose: the dataset (default: the run's).
        #[arg(long, requires = "pose")]
        data: Option<std::path::PathBuf>,
        /// Predicted poses, .npy F x 17 x 3 in mm.
        #[arg(long, requires = "gt")]
        pred: Option<std::path::PathBuf>,
        /// Ground-truth poses, .npy F x 17 x 3 in mm.
        #[arg(long, requires = "pred")]
        gt: Option<std::path::PathBuf>,
        /// Write the figures as JSON here (default for --pose: POSE_RUN/eval.json).
        #[arg(long)]
        out: Option<std::path::PathBuf>,
    },
    /// 3D poses of crops (PNG files or SUBJECT/SEQUENCE/CAMERA/FRAME) from a pose run.
    Predict {
        /// A pose run.
        #[arg(long)]
        pose: std::path::PathBuf,
        /// The crops.
        #[arg(long, num_args = 1.., required = true)]
        images: Vec<String>,
        /// poses.json or poses.npy (F x 17 x 3, mm, root-centred, crop camera frame).
        #[arg(long)]
        out: std::path::PathBuf,
    },
    /// Does a stage-one run's geometry latent contain the pose? A ridge probe
    /// fitted on the frozen latent of every labelled training image, evaluated
    /// on the held-out subjects; see docs/pose.md, "Probe".
    Probe {
        /// The stage-one run (`geoaware train --out RUN`).
        #[arg(long)]
        nvs: std::path::PathBuf,
        /// Probe the run's architecture with freshly initialised weights.
        #[arg(long)]
        untrained: bool,
        /// Override the dataset of the run's config (data.root).
        #[arg(long)]
        data: Option<std::path::PathBuf>,
        /// Subsample the sequences to this frame rate.
        #[arg(long, default_value_t = 10.0)]
        fps: f64,
        /// Batches of 32 training images that re-estimate the encoder's batch norm.
        #[arg(long, default_value_t = 100)]
        bn_batches: usize,
        /// Fit on this label subset only (e.g. S1:10%, S1:500), the penalty
        /// chosen by cross-validation within it; default: every training label.
        #[arg(long)]
        labels: Option<String>,
        /// Draws the label subset and the batch-norm batches.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// A diagnostic, not a protocol result: centre every latent on its
        /// subject's mean (test subjects: over all their images, unlabelled).
        #[arg(long)]
        subject_centred: bool,
        /// Write the figures as JSON here (default: RUN/probe.json, RUN/probe_untrained.json,
        /// or with --labels RUN/probe_LABELS.json).
        #[arg(long)]
        out: Option<std::path::PathBuf>,
    },
    /// The label-budget sweep (ours and the baseline per budget; tables and the
    /// N-MPJPE plot of the paper's Fig. 4a) and, with --ablations, the rows of
    /// its Table 1; see docs/pose.md.
    Sweep {
        /// Sweep config (e.g. configs/sweep_demo.toml); default: the built-in defaults.
        #[arg(long)]
        config: Option<std::path::PathBuf>,
        /// Output directory (runs, sweep.md, sweep.csv, sweep.png; reruns reuse finished runs).
        #[arg(long)]
        out: std::path::PathBuf,
        /// Sweep config override, e.g. --set 'budgets=["S1","S1:10%"]' --set nvs_run=runs/demo.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Also train the ablation rows (ablations.md, ablations.csv).
        #[arg(long)]
        ablations: bool,
    },
    /// The main job end to end on built-in data: render the studio data, train
    /// stage one (configs/demo.toml), train the pose MLP on 10% of S1, evaluate
    /// on S9 and S11, render novel views; prints a summary. Finished stages are
    /// skipped on a second call.
    Demo {
        /// Output directory (data/, nvs/, pose/, views/).
        #[arg(long)]
        out: std::path::PathBuf,
        /// Override of the NVS training, e.g. --set train.steps=50 (a quick smoke run).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Override of the pose run, e.g. --pose-set train.steps=100.
        #[arg(long = "pose-set", value_name = "KEY=VALUE")]
        pose_set: Vec<String>,
        /// Override of the studio render, e.g. --studio-set frames_per_action=30.
        #[arg(long = "studio-set", value_name = "KEY=VALUE")]
        studio_set: Vec<String>,
    },
    /// A line plot (PNG) of columns of a CSV table, e.g. the learning curve's
    /// curve.csv or the sweep's sweep.csv.
    Plot {
        /// The table: a header line of column names, then rows of numbers
        /// (an empty cell is a missing point).
        #[arg(long)]
        csv: std::path::PathBuf,
        /// The x column.
        #[arg(long)]
        x: String,
        /// The y columns, comma-separated (one curve each).
        #[arg(long, value_delimiter = ',', required = true)]
        y: Vec<String>,
        /// Log scale on x.
        #[arg(long)]
        log_x: bool,
        /// The title (default: the CSV's file name).
        #[arg(long)]
        title: Option<String>,
        /// The PNG to write.
        #[arg(long)]
        out: std::path::PathBuf,
    },
    /// Turn real footage into a dataset (see docs/import.md).
    Import {
        #[command(subcommand)]
        what: ImportCmd,
    },
    /// Render a synthetic multi-view dataset (see docs/studio.md).
    Studio {
        /// Output directory (the dataset's root).
        #[arg(long)]
        out: std::path::PathBuf,
        /// Config file (default: built-in defaults, the same as configs/studio.toml).
        #[arg(long)]
        config: Option<std::path::PathBuf>,
        /// Config override, e.g. --set frames_per_action=10 --set 'subjects=["S1","S9"]'.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Drive the body with this BVH motion capture file instead of the procedural actions.
        #[arg(long)]
        bvh: Option<std::path::PathBuf>,
        /// Also write a contact sheet PNG (all views of one frame, a training and a test subject).
        #[arg(long)]
        contact_sheet: Option<std::path::PathBuf>,
        /// The frame shown on the contact sheet.
        #[arg(long, default_value_t = 40, value_parser = clap::value_parser!(u64).range(0..=10_000_000))]
        sheet_frame: u64,
        /// The action shown on the contact sheet (default: each subject's first sequence).
        #[arg(long)]
        sheet_action: Option<String>,
        /// Only write the contact sheet of the existing dataset in --out (no rendering).
        #[arg(long, requires = "contact_sheet")]
        sheet_only: bool,
        /// --out may hold a dataset: render a new one beside it and swap it in
        /// when complete (without this, an existing dataset is an error).
        #[arg(long, conflicts_with = "sheet_only")]
        replace: bool,
    },
}

#[derive(Subcommand)]
enum ImportCmd {
    /// A calibrated, synchronised multi-camera capture of one person (videos
    /// decoded with ffmpeg, or folders of frames) as one sequence of a
    /// dataset: undistorted frames, a median background and person boxes per
    /// camera, optional 3D poses. Validated before it is moved into --out.
    Rig(RigArgs),
    /// Human3.6M as released (ROOT/S1/Videos/*.mp4, ROOT/S1/MyPoseFeatures/D3_Positions/*.cdf, ...)
    /// with the published cameras: S1 S5 S6 S7 S8 train, S9 S11 test. Sequences
    /// already in --out are skipped, so a stopped import continues.
    H36m {
        /// The extracted release (holds S1/, S5/, ...).
        #[arg(long)]
        root: std::path::PathBuf,
        /// The dataset directory (new, or one this command started).
        #[arg(long)]
        out: std::path::PathBuf,
        /// Subjects, comma-separated (default: all found under --root).
        #[arg(long, value_delimiter = ',')]
        subjects: Vec<String>,
        /// Actions or sequences ("Walking", "Walking 1"), comma-separated (default: all).
        #[arg(long, value_delimiter = ',')]
        actions: Vec<String>,
        /// Frames per second to keep (of 50).
        #[arg(long, default_value_t = 10.0)]
        fps: f64,
        /// Image scale applied at import (the release is 1000 x 1000).
        #[arg(long, default_value_t = 1.0)]
        scale: f64,
        /// At most this many frames per sequence.
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..=10_000_000))]
        max_frames: Option<u64>,
    },
}

/// The flags of `geoaware import rig` (see `geoaware::import::RigOptions`).
#[derive(clap::Args)]
struct RigArgs {
    /// Calibration: OpenCV JSON / YAML, anipose / Pose2Sim TOML, or Qualisys .qca.txt.
    #[arg(long)]
    calibration: std::path::PathBuf,
    /// Calibration format (default: from the file's extension).
    #[arg(long, value_enum)]
    calibration_format: Option<geoaware::import::calibration::CalibrationFormat>,
    /// Unit of the calibration's translations (auto: metres when the rig spans less than 50 units).
    #[arg(long, value_enum, default_value = "auto")]
    units: geoaware::import::calibration::Units,
    /// Direction of the calibration's R, t.
    #[arg(long, value_enum, default_value = "world-to-camera")]
    convention: geoaware::import::calibration::Convention,
    /// A camera's video or frame folder: CAM=PATH, or PATH in the calibration's camera order. Repeat per camera.
    #[arg(long = "video", value_name = "[CAM=]PATH", required = true)]
    videos: Vec<String>,
    /// The dataset directory (new, or an existing dataset with --append).
    #[arg(long)]
    out: std::path::PathBuf,
    /// Add to the existing dataset in --out.
    #[arg(long)]
    append: bool,
    /// Subject name (the person).
    #[arg(long)]
    subject: String,
    /// Action label.
    #[arg(long, default_value = "capture")]
    action: String,
    /// Sequence directory name (default: the action).
    #[arg(long)]
    sequence: Option<String>,
    /// The subject's split: train or test.
    #[arg(long, default_value = "train")]
    split: String,
    /// Frames per second to keep (default: the source's).
    #[arg(long)]
    fps: Option<f64>,
    /// Frame rate of frame folders (videos know theirs).
    #[arg(long)]
    source_fps: Option<f64>,
    /// CAM=N: camera CAM's source frame N is the first synchronised frame. Repeat per camera.
    #[arg(long = "offset", value_name = "CAM=N")]
    offsets: Vec<String>,
    /// Import at most this many frames.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=10_000_000))]
    max_frames: Option<u64>,
    /// Image scale applied at import (K scaled to match), e.g. 0.5 for half size.
    #[arg(long, default_value_t = 1.0)]
    scale: f64,
    /// CAM=IMAGE: the empty scene of a camera, instead of the temporal median.
    #[arg(long = "background", value_name = "CAM=IMAGE")]
    backgrounds: Vec<String>,
    /// Background subtraction threshold (largest channel difference, 0..255).
    #[arg(long, default_value_t = 30)]
    threshold: u8,
    /// 3D poses: .npy [frames, 17, 3] in mm on the synchronised source frames, or a .trc marker file.
    #[arg(long)]
    poses: Option<std::path::PathBuf>,
    /// .trc mapping override: JOINT=MARKER[+MARKER...] (joint names as in dataset.json). Repeatable.
    #[arg(long = "trc-joint", value_name = "JOINT=MARKERS")]
    trc_joints: Vec<String>,
    /// Put the last fraction of the frames into the test subject SUBJECT-heldout (for eval-nvs).
    #[arg(long, default_value_t = 0.0)]
    hold_out: f64,
}

#[derive(Subcommand)]
enum BenchCmd {
    /// Time the planned training step of a config (seconds per step, no data
    /// loading), optionally with the same network's step in PyTorch on the CPU.
    Step {
        /// The training config (e.g. configs/demo.toml).
        #[arg(long)]
        config: std::path::PathBuf,
        /// Config override, e.g. --set batch.size=8.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Timed steps (after 2 warm-up steps).
        #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u64).range(1..=100_000))]
        steps: u64,
        /// Also print the kernels taking the most GPU time.
        #[arg(long)]
        profile: bool,
        /// Also time the network in PyTorch with this Python (runs tools/bench_nvs_torch.py, which needs tools/nvs_torch.py).
        #[arg(long)]
        torch: Option<String>,
    },
    /// Time every kernel (forward and backward) at the paper's and the demo's shapes.
    Kernels {
        /// Shape set: paper (128x128, widths 32..256, batch 16), demo (64x64,
        /// widths 8..64, batch 8) or all.
        #[arg(long, default_value = "all")]
        shapes: String,
        /// Timed repetitions per kernel (the median is reported).
        #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u64).range(1..=10_000))]
        reps: u64,
        /// Only rows whose name contains this text.
        #[arg(long)]
        filter: Option<String>,
        /// Also time the same cases in PyTorch on the CPU with this Python
        /// (runs tools/bench_torch.py; e.g. --torch python3).
        #[arg(long)]
        torch: Option<String>,
        /// Also time every case on the plain kernels (a second device opened
        /// with --kernels plain), interleaved with the chosen family in the
        /// same run, and print the speed-up.
        #[arg(long)]
        compare: bool,
    },
    /// Crops per second of the data loader (PNG decode + virtual-camera warp,
    /// cached augment warps on the CPU and on the GPU).
    Crops {
        /// Dataset directory; default: a synthetic dataset in a temporary directory.
        #[arg(long)]
        dir: Option<std::path::PathBuf>,
        /// Crop side S.
        #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u64).range(8..=1024))]
        size: u64,
        /// Samples per batch (a multiple of 4).
        #[arg(long, default_value_t = 16, value_parser = clap::value_parser!(u64).range(4..=4096))]
        batch: u64,
        /// Timed batches.
        #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u64).range(1..=100_000))]
        batches: u64,
    },
}

fn main() {
    // Every error exits with status 1, a mistyped argument included; help
    // and --version exit 0.
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) if e.use_stderr() => {
            let _ = e.print();
            std::process::exit(1);
        }
        Err(e) => e.exit(),
    };
    if let Err(e) = run(cli) {
        eprintln!("error: {}", error_text(&e));
        std::process::exit(1);
    }
}

/// The error and its causes on one line, leaving out a cause whose text the
/// line already holds (an error that quotes its source would say it twice).
fn error_text(e: &anyhow::Error) -> String {
    let mut text = e.to_string();
    for cause in e.chain().skip(1) {
        let c = cause.to_string();
        if !text.contains(&c) {
            text.push_str(": ");
            text.push_str(&c);
        }
    }
    text
}

fn run(cli: Cli) -> Result<()> {
    let mut req = AdapterRequest::from_flag_or_env(cli.adapter.as_deref());
    if let Some(k) = cli.kernels.as_deref() {
        req.kernels = geoaware::gpu::KernelChoice::parse(k).map_err(|m| anyhow::anyhow!("--kernels: {m}"))?;
    }
    match cli.cmd {
        Cmd::Info => {
            let gpu = Gpu::new(&req)?;
            println!("{}", gpu.info);
        }
        Cmd::Bench { what: BenchCmd::Kernels { shapes, reps, filter, torch, compare } } => {
            bench_kernels(&req, &shapes, reps as usize, filter.as_deref(), torch.as_deref(), compare)?;
        }
        Cmd::Validate { dir, quick } => geoaware::data::validate::run_validate(&dir, quick)?,
        Cmd::Bench { what: BenchCmd::Crops { dir, size, batch, batches } } => {
            let gpu = Gpu::new(&req).ok();
            geoaware::data::bench::run_bench(
                dir.as_deref(),
                size as usize,
                batch as usize,
                batches as usize,
                gpu.as_ref(),
            )?;
        }
        Cmd::Train { config, out, set, resume } => {
            let gpu = Gpu::new(&req)?;
            eprintln!("adapter: {}", gpu.info.name);
            let opts = geoaware::train::TrainOptions { config, overrides: set, out: out.clone(), resume, quiet: false };
            let s = geoaware::train::train(&gpu, &opts)?;
            let last = s.log.last().map(|(_, l)| l.total).unwrap_or(f32::NAN);
            eprintln!(
                "trained steps {}..{} ({:.3} s/step), final loss {last:.4}; outputs in {}",
                s.first_step,
                s.last_step,
                s.seconds_per_step,
                out.display()
            );
        }
        Cmd::EvalNvs { run, out, stride, data, untrained, split, same_view } => {
            let gpu = Gpu::new(&req)?;
            let r = geoaware::eval::eval_nvs(
                &gpu,
                &run,
                data.as_deref(),
                stride as usize,
                split,
                same_view,
                untrained,
                false,
            )?;
            // eval_nvs[_train][_same_view][_untrained].json
            let name = format!(
                "eval_nvs{}{}{}.json",
                if split == geoaware::eval::EvalSplit::Train { "_train" } else { "" },
                if same_view { "_same_view" } else { "" },
                if untrained { "_untrained" } else { "" }
            );
            let path = out.unwrap_or_else(|| run.join(name));
            geoaware::eval::write_json(&r, &path)?;
            println!("{}", r.table());
            eprintln!("wrote {}", path.display());
        }
        Cmd::Bench { what: BenchCmd::Step { config, set, steps, torch, profile } } => {
            let gpu = Gpu::new(&req)?;
            geoaware::train::bench::bench_step(&gpu, &config, &set, steps as usize, torch.as_deref(), profile)?;
        }
        Cmd::Render { run, image, yaw, pitch, roll, background, appearance, blend, data, out } => {
            let gpu = Gpu::new(&req)?;
            let args =
                geoaware::views::RenderArgs { run, image, yaw, pitch, roll, background, appearance, blend, data, out };
            let r = geoaware::views::render(&gpu, &args)?;
            for (y, p, ro, path) in &r.views {
                println!("yaw {y:7.1} pitch {p:6.1} roll {ro:6.1}  {}", path.display());
            }
            println!(
                "sheet: {}
turntable: {}",
                r.sheet.display(),
                r.gif.display()
            );
            if let Some((sw, path)) = &r.swap {
                println!(
                    "appearance swap (mean over views): silhouette IoU {:.3}, colour change {:.3} on the person, {:.3} \
                     elsewhere (RGB 0..1); {}",
                    sw.mean.iou,
                    sw.mean.foreground_change,
                    sw.mean.background_change,
                    path.display()
                );
            }
        }
        Cmd::Latent { run, image, data, out, pose } => {
            // Every check before the first file is written.
            if let Some(p) = &pose {
                geoaware::pose::predict::check_pose_of_run(p, &run)?;
            }
            let gpu = Gpu::new(&req)?;
            let pts = geoaware::views::latent(&gpu, &run, &image, data.as_deref(), &out)?;
            println!("wrote {} points to {}", pts.len(), out.display());
            if let Some(p) = pose {
                let png = out.with_extension("png");
                geoaware::pose::latent::latent_with_pose(&gpu, &run, &image, data.as_deref(), &p, &png)?;
                println!("wrote the points beside the predicted pose to {}", png.display());
            }
        }
        Cmd::TrainPose { nvs, labels, out, config, mut set, baseline } => {
            let gpu = Gpu::new(&req)?;
            set.insert(0, format!("nvs_run={}", toml_string(&nvs.display().to_string())));
            set.insert(1, format!("labels={}", toml_string(&labels)));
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
        }
        Cmd::Eval { pose, data, pred, gt, out } => {
            let (report, default_out) = match (pose, pred, gt) {
                (Some(p), _, _) => {
                    let gpu = Gpu::new(&req)?;
                    (geoaware::pose::predict::eval_pose(&gpu, &p, data.as_deref())?, Some(p.join("eval.json")))
                }
                (None, Some(p), Some(g)) => (geoaware::pose::metrics::eval_npy(&p, &g)?, None),
                _ => anyhow::bail!("give --pose POSE_RUN, or --pred P.npy --gt G.npy"),
            };
            println!("{}", report.table());
            if let Some(path) = out.or(default_out) {
                report.write_json(&path)?;
                eprintln!("wrote {}", path.display());
            }
        }
        Cmd::Predict { pose, images, out } => {
            let gpu = Gpu::new(&req)?;
            let n = geoaware::pose::predict::predict_files(&gpu, &pose, &images, &out)?;
            eprintln!("wrote {n} poses to {}", out.display());
        }
        Cmd::Probe { nvs, untrained, data, fps, bn_batches, labels, seed, subject_centred, out } => {
            let gpu = Gpu::new(&req)?;
            let opts = geoaware::pose::probe::ProbeOptions {
                nvs: nvs.clone(),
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
                        format!(
                            "_{}",
                            l.chars().map(|c| if c.is_ascii_alphanumeric() { c } else { '_' }).collect::<String>()
                        )
                    })
                    .unwrap_or_default();
                let centred = if subject_centred { "_centred" } else { "" };
                nvs.join(format!("probe{}{centred}{tag}.json", if untrained { "_untrained" } else { "" }))
            });
            geoaware::pose::probe::write_json(&r, &path)?;
            println!("{}", r.table());
            eprintln!("wrote {}", path.display());
        }
        Cmd::Sweep { config, out, set, ablations } => {
            let gpu = Gpu::new(&req)?;
            let opts = geoaware::sweep::SweepOptions { config, overrides: set, out, ablations, quiet: false };
            let r = geoaware::sweep::run_sweep(&gpu, &opts)?;
            println!("{}", r.markdown);
            if ablations {
                println!("{}", r.ablation_markdown);
            }
            for f in &r.files {
                eprintln!("wrote {}", f.display());
            }
            let failed = r.failed();
            if !failed.is_empty() {
                anyhow::bail!("{} ablation row(s) failed:\n  {}", failed.len(), failed.join("\n  "));
            }
        }
        Cmd::Demo { out, set, pose_set, studio_set } => {
            let gpu = Gpu::new(&req)?;
            eprintln!("adapter: {}", gpu.info.name);
            let opts = geoaware::demo::DemoOptions { out, nvs_set: set, pose_set, studio_set, quiet: false };
            let r = geoaware::demo::run_demo(&gpu, &opts)?;
            println!("{}", r.summary());
        }
        Cmd::Plot { csv, x, y, log_x, title, out } => {
            let text = geoaware::files::read_to_string(&csv)?;
            let name = csv.display().to_string();
            let mut plot = geoaware::plot::csv_plot(&name, &text, &x, &y, log_x)?;
            if let Some(t) = title {
                plot.title = t;
            }
            geoaware::plot::save_png(&plot.render(900, 560), &out)?;
            eprintln!("wrote {}", out.display());
        }
        Cmd::Import { what: ImportCmd::H36m { root, out, subjects, actions, fps, scale, max_frames } } => {
            let o = geoaware::import::h36m::H36mOptions {
                root,
                out,
                subjects,
                actions,
                fps,
                scale,
                max_frames: max_frames.map(|m| m as usize),
            };
            let r = geoaware::import::h36m::import_h36m(&o)?;
            for x in &r.imported {
                println!(
                    "imported {} ({} frames at {} fps) in {:.1} s",
                    x.sequences.join(", "),
                    x.frames,
                    x.fps,
                    x.seconds
                );
            }
            for (s, why) in &r.left_out {
                eprintln!("note: left out {s}: {why}");
            }
            if !r.skipped.is_empty() {
                eprintln!("note: {} sequence(s) already in {} were skipped", r.skipped.len(), o.out.display());
            }
            println!("{} sequence(s) imported into {}", r.imported.len(), o.out.display());
        }
        Cmd::Import { what: ImportCmd::Rig(a) } => {
            let pair = |flag: &str, v: &str| -> Result<(String, String)> {
                v.split_once('=')
                    .map(|(a, b)| (a.to_string(), b.to_string()))
                    .ok_or_else(|| anyhow::anyhow!("{flag} {v}: give CAM=VALUE"))
            };
            let inputs = a
                .videos
                .iter()
                .map(|v| match v.split_once('=') {
                    Some((c, p)) => (Some(c.to_string()), std::path::PathBuf::from(p)),
                    None => (None, std::path::PathBuf::from(v)),
                })
                .collect();
            let offsets = a
                .offsets
                .iter()
                .map(|v| {
                    let (c, n) = pair("--offset", v)?;
                    let n: usize =
                        n.parse().map_err(|_| anyhow::anyhow!("--offset {v}: N must be a frame count >= 0"))?;
                    Ok((c, n))
                })
                .collect::<Result<Vec<_>>>()?;
            let backgrounds = a
                .backgrounds
                .iter()
                .map(|v| pair("--background", v).map(|(c, p)| (c, std::path::PathBuf::from(p))))
                .collect::<Result<Vec<_>>>()?;
            let opts = geoaware::import::RigOptions {
                calibration: a.calibration,
                calibration_format: a.calibration_format,
                units: a.units,
                convention: a.convention,
                inputs,
                out: a.out,
                subject: a.subject,
                action: a.action,
                sequence: a.sequence,
                split: a.split,
                fps: a.fps,
                source_fps: a.source_fps,
                offsets,
                max_frames: a.max_frames.map(|m| m as usize),
                scale: a.scale,
                backgrounds,
                threshold: a.threshold,
                poses: a.poses,
                trc_joints: a.trc_joints,
                hold_out: a.hold_out,
                append: a.append,
            };
            let r = geoaware::import::import_rig(&opts)?;
            for n in &r.notes {
                eprintln!("note: {n}");
            }
            for (cam, missing) in &r.boxes_filled {
                if *missing > 0 {
                    eprintln!(
                        "note: camera '{cam}': {missing} of {} frames had no person region and took a neighbour's box",
                        r.frames
                    );
                }
            }
            println!(
                "imported {} ({} camera(s): {}; {} frames at {} fps, {:.1} s of footage) into {} in {:.1} s ({:.1} s per camera-minute)",
                r.sequences.join(", "),
                r.cameras.len(),
                r.cameras.join(", "),
                r.frames,
                r.fps,
                r.source_seconds,
                opts.out.display(),
                r.seconds,
                r.seconds / (r.cameras.len() as f64 * r.source_seconds / 60.0).max(1e-9)
            );
        }
        Cmd::Studio { out, config, set, bvh, contact_sheet, sheet_frame, sheet_action, sheet_only, replace } => {
            let args = geoaware::studio::StudioArgs {
                out,
                config,
                set,
                bvh,
                contact_sheet,
                sheet_frame: sheet_frame as usize,
                sheet_action,
                sheet_only,
                replace,
            };
            geoaware::studio::run_cli(&req, &args)?;
        }
    }
    Ok(())
}

/// A TOML string literal (for `--set key=<value>` built from a path or text).
fn toml_string(s: &str) -> String {
    toml::Value::String(s.to_string()).to_string()
}

fn bench_kernels(
    req: &AdapterRequest,
    shapes: &str,
    reps: usize,
    filter: Option<&str>,
    torch: Option<&str>,
    compare: bool,
) -> Result<()> {
    let gpu = Gpu::new(req)?;
    let plain = if compare {
        let r = AdapterRequest { kernels: geoaware::gpu::KernelChoice::Plain, ..req.clone() };
        Some(Gpu::new(&r)?)
    } else {
        None
    };
    let mut cases = bench::cases(shapes).map_err(anyhow::Error::msg)?;
    if let Some(f) = filter {
        cases.retain(|c| c.key.contains(f));
    }
    let timer = if gpu.info.timestamps { "GPU timestamps" } else { "wall clock" };
    eprintln!(
        "{} ({}), {} kernels{}, {} cases, {timer}, median of {reps}",
        gpu.info.name,
        gpu.info.driver_info,
        gpu.caps.family(),
        if plain.is_some() { " (and plain, interleaved)" } else { "" },
        cases.len()
    );
    let torch_ms = match torch {
        Some(py) => bench::torch_times(py, &cases, reps).map_err(anyhow::Error::msg)?,
        None => Vec::new(),
    };
    let mut rows = Vec::new();
    for c in cases {
        let plan = bench::plan_case(&gpu, &c).with_context(|| format!("planning '{}'", c.key))?;
        let (ms, plain_ms) = match &plain {
            None => (bench::time_plan_ms(&gpu, &plan, reps).with_context(|| format!("timing '{}'", c.key))?, None),
            Some(pg) => {
                // Alternate the two families three times; keep each one's fastest median.
                let pplan = bench::plan_case(pg, &c).with_context(|| format!("planning '{}' (plain)", c.key))?;
                let (mut a, mut b) = (f64::INFINITY, f64::INFINITY);
                for _ in 0..3 {
                    a = a.min(bench::time_plan_ms(&gpu, &plan, reps).with_context(|| format!("timing '{}'", c.key))?);
                    b = b.min(bench::time_plan_ms(pg, &pplan, reps).with_context(|| format!("timing '{}'", c.key))?);
                }
                (a, Some(b))
            }
        };
        let t = torch_ms.iter().find(|(k, _)| *k == c.key).map(|x| x.1);
        let row = bench::Row { case: c, ms, torch_ms: t, plain_ms };
        let (rate, unit) = row.rate(ms);
        eprintln!("  {:<58} {ms:9.3} ms {rate:8.2} {unit}", row.case.key);
        rows.push(row);
    }
    print!("{}", bench::table(&rows));
    Ok(())
}
