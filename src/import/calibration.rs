//! Camera calibrations of real rigs, read into the dataset format's cameras
//! (`x_cam = R x_world + t`, t in mm, pixels `~ K x_cam`, OpenCV distortion
//! order k1 k2 p1 p2 [k3 [k4 k5 k6]]).
//!
//! Formats ([`CalibrationFormat`], chosen by the file's extension unless given):
//! - **OpenCV, JSON or YAML** (`.json`, `.yml`, `.yaml`): one camera, or a map
//!   from camera name to camera, or a list of cameras with a `name`. A camera
//!   has intrinsics (`K`, `camera_matrix`, `cameraMatrix`, `mtx`, `matrix`,
//!   `intrinsics`), distortion (`dist`, `D`, `distortion_coefficients`,
//!   `dist_coeffs`, `distCoeffs`, `distortions`; optional), the rotation (`R`
//!   as 3x3, or `rvec` / `rotation` as a Rodrigues vector) and the translation
//!   (`t`, `T`, `tvec`, `translation`), and optionally its image size
//!   (`image_width` + `image_height`, `width` + `height`, or `size` /
//!   `image_size` = [w, h]). A matrix is a nested list, a flat list, or
//!   OpenCV's `!!opencv-matrix` (`rows`, `cols`, `data`); OpenCV's `%YAML:1.0`
//!   first line is accepted.
//! - **anipose / Pose2Sim TOML** (`.toml`): tables `[cam_N]` with `name`,
//!   `size`, `matrix`, `distortions`, `rotation` (Rodrigues), `translation`,
//!   `fisheye` (must be false); a `[metadata]` table is skipped. The same
//!   reader as OpenCV's, so the key names above work here too.
//! - **Qualisys** (`.qca.txt`, `.xml`): QTM's calibration export. Intrinsics
//!   are in 1/64 pixel (`focalLengthU/V`, `centerPointU/V`, minus the
//!   `fov_video` offset), the distortion `radialDistortion1..3`,
//!   `tangentalDistortion1..2` divided by 64 as Pose2Sim's converter does; the
//!   `transform` gives the camera's position in mm and a rotation whose rows
//!   (`r11 r12 r13`, ...) map world to QTM's camera axes (y up, looking down
//!   -z), turned here into OpenCV's (y down, +z forward) by a half turn about
//!   x. `viewrotation` other than 0 is refused.
//!
//! Units: the dataset is in mm. [`Units::Auto`] takes metres when the rig
//! spans less than 50 units (the largest distance between two camera centres,
//! or of a centre from the origin for one camera) and mm otherwise; the
//! choice is reported. Qualisys is always mm.
//! Convention: world-to-camera (OpenCV's, anipose's and Pose2Sim's) unless
//! told camera-to-world; [`check_convention`] tests that the optical axes meet
//! in front of the cameras and names the flag when the other convention fits.

use std::path::Path;

use serde_json::Value;

use crate::data::format::CameraJson;
use crate::geom::{self, mat_mul, mat_vec, scale, transpose, M3, V3};

/// A calibration error: the file, the field (JSON path, TOML table, XML
/// element) and what to do.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {field}: {message}")]
pub struct CalibrationError {
    pub path: String,
    pub field: String,
    pub message: String,
}

type Result<T> = std::result::Result<T, CalibrationError>;

/// The formats read (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum CalibrationFormat {
    /// OpenCV-style JSON.
    Json,
    /// OpenCV-style YAML (FileStorage's `%YAML:1.0` included).
    Yaml,
    /// anipose / Pose2Sim TOML.
    Toml,
    /// Qualisys QTM `.qca.txt` XML export.
    Qualisys,
}

impl CalibrationFormat {
    /// The format of a file by its name; `None` when the extension says nothing.
    pub fn of_path(path: &Path) -> Option<CalibrationFormat> {
        let name = path.file_name()?.to_string_lossy().to_ascii_lowercase();
        if name.ends_with(".qca.txt") || name.ends_with(".xml") {
            Some(CalibrationFormat::Qualisys)
        } else if name.ends_with(".json") {
            Some(CalibrationFormat::Json)
        } else if name.ends_with(".yml") || name.ends_with(".yaml") {
            Some(CalibrationFormat::Yaml)
        } else if name.ends_with(".toml") {
            Some(CalibrationFormat::Toml)
        } else {
            None
        }
    }
}

/// Length unit of the calibration's translations.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Units {
    /// Metres if the rig spans less than 50 units (see the module docs), else mm.
    Auto,
    Mm,
    Cm,
    M,
}

impl Units {
    fn to_mm(self) -> f64 {
        match self {
            Units::Mm | Units::Auto => 1.0,
            Units::Cm => 10.0,
            Units::M => 1000.0,
        }
    }
}

/// Direction of the calibration's `R, t`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Convention {
    /// `x_cam = R x_world + t` (OpenCV, anipose, Pose2Sim).
    WorldToCamera,
    /// `x_world = R x_cam + t` (the camera's pose in the world).
    CameraToWorld,
}

/// A calibration read from a file: the cameras (t in mm, world-to-camera;
/// `width` / `height` 0 when the file does not say) and what was decided.
#[derive(Clone, Debug)]
pub struct Calibration {
    pub cameras: Vec<CameraJson>,
    /// Notes for the user (the units chosen, conversions applied).
    pub notes: Vec<String>,
    /// Where the cameras come from, for `dataset.json`'s `source`.
    pub origin: String,
}

/// Reads a calibration (see the module docs); `format` `None` = by extension.
pub fn read(
    path: &Path,
    format: Option<CalibrationFormat>,
    units: Units,
    convention: Convention,
) -> Result<Calibration> {
    let err = |field: &str, message: String| CalibrationError {
        path: path.display().to_string(),
        field: field.into(),
        message,
    };
    let format = match format.or_else(|| CalibrationFormat::of_path(path)) {
        Some(f) => f,
        None => {
            return Err(err(
                "(name)",
                "cannot tell the format from the extension (.json, .yml / .yaml, .toml, .qca.txt / .xml); \
                 give --calibration-format"
                    .into(),
            ))
        }
    };
    let text = crate::files::read_to_string(path).map_err(|e| err("(file)", e.message))?;
    let mut notes = Vec::new();
    let (mut cameras, read_units) = match format {
        CalibrationFormat::Qualisys => {
            if units != Units::Auto && units != Units::Mm {
                notes.push(format!("--units {units:?} ignored: Qualisys calibrations are in mm"));
            }
            (read_qualisys(&text).map_err(|(f, m)| err(&f, m))?, Units::Mm)
        }
        _ => {
            let value = match format {
                CalibrationFormat::Json => {
                    serde_json::from_str::<Value>(&text).map_err(|e| err("(parse)", e.to_string()))?
                }
                CalibrationFormat::Yaml => yaml_value(&text).map_err(|m| err("(parse)", m))?,
                _ => toml_value(&text).map_err(|m| err("(parse)", m))?,
            };
            let stem = path.file_name().map(|n| n.to_string_lossy().split('.').next().unwrap_or("cam").to_string());
            (read_generic(&value, stem.as_deref().unwrap_or("cam")).map_err(|(f, m)| err(&f, m))?, units)
        }
    };
    if cameras.is_empty() {
        return Err(err("(cameras)", "no camera found (see `geoaware import rig --help` for the keys read)".into()));
    }
    if convention == Convention::CameraToWorld {
        for c in &mut cameras {
            let rt = transpose(&c.r);
            c.t = scale(mat_vec(&rt, c.t), -1.0);
            c.r = rt;
        }
        notes.push("R, t read as camera-to-world and inverted".into());
    }
    let units = match read_units {
        Units::Auto => {
            let spread = rig_spread(&cameras);
            let u = if spread < 50.0 { Units::M } else { Units::Mm };
            notes.push(format!(
                "translations read as {} (the rig spans {spread:.3} units; give --units to override)",
                if u == Units::M { "metres" } else { "mm" }
            ));
            u
        }
        u => u,
    };
    for c in &mut cameras {
        c.t = scale(c.t, units.to_mm());
    }
    let mut names = std::collections::HashSet::new();
    for c in &cameras {
        if !names.insert(c.name.clone()) {
            return Err(err(&c.name, "two cameras have this name; rename one".into()));
        }
        check_camera(c).map_err(|(f, m)| err(&format!("{}.{f}", c.name), m))?;
    }
    let origin = format!("calibration {} ({format:?})", path.display());
    Ok(Calibration { cameras, notes, origin })
}

/// Largest distance between two camera centres; for one camera, or cameras
/// at one place, the largest distance of a centre from the origin.
fn rig_spread(cams: &[CameraJson]) -> f64 {
    let centres: Vec<V3> = cams.iter().map(centre).collect();
    let mut d: f64 = 0.0;
    for a in &centres {
        for b in &centres {
            d = d.max(geom::norm(geom::sub(a, b)));
        }
    }
    if d < 1e-9 {
        // One camera, or all at one place: the distance from the origin.
        d = centres.iter().map(geom::norm).fold(0.0, f64::max);
    }
    d
}

/// Camera centre in world coordinates: `-R^T t`.
pub fn centre(c: &CameraJson) -> V3 {
    scale(mat_vec(&transpose(&c.r), c.t), -1.0)
}

fn check_camera(c: &CameraJson) -> std::result::Result<(), (String, String)> {
    let bad = |f: &str, m: String| Err((f.to_string(), m));
    if c.k.iter().flatten().chain(c.r.iter().flatten()).chain(c.t.iter()).chain(c.dist.iter()).any(|v| !v.is_finite()) {
        return bad("(values)", "a value is not finite".into());
    }
    if c.k[0][0] <= 0.0 || c.k[1][1] <= 0.0 || c.k[2] != [0.0, 0.0, 1.0] || c.k[1][0] != 0.0 {
        return bad("K", format!("{:?} must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0", c.k));
    }
    let e = geom::max_abs_diff(&mat_mul(&c.r, &transpose(&c.r)), &geom::IDENTITY);
    if e > 1e-4 || (geom::det(&c.r) - 1.0).abs() > 1e-4 {
        return bad(
            "R",
            format!(
                "not a rotation (|R R^T - I| = {e:.2e}, det = {:.6}); give a 3x3 rotation or a Rodrigues vector",
                geom::det(&c.r)
            ),
        );
    }
    if !matches!(c.dist.len(), 0 | 4 | 5 | 8) {
        return bad(
            "dist",
            format!("{} coefficients; OpenCV's model takes 4, 5 or 8 (k1 k2 p1 p2 [k3 [k4 k5 k6]])", c.dist.len()),
        );
    }
    Ok(())
}

/// Tests the world-to-camera reading of a rig of 2 or more cameras: the point
/// nearest to all optical axes must lie in front of every camera, within 60
/// degrees of its axis (cameras at one place, as camera-to-world extrinsics
/// of a ring of cameras read the other way round, fail). `Err` explains,
/// naming `--convention camera-to-world` when that reading fits.
pub fn check_convention(cams: &[CameraJson]) -> std::result::Result<(), String> {
    if cams.len() < 2 {
        return Ok(());
    }
    let fits = |cams: &[CameraJson]| -> Option<bool> {
        let p = nearest_to_axes(cams)?;
        let scale = cams.iter().map(|c| geom::norm(c.t)).fold(geom::norm(p), f64::max);
        Some(cams.iter().all(|c| {
            let q = geom::add(mat_vec(&c.r, p), c.t);
            q[2] > 0.5 * geom::norm(q) && geom::norm(q) > 1e-6 * scale
        }))
    };
    let inverted: Vec<CameraJson> = cams
        .iter()
        .map(|c| {
            let rt = transpose(&c.r);
            CameraJson { r: rt, t: scale(mat_vec(&rt, c.t), -1.0), ..c.clone() }
        })
        .collect();
    // All centres at one place: not a multi-view rig as read.
    let together = |cams: &[CameraJson]| {
        let c: Vec<V3> = cams.iter().map(centre).collect();
        let size = cams.iter().map(|c| geom::norm(c.t)).fold(1e-300, f64::max);
        c.iter().all(|x| geom::norm(geom::sub(x, c[0])) < 1e-6 * size)
    };
    if together(cams) {
        return Err(if together(&inverted) {
            "all cameras have the same centre in either convention; check R and t".into()
        } else {
            "all cameras have the same centre (-R^T t), as if R, t were camera-to-world; give --convention \
             camera-to-world"
                .into()
        });
    }
    match fits(cams) {
        None | Some(true) => Ok(()),
        Some(false) => {
            if fits(&inverted) == Some(true) {
                Err("the cameras' optical axes meet behind some camera, as if R, t were camera-to-world; \
                     give --convention camera-to-world"
                    .into())
            } else {
                Err("the cameras' optical axes do not meet in front of all cameras in either convention; \
                     check R and t (x_cam = R x_world + t)"
                    .into())
            }
        }
    }
}

/// Least-squares point nearest to every camera's optical axis; `None` when the
/// axes are (nearly) parallel.
fn nearest_to_axes(cams: &[CameraJson]) -> Option<V3> {
    let mut a = [[0.0; 3]; 3];
    let mut b = [0.0; 3];
    for c in cams {
        let d = c.r[2]; // optical axis in world = third row of R
        let o = centre(c);
        for i in 0..3 {
            for j in 0..3 {
                let m = if i == j { 1.0 } else { 0.0 } - d[i] * d[j];
                a[i][j] += m;
                b[i] += m * o[j];
            }
        }
    }
    let scale_a = a.iter().flatten().map(|v| v.abs()).fold(0.0, f64::max);
    if geom::det(&a).abs() < 1e-6 * scale_a.powi(3) {
        return None;
    }
    Some(mat_vec(&geom::inverse(&a)?, b))
}

// ---------------------------------------------------------------------------
// OpenCV-style JSON / YAML / TOML (one generic reader over a JSON value tree)

const K_KEYS: [&str; 7] = ["k", "camera_matrix", "cameramatrix", "mtx", "matrix", "intrinsics", "intrinsic"];
const DIST_KEYS: [&str; 7] =
    ["dist", "d", "distortion_coefficients", "dist_coeffs", "distcoeffs", "distortions", "distortion"];
const R_KEYS: [&str; 2] = ["r", "rotation_matrix"];
const RVEC_KEYS: [&str; 3] = ["rvec", "rvecs", "rotation"];
const T_KEYS: [&str; 4] = ["t", "tvec", "tvecs", "translation"];

fn get<'a>(m: &'a serde_json::Map<String, Value>, keys: &[&str]) -> Option<(&'a str, &'a Value)> {
    m.iter().find(|(k, _)| keys.contains(&k.to_ascii_lowercase().as_str())).map(|(k, v)| (k.as_str(), v))
}

fn is_camera(v: &Value) -> bool {
    v.as_object().is_some_and(|m| get(m, &K_KEYS).is_some())
}

fn read_generic(v: &Value, stem: &str) -> std::result::Result<Vec<CameraJson>, (String, String)> {
    match v {
        Value::Object(m) if is_camera(v) => {
            let name = m.get("name").and_then(Value::as_str).unwrap_or(stem).to_string();
            Ok(vec![camera_of(m, &name, "")?])
        }
        Value::Object(m) => {
            let mut out = Vec::new();
            for (key, c) in m {
                if let (Some(cm), true) = (c.as_object(), is_camera(c)) {
                    let name = cm.get("name").and_then(Value::as_str).unwrap_or(key).to_string();
                    out.push(camera_of(cm, &name, key)?);
                }
            }
            Ok(out)
        }
        Value::Array(list) => list
            .iter()
            .enumerate()
            .map(|(i, c)| match c.as_object() {
                Some(cm) if is_camera(c) => {
                    let name = cm.get("name").and_then(Value::as_str).map(String::from).unwrap_or(format!("cam{i}"));
                    camera_of(cm, &name, &format!("[{i}]"))
                }
                _ => Err((format!("[{i}]"), "not a camera (no intrinsics key such as K or camera_matrix)".into())),
            })
            .collect(),
        _ => Err(("(top)".into(), "expected a camera, a map of cameras or a list of cameras".into())),
    }
}

fn camera_of(
    m: &serde_json::Map<String, Value>,
    name: &str,
    at: &str,
) -> std::result::Result<CameraJson, (String, String)> {
    let field = |k: &str| if at.is_empty() { k.to_string() } else { format!("{at}.{k}") };
    let (kk, kv) = get(m, &K_KEYS).ok_or_else(|| (field("K"), "missing".to_string()))?;
    let k = mat3(kv).map_err(|e| (field(kk), e))?;
    let dist = match get(m, &DIST_KEYS) {
        Some((dk, dv)) => numbers(dv).map_err(|e| (field(dk), e))?,
        None => Vec::new(),
    };
    let r = match (get(m, &R_KEYS), get(m, &RVEC_KEYS)) {
        (Some((rk, rv)), _) => {
            let n = numbers(rv).map_err(|e| (field(rk), e))?;
            match n.len() {
                9 => mat3(rv).map_err(|e| (field(rk), e))?,
                3 => geom::rodrigues([n[0], n[1], n[2]]),
                l => return Err((field(rk), format!("{l} numbers; give a 3x3 rotation or a 3-vector (Rodrigues)"))),
            }
        }
        (None, Some((rk, rv))) => {
            let n = numbers(rv).map_err(|e| (field(rk), e))?;
            match n.len() {
                3 => geom::rodrigues([n[0], n[1], n[2]]),
                9 => mat3(rv).map_err(|e| (field(rk), e))?,
                l => return Err((field(rk), format!("{l} numbers; a Rodrigues vector has 3"))),
            }
        }
        (None, None) => {
            return Err((field("R"), "missing (give R as 3x3, or rvec / rotation as a Rodrigues vector)".into()))
        }
    };
    let (tk, tv) = get(m, &T_KEYS).ok_or_else(|| (field("t"), "missing (t, T, tvec or translation)".to_string()))?;
    let tn = numbers(tv).map_err(|e| (field(tk), e))?;
    if tn.len() != 3 {
        return Err((field(tk), format!("{} numbers; a translation has 3", tn.len())));
    }
    if let Some(f) = m.get("fisheye") {
        if f.as_bool() == Some(true) {
            return Err((
                field("fisheye"),
                "fisheye cameras are not supported; calibrate with the pinhole model".into(),
            ));
        }
    }
    let (mut width, mut height) = (0u32, 0u32);
    let size_of = |v: &Value| -> Option<(u32, u32)> {
        let n = numbers(v).ok()?;
        (n.len() == 2 && n.iter().all(|x| *x >= 1.0 && *x < 1e6)).then(|| (n[0].round() as u32, n[1].round() as u32))
    };
    let num = |keys: &[&str]| get(m, keys).and_then(|(_, v)| numbers(v).ok()).and_then(|n| n.first().copied());
    if let Some((_, v)) = get(m, &["size", "image_size", "imagesize", "resolution"]) {
        (width, height) =
            size_of(v).ok_or_else(|| (field("size"), "expected [width, height] in pixels".to_string()))?;
    } else if let (Some(w), Some(h)) = (num(&["image_width", "width"]), num(&["image_height", "height"])) {
        if w >= 1.0 && h >= 1.0 {
            (width, height) = (w.round() as u32, h.round() as u32);
        }
    }
    Ok(CameraJson { name: name.to_string(), width, height, k, r, t: [tn[0], tn[1], tn[2]], dist })
}

/// The numbers of a value: a number, a (nested) list, or an OpenCV matrix.
fn numbers(v: &Value) -> std::result::Result<Vec<f64>, String> {
    match v {
        Value::Number(n) => Ok(vec![n.as_f64().unwrap_or(f64::NAN)]),
        Value::Array(a) => {
            let mut out = Vec::new();
            for x in a {
                out.extend(numbers(x)?);
            }
            Ok(out)
        }
        Value::Object(m) if m.contains_key("data") => numbers(&m["data"]),
        Value::String(s) => s.trim().parse::<f64>().map(|x| vec![x]).map_err(|_| format!("'{s}' is not a number")),
        _ => Err(format!("expected numbers, got {v}")),
    }
}

fn mat3(v: &Value) -> std::result::Result<M3, String> {
    let n = numbers(v)?;
    if n.len() != 9 {
        return Err(format!("{} numbers; a 3x3 matrix has 9", n.len()));
    }
    Ok([[n[0], n[1], n[2]], [n[3], n[4], n[5]], [n[6], n[7], n[8]]])
}

/// YAML (OpenCV FileStorage's `%YAML:1.0` directive and `!!opencv-matrix` tags
/// accepted) as a JSON value tree.
fn yaml_value(text: &str) -> std::result::Result<Value, String> {
    let body: String = if text.trim_start().starts_with("%YAML:") {
        text.trim_start().split_once('\n').map(|x| x.1).unwrap_or("").to_string()
    } else {
        text.to_string()
    };
    let docs = yaml_rust2::YamlLoader::load_from_str(&body).map_err(|e| e.to_string())?;
    let doc = docs.into_iter().next().ok_or("empty YAML document")?;
    Ok(yaml_to_json(&doc))
}

fn yaml_to_json(y: &yaml_rust2::Yaml) -> Value {
    use yaml_rust2::Yaml;
    match y {
        Yaml::Real(s) => {
            s.parse::<f64>().ok().and_then(serde_json::Number::from_f64).map(Value::Number).unwrap_or(Value::Null)
        }
        Yaml::Integer(i) => Value::from(*i),
        Yaml::String(s) => Value::String(s.clone()),
        Yaml::Boolean(b) => Value::Bool(*b),
        Yaml::Array(a) => Value::Array(a.iter().map(yaml_to_json).collect()),
        Yaml::Hash(h) => Value::Object(
            h.iter()
                .map(|(k, v)| {
                    let key = match k {
                        Yaml::String(s) => s.clone(),
                        Yaml::Integer(i) => i.to_string(),
                        other => format!("{other:?}"),
                    };
                    (key, yaml_to_json(v))
                })
                .collect(),
        ),
        _ => Value::Null,
    }
}

fn toml_value(text: &str) -> std::result::Result<Value, String> {
    let t: toml::Value = toml::from_str(text).map_err(|e| e.to_string())?;
    // JSON has no nan or inf (they would become null): name the key instead.
    fn non_finite(v: &toml::Value, at: &str) -> Option<String> {
        match v {
            toml::Value::Float(f) if !f.is_finite() => Some(format!("{at} is {f}")),
            toml::Value::Array(a) => a.iter().enumerate().find_map(|(i, x)| non_finite(x, &format!("{at}[{i}]"))),
            toml::Value::Table(t) => {
                t.iter().find_map(|(k, x)| non_finite(x, &if at.is_empty() { k.clone() } else { format!("{at}.{k}") }))
            }
            _ => None,
        }
    }
    if let Some(m) = non_finite(&t, "") {
        return Err(format!("{m}: calibration values must be finite numbers"));
    }
    serde_json::to_value(t).map_err(|e| e.to_string())
}

// ---------------------------------------------------------------------------
// Qualisys

/// Half turn about x: QTM's camera axes (y up, looking down -z) to OpenCV's.
const QTM_TO_OPENCV: M3 = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]];

fn read_qualisys(text: &str) -> std::result::Result<Vec<CameraJson>, (String, String)> {
    let doc = roxmltree::Document::parse(text).map_err(|e| ("(xml)".to_string(), e.to_string()))?;
    let mut out = Vec::new();
    for (i, cam) in doc.descendants().filter(|n| n.has_tag_name("camera")).enumerate() {
        let serial = cam.attribute("serial").map(String::from).unwrap_or(format!("cam{i}"));
        let at = format!("camera[{i}] (serial {serial})");
        if cam.attribute("active") == Some("0") {
            continue;
        }
        let child = |name: &str| {
            cam.children()
                .find(|n| n.has_tag_name(name))
                .ok_or_else(|| (format!("{at}.{name}"), "missing element".to_string()))
        };
        let attr = |node: roxmltree::Node, a: &str| -> std::result::Result<f64, (String, String)> {
            let v = node
                .attribute(a)
                .ok_or_else(|| (format!("{at}.{}.{a}", node.tag_name().name()), "missing".to_string()))?;
            v.trim()
                .parse::<f64>()
                .map_err(|_| (format!("{at}.{}.{a}", node.tag_name().name()), format!("'{v}' is not a number")))
        };
        let rot = cam.attribute("viewrotation").unwrap_or("0").trim().to_string();
        if rot != "0" {
            return Err((
                format!("{at}.viewrotation"),
                format!("{rot}: rotated camera views are not supported; export the video unrotated (viewrotation 0)"),
            ));
        }
        let fov = child("fov_video")?;
        let (left, top) = (attr(fov, "left")?, attr(fov, "top")?);
        let (width, height) = (attr(fov, "right")? - left + 1.0, attr(fov, "bottom")? - top + 1.0);
        let intr = child("intrinsic")?;
        let sub = |a: &str| attr(intr, a).map(|v| v / 64.0);
        let k = [
            [sub("focalLengthU")?, 0.0, sub("centerPointU")? - left],
            [0.0, sub("focalLengthV")?, sub("centerPointV")? - top],
            [0.0, 0.0, 1.0],
        ];
        let dist = vec![
            sub("radialDistortion1")?,
            sub("radialDistortion2")?,
            sub("tangentalDistortion1")?,
            sub("tangentalDistortion2")?,
            sub("radialDistortion3")?,
        ];
        let tr = child("transform")?;
        let pos = [attr(tr, "x")?, attr(tr, "y")?, attr(tr, "z")?];
        let mut m = [[0.0; 3]; 3];
        for (r, row) in m.iter_mut().enumerate() {
            for (c, e) in row.iter_mut().enumerate() {
                *e = attr(tr, &format!("r{}{}", r + 1, c + 1))?;
            }
        }
        let r = mat_mul(&QTM_TO_OPENCV, &m);
        let t = scale(mat_vec(&r, pos), -1.0);
        if width < 1.0 || height < 1.0 {
            return Err((format!("{at}.fov_video"), format!("{width} x {height} pixels")));
        }
        out.push(CameraJson { name: serial, width: width as u32, height: height as u32, k, r, t, dist });
    }
    Ok(out)
}

/// Writes cameras as a Qualisys `.qca.txt` (the inverse of the reader; for
/// tests and for handing a rig to QTM-based tools). `t` in mm.
pub fn write_qualisys(cams: &[CameraJson]) -> String {
    let mut s =
        String::from("<?xml version=\"1.0\" ?>\n<calibration source=\"geoaware\" type=\"regular\">\n  <cameras>\n");
    for c in cams {
        let m = mat_mul(&QTM_TO_OPENCV, &c.r);
        let p = centre(c);
        let (w, h) = (c.width as f64, c.height as f64);
        let d = |i: usize| c.dist.get(i).copied().unwrap_or(0.0) * 64.0;
        s += &format!(
            "    <camera active=\"1\" serial=\"{}\" model=\"Miqus Video\" viewrotation=\"0\">\n      <fov_video left=\"0\" \
             top=\"0\" right=\"{}\" bottom=\"{}\" />\n      <transform x=\"{:.17e}\" y=\"{:.17e}\" z=\"{:.17e}\" ",
            c.name,
            w - 1.0,
            h - 1.0,
            p[0],
            p[1],
            p[2]
        );
        for (r, row) in m.iter().enumerate() {
            for (col, e) in row.iter().enumerate() {
                s += &format!("r{}{}=\"{e:.17e}\" ", r + 1, col + 1);
            }
        }
        s += &format!(
            "/>\n      <intrinsic focalLengthU=\"{:.17e}\" focalLengthV=\"{:.17e}\" centerPointU=\"{:.17e}\" \
             centerPointV=\"{:.17e}\" radialDistortion1=\"{:.17e}\" radialDistortion2=\"{:.17e}\" \
             radialDistortion3=\"{:.17e}\" tangentalDistortion1=\"{:.17e}\" tangentalDistortion2=\"{:.17e}\" />\n    \
             </camera>\n",
            c.k[0][0] * 64.0,
            c.k[1][1] * 64.0,
            c.k[0][2] * 64.0,
            c.k[1][2] * 64.0,
            d(0),
            d(1),
            d(4),
            d(2),
            d(3)
        );
    }
    s + "  </cameras>\n</calibration>\n"
}
