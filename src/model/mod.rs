//! The networks of the paper, built from [`crate::nn`] layers and [`crate::ops`]
//! kernels: [`nvs`], the novel-view-synthesis network of stage one (SPEC
//! section 1), and the frozen ImageNet networks of the perceptual loss:
//! [`mobilenet`] (MobileNetV2, the default) and [`resnet`] (ResNet-18).

pub mod forward;
pub mod mobilenet;
pub mod nvs;
pub mod pose_mlp;
pub mod resnet;
