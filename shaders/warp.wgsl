// warp kernels: see src/ops/warp.rs
