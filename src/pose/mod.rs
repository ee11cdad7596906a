//! 3D human pose: the evaluation metrics (MPJPE, N-MPJPE, P-MPJPE) of SPEC section 4.

pub mod metrics;
