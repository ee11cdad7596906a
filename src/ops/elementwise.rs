//! Element-wise ops (`shaders/elementwise.wgsl`).
//!
//! # Shapes
//! All tensors are flat views of `n` elements; shapes must match exactly.

use bytemuck::{Pod, Zeroable};

use crate::ensure_shape;
use crate::gpu::{Gpu, Grid, Kernel, KernelSpec, Result, Tensor};
use crate::param_struct;
use crate::shaders::ELEMENTWISE;

use super::WG;

/// Mirrors `EwParams` in `elementwise.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct EwParams {
    pub n: u32,
    pub _pad: [u32; 3],
}

pub fn param_structs() -> Vec<super::ParamStruct> {
    vec![param_struct!(ELEMENTWISE, EwParams)]
}

fn same_len(op: &str, ts: &[&Tensor]) -> Result<u32> {
    let n = ts[0].numel();
    for t in ts {
        ensure_shape!(t.numel() == n, op, "'{}' has {:?}, expected {} elements like '{}'", t.name, t.shape, n, ts[0].name);
    }
    Ok(n as u32)
}

fn ew(gpu: &Gpu, entry: &str, ts: &[&Tensor]) -> Result<Kernel> {
    let n = same_len(entry, ts)?;
    gpu.kernel(KernelSpec {
        label: format!("{entry}({})", ts.last().map(|t| t.name.as_str()).unwrap_or("")),
        shader: &ELEMENTWISE,
        entry,
        constants: vec![("WG", WG as f64)],
        params: EwParams { n, _pad: [0; 3] },
        tensors: ts.to_vec(),
        grid: Grid::Threads { n: n as u64, wg: WG },
    })
}

/// `y = max(x, 0)`. `y` may be `x` itself? No: in-place is not allowed
/// (read and read_write bindings of one buffer conflict).
pub fn relu_forward(gpu: &Gpu, x: &Tensor, y: &Tensor) -> Result<Kernel> {
    ew(gpu, "relu_forward", &[x, y])
}

/// `d_x = d_y * (y > 0)` from the forward output `y`; overwrites `d_x`.
pub fn relu_backward(gpu: &Gpu, y: &Tensor, d_y: &Tensor, d_x: &Tensor) -> Result<Kernel> {
    ew(gpu, "relu_backward", &[y, d_y, d_x])
}

/// CPU references (f64).
pub mod cpu {
    pub fn relu_forward(x: &[f64]) -> Vec<f64> {
        x.iter().map(|v| v.max(0.0)).collect()
    }
    pub fn relu_backward(y: &[f64], d_y: &[f64]) -> Vec<f64> {
        y.iter().zip(d_y).map(|(y, d)| if *y > 0.0 { *d } else { 0.0 }).collect()
    }
}
