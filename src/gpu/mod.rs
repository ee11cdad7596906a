//! GPU context: adapter choice, device, buffers (tensors), pipeline cache,
//! kernel launches with error scopes, readback and timestamp queries.
//!
//! Everything above this layer talks to the GPU through [`Gpu`], [`Tensor`]
//! and [`Kernel`]; nothing above it touches `wgpu` types directly except to
//! record into a command encoder.

pub mod autotune;
mod context;
mod kernel;
mod tensor;

pub use autotune::{Autotune, AutotuneChoice};
pub use context::{
    AdapterRequest, Caps, Gpu, GpuInfo, KernelChoice, LimitsChoice, MAX_SUBGROUP_LANES, MIN_SUBGROUP_LANES,
};
pub use kernel::{Grid, Kernel, KernelSpec, Plan, Step};
pub use tensor::{Arena, Tensor};

/// Errors of the GPU layer. Each names the tensor, shader or kernel involved.
#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    #[error(
        "no GPU adapter found{detail}.\n  fix: install a Vulkan driver; on Debian/Ubuntu run \
         `apt-get install -y mesa-vulkan-drivers libvulkan1` (Mesa's software Vulkan, lavapipe), \
         or unset WGPU_BACKEND / WGPU_ADAPTER_NAME / --adapter if they exclude every adapter"
    )]
    NoAdapter { detail: String },
    #[error("could not open the device on adapter '{adapter}': {message}")]
    RequestDevice { adapter: String, message: String },
    #[error(
        "tensor '{name}' needs {bytes} bytes but the adapter's {limit_name} is {limit} bytes; \
         split the tensor or reduce the batch / widths"
    )]
    TooLarge { name: String, bytes: u64, limit_name: &'static str, limit: u64 },
    #[error("shader '{shader}' entry '{entry}': {message}")]
    Shader { shader: String, entry: String, message: String },
    #[error("kernel '{kernel}': {message}")]
    Kernel { kernel: String, message: String },
    /// The device refused a buffer (out of memory).
    #[error("allocating tensor '{name}': {message}")]
    Allocation { name: String, message: String },
    #[error("shape error in '{op}': {message}")]
    Shape { op: String, message: String },
    #[error("GPU readback of '{name}' failed: {message}")]
    Readback { name: String, message: String },
    #[error("{message}")]
    Setting { message: String },
    #[error("GPU submission failed: {message}")]
    Submit { message: String },
}

pub type Result<T> = std::result::Result<T, GpuError>;

/// Shape-check helper: `ensure_shape!(cond, "conv2d", "x has {} channels", c)`.
#[macro_export]
macro_rules! ensure_shape {
    ($cond:expr, $op:expr, $($arg:tt)*) => {
        if !$cond {
            return Err($crate::gpu::GpuError::Shape { op: $op.to_string(), message: format!($($arg)*) });
        }
    };
}
