//! The viewer's GPU side: a run loaded once, the crops clients name, and the
//! answers the API gives (views, turntables, the latent with the pose).
//! Views are made by [`views::decode_views`] and encoded as
//! `geoaware render` writes them, so a served view of an angle is the same
//! file as the CLI's.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};

use serde_json::{json, Value};

use super::query::{BackgroundRef, CropRef, ViewQuery};
use crate::data::format::BONES;
use crate::geom::{mat_vec, M3};
use crate::gpu::Gpu;
use crate::model::forward::NvsEval;
use crate::plot;
use crate::pose::metrics::{Pose, PoseMetrics};
use crate::pose::predict::{check_pose_of_run, PosePredictor};
use crate::run::crops::{crop_warning, latent_points};
use crate::run::{Crop, JobError, LoadedRun};
use crate::views::{self, view_rotation};

/// Largest upload accepted (bytes).
pub const MAX_UPLOAD_BYTES: usize = 8 << 20;
/// Largest side of an uploaded image (pixels).
pub const MAX_UPLOAD_SIDE: u32 = 8192;
/// Uploads kept (the oldest is forgotten first).
pub const MAX_UPLOADS: usize = 64;
/// Dataset crops and encoded answers kept.
const CROP_CACHE: usize = 256;
const ANSWER_CACHE: usize = 512;

/// A refused or failed request: the HTTP status and what to tell the client.
#[derive(Clone, Debug, PartialEq)]
pub struct ApiError {
    pub status: u16,
    pub message: String,
}

impl ApiError {
    pub fn bad(message: impl Into<String>) -> Self {
        Self { status: 400, message: message.into() }
    }
    pub fn not_found(message: impl Into<String>) -> Self {
        Self { status: 404, message: message.into() }
    }
}

impl From<JobError> for ApiError {
    fn from(e: JobError) -> Self {
        match e {
            JobError::Usage(m) => ApiError::bad(m),
            other => ApiError { status: 500, message: other.to_string() },
        }
    }
}

/// A small least-recently-used map (linear scan; a few hundred entries).
struct Lru<K, V> {
    cap: usize,
    items: VecDeque<(K, V)>,
}

impl<K: PartialEq, V: Clone> Lru<K, V> {
    fn new(cap: usize) -> Self {
        Self { cap, items: VecDeque::new() }
    }
    fn get(&mut self, k: &K) -> Option<V> {
        let i = self.items.iter().position(|(q, _)| q == k)?;
        let e = self.items.remove(i)?;
        let v = e.1.clone();
        self.items.push_back(e);
        Some(v)
    }
    fn put(&mut self, k: K, v: V) {
        if let Some(i) = self.items.iter().position(|(q, _)| *q == k) {
            self.items.remove(i);
        }
        if self.items.len() == self.cap {
            self.items.pop_front();
        }
        self.items.push_back((k, v));
    }
}

/// A loaded run (and pose run) with its caches.
pub struct Viewer {
    run: LoadedRun,
    run_dir: PathBuf,
    pose: Option<(PosePredictor, PathBuf)>,
    crops: Lru<String, Crop>,
    uploads: Lru<u64, Crop>,
    next_upload: u64,
    answers: Lru<String, Vec<u8>>,
    /// Planned forwards, one per batch size asked for (views + 1).
    evals: Vec<NvsEval>,
    latents: Lru<String, Latent>,
}

/// What the latent answer of a crop holds before the view's rotation.
#[derive(Clone)]
struct Latent {
    points: Vec<[f64; 3]>,
    pred: Option<Pose>,
    gt: Option<Pose>,
    metrics: Value,
}

/// `[[x, y, z], ...]` of points rotated by `r`.
fn rotated(r: &M3, pts: impl Iterator<Item = [f64; 3]>) -> Vec<[f64; 3]> {
    pts.map(|p| mat_vec(r, p)).collect()
}

impl Viewer {
    /// Loads `run` (and `pose`, a pose run trained on it); `data` overrides
    /// the run's dataset. The dataset is opened now, so a missing one is
    /// said at start.
    pub fn open(gpu: &Gpu, run: &Path, pose: Option<&Path>, data: Option<&Path>) -> Result<Self, JobError> {
        let mut loaded = LoadedRun::open(gpu, run, data)?;
        loaded.dataset()?;
        let pose = match pose {
            Some(p) => {
                check_pose_of_run(p, run)?;
                Some((PosePredictor::open_with_batch(gpu, p, 1)?, p.to_path_buf()))
            }
            None => None,
        };
        Ok(Self {
            run: loaded,
            run_dir: run.to_path_buf(),
            pose,
            crops: Lru::new(CROP_CACHE),
            uploads: Lru::new(MAX_UPLOADS),
            next_upload: 1,
            answers: Lru::new(ANSWER_CACHE),
            evals: Vec::new(),
            latents: Lru::new(CROP_CACHE),
        })
    }

    /// Side of the crops (pixels).
    pub fn size(&self) -> usize {
        self.run.cfg.model.size
    }

    /// `/api/info`: the run and the crops one can pick.
    pub fn info(&mut self) -> Result<Value, ApiError> {
        let (step, size, points, appearance) =
            (self.run.step, self.size(), self.run.cfg.model.points, self.run.cfg.model.appearance);
        let pose = self.pose.as_ref().map(|(p, dir)| json!({"dir": dir.display().to_string(), "labels": p.cfg.labels}));
        let ds = self.run.dataset()?;
        let seqs: Vec<Value> = ds
            .sequences
            .iter()
            .map(|s| {
                json!({
                    "subject": s.subject, "name": s.name, "action": s.action, "split": s.split,
                    "frames": s.frames, "labelled": s.labelled(),
                    "cameras": s.cameras.iter().map(|c| c.name.clone()).collect::<Vec<_>>(),
                })
            })
            .collect();
        Ok(json!({
            "run": self.run_dir.display().to_string(), "step": step, "size": size, "points": points,
            "appearance": appearance, "pose": pose, "sequences": seqs,
            "limits": {"max_angle": views::MAX_ANGLE, "max_frames": super::query::MAX_FRAMES,
                       "max_upload_bytes": MAX_UPLOAD_BYTES, "max_upload_side": MAX_UPLOAD_SIDE},
            "bones": BONES,
        }))
    }

    /// The crop a client names (cached).
    pub fn crop(&mut self, r: &CropRef) -> Result<Crop, ApiError> {
        match r {
            CropRef::Upload(n) => self
                .uploads
                .get(n)
                .ok_or_else(|| ApiError::not_found(format!("no upload:{n} on this server (upload the image again)"))),
            CropRef::Dataset(t) => {
                if let Some(c) = self.crops.get(t) {
                    return Ok(c);
                }
                let c = self.run.dataset_crop(t).map_err(|e| ApiError { status: 404, ..ApiError::from(e) })?;
                self.crops.put(t.clone(), c.clone());
                Ok(c)
            }
        }
    }

    fn background(&mut self, b: &BackgroundRef, crop: &Crop) -> Result<Vec<f32>, ApiError> {
        Ok(match b {
            BackgroundRef::Own => crop.background.clone().unwrap_or_else(|| self.run.flat_background(255)),
            BackgroundRef::White => self.run.flat_background(255),
            BackgroundRef::Black => self.run.flat_background(0),
            BackgroundRef::Camera(cam) => {
                let Some((sample, _)) = crop.sample else {
                    return Err(ApiError::bad(format!(
                        "background: '{cam}' is a camera, and an upload has no cameras (use own, white or black)"
                    )));
                };
                let seq = &self.run.dataset()?.sequences[sample.item.seq];
                let known = seq.cameras.iter().any(|c| c.name == *cam)
                    || cam.parse::<usize>().is_ok_and(|i| i < seq.cameras.len());
                if !known {
                    let names: Vec<&str> = seq.cameras.iter().map(|c| c.name.as_str()).collect();
                    return Err(ApiError::bad(format!(
                        "background: no camera '{cam}' in {} (cameras: {}; or own, white, black)",
                        seq.label(),
                        names.join(", ")
                    )));
                }
                self.run.camera_background(cam, crop)?
            }
        })
    }

    /// The decoded views `[3, S, S]` of `q` at each yaw of `yaws` (`q.yaw` is
    /// ignored), in one batch as `geoaware render` decodes its list of views.
    fn decode(&mut self, gpu: &Gpu, q: &ViewQuery, yaws: &[f64]) -> Result<Vec<Vec<f32>>, ApiError> {
        let crop = self.crop(&q.crop)?;
        let other = q.appearance.as_ref().map(|a| self.crop(a)).transpose()?;
        let bg = self.background(&q.background, &crop)?;
        let rots: Vec<M3> = yaws.iter().map(|&y| view_rotation(crop.up, y, q.pitch, q.roll)).collect();
        let b = rots.len() + 1;
        let i = match self.evals.iter().position(|e| e.batch() == b) {
            Some(i) => i,
            None => {
                self.evals.push(NvsEval::new(gpu, &self.run.cfg.model, &self.run.params, b).map_err(JobError::from)?);
                self.evals.len() - 1
            }
        };
        Ok(views::decode_views_on(gpu, &self.evals[i], &crop, &bg, &rots, other.as_ref(), q.blend)?)
    }

    fn png(&self, x: &[f32]) -> Result<Vec<u8>, ApiError> {
        let img = views::view_image(x, self.size())?;
        plot::png_bytes(&img).map_err(|m| ApiError { status: 500, message: m })
    }

    /// `/api/view.png`: one novel view, the PNG `geoaware render` writes for it.
    pub fn view_png(&mut self, gpu: &Gpu, q: &ViewQuery) -> Result<Vec<u8>, ApiError> {
        let key = format!("view|{}", q.key());
        if let Some(b) = self.answers.get(&key) {
            return Ok(b);
        }
        let x = self.decode(gpu, q, &[q.yaw])?.pop().unwrap_or_default();
        let bytes = self.png(&x)?;
        self.answers.put(key, bytes.clone());
        Ok(bytes)
    }

    /// `/api/turntable.gif`: `frames` views at `q.yaw + 360 k / frames`, as
    /// `geoaware render --yaw` over the same list writes `turntable.gif`.
    pub fn turntable(&mut self, gpu: &Gpu, q: &ViewQuery, frames: usize) -> Result<Vec<u8>, ApiError> {
        let key = format!("gif{frames}|{}", q.key());
        if let Some(b) = self.answers.get(&key) {
            return Ok(b);
        }
        let yaws: Vec<f64> = (0..frames).map(|k| q.yaw + 360.0 * k as f64 / frames as f64).collect();
        let xs = self.decode(gpu, q, &yaws)?;
        let imgs = xs.iter().map(|x| views::view_image(x, self.size())).collect::<Result<Vec<_>, _>>()?;
        let bytes = views::turntable_gif(&imgs, self.size()).map_err(|m| ApiError { status: 500, message: m })?;
        self.answers.put(key, bytes.clone());
        Ok(bytes)
    }

    /// `/api/crop.png`: the crop as the network sees it.
    pub fn crop_png(&mut self, r: &CropRef) -> Result<Vec<u8>, ApiError> {
        let c = self.crop(r)?;
        self.png(&c.image)
    }

    /// The crop's latent points, predicted pose and ground truth (the crop
    /// camera's frame), and the frame's metrics: computed once per crop.
    fn latent_of(&mut self, gpu: &Gpu, r: &CropRef, crop: &Crop) -> Result<Latent, ApiError> {
        let key = r.text();
        if let Some(l) = self.latents.get(&key) {
            return Ok(l);
        }
        let pts = latent_points(gpu, &self.run, crop)?;
        let points = pts.iter().map(|p| [p[0] as f64, p[1] as f64, p[2] as f64]).collect();
        let gt: Option<Pose> = match crop.sample {
            Some((s, _)) if self.run.dataset()?.sequences[s.item.seq].labelled() => self.run.pose(&s)?.try_into().ok(),
            _ => None,
        };
        let pred: Option<Pose> = match &self.pose {
            Some((p, _)) => p.predict(gpu, &crop.image)?.into_iter().next(),
            None => None,
        };
        let metrics = match (&pred, &gt) {
            (Some(p), Some(g)) => {
                let m = PoseMetrics::of(p, g);
                json!({"mpjpe": m.mpjpe, "n_mpjpe": m.n_mpjpe, "p_mpjpe": m.p_mpjpe})
            }
            _ => Value::Null,
        };
        let l = Latent { points, pred, gt, metrics };
        self.latents.put(key, l.clone());
        Ok(l)
    }

    /// `/api/latent.json`: the crop's geometry latent and (with a pose run)
    /// its predicted pose, with the ground truth and the frame's metrics
    /// where the dataset has them; points and joints in the crop camera's
    /// frame (x right, y down, z forward), rotated by the view's rotation.
    pub fn latent(&mut self, gpu: &Gpu, q: &ViewQuery) -> Result<Value, ApiError> {
        let crop = self.crop(&q.crop)?;
        let l = self.latent_of(gpu, &q.crop, &crop)?;
        let r = view_rotation(crop.up, q.yaw, q.pitch, q.roll);
        let rot = |p: &Option<Pose>| p.as_ref().map(|p| rotated(&r, p.iter().copied()));
        Ok(json!({
            "crop": crop.label, "up": crop.up, "rotation": r, "points": rotated(&r, l.points.iter().copied()),
            "pose": rot(&l.pred), "ground_truth": rot(&l.gt), "metrics": l.metrics, "bones": BONES,
        }))
    }

    /// `/api/upload`: decodes a PNG or JPEG (at most [`MAX_UPLOAD_SIDE`]
    /// pixels a side) into a crop; answers its id.
    pub fn upload(&mut self, bytes: &[u8]) -> Result<Value, ApiError> {
        let img = decode_upload(bytes)?;
        let warning = crop_warning(img.width(), img.height(), self.size());
        let id = self.next_upload;
        self.next_upload += 1;
        let crop = self.run.image_crop(&format!("upload:{id}"), &img);
        self.uploads.put(id, crop);
        Ok(json!({"id": format!("upload:{id}"), "width": img.width(), "height": img.height(), "warning": warning}))
    }
}

/// A PNG or JPEG of at most [`MAX_UPLOAD_SIDE`] a side, decoded with the
/// decoder's memory limit; anything else is a 400 that says what it is.
pub fn decode_upload(bytes: &[u8]) -> Result<image::RgbImage, ApiError> {
    if bytes.is_empty() {
        return Err(ApiError::bad("the upload is empty; send a PNG or JPEG image as the request body"));
    }
    let mut reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| ApiError::bad(format!("cannot read the upload: {e}")))?;
    match reader.format() {
        Some(image::ImageFormat::Png | image::ImageFormat::Jpeg) => {}
        Some(f) => return Err(ApiError::bad(format!("the upload is {f:?}; send a PNG or JPEG image"))),
        None => return Err(ApiError::bad("the upload is not a PNG or JPEG image")),
    }
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_UPLOAD_SIDE);
    limits.max_image_height = Some(MAX_UPLOAD_SIDE);
    limits.max_alloc = Some(256 << 20);
    reader.limits(limits);
    let img = reader.decode().map_err(|e| ApiError::bad(format!("the upload cannot be decoded: {e}")))?;
    if img.width() == 0 || img.height() == 0 {
        return Err(ApiError::bad("the upload has no pixels"));
    }
    Ok(img.to_rgb8())
}
