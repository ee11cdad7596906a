//! Pose metrics of src/pose/metrics.rs (SPEC section 4): hand-made cases with
//! known answers (scaled, similarity-transformed, mirrored, one joint off),
//! root-translation invariance, optimality of the alignments, per-action
//! grouping, the JSON report and `.npy` round trips with their errors. CPU only.

use std::path::PathBuf;

use geoaware::data::format::write_npy_f32;
use geoaware::geom::{add, dot, mat_vec, norm, rot_axis, scale, sub, M3};
use geoaware::pose::metrics::{
    eval_npy, evaluate, evaluate_constant, mean_pose, mpjpe, n_mpjpe, n_mpjpe_scale, orientation_error_deg, p_mpjpe,
    procrustes_align, read_poses_npy, root_centre, Orientation, Pose, PoseAccumulator, PoseError, PoseMetrics,
    PoseReport,
};
use geoaware::rng::Rng;

/// A standing person (mm; x right, y up, z forward), arms asymmetric.
const BASE: Pose = [
    [0.0, 0.0, 0.0],
    [-130.0, -10.0, 0.0],
    [-135.0, -455.0, 25.0],
    [-130.0, -880.0, -5.0],
    [130.0, -10.0, 0.0],
    [140.0, -450.0, 15.0],
    [128.0, -875.0, 0.0],
    [0.0, 230.0, 10.0],
    [5.0, 480.0, 0.0],
    [0.0, 570.0, 20.0],
    [10.0, 680.0, 60.0],
    [170.0, 460.0, 0.0],
    [420.0, 455.0, 10.0],
    [660.0, 470.0, 30.0],
    [-170.0, 460.0, 0.0],
    [-400.0, 300.0, 80.0],
    [-450.0, 100.0, 200.0],
];

/// The base person with every coordinate jittered by up to 40 mm, rotated
/// about the vertical and placed somewhere in a room (root far from 0).
fn skeleton(seed: u64) -> Pose {
    let mut r = Rng::new(seed);
    let rot = rot_axis([0.1, 1.0, 0.05], r.range(-3.0, 3.0));
    let origin = [r.range(-2000.0, 2000.0), r.range(500.0, 1000.0), r.range(3000.0, 6000.0)];
    BASE.map(|j| add(mat_vec(&rot, j.map(|v| v + r.range(-40.0, 40.0))), origin))
}

/// `gt` with every joint moved by independent noise of up to `amp` mm.
fn noisy(gt: &Pose, seed: u64, amp: f64) -> Pose {
    let mut r = Rng::new(seed);
    gt.map(|j| j.map(|v| v + r.range(-amp, amp)))
}

/// `s R (p - c) + c + t` for every joint.
fn similarity(p: &Pose, c: [f64; 3], s: f64, rot: &M3, t: [f64; 3]) -> Pose {
    p.map(|j| add(add(scale(mat_vec(rot, sub(j, c)), s), c), t))
}

fn translate(p: &Pose, t: [f64; 3]) -> Pose {
    p.map(|j| add(j, t))
}

fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("geoaware_pose_metrics_{}_{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

fn flat32(poses: &[Pose]) -> Vec<f32> {
    poses.iter().flat_map(|p| p.iter().flat_map(|j| j.iter().map(|&v| v as f32))).collect()
}

fn round32(p: &Pose) -> Pose {
    p.map(|j| j.map(|v| v as f32 as f64))
}

#[test]
fn skeleton_is_realistic() {
    let g = skeleton(1);
    let c = root_centre(&g);
    assert_eq!(c[0], [0.0; 3]);
    let thigh = norm(sub(g[2], g[1]));
    assert!((350.0..550.0).contains(&thigh), "thigh {thigh} mm");
    let extent = (1..17).map(|k| norm(c[k])).fold(0.0, f64::max);
    assert!((600.0..1200.0).contains(&extent), "extent {extent} mm");
    assert!(norm(g[0]) > 1000.0, "the root is not at the origin");
}

#[test]
fn prediction_scaled_about_the_root_has_zero_n_mpjpe() {
    for seed in 0..5 {
        let gt = skeleton(seed);
        let pred = similarity(&gt, gt[0], 1.3, &rot_axis([0.0, 0.0, 1.0], 0.0), [0.0; 3]);
        assert!((n_mpjpe_scale(&pred, &gt) - 1.0 / 1.3).abs() < 1e-12);
        assert!(n_mpjpe(&pred, &gt) < 1e-9, "N-MPJPE {}", n_mpjpe(&pred, &gt));
        assert!(p_mpjpe(&pred, &gt) < 1e-9, "P-MPJPE {}", p_mpjpe(&pred, &gt));
        // 0.3 x the mean root distance of the joints: about 150 mm.
        let want = 0.3 * (1..17).map(|k| norm(sub(gt[k], gt[0]))).sum::<f64>() / 16.0;
        assert!((mpjpe(&pred, &gt) - want).abs() < 1e-9, "MPJPE {} want {want}", mpjpe(&pred, &gt));
        assert!(mpjpe(&pred, &gt) > 50.0);
    }
}

#[test]
fn rotated_scaled_shifted_prediction_has_zero_p_mpjpe_only() {
    for seed in 0..5 {
        let gt = skeleton(seed + 10);
        let rot = rot_axis([0.3, -1.0, 0.6], 0.7 + 0.3 * seed as f64);
        let pred = similarity(&gt, [100.0, -40.0, 3000.0], 0.8, &rot, [250.0, -80.0, 40.0]);
        let (m, n, p) = (mpjpe(&pred, &gt), n_mpjpe(&pred, &gt), p_mpjpe(&pred, &gt));
        assert!(p < 1e-9, "seed {seed}: P-MPJPE {p}");
        assert!(m > 50.0, "seed {seed}: MPJPE {m}");
        assert!(n > 50.0, "seed {seed}: N-MPJPE {n}");
        let aligned = procrustes_align(&pred, &gt);
        let gc = root_centre(&gt);
        for k in 0..17 {
            assert!(norm(sub(aligned[k], gc[k])) < 1e-9, "joint {k}");
        }
    }
}

#[test]
fn mirrored_prediction_is_not_undone_by_p_mpjpe() {
    for seed in 0..5 {
        let gt = skeleton(seed + 20);
        let c = root_centre(&gt);
        let pred = c.map(|j| [-j[0], j[1], j[2]]);
        let p = p_mpjpe(&pred, &gt);
        assert!(p > 10.0, "seed {seed}: a reflection was undone (P-MPJPE {p})");
        // The same pose un-mirrored and rotated is aligned exactly.
        let rot = rot_axis([0.0, 1.0, 0.0], 2.5);
        let proper = c.map(|j| mat_vec(&rot, j));
        assert!(p_mpjpe(&proper, &gt) < 1e-9);
    }
}

#[test]
fn one_joint_off_by_3_4_0_gives_five_sixteenths() {
    let gt = skeleton(30);
    for joint in 1..17 {
        let mut pred = gt;
        pred[joint] = add(pred[joint], [3.0, 4.0, 0.0]);
        let m = mpjpe(&pred, &gt);
        assert!((m - 5.0 / 16.0).abs() < 1e-12, "joint {joint}: MPJPE {m}");
    }
    // Moving the root alone moves all 16 others relative to it.
    let mut pred = gt;
    pred[0] = add(pred[0], [3.0, 4.0, 0.0]);
    assert!((mpjpe(&pred, &gt) - 5.0).abs() < 1e-12, "root moved: MPJPE {}", mpjpe(&pred, &gt));
    assert_eq!(mpjpe(&gt, &gt), 0.0);
}

#[test]
fn root_translation_does_not_change_any_metric() {
    for seed in 0..5 {
        let gt = skeleton(seed + 40);
        let pred = similarity(&noisy(&gt, seed, 60.0), gt[0], 1.1, &rot_axis([1.0, 2.0, 3.0], 0.2), [0.0; 3]);
        let (pt, gtt) = (translate(&pred, [523.0, -77.0, 1400.0]), translate(&gt, [-310.0, 20.0, -950.0]));
        for (name, f) in [("MPJPE", mpjpe as fn(&Pose, &Pose) -> f64), ("N-MPJPE", n_mpjpe), ("P-MPJPE", p_mpjpe)] {
            let (a, b, c) = (f(&pred, &gt), f(&pt, &gt), f(&pt, &gtt));
            assert!(a > 10.0, "{name} {a}");
            assert!((a - b).abs() < 1e-9 && (a - c).abs() < 1e-9, "{name}: {a} {b} {c}");
        }
    }
}

/// Sum of squared errors over all 17 joints.
fn sse(a: &Pose, b: &Pose) -> f64 {
    (0..17).map(|k| dot(sub(a[k], b[k]), sub(a[k], b[k]))).sum()
}

#[test]
fn alignments_are_least_squares_optimal() {
    let gt = skeleton(50);
    let gc = root_centre(&gt);
    let pred = noisy(&similarity(&gt, gt[0], 0.9, &rot_axis([0.0, 1.0, 0.2], 0.5), [0.0; 3]), 7, 80.0);
    let pc = root_centre(&pred);
    // N-MPJPE: no other scale fits better in the least-squares sense.
    let s = n_mpjpe_scale(&pred, &gt);
    let best = sse(&pc.map(|j| scale(j, s)), &gc);
    for ds in [-1e-3, 1e-3, -0.05, 0.05] {
        assert!(sse(&pc.map(|j| scale(j, s + ds)), &gc) > best, "scale {s} + {ds}");
    }
    // P-MPJPE: perturbing the similarity (rotation, scale, shift) only hurts.
    let aligned = procrustes_align(&pred, &gt);
    let best = sse(&aligned, &gc);
    assert!(best < sse(&pc, &gc));
    let mean = scale(aligned.iter().fold([0.0; 3], add), 1.0 / 17.0);
    for (i, axis) in [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, -1.0, 0.5]].into_iter().enumerate() {
        for angle in [-0.01, 0.01] {
            let r = rot_axis(axis, angle);
            let moved = similarity(&aligned, mean, 1.0, &r, [0.0; 3]);
            assert!(sse(&moved, &gc) > best, "rotation {i} by {angle}");
        }
        let moved = similarity(&aligned, mean, 1.0 + 0.003 * (i as f64 - 1.5), &rot_axis(axis, 0.0), [0.0; 3]);
        assert!(sse(&moved, &gc) > best, "scale {i}");
        assert!(sse(&translate(&aligned, scale(axis, 0.5)), &gc) > best, "shift {i}");
    }
}

#[test]
fn p_mpjpe_uses_the_aligned_prediction_as_it_stands() {
    let gt = skeleton(60);
    let gc = root_centre(&gt);
    let pred = noisy(&gt, 9, 80.0);
    let aligned = procrustes_align(&pred, &gt);
    let direct = (1..17).map(|k| norm(sub(aligned[k], gc[k]))).sum::<f64>() / 16.0;
    assert!((p_mpjpe(&pred, &gt) - direct).abs() < 1e-12);
    // The aligned root is not at the origin, and re-centring it would change the figure.
    assert!(norm(aligned[0]) > 1.0, "aligned root {:?}", aligned[0]);
    let recentred = root_centre(&aligned);
    let second = (1..17).map(|k| norm(sub(recentred[k], gc[k]))).sum::<f64>() / 16.0;
    assert!((second - direct).abs() > 1e-3, "{second} vs {direct}");
}

#[test]
fn accumulator_means_over_frames() {
    let mut acc = PoseAccumulator::new();
    assert!(acc.mean().is_none());
    let mut want = [0.0; 3];
    for seed in 0..4 {
        let gt = skeleton(seed + 70);
        let pred = noisy(&gt, seed, 30.0 * (seed + 1) as f64);
        let m = acc.add(&pred, &gt);
        assert_eq!(m, PoseMetrics::of(&pred, &gt));
        want[0] += m.mpjpe / 4.0;
        want[1] += m.n_mpjpe / 4.0;
        want[2] += m.p_mpjpe / 4.0;
    }
    let m = acc.mean().expect("4 frames");
    assert_eq!(m.frames, 4);
    assert_eq!(acc.frames(), 4);
    assert!((m.mpjpe - want[0]).abs() < 1e-9 && (m.n_mpjpe - want[1]).abs() < 1e-9);
    assert!((m.p_mpjpe - want[2]).abs() < 1e-9);
    // Merging frame-weighted means.
    let mut merged = PoseAccumulator::new();
    merged.add_metrics(&m);
    merged.add_metrics(&PoseMetrics { mpjpe: 0.0, n_mpjpe: 0.0, p_mpjpe: 0.0, orientation_deg: 0.0, frames: 4 });
    assert!((merged.mean().unwrap().mpjpe - want[0] / 2.0).abs() < 1e-9);
}

fn test_set(n: usize, seed: u64) -> (Vec<Pose>, Vec<Pose>) {
    let gts: Vec<Pose> = (0..n).map(|i| skeleton(seed + i as u64)).collect();
    let preds = gts.iter().enumerate().map(|(i, g)| noisy(g, seed + 100 + i as u64, 20.0 + 15.0 * i as f64)).collect();
    (preds, gts)
}

#[test]
fn evaluate_groups_frames_by_action() {
    let (preds, gts) = test_set(7, 80);
    let labels = ["Walking", "Eating", "Walking", "Sitting Down", "Eating", "Walking", "Walking"];
    let actions: Vec<String> = labels.iter().map(|s| s.to_string()).collect();
    let report = evaluate(&preds, &gts, Some(&actions)).expect("evaluate");
    assert_eq!(report.overall.frames, 7);
    assert_eq!(report.per_action.keys().collect::<Vec<_>>(), ["Eating", "Sitting Down", "Walking"]);
    let per: Vec<PoseMetrics> = preds.iter().zip(&gts).map(|(p, g)| PoseMetrics::of(p, g)).collect();
    let mean_of =
        |idx: &[usize], f: fn(&PoseMetrics) -> f64| idx.iter().map(|&i| f(&per[i])).sum::<f64>() / idx.len() as f64;
    for (action, idx) in [("Walking", vec![0, 2, 5, 6]), ("Eating", vec![1, 4]), ("Sitting Down", vec![3])] {
        let m = &report.per_action[action];
        assert_eq!(m.frames, idx.len(), "{action}");
        assert!((m.mpjpe - mean_of(&idx, |m| m.mpjpe)).abs() < 1e-9, "{action}");
        assert!((m.n_mpjpe - mean_of(&idx, |m| m.n_mpjpe)).abs() < 1e-9, "{action}");
        assert!((m.p_mpjpe - mean_of(&idx, |m| m.p_mpjpe)).abs() < 1e-9, "{action}");
    }
    // Overall: frame-weighted, not the mean of the three action means.
    let all: Vec<usize> = (0..7).collect();
    assert!((report.overall.mpjpe - mean_of(&all, |m| m.mpjpe)).abs() < 1e-9);
    let of_actions = report.per_action.values().map(|m| m.mpjpe).sum::<f64>() / 3.0;
    assert!((report.overall.mpjpe - of_actions).abs() > 1e-3);
    assert!(report.overall.p_mpjpe < report.overall.mpjpe);

    let table = report.table();
    let lines: Vec<&str> = table.lines().collect();
    assert!(lines[0].contains("MPJPE") && lines[0].contains("N-MPJPE") && lines[0].contains("P-MPJPE"), "{table}");
    assert!(lines[1].starts_with("overall") && lines[1].contains(&format!("{:.1}", report.overall.mpjpe)), "{table}");
    assert!(
        lines[2].contains("Eating") && lines[3].contains("Sitting Down") && lines[4].contains("Walking"),
        "{table}"
    );
    let width = lines[1].len();
    assert!(lines[..5].iter().all(|l| l.len() == width), "rows not aligned:\n{table}");

    // Without actions: the same overall figures, no breakdown.
    let plain = evaluate(&preds, &gts, None).expect("evaluate");
    assert_eq!(plain.overall, report.overall);
    assert!(plain.per_action.is_empty());
}

#[test]
fn report_json_has_the_documented_keys() {
    let (preds, gts) = test_set(3, 90);
    let actions: Vec<String> = ["A", "B", "A"].iter().map(|s| s.to_string()).collect();
    let report = evaluate(&preds, &gts, Some(&actions)).expect("evaluate");
    let dir = tmp_dir("json");
    let path = dir.join("sub").join("pose_metrics.json");
    report.write_json(&path).expect("write");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).expect("read")).expect("json");
    assert!((v["mpjpe"].as_f64().unwrap() - report.overall.mpjpe).abs() < 1e-12);
    assert!((v["n_mpjpe"].as_f64().unwrap() - report.overall.n_mpjpe).abs() < 1e-12);
    assert!((v["p_mpjpe"].as_f64().unwrap() - report.overall.p_mpjpe).abs() < 1e-12);
    assert_eq!(v["frames"], 3);
    assert_eq!(v["unit"], "mm");
    assert_eq!(v["root"], "pelvis");
    assert_eq!(v["joints"], 16);
    assert_eq!(v["per_action"]["A"]["frames"], 2);
    assert_eq!(v["per_action"]["B"]["frames"], 1);
    for key in ["mpjpe", "n_mpjpe", "p_mpjpe"] {
        assert!(v["per_action"]["B"][key].is_f64(), "{key}");
    }
    // Parses back into the report (serde_json's float parsing may differ in the last bit).
    let back: PoseReport = serde_json::from_value(v).expect("parse back");
    let close = |a: &PoseMetrics, b: &PoseMetrics| {
        a.frames == b.frames
            && (a.mpjpe - b.mpjpe).abs() < 1e-9
            && (a.n_mpjpe - b.n_mpjpe).abs() < 1e-9
            && (a.p_mpjpe - b.p_mpjpe).abs() < 1e-9
    };
    assert!(close(&back.overall, &report.overall), "{back:?}");
    assert_eq!(back.per_action.len(), 2);
    assert!(back.per_action.iter().all(|(k, m)| close(m, &report.per_action[k])), "{back:?}");
    assert_eq!((back.unit.as_str(), back.root.as_str(), back.joints), ("mm", "pelvis", 16));
    let leftovers: Vec<_> = std::fs::read_dir(dir.join("sub")).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(leftovers.len(), 1, "{leftovers:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn evaluate_rejects_bad_input() {
    let (preds, gts) = test_set(4, 100);
    let msg = |e: PoseError| e.to_string();
    let e = msg(evaluate(&preds[..3], &gts, None).unwrap_err());
    assert!(e.contains('3') && e.contains('4'), "{e}");
    let e = msg(evaluate(&[], &[], None).unwrap_err());
    assert!(e.contains("no frames"), "{e}");
    let two: Vec<String> = vec!["a".into(), "b".into()];
    let e = msg(evaluate(&preds, &gts, Some(&two)).unwrap_err());
    assert!(e.contains("2 action labels") && e.contains("4 frames"), "{e}");

    let mut bad = gts.clone();
    bad[2][7][1] = f64::NAN;
    let e = msg(evaluate(&preds, &bad, None).unwrap_err());
    assert!(e.contains("ground truth") && e.contains("frame 2") && e.contains("joint 7") && e.contains("spine"), "{e}");
    let mut bad = preds.clone();
    bad[3][16][2] = f64::INFINITY;
    let e = msg(evaluate(&bad, &gts, None).unwrap_err());
    assert!(e.contains("prediction") && e.contains("frame 3") && e.contains("joint 16") && e.contains("inf"), "{e}");
    let mut huge = preds.clone();
    huge[1][4] = [1e200, 0.0, 0.0];
    let e = msg(evaluate(&huge, &gts, None).unwrap_err());
    assert!(e.contains("frame 1") && e.contains("not finite"), "{e}");
}

#[test]
fn npy_round_trip_matches_evaluate() {
    let (preds, gts) = test_set(5, 110);
    let dir = tmp_dir("npy");
    let (pp, gp) = (dir.join("pred.npy"), dir.join("gt.npy"));
    write_npy_f32(&pp, &[5, 17, 3], &flat32(&preds)).unwrap();
    write_npy_f32(&gp, &[5, 17, 3], &flat32(&gts)).unwrap();
    let back = read_poses_npy(&pp).expect("read");
    assert_eq!(back.len(), 5);
    assert_eq!(back[4], round32(&preds[4]));
    let report = eval_npy(&pp, &gp).expect("eval_npy");
    let p32: Vec<Pose> = preds.iter().map(round32).collect();
    let g32: Vec<Pose> = gts.iter().map(round32).collect();
    assert_eq!(report, evaluate(&p32, &g32, None).unwrap());
    // f32 storage moves the figures by far less than 0.01 mm.
    let exact = evaluate(&preds, &gts, None).unwrap();
    assert!((report.overall.p_mpjpe - exact.overall.p_mpjpe).abs() < 1e-2);
    assert!(report.overall.mpjpe > 10.0);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn npy_errors_name_the_file() {
    let (preds, gts) = test_set(3, 120);
    let dir = tmp_dir("npy_errors");
    let gp = dir.join("gt.npy");
    write_npy_f32(&gp, &[3, 17, 3], &flat32(&gts)).unwrap();
    let msg = |e: PoseError| e.to_string();

    let wrong = dir.join("wrong_shape.npy");
    write_npy_f32(&wrong, &[3, 51], &flat32(&preds)).unwrap();
    let e = msg(eval_npy(&wrong, &gp).unwrap_err());
    assert!(e.contains("wrong_shape.npy") && e.contains("[3, 51]") && e.contains("[F, 17, 3]"), "{e}");
    let sixteen = dir.join("sixteen.npy");
    write_npy_f32(&sixteen, &[3, 16, 3], &flat32(&preds)[..3 * 16 * 3]).unwrap();
    let e = msg(eval_npy(&gp, &sixteen).unwrap_err());
    assert!(e.contains("sixteen.npy") && e.contains("[3, 16, 3]"), "{e}");

    let short = dir.join("two_frames.npy");
    write_npy_f32(&short, &[2, 17, 3], &flat32(&preds[..2])).unwrap();
    let e = msg(eval_npy(&short, &gp).unwrap_err());
    assert!(e.contains("two_frames.npy") && e.contains("gt.npy") && e.contains('2') && e.contains('3'), "{e}");

    let empty = dir.join("empty.npy");
    write_npy_f32(&empty, &[0, 17, 3], &[]).unwrap();
    let e = msg(eval_npy(&empty, &gp).unwrap_err());
    assert!(e.contains("empty.npy") && e.contains("no frames"), "{e}");

    let nan = dir.join("nan.npy");
    let mut data = flat32(&preds);
    data[(2 * 17 + 5) * 3] = f32::NAN;
    write_npy_f32(&nan, &[3, 17, 3], &data).unwrap();
    let e = msg(eval_npy(&nan, &gp).unwrap_err());
    assert!(e.contains("nan.npy") && e.contains("frame 2") && e.contains("joint 5") && e.contains("left_knee"), "{e}");
    assert!(e.contains("coordinate x") && e.contains("NaN"), "{e}");
    let inf = dir.join("inf.npy");
    let mut data = flat32(&gts);
    data[(17 + 10) * 3 + 2] = f32::NEG_INFINITY;
    write_npy_f32(&inf, &[3, 17, 3], &data).unwrap();
    let e = msg(eval_npy(&gp, &inf).unwrap_err());
    assert!(e.contains("inf.npy") && e.contains("frame 1") && e.contains("joint 10") && e.contains("head"), "{e}");

    let missing = dir.join("missing.npy");
    let e = msg(eval_npy(&missing, &gp).unwrap_err());
    assert!(e.contains("missing.npy"), "{e}");
    let e = msg(eval_npy(&gp, &missing).unwrap_err());
    assert!(e.contains("missing.npy"), "{e}");
    let text = dir.join("not_npy.npy");
    std::fs::write(&text, b"hello").unwrap();
    let e = msg(eval_npy(&text, &gp).unwrap_err());
    assert!(e.contains("not_npy.npy"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn orientation_error_is_the_angle_procrustes_removes() {
    for (seed, deg) in [(1u64, 0.0f64), (2, 17.0), (3, 65.0), (4, 120.0), (5, 175.0)] {
        let gt = skeleton(seed + 200);
        let rot = rot_axis([0.3, 1.0, -0.2], deg.to_radians());
        // Rotated about the root, scaled and shifted: only the rotation counts.
        let pred = similarity(&gt, gt[0], 0.8, &rot, [40.0, -10.0, 300.0]);
        let got = orientation_error_deg(&pred, &gt);
        assert!((got - deg).abs() < 1e-6, "rotated by {deg} deg: measured {got}");
        assert!((PoseMetrics::of(&pred, &gt).orientation_deg - got).abs() < 1e-12);
    }
    // Joint noise alone gives a small angle, not zero.
    let gt = skeleton(300);
    let a = orientation_error_deg(&noisy(&gt, 1, 30.0), &gt);
    assert!(a > 0.0 && a < 10.0, "{a}");
}

#[test]
fn orientation_summary_has_median_and_share_beyond_90() {
    let o = Orientation::of(&[10.0, 100.0, 30.0, 170.0]);
    assert!((o.median_deg - 65.0).abs() < 1e-12 && (o.over_90 - 0.5).abs() < 1e-12, "{o:?}");
    let o = Orientation::of(&[95.0, 10.0, 20.0]);
    assert!((o.median_deg - 20.0).abs() < 1e-12 && (o.over_90 - 1.0 / 3.0).abs() < 1e-12, "{o:?}");
    assert_eq!(Orientation::of(&[]), Orientation::default());
    // evaluate fills it from the per-frame angles.
    let (preds, gts) = test_set(5, 400);
    let r = evaluate(&preds, &gts, None).unwrap();
    let angles: Vec<f64> = preds.iter().zip(&gts).map(|(p, g)| orientation_error_deg(p, g)).collect();
    assert_eq!(r.orientation, Orientation::of(&angles));
    assert!((r.overall.orientation_deg - angles.iter().sum::<f64>() / 5.0).abs() < 1e-9);
}

#[test]
fn constant_predictor_and_mean_pose() {
    let gts: Vec<Pose> = (0..6).map(|i| skeleton(500 + i)).collect();
    let m = mean_pose(&gts).expect("6 poses");
    // Root-centred means: the root at the origin, each joint the mean of the root-centred joints.
    assert_eq!(m[0], [0.0, 0.0, 0.0]);
    for (j, mj) in m.iter().enumerate() {
        let want: Vec<f64> = (0..3).map(|a| gts.iter().map(|g| root_centre(g)[j][a]).sum::<f64>() / 6.0).collect();
        assert!((0..3).all(|a| (mj[a] - want[a]).abs() < 1e-9), "joint {j}");
    }
    assert!(mean_pose(&[]).is_none());
    let c = evaluate_constant("mean pose", &m, &gts).unwrap();
    let same = evaluate(&vec![m; 6], &gts, None).unwrap();
    assert_eq!((c.metrics, c.orientation), (same.overall, same.orientation));
    assert_eq!(c.what, "mean pose");
    // A control row goes into the table, aligned with the others, and into the JSON.
    let (preds, _) = test_set(6, 500);
    let mut r = evaluate(&preds, &gts, None).unwrap();
    r.controls.insert("mean_pose_train".into(), c.clone());
    let t = r.table();
    let lines: Vec<&str> = t.lines().collect();
    assert!(lines[2].starts_with("controls"), "{t}");
    assert!(lines[3].trim_start().starts_with("mean pose") && lines[3].len() == lines[1].len(), "{t}");
    assert!(lines[3].contains(&format!("{:.1}", c.metrics.n_mpjpe)), "{t}");
    let v: serde_json::Value = serde_json::from_str(&r.to_json()).unwrap();
    assert!((v["controls"]["mean_pose_train"]["n_mpjpe"].as_f64().unwrap() - c.metrics.n_mpjpe).abs() < 1e-9);
    assert_eq!(v["controls"]["mean_pose_train"]["what"], "mean pose");
    assert!(v["orientation"]["median_deg"].is_f64());
    // An older report without the new keys still reads.
    let mut old = v.clone();
    for k in ["controls", "orientation", "orientation_deg"] {
        old.as_object_mut().unwrap().remove(k);
    }
    let back: PoseReport = serde_json::from_value(old).expect("old report");
    assert!(back.controls.is_empty());
}
