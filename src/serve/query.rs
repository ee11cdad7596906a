//! What a client may ask of the viewer, parsed and checked: the query
//! strings of the API's GET requests (`?crop=S9/walking/cam0/40&yaw=30`).
//! Nothing here touches a file: a crop is a dataset reference or an upload's
//! id, never a path.

use std::collections::HashMap;

use crate::views::MAX_ANGLE;

/// Most frames of a served turntable GIF.
pub const MAX_FRAMES: usize = 72;

/// A crop a client names.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub enum CropRef {
    /// `SUBJECT/SEQUENCE/CAMERA/FRAME` in the run's dataset.
    Dataset(String),
    /// `upload:N`: the N-th image uploaded to this server.
    Upload(u64),
}

impl CropRef {
    /// Parses `upload:N` or a dataset reference of four non-empty parts
    /// separated by `/` (no `..`, no leading `/`, no `\`).
    pub fn parse(field: &str, text: &str) -> Result<Self, String> {
        if let Some(n) = text.strip_prefix("upload:") {
            return n
                .parse::<u64>()
                .map(CropRef::Upload)
                .map_err(|_| format!("{field}: '{text}' is not an upload id (upload:N, as /api/upload answered)"));
        }
        let parts: Vec<&str> = text.split('/').collect();
        let bad = parts.len() != 4
            || parts.iter().any(|p| p.is_empty() || *p == "." || *p == "..")
            || text.contains('\\')
            || text.chars().any(char::is_control);
        if bad {
            return Err(format!(
                "{field}: '{text}' is not a crop; give SUBJECT/SEQUENCE/CAMERA/FRAME (e.g. S9/walking/cam0/40) \
                 or upload:N"
            ));
        }
        Ok(CropRef::Dataset(text.to_string()))
    }

    /// The text form (what [`CropRef::parse`] reads).
    pub fn text(&self) -> String {
        match self {
            CropRef::Dataset(t) => t.clone(),
            CropRef::Upload(n) => format!("upload:{n}"),
        }
    }
}

/// The background of a view.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub enum BackgroundRef {
    /// The crop's own (white for an upload, as `geoaware render` does for a PNG).
    Own,
    White,
    Black,
    /// Another camera of the crop's sequence, by name or index.
    Camera(String),
}

/// A novel view: the crop, the rotation, the appearance and the background.
#[derive(Clone, Debug, PartialEq)]
pub struct ViewQuery {
    pub crop: CropRef,
    pub yaw: f64,
    pub pitch: f64,
    pub roll: f64,
    /// A second crop whose appearance is blended in with weight `blend`.
    pub appearance: Option<CropRef>,
    pub blend: f64,
    pub background: BackgroundRef,
}

impl ViewQuery {
    /// A key naming the same view for the same query, whatever the order of
    /// its fields (the response cache's key).
    pub fn key(&self) -> String {
        format!(
            "{}|{}|{}|{}|{}|{}|{:?}",
            self.crop.text(),
            self.yaw,
            self.pitch,
            self.roll,
            self.appearance.as_ref().map(CropRef::text).unwrap_or_default(),
            self.blend,
            self.background
        )
    }
}

/// The fields of a query string, percent-decoded; a field given twice is refused.
pub fn fields(query: &str) -> Result<HashMap<String, String>, String> {
    let mut out = HashMap::new();
    for (k, v) in form_urlencoded::parse(query.as_bytes()) {
        if out.insert(k.to_string(), v.to_string()).is_some() {
            return Err(format!("field '{k}' is given twice"));
        }
    }
    Ok(out)
}

/// Refuses fields not in `known` (a misspelt field would otherwise be ignored).
pub fn only(f: &HashMap<String, String>, known: &[&str]) -> Result<(), String> {
    let mut unknown: Vec<&str> = f.keys().map(String::as_str).filter(|k| !known.contains(k)).collect();
    unknown.sort();
    match unknown.first() {
        None => Ok(()),
        Some(k) => Err(format!("unknown field '{k}' (known: {})", known.join(", "))),
    }
}

/// A number field in `[lo, hi]`, `default` when absent.
pub fn number(f: &HashMap<String, String>, name: &str, default: f64, lo: f64, hi: f64) -> Result<f64, String> {
    let Some(t) = f.get(name) else { return Ok(default) };
    let v = t
        .trim()
        .parse::<f64>()
        .ok()
        .filter(|v| v.is_finite())
        .ok_or_else(|| format!("{name}: '{t}' is not a number"))?;
    if v < lo || v > hi {
        return Err(format!("{name}: {v} is not in [{lo}, {hi}]"));
    }
    Ok(v)
}

/// The required `crop` field.
pub fn crop(f: &HashMap<String, String>) -> Result<CropRef, String> {
    let t = f.get("crop").ok_or("field 'crop' is missing (SUBJECT/SEQUENCE/CAMERA/FRAME or upload:N)")?;
    CropRef::parse("crop", t)
}

/// The view fields of a query (`crop`, `yaw`, `pitch`, `roll` in degrees,
/// `appearance`, `blend` in [0, 1], `background`: own, white, black or a camera).
pub fn view(f: &HashMap<String, String>) -> Result<ViewQuery, String> {
    let angle = |n: &str| number(f, n, 0.0, -MAX_ANGLE, MAX_ANGLE);
    let appearance =
        f.get("appearance").filter(|t| !t.is_empty()).map(|t| CropRef::parse("appearance", t)).transpose()?;
    let blend = number(f, "blend", if appearance.is_some() { 1.0 } else { 0.0 }, 0.0, 1.0)?;
    let background = match f.get("background").map(String::as_str).unwrap_or("own") {
        "" | "own" => BackgroundRef::Own,
        "white" => BackgroundRef::White,
        "black" => BackgroundRef::Black,
        cam if !cam.contains(['/', '\\', '.']) && !cam.chars().any(char::is_control) => {
            BackgroundRef::Camera(cam.to_string())
        }
        other => return Err(format!("background: '{other}' is not own, white, black or a camera name")),
    };
    Ok(ViewQuery {
        crop: crop(f)?,
        yaw: angle("yaw")?,
        pitch: angle("pitch")?,
        roll: angle("roll")?,
        appearance,
        blend,
        background,
    })
}

/// The fields a view request knows.
pub const VIEW_FIELDS: [&str; 7] = ["crop", "yaw", "pitch", "roll", "appearance", "blend", "background"];

#[cfg(test)]
mod tests {
    use super::*;

    fn q(s: &str) -> Result<ViewQuery, String> {
        view(&fields(s)?)
    }

    #[test]
    fn crops_are_references_never_paths() {
        assert_eq!(
            CropRef::parse("crop", "S9/walking/cam0/40").unwrap(),
            CropRef::Dataset("S9/walking/cam0/40".into())
        );
        assert_eq!(CropRef::parse("crop", "upload:3").unwrap(), CropRef::Upload(3));
        for bad in
            ["../../etc/passwd", "/etc/a/b/c", "S9/../cam0/4", "a/b/c", "a/b/c/d/e", "a\\b/c/d/e", "upload:x", ""]
        {
            assert!(CropRef::parse("crop", bad).is_err(), "{bad:?} should be refused");
        }
    }

    #[test]
    fn views_parse_with_defaults_and_ranges() {
        let v = q("crop=S9%2Fwalking%2Fcam0%2F4&yaw=30").unwrap();
        assert_eq!((v.yaw, v.pitch, v.roll, v.blend), (30.0, 0.0, 0.0, 0.0));
        assert_eq!(v.background, BackgroundRef::Own);
        let v = q("crop=S9/walking/cam0/4&appearance=S1/walking/cam1/2&background=cam2").unwrap();
        assert_eq!((v.blend, v.background.clone()), (1.0, BackgroundRef::Camera("cam2".into())));
        assert!(q("crop=S9/walking/cam0/4&yaw=400").unwrap_err().contains("yaw"));
        assert!(q("crop=S9/walking/cam0/4&yaw=nan").unwrap_err().contains("not a number"));
        assert!(q("crop=S9/walking/cam0/4&blend=2").unwrap_err().contains("blend"));
        assert!(q("crop=S9/walking/cam0/4&background=../x").is_err());
        assert!(q("yaw=3").unwrap_err().contains("crop"));
        assert!(q("crop=a/b/c/1&crop=a/b/c/2").unwrap_err().contains("twice"));
        let f = fields("crop=a/b/c/1&yw=3").unwrap();
        assert!(only(&f, &VIEW_FIELDS).unwrap_err().contains("'yw'"));
    }

    #[test]
    fn the_key_ignores_field_order() {
        let a = q("crop=a/b/c/1&yaw=3&pitch=4").unwrap();
        let b = q("pitch=4&yaw=3&crop=a/b/c/1").unwrap();
        assert_eq!(a.key(), b.key());
        assert_ne!(a.key(), q("crop=a/b/c/1&yaw=3").unwrap().key());
    }
}
