//! The loader: a dataset opened for training (cameras, poses, boxes), prepared
//! crops in a memory cache (each PNG decoded once), batches of augmented crops
//! (CPU warps, or one GPU dispatch per batch with `ops::warp`) and a prefetch
//! thread (the throughput benchmark is [`super::bench`]).
//!
//! A batch of `B` samples holds, in sample order:
//! - `images`, `backgrounds`: f32 `[B, 3, S, S]`, ImageNet-normalised
//!   ([`crop::MEAN`], [`crop::STD`]); the background is the camera's
//!   `background.png` cropped with the same warp;
//! - `rotations`: f32 `[B, 3, 3]` row-major world-to-crop-camera rotations;
//! - `poses`: f32 `[B, 17, 3]` root-centred joints in the crop camera, mm
//!   (NaN for a sequence without `poses.npy`);
//! - `items`: which (sequence, camera, frame) and augmentation each sample is.

use std::collections::{HashMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use super::camera::{Camera, M3, V3};
use super::crop::{self, CropConfig, CropGeom, CropView, Item, Sample};
use super::format::{self, BoxesJson, CameraJson, DatasetInfo, FormatError};
use super::validate::{self, ValidateOptions};
use crate::gpu::{Gpu, GpuError, Kernel, Tensor};

/// Loader errors; each names the file or the sample and says what to do.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error("{dir}: the dataset has {count} problem(s); run `geoaware validate {dir}` for the list. First: {first}")]
    Invalid { dir: String, count: usize, first: String },
    #[error(transparent)]
    Format(#[from] FormatError),
    #[error("{path}: cannot decode the image: {message}")]
    Image { path: String, message: String },
    #[error("sequence '{seq}', camera '{cam}', frame {frame}: {message}")]
    Crop { seq: String, cam: String, frame: usize, message: String },
    #[error("{0}")]
    Usage(String),
    #[error(transparent)]
    Gpu(#[from] GpuError),
}

pub type Result<T> = std::result::Result<T, DataError>;

/// One sequence: cameras, per-frame world joints and optional boxes.
#[derive(Clone, Debug)]
pub struct Sequence {
    pub subject: String,
    pub name: String,
    pub action: String,
    /// `train` or `test` (the subject's split).
    pub split: String,
    /// `DIR/<subject>/<name>`.
    pub dir: PathBuf,
    pub frames: usize,
    pub fps: f64,
    pub cameras: Vec<Camera>,
    /// `[frame][joint]`, world coordinates, mm; empty for an unlabelled
    /// sequence (no `poses.npy`; its crops come from `boxes.json`).
    pub poses: Vec<[V3; 17]>,
    /// `[camera][frame]` pixel boxes `[x0, y0, x1, y1]` from `boxes.json`.
    pub boxes: Option<Vec<Vec<[f64; 4]>>>,
}

impl Sequence {
    /// `subject/name`, for messages.
    pub fn label(&self) -> String {
        format!("{}/{}", self.subject, self.name)
    }

    /// Whether the sequence has 3D poses (`poses.npy`).
    pub fn labelled(&self) -> bool {
        !self.poses.is_empty()
    }
}

/// A dataset opened for training or testing.
#[derive(Clone, Debug)]
pub struct Dataset {
    pub dir: PathBuf,
    pub info: DatasetInfo,
    pub sequences: Vec<Sequence>,
}

impl Dataset {
    /// Validates `dir` (image headers only, see [`validate::validate_with`]) and
    /// loads its metadata; any problem is an error pointing to `geoaware validate`.
    pub fn open(dir: &Path) -> Result<Dataset> {
        let report = validate::validate_with(dir, &ValidateOptions { decode: false });
        if let Some(first) = report.problems.first() {
            return Err(DataError::Invalid {
                dir: dir.display().to_string(),
                count: report.problems.len(),
                first: first.to_string(),
            });
        }
        let info: DatasetInfo = format::read_json(&dir.join("dataset.json"))?;
        let mut sequences = Vec::new();
        for s in &info.sequences {
            let sdir = dir.join(&s.subject).join(&s.name);
            let cams_json: Vec<CameraJson> = format::read_json(&sdir.join("cameras.json"))?;
            let cameras = cams_json
                .iter()
                .map(Camera::from_json)
                .collect::<std::result::Result<Vec<_>, String>>()
                .map_err(|m| DataError::Usage(format!("{}: {m}", sdir.join("cameras.json").display())))?;
            let ppath = sdir.join("poses.npy");
            let poses = if crate::files::something_at(&ppath) {
                format::poses_of(&format::read_npy_f32(&ppath)?.1)
            } else {
                Vec::new()
            };
            let bpath = sdir.join("boxes.json");
            let boxes = if bpath.exists() {
                let b: BoxesJson = format::read_json(&bpath)?;
                Some(cameras.iter().map(|c| b.get(&c.name).cloned().unwrap_or_default()).collect())
            } else {
                None
            };
            let split = info.subjects.iter().find(|x| x.name == s.subject).map(|x| x.split.clone()).unwrap_or_default();
            sequences.push(Sequence {
                subject: s.subject.clone(),
                name: s.name.clone(),
                action: s.action.clone(),
                split,
                dir: sdir,
                frames: s.frames,
                fps: s.fps,
                cameras,
                poses,
                boxes,
            });
        }
        Ok(Dataset { dir: dir.to_path_buf(), info, sequences })
    }

    /// Subject names of a split (`train` / `test`), in dataset.json order.
    pub fn subjects(&self, split: &str) -> Vec<String> {
        self.info.subjects.iter().filter(|s| s.split == split).map(|s| s.name.clone()).collect()
    }

    /// Indices of the sequences whose subject's split is `split` (`train` / `test`).
    pub fn split_sequences(&self, split: &str) -> Vec<usize> {
        (0..self.sequences.len()).filter(|&i| self.sequences[i].split == split).collect()
    }

    /// Indices of the sequences of these subjects.
    pub fn sequences_of(&self, subjects: &[String]) -> Vec<usize> {
        (0..self.sequences.len()).filter(|&i| subjects.contains(&self.sequences[i].subject)).collect()
    }
}

/// An RGB8 image, HWC.
#[derive(Clone, Debug)]
pub struct Rgb {
    pub width: usize,
    pub height: usize,
    pub data: Vec<u8>,
}

/// Decodes a PNG (any colour type) to RGB8.
pub fn read_rgb(path: &Path) -> Result<Rgb> {
    let ierr = |m: String| DataError::Image { path: path.display().to_string(), message: m };
    let bytes = crate::files::read(path).map_err(FormatError::from)?;
    let img = image::load_from_memory_with_format(&bytes, image::ImageFormat::Png).map_err(|e| ierr(e.to_string()))?;
    let rgb = img.to_rgb8();
    Ok(Rgb { width: rgb.width() as usize, height: rgb.height() as usize, data: rgb.into_raw() })
}

/// A prepared crop: the unaugmented virtual-camera images (`p x p` RGB8 HWC)
/// of a frame and of its camera's background, and the crop's geometry.
#[derive(Clone, Debug)]
pub struct Prepared {
    pub geom: CropGeom,
    pub p: usize,
    pub image: Vec<u8>,
    pub background: Vec<u8>,
}

/// Cache statistics.
#[derive(Clone, Copy, Debug, Default)]
pub struct CacheStats {
    pub entries: usize,
    pub bytes: usize,
    pub hits: u64,
    pub misses: u64,
}

#[derive(Default)]
struct Cache {
    map: HashMap<Item, Arc<Prepared>>,
    order: VecDeque<Item>,
    stats: CacheStats,
}

/// A batch of samples (see the module notes for the layouts).
#[derive(Clone, Debug)]
pub struct Batch {
    pub n: usize,
    pub size: usize,
    pub images: Vec<f32>,
    pub backgrounds: Vec<f32>,
    pub rotations: Vec<f32>,
    pub poses: Vec<f32>,
    pub items: Vec<Sample>,
}

/// Crops, labels and cached prepared crops of one dataset.
pub struct Loader {
    pub dataset: Arc<Dataset>,
    pub cfg: CropConfig,
    /// Side of the prepared crops.
    pub p: usize,
    cache: Mutex<Cache>,
    backgrounds: Mutex<HashMap<(usize, usize), Arc<Rgb>>>,
    lut: [[f32; 256]; 3],
}

impl Loader {
    pub fn new(dataset: Arc<Dataset>, cfg: CropConfig) -> Result<Loader> {
        if let Err((field, message)) = cfg.check() {
            return Err(DataError::Usage(format!("crop config: {field}: {message}")));
        }
        let p = crop::prepared_size(cfg.size, cfg.rotate_deg, cfg.scale_jitter);
        Ok(Loader {
            dataset,
            cfg,
            p,
            cache: Mutex::new(Cache::default()),
            backgrounds: Mutex::new(HashMap::new()),
            lut: crop::norm_lut(),
        })
    }

    fn seq_cam(&self, it: Item) -> Result<(&Sequence, &Camera)> {
        let s =
            self.dataset.sequences.get(it.seq).ok_or_else(|| DataError::Usage(format!("no sequence {}", it.seq)))?;
        let c =
            s.cameras.get(it.cam).ok_or_else(|| DataError::Usage(format!("{}: no camera {}", s.label(), it.cam)))?;
        if it.frame >= s.frames {
            return Err(DataError::Usage(format!("{}: no frame {} ({} frames)", s.label(), it.frame, s.frames)));
        }
        Ok((s, c))
    }

    fn crop_err(&self, it: Item, message: String) -> DataError {
        let s = &self.dataset.sequences[it.seq];
        DataError::Crop { seq: s.label(), cam: s.cameras[it.cam].name.clone(), frame: it.frame, message }
    }

    /// The crop's virtual camera: from `boxes.json` when present and
    /// `use_boxes`, else from the projected joints.
    pub fn geometry(&self, it: Item) -> Result<CropGeom> {
        let (s, cam) = self.seq_cam(it)?;
        let g = match (&s.boxes, self.cfg.use_boxes) {
            (Some(b), true) => match b.get(it.cam).and_then(|v| v.get(it.frame)) {
                Some(bx) => CropGeom::around_box(cam, bx, self.cfg.margin),
                None => Err("boxes.json has no box for this camera and frame".into()),
            },
            _ => match s.poses.get(it.frame) {
                Some(pose) => {
                    let pts: Vec<V3> = pose.iter().map(|p| cam.to_cam(p)).collect();
                    CropGeom::around(&pts, self.cfg.margin)
                }
                None if s.boxes.is_some() => {
                    Err("the sequence has no 3D poses, only boxes.json; set crop.use_boxes = true".into())
                }
                None => Err("the sequence has neither poses.npy nor boxes.json".into()),
            },
        };
        g.map_err(|m| self.crop_err(it, m))
    }

    /// The crop camera of a sample (augmentation applied).
    pub fn view(&self, s: &Sample) -> Result<CropView> {
        let (_, cam) = self.seq_cam(s.item)?;
        Ok(self.geometry(s.item)?.view(cam, self.cfg.size, s.aug))
    }

    /// Root-centred pose (mm) of a sample in its crop camera.
    pub fn pose(&self, s: &Sample) -> Result<Vec<V3>> {
        let (seq, cam) = self.seq_cam(s.item)?;
        match seq.poses.get(s.item.frame) {
            Some(p) => Ok(self.view(s)?.pose(cam, p)),
            None => Err(self.crop_err(s.item, "the sequence has no 3D poses (no poses.npy)".into())),
        }
    }

    fn background(&self, seq: usize, cam: usize) -> Result<Arc<Rgb>> {
        if let Some(b) = self.backgrounds.lock().expect("lock").get(&(seq, cam)) {
            return Ok(b.clone());
        }
        let s = &self.dataset.sequences[seq];
        let b = Arc::new(read_rgb(&s.dir.join(format::background_path(&s.cameras[cam].name)))?);
        self.backgrounds.lock().expect("lock").insert((seq, cam), b.clone());
        Ok(b)
    }

    /// The prepared crop of an item, from the cache or made now (decodes the PNG).
    pub fn prepared(&self, it: Item) -> Result<Arc<Prepared>> {
        {
            let mut c = self.cache.lock().expect("lock");
            if let Some(p) = c.map.get(&it).cloned() {
                c.stats.hits += 1;
                return Ok(p);
            }
            c.stats.misses += 1;
        }
        let (s, cam) = self.seq_cam(it)?;
        let geom = self.geometry(it)?;
        let view = geom.prepared_view(cam, self.cfg.size, self.p);
        let frame = read_rgb(&s.dir.join(format::frame_path(&cam.name, it.frame)))?;
        let bg = self.background(it.seq, it.cam)?;
        let warp = |im: &Rgb| crop::warp_rgb8(&im.data, im.width, im.height, &view.h, self.p, self.p, crop::FILL_RGB);
        let prep = Arc::new(Prepared { geom, p: self.p, image: warp(&frame), background: warp(&bg) });
        let bytes = 6 * self.p * self.p;
        let mut c = self.cache.lock().expect("lock");
        let budget = self.cfg.cache_mib << 20;
        while c.stats.bytes + bytes > budget {
            let Some(old) = c.order.pop_front() else { break };
            if c.map.remove(&old).is_some() {
                c.stats.bytes -= bytes;
            }
        }
        if bytes <= budget && c.map.insert(it, prep.clone()).is_none() {
            c.order.push_back(it);
            c.stats.bytes += bytes;
        }
        c.stats.entries = c.map.len();
        Ok(prep)
    }

    pub fn cache_stats(&self) -> CacheStats {
        self.cache.lock().expect("lock").stats
    }

    /// Labels of a batch (rotations `[B,3,3]`, poses `[B,17,3]`) and the
    /// prepared crops with their augmentation homographies (for the GPU path).
    pub fn batch_meta(&self, samples: &[Sample]) -> Result<(Batch, Vec<Arc<Prepared>>, Vec<M3>)> {
        let mut b = Batch {
            n: samples.len(),
            size: self.cfg.size,
            images: Vec::new(),
            backgrounds: Vec::new(),
            rotations: Vec::with_capacity(9 * samples.len()),
            poses: Vec::with_capacity(51 * samples.len()),
            items: samples.to_vec(),
        };
        let (mut preps, mut homs) = (Vec::new(), Vec::new());
        for s in samples {
            let (seq, cam) = self.seq_cam(s.item)?;
            let prep = self.prepared(s.item)?;
            let view = prep.geom.view(cam, self.cfg.size, s.aug);
            b.rotations.extend(view.rot.iter().flatten().map(|&v| v as f32));
            match seq.poses.get(s.item.frame) {
                Some(p) => b.poses.extend(view.pose(cam, p).iter().flatten().map(|&v| v as f32)),
                // Unlabelled: NaN, which every pose job refuses before reading.
                None => b.poses.extend([f32::NAN; 51]),
            }
            homs.push(crop::aug_homography(self.p, self.cfg.size, prep.geom.focal(self.cfg.size), s.aug));
            preps.push(prep);
        }
        Ok((b, preps, homs))
    }

    /// A batch with its pixels warped on the CPU.
    pub fn batch(&self, samples: &[Sample]) -> Result<Batch> {
        let (mut b, preps, homs) = self.batch_meta(samples)?;
        let (s, p) = (self.cfg.size, self.p);
        let n = 3 * s * s;
        b.images = vec![0.0; samples.len() * n];
        b.backgrounds = vec![0.0; samples.len() * n];
        for (i, (prep, h)) in preps.iter().zip(&homs).enumerate() {
            crop::warp_normalised(&prep.image, p, p, h, s, &self.lut, &mut b.images[i * n..(i + 1) * n]);
            crop::warp_normalised(&prep.background, p, p, h, s, &self.lut, &mut b.backgrounds[i * n..(i + 1) * n]);
        }
        Ok(b)
    }

    /// Prepares (decodes and caches) every item on `threads` threads; returns how many.
    pub fn warm(&self, items: &[Item], threads: usize) -> Result<usize> {
        let chunk = items.len().div_ceil(threads.max(1)).max(1);
        std::thread::scope(|sc| {
            let hs: Vec<_> = items
                .chunks(chunk)
                .map(|part| sc.spawn(move || part.iter().try_for_each(|&it| self.prepared(it).map(|_| ()))))
                .collect();
            hs.into_iter()
                .try_for_each(|h| h.join().unwrap_or_else(|_| Err(DataError::Usage("a crop thread panicked".into()))))
        })?;
        Ok(items.len())
    }
}

/// GPU crops: one warp dispatch each for images and backgrounds of a batch of
/// `b` samples. `images` and `backgrounds` (`[b, 3, S, S]`) stay on the GPU
/// for the training step; [`GpuCropper::upload`] writes a batch's prepared
/// crops (normalised on the CPU) and homographies, then run `kernels`.
pub struct GpuCropper {
    pub b: usize,
    pub p: usize,
    pub s: usize,
    src_img: Tensor,
    src_bg: Tensor,
    homs: Tensor,
    pub images: Tensor,
    pub backgrounds: Tensor,
    /// The two warp kernels (push them into the step's plan, or `gpu.run_kernel`).
    pub kernels: [Kernel; 2],
    lut: [[f32; 256]; 3],
}

impl GpuCropper {
    pub fn new(gpu: &Gpu, b: usize, p: usize, s: usize) -> Result<GpuCropper> {
        let src_img = gpu.tensor("crop_src_images", &[b, 3, p, p])?;
        let src_bg = gpu.tensor("crop_src_backgrounds", &[b, 3, p, p])?;
        let homs = gpu.tensor("crop_homographies", &[b, 3, 3])?;
        let images = gpu.tensor("crop_images", &[b, 3, s, s])?;
        let backgrounds = gpu.tensor("crop_backgrounds", &[b, 3, s, s])?;
        let k1 = crate::ops::warp::warp_homography(gpu, &src_img, &homs, &images, 0.0)?;
        let k2 = crate::ops::warp::warp_homography(gpu, &src_bg, &homs, &backgrounds, 0.0)?;
        Ok(GpuCropper { b, p, s, src_img, src_bg, homs, images, backgrounds, kernels: [k1, k2], lut: crop::norm_lut() })
    }

    /// Uploads `b` prepared crops and their augmentation homographies.
    pub fn upload(&self, gpu: &Gpu, preps: &[Arc<Prepared>], homs: &[M3]) -> Result<()> {
        if preps.len() != self.b || homs.len() != self.b || preps.iter().any(|p| p.p != self.p) {
            return Err(DataError::Usage(format!(
                "GpuCropper for {} crops of {}x{} got {} crops",
                self.b,
                self.p,
                self.p,
                preps.len()
            )));
        }
        let n = 3 * self.p * self.p;
        let (mut a, mut bg) = (vec![0.0f32; self.b * n], vec![0.0f32; self.b * n]);
        for (i, pr) in preps.iter().enumerate() {
            normalise_into(&pr.image, &self.lut, &mut a[i * n..(i + 1) * n]);
            normalise_into(&pr.background, &self.lut, &mut bg[i * n..(i + 1) * n]);
        }
        let h: Vec<f32> = homs.iter().flat_map(|m| m.iter().flatten().map(|&v| v as f32)).collect();
        gpu.write(&self.src_img, &a)?;
        gpu.write(&self.src_bg, &bg)?;
        gpu.write(&self.homs, &h)?;
        Ok(())
    }

    /// Uploads and runs the warps, then waits (tests, benchmarks).
    pub fn run(&self, gpu: &Gpu, preps: &[Arc<Prepared>], homs: &[M3]) -> Result<()> {
        self.upload(gpu, preps, homs)?;
        let mut plan = crate::gpu::Plan::new();
        plan.push(self.kernels[0].clone()).push(self.kernels[1].clone());
        gpu.run(&plan)?;
        Ok(())
    }
}

fn normalise_into(src: &[u8], lut: &[[f32; 256]; 3], out: &mut [f32]) {
    let n = src.len() / 3;
    for i in 0..n {
        for c in 0..3 {
            out[c * n + i] = lut[c][src[i * 3 + c] as usize];
        }
    }
}

/// Batches made ahead of time on a background thread (`depth` waiting at most),
/// so a training step does not wait for PNG decoding or warps.
pub struct Prefetch {
    rx: Option<std::sync::mpsc::Receiver<Result<Batch>>>,
    handle: Option<std::thread::JoinHandle<()>>,
}

impl Prefetch {
    /// `next_samples` draws each batch's samples (e.g. a seeded
    /// [`super::sampler::TripletSampler`]); batches come back in draw order.
    pub fn spawn(
        loader: Arc<Loader>,
        mut next_samples: impl FnMut() -> Vec<Sample> + Send + 'static,
        depth: usize,
    ) -> Prefetch {
        let (tx, rx) = std::sync::mpsc::sync_channel(depth.max(1));
        let handle = std::thread::spawn(move || loop {
            let b = loader.batch(&next_samples());
            if tx.send(b).is_err() {
                return;
            }
        });
        Prefetch { rx: Some(rx), handle: Some(handle) }
    }

    /// The next batch (waits only when the producer is behind).
    pub fn next_batch(&self) -> Result<Batch> {
        self.rx
            .as_ref()
            .and_then(|r| r.recv().ok())
            .unwrap_or_else(|| Err(DataError::Usage("the prefetch thread stopped".into())))
    }
}

impl Drop for Prefetch {
    fn drop(&mut self) {
        self.rx.take();
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}
