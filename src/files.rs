//! File helpers below every layer: atomic writes, and reading a path with an
//! error that says what is there instead of a file.

use std::path::Path;

/// A file operation that failed: the path and what happened.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct FileError {
    pub path: String,
    pub message: String,
}

fn ferr(path: &Path, message: impl Into<String>) -> FileError {
    FileError { path: path.display().to_string(), message: message.into() }
}

/// Writes `bytes` to `path` atomically (temp file in the same directory, then
/// rename): a reader sees the old file or the new one, never a part.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), FileError> {
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| ferr(dir, e.to_string()))?;
    let name = path.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp{}", std::process::id()));
    if let Err(e) = std::fs::write(&tmp, bytes) {
        let _ = std::fs::remove_file(&tmp);
        return Err(ferr(&tmp, e.to_string()));
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        ferr(path, e.to_string())
    })
}

/// What is at `path` when it is not a readable regular file: `None` for a
/// regular file (or a link to one), else a message such as "is a directory",
/// "is not a regular file (a FIFO, socket or device)", "does not exist" or
/// the operating system's error (e.g. a symbolic-link loop).
pub fn not_a_file(path: &Path) -> Option<String> {
    match std::fs::metadata(path) {
        Ok(m) if m.is_file() => None,
        Ok(m) if m.is_dir() => Some("is a directory, not a file".into()),
        Ok(_) => Some("is not a regular file (a FIFO, socket or device); give a file".into()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            if std::fs::symlink_metadata(path).is_ok() {
                Some("is a symbolic link to nothing (its target does not exist)".into())
            } else {
                Some("does not exist".into())
            }
        }
        Err(e) => Some(format!("cannot be read: {e}")),
    }
}

/// Whether something (a file, directory, link, even a dangling one) is at `path`.
pub fn something_at(path: &Path) -> bool {
    std::fs::symlink_metadata(path).is_ok()
}

/// Reads a regular file; the error names the path and says what is there
/// instead (never blocks on a FIFO).
pub fn read(path: &Path) -> Result<Vec<u8>, FileError> {
    if let Some(m) = not_a_file(path) {
        return Err(ferr(path, m));
    }
    std::fs::read(path).map_err(|e| ferr(path, e.to_string()))
}

/// [`read`] as UTF-8 text.
pub fn read_to_string(path: &Path) -> Result<String, FileError> {
    let bytes = read(path)?;
    String::from_utf8(bytes).map_err(|_| ferr(path, "is not UTF-8 text"))
}

/// `path` made absolute (canonical when it exists, else against the current
/// directory), so that a path stored in a run works from any directory.
pub fn absolute(path: &Path) -> std::path::PathBuf {
    std::fs::canonicalize(path).unwrap_or_else(|_| std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf()))
}

/// The text of `e` without a leading "`path`: " (for an error type that names
/// `path` itself, so that no message says the path twice).
pub fn message_about(path: &Path, e: impl std::fmt::Display) -> String {
    let text = e.to_string();
    let prefix = format!("{}: ", path.display());
    match text.strip_prefix(&prefix) {
        Some(rest) => rest.to_string(),
        None => text,
    }
}

/// Removes the entries of `dir` named `PREFIX<pid>` (for a prefix of
/// `prefixes`) whose process no longer runs: the staging directories of
/// killed jobs. Only where `/proc` tells (Linux); elsewhere they stay.
pub fn remove_stale_staging(dir: &Path, prefixes: &[&str]) {
    if !Path::new("/proc/self").exists() {
        return;
    }
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for e in entries.flatten() {
        let file = e.file_name().to_string_lossy().to_string();
        let pid = prefixes.iter().find_map(|p| file.strip_prefix(p)).and_then(|p| p.parse::<u32>().ok());
        if let Some(pid) = pid {
            if pid != std::process::id() && !Path::new("/proc").join(pid.to_string()).exists() {
                let _ = std::fs::remove_dir_all(e.path());
            }
        }
    }
}
