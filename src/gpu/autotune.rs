//! Routes chosen by measurement on the open adapter ("autotune").
//!
//! An op with several kernels for a shape (a convolution's forward, input
//! and weight gradients, the dense products, the depthwise convolutions)
//! asks [`Autotune::choose`] which to plan. With autotune on (the command
//! line's default with `--kernels auto`) the first time a shape is planned
//! each candidate route is planned on scratch tensors of the same shapes,
//! run once (which compiles it), then timed `REPS` times, and the fastest
//! is kept; later plans of the shape, in this process or any later one,
//! read the choice from a cache file keyed by adapter, driver, limits and
//! geoaware version (`$XDG_CACHE_HOME/geoaware/autotune.json`, or
//! `GEOAWARE_AUTOTUNE_CACHE`). The first candidate is always the fixed
//! table's route (the ops' pure route functions), which is also what runs
//! with autotune off, when a measurement fails, or with `--kernels plain`
//! or `subgroup` (pinned routes: results reproducible to the bit). Every
//! route is tested against the same CPU references, so a choice changes
//! results only within those tests' tolerances.
//!
//! A cache file that cannot be read as JSON of this layout is ignored with
//! a warning (and replaced by the next measurement); it is written as a
//! temporary file then renamed, under a lock file, merged with what other
//! processes wrote meanwhile. A shape two processes measured at once keeps
//! the first stored choice in both, so processes sharing a cache run the
//! same routes.

use std::collections::BTreeMap;
use std::fmt::Debug;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use super::context::Gpu;
use super::kernel::Plan;
use super::Result;

/// Timed runs of each candidate after the one that compiles it.
const REPS: usize = 3;
/// The cache file's layout version.
const FORMAT: u32 = 1;

/// Whether routes are measured (`--autotune`, `GEOAWARE_AUTOTUNE`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum AutotuneChoice {
    /// The fixed table (the library's default).
    #[default]
    Off,
    /// Measure each new (op, shape) and keep the fastest route (the command
    /// line's default; only with `--kernels auto`).
    On,
    /// Use choices already in the cache, measure nothing (a second device
    /// that only compiles, such as the training's pipeline prewarm).
    CacheOnly,
}

impl AutotuneChoice {
    pub fn parse(s: &str) -> std::result::Result<Self, String> {
        match s.trim().to_ascii_lowercase().as_str() {
            "on" | "1" | "true" | "yes" => Ok(Self::On),
            "off" | "0" | "false" | "no" => Ok(Self::Off),
            other => Err(format!("unknown autotune setting '{other}': use on or off")),
        }
    }
}

/// One measured (op, shape): the route kept and every candidate's time.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct TuneEntry {
    pub route: String,
    /// Microseconds per run of each candidate that could be planned and run.
    pub micros: BTreeMap<String, f64>,
}

#[derive(Default, Serialize, Deserialize)]
struct CacheFile {
    format: u32,
    /// Device key -> "op shape" -> entry.
    devices: BTreeMap<String, BTreeMap<String, TuneEntry>>,
}

/// The open device's route choices (see the module docs).
pub struct Autotune {
    mode: AutotuneChoice,
    path: Option<PathBuf>,
    device: String,
    table: Mutex<BTreeMap<String, TuneEntry>>,
    /// Extra time added to one route's measurement (`GEOAWARE_AUTOTUNE_DELAY
    /// = ROUTE:MILLISECONDS`; tests show that a slowed route loses).
    delay: Option<(String, Duration)>,
    warnings: Mutex<Vec<String>>,
    measured: Mutex<usize>,
}

/// Where the cache lives when nothing says otherwise:
/// `GEOAWARE_AUTOTUNE_CACHE`, else `$XDG_CACHE_HOME/geoaware/autotune.json`,
/// else `$HOME/.cache/geoaware/autotune.json` (None: memory only).
pub fn default_cache_path() -> Option<PathBuf> {
    let var = |k: &str| std::env::var_os(k).filter(|v| !v.is_empty()).map(PathBuf::from);
    var("GEOAWARE_AUTOTUNE_CACHE")
        .or_else(|| var("XDG_CACHE_HOME").map(|d| d.join("geoaware/autotune.json")))
        .or_else(|| var("HOME").map(|d| d.join(".cache/geoaware/autotune.json")))
}

fn parse_delay(s: &str) -> Option<(String, Duration)> {
    let (route, ms) = s.rsplit_once(':')?;
    let ms: f64 = ms.trim().parse().ok().filter(|v: &f64| v.is_finite() && *v >= 0.0)?;
    Some((route.trim().to_string(), Duration::from_secs_f64(ms / 1000.0)))
}

impl Autotune {
    /// The fixed table, nothing measured or stored.
    pub fn off() -> Self {
        Self::new(AutotuneChoice::Off, None, String::new())
    }

    /// Choices for the device `device` (a key naming adapter, driver,
    /// limits and version), read from `path` unless `mode` is off.
    pub fn new(mode: AutotuneChoice, path: Option<PathBuf>, device: String) -> Self {
        let mut warnings = Vec::new();
        let mut table = BTreeMap::new();
        if mode != AutotuneChoice::Off {
            if let Some(p) = &path {
                match read_cache(p) {
                    Ok(mut f) => table = f.devices.remove(&device).unwrap_or_default(),
                    Err(Some(m)) => {
                        let w = format!(
                            "warning: ignoring the autotune cache {}: {m}; routes are measured again and the file replaced",
                            p.display()
                        );
                        eprintln!("{w}");
                        warnings.push(w);
                    }
                    Err(None) => {}
                }
            }
        }
        let delay = std::env::var("GEOAWARE_AUTOTUNE_DELAY").ok().and_then(|s| parse_delay(&s));
        Autotune {
            mode,
            path,
            device,
            table: Mutex::new(table),
            delay,
            warnings: Mutex::new(warnings),
            measured: Mutex::new(0),
        }
    }

    /// Adds `ms` milliseconds to every measurement of `route` (tests).
    pub fn with_delay(mut self, route: &str, ms: f64) -> Self {
        self.delay = Some((route.to_string(), Duration::from_secs_f64(ms / 1000.0)));
        self
    }

    pub fn mode(&self) -> AutotuneChoice {
        self.mode
    }

    /// The cache file, if any.
    pub fn path(&self) -> Option<&Path> {
        self.path.as_deref()
    }

    /// The key this device's choices are stored under.
    pub fn device_key(&self) -> &str {
        &self.device
    }

    /// Warnings so far (an unreadable cache, a failed measurement).
    pub fn warnings(&self) -> Vec<String> {
        self.warnings.lock().map(|w| w.clone()).unwrap_or_default()
    }

    /// How many (op, shape) were measured by this device.
    pub fn measured(&self) -> usize {
        self.measured.lock().map(|m| *m).unwrap_or(0)
    }

    /// The choices known for this device: "op shape" -> entry.
    pub fn entries(&self) -> BTreeMap<String, TuneEntry> {
        self.table.lock().map(|t| t.clone()).unwrap_or_default()
    }

    /// What `geoaware info` prints: the mode, the cache and every choice
    /// known for this device with each candidate's time.
    pub fn report(&self) -> String {
        let mut out = match self.mode {
            AutotuneChoice::Off => {
                "autotune: off (the fixed table; --autotune on with --kernels auto measures)\n".into()
            }
            AutotuneChoice::On => "autotune: on (new shapes are measured; --autotune off for the fixed table)\n".into(),
            AutotuneChoice::CacheOnly => "autotune: cached choices only\n".to_string(),
        };
        if self.mode == AutotuneChoice::Off {
            return out;
        }
        let path = self.path.as_ref().map_or("none (memory only)".into(), |p| p.display().to_string());
        let entries = self.entries();
        out += &format!("autotune cache: {path}, {} choices for this device\n", entries.len());
        for (key, e) in &entries {
            let times: Vec<String> = e.micros.iter().map(|(r, t)| format!("{r} {t:.0} us")).collect();
            out += &format!("  {key}: {} ({})\n", e.route, times.join(", "));
        }
        out
    }

    /// The route to plan for `op` on `shape` among `candidates` (the first
    /// is the fixed table's): the cached choice, else (autotune on) the
    /// fastest of those `plan_of` can plan and run, else the first.
    /// `plan_of(route)` plans the route on scratch tensors of the shape.
    pub fn choose<R: Copy + Debug + PartialEq>(
        &self,
        gpu: &Gpu,
        op: &str,
        shape: &str,
        candidates: &[R],
        mut plan_of: impl FnMut(R) -> Result<Plan>,
    ) -> R {
        let fixed = candidates[0];
        if self.mode == AutotuneChoice::Off || candidates.len() < 2 {
            return fixed;
        }
        let key = format!("{op} {shape}");
        let name = |r: &R| format!("{r:?}");
        let known = |e: Option<TuneEntry>| e.and_then(|e| candidates.iter().copied().find(|r| name(r) == e.route));
        if let Some(r) = known(self.lookup(&key)) {
            return r;
        }
        // Another process may have measured it since this device opened.
        if let Some(p) = &self.path {
            if let Ok(mut f) = read_cache(p) {
                if let Some(theirs) = f.devices.remove(&self.device) {
                    if let Ok(mut t) = self.table.lock() {
                        for (k, e) in theirs {
                            t.entry(k).or_insert(e);
                        }
                    }
                }
            }
            if let Some(r) = known(self.lookup(&key)) {
                return r;
            }
        }
        if self.mode != AutotuneChoice::On {
            return fixed;
        }
        let mut micros = BTreeMap::new();
        let mut best: Option<(f64, R)> = None;
        for &r in candidates {
            match plan_of(r).and_then(|p| self.time(gpu, &p, &name(&r))) {
                Ok(t) => {
                    micros.insert(name(&r), t * 1e6);
                    if best.is_none_or(|(bt, _)| t < bt) {
                        best = Some((t, r));
                    }
                }
                Err(e) => self.warn(format!("note: autotune could not run {op} {shape} on {r:?}: {e}")),
            }
        }
        let mut entry = TuneEntry { route: name(&best.map_or(fixed, |(_, r)| r)), micros };
        if let Ok(mut m) = self.measured.lock() {
            *m += 1;
        }
        // Stored unless another process stored the same (op, shape) first:
        // then its choice is kept here too, so that every process sharing
        // the cache runs the same route.
        if let Some(p) = &self.path {
            match self.store(p, &key, entry.clone()) {
                Ok(stored) => entry = stored,
                Err(e) => self.warn(format!("warning: could not write the autotune cache {}: {e}", p.display())),
            }
        }
        if let Ok(mut t) = self.table.lock() {
            t.insert(key, entry.clone());
        }
        known(Some(entry)).unwrap_or(fixed)
    }

    fn lookup(&self, key: &str) -> Option<TuneEntry> {
        self.table.lock().ok().and_then(|t| t.get(key).cloned())
    }

    /// Seconds per run of `plan`: the fastest of `REPS` runs after one that
    /// compiles it (plus the injected delay of `route`, if any).
    fn time(&self, gpu: &Gpu, plan: &Plan, route: &str) -> Result<f64> {
        gpu.run(plan)?;
        let mut best = f64::INFINITY;
        for _ in 0..REPS {
            let t0 = Instant::now();
            gpu.run(plan)?;
            if let Some((slow, d)) = &self.delay {
                if slow == route {
                    std::thread::sleep(*d);
                }
            }
            best = best.min(t0.elapsed().as_secs_f64());
        }
        Ok(best)
    }

    fn warn(&self, w: String) {
        eprintln!("{w}");
        if let Ok(mut v) = self.warnings.lock() {
            v.push(w);
        }
    }

    /// Adds `key` to the file under its lock and returns the entry the file
    /// holds for it: `entry`, or the one another process stored first.
    fn store(&self, path: &Path, key: &str, entry: TuneEntry) -> std::io::Result<TuneEntry> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir)?;
        }
        let _lock = FileLock::take(&path.with_extension("json.lock"))?;
        let mut file = read_cache(path).unwrap_or_default();
        file.format = FORMAT;
        let stored =
            file.devices.entry(self.device.clone()).or_default().entry(key.to_string()).or_insert(entry).clone();
        let text = serde_json::to_string_pretty(&file).map_err(std::io::Error::other)?;
        crate::files::write_atomic(path, text.as_bytes()).map_err(std::io::Error::other)?;
        Ok(stored)
    }
}

/// A lock file held while the cache is read, merged and written: created
/// exclusively, removed on drop. One older than `STALE` (a process that
/// died holding it) is taken over.
struct FileLock(PathBuf);

const STALE: Duration = Duration::from_secs(10);

impl FileLock {
    fn take(path: &Path) -> std::io::Result<FileLock> {
        let start = Instant::now();
        loop {
            match std::fs::OpenOptions::new().write(true).create_new(true).open(path) {
                Ok(_) => return Ok(FileLock(path.to_path_buf())),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    let age = std::fs::metadata(path).and_then(|m| m.modified()).ok().and_then(|t| t.elapsed().ok());
                    if age.is_some_and(|a| a > STALE) {
                        let _ = std::fs::remove_file(path);
                    } else if start.elapsed() > 2 * STALE {
                        return Err(std::io::Error::other(format!("{} is held by another process", path.display())));
                    }
                    std::thread::sleep(Duration::from_millis(5));
                }
                Err(e) => return Err(e),
            }
        }
    }
}

impl Drop for FileLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// The cache at `path`: Err(None) when there is none, Err(Some(why)) when
/// it cannot be used.
fn read_cache(path: &Path) -> std::result::Result<CacheFile, Option<String>> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Err(None),
        Err(e) => return Err(Some(e.to_string())),
    };
    let f: CacheFile = serde_json::from_str(&text).map_err(|e| Some(format!("not an autotune cache ({e})")))?;
    if f.format != FORMAT {
        return Err(Some(format!("format {} (this geoaware writes {FORMAT})", f.format)));
    }
    Ok(f)
}
