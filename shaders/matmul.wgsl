// matmul kernels: see src/ops/matmul.rs
