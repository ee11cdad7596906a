//! Timing of the dense ops on the current adapter (GPU timestamps).
//! `cargo run --release --example dense_timing [-- matmul|norm|adam|loss|all] [wg target_invocations min_k_chunk]`

use geoaware::gpu::{AdapterRequest, Gpu, Plan, Tensor};
use geoaware::ops::{adam, loss, matmul as mm, norm};

fn rnd(gpu: &Gpu, name: &str, shape: &[usize], seed: u64) -> Tensor {
    let n: usize = shape.iter().product();
    let mut r = geoaware::rng::Rng::new(seed);
    gpu.tensor_from(name, shape, &r.vec_f32(n, -1.0, 1.0)).unwrap()
}

fn time(gpu: &Gpu, plan: &Plan, reps: usize) -> f64 {
    gpu.run(plan).unwrap(); // compile + warm up
                            // One plan per step: `Gpu::time_plan` resolves step i at byte offset 16*i,
                            // which wgpu rejects for i >= 1 (QUERY_RESOLVE_BUFFER_ALIGNMENT is 256).
    plan.steps
        .iter()
        .map(|s| {
            let one = Plan { steps: vec![s.clone()] };
            (0..reps).map(|_| gpu.time_plan(&one, 1).unwrap().expect("timestamps")[0]).fold(f64::MAX, f64::min)
        })
        .sum()
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let what = args.first().map(String::as_str).unwrap_or("all");
    let gpu = Gpu::new(&AdapterRequest::from_flag_or_env(None)).unwrap();
    println!("adapter: {}", gpu.info.name);
    let mut opt = mm::MmOptions::default();
    let num = |i: usize| args.get(i).and_then(|s| s.parse::<u32>().ok());
    if let Some(v) = num(1) {
        opt.tuning.wg = v;
    }
    if let Some(v) = num(2) {
        opt.tuning.target_invocations = v;
    }
    if let Some(v) = num(3) {
        opt.tuning.min_k_chunk = v;
    }
    let reps = 7; // minimum of 7 (the machine is shared)
    if what == "matmul" || what == "all" {
        println!("tuning {:?}", opt.tuning);
        for &(m, k, n) in &[
            (16usize, 16384usize, 600usize),
            (16, 8192, 128),
            (16, 600, 4096),
            (16, 600, 32768),
            (32, 2048, 2048),
            (32, 600, 2048),
            (32, 2048, 51),
            (1024, 1024, 1024),
        ] {
            let x = rnd(&gpu, "x", &[m, k], 1);
            let w = rnd(&gpu, "w", &[n, k], 2);
            let b = rnd(&gpu, "b", &[n], 3);
            let y = gpu.tensor("y", &[m, n]).unwrap();
            let dy = rnd(&gpu, "dy", &[m, n], 4);
            let dx = gpu.tensor("dx", &[m, k]).unwrap();
            let dw = gpu.tensor("dw", &[n, k]).unwrap();
            let db = gpu.tensor("db", &[n]).unwrap();
            let flops = 2.0 * (m * k * n) as f64;
            let f = time(&gpu, &mm::linear_forward_with(&gpu, &x, &w, Some(&b), &y, &opt).unwrap(), reps);
            let bi = time(&gpu, &mm::linear_backward_input_with(&gpu, &dy, &w, &dx, &opt).unwrap(), reps);
            let bw = time(&gpu, &mm::linear_backward_weight_with(&gpu, &x, &dy, &dw, Some(&db), &opt).unwrap(), reps);
            println!(
                "linear M={m:5} K={k:6} N={n:6}: forward {:6.2} ms {:5.1} GFLOP/s | bwd_input {:6.2} ms {:5.1} GFLOP/s | bwd_weight {:6.2} ms {:5.1} GFLOP/s",
                f / 1e6, flops / f, bi / 1e6, flops / bi, bw / 1e6, flops / bw
            );
        }
        let n = 1024;
        let a = rnd(&gpu, "a", &[n, n], 5);
        let b = rnd(&gpu, "b", &[n, n], 6);
        let c = gpu.tensor("c", &[n, n]).unwrap();
        let t = time(&gpu, &mm::matmul_with(&gpu, &a, &b, &c, &opt).unwrap(), reps);
        println!("matmul 1024^3: {:.2} ms {:.1} GFLOP/s", t / 1e6, 2.0 * (n * n * n) as f64 / t);
    }
    if what == "norm" || what == "all" {
        let (n, c, h, w) = (16, 32, 128, 128);
        let x = rnd(&gpu, "x", &[n, c, h, w], 7);
        let dy = rnd(&gpu, "dy", &[n, c, h, w], 8);
        let y = gpu.tensor("y", &[n, c, h, w]).unwrap();
        let dx = gpu.tensor("dx", &[n, c, h, w]).unwrap();
        let ch = |name: &str, v: f32| gpu.tensor_from(name, &[c], &vec![v; c]).unwrap();
        let (g, bt, rm, rv, mean, rstd, dg, dbt) = (
            ch("g", 1.0),
            ch("b", 0.0),
            ch("rm", 0.0),
            ch("rv", 1.0),
            ch("mean", 0.0),
            ch("rstd", 1.0),
            ch("dg", 0.0),
            ch("db", 0.0),
        );
        let cfg = norm::BnCfg::default();
        let bytes = (n * c * h * w * 4) as f64;
        let f = time(
            &gpu,
            &norm::batch_norm_forward_train(&gpu, &x, &g, &bt, &rm, &rv, &mean, &rstd, &y, &cfg).unwrap(),
            reps,
        );
        let b = time(&gpu, &norm::batch_norm_backward(&gpu, &x, &dy, &mean, &rstd, &g, &dx, &dg, &dbt).unwrap(), reps);
        let mut pe = Plan::new();
        pe.push(norm::batch_norm_forward_eval(&gpu, &x, &g, &bt, &rm, &rv, &y, &cfg).unwrap());
        let e = time(&gpu, &pe, reps);
        // Bytes moved: forward train reads x twice, writes y (3 passes);
        // backward reads x, dy twice, writes dx (5 passes); eval 2 passes.
        println!(
            "batchnorm [16,32,128,128]: train fwd {:.2} ms ({:.1} GB/s, 3 passes) | bwd {:.2} ms ({:.1} GB/s, 5 passes) | eval fwd {:.2} ms ({:.1} GB/s)",
            f / 1e6, 3.0 * bytes / f, b / 1e6, 5.0 * bytes / b, e / 1e6, 2.0 * bytes / e
        );
    }
    if what == "adam" || what == "all" {
        let n = 10_000_000;
        let p = rnd(&gpu, "p", &[n], 9);
        let g = rnd(&gpu, "g", &[n], 10);
        let m = gpu.tensor("m", &[n]).unwrap();
        let v = gpu.tensor("v", &[n]).unwrap();
        let mut plan = Plan::new();
        plan.push(adam::adam_step(&gpu, &p, &g, &m, &v, &adam::AdamCfg::default()).unwrap());
        let t = time(&gpu, &plan, reps);
        // 4 reads + 3 writes of 4 bytes.
        println!("adam 10M params: {:.2} ms ({:.1} GB/s, 28 B/param)", t / 1e6, 28.0 * n as f64 / t);
    }
    if what == "loss" || what == "all" {
        let n = 16 * 3 * 128 * 128;
        let p = rnd(&gpu, "p", &[n], 11);
        let t = rnd(&gpu, "t", &[n], 12);
        let d = gpu.tensor("d", &[n]).unwrap();
        let l = gpu.tensor("l", &[1]).unwrap();
        let tt = time(&gpu, &loss::l2_loss(&gpu, &p, &t, &l, &d, 1.0).unwrap(), reps);
        println!("l2 loss [16,3,128,128]: {:.2} ms ({:.1} GB/s, 12 B/elem)", tt / 1e6, 12.0 * n as f64 / tt);
    }
}
