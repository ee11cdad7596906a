// rotate kernels: see src/ops/rotate.rs
