//! Novel-view rendering (src/render.rs) and the latent commands on a run of
//! the tiny config trained on a small studio capture: outputs exist and
//! differ across angles; background swaps; the latent as PLY; angle lists;
//! errors; `geoaware export` of the run (the same views, no resume).

mod common;
use common::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use geoaware::train::{self, TrainOptions};
use geoaware::views::{self, parse_angles, RenderArgs};

/// A small studio capture (3 subjects, one action) and a tiny run trained on
/// it, made once per test process.
fn trained_run() -> Option<&'static PathBuf> {
    static RUN: OnceLock<Option<PathBuf>> = OnceLock::new();
    RUN.get_or_init(|| {
        let gpu = gpu()?;
        let dir = std::env::temp_dir().join(format!("geoaware-render-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let data = dir.join("data");
        let set: Vec<String> = [
            "width=96",
            "height=96",
            "frames_per_action=12",
            "subjects=[\"S1\",\"S5\",\"S9\"]",
            "test_subjects=[\"S9\"]",
            "actions=[\"walking\"]",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        let cfg: geoaware::studio::config::StudioConfig = geoaware::config::load(None, &set).unwrap();
        geoaware::studio::run_studio(gpu, &cfg, &data, None, false, false).unwrap();
        let run = dir.join("run");
        let o = TrainOptions {
            config: Some(Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/tiny.toml")),
            overrides: vec![
                format!("data.root={}", data.display()),
                "train.steps=300".into(),
                "train.log_every=50".into(),
                "train.preview_every=0".into(),
                "train.checkpoint_every=0".into(),
                "batch.size=8".into(),
            ],
            out: run.clone(),
            resume: false,
            quiet: true,
        };
        train::train(gpu, &o).unwrap();
        Some(run)
    })
    .as_ref()
}

fn args(run: &Path, out: &str) -> RenderArgs {
    RenderArgs {
        run: run.to_path_buf(),
        image: "S9/walking/cam0/6".into(),
        blend: 1.0,
        out: run.parent().unwrap().join(out),
        ..Default::default()
    }
}

fn mean_abs(a: &[f32], b: &[f32]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs() as f64).sum::<f64>() / a.len() as f64
}

#[test]
fn angle_lists_and_ranges() {
    assert_eq!(parse_angles("0,90,180").unwrap(), vec![0.0, 90.0, 180.0]);
    assert_eq!(parse_angles("0:360:90").unwrap(), vec![0.0, 90.0, 180.0, 270.0]);
    assert_eq!(parse_angles("-30, 10:30:10").unwrap(), vec![-30.0, 10.0, 20.0]);
    for bad in ["", "a", "0:10", "10:0:5", "0:10:0", "0:1e9:0.001"] {
        assert!(parse_angles(bad).is_err(), "{bad:?} should be rejected");
    }
}

#[test]
fn views_exist_and_differ_across_angles() {
    let Some(run) = trained_run() else { return };
    let gpu = gpu().unwrap();
    let a = RenderArgs { yaw: Some("0:360:90".into()), ..args(run, "turn") };
    let r = views::render(gpu, &a).unwrap();
    assert_eq!(r.views.len(), 4);
    for (_, _, _, p) in &r.views {
        let img = image::open(p).unwrap();
        assert_eq!((img.width(), img.height()), (32, 32), "{}", p.display());
    }
    assert!(r.sheet.is_file() && r.gif.is_file());
    let gif = image::open(&r.gif).unwrap();
    assert_eq!(gif.width(), 256, "turntable frames are upscaled to 256 px");
    for i in 0..4 {
        for j in i + 1..4 {
            let d = mean_abs(&r.images[i], &r.images[j]);
            assert!(d > 1e-3, "views {i} and {j} are the same (mean |diff| {d})");
        }
    }
    // Rotating by 0 reproduces the plain reconstruction; 360 equals 0.
    let a0 = RenderArgs { yaw: Some("0,360".into()), ..args(run, "turn0") };
    let r0 = views::render(gpu, &a0).unwrap();
    assert!(mean_abs(&r0.images[0], &r.images[0]) < 1e-6);
    assert!(mean_abs(&r0.images[0], &r0.images[1]) < 1e-4, "360 degrees is the identity");
    // Background swap: a white background changes the output where the background shows.
    let w = RenderArgs { yaw: Some("0".into()), background: Some("white".into()), ..args(run, "white") };
    let rw = views::render(gpu, &w).unwrap();
    assert!(mean_abs(&rw.images[0], &r.images[0]) > 0.05, "the background swap had no effect");
    // Another camera's background works for a dataset crop.
    let c = RenderArgs { yaw: Some("0".into()), background: Some("cam2".into()), ..args(run, "cam2") };
    views::render(gpu, &c).unwrap();
}

#[test]
fn latent_points_and_errors() {
    let Some(run) = trained_run() else { return };
    let gpu = gpu().unwrap();
    let ply = run.parent().unwrap().join("points.ply");
    let pts = views::latent(gpu, run, "S9/walking/cam1/3", None, &ply).unwrap();
    assert_eq!(pts.len(), 16);
    let text = std::fs::read_to_string(&ply).unwrap();
    assert!(text.starts_with("ply\nformat ascii 1.0\n") && text.contains("element vertex 16\n"));
    assert_eq!(text.lines().skip_while(|l| *l != "end_header").count(), 17);
    let bad = |a: RenderArgs, want: &[&str]| {
        let e = views::render(gpu, &a).unwrap_err().to_string();
        for w in want {
            assert!(e.contains(w), "'{e}' lacks '{w}'");
        }
    };
    bad(RenderArgs { image: "S9/nowalk/cam0/1".into(), ..args(run, "e1") }, &["no sequence S9/nowalk"]);
    bad(RenderArgs { image: "S9/walking/cam9/1".into(), ..args(run, "e2") }, &["no camera 'cam9'", "cam0"]);
    bad(RenderArgs { image: "S9/walking/cam0/99".into(), ..args(run, "e3") }, &["frame '99'"]);
    bad(RenderArgs { image: "nothing.png".into(), ..args(run, "e4") }, &["PNG file or SUBJECT/SEQUENCE/CAMERA/FRAME"]);
    bad(RenderArgs { yaw: Some("0:x:1".into()), ..args(run, "e5") }, &["--yaw", "'x' is not a number"]);
    bad(RenderArgs { background: Some("pink".into()), ..args(run, "e6") }, &["--background 'pink'", "cam0"]);
    // A PNG file as the crop: resized to the run's size, white background by default.
    let png = run.parent().unwrap().join("user.png");
    let img = image::RgbImage::from_fn(50, 40, |x, y| image::Rgb([(x * 5) as u8, (y * 6) as u8, 90]));
    img.save(&png).unwrap();
    let r = views::render(
        gpu,
        &RenderArgs { image: png.display().to_string(), yaw: Some("0,90".into()), ..args(run, "file") },
    )
    .unwrap();
    assert_eq!(r.views.len(), 2);
}

/// A normalised `[3, s, s]` image: `bg` everywhere, `fg` on columns
/// `x0..x0 + w` of rows `2..6`.
fn square(s: usize, bg: [f32; 3], fg: [f32; 3], x0: usize, w: usize) -> Vec<f32> {
    use geoaware::data::crop::{MEAN, STD};
    let mut out = vec![0f32; 3 * s * s];
    for c in 0..3 {
        for y in 0..s {
            for x in 0..s {
                let inside = (2..6).contains(&y) && (x0..x0 + w).contains(&x);
                let v = if inside { fg[c] } else { bg[c] };
                out[c * s * s + y * s + x] = (v - MEAN[c]) / STD[c];
            }
        }
    }
    out
}

#[test]
fn swap_effect_measures_silhouette_and_colour() {
    let grey = [0.5, 0.5, 0.5];
    let bg = square(8, grey, grey, 0, 0);
    let red = square(8, grey, [0.9, 0.1, 0.1], 2, 4);
    // Same silhouette, new colours: IoU 1, the person's colour changes by
    // mean(|0.9-0.1|, |0.1-0.1|, |0.1-0.9|) = 0.533, nothing else.
    let blue = square(8, grey, [0.1, 0.1, 0.9], 2, 4);
    let e = views::swap_effect(&red, &blue, &bg);
    assert!((e.iou - 1.0).abs() < 1e-9, "{e:?}");
    assert!((e.foreground_change - 1.6 / 3.0).abs() < 1e-5, "{e:?}");
    assert!(e.background_change < 1e-6 && (e.foreground_fraction - 16.0 / 64.0).abs() < 1e-9, "{e:?}");
    // Shifted by one column: 12 shared pixels of a union of 20.
    let shifted = square(8, grey, [0.9, 0.1, 0.1], 3, 4);
    let e = views::swap_effect(&red, &shifted, &bg);
    assert!((e.iou - 0.6).abs() < 1e-9 && e.foreground_change < 1e-6, "{e:?}");
    // A change below the threshold is no person at all.
    let faint = square(8, grey, [0.55, 0.5, 0.5], 2, 4);
    assert_eq!(views::foreground_mask(&faint, &bg, views::FOREGROUND_THRESHOLD).iter().filter(|&&m| m).count(), 0);
}

#[test]
fn appearance_swap_writes_its_measurement() {
    let Some(run) = trained_run() else { return };
    let gpu = gpu().unwrap();
    let a = RenderArgs { yaw: Some("0,90".into()), appearance: Some("S1/walking/cam0/6".into()), ..args(run, "swap") };
    let r = views::render(gpu, &a).unwrap();
    let (report, path) = r.swap.as_ref().expect("a swap report");
    assert_eq!(report.views.len(), 2);
    assert_eq!(report.appearance, "S1/walking/cam0/6");
    let saved: views::SwapReport = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    assert_eq!(&saved, report, "swap.json reads back exactly");
    assert!((0.0..=1.0).contains(&report.mean.iou));
    // The plain views are the renders without --appearance.
    let p = views::render(gpu, &RenderArgs { yaw: Some("0,90".into()), ..args(run, "noswap") }).unwrap();
    assert!(p.swap.is_none() && p.plain_images.is_empty());
    for k in 0..2 {
        assert!(mean_abs(&p.images[k], &r.plain_images[k]) < 1e-6, "view {k}");
    }
    // blend 0 is no swap at all.
    let z = views::render(gpu, &RenderArgs { blend: 0.0, ..a.clone() }).unwrap();
    let (zr, _) = z.swap.as_ref().unwrap();
    assert!((zr.mean.iou - 1.0).abs() < 1e-9 && zr.mean.foreground_change < 1e-6, "{:?}", zr.mean);
}

#[test]
fn export_keeps_the_views_and_refuses_resume_and_overwrite() {
    let Some(run) = trained_run() else { return };
    let gpu = gpu().unwrap();
    let dir = run.parent().unwrap();
    let model = dir.join("models").join("tiny");
    let _ = std::fs::remove_dir_all(dir.join("models"));
    let e = geoaware::run::export::export_run(gpu, run, &model).unwrap();
    assert_eq!(e.step, 300);
    assert!(e.exported_bytes > 0 && (e.exported_bytes as f64) < 0.4 * e.checkpoint_bytes as f64, "{e:?}");
    assert_eq!(std::fs::read(model.join("config.toml")).unwrap(), std::fs::read(run.join("config.toml")).unwrap());
    // Nothing but the folder itself is left beside it (no staging folder).
    let names: Vec<String> = std::fs::read_dir(dir.join("models"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    assert_eq!(names, ["tiny"]);

    // The same views and the same latent as the run, byte for byte.
    for (from, tag) in [(run.as_path(), "run"), (model.as_path(), "model")] {
        let a = RenderArgs { run: from.to_path_buf(), yaw: Some("0,90".into()), ..args(run, &format!("exp_{tag}")) };
        views::render(gpu, &a).unwrap();
        views::latent(gpu, from, "S9/walking/cam1/3", None, &dir.join(format!("exp_{tag}.ply"))).unwrap();
    }
    for f in ["view_yawp0000.0_pitchp000.0_rollp000.0.png", "view_yawp0090.0_pitchp000.0_rollp000.0.png"] {
        let read = |tag: &str| std::fs::read(dir.join(format!("exp_{tag}")).join(f)).unwrap();
        assert!(read("run") == read("model"), "{f} differs between the run and its export");
    }
    // (The PLY's comment names the run; the points must be the same.)
    let points = |tag: &str| {
        let t = std::fs::read_to_string(dir.join(format!("exp_{tag}.ply"))).unwrap();
        t.lines().skip_while(|l| *l != "end_header").map(String::from).collect::<Vec<_>>()
    };
    assert_eq!(points("run").len(), 17);
    assert_eq!(points("run"), points("model"));

    // Resuming the export is refused, naming the file; the export is unchanged.
    let before = std::fs::read(model.join("checkpoint.safetensors")).unwrap();
    let o = TrainOptions {
        config: None,
        overrides: vec!["train.steps=310".into()],
        out: model.clone(),
        resume: true,
        quiet: true,
    };
    let err = train::train(gpu, &o).unwrap_err().to_string();
    assert!(err.contains("checkpoint.safetensors") && err.contains("weights only"), "{err}");
    assert!(std::fs::read(model.join("checkpoint.safetensors")).unwrap() == before);

    // An existing folder is never overwritten; a folder that is not a run is refused.
    let err = geoaware::run::export::export_run(gpu, run, &model).unwrap_err().to_string();
    assert!(err.contains("already exists"), "{err}");
    let empty = dir.join("not_a_run");
    std::fs::create_dir_all(&empty).unwrap();
    let err = geoaware::run::export::export_run(gpu, &empty, &dir.join("models").join("x")).unwrap_err().to_string();
    assert!(err.contains("not_a_run") && err.contains("not a run directory"), "{err}");
    assert!(!dir.join("models").join("x").exists());
}
