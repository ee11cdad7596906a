// adam kernels: see src/ops/adam.rs
