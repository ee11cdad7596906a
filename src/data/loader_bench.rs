//! `geoaware bench crops`: the data loader's throughput (PNG decode and
//! virtual-camera warp, cached augment warps on the CPU and on the GPU).

use std::path::Path;
use std::sync::Arc;

use super::crop::{CropConfig, Item, Sample};
use super::loader::{DataError, Dataset, GpuCropper, Loader, Result};
use crate::gpu::Gpu;

/// `geoaware bench crops`: measures crops per second on `dir` (or on a
/// synthetic dataset written to a temporary directory) and prints a table.
pub fn run_bench(dir: Option<&Path>, size: usize, batch: usize, batches: usize, gpu: Option<&Gpu>) -> Result<()> {
    use std::time::Instant;
    if batches == 0 {
        return Err(DataError::Usage("--batches 0: time at least one batch".into()));
    }
    let tmp;
    let dir = match dir {
        Some(d) => d.to_path_buf(),
        None => {
            tmp = std::env::temp_dir().join(format!("geoaware-bench-crops-{}", std::process::id()));
            let spec = super::fixture::FixtureSpec { frames: 60, ..super::fixture::FixtureSpec::default() };
            eprintln!(
                "writing a synthetic dataset to {} ({} subjects x {} cameras x {} frames, {}x{})",
                tmp.display(),
                spec.subjects.len(),
                spec.cameras,
                spec.frames,
                spec.width,
                spec.height
            );
            super::fixture::write(&tmp, &spec)?;
            tmp.clone()
        }
    };
    let ds = Arc::new(Dataset::open(&dir)?);
    let cfg = CropConfig { size, ..CropConfig::default() };
    let loader = Arc::new(Loader::new(ds.clone(), cfg)?);
    let items: Vec<Item> = super::sampler::test_items(&ds, &(0..ds.sequences.len()).collect::<Vec<_>>(), 1).collect();
    let mut rows: Vec<(String, f64)> = Vec::new();

    let half = items.len() / 2;
    let t = Instant::now();
    let n = loader.warm(&items[..half], 1)?;
    rows.push((
        "prepare: PNG decode + virtual-camera warp (image + background), CPU, 1 thread".into(),
        n as f64 / t.elapsed().as_secs_f64(),
    ));
    let threads = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let t = Instant::now();
    let n = loader.warm(&items[half..], threads)?;
    rows.push((format!("prepare, {threads} threads"), n as f64 / t.elapsed().as_secs_f64()));

    let train = ds.subjects("train");
    let seqs = ds.sequences_of(&if train.is_empty() { ds.subjects("test") } else { train });
    let mut sampler = super::sampler::TripletSampler::new(&ds, seqs, batch, loader.cfg.rotate_deg, 0.0, 7)
        .map_err(DataError::Usage)?;
    let specs: Vec<Vec<Sample>> = (0..batches).map(|_| sampler.next_batch()).collect();
    let t = Instant::now();
    for s in &specs {
        loader.batch(s)?;
    }
    let warm = (batches * batch) as f64 / t.elapsed().as_secs_f64();
    rows.push(("batch from cache: augment warp + normalise (image + background), CPU, 1 thread".into(), warm));

    if let Some(gpu) = gpu {
        let gc = GpuCropper::new(gpu, batch, loader.p, size)?;
        let (_, preps, homs) = loader.batch_meta(&specs[0])?;
        gc.run(gpu, &preps, &homs)?;
        let t = Instant::now();
        for s in &specs {
            let (_, preps, homs) = loader.batch_meta(s)?;
            gc.run(gpu, &preps, &homs)?;
        }
        let g = (batches * batch) as f64 / t.elapsed().as_secs_f64();
        rows.push((format!("batch from cache: upload + GPU warp (one dispatch each), waits; {}", gpu.info.name), g));
    }

    let stats = loader.cache_stats();
    println!(
        "crop throughput: S = {size}, prepared P = {}, batch {batch}, {} items cached ({:.1} MiB)",
        loader.p,
        stats.entries,
        stats.bytes as f64 / (1u64 << 20) as f64
    );
    println!("| stage | samples/s |");
    println!("|---|---|");
    for (name, r) in &rows {
        println!("| {name} | {r:.0} |");
    }
    println!("| training demand at {batch} samples/step, 5-10 steps/s | {}-{} |", 5 * batch, 10 * batch);
    println!("(a sample = one image crop + its background crop)");
    if dir.starts_with(std::env::temp_dir())
        && dir.file_name().is_some_and(|n| n.to_string_lossy().starts_with("geoaware-bench-crops-"))
    {
        let _ = std::fs::remove_dir_all(&dir);
    }
    Ok(())
}
