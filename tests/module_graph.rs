//! `tools/module_graph.py`: the edges between top-level modules, and a
//! circle among them is an error naming the files that make it.

use std::path::Path;
use std::process::Command;

fn graph(src: &Path) -> (i32, String, String) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/module_graph.py");
    let out = Command::new("python3").arg(&script).arg(src).output().expect("python3 runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn write(dir: &Path, file: &str, text: &str) {
    let p = dir.join(file);
    std::fs::create_dir_all(p.parent().unwrap()).unwrap();
    std::fs::write(p, text).unwrap();
}

#[test]
fn a_circle_between_modules_is_found_and_named() {
    let dir = std::env::temp_dir().join(format!("geoaware-graph-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    write(&dir, "lib.rs", "pub mod a;\npub mod b;\npub mod c;\n");
    write(&dir, "a.rs", "use crate::b::thing;\n// crate::c::in_a_comment\n");
    write(&dir, "b/mod.rs", "pub mod inner;\n");
    write(&dir, "b/inner.rs", "use crate::{c::Other, gpu};\n");
    write(&dir, "c.rs", "pub struct Other;\n");
    let (code, out, err) = graph(&dir);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.contains("a -> b: a.rs"), "{out}");
    assert!(out.contains("b -> c: b/inner.rs"), "a braced import counts: {out}");
    assert!(!out.contains("a -> c"), "a comment does not count: {out}");
    // c now uses a: a -> b -> c -> a.
    write(&dir, "c.rs", "pub struct Other;\nfn f() { crate::a::g(); }\n");
    let (code, _, err) = graph(&dir);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("a -> b -> c -> a"), "{err}");
    assert!(err.contains("c -> a: c.rs"), "names the file of each edge: {err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_crate_has_no_circle() {
    let (code, out, err) = graph(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"));
    assert_eq!(code, 0, "tools/module_graph.py:\n{err}");
    assert!(out.contains("no circle"), "{out}");
}
