//! `geoaware serve`: the viewer, a local web page onto a trained run.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use anyhow::Result;
use geoaware::gpu::{AdapterRequest, Gpu};

#[derive(clap::Args)]
pub struct ServeArgs {
    /// The stage-one run (`geoaware train --out RUN`).
    #[arg(long)]
    pub run: std::path::PathBuf,
    /// A pose run trained on RUN: the page draws its predicted skeleton.
    #[arg(long)]
    pub pose: Option<std::path::PathBuf>,
    /// The dataset (default: the run's data.root).
    #[arg(long)]
    pub data: Option<std::path::PathBuf>,
    /// Address to listen on; 127.0.0.1 lets only this machine connect
    /// (0.0.0.0: every network interface).
    #[arg(long, default_value = "127.0.0.1")]
    pub host: String,
    /// Port (0: a free one, printed on start).
    #[arg(long, default_value_t = 8080)]
    pub port: u16,
    /// Threads answering requests.
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u64).range(1..=64))]
    pub workers: u64,
    /// No line per request on stderr.
    #[arg(long)]
    pub quiet: bool,
}

impl ServeArgs {
    pub fn to_lib(&self) -> geoaware::serve::ServeArgs {
        geoaware::serve::ServeArgs {
            run: self.run.clone(),
            pose: self.pose.clone(),
            data: self.data.clone(),
            host: self.host.clone(),
            port: self.port,
            workers: self.workers as usize,
            quiet: self.quiet,
        }
    }
}

/// `geoaware serve`: answers until Ctrl-C (or SIGTERM), then finishes the
/// requests under way and exits 0.
pub fn serve(args: ServeArgs, req: &AdapterRequest) -> Result<()> {
    let gpu = Gpu::new(req)?;
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed))?;
    let a = args.to_lib();
    let counts = geoaware::serve::serve(&gpu, &a, &stop, |addr| {
        let who = if addr.ip().is_loopback() {
            "only this machine can connect; --host 0.0.0.0 opens it to the network"
        } else {
            "open to the network"
        };
        println!("serving {} at http://{addr}/ ({who}); Ctrl-C stops", a.run.display());
        use std::io::Write as _;
        let _ = std::io::stdout().flush();
    })?;
    println!(
        "stopped after {} requests ({} refused, {} failed)",
        counts.requests.load(Ordering::Relaxed),
        counts.refused.load(Ordering::Relaxed),
        counts.failed.load(Ordering::Relaxed)
    );
    Ok(())
}
