//! `geoaware train`, `eval-nvs`, `render`, `latent` and `export`: stage one and its views.

use anyhow::Result;
use geoaware::gpu::{AdapterRequest, Gpu};

#[derive(clap::Args)]
pub struct TrainArgs {
    /// Config file (e.g. configs/demo.toml); default: the built-in defaults.
    #[arg(long)]
    pub config: Option<std::path::PathBuf>,
    /// Run directory (config.toml, log.jsonl, loss.png, previews/, checkpoint.safetensors).
    #[arg(long)]
    pub out: std::path::PathBuf,
    /// Config override, e.g. --set train.steps=2000 --set data.root=/data/h36m.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Continue the run in --out from its checkpoint (reads its config.toml).
    #[arg(long)]
    pub resume: bool,
}

#[derive(clap::Args)]
pub struct EvalNvsArgs {
    /// The run directory written by `geoaware train`.
    #[arg(long)]
    pub run: std::path::PathBuf,
    /// Write the figures as JSON here (default: RUN/eval_nvs.json).
    #[arg(long)]
    pub out: Option<std::path::PathBuf>,
    /// Use every this many frames of the test sequences.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    pub stride: u64,
    /// Override the dataset of the run's config (data.root).
    #[arg(long)]
    pub data: Option<std::path::PathBuf>,
    /// Evaluate the run's architecture with freshly initialised weights
    /// instead of its checkpoint (a reference for the diagnostics).
    #[arg(long)]
    pub untrained: bool,
    /// Which subjects: the held-out ones (test) or the training ones
    /// (train: is the model underfitting, or is the gap between subjects?).
    #[arg(long, value_enum, default_value_t = geoaware::eval::EvalSplit::Test)]
    pub split: geoaware::eval::EvalSplit,
    /// Decode each crop into its own view instead of the other cameras'
    /// (the network as an autoencoder: an upper bound for the novel views).
    #[arg(long)]
    pub same_view: bool,
}

#[derive(clap::Args)]
pub struct RenderArgs {
    /// The run directory written by `geoaware train`.
    #[arg(long)]
    pub run: std::path::PathBuf,
    /// The crop: a PNG file (centre-cropped and resized to the run's size)
    /// or a dataset reference SUBJECT/SEQUENCE/CAMERA/FRAME (e.g. S9/walking/cam0/40).
    #[arg(long)]
    pub image: String,
    /// Yaw angles in degrees about the vertical axis: a list (0,90,180) or a
    /// range start:stop:step (0:360:45, the default when no angle is given).
    #[arg(long, allow_hyphen_values = true)]
    pub yaw: Option<String>,
    /// Pitch angles (degrees, about the camera's x axis).
    #[arg(long, allow_hyphen_values = true)]
    pub pitch: Option<String>,
    /// Roll angles (degrees, about the optical axis).
    #[arg(long, allow_hyphen_values = true)]
    pub roll: Option<String>,
    /// Background: white, black, an image file, or another camera of the
    /// crop's sequence (default: the crop's own background; white for a file).
    #[arg(long)]
    pub background: Option<String>,
    /// Take the appearance of this other crop (file or dataset reference).
    #[arg(long)]
    pub appearance: Option<String>,
    /// With --appearance: its weight in a blend with the crop's own (1 = a full swap).
    #[arg(long, default_value_t = 1.0, requires = "appearance")]
    pub blend: f64,
    /// Override the run's data.root (for dataset references).
    #[arg(long)]
    pub data: Option<std::path::PathBuf>,
    /// Output directory.
    #[arg(long)]
    pub out: std::path::PathBuf,
}

#[derive(clap::Args)]
pub struct LatentArgs {
    /// The run directory written by `geoaware train`.
    #[arg(long)]
    pub run: std::path::PathBuf,
    /// The crop: a PNG file or SUBJECT/SEQUENCE/CAMERA/FRAME.
    #[arg(long)]
    pub image: String,
    /// Override the run's data.root.
    #[arg(long)]
    pub data: Option<std::path::PathBuf>,
    /// The PLY file to write.
    #[arg(long)]
    pub out: std::path::PathBuf,
    /// Also predict the pose with this pose run (trained on --run) and
    /// write OUT with the extension .png: the crop, the latent points and
    /// the predicted skeleton side by side.
    #[arg(long)]
    pub pose: Option<std::path::PathBuf>,
}

#[derive(clap::Args)]
pub struct ExportArgs {
    /// The run directory written by `geoaware train`.
    #[arg(long)]
    pub run: std::path::PathBuf,
    /// The model folder to write (must not exist), e.g. models/NAME.
    #[arg(long)]
    pub out: std::path::PathBuf,
}

/// `geoaware train`.
pub fn train(args: TrainArgs, req: &AdapterRequest) -> Result<()> {
    let TrainArgs { config, out, set, resume } = args;
    let gpu = Gpu::new(req)?;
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
    Ok(())
}

/// `geoaware eval-nvs`.
pub fn eval_nvs(args: EvalNvsArgs, req: &AdapterRequest) -> Result<()> {
    let EvalNvsArgs { run, out, stride, data, untrained, split, same_view } = args;
    // Writing into the run: one writer at a time.
    geoaware::files::expect_kind(&run, geoaware::files::DirKind::StageOne, "--run")?;
    let _lock = match (&out, run.is_dir()) {
        (None, true) => Some(geoaware::files::claim_dir(&run, geoaware::files::DirKind::StageOne)?),
        _ => None,
    };
    let gpu = Gpu::new(req)?;
    let r = geoaware::eval::eval_nvs(&gpu, &run, data.as_deref(), stride as usize, split, same_view, untrained, false)?;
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
    Ok(())
}

/// `geoaware render`.
pub fn render(args: RenderArgs, req: &AdapterRequest) -> Result<()> {
    let RenderArgs { run, image, yaw, pitch, roll, background, appearance, blend, data, out } = args;
    let gpu = Gpu::new(req)?;
    let args = geoaware::views::RenderArgs { run, image, yaw, pitch, roll, background, appearance, blend, data, out };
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
    Ok(())
}

/// `geoaware latent`.
pub fn latent(args: LatentArgs, req: &AdapterRequest) -> Result<()> {
    let LatentArgs { run, image, data, out, pose } = args;
    // Every check before the first file is written.
    if let Some(p) = &pose {
        geoaware::pose::predict::check_pose_of_run(p, &run)?;
    }
    let gpu = Gpu::new(req)?;
    let pts = geoaware::views::latent(&gpu, &run, &image, data.as_deref(), &out)?;
    println!("wrote {} points to {}", pts.len(), out.display());
    if let Some(p) = pose {
        let png = out.with_extension("png");
        geoaware::pose::latent::latent_with_pose(&gpu, &run, &image, data.as_deref(), &p, &png)?;
        println!("wrote the points beside the predicted pose to {}", png.display());
    }
    Ok(())
}

/// `geoaware export`.
pub fn export(args: ExportArgs, req: &AdapterRequest) -> Result<()> {
    let gpu = Gpu::new(req)?;
    let e = geoaware::run::export::export_run(&gpu, &args.run, &args.out)?;
    let mb = |b: u64| b as f64 / 1e6;
    println!(
        "exported step {} of {} to {}: weights {:.1} MB (the run's checkpoint {:.1} MB){}",
        e.step,
        args.run.display(),
        e.out.display(),
        mb(e.exported_bytes),
        mb(e.checkpoint_bytes),
        if e.copied.is_empty() { String::new() } else { format!("; with {}", e.copied.join(", ")) }
    );
    Ok(())
}
