// pool kernels: see src/ops/pool.rs
