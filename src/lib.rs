//! geoaware: the geometry-aware representation of Rhodin, Salzmann & Fua
//! (ECCV 2018) on wgpu compute shaders.
//!
//! Layers, bottom to top: [`shaders`] (WGSL registry), [`gpu`] (device,
//! tensors, kernels, plans), [`ops`] (one module per op family: shape checks,
//! launches, CPU references), [`nn`] (layers with forward / backward and the
//! planned training step), [`model`] (the paper's networks), the jobs
//! ([`train`], [`eval`], [`render`], [`pose`]) on the models and [`data`],
//! and [`demo`], which drives every stage. [`files`] (atomic writes) sits
//! below them all.

pub mod bench;
pub mod config;
pub mod data;
pub mod demo;
pub mod eval;
pub mod files;
pub mod geom;
pub mod gpu;
pub mod import;
pub mod model;
pub mod nn;
pub mod ops;
pub mod plot;
pub mod pose;
pub mod render;
pub mod rng;
pub mod shaders;
pub mod studio;
pub mod train;
