//! The batches of stage one: the (input, target, appearance) triples of a
//! triplet batch, the appearance colour jitter, and the host batch of a step.

use crate::data::loader::Batch;
use crate::model::forward::HostBatch;
use crate::rng::{stream_seed, Rng};
use crate::run::batch::host_batch_into;
use crate::run::config::ViewSwap;
use crate::run::TrainConfig;

/// The (input, target, appearance) triples of a triplet batch (groups of 4:
/// two cameras at t, two at t'): targets per `view_swap`, the appearance from
/// a random camera of the other time step when `appearance_swap`.
pub fn triplet_triples(
    n: usize,
    view_swap: ViewSwap,
    appearance_swap: bool,
    rng: &mut Rng,
) -> Vec<(usize, usize, usize)> {
    let mut out = Vec::with_capacity(n);
    for g in 0..n / 4 {
        for pair in 0..2 {
            let base = 4 * g + 2 * pair;
            let swap = match view_swap {
                ViewSwap::Always => true,
                ViewSwap::Random => rng.uniform() < 0.5,
                ViewSwap::Never => false,
            };
            for k in 0..2 {
                let i = base + k;
                let j = if swap { base + 1 - k } else { i };
                let a = if appearance_swap { 4 * g + 2 * (1 - pair) + rng.below(2) } else { i };
                out.push((i, j, a));
            }
        }
    }
    out
}

/// Per-channel colour gains of each time step of a batch of `n` samples
/// (`[n / 2][3]`: samples `2p` and `2p + 1` share time step `p`), `exp(u)`,
/// u uniform in +-`jitter` (see [`BatchConfig::appearance_jitter`]).
pub fn jitter_gains(n: usize, jitter: f64, rng: &mut Rng) -> Vec<[f32; 3]> {
    (0..n / 2).map(|_| [0; 3].map(|_| ((2.0 * rng.uniform() - 1.0) * jitter).exp() as f32)).collect()
}

/// Applies the appearance colour jitter to a host batch made by
/// [`host_batch_into`] from `triples`: input `k` (batch image `triples[k].0`)
/// gets its time step's gains, target `k` the gains of the time step of its
/// appearance source's image. The background stays as captured: a jittered
/// background would hand the decoder the target's gains without the
/// appearance vector. Gains act on RGB in [0, 1] (clamped), the tensors
/// staying ImageNet-normalised.
pub fn apply_jitter(h: &mut HostBatch, triples: &[(usize, usize, usize)], gains: &[[f32; 3]], size: usize) {
    let plane = size * size;
    let scale = |x: &mut [f32], g: [f32; 3]| {
        for (c, ch) in x.chunks_exact_mut(plane).enumerate() {
            let (m, sd) = (crate::data::crop::MEAN[c], crate::data::crop::STD[c]);
            for v in ch {
                *v = (((*v * sd + m) * g[c]).clamp(0.0, 1.0) - m) / sd;
            }
        }
    };
    let n = 3 * plane;
    for (k, &(i, _, a)) in triples.iter().enumerate() {
        let own = gains[i / 2];
        let source = gains[triples[a].0 / 2];
        scale(&mut h.images[k * n..(k + 1) * n], own);
        scale(&mut h.targets[k * n..(k + 1) * n], source);
    }
}

/// The host batch of step `s` from the loader's `batch`: the triples of the
/// view and appearance swaps, then the colour jitter (both seeded by step).
pub(crate) fn step_batch(cfg: &TrainConfig, batch: &Batch, s: u64, hb: &mut HostBatch) {
    let mut rng = Rng::new(stream_seed(cfg.seed, s, 2));
    let triples = triplet_triples(batch.n, cfg.batch.view_swap, cfg.batch.appearance_swap, &mut rng);
    host_batch_into(batch, &triples, hb);
    if cfg.batch.appearance_jitter > 0.0 {
        let gains = jitter_gains(batch.n, cfg.batch.appearance_jitter, &mut Rng::new(stream_seed(cfg.seed, s, 3)));
        apply_jitter(hb, &triples, &gains, cfg.model.size);
    }
}
