//! Latent rotation of the geometry points (`shaders/rotate.wgsl`), SPEC
//! section 1: each sample's `Np` points are rotated by its own rotation,
//! `P' = P R^T` (every point `y_n = R p_n`); no translation.
//! The backward is `dP = dP' R`; no gradient flows to `R` (it is data: the
//! relative camera rotation `R_ij = R_j R_i^T`).

use bytemuck::{Pod, Zeroable};

use crate::ensure_shape;
use crate::gpu::{Gpu, Grid, Kernel, KernelSpec, Result, Tensor};
use crate::param_struct;
use crate::shaders::ROTATE;

use super::WG;

/// Mirrors `RotParams` in `rotate.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct RotParams {
    pub b: u32,
    pub np: u32,
    pub _pad: [u32; 2],
}

pub fn param_structs() -> Vec<super::ParamStruct> {
    vec![param_struct!(ROTATE, RotParams)]
}

fn rot(gpu: &Gpu, op: &str, entry: &str, input: &Tensor, r: &Tensor, out: &Tensor) -> Result<Kernel> {
    ensure_shape!(
        input.shape.len() == 3 && input.shape[2] == 3,
        op,
        "'{}' has shape {:?}, expected [B, Np, 3]",
        input.name,
        input.shape
    );
    let (b, np) = (input.shape[0], input.shape[1]);
    ensure_shape!(r.shape == [b, 3, 3], op, "'{}' has shape {:?}, expected [{b}, 3, 3]", r.name, r.shape);
    ensure_shape!(
        out.shape == input.shape,
        op,
        "'{}' has shape {:?}, expected {:?} like '{}'",
        out.name,
        out.shape,
        input.shape,
        input.name
    );
    ensure_shape!(input.numel() <= u32::MAX as usize, op, "'{}' is too large for u32 indices", input.name);
    gpu.kernel(KernelSpec {
        label: format!("{entry}({})", out.name),
        shader: &ROTATE,
        entry,
        constants: vec![("WG", WG as f64)],
        params: RotParams { b: b as u32, np: np as u32, _pad: [0; 2] },
        tensors: vec![input, r, out],
        grid: Grid::Threads { n: (b * np) as u64, wg: WG },
    })
}

/// `y = P R^T` per sample (`y[b, n, :] = R[b] p[b, n, :]`).
/// p: [B, Np, 3], r: [B, 3, 3] (row-major), y: [B, Np, 3].
pub fn rotate_points_forward(gpu: &Gpu, p: &Tensor, r: &Tensor, y: &Tensor) -> Result<Kernel> {
    rot(gpu, "rotate_points_forward", "rotate_forward", p, r, y)
}

/// `d_p = d_y R` per sample; overwrites `d_p`.
/// d_y: [B, Np, 3], r: [B, 3, 3], d_p: [B, Np, 3].
pub fn rotate_points_backward(gpu: &Gpu, d_y: &Tensor, r: &Tensor, d_p: &Tensor) -> Result<Kernel> {
    rot(gpu, "rotate_points_backward", "rotate_backward", d_y, r, d_p)
}

/// CPU references (f64).
pub mod cpu {
    /// p: [b, np, 3], r: [b, 3, 3] -> y = P R^T.
    pub fn forward(p: &[f64], r: &[f64], b: usize, np: usize) -> Vec<f64> {
        let mut y = vec![0.0; b * np * 3];
        for s in 0..b {
            let m = &r[9 * s..9 * s + 9];
            for n in 0..np {
                let o = 3 * (s * np + n);
                for i in 0..3 {
                    y[o + i] = (0..3).map(|j| m[3 * i + j] * p[o + j]).sum();
                }
            }
        }
        y
    }

    /// d_y: [b, np, 3] -> d_p = dY R.
    pub fn backward(d_y: &[f64], r: &[f64], b: usize, np: usize) -> Vec<f64> {
        let mut dp = vec![0.0; b * np * 3];
        for s in 0..b {
            let m = &r[9 * s..9 * s + 9];
            for n in 0..np {
                let o = 3 * (s * np + n);
                for j in 0..3 {
                    dp[o + j] = (0..3).map(|i| d_y[o + i] * m[3 * i + j]).sum();
                }
            }
        }
        dp
    }
}
