//! The synthetic multi-view studio (`geoaware studio`): Human3.6M-like
//! captures rendered offscreen with wgpu's rasteriser, with exact ground truth,
//! written in the dataset format of [`crate::data::format`].
//!
//! - [`body`]: subjects (proportions, clothing) and the body as tapered
//!   capsules / ellipsoids on the 17 joints;
//! - [`motion`]: procedural actions and forward kinematics; [`bvh`]: BVH import;
//! - [`scene`]: the room and the camera rig; [`render`]: the rasteriser
//!   (`shaders/raster.wgsl`); [`sheet`]: contact sheets;
//! - [`config`], the keys of `configs/studio.toml`.

pub mod body;
pub mod bvh;
pub mod config;
pub mod deepmimic;
pub mod motion;
pub mod raster;
pub mod scene;
pub mod sheet;

use std::path::{Path, PathBuf};

use crate::data::format::{self, CameraJson, DatasetInfo, SequenceJson, SubjectJson};
use crate::gpu::{AdapterRequest, Gpu};
use crate::rng::Rng;
pub use config::StudioConfig;
use raster::{Cam, Renderer, SceneUniform, MAX_SHADOW_PTS};

/// Errors of the studio; each names the config key, file or stage.
#[derive(Debug, thiserror::Error)]
pub enum StudioError {
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    #[error("config key '{key}': {message}")]
    Invalid { key: String, message: String },
    #[error(transparent)]
    Format(#[from] format::FormatError),
    #[error(transparent)]
    Gpu(#[from] crate::gpu::GpuError),
    #[error(transparent)]
    Bvh(#[from] bvh::BvhError),
    #[error(transparent)]
    Clip(#[from] deepmimic::ClipError),
    #[error("rendering: {message}")]
    Render { message: String },
    #[error("{path}: {message}")]
    Io { path: String, message: String },
}

impl From<crate::files::FileError> for StudioError {
    fn from(e: crate::files::FileError) -> Self {
        StudioError::Io { path: e.path, message: e.message }
    }
}

fn invalid(key: &str, message: impl Into<String>) -> StudioError {
    StudioError::Invalid { key: key.into(), message: message.into() }
}

/// The DeepMimic clip `name` of `cfg.mocap_dir` (`humanoid3d_NAME.txt`, else `NAME.txt`).
fn read_mocap(cfg: &StudioConfig, name: &str) -> Result<deepmimic::Clip, StudioError> {
    let dir = Path::new(&cfg.mocap_dir);
    let file = [format!("humanoid3d_{name}.txt"), format!("{name}.txt")]
        .into_iter()
        .map(|f| dir.join(f))
        .find(|p| p.is_file())
        .ok_or_else(|| {
            invalid(
                "mocap",
                format!(
                    "no clip '{name}' in {} (looked for humanoid3d_{name}.txt and {name}.txt); run `python3 \
                     tools/fetch_motions.py` to fetch the DeepMimic clips there, or set mocap_dir",
                    dir.display()
                ),
            )
        })?;
    let text = crate::files::read_to_string(&file)?;
    Ok(deepmimic::Clip::parse(&text, &file.display().to_string())?)
}

/// Checks a config; errors name the key and say what is allowed.
pub fn validate(cfg: &StudioConfig) -> Result<(), StudioError> {
    if !(16..=4096).contains(&cfg.width) {
        return Err(invalid("width", format!("{} is not in 16..=4096", cfg.width)));
    }
    if !(16..=4096).contains(&cfg.height) {
        return Err(invalid("height", format!("{} is not in 16..=4096", cfg.height)));
    }
    if !(cfg.fps > 0.0 && cfg.fps.is_finite()) {
        return Err(invalid("fps", format!("{} must be positive", cfg.fps)));
    }
    if cfg.frames_per_action == 0 {
        return Err(invalid("frames_per_action", "must be at least 1"));
    }
    if cfg.subjects.is_empty() {
        return Err(invalid("subjects", "needs at least one subject, e.g. [\"S1\", \"S9\"]"));
    }
    for (i, s) in cfg.subjects.iter().enumerate() {
        if s.is_empty() || !s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-') {
            return Err(invalid("subjects", format!("'{s}' is not a plain name (letters, digits, _ or -)")));
        }
        if cfg.subjects[..i].contains(s) {
            return Err(invalid("subjects", format!("'{s}' is listed twice")));
        }
    }
    for (i, m) in cfg.mocap.iter().enumerate() {
        if m.is_empty() || !m.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return Err(invalid(
                "mocap",
                format!("'{m}' is not a clip name (letters, digits and _, e.g. \"walk\" for humanoid3d_walk.txt)"),
            ));
        }
        if cfg.mocap[..i].contains(m) {
            return Err(invalid("mocap", format!("'{m}' is listed twice")));
        }
    }
    if cfg.actions.is_empty() {
        return Err(invalid("actions", format!("needs at least one of {:?}", motion::ACTIONS)));
    }
    for (i, a) in cfg.actions.iter().enumerate() {
        if !motion::ACTIONS.contains(&a.as_str()) {
            return Err(invalid("actions", format!("unknown action '{a}'; known: {:?}", motion::ACTIONS)));
        }
        if cfg.actions[..i].contains(a) {
            return Err(invalid("actions", format!("'{a}' is listed twice")));
        }
    }
    if !["fast", "default", "best"].contains(&cfg.png.as_str()) {
        return Err(invalid("png", format!("'{}' must be \"fast\", \"default\" or \"best\"", cfg.png)));
    }
    let r = &cfg.rig;
    if !(1..=16).contains(&r.cameras) {
        return Err(invalid("rig.cameras", format!("{} is not in 1..=16", r.cameras)));
    }
    if !(r.distance_mm > 500.0 && r.distance_mm - r.distance_jitter_mm.abs() > 500.0) {
        return Err(invalid("rig.distance_mm", "cameras must stay more than 500 mm from the centre"));
    }
    if r.distance_mm + r.distance_jitter_mm.abs() >= scene::ROOM_HALF - 100.0 {
        return Err(invalid(
            "rig.distance_mm",
            format!("cameras must stay inside the room (distance + jitter < {} mm)", scene::ROOM_HALF - 100.0),
        ));
    }
    if !(r.focal > 0.05 && r.focal < 20.0) {
        return Err(invalid("rig.focal", format!("{} is not in (0.05, 20) image widths", r.focal)));
    }
    let l = &cfg.light;
    if l.direction[2].is_nan() || l.direction[2] <= 0.0 {
        return Err(invalid("light.direction", "must point upwards (z > 0)"));
    }
    if cfg.bvh.up != "y" && cfg.bvh.up != "z" {
        return Err(invalid("bvh.up", format!("'{}' must be \"y\" or \"z\"", cfg.bvh.up)));
    }
    if cfg.bvh.scale.is_nan() || cfg.bvh.scale <= 0.0 {
        return Err(invalid("bvh.scale", "must be positive (mm per BVH unit)"));
    }
    Ok(())
}

/// What a render produced.
#[derive(Clone, Debug)]
pub struct Summary {
    pub sequences: usize,
    pub frames: usize,
    pub images: usize,
    pub seconds: f64,
}

/// One sequence to render: subject index, directory name, action, poses, fps.
struct SeqPlan {
    subject: usize,
    name: String,
    action: String,
    poses: Vec<motion::Pose>,
    fps: f64,
}

/// Subjects of `cfg` in order.
pub fn subjects(cfg: &StudioConfig) -> Vec<body::Subject> {
    let (mut ntrain, mut ntest) = (0, 0);
    cfg.subjects
        .iter()
        .map(|name| {
            let test = cfg.test_subjects.contains(name);
            let idx = if test { &mut ntest } else { &mut ntrain };
            *idx += 1;
            body::Subject { front_cues: cfg.front_cues, ..body::Subject::new(name, test, *idx - 1, cfg.seed) }
        })
        .collect()
}

fn rig_for(cfg: &StudioConfig, subject: &str) -> Vec<Cam> {
    let seed = if cfg.rig.per_subject { cfg.seed ^ body::name_hash(subject) } else { cfg.seed };
    scene::rig(&cfg.rig, cfg.width, cfg.height, &mut Rng::new(seed.wrapping_add(0x5EED)))
}

fn camera_json(c: &Cam) -> CameraJson {
    CameraJson { name: c.name.clone(), width: c.width, height: c.height, k: c.k, r: c.r, t: c.t, dist: vec![0.0; 5] }
}

fn scene_uniform(cfg: &StudioConfig, pts: &[[f32; 4]]) -> SceneUniform {
    let d = crate::geom::normalize_or(cfg.light.direction, [0.0, 0.0, 1.0]);
    let n = pts.len().min(MAX_SHADOW_PTS);
    let mut u = SceneUniform {
        light_dir: [d[0] as f32, d[1] as f32, d[2] as f32, 0.0],
        light: [cfg.light.ambient as f32, cfg.light.diffuse as f32, cfg.light.shadow as f32, n as f32],
        pts: [[0.0; 4]; MAX_SHADOW_PTS],
    };
    u.pts[..n].copy_from_slice(&pts[..n]);
    u
}

/// Renders the room and one pose from every camera of the subject's rig
/// (RGB8 per camera): the building block of the dataset and of tests.
pub fn render_views(
    gpu: &Gpu,
    cfg: &StudioConfig,
    subject: &body::Subject,
    pose: Option<&motion::Pose>,
) -> Result<(Vec<Cam>, Vec<Vec<u8>>), StudioError> {
    validate(cfg)?;
    let cams = rig_for(cfg, &subject.name);
    let r = Renderer::new(gpu, cfg.width, cfg.height, cams.len(), 96)?;
    r.set_cameras(&cams)?;
    let room = scene::room();
    let (prims, pts) = match pose {
        Some(p) => subject.primitives(p),
        None => (Vec::new(), Vec::new()),
    };
    let imgs = r.render(&scene_uniform(cfg, &pts), &room, &prims)?;
    Ok((cams, imgs))
}

/// Where a new dataset may go: `out` must not exist, be an empty directory,
/// or (with `replace`) hold a dataset (a `dataset.json`).
fn check_out(out: &Path, replace: bool) -> Result<(), StudioError> {
    let io = |m: String| StudioError::Io { path: out.display().to_string(), message: m };
    if !crate::files::something_at(out) {
        return Ok(());
    }
    if !out.is_dir() {
        return Err(io("exists and is not a directory; choose another --out".into()));
    }
    let empty = std::fs::read_dir(out).map_err(|e| io(e.to_string()))?.next().is_none();
    if empty {
        return Ok(());
    }
    if !out.join("dataset.json").is_file() {
        return Err(io(
            "holds files but no dataset (no dataset.json); choose a new or empty --out (nothing was changed)".into(),
        ));
    }
    if !replace {
        return Err(io(
            "already holds a dataset; pass --replace to render a new one in its place (it is written beside it and \
             swapped in when complete), or choose another --out (nothing was changed)"
                .into(),
        ));
    }
    Ok(())
}

/// Renders the whole dataset into `out`, atomically: into a directory beside
/// it, renamed to `out` when complete, so `out` never mixes two renders and a
/// failed render leaves it as it was. `out` must not exist or be empty; with
/// `replace` it may hold a dataset, which the new one replaces. `bvh`: a BVH
/// file whose motion replaces the procedural actions (one sequence per
/// subject). `progress`: show a progress bar on stderr.
pub fn run_studio(
    gpu: &Gpu,
    cfg: &StudioConfig,
    out: &Path,
    bvh_file: Option<&Path>,
    progress: bool,
    replace: bool,
) -> Result<Summary, StudioError> {
    validate(cfg)?;
    check_out(out, replace)?;
    let name = out.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_else(|| "dataset".into());
    let parent = out.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent)
        .map_err(|e| StudioError::Io { path: parent.display().to_string(), message: e.to_string() })?;
    remove_stale_staging(parent, &name);
    let staging = parent.join(format!(".{name}.rendering-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&staging);
    let summary = match render_dataset(gpu, cfg, &staging, bvh_file, progress) {
        Ok(s) => s,
        Err(e) => {
            let _ = std::fs::remove_dir_all(&staging);
            return Err(e);
        }
    };
    swap_in(&staging, out).inspect_err(|_| {
        let _ = std::fs::remove_dir_all(&staging);
    })?;
    Ok(summary)
}

/// Removes the staging directories of renders into `parent/name` that were
/// killed: `.NAME.rendering-PID` (and `.NAME.old-PID`) whose process no longer
/// runs (see [`crate::files::remove_stale_staging`]).
fn remove_stale_staging(parent: &Path, name: &str) {
    crate::files::remove_stale_staging(parent, &[&format!(".{name}.rendering-"), &format!(".{name}.old-")]);
}

/// Moves the finished `staging` directory to `out` (an old dataset there is
/// moved aside first, then removed).
fn swap_in(staging: &Path, out: &Path) -> Result<(), StudioError> {
    let io = |p: &Path, e: std::io::Error| StudioError::Io { path: p.display().to_string(), message: e.to_string() };
    let old = staging.with_file_name(
        staging.file_name().map(|n| n.to_string_lossy().replace(".rendering-", ".old-")).unwrap_or_default(),
    );
    let had = crate::files::something_at(out);
    if had {
        std::fs::rename(out, &old).map_err(|e| io(out, e))?;
    }
    if let Err(e) = std::fs::rename(staging, out) {
        if had {
            let _ = std::fs::rename(&old, out);
        }
        return Err(io(out, e));
    }
    if had {
        std::fs::remove_dir_all(&old).map_err(|e| io(&old, e))?;
    }
    Ok(())
}

/// The sequences to render: every (subject, action) of `cfg` with its
/// procedural motion, plus its mocap clips, or with `bvh_file` that clip for
/// every subject; and the action names.
fn plan_sequences(
    cfg: &StudioConfig,
    subs: &[body::Subject],
    bvh_file: Option<&Path>,
) -> Result<(Vec<SeqPlan>, Vec<String>), StudioError> {
    let mut plans = Vec::new();
    let mut actions: Vec<String> = Vec::new();
    if let Some(path) = bvh_file {
        let name = path.display().to_string();
        let text = crate::files::read_to_string(path)?;
        let clip = bvh::Bvh::parse(&text, &name)?;
        let (poses, fps) = bvh::to_poses(&clip, &cfg.bvh, cfg.frames_per_action, &name)?;
        let stem: String = path
            .file_stem()
            .map(|s| s.to_string_lossy().chars().map(|c| if c.is_ascii_alphanumeric() { c } else { '_' }).collect())
            .unwrap_or_else(|| "clip".into());
        let action = format!("bvh_{stem}");
        actions.push(action.clone());
        for i in 0..subs.len() {
            plans.push(SeqPlan { subject: i, name: action.clone(), action: action.clone(), poses: poses.clone(), fps });
        }
    } else {
        actions = cfg.actions.clone();
        for (i, s) in subs.iter().enumerate() {
            for a in &cfg.actions {
                let mut rng = Rng::new(cfg.seed ^ body::name_hash(&s.name) ^ body::name_hash(a).rotate_left(17));
                let poses = motion::generate(a, &s.skeleton, cfg.frames_per_action, cfg.fps, &mut rng)
                    .ok_or_else(|| invalid("actions", format!("unknown action '{a}'")))?;
                plans.push(SeqPlan { subject: i, name: a.clone(), action: a.clone(), poses, fps: cfg.fps });
            }
        }
        for name in &cfg.mocap {
            let clip = read_mocap(cfg, name)?;
            let action = format!("mocap_{name}");
            actions.push(action.clone());
            for (i, s) in subs.iter().enumerate() {
                // A facing of its own for every (subject, clip).
                let mut rng = Rng::new(cfg.seed ^ body::name_hash(&s.name) ^ body::name_hash(&action).rotate_left(17));
                let yaw = rng.range(-std::f64::consts::PI, std::f64::consts::PI);
                let poses = deepmimic::poses(&clip, &s.skeleton, cfg.frames_per_action, cfg.fps, yaw);
                plans.push(SeqPlan { subject: i, name: action.clone(), action: action.clone(), poses, fps: cfg.fps });
            }
        }
    }
    Ok((plans, actions))
}

/// The progress bar of `total` images (hidden without `progress`).
fn progress_bar(progress: bool, total: usize) -> indicatif::ProgressBar {
    if !progress {
        return indicatif::ProgressBar::hidden();
    }
    let b = indicatif::ProgressBar::new(total as u64);
    b.set_style(
        indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} images {msg} (eta {eta})")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    b
}

/// The `dataset.json` of a rendered studio.
fn dataset_info(
    cfg: &StudioConfig,
    subs: &[body::Subject],
    plans: &[SeqPlan],
    actions: Vec<String>,
    bvh_file: Option<&Path>,
) -> DatasetInfo {
    DatasetInfo {
        format: format::FORMAT_NAME.into(),
        version: format::FORMAT_VERSION,
        units: "mm".into(),
        subjects: subs
            .iter()
            .map(|s| SubjectJson { name: s.name.clone(), split: if s.test { "test" } else { "train" }.into() })
            .collect(),
        sequences: plans
            .iter()
            .map(|p| SequenceJson {
                subject: subs[p.subject].name.clone(),
                name: p.name.clone(),
                action: p.action.clone(),
                frames: p.poses.len(),
                fps: p.fps,
            })
            .collect(),
        actions,
        joints: format::JOINTS.iter().map(|s| s.to_string()).collect(),
        bones: format::BONES.to_vec(),
        source: format!(
            "geoaware studio (seed {}{}); config in studio.toml",
            cfg.seed,
            bvh_file.map(|p| format!(", motion from {}", p.display())).unwrap_or_default()
        ),
    }
}

/// Renders the dataset into the directory `out` (see [`run_studio`]).
fn render_dataset(
    gpu: &Gpu,
    cfg: &StudioConfig,
    out: &Path,
    bvh_file: Option<&Path>,
    progress: bool,
) -> Result<Summary, StudioError> {
    let start = std::time::Instant::now();
    let subs = subjects(cfg);
    let (plans, actions) = plan_sequences(cfg, &subs, bvh_file)?;
    let ncams = cfg.rig.cameras;
    let total: usize = plans.iter().map(|p| p.poses.len() * ncams).sum();
    let bar = progress_bar(progress, total);
    let renderer = Renderer::new(gpu, cfg.width, cfg.height, ncams, 96)?;
    let room = scene::room();
    let (w, h) = (cfg.width, cfg.height);
    let level = cfg.png.clone();
    // PNG encoding and file writes run on a second thread, overlapping the next render.
    let (tx, rx) = std::sync::mpsc::sync_channel::<(PathBuf, Vec<u8>)>(32);
    let writer = std::thread::spawn(move || -> Result<usize, StudioError> {
        let mut n = 0;
        for (path, rgb) in rx {
            let png = crate::data::format::encode_png(&rgb, w, h, &level)
                .map_err(|m| StudioError::Io { path: path.display().to_string(), message: m })?;
            crate::files::write_atomic(&path, &png)?;
            n += 1;
        }
        Ok(n)
    });
    let send = |path: PathBuf, rgb: Vec<u8>| {
        tx.send((path, rgb)).map_err(|_| StudioError::Render { message: "the PNG writer stopped".into() })
    };
    let mut frames = 0;
    let result = (|| -> Result<(), StudioError> {
        let mut current: Option<(usize, Vec<Cam>, Vec<Vec<u8>>)> = None;
        for plan in &plans {
            let s = &subs[plan.subject];
            if current.as_ref().map(|c| c.0) != Some(plan.subject) {
                let cams = rig_for(cfg, &s.name);
                renderer.set_cameras(&cams)?;
                let bg = renderer.render(&scene_uniform(cfg, &[]), &room, &[])?;
                current = Some((plan.subject, cams, bg));
            }
            let (_, cams, bg) = current.as_ref().expect("set above");
            bar.set_message(format!("{}/{}", s.name, plan.name));
            let dir = out.join(&s.name).join(&plan.name);
            let cj: Vec<CameraJson> = cams.iter().map(camera_json).collect();
            format::write_json(&dir.join("cameras.json"), &cj)?;
            let flat: Vec<f32> = plan.poses.iter().flat_map(|p| p.iter().flat_map(|q| q.map(|v| v as f32))).collect();
            format::write_npy_f32(&dir.join("poses.npy"), &[plan.poses.len(), 17, 3], &flat)?;
            for (c, img) in cams.iter().zip(bg) {
                send(dir.join(format::background_path(&c.name)), img.clone())?;
            }
            for (f, pose) in plan.poses.iter().enumerate() {
                let (prims, pts) = s.primitives(pose);
                let imgs = renderer.render(&scene_uniform(cfg, &pts), &room, &prims)?;
                for (c, img) in cams.iter().zip(imgs) {
                    send(dir.join(format::frame_path(&c.name, f)), img)?;
                }
                frames += 1;
                bar.inc(ncams as u64);
            }
        }
        Ok(())
    })();
    drop(tx);
    let written = writer.join().map_err(|_| StudioError::Render { message: "the PNG writer panicked".into() })?;
    // The writer's own error first: when it fails, the render only sees it stop.
    let images = written?;
    result?;
    bar.finish_and_clear();
    let info = dataset_info(cfg, &subs, &plans, actions, bvh_file);
    crate::files::write_atomic(&out.join("studio.toml"), crate::config::to_toml(cfg).as_bytes())?;
    format::write_json(&out.join("dataset.json"), &info)?;
    Ok(Summary { sequences: plans.len(), frames, images, seconds: start.elapsed().as_secs_f64() })
}

/// Command-line arguments of `geoaware studio`.
#[derive(Clone, Debug, Default)]
pub struct StudioArgs {
    pub out: PathBuf,
    pub config: Option<PathBuf>,
    pub set: Vec<String>,
    pub bvh: Option<PathBuf>,
    /// Also write a contact sheet (PNG) of frame `sheet_frame`.
    pub contact_sheet: Option<PathBuf>,
    pub sheet_frame: usize,
    /// The action shown on the contact sheet (default: each subject's first sequence).
    pub sheet_action: Option<String>,
    /// Only write the contact sheet of the dataset already in `out`.
    pub sheet_only: bool,
    /// `out` may hold a dataset: render a new one and swap it in.
    pub replace: bool,
}

/// `geoaware studio`: loads the config, renders, prints a summary.
pub fn run_cli(req: &AdapterRequest, args: &StudioArgs) -> Result<(), StudioError> {
    let cfg: StudioConfig = crate::config::load(args.config.as_deref(), &args.set)?;
    validate(&cfg)?;
    if !args.sheet_only {
        let gpu = Gpu::new(req)?;
        eprintln!(
            "studio: {} subjects, {} cameras, {}x{}, adapter {}",
            cfg.subjects.len(),
            cfg.rig.cameras,
            cfg.width,
            cfg.height,
            gpu.info.name
        );
        let s = run_studio(&gpu, &cfg, &args.out, args.bvh.as_deref(), true, args.replace)?;
        eprintln!(
            "studio: wrote {} sequences, {} frames, {} images to {} in {:.1} s ({:.1} ms per frame)",
            s.sequences,
            s.frames,
            s.images,
            args.out.display(),
            s.seconds,
            1000.0 * s.seconds / s.frames.max(1) as f64
        );
    }
    if let Some(path) = &args.contact_sheet {
        let img = sheet::contact_sheet(&args.out, args.sheet_frame, args.sheet_action.as_deref())?;
        let png = crate::data::format::encode_png(img.as_raw(), img.width(), img.height(), "best")
            .map_err(|m| StudioError::Io { path: path.display().to_string(), message: m })?;
        crate::files::write_atomic(path, &png)?;
        eprintln!("studio: contact sheet {}", path.display());
    }
    Ok(())
}
