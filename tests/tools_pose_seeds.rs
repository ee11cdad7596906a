//! `tools/pose_seeds.py`: pose rows over seeds (mean, sample standard
//! deviation, range, count) from evaluation files, missing files left out
//! and named, bad arguments refused.

use std::path::Path;
use std::process::Command;

fn run(args: &[&str]) -> std::process::Output {
    Command::new("python3")
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/pose_seeds.py"))
        .args(args)
        .output()
        .expect("python3 runs")
}

fn eval_json(n_mpjpe: f64, orient: f64, control: f64) -> String {
    format!(
        r#"{{"n_mpjpe": {n_mpjpe}, "orientation": {{"median_deg": {orient}}},
            "controls": {{"mean_pose_labelled": {{"n_mpjpe": {control}}}}}}}"#
    )
}

#[test]
fn seeds_are_summarised_and_missing_files_named() {
    let dir = std::env::temp_dir().join(format!("geoaware-pose-seeds-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    for (name, v) in [("ours_seed1", 200.0), ("ours_seed2", 210.0), ("ours_seed3", 230.0), ("base", 180.0)] {
        std::fs::create_dir_all(dir.join(name)).unwrap();
        std::fs::write(dir.join(name).join("e.json"), eval_json(v, 40.0, 220.0)).unwrap();
    }
    std::fs::create_dir_all(dir.join("ours_seed4")).unwrap(); // not evaluated yet
    let d = dir.display();
    let out = run(&["--file", "e.json", &format!("ours={d}/ours_seed*"), &format!("base={d}/base,{d}/nothing*")]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    // 200, 210, 230: mean 213.3, sample sd 15.3.
    assert!(text.contains("| ours | 213.3 +- 15.3 (200.0-230.0, 3 seeds) | 40.0 +- 0.0"), "{text}");
    assert!(text.contains("| base | 180.0 (1 seed) | 40.0 (1 seed) | 220.0 (1 seed) |"), "{text}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("missing:") && err.contains("ours_seed4"), "{err}");

    let out = run(&[&format!("none={d}/absent*")]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no directory matches"));
    assert!(out.stdout.is_empty(), "no half table on an error");
    let out = run(&["no-equals-sign"]);
    assert_eq!(out.status.code(), Some(2));
    std::fs::write(dir.join("base").join("e.json"), "{").unwrap();
    let out = run(&["--file", "e.json", &format!("base={d}/base")]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not JSON"));
    let _ = std::fs::remove_dir_all(&dir);
}
