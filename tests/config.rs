//! Config loading: defaults, file, overrides, and errors that name the key.

use geoaware::config::load;
use serde::{Deserialize, Serialize};

#[derive(Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
struct Train {
    steps: u64,
    lr: f64,
}

#[derive(Debug, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
struct Cfg {
    name: String,
    train: Train,
}

#[test]
fn overrides_apply_and_errors_name_the_key() {
    let c: Cfg = load(None, &["train.steps=500".into(), "name=demo".into(), "train.lr=1e-3".into()]).unwrap();
    assert_eq!(c, Cfg { name: "demo".into(), train: Train { steps: 500, lr: 1e-3 } });
    let e = load::<Cfg>(None, &["train.stpes=5".into()]).unwrap_err().to_string();
    assert!(e.contains("stpes"), "{e}");
    let e = load::<Cfg>(None, &["train.steps=fast".into()]).unwrap_err().to_string();
    assert!(e.contains("steps") || e.contains("invalid type"), "{e}");
    let e = load::<Cfg>(None, &["nokey".into()]).unwrap_err().to_string();
    assert!(e.contains("key=value"), "{e}");
    let d = std::env::temp_dir().join(format!("geoaware-cfg-{}.toml", std::process::id()));
    std::fs::write(&d, "name = \"x\"\n[train]\nsteps = \"ten\"\n").unwrap();
    let e = load::<Cfg>(Some(&d), &[]).unwrap_err().to_string();
    assert!(e.contains(&d.display().to_string()), "{e}");
}
