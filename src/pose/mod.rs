//! Stage two: 3D pose from the geometry latent (SPEC section 2) and its
//! metrics (MPJPE, N-MPJPE, P-MPJPE; SPEC section 4): [`train`] (the pose
//! network's training), [`predict`] (a trained pose run: `eval --pose`,
//! `predict`), [`latent`] (`latent --pose`), [`probe`] (the ridge probe of
//! the latent), [`metrics`].

pub mod latent;
pub mod metrics;
pub mod predict;
pub mod probe;
pub mod train;
