//! geoaware: the geometry-aware representation of Rhodin, Salzmann & Fua
//! (ECCV 2018) on wgpu compute shaders.
//!
//! Layers, bottom to top: [`shaders`] (WGSL registry), [`gpu`] (device,
//! tensors, kernels, plans), [`ops`] (one module per op family: shape checks,
//! launches, CPU references), [`nn`] (layers with forward / backward and the
//! planned training step), [`model`] (the paper's networks), [`run`] (a
//! stage-one run on disk: config, loading, crops, the jobs' error), the jobs
//! ([`train`], [`eval`], [`views`], [`pose`]) on [`run`], the models and
//! [`data`], none using another; on top [`stages`] (what the sweep and the
//! demo share), [`sweep`] and [`demo`], which drive the jobs, and [`serve`]
//! (the viewer), which puts [`views`] and [`pose`] behind a web page. [`files`]
//! (atomic writes) sits below them all. `tools/module_graph.py` checks that
//! no two modules import each other, directly or round a circle.

pub mod config;
pub mod data;
pub mod demo;
pub mod eval;
pub mod files;
pub mod geom;
pub mod gpu;
pub mod import;
pub mod kernel_bench;
pub mod model;
pub mod nn;
pub mod ops;
pub mod plot;
pub mod pose;
pub mod rng;
pub mod run;
pub mod serve;
pub mod shaders;
pub mod stages;
pub mod studio;
pub mod sweep;
pub mod train;
pub mod views;
