//! A reader for the one thing Human3.6M stores in NASA's Common Data Format:
//! a floating-point variable (`Pose` of `D3_Positions/*.cdf`).
//!
//! CDF version 3 (64-bit offsets; metadata big-endian): the descriptor
//! record gives the data encoding and majority, the global descriptor the
//! heads of the rVariable and zVariable lists; a variable's index records
//! (VXR) point to its value records, plain (VVR) or gzip-compressed (CVVR).
//! Whole-file gzip compression (magic `CCCC0001`) is undone first. Data types
//! `CDF_REAL4` / `CDF_FLOAT` and `CDF_REAL8` / `CDF_DOUBLE`, little- or
//! big-endian encodings, row- or column-major records. Anything else
//! (version 2 files, other compressions, sparse records) is an error that
//! says so.

use std::io::Read;

/// A variable read in full: `records x dims` values, row-major, as f64.
#[derive(Clone, Debug, PartialEq)]
pub struct Variable {
    pub name: String,
    pub records: usize,
    /// Dimensions of one record (those that do not vary count 1).
    pub dims: Vec<usize>,
    pub data: Vec<f64>,
}

type Result<T> = std::result::Result<T, String>;

struct Bytes<'a>(&'a [u8]);

impl Bytes<'_> {
    fn slice(&self, at: u64, n: usize) -> Result<&[u8]> {
        let a = usize::try_from(at).map_err(|_| "offset out of range".to_string())?;
        self.0.get(a..a.checked_add(n).ok_or("offset out of range")?).ok_or_else(|| format!("truncated at byte {a}"))
    }
    fn u32(&self, at: u64) -> Result<u32> {
        Ok(u32::from_be_bytes(self.slice(at, 4)?.try_into().map_err(|_| "short")?))
    }
    fn i32(&self, at: u64) -> Result<i32> {
        Ok(self.u32(at)? as i32)
    }
    fn u64(&self, at: u64) -> Result<u64> {
        Ok(u64::from_be_bytes(self.slice(at, 8)?.try_into().map_err(|_| "short")?))
    }
}

const V3: [u8; 4] = [0xCD, 0xF3, 0x00, 0x01];
const PLAIN: [u8; 4] = [0x00, 0x00, 0xFF, 0xFF];
const WHOLE_GZIP: [u8; 4] = [0xCC, 0xCC, 0x00, 0x01];

fn gunzip(data: &[u8], limit: usize) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    flate2::read::GzDecoder::new(data)
        .take(limit as u64 + 1)
        .read_to_end(&mut out)
        .map_err(|e| format!("gzip data: {e}"))?;
    if out.len() > limit {
        return Err(format!("decompressed data larger than {limit} bytes"));
    }
    Ok(out)
}

/// The largest decompressed size accepted (bytes).
const MAX_BYTES: usize = 4 << 30;

/// Reads variable `name` (a zVariable or an rVariable) of a CDF file's bytes.
pub fn read_variable(file: &[u8], name: &str) -> Result<Variable> {
    if file.len() < 8 || file[..4] != V3 {
        return Err(if file.len() >= 4 && file[..2] == [0xCD, 0xF2] {
            "a CDF version 2 file; convert it to version 3 (CDF tools: cdfconvert)".into()
        } else {
            "not a CDF version 3 file (bad magic number)".into()
        });
    }
    let owned;
    let buf: &[u8] = if file[4..8] == PLAIN {
        file
    } else if file[4..8] == WHOLE_GZIP {
        // CCR at 8: size, type 10, CPR offset, uncompressed size, rfu, then gzip data.
        let b = Bytes(file);
        let size = b.u64(8)?;
        if b.u32(16)? != 10 {
            return Err("compressed CDF without its CCR record".into());
        }
        let usize_ = b.u64(28)? as usize;
        let data = b.slice(40, (size as usize).checked_sub(32).ok_or("bad CCR size")?)?;
        let mut whole = Vec::with_capacity(8 + usize_.min(MAX_BYTES));
        whole.extend_from_slice(&V3);
        whole.extend_from_slice(&PLAIN);
        whole.extend(gunzip(data, MAX_BYTES)?);
        owned = whole;
        &owned
    } else {
        return Err("unknown CDF compression marker".into());
    };
    let b = Bytes(buf);
    if b.u32(16)? != 1 {
        return Err("no CDF descriptor record at byte 8".into());
    }
    let gdr = b.u64(20)?;
    let encoding = b.u32(36)?;
    let row_major = b.u32(40)? & 1 == 1;
    let little = match encoding {
        4 | 6 | 8 | 13 | 14 | 16 => true,
        1 | 2 | 5 | 7 | 9 | 12 | 15 => false,
        e => return Err(format!("data encoding {e} is not supported (IEEE little- or big-endian only)")),
    };
    if b.u32(gdr + 8)? != 2 {
        return Err("no global descriptor record".into());
    }
    let r_head = b.u64(gdr + 12)?;
    let z_head = b.u64(gdr + 20)?;
    let r_num_dims = b.u32(gdr + 56)? as usize;
    if r_num_dims > 32 {
        return Err("too many rVariable dimensions".into());
    }
    let r_dims: Vec<usize> =
        (0..r_num_dims).map(|i| b.u32(gdr + 84 + 4 * i as u64).map(|v| v as usize)).collect::<Result<_>>()?;
    let mut names = Vec::new();
    for (head, z) in [(z_head, true), (r_head, false)] {
        let mut v = head;
        let mut guard = 0;
        while v != 0 {
            guard += 1;
            if guard > 100_000 {
                return Err("variable list loops".into());
            }
            let ty = b.u32(v + 8)?;
            if ty != if z { 8 } else { 3 } {
                return Err(format!("expected a variable descriptor at byte {v}, found record type {ty}"));
            }
            let raw = b.slice(v + 84, 256)?;
            let vname = String::from_utf8_lossy(&raw[..raw.iter().position(|&c| c == 0).unwrap_or(256)]).to_string();
            if vname == name {
                let (dims, varys_at) = if z {
                    let n = b.u32(v + 340)? as usize;
                    if n > 32 {
                        return Err("too many dimensions".into());
                    }
                    let d: Vec<usize> =
                        (0..n).map(|i| b.u32(v + 344 + 4 * i as u64).map(|x| x as usize)).collect::<Result<_>>()?;
                    (d, v + 344 + 4 * n as u64)
                } else {
                    (r_dims.clone(), v + 340)
                };
                let dims: Vec<usize> = dims
                    .iter()
                    .enumerate()
                    .map(|(i, &d)| b.i32(varys_at + 4 * i as u64).map(|vary| if vary != 0 { d } else { 1 }))
                    .collect::<Result<_>>()?;
                return read_values(&b, v, name, dims, little, row_major);
            }
            names.push(vname);
            v = b.u64(v + 12)?;
        }
    }
    Err(format!(
        "no variable '{name}' (the file has: {})",
        if names.is_empty() { "none".into() } else { names.join(", ") }
    ))
}

fn read_values(b: &Bytes, v: u64, name: &str, dims: Vec<usize>, little: bool, row_major: bool) -> Result<Variable> {
    let data_type = b.u32(v + 20)?;
    let max_rec = b.i32(v + 24)?;
    let num_elems = b.u32(v + 64)? as usize;
    let width = match data_type {
        21 | 44 => 4,
        22 | 45 => 8,
        t => return Err(format!("variable '{name}' has data type {t}; only 4- and 8-byte floats are read")),
    };
    if b.u32(v + 48)? != 0 {
        return Err(format!("variable '{name}' has sparse records, which are not supported"));
    }
    let per_record = dims.iter().try_fold(num_elems.max(1), |a, &d| a.checked_mul(d)).ok_or("record size overflows")?;
    let records = if max_rec < 0 { 0 } else { max_rec as usize + 1 };
    let total = per_record
        .checked_mul(records)
        .filter(|&t| t.saturating_mul(width) <= MAX_BYTES)
        .ok_or("variable too large")?;
    let record_bytes = per_record * width;
    let mut raw = vec![0u8; total * width];
    let mut have = vec![false; records];
    let mut stack = vec![b.u64(v + 28)?];
    let mut guard = 0;
    while let Some(x) = stack.pop() {
        let mut x = x;
        while x != 0 {
            guard += 1;
            if guard > 1_000_000 {
                return Err("index records loop".into());
            }
            if b.u32(x + 8)? != 6 {
                return Err(format!("expected an index record (VXR) at byte {x}"));
            }
            let n = b.u32(x + 20)? as u64;
            let used = b.u32(x + 24)? as u64;
            for e in 0..used.min(n) {
                let first = b.i32(x + 28 + 4 * e)?;
                let last = b.i32(x + 28 + 4 * n + 4 * e)?;
                let off = b.u64(x + 28 + 8 * n + 8 * e)?;
                match b.u32(off + 8)? {
                    6 => stack.push(off),
                    ty @ (7 | 13) => {
                        if first < 0 || last < first || last as usize >= records {
                            return Err(format!("value record for records {first}..={last} of {records}"));
                        }
                        let count = (last - first + 1) as usize;
                        let size = b.u64(off)?;
                        let bytes: Vec<u8> = if ty == 7 {
                            b.slice(off + 12, (size as usize).checked_sub(12).ok_or("bad record size")?)?.to_vec()
                        } else {
                            let csize = b.u64(off + 16)? as usize;
                            gunzip(b.slice(off + 24, csize)?, count * record_bytes)?
                        };
                        if bytes.len() < count * record_bytes {
                            return Err(format!("value record for records {first}..={last} is short"));
                        }
                        let at = first as usize * record_bytes;
                        raw[at..at + count * record_bytes].copy_from_slice(&bytes[..count * record_bytes]);
                        for h in &mut have[first as usize..=last as usize] {
                            *h = true;
                        }
                    }
                    ty => return Err(format!("unexpected record type {ty} in variable '{name}'s index")),
                }
            }
            x = b.u64(x + 12)?;
        }
    }
    if let Some(r) = have.iter().position(|h| !h) {
        return Err(format!("variable '{name}': record {r} of {records} is missing"));
    }
    let mut data: Vec<f64> = raw
        .chunks_exact(width)
        .map(|c| match (width, little) {
            (4, true) => f32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f64,
            (4, false) => f32::from_be_bytes([c[0], c[1], c[2], c[3]]) as f64,
            (_, true) => f64::from_le_bytes(c.try_into().unwrap_or([0; 8])),
            (_, false) => f64::from_be_bytes(c.try_into().unwrap_or([0; 8])),
        })
        .collect();
    if !row_major && dims.len() > 1 {
        // Column-major records: the first index varies fastest.
        let mut out = vec![0.0; data.len()];
        for r in 0..records {
            let rec = &data[r * per_record..(r + 1) * per_record];
            for (col, &x) in rec.iter().enumerate() {
                // Column-major linear index -> multi-index -> row-major index.
                let mut rem = col;
                let mut idx = vec![0; dims.len()];
                for (k, &d) in dims.iter().enumerate() {
                    idx[k] = rem % d;
                    rem /= d;
                }
                let row = idx.iter().zip(&dims).fold(0, |a, (&i, &d)| a * d + i);
                out[r * per_record + row] = x;
            }
        }
        data = out;
    }
    Ok(Variable { name: name.to_string(), records, dims, data })
}
