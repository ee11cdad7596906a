// norm kernels: see src/ops/norm.rs
