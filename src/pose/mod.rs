//! Stage two: 3D pose from the geometry latent (SPEC section 2) and its
//! metrics (MPJPE, N-MPJPE, P-MPJPE; SPEC section 4); the label-budget sweep
//! and ablations ([`sweep`]).

pub mod metrics;
pub mod probe;
pub mod sweep;
pub mod train;
