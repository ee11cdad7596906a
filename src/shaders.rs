//! The registry of WGSL sources: one file per op family, compiled in with
//! `include_str!`. Every file here is parsed and validated by naga in
//! `tests/shaders.rs` without an adapter.

/// A WGSL module: its registry name and source text.
#[derive(Debug)]
pub struct Shader {
    pub name: &'static str,
    pub source: &'static str,
}

impl Shader {
    /// Subgroup kernels live in their own files, named `*_sg.wgsl`: they
    /// compile only on a device created with `Features::SUBGROUP`.
    pub fn needs_subgroups(&self) -> bool {
        self.name.ends_with("_sg.wgsl")
    }
}

macro_rules! shaders {
    ($($id:ident => $file:literal),* $(,)?) => {
        $(pub static $id: Shader = Shader { name: $file, source: include_str!(concat!("../shaders/", $file)) };)*
        /// Every registered shader.
        pub static ALL: &[&Shader] = &[$(&$id),*];
    };
}

shaders! {
    ELEMENTWISE => "elementwise.wgsl",
    CONV => "conv.wgsl",
    POOL => "pool.wgsl",
    UPSAMPLE => "upsample.wgsl",
    NORM => "norm.wgsl",
    MATMUL => "matmul.wgsl",
    MATMUL_SG => "matmul_sg.wgsl",
    CONV_SG => "conv_sg.wgsl",
    DEPTHWISE => "depthwise.wgsl",
    ROTATE => "rotate.wgsl",
    LOSS => "loss.wgsl",
    ADAM => "adam.wgsl",
    WARP => "warp.wgsl",
    RASTER => "raster.wgsl",
}

/// Size in bytes of the WGSL struct `name` in `shader` as naga lays it out
/// (uniform address space rules), or `None` if the struct does not exist.
pub fn wgsl_struct_size(shader: &Shader, name: &str) -> Option<u32> {
    let module = naga::front::wgsl::parse_str(shader.source).ok()?;
    let size = module.types.iter().find_map(|(_, ty)| match (&ty.name, &ty.inner) {
        (Some(n), naga::TypeInner::Struct { span, .. }) if n == name => Some(*span),
        _ => None,
    });
    size
}
