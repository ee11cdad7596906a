//! Typed TOML configs with `--set key=value` overrides.
//!
//! A job's config struct derives `Deserialize` with `deny_unknown_fields`;
//! [`load`] reads the file (or starts from the struct's defaults when no file
//! is given), applies the overrides on the TOML tree (`a.b.c=value`, the value
//! parsed as TOML, else taken as a string) and deserialises, so an unknown key
//! or a wrong type is an error naming the file and the key.

use serde::de::DeserializeOwned;
use serde::Serialize;

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{source_name}: {message}")]
    Invalid { source_name: String, message: String },
    #[error("--set {arg}: {message}")]
    Override { arg: String, message: String },
}

fn parse_value(text: &str) -> toml::Value {
    // `key = <text>` parsed as TOML; bare words become strings.
    match format!("v = {text}").parse::<toml::Table>() {
        Ok(mut t) => t.remove("v").unwrap_or_else(|| toml::Value::String(text.into())),
        Err(_) => toml::Value::String(text.into()),
    }
}

/// Applies one `a.b.c=value` override to a TOML tree.
pub fn apply_override(root: &mut toml::Table, arg: &str) -> Result<(), ConfigError> {
    let err = |message: &str| ConfigError::Override { arg: arg.into(), message: message.into() };
    let (key, value) = arg.split_once('=').ok_or_else(|| err("expected key=value, e.g. train.steps=1000"))?;
    let parts: Vec<&str> = key.trim().split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err(err("empty key segment"));
    }
    let mut table = root;
    for p in &parts[..parts.len() - 1] {
        let entry = table.entry(p.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        table = entry.as_table_mut().ok_or_else(|| err(&format!("'{p}' is not a table")))?;
    }
    table.insert(parts[parts.len() - 1].to_string(), parse_value(value.trim()));
    Ok(())
}

/// Loads a config: `file` (or the defaults of `T` when `None`), then the
/// overrides, then validation by deserialisation into `T`.
pub fn load<T: DeserializeOwned + Serialize + Default>(
    file: Option<&std::path::Path>,
    overrides: &[String],
) -> Result<T, ConfigError> {
    match file {
        Some(p) => {
            let name = p.display().to_string();
            let text = crate::files::read_to_string(p)
                .map_err(|e| ConfigError::Invalid { source_name: name.clone(), message: e.message })?;
            load_text(&text, &name, overrides)
        }
        None => {
            let text = toml::to_string(&T::default())
                .map_err(|e| ConfigError::Invalid { source_name: "defaults".into(), message: e.to_string() })?;
            load_text(&text, "defaults", overrides)
        }
    }
}

/// [`load`] from TOML text; `name` says where it came from in errors.
pub fn load_text<T: DeserializeOwned>(text: &str, name: &str, overrides: &[String]) -> Result<T, ConfigError> {
    let mut table: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| ConfigError::Invalid { source_name: name.into(), message: e.to_string() })?;
    for o in overrides {
        apply_override(&mut table, o)?;
    }
    let label = if overrides.is_empty() { name.to_string() } else { format!("{name} (with --set overrides)") };
    T::deserialize(toml::Value::Table(table))
        .map_err(|e| ConfigError::Invalid { source_name: label, message: e.to_string() })
}

/// The resolved config as TOML text (saved beside a job's outputs). A float
/// field held in f32 is written as the user wrote it (`lr = 0.001`, not its
/// f64 widening `0.0010000000474974513`); reading it back gives the same f32.
pub fn to_toml<T: Serialize>(cfg: &T) -> String {
    let mut value = match toml::Value::try_from(cfg) {
        Ok(v) => v,
        Err(e) => return format!("# could not serialise the config: {e}\n"),
    };
    shortest_floats(&mut value);
    toml::to_string_pretty(&value).unwrap_or_else(|e| format!("# could not serialise the config: {e}\n"))
}

/// Replaces every float that is exactly an f32 by the shortest decimal that
/// reads back as that f32.
fn shortest_floats(v: &mut toml::Value) {
    match v {
        toml::Value::Float(x) if x.is_finite() && (*x as f32) as f64 == *x => {
            if let Ok(short) = (*x as f32).to_string().parse::<f64>() {
                *x = short;
            }
        }
        toml::Value::Array(a) => a.iter_mut().for_each(shortest_floats),
        toml::Value::Table(t) => t.iter_mut().for_each(|(_, v)| shortest_floats(v)),
        _ => {}
    }
}
