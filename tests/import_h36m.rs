//! `geoaware import h36m` on a generated fixture in the release's layout:
//! the CDF reader against files written by cdflib (tests/data/h36m, made by
//! tools/h36m_cdf_fixture.py), the published cameras and Human3.6M's lens
//! model against an independent projection, and a whole import (videos made
//! with ffmpeg from stick figures drawn through those cameras and lenses).

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use geoaware::data::camera::{self, Camera};
use geoaware::data::format::{self, CameraJson, DatasetInfo};
use geoaware::import::h36m::{self, H36mOptions};
use geoaware::import::{cdf, video, Lens};

fn data(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/h36m").join(p)
}

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("geoaware-h36m-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn npy17(name: &str) -> Vec<[[f64; 3]; 17]> {
    let (shape, v) = format::read_npy_f32(&data(name)).unwrap();
    assert_eq!(&shape[1..], &[17, 3]);
    format::poses_of(&v)
}

#[test]
fn the_cdf_reader_reads_what_cdflib_wrote() {
    // S1: uncompressed value records; S9: gzip-compressed ones.
    for (cdf_file, npy) in [
        ("S1/MyPoseFeatures/D3_Positions/Walking 1.cdf", "S1_Walking_1_17.npy"),
        ("S9/MyPoseFeatures/D3_Positions/Walking.cdf", "S9_Walking_17.npy"),
    ] {
        let got = h36m::read_poses(&data(cdf_file)).unwrap();
        assert_eq!(got, npy17(npy), "{cdf_file}");
        let v = cdf::read_variable(&std::fs::read(data(cdf_file)).unwrap(), "Pose").unwrap();
        assert_eq!((v.records, v.dims.len(), v.dims[1]), (1, 2, 96));
    }
    let bytes = std::fs::read(data("S9/MyPoseFeatures/D3_Positions/Walking.cdf")).unwrap();
    let e = cdf::read_variable(&bytes, "Angles").unwrap_err();
    assert!(e.contains("no variable 'Angles'") && e.contains("Pose"), "{e}");
    // Truncated or damaged files are errors, never panics.
    for n in [0, 7, 100, 500, bytes.len() / 2] {
        assert!(cdf::read_variable(&bytes[..n], "Pose").is_err(), "truncated at {n}");
    }
    let mut v2 = bytes.clone();
    v2[1] = 0xF2;
    assert!(cdf::read_variable(&v2, "Pose").unwrap_err().contains("version 2"));
    for i in (8..bytes.len()).step_by(37) {
        let mut bad = bytes.clone();
        bad[i] ^= 0x5A;
        let _ = cdf::read_variable(&bad, "Pose");
    }
}

/// The published S1 camera 54138969, world point (100, -200, 900) mm:
/// ```python
/// # q = (w, x, y, z) camera-to-world, C the centre (h36m_cameras.json); R = rotation matrix of q
/// xc = R.T @ (X - C); xx = xc[:2] / xc[2]; r2 = xx @ xx
/// radial = 1 + k1 r2 + k2 r2^2 + k3 r2^3; tan = p1 xx[0] + p2 xx[1]
/// uv = f * (xx * (radial + tan) + p * r2) + c
/// ```
#[test]
fn published_cameras_project_as_human36m_does() {
    let cams = h36m::cameras("S1").unwrap();
    assert_eq!(
        cams.iter().map(|c| c.name.as_str()).collect::<Vec<_>>(),
        ["54138969", "55011271", "58860488", "60457274"]
    );
    let c = Camera::from_json(&cams[0]).unwrap();
    let xc = c.to_cam(&[100.0, -200.0, 900.0]);
    // The published quaternions are float32 and normalised here: 0.05 mm, 0.01 px.
    common::assert_close64(
        "camera coordinates",
        &xc,
        &[-494.77590472199626, -367.960539851004, 5446.868365757505],
        0.05,
        0.0,
    );
    let q = Lens::Human36m.distort(&cams[0].dist, [xc[0] / xc[2], xc[1] / xc[2]]);
    let uv = [c.k[0][0] * q[0] + c.k[0][2], c.k[1][1] * q[1] + c.k[1][2]];
    common::assert_close64("pixel", &uv, &[408.76718516613613, 438.35065859870485], 0.01, 0.0);
    // Every subject's cameras look at the capture area (near the origin, 1 m up).
    for (s, _) in h36m::SUBJECTS {
        for c in h36m::cameras(s).unwrap() {
            let p = Camera::from_json(&c).unwrap().to_cam(&[0.0, 0.0, 1000.0]);
            assert!(p[2] > 0.9 * geoaware::geom::norm(p), "{s} {}: the centre is not in view", c.name);
        }
    }
    assert!(h36m::cameras("S2").unwrap_err().contains("S1"));
}

/// The release's layout for one sequence: its CDF, and per camera a 50 fps
/// video of the stick figure drawn through the camera and its lens.
fn write_sequence(root: &Path, subject: &str, stem: &str, poses: &[[[f64; 3]; 17]]) {
    let pdir = root.join(subject).join("MyPoseFeatures/D3_Positions");
    std::fs::create_dir_all(&pdir).unwrap();
    std::fs::copy(data(&format!("{subject}/MyPoseFeatures/D3_Positions/{stem}.cdf")), pdir.join(format!("{stem}.cdf")))
        .unwrap();
    let vdir = root.join(subject).join("Videos");
    for (ci, cam) in h36m::cameras(subject).unwrap().iter().enumerate() {
        let frames = root.join(format!("frames-{subject}-{}", cam.name));
        std::fs::create_dir_all(&frames).unwrap();
        let pinhole = CameraJson { dist: vec![], ..cam.clone() };
        let bg = geoaware::data::fixture::background(ci, cam.width, cam.height);
        let (w, h) = (cam.width as usize, cam.height as usize);
        let kinv = geoaware::geom::inverse(&cam.k).unwrap();
        let map: Vec<Option<(f64, f64)>> = (0..h)
            .flat_map(|v| (0..w).map(move |u| (u, v)))
            .map(|(u, v)| {
                let p = geoaware::geom::mat_vec(&kinv, [u as f64, v as f64, 1.0]);
                camera::undistort_with(|x| h36m::distort(&cam.dist, x), [p[0], p[1]])
                    .map(|q| (cam.k[0][0] * q[0] + cam.k[0][2], cam.k[1][1] * q[1] + cam.k[1][2]))
            })
            .collect();
        for (f, pose) in poses.iter().enumerate() {
            let ideal = geoaware::data::fixture::draw(&pinhole, pose, &bg);
            let distorted = geoaware::data::crop::remap_rgb8(&ideal, w, h, &map, [0, 0, 0]);
            image::RgbImage::from_raw(cam.width, cam.height, distorted)
                .unwrap()
                .save(frames.join(format!("{f:06}.png")))
                .unwrap();
        }
        std::fs::create_dir_all(&vdir).unwrap();
        let st = Command::new(video::ffmpeg_program())
            .args(["-v", "error", "-y", "-framerate", "50", "-i"])
            .arg(frames.join("%06d.png"))
            .args(["-c:v", "libx264", "-pix_fmt", "yuv420p", "-crf", "14"])
            .arg(vdir.join(format!("{stem}.{}.mp4", cam.name)))
            .status()
            .unwrap();
        assert!(st.success());
        std::fs::remove_dir_all(&frames).unwrap();
    }
}

#[test]
fn a_release_layout_imports_with_its_poses_and_cameras() {
    if !common::have_ffmpeg() {
        return;
    }
    let dir = tmpdir("release");
    let root = dir.join("h36m");
    let (s1, s9) = (npy17("S1_Walking_1_17.npy"), npy17("S9_Walking_17.npy"));
    write_sequence(&root, "S1", "Walking 1", &s1);
    write_sequence(&root, "S9", "Walking", &s9);
    // A sequence without its videos is left out, with a note.
    let pdir = root.join("S9/MyPoseFeatures/D3_Positions");
    std::fs::copy(pdir.join("Walking.cdf"), pdir.join("Eating.cdf")).unwrap();
    let out = dir.join("ds");
    let o = H36mOptions {
        root: root.clone(),
        out: out.clone(),
        subjects: vec![],
        actions: vec![],
        fps: 25.0,
        scale: 0.5,
        max_frames: None,
    };
    let r = h36m::import_h36m(&o).unwrap();
    assert_eq!(r.imported.len(), 2);
    assert_eq!(r.left_out.len(), 1, "{:?}", r.left_out);
    assert!(r.left_out[0].0 == "S9/Eating" && r.left_out[0].1.contains("no video"));
    let rep = geoaware::data::validate::validate(&out);
    assert!(rep.problems.is_empty(), "{:?}", rep.problems);
    let info: DatasetInfo = format::read_json(&out.join("dataset.json")).unwrap();
    let seqs: Vec<(String, String, String, usize)> =
        info.sequences.iter().map(|s| (s.subject.clone(), s.name.clone(), s.action.clone(), s.frames)).collect();
    assert_eq!(
        seqs,
        vec![
            ("S1".into(), "Walking_1".into(), "Walking".into(), 5),
            ("S9".into(), "Walking".into(), "Walking".into(), 4)
        ]
    );
    assert_eq!(info.subjects.iter().map(|s| s.split.as_str()).collect::<Vec<_>>(), ["train", "test"]);
    assert!(
        info.source.contains("Human3.6M S1/Walking 1") && info.source.contains("Human3.6M S9/Walking"),
        "{}",
        info.source
    );
    // Poses: every second frame of the CDF's, as the 17 joints.
    let (_, p) = format::read_npy_f32(&out.join("S1/Walking_1/poses.npy")).unwrap();
    for (i, f) in (0..10).step_by(2).enumerate() {
        for j in 0..17 {
            for c in 0..3 {
                assert_eq!(p[(i * 17 + j) * 3 + c] as f64, s1[f][j][c] as f32 as f64);
            }
        }
    }
    // The undistorted half-size frames: the projected joints land on the figure.
    let (mut on, mut n) = (0, 0);
    for (subject, seq, poses) in [("S1", "Walking_1", &s1), ("S9", "Walking", &s9)] {
        let sdir = out.join(subject).join(seq);
        let cams: Vec<CameraJson> = format::read_json(&sdir.join("cameras.json")).unwrap();
        assert!(cams.iter().all(|c| c.dist.is_empty()
            && (c.width, c.height) == (500, if c.name == "54138969" || c.name == "60457274" { 501 } else { 500 })));
        for c in &cams {
            let cam = Camera::from_json(c).unwrap();
            for (i, f) in (0..poses.len()).step_by(2).enumerate() {
                let im = image::open(sdir.join(format::frame_path(&c.name, i))).unwrap().to_rgb8();
                for joint in &poses[f] {
                    let Some([u, v]) = cam.project(joint) else { continue };
                    let (x, y) = (u.round() as u32, v.round() as u32);
                    if x < c.width && y < c.height {
                        n += 1;
                        // Joint discs are (255, 15 j, 255 - 15 j); bones have red 200, the background at most 205.
                        let px = im.get_pixel(x, y).0;
                        on += (px[0] > 225 && (180..330).contains(&(px[1] as u32 + px[2] as u32))) as usize;
                    }
                }
            }
        }
    }
    assert!(n > 200 && on as f64 > 0.9 * n as f64, "{on} of {n} projected joints on a joint disc");
    // Run again: everything is there already.
    let r = h36m::import_h36m(&o).unwrap();
    assert_eq!((r.imported.len(), r.skipped.len()), (0, 2));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_h36m_options_are_refused() {
    let dir = tmpdir("bad");
    let o = |root: &Path, subjects: Vec<String>, fps: f64| H36mOptions {
        root: root.to_path_buf(),
        out: dir.join("out"),
        subjects,
        actions: vec![],
        fps,
        scale: 1.0,
        max_frames: None,
    };
    let e = h36m::import_h36m(&o(&dir.join("nope"), vec![], 10.0)).unwrap_err().to_string();
    assert!(e.contains("not a directory"), "{e}");
    let e = h36m::import_h36m(&o(&dir, vec![], 10.0)).unwrap_err().to_string();
    assert!(e.contains("holds none of S1"), "{e}");
    let e = h36m::import_h36m(&o(&dir, vec!["S4".into()], 10.0)).unwrap_err().to_string();
    assert!(e.contains("'S4'"), "{e}");
    let e = h36m::import_h36m(&o(&dir, vec![], 60.0)).unwrap_err().to_string();
    assert!(e.contains("--fps 60"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
