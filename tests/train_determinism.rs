//! Two fresh trainings of one config, each in its own process, give
//! bit-identical losses and checkpoint bytes (every kernel family).
//!
//! Each run is the CLI (`geoaware train`) started anew, so nothing is shared
//! between the two: not the device, not the pipeline cache, not the crop
//! cache, not the prefetch thread's timing.

mod common;
use common::*;
use std::path::{Path, PathBuf};
use std::process::Command;

use geoaware::data::fixture::{self, FixtureSpec};
use geoaware::train;

fn train_once(data: &Path, out: &Path, kernels: &str) -> Vec<u8> {
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/tiny.toml");
    let status = Command::new(env!("CARGO_BIN_EXE_geoaware"))
        .args(["--kernels", kernels, "train", "--config"])
        .arg(&config)
        .arg("--out")
        .arg(out)
        .args(["--set", &format!("data.root={}", toml_str(&data.display().to_string()))])
        // Long enough to cross the preview, checkpoint and log points, with
        // dropout, both swaps and the prefetch thread running ahead.
        .args(["--set", "train.steps=40", "--set", "train.log_every=1", "--set", "train.checkpoint_every=20"])
        .args(["--set", "train.preview_every=10"])
        .env_remove("GEOAWARE_KERNELS")
        .status()
        .expect("running geoaware train");
    assert!(status.success(), "geoaware train ({kernels}) failed");
    std::fs::read(out.join(train::CHECKPOINT_FILE)).expect("reading the checkpoint")
}

fn toml_str(s: &str) -> String {
    format!("\"{}\"", s.replace('\\', "\\\\").replace('"', "\\\""))
}

/// (step, loss bits) of every logged step.
fn loss_bits(run: &Path) -> Vec<(u64, u64)> {
    train::read_log(&run.join(train::LOG_FILE)).unwrap().into_iter().map(|(s, l)| (s, l.to_bits())).collect()
}

#[test]
fn two_fresh_trainings_are_bit_identical() {
    let Some(_) = gpu() else { return };
    let dir: PathBuf = std::env::temp_dir().join(format!("geoaware-determinism-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let spec = FixtureSpec { frames: 6, width: 96, height: 96, ..FixtureSpec::default() };
    fixture::write(&dir.join("data"), &spec).unwrap();
    for (family, _) in gpus() {
        let a = train_once(&dir.join("data"), &dir.join(format!("{family}_a")), family);
        let b = train_once(&dir.join("data"), &dir.join(format!("{family}_b")), family);
        let (la, lb) = (loss_bits(&dir.join(format!("{family}_a"))), loss_bits(&dir.join(format!("{family}_b"))));
        assert_eq!(la.len(), 40, "{family}: one loss per step");
        if let Some(i) = la.iter().zip(&lb).position(|(x, y)| x != y) {
            panic!("{family}: the losses of two fresh runs part at step {} ({:?} vs {:?})", la[i].0, la[i], lb[i]);
        }
        assert_eq!(a.len(), b.len(), "{family}: checkpoint sizes differ");
        if let Some(i) = a.iter().zip(&b).position(|(x, y)| x != y) {
            panic!("{family}: the checkpoints of two fresh runs differ from byte {i} on");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
