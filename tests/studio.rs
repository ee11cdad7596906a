//! The synthetic studio: ground truth lands on the rendered body, a rendered
//! dataset is complete, renders repeat exactly, BVH import, config errors.

mod common;

use std::path::{Path, PathBuf};

use geoaware::config;
use geoaware::data::format::*;
use geoaware::studio::{self, bvh, sheet, StudioConfig};

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("geoaware-studio-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn small(overrides: &[&str]) -> StudioConfig {
    let o: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    config::load::<StudioConfig>(None, &o).expect("test config")
}

fn joints_of(data: &[f32], f: usize) -> [[f64; 3]; 17] {
    let mut j = [[0.0; 3]; 17];
    for (k, q) in j.iter_mut().enumerate() {
        for d in 0..3 {
            q[d] = data[(f * 17 + k) * 3 + d] as f64;
        }
    }
    j
}

#[test]
fn projected_joints_land_on_the_rendered_body() {
    let Some(gpu) = common::gpu() else { return };
    let out = tmpdir("joints");
    let cfg = small(&[
        "width=128",
        "height=128",
        "frames_per_action=24",
        "fps=5",
        r#"subjects=["S1","S9"]"#,
        r#"actions=["walking","turning","arm_raises","crouching","reaching","waving"]"#,
    ]);
    studio::run_studio(gpu, &cfg, &out, None, false, false).unwrap();
    assert_joints_on_body(&out);
    let _ = std::fs::remove_dir_all(&out);
}

/// At least 95% of the visible projected joints of a rendered dataset land
/// on pixels that differ from the background, and the same joints 25 pixels
/// to the side mostly do not (so the check can fail).
fn assert_joints_on_body(out: &Path) {
    let info: DatasetInfo = read_json(&out.join("dataset.json")).unwrap();
    let (mut visible, mut on_body, mut shifted_on_body) = (0usize, 0usize, 0usize);
    let mut misses = Vec::new();
    for seq in &info.sequences {
        let dir = out.join(&seq.subject).join(&seq.name);
        let cams: Vec<CameraJson> = read_json(&dir.join("cameras.json")).unwrap();
        let (_, poses) = read_npy_f32(&dir.join("poses.npy")).unwrap();
        for c in &cams {
            let cam = sheet::cam_from_json(c);
            let bg = sheet::load_rgb(&dir.join(background_path(&c.name))).unwrap();
            for f in (0..seq.frames).step_by(3) {
                let img = sheet::load_rgb(&dir.join(frame_path(&c.name, f))).unwrap();
                for (k, j) in joints_of(&poses, f).iter().enumerate() {
                    let (u, v, z) = cam.project(*j);
                    let (x, y) = (u.round(), v.round());
                    if z <= 0.0 || x < 0.0 || y < 0.0 || x >= c.width as f64 || y >= c.height as f64 {
                        continue;
                    }
                    visible += 1;
                    let (a, b) = (img.get_pixel(x as u32, y as u32).0, bg.get_pixel(x as u32, y as u32).0);
                    let differs = |a: [u8; 3], b: [u8; 3]| {
                        a.iter().zip(b.iter()).map(|(p, q)| (*p as i32 - *q as i32).abs()).sum::<i32>() > 6
                    };
                    // The same joint 25 pixels to the side (wrapped), as a wrong projection would give.
                    let xs = ((x as u32) + 25) % c.width;
                    if differs(img.get_pixel(xs, y as u32).0, bg.get_pixel(xs, y as u32).0) {
                        shifted_on_body += 1;
                    }
                    if differs(a, b) {
                        on_body += 1;
                    } else {
                        misses.push(format!("{}/{} {} f{f} {}", seq.subject, seq.name, c.name, JOINTS[k]));
                    }
                }
            }
        }
    }
    let frac = on_body as f64 / visible.max(1) as f64;
    eprintln!("{on_body} of {visible} visible joints on the body ({:.1}%)", 100.0 * frac);
    assert!(visible > 1000, "only {visible} visible joints");
    assert!(frac >= 0.95, "{:.1}% of joints on the body; misses: {:?}", 100.0 * frac, &misses[..misses.len().min(20)]);
    // The check can fail: the same joints shifted sideways mostly miss the body (and its shadow).
    let shifted = shifted_on_body as f64 / visible as f64;
    eprintln!("shifted by 25 px: {:.1}% differ from the background", 100.0 * shifted);
    assert!(shifted < 0.6, "shifted joints still hit the body {:.1}% of the time", 100.0 * shifted);
}

fn check_dataset(out: &Path, cfg: &StudioConfig) {
    let info: DatasetInfo = read_json(&out.join("dataset.json")).unwrap();
    assert_eq!(info.format, FORMAT_NAME);
    assert_eq!(info.units, "mm");
    assert_eq!(info.joints.len(), 17);
    assert_eq!(info.joints[0], "pelvis");
    assert_eq!(info.bones, BONES.to_vec());
    let names: Vec<(&str, &str)> = info.subjects.iter().map(|s| (s.name.as_str(), s.split.as_str())).collect();
    assert_eq!(names, vec![("S1", "train"), ("S9", "test")]);
    assert_eq!(info.sequences.len(), cfg.subjects.len() * cfg.actions.len());
    assert_eq!(info.actions, cfg.actions);
    for seq in &info.sequences {
        assert_eq!(seq.frames, cfg.frames_per_action);
        let dir = out.join(&seq.subject).join(&seq.name);
        let cams: Vec<CameraJson> = read_json(&dir.join("cameras.json")).unwrap();
        assert_eq!(cams.len(), cfg.rig.cameras);
        for c in &cams {
            assert_eq!((c.width, c.height), (cfg.width, cfg.height));
            // R orthonormal with det +1, camera 3-5 m from the centre at chest height.
            let r = c.r;
            for i in 0..3 {
                for j in 0..3 {
                    let d: f64 = (0..3).map(|k| r[i][k] * r[j][k]).sum();
                    assert!((d - (i == j) as u8 as f64).abs() < 1e-9, "{}: R not orthonormal", c.name);
                }
            }
            let det = geoaware::geom::det(&r);
            assert!((det - 1.0).abs() < 1e-9, "det R = {det}");
            let centre = sheet::cam_from_json(c).centre();
            let dist = (centre[0].powi(2) + centre[1].powi(2)).sqrt();
            assert!((3000.0..=5000.0).contains(&dist) && (1200.0..=1800.0).contains(&centre[2]), "{centre:?}");
            let mut files: Vec<String> = std::fs::read_dir(dir.join(&c.name))
                .unwrap()
                .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
                .collect();
            files.sort();
            let mut want: Vec<String> = (0..seq.frames).map(|f| format!("{f:06}.png")).collect();
            want.push("background.png".into());
            want.sort();
            assert_eq!(files, want, "{}/{}/{}", seq.subject, seq.name, c.name);
            for f in &files {
                let img = sheet::load_rgb(&dir.join(&c.name).join(f)).unwrap();
                assert_eq!(img.dimensions(), (cfg.width, cfg.height), "{f}");
            }
        }
        let (shape, poses) = read_npy_f32(&dir.join("poses.npy")).unwrap();
        assert_eq!(shape, vec![seq.frames, 17, 3]);
        assert!(poses.iter().all(|v| v.is_finite()));
        // Feet on the floor, head at a human height (mm).
        for f in 0..seq.frames {
            let j = joints_of(&poses, f);
            let foot = j[3][2].min(j[6][2]);
            assert!((40.0..=120.0).contains(&foot), "ankle height {foot}");
            assert!((600.0..=2000.0).contains(&j[10][2]), "head height {}", j[10][2]);
        }
    }
}

#[test]
fn rendered_dataset_is_complete_and_repeats_exactly() {
    let Some(gpu) = common::gpu() else { return };
    let cfg = small(&[
        "width=96",
        "height=80",
        "frames_per_action=5",
        r#"subjects=["S1","S9"]"#,
        r#"actions=["walking","crouching"]"#,
        "rig.cameras=3",
    ]);
    let (a, b) = (tmpdir("same-a"), tmpdir("same-b"));
    let s = studio::run_studio(gpu, &cfg, &a, None, false, false).unwrap();
    assert_eq!(s.images, 2 * 2 * 3 * (5 + 1));
    check_dataset(&a, &cfg);
    studio::run_studio(gpu, &cfg, &b, None, false, false).unwrap();
    let mut n = 0;
    let mut stack = vec![PathBuf::new()];
    while let Some(rel) = stack.pop() {
        for e in std::fs::read_dir(a.join(&rel)).unwrap() {
            let e = e.unwrap();
            let r = rel.join(e.file_name());
            if e.file_type().unwrap().is_dir() {
                stack.push(r);
            } else {
                let (x, y) = (std::fs::read(a.join(&r)).unwrap(), std::fs::read(b.join(&r)));
                assert!(y.as_ref().is_ok_and(|y| *y == x), "{} differs between two renders", r.display());
                n += 1;
            }
        }
    }
    assert_eq!(n, s.images + 2 * 2 * 2 + 2, "files compared");
    // A different seed changes the rig and the frames.
    let c = tmpdir("same-c");
    let mut cfg2 = cfg.clone();
    cfg2.seed += 1;
    studio::run_studio(gpu, &cfg2, &c, None, false, false).unwrap();
    let p = Path::new("S1/walking/cam0/000002.png");
    assert_ne!(std::fs::read(a.join(p)).unwrap(), std::fs::read(c.join(p)).unwrap());
    for d in [a, b, c] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn subjects_differ_and_test_clothing_is_unseen() {
    let cfg = StudioConfig::default();
    let subs = studio::subjects(&cfg);
    assert!(subs.len() >= 7);
    let names: Vec<&str> = subs.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, ["S1", "S5", "S6", "S7", "S8", "S9", "S11"]);
    let train: Vec<_> = subs.iter().filter(|s| !s.test).collect();
    let test: Vec<_> = subs.iter().filter(|s| s.test).collect();
    assert_eq!((train.len(), test.len()), (5, 2));
    for t in &test {
        for s in &train {
            let (a, b) = (&t.look, &s.look);
            assert!(a.top.c0 != b.top.c0 && a.top.c0 != b.top.c1 && a.top.pattern != b.top.pattern);
            assert!(a.trousers.c0 != b.trousers.c0);
        }
    }
    for (i, a) in subs.iter().enumerate() {
        for b in &subs[..i] {
            assert!(a.skeleton != b.skeleton, "{} and {} share proportions", a.name, b.name);
            let st = (a.skeleton.stature(), b.skeleton.stature());
            assert!((1450.0..2000.0).contains(&st.0), "{} is {} mm tall", a.name, st.0);
        }
    }
}

#[test]
fn motion_is_smooth_and_bones_keep_their_lengths() {
    let cfg = StudioConfig::default();
    let s = &studio::subjects(&cfg)[0];
    for a in studio::motion::ACTIONS {
        let mut rng = geoaware::rng::Rng::new(3);
        let poses = studio::motion::generate(a, &s.skeleton, 100, 25.0, &mut rng).unwrap();
        let len = |p: &studio::motion::Pose, b: [usize; 2]| geoaware::geom::norm(geoaware::geom::sub(p[b[0]], p[b[1]]));
        for w in poses.windows(3) {
            for k in 0..17 {
                // Speed below 5 m/s, and the change of velocity per frame below 1.5 m/s.
                let v0 = geoaware::geom::sub(w[1][k], w[0][k]);
                let v1 = geoaware::geom::sub(w[2][k], w[1][k]);
                let step = geoaware::geom::norm(v0);
                let acc = geoaware::geom::norm(geoaware::geom::sub(v1, v0));
                assert!(step < 200.0, "{a}: joint {} moves {step} mm in one frame", JOINTS[k]);
                assert!(acc < 60.0, "{a}: joint {} changes velocity by {acc} mm/frame", JOINTS[k]);
            }
            for b in BONES {
                assert!((len(&w[0], b) - len(&w[1], b)).abs() < 1e-6, "{a}: bone {b:?} changes length");
            }
        }
    }
    assert!(studio::motion::generate("flying", &s.skeleton, 3, 25.0, &mut geoaware::rng::Rng::new(1)).is_none());
}

const BVH: &str = "HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT LeftUpLeg
  {
    OFFSET 10 0 0
    CHANNELS 3 Zrotation Yrotation Xrotation
    JOINT LeftLeg
    {
      OFFSET 0 -40 0
      CHANNELS 3 Zrotation Yrotation Xrotation
      JOINT LeftFoot
      {
        OFFSET 0 -40 0
        CHANNELS 3 Zrotation Yrotation Xrotation
        End Site
        {
          OFFSET 0 0 10
        }
      }
    }
  }
  JOINT RightUpLeg
  {
    OFFSET -10 0 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT RightLeg
    {
      OFFSET 0 -40 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      JOINT RightFoot
      {
        OFFSET 0 -40 0
        CHANNELS 3 Zrotation Xrotation Yrotation
      }
    }
  }
  JOINT Spine
  {
    OFFSET 0 20 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT Neck
    {
      OFFSET 0 25 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      JOINT Head
      {
        OFFSET 0 10 0
        CHANNELS 3 Zrotation Xrotation Yrotation
        End Site
        {
          OFFSET 0 16 0
        }
      }
      JOINT LeftArm
      {
        OFFSET 15 0 0
        CHANNELS 3 Zrotation Xrotation Yrotation
        JOINT LeftForeArm
        {
          OFFSET 25 0 0
          CHANNELS 3 Zrotation Xrotation Yrotation
          JOINT LeftHand
          {
            OFFSET 25 0 0
            CHANNELS 3 Zrotation Xrotation Yrotation
          }
        }
      }
      JOINT RightArm
      {
        OFFSET -15 0 0
        CHANNELS 3 Zrotation Xrotation Yrotation
        JOINT RightForeArm
        {
          OFFSET -25 0 0
          CHANNELS 3 Zrotation Xrotation Yrotation
          JOINT RightHand
          {
            OFFSET -25 0 0
            CHANNELS 3 Zrotation Xrotation Yrotation
          }
        }
      }
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.0333333
";

fn bvh_text() -> String {
    // Channels: Hips 6, then 15 joints x 3.
    let zero = vec!["0"; 6 + 15 * 3].join(" ");
    // Frame 1: root at (1, 2, 3), root Z = 90 then X = 90 (ZXY order);
    // LeftUpLeg (ZYX order) X = 90; everything else 0.
    let mut f1 = vec!["0".to_string(); 6 + 15 * 3];
    f1[0] = "1".into();
    f1[1] = "2".into();
    f1[2] = "3".into();
    f1[3] = "90".into(); // Hips Zrotation
    f1[4] = "90".into(); // Hips Xrotation
    f1[6 + 2] = "90".into(); // LeftUpLeg Xrotation (third of Z Y X)
    format!("{BVH}{zero}\n{}\n", f1.join(" "))
}

fn close(a: [f64; 3], b: [f64; 3]) -> bool {
    (0..3).all(|i| (a[i] - b[i]).abs() < 1e-9)
}

#[test]
fn bvh_import_matches_hand_computed_fk() {
    let dir = tmpdir("bvh");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("walk.bvh");
    std::fs::write(&path, bvh_text()).unwrap();
    let clip = bvh::Bvh::parse(&std::fs::read_to_string(&path).unwrap(), "walk.bvh").unwrap();
    assert_eq!(clip.joints.len(), 16);
    assert_eq!(clip.frames.len(), 2);
    let idx = |n: &str| clip.joints.iter().position(|j| j.name == n).unwrap();
    // Frame 0: rest pose = sums of offsets.
    let (p0, e0) = clip.positions(0);
    assert!(close(p0[idx("LeftFoot")], [10.0, -80.0, 0.0]));
    assert!(close(e0[idx("Head")].unwrap(), [0.0, 71.0, 0.0]));
    // Frame 1, by hand: Rz(90) Rx(90) maps x -> y, y -> z, z -> x.
    // LeftUpLeg = (1,2,3) + R (10,0,0) = (1, 12, 3).
    // LeftLeg   = LeftUpLeg + R Rx(90) (0,-40,0) = + R (0,0,-40) = + (-40, 0, 0) -> (-39, 12, 3).
    // LeftFoot  = LeftLeg + the same rotation on (0,-40,0) -> (-79, 12, 3).
    // End site  = LeftFoot + R Rx(90) (0,0,10) = + R (0,-10,0) = + (0,0,-10) -> (-79, 12, -7).
    // Spine     = (1,2,3) + R (0,20,0) = (1, 2, 23).
    let (p1, e1) = clip.positions(1);
    assert!(close(p1[idx("Hips")], [1.0, 2.0, 3.0]));
    assert!(close(p1[idx("LeftUpLeg")], [1.0, 12.0, 3.0]), "{:?}", p1[idx("LeftUpLeg")]);
    assert!(close(p1[idx("LeftLeg")], [-39.0, 12.0, 3.0]), "{:?}", p1[idx("LeftLeg")]);
    assert!(close(p1[idx("LeftFoot")], [-79.0, 12.0, 3.0]), "{:?}", p1[idx("LeftFoot")]);
    assert!(close(e1[idx("LeftFoot")].unwrap(), [-79.0, 12.0, -7.0]), "{:?}", e1[idx("LeftFoot")]);
    assert!(close(p1[idx("Spine")], [1.0, 2.0, 23.0]), "{:?}", p1[idx("Spine")]);
    // The map to the 17 joints, in mm (scale 10), y-up -> z-up: (x, y, z) -> (x, -z, y).
    let cfg = studio::config::BvhConfig { center: false, ground: false, ..Default::default() };
    let (poses, fps) = bvh::to_poses(&clip, &cfg, 0, "walk.bvh").unwrap();
    assert_eq!(poses.len(), 2);
    assert!((fps - 30.0).abs() < 1e-3);
    let j = &poses[1];
    assert!(close(j[0], [10.0, -30.0, 20.0]), "pelvis {:?}", j[0]);
    assert!(close(j[6], [-790.0, -30.0, 120.0]), "left ankle {:?}", j[6]);
    // Rest pose: thorax = Neck (0,45,0), head = midpoint of Head (0,55,0) and its end (0,71,0),
    // neck = midpoint of thorax and head; left wrist = LeftHand (65,45,0).
    let r = &poses[0];
    assert!(close(r[8], [0.0, 0.0, 450.0]) && close(r[10], [0.0, 0.0, 630.0]) && close(r[9], [0.0, 0.0, 540.0]));
    assert!(close(r[13], [650.0, 0.0, 450.0]) && close(r[16], [-650.0, 0.0, 450.0]));
    // Grounding puts the lowest ankle at the configured height.
    let (g, _) = bvh::to_poses(&clip, &studio::config::BvhConfig::default(), 1, "walk.bvh").unwrap();
    assert_eq!(g.len(), 1);
    assert!((g[0][3][2].min(g[0][6][2]) - 80.0).abs() < 1e-9);
    // Errors name the file, the line and the missing joint.
    let broken = bvh_text().replace("JOINT LeftFoot", "JOINT LeftToe");
    let e = bvh::to_poses(&bvh::Bvh::parse(&broken, "b.bvh").unwrap(), &cfg, 0, "b.bvh").unwrap_err().to_string();
    assert!(e.contains("b.bvh") && e.contains("left_ankle"), "{e}");
    let e = bvh::Bvh::parse(&bvh_text().replace("OFFSET 0 -40 0", "OFFSET 0 x 0"), "c.bvh").unwrap_err().to_string();
    assert!(e.starts_with("c.bvh:12:") && e.contains("'x'"), "{e}");
    let e = bvh::Bvh::parse(&bvh_text().replace("Frames: 2", "Frames: 3"), "d.bvh").unwrap_err().to_string();
    assert!(e.contains("frame 2"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bvh_drives_the_rendered_body() {
    let Some(gpu) = common::gpu() else { return };
    let dir = tmpdir("bvh-render");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("clip.bvh");
    std::fs::write(&path, bvh_text()).unwrap();
    let cfg = small(&["width=64", "height=64", r#"subjects=["S1"]"#, "bvh.scale=25.4"]);
    let s = studio::run_studio(gpu, &cfg, &dir.join("out"), Some(&path), false, false).unwrap();
    assert_eq!((s.sequences, s.frames), (1, 2));
    let info: DatasetInfo = read_json(&dir.join("out/dataset.json")).unwrap();
    assert_eq!(info.sequences[0].name, "bvh_clip");
    assert!((info.sequences[0].fps - 30.0).abs() < 1e-3);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn config_errors_name_the_key() {
    let e = config::load::<StudioConfig>(None, &["frames_per_action=many".into()]).unwrap_err().to_string();
    assert!(e.contains("frames_per_action"), "{e}");
    let e = config::load::<StudioConfig>(None, &["rig.lens=3".into()]).unwrap_err().to_string();
    assert!(e.contains("lens"), "{e}");
    let bad = |o: &str, key: &str| {
        let cfg = small(&[o]);
        let e = studio::validate(&cfg).unwrap_err().to_string();
        assert!(e.contains(&format!("'{key}'")), "{o}: {e}");
    };
    bad(r#"actions=["flying"]"#, "actions");
    bad("frames_per_action=0", "frames_per_action");
    bad("width=8", "width");
    bad("rig.cameras=0", "rig.cameras");
    bad("rig.distance_mm=9000", "rig.distance_mm");
    bad(r#"subjects=["S1","S1"]"#, "subjects");
    bad(r#"subjects=["../x"]"#, "subjects");
    bad(r#"bvh.up="x""#, "bvh.up");
    // The shipped config file is the defaults.
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/studio.toml");
    let from_file: StudioConfig = config::load(Some(&file), &[]).unwrap();
    assert_eq!(from_file, StudioConfig::default());
}

/// A DeepMimic frame: duration, root position, then identity rotations and
/// the given knee / elbow angles, with the root turned by `yaw` about y.
fn dm_frame(t: f64, knee: f64, elbow: f64, yaw: f64) -> Vec<f64> {
    let (s, c) = (0.5 * yaw).sin_cos();
    let id = [1.0, 0.0, 0.0, 0.0];
    let mut f = vec![1.0 / 30.0, 0.2 * t, 0.86, 0.0, c, 0.0, s, 0.0];
    f.extend(id); // chest
    f.extend(id); // neck
    f.extend(id); // right hip
    f.push(knee);
    f.extend(id); // right ankle
    f.extend(id); // right shoulder
    f.push(elbow);
    f.extend(id); // left hip
    f.push(knee);
    f.extend(id); // left ankle
    f.extend(id); // left shoulder
    f.push(elbow);
    f
}

fn dm_clip(frames: &[Vec<f64>]) -> String {
    serde_json::json!({"Loop": "none", "Frames": frames}).to_string()
}

#[test]
fn deepmimic_forward_kinematics_matches_the_humanoid() {
    use geoaware::studio::deepmimic::{offsets, Clip};
    let clip = Clip::parse(&dm_clip(&[dm_frame(0.0, 0.0, 0.0, 0.0)]), "rest.txt").unwrap();
    assert!((clip.fps() - 30.0).abs() < 1e-9);
    let j = clip.joints(0);
    let d = |a: usize, b: usize| ((0..3).map(|k| (j[a][k] - j[b][k]).powi(2)).sum::<f64>()).sqrt();
    // Standing straight: the right hip at +z (the clip's frame), knees and
    // ankles straight below, bone lengths as the humanoid's offsets.
    assert!((j[1][2] - offsets::HIP[2]).abs() < 1e-12 && (j[4][2] + offsets::HIP[2]).abs() < 1e-12);
    assert!((d(1, 2) + offsets::KNEE[1]).abs() < 1e-12 && (d(2, 3) + offsets::ANKLE[1]).abs() < 1e-12);
    assert!((j[3][1] - (0.86 + offsets::KNEE[1] + offsets::ANKLE[1])).abs() < 1e-12, "ankle below the hip");
    assert!((d(15, 16) + offsets::WRIST[1]).abs() < 1e-12, "forearm");
    // A knee bent by 90 degrees (about z, negative: backwards) puts the ankle behind the knee.
    let bent = Clip::parse(&dm_clip(&[dm_frame(0.0, -std::f64::consts::FRAC_PI_2, 0.0, 0.0)]), "b.txt").unwrap();
    let jb = bent.joints(0);
    assert!((jb[3][0] - (jb[2][0] + offsets::ANKLE[1])).abs() < 1e-9, "ankle behind: {:?} {:?}", jb[2], jb[3]);
    assert!((jb[3][1] - jb[2][1]).abs() < 1e-9, "at knee height");
    // The root turned 90 degrees about the vertical (y): the right hip moves from +z to +x.
    let turned = Clip::parse(&dm_clip(&[dm_frame(0.0, 0.0, 0.0, std::f64::consts::FRAC_PI_2)]), "t.txt").unwrap();
    let jt = turned.joints(0);
    assert!((jt[1][0] - offsets::HIP[2]).abs() < 1e-9 && jt[1][2].abs() < 1e-9, "{:?}", jt[1]);
}

#[test]
fn deepmimic_clips_are_checked_and_name_their_file() {
    use geoaware::studio::deepmimic::Clip;
    for (text, want) in [
        ("not json", "not a DeepMimic clip"),
        ("{\"Loop\": \"wrap\"}", "no \"Frames\""),
        ("{\"Frames\": []}", "no frames"),
        ("{\"Frames\": [[0.03, 1, 2]]}", "frame 0 has 3 numbers"),
    ] {
        let e = Clip::parse(text, "clips/x.txt").unwrap_err().to_string();
        assert!(e.starts_with("clips/x.txt: ") && e.contains(want), "{e}");
    }
    let mut zero = dm_frame(0.0, 0.0, 0.0, 0.0);
    zero[8..12].copy_from_slice(&[0.0; 4]);
    let e = Clip::parse(&dm_clip(&[zero]), "z.txt").unwrap_err().to_string();
    assert!(e.contains("chest quaternion is zero"), "{e}");
}

#[test]
fn mocap_clips_drive_the_rendered_body_with_each_subjects_bones() {
    let Some(gpu) = common::gpu() else { return };
    let dir = tmpdir("mocap");
    std::fs::create_dir_all(dir.join("clips")).unwrap();
    // Two seconds of a knee bend and an arm swing, walking forward slowly.
    let frames: Vec<Vec<f64>> = (0..60)
        .map(|i| {
            let t = i as f64 / 30.0;
            dm_frame(t, -0.8 * (1.0 - (3.0 * t).cos()), 1.2 * (2.0 * t).sin().abs(), 0.3 * t)
        })
        .collect();
    std::fs::write(dir.join("clips/humanoid3d_bend.txt"), dm_clip(&frames)).unwrap();
    let clips = dir.join("clips").display().to_string();
    let cfg = small(&[
        "width=128",
        "height=128",
        "frames_per_action=40",
        "fps=10",
        r#"subjects=["S1","S9"]"#,
        r#"actions=["walking"]"#,
        r#"mocap=["bend"]"#,
        &format!("mocap_dir=\"{clips}\""),
    ]);
    let out = dir.join("out");
    let s = studio::run_studio(gpu, &cfg, &out, None, false, false).unwrap();
    assert_eq!(s.sequences, 4, "walking and mocap_bend for each subject");
    let info: DatasetInfo = read_json(&out.join("dataset.json")).unwrap();
    let seq = info.sequences.iter().find(|q| q.name == "mocap_bend" && q.subject == "S1").unwrap();
    assert_eq!(seq.frames, 20, "the clip's 2 s at 10 fps (fewer than frames_per_action)");
    let (_, poses) = read_npy_f32(&out.join("S1/mocap_bend/poses.npy")).unwrap();
    let subject = &studio::subjects(&cfg)[0];
    let rest = geoaware::studio::motion::fk(&subject.skeleton, &Default::default());
    let len =
        |p: &[[f64; 3]; 17], a: usize, b: usize| ((0..3).map(|k| (p[a][k] - p[b][k]).powi(2)).sum::<f64>()).sqrt();
    let mut lowest = f64::INFINITY;
    for f in 0..seq.frames {
        let p = joints_of(&poses, f);
        for &[a, b] in &geoaware::data::format::BONES {
            assert!((len(&p, a, b) - len(&rest, a, b)).abs() < 0.01, "frame {f}: bone {a}-{b} keeps S1's length");
        }
        lowest = lowest.min(p[3][2]).min(p[6][2]);
    }
    assert!((lowest - subject.skeleton.ankle_height).abs() < 0.01, "grounded: lowest ankle {lowest}");
    assert_joints_on_body(&out);
    // A missing clip names the folder and the fetch tool.
    let mut bad = cfg.clone();
    bad.mocap = vec!["nope".into()];
    let e = studio::run_studio(gpu, &bad, &dir.join("out2"), None, false, false).unwrap_err().to_string();
    assert!(e.contains("nope") && e.contains("fetch_motions.py"), "{e}");
    bad.mocap = vec!["a/b".into()];
    let e = studio::run_studio(gpu, &bad, &dir.join("out3"), None, false, false).unwrap_err().to_string();
    assert!(e.contains("mocap") && e.contains("clip name"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The DeepMimic clips of `tools/fetch_motions.py` (`motions/deepmimic`) on
/// the rendered body: skipped when they are not fetched, unless
/// `REQUIRE_MOCAP=1` (CI fetches them).
#[test]
fn real_mocap_clips_land_on_the_rendered_body() {
    let Some(gpu) = common::gpu() else { return };
    let clips = Path::new(env!("CARGO_MANIFEST_DIR")).join("motions/deepmimic");
    if !clips.join("humanoid3d_walk.txt").is_file() {
        assert!(
            std::env::var("REQUIRE_MOCAP").is_err(),
            "REQUIRE_MOCAP is set but {} holds no clips (python3 tools/fetch_motions.py)",
            clips.display()
        );
        eprintln!("skipping: no DeepMimic clips in {} (python3 tools/fetch_motions.py)", clips.display());
        return;
    }
    let out = tmpdir("mocap-real");
    let names = [
        "walk",
        "run",
        "jump",
        "kick",
        "punch",
        "spin",
        "spinkick",
        "dance_a",
        "dance_b",
        "cartwheel",
        "crawl",
        "roll",
        "backflip",
        "getup_faceup",
        "getup_facedown",
    ];
    let list = names.iter().map(|n| format!("\"{n}\"")).collect::<Vec<_>>().join(",");
    let cfg = small(&[
        "width=128",
        "height=128",
        "frames_per_action=40",
        "fps=8",
        r#"subjects=["S1"]"#,
        r#"actions=["walking"]"#,
        &format!("mocap=[{list}]"),
        &format!("mocap_dir=\"{}\"", clips.display()),
    ]);
    let s = studio::run_studio(gpu, &cfg, &out, None, false, false).unwrap();
    assert_eq!(s.sequences, 1 + names.len());
    assert_joints_on_body(&out);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn front_cues_show_from_the_front_only() {
    let Some(gpu) = common::gpu() else { return };
    let dir = tmpdir("front-cues");
    let base =
        ["width=160", "height=160", "frames_per_action=6", "fps=5", r#"subjects=["S1"]"#, r#"actions=["turning"]"#];
    let plain = small(&base);
    let mut with: Vec<&str> = base.to_vec();
    with.push("front_cues=true");
    let cued = small(&with);
    studio::run_studio(gpu, &plain, &dir.join("plain"), None, false, false).unwrap();
    studio::run_studio(gpu, &cued, &dir.join("cued"), None, false, false).unwrap();
    let seq = "S1/turning";
    let cams: Vec<CameraJson> = read_json(&dir.join("plain").join(seq).join("cameras.json")).unwrap();
    let (_, poses) = read_npy_f32(&dir.join("plain").join(seq).join("poses.npy")).unwrap();
    let (mut front, mut back) = (0usize, 0usize);
    for f in 0..6 {
        let j = joints_of(&poses, f);
        // The body's forward direction (horizontal): left (right hip -> left hip) x up.
        let l = [j[4][0] - j[1][0], j[4][1] - j[1][1]];
        let fwd = [l[1], -l[0]];
        let n = (fwd[0] * fwd[0] + fwd[1] * fwd[1]).sqrt();
        for c in &cams {
            // The camera's centre -R^T t, seen from the pelvis.
            let centre: Vec<f64> = (0..3).map(|i| -(0..3).map(|k| c.r[k][i] * c.t[k]).sum::<f64>()).collect();
            let to_cam = [centre[0] - j[0][0], centre[1] - j[0][1]];
            let m = (to_cam[0] * to_cam[0] + to_cam[1] * to_cam[1]).sqrt();
            let facing = (fwd[0] * to_cam[0] + fwd[1] * to_cam[1]) / (n * m);
            let a = sheet::load_rgb(&dir.join("plain").join(seq).join(frame_path(&c.name, f))).unwrap();
            let b = sheet::load_rgb(&dir.join("cued").join(seq).join(frame_path(&c.name, f))).unwrap();
            let differ = a.pixels().zip(b.pixels()).filter(|(p, q)| p != q).count();
            if facing > 0.6 {
                assert!(differ > 20, "frame {f} {}: facing the camera, only {differ} pixels show the cues", c.name);
                front += 1;
            } else if facing < -0.6 {
                // From behind: at most an eye's edge at the head's outline.
                assert!(differ <= 3, "frame {f} {}: seen from behind, {differ} pixels show the cues", c.name);
                back += 1;
            }
        }
    }
    assert!(front > 0 && back > 0, "views from the front ({front}) and from behind ({back})");
    let _ = std::fs::remove_dir_all(&dir);
}
