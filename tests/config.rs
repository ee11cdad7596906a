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

/// Every shipped config loads into its job's config type and validates.
#[test]
fn every_shipped_config_loads_and_validates() {
    use geoaware::pose::train::PoseConfig;
    use geoaware::run::TrainConfig;
    use geoaware::studio::config::StudioConfig;
    use geoaware::sweep::SweepConfig;
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
    let mut seen = Vec::new();
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        if !name.ends_with(".toml") {
            continue;
        }
        match name.as_str() {
            "pose.toml" => load::<PoseConfig>(Some(&path), &[]).map(|_| ()).unwrap_or_else(|e| panic!("{name}: {e}")),
            "sweep_demo.toml" | "sweep_large.toml" => {
                let c: SweepConfig = load(Some(&path), &[]).unwrap_or_else(|e| panic!("{name}: {e}"));
                assert!(!c.budgets.is_empty(), "{name}");
            }
            "studio.toml" | "studio_mocap.toml" | "studio_large.toml" => {
                let c: StudioConfig = load(Some(&path), &[]).unwrap_or_else(|e| panic!("{name}: {e}"));
                geoaware::studio::validate(&c).unwrap_or_else(|e| panic!("{name}: {e}"));
            }
            _ => {
                let c: TrainConfig = load(Some(&path), &[]).unwrap_or_else(|e| panic!("{name}: {e}"));
                c.validate().unwrap_or_else(|e| panic!("{name}: {e}"));
            }
        }
        seen.push(name);
    }
    for want in [
        "demo.toml",
        "studio_long.toml",
        "tiny.toml",
        "paper_unet.toml",
        "pose.toml",
        "studio_mocap.toml",
        "studio_large.toml",
        "sweep_large.toml",
    ] {
        assert!(seen.iter().any(|s| s == want), "configs/{want} was not checked: {seen:?}");
    }
    // The long config keeps the appearance head's learning-rate scale.
    let long: TrainConfig = load(Some(&dir.join("studio_long.toml")), &[]).unwrap();
    assert_eq!(long.train.lr_scale.get("appearance"), Some(&0.01));
}
