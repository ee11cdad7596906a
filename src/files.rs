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

/// Writes `bytes` to `path` atomically (a temporary file of its own in the
/// same directory, then rename): a reader sees the old file or the new one,
/// never a part. Errors name `path` (not the temporary file) and the fix.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), FileError> {
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| ferr(dir, format!("creating the directory: {}", io_message(&e, dir))))?;
    let tmp = temp_beside(path);
    if let Err(e) = std::fs::write(&tmp, bytes) {
        let _ = std::fs::remove_file(&tmp);
        return Err(ferr(path, format!("writing: {}", io_message(&e, path))));
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        ferr(path, format!("writing: {}", io_message(&e, path)))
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
/// `path` itself, so that no message says the path twice); an operating
/// system's error (`... (os error N)`) gets its fix appended ([`fix_for`]).
pub fn message_about(path: &Path, e: impl std::fmt::Display) -> String {
    let text = e.to_string();
    let prefix = format!("{}: ", path.display());
    let text = match text.strip_prefix(&prefix) {
        Some(rest) => rest.to_string(),
        None => text,
    };
    let code =
        text.rsplit_once("(os error ").and_then(|(_, rest)| rest.strip_suffix(')')).and_then(|n| n.parse::<i32>().ok());
    match code.and_then(|c| fix_for(std::io::Error::from_raw_os_error(c).kind(), path)) {
        Some(fix) if !text.contains(&fix) => format!("{text}; {fix}"),
        _ => text,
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

/// A name for a temporary file beside `path`, unique to this process and
/// call (`.NAME.tmpPID.N`), so that no two writers share one.
pub fn temp_beside(path: &Path) -> std::path::PathBuf {
    static COUNTER: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = COUNTER.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let name = path.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default();
    dir.join(format!(".{name}.tmp{}.{n}", std::process::id()))
}

/// What a failed file operation on `path` means and how to fix it, for the
/// errors a user can act on (a full disk, a read-only file system, a file
/// where a directory is wanted and the reverse, a name already taken, no
/// permission); None for the others.
pub fn fix_for(kind: std::io::ErrorKind, path: &Path) -> Option<String> {
    use std::io::ErrorKind as K;
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    Some(match kind {
        K::StorageFull | K::QuotaExceeded => {
            format!("the disk is full: free space on the disk of {} or give another --out", dir.display())
        }
        K::ReadOnlyFilesystem => {
            format!("{} is on a read-only file system: give an --out on a writable disk", dir.display())
        }
        K::NotADirectory => "a part of this path is a file, not a directory: move that file away or give another \
                             path"
            .to_string(),
        K::IsADirectory => "this is a directory, not a file: give a file name".to_string(),
        K::AlreadyExists => "something of this name exists already: move it away or choose another name".to_string(),
        K::PermissionDenied => {
            format!("permission denied: make {} writable for this user, or give another --out", dir.display())
        }
        _ => return None,
    })
}

/// The message of an I/O error on `path`: the operating system's words, then
/// the fix where [`fix_for`] knows one.
pub fn io_message(e: &std::io::Error, path: &Path) -> String {
    match fix_for(e.kind(), path) {
        Some(fix) => format!("{e}; {fix}"),
        None => e.to_string(),
    }
}

/// What a directory that geoaware writes holds. Writers claim a directory
/// for one kind ([`claim_dir`]) and refuse one of another kind; readers check
/// the kind they were given ([`expect_kind`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DirKind {
    Dataset,
    StageOne,
    Pose,
    Sweep,
    Demo,
    Views,
}

/// The file in a claimed directory that names its kind (one word).
pub const KIND_FILE: &str = ".geoaware-kind";

impl DirKind {
    const ALL: [DirKind; 6] =
        [DirKind::Dataset, DirKind::StageOne, DirKind::Pose, DirKind::Sweep, DirKind::Demo, DirKind::Views];

    /// The word in [`KIND_FILE`].
    pub fn tag(self) -> &'static str {
        match self {
            DirKind::Dataset => "dataset",
            DirKind::StageOne => "stage-one-run",
            DirKind::Pose => "pose-run",
            DirKind::Sweep => "sweep",
            DirKind::Demo => "demo",
            DirKind::Views => "views",
        }
    }

    /// "a stage-one run (made by geoaware train)", for messages.
    pub fn describe(self) -> &'static str {
        match self {
            DirKind::Dataset => "a dataset (made by geoaware studio or geoaware import)",
            DirKind::StageOne => "a stage-one run (made by geoaware train)",
            DirKind::Pose => "a pose run (made by geoaware train-pose)",
            DirKind::Sweep => "a sweep (made by geoaware sweep)",
            DirKind::Demo => "a demo (made by geoaware demo)",
            DirKind::Views => "a folder of novel views (made by geoaware render)",
        }
    }
}

/// The kind of the directory `dir`: its [`KIND_FILE`], else what its files
/// say (`dataset.json`; `sweep_config.toml`; a `config.toml` with `nvs_run`
/// or a `pose.safetensors`; a `config.toml` with a `[model]` table or a
/// `checkpoint.safetensors`; `demo.toml` beside `nvs/`; `turntable.gif`), so
/// that directories written before the kind file are known too. None: empty,
/// missing or not geoaware's.
pub fn dir_kind(dir: &Path) -> Option<DirKind> {
    if let Ok(t) = std::fs::read_to_string(dir.join(KIND_FILE)) {
        if let Some(k) = DirKind::ALL.into_iter().find(|k| k.tag() == t.trim()) {
            return Some(k);
        }
    }
    let has = |f: &str| something_at(&dir.join(f));
    let config = std::fs::read_to_string(dir.join("config.toml")).unwrap_or_default();
    let key = |k: &str| config.lines().any(|l| l.trim_start().starts_with(k));
    if has("dataset.json") {
        Some(DirKind::Dataset)
    } else if has("sweep_config.toml") {
        Some(DirKind::Sweep)
    } else if has("pose.safetensors") || key("nvs_run") {
        Some(DirKind::Pose)
    } else if has("checkpoint.safetensors") || key("[model]") {
        Some(DirKind::StageOne)
    } else if has("demo.toml") && dir.join("nvs").is_dir() {
        Some(DirKind::Demo)
    } else if has("turntable.gif") {
        Some(DirKind::Views)
    } else {
        None
    }
}

/// Refuses a directory of another kind than `want`: `flag` names what asked
/// for it ("--pose", "the run"), the error both kinds.
pub fn expect_kind(dir: &Path, want: DirKind, flag: &str) -> Result<(), FileError> {
    match dir_kind(dir) {
        Some(k) if k != want => Err(ferr(dir, format!("is {}; {flag} wants {}", k.describe(), want.describe()))),
        _ => Ok(()),
    }
}

/// An exclusive claim on a directory, held until dropped (or until the
/// process ends: the OS lock goes with it, so a killed writer never blocks
/// the next). A directory the claim created and nothing was written to is
/// removed again when the claim ends.
#[derive(Debug)]
pub struct DirLock {
    handle: std::fs::File,
    dir: std::path::PathBuf,
    /// This claim created the directory and holds its lock: only then may it
    /// remove the directory again (a refused claim never touches another's).
    remove_if_unused: bool,
}

impl Drop for DirLock {
    fn drop(&mut self) {
        if !self.remove_if_unused {
            return;
        }
        let Ok(entries) = std::fs::read_dir(&self.dir) else { return };
        let names: Vec<std::ffi::OsString> = entries.flatten().map(|e| e.file_name()).collect();
        if names.iter().all(|n| n == KIND_FILE || n == LOCK_FILE) {
            for n in names {
                let _ = std::fs::remove_file(self.dir.join(n));
            }
            let _ = std::fs::remove_dir(&self.dir);
        }
    }
}

/// The file a claim locks where a directory itself cannot be locked (not
/// on Unix, where the directory is locked and nothing is written for it).
pub const LOCK_FILE: &str = ".geoaware-lock";

/// What to lock for `dir`: the directory itself on Unix, else [`LOCK_FILE`] in it.
fn lock_handle(dir: &Path) -> std::io::Result<std::fs::File> {
    #[cfg(unix)]
    {
        std::fs::File::open(dir)
    }
    #[cfg(not(unix))]
    {
        std::fs::OpenOptions::new().read(true).write(true).create(true).truncate(false).open(dir.join(LOCK_FILE))
    }
}

/// The process holding the lock on `dir`, as "PID 1234 (its command line)",
/// where the system tells (Linux's `/proc/locks`).
fn lock_holder(dir: &Path) -> String {
    #[cfg(target_os = "linux")]
    {
        use std::os::unix::fs::MetadataExt as _;
        if let (Ok(m), Ok(locks)) = (std::fs::metadata(dir), std::fs::read_to_string("/proc/locks")) {
            let dev = m.dev();
            let (major, minor) = (((dev >> 8) & 0xfff) | ((dev >> 32) & !0xfff), (dev & 0xff) | ((dev >> 12) & !0xff));
            let want = format!("{major:02x}:{minor:02x}:{}", m.ino());
            for line in locks.lines() {
                let f: Vec<&str> = line.split_whitespace().collect();
                // "1: FLOCK  ADVISORY  WRITE 1234 00:2f:1234567 0 EOF"
                if f.len() >= 6 && f[1] == "FLOCK" && f[5] == want && f[4].parse::<u32>().is_ok() {
                    let pid = f[4];
                    let cmd = std::fs::read(format!("/proc/{pid}/cmdline"))
                        .map(|b| {
                            b.split(|&c| c == 0)
                                .filter(|a| !a.is_empty())
                                .map(|a| String::from_utf8_lossy(a).into_owned())
                                .collect::<Vec<_>>()
                                .join(" ")
                        })
                        .unwrap_or_default();
                    return if cmd.is_empty() { format!("PID {pid}") } else { format!("PID {pid} ({cmd})") };
                }
            }
        }
    }
    let _ = dir;
    "another process".into()
}

/// Claims `dir` (created when missing) for a writer of `kind`: takes an
/// exclusive OS lock on it, refuses a directory of another kind, and records
/// the kind in a new directory. A second writer is refused with the holder's
/// PID and command; readers take no lock and are never blocked.
pub fn claim_dir(dir: &Path, kind: DirKind) -> Result<DirLock, FileError> {
    let created = !something_at(dir);
    std::fs::create_dir_all(dir).map_err(|e| ferr(dir, format!("creating the directory: {}", io_message(&e, dir))))?;
    let handle = lock_handle(dir).map_err(|e| ferr(dir, format!("cannot be locked: {}", io_message(&e, dir))))?;
    let mut claim = DirLock { handle, dir: dir.to_path_buf(), remove_if_unused: false };
    match claim.handle.try_lock() {
        Ok(()) => claim.remove_if_unused = created,
        Err(std::fs::TryLockError::WouldBlock) => {
            return Err(ferr(
                dir,
                format!("is in use by {}; wait for it or stop it, or give another --out", lock_holder(dir)),
            ));
        }
        Err(std::fs::TryLockError::Error(e)) => {
            return Err(ferr(dir, format!("cannot be locked: {}", io_message(&e, dir))))
        }
    }
    match dir_kind(dir) {
        Some(k) if k != kind => {
            return Err(ferr(
                dir,
                format!("is {}; this command writes {}: give another --out", k.describe(), kind.describe()),
            ))
        }
        Some(_) => {}
        None if kind != DirKind::Dataset => write_atomic(&dir.join(KIND_FILE), format!("{}\n", kind.tag()).as_bytes())?,
        None => {}
    }
    Ok(claim)
}
