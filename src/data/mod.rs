//! Datasets: the on-disk format, the validator, the loader (crops, virtual
//! cameras, augmentation, triplet sampler, label subsets, cache).

pub mod camera;
pub mod crop;
pub mod fixture;
pub mod format;
pub mod loader;
pub mod loader_bench;
pub mod sampler;
pub mod validate;
