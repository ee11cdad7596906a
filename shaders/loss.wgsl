// loss kernels: see src/ops/loss.rs
