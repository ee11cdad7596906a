//! The config reference in `docs/` lists every key of the config structs and
//! no key they lack: each doc page holds a table between
//! `<!-- config-keys: NAME -->` and `<!-- /config-keys -->` whose rows start
//! with the dotted key in backticks (`| \`model.size\` | ...`).

use std::collections::BTreeSet;
use std::path::Path;

use serde::Serialize;

/// The dotted keys of a config's defaults: every leaf value, and every empty
/// table or array of tables (a map such as `train.lr_scale`) as one key.
fn keys_of<T: Serialize>(cfg: &T) -> BTreeSet<String> {
    fn walk(prefix: &str, v: &serde_json::Value, out: &mut BTreeSet<String>) {
        match v {
            serde_json::Value::Object(m) if !m.is_empty() && !prefix.ends_with("lr_scale") => {
                for (k, x) in m {
                    let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
                    walk(&key, x, out);
                }
            }
            _ => {
                out.insert(prefix.to_string());
            }
        }
    }
    let mut out = BTreeSet::new();
    walk("", &serde_json::to_value(cfg).expect("config serialises"), &mut out);
    out
}

/// The keys of the table `NAME` in a doc page (see the module docs).
fn documented_keys(doc: &str, name: &str) -> Result<BTreeSet<String>, String> {
    let text =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join(doc)).map_err(|e| format!("{doc}: {e}"))?;
    let open = format!("<!-- config-keys: {name} -->");
    let start = text.find(&open).ok_or_else(|| format!("{doc}: no `{open}` marker"))?;
    let rest = &text[start + open.len()..];
    let end = rest.find("<!-- /config-keys -->").ok_or_else(|| format!("{doc}: `{open}` is never closed"))?;
    let mut keys = BTreeSet::new();
    for line in rest[..end].lines() {
        let Some(cell) = line.strip_prefix("| `") else { continue };
        let Some(key) = cell.split('`').next() else { continue };
        if !keys.insert(key.to_string()) {
            return Err(format!("{doc}: key `{key}` is listed twice"));
        }
    }
    Ok(keys)
}

fn check<T: Serialize>(cfg: &T, doc: &str, name: &str) -> Vec<String> {
    let want = keys_of(cfg);
    let have = match documented_keys(doc, name) {
        Ok(k) => k,
        Err(e) => return vec![e],
    };
    let mut problems = Vec::new();
    for k in want.difference(&have) {
        problems.push(format!("{doc} ({name}): key `{k}` of the config is not documented"));
    }
    for k in have.difference(&want) {
        problems.push(format!("{doc} ({name}): documented key `{k}` is not a key of the config"));
    }
    problems
}

#[test]
fn config_reference_documents_every_key_and_no_other() {
    let mut problems = Vec::new();
    problems.extend(check(&geoaware::run::TrainConfig::default(), "docs/training.md", "train"));
    problems.extend(check(&geoaware::pose::train::PoseConfig::default(), "docs/pose.md", "pose"));
    problems.extend(check(&geoaware::sweep::SweepConfig::default(), "docs/pose.md", "sweep"));
    problems.extend(check(&geoaware::studio::StudioConfig::default(), "docs/studio.md", "studio"));
    assert!(problems.is_empty(), "the config reference is out of date:\n{}", problems.join("\n"));
}

#[test]
fn the_checker_catches_a_renamed_key() {
    #[derive(Serialize)]
    struct Inner {
        size: usize,
    }
    #[derive(Serialize)]
    struct Cfg {
        seed: u64,
        model: Inner,
    }
    let keys = keys_of(&Cfg { seed: 1, model: Inner { size: 64 } });
    assert_eq!(keys, ["model.size".to_string(), "seed".to_string()].into_iter().collect());
    let dir = std::env::temp_dir().join(format!("geoaware-docs-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let doc = dir.join("page.md");
    std::fs::write(&doc, "<!-- config-keys: x -->\n| key | default |\n|---|---|\n| `seed` | 1 |\n| `model.sise` | 64 |\n<!-- /config-keys -->\n")
        .unwrap();
    let have = documented_keys(doc.to_str().unwrap(), "x").unwrap();
    let missing: Vec<_> = keys.difference(&have).cloned().collect();
    let extra: Vec<_> = have.difference(&keys).cloned().collect();
    assert_eq!(missing, ["model.size"]);
    assert_eq!(extra, ["model.sise"]);
    std::fs::remove_dir_all(&dir).unwrap();
}
