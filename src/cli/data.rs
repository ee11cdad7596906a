//! `geoaware validate`, `plot`, `import` and `studio`.

use anyhow::Result;
use clap::Subcommand;
use geoaware::gpu::AdapterRequest;

#[derive(clap::Args)]
pub struct ValidateArgs {
    /// The dataset's top directory (the one with dataset.json).
    pub dir: std::path::PathBuf,
    /// Read PNG headers only (faster; misses truncated image data).
    #[arg(long)]
    pub quick: bool,
}

#[derive(clap::Args)]
pub struct PlotArgs {
    /// The table: a header line of column names, then rows of numbers
    /// (an empty cell is a missing point).
    #[arg(long)]
    pub csv: std::path::PathBuf,
    /// The x column.
    #[arg(long)]
    pub x: String,
    /// The y columns, comma-separated (one curve each).
    #[arg(long, value_delimiter = ',', required = true)]
    pub y: Vec<String>,
    /// Log scale on x.
    #[arg(long)]
    pub log_x: bool,
    /// The title (default: the CSV's file name).
    #[arg(long)]
    pub title: Option<String>,
    /// The PNG to write.
    #[arg(long)]
    pub out: std::path::PathBuf,
}

#[derive(clap::Args)]
pub struct ImportArgs {
    #[command(subcommand)]
    pub what: ImportCmd,
}

#[derive(clap::Args)]
pub struct StudioArgs {
    /// Output directory (the dataset's root).
    #[arg(long)]
    pub out: std::path::PathBuf,
    /// Config file (default: built-in defaults, the same as configs/studio.toml).
    #[arg(long)]
    pub config: Option<std::path::PathBuf>,
    /// Config override, e.g. --set frames_per_action=10 --set 'subjects=["S1","S9"]'.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Drive the body with this BVH motion capture file instead of the procedural actions.
    #[arg(long)]
    pub bvh: Option<std::path::PathBuf>,
    /// Also write a contact sheet PNG (all views of one frame, a training and a test subject).
    #[arg(long)]
    pub contact_sheet: Option<std::path::PathBuf>,
    /// The frame shown on the contact sheet.
    #[arg(long, default_value_t = 40, value_parser = clap::value_parser!(u64).range(0..=10_000_000))]
    pub sheet_frame: u64,
    /// The action shown on the contact sheet (default: each subject's first sequence).
    #[arg(long)]
    pub sheet_action: Option<String>,
    /// Only write the contact sheet of the existing dataset in --out (no rendering).
    #[arg(long, requires = "contact_sheet")]
    pub sheet_only: bool,
    /// --out may hold a dataset: render a new one beside it and swap it in
    /// when complete (without this, an existing dataset is an error).
    #[arg(long, conflicts_with = "sheet_only")]
    pub replace: bool,
}

/// `geoaware plot`.
pub fn plot(args: PlotArgs) -> Result<()> {
    let PlotArgs { csv, x, y, log_x, title, out } = args;
    let text = geoaware::files::read_to_string(&csv)?;
    let name = csv.display().to_string();
    let geoaware::plot::CsvPlot { mut plot, dropped } = geoaware::plot::csv_plot(&name, &text, &x, &y, log_x)?;
    for d in &dropped {
        eprintln!("note: {name}: {d}");
    }
    if let Some(t) = title {
        plot.title = t;
    }
    geoaware::plot::save_png(&plot.render(900, 560), &out)?;
    eprintln!("wrote {}", out.display());
    Ok(())
}

/// `geoaware studio`.
pub fn studio(args: StudioArgs, req: &AdapterRequest) -> Result<()> {
    let StudioArgs { out, config, set, bvh, contact_sheet, sheet_frame, sheet_action, sheet_only, replace } = args;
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
    geoaware::studio::run_cli(req, &args)?;
    Ok(())
}

#[derive(Subcommand)]
pub enum ImportCmd {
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
pub struct RigArgs {
    /// Calibration: OpenCV JSON / YAML, anipose / Pose2Sim TOML, or Qualisys .qca.txt.
    #[arg(long)]
    pub calibration: std::path::PathBuf,
    /// Calibration format (default: from the file's extension).
    #[arg(long, value_enum)]
    pub calibration_format: Option<geoaware::import::calibration::CalibrationFormat>,
    /// Unit of the calibration's translations (auto: metres when the rig spans less than 50 units).
    #[arg(long, value_enum, default_value = "auto")]
    pub units: geoaware::import::calibration::Units,
    /// Direction of the calibration's R, t.
    #[arg(long, value_enum, default_value = "world-to-camera")]
    pub convention: geoaware::import::calibration::Convention,
    /// A camera's video or frame folder: CAM=PATH, or PATH in the calibration's camera order. Repeat per camera.
    #[arg(long = "video", value_name = "[CAM=]PATH", required = true)]
    pub videos: Vec<String>,
    /// The dataset directory (new, or an existing dataset with --append).
    #[arg(long)]
    pub out: std::path::PathBuf,
    /// Add to the existing dataset in --out.
    #[arg(long)]
    pub append: bool,
    /// Frames up to 16 px off the calibration's image size (a codec's block
    /// padding): top-left crops or pads at the right and bottom, centre on
    /// both sides, off refuses them.
    #[arg(long, value_enum, default_value = "top-left")]
    pub frame_align: geoaware::import::FrameAlign,
    /// Subject name (the person).
    #[arg(long)]
    pub subject: String,
    /// Action label.
    #[arg(long, default_value = "capture")]
    pub action: String,
    /// Sequence directory name (default: the action).
    #[arg(long)]
    pub sequence: Option<String>,
    /// The subject's split: train or test.
    #[arg(long, default_value = "train")]
    pub split: String,
    /// Frames per second to keep (default: the source's).
    #[arg(long)]
    pub fps: Option<f64>,
    /// Frame rate of frame folders (videos know theirs).
    #[arg(long)]
    pub source_fps: Option<f64>,
    /// CAM=N: camera CAM's source frame N is the first synchronised frame. Repeat per camera.
    #[arg(long = "offset", value_name = "CAM=N")]
    pub offsets: Vec<String>,
    /// Import at most this many frames.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=10_000_000))]
    pub max_frames: Option<u64>,
    /// Image scale applied at import (K scaled to match), e.g. 0.5 for half size.
    #[arg(long, default_value_t = 1.0)]
    pub scale: f64,
    /// CAM=IMAGE: the empty scene of a camera, instead of the temporal median.
    #[arg(long = "background", value_name = "CAM=IMAGE")]
    pub backgrounds: Vec<String>,
    /// Background subtraction threshold (largest channel difference, 0..255).
    #[arg(long, default_value_t = 30)]
    pub threshold: u8,
    /// 3D poses: .npy [frames, 17, 3] in mm on the synchronised source frames, or a .trc marker file.
    #[arg(long)]
    pub poses: Option<std::path::PathBuf>,
    /// .trc mapping override: JOINT=MARKER[+MARKER...] (joint names as in dataset.json). Repeatable.
    #[arg(long = "trc-joint", value_name = "JOINT=MARKERS")]
    pub trc_joints: Vec<String>,
    /// Put the last fraction of the frames into the test subject SUBJECT-heldout (for eval-nvs).
    #[arg(long, default_value_t = 0.0)]
    pub hold_out: f64,
}

/// `geoaware validate`.
pub fn validate(args: ValidateArgs) -> Result<()> {
    geoaware::data::validate::run_validate(&args.dir, args.quick)?;
    Ok(())
}

/// `geoaware import h36m | rig`.
pub fn import(args: ImportArgs) -> Result<()> {
    match args.what {
        ImportCmd::H36m { root, out, subjects, actions, fps, scale, max_frames } => {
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
        ImportCmd::Rig(a) => import_rig(a)?,
    }
    Ok(())
}

/// `geoaware import rig`.
fn import_rig(a: RigArgs) -> Result<()> {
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
            let n: usize = n.parse().map_err(|_| anyhow::anyhow!("--offset {v}: N must be a frame count >= 0"))?;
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
        frame_align: a.frame_align,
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
    Ok(())
}
