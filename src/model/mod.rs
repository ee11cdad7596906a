//! The networks of the paper, built from [`crate::nn`] layers and [`crate::ops`]
//! kernels: [`nvs`], the novel-view-synthesis network of stage one (SPEC
//! section 1), and [`resnet`], the frozen ResNet-18 of the perceptual loss.

pub mod nvs;
pub mod pose_mlp;
pub mod resnet;
