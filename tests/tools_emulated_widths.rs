//! `tools/emulated_widths.sh` with a stand-in for cargo that records the
//! environment of each run: every width gets its lane count, a shader cache
//! of its own and `REQUIRE_SUBGROUPS` from 8 lanes on, a `FILE:FILTER`
//! runs only the tests it names; a failing run is
//! reported as FAIL, the others go on, and the script then exits 1.

use std::path::Path;
use std::process::Command;

#[test]
fn each_width_runs_with_its_own_cache_and_the_subgroup_requirement() {
    let dir = std::env::temp_dir().join(format!("geoaware-widths-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let record = dir.join("runs.txt");
    let fake = dir.join("cargo");
    // Records each test run's settings; fails the run at 1024 bits.
    std::fs::write(
        &fake,
        format!(
            "#!/usr/bin/env bash\ncase \" $* \" in *\" --no-run \"*) exit 0;; esac\n\
             echo \"$LP_NATIVE_VECTOR_WIDTH $MESA_SHADER_CACHE_DIR $REQUIRE_SUBGROUPS $*\" >> {}\n\
             [ \"$LP_NATIVE_VECTOR_WIDTH\" != 1024 ]\n",
            record.display()
        ),
    )
    .unwrap();
    Command::new("chmod").arg("+x").arg(&fake).status().unwrap();
    let report = dir.join("report.txt");
    let out = Command::new("bash")
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/emulated_widths.sh"))
        .arg(&report)
        .arg("128 1024 2048")
        .arg("ops_a ops_b:one,two")
        .env("CARGO", &fake)
        .env("MESA_CACHE_ROOT", &dir)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1), "a failed width fails the run: {}", String::from_utf8_lossy(&out.stderr));
    let rep = std::fs::read_to_string(&report).unwrap();
    let lines: Vec<&str> = rep.lines().collect();
    assert_eq!(lines.len(), 6, "{rep}");
    assert!(lines[0].starts_with("width 128 (4 lanes) tests/ops_a.rs: pass"), "{rep}");
    assert!(lines[2].starts_with("width 1024 (32 lanes) tests/ops_a.rs: FAIL"), "{rep}");
    assert!(lines[5].starts_with("width 2048 (64 lanes) tests/ops_b.rs (one two): pass"), "{rep}");
    let runs = std::fs::read_to_string(&record).unwrap();
    let runs: Vec<Vec<&str>> = runs.lines().map(|l| l.split_whitespace().collect()).collect();
    assert_eq!(runs.len(), 6);
    for r in &runs {
        let w = r[0];
        assert!(r[1].ends_with(&format!("mesa-cache-{w}")), "a cache of its own: {r:?}");
        assert_eq!(r[2], if w == "128" { "0" } else { "1" }, "subgroups required from 8 lanes: {r:?}");
        let filters: &[&str] = if r.contains(&"ops_b") { &["--", "one", "two"] } else { &["--"] };
        assert!(r.ends_with(filters), "only the tests named: {r:?}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
