//! A loaded run with the crops it is given: PNG files or dataset
//! references (`SUBJECT/SEQUENCE/CAMERA/FRAME`), normalised for the network,
//! with their backgrounds and the vertical axis in the crop camera's frame.

use std::path::{Path, PathBuf};

use image::{Rgb, RgbImage};

use super::{file_err, load_run, open_run_dataset, JobError, TrainConfig};
use crate::data::crop::{Aug, MEAN, STD};
use crate::data::loader::{Batch, Dataset, Loader};
use crate::data::sampler::{Item, Sample};
use crate::geom::{mat_vec, M3};
use crate::gpu::Gpu;
use crate::model::forward::{HostBatch, NvsEval};
use crate::nn::Params;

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
pub fn load_png_square(path: &Path, s: usize) -> Result<RgbImage, JobError> {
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
    Ok(square_resize(&img, s))
}

/// The centre square of `img` resized to `s x s` (what the network sees of
/// an image of any size).
pub fn square_resize(img: &RgbImage, s: usize) -> RgbImage {
    let side = img.width().min(img.height());
    let (x0, y0) = ((img.width() - side) / 2, (img.height() - side) / 2);
    let sq = image::imageops::crop_imm(img, x0, y0, side, side).to_image();
    image::imageops::resize(&sq, s as u32, s as u32, image::imageops::FilterType::Triangle)
}

/// Finds `SUBJECT/SEQUENCE/CAMERA/FRAME` (camera by name or index) in `ds`.
pub fn find_sample(ds: &Dataset, text: &str) -> Result<Sample, JobError> {
    let parts: Vec<&str> = text.split('/').collect();
    let usage = |m: String| {
        JobError::Usage(format!(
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
pub struct LoadedRun {
    pub cfg: TrainConfig,
    pub params: Params,
    pub step: u64,
    run: PathBuf,
    data: Option<PathBuf>,
    loader: Option<Loader>,
}

impl LoadedRun {
    /// Loads `run` (config and checkpoint); `data` overrides its `data.root`.
    pub fn open(gpu: &Gpu, run: &Path, data: Option<&Path>) -> Result<Self, JobError> {
        let (cfg, params, step) = load_run(gpu, run)?;
        Ok(Self { cfg, params, step, run: run.to_path_buf(), data: data.map(Path::to_path_buf), loader: None })
    }

    fn loader(&mut self) -> Result<&Loader, JobError> {
        if self.loader.is_none() {
            let ds = open_run_dataset(&self.cfg, &self.run, self.data.as_deref())?;
            self.loader = Some(Loader::new(ds, self.cfg.crop.crop_config(self.cfg.model.size))?);
        }
        Ok(self.loader.as_ref().expect("set above"))
    }

    /// The crops of dataset samples (image, background, rotation).
    pub fn batch(&mut self, samples: &[Sample]) -> Result<Batch, JobError> {
        Ok(self.loader()?.batch(samples)?)
    }

    /// The dataset (opened on first use).
    pub fn dataset(&mut self) -> Result<&Dataset, JobError> {
        Ok(&self.loader()?.dataset)
    }

    /// The root-centred pose (mm) of a dataset sample in its crop camera.
    pub fn pose(&mut self, s: &Sample) -> Result<Vec<[f64; 3]>, JobError> {
        Ok(self.loader()?.pose(s)?)
    }

    /// Resolves a crop argument: an existing image file, else a dataset reference.
    pub fn crop(&mut self, text: &str) -> Result<Crop, JobError> {
        let path = Path::new(text);
        if path.is_file() {
            let img = load_png_square(path, self.cfg.model.size)?;
            return Ok(self.image_crop(text, &img));
        }
        self.dataset_crop(text)
    }

    /// A crop of an RGB image of any size (its centre square, resized), seen
    /// upright by the camera (up = camera -y), with no background of its own.
    pub fn image_crop(&self, label: &str, img: &RgbImage) -> Crop {
        let sq = square_resize(img, self.cfg.model.size);
        Crop { label: label.into(), image: normalise(&sq), background: None, up: [0.0, -1.0, 0.0], sample: None }
    }

    /// The crop of a dataset reference `SUBJECT/SEQUENCE/CAMERA/FRAME` (never
    /// a file: what a server resolves for its clients).
    pub fn dataset_crop(&mut self, text: &str) -> Result<Crop, JobError> {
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
    pub fn background(&mut self, text: &str, crop: &Crop) -> Result<Vec<f32>, JobError> {
        match text {
            "white" => return Ok(self.flat_background(255)),
            "black" => return Ok(self.flat_background(0)),
            _ => {}
        }
        let path = Path::new(text);
        if path.is_file() {
            return Ok(normalise(&load_png_square(path, self.cfg.model.size)?));
        }
        self.camera_background(text, crop)
    }

    /// A background of one grey level `v` (255: white), `[3, S, S]` normalised.
    pub fn flat_background(&self, v: u8) -> Vec<f32> {
        let s = self.cfg.model.size as u32;
        normalise(&RgbImage::from_pixel(s, s, Rgb([v, v, v])))
    }

    /// The background of the crop's frame seen from another camera of its
    /// sequence (`text`: its name or index); dataset crops only.
    pub fn camera_background(&mut self, text: &str, crop: &Crop) -> Result<Vec<f32>, JobError> {
        let Some((sample, _)) = crop.sample else {
            return Err(JobError::Usage(format!(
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
                JobError::Usage(format!(
                    "--background '{text}': not white, black, an image file or a camera of {} ({})",
                    seq.label(),
                    names.join(", ")
                ))
            })?;
        let other = Sample { item: Item { cam, ..sample.item }, aug: Aug::NONE };
        Ok(self.batch(&[other])?.backgrounds)
    }
}

/// The geometry latent of `crop` (N points `[x, y, z]`, the crop camera's frame).
pub fn latent_points(gpu: &Gpu, ctx: &LoadedRun, crop: &Crop) -> Result<Vec<[f32; 3]>, JobError> {
    let eval = NvsEval::new(gpu, &ctx.cfg.model, &ctx.params, 1)?;
    let bg = crop.background.clone().unwrap_or_else(|| vec![0.0; crop.image.len()]);
    let hb = HostBatch::unrotated(crop.image.clone(), bg, 1);
    eval.run(gpu, &hb)?;
    let p = gpu.read(&eval.points)?;
    Ok(p.chunks(3).map(|c| [c[0], c[1], c[2]]).collect())
}
