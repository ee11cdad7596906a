// conv kernels: see src/ops/conv.rs
