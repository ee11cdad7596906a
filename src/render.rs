//! `geoaware render` and `geoaware latent`: novel views from a trained run
//! (SPEC section 5; the paper's figures 5 to 7) and the geometry latent as
//! a point cloud.
//!
//! # Rotations
//! The crop's latent points (input camera frame) are rotated by
//! `R = R_roll(z) R_pitch(x) R_yaw(up)` and decoded: yaw turns the person
//! about the vertical axis (the world's z axis seen from the crop camera for
//! a dataset crop; the image's up direction, camera -y, for a PNG file), pitch
//! about the camera's x axis, roll about its optical axis. The views are the
//! product of the yaw, pitch and roll lists (in that nesting order).

use std::path::{Path, PathBuf};

use image::{Rgb, RgbImage};

use crate::data::crop::{Aug, MEAN, STD};
use crate::data::loader::{Batch, Dataset, Loader};
use crate::data::sampler::{Item, Sample};
use crate::eval::load_run;
use crate::geom::{mat_mul, mat_vec, rot_axis, M3};
use crate::gpu::Gpu;
use crate::nn::Params;
use crate::plot;
use crate::train::{file_err, HostBatch, NvsEval, TrainConfig, TrainError};

/// Largest angle magnitude accepted (degrees).
pub const MAX_ANGLE: f64 = 360.0;

/// Parses an angle list in degrees: `0,90,180`, a range `start:stop:step`
/// (stop excluded, e.g. `0:360:45`), or a mix (`0,10:40:10`). Every angle
/// is in [-360, 360], and no two are closer than the 0.1 degree of the view
/// files' names (each view is one file).
pub fn parse_angles(text: &str) -> Result<Vec<f64>, String> {
    let mut out = Vec::new();
    for part in text.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let nums: Vec<&str> = part.split(':').collect();
        let num = |s: &str| -> Result<f64, String> {
            let v = s
                .trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| format!("'{s}' is not a number"))?;
            if v.abs() > MAX_ANGLE {
                return Err(format!("{s} is not in [-{MAX_ANGLE}, {MAX_ANGLE}] degrees"));
            }
            Ok(v)
        };
        match nums.as_slice() {
            [v] => out.push(num(v)?),
            [a, b, c] => {
                let (a, b, c) = (num(a)?, num(b)?, num(c)?);
                if c <= 0.0 || b < a {
                    return Err(format!("range '{part}': needs start <= stop and step > 0 (e.g. 0:360:45)"));
                }
                let n = ((b - a) / c - 1e-9).ceil().max(0.0) as usize;
                if n > 3600 {
                    return Err(format!("range '{part}' has {n} angles; at most 3600"));
                }
                out.extend((0..n).map(|k| a + c * k as f64));
            }
            _ => return Err(format!("'{part}': use a number or start:stop:step")),
        }
    }
    if out.is_empty() {
        return Err("no angle given (e.g. 0,90,180 or 0:360:45)".into());
    }
    let mut seen: Vec<(i64, f64)> = Vec::new();
    for &a in &out {
        let key = (a * 10.0).round() as i64;
        if let Some((_, b)) = seen.iter().find(|(k, _)| *k == key) {
            return Err(if a == *b {
                format!("angle {a} is given twice; each view is one file")
            } else {
                format!("angles {b} and {a} name the same view file (angles are written to 0.1 degree)")
            });
        }
        seen.push((key, a));
    }
    Ok(out)
}

/// One crop, ready for the network.
#[derive(Clone, Debug)]
pub struct Crop {
    /// What the user gave (for messages and labels).
    pub label: String,
    /// `[3, S, S]`, normalised.
    pub image: Vec<f32>,
    /// The crop's own background `[3, S, S]` (dataset crops only).
    pub background: Option<Vec<f32>>,
    /// The vertical axis in the crop camera's frame.
    pub up: [f64; 3],
    /// Dataset crops: the sample and its world-to-camera rotation.
    pub sample: Option<(Sample, M3)>,
}

/// Normalises an RGB8 image `[h, w, 3]` to `[3, h, w]`.
fn normalise(img: &RgbImage) -> Vec<f32> {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let mut out = vec![0f32; 3 * w * h];
    for (i, p) in img.pixels().enumerate() {
        for c in 0..3 {
            out[c * w * h + i] = (p[c] as f32 / 255.0 - MEAN[c]) / STD[c];
        }
    }
    out
}

/// What is wrong with a `w x h` image as a crop for a network of side `s`:
/// its centre square (what the network sees) smaller than half the side
/// (so upscaled more than 2x), or less than half of the image.
pub fn crop_warning(w: u32, h: u32, s: usize) -> Option<String> {
    let side = w.min(h) as usize;
    let mut why = Vec::new();
    if 2 * side < s {
        why.push(format!("its centre square ({side} x {side} px) is upscaled to the network's {s} x {s}"));
    }
    if 2 * w.min(h) < w.max(h) {
        why.push(format!(
            "only its centre square ({side} x {side} of {w} x {h} px) is used; crop the image around the person"
        ));
    }
    (!why.is_empty()).then(|| format!("the image is {w} x {h} px: {}", why.join("; ")))
}

/// A PNG (any size) centre-cropped to a square and resized to `s x s`; a
/// warning on stderr when that loses the person (see [`crop_warning`]).
pub fn load_png_square(path: &Path, s: usize) -> Result<RgbImage, TrainError> {
    let img = image::open(path)
        .map_err(|e| {
            file_err(
                path,
                format!(
                    "cannot read the image ({e}); give a PNG crop or a dataset reference SUBJECT/SEQUENCE/CAMERA/FRAME"
                ),
            )
        })?
        .to_rgb8();
    if let Some(w) = crop_warning(img.width(), img.height(), s) {
        eprintln!("warning: {}: {w}", path.display());
    }
    let side = img.width().min(img.height());
    let (x0, y0) = ((img.width() - side) / 2, (img.height() - side) / 2);
    let sq = image::imageops::crop_imm(&img, x0, y0, side, side).to_image();
    Ok(image::imageops::resize(&sq, s as u32, s as u32, image::imageops::FilterType::Triangle))
}

/// Finds `SUBJECT/SEQUENCE/CAMERA/FRAME` (camera by name or index) in `ds`.
pub fn find_sample(ds: &Dataset, text: &str) -> Result<Sample, TrainError> {
    let parts: Vec<&str> = text.split('/').collect();
    let usage = |m: String| {
        TrainError::Usage(format!(
            "'{text}': {m}; a crop is a PNG file or SUBJECT/SEQUENCE/CAMERA/FRAME, e.g. S9/walking/cam0/40"
        ))
    };
    let [subject, name, cam, frame] = parts.as_slice() else {
        return Err(usage("not an existing file, nor 4 parts separated by '/'".into()));
    };
    let (seq, s) =
        ds.sequences.iter().enumerate().find(|(_, s)| s.subject == *subject && s.name == *name).ok_or_else(|| {
            let have: Vec<String> = ds.sequences.iter().take(8).map(|s| s.label()).collect();
            usage(format!("no sequence {subject}/{name} in {} (some: {})", ds.dir.display(), have.join(", ")))
        })?;
    let cam = s
        .cameras
        .iter()
        .position(|c| c.name == *cam)
        .or_else(|| cam.parse::<usize>().ok().filter(|&i| i < s.cameras.len()))
        .ok_or_else(|| {
            let names: Vec<&str> = s.cameras.iter().map(|c| c.name.as_str()).collect();
            usage(format!("no camera '{cam}' (cameras: {})", names.join(", ")))
        })?;
    let frame = frame
        .parse::<usize>()
        .ok()
        .filter(|&f| f < s.frames)
        .ok_or_else(|| usage(format!("frame '{frame}' is not in 0..{}", s.frames)))?;
    Ok(Sample { item: Item { seq, cam, frame }, aug: Aug::NONE })
}

/// The context of a render: the run, its parameters, the dataset (opened
/// only when a dataset reference is used) and the crop loader.
pub struct RenderCtx {
    pub cfg: TrainConfig,
    pub params: Params,
    pub step: u64,
    run: PathBuf,
    data: Option<PathBuf>,
    loader: Option<Loader>,
}

impl RenderCtx {
    /// Loads `run` (config and checkpoint); `data` overrides its `data.root`.
    pub fn open(gpu: &Gpu, run: &Path, data: Option<&Path>) -> Result<Self, TrainError> {
        let (cfg, params, step) = load_run(gpu, run)?;
        Ok(Self { cfg, params, step, run: run.to_path_buf(), data: data.map(Path::to_path_buf), loader: None })
    }

    fn loader(&mut self) -> Result<&Loader, TrainError> {
        if self.loader.is_none() {
            let ds = crate::train::open_run_dataset(&self.cfg, &self.run, self.data.as_deref())?;
            self.loader = Some(Loader::new(ds, self.cfg.crop.crop_config(self.cfg.model.size))?);
        }
        Ok(self.loader.as_ref().expect("set above"))
    }

    /// The crops of dataset samples (image, background, rotation).
    pub fn batch(&mut self, samples: &[Sample]) -> Result<Batch, TrainError> {
        Ok(self.loader()?.batch(samples)?)
    }

    /// Resolves a crop argument: an existing image file, else a dataset reference.
    pub fn crop(&mut self, text: &str) -> Result<Crop, TrainError> {
        let s = self.cfg.model.size;
        let path = Path::new(text);
        if path.is_file() {
            let img = load_png_square(path, s)?;
            return Ok(Crop {
                label: text.into(),
                image: normalise(&img),
                background: None,
                up: [0.0, -1.0, 0.0],
                sample: None,
            });
        }
        let sample = {
            let l = self.loader()?;
            find_sample(&l.dataset, text)?
        };
        let b = self.batch(&[sample])?;
        let r: M3 = crate::geom::m3_at(&b.rotations, 0);
        Ok(Crop {
            label: text.into(),
            image: b.images.clone(),
            background: Some(b.backgrounds.clone()),
            up: mat_vec(&r, [0.0, 0.0, 1.0]),
            sample: Some((sample, r)),
        })
    }

    /// A background argument: `white`, `black`, an image file, or the name
    /// (or index) of another camera of the crop's sequence (its background
    /// seen from that camera's crop of the same frame).
    pub fn background(&mut self, text: &str, crop: &Crop) -> Result<Vec<f32>, TrainError> {
        let s = self.cfg.model.size;
        let flat = |v: u8| normalise(&RgbImage::from_pixel(s as u32, s as u32, Rgb([v, v, v])));
        match text {
            "white" => return Ok(flat(255)),
            "black" => return Ok(flat(0)),
            _ => {}
        }
        let path = Path::new(text);
        if path.is_file() {
            return Ok(normalise(&load_png_square(path, s)?));
        }
        let Some((sample, _)) = crop.sample else {
            return Err(TrainError::Usage(format!(
                "--background '{text}': not white, black or an image file (a camera name needs a dataset crop)"
            )));
        };
        let l = self.loader()?;
        let seq = &l.dataset.sequences[sample.item.seq];
        let cam = seq
            .cameras
            .iter()
            .position(|c| c.name == text)
            .or_else(|| text.parse::<usize>().ok().filter(|&i| i < seq.cameras.len()))
            .ok_or_else(|| {
                let names: Vec<&str> = seq.cameras.iter().map(|c| c.name.as_str()).collect();
                TrainError::Usage(format!(
                    "--background '{text}': not white, black, an image file or a camera of {} ({})",
                    seq.label(),
                    names.join(", ")
                ))
            })?;
        let other = Sample { item: Item { cam, ..sample.item }, aug: Aug::NONE };
        Ok(self.batch(&[other])?.backgrounds)
    }
}

/// The rotation of one view (degrees) about `up`, the camera x and z axes.
pub fn view_rotation(up: [f64; 3], yaw: f64, pitch: f64, roll: f64) -> M3 {
    let ry = rot_axis(up, yaw.to_radians());
    let rp = rot_axis([1.0, 0.0, 0.0], pitch.to_radians());
    let rr = rot_axis([0.0, 0.0, 1.0], roll.to_radians());
    mat_mul(&rr, &mat_mul(&rp, &ry))
}

/// What to render.
#[derive(Clone, Debug, Default)]
pub struct RenderArgs {
    pub run: PathBuf,
    pub image: String,
    pub yaw: Option<String>,
    pub pitch: Option<String>,
    pub roll: Option<String>,
    pub background: Option<String>,
    pub appearance: Option<String>,
    /// Weight of the other crop's appearance (1: a full swap).
    pub blend: f64,
    pub data: Option<PathBuf>,
    pub out: PathBuf,
}

/// Foreground threshold: a pixel is foreground where some channel differs
/// from the decoded background by more than this (RGB in [0, 1]).
pub const FOREGROUND_THRESHOLD: f64 = 0.1;

/// What an appearance swap kept and what it changed, between the render with
/// the crop's own appearance (`plain`) and the swapped one, both `[3, S, S]`
/// normalised. Foreground = where a render differs from the decoded
/// background (the background crop itself encoded and decoded, i.e. the
/// model's picture of the empty scene) by more than [`FOREGROUND_THRESHOLD`].
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SwapEffect {
    /// IoU of the two foreground masks (the silhouette kept: 1).
    pub iou: f64,
    /// Mean |swapped - plain| (RGB in [0, 1]) over pixels foreground in both.
    pub foreground_change: f64,
    /// The same over pixels foreground in neither.
    pub background_change: f64,
    /// Fraction of the pixels foreground in the plain render.
    pub foreground_fraction: f64,
}

/// Foreground mask `[S*S]` of `x` against `decoded_bg` (both `[3, S, S]` normalised).
pub fn foreground_mask(x: &[f32], decoded_bg: &[f32], threshold: f64) -> Vec<bool> {
    mask_rgb(&crate::eval::denormalise(x), &crate::eval::denormalise(decoded_bg), threshold)
}

/// [`foreground_mask`] of images already in RGB [0, 1].
fn mask_rgb(a: &[f64], bg: &[f64], threshold: f64) -> Vec<bool> {
    let n = a.len() / 3;
    (0..n).map(|i| (0..3).any(|c| (a[c * n + i] - bg[c * n + i]).abs() > threshold)).collect()
}

/// Measures an appearance swap (see [`SwapEffect`]).
pub fn swap_effect(plain: &[f32], swapped: &[f32], decoded_bg: &[f32]) -> SwapEffect {
    let den = crate::eval::denormalise;
    let (a, b, bg) = (den(plain), den(swapped), den(decoded_bg));
    let (mp, ms) = (mask_rgb(&a, &bg, FOREGROUND_THRESHOLD), mask_rgb(&b, &bg, FOREGROUND_THRESHOLD));
    let n = mp.len();
    let (mut inter, mut union, mut fg_sum, mut bg_n, mut bg_sum) = (0usize, 0usize, 0f64, 0usize, 0f64);
    for i in 0..n {
        let d = (0..3).map(|c| (a[c * n + i] - b[c * n + i]).abs()).sum::<f64>() / 3.0;
        match (mp[i], ms[i]) {
            (true, true) => {
                inter += 1;
                union += 1;
                fg_sum += d;
            }
            (false, false) => {
                bg_n += 1;
                bg_sum += d;
            }
            _ => union += 1,
        }
    }
    let ratio = |x: f64, k: usize| if k == 0 { 0.0 } else { x / k as f64 };
    SwapEffect {
        iou: if union == 0 { 1.0 } else { inter as f64 / union as f64 },
        foreground_change: ratio(fg_sum, inter),
        background_change: ratio(bg_sum, bg_n),
        foreground_fraction: ratio(mp.iter().filter(|&&m| m).count() as f64, n),
    }
}

/// The swap measured per view (`swap.json` of a render with `--appearance`).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SwapReport {
    /// Appearance source and blend.
    pub appearance: String,
    pub blend: f64,
    pub threshold: f64,
    /// Means over the views.
    pub mean: SwapEffect,
    /// (yaw, pitch, roll, effect) per view.
    pub views: Vec<(f64, f64, f64, SwapEffect)>,
}

/// What a render wrote.
#[derive(Clone, Debug)]
pub struct RenderOutput {
    /// (yaw, pitch, roll, PNG path) per view.
    pub views: Vec<(f64, f64, f64, PathBuf)>,
    pub sheet: PathBuf,
    pub gif: PathBuf,
    /// The decoded views `[3, S, S]` each, normalised.
    pub images: Vec<Vec<f32>>,
    /// With `--appearance`: the views with the crop's own appearance, and the
    /// swap measured against them (also written to `swap.json`).
    pub plain_images: Vec<Vec<f32>>,
    pub swap: Option<(SwapReport, PathBuf)>,
}

/// Decodes `crop` for each rotation in `rots` with `background` and the
/// appearance mixed as `(1 - blend) a_crop + blend a_other`. Returns the
/// outputs `[3, S, S]` each.
pub fn decode_views(
    gpu: &Gpu,
    cfg: &TrainConfig,
    params: &Params,
    crop: &Crop,
    background: &[f32],
    rots: &[M3],
    other: Option<&Crop>,
    blend: f64,
) -> Result<Vec<Vec<f32>>, TrainError> {
    let k = rots.len();
    let b = k + 1;
    let eval = NvsEval::new(gpu, &cfg.model, params, b)?;
    let mut hb = HostBatch::default();
    for r in rots {
        hb.images.extend_from_slice(&crop.image);
        hb.backgrounds.extend_from_slice(background);
        hb.rotations.extend(r.iter().flatten().map(|&v| v as f32));
    }
    hb.images.extend_from_slice(&other.unwrap_or(crop).image);
    hb.backgrounds.extend_from_slice(background);
    hb.rotations.extend([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
    let t = if other.is_some() { blend as f32 } else { 0.0 };
    let mut m = vec![0f32; b * b];
    for i in 0..k {
        m[i * b + i] = 1.0 - t;
        m[i * b + k] += t;
    }
    m[k * b + k] = 1.0;
    hb.perm = (0..b as u32).collect();
    let y = eval.run_with_appearance(gpu, &hb, &m)?;
    let n = crop.image.len();
    Ok((0..k).map(|i| y[i * n..(i + 1) * n].to_vec()).collect())
}

fn tile(x: &[f32], s: usize) -> Result<RgbImage, TrainError> {
    Ok(plot::tile_from_normalised_chw(x, 3, s, s)?)
}

fn write_gif(frames: &[RgbImage], path: &Path, delay_ms: u32) -> Result<(), TrainError> {
    use image::codecs::gif::{GifEncoder, Repeat};
    let ferr = |e: &dyn std::fmt::Display| file_err(path, e);
    let mut bytes = Vec::new();
    {
        let mut enc = GifEncoder::new_with_speed(&mut bytes, 10);
        enc.set_repeat(Repeat::Infinite).map_err(|e| ferr(&e))?;
        for f in frames {
            let rgba = image::DynamicImage::ImageRgb8(f.clone()).to_rgba8();
            let frame = image::Frame::from_parts(rgba, 0, 0, image::Delay::from_numer_denom_ms(delay_ms, 1));
            enc.encode_frame(frame).map_err(|e| ferr(&e))?;
        }
    }
    crate::files::write_atomic(path, &bytes).map_err(|e| ferr(&e))
}

/// Decodes `rots` again with the crop's own appearance and measures the swap
/// of `swapped` (the views with `other`'s appearance) against them; writes
/// `swap.json` in `a.out`. Returns the unswapped views, the report and its path.
#[allow(clippy::too_many_arguments)]
fn measure_swap(
    gpu: &Gpu,
    ctx: &RenderCtx,
    crop: &Crop,
    background: &[f32],
    rots: &[M3],
    combos: &[(f64, f64, f64)],
    swapped: &[Vec<f32>],
    other: &Crop,
    a: &RenderArgs,
) -> Result<(Vec<Vec<f32>>, SwapReport, PathBuf), TrainError> {
    let plain = decode_views(gpu, &ctx.cfg, &ctx.params, crop, background, rots, None, 0.0)?;
    // The model's picture of the empty scene: the background crop encoded and decoded.
    let empty = Crop { image: background.to_vec(), ..crop.clone() };
    let identity = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let decoded_bg =
        decode_views(gpu, &ctx.cfg, &ctx.params, &empty, background, &[identity], None, 0.0)?.pop().unwrap_or_default();
    let views: Vec<(f64, f64, f64, SwapEffect)> = combos
        .iter()
        .zip(plain.iter().zip(swapped))
        .map(|(&(y, p, r), (pl, sw))| (y, p, r, swap_effect(pl, sw, &decoded_bg)))
        .collect();
    let k = views.len().max(1) as f64;
    let mean_of = |f: fn(&SwapEffect) -> f64| views.iter().map(|v| f(&v.3)).sum::<f64>() / k;
    let mean = SwapEffect {
        iou: mean_of(|e| e.iou),
        foreground_change: mean_of(|e| e.foreground_change),
        background_change: mean_of(|e| e.background_change),
        foreground_fraction: mean_of(|e| e.foreground_fraction),
    };
    let report =
        SwapReport { appearance: other.label.clone(), blend: a.blend, threshold: FOREGROUND_THRESHOLD, mean, views };
    let path = a.out.join("swap.json");
    let text = serde_json::to_string_pretty(&report).map_err(|e| file_err(&path, e))?;
    crate::files::write_atomic(&path, text.as_bytes()).map_err(|e| file_err(&path, e))?;
    Ok((plain, report, path))
}

/// `geoaware render` (see the module docs): one PNG per view, a contact
/// sheet (`sheet.png`) and a turntable GIF (`turntable.gif`) in `out`.
pub fn render(gpu: &Gpu, a: &RenderArgs) -> Result<RenderOutput, TrainError> {
    let angles = |v: &Option<String>, what: &str, default: &str| -> Result<Vec<f64>, TrainError> {
        parse_angles(v.as_deref().unwrap_or(default)).map_err(|m| TrainError::Usage(format!("--{what}: {m}")))
    };
    let none_given = a.yaw.is_none() && a.pitch.is_none() && a.roll.is_none();
    let yaws = angles(&a.yaw, "yaw", if none_given { "0:360:45" } else { "0" })?;
    let pitches = angles(&a.pitch, "pitch", "0")?;
    let rolls = angles(&a.roll, "roll", "0")?;
    let n_views = yaws.len() * pitches.len() * rolls.len();
    if n_views > 360 {
        return Err(TrainError::Usage(format!("{n_views} views requested; at most 360")));
    }
    if !(0.0..=1.0).contains(&a.blend) {
        return Err(TrainError::Usage(format!("--blend {} is not in [0, 1]", a.blend)));
    }
    let mut ctx = RenderCtx::open(gpu, &a.run, a.data.as_deref())?;
    let s = ctx.cfg.model.size;
    let crop = ctx.crop(&a.image)?;
    let background = match (&a.background, &crop.background) {
        (Some(b), _) => ctx.background(b, &crop)?,
        (None, Some(own)) => own.clone(),
        (None, None) => ctx.background("white", &crop)?,
    };
    let other = a.appearance.as_deref().map(|t| ctx.crop(t)).transpose()?;
    let mut combos = Vec::new();
    for &y in &yaws {
        for &p in &pitches {
            for &r in &rolls {
                combos.push((y, p, r));
            }
        }
    }
    let rots: Vec<M3> = combos.iter().map(|&(y, p, r)| view_rotation(crop.up, y, p, r)).collect();
    let images = decode_views(gpu, &ctx.cfg, &ctx.params, &crop, &background, &rots, other.as_ref(), a.blend)?;
    std::fs::create_dir_all(&a.out).map_err(|e| file_err(&a.out, e))?;
    let (plain_images, swap) = match &other {
        Some(o) => {
            let (plain, report, path) = measure_swap(gpu, &ctx, &crop, &background, &rots, &combos, &images, o, a)?;
            (plain, Some((report, path)))
        }
        None => (Vec::new(), None),
    };
    let scale = (256 / s.max(1)).max(1) as u32;
    let big = |t: &RgbImage| {
        image::imageops::resize(t, t.width() * scale, t.height() * scale, image::imageops::FilterType::Nearest)
    };
    let mut views = Vec::new();
    let mut frames = Vec::new();
    let mut tiles = Vec::new();
    for (&(y, p, r), img) in combos.iter().zip(&images) {
        let t = tile(img, s)?;
        let path = a.out.join(
            format!("view_yaw{:+07.1}_pitch{:+06.1}_roll{:+06.1}.png", y, p, r).replace('+', "p").replace('-', "m"),
        );
        plot::save_png(&t, &path)?;
        frames.push(big(&t));
        tiles.push(t);
        views.push((y, p, r, path));
    }
    // Sheet: row 1 = input, background (and the appearance source); then the views, 8 per row.
    let mut rows: Vec<Vec<RgbImage>> = vec![vec![tile(&crop.image, s)?, tile(&background, s)?]];
    if let Some(o) = &other {
        rows[0].push(tile(&o.image, s)?);
    }
    for chunk in tiles.chunks(8) {
        rows.push(chunk.to_vec());
    }
    // With a swap: the same views with the crop's own appearance below.
    let plain_tiles = plain_images.iter().map(|x| tile(x, s)).collect::<Result<Vec<_>, _>>()?;
    for chunk in plain_tiles.chunks(8) {
        rows.push(chunk.to_vec());
    }
    let labels: Vec<String> = if other.is_some() {
        vec!["input".into(), "background".into(), format!("appearance x{}", a.blend)]
    } else {
        vec!["input".into(), "background".into()]
    };
    let label_refs: Vec<&str> = labels.iter().map(String::as_str).collect();
    let sheet_img = plot::image_grid(&rows, &label_refs, (128 / s.max(1)).max(1) as u32);
    let sheet = a.out.join("sheet.png");
    plot::save_png(&sheet_img, &sheet)?;
    let gif = a.out.join("turntable.gif");
    write_gif(&frames, &gif, 250)?;
    Ok(RenderOutput { views, sheet, gif, images, plain_images, swap })
}

/// The geometry latent of `crop` (N points `[x, y, z]`, the crop camera's frame).
pub fn latent_points(gpu: &Gpu, ctx: &RenderCtx, crop: &Crop) -> Result<Vec<[f32; 3]>, TrainError> {
    let eval = NvsEval::new(gpu, &ctx.cfg.model, &ctx.params, 1)?;
    let bg = crop.background.clone().unwrap_or_else(|| vec![0.0; crop.image.len()]);
    let hb = HostBatch::unrotated(crop.image.clone(), bg, 1);
    eval.run(gpu, &hb)?;
    let p = gpu.read(&eval.points)?;
    Ok(p.chunks(3).map(|c| [c[0], c[1], c[2]]).collect())
}

/// `geoaware latent`: the crop's geometry latent (N points, the crop
/// camera's frame) as an ASCII PLY file, points coloured by index.
pub fn latent(
    gpu: &Gpu,
    run: &Path,
    image: &str,
    data: Option<&Path>,
    out: &Path,
) -> Result<Vec<[f32; 3]>, TrainError> {
    let mut ctx = RenderCtx::open(gpu, run, data)?;
    let crop = ctx.crop(image)?;
    let pts = latent_points(gpu, &ctx, &crop)?;
    let mut text = format!(
        "ply\nformat ascii 1.0\ncomment geoaware latent of {image} (run {}, step {})\nelement vertex {}\n\
         property float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n",
        run.display(),
        ctx.step,
        pts.len()
    );
    let n = pts.len().max(1);
    for (i, q) in pts.iter().enumerate() {
        let t = i as f64 / n as f64;
        let (r, g, b) = ((255.0 * t) as u8, (255.0 * (1.0 - (2.0 * t - 1.0).abs())) as u8, (255.0 * (1.0 - t)) as u8);
        text.push_str(&format!("{} {} {} {r} {g} {b}\n", q[0], q[1], q[2]));
    }
    crate::files::write_atomic(out, text.as_bytes()).map_err(|e| file_err(out, e))?;
    Ok(pts)
}

/// Maps (x, y) points into a `side` x `side` panel at `x0` (equal scale on
/// both axes, 10 % margin; camera y points down as in the image).
fn panel_map(pts: &[(f64, f64)], x0: f64, top: f64, side: f64) -> impl Fn((f64, f64)) -> (f64, f64) {
    let (mut lo, mut hi) = ((f64::MAX, f64::MAX), (f64::MIN, f64::MIN));
    for p in pts.iter().filter(|p| p.0.is_finite() && p.1.is_finite()) {
        lo = (lo.0.min(p.0), lo.1.min(p.1));
        hi = (hi.0.max(p.0), hi.1.max(p.1));
    }
    let span = (hi.0 - lo.0).max(hi.1 - lo.1).max(1e-9);
    let (cx, cy) = ((lo.0 + hi.0) / 2.0, (lo.1 + hi.1) / 2.0);
    let s = 0.8 * side / span;
    move |p: (f64, f64)| (x0 + side / 2.0 + s * (p.0 - cx), top + side / 2.0 + s * (p.1 - cy))
}

/// `geoaware latent --pose`: a PNG with the crop, its latent points (x, y
/// of the crop camera's frame, coloured by index as in the PLY) and the pose
/// predicted by `pose_run` (joints and bones, x / y in the crop camera's
/// frame), side by side; returns the predicted pose (mm).
pub fn latent_with_pose(
    gpu: &Gpu,
    run: &Path,
    image: &str,
    data: Option<&Path>,
    pose_run: &Path,
    out_png: &Path,
) -> Result<[[f64; 3]; 17], TrainError> {
    crate::pose::train::check_pose_of_run(pose_run, run)?;
    let pred = crate::pose::train::PosePredictor::open(gpu, pose_run)?;
    let mut ctx = RenderCtx::open(gpu, run, data)?;
    let crop = ctx.crop(image)?;
    let pts = latent_points(gpu, &ctx, &crop)?;
    let pose = pred.predict(gpu, &crop.image)?.remove(0);
    let side = 256u32;
    let mut img = RgbImage::from_pixel(3 * side, side + 20, Rgb([255, 255, 255]));
    let s = ctx.cfg.model.size;
    let t = image::imageops::resize(&tile(&crop.image, s)?, side, side, image::imageops::FilterType::Nearest);
    image::imageops::overlay(&mut img, &t, 0, 20);
    let whole = plot::PlotArea::whole(&img);
    let p2: Vec<(f64, f64)> = pts.iter().map(|p| (p[0] as f64, p[1] as f64)).collect();
    let map = panel_map(&p2, side as f64, 20.0, side as f64);
    let n = pts.len().max(1);
    for (i, p) in p2.iter().enumerate() {
        let u = i as f64 / n as f64;
        let c = [(255.0 * u) as u8, (255.0 * (1.0 - (2.0 * u - 1.0).abs())) as u8, (255.0 * (1.0 - u)) as u8];
        let (x, y) = map(*p);
        plot::dot(&mut img, x, y, 5, c, whole);
    }
    let j2: Vec<(f64, f64)> = pose.iter().map(|j| (j[0], j[1])).collect();
    let map = panel_map(&j2, 2.0 * side as f64, 20.0, side as f64);
    for b in crate::data::format::BONES {
        plot::line(&mut img, map(j2[b[0]]), map(j2[b[1]]), [40, 90, 200], whole);
    }
    for j in &j2 {
        let (x, y) = map(*j);
        plot::dot(&mut img, x, y, 7, [200, 40, 40], whole);
    }
    for (k, label) in ["input", "latent points (x, y)", "predicted pose (x, y, mm)"].iter().enumerate() {
        plot::draw_text(&mut img, 4 + (k as u32 * side) as i32, 4, label, [0, 0, 0], 1);
    }
    plot::save_png(&img, out_png)?;
    Ok(pose)
}
