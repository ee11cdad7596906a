//! The subcommands of `geoaware`: one clap args struct and one function
//! each, grouped by stage; [`GpuFlags`] are the flags every command shares.

pub mod bench;
pub mod data;
pub mod serve;
pub mod stage_one;
pub mod stage_two;

use anyhow::Result;
use geoaware::gpu::{AdapterRequest, AutotuneChoice, KernelChoice, LimitsChoice};

/// The flags of every subcommand: which adapter and which kernel family.
#[derive(clap::Args)]
pub struct GpuFlags {
    /// Adapter: auto (default), software, hardware, or part of an adapter's name.
    /// Also read from WGPU_ADAPTER_NAME; WGPU_BACKEND picks the backend.
    #[arg(long, global = true)]
    pub adapter: Option<String>,
    /// Kernel family where a plain kernel and a subgroup twin exist: auto
    /// (subgroup kernels when the adapter has subgroups of >= 8 lanes), plain
    /// or subgroup. Also read from GEOAWARE_KERNELS.
    #[arg(long, global = true)]
    pub kernels: Option<String>,
    /// Device limits: adapter (default: the adapter's own) or webgpu
    /// (WebGPU's defaults, what a browser grants). Also read from GEOAWARE_LIMITS.
    #[arg(long, global = true)]
    pub limits: Option<String>,
    /// Route choice with --kernels auto: on (default: measure each new
    /// (op, shape) once and keep the fastest route, cached per adapter in
    /// $XDG_CACHE_HOME/geoaware/autotune.json or GEOAWARE_AUTOTUNE_CACHE) or
    /// off (the fixed table). Also read from GEOAWARE_AUTOTUNE.
    #[arg(long, global = true)]
    pub autotune: Option<String>,
}

impl GpuFlags {
    /// The adapter request of these flags (and the environment).
    pub fn request(&self) -> Result<AdapterRequest> {
        let mut req = AdapterRequest::from_flag_or_env(self.adapter.as_deref());
        if let Some(k) = self.kernels.as_deref() {
            req.kernels = KernelChoice::parse(k).map_err(|m| anyhow::anyhow!("--kernels: {m}"))?;
        }
        if let Some(l) = self.limits.as_deref() {
            req.limits = LimitsChoice::parse(l).map_err(|m| anyhow::anyhow!("--limits: {m}"))?;
        }
        req.autotune = Some(match (self.autotune.as_deref(), std::env::var("GEOAWARE_AUTOTUNE")) {
            (Some(a), _) => AutotuneChoice::parse(a).map_err(|m| anyhow::anyhow!("--autotune: {m}"))?,
            (None, Ok(v)) => AutotuneChoice::parse(&v).map_err(|m| anyhow::anyhow!("GEOAWARE_AUTOTUNE: {m}"))?,
            (None, Err(_)) => AutotuneChoice::On,
        });
        Ok(req)
    }
}
