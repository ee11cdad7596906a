//! The perceptual term end to end in `geoaware train`: "auto" weights found
//! in `$GEOAWARE_WEIGHTS_DIR` (stored as an absolute path, so a resumed run
//! uses the same term) or not found (the run trains without the term and its
//! config says ""), and the MobileNetV2 head of tests/data in a real job.
//! Only the test that sets `GEOAWARE_WEIGHTS_DIR` reads it; old configs'
//! `resnet_weights` key keeps its meaning.

mod common;
use common::*;
use std::path::{Path, PathBuf};

use geoaware::config;
use geoaware::data::fixture::{self, FixtureSpec};
use geoaware::run::TrainConfig;
use geoaware::train::{self, TrainOptions};

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("geoaware-perc-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn opts(data: &Path, out: &Path, extra: &[&str]) -> TrainOptions {
    let mut overrides = vec![
        format!("data.root={}", data.display()),
        "train.steps=6".to_string(),
        "train.log_every=3".into(),
        "train.checkpoint_every=3".into(),
        "train.preview_every=100".into(),
    ];
    overrides.extend(extra.iter().map(|s| s.to_string()));
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/tiny.toml");
    TrainOptions { config: Some(config), overrides, out: out.into(), resume: false, quiet: true }
}

fn saved(out: &Path) -> TrainConfig {
    config::load(Some(&out.join(geoaware::run::CONFIG_FILE)), &[]).unwrap()
}

#[test]
fn auto_weights_resolve_train_and_resume() {
    let Some(gpu) = gpu() else { return };
    let base = dir("auto");
    let data = base.join("data");
    let spec = FixtureSpec { frames: 6, width: 96, height: 96, ..FixtureSpec::default() };
    fixture::write(&data, &spec).unwrap();
    let head = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/mobilenet_v2_head.safetensors");

    // "auto" with an empty weights folder: no term, said once, saved as "".
    let empty = base.join("no_weights");
    std::fs::create_dir_all(&empty).unwrap();
    std::env::set_var("GEOAWARE_WEIGHTS_DIR", &empty);
    let out = base.join("run_without");
    train::train(gpu, &opts(&data, &out, &["loss.perceptual_weights=\"auto\""])).unwrap();
    assert_eq!(saved(&out).loss.perceptual_weights, "");
    let log = std::fs::read_to_string(out.join(geoaware::run::LOG_FILE)).unwrap();
    assert!(log.contains("\"perceptual\":0.0"), "{log}");

    // "auto" with the head in the folder under the default file name: the
    // term is on, the absolute path is saved, and --resume uses it.
    let full = base.join("weights");
    std::fs::create_dir_all(&full).unwrap();
    std::fs::copy(&head, full.join("mobilenet_v2.safetensors")).unwrap();
    std::env::set_var("GEOAWARE_WEIGHTS_DIR", &full);
    let out = base.join("run_with");
    train::train(gpu, &opts(&data, &out, &["loss.perceptual_weights=\"auto\""])).unwrap();
    let cfg = saved(&out);
    let want = std::path::absolute(full.join("mobilenet_v2.safetensors")).unwrap();
    assert_eq!(cfg.loss.perceptual_weights, want.display().to_string());
    let losses: Vec<serde_json::Value> = std::fs::read_to_string(out.join(geoaware::run::LOG_FILE))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let p: Vec<f64> = losses.iter().map(|v| v["perceptual"].as_f64().unwrap()).collect();
    assert!(p.iter().all(|&x| x > 0.0 && x.is_finite()), "{p:?}");
    let mut o = opts(&data, &out, &["train.steps=9"]);
    o.config = None;
    o.resume = true;
    o.overrides.retain(|s| !s.starts_with("data.root") && !s.starts_with("train.steps=6"));
    train::train(gpu, &o).unwrap();
    let n = std::fs::read_to_string(out.join(geoaware::run::LOG_FILE)).unwrap().lines().count();
    assert_eq!(n, 3, "steps 3, 6, 9 logged");

    // The file moved away: resuming names the file and the fix.
    std::fs::remove_file(full.join("mobilenet_v2.safetensors")).unwrap();
    let mut o = opts(&data, &out, &["train.steps=12"]);
    o.config = None;
    o.resume = true;
    o.overrides.retain(|s| !s.starts_with("data.root") && !s.starts_with("train.steps=6"));
    let e = train::train(gpu, &o).unwrap_err().to_string();
    assert!(e.contains("loss.perceptual_weights") && e.contains("fetch_mobilenet.py"), "{e}");

    // A tap beyond the file's blocks (the head has features.0-6).
    let out = base.join("run_deep_tap");
    let w = format!("loss.perceptual_weights={}", head.display());
    let e = train::train(gpu, &opts(&data, &out, &[&w, "loss.mobilenet_taps=[1, 7]"])).unwrap_err().to_string();
    assert!(e.contains("features.7.conv.0.weight"), "{e}");
    std::env::remove_var("GEOAWARE_WEIGHTS_DIR");
    let _ = std::fs::remove_dir_all(&base);
}

/// Configs written before the MobileNet (`loss.resnet_weights`) still load,
/// with their old meaning: "" no term, a file a ResNet-18.
#[test]
fn old_resnet_weights_key_keeps_its_meaning() {
    use geoaware::run::config::PerceptualNetKind;
    let d = dir("old_key");
    let base = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/tiny.toml")).unwrap();
    let old = base.replace("perceptual_weights = \"\"", "resnet_weights = \"\"");
    assert_ne!(old, base, "tiny.toml's perceptual_weights line changed: update this test");
    let f = d.join("old.toml");
    std::fs::write(&f, &old).unwrap();
    let c: TrainConfig = config::load(Some(&f), &[]).unwrap();
    assert_eq!(c.loss.perceptual_weights, "");
    assert!(c.loss.perceptual_file().is_none());
    std::fs::write(&f, old.replace("resnet_weights = \"\"", "resnet_weights = \"r18.safetensors\"")).unwrap();
    let c: TrainConfig = config::load(Some(&f), &[]).unwrap();
    assert_eq!(
        (c.loss.perceptual_net, c.loss.perceptual_weights.as_str()),
        (PerceptualNetKind::ResNet18, "r18.safetensors")
    );
    // Saved again, the config uses the new keys only.
    let text = toml::to_string(&c).unwrap();
    assert!(text.contains("perceptual_net = \"resnet18\"") && !text.contains("resnet_weights"), "{text}");
    let _ = std::fs::remove_dir_all(&d);
}
