//! `geoaware bench kernels`: times every kernel, forward and backward, at the
//! shapes of the paper's UNet (128 x 128, widths 32/64/128/256, batch 16) and
//! of the 64 x 64 demo (widths 16/32/64/128), with GPU timestamps where the
//! adapter has them (else wall clock). Optionally runs `tools/bench_torch.py`
//! on the same cases and prints PyTorch-CPU's figure beside each row.

use std::io::Write as _;
use std::process::{Command, Stdio};
use std::time::Instant;

use crate::gpu::{Gpu, GpuError, Plan, Result, Tensor};
use crate::ops::{adam, conv, depthwise, elementwise as ew, loss, matmul, norm, pool, rotate, upsample, warp};
use crate::rng::Rng;

/// What a case's throughput is measured in.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Work {
    /// Floating-point operations (2 per multiply-add).
    Flops(f64),
    /// Bytes read plus written.
    Bytes(f64),
}

/// One benchmark row: an op at one shape.
#[derive(Clone, Debug)]
pub struct Case {
    /// Unique row name, e.g. `conv3x3 fwd   b16 32->32 128x128 [paper]`.
    pub key: String,
    /// Op id shared with `tools/bench_torch.py`.
    pub op: &'static str,
    /// Op-specific integer dimensions (see [`cases`]).
    pub dims: Vec<usize>,
    pub work: Work,
}

/// A measured row.
#[derive(Clone, Debug)]
pub struct Row {
    pub case: Case,
    pub ms: f64,
    pub torch_ms: Option<f64>,
    /// With `--compare`: the same case on the plain kernels (same run).
    pub plain_ms: Option<f64>,
}

impl Row {
    /// GFLOP/s or GB/s, and the unit.
    pub fn rate(&self, ms: f64) -> (f64, &'static str) {
        match self.case.work {
            Work::Flops(f) => (f / (ms * 1e-3) / 1e9, "GFLOP/s"),
            Work::Bytes(b) => (b / (ms * 1e-3) / 1e9, "GB/s"),
        }
    }
}

fn conv_cases(v: &mut Vec<Case>, tag: &str, b: usize, c: usize, s: usize) {
    let flops = 2.0 * (b * c * c * 9 * s * s) as f64;
    for (op, name) in [("conv2d_fwd", "fwd"), ("conv2d_bwd_input", "bwd_in"), ("conv2d_bwd_weight", "bwd_w")] {
        v.push(Case {
            key: format!("conv3x3 {name:<6} b{b} {c}->{c} {s}x{s} [{tag}]"),
            op,
            dims: vec![b, c, c, s, s, 3, 1, 1],
            work: Work::Flops(flops),
        });
    }
}

/// The benchmark cases for `set` (`paper`, `demo` or `all`).
pub fn cases(set: &str) -> std::result::Result<Vec<Case>, String> {
    // (tag, crop side, widths, batch): configs/paper_unet.toml and configs/demo.toml.
    let paper = ("paper", 128, [32, 64, 128, 256], 16);
    let demo = ("demo", 64, [8, 16, 32, 64], 8);
    let sets: Vec<(&str, usize, [usize; 4], usize)> = match set {
        "paper" => vec![paper],
        "demo" => vec![demo],
        "all" => vec![paper, demo],
        other => return Err(format!("unknown shape set '{other}': use paper, demo or all")),
    };
    let mut v = Vec::new();
    for (tag, s, w, b) in sets {
        for (i, &c) in w.iter().enumerate() {
            conv_cases(&mut v, tag, b, c, s >> i);
        }
        product_cases(&mut v, tag, s, w, b);
        depthwise_cases(&mut v, tag, s, b);
        memory_cases(&mut v, tag, s, w, b);
    }
    let np = 10_000_000;
    v.push(Case {
        key: "adam 10M params".into(),
        op: "adam",
        dims: vec![np],
        work: Work::Bytes(4.0 * np as f64 * 7.0),
    });
    Ok(v)
}

/// The encoder's first conv, the transposed up-convolution and the products
/// (heads, decoder input, pose MLP) of a network of side `s`, widths `w`, batch `b`.
fn product_cases(v: &mut Vec<Case>, tag: &str, s: usize, w: [usize; 4], b: usize) {
    // First conv of the encoder (3 input channels).
    let f = 2.0 * (b * 3 * w[0] * 9 * s * s) as f64;
    v.push(Case {
        key: format!("conv3x3 fwd    b{b} 3->{} {s}x{s} [{tag}]", w[0]),
        op: "conv2d_fwd",
        dims: vec![b, 3, w[0], s, s, 3, 1, 1],
        work: Work::Flops(f),
    });
    // Transposed 2x2 stride-2 up-convolution from the bottleneck.
    let (ci, co, h) = (w[3], w[2], s / 8);
    let f = 2.0 * (b * ci * co * 4 * h * h) as f64;
    for (op, name) in [("convT_fwd", "fwd"), ("convT_bwd_input", "bwd_in"), ("convT_bwd_weight", "bwd_w")] {
        v.push(Case {
            key: format!("convT2x2 {name:<6} b{b} {ci}->{co} {h}x{h} [{tag}]"),
            op,
            dims: vec![b, ci, co, h, h, 2, 2],
            work: Work::Flops(f),
        });
    }
    // Heads and decoder input: K = w3 * (s/8)^2 features.
    let feat = w[3] * (s / 8) * (s / 8);
    let appearance = 128;
    let dec_out = (w[3] - appearance.min(w[3] / 2)) * (s / 8) * (s / 8);
    for (m, k, n, what) in
        [(b, feat, appearance, "appearance head"), (b, 600, dec_out, "decoder in"), (32, 2048, 2048, "pose MLP")]
    {
        let f = 2.0 * (m * k * n) as f64;
        for (op, name) in [("linear_fwd", "fwd"), ("linear_bwd_input", "bwd_in"), ("linear_bwd_weight", "bwd_w")] {
            v.push(Case {
                key: format!("linear {name:<6} {m}x{k}->{n} ({what}) [{tag}]"),
                op,
                dims: vec![m, k, n],
                work: Work::Flops(f),
            });
        }
    }
}

/// The perceptual MobileNetV2's depthwise layers at crop side `s`.
fn depthwise_cases(v: &mut Vec<Case>, tag: &str, s: usize, b: usize) {
    // The perceptual MobileNetV2's depthwise 3x3 layers at this crop size:
    // features.2 (96 channels at s/2, stride 2) and features.3 (144 at s/4,
    // stride 1); channels-last as the network runs them, and the NCHW op's
    // weight gradient. Work: bytes of x, y and w read or written once.
    for (c, h, stride) in [(96, s / 2, 2), (144, s / 4, 1)] {
        let oh = h / stride;
        let bytes = Work::Bytes(4.0 * (b * c * (h * h + oh * oh) + 9 * c) as f64);
        for (op, name) in
            [("dw_nhwc_fwd", "nhwc fwd"), ("dw_nhwc_bwd_input", "nhwc bwd_in"), ("dw_bwd_weight", "bwd_w")]
        {
            v.push(Case {
                key: format!("dw3x3 {name:<11} b{b} {c} {h}x{h} s{stride} [{tag}]"),
                op,
                dims: vec![b, c, h, h, stride],
                work: bytes,
            });
        }
    }
}

/// The memory-bound ops (pooling, upsampling, batch norm, ReLU, loss,
/// dropout, concatenation, rotation, warp); work in bytes moved.
fn memory_cases(v: &mut Vec<Case>, tag: &str, s: usize, w: [usize; 4], b: usize) {
    let (c0, n0) = (w[0], b * w[0] * s * s);
    let mb = |elems: usize, passes: f64| Work::Bytes(4.0 * elems as f64 * passes);
    v.push(Case {
        key: format!("maxpool2x2 fwd b{b} {c0}x{s}x{s} [{tag}]"),
        op: "maxpool_fwd",
        dims: vec![b, c0, s, s],
        work: mb(n0, 1.5),
    });
    v.push(Case {
        key: format!("maxpool2x2 bwd b{b} {c0}x{s}x{s} [{tag}]"),
        op: "maxpool_bwd",
        dims: vec![b, c0, s, s],
        work: mb(n0, 1.5),
    });
    let (cu, hu) = (w[3], s / 8);
    let nu = b * cu * hu * hu;
    v.push(Case {
        key: format!("bilinear x2 fwd b{b} {cu}x{hu}x{hu} [{tag}]"),
        op: "upsample_fwd",
        dims: vec![b, cu, hu, hu],
        work: mb(nu, 5.0),
    });
    v.push(Case {
        key: format!("bilinear x2 bwd b{b} {cu}x{hu}x{hu} [{tag}]"),
        op: "upsample_bwd",
        dims: vec![b, cu, hu, hu],
        work: mb(nu, 5.0),
    });
    v.push(Case {
        key: format!("batchnorm train fwd b{b} {c0}x{s}x{s} [{tag}]"),
        op: "bn_fwd",
        dims: vec![b, c0, s, s],
        work: mb(n0, 3.0),
    });
    v.push(Case {
        key: format!("batchnorm train bwd b{b} {c0}x{s}x{s} [{tag}]"),
        op: "bn_bwd",
        dims: vec![b, c0, s, s],
        work: mb(n0, 5.0),
    });
    v.push(Case {
        key: format!("relu fwd b{b} {c0}x{s}x{s} [{tag}]"),
        op: "relu_fwd",
        dims: vec![n0],
        work: mb(n0, 2.0),
    });
    v.push(Case {
        key: format!("relu bwd b{b} {c0}x{s}x{s} [{tag}]"),
        op: "relu_bwd",
        dims: vec![n0],
        work: mb(n0, 3.0),
    });
    let ni = b * 3 * s * s;
    v.push(Case {
        key: format!("l1 loss+grad b{b} 3x{s}x{s} [{tag}]"),
        op: "l1_loss",
        dims: vec![ni],
        work: mb(ni, 3.0),
    });
    v.push(Case {
        key: format!("dropout fwd b{b} 600 [{tag}]"),
        op: "dropout_fwd",
        dims: vec![b * 600],
        work: mb(b * 600, 2.0),
    });
    v.push(Case {
        key: format!("concat ch b{b} 2x{}x{hu}x{hu} [{tag}]", cu / 2),
        op: "concat",
        dims: vec![b, cu / 2, cu / 2, hu, hu],
        work: mb(nu, 2.0),
    });
    v.push(Case {
        key: format!("rotate points b{b} 200x3 [{tag}]"),
        op: "rotate_fwd",
        dims: vec![b, 200],
        work: mb(b * 600, 2.0),
    });
    v.push(Case {
        key: format!("warp b{b} 3x256x256->{s}x{s} [{tag}]"),
        op: "warp",
        dims: vec![b, 3, 256, 256, s, s],
        work: mb(b * 3 * s * s, 5.0),
    });
}

fn rand_tensor(gpu: &Gpu, rng: &mut Rng, name: &str, shape: &[usize]) -> Result<Tensor> {
    let n: usize = shape.iter().product();
    gpu.tensor_from(name, shape, &rng.vec_f32(n, -1.0, 1.0))
}

/// Plans the kernels of one case on fresh random tensors.
pub fn plan_case(gpu: &Gpu, c: &Case) -> Result<Plan> {
    match c.op {
        "conv2d_fwd" | "conv2d_bwd_input" | "conv2d_bwd_weight" | "convT_fwd" | "convT_bwd_input"
        | "convT_bwd_weight" | "linear_fwd" | "linear_bwd_input" | "linear_bwd_weight" | "dw_nhwc_fwd"
        | "dw_nhwc_bwd_input" | "dw_bwd_weight" => plan_product_case(gpu, c),
        _ => plan_memory_case(gpu, c),
    }
}

/// [`plan_case`] for the convolutions, transposed convolutions, products
/// and depthwise convolutions.
fn plan_product_case(gpu: &Gpu, c: &Case) -> Result<Plan> {
    let mut r = Rng::new(1);
    let d = &c.dims;
    let mut plan = Plan::new();
    match c.op {
        "conv2d_fwd" | "conv2d_bwd_input" | "conv2d_bwd_weight" => {
            let (n, ci, co, h, w, k) = (d[0], d[1], d[2], d[3], d[4], d[5]);
            let cfg = conv::Conv2dCfg { stride: d[6], pad: d[7] };
            let (oh, ow) = (conv::conv2d_out_size(h, k, cfg), conv::conv2d_out_size(w, k, cfg));
            let x = rand_tensor(gpu, &mut r, "x", &[n, ci, h, w])?;
            let wt = rand_tensor(gpu, &mut r, "w", &[co, ci, k, k])?;
            let b = rand_tensor(gpu, &mut r, "b", &[co])?;
            let y = rand_tensor(gpu, &mut r, "y", &[n, co, oh, ow])?;
            match c.op {
                "conv2d_fwd" => plan.add(conv::conv2d_forward(gpu, &x, &wt, Some(&b), &y, cfg)?),
                "conv2d_bwd_input" => plan.add(conv::conv2d_backward_input(gpu, &y, &wt, &x, cfg)?),
                _ => plan.add(conv::conv2d_backward_weight(gpu, &x, &y, &wt, Some(&b), cfg)?),
            };
        }
        "convT_fwd" | "convT_bwd_input" | "convT_bwd_weight" => {
            let (n, ci, co, h, w, k) = (d[0], d[1], d[2], d[3], d[4], d[5]);
            let cfg = conv::ConvTranspose2dCfg { stride: d[6], pad: 0, output_pad: 0 };
            let (oh, ow) = (conv::conv_transpose2d_out_size(h, k, cfg), conv::conv_transpose2d_out_size(w, k, cfg));
            let x = rand_tensor(gpu, &mut r, "x", &[n, ci, h, w])?;
            let wt = rand_tensor(gpu, &mut r, "w", &[ci, co, k, k])?;
            let b = rand_tensor(gpu, &mut r, "b", &[co])?;
            let y = rand_tensor(gpu, &mut r, "y", &[n, co, oh, ow])?;
            match c.op {
                "convT_fwd" => plan.add(conv::conv_transpose2d_forward(gpu, &x, &wt, Some(&b), &y, cfg)?),
                "convT_bwd_input" => plan.add(conv::conv_transpose2d_backward_input(gpu, &y, &wt, &x, cfg)?),
                _ => plan.add(conv::conv_transpose2d_backward_weight(gpu, &x, &y, &wt, Some(&b), cfg)?),
            };
        }
        "linear_fwd" | "linear_bwd_input" | "linear_bwd_weight" => {
            let (m, k, n) = (d[0], d[1], d[2]);
            let x = rand_tensor(gpu, &mut r, "x", &[m, k])?;
            let w = rand_tensor(gpu, &mut r, "w", &[n, k])?;
            let b = rand_tensor(gpu, &mut r, "b", &[n])?;
            let y = rand_tensor(gpu, &mut r, "y", &[m, n])?;
            match c.op {
                "linear_fwd" => plan.add(matmul::linear_forward(gpu, &x, &w, Some(&b), &y)?),
                "linear_bwd_input" => plan.add(matmul::linear_backward_input(gpu, &y, &w, &x)?),
                _ => plan.add(matmul::linear_backward_weight(gpu, &x, &y, &w, Some(&b))?),
            };
        }
        "dw_nhwc_fwd" | "dw_nhwc_bwd_input" | "dw_bwd_weight" => {
            let (n, ch, h, w, stride) = (d[0], d[1], d[2], d[3], d[4]);
            let cfg = conv::Conv2dCfg { stride, pad: 1 };
            let (oh, ow) = (conv::conv2d_out_size(h, 3, cfg), conv::conv2d_out_size(w, 3, cfg));
            let b = rand_tensor(gpu, &mut r, "b", &[ch])?;
            if c.op == "dw_bwd_weight" {
                let x = rand_tensor(gpu, &mut r, "x", &[n, ch, h, w])?;
                let dy = rand_tensor(gpu, &mut r, "dy", &[n, ch, oh, ow])?;
                let dw = rand_tensor(gpu, &mut r, "dw", &[ch, 1, 3, 3])?;
                plan.push(depthwise::depthwise_backward_weight(gpu, &x, &dy, &dw, Some(&b), cfg)?);
            } else {
                let x = rand_tensor(gpu, &mut r, "x", &[n, h, w, ch])?;
                let wt = rand_tensor(gpu, &mut r, "w", &[3, 3, ch])?;
                let y = rand_tensor(gpu, &mut r, "y", &[n, oh, ow, ch])?;
                if c.op == "dw_nhwc_fwd" {
                    plan.push(depthwise::depthwise_nhwc_forward(gpu, &x, &wt, Some(&b), &y, cfg, true)?);
                } else {
                    plan.push(depthwise::depthwise_nhwc_backward_input(gpu, &y, &wt, &x, cfg)?);
                }
            }
        }
        other => {
            return Err(GpuError::Kernel { kernel: other.into(), message: "unknown benchmark op".into() });
        }
    }
    Ok(plan)
}

/// [`plan_case`] for the memory-bound ops and Adam.
fn plan_memory_case(gpu: &Gpu, c: &Case) -> Result<Plan> {
    let mut r = Rng::new(1);
    let d = &c.dims;
    let mut plan = Plan::new();
    match c.op {
        "maxpool_fwd" | "maxpool_bwd" => {
            let (n, ch, h, w) = (d[0], d[1], d[2], d[3]);
            let cfg = pool::MaxPoolCfg { kernel: 2, stride: 2, pad: 0 };
            let x = rand_tensor(gpu, &mut r, "x", &[n, ch, h, w])?;
            let y = gpu.tensor("y", &[n, ch, h / 2, w / 2])?;
            let am = gpu.tensor("argmax", &[n, ch, h / 2, w / 2])?;
            let fwd = pool::maxpool2d_forward(gpu, &x, &y, &am, cfg)?;
            if c.op == "maxpool_fwd" {
                plan.add(fwd);
            } else {
                gpu.run(&fwd.into())?;
                plan.add(pool::maxpool2d_backward(gpu, &y, &am, &x, cfg)?);
            }
        }
        "upsample_fwd" | "upsample_bwd" => {
            let (n, ch, h, w) = (d[0], d[1], d[2], d[3]);
            let x = rand_tensor(gpu, &mut r, "x", &[n, ch, h, w])?;
            let y = rand_tensor(gpu, &mut r, "y", &[n, ch, 2 * h, 2 * w])?;
            let up2 = upsample::UpsampleCfg { scale: 2, align_corners: true };
            if c.op == "upsample_fwd" {
                plan.add(upsample::upsample_bilinear_forward(gpu, &x, &y, up2)?);
            } else {
                plan.add(upsample::upsample_bilinear_backward(gpu, &y, &x, up2)?);
            }
        }
        "bn_fwd" | "bn_bwd" => {
            let (n, ch, h, w) = (d[0], d[1], d[2], d[3]);
            let x = rand_tensor(gpu, &mut r, "x", &[n, ch, h, w])?;
            let y = gpu.tensor("y", &[n, ch, h, w])?;
            let g = rand_tensor(gpu, &mut r, "gamma", &[ch])?;
            let be = rand_tensor(gpu, &mut r, "beta", &[ch])?;
            let rm = gpu.tensor("running_mean", &[ch])?;
            let rv = gpu.tensor_from("running_var", &[ch], &vec![1.0; ch])?;
            let mean = gpu.tensor("mean", &[ch])?;
            let rstd = gpu.tensor("rstd", &[ch])?;
            let cfg = norm::BnCfg::default();
            let fwd = norm::batch_norm_forward_train(gpu, &x, &g, &be, &rm, &rv, &mean, &rstd, &y, &cfg)?;
            if c.op == "bn_fwd" {
                plan.add(fwd);
            } else {
                gpu.run(&fwd)?;
                let dx = gpu.tensor("dx", &[n, ch, h, w])?;
                let (dg, db) = (gpu.tensor("dg", &[ch])?, gpu.tensor("db", &[ch])?);
                plan.add(norm::batch_norm_backward(gpu, &x, &y, &mean, &rstd, &g, &be, &dx, &dg, &db, &cfg)?);
            }
        }
        "relu_fwd" | "relu_bwd" => {
            let x = rand_tensor(gpu, &mut r, "x", &[d[0]])?;
            let y = rand_tensor(gpu, &mut r, "y", &[d[0]])?;
            if c.op == "relu_fwd" {
                plan.add(ew::relu_forward(gpu, &x, &y)?);
            } else {
                let dx = gpu.tensor("dx", &[d[0]])?;
                plan.add(ew::relu_backward(gpu, &y, &x, &dx)?);
            }
        }
        "l1_loss" => {
            let p = rand_tensor(gpu, &mut r, "pred", &[d[0]])?;
            let t = rand_tensor(gpu, &mut r, "target", &[d[0]])?;
            let (l, dp) = (gpu.tensor("loss", &[1])?, gpu.tensor("d_pred", &[d[0]])?);
            plan.add(loss::l1_loss(gpu, &p, &t, &l, &dp, 1.0)?);
        }
        "dropout_fwd" => {
            let x = rand_tensor(gpu, &mut r, "x", &[d[0]])?;
            let y = gpu.tensor("y", &[d[0]])?;
            plan.add(ew::dropout_forward(gpu, &x, &y, ew::DropoutCfg { p: 0.3 }, 1)?);
        }
        "concat" => {
            let (n, c1, c2, h, w) = (d[0], d[1], d[2], d[3], d[4]);
            let a = rand_tensor(gpu, &mut r, "a", &[n, c1, h, w])?;
            let b = rand_tensor(gpu, &mut r, "b", &[n, c2, h, w])?;
            let y = gpu.tensor("y", &[n, c1 + c2, h, w])?;
            plan.add(ew::concat_channels(gpu, &a, &b, &y)?);
        }
        "rotate_fwd" => {
            let (b, np) = (d[0], d[1]);
            let p = rand_tensor(gpu, &mut r, "points", &[b, np, 3])?;
            let rot = rand_tensor(gpu, &mut r, "R", &[b, 3, 3])?;
            let y = gpu.tensor("rotated", &[b, np, 3])?;
            plan.add(rotate::rotate_points_forward(gpu, &p, &rot, &y)?);
        }
        "warp" => {
            let (b, ch, h, w, oh, ow) = (d[0], d[1], d[2], d[3], d[4], d[5]);
            let src = rand_tensor(gpu, &mut r, "src", &[b, ch, h, w])?;
            let hm: Vec<f32> = (0..b).flat_map(|_| [1.7, 0.1, 20.0, -0.1, 1.7, 30.0, 0.0, 0.0, 1.0]).collect();
            let hm = gpu.tensor_from("H", &[b, 3, 3], &hm)?;
            let dst = gpu.tensor("dst", &[b, ch, oh, ow])?;
            plan.add(warp::warp_homography(gpu, &src, &hm, &dst, 0.0)?);
        }
        "adam" => {
            let n = d[0];
            let p = rand_tensor(gpu, &mut r, "p", &[n])?;
            let g = rand_tensor(gpu, &mut r, "g", &[n])?;
            let (m, v) = (gpu.tensor("m", &[n])?, gpu.tensor("v", &[n])?);
            let cfg = adam::AdamCfg::default();
            let k = adam::adam_step(gpu, &p, &g, &m, &v, &cfg)?;
            plan.add(k);
        }
        other => {
            return Err(GpuError::Kernel { kernel: other.into(), message: "unknown benchmark op".into() });
        }
    }
    Ok(plan)
}

/// Median milliseconds of one run of `plan` (GPU timestamps summed over its
/// kernels, else wall clock around submit + wait).
pub fn time_plan_ms(gpu: &Gpu, plan: &Plan, reps: usize) -> Result<f64> {
    gpu.run(plan)?; // warm-up: the driver compiles shaders at the first dispatch
    if let Some(ns) = gpu.time_plan(plan, reps)? {
        return Ok(ns.iter().sum::<f64>() / 1e6);
    }
    let mut v = Vec::with_capacity(reps);
    for _ in 0..reps {
        let t = Instant::now();
        gpu.run(plan)?;
        v.push(t.elapsed().as_secs_f64() * 1e3);
    }
    v.sort_by(|a, b| a.total_cmp(b));
    Ok(v[v.len() / 2])
}

/// Runs `python tools/bench_torch.py` on the cases; returns key -> ms.
pub fn torch_times(python: &str, cases: &[Case], reps: usize) -> std::result::Result<Vec<(String, f64)>, String> {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tools/bench_torch.py");
    let mut child = Command::new(python)
        .arg(script)
        .arg("--reps")
        .arg(reps.to_string())
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .map_err(|e| format!("could not start '{python} {script}': {e}"))?;
    let mut input = String::new();
    for c in cases {
        let dims: Vec<String> = c.dims.iter().map(|d| d.to_string()).collect();
        input.push_str(&format!("{}\t{}\t{}\n", c.key, c.op, dims.join(",")));
    }
    child.stdin.take().expect("piped").write_all(input.as_bytes()).map_err(|e| e.to_string())?;
    let out = child.wait_with_output().map_err(|e| e.to_string())?;
    if !out.status.success() {
        return Err(format!("{script} failed (is PyTorch installed for '{python}'?)"));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    Ok(text
        .lines()
        .filter_map(|l| {
            let (k, ms) = l.rsplit_once('\t')?;
            Some((k.to_string(), ms.trim().parse().ok()?))
        })
        .collect())
}

/// Formats the table.
pub fn table(rows: &[Row]) -> String {
    let mut s = String::new();
    let torch = rows.iter().any(|r| r.torch_ms.is_some());
    let plain = rows.iter().any(|r| r.plain_ms.is_some());
    s.push_str(&format!("{:<58} {:>9} {:>10} {:<8}", "kernel", "ms", "rate", "unit"));
    if plain {
        s.push_str(&format!(" {:>9} {:>10} {:>7}", "plain ms", "plain rate", "speedup"));
    }
    if torch {
        s.push_str(&format!(" {:>9} {:>10} {:>7}", "torch ms", "torch rate", "ratio"));
    }
    s.push('\n');
    for r in rows {
        let (rate, unit) = r.rate(r.ms);
        s.push_str(&format!("{:<58} {:>9.3} {:>10.2} {:<8}", r.case.key, r.ms, rate, unit));
        if plain {
            match r.plain_ms {
                Some(p) => s.push_str(&format!(" {:>9.3} {:>10.2} {:>7.2}", p, r.rate(p).0, p / r.ms)),
                None => s.push_str(&format!(" {:>9} {:>10} {:>7}", "-", "-", "-")),
            }
        }
        if let Some(t) = r.torch_ms {
            s.push_str(&format!(" {:>9.3} {:>10.2} {:>7.2}", t, r.rate(t).0, r.ms / t));
        }
        s.push('\n');
    }
    s
}
