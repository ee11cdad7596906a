//! Depthwise convolution: GPU vs the f64 CPU reference (stride 1 and 2,
//! odd sizes, with and without bias, several workgroups; the NCHW layer and
//! the channels-last kernels, general and fast), the CPU backward vs finite
//! differences, and shape errors.

mod common;
use common::*;
use geoaware::gpu::{Gpu, Tensor};
use geoaware::ops::depthwise::{
    self, cpu, dw_backward_input_route, dw_forward_route, Conv2dCfg, DwPath, DwRoute, DwShape,
};

fn up(gpu: &Gpu, name: &str, shape: &[usize], v: &[f64]) -> Tensor {
    gpu.tensor_from(name, shape, &to32(v)).unwrap()
}

/// (xs, k, cfg) cases: MobileNetV2's 3x3 stride 1 / 2 pad 1, odd and even
/// sizes, a 5x5, a 1x1, and one large enough for many workgroups.
fn cases() -> Vec<([usize; 4], usize, Conv2dCfg)> {
    vec![
        ([2, 5, 7, 9], 3, Conv2dCfg { stride: 1, pad: 1 }),
        ([2, 5, 7, 9], 3, Conv2dCfg { stride: 2, pad: 1 }),
        ([1, 3, 8, 8], 3, Conv2dCfg { stride: 2, pad: 1 }),
        ([1, 4, 6, 5], 5, Conv2dCfg { stride: 2, pad: 2 }),
        ([2, 3, 5, 4], 1, Conv2dCfg { stride: 1, pad: 0 }),
        ([1, 2, 5, 5], 3, Conv2dCfg { stride: 1, pad: 0 }),
        ([3, 70, 17, 28], 3, Conv2dCfg { stride: 2, pad: 1 }),
    ]
}

#[test]
fn depthwise_matches_cpu() {
    let Some(gpu) = gpu() else { return };
    for (i, (xs, k, cfg)) in cases().into_iter().enumerate() {
        let [n, c, h, w] = xs;
        let (oh, ow) = (depthwise::conv2d_out_size(h, k, cfg), depthwise::conv2d_out_size(w, k, cfg));
        let seed = 100 * i as u64;
        let x = rand_vec(seed + 1, n * c * h * w);
        let wt = rand_vec(seed + 2, c * k * k);
        let b = rand_vec(seed + 3, c);
        let dy = rand_vec(seed + 4, n * c * oh * ow);
        let what = format!("{xs:?} k{k} {cfg:?}");
        let (tx, tw, tb) = (up(gpu, "x", &xs, &x), up(gpu, "w", &[c, 1, k, k], &wt), up(gpu, "b", &[c], &b));
        let tdy = up(gpu, "dy", &[n, c, oh, ow], &dy);
        for bias in [false, true] {
            let ty = gpu.tensor("y", &[n, c, oh, ow]).unwrap();
            let kern = depthwise::depthwise_forward(gpu, &tx, &tw, bias.then_some(&tb), &ty, cfg, false).unwrap();
            gpu.run_kernel(&kern).unwrap();
            let want = cpu::forward(&x, xs, &wt, k, if bias { &b } else { &[] }, cfg);
            assert_close(&format!("{what} bias {bias} y"), &gpu.read(&ty).unwrap(), &want, 1e-5, 1e-5);

            // Outputs start as garbage: the kernels must overwrite.
            let tdw = up(gpu, "dw", &[c, 1, k, k], &vec![7.0; c * k * k]);
            let tdb = up(gpu, "db", &[c], &vec![7.0; c]);
            let kern = depthwise::depthwise_backward_weight(gpu, &tx, &tdy, &tdw, bias.then_some(&tdb), cfg).unwrap();
            gpu.run_kernel(&kern).unwrap();
            let (dw, db) = cpu::backward_weight(&x, xs, &dy, k, cfg);
            assert_close(&format!("{what} d_w"), &gpu.read(&tdw).unwrap(), &dw, 1e-4, 1e-5);
            let db_got = gpu.read(&tdb).unwrap();
            if bias {
                assert_close(&format!("{what} d_b"), &db_got, &db, 1e-4, 1e-5);
            } else {
                assert!(db_got.iter().all(|&v| v == 7.0), "{what}: d_b written without a bias");
            }
        }
        let tdx = up(gpu, "dx", &xs, &vec![7.0; n * c * h * w]);
        gpu.run_kernel(&depthwise::depthwise_backward_input(gpu, &tdy, &tw, &tdx, cfg).unwrap()).unwrap();
        let want = cpu::backward_input(&dy, &wt, k, xs, cfg);
        assert_close(&format!("{what} d_x"), &gpu.read(&tdx).unwrap(), &want, 1e-5, 1e-5);
    }
}

#[test]
fn depthwise_is_deterministic() {
    let Some(gpu) = gpu() else { return };
    let (xs, k, cfg) = cases()[6];
    let [n, c, h, w] = xs;
    let (oh, ow) = (depthwise::conv2d_out_size(h, k, cfg), depthwise::conv2d_out_size(w, k, cfg));
    let tx = up(gpu, "x", &xs, &rand_vec(1, n * c * h * w));
    let tdy = up(gpu, "dy", &[n, c, oh, ow], &rand_vec(2, n * c * oh * ow));
    let run = || {
        let tdw = gpu.tensor("dw", &[c, 1, k, k]).unwrap();
        let tdb = gpu.tensor("db", &[c]).unwrap();
        gpu.run_kernel(&depthwise::depthwise_backward_weight(gpu, &tx, &tdy, &tdw, Some(&tdb), cfg).unwrap()).unwrap();
        (gpu.read(&tdw).unwrap(), gpu.read(&tdb).unwrap())
    };
    let (a, b) = (run(), run());
    assert!(a.0.iter().zip(&b.0).all(|(x, y)| x.to_bits() == y.to_bits()), "d_w differs between runs");
    assert!(a.1.iter().zip(&b.1).all(|(x, y)| x.to_bits() == y.to_bits()), "d_b differs between runs");
}

#[test]
fn depthwise_cpu_backward_matches_finite_differences() {
    for (xs, k, cfg) in cases().into_iter().take(6) {
        let [n, c, h, w] = xs;
        let (oh, ow) = (depthwise::conv2d_out_size(h, k, cfg), depthwise::conv2d_out_size(w, k, cfg));
        let x = rand_vec(11, n * c * h * w);
        let wt = rand_vec(12, c * k * k);
        let b = rand_vec(13, c);
        let dy = rand_vec(14, n * c * oh * ow);
        let what = format!("{xs:?} k{k} {cfg:?}");
        let fd_x = finite_diff(&x, 1e-5, |x| dot(&cpu::forward(x, xs, &wt, k, &b, cfg), &dy));
        assert_close64(&format!("{what} d_x"), &cpu::backward_input(&dy, &wt, k, xs, cfg), &fd_x, 1e-7, 1e-6);
        let fd_w = finite_diff(&wt, 1e-5, |w| dot(&cpu::forward(&x, xs, w, k, &b, cfg), &dy));
        let fd_b = finite_diff(&b, 1e-5, |b| dot(&cpu::forward(&x, xs, &wt, k, b, cfg), &dy));
        let (dw, db) = cpu::backward_weight(&x, xs, &dy, k, cfg);
        assert_close64(&format!("{what} d_w"), &dw, &fd_w, 1e-7, 1e-6);
        assert_close64(&format!("{what} d_b"), &db, &fd_b, 1e-7, 1e-6);
    }
}

#[test]
fn depthwise_shape_errors_name_the_tensor() {
    let Some(gpu) = gpu() else { return };
    let x = gpu.tensor("x", &[1, 4, 8, 8]).unwrap();
    let cfg = Conv2dCfg { stride: 2, pad: 1 };
    let y = gpu.tensor("y", &[1, 4, 4, 4]).unwrap();
    let w_bad = gpu.tensor("w_grouped_wrong", &[4, 2, 3, 3]).unwrap();
    let e = depthwise::depthwise_forward(gpu, &x, &w_bad, None, &y, cfg, false).unwrap_err().to_string();
    assert!(e.contains("w_grouped_wrong"), "{e}");
    let w = gpu.tensor("w", &[4, 1, 3, 3]).unwrap();
    let y_bad = gpu.tensor("y_wrong_size", &[1, 4, 8, 8]).unwrap();
    let e = depthwise::depthwise_forward(gpu, &x, &w, None, &y_bad, cfg, false).unwrap_err().to_string();
    assert!(e.contains("y_wrong_size") && e.contains("[1, 4, 4, 4]"), "{e}");
    let w9 = gpu.tensor("w9", &[4, 1, 9, 9]).unwrap();
    let y9 = gpu.tensor("y9", &[1, 4, 1, 1]).unwrap();
    let e = depthwise::depthwise_forward(gpu, &x, &w9, None, &y9, Conv2dCfg { stride: 1, pad: 0 }, false).unwrap_err();
    assert!(e.to_string().contains("kernel size 9"), "{e}");
}

/// `[N, C, H, W]` -> `[N, H, W, C]`.
fn nhwc(v: &[f64], [n, c, h, w]: [usize; 4]) -> Vec<f64> {
    let mut out = vec![0.0; v.len()];
    for ni in 0..n {
        for ci in 0..c {
            for y in 0..h {
                for x in 0..w {
                    out[((ni * h + y) * w + x) * c + ci] = v[((ni * c + ci) * h + y) * w + x];
                }
            }
        }
    }
    out
}

/// The channels-last kernels (general, and the fast 3x3 twins where they
/// apply) against the NCHW CPU reference, permuted; fused ReLU6 and bias.
#[test]
fn depthwise_nhwc_matches_cpu() {
    let Some(gpu) = gpu() else { return };
    let cases = [
        ([2, 8, 8, 12], 3, Conv2dCfg { stride: 1, pad: 1 }, true),
        ([2, 12, 16, 8], 3, Conv2dCfg { stride: 2, pad: 1 }, true),
        ([1, 4, 4, 4], 3, Conv2dCfg { stride: 1, pad: 1 }, true),
        // 6 output rows: the second block of 4 rows holds 2.
        ([1, 8, 6, 8], 3, Conv2dCfg { stride: 1, pad: 1 }, true),
        ([1, 4, 12, 16], 3, Conv2dCfg { stride: 2, pad: 1 }, true),
        ([3, 20, 9, 7], 3, Conv2dCfg { stride: 2, pad: 1 }, false),
        ([2, 8, 7, 10], 3, Conv2dCfg { stride: 1, pad: 1 }, false),
        ([1, 4, 6, 5], 5, Conv2dCfg { stride: 2, pad: 2 }, false),
        ([2, 4, 5, 6], 3, Conv2dCfg { stride: 1, pad: 0 }, false),
    ];
    for (i, (xs, k, cfg, fast)) in cases.into_iter().enumerate() {
        let [n, c, h, w] = xs;
        let (oh, ow) = (depthwise::conv2d_out_size(h, k, cfg), depthwise::conv2d_out_size(w, k, cfg));
        let seed = 500 + 10 * i as u64;
        let x: Vec<f64> = rand_vec(seed, n * c * h * w).iter().map(|v| v * 4.0).collect();
        let wt = rand_vec(seed + 1, c * k * k);
        let b = rand_vec(seed + 2, c);
        let dy = rand_vec(seed + 3, n * c * oh * ow);
        // [C, 1, K, K] -> [K, K, C]
        let w_hwc: Vec<f64> = (0..k * k * c).map(|j| wt[(j % c) * k * k + j / c]).collect();
        let tx = up(gpu, "x", &[n, h, w, c], &nhwc(&x, xs));
        let tw = up(gpu, "w", &[k, k, c], &w_hwc);
        let tb = up(gpu, "b", &[c], &b);
        let tdy = up(gpu, "dy", &[n, oh, ow, c], &nhwc(&dy, [n, c, oh, ow]));
        for path in [DwPath::Auto, DwPath::General, DwPath::Fast] {
            let what = format!("{xs:?} k{k} {cfg:?} {path:?}");
            if path == DwPath::Fast && !fast {
                // Forced where it cannot run: refused, with the reason.
                let ty = gpu.tensor("y", &[n, oh, ow, c]).unwrap();
                let e = depthwise::depthwise_nhwc_forward_with(gpu, &tx, &tw, Some(&tb), &ty, cfg, false, path);
                assert!(e.unwrap_err().to_string().contains("the fast route needs"), "{what}");
                continue;
            }
            for relu6 in [false, true] {
                let ty = gpu.tensor("y", &[n, oh, ow, c]).unwrap();
                let kern =
                    depthwise::depthwise_nhwc_forward_with(gpu, &tx, &tw, Some(&tb), &ty, cfg, relu6, path).unwrap();
                let want_fast = fast && path != DwPath::General;
                assert_eq!(kern.label.starts_with("dwc3_tile"), want_fast, "{what}: {}", kern.label);
                gpu.run_kernel(&kern).unwrap();
                let mut want = cpu::forward(&x, xs, &wt, k, &b, cfg);
                if relu6 {
                    want = geoaware::ops::elementwise::cpu::relu6_forward(&want);
                }
                let want = nhwc(&want, [n, c, oh, ow]);
                assert_close(&format!("{what} relu6 {relu6} y"), &gpu.read(&ty).unwrap(), &want, 1e-5, 1e-5);
            }
            let tdx = up(gpu, "dx", &[n, h, w, c], &vec![7.0; n * c * h * w]);
            let kern = depthwise::depthwise_nhwc_backward_input_with(gpu, &tdy, &tw, &tdx, cfg, path).unwrap();
            let want_kernel = match (fast && path != DwPath::General, cfg.stride) {
                (false, _) => "dwc_backward_input",
                (true, 1) => "dwc3_tile",
                _ => "dwc3s2_backward_input_x4",
            };
            assert!(kern.label.starts_with(want_kernel), "{what}: {}", kern.label);
            gpu.run_kernel(&kern).unwrap();
            let want = nhwc(&cpu::backward_input(&dy, &wt, k, xs, cfg), xs);
            assert_close(&format!("{what} d_x"), &gpu.read(&tdx).unwrap(), &want, 1e-5, 1e-5);
            // Through a ReLU6 before the layer (its output m): the mask in the same kernel.
            let mv: Vec<f64> = (0..n * c * h * w).map(|i| [-1.0, 0.0, 3.0, 6.0, 7.5][(i * 7 + i / c) % 5]).collect();
            let tm = up(gpu, "m", &[n, h, w, c], &mv);
            gpu.write(&tdx, &vec![7.0; n * c * h * w]).unwrap();
            let kern =
                depthwise::depthwise_nhwc_backward_input_relu6_with(gpu, &tdy, &tw, &tdx, cfg, &tm, path).unwrap();
            assert!(kern.label.starts_with(want_kernel), "{what}: {}", kern.label);
            gpu.run_kernel(&kern).unwrap();
            let masked: Vec<f64> =
                want.iter().zip(&mv).map(|(&d, &v)| if v > 0.0 && v < 6.0 { d } else { 0.0 }).collect();
            assert_close(&format!("{what} masked d_x"), &gpu.read(&tdx).unwrap(), &masked, 1e-5, 1e-5);
        }
    }
}

#[test]
fn routes_are_a_pure_function_of_the_shape() {
    let s = |h: usize, w: usize, stride: usize| DwShape { h, w, k: 3, stride, pad: 1 };
    // MobileNetV2's layers at the demo's crops: stride 1 at 16 x 16, stride 2 at 32 x 32.
    assert_eq!(dw_forward_route(s(16, 16, 1)), DwRoute::Tile3x3);
    assert_eq!(dw_backward_input_route(s(16, 16, 1)), DwRoute::Tile3x3);
    assert_eq!(dw_forward_route(s(32, 32, 2)), DwRoute::Tile3x3);
    assert_eq!(dw_backward_input_route(s(32, 32, 2)), DwRoute::Stride2x4);
    // Widths not a multiple of 4, an odd stride-2 input, another kernel: the general kernels.
    for shape in [s(6, 6, 1), s(33, 32, 2), DwShape { k: 5, pad: 2, ..s(16, 16, 1) }, s(8, 12, 2)] {
        let want = if shape.fast3() { DwRoute::Tile3x3 } else { DwRoute::General };
        assert_eq!(dw_forward_route(shape), want, "{shape:?}");
    }
    assert_eq!(dw_forward_route(s(6, 6, 1)), DwRoute::General);
    assert_eq!(dw_backward_input_route(s(33, 32, 2)), DwRoute::General);
    assert_eq!(dw_forward_route(DwShape { k: 5, pad: 2, ..s(16, 16, 1) }), DwRoute::General);
}
