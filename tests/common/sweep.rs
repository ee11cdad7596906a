#![allow(dead_code)]
//! A tiny sweep whose stage one is a cell: a fixture dataset and a sweep
//! config training a tiny NVS run, one budget, the three pose rows; what the
//! tests of the sweep's routes (in-process, cells, workers, Slurm) share.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use geoaware::data::fixture::{self, FixtureSpec};

/// (scratch directory, sweep config file), made once per test process.
pub fn tiny_sweep() -> &'static (PathBuf, PathBuf) {
    static S: OnceLock<(PathBuf, PathBuf)> = OnceLock::new();
    S.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("geoaware-cells-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        // 20 frames at 50 fps: 4 frames at the pose stage's 10 fps, x 4 cameras.
        let spec = FixtureSpec { frames: 20, width: 96, height: 96, ..FixtureSpec::default() };
        let data = dir.join("data");
        fixture::write(&data, &spec).unwrap();
        let tiny = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/tiny.toml");
        let cfg = dir.join("sweep.toml");
        let text = format!(
            "nvs_config = {:?}\nnvs_set = [{:?}, \"train.steps=30\", \"train.preview_every=0\", \"train.checkpoint_every=10\"]\n\
             budgets = [\"S1\"]\npose_set = [\"train.steps=30\", \"mlp.hidden=64\", \"train.log_every=10\"]\n\n\
             [slurm]\ngres = \"\"\ncpus_per_task = 1\nmem = \"1G\"\ntime = \"0:20:00\"\n",
            tiny.display().to_string(),
            format!("data.root=\"{}\"", data.display())
        );
        std::fs::write(&cfg, text).unwrap();
        (dir, cfg)
    })
}

/// `geoaware ARGS` (the binary under test).
pub fn geoaware(args: &[&str]) -> Output {
    command().args(args).output().expect("geoaware runs")
}

/// The binary, its routes pinned to the fixed table (`GEOAWARE_AUTOTUNE=off`,
/// which the sweep's workers and jobs inherit): the in-process sweep the
/// tables are compared with plans on a library device, which does not
/// measure routes, and the tables must agree byte for byte.
pub fn command() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_geoaware"));
    c.env("GEOAWARE_AUTOTUNE", "off");
    c
}

/// `sweep.md` and `sweep.csv` of a sweep directory.
pub fn tables(dir: &Path) -> (String, String) {
    let r = |f: &str| std::fs::read_to_string(dir.join(f)).unwrap_or_else(|e| panic!("{}: {e}", dir.join(f).display()));
    (r("sweep.md"), r("sweep.csv"))
}
