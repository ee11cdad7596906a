// upsample kernels: see src/ops/upsample.rs
