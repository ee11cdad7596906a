//! What to load: the triplet sampler of SPEC section 1, label subsets and the
//! deterministic test iterator.

use super::crop::Aug;
pub use super::crop::{Item, Sample};
use super::loader::Dataset;
use crate::rng::Rng;

/// Draws batches of triplet groups (SPEC section 1). A group is 4 samples of
/// one sequence, in this order: `(t, cam a)`, `(t, cam b)`, `(t', cam c)`,
/// `(t', cam d)` with `a != b`, `c != d` and `t != t'`; the cameras at `t'` are
/// drawn independently of those at `t`. A batch is `batch / 4` groups. Sequences
/// are drawn in proportion to their frame counts; each sample gets its own
/// in-plane rotation (uniform in +/- `rotate_deg`) and scale (`exp(u)`, u uniform
/// in +/- `scale_jitter`). Seeded: the same seed gives the same batches.
#[derive(Clone, Debug)]
pub struct TripletSampler {
    seqs: Vec<(usize, usize, usize)>,
    cumulative: Vec<usize>,
    batch: usize,
    rotate_deg: f64,
    scale_jitter: f64,
    rng: Rng,
}

impl TripletSampler {
    /// `seqs`: indices of the sequences to draw from (those with fewer than 2
    /// frames or 2 cameras are skipped). `Err` when `batch` is not a positive
    /// multiple of 4 or no sequence is usable.
    pub fn new(
        ds: &Dataset,
        seqs: Vec<usize>,
        batch: usize,
        rotate_deg: f64,
        scale_jitter: f64,
        seed: u64,
    ) -> Result<TripletSampler, String> {
        if batch == 0 || !batch.is_multiple_of(4) {
            return Err(format!(
                "batch size {batch} is not a positive multiple of 4 (a group is 2 cameras x 2 frames)"
            ));
        }
        let usable: Vec<(usize, usize, usize)> = seqs
            .iter()
            .filter_map(|&i| ds.sequences.get(i).map(|s| (i, s.frames, s.cameras.len())))
            .filter(|&(_, f, c)| f >= 2 && c >= 2)
            .collect();
        if usable.is_empty() {
            return Err("no sequence with at least 2 frames and 2 cameras to sample triplets from".into());
        }
        let mut acc = 0;
        let cumulative = usable
            .iter()
            .map(|&(_, f, _)| {
                acc += f;
                acc
            })
            .collect();
        Ok(TripletSampler { seqs: usable, cumulative, batch, rotate_deg, scale_jitter, rng: Rng::new(seed) })
    }

    fn aug(&mut self) -> Aug {
        let theta = self.rng.range(-self.rotate_deg, self.rotate_deg).to_radians();
        let scale = self.rng.range(-self.scale_jitter, self.scale_jitter).exp();
        Aug { theta, scale }
    }

    fn two_distinct(&mut self, n: usize) -> (usize, usize) {
        let a = self.rng.below(n);
        let b = (a + 1 + self.rng.below(n - 1)) % n;
        (a, b)
    }

    /// Restarts the random stream from `seed` (the trainer reseeds per step,
    /// so that a batch depends on the seed and the step only).
    pub fn reseed(&mut self, seed: u64) {
        self.rng = Rng::new(seed);
    }

    /// The next batch (`batch` samples, whole groups).
    pub fn next_batch(&mut self) -> Vec<Sample> {
        let mut out = Vec::with_capacity(self.batch);
        let total = *self.cumulative.last().unwrap_or(&1);
        for _ in 0..self.batch / 4 {
            let r = self.rng.below(total);
            let k = self.cumulative.partition_point(|&c| c <= r);
            let (seq, frames, cams) = self.seqs[k.min(self.seqs.len() - 1)];
            let (t, t2) = self.two_distinct(frames);
            for frame in [t, t2] {
                let (a, b) = self.two_distinct(cams);
                for cam in [a, b] {
                    let aug = self.aug();
                    out.push(Sample { item: Item { seq, cam, frame }, aug });
                }
            }
        }
        out
    }
}

/// Every (sequence, frame, camera) of `seqs`, in order: sequences as given,
/// frames `0, stride, 2 stride, ...`, then cameras (e.g. `stride = 5` turns 50
/// fps into 10 fps).
pub fn test_items<'a>(ds: &'a Dataset, seqs: &'a [usize], stride: usize) -> impl Iterator<Item = Item> + 'a {
    let stride = stride.max(1);
    seqs.iter().filter_map(move |&seq| ds.sequences.get(seq).map(|s| (seq, s))).flat_map(move |(seq, s)| {
        (0..s.frames)
            .step_by(stride)
            .flat_map(move |frame| (0..s.cameras.len()).map(move |cam| Item { seq, cam, frame }))
    })
}

/// How much of a subject a label term takes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LabelAmount {
    /// This percentage of its frames (every camera of each), in (0, 100].
    Percent(f64),
    /// At least this many labelled images (frames x cameras), the paper's
    /// way of giving a budget ("500 images").
    Images(usize),
}

/// One term of a label subset: a subject and how much of it.
#[derive(Clone, Debug, PartialEq)]
pub struct LabelTerm {
    pub subject: String,
    pub amount: LabelAmount,
}

/// Parses `S1,S5` (all frames of S1 and S5), `S1:10%` (10 % of S1's frames)
/// or `S1:500` (500 of S1's labelled images), terms separated by commas, e.g.
/// `S1:50%,S5` or `S1:2000,S5:500`.
pub fn parse_label_spec(spec: &str) -> Result<Vec<LabelTerm>, String> {
    let mut out = Vec::new();
    for term in spec.split(',').map(str::trim).filter(|t| !t.is_empty()) {
        let (subject, amount) = match term.split_once(':') {
            None => (term, LabelAmount::Percent(100.0)),
            Some((s, p)) => match p.trim().strip_suffix('%') {
                Some(num) => {
                    let v: f64 =
                        num.trim().parse().map_err(|_| format!("label subset '{term}': '{num}' is not a number"))?;
                    if !(v > 0.0 && v <= 100.0) {
                        return Err(format!("label subset '{term}': the percentage must be in (0, 100]"));
                    }
                    (s.trim(), LabelAmount::Percent(v))
                }
                None => {
                    let num = p.trim();
                    let v: usize = num.parse().map_err(|_| {
                        format!(
                            "label subset '{term}': '{num}' is neither a count of images (a whole number, e.g. \
                             {0}:500) nor a percentage (e.g. {0}:10%)",
                            s.trim()
                        )
                    })?;
                    if v == 0 {
                        return Err(format!("label subset '{term}': give at least 1 image"));
                    }
                    (s.trim(), LabelAmount::Images(v))
                }
            },
        };
        if subject.is_empty() {
            return Err(format!("label subset '{term}': no subject name"));
        }
        out.push(LabelTerm { subject: subject.to_string(), amount });
    }
    if out.is_empty() {
        return Err("empty label subset; write e.g. S1,S5, S1:10% or S1:500".into());
    }
    Ok(out)
}

fn fnv(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| (h ^ b as u64).wrapping_mul(0x0100_0000_01b3))
}

/// The labelled frames `(sequence, frame)` of a label subset (all cameras of a
/// labelled frame carry its label), sorted. A percentage keeps
/// `max(1, round(p / 100 * n))` of the subject's `n` frames, a count of
/// images the fewest frames whose cameras hold at least that many images;
/// both take the first frames of a permutation seeded by `seed` and the
/// subject's name, so the result depends only on (seed, subject, amount) and
/// smaller budgets are subsets of larger ones.
pub fn label_subset(ds: &Dataset, spec: &str, seed: u64) -> Result<Vec<(usize, usize)>, String> {
    label_subset_strided(ds, spec, seed, 1)
}

/// [`label_subset`] over the frames `0, stride, 2 stride, ..` of each
/// sequence only (e.g. stride 5 turns 50 fps into 10 fps before the
/// percentages are taken). The term `all` stands for every subject whose
/// split is `train` (e.g. `all`, `all:10%`).
pub fn label_subset_strided(ds: &Dataset, spec: &str, seed: u64, stride: usize) -> Result<Vec<(usize, usize)>, String> {
    let stride = stride.max(1);
    let mut terms = Vec::new();
    for t in parse_label_spec(spec)? {
        if t.subject == "all" {
            let train: Vec<&str> =
                ds.info.subjects.iter().filter(|s| s.split == "train").map(|s| s.name.as_str()).collect();
            if train.is_empty() {
                return Err("label subset 'all': dataset.json marks no subject as split \"train\"".into());
            }
            terms.extend(train.iter().map(|n| LabelTerm { subject: n.to_string(), amount: t.amount }));
        } else {
            if ds.info.subjects.iter().any(|s| s.name == t.subject && s.split == "test") {
                let train: Vec<&str> =
                    ds.info.subjects.iter().filter(|s| s.split == "train").map(|s| s.name.as_str()).collect();
                return Err(format!(
                    "label subset: '{}' is a test subject (dataset.json: split \"test\"), and the evaluation \
                     reports on the test subjects, so its labels would leak into the figures; label a training \
                     subject ({})",
                    t.subject,
                    if train.is_empty() { "none in this dataset".to_string() } else { train.join(", ") }
                ));
            }
            terms.push(t);
        }
    }
    let mut out = Vec::new();
    for t in &terms {
        let frames: Vec<(usize, usize)> = ds
            .sequences
            .iter()
            .enumerate()
            .filter(|(_, s)| s.subject == t.subject && s.labelled())
            .flat_map(|(i, s)| (0..s.frames).step_by(stride).map(move |f| (i, f)))
            .collect();
        if frames.is_empty() && ds.sequences.iter().any(|s| s.subject == t.subject) {
            return Err(format!(
                "label subset: subject '{}' has no 3D poses (no poses.npy in its sequences); label a subject with                  poses, or import this one with --poses",
                t.subject
            ));
        }
        if frames.is_empty() {
            let known: Vec<&str> = ds.info.subjects.iter().map(|s| s.name.as_str()).collect();
            return Err(format!(
                "label subset: subject '{}' has no frames (subjects: {})",
                t.subject,
                known.join(", ")
            ));
        }
        let n = frames.len();
        let cams = |i: usize| ds.sequences[frames[i].0].cameras.len().max(1);
        let k = match t.amount {
            LabelAmount::Percent(p) => ((p / 100.0 * n as f64).round() as usize).clamp(1, n),
            LabelAmount::Images(c) => {
                let have: usize = (0..n).map(cams).sum();
                if c > have {
                    return Err(format!(
                        "label subset '{}:{c}': {} has {have} labelled images ({n} frames x cameras) at this frame \
                         rate (every {stride} frames); ask for at most {have}, or give a percentage",
                        t.subject, t.subject
                    ));
                }
                n
            }
        };
        let mut perm: Vec<usize> = (0..n).collect();
        let mut rng = Rng::new(seed ^ fnv(&t.subject));
        for i in 0..k {
            let j = i + rng.below(n - i);
            perm.swap(i, j);
        }
        // A count of images: the shortest prefix of the permutation that holds them.
        let k = match t.amount {
            LabelAmount::Images(c) => {
                let mut got = 0;
                perm.iter()
                    .position(|&i| {
                        got += cams(i);
                        got >= c
                    })
                    .map_or(n, |p| p + 1)
            }
            LabelAmount::Percent(_) => k,
        };
        out.extend(perm[..k].iter().map(|&i| frames[i]));
    }
    out.sort_unstable();
    out.dedup();
    Ok(out)
}
