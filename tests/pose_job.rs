//! Stage two as jobs (src/pose/train.rs): train-pose on a tiny NVS run's
//! frozen encoder and the supervised baseline, eval --pose, predict to JSON
//! and .npy, label budgets at a frame stride, and errors.

mod common;
use common::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use geoaware::data::fixture::{self, FixtureSpec};
use geoaware::pose::train::{self as pose, PoseOptions};
use geoaware::train::{self, TrainOptions};

/// A fixture dataset (2 train subjects, 1 test) and a tiny NVS run on it, once per process.
fn nvs_run() -> Option<&'static PathBuf> {
    static RUN: OnceLock<Option<PathBuf>> = OnceLock::new();
    RUN.get_or_init(|| {
        let gpu = gpu()?;
        let dir = std::env::temp_dir().join(format!("geoaware-pose-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let spec = FixtureSpec {
            subjects: vec![("S1".into(), "train".into()), ("S5".into(), "train".into()), ("S9".into(), "test".into())],
            frames: 10,
            width: 96,
            height: 96,
            ..FixtureSpec::default()
        };
        fixture::write(&dir.join("data"), &spec).unwrap();
        let o = TrainOptions {
            config: Some(Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/tiny.toml")),
            overrides: vec![
                format!("data.root={}", dir.join("data").display()),
                "train.steps=40".into(),
                "train.preview_every=0".into(),
            ],
            out: dir.join("nvs"),
            resume: false,
            quiet: true,
        };
        train::train(gpu, &o).unwrap();
        Some(dir.join("nvs"))
    })
    .as_ref()
}

fn opts(nvs: &Path, out: &str, labels: &str, extra: &[&str]) -> PoseOptions {
    let mut overrides = vec![
        format!("nvs_run=\"{}\"", nvs.display()),
        format!("labels=\"{labels}\""),
        "fps=50".into(),
        "mlp.hidden=64".into(),
        "train.steps=150".into(),
        "train.batch=16".into(),
        "train.log_every=50".into(),
    ];
    overrides.extend(extra.iter().map(|s| s.to_string()));
    PoseOptions { config: None, overrides, out: nvs.parent().unwrap().join(out), quiet: true }
}

#[test]
fn ours_trains_evaluates_and_predicts() {
    let Some(nvs) = nvs_run() else { return };
    let gpu = gpu().unwrap();
    let s = pose::train_pose(gpu, &opts(nvs, "pose_s1", "S1", &[])).unwrap();
    assert_eq!(s.labelled_frames, 10, "all 10 frames of S1 (fps 50 = the fixture's)");
    assert_eq!(s.labelled_images, 40, "x 4 cameras");
    let (first, last) = (s.log[0].1, s.log.last().unwrap().1);
    assert!(last < first, "the pose loss did not fall: {first} -> {last}");
    let run = nvs.parent().unwrap().join("pose_s1");
    for f in ["config.toml", "log.jsonl", "loss.png", "pose.safetensors"] {
        assert!(run.join(f).is_file(), "missing {f}");
    }
    let st = geoaware::nn::checkpoint::safetensors::read(&run.join("pose.safetensors")).unwrap();
    assert_eq!(st.tensors["fc1.weight"].0, vec![64, 48]);
    assert_eq!(st.tensors["out.weight"].0, vec![51, 64]);
    assert!(st.tensors.contains_key("bn2.running_var"));
    assert!(st.metadata.contains_key("encoder_bn"), "the default re-estimates the encoder's statistics (labelled)");
    let mean: Vec<f64> = serde_json::from_str(&st.metadata["target_mean"]).unwrap();
    assert_eq!(mean.len(), 51);
    assert_eq!(&mean[..3], &[0.0, 0.0, 0.0], "root-centred targets");

    let r = geoaware::pose::predict::eval_pose(gpu, &run, None).unwrap();
    assert_eq!(r.overall.frames, 40, "S9: 10 frames x 4 cameras");
    assert_eq!(r.per_action.len(), 1);
    for v in [r.overall.mpjpe, r.overall.n_mpjpe, r.overall.p_mpjpe] {
        assert!(v.is_finite() && v > 0.0 && v < 5000.0, "{r:?}");
    }
    assert!(r.overall.p_mpjpe <= r.overall.mpjpe + 1e-9, "alignment can only lower the error");
    assert_eq!(r.fps, Some(50.0), "the run's rate is recorded");

    // --fps: the run's own rate gives the same report; half of it every other
    // frame, controls included; a rate that is not positive is refused.
    use geoaware::pose::predict::eval_pose_at;
    assert_eq!(eval_pose_at(gpu, &run, None, Some(50.0)).unwrap(), r);
    let half = eval_pose_at(gpu, &run, None, Some(25.0)).unwrap();
    assert_eq!((half.overall.frames, half.fps), (20, Some(25.0)), "S9: frames 0, 2, .., 8 x 4 cameras");
    assert!(half.controls.values().all(|c| c.metrics.frames == 20), "{:?}", half.controls);
    assert_ne!(half.overall.n_mpjpe, r.overall.n_mpjpe);
    for bad in [0.0, -1.0, f64::NAN] {
        let e = eval_pose_at(gpu, &run, None, Some(bad)).unwrap_err().to_string();
        assert!(e.contains("--fps") && e.contains("positive"), "{e}");
    }

    // predict: JSON and .npy agree; the .npy evaluates against itself to 0.
    let refs = ["S9/walk/c0/3".to_string(), "S9/walk/c2/7".to_string()];
    let json = run.join("p.json");
    assert_eq!(geoaware::pose::predict::predict_files(gpu, &run, &refs, &json).unwrap(), 2);
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["poses"].as_array().unwrap().len(), 2);
    assert_eq!(v["poses"][0].as_array().unwrap().len(), 17);
    let npy = run.join("p.npy");
    geoaware::pose::predict::predict_files(gpu, &run, &refs, &npy).unwrap();
    let (shape, data) = geoaware::data::format::read_npy_f32(&npy).unwrap();
    assert_eq!(shape, vec![2, 17, 3]);
    let j0 = v["poses"][1][5][1].as_f64().unwrap();
    assert!((data[17 * 3 + 5 * 3 + 1] as f64 - j0).abs() < 1e-3, "json and npy differ");
    let self_eval = geoaware::pose::metrics::eval_npy(&npy, &npy).unwrap();
    assert!(self_eval.overall.mpjpe < 1e-9);
    let e = geoaware::pose::predict::predict_files(gpu, &run, &refs, &run.join("p.txt")).unwrap_err().to_string();
    assert!(e.contains(".json or .npy"), "{e}");

    // latent --pose: the crop, its latent points and the predicted skeleton side by side.
    let png = run.join("latent.png");
    let p = geoaware::pose::latent::latent_with_pose(gpu, nvs, "S9/walk/c0/3", None, &run, &png).unwrap();
    let img = image::open(&png).unwrap().to_rgb8();
    assert_eq!((img.width(), img.height()), (768, 276));
    for panel in 1..3u32 {
        let ink = (panel * 256..(panel + 1) * 256)
            .flat_map(|x| (20..276).map(move |y| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0 != [255, 255, 255])
            .count();
        assert!(ink > 50, "panel {panel} is empty");
    }
    let want = &v["poses"][0];
    assert!((p[4][2] - want[4][2].as_f64().unwrap()).abs() < 1e-3, "the same pose as predict");
    let other = nvs.parent().unwrap().join("nvs_copy");
    let _ = std::fs::create_dir_all(&other);
    let e = geoaware::pose::latent::latent_with_pose(gpu, &other, "S9/walk/c0/3", None, &run, &png).unwrap_err();
    assert!(e.to_string().contains("was trained on the NVS run"), "{e}");
}

#[test]
fn the_baseline_trains_end_to_end() {
    let Some(nvs) = nvs_run() else { return };
    let gpu = gpu().unwrap();
    let extra = ["baseline=true", "train.steps=120", "train.log_every=10"];
    let s = pose::train_pose(gpu, &opts(nvs, "pose_base", "S1:50%", &extra)).unwrap();
    assert_eq!(s.labelled_frames, 5);
    let avg = |v: &[(u64, f32)]| v.iter().map(|x| x.1).sum::<f32>() / v.len() as f32;
    let (first, last) = (avg(&s.log[..3]), avg(&s.log[s.log.len() - 3..]));
    assert!(last < 0.8 * first, "the baseline's loss did not fall: {first} -> {last} ({:?})", s.log);
    let run = nvs.parent().unwrap().join("pose_base");
    // The checkpoint holds the encoder too (trained from scratch, not the NVS run's weights).
    let st = geoaware::nn::checkpoint::safetensors::read(&run.join("pose.safetensors")).unwrap();
    let nvs_ck = geoaware::nn::checkpoint::safetensors::read(&nvs.join("checkpoint.safetensors")).unwrap();
    assert_ne!(st.tensors["encoder.1.conv1.weight"].1, nvs_ck.tensors["encoder.1.conv1.weight"].1);
    let r = geoaware::pose::predict::eval_pose(gpu, &run, None).unwrap();
    assert_eq!(r.overall.frames, 40);
    assert!(r.overall.n_mpjpe.is_finite());

    // probe --baseline: the baseline's encoder, weights and statistics as
    // saved, probed like stage one's latent.
    use geoaware::nn::params::{BufferId, ParamId};
    use geoaware::pose::probe::{baseline_encoder, probe, ProbeOptions};
    let (from, _, p, step) = baseline_encoder(gpu, &run).unwrap();
    assert_eq!(from, geoaware::files::absolute(nvs), "the stage-one run the baseline's config names");
    assert_eq!(step, 120);
    for (i, d) in p.set.params.iter().enumerate().filter(|(_, d)| d.name.starts_with("encoder")) {
        assert_eq!(gpu.read(p.value(ParamId(i))).unwrap(), st.tensors[&d.name].1, "{}", d.name);
    }
    let (i, d) = p.set.buffers.iter().enumerate().find(|(_, d)| d.name.ends_with("running_var")).unwrap();
    assert_eq!(gpu.read(p.buffer(BufferId(i))).unwrap(), st.tensors[&d.name].1, "{}", d.name);
    let o = ProbeOptions { nvs: nvs.clone(), fps: 50.0, bn_batches: 2, ..ProbeOptions::default() };
    let ours = probe(gpu, &o).unwrap();
    // The pose run's own NVS run gives the architecture and the data, whatever `nvs` says.
    let b = probe(gpu, &ProbeOptions { baseline: Some(run.clone()), nvs: PathBuf::new(), ..o.clone() }).unwrap();
    assert!(b.baseline && !ours.baseline);
    assert_eq!((b.run.as_str(), b.features, b.test_images), (run.to_str().unwrap(), 48, ours.test_images));
    assert!(b.table().contains("the supervised baseline's encoder"), "{}", b.table());
    assert!(b.test.overall.n_mpjpe.is_finite());
    assert_ne!(b.test.overall.mpjpe, ours.test.overall.mpjpe, "another encoder's features");
    // The command line: the same report, from the pose run alone.
    let json = run.join("probe_cli.json");
    let st = std::process::Command::new(env!("CARGO_BIN_EXE_geoaware"))
        .args(["probe", "--baseline", run.to_str().unwrap(), "--fps", "50", "--bn-batches", "2", "--out"])
        .arg(&json)
        .env("GEOAWARE_AUTOTUNE", "off") // the routes the library device runs
        .output()
        .unwrap();
    assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
    let cli: geoaware::pose::probe::ProbeReport =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let same = (cli.test.overall.mpjpe - b.test.overall.mpjpe).abs() <= 1e-6 * b.test.overall.mpjpe;
    assert!(cli.baseline && cli.features == 48 && same, "{cli:?} against {b:?}");
    let e = probe(gpu, &ProbeOptions { baseline: Some(run.clone()), untrained: true, ..o.clone() }).unwrap_err();
    assert!(e.to_string().contains("--untrained and --baseline"), "{e}");
    // A pose run of ours is refused, naming the flag to use instead.
    let ours_run = nvs.parent().unwrap().join("pose_base_as_ours");
    let _ = std::fs::remove_dir_all(&ours_run);
    std::fs::create_dir_all(&ours_run).unwrap();
    for f in [".geoaware-kind", "pose.safetensors"] {
        std::fs::copy(run.join(f), ours_run.join(f)).unwrap();
    }
    let text = std::fs::read_to_string(run.join("config.toml")).unwrap();
    assert!(text.contains("baseline = true"), "{text}");
    std::fs::write(ours_run.join("config.toml"), text.replace("baseline = true", "baseline = false")).unwrap();
    let e = probe(gpu, &ProbeOptions { baseline: Some(ours_run), ..o }).unwrap_err().to_string();
    assert!(e.contains("not a supervised baseline") && e.contains("--nvs"), "{e}");
}

#[test]
fn label_budgets_and_errors() {
    let Some(nvs) = nvs_run() else { return };
    let gpu = gpu().unwrap();
    // fps 10 of the fixture's 50: every 5th frame, 2 of S1's 10; "all" = S1 + S5.
    let s = pose::train_pose(gpu, &opts(nvs, "pose_all", "all", &["fps=10", "train.steps=5"])).unwrap();
    assert_eq!(s.labelled_frames, 4);
    let e = pose::train_pose(gpu, &opts(nvs, "pose_bad", "S42", &[])).unwrap_err().to_string();
    assert!(e.contains("labels") && e.contains("S42") && e.contains("S1"), "{e}");
    let e = pose::train_pose(gpu, &opts(nvs, "pose_bad", "S1:200%", &[])).unwrap_err().to_string();
    assert!(e.contains("(0, 100]"), "{e}");
    let e = pose::train_pose(gpu, &opts(nvs, "pose_bad", "S1", &["mlp.layers=0"])).unwrap_err().to_string();
    assert!(e.contains("mlp.layers"), "{e}");
    let e = pose::train_pose(gpu, &opts(nvs, "pose_bad", "S1", &["mlp.widht=3"])).unwrap_err().to_string();
    assert!(e.contains("widht"), "{e}");
    let mut o = opts(nvs, "pose_bad", "S1", &[]);
    o.overrides[0] = "nvs_run=\"/no/such/run\"".into();
    let e = pose::train_pose(gpu, &o).unwrap_err().to_string();
    assert!(e.contains("/no/such/run") && e.contains("geoaware train"), "{e}");
    // A finished pose run is not overwritten.
    let e = pose::train_pose(gpu, &opts(nvs, "pose_all", "all", &[])).unwrap_err().to_string();
    assert!(e.contains("already holds a pose run"), "{e}");
    let e =
        geoaware::pose::predict::eval_pose(gpu, &nvs.parent().unwrap().join("nothing"), None).unwrap_err().to_string();
    assert!(e.contains("train-pose"), "{e}");
}

/// `encoder_bn = "training"`: the frozen encoder's batch-norm statistics are
/// re-estimated on training images, saved in the pose run and used by its
/// predictions; bad values and metadata are errors naming the key.
#[test]
fn the_encoder_batch_norm_can_be_re_estimated() {
    use geoaware::nn::checkpoint::safetensors;
    let Some(nvs) = nvs_run() else { return };
    let gpu = gpu().unwrap();
    let extra = ["encoder_bn=\"training\"", "bn_batches=3", "train.steps=20"];
    pose::train_pose(gpu, &opts(nvs, "pose_bn", "S1", &extra)).unwrap();
    let run = nvs.parent().unwrap().join("pose_bn");
    let ck = run.join("pose.safetensors");
    let st = safetensors::read(&ck).unwrap();
    let nvs_ck = safetensors::read(&nvs.join("checkpoint.safetensors")).unwrap();
    let stats: std::collections::BTreeMap<String, Vec<f32>> = serde_json::from_str(&st.metadata["encoder_bn"]).unwrap();
    // Every batch norm of the encoder (and only of the encoder), both buffers, changed.
    let encoder_bns: Vec<&String> =
        nvs_ck.tensors.keys().filter(|k| k.starts_with("encoder") && k.contains("running_")).collect();
    assert!(!encoder_bns.is_empty());
    assert_eq!(stats.keys().collect::<Vec<_>>(), encoder_bns, "the encoder's running statistics, no others");
    for (name, v) in &stats {
        assert_ne!(v, &nvs_ck.tensors[name].1, "{name} was not re-estimated");
    }
    let r = geoaware::pose::predict::eval_pose(gpu, &run, None).unwrap();
    assert!(r.overall.n_mpjpe.is_finite());

    // The predictions read them: with the NVS run's own statistics written
    // in their place, they change.
    let refs = ["S9/walk/c0/3".to_string(), "S9/walk/c1/6".to_string()];
    let read_poses = |f: &Path| geoaware::data::format::read_npy_f32(f).unwrap().1;
    geoaware::pose::predict::predict_files(gpu, &run, &refs, &run.join("a.npy")).unwrap();
    let rewrite = |meta: &std::collections::BTreeMap<String, String>| {
        let t: Vec<(&str, &[usize], &[f32])> =
            st.tensors.iter().map(|(k, (s, d))| (k.as_str(), s.as_slice(), d.as_slice())).collect();
        safetensors::write(&ck, &t, meta).unwrap();
    };
    let mut meta = st.metadata.clone();
    let own: std::collections::BTreeMap<&String, &Vec<f32>> = stats.keys().map(|k| (k, &nvs_ck.tensors[k].1)).collect();
    meta.insert("encoder_bn".into(), serde_json::to_string(&own).unwrap());
    rewrite(&meta);
    geoaware::pose::predict::predict_files(gpu, &run, &refs, &run.join("b.npy")).unwrap();
    assert_ne!(read_poses(&run.join("a.npy")), read_poses(&run.join("b.npy")));

    // Missing or wrong metadata, and the key on the baseline, are errors.
    meta.remove("encoder_bn");
    rewrite(&meta);
    let e = geoaware::pose::predict::eval_pose(gpu, &run, None).unwrap_err().to_string();
    assert!(e.contains("encoder_bn") && e.contains("missing") && e.contains("encoder_bn = \"running\""), "{e}");
    meta.insert("encoder_bn".into(), "{\"encoder.nothing.running_mean\": [1.0]}".into());
    rewrite(&meta);
    let e = geoaware::pose::predict::eval_pose(gpu, &run, None).unwrap_err().to_string();
    assert!(e.contains("encoder.nothing.running_mean"), "{e}");
    let e = pose::train_pose(gpu, &opts(nvs, "pose_bad_bn", "S1", &["encoder_bn=\"batch\""])).unwrap_err().to_string();
    assert!(e.contains("encoder_bn") && e.contains("labelled"), "{e}");
    let e = pose::train_pose(gpu, &opts(nvs, "pose_bad_bn", "S1", &["bn_batches=0"])).unwrap_err().to_string();
    assert!(e.contains("bn_batches"), "{e}");
}

#[test]
fn the_ridge_probe_recovers_a_linear_map_and_its_penalty_shrinks() {
    use geoaware::pose::probe::Ridge;
    // y = x A + c exactly, 300 rows of 5 features, 3 targets.
    let (n, d, k) = (300, 5, 3);
    let x = rand_vec(3, n * d);
    let a = rand_vec(4, d * k);
    let y: Vec<f64> = (0..n)
        .flat_map(|r| {
            let x = &x;
            let a = &a;
            (0..k).map(move |c| 2.0 + (0..d).map(|j| x[r * d + j] * a[j * k + c]).sum::<f64>())
        })
        .collect();
    let r = Ridge::fit(&x, &y, d, k, 1e-12).unwrap();
    assert_close64("ridge, no penalty", &r.predict(&x), &y, 1e-8, 1e-8);
    // A large penalty shrinks every prediction towards the targets' mean.
    let big = Ridge::fit(&x, &y, d, k, 1e6).unwrap().predict(&x);
    let mean: Vec<f64> = (0..k).map(|c| (0..n).map(|i| y[i * k + c]).sum::<f64>() / n as f64).collect();
    for (i, v) in big.iter().enumerate() {
        assert!((v - mean[i % k]).abs() < 1e-3, "row {i}: {v} vs the mean {}", mean[i % k]);
    }
    assert!(Ridge::fit(&[], &[], d, k, 1.0).is_none(), "no rows: no probe");
}

#[test]
fn the_probe_fits_the_latent_and_reports_its_controls() {
    let Some(nvs) = nvs_run() else { return };
    let gpu = gpu().unwrap();
    use geoaware::pose::probe::{probe, write_json, ProbeOptions};
    let o = ProbeOptions { nvs: nvs.clone(), fps: 50.0, bn_batches: 2, ..ProbeOptions::default() };
    let r = probe(gpu, &o).unwrap();
    assert_eq!(r.features, 48, "3 x the 16 points of configs/tiny.toml");
    assert!(r.validation.contains("S5"), "the last training subject by name: {}", r.validation);
    assert_eq!(r.labels, "all");
    assert!(r.train_images > 0 && r.test_images > 0);
    assert!(r.test.overall.mpjpe.is_finite() && r.train_fit.mpjpe.is_finite());
    let c = &r.test.controls["mean_pose_train"];
    assert!(c.metrics.mpjpe > 0.0);
    let u = probe(gpu, &ProbeOptions { untrained: true, ..o.clone() }).unwrap();
    assert!(u.untrained && u.test.overall.mpjpe.is_finite());
    let path = nvs.parent().unwrap().join("probe.json");
    write_json(&r, &path).unwrap();
    let back: geoaware::pose::probe::ProbeReport =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    assert_eq!(back.lambda, r.lambda);
    assert!(r.table().contains("control: mean training pose"));
    // A label subset: fitted on its images only, the penalty by cross-validation.
    let sub = probe(gpu, &ProbeOptions { labels: Some("S1:50%".into()), ..o.clone() }).unwrap();
    assert_eq!(sub.labels, "S1:50%");
    assert!(sub.train_images < r.train_images, "{} of {}", sub.train_images, r.train_images);
    assert!(sub.validation.contains("cross-validation"), "{}", sub.validation);
    assert_eq!(sub.test_images, r.test_images, "the same test set");
    let c = probe(gpu, &ProbeOptions { subject_centred: true, ..o.clone() }).unwrap();
    assert!(c.subject_centred && c.table().contains("centred per subject") && c.test.overall.mpjpe.is_finite());
    assert_ne!(c.test.overall.mpjpe, r.test.overall.mpjpe, "centring changes the features");
    let e = probe(gpu, &ProbeOptions { labels: Some("S9".into()), ..o.clone() }).unwrap_err().to_string();
    assert!(e.contains("test subject"), "{e}");
    // Errors name the fix.
    let e = probe(gpu, &ProbeOptions { fps: 0.0, ..o.clone() }).unwrap_err().to_string();
    assert!(e.contains("--fps"), "{e}");
    let e = probe(gpu, &ProbeOptions { nvs: nvs.join("nope"), ..o }).unwrap_err().to_string();
    assert!(e.contains("nope"), "{e}");
}
