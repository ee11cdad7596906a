//! Checkpoints and foreign weights in the safetensors format, with PyTorch's
//! names and layouts so that a PyTorch user can load them directly.
//!
//! # The file format ([`safetensors`])
//! `u64` little-endian header length `N`, then `N` bytes of JSON
//! `{"name": {"dtype": "F32", "shape": [..], "data_offsets": [begin, end]}, ..,
//! "__metadata__": {string: string}}` (padded with spaces to a multiple of 8),
//! then the raw little-endian data; offsets are bytes relative to the data start.
//! This module writes F32 only and reads F32, F16, BF16, F64, I64 and I32
//! (converted to f32).
//!
//! # A checkpoint ([`save_checkpoint`] / [`load_checkpoint`])
//! - every parameter and buffer under its declared PyTorch name
//!   (`enc1.weight` `[out, in, kh, kw]`, `enc1.bias`, `enc1_bn.running_mean`, ..;
//!   conv weights OIHW, transposed conv `[in, out, kh, kw]`, linear `[out, in]`,
//!   exactly as PyTorch's `state_dict()`); batch norm's `num_batches_tracked` is
//!   not stored (PyTorch fills it with 0 on `load_state_dict`); a layer
//!   declared as row blocks `NAME.part0`, `NAME.part1`, .. (too large for one
//!   storage binding) is stored joined along dim 0 as `NAME`;
//! - Adam's moments as `optimizer.exp_avg.<name>` and `optimizer.exp_avg_sq.<name>`;
//! - metadata `format` = `geoaware-checkpoint`, `step` and `rng_state` (decimal
//!   u64), `architecture` (a caller-given description of the network), plus the
//!   caller's extra keys.
//!
//! Gradients are not stored (every step starts by clearing them). A
//! *weights-only* checkpoint ([`save_weights`], metadata `weights_only` =
//! `true`) leaves out Adam's moments: a third of the size, enough for every
//! use but resuming the training ([`TrainState::weights_only`]).

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use super::Params;
use crate::gpu::{Gpu, GpuError, Tensor};

/// Errors of reading / writing safetensors files and checkpoints; each names
/// the file and, where one is involved, the tensor.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("{path}: {message}")]
    File { path: String, message: String },
    #[error("{path}: tensor '{tensor}': {message}")]
    Tensor { path: String, tensor: String, message: String },
    #[error("checkpoint {path} does not fit this model:\n{message}")]
    Mismatch { path: String, message: String },
    #[error(transparent)]
    Gpu(#[from] GpuError),
}

pub type Result<T> = std::result::Result<T, CheckpointError>;

fn ferr(path: &Path, message: impl Into<String>) -> CheckpointError {
    CheckpointError::File { path: path.display().to_string(), message: message.into() }
}

fn terr(path: &Path, tensor: &str, message: impl Into<String>) -> CheckpointError {
    CheckpointError::Tensor { path: path.display().to_string(), tensor: tensor.into(), message: message.into() }
}

/// The safetensors container: writing (F32) and reading (F32 / F16 / BF16 /
/// F64 / I64 / I32, converted to f32).
pub mod safetensors {
    use super::*;

    /// Metadata key of the header's string map.
    pub const METADATA_KEY: &str = "__metadata__";
    /// Largest header accepted on read (bytes), as in the reference implementation.
    pub const MAX_HEADER: u64 = 100_000_000;

    /// A file's contents: name -> (shape, values as f32), and the metadata map.
    #[derive(Clone, Debug, Default, PartialEq)]
    pub struct SafeTensors {
        pub tensors: BTreeMap<String, (Vec<usize>, Vec<f32>)>,
        pub metadata: BTreeMap<String, String>,
    }

    /// Serialises `tensors` (name, shape, row-major f32 values) and `metadata`
    /// into safetensors bytes (F32, data in the order given).
    pub fn to_bytes(
        path: &Path,
        tensors: &[(&str, &[usize], &[f32])],
        metadata: &BTreeMap<String, String>,
    ) -> Result<Vec<u8>> {
        let mut header = serde_json::Map::new();
        let mut offset = 0usize;
        for (name, shape, data) in tensors {
            let n: usize = shape.iter().product();
            if n != data.len() {
                return Err(terr(path, name, format!("shape {shape:?} needs {n} values, got {}", data.len())));
            }
            if *name == METADATA_KEY || name.is_empty() {
                return Err(terr(path, name, "this name is reserved; rename the tensor"));
            }
            let entry = serde_json::json!({
                "dtype": "F32",
                "shape": shape,
                "data_offsets": [offset, offset + 4 * n],
            });
            if header.insert(name.to_string(), entry).is_some() {
                return Err(terr(path, name, "given twice; every tensor needs its own name"));
            }
            offset += 4 * n;
        }
        if !metadata.is_empty() {
            let m: serde_json::Map<String, serde_json::Value> =
                metadata.iter().map(|(k, v)| (k.clone(), serde_json::Value::String(v.clone()))).collect();
            header.insert(METADATA_KEY.into(), serde_json::Value::Object(m));
        }
        let mut text = serde_json::to_string(&header).map_err(|e| ferr(path, e.to_string()))?;
        while text.len() % 8 != 0 {
            text.push(' ');
        }
        let mut bytes = Vec::with_capacity(8 + text.len() + offset);
        bytes.extend_from_slice(&(text.len() as u64).to_le_bytes());
        bytes.extend_from_slice(text.as_bytes());
        for (_, _, data) in tensors {
            for v in data.iter() {
                bytes.extend_from_slice(&v.to_le_bytes());
            }
        }
        Ok(bytes)
    }

    /// Writes a safetensors file atomically (temp file in the same directory,
    /// then rename): a reader sees the old file or the new one, never a part.
    pub fn write(path: &Path, tensors: &[(&str, &[usize], &[f32])], metadata: &BTreeMap<String, String>) -> Result<()> {
        let bytes = to_bytes(path, tensors, metadata)?;
        crate::files::write_atomic(path, &bytes).map_err(|e| CheckpointError::File { path: e.path, message: e.message })
    }

    /// Reads a safetensors file; every tensor is converted to f32.
    pub fn read(path: &Path) -> Result<SafeTensors> {
        let bytes = crate::files::read(path).map_err(|e| ferr(path, e.message))?;
        parse(path, &bytes)
    }

    /// The metadata map of a safetensors file, reading only its header.
    pub fn read_header(path: &Path) -> Result<BTreeMap<String, String>> {
        use std::io::Read as _;
        if let Some(m) = crate::files::not_a_file(path) {
            return Err(ferr(path, m));
        }
        let io = |e: std::io::Error| ferr(path, e.to_string());
        let mut f = std::fs::File::open(path).map_err(io)?;
        let len = f.metadata().map_err(io)?.len();
        let mut n8 = [0u8; 8];
        f.read_exact(&mut n8).map_err(|_| ferr(path, format!("not a valid safetensors file: {len} bytes")))?;
        let n = u64::from_le_bytes(n8);
        if n > MAX_HEADER || n > len - 8 {
            return Err(ferr(
                path,
                format!("not a valid safetensors file: header length {n} exceeds the file ({len} bytes) or the limit"),
            ));
        }
        let mut head = vec![0u8; n as usize];
        f.read_exact(&mut head).map_err(io)?;
        let mut bytes = n8.to_vec();
        bytes.extend_from_slice(&head);
        Ok(parse_header(path, &bytes)?.1)
    }

    fn dtype_size(dtype: &str) -> Option<usize> {
        Some(match dtype {
            "F32" | "I32" => 4,
            "F16" | "BF16" => 2,
            "F64" | "I64" => 8,
            _ => return None,
        })
    }

    /// IEEE half -> f32 (exact).
    pub fn f16_to_f32(h: u16) -> f32 {
        let sign = ((h >> 15) as u32) << 31;
        let exp = ((h >> 10) & 0x1f) as u32;
        let man = (h & 0x3ff) as u32;
        let bits = match (exp, man) {
            (0, 0) => sign,
            (0, m) => {
                // Subnormal: value = m * 2^-24.
                let v = m as f32 * (1.0 / 16_777_216.0);
                return if sign != 0 { -v } else { v };
            }
            (0x1f, m) => sign | 0x7f80_0000 | (m << 13),
            (e, m) => sign | ((e + 127 - 15) << 23) | (m << 13),
        };
        f32::from_bits(bits)
    }

    fn convert(dtype: &str, raw: &[u8]) -> Vec<f32> {
        match dtype {
            "F32" => raw.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect(),
            "F16" => raw.chunks_exact(2).map(|c| f16_to_f32(u16::from_le_bytes([c[0], c[1]]))).collect(),
            "BF16" => {
                raw.chunks_exact(2).map(|c| f32::from_bits((u16::from_le_bytes([c[0], c[1]]) as u32) << 16)).collect()
            }
            "F64" => raw.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")) as f32).collect(),
            "I64" => raw.chunks_exact(8).map(|c| i64::from_le_bytes(c.try_into().expect("8 bytes")) as f32).collect(),
            "I32" => raw.chunks_exact(4).map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f32).collect(),
            _ => Vec::new(),
        }
    }

    /// The header of safetensors bytes: its JSON entries (metadata removed),
    /// the metadata map and the offset of the data section.
    fn parse_header(
        path: &Path,
        bytes: &[u8],
    ) -> Result<(serde_json::Map<String, serde_json::Value>, BTreeMap<String, String>, usize)> {
        let bad = |m: String| ferr(path, format!("not a valid safetensors file: {m}"));
        if bytes.len() < 8 {
            return Err(bad(format!("{} bytes, shorter than the 8-byte header length", bytes.len())));
        }
        let n = u64::from_le_bytes(bytes[..8].try_into().expect("8 bytes"));
        if n > MAX_HEADER || n > (bytes.len() - 8) as u64 {
            return Err(bad(format!("header length {n} exceeds the file ({} bytes) or the limit", bytes.len())));
        }
        let n = n as usize;
        let text = std::str::from_utf8(&bytes[8..8 + n]).map_err(|e| bad(format!("header is not UTF-8: {e}")))?;
        let header: serde_json::Value =
            serde_json::from_str(text).map_err(|e| bad(format!("header is not JSON: {e}")))?;
        let serde_json::Value::Object(mut header) = header else {
            return Err(bad("header is not a JSON object".into()));
        };
        let mut metadata = BTreeMap::new();
        if let Some(entry) = header.remove(METADATA_KEY) {
            let m = entry.as_object().ok_or_else(|| bad("__metadata__ is not an object".into()))?;
            for (k, v) in m {
                let v = v.as_str().ok_or_else(|| bad(format!("__metadata__ value of '{k}' is not a string")))?;
                metadata.insert(k.clone(), v.to_string());
            }
        }
        Ok((header, metadata, 8 + n))
    }

    /// Parses safetensors bytes (`path` only names the source in errors).
    /// As in the reference reader, the tensors must cover the data section
    /// exactly: no overlaps, gaps or trailing bytes.
    pub fn parse(path: &Path, bytes: &[u8]) -> Result<SafeTensors> {
        let (header, metadata, start) = parse_header(path, bytes)?;
        let data = &bytes[start..];
        let mut out = SafeTensors { metadata, ..SafeTensors::default() };
        let mut ranges: Vec<(usize, usize, String)> = Vec::new();
        for (name, entry) in &header {
            let t = |m: String| terr(path, name, m);
            let e = entry.as_object().ok_or_else(|| t("entry is not an object".into()))?;
            let dtype = e.get("dtype").and_then(|d| d.as_str()).ok_or_else(|| t("no string 'dtype'".into()))?;
            let size = dtype_size(dtype).ok_or_else(|| {
                t(format!(
                    "dtype {dtype} is not supported (supported: F32, F16, BF16, F64, I64, I32); convert it to F32"
                ))
            })?;
            let shape: Vec<usize> = e
                .get("shape")
                .and_then(|s| s.as_array())
                .and_then(|a| a.iter().map(|d| d.as_u64().map(|d| d as usize)).collect::<Option<Vec<_>>>())
                .ok_or_else(|| t("'shape' is not an array of non-negative integers".into()))?;
            let offs: Vec<u64> = e
                .get("data_offsets")
                .and_then(|s| s.as_array())
                .and_then(|a| a.iter().map(|d| d.as_u64()).collect::<Option<Vec<_>>>())
                .filter(|v| v.len() == 2)
                .ok_or_else(|| t("'data_offsets' is not [begin, end]".into()))?;
            let (b, en) = (offs[0], offs[1]);
            if b > en || en > data.len() as u64 {
                return Err(t(format!(
                    "data_offsets [{b}, {en}] out of range: the data section has {} bytes",
                    data.len()
                )));
            }
            let (b, en) = (b as usize, en as usize);
            let numel = shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
            let want = numel.and_then(|n| n.checked_mul(size));
            if want != Some(en - b) {
                return Err(t(format!(
                    "shape {shape:?} of {dtype} needs {} bytes but data_offsets [{b}, {en}] hold {}",
                    want.map(|w| w.to_string()).unwrap_or_else(|| "too many".into()),
                    en - b
                )));
            }
            ranges.push((b, en, name.clone()));
            out.tensors.insert(name.clone(), (shape, convert(dtype, &data[b..en])));
        }
        ranges.sort();
        let mut end = 0usize;
        let mut previous: Option<&(usize, usize, String)> = None;
        for r in &ranges {
            if r.0 < end {
                let p = previous.expect("end > 0 only after a range");
                return Err(terr(
                    path,
                    &r.2,
                    format!("data_offsets [{}, {}] overlap tensor '{}' [{}, {}]", r.0, r.1, p.2, p.0, p.1),
                ));
            }
            if r.0 > end {
                return Err(terr(
                    path,
                    &r.2,
                    format!(
                        "data_offsets [{}, {}] leave bytes {end}..{} of the data section unused; a safetensors \
                         file's tensors cover its data section without gaps",
                        r.0, r.1, r.0
                    ),
                ));
            }
            end = r.1;
            previous = Some(r);
        }
        if end != data.len() {
            return Err(ferr(
                path,
                format!(
                    "not a valid safetensors file: {} bytes follow the last tensor's data (the data section has {} \
                     bytes, the tensors cover {end}); the file is damaged or was appended to",
                    data.len() - end,
                    data.len()
                ),
            ));
        }
        Ok(out)
    }
}

/// Value of metadata key `format` in checkpoints written by [`save_checkpoint`].
pub const FORMAT: &str = "geoaware-checkpoint";
/// Prefix of Adam's first moments in a checkpoint.
pub const EXP_AVG: &str = "optimizer.exp_avg.";
/// Prefix of Adam's second moments in a checkpoint.
pub const EXP_AVG_SQ: &str = "optimizer.exp_avg_sq.";
/// Metadata key (value `true`) of a checkpoint without Adam's moments.
pub const WEIGHTS_ONLY: &str = "weights_only";

/// The training state stored next to the tensors.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct TrainState {
    /// Steps run so far (Adam's t before the next step).
    pub step: u64,
    /// The data sampler's [`crate::rng::Rng::state`].
    pub rng_state: u64,
    /// A description of the network (config summary or hash); loading into a
    /// model with another description is an error.
    pub architecture: String,
    /// Further metadata (string -> string), e.g. the resolved config.
    pub extra: BTreeMap<String, String>,
}

impl TrainState {
    /// Whether the checkpoint held the weights only ([`save_weights`]): it
    /// can be evaluated and built on, not resumed (its Adam moments are gone).
    pub fn weights_only(&self) -> bool {
        self.extra.get(WEIGHTS_ONLY).is_some_and(|v| v == "true")
    }
}

/// A tensor as PyTorch sees it: one model tensor, or the row blocks
/// `NAME.part0`, `NAME.part1`, .. of a split layer (see `model::nvs`) joined
/// along dim 0 under `NAME`.
struct Logical<'a> {
    name: String,
    shape: Vec<usize>,
    parts: Vec<&'a Tensor>,
}

impl Logical<'_> {
    /// The joined values (`[shape]`, row blocks in order).
    fn read(&self, gpu: &Gpu) -> std::result::Result<Vec<f32>, GpuError> {
        let mut v = Vec::new();
        for t in &self.parts {
            v.extend(gpu.read(t)?);
        }
        Ok(v)
    }
    /// Uploads joined values, split into the row blocks.
    fn write(&self, gpu: &Gpu, data: &[f32]) -> std::result::Result<(), GpuError> {
        let mut at = 0;
        for t in &self.parts {
            gpu.write(t, &data[at..at + t.numel()])?;
            at += t.numel();
        }
        Ok(())
    }
}

/// `NAME` for `NAME.part{k}`, else `None`.
fn part_base(name: &str) -> Option<&str> {
    let i = name.rfind(".part")?;
    name[i + 5..].parse::<usize>().ok().map(|_| &name[..i])
}

/// Groups (name, tensor) pairs into logical tensors, joining row blocks.
fn join_parts(named: Vec<(String, &Tensor)>) -> Vec<Logical<'_>> {
    let mut out: Vec<Logical> = Vec::new();
    let mut index: BTreeMap<String, usize> = BTreeMap::new();
    for (n, t) in named {
        if let Some(base) = part_base(&n) {
            if let Some(&i) = index.get(base) {
                let l = &mut out[i];
                if l.shape[1..] == t.shape[1..] {
                    l.shape[0] += t.shape[0];
                    l.parts.push(t);
                    continue;
                }
            }
            index.insert(base.to_string(), out.len());
            out.push(Logical { name: base.to_string(), shape: t.shape.clone(), parts: vec![t] });
        } else {
            out.push(Logical { name: n, shape: t.shape.clone(), parts: vec![t] });
        }
    }
    out
}

/// Model tensors: parameters then buffers, under their PyTorch names.
fn model_tensors(params: &Params) -> Vec<Logical<'_>> {
    let mut v: Vec<(String, &Tensor)> =
        params.set.params.iter().zip(&params.values.entries).map(|(d, t)| (d.name.clone(), t)).collect();
    if let Some(b) = &params.buffers {
        v.extend(params.set.buffers.iter().zip(&b.entries).map(|(d, t)| (d.name.clone(), t)));
    }
    join_parts(v)
}

/// Everything a checkpoint of `params` holds, in file order.
fn checkpoint_tensors(params: &Params) -> Vec<Logical<'_>> {
    let mut v = model_tensors(params);
    for (prefix, arena) in [(EXP_AVG, &params.adam_m), (EXP_AVG_SQ, &params.adam_v)] {
        let named = params.set.params.iter().zip(&arena.entries).map(|(d, t)| (format!("{prefix}{}", d.name), t));
        v.extend(join_parts(named.collect()));
    }
    v
}

/// Writes a checkpoint of `params` (values, buffers, Adam moments) and `state`
/// to `path`, atomically (temp file, then rename).
pub fn save_checkpoint(gpu: &Gpu, path: &Path, params: &Params, state: &TrainState) -> Result<()> {
    let mut state = state.clone();
    state.extra.remove(WEIGHTS_ONLY);
    save_entries(gpu, path, checkpoint_tensors(params), &state)
}

/// Writes a weights-only checkpoint of `params` (values and buffers, no Adam
/// moments; metadata [`WEIGHTS_ONLY`] = `true`) and `state` to `path`,
/// atomically. [`load_checkpoint`] reads it back.
pub fn save_weights(gpu: &Gpu, path: &Path, params: &Params, state: &TrainState) -> Result<()> {
    let mut state = state.clone();
    state.extra.insert(WEIGHTS_ONLY.into(), "true".into());
    save_entries(gpu, path, model_tensors(params), &state)
}

fn save_entries(gpu: &Gpu, path: &Path, entries: Vec<Logical<'_>>, state: &TrainState) -> Result<()> {
    let data = entries.iter().map(|l| l.read(gpu)).collect::<std::result::Result<Vec<_>, _>>()?;
    let tensors: Vec<(&str, &[usize], &[f32])> =
        entries.iter().zip(&data).map(|(l, d)| (l.name.as_str(), l.shape.as_slice(), d.as_slice())).collect();
    let mut meta = state.extra.clone();
    meta.insert("format".into(), FORMAT.into());
    meta.insert("step".into(), state.step.to_string());
    meta.insert("rng_state".into(), state.rng_state.to_string());
    meta.insert("architecture".into(), state.architecture.clone());
    safetensors::write(path, &tensors, &meta)
}

fn meta_u64(path: &Path, meta: &BTreeMap<String, String>, key: &str) -> Result<u64> {
    let v = meta.get(key).ok_or_else(|| ferr(path, format!("metadata has no '{key}'")))?;
    v.parse().map_err(|_| ferr(path, format!("metadata '{key}' = '{v}' is not an unsigned integer")))
}

/// Lists at most 20 names, then how many more.
fn list(names: &[String]) -> String {
    let mut s = names.iter().take(20).cloned().collect::<Vec<_>>().join(", ");
    if names.len() > 20 {
        s.push_str(&format!(", and {} more", names.len() - 20));
    }
    s
}

/// Refuses tensors holding NaN or infinity (the error names each, at most
/// 10, with its count and first index): ReLU and max-pooling would hide such
/// values while they spread through training.
fn check_finite<'a>(path: &Path, tensors: impl Iterator<Item = (&'a str, &'a [f32])>, fix: &str) -> Result<()> {
    let mut bad = Vec::new();
    for (name, data) in tensors {
        let count = data.iter().filter(|v| !v.is_finite()).count();
        if count > 0 {
            let first = data.iter().position(|v| !v.is_finite()).expect("count > 0");
            bad.push(format!("'{name}' ({count} of {}, first at index {first}: {})", data.len(), data[first]));
        }
    }
    if bad.is_empty() {
        return Ok(());
    }
    let n = bad.len();
    let mut list = bad.into_iter().take(10).collect::<Vec<_>>().join(", ");
    if n > 10 {
        list.push_str(&format!(", and {} more", n - 10));
    }
    Err(ferr(path, format!("{n} tensor(s) hold NaN or infinite values: {list}; {fix}")))
}

/// Loads a checkpoint written by [`save_checkpoint`] into `params` (values,
/// buffers, Adam moments) and returns its training state. Every tensor must
/// exist with the model's shape and the architecture string must equal
/// `expected_architecture`, and every value finite; otherwise nothing is
/// uploaded and the error lists the missing, unexpected, mismatched or
/// non-finite names. A weights-only checkpoint ([`save_weights`]) fills the
/// values and buffers and leaves the Adam moments as they are.
pub fn load_checkpoint(gpu: &Gpu, path: &Path, params: &Params, expected_architecture: &str) -> Result<TrainState> {
    let st = safetensors::read(path)?;
    match st.metadata.get("format") {
        Some(f) if f == FORMAT => {}
        other => {
            let found = match other {
                Some(f) => format!("its metadata 'format' is '{f}'"),
                None => "its metadata has no 'format'".to_string(),
            };
            return Err(ferr(
                path,
                format!(
                    "not a geoaware checkpoint ({found}, expected '{FORMAT}'); to take matching weights from a \
                     foreign file use load_weights"
                ),
            ));
        }
    }
    let step = meta_u64(path, &st.metadata, "step")?;
    let rng_state = meta_u64(path, &st.metadata, "rng_state")?;
    let architecture = st.metadata.get("architecture").cloned().unwrap_or_default();
    let weights_only = st.metadata.get(WEIGHTS_ONLY).is_some_and(|v| v == "true");
    let entries = if weights_only { model_tensors(params) } else { checkpoint_tensors(params) };
    let mut problems = Vec::new();
    if architecture != expected_architecture {
        problems
            .push(format!("it was written for architecture '{architecture}', this model is '{expected_architecture}'"));
    }
    let mut missing = Vec::new();
    let mut mismatched = Vec::new();
    for Logical { name, shape: want, .. } in &entries {
        match st.tensors.get(name) {
            None => missing.push(name.clone()),
            Some((shape, _)) if shape != want => {
                mismatched.push(format!("the checkpoint has {name} {shape:?}, this model expects {want:?}"))
            }
            Some(_) => {}
        }
    }
    // The optimizer's moments repeat the parameters' shapes: list them only
    // when nothing else differs.
    let n_model = mismatched.iter().filter(|m| !m.contains(" optimizer.")).count();
    if n_model > 0 {
        mismatched.retain(|m| !m.contains(" optimizer."));
    }
    let n = mismatched.len();
    problems.extend(mismatched.into_iter().take(10));
    if n > 10 {
        problems.push(format!("and {} more tensors of other shapes", n - 10));
    }
    let known: BTreeSet<&str> = entries.iter().map(|l| l.name.as_str()).collect();
    let unexpected: Vec<String> = st.tensors.keys().filter(|k| !known.contains(k.as_str())).cloned().collect();
    if !missing.is_empty() {
        problems.push(format!("missing from the checkpoint: {}", list(&missing)));
    }
    if !unexpected.is_empty() {
        problems.push(format!("unexpected in the checkpoint (not in this model): {}", list(&unexpected)));
    }
    if !problems.is_empty() {
        problems
            .push("fix: load it with the configuration it was trained with, or start a new run (another --out)".into());
        let message = problems.iter().map(|p| format!("  {p}")).collect::<Vec<_>>().join("\n");
        return Err(CheckpointError::Mismatch { path: path.display().to_string(), message });
    }
    check_finite(
        path,
        entries.iter().map(|l| (l.name.as_str(), st.tensors[&l.name].1.as_slice())),
        "the run diverged before this checkpoint was written, or the file is damaged: use an earlier copy or train \
         again",
    )?;
    for l in &entries {
        l.write(gpu, &st.tensors[&l.name].1)?;
    }
    let mut extra = st.metadata.clone();
    for k in ["format", "step", "rng_state", "architecture"] {
        extra.remove(k);
    }
    Ok(TrainState { step, rng_state, architecture, extra })
}

/// What [`load_weights`] did.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct WeightsReport {
    /// Model names that were uploaded.
    pub loaded: Vec<String>,
    /// Model parameters / buffers under a mapped prefix that the file lacks.
    pub missing: Vec<String>,
    /// File tensors that matched no model name (e.g. `fc.weight`, `*.num_batches_tracked`).
    pub unused: Vec<String>,
}

impl std::fmt::Display for WeightsReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "loaded {} tensors", self.loaded.len())?;
        if !self.missing.is_empty() {
            write!(f, "; missing from the file: {}", list(&self.missing))?;
        }
        if !self.unused.is_empty() {
            write!(f, "; unused in the file: {}", list(&self.unused))?;
        }
        Ok(())
    }
}

/// Loads the parameters and buffers of a foreign safetensors file (e.g.
/// torchvision's ResNet-18: `conv1.weight`, `bn1.running_var`,
/// `layer1.0.conv1.weight`) into the model tensors they map to. `prefix_map`
/// holds (file prefix, model prefix) pairs: a file tensor `F + rest` goes to
/// model tensor `M + rest` (first matching pair wins; `("", "")` is the
/// identity). Only model names under some mapped model prefix count as
/// missing. A name present in both with different shapes is an error naming
/// both shapes; nothing is uploaded then.
pub fn load_weights(gpu: &Gpu, path: &Path, params: &Params, prefix_map: &[(&str, &str)]) -> Result<WeightsReport> {
    let st = safetensors::read(path)?;
    let model = model_tensors(params);
    let by_name: BTreeMap<&str, &Logical> = model.iter().map(|l| (l.name.as_str(), l)).collect();
    let mut report = WeightsReport::default();
    let mut uploads: Vec<(&Logical, &[f32])> = Vec::new();
    let mut mismatched = Vec::new();
    for (fname, (shape, data)) in &st.tensors {
        let target = prefix_map.iter().find_map(|(fp, mp)| fname.strip_prefix(fp).map(|rest| format!("{mp}{rest}")));
        match target.as_deref().and_then(|m| by_name.get(m).map(|t| (m, t))) {
            Some((m, t)) if t.shape == *shape => {
                uploads.push((t, data));
                report.loaded.push(m.to_string());
            }
            Some((m, t)) => mismatched.push(format!("file has {fname} {shape:?}, model tensor {m} is {:?}", t.shape)),
            None => report.unused.push(fname.clone()),
        }
    }
    if !mismatched.is_empty() {
        return Err(CheckpointError::Mismatch { path: path.display().to_string(), message: mismatched.join("\n") });
    }
    check_finite(
        path,
        uploads.iter().map(|(l, d)| (l.name.as_str(), *d)),
        "the file is damaged or its network diverged: fetch or convert it again",
    )?;
    let loaded: BTreeSet<&str> = report.loaded.iter().map(|s| s.as_str()).collect();
    report.missing = model
        .iter()
        .map(|l| &l.name)
        .filter(|n| prefix_map.iter().any(|(_, mp)| n.starts_with(mp)) && !loaded.contains(n.as_str()))
        .cloned()
        .collect();
    for (l, d) in uploads {
        l.write(gpu, d)?;
    }
    Ok(report)
}
