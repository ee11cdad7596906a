//! BVH motion capture (CMU-style HIERARCHY / MOTION): parsing, forward
//! kinematics with any Euler channel order, and the map from common joint
//! names (CMU, Mixamo, Poser) to the 17 joints of
//! [`crate::data::format::JOINTS`].

use super::config::BvhConfig;
use super::motion::Pose;
use crate::geom::*;

/// A BVH channel.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Channel {
    Xpos,
    Ypos,
    Zpos,
    Xrot,
    Yrot,
    Zrot,
}

/// One joint of the hierarchy (parents come before their children).
#[derive(Clone, Debug)]
pub struct BvhJoint {
    pub name: String,
    pub parent: Option<usize>,
    /// Offset from the parent, BVH units.
    pub offset: V3,
    pub channels: Vec<Channel>,
    /// Offset of the `End Site`, if any.
    pub end_site: Option<V3>,
}

/// A parsed BVH file.
#[derive(Clone, Debug)]
pub struct Bvh {
    pub joints: Vec<BvhJoint>,
    /// Seconds per frame.
    pub frame_time: f64,
    /// Channel values per frame (rotations in degrees), in hierarchy order.
    pub frames: Vec<Vec<f64>>,
}

/// A BVH error: file, line and what to fix.
#[derive(Debug, thiserror::Error)]
#[error("{file}:{line}: {message}")]
pub struct BvhError {
    pub file: String,
    pub line: usize,
    pub message: String,
}

struct Tokens<'a> {
    toks: Vec<(usize, &'a str)>,
    pos: usize,
    file: &'a str,
}

impl<'a> Tokens<'a> {
    fn err(&self, message: impl Into<String>) -> BvhError {
        let line = self.toks.get(self.pos.min(self.toks.len().saturating_sub(1))).map(|t| t.0).unwrap_or(0);
        BvhError { file: self.file.into(), line, message: message.into() }
    }
    fn next(&mut self, what: &str) -> Result<&'a str, BvhError> {
        let t = self.toks.get(self.pos).map(|t| t.1).ok_or_else(|| self.err(format!("file ends; expected {what}")))?;
        self.pos += 1;
        Ok(t)
    }
    fn expect(&mut self, word: &str) -> Result<(), BvhError> {
        let t = self.next(word)?;
        if t.eq_ignore_ascii_case(word) {
            Ok(())
        } else {
            self.pos -= 1;
            Err(self.err(format!("expected '{word}', found '{t}'")))
        }
    }
    fn number(&mut self, what: &str) -> Result<f64, BvhError> {
        let t = self.next(what)?;
        t.parse::<f64>().map_err(|_| {
            self.pos -= 1;
            self.err(format!("expected a number ({what}), found '{t}'"))
        })
    }
    fn peek(&self) -> Option<&'a str> {
        self.toks.get(self.pos).map(|t| t.1)
    }
}

impl Bvh {
    /// Parses BVH text; `file` names it in errors.
    pub fn parse(text: &str, file: &str) -> Result<Bvh, BvhError> {
        let mut toks = Vec::new();
        for (i, line) in text.lines().enumerate() {
            for t in line.split_whitespace() {
                // "Frame Time:" is two words; keep tokens as written.
                toks.push((i + 1, t));
            }
        }
        let mut tk = Tokens { toks, pos: 0, file };
        tk.expect("HIERARCHY")?;
        tk.expect("ROOT")?;
        let mut joints = Vec::new();
        parse_joint(&mut tk, &mut joints, None)?;
        tk.expect("MOTION")?;
        tk.expect("Frames:")?;
        let n = tk.number("frame count")?;
        if n < 0.0 || n.fract() != 0.0 {
            return Err(tk.err(format!("frame count {n} is not a whole number")));
        }
        tk.expect("Frame")?;
        tk.expect("Time:")?;
        let frame_time = tk.number("frame time")?;
        if frame_time.is_nan() || frame_time <= 0.0 {
            return Err(tk.err("frame time must be positive"));
        }
        let nch: usize = joints.iter().map(|j: &BvhJoint| j.channels.len()).sum();
        let mut frames = Vec::with_capacity(n as usize);
        for f in 0..n as usize {
            let mut v = Vec::with_capacity(nch);
            for c in 0..nch {
                v.push(tk.number(&format!("frame {f} channel {c} of {nch}"))?);
            }
            frames.push(v);
        }
        if let Some(t) = tk.peek() {
            return Err(tk.err(format!("unexpected '{t}' after {n} frames (is 'Frames:' right?)")));
        }
        Ok(Bvh { joints, frame_time, frames })
    }

    /// Global joint positions (BVH units, BVH axes) of frame `f`, plus the end
    /// sites (`None` where a joint has none).
    pub fn positions(&self, f: usize) -> (Vec<V3>, Vec<Option<V3>>) {
        let vals = &self.frames[f];
        let mut rot: Vec<M3> = Vec::with_capacity(self.joints.len());
        let mut pos: Vec<V3> = Vec::with_capacity(self.joints.len());
        let mut ends = Vec::with_capacity(self.joints.len());
        let mut k = 0;
        for j in &self.joints {
            let mut local = IDENTITY;
            let mut tr = j.offset;
            for ch in &j.channels {
                let v = vals[k];
                k += 1;
                match ch {
                    Channel::Xpos => tr[0] += v,
                    Channel::Ypos => tr[1] += v,
                    Channel::Zpos => tr[2] += v,
                    Channel::Xrot => local = mat_mul(&local, &rot_x(deg(v))),
                    Channel::Yrot => local = mat_mul(&local, &rot_y(deg(v))),
                    Channel::Zrot => local = mat_mul(&local, &rot_z(deg(v))),
                }
            }
            let (g, p) = match j.parent {
                None => (local, tr),
                Some(pi) => (mat_mul(&rot[pi], &local), add(pos[pi], mat_vec(&rot[pi], tr))),
            };
            ends.push(j.end_site.map(|e| add(p, mat_vec(&g, e))));
            rot.push(g);
            pos.push(p);
        }
        (pos, ends)
    }
}

fn parse_joint(tk: &mut Tokens, joints: &mut Vec<BvhJoint>, parent: Option<usize>) -> Result<(), BvhError> {
    let name = tk.next("joint name")?.to_string();
    tk.expect("{")?;
    tk.expect("OFFSET")?;
    let offset = [tk.number("offset x")?, tk.number("offset y")?, tk.number("offset z")?];
    let idx = joints.len();
    joints.push(BvhJoint { name: name.clone(), parent, offset, channels: Vec::new(), end_site: None });
    tk.expect("CHANNELS")?;
    let n = tk.number("channel count")?;
    if !(0.0..=6.0).contains(&n) || n.fract() != 0.0 {
        return Err(tk.err(format!("joint '{name}': channel count {n} must be 0 to 6")));
    }
    for _ in 0..n as usize {
        let t = tk.next("channel name")?;
        let ch = match t.to_ascii_lowercase().as_str() {
            "xposition" => Channel::Xpos,
            "yposition" => Channel::Ypos,
            "zposition" => Channel::Zpos,
            "xrotation" => Channel::Xrot,
            "yrotation" => Channel::Yrot,
            "zrotation" => Channel::Zrot,
            _ => {
                tk.pos -= 1;
                return Err(tk.err(format!("joint '{name}': unknown channel '{t}' (use X/Y/Z position/rotation)")));
            }
        };
        joints[idx].channels.push(ch);
    }
    loop {
        let t = tk.next("JOINT, End Site or }")?;
        match t {
            "}" => return Ok(()),
            "JOINT" => parse_joint(tk, joints, Some(idx))?,
            "End" => {
                tk.expect("Site")?;
                tk.expect("{")?;
                tk.expect("OFFSET")?;
                joints[idx].end_site = Some([tk.number("offset x")?, tk.number("offset y")?, tk.number("offset z")?]);
                tk.expect("}")?;
            }
            _ => {
                tk.pos -= 1;
                return Err(tk.err(format!("joint '{name}': expected JOINT, End Site or }}, found '{t}'")));
            }
        }
    }
}

/// Accepted BVH names (lower case, without `_`, spaces or a `prefix:`) for
/// each of the 17 joints, first match wins. `neck` falls back to the midpoint of
/// thorax and head; `head` is the midpoint of the head joint and its end site
/// when it has one (the centre of the skull).
pub const NAME_MAP: [&[&str]; 17] = [
    &["hips", "hip", "pelvis", "root"],
    &["rightupleg", "rightthigh", "rthigh", "rightupperleg", "rhip", "righthip"],
    &["rightleg", "rightshin", "rshin", "rightlowerleg", "rknee", "rightknee"],
    &["rightfoot", "rfoot", "rightankle", "rankle"],
    &["leftupleg", "leftthigh", "lthigh", "leftupperleg", "lhip", "lefthip"],
    &["leftleg", "leftshin", "lshin", "leftlowerleg", "lknee", "leftknee"],
    &["leftfoot", "lfoot", "leftankle", "lankle"],
    &["spine", "abdomen", "spine1", "lowerback"],
    &["neck", "spine2", "chest", "thorax", "upperchest"],
    &["neck1", "neck2"],
    &["head"],
    &["leftarm", "leftupperarm", "lshldr", "leftuparm", "lupperarm", "leftshoulder"],
    &["leftforearm", "leftlowerarm", "lforearm", "leftlowarm", "leftelbow"],
    &["lefthand", "lhand", "leftwrist"],
    &["rightarm", "rightupperarm", "rshldr", "rightuparm", "rupperarm", "rightshoulder"],
    &["rightforearm", "rightlowerarm", "rforearm", "rightlowarm", "rightelbow"],
    &["righthand", "rhand", "rightwrist"],
];

fn norm_name(n: &str) -> String {
    let n = n.rsplit(':').next().unwrap_or(n);
    n.chars().filter(|c| *c != '_' && *c != ' ' && *c != '-').collect::<String>().to_ascii_lowercase()
}

/// The 17-joint poses (world mm, z up) of a BVH clip under `cfg`: every
/// `frame_step`-th frame, at most `max_frames` (0 = all), scaled, axis-converted,
/// centred and grounded as configured. Also returns the clip's fps.
pub fn to_poses(bvh: &Bvh, cfg: &BvhConfig, max_frames: usize, file: &str) -> Result<(Vec<Pose>, f64), BvhError> {
    let err = |m: String| BvhError { file: file.into(), line: 0, message: m };
    let names: Vec<String> = bvh.joints.iter().map(|j| norm_name(&j.name)).collect();
    let find = |cands: &[&str]| cands.iter().find_map(|c| names.iter().position(|n| n == c));
    let mut idx: [Option<usize>; 17] = [None; 17];
    for (k, cands) in NAME_MAP.iter().enumerate() {
        idx[k] = find(cands);
    }
    let missing: Vec<&str> =
        (0..17).filter(|&k| idx[k].is_none() && k != 9).map(|k| crate::data::format::JOINTS[k]).collect();
    if !missing.is_empty() {
        let have: Vec<&str> = bvh.joints.iter().map(|j| j.name.as_str()).collect();
        return Err(err(format!(
            "no BVH joint for {} (accepted names: see studio::bvh::NAME_MAP); the file has: {}",
            missing.join(", "),
            have.join(", ")
        )));
    }
    if cfg.scale.is_nan() || cfg.scale <= 0.0 {
        return Err(err(format!("bvh.scale must be positive, got {}", cfg.scale)));
    }
    let conv = |p: V3| -> V3 {
        let q = scale(p, cfg.scale);
        if cfg.up == "z" {
            q
        } else {
            [q[0], -q[2], q[1]]
        }
    };
    if cfg.up != "y" && cfg.up != "z" {
        return Err(err(format!("bvh.up must be \"y\" or \"z\", got \"{}\"", cfg.up)));
    }
    let step = cfg.frame_step.max(1);
    let mut poses = Vec::new();
    for f in (0..bvh.frames.len()).step_by(step) {
        if max_frames > 0 && poses.len() >= max_frames {
            break;
        }
        let (pos, ends) = bvh.positions(f);
        let mut j = [[0.0; 3]; 17];
        for k in 0..17 {
            if let Some(i) = idx[k] {
                j[k] = conv(pos[i]);
                if k == 10 {
                    if let Some(e) = ends[i] {
                        j[k] = lerp(conv(pos[i]), conv(e), 0.5);
                    }
                }
            }
        }
        if idx[9].is_none() {
            j[9] = lerp(j[8], j[10], 0.5);
        }
        poses.push(j);
    }
    if poses.is_empty() {
        return Err(err("the clip has no frames".into()));
    }
    if cfg.center {
        let n = poses.len() as f64;
        let mx = poses.iter().map(|p| p[0][0]).sum::<f64>() / n;
        let my = poses.iter().map(|p| p[0][1]).sum::<f64>() / n;
        for p in poses.iter_mut() {
            for q in p.iter_mut() {
                q[0] -= mx;
                q[1] -= my;
            }
        }
    }
    if cfg.ground {
        let low = poses.iter().map(|p| p[3][2].min(p[6][2])).fold(f64::INFINITY, f64::min);
        for p in poses.iter_mut() {
            for q in p.iter_mut() {
                q[2] += cfg.ankle_height_mm - low;
            }
        }
    }
    Ok((poses, 1.0 / (bvh.frame_time * step as f64)))
}
