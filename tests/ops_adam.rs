//! Adam: GPU vs the CPU reference over several steps (with weight decay),
//! golden PyTorch values, shape errors.

mod common;
use common::*;
use geoaware::gpu::Gpu;
use geoaware::ops::adam::{self, cpu, AdamCfg};

/// Runs `steps` GPU steps with gradients `grads[t]` and checks every step
/// against the CPU reference (and `golden[t]` when given).
fn run_steps(gpu: &Gpu, p0: &[f64], grads: &[Vec<f64>], cfg: &AdamCfg, golden: Option<&[&[f64]]>) {
    let n = p0.len();
    let tp = gpu.tensor_from("param", &[n], &to32(p0)).unwrap();
    let tg = gpu.tensor("grad", &[n]).unwrap();
    let tm = gpu.tensor("m", &[n]).unwrap();
    let tv = gpu.tensor("v", &[n]).unwrap();
    let k = adam::adam_step(gpu, &tp, &tg, &tm, &tv, cfg).unwrap();
    let (mut p, mut m, mut v) = (p0.to_vec(), vec![0.0; n], vec![0.0; n]);
    for (t, g) in grads.iter().enumerate() {
        let step = t as u32 + 1;
        gpu.write(&tg, &to32(g)).unwrap();
        adam::adam_set_step(&k, gpu, n, cfg, step);
        gpu.run_kernel(&k).unwrap();
        cpu::adam_step(&mut p, g, &mut m, &mut v, cfg, step);
        let got = gpu.read(&tp).unwrap();
        assert_close(&format!("param step {step}"), &got, &p, 1e-6, 1e-5);
        assert_close(&format!("m step {step}"), &gpu.read(&tm).unwrap(), &m, 1e-7, 1e-5);
        assert_close(&format!("v step {step}"), &gpu.read(&tv).unwrap(), &v, 1e-9, 1e-5);
        if let Some(gold) = golden {
            assert_close(&format!("golden param step {step}"), &got, gold[t], 1e-6, 1e-6);
        }
    }
}

#[test]
fn adam_matches_cpu() {
    let Some(gpu) = gpu() else { return };
    // 1001: the scalar kernel, not a multiple of the workgroup size; 1004:
    // the vec4 kernel (251 vec4, not a multiple of the workgroup size either).
    for n in [1001, 1004] {
        let p0 = rand_vec(71, n);
        let grads: Vec<Vec<f64>> = (0..4).map(|t| rand_vec(72 + t, n)).collect();
        run_steps(gpu, &p0, &grads, &AdamCfg::default(), None);
        let cfg = AdamCfg { lr: 0.05, beta1: 0.8, beta2: 0.95, eps: 1e-6, weight_decay: 0.01 };
        run_steps(gpu, &p0, &grads, &cfg, None);
    }
}

// Golden values from tools/golden_dense.py (PyTorch 2.15, CPU):
//   p = torch.nn.Parameter(torch.tensor([0.5, -1.0, 2.0, 0.0, 3.0]))
//   g = torch.tensor([0.1, -0.2, 0.3, 0.0, -1.0])
//   opt = torch.optim.Adam([p], lr=0.01, betas=(0.9, 0.999), eps=1e-8, weight_decay=0.0)
//   for step in range(3): p.grad = g.clone(); opt.step(); print(p)   -> ADAM_P1..3
//   (same with betas=(0.8, 0.99), eps=1e-6, weight_decay=0.1)         -> ADAM_WD_P1..3
const P0: [f64; 5] = [0.5, -1.0, 2.0, 0.0, 3.0];
const G: [f64; 5] = [0.1, -0.2, 0.3, 0.0, -1.0];
const ADAM_P1: [f64; 5] = [4.900000095e-01, -9.900000095e-01, 1.990000010e+00, 0.000000000e+00, 3.009999990e+00];
const ADAM_P2: [f64; 5] = [4.800000191e-01, -9.800000191e-01, 1.980000019e+00, 0.000000000e+00, 3.019999981e+00];
const ADAM_P3: [f64; 5] = [4.700000286e-01, -9.700000286e-01, 1.970000029e+00, 0.000000000e+00, 3.029999971e+00];
const ADAM_WD_P1: [f64; 5] = [4.900000691e-01, -9.900000095e-01, 1.990000010e+00, 0.000000000e+00, 3.009999990e+00];
const ADAM_WD_P2: [f64; 5] = [4.800037444e-01, -9.800018072e-01, 1.980001092e+00, 0.000000000e+00, 3.019999266e+00];
const ADAM_WD_P3: [f64; 5] = [4.700134099e-01, -9.700065851e-01, 1.970003963e+00, 0.000000000e+00, 3.029997349e+00];

#[test]
fn golden_pytorch_adam_three_steps() {
    let Some(gpu) = gpu() else { return };
    let grads = vec![G.to_vec(); 3];
    let cfg = AdamCfg { lr: 0.01, ..Default::default() };
    run_steps(gpu, &P0, &grads, &cfg, Some(&[&ADAM_P1, &ADAM_P2, &ADAM_P3]));
    let cfg = AdamCfg { lr: 0.01, beta1: 0.8, beta2: 0.99, eps: 1e-6, weight_decay: 0.1 };
    run_steps(gpu, &P0, &grads, &cfg, Some(&[&ADAM_WD_P1, &ADAM_WD_P2, &ADAM_WD_P3]));
    // The vec4 kernel on the first four golden elements.
    let cfg = AdamCfg { lr: 0.01, ..Default::default() };
    let g4 = vec![G[..4].to_vec(); 3];
    run_steps(gpu, &P0[..4], &g4, &cfg, Some(&[&ADAM_P1[..4], &ADAM_P2[..4], &ADAM_P3[..4]]));
}

#[test]
fn shape_mismatch_is_an_error_naming_the_tensor() {
    let Some(gpu) = gpu() else { return };
    let p = gpu.tensor("param", &[10]).unwrap();
    let g = gpu.tensor("grad_short", &[9]).unwrap();
    let e = adam::adam_step(gpu, &p, &g, &p, &p, &AdamCfg::default()).unwrap_err().to_string();
    assert!(e.contains("grad_short"), "{e}");
}

/// `TrainStep::with_lr_scales`: every parameter follows the CPU reference with
/// its own learning rate, including parameters that share a chunk with
/// differently scaled neighbours; without scales it is `TrainStep::new`.
#[test]
fn train_step_learning_rate_scales_per_parameter_prefix() {
    use geoaware::gpu::Plan;
    use geoaware::nn::{Init, ParamSet, Params, TrainStep};
    use geoaware::ops::elementwise as ew;
    let Some(gpu) = gpu() else { return };
    // Odd sizes so the entries are padded to the offset alignment inside one chunk.
    let decls = [("enc.weight", 37usize), ("app.weight", 21), ("app.bias", 3), ("dec.weight", 50), ("dec.bias", 5)];
    let scales = vec![("app".to_string(), 0.1), ("dec.bias".to_string(), 0.0)];
    let want_scale = |name: &str| match name {
        n if n.starts_with("app") => 0.1,
        "dec.bias" => 0.0,
        _ => 1.0,
    };
    let cfg = AdamCfg { lr: 0.05, ..AdamCfg::default() };
    // `scales`: None builds the step with TrainStep::new.
    let build = |scales: Option<&[(String, f64)]>| {
        let mut ps = ParamSet::new();
        for (name, n) in decls {
            ps.param(name, &[n], Init::Uniform(-1.0, 1.0));
        }
        let params = Params::allocate(gpu, ps, 3).unwrap();
        // The body writes a fixed gradient into every parameter: g_k = source_k.
        let mut body = Plan::new();
        let mut sources = Vec::new();
        for (k, (name, n)) in decls.iter().enumerate() {
            let g: Vec<f32> = (0..*n).map(|i| ((i * 7 + k * 3) % 11) as f32 / 5.0 - 1.0).collect();
            let src = gpu.tensor(&format!("src.{name}"), &[*n]).unwrap();
            gpu.write(&src, &g).unwrap();
            body.push(ew::copy(gpu, &src, &params.grads.entries[k]).unwrap());
            sources.push(g);
        }
        let loss = gpu.tensor("loss", &[1]).unwrap();
        let step = match scales {
            Some(s) => TrainStep::with_lr_scales(gpu, &params, body, loss, vec![], cfg, s).unwrap(),
            None => TrainStep::new(gpu, &params, body, loss, vec![], cfg).unwrap(),
        };
        (params, step, sources)
    };
    let (params, mut step, sources) = build(Some(&scales));
    let init: Vec<Vec<f32>> = params.values.entries.iter().map(|t| gpu.read(t).unwrap()).collect();
    for _ in 0..3 {
        step.run(gpu).unwrap();
    }
    for (k, (name, n)) in decls.iter().enumerate() {
        let mut p: Vec<f64> = init[k].iter().map(|&v| v as f64).collect();
        let (mut m, mut v) = (vec![0.0; *n], vec![0.0; *n]);
        let g: Vec<f64> = sources[k].iter().map(|&x| x as f64).collect();
        let c = AdamCfg { lr: cfg.lr * want_scale(name), ..cfg };
        for t in 1..=3 {
            cpu::adam_step(&mut p, &g, &mut m, &mut v, &c, t);
        }
        let got = gpu.read(&params.values.entries[k]).unwrap();
        for (a, b) in got.iter().zip(&p) {
            assert!((*a as f64 - b).abs() < 1e-5, "{name}: {a} vs {b}");
        }
        if want_scale(name) == 0.0 {
            assert_eq!(got, init[k], "{name} is frozen");
        }
    }
    // Without scales: the same values as TrainStep::new (one kernel per chunk).
    let (pa, mut sa, _) = build(Some(&[]));
    let (pb, mut sb, _) = build(None);
    for _ in 0..2 {
        sa.run(gpu).unwrap();
        sb.run(gpu).unwrap();
    }
    for (k, (name, _)) in decls.iter().enumerate() {
        assert_eq!(gpu.read(&pa.values.entries[k]).unwrap(), gpu.read(&pb.values.entries[k]).unwrap(), "{name}");
    }
}
