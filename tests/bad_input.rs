//! Hostile input against the release binary: the sixteen defects of the
//! reliability issue, each with its own test (`d01_..` to `d16_..`), and a
//! generated suite (`fuzz_..`) over every file the tool reads and every
//! numeric or range argument. The rule everywhere: exit status 1, a message
//! on stderr that starts with `error:` and names the file or the field,
//! never a panic, and no input file changed.
//!
//! One small fixture dataset, a tiny NVS run and a pose run are made once
//! per test binary (about 10 s on lavapipe); each test works on copies.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use geoaware::data::fixture::{self, FixtureSpec};
use geoaware::nn::checkpoint::safetensors;

fn exe() -> &'static str {
    env!("CARGO_BIN_EXE_geoaware")
}

fn tiny_config() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/tiny.toml")
}

/// Runs the binary in `cwd` (default: this process's).
fn run_in(cwd: Option<&Path>, args: &[&str]) -> Output {
    let mut c = Command::new(exe());
    c.args(args).env("RUST_BACKTRACE", "0");
    if let Some(d) = cwd {
        c.current_dir(d);
    }
    c.output().expect("the geoaware binary runs")
}

fn run(args: &[&str]) -> Output {
    run_in(None, args)
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// Asserts a clean success.
#[track_caller]
fn ok(o: &Output, what: &str) {
    assert!(o.status.success(), "{what}: expected success, got {:?}:\n{}", o.status.code(), text(o));
}

/// Asserts the contract for bad input: exit status 1, `error:` on stderr,
/// every text of `want` in the output, no panic. Returns stderr.
#[track_caller]
fn fails(o: &Output, what: &str, want: &[&str]) -> String {
    let all = text(o);
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    assert!(!all.contains("panicked") && !all.contains("RUST_BACKTRACE"), "{what}: a panic:\n{all}");
    assert_eq!(o.status.code(), Some(1), "{what}: expected exit status 1:\n{all}");
    assert!(err.contains("error:"), "{what}: no 'error:' on stderr:\n{all}");
    for w in want {
        assert!(all.contains(w), "{what}: the output lacks '{w}':\n{all}");
    }
    err
}

/// Every file under `dir` with its bytes (links and other non-files by kind).
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(rd) = std::fs::read_dir(&d) else { continue };
        for e in rd.flatten() {
            let p = e.path();
            let t = e.file_type().unwrap();
            if t.is_dir() {
                stack.push(p);
            } else if t.is_file() {
                out.insert(p.clone(), std::fs::read(&p).unwrap());
            } else {
                out.insert(p, b"(not a file)".to_vec());
            }
        }
    }
    out
}

#[track_caller]
fn unchanged(before: &BTreeMap<PathBuf, Vec<u8>>, dir: &Path, what: &str) {
    let after = snapshot(dir);
    let changed: Vec<_> =
        before.keys().chain(after.keys()).filter(|k| before.get(*k) != after.get(*k)).cloned().collect();
    assert!(changed.is_empty(), "{what}: files changed: {changed:?}");
}

/// Copies a directory tree (files and directories only).
fn copy_dir(from: &Path, to: &Path) {
    let _ = std::fs::remove_dir_all(to);
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            copy_dir(&p, &to.join(e.file_name()));
        } else {
            std::fs::copy(&p, to.join(e.file_name())).unwrap();
        }
    }
}

/// The shared inputs: `data` (S1 train, S9 test, 2 cameras, 6 frames,
/// 64x64), `run` (configs/tiny.toml, 4 steps) and `pose` (on `run`, labels S1).
struct World {
    dir: PathBuf,
    data: PathBuf,
    run: PathBuf,
    pose: PathBuf,
}

fn world() -> Option<&'static World> {
    static W: OnceLock<Option<World>> = OnceLock::new();
    common::gpu()?;
    W.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("geoaware-bad-input-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let data = dir.join("data");
        let spec = FixtureSpec { cameras: 2, frames: 6, width: 64, height: 64, ..FixtureSpec::default() };
        fixture::write(&data, &spec).unwrap();
        let run_dir = dir.join("run");
        let root = format!("data.root={}", toml_str(&data));
        let o = run_in(
            Some(&dir),
            &[
                "train",
                "--config",
                tiny_config().to_str().unwrap(),
                "--out",
                "run",
                "--set",
                &root,
                "--set",
                "train.steps=4",
                "--set",
                "train.log_every=2",
                "--set",
                "train.checkpoint_every=2",
                "--set",
                "train.preview_every=0",
            ],
        );
        ok(&o, "training the shared run");
        let pose = dir.join("pose");
        let o = run(&[
            "train-pose",
            "--nvs",
            run_dir.to_str().unwrap(),
            "--labels",
            "S1",
            "--out",
            pose.to_str().unwrap(),
            "--set",
            "train.steps=4",
            "--set",
            "train.log_every=2",
            "--set",
            "train.batch=4",
        ]);
        ok(&o, "training the shared pose run");
        Some(World { dir, data, run: run_dir, pose })
    })
    .as_ref()
}

fn toml_str(p: &Path) -> String {
    toml::Value::String(p.display().to_string()).to_string()
}

/// A fresh directory for one test under the world's.
fn scratch(w: &World, name: &str) -> PathBuf {
    let d = w.dir.join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Rewrites a safetensors file after `edit` changed its tensors / metadata.
fn edit_safetensors(path: &Path, edit: impl FnOnce(&mut safetensors::SafeTensors)) {
    let mut st = safetensors::read(path).unwrap();
    edit(&mut st);
    let tensors: Vec<(&str, &[usize], &[f32])> =
        st.tensors.iter().map(|(k, (shape, v))| (k.as_str(), shape.as_slice(), v.as_slice())).collect();
    safetensors::write(path, &tensors, &st.metadata).unwrap();
}

/// `geoaware train` of configs/tiny.toml on `data` into `out`, with more `--set`s.
fn train_tiny(data: &Path, out: &Path, sets: &[&str]) -> Output {
    let root = format!("data.root={}", toml_str(data));
    let cfg = tiny_config();
    let mut args = vec!["train", "--config", s(&cfg), "--out", s(out), "--set", &root];
    for x in sets {
        args.extend(["--set", x]);
    }
    run(&args)
}

fn checkpoint_step(run: &Path) -> String {
    safetensors::read_header(&run.join("checkpoint.safetensors")).unwrap()["step"].clone()
}

fn log_last_step(run: &Path) -> u64 {
    geoaware::run::log::read_log(&run.join("log.jsonl")).unwrap().last().unwrap().0
}

const STUDIO_SMALL: &[&str] = &[
    "--set",
    "frames_per_action=2",
    "--set",
    "width=64",
    "--set",
    "height=64",
    "--set",
    "subjects=[\"S1\",\"S9\"]",
    "--set",
    "test_subjects=[\"S9\"]",
    "--set",
    "actions=[\"walking\"]",
];

// ---------------------------------------------------------------- the sixteen

#[test]
fn d01_studio_refuses_an_existing_dataset_and_replaces_it_atomically() {
    let Some(w) = world() else { return };
    let d = scratch(w, "d01");
    let out = d.join("studio");
    let mut args = vec!["studio", "--out", s(&out)];
    args.extend_from_slice(STUDIO_SMALL);
    ok(&run(&args), "first render");
    let before = snapshot(&out);
    fails(&run(&args), "a second render over it", &["already holds a dataset", "--replace"]);
    unchanged(&before, &out, "refused render");
    // Another length with --replace: the old render's frames must not stay;
    // the staging directory of a killed render (its process gone) is removed.
    std::fs::create_dir_all(d.join(".studio.rendering-4000000000/S1")).unwrap();
    let mut three = args.clone();
    three.extend_from_slice(&["--set", "frames_per_action=3", "--replace"]);
    ok(&run(&three), "--replace");
    ok(&run(&["validate", s(&out)]), "the replaced dataset validates");
    assert!(out.join("S1/walking/cam0/000002.png").is_file());
    let left: Vec<_> = std::fs::read_dir(&d).unwrap().flatten().map(|e| e.file_name()).collect();
    assert_eq!(left, vec![std::ffi::OsString::from("studio")], "no staging directory is left behind");
    // A directory that holds something else is never replaced.
    let other = d.join("home");
    std::fs::create_dir_all(&other).unwrap();
    std::fs::write(other.join("notes.txt"), "mine").unwrap();
    let mut args = vec!["studio", "--out", s(&other), "--replace"];
    args.extend_from_slice(STUDIO_SMALL);
    fails(&run(&args), "a non-dataset directory", &["no dataset", "nothing was changed"]);
    assert_eq!(std::fs::read_to_string(other.join("notes.txt")).unwrap(), "mine");
}

#[test]
fn d02_a_non_finite_checkpoint_is_refused_naming_the_tensor() {
    let Some(w) = world() else { return };
    let d = scratch(w, "d02");
    for (tensor, value, name) in [("geometry.weight", f32::NAN, "nan"), ("optimizer.exp_avg_sq.", f32::INFINITY, "inf")]
    {
        let r = d.join(name);
        copy_dir(&w.run, &r);
        let ck = r.join("checkpoint.safetensors");
        let st = safetensors::read(&ck).unwrap();
        let key = st.tensors.keys().find(|k| k.starts_with(tensor)).expect("a tensor of that name").clone();
        edit_safetensors(&ck, |st| st.tensors.get_mut(&key).unwrap().1[3] = value);
        let before = snapshot(&r);
        let err = fails(&run(&["eval-nvs", "--run", s(&r)]), "eval-nvs", &[&key, "NaN or infinite"]);
        assert!(err.contains("checkpoint.safetensors"), "{err}");
        fails(&run(&["train", "--out", s(&r), "--resume", "--set", "train.steps=6"]), "resume", &[&key]);
        let png = d.join("x.png");
        fails(&run(&["render", "--run", s(&r), "--image", "S9/walk/c0/1", "--out", s(&png)]), "render", &[&key]);
        let ply = d.join("x.ply");
        fails(&run(&["latent", "--run", s(&r), "--image", "S9/walk/c0/1", "--out", s(&ply)]), "latent", &[&key]);
        assert!(!ply.exists());
        unchanged(&before, &r, "a refused checkpoint");
    }
}

/// A float32 `.npy` header claiming `shape` over `floats` values.
fn npy_with_shape(shape: &str, floats: usize) -> Vec<u8> {
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape}, }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut b = b"\x93NUMPY\x01\x00".to_vec();
    b.extend_from_slice(&(header.len() as u16).to_le_bytes());
    b.extend_from_slice(header.as_bytes());
    b.extend(std::iter::repeat_n(0u8, 4 * floats));
    b
}

#[test]
fn d03_an_npy_shape_that_overflows_is_refused() {
    let Some(w) = world() else { return };
    let d = scratch(w, "d03");
    // 2^62 + 6 frames: 4 (2^62 + 6) 51 wraps to 4 * 6 * 51 = 1224 bytes in usize.
    let bad = d.join("pred.npy");
    std::fs::write(&bad, npy_with_shape("(4611686018427387910, 17, 3)", 6 * 51)).unwrap();
    let gt = d.join("gt.npy");
    std::fs::write(&gt, npy_with_shape("(6, 17, 3)", 6 * 51)).unwrap();
    fails(&run(&["eval", "--pred", s(&bad), "--gt", s(&gt)]), "eval", &["pred.npy", "bytes"]);
    let data = d.join("data");
    copy_dir(&w.data, &data);
    std::fs::copy(&bad, data.join("S1/walk/poses.npy")).unwrap();
    fails(&run(&["validate", s(&data)]), "validate", &["S1/walk/poses.npy"]);
}

#[test]
fn d04_runs_store_absolute_paths_and_work_from_any_directory() {
    let Some(w) = world() else { return };
    // The shared run was trained from its parent directory with --out run.
    let cfg = std::fs::read_to_string(w.run.join("config.toml")).unwrap();
    assert!(cfg.contains(&format!("root = {}", toml_str(&w.data))), "{cfg}");
    let pose_cfg = std::fs::read_to_string(w.pose.join("config.toml")).unwrap();
    assert!(pose_cfg.contains(&format!("nvs_run = {}", toml_str(&w.run))), "{pose_cfg}");
    let d = scratch(w, "d04");
    // A pose run made with a relative --nvs works from elsewhere.
    let o = run_in(
        Some(&w.dir),
        &["train-pose", "--nvs", "run", "--labels", "S1:50%", "--out", "d04/pose", "--set", "train.steps=2"],
    );
    ok(&o, "train-pose with a relative --nvs");
    ok(&run_in(Some(&d), &["eval", "--pose", "pose"]), "eval from another directory");
    ok(&run_in(Some(Path::new("/")), &["eval-nvs", "--run", s(&w.run), "--stride", "3"]), "eval-nvs from /");
    // A run of older versions with a relative data.root: the message says where it looked.
    let old = d.join("old");
    copy_dir(&w.run, &old);
    std::fs::write(old.join("config.toml"), cfg.replace(&toml_str(&w.data), "\"data\"")).unwrap();
    let err = fails(&run_in(Some(&d), &["eval-nvs", "--run", "old"]), "a relative data.root", &["data.root"]);
    assert!(err.contains(&format!("{}/data/dataset.json", d.display())) && err.contains("--data"), "{err}");
    ok(&run_in(Some(&d), &["eval-nvs", "--run", "old", "--data", s(&w.data), "--stride", "3"]), "with --data");
}

#[test]
fn d05_a_failing_preview_never_costs_the_final_checkpoint() {
    let Some(w) = world() else { return };
    let d = scratch(w, "d05");
    // The final preview's file name is taken by a directory, so writing it fails.
    std::fs::create_dir_all(d.join("run/previews/step_0000006.png")).unwrap();
    let sets = ["train.steps=6", "train.log_every=2", "train.checkpoint_every=4", "train.preview_every=0"];
    let o = train_tiny(&w.data, &d.join("run"), &sets);
    ok(&o, "training with an unwritable preview");
    assert!(text(&o).contains("warning") && text(&o).contains("preview"), "{}", text(&o));
    assert_eq!(checkpoint_step(&d.join("run")), "6");
    assert_eq!(log_last_step(&d.join("run")), 6);
}

#[test]
fn d06_labels_of_a_test_subject_are_refused() {
    let Some(w) = world() else { return };
    let d = scratch(w, "d06");
    let out = d.join("pose");
    let o = run(&["train-pose", "--nvs", s(&w.run), "--labels", "S9", "--out", s(&out)]);
    fails(&o, "--labels S9", &["labels", "S9", "test subject", "S1"]);
    assert!(!out.join("pose.safetensors").exists());
}

fn edit_json(path: &Path, f: impl FnOnce(&mut serde_json::Value)) {
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    f(&mut v);
    std::fs::write(path, serde_json::to_string_pretty(&v).unwrap()).unwrap();
}

#[test]
fn d07_a_dataset_without_a_training_subject_is_invalid() {
    let Some(w) = world() else { return };
    let d = scratch(w, "d07");
    let data = d.join("data");
    copy_dir(&w.data, &data);
    edit_json(&data.join("dataset.json"), |v| v["subjects"][0]["split"] = "test".into());
    fails(&run(&["validate", s(&data)]), "validate", &["dataset.json", "subjects", "no subject has split \"train\""]);
    fails(&train_tiny(&data, &d.join("run"), &[]), "train", &["no subject has split \"train\""]);
}

#[test]
fn d08_boxes_outside_the_image_are_invalid() {
    let Some(w) = world() else { return };
    let d = scratch(w, "d08");
    let data = d.join("data");
    copy_dir(&w.data, &data);
    let inside = [[10.0, 10.0, 50.0, 60.0]; 6];
    let mut outside = inside;
    outside[4] = [100.0, 10.0, 140.0, 60.0];
    let boxes = serde_json::json!({ "c0": inside, "c1": outside });
    std::fs::write(data.join("S1/walk/boxes.json"), boxes.to_string()).unwrap();
    let o = run(&["validate", s(&data)]);
    fails(&o, "validate", &["S1/walk/boxes.json", "c1[4]", "entirely outside"]);
    let boxes = serde_json::json!({ "c0": inside, "c1": inside });
    std::fs::write(data.join("S1/walk/boxes.json"), boxes.to_string()).unwrap();
    ok(&run(&["validate", s(&data)]), "boxes inside");
}

#[test]
fn d09_a_loader_error_says_its_text_once() {
    let Some(w) = world() else { return };
    let d = scratch(w, "d09");
    let data = d.join("data");
    copy_dir(&w.data, &data);
    let frame = data.join("S1/walk/c0/000002.png");
    let bytes = std::fs::read(&frame).unwrap();
    std::fs::write(&frame, &bytes[..bytes.len() / 2]).unwrap();
    let o = train_tiny(&data, &d.join("run"), &["train.steps=40"]);
    let err = fails(&o, "a truncated frame", &["000002.png"]);
    assert_eq!(err.matches("000002.png").count(), 1, "{err}");
}

#[test]
fn d10_a_run_without_config_toml_is_recovered_from_its_checkpoint() {
    let Some(w) = world() else { return };
    let d = scratch(w, "d10");
    let r = d.join("run");
    copy_dir(&w.run, &r);
    std::fs::remove_file(r.join("config.toml")).unwrap();
    let o = run(&["eval-nvs", "--run", s(&r), "--stride", "3"]);
    ok(&o, "eval-nvs");
    assert!(text(&o).contains("config stored in"), "{}", text(&o));
    ok(&run(&["train", "--out", s(&r), "--resume", "--set", "train.steps=6"]), "--resume");
    assert!(r.join("config.toml").is_file(), "config.toml is written again");
    assert_eq!(checkpoint_step(&r), "6");
    // Neither file: one message, naming both.
    let empty = d.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    for args in [vec!["train", "--out", s(&empty), "--resume"], vec!["eval-nvs", "--run", s(&empty)]] {
        fails(&run(&args), "an empty directory", &["config.toml", "checkpoint.safetensors", "not a run directory"]);
    }
}

#[test]
fn d11_messages_name_what_is_there() {
    let Some(w) = world() else { return };
    let d = scratch(w, "d11");
    let data = d.join("data");
    copy_dir(&w.data, &data);
    let frame = data.join("S1/walk/c0/000003.png");
    std::fs::remove_file(&frame).unwrap();
    std::fs::create_dir(&frame).unwrap();
    let fifo = data.join("S9/walk/c1/000001.png");
    std::fs::remove_file(&fifo).unwrap();
    let made = Command::new("mkfifo").arg(&fifo).status().is_ok_and(|s| s.success());
    let o = run(&["validate", s(&data)]);
    fails(&o, "validate", &["c0/000003.png", "is a directory"]);
    assert!(!text(&o).contains("000003.png: frames: missing"), "{}", text(&o));
    if made {
        fails(&o, "validate", &["c1/000001.png", "not a regular file"]);
    }
    // A checkpoint that is a symbolic-link loop.
    let r = d.join("run");
    copy_dir(&w.run, &r);
    let ck = r.join("checkpoint.safetensors");
    std::fs::remove_file(&ck).unwrap();
    std::os::unix::fs::symlink("checkpoint.safetensors", &ck).unwrap();
    let err = fails(&run(&["eval-nvs", "--run", s(&r)]), "a link loop", &["checkpoint.safetensors", "symbolic links"]);
    assert!(!err.contains("no checkpoint yet"), "{err}");
    // --resume with no checkpoint names the file and the way out.
    std::fs::remove_file(&ck).unwrap();
    fails(
        &run(&["train", "--out", s(&r), "--resume"]),
        "--resume without a checkpoint",
        &["checkpoint.safetensors does not exist", "without --resume"],
    );
}

#[test]
fn d12_values_are_checked_before_anything_runs() {
    let Some(w) = world() else { return };
    let d = scratch(w, "d12");
    let out = d.join("run");
    for (set, key) in [
        ("crop.rotate_deg=1e9", "crop.rotate_deg"),
        ("crop.scale_jitter=50", "crop.scale_jitter"),
        ("crop.margin=-1", "crop.margin"),
    ] {
        fails(&train_tiny(&w.data, &out, &[set]), set, &[key]);
        assert!(!out.exists(), "{set}: nothing is written");
    }
    fails(&run(&["eval-nvs", "--run", s(&w.run), "--stride", "0"]), "--stride 0", &["--stride"]);
    let views = d.join("views");
    for (yaw, want) in [("1e300", "[-360, 360]"), ("0,0,0", "given twice"), ("0.01,0.02", "same view file")] {
        let o = run(&["render", "--run", s(&w.run), "--image", "S9/walk/c0/1", "--yaw", yaw, "--out", s(&views)]);
        fails(&o, yaw, &["--yaw", want]);
        assert!(!views.exists(), "--yaw {yaw}: nothing is written");
    }
}

#[test]
fn d13_a_network_too_big_for_the_adapter_names_the_key() {
    let Some(w) = world() else { return };
    let d = scratch(w, "d13");
    let out = d.join("run");
    for (set, key) in [
        ("train.preview_samples=100000", "train.preview_samples"),
        ("model.size=100000", "model.size"),
        // Passes validation, but one activation is far over a storage binding.
        ("batch.size=100000", "batch.size"),
    ] {
        let err = fails(&train_tiny(&w.data, &out, &[set]), set, &[key]);
        assert!(!err.contains("part0"), "{set}: {err}");
        assert!(!out.join("checkpoint.safetensors").exists());
    }
}

#[test]
fn d14_latent_checks_the_pose_run_before_writing() {
    let Some(w) = world() else { return };
    let d = scratch(w, "d14");
    let other = d.join("other");
    copy_dir(&w.run, &other);
    let ply = d.join("points.ply");
    let o = run(&["latent", "--run", s(&other), "--image", "S9/walk/c0/1", "--out", s(&ply), "--pose", s(&w.pose)]);
    fails(&o, "latent --pose of another run", &["trained on the NVS run"]);
    assert!(!ply.exists(), "nothing is written");
    let o = run(&["latent", "--run", s(&w.run), "--image", "S9/walk/c0/1", "--out", s(&ply), "--pose", s(&w.pose)]);
    ok(&o, "latent --pose of its own run");
    assert!(ply.is_file() && ply.with_extension("png").is_file());
}

#[test]
fn d15_tiny_and_thin_images_get_a_warning() {
    let Some(w) = world() else { return };
    let d = scratch(w, "d15");
    for (wd, ht) in [(1u32, 1u32), (1, 5000), (5000, 3)] {
        let png = d.join(format!("im_{wd}x{ht}.png"));
        image::RgbImage::from_pixel(wd, ht, image::Rgb([90, 120, 30])).save(&png).unwrap();
        let o = run(&["predict", "--pose", s(&w.pose), "--images", s(&png), "--out", s(&d.join("p.json"))]);
        ok(&o, "predict");
        assert!(text(&o).contains("warning") && text(&o).contains(&format!("{wd} x {ht}")), "{}", text(&o));
        let o = run(&["render", "--run", s(&w.run), "--image", s(&png), "--yaw", "0", "--out", s(&d.join("v"))]);
        ok(&o, "render");
        assert!(text(&o).contains("warning"), "{}", text(&o));
    }
    let ok_png = d.join("square.png");
    image::RgbImage::from_pixel(64, 64, image::Rgb([90, 120, 30])).save(&ok_png).unwrap();
    let o = run(&["predict", "--pose", s(&w.pose), "--images", s(&ok_png), "--out", s(&d.join("p.json"))]);
    ok(&o, "predict");
    assert!(!text(&o).contains("warning"), "{}", text(&o));
}

#[test]
fn d16_trailing_bytes_are_refused_and_configs_keep_the_written_floats() {
    let Some(w) = world() else { return };
    let d = scratch(w, "d16");
    let r = d.join("run");
    copy_dir(&w.run, &r);
    let ck = r.join("checkpoint.safetensors");
    let mut bytes = std::fs::read(&ck).unwrap();
    bytes.extend_from_slice(b"appended");
    std::fs::write(&ck, &bytes).unwrap();
    fails(&run(&["eval-nvs", "--run", s(&r)]), "trailing bytes", &["checkpoint.safetensors", "8 bytes follow"]);
    let cfg = std::fs::read_to_string(w.run.join("config.toml")).unwrap();
    assert!(cfg.contains("lr = 0.001\n") && cfg.contains("dropout = 0.3\n"), "{cfg}");
    assert!(!cfg.contains("0000000"), "{cfg}");
}

// ------------------------------------------------------------ generated cases

/// Mutants of a file's bytes: truncations, bit flips at seeded places, the
/// empty file, appended garbage. `(name, bytes, must_fail)`: a flip may land
/// where it changes nothing, so only the others must fail.
fn mutants(bytes: &[u8], seed: u64) -> Vec<(String, Vec<u8>, bool)> {
    let mut rng = common::Rng::new(seed);
    let mut v = vec![("empty".to_string(), Vec::new(), true)];
    for frac in [1, 3, 5, 7, 9] {
        let n = bytes.len() * frac / 10;
        v.push((format!("truncated to {n} bytes"), bytes[..n].to_vec(), true));
    }
    for _ in 0..4 {
        let mut b = bytes.to_vec();
        let i = rng.below(b.len());
        b[i] ^= 1 << rng.below(8);
        v.push((format!("bit flip at byte {i}"), b, false));
    }
    let mut b = bytes.to_vec();
    b.extend_from_slice(b"\x00garbage\xff{");
    v.push(("appended garbage".into(), b, false));
    v
}

#[test]
fn fuzz_dataset_files_are_reported_by_name() {
    let Some(w) = world() else { return };
    let d = scratch(w, "fuzz-data");
    let data = d.join("data");
    copy_dir(&w.data, &data);
    let inside = [[10.0, 10.0, 50.0, 60.0]; 6];
    let boxes = serde_json::json!({ "c0": inside, "c1": inside });
    std::fs::write(data.join("S1/walk/boxes.json"), boxes.to_string()).unwrap();
    ok(&run(&["validate", s(&data)]), "the fixture with boxes");
    let files = [
        "dataset.json",
        "S1/walk/cameras.json",
        "S1/walk/poses.npy",
        "S1/walk/boxes.json",
        "S1/walk/c0/000002.png",
        "S9/walk/c1/background.png",
    ];
    let mut n = 0;
    for (k, f) in files.iter().enumerate() {
        let path = data.join(f);
        let good = std::fs::read(&path).unwrap();
        for (what, bytes, must_fail) in mutants(&good, 17 + k as u64) {
            std::fs::write(&path, &bytes).unwrap();
            let before = snapshot(&data);
            let o = run(&["validate", s(&data)]);
            let label = format!("validate, {f} {what}");
            if must_fail || !o.status.success() {
                fails(&o, &label, &[f]);
            }
            unchanged(&before, &data, &label);
            n += 1;
        }
        // Through the trainer (which opens the dataset the same way): one mutant per file.
        std::fs::write(&path, &good[..good.len() / 2]).unwrap();
        let o = train_tiny(&data, &d.join("run"), &[]);
        fails(&o, &format!("train, {f} truncated"), &[&f.replace("S1/walk/", "")]);
        assert!(!d.join("run/checkpoint.safetensors").exists());
        std::fs::write(&path, &good).unwrap();
    }
    // Not files at all.
    for f in ["S1/walk/cameras.json", "S1/walk/poses.npy", "S1/walk/c1/000000.png"] {
        let path = data.join(f);
        let good = std::fs::read(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        std::fs::create_dir(&path).unwrap();
        fails(&run(&["validate", s(&data)]), &format!("{f} as a directory"), &[f, "is a directory"]);
        std::fs::remove_dir(&path).unwrap();
        std::os::unix::fs::symlink("nowhere", &path).unwrap();
        fails(&run(&["validate", s(&data)]), &format!("{f} as a dangling link"), &[f, "link to nothing"]);
        std::fs::remove_file(&path).unwrap();
        std::fs::write(&path, good).unwrap();
    }
    ok(&run(&["validate", s(&data)]), "restored");
    assert!(n >= 60, "{n} cases");
}

#[test]
fn fuzz_checkpoints_are_refused_and_never_changed() {
    let Some(w) = world() else { return };
    let d = scratch(w, "fuzz-ckpt");
    let r = d.join("run");
    copy_dir(&w.run, &r);
    let ck = r.join("checkpoint.safetensors");
    let good = std::fs::read(&ck).unwrap();
    let hlen = u64::from_le_bytes(good[..8].try_into().unwrap()) as usize;
    let header = std::str::from_utf8(&good[8..8 + hlen]).unwrap().to_string();
    let mut cases = mutants(&good, 5);
    for cut in [4, 8, 9, 8 + hlen / 2, 8 + hlen, 8 + hlen + 1, good.len() - 1] {
        cases.push((format!("truncated to {cut} bytes"), good[..cut].to_vec(), true));
    }
    let with_header = |h: &str| {
        let mut h = h.to_string();
        while h.len() % 8 != 0 {
            h.push(' ');
        }
        let mut b = (h.len() as u64).to_le_bytes().to_vec();
        b.extend_from_slice(h.as_bytes());
        b.extend_from_slice(&good[8 + hlen..]);
        b
    };
    let first_shape = header.find("\"shape\":[").unwrap();
    for (what, h) in [
        ("dtype F99", header.replacen("\"F32\"", "\"F99\"", 1)),
        ("a shape entry changed", {
            let mut h = header.clone();
            h.insert_str(first_shape + 9, "7");
            h
        }),
        ("offsets beyond the data", header.replacen("\"data_offsets\":[0,", "\"data_offsets\":[99999999999,", 1)),
        ("metadata not strings", header.replacen("\"format\":\"geoaware-checkpoint\"", "\"format\":7", 1)),
        ("a foreign format", header.replacen("geoaware-checkpoint", "other", 1)),
        ("not an object", "[1, 2, 3]".to_string()),
    ] {
        cases.push((what.to_string(), with_header(&h), true));
    }
    let mut huge = good.clone();
    huge[..8].copy_from_slice(&u64::MAX.to_le_bytes());
    cases.push(("header length 2^64 - 1".into(), huge, true));
    for (what, bytes, must_fail) in cases {
        std::fs::write(&ck, &bytes).unwrap();
        let before = snapshot(&r);
        let o = run(&["eval-nvs", "--run", s(&r), "--stride", "3"]);
        let label = format!("eval-nvs, checkpoint {what}");
        if must_fail || !o.status.success() {
            fails(&o, &label, &["checkpoint.safetensors"]);
        }
        let o = run(&["train", "--out", s(&r), "--resume", "--set", "train.steps=6"]);
        if must_fail {
            fails(&o, &format!("resume, checkpoint {what}"), &["checkpoint.safetensors"]);
            unchanged(&before, &r, &label);
        }
        let _ = std::fs::remove_dir_all(r.join("eval_nvs.json"));
    }
}

/// Sets every key of the TOML file `file` to values of each kind and
/// checks that `resolve` accepts the config or refuses it naming the key;
/// returns how many were refused.
fn fuzz_keys(file: &str, resolve: impl Fn(String) -> Result<(), String>) -> usize {
    let text = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join(file)).unwrap();
    let table: toml::Table = text.parse().unwrap();
    let mut keys = Vec::new();
    for (section, v) in &table {
        match v {
            toml::Value::Table(t) => keys.extend(t.keys().map(|k| format!("{section}.{k}"))),
            _ => keys.push(section.clone()),
        }
    }
    let values = ["-1", "0", "1e300", "nan", "-inf", "\"x\"", "true", "[]", "{a = 1}", "4294967297", "[\"\"]"];
    let mut refused = 0;
    for key in &keys {
        for v in values {
            if let Err(e) = resolve(format!("{key}={v}")) {
                let last = key.rsplit('.').next().unwrap();
                assert!(e.contains(last), "{file}: {key}={v}: the error does not name the key: {e}");
                refused += 1;
            }
        }
    }
    assert!(refused > keys.len() * 5, "{file}: {refused} of {} refused", keys.len() * values.len());
    refused
}

#[test]
fn fuzz_configs_name_the_key() {
    // Every key of each job's config set to values of every kind: accepted,
    // or refused naming the key (in-process: the binary's jobs read their
    // configs with these functions before anything else).
    let text = std::fs::read_to_string(tiny_config()).unwrap();
    fuzz_keys("configs/tiny.toml", |set| {
        let opts = geoaware::train::TrainOptions {
            config: Some(tiny_config()),
            overrides: vec![set],
            out: std::env::temp_dir().join("geoaware-never-written"),
            resume: false,
            quiet: true,
        };
        geoaware::train::resolve_config(&opts).map(|_| ()).map_err(|e| e.to_string())
    });
    let pose = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/pose.toml");
    fuzz_keys("configs/pose.toml", |set| {
        let sets = vec!["nvs_run=\"r\"".to_string(), set];
        geoaware::pose::train::PoseConfig::load(Some(&pose), &sets).map(|_| ()).map_err(|e| e.to_string())
    });
    let sweep = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/sweep_demo.toml");
    // (Tests run in the package's directory, where nvs_config's default is.)
    fuzz_keys("configs/sweep_demo.toml", |set| {
        let cfg: geoaware::sweep::SweepConfig =
            geoaware::config::load(Some(&sweep), &[set]).map_err(|e| e.to_string())?;
        cfg.validate().map_err(|e| e.to_string())
    });
    let Some(w) = world() else { return };
    // Broken config files through the binary.
    let d = scratch(w, "fuzz-config");
    for (what, body) in [
        ("truncated", text[..text.len() / 2].to_string()),
        ("not TOML", "[model\nsize = ".to_string()),
        ("an unknown key", format!("{text}\n[extra]\nx = 1\n")),
        ("binary", "\u{0}\u{1}\u{2}".to_string()),
    ] {
        let cfg = d.join("bad.toml");
        std::fs::write(&cfg, &body).unwrap();
        let o = run(&["train", "--config", s(&cfg), "--out", s(&d.join("run"))]);
        fails(&o, what, &["bad.toml"]);
    }
    fails(&run(&["train", "--config", s(&d), "--out", s(&d.join("run"))]), "a directory", &["is a directory"]);
    fails(&run(&["train", "--config", s(&d.join("none.toml")), "--out", s(&d.join("run"))]), "missing", &["none.toml"]);
}

#[test]
fn fuzz_numeric_arguments_name_the_argument() {
    let Some(w) = world() else { return };
    let d = scratch(w, "fuzz-args");
    let (run_dir, pose) = (s(&w.run), s(&w.pose));
    let out = d.join("o");
    let o = s(&out);
    let png = d.join("c.png");
    image::RgbImage::from_pixel(64, 64, image::Rgb([90, 120, 30])).save(&png).unwrap();
    let bad_numbers = ["-1", "abc", "1e400", "nan", "", "99999999999999999999999"];
    let mut cases: Vec<(Vec<String>, String)> = Vec::new();
    let strs = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
    // `--flag=value`, so that a negative number is the flag's value.
    for v in bad_numbers.iter().chain(&["0"]) {
        let eq = |flag: &str| format!("{flag}={v}");
        cases.push((strs(&["eval-nvs", "--run", run_dir, &eq("--stride")]), "--stride".into()));
        cases.push((strs(&["bench", "step", "--config", s(&tiny_config()), &eq("--steps")]), "--steps".into()));
        cases.push((strs(&["bench", "kernels", &eq("--reps")]), "--reps".into()));
        cases.push((strs(&["bench", "crops", &eq("--batches")]), "--batches".into()));
        cases.push((strs(&["bench", "crops", &eq("--batch")]), "--batch".into()));
        cases.push((strs(&["bench", "crops", &eq("--size")]), "--size".into()));
    }
    for v in bad_numbers {
        let f = format!("--sheet-frame={v}");
        cases.push((strs(&["studio", "--out", o, "--sheet-only", "--contact-sheet", o, &f]), "--sheet-frame".into()));
    }
    for flag in ["--yaw", "--pitch", "--roll"] {
        for v in ["abc", "nan", "inf", "1e300", "-400", "0,0", "10:0:5", "0:10:0", "0:10:-1", "0:1e9:1e-9", ",", "1:2"]
        {
            cases.push((
                strs(&["render", "--run", run_dir, "--image", "S9/walk/c0/1", flag, v, "--out", o]),
                flag.into(),
            ));
        }
    }
    for v in ["-0.5", "1.5", "nan", "abc", ""] {
        cases.push((
            strs(&[
                "render",
                "--run",
                run_dir,
                "--image",
                "S9/walk/c0/1",
                "--appearance",
                "S1/walk/c0/1",
                &format!("--blend={v}"),
                "--out",
                o,
            ]),
            "--blend".into(),
        ));
    }
    for v in
        ["S1:200%", "S1:-5%", "S1:abc%", "", "XX", "S1:0%", "S9", ",,", "all:nan%", "S1:10.5", "S1:0", "S1:99999999"]
    {
        cases.push((strs(&["train-pose", "--nvs", run_dir, &format!("--labels={v}"), "--out", o]), "label".into()));
    }
    for (img, want) in
        [("S9/walk/c0/99", "frame"), ("S9/walk/c7/1", "camera"), ("S9/nope/c0/1", "sequence"), ("a/b", "4 parts")]
    {
        cases.push((strs(&["predict", "--pose", pose, "--images", img, "--out", s(&d.join("p.json"))]), want.into()));
        cases.push((strs(&["render", "--run", run_dir, "--image", img, "--out", o]), want.into()));
    }
    cases.push((
        strs(&["predict", "--pose", pose, "--images", s(&png), "--out", s(&d.join("p.txt"))]),
        ".json or .npy".into(),
    ));
    for (set, key) in [
        ("train.steps=0", "train.steps"),
        ("train.lr=-1", "train.lr"),
        ("mlp.dropout=2", "mlp"),
        ("train.batch=0", "train"),
    ] {
        cases.push((strs(&["train-pose", "--nvs", run_dir, "--labels", "S1", "--out", o, "--set", set]), key.into()));
    }
    let before = snapshot(&w.dir.join("run"));
    for (args, want) in &cases {
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        let r = run(&a);
        fails(&r, &args.join(" "), &[want]);
    }
    unchanged(&before, &w.dir.join("run"), "the run");
    assert!(!out.exists(), "a refused command wrote {}", out.display());
}

#[test]
fn fuzz_user_files_name_the_file() {
    let Some(w) = world() else { return };
    let d = scratch(w, "fuzz-user");
    // PNG crops given to predict and render.
    let png = d.join("crop.png");
    image::RgbImage::from_fn(48, 48, |x, y| image::Rgb([(x * 5) as u8, (y * 5) as u8, 60])).save(&png).unwrap();
    let good = std::fs::read(&png).unwrap();
    let bad = d.join("bad.png");
    let before = snapshot(&w.run);
    for (what, bytes, must_fail) in mutants(&good, 99) {
        std::fs::write(&bad, &bytes).unwrap();
        let o = run(&["predict", "--pose", s(&w.pose), "--images", s(&bad), "--out", s(&d.join("p.json"))]);
        if must_fail || !o.status.success() {
            fails(&o, &format!("predict, crop {what}"), &["bad.png"]);
        }
        let o = run(&["render", "--run", s(&w.run), "--image", s(&bad), "--yaw", "0", "--out", s(&d.join("v"))]);
        if must_fail || !o.status.success() {
            fails(&o, &format!("render, crop {what}"), &["bad.png"]);
        }
        let o = run(&[
            "render",
            "--run",
            s(&w.run),
            "--image",
            "S9/walk/c0/1",
            "--background",
            s(&bad),
            "--yaw",
            "0",
            "--out",
            s(&d.join("v")),
        ]);
        if must_fail || !o.status.success() {
            fails(&o, &format!("render --background, {what}"), &["bad.png"]);
        }
    }
    unchanged(&before, &w.run, "the run");
    // Pose arrays given to eval.
    let gt = d.join("gt.npy");
    geoaware::data::format::write_npy_f32(&gt, &[3, 17, 3], &vec![1.5; 3 * 51]).unwrap();
    let good = std::fs::read(&gt).unwrap();
    let pred = d.join("pred.npy");
    for (what, bytes, must_fail) in mutants(&good, 7) {
        std::fs::write(&pred, &bytes).unwrap();
        let o = run(&["eval", "--pred", s(&pred), "--gt", s(&gt)]);
        if must_fail || !o.status.success() {
            fails(&o, &format!("eval, pred {what}"), &["pred.npy"]);
        }
    }
    for (shape, n) in
        [("(3, 17)", 51), ("(3, 16, 3)", 3 * 48), ("(0, 17, 3)", 0), ("(-3, 17, 3)", 153), ("(3, 17, 3", 153)]
    {
        std::fs::write(&pred, npy_with_shape(shape, n)).unwrap();
        fails(&run(&["eval", "--pred", s(&pred), "--gt", s(&gt)]), &format!("eval, shape {shape}"), &["pred"]);
    }
    let mut nan = good.clone();
    let at = nan.len() - 4;
    nan[at..].copy_from_slice(&f32::NAN.to_le_bytes());
    std::fs::write(&pred, &nan).unwrap();
    fails(&run(&["eval", "--pred", s(&pred), "--gt", s(&gt)]), "eval, a NaN", &["not a finite number"]);
    // Tables given to plot.
    let csv = d.join("t.csv");
    let png = d.join("t.png");
    for (what, body, want) in [
        ("a bad cell", "steps,a\n1,x\n", "line 2, column 'a'"),
        ("a short line", "steps,a\n1\n", "line 2"),
        ("binary", "\u{0}\u{ff}", "t.csv"),
    ] {
        std::fs::write(&csv, body).unwrap();
        let o = run(&["plot", "--csv", s(&csv), "--x", "steps", "--y", "a", "--out", s(&png)]);
        fails(&o, &format!("plot, {what}"), &["t.csv", want]);
    }
    std::fs::write(&csv, "steps,a\n1,2\n").unwrap();
    let o = run(&["plot", "--csv", s(&csv), "--x", "steps", "--y", "b", "--out", s(&png)]);
    fails(&o, "plot, an unknown column", &["no column 'b'"]);
    assert!(!png.exists());
    ok(&run(&["plot", "--csv", s(&csv), "--x", "steps", "--y", "a", "--out", s(&png)]), "plot");
    assert!(png.is_file());
    // Perceptual weights given to the trainer.
    let weights = d.join("weights.safetensors");
    for (what, bytes) in [("garbage", b"not a safetensors file at all".to_vec()), ("empty", Vec::new())] {
        std::fs::write(&weights, &bytes).unwrap();
        let set = format!("loss.perceptual_weights={}", toml_str(&weights));
        let o = train_tiny(&w.data, &d.join("run"), &[&set]);
        fails(&o, &format!("perceptual weights, {what}"), &["weights.safetensors"]);
    }
}

// ------------------------------------------------------------------------
// The reliability findings: one writer per directory, directories that say
// their kind, retries after a kill, plot's dropped points, assumed values
// said, errors that name the fix, frames a codec padded (r01 .. r09), then
// two writers on one run and a full disk.

/// A running `geoaware train` of configs/tiny.toml into `out` (`steps` steps).
fn spawn_train(data: &Path, out: &Path, steps: u32) -> std::process::Child {
    let root = format!("data.root={}", toml_str(data));
    Command::new(exe())
        .args(["train", "--config", s(&tiny_config()), "--out", s(out), "--set", &root])
        .args([
            "--set",
            &format!("train.steps={steps}"),
            "--set",
            "train.log_every=10",
            "--set",
            "train.preview_every=0",
        ])
        .args(["--set", "train.checkpoint_every=50"])
        .env("RUST_BACKTRACE", "0")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("the geoaware binary runs")
}

/// Waits (up to a minute) until `path` exists.
fn wait_for(path: &Path) {
    let t = std::time::Instant::now();
    while !path.exists() {
        assert!(t.elapsed().as_secs() < 60, "{} did not appear", path.display());
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

#[test]
fn r01_a_second_writer_of_a_run_is_refused_naming_the_holder() {
    let Some(w) = world() else { return };
    let d = scratch(w, "r01");
    let run_dir = d.join("run");
    let mut a = spawn_train(&w.data, &run_dir, 3000);
    // The config is written once the run is claimed.
    wait_for(&run_dir.join("config.toml"));
    let pid = a.id().to_string();
    for args in [
        vec!["train", "--out", s(&run_dir), "--resume", "--set", "train.steps=4000"],
        vec!["train", "--config", s(&tiny_config()), "--out", s(&run_dir)],
        vec!["eval-nvs", "--run", s(&run_dir)],
    ] {
        let r = run(&args);
        let err = fails(&r, &args.join(" "), &["is in use by PID", &pid, "wait for it or stop it"]);
        assert!(err.contains("train") && err.contains(s(&run_dir)), "the holder's command: {err}");
    }
    // Readers are not blocked: eval-nvs writing elsewhere reads the run meanwhile.
    let ckpt = run_dir.join("checkpoint.safetensors");
    wait_for(&ckpt);
    let r = run(&["eval-nvs", "--run", s(&run_dir), "--stride", "6", "--out", s(&d.join("e.json"))]);
    ok(&r, "a reader of a run being written");
    // A killed writer leaves no lock behind: the run resumes.
    let _ = a.kill();
    let _ = a.wait();
    let meta = safetensors::read_header(&ckpt).unwrap();
    let step: u64 = meta["step"].parse().unwrap();
    let r = run(&["train", "--out", s(&run_dir), "--resume", "--set", &format!("train.steps={}", step + 2)]);
    ok(&r, "resuming after the writer was killed");
}

#[test]
fn r02_a_directory_of_another_kind_is_refused_naming_both_kinds() {
    let Some(w) = world() else { return };
    let d = scratch(w, "r02");
    let (run_copy, pose_copy, data_copy) = (d.join("run"), d.join("pose"), d.join("data"));
    copy_dir(&w.run, &run_copy);
    copy_dir(&w.pose, &pose_copy);
    copy_dir(&w.data, &data_copy);
    let before: Vec<_> = [&run_copy, &pose_copy, &data_copy].iter().map(|p| snapshot(p)).collect();
    let (tiny, pjson, p2) = (tiny_config(), d.join("p.json"), d.join("p2"));
    let cases: Vec<(Vec<&str>, Vec<&str>)> = vec![
        (
            vec!["train-pose", "--nvs", s(&run_copy), "--labels", "S1", "--out", s(&run_copy)],
            vec!["is a stage-one run (made by geoaware train)", "writes a pose run"],
        ),
        (
            vec!["train", "--config", s(&tiny), "--out", s(&pose_copy)],
            vec!["is a pose run (made by geoaware train-pose)", "writes a stage-one run"],
        ),
        (vec!["train", "--config", s(&tiny), "--out", s(&data_copy)], vec!["is a dataset", "writes a stage-one run"]),
        (vec!["demo", "--out", s(&run_copy)], vec!["is a stage-one run", "writes a demo"]),
        (
            vec!["render", "--run", s(&run_copy), "--image", "S9/walk/c0/1", "--out", s(&pose_copy)],
            vec!["is a pose run", "writes a folder of novel views"],
        ),
        // Readers given the other kind say what they want.
        (
            vec!["eval", "--pose", s(&run_copy)],
            vec![
                "is a stage-one run (made by geoaware train)",
                "--pose wants a pose run (made by geoaware train-pose)",
            ],
        ),
        (
            vec!["predict", "--pose", s(&run_copy), "--images", "S9/walk/c0/1", "--out", s(&pjson)],
            vec!["--pose wants a pose run"],
        ),
        (
            vec!["train-pose", "--nvs", s(&pose_copy), "--labels", "S1", "--out", s(&p2)],
            vec!["is a pose run", "wants a stage-one run"],
        ),
        (vec!["eval-nvs", "--run", s(&pose_copy)], vec!["is a pose run", "--run wants a stage-one run"]),
    ];
    for (args, want) in &cases {
        let r = run(args);
        let err = fails(&r, &args.join(" "), want);
        assert!(!err.contains("unknown field"), "names the kinds, not a parse error: {err}");
    }
    for (p, b) in [&run_copy, &pose_copy, &data_copy].iter().zip(&before) {
        unchanged(b, p, "a refused writer");
    }
    assert!(!d.join("p2").exists() && !d.join("p.json").exists());
}

/// A JSON calibration of the world's fixture cameras (`width` x `height`).
fn fixture_calibration(dir: &Path, width: u32) -> PathBuf {
    let spec = FixtureSpec { cameras: 2, frames: 6, width: 64, height: 64, ..FixtureSpec::default() };
    let cams = fixture::cameras(&spec);
    let m: serde_json::Map<String, serde_json::Value> = cams
        .iter()
        .map(|c| {
            (c.name.clone(), serde_json::json!({"K": c.k, "R": c.r, "t": c.t, "width": width, "height": c.height}))
        })
        .collect();
    let p = dir.join("rig.json");
    std::fs::write(&p, serde_json::Value::Object(m).to_string()).unwrap();
    p
}

/// `geoaware import rig` of the cameras c0 and c1 (`PATH`: a video or a
/// frame folder) with `cal` into `out` as subject P1, then `extra`.
fn import_args(cal: &Path, c0: &Path, c1: &Path, out: &Path, extra: &[&str]) -> Vec<String> {
    let mut v: Vec<String> = ["import", "rig", "--calibration", s(cal)].iter().map(|x| x.to_string()).collect();
    v.extend(["--video".into(), format!("c0={}", s(c0)), "--video".into(), format!("c1={}", s(c1))]);
    v.extend(["--out", s(out), "--subject", "P1"].iter().map(|x| x.to_string()));
    v.extend(extra.iter().map(|x| x.to_string()));
    v
}

fn run_strings(args: &[String]) -> Output {
    run(&args.iter().map(String::as_str).collect::<Vec<_>>())
}

#[test]
fn r03_a_killed_import_does_not_block_its_retry() {
    let Some(w) = world() else { return };
    let d = scratch(w, "r03");
    let cal = fixture_calibration(&d, 64);
    let out = d.join("out");
    // What a killed import leaves: its staging folder, its process gone.
    std::fs::create_dir_all(out.join(".import-4000000000/P1/walk/c0")).unwrap();
    std::fs::write(out.join(".import-4000000000/P1/walk/c0/000000.png"), b"half").unwrap();
    let frames = w.data.join("S1/walk");
    let args = import_args(&cal, &frames.join("c0"), &frames.join("c1"), &out, &["--source-fps", "25"]);
    ok(&run_strings(&args), "the retry of a killed import");
    assert!(!out.join(".import-4000000000").exists(), "the stale staging folder is removed");
    ok(&run(&["validate", s(&out)]), "the imported dataset validates");
}

#[test]
fn r04_plot_says_what_it_drops_and_fails_with_nothing_to_draw() {
    let Some(w) = world() else { return };
    let d = scratch(w, "r04");
    let csv = d.join("t.csv");
    std::fs::write(&csv, "name,step,loss\nrun,0,1.0\nrun,10,nan\nrun,20,1e39\nrun,30,inf\nrun,40,0.5\n").unwrap();
    let png = d.join("t.png");
    let r = run(&["plot", "--csv", s(&csv), "--x", "step", "--y", "loss", "--log-x", "--out", s(&png)]);
    ok(&r, "a text column not plotted is not read");
    let all = text(&r);
    for want in ["4 of 5 points not drawn", "1 x <= 0 on the log x axis", "2 not finite", "1 beyond the range of f32"] {
        assert!(all.contains(want), "'{want}' in:\n{all}");
    }
    std::fs::write(&csv, "step,loss\n").unwrap();
    let r = run(&["plot", "--csv", s(&csv), "--x", "step", "--y", "loss", "--out", s(&d.join("u.png"))]);
    fails(&r, "a header only", &["no rows below the header"]);
    std::fs::write(&csv, "step,loss\n0,1\n-5,2\n").unwrap();
    let r = run(&["plot", "--csv", s(&csv), "--x", "step", "--y", "loss", "--log-x", "--out", s(&d.join("u.png"))]);
    fails(&r, "every x <= 0 on a log axis", &["nothing to draw", "x <= 0 on the log x axis"]);
    assert!(!d.join("u.png").exists());
}

#[test]
fn r05_the_wrong_kind_of_run_is_named() {
    // r02 covers the readers (eval --pose, predict --pose, train-pose --nvs,
    // eval-nvs --run); here the pose run given where a stage-one run is wanted
    // by render and probe.
    let Some(w) = world() else { return };
    let d = scratch(w, "r05");
    for args in [
        vec!["render", "--run", s(&w.pose), "--image", "S9/walk/c0/1", "--out", s(&d.join("v"))],
        vec!["probe", "--nvs", s(&w.pose), "--out", s(&d.join("p.json"))],
        vec!["latent", "--run", s(&w.pose), "--image", "S9/walk/c0/1", "--out", s(&d.join("l.ply"))],
    ] {
        let r = run(&args);
        let err = fails(&r, &args.join(" "), &["is a pose run (made by geoaware train-pose)", "stage-one run"]);
        assert!(!err.contains("unknown field"), "{err}");
    }
    // ... and a stage-one run where probe --baseline wants a pose run.
    let out = d.join("b.json");
    let args = ["probe", "--baseline", s(&w.run), "--out", s(&out)];
    let r = run(&args);
    fails(&r, &args.join(" "), &["is a stage-one run", "--baseline wants a pose run"]);
    assert!(std::fs::read_dir(&d).unwrap().next().is_none(), "nothing written");
}

#[test]
fn r06_frame_folders_without_a_frame_rate_are_said_to_be_assumed() {
    let Some(w) = world() else { return };
    let d = scratch(w, "r06");
    let cal = fixture_calibration(&d, 64);
    let frames = w.data.join("S1/walk");
    let base = |out: &Path| import_args(&cal, &frames.join("c0"), &frames.join("c1"), out, &[]);
    let a = base(&d.join("a"));
    let r = run_strings(&a);
    ok(&r, "frame folders without --source-fps");
    let all = text(&r);
    assert_eq!(all.matches("frame folders have no frame rate").count(), 1, "said once:\n{all}");
    assert!(all.contains("taken as 25 fps") && all.contains("--source-fps"), "{all}");
    let mut b = base(&d.join("b"));
    b.extend(["--source-fps".to_string(), "25".to_string()]);
    let r = run_strings(&b);
    ok(&r, "with --source-fps");
    assert!(!text(&r).contains("no frame rate"), "no assumption to say:\n{}", text(&r));
}

#[test]
fn r07_os_errors_name_the_path_and_the_fix() {
    let Some(w) = world() else { return };
    let d = scratch(w, "r07");
    let afile = d.join("afile");
    std::fs::write(&afile, "x").unwrap();
    // A file where a directory is wanted.
    let r = run(&["train", "--config", s(&tiny_config()), "--out", s(&afile.join("run"))]);
    let err = fails(&r, "--out under a file", &["a part of this path is a file, not a directory"]);
    assert!(!err.contains(".tmp"), "names the user's path, not a temporary file: {err}");
    let r = run(&["render", "--run", s(&w.run), "--image", "S9/walk/c0/1", "--out", s(&afile)]);
    fails(&r, "render --out a file", &[s(&afile), "exists already: move it away or choose another name"]);
    let r = run(&["sweep", "--out", s(&afile)]);
    fails(&r, "sweep --out a file", &[s(&afile), "exists already"]);
    // A directory where a file is wanted.
    let dir_json = d.join("poses.json");
    std::fs::create_dir_all(&dir_json).unwrap();
    let r = run(&["predict", "--pose", s(&w.pose), "--images", "S9/walk/c0/1", "--out", s(&dir_json)]);
    let err = fails(&r, "predict --out a directory", &[s(&dir_json), "this is a directory, not a file"]);
    assert!(!err.contains(".tmp"), "{err}");
    // A read-only directory (root may write anyway: then nothing to check).
    let ro = d.join("ro");
    std::fs::create_dir_all(&ro).unwrap();
    let mut perm = std::fs::metadata(&ro).unwrap().permissions();
    perm.set_readonly(true);
    std::fs::set_permissions(&ro, perm).unwrap();
    let probe = std::fs::write(ro.join("probe"), "x").is_err();
    if probe {
        let csv = d.join("t.csv");
        std::fs::write(&csv, "a,b\n1,2\n").unwrap();
        let r = run(&["plot", "--csv", s(&csv), "--x", "a", "--y", "b", "--out", s(&ro.join("t.png"))]);
        fails(&r, "a read-only --out", &["permission denied", "writable"]);
    }
    let mut perm = std::fs::metadata(&ro).unwrap().permissions();
    #[allow(clippy::permissions_set_readonly_false)]
    perm.set_readonly(false);
    std::fs::set_permissions(&ro, perm).unwrap();
}

#[test]
fn r08_messages_name_the_real_problem() {
    let Some(w) = world() else { return };
    let d = scratch(w, "r08");
    // A sequence folder that is a symbolic-link loop.
    let ds = d.join("data");
    copy_dir(&w.data, &ds);
    std::fs::remove_dir_all(ds.join("S9/walk")).unwrap();
    #[cfg(unix)]
    std::os::unix::fs::symlink(ds.join("S9/walk"), ds.join("S9/walk")).unwrap();
    let r = run(&["validate", s(&ds)]);
    let err = fails(&r, "a link loop", &["cannot be opened"]);
    assert!(!err.contains("missing"), "{err}");
    // A root path far too long.
    let long = d.join("x".repeat(300)).join("y".repeat(300));
    let r = run(&["validate", s(&long)]);
    fails(&r, "a long path", &["File name too long"]);
    // A calibration TOML with nan.
    let toml = d.join("rig.toml");
    std::fs::write(
        &toml,
        "[cam_0]\nname = \"c0\"\nsize = [64, 64]\nmatrix = [[nan, 0, 32], [0, 50, 32], [0, 0, 1]]\n\
        distortions = [0, 0, 0, 0]\nrotation = [0, 0, 0]\ntranslation = [0, 0, 3000]\n",
    )
    .unwrap();
    let r = run(&[
        "import",
        "rig",
        "--calibration",
        s(&toml),
        "--video",
        s(&w.data.join("S1/walk/c0")),
        "--out",
        s(&d.join("o")),
        "--subject",
        "P1",
    ]);
    let err = fails(&r, "nan in a calibration", &["cam_0.matrix[0][0] is NaN", "finite"]);
    assert!(!err.contains("got null"), "{err}");
    // A zero-byte video.
    let cal = fixture_calibration(&d, 64);
    let empty = d.join("c0.mp4");
    std::fs::write(&empty, b"").unwrap();
    let r = run(&[
        "import",
        "rig",
        "--calibration",
        s(&cal),
        "--video",
        &format!("c0={}", s(&empty)),
        "--video",
        &format!("c1={}", s(&w.data.join("S1/walk/c1"))),
        "--out",
        s(&d.join("o2")),
        "--subject",
        "P1",
    ]);
    let err = fails(&r, "an empty video", &["is empty (0 bytes)"]);
    assert_eq!(err.lines().filter(|l| l.starts_with("error:")).count(), 1, "{err}");
    // A checkpoint of another format.
    let run_copy = d.join("run");
    copy_dir(&w.run, &run_copy);
    edit_safetensors(&run_copy.join("checkpoint.safetensors"), |st| {
        st.metadata.insert("format".into(), "other".into());
    });
    let r = run(&["eval-nvs", "--run", s(&run_copy), "--out", s(&d.join("e.json"))]);
    let err = fails(&r, "another format", &["its metadata 'format' is 'other'"]);
    assert!(!err.contains("Some(") && !err.contains("None"), "{err}");
}

#[test]
fn r09_frames_a_codec_padded_are_aligned_with_their_calibration() {
    let Some(w) = world() else { return };
    if !common::have_ffmpeg() {
        return;
    }
    let d = scratch(w, "r09");
    // c0 as a video 8 px narrower than its calibration's 64 (as 1080 against 1088).
    let video = d.join("c0.mp4");
    let st = Command::new(geoaware::import::video::ffmpeg_program())
        .args(["-v", "error", "-y", "-framerate", "25", "-i"])
        .arg(w.data.join("S1/walk/c0/%06d.png"))
        .args(["-vf", "crop=56:64:0:0", "-c:v", "libx264", "-pix_fmt", "yuv444p", "-crf", "10"])
        .arg(&video)
        .status()
        .unwrap();
    assert!(st.success());
    let cal = fixture_calibration(&d, 64);
    let c1 = w.data.join("S1/walk/c1");
    let args = |out: &Path, extra: &[&str]| {
        let mut e = vec!["--source-fps", "25"];
        e.extend(extra);
        import_args(&cal, &video, &c1, out, &e)
    };
    let a = args(&d.join("a"), &[]);
    let r = run_strings(&a);
    ok(&r, "8 px off the calibration");
    let all = text(&r);
    assert!(
        all.contains("camera 'c0': frames are 56x64, the calibration's image 64x64")
            && all.contains("padded by 8 px at the right"),
        "{all}"
    );
    ok(&run(&["validate", s(&d.join("a"))]), "the aligned import validates");
    let seq = std::fs::read_dir(d.join("a/P1")).unwrap().flatten().next().unwrap().path();
    let frame = image::open(seq.join("c0/000000.png")).unwrap();
    assert_eq!((frame.width(), frame.height()), (64, 64), "frames at the calibration's size");
    let b = args(&d.join("b"), &["--frame-align", "off"]);
    let r = run_strings(&b);
    fails(&r, "--frame-align off", &["frames are 56x64 but the calibration of camera 'c0' says 64x64"]);
    // More than a codec's block (16 px) stays an error.
    let cal40 = fixture_calibration(&d, 80);
    let mut c = args(&d.join("c"), &[]);
    c[3] = s(&cal40).to_string();
    let r = run_strings(&c);
    fails(&r, "24 px off", &["but the calibration of camera 'c0' says 80x64"]);
}

#[test]
fn two_writers_on_one_run_the_second_refused_the_first_as_a_lone_run() {
    let Some(w) = world() else { return };
    let d = scratch(w, "two-writers");
    let (shared, lone) = (d.join("shared"), d.join("lone"));
    let mut a = spawn_train(&w.data, &shared, 400);
    wait_for(&shared.join("config.toml"));
    // The same command again, and a resume, while the first trains.
    let root = format!("data.root={}", toml_str(&w.data));
    let again = run(&["train", "--config", s(&tiny_config()), "--out", s(&shared), "--set", &root]);
    let resume = run(&["train", "--out", s(&shared), "--resume", "--set", "train.steps=800"]);
    let status = a.wait().unwrap();
    assert!(status.success(), "the first writer finished");
    fails(&again, "a second fresh writer", &["is in use by PID"]);
    fails(&resume, "a second writer resuming", &["is in use by PID"]);
    let mut b = spawn_train(&w.data, &lone, 400);
    assert!(b.wait().unwrap().success());
    let st = |p: &Path| safetensors::read(&p.join("checkpoint.safetensors")).unwrap().tensors;
    assert!(st(&shared) == st(&lone), "the first writer's checkpoint equals a lone run's");
    let losses = |p: &Path| -> Vec<(u64, String)> {
        std::fs::read_to_string(p.join("log.jsonl"))
            .unwrap()
            .lines()
            .map(|l| {
                let v: serde_json::Value = serde_json::from_str(l).unwrap();
                (v["step"].as_u64().unwrap(), v["loss"].to_string())
            })
            .collect()
    };
    assert_eq!(losses(&shared), losses(&lone), "its log equals a lone run's");
    assert_eq!(losses(&shared).len(), 40);
}

#[test]
fn a_full_disk_loses_nothing_already_written_and_names_the_fix() {
    let Some(w) = world() else { return };
    let d = scratch(w, "full-disk");
    let mnt = d.join("small");
    std::fs::create_dir_all(&mnt).unwrap();
    let mounted = Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=4m", "tmpfs"])
        .arg(&mnt)
        .status()
        .is_ok_and(|s| s.success());
    if !mounted {
        assert!(std::env::var("REQUIRE_TMPFS").map_or(true, |v| v != "1"), "REQUIRE_TMPFS=1 but tmpfs did not mount");
        eprintln!("skipping: this machine does not allow mounting a tmpfs");
        return;
    }
    let umount = || {
        let _ = Command::new("umount").arg(&mnt).status();
    };
    // A run trained there until the disk fills.
    let run_dir = mnt.join("run");
    copy_dir(&w.run, &run_dir);
    let before = snapshot(&run_dir);
    let filler = mnt.join("filler");
    let free = (4 << 20) - before.values().map(|v| v.len().next_multiple_of(4096)).sum::<usize>();
    let _ = std::fs::write(&filler, vec![0u8; free.saturating_sub(4096)]);
    let r = run(&[
        "train",
        "--out",
        s(&run_dir),
        "--resume",
        "--set",
        "train.steps=8",
        "--set",
        "train.checkpoint_every=2",
    ]);
    let all = text(&r);
    umount_check(&all, &r);
    // What was written before stays whole: the old checkpoint loads.
    let ok_ckpt = safetensors::read(&run_dir.join("checkpoint.safetensors")).is_ok();
    let leftovers: Vec<_> = std::fs::read_dir(&run_dir)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".tmp"))
        .collect();
    // The studio on a full disk names the disk, not its writer thread.
    let r = run(&["studio", "--out", s(&mnt.join("studio")), "--set", "frames_per_action=40"]);
    let all = text(&r);
    umount();
    assert!(ok_ckpt, "the checkpoint is whole");
    assert!(leftovers.is_empty(), "no temporary file is left: {leftovers:?}");
    fails(&r, "the studio on a full disk", &["the disk is full"]);
    assert!(!all.contains("the PNG writer stopped"), "{all}");
    // A read-only file system.
    let ro = d.join("ro");
    std::fs::create_dir_all(&ro).unwrap();
    let mounted = Command::new("mount")
        .args(["-t", "tmpfs", "-o", "ro,size=64k", "tmpfs"])
        .arg(&ro)
        .status()
        .is_ok_and(|s| s.success());
    assert!(mounted, "a read-only tmpfs mounts where a tmpfs did");
    let csv = d.join("t.csv");
    std::fs::write(&csv, "a,b\n1,2\n").unwrap();
    let r = run(&["plot", "--csv", s(&csv), "--x", "a", "--y", "b", "--out", s(&ro.join("t.png"))]);
    let _ = Command::new("umount").arg(&ro).status();
    let err = fails(
        &r,
        "a read-only --out",
        &[s(&ro.join("t.png")), "read-only file system: give an --out on a writable disk"],
    );
    assert!(!err.contains(".tmp"), "{err}");
}

/// The full-disk run's output: a clean refusal naming the disk and the fix.
#[track_caller]
fn umount_check(all: &str, r: &Output) {
    assert_eq!(r.status.code(), Some(1), "{all}");
    assert!(!all.contains("panicked"), "{all}");
    assert!(all.contains("the disk is full") && all.contains("give another --out"), "{all}");
    assert!(!all.contains(".tmp"), "names the user's file, not a temporary one: {all}");
}
