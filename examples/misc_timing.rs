//! GPU timings (GB/s) of the misc op families:
//! `cargo run --release --example misc_timing [reps]`.
//! GB/s counts the minimal traffic: every input read once, every output
//! written once (argmax as 4-byte words).

use geoaware::gpu::{AdapterRequest, Gpu, Kernel, Plan, Tensor};
use geoaware::ops::elementwise as ew;
use geoaware::ops::pool::{self, MaxPoolCfg};
use geoaware::ops::upsample::{self, UpsampleCfg};

fn t(gpu: &Gpu, name: &str, shape: &[usize]) -> anyhow::Result<Tensor> {
    let n: usize = shape.iter().product();
    let data: Vec<f32> = (0..n).map(|i| ((i.wrapping_mul(2654435761) >> 7) % 1000) as f32 * 1e-3 - 0.5).collect();
    Ok(gpu.tensor_from(name, shape, &data)?)
}

fn time(gpu: &Gpu, what: &str, k: Kernel, bytes: &[&Tensor], reps: usize) -> anyhow::Result<()> {
    let plan = Plan { steps: vec![geoaware::gpu::Step::Kernel(k)] };
    gpu.run(&plan)?; // compile + warm up
    let ns = gpu.time_plan(&plan, reps)?.map(|v| v[0]);
    let b: u64 = bytes.iter().map(|t| t.bytes()).sum();
    match ns {
        Some(ns) => println!("{what:<58} {:>9.3} ms {:>7.2} GB/s", ns * 1e-6, b as f64 / ns),
        None => println!("{what:<58} (no timestamp queries)"),
    }
    Ok(())
}

fn main() -> anyhow::Result<()> {
    let reps: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(5);
    let gpu = Gpu::new(&AdapterRequest::from_flag_or_env(None))?;
    println!("adapter: {} ({}), median of {reps}", gpu.info.name, gpu.info.driver_info);

    for &[n, c, h, w] in &[[16usize, 256, 16, 16], [16, 64, 64, 64]] {
        // Upsample x2: [n, c, h, w] -> [n, c, 2h, 2w].
        let x = t(&gpu, "x", &[n, c, h, w])?;
        let y = t(&gpu, "y", &[n, c, 2 * h, 2 * w])?;
        for ac in [true, false] {
            let cfg = UpsampleCfg { scale: 2, align_corners: ac };
            let k = upsample::upsample_bilinear_forward(&gpu, &x, &y, cfg)?;
            time(&gpu, &format!("upsample fwd ac={ac} [{n},{c},{h},{w}]->{}x{}", 2 * h, 2 * w), k, &[&x, &y], reps)?;
            let k = upsample::upsample_bilinear_backward(&gpu, &y, &x, cfg)?;
            time(&gpu, &format!("upsample bwd ac={ac} [{n},{c},{}x{}]->{h}x{w}", 2 * h, 2 * w), k, &[&x, &y], reps)?;
        }
        // Max pool: [n, c, 2h, 2w] -> [n, c, h, w] (the encoder's direction).
        let arg = gpu.tensor("argmax", &[n, c, h, w])?;
        for cfg in [MaxPoolCfg::K2S2, MaxPoolCfg::K3S2P1] {
            let name = format!("{}x{}/s{}/p{}", cfg.kernel, cfg.kernel, cfg.stride, cfg.pad);
            let k = pool::maxpool2d_forward(&gpu, &y, &x, &arg, cfg)?;
            time(&gpu, &format!("maxpool {name} fwd [{n},{c},{},{}]", 2 * h, 2 * w), k, &[&y, &x, &arg], reps)?;
            let k = pool::maxpool2d_backward(&gpu, &x, &arg, &y, cfg)?;
            time(&gpu, &format!("maxpool {name} bwd [{n},{c},{},{}]", 2 * h, 2 * w), k, &[&y, &x, &arg], reps)?;
        }
    }

    // Element-wise at [16, 256, 16, 16].
    let shape = [16usize, 256, 16, 16];
    let x = t(&gpu, "x", &shape)?;
    let y = t(&gpu, "y", &shape)?;
    let z = t(&gpu, "z", &shape)?;
    time(&gpu, "copy [16,256,16,16] (baseline)", ew::copy(&gpu, &x, &y)?, &[&x, &y], reps)?;
    time(&gpu, "add [16,256,16,16]", ew::add(&gpu, &x, &y, &z)?, &[&x, &y, &z], reps)?;
    time(&gpu, "accumulate y += x [16,256,16,16]", ew::accumulate(&gpu, &x, &y)?, &[&x, &y, &y], reps)?;
    let cfg = ew::DropoutCfg { p: 0.3 };
    time(&gpu, "dropout fwd p=0.3 [16,256,16,16]", ew::dropout_forward(&gpu, &x, &y, cfg, 1)?, &[&x, &y], reps)?;
    time(&gpu, "dropout bwd p=0.3 [16,256,16,16]", ew::dropout_backward(&gpu, &x, &y, cfg, 1)?, &[&x, &y], reps)?;
    time(&gpu, "sigmoid fwd [16,256,16,16]", ew::sigmoid_forward(&gpu, &x, &y)?, &[&x, &y], reps)?;
    let a = t(&gpu, "a", &[16, 128, 16, 16])?;
    let b = t(&gpu, "b", &[16, 128, 16, 16])?;
    time(&gpu, "concat 128+128 -> [16,256,16,16]", ew::concat_channels(&gpu, &a, &b, &y)?, &[&a, &b, &y], reps)?;
    time(&gpu, "split [16,256,16,16] -> 128+128", ew::split_channels(&gpu, &y, &a, &b)?, &[&a, &b, &y], reps)?;
    let v = t(&gpu, "v", &[16, 128])?;
    time(&gpu, "tile_spatial [16,128] -> [16,128,16,16]", ew::tile_spatial(&gpu, &v, &a)?, &[&v, &a], reps)?;
    time(
        &gpu,
        "tile_spatial bwd [16,128,16,16] -> [16,128]",
        ew::tile_spatial_backward(&gpu, &a, &v)?,
        &[&v, &a],
        reps,
    )?;
    let g = t(&gpu, "g", &[16, 256])?;
    time(&gpu, "global_avg_pool fwd [16,256,16,16]", pool::global_avg_pool_forward(&gpu, &x, &g)?, &[&x, &g], reps)?;
    time(&gpu, "global_avg_pool bwd [16,256,16,16]", pool::global_avg_pool_backward(&gpu, &g, &x)?, &[&x, &g], reps)?;
    Ok(())
}
