//! Two fresh trainings of one config, each in its own process, give
//! bit-identical losses and checkpoint bytes (every kernel family, and
//! `auto` with the autotune: the first run measures the routes into a cache,
//! the others read them), and so does a third without the pipeline prewarm
//! (`train.prewarm = false`).
//!
//! Each run is the CLI (`geoaware train`) started anew, so nothing is shared
//! between the two: not the device, not the pipeline cache, not the crop
//! cache, not the prefetch thread's timing.

mod common;
use common::*;
use std::path::{Path, PathBuf};
use std::process::Command;

use geoaware::data::fixture::{self, FixtureSpec};

fn train_once(data: &Path, out: &Path, kernels: &str, prewarm: bool) -> Vec<u8> {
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
        .args(["--set", "train.preview_every=10", "--set", &format!("train.prewarm={prewarm}")])
        .env_remove("GEOAWARE_KERNELS")
        .env_remove("GEOAWARE_AUTOTUNE")
        // With `auto`, the first run measures the routes into this cache and
        // the later ones read them: they must run the same kernels.
        .env("GEOAWARE_AUTOTUNE_CACHE", data.with_file_name("autotune.json"))
        .status()
        .expect("running geoaware train");
    assert!(status.success(), "geoaware train ({kernels}) failed");
    std::fs::read(out.join(geoaware::run::CHECKPOINT_FILE)).expect("reading the checkpoint")
}

fn toml_str(s: &str) -> String {
    format!("\"{}\"", s.replace('\\', "\\\\").replace('"', "\\\""))
}

/// A safetensors file's JSON header and its tensor bytes.
fn split_safetensors(bytes: &[u8]) -> (String, &[u8]) {
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    (String::from_utf8(bytes[8..8 + n].to_vec()).unwrap(), &bytes[8 + n..])
}

/// (step, loss bits) of every logged step.
fn loss_bits(run: &Path) -> Vec<(u64, u64)> {
    geoaware::run::log::read_log(&run.join(geoaware::run::LOG_FILE))
        .unwrap()
        .into_iter()
        .map(|(s, l)| (s, l.to_bits()))
        .collect()
}

#[test]
fn two_fresh_trainings_are_bit_identical() {
    let Some(_) = gpu() else { return };
    let dir: PathBuf = std::env::temp_dir().join(format!("geoaware-determinism-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let spec = FixtureSpec { frames: 6, width: 96, height: 96, ..FixtureSpec::default() };
    fixture::write(&dir.join("data"), &spec).unwrap();
    let mut families: Vec<&str> = gpus().iter().map(|(f, _)| *f).collect();
    // `auto` with the autotune (on by default on the command line), where
    // there are two families to choose between.
    if families.contains(&"subgroup") {
        families.push("auto");
    }
    for family in families {
        let a = train_once(&dir.join("data"), &dir.join(format!("{family}_a")), family, true);
        let la = loss_bits(&dir.join(format!("{family}_a")));
        assert_eq!(la.len(), 40, "{family}: one loss per step");
        // b: the same config; c: the same without the pipeline prewarm, which
        // must not change a bit (its device shares nothing with the run).
        for (run, prewarm) in [("b", true), ("c", false)] {
            let b = train_once(&dir.join("data"), &dir.join(format!("{family}_{run}")), family, prewarm);
            let lb = loss_bits(&dir.join(format!("{family}_{run}")));
            let what = if prewarm { "two fresh runs" } else { "runs with and without the prewarm" };
            if let Some(i) = la.iter().zip(&lb).position(|(x, y)| x != y) {
                panic!("{family}: the losses of {what} part at step {} ({:?} vs {:?})", la[i].0, la[i], lb[i]);
            }
            // The checkpoint's header holds the run's config, prewarm key included.
            let (ha, da) = split_safetensors(&a);
            let (hb, db) = split_safetensors(&b);
            // (padded with spaces to 8 bytes, so "false" may change the padding)
            let hb = hb.replace("prewarm = false", "prewarm = true");
            assert!(ha.trim_end() == hb.trim_end(), "{family}: the checkpoint headers of {what} differ");
            assert_eq!(da.len(), db.len(), "{family}: checkpoint sizes of {what} differ");
            if let Some(i) = da.iter().zip(db).position(|(x, y)| x != y) {
                panic!("{family}: the checkpoints of {what} differ from tensor byte {i} on");
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
