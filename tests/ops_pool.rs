//! Pooling: max pooling with argmax (forward, gather backward) and global
//! average pooling: GPU vs CPU, CPU backward vs finite differences, PyTorch
//! golden values with ties.

mod common;
use common::*;
use geoaware::gpu::{Gpu, Tensor};
use geoaware::ops::pool::{self, cpu, MaxPoolCfg};

fn up(gpu: &Gpu, name: &str, shape: &[usize], v: &[f64]) -> Tensor {
    gpu.tensor_from(name, shape, &to32(v)).unwrap()
}

/// Runs forward and backward on the GPU; returns (y, argmax, d_x).
fn gpu_pool(gpu: &Gpu, x: &[f64], dy: &[f64], shape: [usize; 4], cfg: MaxPoolCfg) -> (Vec<f32>, Vec<u32>, Vec<f32>) {
    let [n, c, h, w] = shape;
    let (oh, ow) = cfg.out_size(h, w).unwrap();
    let tx = up(gpu, "x", &shape, x);
    let ty = gpu.tensor("y", &[n, c, oh, ow]).unwrap();
    let ta = gpu.tensor("argmax", &[n, c, oh, ow]).unwrap();
    gpu.run_kernel(&pool::maxpool2d_forward(gpu, &tx, &ty, &ta, cfg).unwrap()).unwrap();
    let tdy = up(gpu, "dy", &[n, c, oh, ow], dy);
    let tdx = gpu.tensor("dx", &shape).unwrap();
    gpu.run_kernel(&pool::maxpool2d_backward(gpu, &tdy, &ta, &tdx, cfg).unwrap()).unwrap();
    (gpu.read(&ty).unwrap(), gpu.read_u32(&ta).unwrap(), gpu.read(&tdx).unwrap())
}

/// Values from a few levels so that windows have ties.
fn tied(seed: u64, n: usize) -> Vec<f64> {
    rand_vec(seed, n).iter().map(|v| (v * 3.0).round()).collect()
}

#[test]
fn maxpool_matches_cpu_on_odd_sizes() {
    let Some(gpu) = gpu() else { return };
    let cases = [
        (MaxPoolCfg::K2S2, [3, 5, 9, 11]),
        (MaxPoolCfg::K3S2P1, [3, 5, 9, 11]),
        (MaxPoolCfg::K3S2P1, [2, 3, 8, 6]),
        (MaxPoolCfg { kernel: 3, stride: 1, pad: 1 }, [2, 3, 7, 5]),
        (MaxPoolCfg { kernel: 2, stride: 1, pad: 0 }, [1, 2, 5, 6]),
        // Rows that are multiples of 4 (the vec4-store kernels).
        (MaxPoolCfg::K2S2, [3, 5, 8, 16]),
        (MaxPoolCfg::K2S2, [2, 3, 7, 24]), // odd H: the last input row gets no gradient
        (MaxPoolCfg::K3S2P1, [2, 3, 15, 8]),
        (MaxPoolCfg::K3S2P1, [2, 3, 16, 16]),
        (MaxPoolCfg::K3S2P1, [2, 3, 15, 24]), // odd H: the last window row is clipped
    ];
    for (i, (cfg, shape)) in cases.into_iter().enumerate() {
        let [n, c, h, w] = shape;
        let (oh, ow) = cfg.out_size(h, w).unwrap();
        for (j, x) in [rand_vec(100 + i as u64, n * c * h * w), tied(200 + i as u64, n * c * h * w)].iter().enumerate()
        {
            let dy = rand_vec(300 + i as u64, n * c * oh * ow);
            let (want_y, want_a) = cpu::maxpool2d_forward(x, n * c, h, w, cfg);
            let want_dx = cpu::maxpool2d_backward(&dy, &want_a, n * c, h, w, cfg);
            let (y, a, dx) = gpu_pool(gpu, x, &dy, shape, cfg);
            let what = format!("case {i} {cfg:?} {shape:?} input {j}");
            assert_eq!(a, want_a, "{what}: argmax");
            assert_close(&format!("{what}: y"), &y, &want_y, 0.0, 0.0);
            assert_close(&format!("{what}: dx"), &dx, &want_dx, 1e-6, 1e-6);
        }
    }
}

#[test]
fn maxpool_cpu_backward_matches_finite_differences() {
    // Distinct values (random), so the max is locally unique and differentiable.
    for cfg in [MaxPoolCfg::K2S2, MaxPoolCfg::K3S2P1] {
        let (planes, h, w) = (4, 7, 6);
        let (oh, ow) = cfg.out_size(h, w).unwrap();
        let x = rand_vec(7, planes * h * w);
        let dy = rand_vec(8, planes * oh * ow);
        let (_, arg) = cpu::maxpool2d_forward(&x, planes, h, w, cfg);
        let an = cpu::maxpool2d_backward(&dy, &arg, planes, h, w, cfg);
        let fd = finite_diff(&x, 1e-7, |x| dot(&cpu::maxpool2d_forward(x, planes, h, w, cfg).0, &dy));
        assert_close64(&format!("{cfg:?} dx vs fd"), &an, &fd, 1e-6, 1e-6);
    }
}

// Golden values from tools/golden_misc.py:
// ```python
// xp = torch.tensor([...], dtype=torch.float32).reshape(1, 2, 5, 6)   # MP_X (ties)
// gp = (torch.arange(18, dtype=torch.float64).reshape(1, 2, 3, 3) * 0.43 % 1.1 - 0.5).float()
// xr = xp.clone().requires_grad_(True)
// y, idx = F.max_pool2d(xr, 3, 2, 1, return_indices=True)
// (y * gp).sum().backward()           # MP_Y, MP_IDX, MP_DX = xr.grad
// ```
const MP_X: [f64; 60] = [
    3.0, 1.0, 3.0, 0.0, 2.0, 2.0, 1.0, 3.0, 0.0, 3.0, 2.0, 1.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0, 2.0, 2.0, 0.0, 2.0, 3.0,
    3.0, 1.0, 2.0, 2.0, 0.0, 3.0, 1.0, -1.0, -1.0, -2.0, -1.0, -1.0, -3.0, -1.0, -2.0, -1.0, -1.0, -3.0, -1.0, 0.0,
    -1.0, 0.0, -2.0, -2.0, -2.0, -3.0, -1.0, -1.0, -1.0, -2.0, -1.0, -1.0, -1.0, -2.0, 0.0, -1.0, -1.0,
];
const MP_G: [f64; 18] = [
    -0.5,
    -0.07000000029802322,
    0.36000001430511475,
    -0.3100000023841858,
    0.11999999731779099,
    0.550000011920929,
    -0.11999999731779099,
    0.3100000023841858,
    -0.36000001430511475,
    0.07000000029802322,
    0.5,
    -0.17000000178813934,
    0.25999999046325684,
    -0.4099999964237213,
    0.019999999552965164,
    0.44999998807907104,
    -0.2199999988079071,
    0.20999999344348907,
];
const MP_Y: [f64; 18] = [3.0, 3.0, 3.0, 3.0, 3.0, 3.0, 2.0, 2.0, 3.0, -1.0, -1.0, -1.0, 0.0, 0.0, -1.0, -1.0, 0.0, 0.0];
const MP_IDX: [u32; 18] = [0, 2, 9, 7, 7, 9, 18, 19, 22, 0, 1, 3, 12, 14, 9, 19, 27, 27];
const MP_DX: [f64; 60] = [
    -0.5,
    0.0,
    -0.07000000029802322,
    0.0,
    0.0,
    0.0,
    0.0,
    -0.1899999976158142,
    0.0,
    0.9100000262260437,
    0.0,
    0.0,
    0.0,
    0.0,
    0.0,
    0.0,
    0.0,
    0.0,
    -0.11999999731779099,
    0.3100000023841858,
    0.0,
    0.0,
    -0.36000001430511475,
    0.0,
    0.0,
    0.0,
    0.0,
    0.0,
    0.0,
    0.0,
    0.07000000029802322,
    0.5,
    0.0,
    -0.17000000178813934,
    0.0,
    0.0,
    0.0,
    0.0,
    0.0,
    0.019999999552965164,
    0.0,
    0.0,
    0.25999999046325684,
    0.0,
    -0.4099999964237213,
    0.0,
    0.0,
    0.0,
    0.0,
    0.44999998807907104,
    0.0,
    0.0,
    0.0,
    0.0,
    0.0,
    0.0,
    0.0,
    -0.01000000536441803,
    0.0,
    0.0,
];

#[test]
fn maxpool_3x3_s2_p1_matches_pytorch_with_ties() {
    let cfg = MaxPoolCfg::K3S2P1;
    let (y, a) = cpu::maxpool2d_forward(&MP_X, 2, 5, 6, cfg);
    assert_eq!(a, MP_IDX, "CPU argmax vs PyTorch");
    assert_close64("CPU y vs PyTorch", &y, &MP_Y, 0.0, 0.0);
    assert_close64("CPU dx vs PyTorch", &cpu::maxpool2d_backward(&MP_G, &a, 2, 5, 6, cfg), &MP_DX, 1e-7, 0.0);
    let Some(gpu) = gpu() else { return };
    let (y, a, dx) = gpu_pool(gpu, &MP_X, &MP_G, [1, 2, 5, 6], cfg);
    assert_eq!(a, MP_IDX, "GPU argmax vs PyTorch");
    assert_close("GPU y vs PyTorch", &y, &MP_Y, 0.0, 0.0);
    assert_close("GPU dx vs PyTorch", &dx, &MP_DX, 1e-7, 0.0);
}

#[test]
fn maxpool_all_equal_window_picks_first_and_is_deterministic() {
    let Some(gpu) = gpu() else { return };
    let cfg = MaxPoolCfg::K3S2P1;
    // 7 x 7: the general kernel; 8 x 8: the vec4 fast path. Both give 4 x 4.
    for s in [7usize, 8] {
        let x = vec![-1.0; 2 * s * s];
        let dy = rand_vec(9, 2 * 4 * 4);
        let (_, a, dx) = gpu_pool(gpu, &x, &dy, [1, 2, s, s], cfg);
        // Window (oy, ox) starts at (2oy - 1, 2ox - 1) clipped to 0.
        for p in 0..2 {
            for oy in 0..4 {
                for ox in 0..4 {
                    let (iy, ix) = ((2 * oy as usize).saturating_sub(1), (2 * ox as usize).saturating_sub(1));
                    assert_eq!(a[p * 16 + oy * 4 + ox], (iy * s + ix) as u32);
                }
            }
        }
        for _ in 0..3 {
            assert_eq!(gpu_pool(gpu, &x, &dy, [1, 2, s, s], cfg).2, dx);
        }
    }
}

#[test]
fn global_avg_pool_forward_backward() {
    let Some(gpu) = gpu() else { return };
    // hw = 63: the scalar backward; hw = 12: the vec4 backward.
    for (h, w) in [(7usize, 9usize), (3, 4)] {
        let (n, c) = (3, 5);
        let x = rand_vec(11, n * c * h * w);
        let tx = up(gpu, "x", &[n, c, h, w], &x);
        let ty = gpu.tensor("y", &[n, c]).unwrap();
        gpu.run_kernel(&pool::global_avg_pool_forward(gpu, &tx, &ty).unwrap()).unwrap();
        let want = cpu::global_avg_pool_forward(&x, h * w);
        assert_close("gap y", &gpu.read(&ty).unwrap(), &want, 1e-6, 1e-6);
        let dy = rand_vec(12, n * c);
        let tdy = up(gpu, "dy", &[n, c], &dy);
        let tdx = gpu.tensor("dx", &[n, c, h, w]).unwrap();
        gpu.run_kernel(&pool::global_avg_pool_backward(gpu, &tdy, &tdx).unwrap()).unwrap();
        let want = cpu::global_avg_pool_backward(&dy, h * w);
        assert_close("gap dx", &gpu.read(&tdx).unwrap(), &want, 1e-7, 1e-6);
        let fd = finite_diff(&x, 1e-6, |x| dot(&cpu::global_avg_pool_forward(x, h * w), &dy));
        assert_close64("gap dx vs fd", &want, &fd, 1e-8, 1e-7);
    }
}

#[test]
fn shape_mismatch_is_an_error_naming_the_tensor() {
    let Some(gpu) = gpu() else { return };
    let cfg = MaxPoolCfg::K2S2;
    let x = gpu.tensor("x", &[2, 3, 8, 8]).unwrap();
    let y = gpu.tensor("y", &[2, 3, 4, 4]).unwrap();
    let a = gpu.tensor("argmax", &[2, 3, 4, 4]).unwrap();
    let y_bad = gpu.tensor("y_bad", &[2, 3, 4, 5]).unwrap();
    let e = pool::maxpool2d_forward(gpu, &x, &y_bad, &a, cfg).unwrap_err().to_string();
    assert!(e.contains("y_bad"), "{e}");
    let a_bad = gpu.tensor("argmax_bad", &[2, 3, 4]).unwrap();
    let e = pool::maxpool2d_forward(gpu, &x, &y, &a_bad, cfg).unwrap_err().to_string();
    assert!(e.contains("argmax_bad"), "{e}");
    let dx_bad = gpu.tensor("dx_bad", &[2, 3, 10, 10]).unwrap();
    let e = pool::maxpool2d_backward(gpu, &y, &a, &dx_bad, cfg).unwrap_err().to_string();
    assert!(e.contains("dx_bad"), "{e}");
    let g_bad = gpu.tensor("gap_bad", &[2, 4]).unwrap();
    let e = pool::global_avg_pool_forward(gpu, &x, &g_bad).unwrap_err().to_string();
    assert!(e.contains("gap_bad"), "{e}");
    let bad_cfg = MaxPoolCfg { kernel: 2, stride: 2, pad: 2 };
    assert!(pool::maxpool2d_forward(gpu, &x, &y, &a, bad_cfg).is_err());
}
