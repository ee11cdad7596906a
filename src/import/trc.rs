//! `.trc` marker files (OpenSim / Pose2Sim) mapped to the 17 Human3.6M joints.
//!
//! The file: tab-separated; line 2 names the header fields (`DataRate`,
//! `Units`, ...) and line 3 holds their values; line 4 is `Frame#`, `Time`
//! and the marker names; data rows follow (`frame time x1 y1 z1 x2 ...`).
//! Units `mm` or `m` (converted to mm).
//!
//! Each joint is the mean of one or more markers, or of joints mapped before
//! it (`@joint`); the first alternative whose markers all exist is used.
//! [`DEFAULT_MAP`] fits Pose2Sim's HALPE / COCO / BODY_25 marker names; any
//! joint can be given instead as `joint=MARKER[+MARKER...]`.

use std::collections::HashMap;

use crate::data::format::JOINTS;

/// The default mapping, in evaluation order: (joint, alternatives).
pub const DEFAULT_MAP: [(&str, &[&str]); 17] = [
    ("pelvis", &["Hip", "MidHip", "Pelvis", "RHip+LHip"]),
    ("right_hip", &["RHip"]),
    ("right_knee", &["RKnee"]),
    ("right_ankle", &["RAnkle"]),
    ("left_hip", &["LHip"]),
    ("left_knee", &["LKnee"]),
    ("left_ankle", &["LAnkle"]),
    ("thorax", &["Neck", "Thorax", "RShoulder+LShoulder"]),
    ("head", &["Head", "HeadTop", "Top_head", "REar+LEar"]),
    ("left_shoulder", &["LShoulder"]),
    ("left_elbow", &["LElbow"]),
    ("left_wrist", &["LWrist"]),
    ("right_shoulder", &["RShoulder"]),
    ("right_elbow", &["RElbow"]),
    ("right_wrist", &["RWrist"]),
    ("spine", &["Spine", "@pelvis+@thorax"]),
    ("neck", &["Nose", "@thorax+@head"]),
];

/// A `.trc` file: frame rate, marker names and positions (mm, `[frame][marker]`).
#[derive(Clone, Debug)]
pub struct Trc {
    pub rate: f64,
    pub markers: Vec<String>,
    pub frames: Vec<Vec<[f64; 3]>>,
}

/// Parses a `.trc` file's text; `Err` names the line and what is wrong.
pub fn parse(text: &str) -> Result<Trc, String> {
    let lines: Vec<&str> = text.lines().collect();
    if lines.len() < 5 {
        return Err("too short for a .trc file (5 header lines)".into());
    }
    let keys: Vec<&str> = lines[1].split('\t').map(str::trim).collect();
    let vals: Vec<&str> = lines[2].split('\t').map(str::trim).collect();
    let field = |k: &str| keys.iter().position(|x| x.eq_ignore_ascii_case(k)).and_then(|i| vals.get(i).copied());
    let rate: f64 = field("DataRate")
        .and_then(|v| v.parse().ok())
        .filter(|r: &f64| *r > 0.0 && r.is_finite())
        .ok_or("line 3: DataRate missing or not a positive number")?;
    let to_mm = match field("Units").unwrap_or("") {
        "mm" => 1.0,
        "m" => 1000.0,
        "cm" => 10.0,
        u => return Err(format!("line 3: Units '{u}'; expected mm, cm or m")),
    };
    let names: Vec<&str> = lines[3].split('\t').map(str::trim).collect();
    if names.len() < 3 || !names[0].starts_with("Frame") {
        return Err("line 4 must start with Frame# and Time, then the marker names".into());
    }
    let markers: Vec<String> = names[2..].iter().filter(|n| !n.is_empty()).map(|n| n.to_string()).collect();
    if markers.is_empty() {
        return Err("line 4 names no marker".into());
    }
    let mut frames = Vec::new();
    for (no, line) in lines.iter().enumerate().skip(5) {
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split('\t').collect();
        let mut row = Vec::with_capacity(markers.len());
        for m in 0..markers.len() {
            let mut p = [f64::NAN; 3];
            for (c, v) in p.iter_mut().enumerate() {
                if let Some(s) = f.get(2 + 3 * m + c).map(|s| s.trim()).filter(|s| !s.is_empty()) {
                    *v = s.parse::<f64>().map_err(|_| format!("line {}: '{s}' is not a number", no + 1))? * to_mm;
                }
            }
            row.push(p);
        }
        frames.push(row);
    }
    if frames.is_empty() {
        return Err("no data rows".into());
    }
    Ok(Trc { rate, markers, frames })
}

/// The 17 joints of every frame (mm), with `overrides` (`joint=SPEC`, SPEC =
/// `MARKER[+MARKER...]` or `@joint` terms) replacing defaults. `Err` names a
/// joint no alternative fits, or the first frame and marker with no value.
pub fn to_joints(trc: &Trc, overrides: &[String]) -> Result<Vec<[[f64; 3]; 17]>, String> {
    let mut map: Vec<(String, Vec<String>)> =
        DEFAULT_MAP.iter().map(|(j, alts)| (j.to_string(), alts.iter().map(|a| a.to_string()).collect())).collect();
    for o in overrides {
        let (j, spec) = o.split_once('=').ok_or_else(|| format!("'{o}': give JOINT=MARKER[+MARKER...]"))?;
        let j = j.trim();
        let entry = map
            .iter_mut()
            .find(|(name, _)| name == j)
            .ok_or_else(|| format!("'{j}' is not a joint; the joints are {}", JOINTS.join(", ")))?;
        entry.1 = vec![spec.trim().to_string()];
    }
    let index: HashMap<&str, usize> = trc.markers.iter().enumerate().map(|(i, m)| (m.as_str(), i)).collect();
    // Resolve each joint to its terms: markers or earlier joints.
    enum Term {
        Marker(usize),
        Joint(usize),
    }
    let mut resolved: Vec<(usize, Vec<Term>)> = Vec::new();
    for (j, alts) in &map {
        let ji = JOINTS.iter().position(|x| x == j).ok_or_else(|| format!("unknown joint {j}"))?;
        let pick = alts.iter().find_map(|a| {
            a.split('+')
                .map(|t| {
                    let t = t.trim();
                    match t.strip_prefix('@') {
                        Some(jn) => {
                            let k = JOINTS.iter().position(|x| *x == jn)?;
                            resolved.iter().any(|(d, _)| *d == k).then_some(Term::Joint(k))
                        }
                        None => index.get(t).map(|&m| Term::Marker(m)),
                    }
                })
                .collect::<Option<Vec<Term>>>()
        });
        match pick {
            Some(terms) => resolved.push((ji, terms)),
            None => {
                return Err(format!(
                    "no marker for joint '{j}' (tried {}); the file has {}; give --trc-joint {j}=MARKER[+MARKER...]",
                    alts.join(" | "),
                    trc.markers.join(", ")
                ))
            }
        }
    }
    let mut out = Vec::with_capacity(trc.frames.len());
    for (f, row) in trc.frames.iter().enumerate() {
        let mut p = [[f64::NAN; 3]; 17];
        for (ji, terms) in &resolved {
            let mut s = [0.0; 3];
            for t in terms {
                let q = match t {
                    Term::Marker(m) => row[*m],
                    Term::Joint(k) => p[*k],
                };
                if q.iter().any(|v| !v.is_finite()) {
                    let what = match t {
                        Term::Marker(m) => format!("marker '{}'", trc.markers[*m]),
                        Term::Joint(k) => format!("joint '{}'", JOINTS[*k]),
                    };
                    return Err(format!(
                        "frame {} (row {}): {what} has no value; fill the gaps first, or import without --poses",
                        f + 1,
                        f + 6
                    ));
                }
                for c in 0..3 {
                    s[c] += q[c] / terms.len() as f64;
                }
            }
            p[*ji] = s;
        }
        out.push(p);
    }
    Ok(out)
}
