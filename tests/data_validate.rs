//! The dataset validator: a good fixture passes; each kind of broken dataset is
//! rejected with a problem naming the file and the field; several problems
//! are all reported; garbage never panics; the CLI exits non-zero.

use std::path::{Path, PathBuf};

use geoaware::data::fixture::{self, FixtureSpec};
use geoaware::data::format;
use geoaware::data::validate::{validate, validate_with, Report, ValidateOptions};

/// A fresh valid dataset: S1 (train) and S9 (test), 2 cameras, 3 frames, 40x32.
fn good(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("geoaware-test-validate-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let spec = FixtureSpec { cameras: 2, frames: 3, width: 40, height: 32, ..FixtureSpec::default() };
    fixture::write(&dir, &spec).unwrap();
    dir
}

fn seq(dir: &Path) -> PathBuf {
    dir.join("S1").join("walk")
}

fn edit_json(path: &Path, f: impl FnOnce(&mut serde_json::Value)) {
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    f(&mut v);
    std::fs::write(path, serde_json::to_string_pretty(&v).unwrap()).unwrap();
}

/// Asserts a problem whose file ends with `file` and whose field contains
/// `field` (and whose message contains `msg`); returns the report's text.
#[track_caller]
fn expect(r: &Report, file: &str, field: &str, msg: &str) {
    assert!(!r.ok(), "expected problems, got none: {}", r.summary());
    let hit = r
        .problems
        .iter()
        .any(|p| p.file.replace('\\', "/").ends_with(file) && p.field.contains(field) && p.message.contains(msg));
    let all: Vec<String> = r.problems.iter().map(|p| p.to_string()).collect();
    assert!(hit, "no problem with file *{file}, field ~{field}, message ~{msg}; got:\n{}", all.join("\n"));
}

fn done(dir: PathBuf) {
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_good_dataset_passes() {
    let dir = good("good");
    let r = validate(&dir);
    assert!(r.ok(), "{:?}", r.problems);
    assert_eq!((r.subjects, r.sequences, r.cameras, r.frames), (2, 2, 4, 6));
    assert_eq!(r.images, 2 * 2 * (3 + 1));
    assert!(r.summary().contains("OK"));
    done(dir);
}

#[test]
fn bad_rotation_is_rejected() {
    let dir = good("bad-r");
    edit_json(&seq(&dir).join("cameras.json"), |v| {
        v[0]["R"][0][0] = serde_json::json!(v[0]["R"][0][0].as_f64().unwrap() * 1.01);
        // Camera 1: a reflection (orthonormal, det -1).
        let row = v[1]["R"][2].clone();
        v[1]["R"][2] =
            serde_json::json!(row.as_array().unwrap().iter().map(|x| -x.as_f64().unwrap()).collect::<Vec<_>>());
    });
    let r = validate(&dir);
    expect(&r, "S1/walk/cameras.json", "[0].R", "orthonormal");
    expect(&r, "S1/walk/cameras.json", "[1].R", "det");
    done(dir);
}

#[test]
fn bad_intrinsics_and_size_are_rejected() {
    let dir = good("bad-k");
    edit_json(&seq(&dir).join("cameras.json"), |v| {
        v[0]["K"][1][0] = serde_json::json!(3.0);
        v[1]["K"][1][1] = serde_json::json!(-10.0);
    });
    edit_json(&dir.join("S9/walk/cameras.json"), |v| v[0]["width"] = serde_json::json!(0));
    let r = validate(&dir);
    expect(&r, "S1/walk/cameras.json", "[0].K", "upper-triangular");
    expect(&r, "S1/walk/cameras.json", "[1].K", "positive");
    expect(&r, "S9/walk/cameras.json", "[0].width", "positive");
    done(dir);
}

#[test]
fn missing_frame_is_rejected() {
    let dir = good("missing-frame");
    std::fs::remove_file(seq(&dir).join("c1/000001.png")).unwrap();
    let r = validate(&dir);
    expect(&r, "S1/walk/c1/000001.png", "frames", "missing frame");
    assert_eq!(r.problems.len(), 1, "{:?}", r.problems);
    done(dir);
}

#[test]
fn extra_frame_is_rejected() {
    let dir = good("extra-frame");
    std::fs::copy(seq(&dir).join("c0/000000.png"), seq(&dir).join("c0/000003.png")).unwrap();
    std::fs::copy(seq(&dir).join("c0/000000.png"), seq(&dir).join("c0/0004.png")).unwrap();
    let r = validate(&dir);
    expect(&r, "S1/walk/c0/000003.png", "frames", "extra image");
    expect(&r, "S1/walk/c0/0004.png", "frames", "extra image");
    done(dir);
}

#[test]
fn frame_count_mismatch_is_rejected() {
    // poses.npy with 2 poses for 3 frames.
    let dir = good("count");
    let p = seq(&dir).join("poses.npy");
    let (_, data) = format::read_npy_f32(&p).unwrap();
    format::write_npy_f32(&p, &[2, 17, 3], &data[..2 * 51]).unwrap();
    let r = validate(&dir);
    expect(&r, "S1/walk/poses.npy", "shape", "2 poses but dataset.json's frames = 3");
    // A wrong shape.
    format::write_npy_f32(&p, &[3, 51], &data).unwrap();
    expect(&validate(&dir), "S1/walk/poses.npy", "shape", "[F, 17, 3]");
    // dataset.json claims 4 frames: frame 000003 is missing for each camera, poses too few.
    format::write_npy_f32(&p, &[3, 17, 3], &data).unwrap();
    edit_json(&dir.join("dataset.json"), |v| v["sequences"][0]["frames"] = serde_json::json!(4));
    let r = validate(&dir);
    expect(&r, "S1/walk/c0/000003.png", "frames", "missing");
    expect(&r, "S1/walk/c1/000003.png", "frames", "missing");
    expect(&r, "S1/walk/poses.npy", "shape", "3 poses");
    done(dir);
}

#[test]
fn wrong_image_size_is_rejected() {
    let dir = good("size");
    let bytes = fixture::png_bytes(20, 32, &vec![9u8; 20 * 32 * 3]).unwrap();
    std::fs::write(seq(&dir).join("c0/000002.png"), bytes).unwrap();
    let r = validate(&dir);
    expect(&r, "S1/walk/c0/000002.png", "size", "20x32");
    // Header-only mode sees sizes too.
    expect(&validate_with(&dir, &ValidateOptions { decode: false }), "c0/000002.png", "size", "40x32");
    done(dir);
}

#[test]
fn nan_pose_is_rejected() {
    let dir = good("nan");
    let p = dir.join("S9/walk/poses.npy");
    let (shape, mut data) = format::read_npy_f32(&p).unwrap();
    data[51 + 5 * 3 + 2] = f32::NAN;
    data[2 * 51] = f32::INFINITY;
    format::write_npy_f32(&p, &shape, &data).unwrap();
    let r = validate(&dir);
    expect(&r, "S9/walk/poses.npy", "[1][5][2]", "2 non-finite");
    done(dir);
}

#[test]
fn unreadable_png_is_rejected() {
    let dir = good("png");
    std::fs::write(seq(&dir).join("c1/000000.png"), b"not a png at all").unwrap();
    let full = std::fs::read(seq(&dir).join("c1/000002.png")).unwrap();
    std::fs::write(seq(&dir).join("c1/000002.png"), &full[..full.len() / 2]).unwrap();
    let r = validate(&dir);
    expect(&r, "S1/walk/c1/000000.png", "(png)", "unreadable PNG");
    expect(&r, "S1/walk/c1/000002.png", "(png)", "unreadable PNG");
    done(dir);
}

#[test]
fn missing_background_is_rejected() {
    let dir = good("bg");
    std::fs::remove_file(dir.join("S9/walk/c1/background.png")).unwrap();
    expect(&validate(&dir), "S9/walk/c1/background.png", "background", "no background");
    done(dir);
}

#[test]
fn bad_dataset_json_is_rejected() {
    let dir = good("info");
    let p = dir.join("dataset.json");
    let text = std::fs::read_to_string(&p).unwrap();
    std::fs::write(&p, &text[..text.len() / 2]).unwrap();
    expect(&validate(&dir), "dataset.json", "(parse)", "cannot parse");
    std::fs::write(&p, &text).unwrap();
    edit_json(&p, |v| {
        v["format"] = serde_json::json!("h36m-raw");
        v["version"] = serde_json::json!(7);
        v["units"] = serde_json::json!("m");
        v["sequences"][1]["name"] = serde_json::json!("run");
        v["subjects"][0]["split"] = serde_json::json!("val");
    });
    let r = validate(&dir);
    expect(&r, "dataset.json", "format", "not a known format");
    expect(&r, "dataset.json", "version", "7");
    expect(&r, "dataset.json", "units", "mm");
    expect(&r, "S9/run", "sequences[1]", "sequence directory does not exist");
    expect(&r, "dataset.json", "subjects[0].split", "train");
    // Unknown field.
    edit_json(&p, |v| v["colour"] = serde_json::json!("red"));
    expect(&validate(&dir), "dataset.json", "(parse)", "colour");
    std::fs::remove_file(&p).unwrap();
    expect(&validate(&dir), "dataset.json", "(file)", "missing");
    done(dir);
}

#[test]
fn every_problem_is_reported() {
    let dir = good("many");
    std::fs::remove_file(seq(&dir).join("c1/000001.png")).unwrap();
    std::fs::remove_file(dir.join("S9/walk/c0/background.png")).unwrap();
    edit_json(&dir.join("S9/walk/cameras.json"), |v| v[1]["R"][1][1] = serde_json::json!(2.0));
    std::fs::write(seq(&dir).join("c0/000002.png"), b"junk").unwrap();
    let r = validate(&dir);
    expect(&r, "S1/walk/c1/000001.png", "frames", "missing");
    expect(&r, "S9/walk/c0/background.png", "background", "");
    expect(&r, "S9/walk/cameras.json", "[1].R", "");
    expect(&r, "S1/walk/c0/000002.png", "(png)", "");
    assert!(r.problems.len() >= 4);
    done(dir);
}

#[test]
fn garbage_never_panics() {
    let dir = good("garbage");
    std::fs::write(seq(&dir).join("cameras.json"), "[{}]").unwrap();
    std::fs::write(seq(&dir).join("poses.npy"), b"\x93NUMPY\x01\x00\xff\xff{'descr'").unwrap();
    std::fs::write(dir.join("S9/walk/boxes.json"), "{\"c0\": [[1, 2, 0, 5]]}").unwrap();
    std::fs::write(dir.join("S9/walk/poses.npy"), b"").unwrap();
    let r = validate(&dir);
    expect(&r, "S1/walk/cameras.json", "(parse)", "missing field");
    expect(&r, "S1/walk/poses.npy", "(parse)", "");
    expect(&r, "S9/walk/poses.npy", "(parse)", "");
    expect(&r, "S9/walk/boxes.json", "c1", "no boxes");
    expect(&r, "S9/walk/boxes.json", "c0[0]", "x0 < x1");
    let r = validate(&dir.join("nowhere"));
    assert!(!r.ok());
    done(dir);
}

#[test]
fn the_cli_exits_non_zero_and_names_the_file() {
    let dir = good("cli");
    let exe = env!("CARGO_BIN_EXE_geoaware");
    let out = std::process::Command::new(exe).arg("validate").arg(&dir).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stdout));
    std::fs::remove_file(seq(&dir).join("c0/000001.png")).unwrap();
    let out = std::process::Command::new(exe).args(["validate", "--quick"]).arg(&dir).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(!out.status.success());
    assert!(text.contains("c0/000001.png: frames: missing frame"), "{text}");
    assert!(text.contains("INVALID"), "{text}");
    assert!(String::from_utf8_lossy(&out.stderr).starts_with("error:"));
    done(dir);
}
