//! `geoaware bench step`: seconds per planned training step of a config (the
//! whole step: zero-grad, forward, losses, backward, Adam; no data loading),
//! beside the same network's step in PyTorch on the CPU
//! (`tools/bench_nvs_torch.py`).

use std::path::Path;
use std::process::Command;
use std::time::Instant;

use super::{resolve_config, HostBatch, JobError, NvsStep, PerceptualNet, TrainOptions};
use crate::gpu::Gpu;
use crate::nn::autoencoder::smooth_images;

/// Times `steps` steps (after 2 warm-up steps) and prints one line per
/// implementation; the perceptual term is included as training would
/// (`--set loss.perceptual_weights=FILE` adds it; a missing FILE is replaced by
/// a random-init network of the same kind and cost).
pub fn bench_step(
    gpu: &Gpu,
    config: &Path,
    overrides: &[String],
    steps: usize,
    torch: Option<&str>,
    profile: bool,
) -> Result<(), JobError> {
    let opts = TrainOptions { config: Some(config.into()), overrides: overrides.to_vec(), ..Default::default() };
    let mut cfg = resolve_config(&opts)?;
    // As training: a perceptual term only when a weights file is configured
    // ("auto": found); a configured file that is missing here is replaced by
    // a random-init network of the same kind (same cost, meaningless features).
    if let Some(note) = cfg.loss.resolve_auto() {
        println!("({note})");
    }
    let perceptual = match cfg.loss.perceptual_file() {
        None => None,
        Some(p) if p.exists() => Some(PerceptualNet::load(gpu, &p, &cfg.loss)?),
        Some(p) => {
            println!("({} does not exist: a random-init network stands in for the perceptual term)", p.display());
            Some(PerceptualNet::random(gpu, &cfg.loss)?)
        }
    };
    let with_perceptual = perceptual.is_some();
    let (b, s) = (cfg.batch.size, cfg.model.size);
    let mut st = cfg.plan_step(gpu, perceptual)?;
    let mut rot = Vec::new();
    for i in 0..b {
        let t = 0.3 + 0.5 * i as f64;
        let (c, sn) = (t.cos() as f32, t.sin() as f32);
        rot.extend([c, 0.0, sn, 0.0, 1.0, 0.0, -sn, 0.0, c]);
    }
    let hb = HostBatch {
        images: smooth_images(1, b, 3, s),
        targets: smooth_images(2, b, 3, s),
        backgrounds: smooth_images(3, b, 3, s),
        rotations: rot,
        perm: (0..b as u32).map(|i| i ^ 2).collect(),
    };
    st.upload(gpu, &hb)?;
    for _ in 0..2 {
        st.run(gpu)?;
    }
    st.read_losses(gpu)?;
    let t = Instant::now();
    for _ in 0..steps.max(1) {
        st.run(gpu)?;
    }
    st.read_losses(gpu)?;
    let ours = t.elapsed().as_secs_f64() / steps.max(1) as f64;
    let what = format!(
        "batch {b}, {s}x{s}, feature_scale {}, pixel {:?}, perceptual {}",
        cfg.model.feature_scale,
        cfg.loss.pixel,
        if with_perceptual {
            format!("{:?} ({:?})", cfg.loss.perceptual, cfg.loss.perceptual_net)
        } else {
            "off".into()
        }
    );
    println!("{what}");
    println!("geoaware ({}): {ours:.4} s/step", gpu.info.name);
    if profile {
        print_profile(gpu, &st)?;
    }
    if let Some(py) = torch {
        let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tools/bench_nvs_torch.py");
        let model = serde_json::to_string(&cfg.model).map_err(|e| JobError::Usage(e.to_string()))?;
        let pixel = serde_json::to_string(&cfg.loss.pixel).unwrap_or_default().replace('"', "");
        let perc = if with_perceptual {
            serde_json::to_string(&cfg.loss.perceptual).unwrap_or_default().replace('"', "")
        } else {
            "none".into()
        };
        let net = serde_json::to_string(&cfg.loss.perceptual_net).unwrap_or_default().replace('"', "");
        let taps: Vec<String> = cfg.loss.mobilenet_taps.iter().map(|t| t.to_string()).collect();
        let taps = taps.join(",");
        let out = Command::new(py)
            .args([script, "--model-json", &model, "--batch", &b.to_string(), "--pixel", &pixel])
            .args(["--perceptual", &perc, "--perceptual-weight", &cfg.loss.perceptual_weight.to_string()])
            .args(["--perceptual-net", &net, "--mobilenet-taps", &taps])
            .args(["--lr", &cfg.train.lr.to_string(), "--steps", &steps.max(1).to_string()])
            .output()
            .map_err(|e| JobError::Usage(format!("could not start '{py} {script}': {e}")))?;
        if !out.status.success() {
            return Err(JobError::Usage(format!(
                "{script} failed (is PyTorch installed for '{py}'?): {}",
                String::from_utf8_lossy(&out.stderr).lines().last().unwrap_or("")
            )));
        }
        let text = String::from_utf8_lossy(&out.stdout);
        let v: serde_json::Value = text
            .lines()
            .last()
            .and_then(|l| serde_json::from_str(l).ok())
            .ok_or_else(|| JobError::Usage(format!("{script} printed no JSON line: {text}")))?;
        let theirs = v.get("seconds_per_step").and_then(|x| x.as_f64()).unwrap_or(f64::NAN);
        let threads = v.get("threads").and_then(|x| x.as_u64()).unwrap_or(0);
        println!("pytorch-cpu ({threads} threads): {theirs:.4} s/step");
        println!("ratio pytorch / geoaware: {:.2}", theirs / ours);
    }
    Ok(())
}

/// Prints the kernels of the step that take the most GPU time, grouped by
/// op and kernel: the label up to its first '(' plus what follows its last
/// ')', e.g. `conv2d_forward.conv3x3_sg` (needs timestamp queries).
fn print_profile(gpu: &Gpu, st: &NvsStep) -> Result<(), JobError> {
    let plan = &st.step.plan;
    let Some(ns) = gpu.time_plan(plan, 3)? else {
        println!("profile: this adapter has no timestamp queries");
        return Ok(());
    };
    let mut groups: std::collections::BTreeMap<String, (f64, usize)> = Default::default();
    for (s, t) in plan.steps.iter().zip(&ns) {
        if let crate::gpu::Step::Kernel(k) = s {
            let head = k.label.split('(').next().unwrap_or(&k.label).trim();
            let tail = k.label.rsplit_once(')').map(|(_, t)| t.trim()).unwrap_or("");
            let key = format!("{head}{tail}");
            let e = groups.entry(key).or_default();
            e.0 += t;
            e.1 += 1;
        }
    }
    let total: f64 = ns.iter().sum();
    let mut v: Vec<_> = groups.into_iter().collect();
    v.sort_by(|a, b| b.1 .0.total_cmp(&a.1 .0));
    let kernels = plan.steps.iter().filter(|s| matches!(s, crate::gpu::Step::Kernel(_))).count();
    println!(
        "profile (GPU time, median of 3; kernels timed one pass each): total {:.1} ms in {kernels} kernels ({} steps)",
        total / 1e6,
        ns.len()
    );
    for (k, (t, n)) in v.iter().take(30) {
        println!("  {:>8.2} ms {:>5.1}%  x{n:<3} {k}", t / 1e6, 100.0 * t / total.max(1.0));
    }
    Ok(())
}
