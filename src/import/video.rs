//! Frame sources of one camera: a video decoded by the system `ffmpeg`
//! (frames streamed as PPM through a pipe, so each frame carries its size and
//! ffmpeg's automatic rotation of portrait phone videos is kept), or a folder
//! of PNG / JPEG images taken in natural name order (`2.png` before `10.png`).

use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout, Command, Stdio};

use super::{io_err as serr, ImportError};
use crate::data::loader::Rgb;

/// The `ffmpeg` program (env `FFMPEG`, else `ffmpeg` on the PATH).
pub fn ffmpeg_program() -> String {
    std::env::var("FFMPEG").unwrap_or_else(|_| "ffmpeg".into())
}

/// The `ffprobe` program (env `FFPROBE`, else `ffprobe` on the PATH).
pub fn ffprobe_program() -> String {
    std::env::var("FFPROBE").unwrap_or_else(|_| "ffprobe".into())
}

/// Whether `ffmpeg` runs.
pub fn ffmpeg_available() -> bool {
    Command::new(ffmpeg_program())
        .arg("-version")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

const NO_FFMPEG: &str = "cannot run ffmpeg: install it (tools/install_ffmpeg.sh, or `apt-get install ffmpeg`), set \
                         FFMPEG and FFPROBE to the programs, or give each camera's frames as a folder (--video \
                         CAM=FOLDER)";

/// One camera's frames, in order.
pub enum FrameSource {
    Video {
        path: PathBuf,
        child: Child,
        out: BufReader<ChildStdout>,
        fps: Option<f64>,
        /// ffmpeg's messages, read on a thread so a chatty ffmpeg never blocks
        /// on a full pipe (the last 64 KiB are kept).
        errors: std::thread::JoinHandle<String>,
    },
    Folder {
        dir: PathBuf,
        files: Vec<PathBuf>,
        next: usize,
    },
}

impl FrameSource {
    /// Opens a video (with ffmpeg) or a folder of images.
    pub fn open(path: &Path) -> Result<FrameSource, ImportError> {
        if path.is_dir() {
            let mut files: Vec<PathBuf> = std::fs::read_dir(path)
                .map_err(|e| serr(path, format!("cannot list: {e}")))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| {
                    p.is_file()
                        && p.extension().is_some_and(|x| {
                            let x = x.to_string_lossy().to_ascii_lowercase();
                            x == "png" || x == "jpg" || x == "jpeg"
                        })
                        && p.file_stem().is_none_or(|s| s.to_string_lossy() != "background")
                })
                .collect();
            files.sort_by_key(|p| natural_key(p));
            if files.is_empty() {
                return Err(serr(path, "holds no .png / .jpg frames"));
            }
            return Ok(FrameSource::Folder { dir: path.to_path_buf(), files, next: 0 });
        }
        if !path.is_file() {
            return Err(serr(path, "no such video file or frame folder"));
        }
        if std::fs::metadata(path).is_ok_and(|m| m.len() == 0) {
            return Err(serr(path, "is empty (0 bytes), not a video: the recording or the copy did not finish"));
        }
        let fps = probe_fps(path)?;
        let mut child = Command::new(ffmpeg_program())
            .args(["-v", "error", "-nostdin", "-i"])
            .arg(path)
            .args(["-an", "-sn", "-f", "image2pipe", "-c:v", "ppm", "-"])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| serr(path, format!("{NO_FFMPEG} ({e})")))?;
        let out = BufReader::with_capacity(1 << 20, child.stdout.take().ok_or_else(|| serr(path, "no ffmpeg output"))?);
        let mut stderr = child.stderr.take().ok_or_else(|| serr(path, "no ffmpeg messages"))?;
        let errors = std::thread::spawn(move || {
            let mut keep: Vec<u8> = Vec::new();
            let mut buf = [0u8; 8192];
            while let Ok(n) = stderr.read(&mut buf) {
                if n == 0 {
                    break;
                }
                keep.extend_from_slice(&buf[..n]);
                if keep.len() > 1 << 16 {
                    keep.drain(..keep.len() - (1 << 16));
                }
            }
            String::from_utf8_lossy(&keep).to_string()
        });
        Ok(FrameSource::Video { path: path.to_path_buf(), child, out, fps, errors })
    }

    /// The source's frame rate when it knows one (videos).
    pub fn fps(&self) -> Option<f64> {
        match self {
            FrameSource::Video { fps, .. } => *fps,
            FrameSource::Folder { .. } => None,
        }
    }

    /// The next frame, `None` at the end.
    pub fn next_frame(&mut self) -> Result<Option<Rgb>, ImportError> {
        match self {
            FrameSource::Folder { files, next, .. } => {
                let Some(p) = files.get(*next).cloned() else { return Ok(None) };
                *next += 1;
                read_image(&p).map(Some)
            }
            FrameSource::Video { path, child, out, .. } => match read_ppm(out) {
                Ok(f) => Ok(f),
                Err(m) => {
                    let _ = child.kill();
                    Err(serr(path, m))
                }
            },
        }
    }

    /// Skips the next frame without decoding it where possible.
    pub fn skip(&mut self) -> Result<bool, ImportError> {
        match self {
            FrameSource::Folder { files, next, .. } => {
                let more = *next < files.len();
                *next += more as usize;
                Ok(more)
            }
            FrameSource::Video { .. } => Ok(self.next_frame()?.is_some()),
        }
    }

    /// Ends the source. `complete`: every frame was read (then ffmpeg's
    /// failure, if any, is the error); otherwise ffmpeg is stopped.
    pub fn finish(self, complete: bool) -> Result<(), ImportError> {
        match self {
            FrameSource::Folder { .. } => Ok(()),
            FrameSource::Video { path, mut child, out, errors, .. } => {
                if !complete {
                    let _ = child.kill();
                }
                drop(out);
                let status = child.wait().map_err(|e| serr(&path, e.to_string()))?;
                let msg = errors.join().unwrap_or_default();
                if !complete || status.success() {
                    Ok(())
                } else {
                    Err(serr(&path, format!("ffmpeg failed ({status}): {}", ffmpeg_summary(&msg, &path))))
                }
            }
        }
    }

    /// The path of the video or folder.
    pub fn path(&self) -> &Path {
        match self {
            FrameSource::Video { path, .. } => path,
            FrameSource::Folder { dir, .. } => dir,
        }
    }
}

/// ffmpeg's messages in one line (its last, the path it names left out),
/// then the whole text indented below it.
fn ffmpeg_summary(text: &str, path: &Path) -> String {
    let lines: Vec<&str> = text.lines().map(str::trim).filter(|l| !l.is_empty()).collect();
    let Some(last) = lines.last() else { return "no message".into() };
    let shown = path.display().to_string();
    let head = last.strip_prefix(&format!("{shown}: ")).unwrap_or(last);
    if lines.len() == 1 && head == *last {
        return head.to_string();
    }
    format!("{head}\n  ffmpeg said:\n    {}", lines.join("\n    "))
}

/// The average frame rate of a video's first video stream (ffprobe).
fn probe_fps(path: &Path) -> Result<Option<f64>, ImportError> {
    let out = Command::new(ffprobe_program())
        .args(["-v", "error", "-select_streams", "v:0", "-show_entries", "stream=avg_frame_rate,r_frame_rate", "-of"])
        .arg("default=noprint_wrappers=1")
        .arg(path)
        .output()
        .map_err(|e| serr(path, format!("{NO_FFMPEG} ({e})")))?;
    if !out.status.success() {
        let msg = String::from_utf8_lossy(&out.stderr);
        return Err(serr(path, format!("not a readable video: {}", ffmpeg_summary(&msg, path))));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let rate = |key: &str| {
        text.lines().find_map(|l| l.strip_prefix(key)).and_then(|v| {
            let (a, b) = v.trim().split_once('/').unwrap_or((v.trim(), "1"));
            let (a, b) = (a.parse::<f64>().ok()?, b.parse::<f64>().ok()?);
            (b > 0.0 && a > 0.0).then(|| a / b)
        })
    };
    if !text.contains("_frame_rate") {
        return Err(serr(path, "has no video stream"));
    }
    Ok(rate("avg_frame_rate=").or_else(|| rate("r_frame_rate=")))
}

/// Reads one binary PPM (P6, maxval 255) frame; `Ok(None)` at a clean end.
fn read_ppm(r: &mut impl BufRead) -> Result<Option<Rgb>, String> {
    let mut fields: Vec<usize> = Vec::with_capacity(3);
    let mut magic = [0u8; 2];
    match r.read_exact(&mut magic) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => return Ok(None),
        Err(e) => return Err(format!("reading ffmpeg's output: {e}")),
    }
    if &magic != b"P6" {
        return Err("ffmpeg's output is not a PPM stream".into());
    }
    let mut tok = Vec::new();
    while fields.len() < 3 {
        let mut b = [0u8; 1];
        r.read_exact(&mut b).map_err(|e| format!("truncated PPM header: {e}"))?;
        if b[0] == b'#' {
            let mut line = String::new();
            r.read_line(&mut line).map_err(|e| e.to_string())?;
        } else if b[0].is_ascii_whitespace() {
            if !tok.is_empty() {
                fields.push(std::str::from_utf8(&tok).ok().and_then(|t| t.parse().ok()).ok_or("bad PPM header")?);
                tok.clear();
            }
        } else {
            tok.push(b[0]);
            if tok.len() > 12 {
                return Err("bad PPM header".into());
            }
        }
    }
    // The single whitespace byte after maxval was consumed by the loop.
    let (w, h, max) = (fields[0], fields[1], fields[2]);
    if max != 255 || w == 0 || h == 0 || w > 1 << 15 || h > 1 << 15 {
        return Err(format!("unsupported PPM frame {w}x{h}, maxval {max}"));
    }
    let mut data = vec![0u8; w * h * 3];
    r.read_exact(&mut data).map_err(|e| format!("truncated frame: {e}"))?;
    Ok(Some(Rgb { width: w, height: h, data }))
}

/// Decodes a PNG or JPEG to RGB8.
pub fn read_image(path: &Path) -> Result<Rgb, ImportError> {
    let bytes = crate::files::read(path)?;
    let img = image::load_from_memory(&bytes).map_err(|e| serr(path, format!("cannot decode: {e}")))?.to_rgb8();
    Ok(Rgb { width: img.width() as usize, height: img.height() as usize, data: img.into_raw() })
}

/// Natural sort key: digit runs compare as numbers.
fn natural_key(p: &Path) -> Vec<(u8, u64, String)> {
    let name = p.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default();
    let mut out = Vec::new();
    let mut chars = name.chars().peekable();
    while let Some(&c) = chars.peek() {
        let mut run = String::new();
        let digit = c.is_ascii_digit();
        while let Some(&d) = chars.peek() {
            if d.is_ascii_digit() != digit {
                break;
            }
            run.push(d);
            chars.next();
        }
        if digit {
            out.push((0, run.parse().unwrap_or(u64::MAX), run));
        } else {
            out.push((1, 0, run));
        }
    }
    out
}
