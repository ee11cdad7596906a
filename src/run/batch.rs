//! The host batch of the NVS network built from a loader's batch of dataset
//! crops.

use crate::data::loader::Batch;
use crate::geom::{m3_at, mat_mul, transpose};
use crate::model::forward::HostBatch;

/// The host batch of (input, target, appearance) triples: sample k of the
/// result encodes `b`'s image `input`, is decoded into the view of `b`'s
/// image `target` (its image, background and `R_ij = R_j R_i^T`) and takes
/// the appearance of sample `appearance` OF THE RESULT (an index < triples.len()).
pub fn host_batch(b: &Batch, triples: &[(usize, usize, usize)]) -> HostBatch {
    let mut h = HostBatch::default();
    host_batch_into(b, triples, &mut h);
    h
}

/// [`host_batch`] into `h`, reusing its allocations (the training loop keeps
/// one, so a step allocates nothing for it).
pub fn host_batch_into(b: &Batch, triples: &[(usize, usize, usize)], h: &mut HostBatch) {
    let n = 3 * b.size * b.size;
    h.images.clear();
    h.targets.clear();
    h.backgrounds.clear();
    h.rotations.clear();
    h.perm.clear();
    for &(i, j, a) in triples {
        h.images.extend_from_slice(&b.images[i * n..(i + 1) * n]);
        h.targets.extend_from_slice(&b.images[j * n..(j + 1) * n]);
        h.backgrounds.extend_from_slice(&b.backgrounds[j * n..(j + 1) * n]);
        let r = mat_mul(&m3_at(&b.rotations, j), &transpose(&m3_at(&b.rotations, i)));
        h.rotations.extend(r.iter().flatten().map(|&v| v as f32));
        h.perm.push(a as u32);
    }
}
