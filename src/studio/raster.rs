//! Offscreen rendering with wgpu's rasteriser: all cameras of one frame side by
//! side in one colour target (one viewport each), a depth buffer, and a
//! readback with rows padded to 256 bytes. Shader: `shaders/raster.wgsl`.

use bytemuck::{Pod, Zeroable};

use super::StudioError;
use crate::geom::*;
use crate::gpu::Gpu;

/// Surface patterns of `shaders/raster.wgsl` (`c0.w`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pattern {
    Solid = 0,
    /// Bands across the primitive's main axis (horizontal on a standing body).
    Stripes = 1,
    Checks = 2,
    /// Floor tiles with grout lines (colour 1) and per-tile brightness.
    Tiles = 3,
    /// Vertical wall panels with thin seams.
    Panels = 4,
    Diagonal = 5,
    Dots = 6,
}

/// A surface: two colours (linear rgb in [0, 1]), a pattern and its period (mm).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Material {
    pub c0: [f64; 3],
    pub c1: [f64; 3],
    pub pattern: Pattern,
    pub period: f64,
    pub specular: f64,
    /// Receives the contact shadow (the floor).
    pub shadow: bool,
}

impl Material {
    pub fn solid(c: [f64; 3]) -> Self {
        Self { c0: c, c1: c, pattern: Pattern::Solid, period: 100.0, specular: 0.05, shadow: false }
    }
}

/// One primitive as the shader reads it (128 bytes; see `struct Prim` in raster.wgsl).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, PartialEq)]
pub struct Prim {
    pub centre: [f32; 4],
    pub ax: [[f32; 4]; 3],
    pub cone: [f32; 4],
    pub c0: [f32; 4],
    pub c1: [f32; 4],
    pub extra: [f32; 4],
}

const KIND_BOX: f32 = 0.0;
const KIND_CONE: f32 = 1.0;
const KIND_ELLIPSOID: f32 = 2.0;

fn f4(v: V3, w: f64) -> [f32; 4] {
    [v[0] as f32, v[1] as f32, v[2] as f32, w as f32]
}

/// An orthonormal basis whose third axis is `w`.
pub fn basis_from(w: V3) -> (V3, V3, V3) {
    let w = normalize_or(w, [0.0, 0.0, 1.0]);
    let helper = if w[2].abs() < 0.9 { [0.0, 0.0, 1.0] } else { [1.0, 0.0, 0.0] };
    let u = normalize_or(cross(helper, w), [1.0, 0.0, 0.0]);
    let v = cross(w, u);
    (u, v, w)
}

impl Prim {
    fn with(kind: f32, centre: V3, axes: (V3, V3, V3), half: V3, cone: [f64; 3], m: &Material) -> Prim {
        Prim {
            centre: f4(centre, kind as f64),
            ax: [f4(axes.0, half[0]), f4(axes.1, half[1]), f4(axes.2, half[2])],
            cone: [cone[0] as f32, cone[1] as f32, cone[2] as f32, 0.0],
            c0: f4(m.c0, m.pattern as i32 as f64),
            c1: f4(m.c1, m.period),
            extra: [m.shadow as u8 as f32, m.specular as f32, 0.0, 0.0],
        }
    }
    /// An oriented box: centre, unit axes (u, v, w), half extents (mm). The
    /// pattern's (s, t) are the face's coordinates, t vertical on side faces.
    pub fn cuboid(centre: V3, axes: (V3, V3, V3), half: V3, m: &Material) -> Prim {
        Prim::with(KIND_BOX, centre, axes, half, [0.0; 3], m)
    }
    /// A tapered capsule (round cone) from `a` (radius `ra`) to `b` (radius `rb`), mm.
    pub fn capsule(a: V3, ra: f64, b: V3, rb: f64, m: &Material) -> Prim {
        let len = norm(sub(b, a));
        // Keep one sphere from swallowing the other (the intersector needs |ra - rb| < length).
        let (ra, rb) = if (ra - rb).abs() >= len * 0.98 {
            let mean = 0.5 * (ra + rb);
            let d = 0.49 * len;
            if ra > rb {
                (mean + d, mean - d)
            } else {
                (mean - d, mean + d)
            }
        } else {
            (ra, rb)
        };
        let r = ra.max(rb);
        let axes = basis_from(sub(b, a));
        Prim::with(KIND_CONE, lerp(a, b, 0.5), axes, [r, r, 0.5 * len + r], [0.5 * len, ra, rb], m)
    }
    /// An ellipsoid: centre, unit axes (u, v, w), radii along them (mm).
    pub fn ellipsoid(centre: V3, axes: (V3, V3, V3), radii: V3, m: &Material) -> Prim {
        Prim::with(KIND_ELLIPSOID, centre, axes, radii, [0.0; 3], m)
    }
}

/// A pinhole camera of the dataset format: `x_cam = R x_world + t`, pixel
/// `(u, v) ~ K x_cam` with pixel centres at integer coordinates, y down.
#[derive(Clone, Debug, PartialEq)]
pub struct Cam {
    pub name: String,
    pub width: u32,
    pub height: u32,
    pub k: M3,
    pub r: M3,
    /// mm.
    pub t: V3,
}

/// Near and far planes of the rasteriser (mm).
pub const NEAR_MM: f64 = 50.0;
pub const FAR_MM: f64 = 60000.0;

impl Cam {
    /// Camera centre in world mm (`-R^T t`).
    pub fn centre(&self) -> V3 {
        scale(mat_vec(&transpose(&self.r), self.t), -1.0)
    }
    /// Pixel (u, v) and depth z (mm) of world point `x`.
    pub fn project(&self, x: V3) -> (f64, f64, f64) {
        let c = add(mat_vec(&self.r, x), self.t);
        let p = mat_vec(&self.k, c);
        (p[0] / p[2], p[1] / p[2], c[2])
    }
    /// World -> clip matrix, column-major (WGSL `mat4x4f`).
    pub fn view_proj(&self) -> [f32; 16] {
        let (w, h, k) = (self.width as f64, self.height as f64, &self.k);
        let (n, f) = (NEAR_MM, FAR_MM);
        let p: [[f64; 4]; 4] = [
            [2.0 * k[0][0] / w, 2.0 * k[0][1] / w, 2.0 * (k[0][2] + 0.5) / w - 1.0, 0.0],
            [0.0, -2.0 * k[1][1] / h, 1.0 - 2.0 * (k[1][2] + 0.5) / h, 0.0],
            [0.0, 0.0, f / (f - n), -f * n / (f - n)],
            [0.0, 0.0, 1.0, 0.0],
        ];
        let rt: [[f64; 4]; 4] = [
            [self.r[0][0], self.r[0][1], self.r[0][2], self.t[0]],
            [self.r[1][0], self.r[1][1], self.r[1][2], self.t[1]],
            [self.r[2][0], self.r[2][1], self.r[2][2], self.t[2]],
            [0.0, 0.0, 0.0, 1.0],
        ];
        let mut out = [0f32; 16];
        for col in 0..4 {
            for row in 0..4 {
                out[col * 4 + row] = (0..4).map(|i| p[row][i] * rt[i][col]).sum::<f64>() as f32;
            }
        }
        out
    }
}

/// Lighting and the contact-shadow casters of one frame (`struct Scene`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct SceneUniform {
    pub light_dir: [f32; 4],
    /// ambient, diffuse, shadow strength, number of `pts` in use.
    pub light: [f32; 4],
    /// xyz world mm, w radius mm.
    pub pts: [[f32; 4]; MAX_SHADOW_PTS],
}

/// Capacity of [`SceneUniform::pts`] (matches `array<vec4f, 48>`).
pub const MAX_SHADOW_PTS: usize = 48;

#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
struct CamUniform {
    view_proj: [f32; 16],
    eye: [f32; 4],
    _pad: [f32; 44],
}

const CAM_STRIDE: u64 = 256;

/// The offscreen renderer for `ncams` views of `width` x `height`.
pub struct Renderer<'g> {
    gpu: &'g Gpu,
    pub width: u32,
    pub height: u32,
    pub ncams: usize,
    max_prims: usize,
    pipe_box: wgpu::RenderPipeline,
    pipe_imp: wgpu::RenderPipeline,
    bind: wgpu::BindGroup,
    scene_buf: wgpu::Buffer,
    cam_buf: wgpu::Buffer,
    prim_buf: wgpu::Buffer,
    color: wgpu::Texture,
    color_view: wgpu::TextureView,
    depth_view: wgpu::TextureView,
    readback: wgpu::Buffer,
    row_bytes: u32,
}

fn gpu_err(what: &str) -> impl Fn(String) -> StudioError + '_ {
    move |message| StudioError::Render { message: format!("{what}: {message}") }
}

/// The bind group layout of the raster shader: the scene uniform, the
/// camera uniform (a dynamic offset per view) and the primitives.
fn bind_group_layout(dev: &wgpu::Device) -> wgpu::BindGroupLayout {
    let vis = wgpu::ShaderStages::VERTEX_FRAGMENT;
    dev.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("studio"),
        entries: &[
            wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: vis,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            },
            wgpu::BindGroupLayoutEntry {
                binding: 1,
                visibility: vis,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: true,
                    min_binding_size: wgpu::BufferSize::new(std::mem::size_of::<CamUniform>() as u64),
                },
                count: None,
            },
            wgpu::BindGroupLayoutEntry {
                binding: 2,
                visibility: vis,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Storage { read_only: true },
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            },
        ],
    })
}

/// The render pipeline of fragment entry point `fs` of `module`: the shared
/// vertex stage, back faces culled, a depth test and an RGBA8 target.
fn render_pipeline(
    gpu: &Gpu,
    module: &wgpu::ShaderModule,
    layout: &wgpu::PipelineLayout,
    fs: &str,
) -> Result<wgpu::RenderPipeline, StudioError> {
    let dev = &gpu.device;
    gpu.scoped(|| {
        dev.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some(fs),
            layout: Some(layout),
            vertex: wgpu::VertexState {
                module,
                entry_point: Some("vs"),
                compilation_options: Default::default(),
                buffers: &[],
            },
            primitive: wgpu::PrimitiveState {
                topology: wgpu::PrimitiveTopology::TriangleList,
                front_face: wgpu::FrontFace::Ccw,
                cull_mode: Some(wgpu::Face::Back),
                ..Default::default()
            },
            depth_stencil: Some(wgpu::DepthStencilState {
                format: wgpu::TextureFormat::Depth32Float,
                depth_write_enabled: Some(true),
                depth_compare: Some(wgpu::CompareFunction::Less),
                stencil: Default::default(),
                bias: Default::default(),
            }),
            multisample: Default::default(),
            fragment: Some(wgpu::FragmentState {
                module,
                entry_point: Some(fs),
                compilation_options: Default::default(),
                targets: &[Some(wgpu::ColorTargetState {
                    format: wgpu::TextureFormat::Rgba8Unorm,
                    blend: None,
                    write_mask: wgpu::ColorWrites::ALL,
                })],
            }),
            multiview_mask: None,
            cache: None,
        })
    })
    .map_err(gpu_err(fs))
}

impl<'g> Renderer<'g> {
    /// Creates the pipelines and targets. `max_prims`: primitives per frame.
    pub fn new(gpu: &'g Gpu, width: u32, height: u32, ncams: usize, max_prims: usize) -> Result<Self, StudioError> {
        let total_w = width as u64 * ncams as u64;
        let max_dim = gpu.limits.max_texture_dimension_2d as u64;
        if width == 0 || height == 0 || ncams == 0 || total_w > max_dim || height as u64 > max_dim {
            return Err(StudioError::Invalid {
                key: "width / height / rig.cameras".into(),
                message: format!(
                    "{ncams} views of {width} x {height} need a {total_w} x {height} target; the adapter allows \
                     {max_dim} per side (use fewer cameras or smaller frames)"
                ),
            });
        }
        let dev = &gpu.device;
        let module = gpu
            .scoped(|| {
                dev.create_shader_module(wgpu::ShaderModuleDescriptor {
                    label: Some("raster.wgsl"),
                    source: wgpu::ShaderSource::Wgsl(crate::shaders::RASTER.source.into()),
                })
            })
            .map_err(gpu_err("raster.wgsl"))?;
        let bgl = bind_group_layout(dev);
        let layout = dev.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("studio"),
            bind_group_layouts: &[Some(&bgl)],
            immediate_size: 0,
        });
        let pipe_box = render_pipeline(gpu, &module, &layout, "fs_box")?;
        let pipe_imp = render_pipeline(gpu, &module, &layout, "fs_impostor")?;
        let buf = |label: &str, size: u64, usage: wgpu::BufferUsages| {
            dev.create_buffer(&wgpu::BufferDescriptor { label: Some(label), size, usage, mapped_at_creation: false })
        };
        let copy_dst = wgpu::BufferUsages::COPY_DST;
        let scene_buf =
            buf("scene", std::mem::size_of::<SceneUniform>() as u64, wgpu::BufferUsages::UNIFORM | copy_dst);
        let cam_buf = buf("cameras", CAM_STRIDE * ncams as u64, wgpu::BufferUsages::UNIFORM | copy_dst);
        let max_prims = max_prims.max(1);
        let prim_buf =
            buf("prims", (max_prims * std::mem::size_of::<Prim>()) as u64, wgpu::BufferUsages::STORAGE | copy_dst);
        let size = wgpu::Extent3d { width: total_w as u32, height, depth_or_array_layers: 1 };
        let tex = |label: &str, format, usage| {
            dev.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size,
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        let color = tex(
            "color",
            wgpu::TextureFormat::Rgba8Unorm,
            wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
        );
        let depth = tex("depth", wgpu::TextureFormat::Depth32Float, wgpu::TextureUsages::RENDER_ATTACHMENT);
        let row_bytes = (total_w as u32 * 4).next_multiple_of(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT);
        let readback = buf(
            "readback",
            row_bytes as u64 * height as u64,
            wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        );
        let bind = dev.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("studio"),
            layout: &bgl,
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: scene_buf.as_entire_binding() },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                        buffer: &cam_buf,
                        offset: 0,
                        size: wgpu::BufferSize::new(std::mem::size_of::<CamUniform>() as u64),
                    }),
                },
                wgpu::BindGroupEntry { binding: 2, resource: prim_buf.as_entire_binding() },
            ],
        });
        let color_view = color.create_view(&Default::default());
        let depth_view = depth.create_view(&Default::default());
        Ok(Self {
            gpu,
            width,
            height,
            ncams,
            max_prims,
            pipe_box,
            pipe_imp,
            bind,
            scene_buf,
            cam_buf,
            prim_buf,
            color,
            color_view,
            depth_view,
            readback,
            row_bytes,
        })
    }

    /// Sets the cameras (at most `ncams`, each `width` x `height`).
    pub fn set_cameras(&self, cams: &[Cam]) -> Result<(), StudioError> {
        if cams.len() != self.ncams {
            return Err(StudioError::Render {
                message: format!("renderer built for {} cameras, got {}", self.ncams, cams.len()),
            });
        }
        let mut bytes = vec![0u8; CAM_STRIDE as usize * cams.len()];
        for (i, c) in cams.iter().enumerate() {
            let u = CamUniform { view_proj: c.view_proj(), eye: f4(c.centre(), 1.0), _pad: [0.0; 44] };
            bytes[i * CAM_STRIDE as usize..][..std::mem::size_of::<CamUniform>()]
                .copy_from_slice(bytemuck::bytes_of(&u));
        }
        self.gpu.queue.write_buffer(&self.cam_buf, 0, &bytes);
        Ok(())
    }

    /// Renders `boxes` (rasterised as boxes) and `impostors` (ray-traced in
    /// their boxes) from every camera; returns one RGB8 image per camera
    /// (`width * height * 3` bytes, rows top to bottom).
    pub fn render(
        &self,
        scene: &SceneUniform,
        boxes: &[Prim],
        impostors: &[Prim],
    ) -> Result<Vec<Vec<u8>>, StudioError> {
        let n = boxes.len() + impostors.len();
        if n > self.max_prims {
            return Err(StudioError::Render { message: format!("{n} primitives, renderer holds {}", self.max_prims) });
        }
        let gpu = self.gpu;
        let q = &gpu.queue;
        q.write_buffer(&self.scene_buf, 0, bytemuck::bytes_of(scene));
        let mut all = Vec::with_capacity(n);
        all.extend_from_slice(boxes);
        all.extend_from_slice(impostors);
        if !all.is_empty() {
            q.write_buffer(&self.prim_buf, 0, bytemuck::cast_slice(&all));
        }
        let (w, h) = (self.width, self.height);
        gpu.scoped(|| {
            let mut enc = gpu.device.create_command_encoder(&Default::default());
            {
                let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                    label: Some("studio"),
                    color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                        view: &self.color_view,
                        depth_slice: None,
                        resolve_target: None,
                        ops: wgpu::Operations {
                            load: wgpu::LoadOp::Clear(wgpu::Color { r: 0.55, g: 0.57, b: 0.6, a: 1.0 }),
                            store: wgpu::StoreOp::Store,
                        },
                    })],
                    depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                        view: &self.depth_view,
                        depth_ops: Some(wgpu::Operations {
                            load: wgpu::LoadOp::Clear(1.0),
                            store: wgpu::StoreOp::Store,
                        }),
                        stencil_ops: None,
                    }),
                    timestamp_writes: None,
                    occlusion_query_set: None,
                    multiview_mask: None,
                });
                for c in 0..self.ncams {
                    let x = (c as u32 * w) as f32;
                    pass.set_viewport(x, 0.0, w as f32, h as f32, 0.0, 1.0);
                    pass.set_scissor_rect(c as u32 * w, 0, w, h);
                    pass.set_bind_group(0, &self.bind, &[(c as u64 * CAM_STRIDE) as u32]);
                    if !boxes.is_empty() {
                        pass.set_pipeline(&self.pipe_box);
                        pass.draw(0..36, 0..boxes.len() as u32);
                    }
                    if !impostors.is_empty() {
                        pass.set_pipeline(&self.pipe_imp);
                        pass.draw(0..36, boxes.len() as u32..n as u32);
                    }
                }
            }
            enc.copy_texture_to_buffer(
                wgpu::TexelCopyTextureInfo {
                    texture: &self.color,
                    mip_level: 0,
                    origin: wgpu::Origin3d::ZERO,
                    aspect: wgpu::TextureAspect::All,
                },
                wgpu::TexelCopyBufferInfo {
                    buffer: &self.readback,
                    layout: wgpu::TexelCopyBufferLayout {
                        offset: 0,
                        bytes_per_row: Some(self.row_bytes),
                        rows_per_image: Some(h),
                    },
                },
                wgpu::Extent3d { width: w * self.ncams as u32, height: h, depth_or_array_layers: 1 },
            );
            q.submit([enc.finish()]);
        })
        .map_err(gpu_err("render pass"))?;
        let (tx, rx) = std::sync::mpsc::channel();
        self.readback.map_async(wgpu::MapMode::Read, .., move |r| {
            let _ = tx.send(r);
        });
        gpu.wait().map_err(|e| StudioError::Render { message: e.to_string() })?;
        rx.recv()
            .map_err(|e| StudioError::Render { message: e.to_string() })?
            .map_err(|e| StudioError::Render { message: format!("readback: {e}") })?;
        let mut out = vec![Vec::with_capacity((w * h * 3) as usize); self.ncams];
        {
            let data = self
                .readback
                .get_mapped_range(..)
                .map_err(|e| StudioError::Render { message: format!("readback: {e}") })?;
            for y in 0..h as usize {
                let row = &data[y * self.row_bytes as usize..];
                for (c, img) in out.iter_mut().enumerate() {
                    let px = &row[c * w as usize * 4..(c + 1) * w as usize * 4];
                    for p in px.chunks_exact(4) {
                        img.extend_from_slice(&p[..3]);
                    }
                }
            }
        }
        self.readback.unmap();
        Ok(out)
    }
}
