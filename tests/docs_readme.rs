//! The README cannot drift from the command line:
//! - its Commands table names every subcommand of `geoaware --help` and, for
//!   each, exactly the flags of its `--help` (the global `--adapter`,
//!   `--kernels`, `--limits` and `--autotune` aside);
//! - every `geoaware` command line of its shell blocks, and the demo line of
//!   `tools/quickstart.sh`, runs as written on small data: the test runs each
//!   line with `bash` in a scratch folder (with `configs/` and `models/`
//!   linked in) and appends the flags that make it small ([`small_flags`]);
//!   the footage lines get a calibration and videos made from a studio
//!   render.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;

mod common;

const BIN: &str = env!("CARGO_BIN_EXE_geoaware");
const GLOBAL_FLAGS: [&str; 6] = ["adapter", "kernels", "limits", "autotune", "help", "version"];

fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn readme() -> String {
    std::fs::read_to_string(repo().join("README.md")).expect("README.md")
}

/// The text of the README section headed `## NAME` (up to the next `## `).
fn section<'a>(text: &'a str, name: &str) -> &'a str {
    let head = format!("\n## {name}\n");
    let start = text.find(&head).unwrap_or_else(|| panic!("README has no section '## {name}'")) + head.len();
    let rest = &text[start..];
    &rest[..rest.find("\n## ").unwrap_or(rest.len())]
}

fn help(args: &[&str]) -> String {
    let out = Command::new(BIN).args(args).arg("--help").output().expect("geoaware runs");
    assert!(out.status.success(), "geoaware {args:?} --help failed");
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The subcommand names of a `--help` text's "Commands:" block.
fn subcommands(help: &str) -> Vec<String> {
    let Some(start) = help.find("Commands:\n") else { return vec![] };
    help[start + 10..]
        .lines()
        .take_while(|l| l.starts_with("  "))
        .filter_map(|l| l.split_whitespace().next())
        .filter(|n| *n != "help")
        .map(str::to_string)
        .collect()
}

/// The long flags of a `--help` text, global ones excluded.
fn flags_of_help(help: &str) -> BTreeSet<String> {
    help.lines()
        .filter_map(|l| {
            let t = l.trim_start();
            let t = if t.starts_with('-') && !t.starts_with("--") { t.get(4..).unwrap_or("") } else { t };
            let f = t.strip_prefix("--")?;
            let name: String = f.chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '-').collect();
            (!GLOBAL_FLAGS.contains(&name.as_str())).then_some(name)
        })
        .collect()
}

/// Every leaf subcommand (`train`, `bench step`, ...) with its flags, from `--help`.
fn cli() -> BTreeMap<String, BTreeSet<String>> {
    let mut out = BTreeMap::new();
    for c in subcommands(&help(&[])) {
        let h = help(&[&c]);
        let children = subcommands(&h);
        if children.is_empty() {
            out.insert(c.clone(), flags_of_help(&h));
        }
        for s in children {
            out.insert(format!("{c} {s}"), flags_of_help(&help(&[&c, &s])));
        }
    }
    out
}

/// The long flags named in a piece of text.
fn flags_in(text: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let b = text.as_bytes();
    let mut i = 0;
    while i + 2 < b.len() {
        if &b[i..i + 2] == b"--" && (i == 0 || !b[i - 1].is_ascii_alphanumeric()) && b[i + 2].is_ascii_lowercase() {
            let name: String = text[i + 2..].chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '-').collect();
            i += 2 + name.len();
            out.insert(name);
        } else {
            i += 1;
        }
    }
    out
}

/// The Commands table: leaf subcommand -> the flags its rows name.
fn table(text: &str, leaves: &BTreeMap<String, BTreeSet<String>>) -> BTreeMap<String, BTreeSet<String>> {
    let mut out: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for row in section(text, "Commands").lines().filter(|l| l.starts_with("| `geoaware")) {
        // The first cell ends at the first `|` outside backticks.
        let mut cell = String::new();
        let mut in_code = false;
        for ch in row[1..].chars() {
            if ch == '`' {
                in_code = !in_code;
            }
            if ch == '|' && !in_code {
                break;
            }
            cell.push(ch);
        }
        for code in cell.split('`').skip(1).step_by(2).filter(|c| c.starts_with("geoaware ")) {
            let words: Vec<&str> = code.split_whitespace().skip(1).collect();
            let two = words.iter().take(2).copied().collect::<Vec<_>>().join(" ");
            let name = if leaves.contains_key(&two) { two } else { words.first().copied().unwrap_or("").to_string() };
            out.entry(name).or_default().extend(flags_in(code));
        }
    }
    out
}

#[test]
fn the_commands_table_matches_every_subcommands_help() {
    let leaves = cli();
    let rows = table(&readme(), &leaves);
    let mut problems = Vec::new();
    for (name, flags) in &leaves {
        match rows.get(name) {
            None => problems.push(format!("README Commands: no row for `geoaware {name}`")),
            Some(doc) => {
                for f in flags.difference(doc) {
                    problems.push(format!("README Commands: `geoaware {name}` lacks --{f} (its --help has it)"));
                }
                for f in doc.difference(flags) {
                    problems.push(format!("README Commands: `geoaware {name}` names --{f}, which its --help lacks"));
                }
            }
        }
    }
    for name in rows.keys().filter(|n| !leaves.contains_key(*n)) {
        problems.push(format!("README Commands: `geoaware {name}` is not a subcommand"));
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

#[test]
fn the_table_checker_catches_a_renamed_flag() {
    let leaves: BTreeMap<String, BTreeSet<String>> =
        [("train".to_string(), ["out", "resume"].iter().map(|s| s.to_string()).collect())].into_iter().collect();
    let text =
        "x\n## Commands\n\n| command | what |\n|---|---|\n| `geoaware train --out RUN [--resum]` | stage one |\n";
    let rows = table(text, &leaves);
    let doc = &rows["train"];
    assert_eq!(leaves["train"].difference(doc).collect::<Vec<_>>(), ["resume"]);
    assert_eq!(doc.difference(&leaves["train"]).collect::<Vec<_>>(), ["resum"]);
}

/// The `geoaware` command lines of the shell blocks of a README section,
/// continuation lines joined, trailing comments dropped.
fn command_lines(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut in_block = false;
    let mut pending = String::new();
    for line in text.lines() {
        if line.starts_with("```") {
            in_block = line == "```sh" && !in_block;
            continue;
        }
        if !in_block {
            continue;
        }
        let line = match line.find("  #") {
            Some(k) => &line[..k],
            None => line,
        };
        let line = line.trim_end();
        pending.push_str(line.trim_start_matches(' '));
        if let Some(p) = pending.strip_suffix('\\') {
            pending = format!("{} ", p.trim_end());
            continue;
        }
        if pending.starts_with("geoaware ") {
            out.push(pending.clone());
        }
        pending.clear();
    }
    out
}

/// The flags appended to a README command line so that it runs in seconds.
fn small_flags(line: &str) -> Vec<&'static str> {
    let studio = [
        "--set",
        "frames_per_action=42",
        "--set",
        r#"subjects=["S1","S5","S9"]"#,
        "--set",
        r#"test_subjects=["S9"]"#,
        "--set",
        r#"actions=["walking"]"#,
        "--set",
        "width=128",
        "--set",
        "height=128",
        "--set",
        r#"png="fast""#,
    ];
    let train = [
        "--set",
        "train.steps=2",
        "--set",
        "model.size=32",
        "--set",
        "batch.size=4",
        "--set",
        "train.checkpoint_every=2",
        "--set",
        "train.preview_every=0",
        "--set",
        "train.prewarm=false",
        "--set",
        r#"loss.perceptual_weights="""#,
    ];
    let words: Vec<&str> = line.split_whitespace().collect();
    match (words.get(1).copied(), words.get(2).copied()) {
        (Some("studio"), _) => studio.to_vec(),
        (Some("train"), _) => train.to_vec(),
        (Some("eval-nvs"), _) => vec!["--stride", "20"],
        (Some("train-pose"), _) => vec!["--set", "train.steps=2", "--set", "bn_batches=2", "--set", "train.batch=8"],
        (Some("sweep"), _) => {
            vec!["--set", r#"budgets=["S1"]"#, "--set", r#"pose_set=["train.steps=2","bn_batches=2","train.batch=8"]"#]
        }
        (Some("demo"), _) => {
            let mut v = train[..8].to_vec();
            v.extend(["--set", r#"loss.perceptual_weights="""#]);
            v.extend(["--pose-set", "train.steps=2", "--pose-set", "bn_batches=2", "--pose-set", "train.batch=8"]);
            v.extend(studio.iter().map(|s| if *s == "--set" { "--studio-set" } else { s }));
            v
        }
        _ => vec![],
    }
}

fn run_line(dir: &Path, line: &str) {
    let extra: Vec<String> = small_flags(line).iter().map(|s| format!("'{s}'")).collect();
    let script = format!("{line} {}", extra.join(" "));
    let bin_dir = Path::new(BIN).parent().unwrap();
    let path = format!("{}:{}", bin_dir.display(), std::env::var("PATH").unwrap_or_default());
    let out = Command::new("bash")
        .arg("-c")
        .arg(&script)
        .current_dir(dir)
        .env("PATH", path)
        .env("GEOAWARE_WEIGHTS_DIR", dir.join("no-weights"))
        .output()
        .expect("bash runs");
    assert!(
        out.status.success(),
        "README line failed: {line}\n(run as: {script})\nstdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("geoaware-readme-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    std::os::unix::fs::symlink(repo().join("configs"), d.join("configs")).unwrap();
    std::os::unix::fs::symlink(repo().join("models"), d.join("models")).unwrap();
    d
}

#[test]
fn the_readme_command_lines_run_on_small_data() {
    if common::gpu().is_none() {
        return;
    }
    let text = readme();
    let lines = command_lines(section(&text, "Commands"));
    assert!(lines.len() >= 10, "the Commands examples: {lines:?}");
    assert!(lines[0].starts_with("geoaware studio "), "the examples start with the studio render: {}", lines[0]);
    let dir = scratch("commands");
    for line in &lines {
        run_line(&dir, line);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_quick_start_demo_line_runs_on_small_data() {
    if common::gpu().is_none() {
        return;
    }
    let text = readme();
    let quick = section(&text, "Quick start (a fresh Debian / Ubuntu machine, as root)");
    assert!(quick.contains("bash tools/quickstart.sh") && quick.contains("bash .ci/run"), "the two commands");
    let script = std::fs::read_to_string(repo().join("tools/quickstart.sh")).unwrap();
    let demo: Vec<&str> = script.lines().filter(|l| l.starts_with("./target/release/geoaware demo ")).collect();
    assert_eq!(demo.len(), 1, "tools/quickstart.sh runs the demo once");
    let dir = scratch("quickstart");
    run_line(&dir, demo[0].trim_start_matches("./target/release/"));
    assert!(dir.join("runs/demo/views/turntable.gif").is_file(), "the demo ran to its last stage");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_footage_lines_run_on_a_capture_made_from_the_studio() {
    if common::gpu().is_none() {
        return;
    }
    if !common::have_ffmpeg() {
        assert!(std::env::var("REQUIRE_FFMPEG").is_err(), "REQUIRE_FFMPEG is set but ffmpeg is missing");
        eprintln!("skipping: no ffmpeg");
        return;
    }
    let text = readme();
    let lines = command_lines(section(&text, "Your own footage"));
    assert!(lines.iter().any(|l| l.starts_with("geoaware import rig ")), "{lines:?}");
    let dir = scratch("footage");
    // A capture of one person: a studio render of S1, its cameras as
    // rig.json and each camera's frames as camN.mp4 (the names the README uses).
    run_line(&dir, "geoaware studio --out capture --set 'rig.cameras=3' --set 'frames_per_action=12' --set 'subjects=[\"S1\",\"S9\"]' --set 'test_subjects=[\"S9\"]' --set 'actions=[\"walking\"]' --set width=128 --set height=128");
    let seq = dir.join("capture/S1/walking");
    let cams: Vec<geoaware::data::format::CameraJson> =
        serde_json::from_str(&std::fs::read_to_string(seq.join("cameras.json")).unwrap()).unwrap();
    let mut rig = serde_json::Map::new();
    for (i, c) in cams.iter().enumerate() {
        let name = format!("cam{}", i + 1);
        rig.insert(
            name.clone(),
            serde_json::json!({"K": c.k, "R": c.r, "t": c.t, "width": c.width, "height": c.height}),
        );
        let st = Command::new(geoaware::import::video::ffmpeg_program())
            .args(["-v", "error", "-y", "-framerate", "25", "-i"])
            .arg(seq.join(&c.name).join("%06d.png"))
            .args(["-c:v", "libx264", "-pix_fmt", "yuv420p", "-crf", "12"])
            .arg(dir.join(format!("{name}.mp4")))
            .status()
            .unwrap();
        assert!(st.success(), "ffmpeg encodes {name}.mp4");
    }
    std::fs::write(dir.join("rig.json"), serde_json::Value::Object(rig).to_string()).unwrap();
    for line in &lines {
        run_line(&dir, line);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn command_lines_are_read_from_shell_blocks_only() {
    let text = "```sh\ngeoaware a --x 1   # note\ngeoaware b \\\n    --y 2\necho no\n```\n```\ngeoaware c\n```\n";
    assert_eq!(command_lines(text), ["geoaware a --x 1", "geoaware b --y 2"]);
}
