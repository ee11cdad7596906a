//! Adapter choice and the device context.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use super::autotune::{default_cache_path, Autotune, AutotuneChoice};
use super::{GpuError, Result};
use crate::shaders::Shader;

/// Which adapter to open. Built from the `--adapter` flag and the
/// `WGPU_ADAPTER_NAME` / `WGPU_BACKEND` environment variables.
#[derive(Clone, Debug, Default)]
pub struct AdapterRequest {
    /// `None` or `"auto"`: a hardware adapter when one exists, else software.
    /// `"software"` (also `cpu`, `lavapipe`, `llvmpipe`): the CPU adapter only.
    /// `"hardware"` (also `gpu`): a non-CPU adapter only.
    /// Anything else: a case-insensitive substring of the adapter's name.
    pub adapter: Option<String>,
    /// Which kernel family the ops pick where both exist (env
    /// `GEOAWARE_KERNELS`, flag `--kernels`).
    pub kernels: KernelChoice,
    /// Which limits the device is opened with (env `GEOAWARE_LIMITS`, flag `--limits`).
    pub limits: LimitsChoice,
    /// Whether routes are measured (see [`super::autotune`]; only with
    /// `kernels` auto). None: `GEOAWARE_AUTOTUNE`, else off (the command
    /// line passes its `--autotune`, whose default is on).
    pub autotune: Option<AutotuneChoice>,
    /// The autotune cache file (None: [`super::autotune::default_cache_path`]).
    pub autotune_cache: Option<std::path::PathBuf>,
}

/// The limits a device is opened with.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum LimitsChoice {
    /// The adapter's own (its largest bindings, workgroups and buffers).
    #[default]
    Adapter,
    /// WebGPU's defaults (`wgpu::Limits::default()`: what a browser grants
    /// without asking), so that a plan that runs here runs in a browser too.
    WebGpu,
}

impl LimitsChoice {
    pub fn parse(s: &str) -> std::result::Result<Self, String> {
        match s.trim().to_ascii_lowercase().as_str() {
            "adapter" | "" => Ok(LimitsChoice::Adapter),
            "webgpu" => Ok(LimitsChoice::WebGpu),
            other => Err(format!("'{other}': use adapter (the adapter's limits) or webgpu (WebGPU's defaults)")),
        }
    }
}

/// Which kernels the ops choose where a plain kernel and a subgroup twin
/// exist (`GEOAWARE_KERNELS` / `--kernels`: `auto`, `plain`, `subgroup`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum KernelChoice {
    /// Subgroup kernels where the adapter has subgroups of at least 8 lanes.
    #[default]
    Auto,
    /// Always the plain kernels (no subgroup operations).
    Plain,
    /// Subgroup kernels; opening a device without usable subgroups fails.
    Subgroup,
}

impl KernelChoice {
    pub fn parse(s: &str) -> std::result::Result<Self, String> {
        match s.trim().to_lowercase().as_str() {
            "" | "auto" => Ok(Self::Auto),
            "plain" => Ok(Self::Plain),
            "subgroup" | "subgroups" => Ok(Self::Subgroup),
            other => Err(format!("unknown kernel choice '{other}': use auto, plain or subgroup")),
        }
    }
}

/// What the open device can do that decides which kernel runs: the one place
/// that asks wgpu for it (`Gpu::caps`).
#[derive(Clone, Copy, Debug)]
pub struct Caps {
    /// The device was created with `Features::SUBGROUP`.
    pub subgroups: bool,
    /// The adapter's smallest and largest subgroup sizes.
    pub subgroup_min_size: u32,
    pub subgroup_max_size: u32,
    /// The user's choice (see [`KernelChoice`]).
    pub choice: KernelChoice,
}

/// The subgroup kernels broadcast from lanes 0..7 of each subgroup.
pub const MIN_SUBGROUP_LANES: u32 = 8;
/// The widest workgroup the subgroup kernels are sized to.
pub const MAX_SUBGROUP_LANES: u32 = 128;

impl Caps {
    /// Whether the adapter can run the subgroup kernels at all.
    pub fn subgroups_usable(&self) -> bool {
        self.subgroups && self.subgroup_min_size >= MIN_SUBGROUP_LANES
    }
    /// The invocations a subgroup kernel's workgroup is sized to: the
    /// adapter's largest subgroup size (8 to 128 lanes). Every subgroup
    /// kernel is correct with any workgroup of a multiple of 8 invocations
    /// on an adapter whose subgroups have at least 8 lanes: subgroup sizes
    /// are powers of two, so every subgroup of such a workgroup, the last
    /// one included, holds a multiple of 8 lanes and lanes 0..7 exist. A
    /// workgroup of the largest size fills one subgroup where the size is
    /// fixed (NVIDIA, AMD, Apple, lavapipe) and whole subgroups of any size
    /// in a range (Intel's 8..32).
    pub fn subgroup_lanes(&self) -> u32 {
        self.subgroup_max_size.clamp(MIN_SUBGROUP_LANES, MAX_SUBGROUP_LANES)
    }
    /// Whether the ops should use their subgroup kernels.
    pub fn subgroup_kernels(&self) -> bool {
        self.choice != KernelChoice::Plain && self.subgroups_usable()
    }
    /// The name of the kernel family in use, for `info` and the benches.
    pub fn family(&self) -> &'static str {
        if self.subgroup_kernels() {
            "subgroup"
        } else {
            "plain"
        }
    }
}

impl AdapterRequest {
    /// The flag value if given, else `WGPU_ADAPTER_NAME`, else auto.
    pub fn from_flag_or_env(flag: Option<&str>) -> Self {
        let adapter = flag
            .map(str::to_string)
            .or_else(|| std::env::var("WGPU_ADAPTER_NAME").ok())
            .filter(|s| !s.trim().is_empty());
        Self {
            adapter,
            kernels: KernelChoice::Auto,
            limits: LimitsChoice::Adapter,
            autotune: None,
            autotune_cache: None,
        }
    }
}

/// What `geoaware info` prints about the open device.
#[derive(Clone, Debug)]
pub struct GpuInfo {
    pub name: String,
    pub backend: String,
    pub device_type: String,
    pub driver: String,
    pub driver_info: String,
    pub max_storage_buffer_binding_size: u64,
    pub max_buffer_size: u64,
    pub max_compute_workgroup_storage_size: u32,
    pub max_compute_invocations_per_workgroup: u32,
    pub max_compute_workgroups_per_dimension: u32,
    pub max_storage_buffers_per_shader_stage: u32,
    pub min_storage_buffer_offset_alignment: u32,
    pub timestamps: bool,
    /// The adapter's limits or WebGPU's defaults.
    pub limits_choice: LimitsChoice,
    pub is_software: bool,
    pub caps: Caps,
    /// The adapter's cooperative-matrix (tensor-core) shapes, as
    /// "MxNxK A->C" ("" when it offers no `EXPERIMENTAL_COOPERATIVE_MATRIX`;
    /// no kernel uses them yet).
    pub cooperative_matrix: Vec<String>,
}

impl GpuInfo {
    /// The key the autotune cache stores this device's choices under: the
    /// adapter, backend, driver, limits, subgroup sizes and geoaware version.
    pub fn autotune_key(&self) -> String {
        format!(
            "{} [{}] {} {} | limits {:?} | subgroups {}..{} | geoaware {}",
            self.name,
            self.backend,
            self.driver,
            self.driver_info,
            self.limits_choice,
            self.caps.subgroup_min_size,
            self.caps.subgroup_max_size,
            env!("CARGO_PKG_VERSION")
        )
    }
}

impl std::fmt::Display for GpuInfo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "adapter:  {} ({})", self.name, self.device_type)?;
        writeln!(f, "backend:  {}", self.backend)?;
        writeln!(f, "driver:   {} {}", self.driver, self.driver_info)?;
        match self.limits_choice {
            LimitsChoice::Adapter => {
                writeln!(f, "limits: the adapter's (GEOAWARE_LIMITS=webgpu for WebGPU's defaults)")?
            }
            LimitsChoice::WebGpu => writeln!(f, "limits: WebGPU's defaults (GEOAWARE_LIMITS=webgpu)")?,
        }
        let mib = |b: u64| b as f64 / (1024.0 * 1024.0);
        writeln!(f, "  max_storage_buffer_binding_size    {:.0} MiB", mib(self.max_storage_buffer_binding_size))?;
        writeln!(f, "  max_buffer_size                    {:.0} MiB", mib(self.max_buffer_size))?;
        writeln!(f, "  max_compute_workgroup_storage_size {} KiB", self.max_compute_workgroup_storage_size / 1024)?;
        writeln!(f, "  max_compute_invocations_per_workgroup {}", self.max_compute_invocations_per_workgroup)?;
        writeln!(f, "  max_compute_workgroups_per_dimension  {}", self.max_compute_workgroups_per_dimension)?;
        writeln!(f, "  max_storage_buffers_per_shader_stage  {}", self.max_storage_buffers_per_shader_stage)?;
        writeln!(f, "  min_storage_buffer_offset_alignment   {}", self.min_storage_buffer_offset_alignment)?;
        writeln!(f, "timestamps: {}", if self.timestamps { "yes" } else { "no" })?;
        let c = &self.caps;
        if c.subgroups {
            writeln!(
                f,
                "subgroups: yes, {}..{} lanes (subgroup kernels' workgroups: {} invocations)",
                c.subgroup_min_size,
                c.subgroup_max_size,
                c.subgroup_lanes()
            )?;
        } else {
            writeln!(f, "subgroups: no")?;
        }
        if self.cooperative_matrix.is_empty() {
            writeln!(f, "cooperative matrix: no")?;
        } else {
            writeln!(f, "cooperative matrix: {} (unused)", self.cooperative_matrix.join(", "))?;
        }
        write!(f, "kernels:  {} (choice: {:?}; GEOAWARE_KERNELS=auto|plain|subgroup)", c.family(), c.choice)
    }
}

/// The open device: adapter, device, queue, limits and the pipeline cache.
/// Cheap to share by reference; all methods take `&self`.
pub struct Gpu {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: GpuInfo,
    pub limits: wgpu::Limits,
    pub features: wgpu::Features,
    /// What decides which kernel an op plans (see [`Caps`]).
    pub caps: Caps,
    /// A request that opens this adapter again (by its name, with the
    /// kernel family in use and the routes already chosen, measuring none):
    /// a second device of the same kind.
    pub twin: AdapterRequest,
    /// Which route an op with several kernels plans (see [`super::autotune`]).
    pub autotune: Autotune,
    modules: Mutex<HashMap<&'static str, wgpu::ShaderModule>>,
    pipelines: Mutex<HashMap<String, wgpu::ComputePipeline>>,
    /// Errors that escaped every error scope (kept instead of panicking).
    uncaptured: Arc<Mutex<Vec<String>>>,
    /// The last readback staging buffer, reused by the next read it fits.
    staging: Mutex<Option<wgpu::Buffer>>,
}

fn backend_rank(b: wgpu::Backend) -> u32 {
    match b {
        wgpu::Backend::Vulkan | wgpu::Backend::Metal | wgpu::Backend::Dx12 => 0,
        _ => 1,
    }
}

impl Gpu {
    /// Opens the adapter that `req` asks for (see [`AdapterRequest`]).
    pub fn new(req: &AdapterRequest) -> Result<Gpu> {
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
        if std::env::var("WGPU_BACKEND").is_err() {
            desc.backends = wgpu::Backends::all();
        }
        let instance = wgpu::Instance::new(desc);
        let backends = wgpu::Backends::from_env().unwrap_or(wgpu::Backends::all());
        let adapters = pollster::block_on(instance.enumerate_adapters(backends));
        let seen: Vec<String> = adapters
            .iter()
            .map(|a| {
                let i = a.get_info();
                format!("{} [{:?}, {:?}]", i.name, i.backend, i.device_type)
            })
            .collect();
        let want = req.adapter.as_deref().map(|s| s.to_lowercase());
        let mut candidates: Vec<wgpu::Adapter> = adapters
            .into_iter()
            .filter(|a| {
                let i = a.get_info();
                let cpu = i.device_type == wgpu::DeviceType::Cpu;
                match want.as_deref() {
                    None | Some("auto") => true,
                    Some("software") | Some("cpu") | Some("lavapipe") | Some("llvmpipe") => cpu,
                    Some("hardware") | Some("gpu") => !cpu,
                    Some(name) => i.name.to_lowercase().contains(name),
                }
            })
            .collect();
        candidates.sort_by_key(|a| {
            let i = a.get_info();
            let cpu = (i.device_type == wgpu::DeviceType::Cpu) as u32;
            (cpu, backend_rank(i.backend))
        });
        let Some(adapter) = candidates.into_iter().next() else {
            let detail = match (&req.adapter, seen.is_empty()) {
                (_, true) => String::new(),
                (Some(w), false) => format!(
                    " matching '{w}' (adapters present: {}; pass --adapter auto or a name from this list)",
                    seen.join(", ")
                ),
                (None, false) => format!(" (adapters present: {})", seen.join(", ")),
            };
            return Err(GpuError::NoAdapter { detail });
        };
        let mut choice = req.kernels;
        if choice == KernelChoice::Auto {
            if let Ok(v) = std::env::var("GEOAWARE_KERNELS") {
                choice = KernelChoice::parse(&v)
                    .map_err(|m| GpuError::Setting { message: format!("GEOAWARE_KERNELS: {m}") })?;
            }
        }
        let mut limits = req.limits;
        if limits == LimitsChoice::Adapter {
            if let Ok(v) = std::env::var("GEOAWARE_LIMITS") {
                limits = LimitsChoice::parse(&v)
                    .map_err(|m| GpuError::Setting { message: format!("GEOAWARE_LIMITS: {m}") })?;
            }
        }
        let autotune = match (req.autotune, std::env::var("GEOAWARE_AUTOTUNE")) {
            (Some(a), _) => a,
            (None, Ok(v)) => AutotuneChoice::parse(&v)
                .map_err(|m| GpuError::Setting { message: format!("GEOAWARE_AUTOTUNE: {m}") })?,
            (None, Err(_)) => AutotuneChoice::Off,
        };
        let mut gpu = Self::open(adapter, choice, limits)?;
        if choice == KernelChoice::Auto && autotune != AutotuneChoice::Off {
            let path = req.autotune_cache.clone().or_else(default_cache_path);
            let key = gpu.info.autotune_key();
            gpu.autotune = Autotune::new(autotune, path.clone(), key);
            gpu.twin.autotune = Some(AutotuneChoice::CacheOnly);
            gpu.twin.autotune_cache = path;
        }
        Ok(gpu)
    }

    /// Opens a device on a given adapter with the adapter's real limits.
    pub fn from_adapter(adapter: wgpu::Adapter) -> Result<Gpu> {
        Self::from_adapter_with(adapter, KernelChoice::Auto)
    }

    /// [`Gpu::from_adapter`] with an explicit kernel choice.
    pub fn from_adapter_with(adapter: wgpu::Adapter, choice: KernelChoice) -> Result<Gpu> {
        Self::open(adapter, choice, LimitsChoice::Adapter)
    }

    /// Opens a device on `adapter` with the kernel family `choice` and the
    /// `limits` asked for (WebGPU's defaults must be within the adapter's).
    pub fn open(adapter: wgpu::Adapter, choice: KernelChoice, limits_choice: LimitsChoice) -> Result<Gpu> {
        let ai = adapter.get_info();
        let limits = match limits_choice {
            LimitsChoice::Adapter => adapter.limits(),
            LimitsChoice::WebGpu => {
                let d = wgpu::Limits::default();
                let mut short = Vec::new();
                d.check_limits_with_fail_fn(&adapter.limits(), false, |name, want, have| {
                    short.push(format!("{name} {want} (the adapter has {have})"))
                });
                if !short.is_empty() {
                    return Err(GpuError::Setting {
                        message: format!(
                            "adapter '{}' is below WebGPU's default limits: {}; use GEOAWARE_LIMITS=adapter",
                            ai.name,
                            short.join(", ")
                        ),
                    });
                }
                d
            }
        };
        let mut want = wgpu::Features::TIMESTAMP_QUERY | wgpu::Features::TIMESTAMP_QUERY_INSIDE_ENCODERS;
        if choice != KernelChoice::Plain {
            want |= wgpu::Features::SUBGROUP;
        }
        let features = adapter.features() & want;
        let caps = Caps {
            subgroups: features.contains(wgpu::Features::SUBGROUP),
            subgroup_min_size: ai.subgroup_min_size,
            subgroup_max_size: ai.subgroup_max_size,
            choice,
        };
        if choice == KernelChoice::Subgroup && !caps.subgroups_usable() {
            return Err(GpuError::Setting {
                message: format!(
                    "subgroup kernels were asked for, but adapter '{}' has {}; \
                     fix: use --kernels auto (or GEOAWARE_KERNELS=auto) to fall back to the plain kernels",
                    ai.name,
                    if caps.subgroups {
                        format!(
                            "subgroups of {}..{} lanes (need >= {MIN_SUBGROUP_LANES})",
                            ai.subgroup_min_size, ai.subgroup_max_size
                        )
                    } else {
                        "no subgroup operations".to_string()
                    }
                ),
            });
        }
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("geoaware"),
            required_features: features,
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|e| GpuError::RequestDevice { adapter: ai.name.clone(), message: e.to_string() })?;
        let uncaptured = Arc::new(Mutex::new(Vec::new()));
        let sink = uncaptured.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            if let Ok(mut v) = sink.lock() {
                v.push(e.to_string());
            }
        }));
        let info = GpuInfo {
            name: ai.name.clone(),
            backend: format!("{:?}", ai.backend),
            device_type: format!("{:?}", ai.device_type),
            driver: ai.driver.clone(),
            driver_info: ai.driver_info.clone(),
            max_storage_buffer_binding_size: limits.max_storage_buffer_binding_size as u64,
            max_buffer_size: limits.max_buffer_size,
            max_compute_workgroup_storage_size: limits.max_compute_workgroup_storage_size,
            max_compute_invocations_per_workgroup: limits.max_compute_invocations_per_workgroup,
            max_compute_workgroups_per_dimension: limits.max_compute_workgroups_per_dimension,
            max_storage_buffers_per_shader_stage: limits.max_storage_buffers_per_shader_stage,
            min_storage_buffer_offset_alignment: limits.min_storage_buffer_offset_alignment,
            timestamps: features.contains(wgpu::Features::TIMESTAMP_QUERY),
            limits_choice,
            is_software: ai.device_type == wgpu::DeviceType::Cpu,
            caps,
            cooperative_matrix: if adapter.features().contains(wgpu::Features::EXPERIMENTAL_COOPERATIVE_MATRIX) {
                adapter
                    .cooperative_matrix_properties()
                    .iter()
                    .map(|p| format!("{}x{}x{} {:?}->{:?}", p.m_size, p.n_size, p.k_size, p.ab_type, p.cr_type))
                    .collect()
            } else {
                Vec::new()
            },
        };
        Ok(Gpu {
            device,
            queue,
            info,
            limits,
            features,
            caps,
            twin: AdapterRequest {
                adapter: Some(ai.name.clone()),
                kernels: choice,
                limits: limits_choice,
                autotune: Some(AutotuneChoice::Off),
                autotune_cache: None,
            },
            autotune: Autotune::off(),
            modules: Mutex::new(HashMap::new()),
            pipelines: Mutex::new(HashMap::new()),
            uncaptured,
            staging: Mutex::new(None),
        })
    }

    /// Runs `f` inside a validation + out-of-memory error scope; the first
    /// captured error becomes `Err(message)`.
    pub fn scoped<T>(&self, f: impl FnOnce() -> T) -> std::result::Result<T, String> {
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let val = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let out = f();
        let e1 = pollster::block_on(val.pop());
        let e2 = pollster::block_on(oom.pop());
        match e1.or(e2) {
            Some(e) => Err(error_text(&e)),
            None => Ok(out),
        }
    }

    /// How many workgroups a dispatch should offer when a kernel can trade
    /// parallelism for partial-sum traffic (the convolution weight gradient
    /// splits images and rows into parts that a reduce pass then sums).
    /// A CPU adapter runs each workgroup on one of its threads (lavapipe:
    /// `LP_NUM_THREADS`, by default one per core), so workgroups of equal
    /// size, one per thread, keep it busy; every part beyond that only adds
    /// stores and reduce work (and one part needs no reduce at all). Other
    /// adapters: 128.
    pub fn busy_groups(&self) -> usize {
        if !self.info.is_software {
            return 128;
        }
        let threads = std::env::var("LP_NUM_THREADS")
            .ok()
            .and_then(|v| v.trim().parse::<usize>().ok())
            .filter(|&t| t > 0)
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(2, |n| n.get()));
        threads
    }

    /// The kept staging buffer if it holds at least `size` bytes (taken out,
    /// so that a read on another thread makes its own).
    pub(crate) fn take_staging(&self, size: u64) -> Option<wgpu::Buffer> {
        let mut s = self.staging.lock().ok()?;
        match s.as_ref() {
            Some(b) if b.size() >= size => s.take(),
            _ => None,
        }
    }

    /// Keeps `b` for the next read (the larger of it and the one kept).
    pub(crate) fn keep_staging(&self, b: wgpu::Buffer) {
        if let Ok(mut s) = self.staging.lock() {
            if s.as_ref().is_none_or(|k| k.size() < b.size()) {
                *s = Some(b);
            }
        }
    }

    /// Takes the errors that escaped every scope since the last call.
    pub fn take_uncaptured(&self) -> Vec<String> {
        self.uncaptured.lock().map(|mut v| std::mem::take(&mut *v)).unwrap_or_default()
    }

    fn module(&self, shader: &Shader) -> Result<wgpu::ShaderModule> {
        let mut modules = self.modules.lock().expect("module cache poisoned");
        if let Some(m) = modules.get(shader.name) {
            return Ok(m.clone());
        }
        let m = self
            .scoped(|| {
                self.device.create_shader_module(wgpu::ShaderModuleDescriptor {
                    label: Some(shader.name),
                    source: wgpu::ShaderSource::Wgsl(shader.source.into()),
                })
            })
            .map_err(|message| GpuError::Shader {
                shader: shader.name.to_string(),
                entry: "(module)".into(),
                message,
            })?;
        modules.insert(shader.name, m.clone());
        Ok(m)
    }

    /// The compute pipeline for `shader`'s `entry` with override `constants`,
    /// created once and cached. Uses the shader's own (automatic) layout.
    pub fn pipeline(&self, shader: &Shader, entry: &str, constants: &[(&str, f64)]) -> Result<wgpu::ComputePipeline> {
        let key = format!("{}:{}:{:?}", shader.name, entry, constants);
        if let Some(p) = self.pipelines.lock().expect("pipeline cache poisoned").get(&key) {
            return Ok(p.clone());
        }
        let module = self.module(shader)?;
        let p = self
            .scoped(|| {
                self.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                    label: Some(&key),
                    layout: None,
                    module: &module,
                    entry_point: Some(entry),
                    compilation_options: wgpu::PipelineCompilationOptions {
                        constants,
                        zero_initialize_workgroup_memory: false,
                    },
                    cache: None,
                })
            })
            .map_err(|message| GpuError::Shader {
                shader: shader.name.to_string(),
                entry: entry.to_string(),
                message,
            })?;
        self.pipelines.lock().expect("pipeline cache poisoned").insert(key, p.clone());
        Ok(p)
    }

    /// Blocks until all submitted work is done.
    pub fn wait(&self) -> Result<()> {
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map(|_| ())
            .map_err(|e| GpuError::Submit { message: e.to_string() })
    }
}

/// Full text of a wgpu error including its source chain.
pub(crate) fn error_text(e: &wgpu::Error) -> String {
    use std::error::Error as _;
    let mut s = e.to_string();
    let mut src = e.source();
    while let Some(inner) = src {
        let t = inner.to_string();
        if !s.contains(&t) {
            s.push_str(": ");
            s.push_str(&t);
        }
        src = inner.source();
    }
    s
}
