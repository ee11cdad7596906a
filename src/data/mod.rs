//! Datasets: the on-disk format, the validator, the loader (crops, virtual
//! cameras, augmentation, triplet sampler, label subsets, cache).

pub mod format;
