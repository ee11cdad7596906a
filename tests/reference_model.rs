//! The reference model shipped in `models/studio_large` (a stage-one run of
//! `configs/demo.toml` with the L2 pixel loss, trained on the studio of the
//! paper's order, exported without the optimizer's state): it loads on a
//! fresh clone, draws held-out people of the default studio capture better
//! than the target camera's mean crop (PSNR and silhouette), and the
//! commands that read a run (`render`, `latent`, `train-pose`, `predict`)
//! work on it without any training of stage one.

mod common;
use common::*;
use std::path::{Path, PathBuf};
use std::process::Command;

fn model() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("models/studio_large")
}

/// The default studio capture cut down to one training and one held-out
/// subject (S9, the default capture's first test subject, the same person)
/// and one action.
fn small_capture(gpu: &geoaware::gpu::Gpu, dir: &Path) -> PathBuf {
    let data = dir.join("data");
    let set: Vec<String> =
        ["frames_per_action=16", "subjects=[\"S1\",\"S9\"]", "test_subjects=[\"S9\"]", "actions=[\"walking\"]"]
            .iter()
            .map(|s| s.to_string())
            .collect();
    let cfg: geoaware::studio::config::StudioConfig = geoaware::config::load(None, &set).unwrap();
    geoaware::studio::run_studio(gpu, &cfg, &data, None, false, false).unwrap();
    data
}

fn run_ok(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_geoaware")).args(args).output().expect("geoaware runs");
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "geoaware {args:?} failed:\n{text}");
    text
}

#[test]
fn the_reference_model_draws_held_out_people_and_every_reader_takes_it() {
    let Some(gpu) = gpu() else { return };
    let model = model();
    // A weights-only checkpoint of the long run, loaded and checked as every reader does.
    let (_, _, step) = geoaware::run::load_run(gpu, &model).unwrap();
    assert!(step >= 30_000, "models/studio_large is at step {step}, below the 30,000 it is documented with");
    let bytes = std::fs::metadata(model.join("checkpoint.safetensors")).unwrap().len();
    assert!(bytes < 25 << 20, "models/studio_large/checkpoint.safetensors is {bytes} bytes");

    let dir = std::env::temp_dir().join(format!("geoaware-reference-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let data = small_capture(gpu, &dir);

    // Novel views of the held-out person: every frame, every camera pair.
    let r = geoaware::eval::eval_nvs(gpu, &model, Some(&data), 1, geoaware::eval::EvalSplit::Test, false, false, true)
        .unwrap();
    eprintln!(
        "reference model on {} pairs: PSNR {:.2} dB (mean crop {:.2}), silhouette IoU {:.3} (mean crop {:.3})",
        r.images,
        r.psnr,
        r.baseline_mean_psnr,
        r.silhouette_iou.unwrap_or(f64::NAN),
        r.baseline_mean_silhouette_iou.unwrap_or(f64::NAN)
    );
    assert_eq!(r.step, step);
    assert!(r.images >= 100, "{} pairs", r.images);
    assert!(
        r.psnr > r.baseline_mean_psnr + 1.5,
        "PSNR {:.2} dB, the mean crop's {:.2}: the model should be well above it",
        r.psnr,
        r.baseline_mean_psnr
    );
    let (iou, iou_mean) = (r.silhouette_iou.unwrap(), r.baseline_mean_silhouette_iou.unwrap());
    assert!(iou > iou_mean + 0.15, "silhouette IoU {iou:.3}, the mean crop's {iou_mean:.3}");
    // The same model untrained draws no person: the weights are what makes the figure.
    let u = geoaware::eval::eval_nvs(gpu, &model, Some(&data), 4, geoaware::eval::EvalSplit::Test, false, true, true)
        .unwrap();
    eprintln!("untrained: PSNR {:.2} dB", u.psnr);
    assert!(u.psnr < r.psnr - 2.0, "untrained {:.2} dB against trained {:.2}", u.psnr, r.psnr);

    // The command line on the model folder as a fresh clone has it: the
    // config's data.root (the training machine's dataset) names no folder
    // there, so every dataset reference must come from --data / data_root.
    let copy = dir.join("model");
    std::fs::create_dir(&copy).unwrap();
    for e in std::fs::read_dir(&model).unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, copy.join(p.file_name().unwrap())).unwrap();
    }
    let config = std::fs::read_to_string(copy.join("config.toml")).unwrap();
    let root_line = config.lines().find(|l| l.starts_with("root = ")).expect("data.root in the model's config");
    std::fs::write(copy.join("config.toml"), config.replace(root_line, "root = \"/nonexistent/studio_large\""))
        .unwrap();
    let (m, d) = (copy.to_str().unwrap(), data.to_str().unwrap());
    let views = dir.join("views");
    run_ok(&[
        "render",
        "--run",
        m,
        "--data",
        d,
        "--image",
        "S9/walking/cam0/8",
        "--yaw",
        "0,90",
        "--out",
        views.to_str().unwrap(),
    ]);
    assert!(views.join("sheet.png").is_file() && views.join("turntable.gif").is_file());
    let ply = dir.join("latent.ply");
    run_ok(&["latent", "--run", m, "--data", d, "--image", "S9/walking/cam1/8", "--out", ply.to_str().unwrap()]);
    let text = std::fs::read_to_string(&ply).unwrap();
    assert!(text.starts_with("ply") && text.contains("element vertex 200"), "{}", &text[..text.len().min(200)]);
    let pose = dir.join("pose");
    let root = format!("data_root=\"{d}\"");
    run_ok(&[
        "train-pose",
        "--nvs",
        m,
        "--labels",
        "S1",
        "--config",
        concat!(env!("CARGO_MANIFEST_DIR"), "/configs/pose.toml"),
        "--set",
        &root,
        "--set",
        "train.steps=30",
        "--out",
        pose.to_str().unwrap(),
    ]);
    let poses = dir.join("poses.json");
    run_ok(&[
        "predict",
        "--pose",
        pose.to_str().unwrap(),
        "--images",
        "S9/walking/cam0/8",
        "S9/walking/cam2/8",
        "--out",
        poses.to_str().unwrap(),
    ]);
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&poses).unwrap()).unwrap();
    assert!(v.to_string().contains("S9/walking/cam2/8"), "{v}");
    let _ = std::fs::remove_dir_all(&dir);
}
