//! The `geoaware` command line.

use anyhow::Result;
use clap::{Parser, Subcommand};

use geoaware::gpu::{AdapterRequest, Gpu};

#[derive(Parser)]
#[command(name = "geoaware", version, about = "Geometry-aware representation learning on wgpu")]
struct Cli {
    /// Adapter: auto (default), software, hardware, or part of an adapter's name.
    /// Also read from WGPU_ADAPTER_NAME; WGPU_BACKEND picks the backend.
    #[arg(long, global = true)]
    adapter: Option<String>,
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Print the adapter, backend, driver and the limits that matter.
    Info,
}

fn main() {
    let cli = Cli::parse();
    if let Err(e) = run(cli) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

fn run(cli: Cli) -> Result<()> {
    let req = AdapterRequest::from_flag_or_env(cli.adapter.as_deref());
    match cli.cmd {
        Cmd::Info => {
            let gpu = Gpu::new(&req)?;
            println!("{}", gpu.info);
        }
    }
    Ok(())
}
