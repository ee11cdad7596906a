//! Conv family timings with GPU timestamps (median of reps).
//! `cargo run --release --example conv_timing [reps] [filter]`

use geoaware::gpu::{AdapterRequest, Gpu, Plan, Tensor};
use geoaware::ops::conv::{self, Conv2dCfg, ConvTranspose2dCfg};

fn filled(gpu: &Gpu, name: &str, shape: &[usize]) -> Tensor {
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n).map(|i| ((i * 7919) % 1000) as f32 / 1000.0 - 0.5).collect();
    gpu.tensor_from(name, shape, &v).unwrap()
}

fn time(gpu: &Gpu, what: &str, plan: &Plan, flops: f64, reps: usize) {
    let filter = std::env::args().nth(2).unwrap_or_default();
    if !what.contains(&filter) {
        return;
    }
    gpu.run(plan).unwrap(); // warm-up (first dispatch compiles)
                            // Gpu::time_plan resolves step i at byte offset 16 i, which wgpu rejects for
                            // i > 0 (QUERY_RESOLVE_BUFFER_ALIGNMENT is 256), so time one step at a time.
                            // The machine is shared: wait for idle cores, then take the minimum of `reps`.
    let ns: Vec<f64> = plan
        .steps
        .iter()
        .map(|s| {
            let one = Plan { steps: vec![s.clone()] };
            (0..reps)
                .map(|_| {
                    // Accept a sample only if this process had (nearly) all cores.
                    let mut best = f64::INFINITY;
                    for _ in 0..10 {
                        wait_idle();
                        let (c0, t0) = (cpu_secs(), std::time::Instant::now());
                        let t = gpu.time_plan(&one, 1).unwrap().expect("timestamps")[0];
                        let share = (cpu_secs() - c0) / (t0.elapsed().as_secs_f64() * cores());
                        best = best.min(t);
                        if share > 0.85 || t < 20e6 {
                            break;
                        }
                    }
                    best
                })
                .fold(f64::INFINITY, f64::min)
        })
        .collect();
    let total: f64 = ns.iter().sum();
    let steps: Vec<String> = ns.iter().map(|t| format!("{:.1}", t / 1e6)).collect();
    println!("{what:<48} {:>8.2} ms {:>6.1} GFLOP/s  (steps ms: {})", total / 1e6, flops / total, steps.join(" + "));
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let reps: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(5);
    let gpu = Gpu::new(&AdapterRequest::from_flag_or_env(None)).unwrap();
    println!("adapter: {} / {}", gpu.info.name, gpu.info.driver_info);
    if args.get(2).map(|s| s.as_str()) == Some("ab") {
        ab_bwd_weight(&gpu, reps);
        return;
    }
    let cfg = Conv2dCfg { stride: 1, pad: 1 };
    for &(n, c, o, h) in &[(16, 32, 32, 128), (16, 64, 64, 64)] {
        let tag = format!("conv3x3 b{n} {c}->{o} {h}x{h}");
        let x = filled(&gpu, "x", &[n, c, h, h]);
        let w = filled(&gpu, "w", &[o, c, 3, 3]);
        let b = filled(&gpu, "b", &[o]);
        let y = gpu.tensor("y", &[n, o, h, h]).unwrap();
        let dy = filled(&gpu, "dy", &[n, o, h, h]);
        let dx = gpu.tensor("dx", &[n, c, h, h]).unwrap();
        let dw = gpu.tensor("dw", &[o, c, 3, 3]).unwrap();
        let db = gpu.tensor("db", &[o]).unwrap();
        let flops = 2.0 * (n * o * c * 9 * h * h) as f64;
        time(&gpu, &format!("{tag} fwd"), &conv::conv2d_forward(&gpu, &x, &w, Some(&b), &y, cfg).unwrap(), flops, reps);
        time(
            &gpu,
            &format!("{tag} bwd_input"),
            &conv::conv2d_backward_input(&gpu, &dy, &w, &dx, cfg).unwrap(),
            flops,
            reps,
        );
        time(
            &gpu,
            &format!("{tag} bwd_weight"),
            &conv::conv2d_backward_weight(&gpu, &x, &dy, &dw, Some(&db), cfg).unwrap(),
            flops,
            reps,
        );
    }
    let tcfg = ConvTranspose2dCfg { stride: 2, pad: 0, output_pad: 0 };
    for &(n, cin, cout, h) in &[(16, 256, 128, 16), (16, 128, 64, 32)] {
        let tag = format!("convT2x2s2 b{n} {cin}->{cout} {h}->{}", 2 * h);
        let x = filled(&gpu, "x", &[n, cin, h, h]);
        let w = filled(&gpu, "w", &[cin, cout, 2, 2]);
        let b = filled(&gpu, "b", &[cout]);
        let y = gpu.tensor("y", &[n, cout, 2 * h, 2 * h]).unwrap();
        let dy = filled(&gpu, "dy", &[n, cout, 2 * h, 2 * h]);
        let dx = gpu.tensor("dx", &[n, cin, h, h]).unwrap();
        let dw = gpu.tensor("dw", &[cin, cout, 2, 2]).unwrap();
        let db = gpu.tensor("db", &[cout]).unwrap();
        let flops = 2.0 * (n * cin * cout * 4 * h * h) as f64;
        time(
            &gpu,
            &format!("{tag} fwd"),
            &conv::conv_transpose2d_forward(&gpu, &x, &w, Some(&b), &y, tcfg).unwrap(),
            flops,
            reps,
        );
        time(
            &gpu,
            &format!("{tag} bwd_input"),
            &conv::conv_transpose2d_backward_input(&gpu, &dy, &w, &dx, tcfg).unwrap(),
            flops,
            reps,
        );
        time(
            &gpu,
            &format!("{tag} bwd_weight"),
            &conv::conv_transpose2d_backward_weight(&gpu, &x, &dy, &dw, Some(&db), tcfg).unwrap(),
            flops,
            reps,
        );
    }
}

/// Interleaved A/B of 3x3 backward-weight variants (env `GEOAWARE_DW3` at
/// planning time; variants from `DW3_VARIANTS`, comma-separated), minima of
/// `reps` rounds. `conv_timing <reps> ab`.
fn ab_bwd_weight(gpu: &Gpu, reps: usize) {
    let variants: Vec<String> =
        std::env::var("DW3_VARIANTS").unwrap_or_else(|_| "old,oc2,oc4".into()).split(',').map(String::from).collect();
    let cfg = Conv2dCfg { stride: 1, pad: 1 };
    let shapes = [(16, 32, 32, 128), (16, 64, 64, 64), (16, 64, 64, 16), (16, 128, 128, 8)];
    let only: Option<usize> = std::env::var("DW3_SHAPE").ok().and_then(|s| s.parse().ok());
    for (si, &(n, c, o, h)) in shapes.iter().enumerate() {
        if only.is_some_and(|k| k != si) {
            continue;
        }
        let x = filled(gpu, "x", &[n, c, h, h]);
        let dy = filled(gpu, "dy", &[n, o, h, h]);
        let dw = gpu.tensor("dw", &[o, c, 3, 3]).unwrap();
        let db = gpu.tensor("db", &[o]).unwrap();
        let flops = 2.0 * (n * o * c * 9 * h * h) as f64;
        let plans: Vec<Plan> = variants
            .iter()
            .map(|v| {
                let (name, want) = v.split_once(':').unwrap_or((v, "64"));
                std::env::set_var("GEOAWARE_DW3", name);
                std::env::set_var("GEOAWARE_DW3_WANT", want);
                let p = conv::conv2d_backward_weight(gpu, &x, &dy, &dw, Some(&db), cfg).unwrap();
                gpu.run(&p).unwrap();
                p
            })
            .collect();
        let mut best = vec![vec![f64::INFINITY; 8]; plans.len()];
        for _ in 0..reps {
            for (i, plan) in plans.iter().enumerate() {
                wait_idle();
                for (j, s) in plan.steps.iter().enumerate() {
                    let one = Plan { steps: vec![s.clone()] };
                    let t = gpu.time_plan(&one, 1).unwrap().expect("timestamps")[0];
                    best[i][j] = best[i][j].min(t);
                }
            }
        }
        for (i, v) in variants.iter().enumerate() {
            let ns = &best[i][..plans[i].steps.len()];
            let total: f64 = ns.iter().sum();
            let steps: Vec<String> = ns.iter().map(|t| format!("{:.2}", t / 1e6)).collect();
            println!(
                "b{n} {c}->{o} {h}x{h} {v:<10} {:>8.2} ms {:>6.1} GFLOP/s (steps ms: {})",
                total / 1e6,
                flops / total,
                steps.join(" + ")
            );
        }
    }
}

/// Busy fraction of all cores over `ms` milliseconds (from /proc/stat).
fn busy(ms: u64) -> f64 {
    let read = || -> Option<(u64, u64)> {
        let t = std::fs::read_to_string("/proc/stat").ok()?;
        let v: Vec<u64> = t.lines().next()?.split_whitespace().skip(1).filter_map(|x| x.parse().ok()).collect();
        let idle = v.get(3)? + v.get(4).unwrap_or(&0);
        Some((v.iter().sum(), idle))
    };
    let (Some(a), _) = (read(), std::thread::sleep(std::time::Duration::from_millis(ms))) else {
        return 0.0;
    };
    let Some(b) = read() else { return 0.0 };
    let (dt, di) = ((b.0 - a.0) as f64, (b.1 - a.1) as f64);
    if dt <= 0.0 {
        0.0
    } else {
        1.0 - di / dt
    }
}

/// Waits (up to a minute) until the cores are mostly idle.
fn wait_idle() {
    for _ in 0..300 {
        if busy(200) < 0.15 {
            return;
        }
    }
    eprintln!("(machine still busy; timing anyway)");
}

/// CPU seconds used by this process (user + system).
fn cpu_secs() -> f64 {
    let t = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let rest = t.rsplit(')').next().unwrap_or("");
    let v: Vec<f64> = rest.split_whitespace().filter_map(|x| x.parse().ok()).collect();
    // Fields after the name: state(skipped, not numeric) ... utime is field 14, stime 15 overall.
    (v.get(10).unwrap_or(&0.0) + v.get(11).unwrap_or(&0.0)) / 100.0
}

fn cores() -> f64 {
    std::thread::available_parallelism().map(|n| n.get() as f64).unwrap_or(1.0)
}
