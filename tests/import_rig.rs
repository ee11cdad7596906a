//! `geoaware import rig`: a studio capture written out as per-camera videos
//! (ffmpeg) with a calibration in each supported format imports into a
//! dataset that validates and crops like the studio's own; distortion matches
//! OpenCV's model and is removed at import; bad input is refused without
//! touching what exists.
//!
//! Tests needing ffmpeg skip with a message when it is missing, unless
//! `REQUIRE_FFMPEG=1` (`.ci/run` installs it and sets that).

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;

use geoaware::data::camera::{self, Camera};
use geoaware::data::crop::{Aug, CropConfig, Item, Sample};
use geoaware::data::format::{self, CameraJson, DatasetInfo};
use geoaware::data::loader::{Dataset, Loader};
use geoaware::data::validate;
use geoaware::geom;
use geoaware::import::calibration::{self, CalibrationFormat, Convention, Units};
use geoaware::import::{self as imp, video, RigOptions};

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("geoaware-import-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A short studio capture: S1 (train) and S9 (test) walking, 160 x 128, 24 frames at 25 fps.
fn studio(dir: &Path) -> Option<PathBuf> {
    let gpu = common::gpu()?;
    let o: Vec<String> = [
        "width=160",
        "height=128",
        "frames_per_action=24",
        r#"subjects=["S1","S9"]"#,
        r#"actions=["walking"]"#,
        r#"png="fast""#,
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let cfg = geoaware::config::load::<geoaware::studio::StudioConfig>(None, &o).unwrap();
    let out = dir.join("studio");
    geoaware::studio::run_studio(gpu, &cfg, &out, None, false, false).unwrap();
    Some(out)
}

fn opts(cal: &Path, inputs: Vec<(Option<String>, PathBuf)>, out: &Path) -> RigOptions {
    RigOptions {
        calibration: cal.to_path_buf(),
        calibration_format: None,
        units: Units::Auto,
        convention: Convention::WorldToCamera,
        inputs,
        out: out.to_path_buf(),
        subject: "P1".into(),
        action: "walking".into(),
        sequence: None,
        split: "train".into(),
        fps: None,
        source_fps: None,
        offsets: vec![],
        max_frames: None,
        scale: 1.0,
        backgrounds: vec![],
        threshold: 30,
        poses: None,
        trc_joints: vec![],
        hold_out: 0.0,
        append: false,
        frame_align: Default::default(),
    }
}

fn encode_video(frames: &Path, out: &Path) {
    let st = Command::new(video::ffmpeg_program())
        .args(["-v", "error", "-y", "-framerate", "25", "-i"])
        .arg(frames.join("%06d.png"))
        .args(["-c:v", "libx264", "-pix_fmt", "yuv420p", "-crf", "12"])
        .arg(out)
        .status()
        .unwrap();
    assert!(st.success(), "ffmpeg encode {}", out.display());
}

fn flat(m: &[[f64; 3]; 3]) -> Vec<f64> {
    m.iter().flatten().copied().collect()
}

/// The studio's cameras in each calibration format (with units and layouts
/// as each tool writes them). Returns the files.
fn write_calibrations(cams: &[CameraJson], dir: &Path) -> Vec<PathBuf> {
    // OpenCV FileStorage JSON: a map of cameras, opencv-matrix objects, mm.
    let mut json = serde_json::Map::new();
    for c in cams {
        let mat = |rows: usize, cols: usize, data: Vec<f64>| serde_json::json!({"type_id": "opencv-matrix", "rows": rows, "cols": cols, "dt": "d", "data": data});
        json.insert(
            c.name.clone(),
            serde_json::json!({
                "image_width": c.width, "image_height": c.height,
                "camera_matrix": mat(3, 3, flat(&c.k)),
                "distortion_coefficients": mat(1, 5, vec![0.0; 5]),
                "R": mat(3, 3, flat(&c.r)),
                "T": mat(3, 1, c.t.to_vec()),
            }),
        );
    }
    let pj = dir.join("rig.json");
    std::fs::write(&pj, serde_json::to_string_pretty(&json).unwrap()).unwrap();
    // OpenCV YAML (%YAML:1.0, !!opencv-matrix), Rodrigues rvec, metres.
    let mut y = String::from("%YAML:1.0\n---\n");
    for c in cams {
        let rv = geom::rotation_vector(&c.r);
        let list = |v: &[f64]| v.iter().map(|x| format!("{x:.17e}")).collect::<Vec<_>>().join(", ");
        y += &format!(
            "{}:\n  image_width: {}\n  image_height: {}\n  camera_matrix: !!opencv-matrix\n    rows: 3\n    cols: 3\n    \
             dt: d\n    data: [ {} ]\n  dist_coeffs: [ 0., 0., 0., 0., 0. ]\n  rvec: !!opencv-matrix\n    rows: 3\n    \
             cols: 1\n    dt: d\n    data: [ {} ]\n  tvec: [ {} ]\n",
            c.name,
            c.width,
            c.height,
            list(&flat(&c.k)),
            list(&rv),
            list(&c.t.map(|v| v / 1000.0))
        );
    }
    let py = dir.join("rig.yml");
    std::fs::write(&py, y).unwrap();
    // anipose / Pose2Sim TOML: [cam_N] tables, Rodrigues, metres, a metadata table.
    let mut t = String::new();
    for (i, c) in cams.iter().enumerate() {
        let rv = geom::rotation_vector(&c.r);
        t += &format!(
            "[cam_{i}]\nname = \"{}\"\nsize = [ {}.0, {}.0,]\nmatrix = [ [ {:.17e}, 0.0, {:.17e},], [ 0.0, {:.17e}, \
             {:.17e},], [ 0.0, 0.0, 1.0,],]\ndistortions = [ 0.0, 0.0, 0.0, 0.0,]\nrotation = [ {:.17e}, {:.17e}, \
             {:.17e},]\ntranslation = [ {:.17e}, {:.17e}, {:.17e},]\nfisheye = false\n\n",
            c.name,
            c.width,
            c.height,
            c.k[0][0],
            c.k[0][2],
            c.k[1][1],
            c.k[1][2],
            rv[0],
            rv[1],
            rv[2],
            c.t[0] / 1000.0,
            c.t[1] / 1000.0,
            c.t[2] / 1000.0
        );
    }
    t += "[metadata]\nadjusted = false\nerror = 0.0\n";
    let pt = dir.join("Calib.toml");
    std::fs::write(&pt, t).unwrap();
    // Qualisys QTM export.
    let pq = dir.join("rig.qca.txt");
    std::fs::write(&pq, calibration::write_qualisys(cams)).unwrap();
    vec![pj, py, pt, pq]
}

/// Crops (RGB 0..1, `[n, 3, S, S]`) and crop rotations of every camera at some frames.
fn crops(ds_dir: &Path, seq: usize, cams: &[usize], frames: &[usize], use_boxes: bool) -> (Vec<f32>, Vec<f32>) {
    let ds = Arc::new(Dataset::open(ds_dir).unwrap());
    let cfg = CropConfig { size: 48, rotate_deg: 0.0, use_boxes, ..CropConfig::default() };
    let loader = Loader::new(ds, cfg).unwrap();
    let samples: Vec<Sample> = frames
        .iter()
        .flat_map(|&frame| cams.iter().map(move |&cam| Sample { item: Item { seq, cam, frame }, aug: Aug::NONE }))
        .collect();
    let b = loader.batch(&samples).unwrap();
    (b.images, b.rotations)
}

fn mean_abs(a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs() as f64).sum::<f64>() / a.len() as f64 * 0.226
}

#[test]
fn videos_with_each_calibration_format_import_and_crop_like_the_studio() {
    if !common::have_ffmpeg() {
        return;
    }
    let dir = tmpdir("formats");
    let Some(st) = studio(&dir) else { return };
    let seq = st.join("S1/walking");
    let cams: Vec<CameraJson> = format::read_json(&seq.join("cameras.json")).unwrap();
    let mut videos = Vec::new();
    for c in &cams {
        let v = dir.join(format!("{}.mp4", c.name));
        encode_video(&seq.join(&c.name), &v);
        videos.push((Some(c.name.clone()), v));
    }
    let frames = [0, 7, 15, 23];
    let all: Vec<usize> = (0..cams.len()).collect();
    let (want_img, want_rot) = crops(&st, 0, &all, &frames, false);
    for cal in write_calibrations(&cams, &dir) {
        let fmt = CalibrationFormat::of_path(&cal).unwrap();
        let read = calibration::read(&cal, None, Units::Auto, Convention::WorldToCamera).unwrap();
        // Qualisys names cameras by serial = our names; every format keeps them.
        for (a, b) in read.cameras.iter().zip(&cams) {
            assert_eq!(a.name, b.name, "{fmt:?}");
            assert_eq!((a.width, a.height), (b.width, b.height), "{fmt:?}");
            common::assert_close64(&format!("{fmt:?} K"), &flat(&a.k), &flat(&b.k), 1e-9, 1e-12);
            common::assert_close64(&format!("{fmt:?} R"), &flat(&a.r), &flat(&b.r), 1e-9, 0.0);
            common::assert_close64(&format!("{fmt:?} t (mm)"), &a.t, &b.t, 1e-6, 1e-12);
        }
        let out = dir.join(format!("out-{fmt:?}"));
        let mut o = opts(&cal, videos.clone(), &out);
        o.poses = Some(seq.join("poses.npy"));
        let r = imp::import_rig(&o).unwrap();
        assert_eq!((r.frames, r.fps, r.cameras.len()), (24, 25.0, 4), "{fmt:?}");
        let rep = validate::validate(&out);
        assert!(rep.problems.is_empty(), "{fmt:?}: {:?}", rep.problems);
        // The same crops as the studio's, up to the video codec.
        let (img, rot) = crops(&out, 0, &all, &frames, false);
        common::assert_close(&format!("{fmt:?} crop rotations"), &rot, &common::to64(&want_rot), 1e-5, 0.0);
        let d = mean_abs(&img, &want_img);
        assert!(d < 0.02, "{fmt:?}: mean |crop - studio crop| = {d:.4} (RGB 0..1)");
        // A control: another frame's crops differ by much more.
        let (other, _) = crops(&st, 0, &all, &[3, 10, 18, 20], false);
        assert!(mean_abs(&other, &want_img) > 3.0 * d, "control");
    }
    // Stopping before the end of the videos (ffmpeg is stopped, not an error).
    let mut o = opts(&dir.join("rig.json"), videos.clone(), &dir.join("out-short"));
    o.max_frames = Some(5);
    o.poses = Some(seq.join("poses.npy"));
    assert_eq!(imp::import_rig(&o).unwrap().frames, 5);
    // Without poses: boxes from background subtraction, close to the projected joints' boxes.
    let out = dir.join("out-boxes");
    let mut o = opts(&dir.join("rig.json"), videos.clone(), &out);
    o.hold_out = 0.25;
    // One second of walking is too short for a clean median background: the empty scene is given.
    o.backgrounds = cams.iter().map(|c| (c.name.clone(), seq.join(format::background_path(&c.name)))).collect();
    let r = imp::import_rig(&o).unwrap();
    assert_eq!(r.sequences, vec!["P1/walking".to_string(), "P1-heldout/walking".to_string()]);
    let rep = validate::validate(&out);
    assert!(rep.problems.is_empty(), "{:?}", rep.problems);
    let info: DatasetInfo = format::read_json(&out.join("dataset.json")).unwrap();
    assert_eq!(info.sequences.iter().map(|s| s.frames).collect::<Vec<_>>(), vec![18, 6]);
    assert_eq!(info.subjects[1].split, "test");
    assert!(!out.join("P1/walking/poses.npy").exists());
    let boxes: format::BoxesJson = format::read_json(&out.join("P1/walking/boxes.json")).unwrap();
    let (_, poses) = format::read_npy_f32(&seq.join("poses.npy")).unwrap();
    let mut ious = Vec::new();
    for c in &cams {
        let cam = Camera::from_json(c).unwrap();
        for (f, b) in boxes[&c.name].iter().enumerate() {
            let uv: Vec<[f64; 2]> = (0..17)
                .filter_map(|j| cam.project(&std::array::from_fn(|k| poses[(f * 17 + j) * 3 + k] as f64)))
                .collect();
            let jb = [
                uv.iter().map(|p| p[0]).fold(f64::MAX, f64::min),
                uv.iter().map(|p| p[1]).fold(f64::MAX, f64::min),
                uv.iter().map(|p| p[0]).fold(f64::MIN, f64::max),
                uv.iter().map(|p| p[1]).fold(f64::MIN, f64::max),
            ];
            ious.push(iou(b, &jb));
        }
    }
    let mean = ious.iter().sum::<f64>() / ious.len() as f64;
    let worst = ious.iter().copied().fold(1.0, f64::min);
    eprintln!("person box vs the projected joints' box: IoU mean {mean:.3}, worst {worst:.3}");
    assert!(mean > 0.6 && worst > 0.3, "IoU of the person box with the joints' box: mean {mean:.3}, worst {worst:.3}");
    // And the crops from those boxes train: the loader makes them.
    let (img, _) = crops(&out, 0, &all, &[0, 17], true);
    assert!(img.iter().all(|v| v.is_finite()));
    let _ = std::fs::remove_dir_all(&dir);
}

fn iou(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    let i = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0) * (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let area = |x: &[f64; 4]| (x[2] - x[0]) * (x[3] - x[1]);
    i / (area(a) + area(b) - i)
}

/// OpenCV's model, golden values from `cv2.projectPoints` (OpenCV 5.1.0):
/// ```python
/// pts = np.array([[0.1,-0.2,1],[0.4,0.3,1],[-0.5,0.25,1],[0.05,0.6,1]], float)
/// cv2.projectPoints(pts, np.zeros(3), np.zeros(3), np.eye(3), np.array(d))[0].reshape(-1, 2).tolist()
/// ```
#[test]
fn distortion_matches_opencv() {
    let pts = [[0.1, -0.2], [0.4, 0.3], [-0.5, 0.25], [0.05, 0.6]];
    let cases: [(&[f64], [[f64; 2]; 4]); 2] = [
        (
            &[-0.21, 0.07, 0.0013, -0.0021, -0.011],
            [
                [0.09876836250000003, -0.19768172500000003],
                [0.37979625, 0.2855659375],
                [-0.4724688720703125, 0.23631256103515624],
                [0.04593372275390625, 0.560810923046875],
            ],
        ),
        (
            &[0.3, -0.1, 0.002, 0.001, 0.02, 0.25, -0.05, 0.01],
            [
                [0.1002247200460303, -0.20024944009206058],
                [0.4046482893378557, 0.3037987170033918],
                [-0.5048327612428222, 0.25319763062141115],
                [0.051042165323824364, 0.6088809838858923],
            ],
        ),
    ];
    for (d, want) in cases {
        for (p, w) in pts.iter().zip(want) {
            let q = camera::distort(d, *p);
            assert!((q[0] - w[0]).abs() < 1e-12 && (q[1] - w[1]).abs() < 1e-12, "{d:?} {p:?}: {q:?} vs {w:?}");
            let back = camera::undistort(d, q).unwrap();
            assert!(
                (back[0] - p[0]).abs() < 1e-9 && (back[1] - p[1]).abs() < 1e-9,
                "{d:?}: undistort {back:?} vs {p:?}"
            );
        }
    }
    // A 9 x 9 grid over the normalised image, three lenses (tools/opencv_distortion_golden.py).
    let g: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/opencv_distortion_grid.json"))
            .unwrap(),
    )
    .unwrap();
    let pts: Vec<[f64; 2]> = serde_json::from_value(g["points"].clone()).unwrap();
    for case in g["cases"].as_array().unwrap() {
        let d: Vec<f64> = serde_json::from_value(case["dist"].clone()).unwrap();
        let want: Vec<[f64; 2]> = serde_json::from_value(case["distorted"].clone()).unwrap();
        assert_eq!(pts.len(), 81);
        for (p, w) in pts.iter().zip(&want) {
            let q = camera::distort(&d, *p);
            assert!((q[0] - w[0]).abs() < 1e-12 && (q[1] - w[1]).abs() < 1e-12, "{d:?} {p:?}: {q:?} vs {w:?}");
            let back = camera::undistort(&d, q).unwrap();
            assert!(
                (back[0] - p[0]).abs() < 1e-9 && (back[1] - p[1]).abs() < 1e-9,
                "{d:?}: undistort {back:?} vs {p:?}"
            );
        }
    }
    // 4 coefficients = k3 0; none = identity.
    assert_eq!(camera::distort(&[], [0.3, -0.2]), [0.3, -0.2]);
    let a = camera::distort(&[-0.2, 0.05, 0.001, 0.002], [0.3, -0.2]);
    let b = camera::distort(&[-0.2, 0.05, 0.001, 0.002, 0.0], [0.3, -0.2]);
    assert_eq!(a, b);
}

/// Rodrigues vectors: round trip, including angles near 0 and near pi.
#[test]
fn rotation_vectors_round_trip() {
    for v in [
        [0.0, 0.0, 0.0],
        [1e-9, -2e-9, 0.0],
        [0.3, -1.2, 0.5],
        [std::f64::consts::PI - 1e-7, 0.0, 0.0],
        [0.0, 3.1, 0.2],
        [0.0, -2.2, 2.2],
        [1.0, 1.0, 1.0],
    ] {
        let r = geom::rodrigues(v);
        let back = geom::rodrigues(geom::rotation_vector(&r));
        assert!(geom::max_abs_diff(&r, &back) < 1e-9, "{v:?}");
    }
    // OpenCV's value: cv2.Rodrigues(np.array([0.3, -1.2, 0.5]))[0][0].tolist()
    let r = geom::rodrigues([0.3, -1.2, 0.5]);
    let want = [0.27313650338774925, -0.5191572725759002, -0.80985935621481];
    common::assert_close64("rodrigues row 0", &r[0], &want, 1e-12, 0.0);
}

/// Distorts an image: pixel (u, v) of the result reads the pinhole image at
/// the undistorted position (the inverse of the import's remap).
fn distort_image(im: &image::RgbImage, k: &[[f64; 3]; 3], d: &[f64]) -> image::RgbImage {
    let (w, h) = im.dimensions();
    let kinv = geom::inverse(k).unwrap();
    let map: Vec<Option<(f64, f64)>> = (0..h)
        .flat_map(|v| (0..w).map(move |u| (u, v)))
        .map(|(u, v)| {
            let p = geom::mat_vec(&kinv, [u as f64, v as f64, 1.0]);
            camera::undistort(d, [p[0], p[1]]).map(|q| (k[0][0] * q[0] + k[0][2], k[1][1] * q[1] + k[1][2]))
        })
        .collect();
    let data = geoaware::data::crop::remap_rgb8(im.as_raw(), w as usize, h as usize, &map, [0, 0, 0]);
    image::RgbImage::from_raw(w, h, data).unwrap()
}

#[test]
fn a_distorted_capture_is_undistorted_at_import() {
    let dir = tmpdir("distortion");
    let Some(st) = studio(&dir) else { return };
    let seq = st.join("S1/walking");
    let cams: Vec<CameraJson> = format::read_json(&seq.join("cameras.json")).unwrap();
    let dist = [-0.3, 0.12, 0.002, -0.0015, -0.02];
    // Distorted frame folders, and a calibration that says so.
    let mut inputs = Vec::new();
    let mut bad_cal = serde_json::Map::new();
    let mut cal = serde_json::Map::new();
    for c in &cams {
        let d = dir.join("frames").join(&c.name);
        std::fs::create_dir_all(&d).unwrap();
        for f in 0..24 {
            let im = image::open(seq.join(format::frame_path(&c.name, f))).unwrap().to_rgb8();
            distort_image(&im, &c.k, &dist).save(d.join(format!("img_{f}.png"))).unwrap();
        }
        let bg = image::open(seq.join(format::background_path(&c.name))).unwrap().to_rgb8();
        distort_image(&bg, &c.k, &dist).save(dir.join(format!("bg_{}.png", c.name))).unwrap();
        inputs.push((Some(c.name.clone()), d));
        let entry = |dist: &[f64]| serde_json::json!({"K": c.k, "dist": dist, "R": c.r, "t": c.t});
        cal.insert(c.name.clone(), entry(&dist));
        bad_cal.insert(c.name.clone(), entry(&[]));
    }
    let (pc, pb) = (dir.join("cal.json"), dir.join("cal_nodist.json"));
    std::fs::write(&pc, serde_json::Value::Object(cal).to_string()).unwrap();
    std::fs::write(&pb, serde_json::Value::Object(bad_cal).to_string()).unwrap();
    let frames = [0, 11, 23];
    let all: Vec<usize> = (0..cams.len()).collect();
    let (want, _) = crops(&st, 0, &all, &frames, false);
    let mut diffs = Vec::new();
    for (cal, name) in [(&pc, "undistorted"), (&pb, "ignored")] {
        let out = dir.join(format!("out-{name}"));
        let mut o = opts(cal, inputs.clone(), &out);
        o.poses = Some(seq.join("poses.npy"));
        o.source_fps = Some(25.0);
        o.backgrounds = cams.iter().map(|c| (c.name.clone(), dir.join(format!("bg_{}.png", c.name)))).collect();
        let r = imp::import_rig(&o).unwrap();
        assert_eq!(r.frames, 24);
        let rep = validate::validate(&out);
        assert!(rep.problems.is_empty(), "{:?}", rep.problems);
        assert!(!rep.warnings.iter().any(|w| w.field == "dist"), "{:?}", rep.warnings);
        let written: Vec<CameraJson> = format::read_json(&out.join("P1/walking/cameras.json")).unwrap();
        assert!(written.iter().all(|c| c.dist.is_empty()), "dist is written as none");
        // The projected joints land on the body in the imported frames.
        let (_, poses) = format::read_npy_f32(&seq.join("poses.npy")).unwrap();
        let (mut on, mut n) = (0, 0);
        for c in &written {
            let cam = Camera::from_json(c).unwrap();
            let bg = image::open(out.join("P1/walking").join(format::background_path(&c.name))).unwrap().to_rgb8();
            for f in (0..24).step_by(4) {
                let im = image::open(out.join("P1/walking").join(format::frame_path(&c.name, f))).unwrap().to_rgb8();
                for j in 0..17 {
                    let p: [f64; 3] = std::array::from_fn(|k| poses[(f * 17 + j) * 3 + k] as f64);
                    let Some([u, v]) = cam.project(&p) else { continue };
                    let (x, y) = (u.round() as u32, v.round() as u32);
                    if x >= c.width || y >= c.height {
                        continue;
                    }
                    let (a, b) = (im.get_pixel(x, y).0, bg.get_pixel(x, y).0);
                    n += 1;
                    on += (0..3).any(|ch| a[ch].abs_diff(b[ch]) > 20) as usize;
                }
            }
        }
        let rate = on as f64 / n as f64;
        let (img, _) = crops(&out, 0, &all, &frames, false);
        diffs.push((name, mean_abs(&img, &want), rate));
    }
    let (und, ign) = (diffs[0], diffs[1]);
    assert!(und.2 > 0.9, "undistorted: {:.3} of the projected joints on the body", und.2);
    assert!(und.1 < 0.02, "undistorted: mean |crop - studio crop| = {:.4}", und.1);
    // The control: the same frames with the distortion ignored crop worse.
    assert!(ign.1 > 2.0 * und.1, "ignoring the distortion: {:.4} against {:.4}", ign.1, und.1);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A CPU-only capture: the data fixture's frame folders and cameras.
type Inputs = Vec<(Option<String>, PathBuf)>;

fn fixture_capture(dir: &Path) -> (PathBuf, Vec<CameraJson>, Inputs) {
    let spec = geoaware::data::fixture::FixtureSpec {
        subjects: vec![("S1".into(), "train".into())],
        cameras: 3,
        frames: 6,
        width: 96,
        height: 80,
        ..Default::default()
    };
    let ds = dir.join("fixture");
    geoaware::data::fixture::write(&ds, &spec).unwrap();
    let cams = geoaware::data::fixture::cameras(&spec);
    let inputs = cams.iter().map(|c| (Some(c.name.clone()), ds.join("S1/walk").join(&c.name))).collect();
    (ds, cams, inputs)
}

fn write_json_cal(path: &Path, cams: &[CameraJson]) {
    let m: serde_json::Map<String, serde_json::Value> = cams
        .iter()
        .map(|c| {
            (c.name.clone(), serde_json::json!({"K": c.k, "R": c.r, "t": c.t, "width": c.width, "height": c.height}))
        })
        .collect();
    std::fs::write(path, serde_json::Value::Object(m).to_string()).unwrap();
}

fn tree(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((p.clone(), std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn append_and_bad_input_leave_the_dataset_as_it_was() {
    let dir = tmpdir("append");
    let (ds, cams, inputs) = fixture_capture(&dir);
    let cal = dir.join("rig.json");
    write_json_cal(&cal, &cams);
    let out = dir.join("out");
    let mut o = opts(&cal, inputs.clone(), &out);
    o.poses = Some(ds.join("S1/walk/poses.npy"));
    o.source_fps = Some(50.0);
    o.fps = Some(25.0);
    let r = imp::import_rig(&o).unwrap();
    assert_eq!((r.frames, r.fps), (3, 25.0), "every second frame of 6");
    // Frame 1 of the import is source frame 2.
    let a = std::fs::read(out.join("P1/walking/c1/000001.png")).unwrap();
    assert_eq!(
        image::load_from_memory(&a).unwrap().to_rgb8(),
        image::open(ds.join("S1/walk/c1/000002.png")).unwrap().to_rgb8()
    );
    let (_, p) = format::read_npy_f32(&out.join("P1/walking/poses.npy")).unwrap();
    let (_, src) = format::read_npy_f32(&ds.join("S1/walk/poses.npy")).unwrap();
    assert_eq!(&p[51..102], &src[2 * 51..3 * 51]);
    let before = tree(&out);
    let expect_err = |o: &RigOptions, needle: &str| {
        let e = imp::import_rig(o).unwrap_err().to_string();
        assert!(e.contains(needle), "expected '{needle}' in: {e}");
        assert_eq!(tree(&out), before, "the dataset changed after: {e}");
    };
    // An existing dataset without --append.
    expect_err(&o, "--append");
    // The same sequence again.
    let mut again = o.clone();
    again.append = true;
    expect_err(&again, "already has a sequence 'walking'");
    // Unknown camera, too many inputs, offsets past the end, a bad size.
    let mut x = again.clone();
    x.sequence = Some("take2".into());
    x.inputs[0].0 = Some("nope".into());
    expect_err(&x, "no camera 'nope'");
    let mut x = again.clone();
    x.sequence = Some("take2".into());
    x.inputs = inputs.iter().chain(&inputs[..1]).map(|(_, p)| (None, p.clone())).collect();
    expect_err(&x, "4 videos / folders for 3 cameras");
    let mut x = again.clone();
    x.sequence = Some("take2".into());
    x.offsets = vec![("c2".into(), 50)];
    expect_err(&x, "--offset c2=50");
    let portrait: Vec<CameraJson> = cams.iter().map(|c| CameraJson { width: 80, height: 96, ..c.clone() }).collect();
    let pcal = dir.join("portrait.json");
    write_json_cal(&pcal, &portrait);
    let mut x = again.clone();
    x.sequence = Some("take2".into());
    x.calibration = pcal;
    expect_err(&x, "portrait against landscape");
    // Poses too short for the frames.
    let short = dir.join("short.npy");
    format::write_npy_f32(&short, &[2, 17, 3], &src[..102]).unwrap();
    let mut x = again.clone();
    x.sequence = Some("take2".into());
    x.poses = Some(short);
    expect_err(&x, "2 pose rows");
    // Camera-to-world extrinsics are recognised.
    let inv: Vec<CameraJson> = cams
        .iter()
        .map(|c| {
            let rt = geom::transpose(&c.r);
            CameraJson { r: rt, t: geom::scale(geom::mat_vec(&rt, c.t), -1.0), ..c.clone() }
        })
        .collect();
    let icall = dir.join("c2w.json");
    write_json_cal(&icall, &inv);
    let mut x = again.clone();
    x.sequence = Some("take2".into());
    x.calibration = icall.clone();
    expect_err(&x, "--convention camera-to-world");
    // ... and read with the flag, they import.
    x.convention = Convention::CameraToWorld;
    let r = imp::import_rig(&x).unwrap();
    assert_eq!(r.sequences, vec!["P1/take2".to_string()]);
    // A killed import's staging directory (its process gone) is removed by the next import.
    std::fs::create_dir_all(out.join(".import-999999999/P9")).unwrap();
    // Appending another subject (no poses: boxes) keeps the first.
    let mut y = again.clone();
    y.subject = "P2".into();
    y.poses = None;
    y.backgrounds =
        cams.iter().map(|c| (c.name.clone(), ds.join("S1/walk").join(format::background_path(&c.name)))).collect();
    imp::import_rig(&y).unwrap();
    let info: DatasetInfo = format::read_json(&out.join("dataset.json")).unwrap();
    let names: Vec<String> = info.sequences.iter().map(|s| format!("{}/{}", s.subject, s.name)).collect();
    assert_eq!(names, ["P1/walking", "P1/take2", "P2/walking"]);
    let rep = validate::validate(&out);
    assert!(rep.problems.is_empty(), "{:?}", rep.problems);
    assert!(out.join("P2/walking/boxes.json").is_file() && !out.join("P2/walking/poses.npy").exists());
    assert!(info.source.contains("rig.json (Json)") && info.source.contains("c2w.json"), "{}", info.source);
    // A dataset with an unlabelled sequence still opens, and pose labels on it are refused clearly.
    let dsx = Arc::new(Dataset::open(&out).unwrap());
    assert!(dsx.sequences[0].labelled() && !dsx.sequences[2].labelled());
    let e = geoaware::data::sampler::label_subset_strided(&dsx, "P2", 1, 1).unwrap_err();
    assert!(e.contains("no 3D poses"), "{e}");
    // No staging directory is left behind.
    assert!(std::fs::read_dir(&out).unwrap().all(|e| !e.unwrap().file_name().to_string_lossy().starts_with('.')));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn calibration_files_are_checked() {
    let dir = tmpdir("calibration");
    let write = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let read = |p: &Path| calibration::read(p, None, Units::Auto, Convention::WorldToCamera);
    let err = |p: &Path, needle: &str| {
        let e = read(p).unwrap_err().to_string();
        assert!(e.contains(needle) && e.contains(&p.display().to_string()), "expected '{needle}' in: {e}");
    };
    err(&write("a.txt", "{}"), "--calibration-format");
    err(&write("b.json", "{\"cam\": {\"K\": [1, 2]}}"), "2 numbers; a 3x3 matrix has 9");
    err(&write("c.json", "{\"cam\": {\"K\": [[500,0,10],[0,500,10],[0,0,1]], \"t\": [0,0,1]}}"), "cam.R");
    err(
        &write(
            "d.json",
            "{\"cam\": {\"K\": [[500,0,10],[0,500,10],[0,0,1]], \"R\": [[1,0,0],[0,2,0],[0,0,1]], \"t\": [0,0,1]}}",
        ),
        "not a rotation",
    );
    err(&write("e.toml", "[cam_1]\nname = \"a\"\nsize = [10.0, 10.0]\nmatrix = [[5.0,0.0,5.0],[0.0,5.0,5.0],[0.0,0.0,1.0]]\ndistortions = [0.0,0.0,0.0,0.0]\nrotation = [0.0,0.0,0.0]\ntranslation = [0.0,0.0,1.0]\nfisheye = true\n"), "fisheye");
    err(
        &write("f.qca.txt", "<calibration><cameras><camera serial=\"1\" viewrotation=\"90\"/></cameras></calibration>"),
        "viewrotation",
    );
    err(&write("g.yml", "%YAML:1.0\n---\nfoo: [1, 2\n"), "(parse)");
    err(&write("h.json", "[]"), "no camera found");
    // Units: an explicit unit wins over the guess; the guess is reported.
    let p = write(
        "i.json",
        "{\"a\": {\"K\": [[500,0,10],[0,500,10],[0,0,1]], \"R\": [[1,0,0],[0,1,0],[0,0,1]], \"t\": [0.5,0,3]}}",
    );
    let c = read(&p).unwrap();
    assert_eq!(c.cameras[0].t, [500.0, 0.0, 3000.0]);
    assert!(c.notes.iter().any(|n| n.contains("metres")), "{:?}", c.notes);
    let c = calibration::read(&p, None, Units::Cm, Convention::WorldToCamera).unwrap();
    assert_eq!(c.cameras[0].t, [5.0, 0.0, 30.0]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn trc_markers_map_to_the_17_joints() {
    use geoaware::import::trc;
    let names = [
        "Hip",
        "RHip",
        "RKnee",
        "RAnkle",
        "LHip",
        "LKnee",
        "LAnkle",
        "Neck",
        "Head",
        "Nose",
        "LShoulder",
        "LElbow",
        "LWrist",
        "RShoulder",
        "RElbow",
        "RWrist",
    ];
    let mut text = String::from(
        "PathFileType\t4\t(X/Y/Z)\tx.trc\nDataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\n50\t50\t2\t16\tm\n",
    );
    text += "Frame#\tTime\t";
    text += &names.iter().map(|n| format!("{n}\t\t")).collect::<String>();
    text += "\n\t\t";
    text += &(1..=16).map(|i| format!("X{i}\tY{i}\tZ{i}\t")).collect::<String>();
    text += "\n\n";
    for f in 0..2 {
        text += &format!("{}\t{}\t", f + 1, f as f64 / 50.0);
        text += &(0..16).map(|m| format!("{}\t{}\t{}\t", m as f64 * 0.1, f as f64, 1.0)).collect::<String>();
        text += "\n";
    }
    let t = trc::parse(&text).unwrap();
    assert_eq!((t.rate, t.markers.len(), t.frames.len()), (50.0, 16, 2));
    let j = trc::to_joints(&t, &[]).unwrap();
    // pelvis = Hip (marker 0), thorax = Neck (7, x = 700 mm), head = Head (8), neck = Nose (9).
    common::assert_close64("pelvis", &j[1][0], &[0.0, 1000.0, 1000.0], 1e-9, 0.0);
    assert!((j[0][8][0] - 700.0).abs() < 1e-9);
    assert!((j[0][10][0] - 800.0).abs() < 1e-9);
    assert!((j[0][9][0] - 900.0).abs() < 1e-9);
    // spine = mean of pelvis and thorax.
    assert!((j[0][7][0] - 350.0).abs() < 1e-9);
    // An override, and a missing marker named.
    let j = trc::to_joints(&t, &["head=Nose+Head".into()]).unwrap();
    assert!((j[0][10][0] - 850.0).abs() < 1e-9);
    let e = trc::to_joints(&t, &["head=Crown".into()]).unwrap_err();
    assert!(e.contains("'head'") && e.contains("Crown"), "{e}");
    let e = trc::to_joints(&t, &["hat=Head".into()]).unwrap_err();
    assert!(e.contains("not a joint"), "{e}");
    assert!(trc::parse(&text.replace("\tm\n", "\tfeet\n")).unwrap_err().contains("Units"));
}

fn geoaware(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_geoaware")).args(args).output().unwrap();
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "geoaware {}: {text}", args.join(" "));
    text
}

/// From frame folders to novel views and poses, with the CLI as the README
/// shows it: two people (one with 3D poses, one with boxes only), held-out
/// frames, then train, eval-nvs, render, latent, train-pose and eval.
#[test]
fn an_imported_capture_trains_end_to_end() {
    if common::gpu().is_none() {
        return;
    }
    let dir = tmpdir("pipeline");
    let spec = geoaware::data::fixture::FixtureSpec {
        subjects: vec![("S1".into(), "train".into()), ("S5".into(), "train".into())],
        cameras: 3,
        frames: 12,
        width: 96,
        height: 96,
        ..Default::default()
    };
    let src = dir.join("fixture");
    geoaware::data::fixture::write(&src, &spec).unwrap();
    let cal = dir.join("rig.json");
    write_json_cal(&cal, &geoaware::data::fixture::cameras(&spec));
    let data = dir.join("data");
    let (d, c) = (data.display().to_string(), cal.display().to_string());
    for (subject, from, extra) in [("P1", "S1", vec!["--hold-out", "0.25"]), ("P2", "S5", vec!["--append"])] {
        let s = src.join(from).join("walk");
        let mut args: Vec<String> =
            ["import", "rig", "--calibration", &c, "--out", &d, "--subject", subject, "--source-fps", "50"]
                .iter()
                .map(|x| x.to_string())
                .collect();
        for cam in ["c0", "c1", "c2"] {
            args.push("--video".into());
            args.push(format!("{cam}={}", s.join(cam).display()));
            args.push("--background".into());
            args.push(format!("{cam}={}", s.join(format::background_path(cam)).display()));
        }
        if subject == "P1" {
            args.push("--poses".into());
            args.push(s.join("poses.npy").display().to_string());
        }
        args.extend(extra.iter().map(|x| x.to_string()));
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        let text = geoaware(&a);
        assert!(text.contains("per camera-minute"), "{text}");
    }
    assert!(geoaware(&["validate", &d]).contains("-> OK"));
    let nvs = dir.join("nvs");
    let n = nvs.display().to_string();
    let tiny = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/tiny.toml").display().to_string();
    let root = format!("data.root=\"{d}\"");
    geoaware(&[
        "train",
        "--config",
        &tiny,
        "--out",
        &n,
        "--set",
        &root,
        "--set",
        "train.steps=30",
        "--set",
        "train.preview_every=0",
    ]);
    let e = geoaware(&["eval-nvs", "--run", &n]);
    assert!(e.contains("PSNR"), "{e}");
    let views = dir.join("views");
    geoaware(&[
        "render",
        "--run",
        &n,
        "--image",
        "P1-heldout/capture/c0/1",
        "--yaw",
        "0,90,180",
        "--out",
        &views.display().to_string(),
    ]);
    assert!(views.join("turntable.gif").is_file());
    let ply = dir.join("latent.ply");
    geoaware(&["latent", "--run", &n, "--image", "P2/capture/c1/2", "--out", &ply.display().to_string()]);
    assert!(std::fs::read_to_string(&ply).unwrap().starts_with("ply"));
    let pose = dir.join("pose");
    let p = pose.display().to_string();
    geoaware(&["train-pose", "--nvs", &n, "--labels", "P1", "--out", &p, "--set", "train.steps=20", "--set", "fps=50"]);
    let r = geoaware(&["eval", "--pose", &p]);
    assert!(r.contains("MPJPE"), "{r}");
    // The unlabelled subject cannot label stage two.
    let out = Command::new(env!("CARGO_BIN_EXE_geoaware"))
        .args(["train-pose", "--nvs", &n, "--labels", "P2", "--out", &dir.join("pose2").display().to_string()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("no 3D poses"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The CLI's own errors: a missing ffmpeg names the fix, bad flag values name
/// the flag, and nothing is written.
#[test]
fn cli_errors_name_the_fix() {
    let dir = tmpdir("cli");
    let (_, cams, _) = fixture_capture(&dir);
    let cal = dir.join("rig.json");
    write_json_cal(&cal, &cams);
    let video = dir.join("c0.mp4");
    std::fs::write(&video, b"not really a video").unwrap();
    let out = dir.join("out");
    let run = |env: &[(&str, &str)], extra: &[&str]| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_geoaware"));
        c.args(["import", "rig", "--calibration", &cal.display().to_string(), "--out", &out.display().to_string()]);
        c.args(["--subject", "P1"]).args(extra);
        for (k, v) in env {
            c.env(k, v);
        }
        let o = c.output().unwrap();
        (o.status.code(), String::from_utf8_lossy(&o.stderr).to_string())
    };
    let v = format!("c0={}", video.display());
    let (code, err) = run(&[("FFMPEG", "/nonexistent/ffmpeg"), ("FFPROBE", "/nonexistent/ffprobe")], &["--video", &v]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("install_ffmpeg") || err.contains("apt-get install ffmpeg"), "{err}");
    let (code, err) = run(&[], &["--video", &v, "--offset", "c0=-3"]);
    assert!(code == Some(1) && err.contains("--offset c0=-3"), "{err}");
    let (code, err) = run(&[], &["--video", &v, "--background", "c0"]);
    assert!(code == Some(1) && err.contains("--background c0"), "{err}");
    let (code, err) = run(&[], &["--video", &v, "--scale", "0"]);
    assert!(code == Some(1) && err.contains("--scale 0"), "{err}");
    assert!(!out.exists(), "nothing is written on a refusal");
    let _ = std::fs::remove_dir_all(&dir);
}
