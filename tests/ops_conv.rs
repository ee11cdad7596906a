//! Convolution family: GPU vs CPU reference (general and fast paths), CPU
//! backward vs finite differences, PyTorch golden values, shape errors,
//! determinism.

mod common;
use common::*;
use geoaware::gpu::{Gpu, Plan, Step, Tensor};
use geoaware::ops::conv::{self, cpu, Conv2dCfg, ConvTranspose2dCfg};

const ATOL: f64 = 1e-4;
const RTOL: f64 = 1e-4;

fn labels(plan: &Plan) -> Vec<String> {
    plan.steps
        .iter()
        .filter_map(|s| match s {
            Step::Kernel(k) => Some(k.label.clone()),
            _ => None,
        })
        .collect()
}

fn has(labels: &[String], what: &str) -> bool {
    labels.iter().any(|l| l.contains(what))
}

/// A tensor filled with garbage, to check that backward kernels overwrite.
fn garbage(gpu: &Gpu, name: &str, shape: &[usize]) -> Tensor {
    let n: usize = shape.iter().product();
    gpu.tensor_from(name, shape, &vec![7.5f32; n]).unwrap()
}

/// Runs conv2d forward / backward-input / backward-weight on the GPU and
/// compares with the CPU reference; returns the kernel labels used.
#[allow(clippy::too_many_arguments)]
fn check_conv(
    gpu: &Gpu,
    n: usize,
    c: usize,
    h: usize,
    w: usize,
    o: usize,
    k: usize,
    cfg: Conv2dCfg,
    bias: bool,
    seed: u64,
) -> Vec<String> {
    let (oh, ow) = (conv::conv2d_out_size(h, k, cfg), conv::conv2d_out_size(w, k, cfg));
    let what = format!("conv2d n{n} c{c} {h}x{w} o{o} k{k} {cfg:?} bias {bias}");
    let xs = [n, c, h, w];
    let ws = [o, c, k, k];
    let ys = [n, o, oh, ow];
    let x = rand_vec(seed, n * c * h * w);
    let wt = rand_vec(seed + 1, o * c * k * k);
    let b = rand_vec(seed + 2, o);
    let dy = rand_vec(seed + 3, n * o * oh * ow);
    let tx = gpu.tensor_from("x", &xs, &to32(&x)).unwrap();
    let tw = gpu.tensor_from("w", &ws, &to32(&wt)).unwrap();
    let tb = gpu.tensor_from("b", &[o], &to32(&b)).unwrap();
    let ty = garbage(gpu, "y", &ys);
    let tdy = gpu.tensor_from("dy", &ys, &to32(&dy)).unwrap();
    let tdx = garbage(gpu, "dx", &xs);
    let tdw = garbage(gpu, "dw", &ws);
    let tdb = garbage(gpu, "db", &[o]);
    let mut all = Vec::new();

    let p = conv::conv2d_forward(gpu, &tx, &tw, bias.then_some(&tb), &ty, cfg).unwrap();
    all.extend(labels(&p));
    gpu.run(&p).unwrap();
    let want = cpu::conv2d_forward(&x, xs, &wt, ws, bias.then_some(&b[..]), cfg);
    assert_close(&format!("{what}: y"), &gpu.read(&ty).unwrap(), &want, ATOL, RTOL);

    let p = conv::conv2d_backward_input(gpu, &tdy, &tw, &tdx, cfg).unwrap();
    all.extend(labels(&p));
    gpu.run(&p).unwrap();
    let want = cpu::conv2d_backward_input(&dy, &wt, ws, xs, cfg);
    assert_close(&format!("{what}: dx"), &gpu.read(&tdx).unwrap(), &want, ATOL, RTOL);

    let p = conv::conv2d_backward_weight(gpu, &tx, &tdy, &tdw, bias.then_some(&tdb), cfg).unwrap();
    all.extend(labels(&p));
    gpu.run(&p).unwrap();
    let (want_w, want_b) = cpu::conv2d_backward_weight(&x, xs, &dy, ys, k, cfg);
    assert_close(&format!("{what}: dw"), &gpu.read(&tdw).unwrap(), &want_w, ATOL, RTOL);
    if bias {
        assert_close(&format!("{what}: db"), &gpu.read(&tdb).unwrap(), &want_b, ATOL, RTOL);
    }
    all
}

/// Same for conv_transpose2d; w is [Cin, Cout, K, K].
#[allow(clippy::too_many_arguments)]
fn check_convt(
    gpu: &Gpu,
    n: usize,
    cin: usize,
    h: usize,
    w: usize,
    cout: usize,
    k: usize,
    cfg: ConvTranspose2dCfg,
    bias: bool,
    seed: u64,
) -> Vec<String> {
    let (oh, ow) = (conv::conv_transpose2d_out_size(h, k, cfg), conv::conv_transpose2d_out_size(w, k, cfg));
    let what = format!("conv_transpose2d n{n} cin{cin} {h}x{w} cout{cout} k{k} {cfg:?} bias {bias}");
    let xs = [n, cin, h, w];
    let ws = [cin, cout, k, k];
    let ys = [n, cout, oh, ow];
    let x = rand_vec(seed, n * cin * h * w);
    let wt = rand_vec(seed + 1, cin * cout * k * k);
    let b = rand_vec(seed + 2, cout);
    let dy = rand_vec(seed + 3, n * cout * oh * ow);
    let tx = gpu.tensor_from("x", &xs, &to32(&x)).unwrap();
    let tw = gpu.tensor_from("w", &ws, &to32(&wt)).unwrap();
    let tb = gpu.tensor_from("b", &[cout], &to32(&b)).unwrap();
    let ty = garbage(gpu, "y", &ys);
    let tdy = gpu.tensor_from("dy", &ys, &to32(&dy)).unwrap();
    let tdx = garbage(gpu, "dx", &xs);
    let tdw = garbage(gpu, "dw", &ws);
    let tdb = garbage(gpu, "db", &[cout]);
    let mut all = Vec::new();

    let p = conv::conv_transpose2d_forward(gpu, &tx, &tw, bias.then_some(&tb), &ty, cfg).unwrap();
    all.extend(labels(&p));
    gpu.run(&p).unwrap();
    let want = cpu::conv_transpose2d_forward(&x, xs, &wt, ws, bias.then_some(&b[..]), cfg);
    assert_close(&format!("{what}: y"), &gpu.read(&ty).unwrap(), &want, ATOL, RTOL);

    let p = conv::conv_transpose2d_backward_input(gpu, &tdy, &tw, &tdx, cfg).unwrap();
    all.extend(labels(&p));
    gpu.run(&p).unwrap();
    let want = cpu::conv_transpose2d_backward_input(&dy, &wt, ws, xs, cfg);
    assert_close(&format!("{what}: dx"), &gpu.read(&tdx).unwrap(), &want, ATOL, RTOL);

    let p = conv::conv_transpose2d_backward_weight(gpu, &tx, &tdy, &tdw, bias.then_some(&tdb), cfg).unwrap();
    all.extend(labels(&p));
    gpu.run(&p).unwrap();
    let (want_w, want_b) = cpu::conv_transpose2d_backward_weight(&x, xs, &dy, ys, k, cfg);
    assert_close(&format!("{what}: dw"), &gpu.read(&tdw).unwrap(), &want_w, ATOL, RTOL);
    if bias {
        assert_close(&format!("{what}: db"), &gpu.read(&tdb).unwrap(), &want_b, ATOL, RTOL);
    }
    all
}

#[test]
fn out_sizes() {
    let c = |stride, pad| Conv2dCfg { stride, pad };
    assert_eq!(conv::conv2d_out_size(9, 3, c(1, 1)), 9);
    assert_eq!(conv::conv2d_out_size(9, 3, c(2, 1)), 5);
    assert_eq!(conv::conv2d_out_size(10, 7, c(2, 0)), 2);
    assert_eq!(conv::conv2d_out_size(2, 5, c(1, 0)), 0);
    let t = |stride, pad, output_pad| ConvTranspose2dCfg { stride, pad, output_pad };
    assert_eq!(conv::conv_transpose2d_out_size(16, 2, t(2, 0, 0)), 32);
    assert_eq!(conv::conv_transpose2d_out_size(2, 3, t(2, 1, 1)), 4);
    assert_eq!(conv::conv_transpose2d_out_size(5, 3, t(1, 1, 0)), 5);
}

/// General path: k = 1, 3, 5, 7; stride 1, 2; pad 0..=3; odd sizes; bias
/// on/off. The plain family runs the direct general kernels; the subgroup
/// family the im2col route for the forward and the input gradient (c k k is
/// never a multiple of 4 here, so the padding columns are exercised) and the
/// general kernel for the weight gradient.
#[test]
fn conv2d_general_matches_cpu() {
    for (family, gpu) in gpus() {
        let mut seed = 100;
        for k in [1, 3, 5, 7] {
            for stride in [1, 2] {
                for pad in 0..=3 {
                    let cfg = Conv2dCfg { stride, pad };
                    if conv::conv2d_out_size(9, k, cfg) == 0 {
                        continue;
                    }
                    let bias = (k + stride + pad) % 2 == 0;
                    let (n, c, o) = if k == 7 { (2, 2, 3) } else { (3, 3, 5) };
                    let l = check_conv(gpu, n, c, 9, 11, o, k, cfg, bias, seed);
                    assert!(!has(&l, "fast") && has(&l, "conv_bwd_weight_general"), "{family}: {l:?}");
                    let im2col = family == "subgroup";
                    for (label, route) in [
                        ("conv_fwd_general", false),
                        ("conv_bwd_input_general", false),
                        ("im2col", true),
                        ("col2im", true),
                        ("nhwc_to_nchw", true),
                    ] {
                        assert_eq!(has(&l, label), route == im2col, "{family} {label}: {l:?}");
                    }
                    seed += 10;
                }
            }
        }
    }
}

/// The 3x3 kernels each family plans: (forward / backward-input, backward-weight).
fn fast3_labels(family: &str) -> (&'static str, &'static str) {
    match family {
        "subgroup" => ("conv3x3_sg", "conv3x3_bwd_weight_sg"),
        _ => ("conv3x3_fast", "conv3x3_bwd_weight_col"),
    }
}

/// Fast 3x3 s1 p1 path, plain and subgroup kernels: W a multiple of 8,
/// W % 8 == 4 (a masked tail), heights that are not multiples of the 8-row
/// tile, several row and column tiles, channel counts that are not multiples
/// of 4 or 8, batch 3; the bias gradient fused into the subgroup kernel.
#[test]
fn conv2d_fast3x3_matches_cpu() {
    let cfg = Conv2dCfg { stride: 1, pad: 1 };
    for (family, gpu) in gpus() {
        let (fwd, bwd_w) = fast3_labels(family);
        for (i, &(n, c, h, w, o, bias)) in [
            (3, 3, 7, 12, 5, true),
            (2, 5, 5, 16, 9, false),
            (1, 2, 3, 4, 8, true),
            (2, 9, 6, 8, 3, true),
            (1, 4, 1, 20, 12, false),
            (2, 3, 17, 28, 11, true),
        ]
        .iter()
        .enumerate()
        {
            let l = check_conv(gpu, n, c, h, w, o, 3, cfg, bias, 500 + 10 * i as u64);
            assert!(has(&l, fwd) && has(&l, bwd_w) && !has(&l, "general"), "{family}: {l:?}");
            // Two output channels per lane where the output (dx: c) has more
            // channels than the workgroup has lanes (the adapter's subgroup size).
            if family == "subgroup" {
                let lanes = gpu.caps.subgroup_lanes() as usize;
                assert_eq!(has(&l, "conv2d_forward(y).conv3x3_sg.pair"), o > lanes, "{l:?}");
                assert_eq!(has(&l, "conv2d_backward_input(dx).conv3x3_sg.pair"), c > lanes, "{l:?}");
            }
            // The subgroup weight-gradient kernel sums the bias gradient itself.
            let separate_bias = bias && family != "subgroup";
            assert_eq!(has(&l, "bias_grad_partial"), separate_bias, "{family}: {l:?}");
        }
    }
}

/// More than 64 input channels: the weight-gradient kernels span several
/// workgroups along c (and the subgroup forward several channel blocks).
#[test]
fn fast_paths_with_many_channels_match_cpu() {
    for (family, gpu) in gpus() {
        let l = check_conv(gpu, 1, 70, 3, 8, 5, 3, Conv2dCfg { stride: 1, pad: 1 }, true, 600);
        assert!(has(&l, fast3_labels(family).1), "{family}: {l:?}");
        let l = check_conv(gpu, 1, 3, 9, 8, 70, 3, Conv2dCfg { stride: 1, pad: 1 }, false, 605);
        assert!(has(&l, fast3_labels(family).0), "{family}: {l:?}");
        let tcfg = ConvTranspose2dCfg { stride: 2, pad: 0, output_pad: 0 };
        let l = check_convt(gpu, 1, 3, 2, 4, 70, 2, tcfg, true, 610);
        assert_fast2_route(family, &l);
    }
}

/// The 3x3 weight-gradient kernel's parts: at least `Gpu::busy_groups`
/// workgroups (one per thread on lavapipe), and up to 128 as many as leave
/// each about 256 row steps; a workgroup per block of output channels (plain
/// family: 4; subgroup family: 8, or 16 from 32 output channels on), with 9
/// input channels. 4 output channels make one workgroup a part: one image is
/// split into row chunks (2 threads: 5 + 4 rows, so a chunk starts inside
/// the image and the last is shorter), two images into image groups. Many
/// output channels (202, not a multiple of 4 nor of 16; 40, whose last
/// 16-channel block holds 8), or 24, fill the adapter with one part on a few
/// threads: the kernel writes d_w and d_b itself, with no reduce pass (the
/// outputs start as garbage). 32 channels over 2 images of 140 rows take
/// several parts in both families. W % 8 == 4 (a masked column tail)
/// everywhere.
#[test]
fn fast3x3_weight_grad_parts_match_cpu() {
    let cfg = Conv2dCfg { stride: 1, pad: 1 };
    for (family, gpu) in gpus() {
        let busy = gpu.busy_groups();
        for (n, h, o, seed) in [
            (1, 9, 4, 620),
            (2, 9, 4, 630),
            (1, 9, 8, 640),
            (2, 9, 202, 650),
            (1, 9, 40, 660),
            (1, 9, 24, 670),
            (2, 140, 32, 680),
        ] {
            let l = check_conv(gpu, n, 9, h, 12, o, 3, cfg, true, seed);
            assert!(has(&l, fast3_labels(family).1), "{family}: {l:?}");
            let per_block = match family {
                "subgroup" if o >= 32 => 16,
                "subgroup" => 8,
                _ => 4,
            };
            let blocks = o.div_ceil(per_block);
            let want = (blocks * n * h * 2 / 256).clamp(busy.min(128), busy.max(128));
            let parts = want.div_ceil(blocks);
            assert_eq!(has(&l, "(dw).reduce"), parts > 1, "{family} n{n} o{o}, busy {busy}: {l:?}");
        }
    }
}

/// 1x1 stride 1 pad 0 on planes of whole vec4s (the output layer's
/// convolution): forward and backward-input on the fast kernel, channel
/// counts that are not multiples of the 4-channel block, several workgroups
/// per plane; the weight gradient stays general.
#[test]
fn conv2d_fast1x1_matches_cpu() {
    let Some(gpu) = gpu() else { return };
    let cfg = Conv2dCfg { stride: 1, pad: 0 };
    for (i, &(n, c, h, w, o, bias)) in
        [(2, 5, 3, 4, 7, true), (3, 8, 20, 16, 3, true), (1, 3, 2, 2, 9, false)].iter().enumerate()
    {
        let l = check_conv(gpu, n, c, h, w, o, 1, cfg, bias, 650 + 10 * i as u64);
        assert_eq!(l.iter().filter(|s| s.contains("conv1x1_fast")).count(), 2, "{l:?}");
    }
}

/// The 2x2 stride-2 layers (conv2d and conv_transpose2d, all three
/// products): the plain family runs the direct kernels, the subgroup family
/// the product route (the vec4 space-to-depth and depth-to-space copies
/// and channel permutes around the matmul kernels), and neither the general
/// convolution kernels.
fn assert_fast2_route(family: &str, l: &[String]) {
    let direct = ["down2x2_fast", "up2x2_fast", "w2x2_fast"];
    let route = ["s2d2x2", "d2s2x2", "nchw_to_nhwc", "nhwc_to_nchw", "linear_backward_weight"];
    let sg = family == "subgroup";
    for k in direct {
        assert_eq!(has(l, k), !sg, "{family} {k}: {l:?}");
    }
    for k in route {
        assert_eq!(has(l, k), sg, "{family} {k}: {l:?}");
    }
    for k in ["conv_fwd_general", "conv_bwd_input_general", "conv_bwd_weight_general"] {
        assert!(!has(l, k), "{family} {k}: {l:?}");
    }
}

/// conv2d 2x2 stride 2 (fast down-sampling kernel) and its gradients.
#[test]
fn conv2d_fast2x2_stride2_matches_cpu() {
    for (family, gpu) in gpus() {
        let cfg = Conv2dCfg { stride: 2, pad: 0 };
        let l = check_conv(gpu, 2, 3, 6, 16, 5, 2, cfg, true, 700);
        assert_fast2_route(family, &l);
        // Odd height (the last input row is unused) and a 4-wide tail.
        let l = check_conv(gpu, 1, 2, 5, 8, 9, 2, cfg, false, 710);
        let fwd = if family == "subgroup" { "s2d2x2" } else { "down2x2_fast" };
        assert!(has(&l, fwd), "{family}: {l:?}");
    }
}

/// General transposed conv: k 1..4, stride 1..3, pad 0..1, every output_pad < stride.
#[test]
fn conv_transpose2d_general_matches_cpu() {
    let Some(gpu) = gpu() else { return };
    let mut seed = 1000;
    for k in [1, 2, 3, 4] {
        for stride in [1, 2, 3] {
            for pad in [0, 1] {
                for output_pad in 0..stride {
                    let cfg = ConvTranspose2dCfg { stride, pad, output_pad };
                    if conv::conv_transpose2d_out_size(5, k, cfg) == 0 || 2 * pad >= k + output_pad + (5 - 1) * stride {
                        continue;
                    }
                    let bias = (k + stride + pad + output_pad) % 2 == 1;
                    let l = check_convt(gpu, 2, 3, 5, 6, 4, k, cfg, bias, seed);
                    if !(k == 2 && stride == 2 && pad == 0 && output_pad == 0) {
                        assert!(!has(&l, "fast"), "{l:?}");
                    }
                    seed += 10;
                }
            }
        }
    }
}

/// Fast 2x2 stride 2 transposed conv (up-sampling) and its gradients, with
/// and without bias (the subgroup family adds it in the depth-to-space copy).
#[test]
fn conv_transpose2d_fast2x2_matches_cpu() {
    for (family, gpu) in gpus() {
        let cfg = ConvTranspose2dCfg { stride: 2, pad: 0, output_pad: 0 };
        for (i, &(n, cin, h, w, cout, bias)) in
            [(2, 5, 3, 4, 6, true), (1, 3, 2, 8, 9, false), (2, 4, 3, 12, 3, true), (3, 9, 1, 16, 5, true)]
                .iter()
                .enumerate()
        {
            let l = check_convt(gpu, n, cin, h, w, cout, 2, cfg, bias, 800 + 10 * i as u64);
            assert_fast2_route(family, &l);
            // 4 input channels and 36 pixels: the channel permutes in 4 x 4 blocks.
            if family == "subgroup" && cin % 4 == 0 && (h * w) % 4 == 0 {
                assert!(has(&l, "nchw_to_nhwc4") && has(&l, "nhwc_to_nchw4"), "{l:?}");
            }
        }
        // W not a multiple of 4: the general kernel, or the im2col route
        // with the subgroup kernels.
        let l = check_convt(gpu, 2, 3, 3, 5, 4, 2, cfg, true, 900);
        let fwd = if family == "subgroup" { "col2im" } else { "conv_bwd_input_general" };
        assert!(has(&l, fwd), "{family}: {l:?}");
    }
}

fn fd_conv(xs: [usize; 4], o: usize, k: usize, cfg: Conv2dCfg, seed: u64) {
    let [n, c, h, w] = xs;
    let ws = [o, c, k, k];
    let (oh, ow) = (conv::conv2d_out_size(h, k, cfg), conv::conv2d_out_size(w, k, cfg));
    let x = rand_vec(seed, n * c * h * w);
    let wt = rand_vec(seed + 1, o * c * k * k);
    let b = rand_vec(seed + 2, o);
    let dy = rand_vec(seed + 3, n * o * oh * ow);
    let h_ = 1e-3;
    let dx = cpu::conv2d_backward_input(&dy, &wt, ws, xs, cfg);
    let fd = finite_diff(&x, h_, |x| dot(&cpu::conv2d_forward(x, xs, &wt, ws, Some(&b), cfg), &dy));
    assert_close64("conv2d dx vs fd", &dx, &fd, 1e-6, 1e-6);
    let (dw, db) = cpu::conv2d_backward_weight(&x, xs, &dy, [n, o, oh, ow], k, cfg);
    let fd = finite_diff(&wt, h_, |wt| dot(&cpu::conv2d_forward(&x, xs, wt, ws, Some(&b), cfg), &dy));
    assert_close64("conv2d dw vs fd", &dw, &fd, 1e-6, 1e-6);
    let fd = finite_diff(&b, h_, |b| dot(&cpu::conv2d_forward(&x, xs, &wt, ws, Some(b), cfg), &dy));
    assert_close64("conv2d db vs fd", &db, &fd, 1e-6, 1e-6);
}

fn fd_convt(xs: [usize; 4], cout: usize, k: usize, cfg: ConvTranspose2dCfg, seed: u64) {
    let [n, cin, h, w] = xs;
    let ws = [cin, cout, k, k];
    let (oh, ow) = (conv::conv_transpose2d_out_size(h, k, cfg), conv::conv_transpose2d_out_size(w, k, cfg));
    let x = rand_vec(seed, n * cin * h * w);
    let wt = rand_vec(seed + 1, cin * cout * k * k);
    let b = rand_vec(seed + 2, cout);
    let dy = rand_vec(seed + 3, n * cout * oh * ow);
    let h_ = 1e-3;
    let f = |x: &[f64], wt: &[f64], b: &[f64]| dot(&cpu::conv_transpose2d_forward(x, xs, wt, ws, Some(b), cfg), &dy);
    let dx = cpu::conv_transpose2d_backward_input(&dy, &wt, ws, xs, cfg);
    assert_close64("convT dx vs fd", &dx, &finite_diff(&x, h_, |x| f(x, &wt, &b)), 1e-6, 1e-6);
    let (dw, db) = cpu::conv_transpose2d_backward_weight(&x, xs, &dy, [n, cout, oh, ow], k, cfg);
    assert_close64("convT dw vs fd", &dw, &finite_diff(&wt, h_, |wt| f(&x, wt, &b)), 1e-6, 1e-6);
    assert_close64("convT db vs fd", &db, &finite_diff(&b, h_, |b| f(&x, &wt, b)), 1e-6, 1e-6);
}

#[test]
fn cpu_backward_matches_finite_differences() {
    fd_conv([2, 2, 5, 6], 3, 3, Conv2dCfg { stride: 2, pad: 1 }, 1);
    fd_conv([1, 3, 6, 5], 2, 3, Conv2dCfg { stride: 1, pad: 1 }, 2);
    fd_conv([2, 2, 7, 6], 2, 5, Conv2dCfg { stride: 2, pad: 3 }, 3);
    fd_convt([2, 2, 3, 4], 3, 3, ConvTranspose2dCfg { stride: 2, pad: 1, output_pad: 1 }, 4);
    fd_convt([1, 3, 3, 2], 2, 2, ConvTranspose2dCfg { stride: 2, pad: 0, output_pad: 0 }, 5);
    fd_convt([1, 2, 3, 3], 2, 4, ConvTranspose2dCfg { stride: 3, pad: 1, output_pad: 2 }, 6);
}

// Golden values: tools/golden_conv.py (PyTorch, float64). Inputs:
// x_i = ((7 i) % 11 - 5) / 8, w_i = ((5 i) % 9 - 4) / 4, b_i = (i - 1) / 2 in
// row-major order.
//
//   m = torch.nn.ConvTranspose2d(2, 1, 3, stride=2, padding=1, output_padding=1).double()
//   m.weight.copy_(ws([2, 1, 3, 3])); m.bias.copy_(bs(1)); m(xs([1, 2, 2, 2]))
const GOLD_CT3: [f64; 16] = [
    -0.25, -0.9375, -0.4375, -0.59375, -0.9375, -1.28125, -0.46875, -0.96875, -0.625, 0.0, -0.8125, -0.03125, -0.25,
    -0.65625, 0.125, -0.5,
];
//   m = torch.nn.ConvTranspose2d(2, 2, 2, stride=2, padding=0, bias=False).double()
//   m.weight.copy_(ws([2, 2, 2, 2])); m(xs([1, 2, 2, 3]))
const GOLD_CT2: [f64; 48] = [
    0.625, -0.65625, -0.25, 0.0625, 0.25, 0.4375, 0.59375, -0.6875, -0.1875, 0.125, 0.0625, 0.25, -0.625, -0.21875,
    -0.125, 0.15625, 0.375, 0.53125, -0.375, 0.03125, -0.125, 0.15625, 0.125, 0.28125, 0.5625, -0.71875, -0.125,
    0.1875, -0.125, 0.0625, 0.53125, -0.75, -0.0625, 0.25, -0.3125, -0.125, -0.125, 0.28125, -0.125, 0.15625, -0.125,
    0.03125, 0.125, 0.53125, -0.125, 0.15625, -0.375, -0.21875,
];
//   m = torch.nn.Conv2d(2, 2, 3, stride=2, padding=1).double()
//   m.weight.copy_(ws([2, 2, 3, 3])); m.bias.copy_(bs(2)); m(xs([1, 2, 5, 6]))
const GOLD_C3S2: [f64; 18] = [
    1.65625, -0.90625, -1.5, -0.78125, -0.3125, -0.3125, 0.375, 0.03125, -1.90625, 2.15625, -0.40625, -1.0, -0.28125,
    0.1875, 0.1875, 0.875, 0.53125, -1.40625,
];

fn gx(n: usize) -> Vec<f64> {
    (0..n).map(|i| ((7 * i) % 11) as f64 / 8.0 - 5.0 / 8.0).collect()
}
fn gw(n: usize) -> Vec<f64> {
    (0..n).map(|i| ((5 * i) % 9) as f64 / 4.0 - 1.0).collect()
}
fn gb(n: usize) -> Vec<f64> {
    (0..n).map(|i| (i as f64 - 1.0) / 2.0).collect()
}

#[test]
fn golden_pytorch_values() {
    // CPU references.
    let ct3 = ConvTranspose2dCfg { stride: 2, pad: 1, output_pad: 1 };
    let ct2 = ConvTranspose2dCfg { stride: 2, pad: 0, output_pad: 0 };
    let c3 = Conv2dCfg { stride: 2, pad: 1 };
    let y = cpu::conv_transpose2d_forward(&gx(8), [1, 2, 2, 2], &gw(18), [2, 1, 3, 3], Some(&gb(1)), ct3);
    assert_close64("cpu convT k3 s2 p1 op1", &y, &GOLD_CT3, 1e-12, 0.0);
    let y = cpu::conv_transpose2d_forward(&gx(12), [1, 2, 2, 3], &gw(16), [2, 2, 2, 2], None, ct2);
    assert_close64("cpu convT k2 s2", &y, &GOLD_CT2, 1e-12, 0.0);
    let y = cpu::conv2d_forward(&gx(60), [1, 2, 5, 6], &gw(36), [2, 2, 3, 3], Some(&gb(2)), c3);
    assert_close64("cpu conv k3 s2 p1", &y, &GOLD_C3S2, 1e-12, 0.0);

    let Some(gpu) = gpu() else { return };
    let t = |name: &str, shape: &[usize], v: Vec<f64>| gpu.tensor_from(name, shape, &to32(&v)).unwrap();
    let run = |p: Plan, y: &Tensor| {
        gpu.run(&p).unwrap();
        gpu.read(y).unwrap()
    };
    let y = gpu.tensor("y", &[1, 1, 4, 4]).unwrap();
    let p = conv::conv_transpose2d_forward(
        gpu,
        &t("x", &[1, 2, 2, 2], gx(8)),
        &t("w", &[2, 1, 3, 3], gw(18)),
        Some(&t("b", &[1], gb(1))),
        &y,
        ct3,
    );
    assert_close("gpu convT k3 s2 p1 op1", &run(p.unwrap(), &y), &GOLD_CT3, 1e-6, 0.0);
    let y = gpu.tensor("y", &[1, 2, 4, 6]).unwrap();
    let p = conv::conv_transpose2d_forward(
        gpu,
        &t("x", &[1, 2, 2, 3], gx(12)),
        &t("w", &[2, 2, 2, 2], gw(16)),
        None,
        &y,
        ct2,
    );
    assert_close("gpu convT k2 s2", &run(p.unwrap(), &y), &GOLD_CT2, 1e-6, 0.0);
    let y = gpu.tensor("y", &[1, 2, 3, 3]).unwrap();
    let p = conv::conv2d_forward(
        gpu,
        &t("x", &[1, 2, 5, 6], gx(60)),
        &t("w", &[2, 2, 3, 3], gw(36)),
        Some(&t("b", &[2], gb(2))),
        &y,
        c3,
    );
    assert_close("gpu conv k3 s2 p1", &run(p.unwrap(), &y), &GOLD_C3S2, 1e-6, 0.0);
}

/// Weight gradients are bit-identical run to run (fixed-order partial sums).
#[test]
fn backward_weight_is_deterministic() {
    for (_, gpu) in gpus() {
        for (w, cfg) in [(16, Conv2dCfg { stride: 1, pad: 1 }), (15, Conv2dCfg { stride: 1, pad: 1 })] {
            let xs = [4, 6, 9, w];
            let x = gpu.tensor_from("x", &xs, &to32(&rand_vec(1, xs.iter().product()))).unwrap();
            let dy = gpu.tensor_from("dy", &[4, 10, 9, w], &to32(&rand_vec(2, 4 * 10 * 9 * w))).unwrap();
            let dw = gpu.tensor("dw", &[10, 6, 3, 3]).unwrap();
            let db = gpu.tensor("db", &[10]).unwrap();
            let p = conv::conv2d_backward_weight(gpu, &x, &dy, &dw, Some(&db), cfg).unwrap();
            gpu.run(&p).unwrap();
            let (a, ab) = (gpu.read(&dw).unwrap(), gpu.read(&db).unwrap());
            gpu.run(&p).unwrap();
            let (b, bb) = (gpu.read(&dw).unwrap(), gpu.read(&db).unwrap());
            assert!(a.iter().zip(&b).all(|(u, v)| u.to_bits() == v.to_bits()), "dw differs between runs");
            assert!(ab.iter().zip(&bb).all(|(u, v)| u.to_bits() == v.to_bits()), "db differs between runs");
        }
    }
}

#[test]
fn shape_mismatch_is_an_error_naming_the_tensor() {
    let Some(gpu) = gpu() else { return };
    let cfg = Conv2dCfg { stride: 1, pad: 1 };
    let x = gpu.tensor("x_in", &[2, 3, 8, 8]).unwrap();
    let w = gpu.tensor("w_conv", &[4, 3, 3, 3]).unwrap();
    let y_bad = gpu.tensor("y_wrong", &[2, 4, 8, 7]).unwrap();
    let e = conv::conv2d_forward(gpu, &x, &w, None, &y_bad, cfg).unwrap_err().to_string();
    assert!(e.contains("y_wrong"), "{e}");
    let w_bad = gpu.tensor("w_bad", &[4, 5, 3, 3]).unwrap();
    let y = gpu.tensor("y", &[2, 4, 8, 8]).unwrap();
    let e = conv::conv2d_forward(gpu, &x, &w_bad, None, &y, cfg).unwrap_err().to_string();
    assert!(e.contains("w_bad") && e.contains("x_in"), "{e}");
    let b_bad = gpu.tensor("b_bad", &[3]).unwrap();
    let e = conv::conv2d_forward(gpu, &x, &w, Some(&b_bad), &y, cfg).unwrap_err().to_string();
    assert!(e.contains("b_bad"), "{e}");
    let dx_bad = gpu.tensor("dx_bad", &[2, 3, 8, 9]).unwrap();
    let e = conv::conv2d_backward_input(gpu, &y, &w, &dx_bad, cfg).unwrap_err().to_string();
    assert!(e.contains("y"), "{e}");
    let tcfg = ConvTranspose2dCfg { stride: 2, pad: 0, output_pad: 0 };
    let wt = gpu.tensor("wt", &[3, 5, 2, 2]).unwrap();
    let yt_bad = gpu.tensor("yt_bad", &[2, 5, 16, 15]).unwrap();
    let e = conv::conv_transpose2d_forward(gpu, &x, &wt, None, &yt_bad, tcfg).unwrap_err().to_string();
    assert!(e.contains("yt_bad"), "{e}");
    let bad_cfg = ConvTranspose2dCfg { stride: 2, pad: 0, output_pad: 2 };
    let yt = gpu.tensor("yt", &[2, 5, 18, 18]).unwrap();
    assert!(conv::conv_transpose2d_forward(gpu, &x, &wt, None, &yt, bad_cfg).is_err());
}

/// `im2col` against a direct CPU unfolding, `col2im` as its exact adjoint
/// (<im2col(x), c> = <x, col2im(c)>, and against a CPU scatter); a product
/// of the columns with the flattened weights equals the convolution
/// (channels-last). Odd sizes, strides 1 and 2, pads 0..2, K 1, 3, 5.
#[test]
fn im2col_and_col2im_match_cpu() {
    let Some(gpu) = gpu() else { return };
    for (i, (xs, k, stride, pad)) in
        [([2, 3, 9, 11], 3, 2, 1), ([1, 2, 7, 6], 3, 1, 1), ([2, 1, 8, 5], 5, 2, 2), ([1, 5, 4, 4], 1, 1, 0)]
            .into_iter()
            .enumerate()
    {
        let [n, c, h, w] = xs;
        let cfg = Conv2dCfg { stride, pad };
        let (oh, ow) = (conv::conv2d_out_size(h, k, cfg), conv::conv2d_out_size(w, k, cfg));
        let width = conv::im2col_width(c, k);
        assert_eq!(width % 4, 0);
        let rows = n * oh * ow;
        let x = rand_vec(700 + i as u64, n * c * h * w);
        // Every (column entry, image element) pair the unfolding copies.
        let mut pairs = Vec::new();
        for ni in 0..n {
            for oy in 0..oh {
                for ox in 0..ow {
                    let r = (ni * oh + oy) * ow + ox;
                    for ci in 0..c {
                        for ky in 0..k {
                            for kx in 0..k {
                                let iy = (oy * stride + ky) as isize - pad as isize;
                                let ix = (ox * stride + kx) as isize - pad as isize;
                                if iy >= 0 && ix >= 0 && (iy as usize) < h && (ix as usize) < w {
                                    let xi = ((ni * c + ci) * h + iy as usize) * w + ix as usize;
                                    pairs.push((r * width + (ci * k + ky) * k + kx, xi));
                                }
                            }
                        }
                    }
                }
            }
        }
        let mut want = vec![0.0; rows * width];
        for &(col, xi) in &pairs {
            want[col] = x[xi];
        }
        let what = format!("{xs:?} k{k} s{stride} p{pad}");
        let tx = gpu.tensor_from("x", &xs, &to32(&x)).unwrap();
        let tc = garbage(gpu, "cols", &[rows, width]);
        gpu.run(&conv::im2col(gpu, &tx, &tc, k, cfg).unwrap()).unwrap();
        assert_close(&format!("{what} im2col"), &gpu.read(&tc).unwrap(), &want, 0.0, 0.0);

        // col2im: the scatter-add of the columns back to the image.
        let cols = rand_vec(800 + i as u64, rows * width);
        let mut dx = vec![0.0; n * c * h * w];
        for &(col, xi) in &pairs {
            dx[xi] += cols[col];
        }
        let tcols = gpu.tensor_from("d_cols", &[rows, width], &to32(&cols)).unwrap();
        let tdx = garbage(gpu, "d_x", &xs);
        gpu.run(&conv::col2im(gpu, &tcols, &tdx, k, cfg).unwrap()).unwrap();
        let got = gpu.read(&tdx).unwrap();
        assert_close(&format!("{what} col2im"), &got, &dx, 1e-5, 1e-5);
        let lhs = dot(&want, &cols);
        let rhs = dot(&x, &to64(&got));
        assert!((lhs - rhs).abs() <= 1e-4 * lhs.abs().max(1.0), "{what}: adjoint {lhs} vs {rhs}");

        // cols x W^T (W the flattened [O, C K K] weights, zero-padded) = the convolution.
        let o = 3;
        let wt = rand_vec(900 + i as u64, o * c * k * k);
        let mut wp = vec![0.0; o * width];
        for oi in 0..o {
            wp[oi * width..oi * width + c * k * k].copy_from_slice(&wt[oi * c * k * k..(oi + 1) * c * k * k]);
        }
        let y = cpu::conv2d_forward(&x, xs, &wt, [o, c, k, k], None, cfg);
        for r in 0..rows {
            for oi in 0..o {
                let v: f64 = (0..width).map(|j| want[r * width + j] * wp[oi * width + j]).sum();
                let (ni, p) = (r / (oh * ow), r % (oh * ow));
                let yv = y[(ni * o + oi) * oh * ow + p];
                assert!((v - yv).abs() < 1e-9, "{what}: product {v} vs conv {yv}");
            }
        }
    }
}
