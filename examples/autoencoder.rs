//! Trains the engine's small conv autoencoder on smooth random images and
//! prints the loss: `cargo run --release --example autoencoder [steps]`.

use geoaware::gpu::{AdapterRequest, Gpu};
use geoaware::nn::autoencoder::{smooth_images, Autoencoder, AutoencoderCfg};

fn main() -> anyhow::Result<()> {
    let steps: usize = std::env::args().nth(1).map(|s| s.parse()).transpose()?.unwrap_or(300);
    let gpu = Gpu::new(&AdapterRequest::from_flag_or_env(None))?;
    println!("{}", gpu.info.name);
    let cfg = AutoencoderCfg { batch: 8, size: 32, width: 16, lr: 3e-3 };
    let mut ae = Autoencoder::new(&gpu, cfg, 7)?;
    gpu.write(&ae.input, &smooth_images(11, cfg.batch, 3, cfg.size))?;
    let t0 = std::time::Instant::now();
    for s in 0..steps {
        ae.step.run(&gpu)?;
        if s % 50 == 0 || s + 1 == steps {
            println!("step {:4}  loss {:.5}", s + 1, ae.step.read_loss(&gpu)?);
        }
    }
    println!("{:.2} ms/step", t0.elapsed().as_secs_f64() * 1e3 / steps as f64);
    Ok(())
}
