//! `geoaware validate DIR`: checks a dataset against the format of
//! [`super::format`] and reports every problem with its file and field
//! (it collects them all; it never stops at the first, and never panics on bad
//! input).
//!
//! Checked: `dataset.json` (parses; format name, version, units, the 17 joints
//! in order, bones, subjects and splits, sequences and their directories,
//! actions, frame counts, fps); per sequence `cameras.json` (parses; unique
//! names; width / height > 0; K finite, upper-triangular, K\[2\]\[2\] = 1, focal
//! lengths > 0; R finite, orthonormal and det = 1 to 1e-4; t finite; distortion
//! length); `poses.npy` (shape `[F, 17, 3]` with F = the sequence's `frames`;
//! finite; in front of every camera unless `boxes.json` gives the crops;
//! optional when `boxes.json` exists: an unlabelled sequence); the
//! frame files (exactly `000000.png .. F-1` per camera, no other PNGs) and
//! `background.png`, each a readable PNG of the camera's size; the optional
//! `boxes.json` (cameras, one box per frame, finite, non-empty). Warnings
//! (not failures): non-zero distortion (the loader ignores it), directories not
//! named by `cameras.json`.

use std::collections::HashSet;
use std::fmt;
use std::path::{Path, PathBuf};

use super::format::{self, BoxesJson, CameraJson, DatasetInfo, FORMAT_NAME, FORMAT_VERSION, JOINTS};

/// Tolerance of the rotation checks (`|R R^T - I|`, `|det R - 1|`).
pub const ROTATION_TOL: f64 = 1e-4;
/// Most frames a sequence may have (split longer captures into sequences).
pub const MAX_FRAMES: usize = 10_000_000;

/// One problem: the file, the field within it (a JSON path, an array index, or
/// a property such as `size`), and what is wrong / how to fix it.
#[derive(Clone, Debug, PartialEq)]
pub struct Problem {
    pub file: String,
    pub field: String,
    pub message: String,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}: {}", self.file, self.field, self.message)
    }
}

/// The result of a validation.
#[derive(Clone, Debug, Default)]
pub struct Report {
    pub dir: PathBuf,
    /// Everything that makes the dataset unusable; empty = valid.
    pub problems: Vec<Problem>,
    /// Things worth knowing that do not fail validation.
    pub warnings: Vec<Problem>,
    pub subjects: usize,
    pub sequences: usize,
    pub cameras: usize,
    /// Frames summed over sequences (per camera count once).
    pub frames: usize,
    /// PNG files checked.
    pub images: usize,
}

impl Report {
    pub fn ok(&self) -> bool {
        self.problems.is_empty()
    }

    /// One line: counts and verdict.
    pub fn summary(&self) -> String {
        format!(
            "{}: {} subject(s), {} sequence(s), {} camera(s), {} frame(s), {} image(s) checked: {} problem(s), {} warning(s) -> {}",
            self.dir.display(),
            self.subjects,
            self.sequences,
            self.cameras,
            self.frames,
            self.images,
            self.problems.len(),
            self.warnings.len(),
            if self.ok() { "OK" } else { "INVALID" }
        )
    }
}

/// Validation options.
#[derive(Clone, Debug)]
pub struct ValidateOptions {
    /// Decode every PNG fully (finds truncated files); `false` reads headers only.
    pub decode: bool,
}

impl Default for ValidateOptions {
    fn default() -> Self {
        Self { decode: true }
    }
}

/// Validates `dir` with full PNG decoding.
pub fn validate(dir: &Path) -> Report {
    validate_with(dir, &ValidateOptions::default())
}

struct Ctx {
    r: Report,
}

impl Ctx {
    fn bad(&mut self, file: &Path, field: impl Into<String>, message: impl Into<String>) {
        self.r.problems.push(Problem {
            file: file.display().to_string(),
            field: field.into(),
            message: message.into(),
        });
    }
    fn warn(&mut self, file: &Path, field: impl Into<String>, message: impl Into<String>) {
        self.r.warnings.push(Problem {
            file: file.display().to_string(),
            field: field.into(),
            message: message.into(),
        });
    }
}

/// What is at `path` when it is not a directory: "does not exist", "is a
/// file, not a directory", "is a symbolic link to nothing", or the operating
/// system's words (a link loop, a name too long); None for a directory.
fn not_a_dir(path: &Path) -> Option<String> {
    match std::fs::metadata(path) {
        Ok(m) if m.is_dir() => None,
        Ok(_) => Some("is a file, not a directory".into()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Some(if std::fs::symlink_metadata(path).is_ok() {
            "is a symbolic link to nothing (its target does not exist)".into()
        } else {
            "does not exist".into()
        }),
        Err(e) => Some(format!("cannot be opened ({e})")),
    }
}

/// Validates `dir`.
pub fn validate_with(dir: &Path, opts: &ValidateOptions) -> Report {
    let mut cx = Ctx { r: Report { dir: dir.to_path_buf(), ..Report::default() } };
    let info_path = dir.join("dataset.json");
    if let Some(why) = not_a_dir(dir) {
        cx.bad(dir, "(directory)", format!("{why}; give the dataset's top directory (the one with dataset.json)"));
        return cx.r;
    }
    if !info_path.is_file() {
        cx.bad(
            &info_path,
            "(file)",
            format!("{}; every dataset has a dataset.json at its top (see docs/dataset.md)", absent(&info_path)),
        );
        return cx.r;
    }
    let info: DatasetInfo = match format::read_json(&info_path) {
        Ok(i) => i,
        Err(e) => {
            cx.bad(&info_path, "(parse)", format!("cannot parse: {}", fe_msg(e)));
            return cx.r;
        }
    };
    check_info(&mut cx, &info_path, &info);
    cx.r.subjects = info.subjects.len();
    let mut images = Vec::new();
    for (i, s) in info.sequences.iter().enumerate() {
        if !safe_name(&s.subject) || !safe_name(&s.name) {
            continue; // reported by check_info
        }
        let sdir = dir.join(&s.subject).join(&s.name);
        if let Some(why) = not_a_dir(&sdir) {
            cx.bad(
                &sdir,
                format!("sequences[{i}]"),
                format!("the sequence directory {why} (dataset.json names {}/{})", s.subject, s.name),
            );
            continue;
        }
        if s.frames > MAX_FRAMES {
            continue; // reported by check_info
        }
        cx.r.sequences += 1;
        cx.r.frames += s.frames;
        check_sequence(&mut cx, &sdir, s.frames, &mut images);
    }
    cx.r.images = images.len();
    for p in check_images(&images, opts.decode) {
        cx.r.problems.push(p);
    }
    cx.r
}

/// The message of a format error without its path (the problem names the file).
fn fe_msg(e: format::FormatError) -> String {
    match e {
        format::FormatError::File { message, .. } => message,
    }
}

/// Why a required file is not usable: "missing", or what is there instead.
fn absent(p: &Path) -> String {
    if crate::files::something_at(p) {
        crate::files::not_a_file(p).unwrap_or_else(|| "unreadable".into())
    } else {
        "missing".into()
    }
}

fn safe_name(s: &str) -> bool {
    !s.is_empty() && s != "." && s != ".." && !s.contains(['/', '\\']) && !s.contains('\0')
}

fn check_info(cx: &mut Ctx, p: &Path, info: &DatasetInfo) {
    if info.format != FORMAT_NAME {
        cx.bad(p, "format", format!("'{}' is not a known format; expected '{FORMAT_NAME}'", info.format));
    }
    if info.version != FORMAT_VERSION {
        cx.bad(
            p,
            "version",
            format!("version {} is not supported; this geoaware reads version {FORMAT_VERSION}", info.version),
        );
    }
    if info.units != "mm" {
        cx.bad(p, "units", format!("'{}': positions must be in millimetres, write \"mm\"", info.units));
    }
    if info.joints != JOINTS {
        cx.bad(
            p,
            "joints",
            format!(
                "must be the 17 Human3.6M joints in this order: {} (got {} joints)",
                JOINTS.join(", "),
                info.joints.len()
            ),
        );
    }
    for (i, b) in info.bones.iter().enumerate() {
        if b[0] >= info.joints.len() || b[1] >= info.joints.len() || b[0] == b[1] {
            cx.bad(
                p,
                format!("bones[{i}]"),
                format!("{b:?} is not a pair of two different joint indices < {}", info.joints.len()),
            );
        }
    }
    if info.subjects.is_empty() {
        cx.bad(p, "subjects", "no subjects");
    } else if !info.subjects.iter().any(|s| s.split == "train") {
        cx.bad(
            p,
            "subjects",
            "no subject has split \"train\": stage one trains on the training subjects; mark at least one \"train\"",
        );
    } else if !info.subjects.iter().any(|s| s.split == "test") {
        cx.warn(
            p,
            "subjects",
            "no subject has split \"test\": training works, but eval-nvs and eval report on the test subjects",
        );
    }
    let mut names = HashSet::new();
    for (i, s) in info.subjects.iter().enumerate() {
        if !safe_name(&s.name) {
            cx.bad(p, format!("subjects[{i}].name"), format!("'{}' is not a usable directory name", s.name));
        }
        if !names.insert(s.name.as_str()) {
            cx.bad(p, format!("subjects[{i}].name"), format!("subject '{}' is listed twice", s.name));
        }
        if s.split != "train" && s.split != "test" {
            cx.bad(p, format!("subjects[{i}].split"), format!("'{}' must be \"train\" or \"test\"", s.split));
        }
    }
    if info.sequences.is_empty() {
        cx.bad(p, "sequences", "no sequences");
    }
    let mut seqs = HashSet::new();
    for (i, s) in info.sequences.iter().enumerate() {
        if !names.contains(s.subject.as_str()) {
            cx.bad(p, format!("sequences[{i}].subject"), format!("'{}' is not in subjects", s.subject));
        }
        if !safe_name(&s.subject) {
            cx.bad(p, format!("sequences[{i}].subject"), format!("'{}' is not a usable directory name", s.subject));
        }
        if !safe_name(&s.name) {
            cx.bad(p, format!("sequences[{i}].name"), format!("'{}' is not a usable directory name", s.name));
        }
        if !seqs.insert((s.subject.as_str(), s.name.as_str())) {
            cx.bad(p, format!("sequences[{i}].name"), format!("{}/{} is listed twice", s.subject, s.name));
        }
        if !info.actions.contains(&s.action) {
            cx.bad(p, format!("sequences[{i}].action"), format!("'{}' is not in actions {:?}", s.action, info.actions));
        }
        if s.frames == 0 || s.frames > MAX_FRAMES {
            cx.bad(p, format!("sequences[{i}].frames"), format!("{} must be in 1 ..= {MAX_FRAMES}", s.frames));
        }
        if !(s.fps.is_finite() && s.fps > 0.0) {
            cx.bad(p, format!("sequences[{i}].fps"), format!("{} must be a positive number", s.fps));
        }
    }
}

fn finite9(m: &[[f64; 3]; 3]) -> bool {
    m.iter().flatten().all(|v| v.is_finite())
}

/// Checks one camera entry; returns whether it is usable for projection.
fn check_camera(cx: &mut Ctx, p: &Path, i: usize, c: &CameraJson) -> bool {
    let f = |x: &str| format!("[{i}].{x}");
    let who = format!("camera '{}'", c.name);
    let mut ok = true;
    if c.width == 0 || c.height == 0 {
        cx.bad(p, f("width/height"), format!("{who}: image size {}x{} must be positive", c.width, c.height));
    }
    let k = &c.k;
    if !finite9(k) {
        cx.bad(p, f("K"), format!("{who}: K has non-finite entries"));
        ok = false;
    } else {
        if k[1][0] != 0.0 || k[2][0] != 0.0 || k[2][1] != 0.0 {
            cx.bad(
                p,
                f("K"),
                format!("{who}: K must be upper-triangular [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got {k:?}"),
            );
            ok = false;
        }
        if (k[2][2] - 1.0).abs() > 1e-9 {
            cx.bad(p, f("K"), format!("{who}: K[2][2] must be 1 (got {}); divide K by it", k[2][2]));
            ok = false;
        }
        if !(k[0][0] > 0.0 && k[1][1] > 0.0) {
            cx.bad(
                p,
                f("K"),
                format!("{who}: focal lengths K[0][0] = {} and K[1][1] = {} must be positive", k[0][0], k[1][1]),
            );
            ok = false;
        }
    }
    let r = &c.r;
    if !finite9(r) {
        cx.bad(p, f("R"), format!("{who}: R has non-finite entries"));
        ok = false;
    } else {
        use super::camera::{det, mat_mul, max_abs_diff, transpose, IDENTITY};
        let e = max_abs_diff(&mat_mul(r, &transpose(r)), &IDENTITY);
        if e > ROTATION_TOL {
            cx.bad(p, f("R"), format!("{who}: R is not orthonormal (|R R^T - I| = {e:.3e} > {ROTATION_TOL:e}); R must be the world-to-camera rotation"));
            ok = false;
        }
        let d = det(r);
        if e <= ROTATION_TOL && (d - 1.0).abs() > ROTATION_TOL {
            cx.bad(
                p,
                f("R"),
                format!("{who}: det R = {d:.6} but a rotation has det 1 (a reflection? flip one axis of the camera)"),
            );
            ok = false;
        }
    }
    if c.t.iter().any(|v| !v.is_finite()) {
        cx.bad(p, f("t"), format!("{who}: t has non-finite entries"));
        ok = false;
    }
    if !matches!(c.dist.len(), 0 | 4 | 5 | 8) || c.dist.iter().any(|v| !v.is_finite()) {
        cx.bad(
            p,
            f("dist"),
            format!(
                "{who}: dist must be 0, 4, 5 or 8 finite coefficients (OpenCV order k1 k2 p1 p2 [k3 ...]), got {:?}",
                c.dist
            ),
        );
    } else if c.dist.iter().any(|&v| v != 0.0) {
        cx.warn(
            p,
            f("dist"),
            format!("{who}: non-zero distortion is ignored by the loader; undistort the images first"),
        );
    }
    ok
}

struct ImageJob {
    path: PathBuf,
    width: u32,
    height: u32,
    camera: String,
}

fn check_sequence(cx: &mut Ctx, sdir: &Path, frames: usize, images: &mut Vec<ImageJob>) {
    let cpath = sdir.join("cameras.json");
    let cams: Option<Vec<CameraJson>> = if !cpath.is_file() {
        cx.bad(&cpath, "(file)", format!("{}; a list of cameras (name, width, height, K, R, t, dist)", absent(&cpath)));
        None
    } else {
        match format::read_json(&cpath) {
            Ok(c) => Some(c),
            Err(e) => {
                cx.bad(&cpath, "(parse)", format!("cannot parse: {}", fe_msg(e)));
                // Still check the frames of the cameras whose name and size can be read.
                for c in lenient_cameras(&cpath) {
                    check_frames(cx, sdir, &c, frames, images);
                }
                None
            }
        }
    };
    let mut usable = Vec::new();
    if let Some(cams) = &cams {
        if cams.is_empty() {
            cx.bad(&cpath, "(list)", "no cameras");
        }
        let mut names = HashSet::new();
        for (i, c) in cams.iter().enumerate() {
            if !safe_name(&c.name) {
                cx.bad(&cpath, format!("[{i}].name"), format!("'{}' is not a usable directory name", c.name));
                continue;
            }
            if !names.insert(c.name.clone()) {
                cx.bad(&cpath, format!("[{i}].name"), format!("camera '{}' is listed twice", c.name));
                continue;
            }
            cx.r.cameras += 1;
            let ok = check_camera(cx, &cpath, i, c);
            check_frames(cx, sdir, c, frames, images);
            if ok {
                usable.push(c.clone());
            }
        }
        // Directories the cameras do not name.
        if let Ok(rd) = std::fs::read_dir(sdir) {
            for e in rd.flatten() {
                let n = e.file_name().to_string_lossy().to_string();
                if e.path().is_dir() && !names.contains(&n) {
                    cx.warn(&e.path(), "(directory)", "not a camera of cameras.json; ignored");
                }
            }
        }
    }
    let boxes = check_boxes(cx, sdir, cams.as_deref(), frames);
    check_poses(cx, sdir, frames, &usable, boxes);
}

/// Cameras of an invalid cameras.json whose `name`, `width` and `height` can
/// still be read (K, R, t left as identity / zero; used only to check frames).
fn lenient_cameras(p: &Path) -> Vec<CameraJson> {
    let Ok(text) = std::fs::read_to_string(p) else { return Vec::new() };
    let Ok(serde_json::Value::Array(list)) = serde_json::from_str::<serde_json::Value>(&text) else {
        return Vec::new();
    };
    list.iter()
        .filter_map(|v| {
            let name = v.get("name")?.as_str()?.to_string();
            let width = u32::try_from(v.get("width")?.as_u64()?).ok()?;
            let height = u32::try_from(v.get("height")?.as_u64()?).ok()?;
            safe_name(&name).then(|| CameraJson {
                name,
                width,
                height,
                k: super::camera::IDENTITY,
                r: super::camera::IDENTITY,
                t: [0.0; 3],
                dist: Vec::new(),
            })
        })
        .collect()
}

fn check_frames(cx: &mut Ctx, sdir: &Path, c: &CameraJson, frames: usize, images: &mut Vec<ImageJob>) {
    let cdir = sdir.join(&c.name);
    if !cdir.is_dir() {
        cx.bad(&cdir, "(directory)", format!("camera '{}' has no image directory", c.name));
        return;
    }
    let job = |path: PathBuf| ImageJob { path, width: c.width, height: c.height, camera: c.name.clone() };
    let bg = cdir.join("background.png");
    if bg.is_file() {
        images.push(job(bg));
    } else if crate::files::something_at(&bg) {
        let what = crate::files::not_a_file(&bg).unwrap_or_default();
        cx.bad(&bg, "background", format!("{what}; the background must be a PNG file"));
    } else {
        cx.bad(
            &bg,
            "background",
            format!("camera '{}' has no background image (the empty scene, same size as its frames)", c.name),
        );
    }
    // Missing frames, reported as ranges.
    let mut start: Option<usize> = None;
    let flush = |cx: &mut Ctx, a: usize, b: usize| {
        let first = sdir.join(format::frame_path(&c.name, a));
        let msg = if a == b {
            "missing frame".to_string()
        } else {
            format!("missing frames {a:06}.png .. {b:06}.png ({} files)", b - a + 1)
        };
        cx.bad(
            &first,
            "frames",
            format!("{msg}; every camera needs frames 000000.png .. {:06}.png", frames.saturating_sub(1)),
        );
    };
    for f in 0..frames {
        let p = sdir.join(format::frame_path(&c.name, f));
        let what = crate::files::not_a_file(&p);
        if what.is_some() && crate::files::something_at(&p) {
            // There, but not a readable file: say what it is (a directory, a
            // FIFO, a broken link), not "missing".
            if let Some(a) = start.take() {
                flush(cx, a, f - 1);
            }
            cx.bad(&p, "frames", format!("{}; every frame must be a PNG file", what.unwrap_or_default()));
            continue;
        }
        if what.is_none() {
            if let Some(a) = start.take() {
                flush(cx, a, f - 1);
            }
            images.push(job(p));
        } else if start.is_none() {
            start = Some(f);
        }
    }
    if let Some(a) = start {
        flush(cx, a, frames - 1);
    }
    // Extra PNGs.
    let Ok(rd) = std::fs::read_dir(&cdir) else { return };
    let mut extra: Vec<String> = rd
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n.to_ascii_lowercase().ends_with(".png") && n != "background.png")
        .filter(|n| {
            let stem = &n[..n.len() - 4];
            !(n.ends_with(".png")
                && stem.len() == 6
                && stem.bytes().all(|b| b.is_ascii_digit())
                && stem.parse::<usize>().is_ok_and(|i| i < frames))
        })
        .collect();
    extra.sort();
    for n in extra {
        cx.bad(
            &cdir.join(&n),
            "frames",
            format!("extra image: frames are 000000.png .. {:06}.png (dataset.json's frames = {frames}); remove it or fix the count", frames.saturating_sub(1)),
        );
    }
}

fn check_boxes(cx: &mut Ctx, sdir: &Path, cams: Option<&[CameraJson]>, frames: usize) -> bool {
    let p = sdir.join("boxes.json");
    if !crate::files::something_at(&p) {
        return false;
    }
    let b: BoxesJson = match format::read_json(&p) {
        Ok(b) => b,
        Err(e) => {
            cx.bad(
                &p,
                "(parse)",
                format!("cannot parse: {} (expected {{\"camera\": [[x0, y0, x1, y1], ...one per frame]}})", fe_msg(e)),
            );
            return false;
        }
    };
    let names: Vec<&str> = cams.unwrap_or(&[]).iter().map(|c| c.name.as_str()).collect();
    let mut ok = true;
    for n in &names {
        if !b.contains_key(*n) {
            cx.bad(&p, *n, "no boxes for this camera");
            ok = false;
        }
    }
    for (cam, list) in &b {
        if cams.is_some() && !names.contains(&cam.as_str()) {
            cx.bad(&p, cam.as_str(), "not a camera of cameras.json");
        }
        if list.len() != frames {
            cx.bad(&p, cam.as_str(), format!("{} boxes but {frames} frames", list.len()));
            ok = false;
        }
        if let Some(i) = list.iter().position(|x| !(x.iter().all(|v| v.is_finite()) && x[2] > x[0] && x[3] > x[1])) {
            cx.bad(
                &p,
                format!("{cam}[{i}]"),
                format!("box {:?} must be finite [x0, y0, x1, y1] with x0 < x1, y0 < y1", list[i]),
            );
            ok = false;
        } else if let Some(c) = cams.unwrap_or(&[]).iter().find(|c| c.name == *cam) {
            // A box must overlap its image, or the crop shows no person.
            let (w, h) = (c.width as f64, c.height as f64);
            let outside: Vec<usize> = (0..list.len())
                .filter(|&i| list[i][2] <= 0.0 || list[i][0] >= w || list[i][3] <= 0.0 || list[i][1] >= h)
                .collect();
            if let Some(&i) = outside.first() {
                cx.bad(
                    &p,
                    format!("{cam}[{i}]"),
                    format!(
                        "box {:?} lies entirely outside camera '{cam}''s {}x{} image ({} such box(es)); boxes are \
                         pixel coordinates [x0, y0, x1, y1] of the person in that image",
                        list[i],
                        c.width,
                        c.height,
                        outside.len()
                    ),
                );
                ok = false;
            }
        }
    }
    ok
}

fn check_poses(cx: &mut Ctx, sdir: &Path, frames: usize, cams: &[CameraJson], boxes: bool) {
    let p = sdir.join("poses.npy");
    if !crate::files::something_at(&p) && boxes {
        return; // unlabelled: the crops come from boxes.json
    }
    if !p.is_file() {
        cx.bad(
            &p,
            "(file)",
            format!(
                "{}; float32 [F, 17, 3] world joints in mm (or give boxes.json for a sequence without poses)",
                absent(&p)
            ),
        );
        return;
    }
    let (shape, data) = match format::read_npy_f32(&p) {
        Ok(x) => x,
        Err(e) => {
            cx.bad(&p, "(parse)", format!("cannot read: {}", fe_msg(e)));
            return;
        }
    };
    if shape.len() != 3 || shape[1] != 17 || shape[2] != 3 {
        cx.bad(&p, "shape", format!("{shape:?} must be [F, 17, 3] (frames, Human3.6M joints, xyz mm)"));
        return;
    }
    if shape[0] != frames {
        cx.bad(
            &p,
            "shape",
            format!("{} poses but dataset.json's frames = {frames} (and {frames} frame files per camera)", shape[0]),
        );
    }
    let bad: Vec<usize> = (0..data.len()).filter(|&i| !data[i].is_finite()).collect();
    if let Some(&i) = bad.first() {
        let (f, j, c) = (i / 51, (i / 3) % 17, i % 3);
        cx.bad(
            &p,
            format!("[{f}][{j}][{c}]"),
            format!(
                "{} non-finite value(s) (NaN / inf), first at frame {f}, joint {} ({}), coordinate {c}",
                bad.len(),
                j,
                JOINTS[j]
            ),
        );
        return;
    }
    if boxes {
        return;
    }
    // Crops come from the projected joints: they must be in front of each camera.
    for c in cams {
        let mut behind = 0;
        let mut first = None;
        for (i, q) in data.chunks_exact(3).enumerate() {
            let z = (0..3).map(|k| c.r[2][k] * q[k] as f64).sum::<f64>() + c.t[2];
            if z <= 0.0 {
                behind += 1;
                first.get_or_insert(i);
            }
        }
        if let Some(i) = first {
            cx.bad(
                &p,
                format!("[{}][{}]", i / 17, i % 17),
                format!("{behind} joint position(s) are behind camera '{}' (first: frame {}, joint {}); check R and t (x_cam = R x_world + t, mm) or give boxes.json", c.name, i / 17, JOINTS[i % 17]),
            );
        }
    }
}

fn check_one_image(j: &ImageJob, decode: bool) -> Option<Problem> {
    let prob =
        |field: &str, message: String| Problem { file: j.path.display().to_string(), field: field.into(), message };
    let mut reader = match image::ImageReader::open(&j.path) {
        Ok(r) => r,
        Err(e) => return Some(prob("(file)", format!("cannot read: {e}"))),
    };
    reader.set_format(image::ImageFormat::Png);
    let dims = if decode { reader.decode().map(|im| (im.width(), im.height())) } else { reader.into_dimensions() };
    match dims {
        Err(e) => Some(prob("(png)", format!("unreadable PNG: {e}"))),
        Ok((w, h)) if (w, h) != (j.width, j.height) => Some(prob(
            "size",
            format!(
                "image is {w}x{h} but cameras.json gives camera '{}' width x height = {}x{}",
                j.camera, j.width, j.height
            ),
        )),
        Ok(_) => None,
    }
}

/// A decoder panic on a malformed file becomes a problem, not a crash.
fn guarded(j: &ImageJob, decode: bool) -> Option<Problem> {
    std::panic::catch_unwind(|| check_one_image(j, decode)).unwrap_or_else(|_| {
        Some(Problem {
            file: j.path.display().to_string(),
            field: "(png)".into(),
            message: "unreadable PNG (the decoder failed)".into(),
        })
    })
}

fn check_images(jobs: &[ImageJob], decode: bool) -> Vec<Problem> {
    let threads = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1).clamp(1, 8);
    let chunk = jobs.len().div_ceil(threads).max(1);
    let mut out: Vec<Problem> = std::thread::scope(|s| {
        let hs: Vec<_> = jobs
            .chunks(chunk)
            .map(|part| s.spawn(move || part.iter().filter_map(|j| guarded(j, decode)).collect::<Vec<_>>()))
            .collect();
        hs.into_iter().flat_map(|h| h.join().unwrap_or_default()).collect()
    });
    out.sort_by(|a, b| a.file.cmp(&b.file));
    out
}

/// Errors of [`run_validate`].
#[derive(Debug, thiserror::Error)]
pub enum ValidateError {
    #[error("{dir}: {count} problem(s) found; fix them and run `geoaware validate` again")]
    Invalid { dir: String, count: usize },
}

/// The `validate` subcommand: prints every problem and warning, then the
/// summary; `Err` when there is any problem.
pub fn run_validate(dir: &Path, quick: bool) -> Result<(), ValidateError> {
    let r = validate_with(dir, &ValidateOptions { decode: !quick });
    for p in &r.problems {
        println!("problem: {p}");
    }
    for w in &r.warnings {
        println!("warning: {w}");
    }
    println!("{}", r.summary());
    if r.ok() {
        Ok(())
    } else {
        Err(ValidateError::Invalid { dir: dir.display().to_string(), count: r.problems.len() })
    }
}
