//! The networks of the paper, built from [`crate::nn`] layers and [`crate::ops`] kernels.
pub mod resnet;
