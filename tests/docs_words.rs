//! `tools/check_words.sh`: the project's text speaks of the project only; the
//! check fails on a planted word and passes on the repository.

use std::path::Path;
use std::process::Command;

fn check(dir: &Path) -> (i32, String) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/check_words.sh");
    let out = Command::new("bash").arg(&script).arg(dir).output().expect("bash runs");
    (out.status.code().unwrap_or(-1), String::from_utf8_lossy(&out.stdout).into_owned())
}

#[test]
fn the_word_check_catches_a_planted_word_and_names_file_and_line() {
    let dir = std::env::temp_dir().join(format!("geoaware-words-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("docs")).unwrap();
    std::fs::write(dir.join("docs/clean.md"), "# Training\n\nThe loss falls from 0.9 to 0.4 in 1000 steps.\n").unwrap();
    assert_eq!(check(&dir), (0, String::new()), "a clean tree passes");
    // Built from parts so that this file does not trip the check itself.
    let planted = ["measured in the fifth ", "ses", "sion"].concat();
    std::fs::write(dir.join("docs/notes.md"), format!("# Notes\n\n{planted}\n")).unwrap();
    let (code, out) = check(&dir);
    assert_eq!(code, 1, "{out}");
    assert!(out.contains("docs/notes.md:3:"), "names the file and line: {out}");
    // A URL's path segment is not prose (WebDriver's endpoints).
    std::fs::write(dir.join("docs/notes.md"), ["POST /", "ses", "sion/4f2a/url"].concat()).unwrap();
    assert_eq!(check(&dir), (0, String::new()), "a path segment passes");
    std::fs::write(dir.join("docs/notes.md"), ["see ", "iss", "ue 13"].concat()).unwrap();
    let (code, out) = check(&dir);
    assert_eq!(code, 1, "{out}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_repository_speaks_of_the_project_only() {
    let (code, out) = check(Path::new(env!("CARGO_MANIFEST_DIR")));
    assert_eq!(code, 0, "tools/check_words.sh found:\n{out}");
}
