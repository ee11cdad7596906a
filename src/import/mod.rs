//! `geoaware import rig`: a calibrated, synchronised multi-camera capture of
//! one person (videos or folders of frames) into the dataset format.
//!
//! What it does, per camera (see docs/import.md):
//! 1. reads the calibration ([`calibration`]: OpenCV JSON / YAML, anipose /
//!    Pose2Sim TOML, Qualisys `.qca.txt`), in mm, world-to-camera;
//! 2. decodes the frames ([`video`]), skips the camera's `--offset` frames, and
//!    keeps every `source_fps / fps`-th frame (nearest), so frame i of the
//!    sequence is source frame `offset + round(i * step)` of every camera;
//! 3. undistorts each frame to the ideal pinhole with the same K (OpenCV's
//!    model, [`crate::data::camera::distort`]) and optionally rescales it
//!    (`--scale`, K scaled about pixel centres); `dist` is written as zeros;
//! 4. the background: a given image, else the temporal median of up to
//!    [`MEDIAN_FRAMES`] frames spread over the clip ([`person::median`]);
//! 5. the person's box per frame by background subtraction ([`person`]),
//!    written to `boxes.json` unless 3D poses are given (then crops come from
//!    the projected joints, as for the studio);
//! 6. optional 3D poses (`.npy` `[N, 17, 3]` mm on the synchronised source
//!    frames, or a `.trc` marker file, [`trc`]) subsampled like the frames.
//!
//! The sequence is written into a staging directory inside `--out`, checked
//! with `geoaware validate` there, and only then moved into place, with
//! `dataset.json` rewritten atomically: a failed import leaves an existing
//! dataset as it was. `--hold-out F` puts the last fraction F of the frames
//! into a sequence of the subject `<subject>-heldout` with split `test`, so
//! `eval-nvs` has held-out frames when the capture has one person.

pub mod calibration;
pub mod cdf;
pub mod h36m;
pub mod person;
pub mod trc;
pub mod video;

use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::data::camera::{self, M3};
use crate::data::format::{self, BoxesJson, CameraJson, DatasetInfo, SequenceJson, SubjectJson};
use crate::data::loader::Rgb;
use calibration::{CalibrationFormat, Convention, Units};
use video::FrameSource;

/// A camera's lens model, for undistortion at import (`dist` of the
/// calibration holds its coefficients).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Lens {
    /// OpenCV's: k1 k2 p1 p2 [k3 [k4 k5 k6]] ([`camera::distort`]).
    OpenCv,
    /// Human3.6M's, with `dist` = k1 k2 p1 p2 k3 ([`h36m::distort`]).
    Human36m,
}

impl Lens {
    /// Normalised ideal coordinates to distorted ones.
    pub fn distort(self, dist: &[f64], p: [f64; 2]) -> [f64; 2] {
        match self {
            Lens::OpenCv => camera::distort(dist, p),
            Lens::Human36m => h36m::distort(dist, p),
        }
    }
}

/// Most frames kept in memory per camera for the median background.
pub const MEDIAN_FRAMES: usize = 49;

/// An import error: what went wrong, naming the file, camera or flag.
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    #[error(transparent)]
    Calibration(#[from] calibration::CalibrationError),
    #[error("{0}")]
    Usage(String),
    #[error("{path}: {message}")]
    File { path: String, message: String },
}

impl From<crate::files::FileError> for ImportError {
    fn from(e: crate::files::FileError) -> Self {
        ImportError::File { path: e.path, message: e.message }
    }
}

impl From<format::FormatError> for ImportError {
    fn from(e: format::FormatError) -> Self {
        match e {
            format::FormatError::File { path, message } => ImportError::File { path, message },
        }
    }
}

type Result<T> = std::result::Result<T, ImportError>;

fn usage(m: impl Into<String>) -> ImportError {
    ImportError::Usage(m.into())
}

fn io_err(path: &Path, e: impl std::fmt::Display) -> ImportError {
    ImportError::File { path: path.display().to_string(), message: e.to_string() }
}

/// Options of `geoaware import rig` (the CLI's flags, see `--help`).
#[derive(Clone, Debug)]
pub struct RigOptions {
    pub calibration: PathBuf,
    pub calibration_format: Option<CalibrationFormat>,
    pub units: Units,
    pub convention: Convention,
    /// (camera name, or `None` for calibration order; video file or frame folder).
    pub inputs: Vec<(Option<String>, PathBuf)>,
    pub out: PathBuf,
    pub subject: String,
    pub action: String,
    /// Sequence directory name (default: the action).
    pub sequence: Option<String>,
    /// `train` or `test`.
    pub split: String,
    /// Frame rate to keep (default: the source's).
    pub fps: Option<f64>,
    /// Frame rate of frame folders (videos know theirs).
    pub source_fps: Option<f64>,
    /// (camera, first synchronised source frame).
    pub offsets: Vec<(String, usize)>,
    /// Most frames to import.
    pub max_frames: Option<usize>,
    /// Image scale (1 = as captured).
    pub scale: f64,
    /// (camera, background image) instead of the median.
    pub backgrounds: Vec<(String, PathBuf)>,
    /// Background-subtraction threshold, 0..255.
    pub threshold: u8,
    /// 3D poses: `.npy` (mm) or `.trc`.
    pub poses: Option<PathBuf>,
    /// `.trc` joint mapping overrides (`joint=MARKER[+MARKER...]`).
    pub trc_joints: Vec<String>,
    /// Fraction of the frames held out as a test subject (0 = none).
    pub hold_out: f64,
    /// Add to an existing dataset at `out`.
    pub append: bool,
    /// Frames a few pixels off their calibration's image size: how to align them.
    pub frame_align: FrameAlign,
}

/// How frames up to [`MAX_FRAME_MISMATCH`] pixels off the calibration's
/// image size (a codec's block padding: 1080 rows stored as 1088) are
/// brought to that size; the calibration's intrinsics, the principal point
/// included, are kept as they are.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum FrameAlign {
    /// The frame's top-left corner on the image's: crop or pad (edge pixels
    /// repeated) at the right and bottom.
    #[default]
    TopLeft,
    /// The frame's centre on the image's: crop or pad equally on both sides.
    Centre,
    /// Refuse frames of another size.
    Off,
}

/// The largest difference, in pixels per side, that [`FrameAlign`] aligns.
pub const MAX_FRAME_MISMATCH: usize = 16;

/// What an import did.
#[derive(Clone, Debug)]
pub struct RigReport {
    /// Sequence directories written (`subject/sequence`).
    pub sequences: Vec<String>,
    pub cameras: Vec<String>,
    pub frames: usize,
    pub fps: f64,
    /// Per camera: frames with no box of their own (given a neighbour's).
    pub boxes_filled: Vec<(String, usize)>,
    pub notes: Vec<String>,
    /// Wall time of the import, seconds.
    pub seconds: f64,
    /// Source duration imported per camera, seconds.
    pub source_seconds: f64,
}

/// One camera being imported.
struct CamJob {
    cam: CameraJson,
    input: PathBuf,
    offset: usize,
    /// Output K (after scaling) and the remap from output to source pixels.
    k_out: M3,
    size_out: (usize, usize),
    map: Option<Vec<Option<(f64, f64)>>>,
    lens: Lens,
    /// The size of the source's frames (set from its first frame).
    raw: (usize, usize),
    /// Frames of another size than the calibration's image: brought to that
    /// size (width, height) with this alignment first.
    fit: Option<((usize, usize), FrameAlign)>,
}

/// `im` brought to the calibration's image size of `j` (when they differ):
/// cropped, or padded by repeating its edge pixels, as `j.fit` aligns it.
fn fit_frame(j: &CamJob, im: Rgb) -> Rgb {
    let Some(((tw, th), align)) = j.fit else { return im };
    if (im.width, im.height) == (tw, th) || im.width == 0 || im.height == 0 {
        return im;
    }
    let (ox, oy) = match align {
        FrameAlign::Centre => ((tw as i64 - im.width as i64) / 2, (th as i64 - im.height as i64) / 2),
        _ => (0, 0),
    };
    let mut data = vec![0u8; tw * th * 3];
    for y in 0..th {
        let sy = (y as i64 - oy).clamp(0, im.height as i64 - 1) as usize;
        for x in 0..tw {
            let sx = (x as i64 - ox).clamp(0, im.width as i64 - 1) as usize;
            let (d, s) = (3 * (y * tw + x), 3 * (sy * im.width + sx));
            data[d..d + 3].copy_from_slice(&im.data[s..s + 3]);
        }
    }
    Rgb { width: tw, height: th, data }
}

/// Runs `geoaware import rig` (see the module docs).
pub fn import_rig(o: &RigOptions) -> Result<RigReport> {
    check_options(o)?;
    let cal = calibration::read(&o.calibration, o.calibration_format, o.units, o.convention)?;
    calibration::check_convention(&cal.cameras).map_err(|m| usage(format!("{}: {m}", o.calibration.display())))?;
    import_capture(o, &cal, Lens::OpenCv, None)
}

/// The part of [`import_rig`] after the calibration: `cal` read by the
/// caller, `lens` its lens model, `poses` given directly (rows = synchronised
/// source frames) instead of `o.poses`.
pub fn import_capture(
    o: &RigOptions,
    cal: &calibration::Calibration,
    lens: Lens,
    poses: Option<Vec<[[f64; 3]; 17]>>,
) -> Result<RigReport> {
    let t0 = Instant::now();
    check_options(o)?;
    let mut notes = cal.notes.clone();
    let mut jobs = assign_inputs(o, &cal.cameras, &mut notes)?;
    for j in &mut jobs {
        j.lens = lens;
    }
    // Output: a new dataset or (with --append) an existing one, claimed for
    // this import alone; the staging folders of killed imports are removed.
    let lock = crate::files::claim_dir(&o.out, crate::files::DirKind::Dataset)?;
    crate::files::remove_stale_staging(&o.out, &[".import-"]);
    let result = import_claimed(o, cal, jobs, notes, poses, t0);
    drop(lock); // removes a directory it created that is still empty
    result
}

/// [`import_capture`] once `o.out` is claimed.
fn import_claimed(
    o: &RigOptions,
    cal: &calibration::Calibration,
    jobs: Vec<CamJob>,
    notes: Vec<String>,
    poses: Option<Vec<[[f64; 3]; 17]>>,
    t0: Instant,
) -> Result<RigReport> {
    let info_path = o.out.join("dataset.json");
    let existing: Option<DatasetInfo> = if info_path.is_file() {
        if !o.append {
            return Err(usage(format!(
                "{} is a dataset already; give --append to add this capture to it, or another --out",
                o.out.display()
            )));
        }
        Some(format::read_json(&info_path)?)
    } else {
        if std::fs::read_dir(&o.out).map_err(|e| io_err(&o.out, e))?.next().is_some() {
            return Err(usage(format!(
                "{} is not empty and holds no dataset.json; give an empty or new directory",
                o.out.display()
            )));
        }
        None
    };
    let seq_name = o.sequence.clone().unwrap_or_else(|| o.action.clone());
    let held_subject = format!("{}-heldout", o.subject);
    if let Some(info) = &existing {
        for (subj, split) in [(&o.subject, &o.split), (&held_subject, &"test".to_string())] {
            if subj == &held_subject && o.hold_out <= 0.0 {
                continue;
            }
            if info.sequences.iter().any(|s| &s.subject == subj && s.name == seq_name) {
                return Err(usage(format!(
                    "{}: subject '{subj}' already has a sequence '{seq_name}'; give another --sequence",
                    info_path.display()
                )));
            }
            if let Some(s) = info.subjects.iter().find(|s| &s.name == subj) {
                if &s.split != split {
                    return Err(usage(format!(
                        "{}: subject '{subj}' has split '{}', not '{split}'",
                        info_path.display(),
                        s.split
                    )));
                }
            }
        }
    }
    let staging = o.out.join(format!(".import-{}", std::process::id()));
    let result = import_into(o, cal, jobs, &staging, &seq_name, &held_subject, existing, notes, poses, t0);
    if result.is_err() {
        let _ = std::fs::remove_dir_all(&staging);
    }
    result
}

fn check_options(o: &RigOptions) -> Result<()> {
    if o.inputs.is_empty() {
        return Err(usage(
            "give each camera's video or frame folder: --video CAM=FILE (or --video FILE in calibration order)",
        ));
    }
    for (flag, name) in [("--subject", &o.subject), ("--action", &o.action)]
        .into_iter()
        .chain(o.sequence.as_ref().map(|s| ("--sequence", s)))
    {
        if name.is_empty() || name.starts_with('.') || name.contains(['/', '\\']) || name.chars().any(char::is_control)
        {
            return Err(usage(format!("{flag} '{name}': give a plain name (no '/', not starting with '.')")));
        }
    }
    if o.split != "train" && o.split != "test" {
        return Err(usage(format!("--split '{}': give train or test", o.split)));
    }
    for (flag, v) in [("--fps", o.fps), ("--source-fps", o.source_fps)] {
        if let Some(v) = v {
            if !(v > 0.0 && v <= 10_000.0) {
                return Err(usage(format!("{flag} {v}: give frames per second in (0, 10000]")));
            }
        }
    }
    if !(o.scale > 0.0 && o.scale <= 4.0) {
        return Err(usage(format!("--scale {}: give a factor in (0, 4]", o.scale)));
    }
    if !(0.0..0.9).contains(&o.hold_out) {
        return Err(usage(format!("--hold-out {}: give a fraction in [0, 0.9)", o.hold_out)));
    }
    if o.max_frames == Some(0) {
        return Err(usage("--max-frames 0: give at least 1"));
    }
    Ok(())
}

fn assign_inputs(o: &RigOptions, cams: &[CameraJson], notes: &mut Vec<String>) -> Result<Vec<CamJob>> {
    let names: Vec<&str> = cams.iter().map(|c| c.name.as_str()).collect();
    let named = o.inputs.iter().filter(|(n, _)| n.is_some()).count();
    if named != 0 && named != o.inputs.len() {
        return Err(usage("give every --video as CAM=FILE, or none (then in the calibration's camera order)"));
    }
    if o.inputs.len() > cams.len() {
        return Err(usage(format!(
            "{} videos / folders for {} cameras in {} ({})",
            o.inputs.len(),
            cams.len(),
            o.calibration.display(),
            names.join(", ")
        )));
    }
    let mut jobs = Vec::new();
    for (i, (name, path)) in o.inputs.iter().enumerate() {
        let cam = match name {
            Some(n) => cams.iter().find(|c| &c.name == n).ok_or_else(|| {
                usage(format!(
                    "--video {n}=...: no camera '{n}' in {}; its cameras: {}",
                    o.calibration.display(),
                    names.join(", ")
                ))
            })?,
            None => &cams[i],
        };
        if jobs.iter().any(|j: &CamJob| j.cam.name == cam.name) {
            return Err(usage(format!("camera '{}' is given two inputs", cam.name)));
        }
        jobs.push(CamJob {
            cam: cam.clone(),
            input: path.clone(),
            offset: 0,
            k_out: cam.k,
            size_out: (0, 0),
            map: None,
            lens: Lens::OpenCv,
            raw: (0, 0),
            fit: None,
        });
    }
    if jobs.len() < cams.len() {
        let used: Vec<&str> = jobs.iter().map(|j| j.cam.name.as_str()).collect();
        let unused: Vec<&str> = names.iter().filter(|n| !used.contains(n)).copied().collect();
        notes.push(format!("cameras without an input are left out: {}", unused.join(", ")));
    }
    for (cam, off) in &o.offsets {
        let j = jobs.iter_mut().find(|j| &j.cam.name == cam).ok_or_else(|| {
            usage(format!("--offset {cam}=...: no imported camera '{cam}' (cameras: {})", names.join(", ")))
        })?;
        j.offset = *off;
    }
    for (cam, _) in &o.backgrounds {
        if !jobs.iter().any(|j| &j.cam.name == cam) {
            return Err(usage(format!("--background {cam}=...: no imported camera '{cam}'")));
        }
    }
    Ok(jobs)
}

/// The output camera and remap for a source of `w x h`: scale about pixel
/// centres (`u' = s (u + 0.5) - 0.5`), then undistortion (output pixel ->
/// normalised -> distorted -> source pixel). `None` map: copy as is.
fn plan_camera(j: &mut CamJob, w: usize, h: usize, scale: f64) {
    let s = scale;
    let (wo, ho) = (((w as f64) * s).round().max(1.0) as usize, ((h as f64) * s).round().max(1.0) as usize);
    let k = j.cam.k;
    let k_out = [
        [k[0][0] * s, k[0][1] * s, s * (k[0][2] + 0.5) - 0.5],
        [0.0, k[1][1] * s, s * (k[1][2] + 0.5) - 0.5],
        [0.0, 0.0, 1.0],
    ];
    j.k_out = k_out;
    j.size_out = (wo, ho);
    let distorted = j.cam.dist.iter().any(|&d| d != 0.0);
    if !distorted && (wo, ho) == (w, h) {
        j.map = None;
        return;
    }
    let k_out_inv = camera::inverse(&k_out).unwrap_or(camera::IDENTITY);
    let mut map = Vec::with_capacity(wo * ho);
    for v in 0..ho {
        for u in 0..wo {
            let p = camera::mat_vec(&k_out_inv, [u as f64, v as f64, 1.0]);
            let q = j.lens.distort(&j.cam.dist, [p[0] / p[2], p[1] / p[2]]);
            let src = [k[0][0] * q[0] + k[0][1] * q[1] + k[0][2], k[1][1] * q[1] + k[1][2]];
            map.push(src.iter().all(|x| x.is_finite()).then_some((src[0], src[1])));
        }
    }
    j.map = Some(map);
}

fn remap(j: &CamJob, im: Rgb) -> Rgb {
    match &j.map {
        None => im,
        Some(map) => Rgb {
            width: j.size_out.0,
            height: j.size_out.1,
            data: crate::data::crop::remap_rgb8(&im.data, im.width, im.height, map, crate::data::crop::FILL_RGB),
        },
    }
}

fn write_png(path: &Path, im: &Rgb) -> Result<()> {
    let png = format::encode_png(&im.data, im.width as u32, im.height as u32, "fast").map_err(|m| io_err(path, m))?;
    std::fs::write(path, png).map_err(|e| io_err(path, e))
}

/// What one camera's pass produced.
struct CamFrames {
    count: usize,
    small: Vec<Rgb>,
    samples: Vec<Rgb>,
    factor: usize,
}

/// The (source, output) frame rates of camera `j`'s source: the output
/// rate must not exceed the source's, and every camera must share the rate
/// of the first (`first`). A source without a rate of its own (a frame
/// folder) and no `--source-fps` is taken at the output rate (25 fps
/// without `--fps`), said once in `notes`.
fn camera_rate(
    o: &RigOptions,
    j: &CamJob,
    src: &FrameSource,
    first: Option<(f64, f64)>,
    notes: &mut Vec<String>,
) -> Result<(f64, f64)> {
    let src_fps = src.fps().or(o.source_fps);
    let out_fps = o.fps.or(src_fps).unwrap_or(25.0);
    if src_fps.is_none() && !notes.iter().any(|n| n.starts_with("frame folders have no frame rate")) {
        notes.push(format!(
            "frame folders have no frame rate of their own (camera '{}'): taken as {out_fps} fps; give \
             --source-fps N (and --fps) if they were captured at another rate",
            j.cam.name
        ));
    }
    let src_fps = src_fps.unwrap_or(out_fps);
    if out_fps > src_fps * 1.0001 {
        return Err(usage(format!(
            "--fps {out_fps}: above camera '{}''s {src_fps} frames per second ({})",
            j.cam.name,
            j.input.display()
        )));
    }
    match first {
        Some((s, _)) if (s - src_fps).abs() > 1e-3 * s => Err(usage(format!(
            "camera '{}' runs at {src_fps} frames per second, the first camera at {s}; resample the videos \
             to one rate first (frames are synchronised by index)",
            j.cam.name
        ))),
        _ => Ok((src_fps, out_fps)),
    }
}

/// Checks the first frame's size against the calibration's image (a frame
/// at most [`MAX_FRAME_MISMATCH`] pixels off is aligned with it as
/// `o.frame_align` says, in a note), then plans the camera's output (scale
/// and undistortion) for it.
fn check_first_frame(o: &RigOptions, j: &mut CamJob, im: &Rgb, notes: &mut Vec<String>) -> Result<()> {
    let (w, h) = (j.cam.width as usize, j.cam.height as usize);
    j.raw = (im.width, im.height);
    // Near, and not the image turned a quarter (portrait against landscape).
    let near = w.abs_diff(im.width) <= MAX_FRAME_MISMATCH
        && h.abs_diff(im.height) <= MAX_FRAME_MISMATCH
        && (w, h) != (im.height, im.width);
    if (w, h) != (0, 0) && (w, h) != (im.width, im.height) && near && o.frame_align != FrameAlign::Off {
        let how = |have: usize, want: usize, side: &str| match have.cmp(&want) {
            std::cmp::Ordering::Less => format!("padded by {} px {side}", want - have),
            std::cmp::Ordering::Greater => format!("cropped by {} px {side}", have - want),
            std::cmp::Ordering::Equal => String::new(),
        };
        let (sx, sy) = match o.frame_align {
            FrameAlign::Centre => ("split between left and right", "split between top and bottom"),
            _ => ("at the right", "at the bottom"),
        };
        let parts: Vec<String> =
            [how(im.width, w, sx), how(im.height, h, sy)].into_iter().filter(|s| !s.is_empty()).collect();
        notes.push(format!(
            "camera '{}': frames are {}x{}, the calibration's image {w}x{h} (a codec's padding): {} to match, the \
             calibration kept as it is (--frame-align {}; off refuses)",
            j.cam.name,
            im.width,
            im.height,
            parts.join(" and "),
            match o.frame_align {
                FrameAlign::Centre => "centre",
                _ => "top-left",
            }
        ));
        j.fit = Some(((w, h), o.frame_align));
        plan_camera(j, w, h, o.scale);
        return Ok(());
    }
    if (w, h) != (0, 0) && (w, h) != (im.width, im.height) {
        let hint = if (w, h) == (im.height, im.width) {
            " (portrait against landscape: the calibration was made on the frames as the camera stored them; \
             rotate the video to match, or calibrate the rotated frames)"
        } else {
            ""
        };
        return Err(usage(format!(
            "{}: frames are {}x{} but the calibration of camera '{}' says {w}x{h}{hint}",
            j.input.display(),
            im.width,
            im.height,
            j.cam.name
        )));
    }
    j.cam.width = im.width as u32;
    j.cam.height = im.height as u32;
    plan_camera(j, im.width, im.height, o.scale);
    Ok(())
}

/// Pass 1 for one camera: its frames at the output rate (`step` source
/// frames apart, after its offset) written as PNGs to `dir`, each reduced
/// for the person detection, and up to [`MEDIAN_FRAMES`] spread samples for
/// the median background.
fn read_camera(
    o: &RigOptions,
    j: &mut CamJob,
    mut src: FrameSource,
    step: f64,
    dir: &Path,
    notes: &mut Vec<String>,
) -> Result<CamFrames> {
    std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
    for _ in 0..j.offset {
        if !src.skip()? {
            return Err(usage(format!("--offset {}={}: the source has fewer frames", j.cam.name, j.offset)));
        }
    }
    let (mut read_in, mut count, mut complete) = (0usize, 0usize, false);
    let mut small = Vec::new();
    let mut samples: Vec<Rgb> = Vec::new();
    let (mut stride, mut factor) = (1usize, 1usize);
    loop {
        if o.max_frames.is_some_and(|m| count >= m) {
            break;
        }
        // Skip to source frame round(count * step).
        let want = (count as f64 * step).round() as usize;
        while read_in < want {
            if !src.skip()? {
                complete = true;
                break;
            }
            read_in += 1;
        }
        if read_in < want {
            break;
        }
        let Some(im) = src.next_frame()? else {
            complete = true;
            break;
        };
        read_in += 1;
        if count == 0 {
            check_first_frame(o, j, &im, notes)?;
            factor = person::detect_factor(j.size_out.0, j.size_out.1);
        } else if (im.width, im.height) != j.raw {
            return Err(usage(format!(
                "{}: frame {count} is {}x{}, the first {}x{}",
                j.input.display(),
                im.width,
                im.height,
                j.raw.0,
                j.raw.1
            )));
        }
        let im = remap(j, fit_frame(j, im));
        write_png(&dir.join(format!("{count:06}.png")), &im)?;
        small.push(person::reduce(&im, factor));
        if count % stride == 0 {
            samples.push(im);
            if samples.len() > 2 * MEDIAN_FRAMES {
                samples = samples.into_iter().step_by(2).collect();
                stride *= 2;
            }
        }
        count += 1;
    }
    src.finish(complete)?;
    if count == 0 {
        return Err(usage(format!("{}: no frames after the offset", j.input.display())));
    }
    if samples.len() > MEDIAN_FRAMES {
        let k = samples.len().div_ceil(MEDIAN_FRAMES);
        samples = samples.into_iter().step_by(k).collect();
    }
    Ok(CamFrames { count, small, samples, factor })
}

/// Drops every camera's frames beyond the shortest camera's (said in a
/// note); returns the frame count kept.
fn trim_to_shortest(jobs: &[CamJob], per_cam: &[CamFrames], seq_dir: &Path, notes: &mut Vec<String>) -> Result<usize> {
    let frames = per_cam.iter().map(|c| c.count).min().unwrap_or(0);
    for (j, c) in jobs.iter().zip(per_cam) {
        for f in frames..c.count {
            let p = seq_dir.join(&j.cam.name).join(format!("{f:06}.png"));
            std::fs::remove_file(&p).map_err(|e| io_err(&p, e))?;
        }
        if c.count > frames {
            notes.push(format!(
                "camera '{}': {} frames beyond the shortest camera dropped",
                j.cam.name,
                c.count - frames
            ));
        }
    }
    Ok(frames)
}

/// Camera `j`'s background: its `--background` image, else the median of
/// its sampled frames (with a note when they are few).
fn camera_background(o: &RigOptions, j: &CamJob, c: &CamFrames, notes: &mut Vec<String>) -> Result<Rgb> {
    match o.backgrounds.iter().find(|(n, _)| n == &j.cam.name) {
        Some((_, p)) => {
            let mut im = video::read_image(p)?;
            if (im.width, im.height) == j.raw {
                im = fit_frame(j, im); // a still of the frames' own size
            }
            if (im.width, im.height) != (j.cam.width as usize, j.cam.height as usize) {
                return Err(usage(format!(
                    "--background {}={}: {}x{}, the camera's frames are {}x{}",
                    j.cam.name,
                    p.display(),
                    im.width,
                    im.height,
                    j.cam.width,
                    j.cam.height
                )));
            }
            Ok(remap(j, im))
        }
        None => {
            if c.samples.len() < 9 {
                notes.push(format!(
                    "camera '{}': the background is the median of only {} frames; give --background {}=IMAGE \
                     for a clean one",
                    j.cam.name,
                    c.samples.len(),
                    j.cam.name
                ));
            }
            let refs: Vec<&Rgb> = c.samples.iter().collect();
            Ok(person::median(&refs))
        }
    }
}

/// The person boxes of camera `j`'s first `frames` frames, found against
/// its background `bg`, gaps filled from neighbours; also how many were missing.
fn camera_boxes(o: &RigOptions, j: &CamJob, c: &CamFrames, bg: &Rgb, frames: usize) -> Result<(Vec<[f64; 4]>, usize)> {
    let bg_small = person::reduce(bg, c.factor);
    let found: Vec<Option<[f64; 4]>> =
        c.small[..frames].iter().map(|f| person::detect(f, &bg_small, c.factor, o.threshold, j.size_out)).collect();
    let missing = found.iter().filter(|b| b.is_none()).count();
    let filled = person::fill_gaps(&found).ok_or_else(|| {
        usage(format!(
            "camera '{}': no person found in any frame (nothing differs from the background by more than \
             --threshold {}); lower --threshold, give --background {}=IMAGE of the empty scene, or give --poses",
            j.cam.name, o.threshold, j.cam.name
        ))
    })?;
    Ok((filled, missing))
}

/// Moves the last `frames - n_train` frames of every camera (and a copy of
/// its background) from `seq_dir` to the held-out subject's sequence.
fn move_held_out(jobs: &[CamJob], seq_dir: &Path, held_dir: &Path, n_train: usize, frames: usize) -> Result<()> {
    for j in jobs {
        let (from, to) = (seq_dir.join(&j.cam.name), held_dir.join(&j.cam.name));
        std::fs::create_dir_all(&to).map_err(|e| io_err(&to, e))?;
        for f in n_train..frames {
            let (a, b) = (from.join(format!("{f:06}.png")), to.join(format!("{:06}.png", f - n_train)));
            std::fs::rename(&a, &b).map_err(|e| io_err(&a, e))?;
        }
        let bg = format::background_path(&j.cam.name);
        std::fs::copy(seq_dir.join(&bg), held_dir.join(&bg)).map_err(|e| io_err(&held_dir.join(&bg), e))?;
    }
    Ok(())
}

/// The sequences an import writes: (subject, split, first frame, end frame).
type Written = Vec<(String, String, usize, usize)>;

/// Validates the staged dataset (the one complaint a lone sequence always
/// raises, no training subject, left out).
fn validate_staging(staging: &Path) -> Result<()> {
    let report =
        crate::data::validate::validate_with(staging, &crate::data::validate::ValidateOptions { decode: false });
    let problems: Vec<String> = report
        .problems
        .iter()
        .filter(|p| !(p.field == "subjects" && p.message.contains("train")))
        .map(|p| p.to_string())
        .collect();
    match problems.first() {
        Some(first) => Err(usage(format!(
            "the imported sequence does not validate ({} problem(s)); first: {first}",
            problems.len()
        ))),
        None => Ok(()),
    }
}

/// Moves the staged sequences into `o.out` (undoing the moves on a failure),
/// then writes its `dataset.json` (atomically) with them added to `existing`.
fn move_into_place(
    o: &RigOptions,
    staging: &Path,
    seq_name: &str,
    written: &Written,
    existing: Option<DatasetInfo>,
    new_info: &DatasetInfo,
) -> Result<()> {
    let mut info =
        existing.unwrap_or(DatasetInfo { subjects: vec![], sequences: vec![], actions: vec![], ..new_info.clone() });
    let mut moved = Vec::new();
    for (subject, split, _, _) in written {
        let (from, to) = (staging.join(subject).join(seq_name), o.out.join(subject).join(seq_name));
        if to.exists() {
            return Err(usage(format!("{} exists (not listed in dataset.json); move it away first", to.display())));
        }
        std::fs::create_dir_all(o.out.join(subject)).map_err(|e| io_err(&o.out.join(subject), e))?;
        if let Err(e) = std::fs::rename(&from, &to) {
            for (f, t) in moved {
                let _ = std::fs::rename(t, f);
            }
            return Err(io_err(&to, e));
        }
        moved.push((from, to));
        if !info.subjects.iter().any(|s| &s.name == subject) {
            info.subjects.push(SubjectJson { name: subject.clone(), split: split.clone() });
        }
    }
    info.sequences.extend(new_info.sequences.iter().cloned());
    if !info.actions.contains(&o.action) {
        info.actions.push(o.action.clone());
    }
    let source = &new_info.source;
    info.source = if info.source.is_empty() { source.clone() } else { format!("{}; {source}", info.source) };
    format::write_json(&o.out.join("dataset.json"), &info)?;
    Ok(())
}

/// The import after the options are checked and the cameras planned: every
/// camera's frames (pass 1), backgrounds and boxes, poses, the held-out
/// split, the sequence files, validation, then the move into `o.out`.
#[allow(clippy::too_many_arguments)]
fn import_into(
    o: &RigOptions,
    cal: &calibration::Calibration,
    mut jobs: Vec<CamJob>,
    staging: &Path,
    seq_name: &str,
    held_subject: &str,
    existing: Option<DatasetInfo>,
    mut notes: Vec<String>,
    given_poses: Option<Vec<[[f64; 3]; 17]>>,
    t0: Instant,
) -> Result<RigReport> {
    let seq_dir = staging.join(&o.subject).join(seq_name);
    let mut per_cam: Vec<CamFrames> = Vec::new();
    let mut rate: Option<(f64, f64)> = None; // (source fps, output fps)
    for j in jobs.iter_mut() {
        let src = FrameSource::open(&j.input)?;
        let (src_fps, out_fps) = camera_rate(o, j, &src, rate, &mut notes)?;
        rate.get_or_insert((src_fps, out_fps));
        let dir = seq_dir.join(&j.cam.name);
        per_cam.push(read_camera(o, j, src, src_fps / out_fps, &dir, &mut notes)?);
    }
    let (src_fps, out_fps) = rate.unwrap_or((25.0, 25.0));
    let step = src_fps / out_fps;
    let frames = trim_to_shortest(&jobs, &per_cam, &seq_dir, &mut notes)?;
    // Backgrounds and boxes.
    let have_poses = given_poses.is_some();
    let mut boxes = BoxesJson::new();
    let mut boxes_filled = Vec::new();
    for (j, c) in jobs.iter().zip(per_cam.iter_mut()) {
        let bg = camera_background(o, j, c, &mut notes)?;
        c.samples.clear();
        write_png(&seq_dir.join(format::background_path(&j.cam.name)), &bg)?;
        if o.poses.is_none() && !have_poses {
            let (filled, missing) = camera_boxes(o, j, c, &bg, frames)?;
            boxes_filled.push((j.cam.name.clone(), missing));
            boxes.insert(j.cam.name.clone(), filled);
        }
        c.small.clear();
    }
    let poses: Option<Vec<[[f64; 3]; 17]>> = match (&o.poses, given_poses) {
        (_, Some(all)) => Some(subsample_poses(&all, 1.0, frames, step, &o.calibration)?),
        (Some(p), None) => Some(read_poses(p, o, frames, step, src_fps)?),
        (None, None) => None,
    };
    // Cameras as written: undistorted, scaled.
    let cams_out: Vec<CameraJson> = jobs
        .iter()
        .map(|j| CameraJson {
            width: j.size_out.0 as u32,
            height: j.size_out.1 as u32,
            k: j.k_out,
            dist: Vec::new(),
            ..j.cam.clone()
        })
        .collect();
    if jobs.iter().any(|j| j.cam.dist.iter().any(|&d| d != 0.0)) {
        notes.push("frames undistorted to the ideal pinhole (cameras.json's dist is zeros)".into());
    }
    // Split off the held-out frames.
    let n_test = if o.hold_out > 0.0 { ((frames as f64) * o.hold_out).round() as usize } else { 0 };
    let n_train = frames - n_test;
    if n_test > 0 && n_train == 0 {
        return Err(usage(format!("--hold-out {} leaves no frame of {frames} to train on", o.hold_out)));
    }
    let mut written: Written = vec![(o.subject.clone(), o.split.clone(), 0usize, n_train)];
    if n_test > 0 {
        written.push((held_subject.to_string(), "test".to_string(), n_train, frames));
        move_held_out(&jobs, &seq_dir, &staging.join(held_subject).join(seq_name), n_train, frames)?;
    }
    for (subject, _, a, b) in &written {
        let dir = staging.join(subject).join(seq_name);
        format::write_json(&dir.join("cameras.json"), &cams_out)?;
        if !boxes.is_empty() {
            let part: BoxesJson = boxes.iter().map(|(k, v)| (k.clone(), v[*a..*b].to_vec())).collect();
            format::write_json(&dir.join("boxes.json"), &part)?;
        }
        if let Some(p) = &poses {
            let flat: Vec<f32> = p[*a..*b].iter().flatten().flatten().map(|&v| v as f32).collect();
            format::write_npy_f32(&dir.join("poses.npy"), &[b - a, 17, 3], &flat)?;
        }
    }
    // The new sequences as a dataset of their own, validated before they move.
    let source = format!("geoaware import: {}, {} camera(s), {frames} frames at {out_fps} fps", cal.origin, jobs.len());
    let new_info = DatasetInfo {
        format: format::FORMAT_NAME.into(),
        version: format::FORMAT_VERSION,
        units: "mm".into(),
        subjects: written.iter().map(|(s, sp, _, _)| SubjectJson { name: s.clone(), split: sp.clone() }).collect(),
        sequences: written
            .iter()
            .map(|(s, _, a, b)| SequenceJson {
                subject: s.clone(),
                name: seq_name.to_string(),
                action: o.action.clone(),
                frames: b - a,
                fps: out_fps,
            })
            .collect(),
        actions: vec![o.action.clone()],
        joints: format::JOINTS.iter().map(|s| s.to_string()).collect(),
        bones: format::BONES.to_vec(),
        source,
    };
    format::write_json(&staging.join("dataset.json"), &new_info)?;
    validate_staging(staging)?;
    move_into_place(o, staging, seq_name, &written, existing, &new_info)?;
    let _ = std::fs::remove_dir_all(staging);
    Ok(RigReport {
        sequences: written.iter().map(|(s, _, _, _)| format!("{s}/{seq_name}")).collect(),
        cameras: jobs.iter().map(|j| j.cam.name.clone()).collect(),
        frames,
        fps: out_fps,
        boxes_filled,
        notes,
        seconds: t0.elapsed().as_secs_f64(),
        source_seconds: frames as f64 / out_fps,
    })
}

/// 3D poses for the `frames` kept frames: row `round(i * step)` of a `.npy`
/// (on the synchronised source frames), or the `.trc` row nearest in time.
fn read_poses(p: &Path, o: &RigOptions, frames: usize, step: f64, src_fps: f64) -> Result<Vec<[[f64; 3]; 17]>> {
    let is_trc = p.extension().is_some_and(|e| e.eq_ignore_ascii_case("trc"));
    let (all, rows_per_frame): (Vec<[[f64; 3]; 17]>, f64) = if is_trc {
        let text = crate::files::read_to_string(p)?;
        let t = trc::parse(&text).map_err(|m| io_err(p, m))?;
        (trc::to_joints(&t, &o.trc_joints).map_err(|m| io_err(p, m))?, t.rate / src_fps)
    } else {
        let (shape, data) = format::read_npy_f32(p)?;
        if shape.len() != 3 || shape[1] != 17 || shape[2] != 3 {
            return Err(io_err(p, format!("shape {shape:?}; give [frames, 17, 3] (Human3.6M joints, mm)")));
        }
        (format::poses_of(&data), 1.0)
    };
    subsample_poses(&all, rows_per_frame, frames, step, p)
}

/// Row `round(i * step * rows_per_frame)` of `all` for each kept frame `i`.
fn subsample_poses(
    all: &[[[f64; 3]; 17]],
    rows_per_frame: f64,
    frames: usize,
    step: f64,
    p: &Path,
) -> Result<Vec<[[f64; 3]; 17]>> {
    let mut out = Vec::with_capacity(frames);
    for i in 0..frames {
        let r = (i as f64 * step * rows_per_frame).round() as usize;
        let row = all.get(r).ok_or_else(|| {
            io_err(
                p,
                format!(
                    "{} pose rows; frame {i} of the import needs row {r} (rows are synchronised source frames)",
                    all.len()
                ),
            )
        })?;
        if let Some((j, _)) = row.iter().enumerate().find(|(_, q)| q.iter().any(|v| !v.is_finite())) {
            return Err(io_err(p, format!("row {r}, joint {} ({}): not finite", j, format::JOINTS[j])));
        }
        out.push(*row);
    }
    Ok(out)
}
