//! Op families, one module per WGSL file: shape checks, launch planning
//! (`fn ..._forward(gpu, inputs.., outputs.., cfg)`), and the CPU reference
//! (`cpu` submodule, f64) that tests compare against. An op that is one
//! dispatch returns `Result<Kernel>`; one whose route takes several (a
//! repack, a product and a reduce, split-K partial sums) returns
//! `Result<Plan>`; both go into a plan with `Plan::add`.
//!
//! Conventions for every op:
//! - tensors are NCHW (images) or row-major `[rows, cols]`, f32;
//! - backward kernels **overwrite** their outputs (`d_x`, `d_w`, `d_b`); where
//!   a tensor feeds two consumers the layer above adds the two gradients;
//! - the WGSL entry point's binding 0 is its uniform parameter struct, whose
//!   Rust mirror is listed in [`param_structs`] so a test can check its size.

pub mod adam;
pub mod conv;
pub mod depthwise;
pub mod elementwise;
pub mod loss;
pub mod matmul;
pub mod norm;
pub mod pool;
pub mod rotate;
pub mod upsample;
pub mod warp;

use crate::shaders::Shader;

/// Default workgroup size of 1-D kernels (`override WG`).
pub const WG: u32 = 256;

/// A Rust parameter struct and the WGSL struct it mirrors.
pub struct ParamStruct {
    pub shader: &'static Shader,
    pub wgsl_name: &'static str,
    pub rust_size: usize,
}

/// `param_struct!(shader, Type)`: the registry entry for `Type`, whose WGSL
/// struct has the same name.
#[macro_export]
macro_rules! param_struct {
    ($shader:expr, $ty:ident) => {
        $crate::ops::ParamStruct { shader: &$shader, wgsl_name: stringify!($ty), rust_size: std::mem::size_of::<$ty>() }
    };
}

/// Every parameter struct of every op family.
pub fn param_structs() -> Vec<ParamStruct> {
    let mut v = Vec::new();
    v.extend(elementwise::param_structs());
    v.extend(conv::param_structs());
    v.extend(depthwise::param_structs());
    v.extend(pool::param_structs());
    v.extend(upsample::param_structs());
    v.extend(norm::param_structs());
    v.extend(matmul::param_structs());
    v.extend(rotate::param_structs());
    v.extend(loss::param_structs());
    v.extend(adam::param_structs());
    v.extend(warp::param_structs());
    v
}
