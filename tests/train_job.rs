//! The training job (src/train): its outputs, exact resume, the NaN stop,
//! config and input errors, and `eval-nvs` on a small fixture dataset.

mod common;
use common::*;
use std::path::{Path, PathBuf};

use geoaware::data::fixture::{self, FixtureSpec};
use geoaware::run::JobError;
use geoaware::train::{self, TrainOptions};

fn fixture_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("geoaware-train-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let spec = FixtureSpec { frames: 6, width: 96, height: 96, ..FixtureSpec::default() };
    fixture::write(&dir.join("data"), &spec).unwrap();
    dir
}

fn tiny_config() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/tiny.toml")
}

fn opts(dir: &Path, run: &str, extra: &[&str]) -> TrainOptions {
    let mut overrides = vec![format!("data.root={}", dir.join("data").display())];
    overrides.extend(extra.iter().map(|s| s.to_string()));
    TrainOptions { config: Some(tiny_config()), overrides, out: dir.join(run), resume: false, quiet: true }
}

fn log_losses(run: &Path) -> Vec<(u64, f64)> {
    geoaware::run::log::read_log(&run.join(geoaware::run::LOG_FILE)).unwrap()
}

#[test]
fn writes_every_output_and_learns() {
    let Some(gpu) = gpu() else { return };
    let dir = fixture_dir("outputs");
    let o = opts(&dir, "run", &["train.steps=60", "train.log_every=5", "train.checkpoint_every=30"]);
    let s = train::train(gpu, &o).unwrap();
    assert_eq!((s.first_step, s.last_step), (1, 60));
    let run = dir.join("run");
    for f in ["config.toml", "log.jsonl", "loss.png", "checkpoint.safetensors", "previews/step_0000060.png"] {
        assert!(run.join(f).is_file(), "missing {f}");
    }
    // The saved config is the resolved one (overrides included) and loads back.
    let saved: geoaware::run::TrainConfig = geoaware::config::load(Some(&run.join("config.toml")), &[]).unwrap();
    assert_eq!(saved.train.steps, 60);
    assert!(saved.data.root.ends_with("data"));
    let log = log_losses(&run);
    assert_eq!(log.iter().map(|x| x.0).collect::<Vec<_>>(), (1..=12).map(|k| 5 * k).collect::<Vec<_>>());
    let first: f64 = log[..3].iter().map(|x| x.1).sum::<f64>() / 3.0;
    let last: f64 = log[log.len() - 3..].iter().map(|x| x.1).sum::<f64>() / 3.0;
    assert!(last < 0.85 * first, "the loss did not fall: {first} -> {last}");
    // Each log line has the documented keys.
    let line = std::fs::read_to_string(run.join("log.jsonl")).unwrap();
    let v: serde_json::Value = serde_json::from_str(line.lines().next().unwrap()).unwrap();
    for k in ["step", "loss", "pixel", "perceptual", "steps_per_s", "elapsed_s"] {
        assert!(v.get(k).is_some(), "log line lacks '{k}': {v}");
    }
    // With an appearance space (tiny: A = 8) the log says how much of it is used.
    for k in ["appearance_active", "appearance_alive"] {
        let a = v[k].as_f64().unwrap_or_else(|| panic!("log line lacks '{k}': {v}"));
        assert!((0.0..=1.0).contains(&a), "{k} = {a}");
    }
    // And the scale of the bottleneck's two parts.
    for k in ["bottleneck_decoder_rms", "bottleneck_appearance_rms"] {
        let a = v[k].as_f64().unwrap_or_else(|| panic!("log line lacks '{k}': {v}"));
        assert!(a.is_finite() && a >= 0.0, "{k} = {a}");
    }
    // The checkpoint holds PyTorch names and Adam's moments.
    let st = geoaware::nn::checkpoint::safetensors::read(&run.join("checkpoint.safetensors")).unwrap();
    assert_eq!(st.tensors["encoder.1.conv1.weight"].0, vec![4, 3, 3, 3]);
    assert_eq!(st.tensors["geometry.weight"].0, vec![48, 32 * 4 * 4]);
    assert!(st.tensors.contains_key("encoder.1.bn1.running_var"));
    assert!(st.tensors.contains_key("optimizer.exp_avg.output.weight"));
    assert_eq!(st.metadata["step"], "60");

    // eval-nvs on the held-out subject.
    let r = geoaware::eval::eval_nvs(gpu, &run, None, 2, geoaware::eval::EvalSplit::Test, false, false, true).unwrap();
    assert_eq!(r.test_subjects, vec!["S9".to_string()]);
    assert_eq!(r.images, 3 * 4 * 3, "3 frames x 12 ordered camera pairs");
    assert_eq!(r.step, 60);
    for v in [r.psnr, r.ssim, r.baseline_input_psnr, r.baseline_mean_psnr, r.baseline_mean_ssim] {
        assert!(v.is_finite(), "{r:?}");
    }
    assert!(r.psnr > 5.0 && r.psnr < 60.0, "{r:?}");
    // The rotation control: the 8 ordered pairs of neighbouring cameras (90 degrees) per frame.
    let c = r.rotation_control.as_ref().expect("the fixture's rig has 90-degree pairs");
    assert_eq!(c.pairs, 3 * 8);
    assert!([c.psnr_rij, c.psnr_transposed, c.psnr_identity].iter().all(|v| v.is_finite() && *v > 0.0), "{c:?}");
    // The two other rotations were really decoded: 90-degree R_ij differs from R_ij^T and from I.
    assert!(c.psnr_transposed != c.psnr_rij && c.psnr_identity != c.psnr_rij, "{c:?}");
    // The training split, the person region and the background control.
    let t = geoaware::eval::eval_nvs(gpu, &run, None, 2, geoaware::eval::EvalSplit::Train, false, false, true).unwrap();
    assert_eq!(t.split, "train");
    assert!(t.test_subjects.iter().all(|s| s != "S9"), "{:?}", t.test_subjects);
    for x in [&r, &t] {
        assert!(x.person_fraction > 0.0 && x.person_fraction < 1.0, "{x:?}");
        for v in [x.person_psnr, x.baseline_background_psnr, x.baseline_background_person_psnr] {
            assert!(v.is_finite() && v > 0.0, "{x:?}");
        }
        // Outside the person region the background is the target, so the
        // background's PSNR over the whole crop beats its PSNR over the person.
        assert!(x.baseline_background_psnr > x.baseline_background_person_psnr, "{x:?}");
        for v in [x.silhouette_iou, x.baseline_mean_silhouette_iou] {
            assert!(v.is_some_and(|v| (0.0..=1.0).contains(&v)), "{x:?}");
        }
        assert_ne!(x.silhouette_iou, x.baseline_mean_silhouette_iou, "the model's own silhouette");
        assert!(x.silhouette_iou < Some(1.0), "a 40-step model does not draw every target's silhouette: {x:?}");
        assert!(x.table().contains("silhouette IoU"), "{}", x.table());
    }
    // The appearance control needs two subjects: none with S9 alone; on a
    // capture with two held-out subjects each pair is decoded with its own
    // appearance (the report's figure) and with the other subject's.
    assert!(r.appearance_control.is_none(), "{:?}", r.appearance_control);
    let two = dir.join("two_test_subjects");
    let subjects = [("S1", "train"), ("S9", "test"), ("S11", "test")].map(|(a, b)| (a.to_string(), b.to_string()));
    let spec = FixtureSpec { frames: 6, width: 96, height: 96, subjects: subjects.to_vec(), ..FixtureSpec::default() };
    fixture::write(&two, &spec).unwrap();
    let e = geoaware::eval::eval_nvs(gpu, &run, Some(&two), 2, geoaware::eval::EvalSplit::Test, false, false, true)
        .unwrap();
    let c = e.appearance_control.as_ref().expect("two held-out subjects");
    assert_eq!(c.pairs, e.images, "every pair's partner is of the other subject: {c:?}");
    assert!((c.person_psnr_own - e.person_psnr).abs() < 1e-6, "{c:?} vs {}", e.person_psnr);
    assert!(c.person_psnr_other.is_finite() && c.person_change >= 0.0, "{c:?}");
    // Untrained, about half the appearance units are on: the other subject's
    // appearance changes the person.
    let u =
        geoaware::eval::eval_nvs(gpu, &run, Some(&two), 2, geoaware::eval::EvalSplit::Test, false, true, true).unwrap();
    let c = u.appearance_control.as_ref().expect("two held-out subjects");
    assert!(c.person_change > 0.0 && c.person_psnr_own != c.person_psnr_other, "{c:?}");
    // Each crop into its own view: one pair per crop, identity rotations.
    let s = geoaware::eval::eval_nvs(gpu, &run, None, 2, geoaware::eval::EvalSplit::Test, true, false, true).unwrap();
    assert!(s.same_view && s.images == 3 * 4, "3 frames x 4 cameras: {}", s.images);
    assert!(s.rotation_control.is_none() && s.by_angle.len() == 1 && s.by_angle[0].lo_deg == 0.0, "{s:?}");
    // The one bin holds every pair: its controls are the report's.
    let b = &s.by_angle[0];
    let close = |a: Option<f64>, want: f64| a.is_some_and(|a| (a - want).abs() < 1e-9);
    assert!(close(b.baseline_mean_psnr, s.baseline_mean_psnr), "{b:?} vs {}", s.baseline_mean_psnr);
    assert!(close(b.person_psnr, s.person_psnr), "{b:?} vs {}", s.person_psnr);
    assert!(close(b.baseline_mean_person_psnr, s.baseline_mean_person_psnr), "{b:?}");
    let json = dir.join("eval.json");
    geoaware::eval::write_json(&r, &json).unwrap();
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    for k in ["psnr", "ssim", "baseline_input_psnr", "baseline_mean_psnr"] {
        assert!(v.get(k).and_then(|x| x.as_f64()).is_some(), "eval json lacks '{k}'");
    }
    // A second run into the same directory is refused (nothing is overwritten).
    let e = train::train(gpu, &o).unwrap_err().to_string();
    assert!(e.contains("already holds a run") && e.contains("--resume"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn resume_reaches_the_losses_of_an_uninterrupted_run() {
    let Some(gpu) = gpu() else { return };
    let dir = fixture_dir("resume");
    let common = ["train.log_every=2", "train.checkpoint_every=6", "train.preview_every=0"];
    let mut full = opts(&dir, "full", &common);
    full.overrides.push("train.steps=12".into());
    train::train(gpu, &full).unwrap();
    let mut part = opts(&dir, "part", &common);
    part.overrides.push("train.steps=6".into());
    train::train(gpu, &part).unwrap();
    // Resume with a larger step budget: the run's own config plus the override.
    let resume = TrainOptions {
        config: None,
        overrides: vec!["train.steps=12".into()],
        out: dir.join("part"),
        resume: true,
        quiet: true,
    };
    let s = train::train(gpu, &resume).unwrap();
    assert_eq!((s.first_step, s.last_step), (7, 12));
    let a = log_losses(&dir.join("full"));
    let b = log_losses(&dir.join("part"));
    assert_eq!(a.len(), 6);
    assert_eq!(a, b, "a resumed run must repeat the uninterrupted losses exactly");
    // Resuming a finished run, or with --config, is a clear error.
    let e = train::train(gpu, &resume).unwrap_err().to_string();
    assert!(e.contains("nothing to do") && e.contains("train.steps"), "{e}");
    let mut with_cfg = resume.clone();
    with_cfg.config = Some(tiny_config());
    let e = train::train(gpu, &with_cfg).unwrap_err().to_string();
    assert!(e.contains("drop --config"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn resume_with_another_architecture_is_refused() {
    let Some(gpu) = gpu() else { return };
    let dir = fixture_dir("arch");
    train::train(gpu, &opts(&dir, "run", &["train.steps=2", "train.log_every=1"])).unwrap();
    let before = std::fs::read(dir.join("run/checkpoint.safetensors")).unwrap();
    let resume = TrainOptions {
        config: None,
        overrides: vec!["train.steps=4".into(), "model.points=9".into()],
        out: dir.join("run"),
        resume: true,
        quiet: true,
    };
    let e = train::train(gpu, &resume).unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, JobError::Checkpoint(_)), "{msg}");
    assert!(msg.contains("architecture") && msg.contains("geometry.weight"), "{msg}");
    assert_eq!(std::fs::read(dir.join("run/checkpoint.safetensors")).unwrap(), before, "checkpoint changed");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn checkpoints_carry_their_layout_and_an_old_layout_names_the_way_out() {
    use geoaware::nn::checkpoint::safetensors;
    let Some(gpu) = gpu() else { return };
    let dir = fixture_dir("layout");
    train::train(gpu, &opts(&dir, "run", &["train.steps=2", "train.log_every=1"])).unwrap();
    let ckpt = dir.join("run/checkpoint.safetensors");
    let meta = safetensors::read_header(&ckpt).unwrap();
    assert_eq!(meta.get("layout_version").map(String::as_str), Some("2"), "{meta:?}");
    let resume = |steps: &str| TrainOptions {
        config: None,
        overrides: vec![format!("train.steps={steps}")],
        out: dir.join("run"),
        resume: true,
        quiet: true,
    };
    // The same file rewritten with a layout-1 tensor and no layout key (as
    // checkpoints of that layout were written): refused, naming the layout.
    let st = safetensors::read(&ckpt).unwrap();
    let write = |extra: Option<(&str, &str)>, drop_layout: bool| {
        let mut meta = st.metadata.clone();
        if drop_layout {
            meta.remove("layout_version");
        }
        if let Some((k, v)) = extra {
            meta.insert(k.into(), v.into());
        }
        let mut tensors: Vec<(&str, &[usize], &[f32])> =
            st.tensors.iter().map(|(n, (sh, v))| (n.as_str(), sh.as_slice(), v.as_slice())).collect();
        let bn = vec![1.0f32; 4];
        tensors.push(("decoder.fusion.bn.weight", &[4], &bn));
        safetensors::write(&ckpt, &tensors, &meta).unwrap();
    };
    write(None, true);
    let msg = train::train(gpu, &resume("4")).unwrap_err().to_string();
    assert!(msg.contains("layout version 1") && msg.contains("train the run again"), "{msg}");
    // A layout newer than this build: update geoaware.
    write(Some(("layout_version", "3")), true);
    let msg = train::train(gpu, &resume("4")).unwrap_err().to_string();
    assert!(msg.contains("layout version 3") && msg.contains("update geoaware"), "{msg}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_non_finite_loss_stops_training_and_keeps_the_last_checkpoint() {
    let Some(gpu) = gpu() else { return };
    let dir = fixture_dir("nan");
    // Adam moves every weight by about lr per step: at 3e38 the next forward overflows f32.
    let o = opts(&dir, "run", &["train.steps=10", "train.log_every=1", "train.checkpoint_every=1", "train.lr=3e38"]);
    let e = train::train(gpu, &o).unwrap_err();
    let msg = e.to_string();
    let JobError::NonFinite { step, .. } = e else { panic!("expected NonFinite, got {msg}") };
    assert!(step >= 2, "{msg}");
    assert!(msg.contains("training stopped") && msg.contains("train.lr"), "{msg}");
    assert!(msg.contains(&format!("step {}", step - 1)), "{msg}");
    let st = geoaware::nn::checkpoint::safetensors::read(&dir.join("run/checkpoint.safetensors")).unwrap();
    assert_eq!(st.metadata["step"], (step - 1).to_string());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_configs_and_inputs_give_clear_errors() {
    let dir = fixture_dir("errors");
    let cases: &[(&[&str], &[&str])] = &[
        (&["model.colour=3"], &["unknown field", "colour"]),
        (&["train.steps=\"many\""], &["train.steps", "invalid type"]),
        (&["batch.size=6"], &["batch.size", "multiple of 4"]),
        (&["model.appearance=64"], &["model.appearance"]),
        (&["loss.pixel=\"l3\""], &["unknown variant", "l3"]),
        (&["loss.perceptual_net=\"vgg16\""], &["unknown variant", "vgg16", "mobilenet_v2"]),
        (&["loss.mobilenet_taps=[]"], &["loss.mobilenet_taps", "at least one"]),
        (&["loss.mobilenet_taps=[3, 3]"], &["loss.mobilenet_taps", "distinct"]),
        (&["loss.mobilenet_taps=[1, 19]"], &["loss.mobilenet_taps", "0..=18"]),
        (&["train.lr_scale.appearance=-1"], &["train.lr_scale.appearance", ">= 0"]),
        (&["train.lr_scale.appearance=\"low\""], &["train.lr_scale", "invalid type"]),
    ];
    for (set, want) in cases {
        let e = train::resolve_config(&opts(&dir, "run", set)).unwrap_err().to_string();
        for w in *want {
            assert!(e.contains(w), "{set:?}: '{e}' lacks '{w}'");
        }
    }
    let Some(gpu) = gpu() else { return };
    let missing = dir.join("nowhere");
    let mut o = opts(&dir, "run", &[]);
    o.overrides[0] = format!("data.root={}", missing.display());
    let e = train::train(gpu, &o).unwrap_err().to_string();
    assert!(e.contains("data.root") && e.contains("nowhere") && e.contains("geoaware studio"), "{e}");
    // A missing weights file: the message names the key and each network's fix. The old
    // key `resnet_weights` still means a ResNet-18 file.
    let e = train::train(gpu, &opts(&dir, "run", &["loss.perceptual_weights=no/such.safetensors"])).unwrap_err();
    let e = e.to_string();
    assert!(e.contains("loss.perceptual_weights") && e.contains("fetch_mobilenet.py"), "{e}");
    let e = train::train(gpu, &opts(&dir, "run", &["loss.resnet_weights=no/such.safetensors"])).unwrap_err();
    let e = e.to_string();
    assert!(e.contains("loss.perceptual_weights") && e.contains("convert_torchvision"), "{e}");
    let e = geoaware::eval::eval_nvs(
        gpu,
        &dir.join("not-a-run"),
        None,
        1,
        geoaware::eval::EvalSplit::Test,
        false,
        false,
        true,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("config.toml") && e.contains("geoaware train"), "{e}");
    // A learning-rate scale for a prefix no parameter has: named before anything trains.
    let e = train::train(gpu, &opts(&dir, "lr", &["train.lr_scale.apperance=0.1"])).unwrap_err().to_string();
    assert!(e.contains("train.lr_scale") && e.contains("apperance") && e.contains("appearance"), "{e}");
    assert!(!dir.join("lr").join("checkpoint.safetensors").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn checkpoints_made_before_a_new_model_key_still_match() {
    // The architecture string of the default network is the one checkpoints
    // were written with before `appearance_relu` and `bottleneck_norm` existed.
    let mut c = geoaware::run::TrainConfig::default();
    let a = c.architecture();
    assert!(a.starts_with("nvs {\"size\":64,") && !a.contains("appearance_relu"), "{a}");
    assert!(!a.contains("bottleneck_norm"), "{a}");
    assert!(
        a.ends_with("\"dropout\":0.3,\"upsampling\":\"bilinear\",\"background\":\"fused\",\"no_3d_latent\":false}"),
        "{a}"
    );
    c.model.appearance_relu = false;
    assert!(c.architecture().contains("\"appearance_relu\":false"), "another network: {}", c.architecture());
    c.model.bottleneck_norm = true;
    assert!(c.architecture().contains("\"bottleneck_norm\":true"), "another network: {}", c.architecture());
}

#[test]
fn triplet_triples_follow_the_swap_switches() {
    let mut rng = geoaware::rng::Rng::new(3);
    let t = train::triplet_triples(8, geoaware::run::config::ViewSwap::Always, true, &mut rng);
    for (k, &(i, j, a)) in t.iter().enumerate() {
        assert_eq!(i, k);
        assert_eq!(j, i ^ 1, "always: the other camera of the pair");
        assert_eq!(a / 4, i / 4, "appearance from the same group");
        assert_ne!((a % 4) / 2, (i % 4) / 2, "appearance from the other time step");
    }
    let t = train::triplet_triples(400, geoaware::run::config::ViewSwap::Random, false, &mut rng);
    let own = t.iter().filter(|x| x.1 == x.0).count();
    assert!(t.iter().all(|&(i, j, a)| a == i && j / 2 == i / 2));
    assert!((150..250).contains(&own), "random: about half reconstruct their own view ({own} of 400)");
    let t = train::triplet_triples(8, geoaware::run::config::ViewSwap::Never, true, &mut rng);
    assert!(t.iter().all(|&(i, j, a)| j == i && (a % 4) / 2 != (i % 4) / 2), "never: each its own view");
}

#[test]
fn appearance_activity_counts_entries_and_units() {
    use geoaware::train::AppearanceActivity;
    // 3 samples x 4 units: unit 0 always on, unit 2 once, units 1 and 3 never.
    let a = [1.0, 0.0, 0.0, 0.0, 0.5, 0.0, 0.2, 0.0, 2.0, -0.0, 0.0, 0.0];
    let act = AppearanceActivity::of(&a, 4);
    assert!((act.active - 4.0 / 12.0).abs() < 1e-12, "{act:?}");
    assert!((act.alive - 0.5).abs() < 1e-12, "{act:?}");
    let dead = AppearanceActivity::of(&[0.0; 8], 4);
    assert_eq!((dead.active, dead.alive), (0.0, 0.0));
}

#[test]
fn bottleneck_scale_separates_decoder_and_appearance_channels() {
    use geoaware::train::BottleneckScale;
    // 2 samples x 3 channels x 2 x 2: channels 0, 1 decoder features, channel 2 appearance.
    let mut z = vec![0f32; 2 * 3 * 4];
    for b in 0..2 {
        for p in 0..4 {
            z[(b * 3) * 4 + p] = 3.0;
            z[(b * 3 + 1) * 4 + p] = -3.0;
            z[(b * 3 + 2) * 4 + p] = if b == 0 { 0.5 } else { -0.5 };
        }
    }
    let s = BottleneckScale::of(&z, &[2, 3, 2, 2], 2);
    assert!((s.decoder_rms - 3.0).abs() < 1e-12, "{s:?}");
    assert!((s.appearance_rms.unwrap() - 0.5).abs() < 1e-12, "{s:?}");
    let none = BottleneckScale::of(&z, &[2, 3, 2, 2], 3);
    assert_eq!(none.appearance_rms, None);
}

#[test]
fn appearance_jitter_follows_the_appearance_source() {
    use geoaware::data::crop::{MEAN, STD};
    let (n, size) = (8, 2);
    let plane = size * size;
    // Batch images with known RGB values in [0.2, 0.6], normalised.
    let mut rng = geoaware::rng::Rng::new(11);
    let rgb: Vec<f32> = (0..n * 3 * plane).map(|_| rng.range(0.2, 0.6) as f32).collect();
    let norm = |v: &[f32]| -> Vec<f32> {
        v.iter().enumerate().map(|(i, &x)| (x - MEAN[(i / plane) % 3]) / STD[(i / plane) % 3]).collect()
    };
    let batch = geoaware::data::loader::Batch {
        n,
        size,
        images: norm(&rgb),
        backgrounds: norm(&rgb.iter().map(|x| 1.0 - x).collect::<Vec<_>>()),
        rotations: (0..n).flat_map(|_| [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]).collect(),
        poses: vec![0.0; n * 51],
        items: vec![],
    };
    let triples = train::triplet_triples(n, geoaware::run::config::ViewSwap::Always, true, &mut rng);
    let gains = train::jitter_gains(n, 0.5, &mut geoaware::rng::Rng::new(3));
    assert_eq!(gains, train::jitter_gains(n, 0.5, &mut geoaware::rng::Rng::new(3)), "seeded");
    assert!(gains.iter().flatten().all(|&g| ((-0.5f32).exp()..=0.5f32.exp()).contains(&g)), "{gains:?}");
    let mut h = geoaware::run::batch::host_batch(&batch, &triples);
    let plain = h.clone();
    train::apply_jitter(&mut h, &triples, &gains, size);
    let back = |v: f32, c: usize| v * STD[c] + MEAN[c];
    let n3 = 3 * plane;
    for (k, &(i, _, a)) in triples.iter().enumerate() {
        let (own, src) = (gains[i / 2], gains[triples[a].0 / 2]);
        assert_ne!(i / 2, triples[a].0 / 2, "the appearance comes from the other time step");
        for e in 0..n3 {
            let c = e / plane;
            let want = |x: &[f32], g: [f32; 3]| (back(x[k * n3 + e], c) * g[c]).clamp(0.0, 1.0);
            assert!((back(h.images[k * n3 + e], c) - want(&plain.images, own)).abs() < 1e-5);
            assert!((back(h.targets[k * n3 + e], c) - want(&plain.targets, src)).abs() < 1e-5);
        }
    }
    assert_eq!(h.backgrounds, plain.backgrounds, "the background carries no gains: it would hand over the target's");
    assert_eq!(h.perm, plain.perm);
    assert_eq!(h.rotations, plain.rotations);
    // Out of range: refused naming the key.
    let dir = fixture_dir("jitter");
    let e = train::resolve_config(&opts(&dir, "run", &["batch.appearance_jitter=2"])).unwrap_err().to_string();
    assert!(e.contains("batch.appearance_jitter"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
