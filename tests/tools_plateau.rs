//! `tools/plateau.sh` and `tools/plateau_table.py` end to end on a tiny
//! studio render: every variant trained, measured on both splits and probed,
//! a second call a no-op, a failing variant marked and skipped, the table.

use std::path::Path;
use std::process::Command;

mod common;

const BIN: &str = env!("CARGO_BIN_EXE_geoaware");

fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn plateau(out: &Path, data: &Path, variants: &Path) -> std::process::Output {
    Command::new("bash")
        .arg(repo().join("tools/plateau.sh"))
        .args([out, data, Path::new("4"), variants])
        .current_dir(repo())
        .env("GEOAWARE", BIN)
        .env("CONFIG", "configs/tiny.toml")
        .env("STRIDE", "10")
        .output()
        .expect("bash runs")
}

#[test]
fn the_plateau_study_runs_resumes_and_tabulates() {
    if common::gpu().is_none() {
        return;
    }
    let dir = std::env::temp_dir().join(format!("geoaware-plateau-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let data = dir.join("data");
    let st = Command::new(BIN)
        .args(["studio", "--out"])
        .arg(&data)
        .args(["--set", "width=96", "--set", "height=96", "--set", "frames_per_action=20"])
        .args(["--set", r#"subjects=["S1","S5","S9"]"#, "--set", r#"test_subjects=["S9"]"#])
        .args(["--set", r#"actions=["walking"]"#, "--set", r#"png="fast""#])
        .output()
        .unwrap();
    assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
    let variants = dir.join("variants.txt");
    std::fs::write(&variants, "# a comment\nbase\nslow train.lr=3e-4\nbroken model.size=33\n").unwrap();
    let out = dir.join("study");
    let o = plateau(&out, &data, &variants);
    let log = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(o.status.success(), "{log}\n{}", String::from_utf8_lossy(&o.stderr));
    assert!(log.contains("done: base") && log.contains("done: slow"), "{log}");
    assert!(log.contains("failed: broken"), "an invalid variant is marked, not fatal: {log}");
    for v in ["base", "slow"] {
        for f in ["eval_nvs.json", "eval_nvs_train.json", "eval_nvs_same_view.json", "probe.json", "plateau.done"] {
            assert!(out.join(v).join(f).is_file(), "{v}/{f}");
        }
    }
    assert!(out.join("broken.failed").is_file());
    let cfg = std::fs::read_to_string(out.join("slow/config.toml")).unwrap();
    assert!(cfg.contains("lr = 0.0003"), "the variant's override: {cfg}");
    // A second call finds everything done.
    let again = plateau(&out, &data, &variants);
    let log2 = String::from_utf8_lossy(&again.stdout).into_owned();
    assert!(again.status.success() && !log2.contains("done:"), "{log2}");
    // The table: one row per finished variant, then the two controls.
    let t = Command::new("python3")
        .arg(repo().join("tools/plateau_table.py"))
        .args([out.as_path(), variants.as_path(), Path::new("--csv"), dir.join("table.csv").as_path()])
        .output()
        .unwrap();
    let table = String::from_utf8_lossy(&t.stdout).into_owned();
    assert!(t.status.success(), "{table}{}", String::from_utf8_lossy(&t.stderr));
    let rows: Vec<&str> = table.lines().filter(|l| l.starts_with("| ")).collect();
    assert_eq!(rows.len(), 5, "header, base, slow and the two controls:\n{table}");
    assert!(rows[1].starts_with("| base |") && rows[2].starts_with("| slow | `train.lr=3e-4` | 4 |"), "{table}");
    assert!(rows[3].contains("target background") && rows[4].contains("mean target crop"));
    let csv = std::fs::read_to_string(dir.join("table.csv")).unwrap();
    assert_eq!(csv.lines().count(), 3, "{csv}");
    std::fs::remove_dir_all(&dir).unwrap();
}
