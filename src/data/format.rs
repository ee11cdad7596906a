//! The on-disk multi-view dataset format (documented in docs/dataset.md). Shared by the studio (writer), the validator and the
//! loader (readers).
//!
//! ```text
//! DIR/dataset.json                       DatasetInfo
//! DIR/<subject>/<sequence>/cameras.json  [CameraJson, ...]
//! DIR/<subject>/<sequence>/poses.npy     float32 [F, 17, 3], world, mm
//! DIR/<subject>/<sequence>/<camera>/<frame:06>.png   RGB frames, frame index from 0
//! DIR/<subject>/<sequence>/<camera>/background.png   the empty scene
//! DIR/<subject>/<sequence>/boxes.json    optional: {camera: [[x0,y0,x1,y1] per frame]}
//! ```
//! World coordinates in mm, z up, floor at z = 0. Cameras: `x_cam = R x_world + t`
//! (R world-to-camera, t in mm), pixels `u ~ K x_cam` with the image's y axis
//! pointing down; `dist` = OpenCV-style (k1, k2, p1, p2, k3), zeros when none.

use serde::{Deserialize, Serialize};

/// Format name written in `dataset.json`.
pub const FORMAT_NAME: &str = "geoaware-multiview";
pub const FORMAT_VERSION: u32 = 1;

/// One camera of a sequence (`cameras.json` is a list of these).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CameraJson {
    pub name: String,
    pub width: u32,
    pub height: u32,
    /// 3x3 intrinsics, row-major rows.
    #[serde(rename = "K")]
    pub k: [[f64; 3]; 3],
    /// 3x3 world-to-camera rotation, rows.
    #[serde(rename = "R")]
    pub r: [[f64; 3]; 3],
    /// Translation in mm: `x_cam = R x_world + t`.
    pub t: [f64; 3],
    /// Distortion coefficients (k1, k2, p1, p2, k3); empty or zeros for none.
    #[serde(default)]
    pub dist: Vec<f64>,
}

/// A subject entry of `dataset.json`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SubjectJson {
    pub name: String,
    /// `train` or `test`.
    pub split: String,
}

/// A sequence entry of `dataset.json`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SequenceJson {
    pub subject: String,
    /// Directory name under the subject's directory.
    pub name: String,
    pub action: String,
    pub frames: usize,
    pub fps: f64,
}

/// `dataset.json` at the top of a dataset.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DatasetInfo {
    pub format: String,
    pub version: u32,
    /// `mm`.
    pub units: String,
    pub subjects: Vec<SubjectJson>,
    pub sequences: Vec<SequenceJson>,
    pub actions: Vec<String>,
    /// Joint names in order (17 for the Human3.6M skeleton).
    pub joints: Vec<String>,
    /// Bones as pairs of joint indices.
    pub bones: Vec<[usize; 2]>,
    /// Free text: who made it (e.g. `geoaware studio`, with its config).
    #[serde(default)]
    pub source: String,
}

/// Optional `boxes.json` of a sequence: per camera name, one pixel box
/// `[x0, y0, x1, y1]` per frame (x right, y down, `x0 < x1`, `y0 < y1`).
pub type BoxesJson = std::collections::BTreeMap<String, Vec<[f64; 4]>>;

/// The 17-joint Human3.6M skeleton used everywhere (index = position).
pub const JOINTS: [&str; 17] = [
    "pelvis",
    "right_hip",
    "right_knee",
    "right_ankle",
    "left_hip",
    "left_knee",
    "left_ankle",
    "spine",
    "thorax",
    "neck",
    "head",
    "left_shoulder",
    "left_elbow",
    "left_wrist",
    "right_shoulder",
    "right_elbow",
    "right_wrist",
];

/// Bones of [`JOINTS`] (parent, child); joint 0 (pelvis) is the root.
pub const BONES: [[usize; 2]; 16] = [
    [0, 1],
    [1, 2],
    [2, 3],
    [0, 4],
    [4, 5],
    [5, 6],
    [0, 7],
    [7, 8],
    [8, 9],
    [9, 10],
    [8, 11],
    [11, 12],
    [12, 13],
    [8, 14],
    [14, 15],
    [15, 16],
];

/// Path of a frame image relative to the sequence directory.
pub fn frame_path(camera: &str, frame: usize) -> String {
    format!("{camera}/{frame:06}.png")
}

/// Path of a camera's background image relative to the sequence directory.
pub fn background_path(camera: &str) -> String {
    format!("{camera}/background.png")
}

/// Errors reading or writing the format; each names the file (and field).
#[derive(Debug, thiserror::Error)]
pub enum FormatError {
    #[error("{path}: {message}")]
    File { path: String, message: String },
}

impl From<crate::files::FileError> for FormatError {
    fn from(e: crate::files::FileError) -> Self {
        FormatError::File { path: e.path, message: e.message }
    }
}

fn ferr(path: &std::path::Path, message: impl Into<String>) -> FormatError {
    FormatError::File { path: path.display().to_string(), message: message.into() }
}

/// Reads and parses a JSON file; errors name the file, line and field.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &std::path::Path) -> Result<T, FormatError> {
    let text = crate::files::read_to_string(path)?;
    serde_json::from_str(&text).map_err(|e| ferr(path, e.to_string()))
}

/// Writes a value as pretty JSON, atomically.
pub fn write_json<T: Serialize>(path: &std::path::Path, value: &T) -> Result<(), FormatError> {
    let text = serde_json::to_string_pretty(value).map_err(|e| ferr(path, e.to_string()))?;
    Ok(crate::files::write_atomic(path, text.as_bytes())?)
}

/// Encodes an RGB8 image as PNG.
/// `level`: fast, default or best (see the `png` config key).
pub fn encode_png(rgb: &[u8], w: u32, h: u32, level: &str) -> Result<Vec<u8>, String> {
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    use image::ImageEncoder;
    let mut out = Vec::new();
    let (c, f) = match level {
        "best" => (CompressionType::Best, FilterType::Adaptive),
        "default" => (CompressionType::Default, FilterType::Adaptive),
        _ => (CompressionType::Fast, FilterType::Sub),
    };
    PngEncoder::new_with_quality(&mut out, c, f)
        .write_image(rgb, w, h, image::ExtendedColorType::Rgb8)
        .map_err(|e| e.to_string())?;
    Ok(out)
}

/// Poses `[F][17]` (f64, mm) from the flat `[F, 17, 3]` values of a
/// `poses.npy` (a trailing partial pose is dropped).
pub fn poses_of(data: &[f32]) -> Vec<[[f64; 3]; 17]> {
    data.chunks_exact(51).map(|f| std::array::from_fn(|j| std::array::from_fn(|c| f[3 * j + c] as f64))).collect()
}

/// Writes a little-endian float32 `.npy` (version 1.0, C order), atomically.
pub fn write_npy_f32(path: &std::path::Path, shape: &[usize], data: &[f32]) -> Result<(), FormatError> {
    let n: usize = shape.iter().product();
    if n != data.len() {
        return Err(ferr(path, format!("shape {shape:?} needs {n} values, got {}", data.len())));
    }
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape_txt = if shape.len() == 1 { format!("({},)", dims[0]) } else { format!("({})", dims.join(", ")) };
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape_txt}, }}");
    // Pad so that magic(6) + version(2) + len(2) + header + '\n' is a multiple of 64.
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut bytes = Vec::with_capacity(10 + header.len() + 4 * n);
    bytes.extend_from_slice(b"\x93NUMPY\x01\x00");
    bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
    bytes.extend_from_slice(header.as_bytes());
    for v in data {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    Ok(crate::files::write_atomic(path, &bytes)?)
}

/// Reads a little-endian float32 (`<f4`) or float64 (`<f8`, converted) C-order
/// `.npy`; returns (shape, data).
pub fn read_npy_f32(path: &std::path::Path) -> Result<(Vec<usize>, Vec<f32>), FormatError> {
    let bytes = crate::files::read(path)?;
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(ferr(path, "not a .npy file (bad magic)"));
    }
    let (hlen, hstart) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12),
        v => return Err(ferr(path, format!("unsupported .npy version {v}"))),
    };
    let header = std::str::from_utf8(bytes.get(hstart..hstart + hlen).ok_or_else(|| ferr(path, "truncated header"))?)
        .map_err(|_| ferr(path, "header is not text"))?;
    let field = |key: &str| -> Option<&str> {
        let i = header.find(&format!("'{key}'"))?;
        Some(header[i + key.len() + 2..].trim_start().trim_start_matches(':').trim_start())
    };
    let descr = field("descr").ok_or_else(|| ferr(path, "header has no 'descr'"))?;
    let wide = if descr.starts_with("'<f4'") {
        false
    } else if descr.starts_with("'<f8'") {
        true
    } else {
        return Err(ferr(
            path,
            format!(
                "dtype {} is not float32 or float64 ('<f4' / '<f8')",
                descr.chars().take_while(|&c| c != ',').take(12).collect::<String>()
            ),
        ));
    };
    if field("fortran_order").is_some_and(|v| v.starts_with("True")) {
        return Err(ferr(path, "fortran_order arrays are not supported; save in C order"));
    }
    let shape_txt = field("shape").ok_or_else(|| ferr(path, "header has no 'shape'"))?;
    let close = shape_txt.find(')').ok_or_else(|| ferr(path, "bad shape"))?;
    if !shape_txt.starts_with('(') {
        return Err(ferr(path, "bad shape: expected a tuple such as (F, 17, 3)"));
    }
    let shape: Vec<usize> = shape_txt[1..close]
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<usize>().map_err(|_| ferr(path, format!("bad shape entry '{s}'"))))
        .collect::<Result<_, _>>()?;
    let body = &bytes[hstart + hlen..];
    let width = if wide { 8 } else { 4 };
    let need = shape.iter().try_fold(width, |a: usize, &d| a.checked_mul(d));
    if need != Some(body.len()) {
        let need = need.map(|n| n.to_string()).unwrap_or_else(|| "more than 2^64".into());
        return Err(ferr(path, format!("shape {shape:?} needs {need} bytes of data, file has {}", body.len())));
    }
    let data = if wide {
        body.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")) as f32).collect()
    } else {
        body.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes"))).collect()
    };
    Ok((shape, data))
}
