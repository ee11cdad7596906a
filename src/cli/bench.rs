//! `geoaware info` and `geoaware bench`.

use anyhow::{Context as _, Result};
use clap::Subcommand;
use geoaware::gpu::{AdapterRequest, Gpu};
use geoaware::kernel_bench;

/// `geoaware info`.
pub fn info(req: &AdapterRequest) -> Result<()> {
    let gpu = Gpu::new(req)?;
    println!("{}", gpu.info);
    print!("{}", gpu.autotune.report());
    Ok(())
}

/// `geoaware bench kernels | step | crops`.
pub fn bench(args: BenchArgs, req: &AdapterRequest) -> Result<()> {
    match args.what {
        BenchCmd::Kernels { shapes, reps, filter, torch, compare } => {
            bench_kernels(req, &shapes, reps as usize, filter.as_deref(), torch.as_deref(), compare)
        }
        BenchCmd::Step { config, set, steps, torch, profile } => {
            let gpu = Gpu::new(req)?;
            geoaware::train::step_bench::bench_step(&gpu, &config, &set, steps as usize, torch.as_deref(), profile)?;
            Ok(())
        }
        BenchCmd::Serve { run, pose, data, crop, requests, clients } => {
            let gpu = Gpu::new(req)?;
            let a = geoaware::serve::ServeArgs {
                run,
                pose,
                data,
                host: "127.0.0.1".into(),
                port: 0,
                workers: 4,
                quiet: true,
            };
            let r = geoaware::serve::load::bench_serve(&gpu, &a, &crop, requests as usize, clients as usize)?;
            print!("{}", r.table());
            for e in r.errors.iter().take(10) {
                eprintln!("error: {e}");
            }
            if !r.errors.is_empty() {
                anyhow::bail!("{} of {} requests failed", r.errors.len(), r.requests);
            }
            Ok(())
        }
        BenchCmd::Crops { dir, size, batch, batches } => {
            let gpu = Gpu::new(req).ok();
            geoaware::data::loader_bench::run_bench(
                dir.as_deref(),
                size as usize,
                batch as usize,
                batches as usize,
                gpu.as_ref(),
            )?;
            Ok(())
        }
    }
}

#[derive(clap::Args)]
pub struct BenchArgs {
    #[command(subcommand)]
    pub what: BenchCmd,
}

#[derive(Subcommand)]
pub enum BenchCmd {
    /// Time the planned training step of a config (seconds per step, no data
    /// loading), optionally with the same network's step in PyTorch on the CPU.
    Step {
        /// The training config (e.g. configs/demo.toml).
        #[arg(long)]
        config: std::path::PathBuf,
        /// Config override, e.g. --set batch.size=8.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Timed steps (after 2 warm-up steps).
        #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u64).range(1..=100_000))]
        steps: u64,
        /// Also print the kernels taking the most GPU time.
        #[arg(long)]
        profile: bool,
        /// Also time the network in PyTorch with this Python (runs tools/bench_nvs_torch.py, which needs tools/nvs_torch.py).
        #[arg(long)]
        torch: Option<String>,
    },
    /// Time every kernel (forward and backward) at the paper's and the demo's shapes.
    Kernels {
        /// Shape set: paper (128x128, widths 32..256, batch 16), demo (64x64,
        /// widths 8..64, batch 8) or all.
        #[arg(long, default_value = "all")]
        shapes: String,
        /// Timed repetitions per kernel (the median is reported).
        #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u64).range(1..=10_000))]
        reps: u64,
        /// Only rows whose name contains this text.
        #[arg(long)]
        filter: Option<String>,
        /// Also time the same cases in PyTorch on the CPU with this Python
        /// (runs tools/bench_torch.py; e.g. --torch python3).
        #[arg(long)]
        torch: Option<String>,
        /// Also time every case on the plain kernels (a second device opened
        /// with --kernels plain), interleaved with the chosen family in the
        /// same run, and print the speed-up.
        #[arg(long)]
        compare: bool,
    },
    /// A bounded load test of `geoaware serve` on a run: the server on a free
    /// local port in this process, novel views at different angles (and
    /// latents and the run's info) from concurrent clients; prints the
    /// latency percentiles; exits 1 if any request failed.
    Serve {
        /// The stage-one run.
        #[arg(long)]
        run: std::path::PathBuf,
        /// A pose run trained on RUN (the latents then carry its pose).
        #[arg(long)]
        pose: Option<std::path::PathBuf>,
        /// The dataset (default: the run's data.root).
        #[arg(long)]
        data: Option<std::path::PathBuf>,
        /// The crop whose views are asked for (SUBJECT/SEQUENCE/CAMERA/FRAME).
        #[arg(long)]
        crop: String,
        /// Requests in all.
        #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
        requests: u64,
        /// Concurrent clients.
        #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u64).range(1..=256))]
        clients: u64,
    },
    /// Crops per second of the data loader (PNG decode + virtual-camera warp,
    /// cached augment warps on the CPU and on the GPU).
    Crops {
        /// Dataset directory; default: a synthetic dataset in a temporary directory.
        #[arg(long)]
        dir: Option<std::path::PathBuf>,
        /// Crop side S.
        #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u64).range(8..=1024))]
        size: u64,
        /// Samples per batch (a multiple of 4).
        #[arg(long, default_value_t = 16, value_parser = clap::value_parser!(u64).range(4..=4096))]
        batch: u64,
        /// Timed batches.
        #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u64).range(1..=100_000))]
        batches: u64,
    },
}

pub fn bench_kernels(
    req: &AdapterRequest,
    shapes: &str,
    reps: usize,
    filter: Option<&str>,
    torch: Option<&str>,
    compare: bool,
) -> Result<()> {
    let gpu = Gpu::new(req)?;
    let plain = if compare {
        let r = AdapterRequest { kernels: geoaware::gpu::KernelChoice::Plain, ..req.clone() };
        Some(Gpu::new(&r)?)
    } else {
        None
    };
    let mut cases = kernel_bench::cases(shapes).map_err(anyhow::Error::msg)?;
    if let Some(f) = filter {
        cases.retain(|c| c.key.contains(f));
    }
    let timer = if gpu.info.timestamps { "GPU timestamps" } else { "wall clock" };
    eprintln!(
        "{} ({}), {} kernels{}, {} cases, {timer}, median of {reps}",
        gpu.info.name,
        gpu.info.driver_info,
        gpu.caps.family(),
        if plain.is_some() { " (and plain, interleaved)" } else { "" },
        cases.len()
    );
    let torch_ms = match torch {
        Some(py) => kernel_bench::torch_times(py, &cases, reps).map_err(anyhow::Error::msg)?,
        None => Vec::new(),
    };
    let mut rows = Vec::new();
    for c in cases {
        let plan = kernel_bench::plan_case(&gpu, &c).with_context(|| format!("planning '{}'", c.key))?;
        let mut kernels = plan.entry_points().join("+");
        let (ms, plain_ms) = match &plain {
            None => {
                (kernel_bench::time_plan_ms(&gpu, &plan, reps).with_context(|| format!("timing '{}'", c.key))?, None)
            }
            Some(pg) => {
                // Alternate the two families three times; keep each one's fastest median.
                let pplan = kernel_bench::plan_case(pg, &c).with_context(|| format!("planning '{}' (plain)", c.key))?;
                kernels = format!("{kernels}; plain: {}", pplan.entry_points().join("+"));
                let (mut a, mut b) = (f64::INFINITY, f64::INFINITY);
                for _ in 0..3 {
                    a = a.min(
                        kernel_bench::time_plan_ms(&gpu, &plan, reps).with_context(|| format!("timing '{}'", c.key))?,
                    );
                    b = b.min(
                        kernel_bench::time_plan_ms(pg, &pplan, reps).with_context(|| format!("timing '{}'", c.key))?,
                    );
                }
                (a, Some(b))
            }
        };
        let t = torch_ms.iter().find(|(k, _)| *k == c.key).map(|x| x.1);
        let row = kernel_bench::Row { case: c, ms, torch_ms: t, plain_ms };
        let (rate, unit) = row.rate(ms);
        eprintln!("  {:<58} {ms:9.3} ms {rate:8.2} {unit}  [{kernels}]", row.case.key);
        rows.push(row);
    }
    print!("{}", kernel_bench::table(&rows));
    Ok(())
}
