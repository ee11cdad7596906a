//! Element-wise kernels: GPU vs CPU reference, backward vs finite differences.

mod common;
use common::*;
use geoaware::ops::elementwise as ew;

// 1000 is not a multiple of the workgroup size (256).
const N: usize = 1000;

#[test]
fn relu_forward_matches_cpu() {
    let Some(gpu) = gpu() else { return };
    // N takes the vec4 path, N + 1 the scalar one.
    for n in [N, N + 1] {
        let x = rand_vec(1, n);
        let tx = gpu.tensor_from("x", &[n], &to32(&x)).unwrap();
        let ty = gpu.tensor("y", &[n]).unwrap();
        gpu.run_kernel(&ew::relu_forward(gpu, &tx, &ty).unwrap()).unwrap();
        assert_close("relu y", &gpu.read(&ty).unwrap(), &ew::cpu::relu_forward(&x), 0.0, 0.0);
    }
}

#[test]
fn relu_backward_matches_cpu_and_finite_differences() {
    let Some(gpu) = gpu() else { return };
    for n in [N, N + 1] {
        let x = rand_vec(2, n);
        let dy = rand_vec(3, n);
        let y = ew::cpu::relu_forward(&x);
        let ty = gpu.tensor_from("y", &[n], &to32(&y)).unwrap();
        let tdy = gpu.tensor_from("dy", &[n], &to32(&dy)).unwrap();
        let tdx = gpu.tensor("dx", &[n]).unwrap();
        gpu.run_kernel(&ew::relu_backward(gpu, &ty, &tdy, &tdx).unwrap()).unwrap();
        let want = ew::cpu::relu_backward(&y, &dy);
        assert_close("relu dx", &gpu.read(&tdx).unwrap(), &want, 0.0, 0.0);
    }
    let (x, dy) = (rand_vec(2, N), rand_vec(3, N));
    let want = ew::cpu::relu_backward(&ew::cpu::relu_forward(&x), &dy);
    // Finite differences away from the kink.
    let fd = finite_diff(&x, 1e-6, |x| dot(&ew::cpu::relu_forward(x), &dy));
    assert_close64("relu dx vs fd", &want, &fd, 1e-6, 1e-6);
}

#[test]
fn relu6_matches_cpu_and_finite_differences() {
    let Some(gpu) = gpu() else { return };
    // Values spanning both clamps (x * 8 in [-8, 8)), plus the kinks 0 and 6 exactly.
    for n in [N, N + 1] {
        let mut x: Vec<f64> = rand_vec(4, n).iter().map(|v| v * 8.0).collect();
        x[0] = 0.0;
        x[1] = 6.0;
        let dy = rand_vec(5, n);
        let tx = gpu.tensor_from("x", &[n], &to32(&x)).unwrap();
        let ty = gpu.tensor("y", &[n]).unwrap();
        gpu.run_kernel(&ew::relu6_forward(gpu, &tx, &ty).unwrap()).unwrap();
        let y = ew::cpu::relu6_forward(&x);
        assert_close("relu6 y", &gpu.read(&ty).unwrap(), &y, 0.0, 0.0);
        let tdy = gpu.tensor_from("dy", &[n], &to32(&dy)).unwrap();
        let tdx = gpu.tensor("dx", &[n]).unwrap();
        gpu.run_kernel(&ew::relu6_backward(gpu, &ty, &tdy, &tdx).unwrap()).unwrap();
        let want = ew::cpu::relu6_backward(&y, &dy);
        assert_eq!((want[0], want[1]), (0.0, 0.0), "at the kinks the gradient is 0, as in PyTorch");
        assert_close("relu6 dx", &gpu.read(&tdx).unwrap(), &want, 0.0, 0.0);
    }
    // Finite differences away from the kinks.
    let x: Vec<f64> = rand_vec(4, N).iter().map(|v| v * 8.0).collect();
    let dy = rand_vec(5, N);
    let want = ew::cpu::relu6_backward(&ew::cpu::relu6_forward(&x), &dy);
    let fd = finite_diff(&x, 1e-6, |x| dot(&ew::cpu::relu6_forward(x), &dy));
    assert_close64("relu6 dx vs fd", &want, &fd, 1e-6, 1e-6);
}

#[test]
fn shape_mismatch_is_an_error_naming_the_tensor() {
    let Some(gpu) = gpu() else { return };
    let tx = gpu.tensor("x", &[10]).unwrap();
    let ty = gpu.tensor("y_short", &[9]).unwrap();
    let e = ew::relu_forward(gpu, &tx, &ty).unwrap_err().to_string();
    assert!(e.contains("y_short"), "{e}");
}

// ---------------------------------------------------------------------------
// sigmoid, copy, add, scale, axpy, dropout, concat / split, tile.

use geoaware::gpu::{Gpu, Tensor};

fn up(gpu: &Gpu, name: &str, shape: &[usize], v: &[f64]) -> Tensor {
    gpu.tensor_from(name, shape, &to32(v)).unwrap()
}

/// Bit-exact comparison with the f64 reference rounded to f32; reports the first mismatch.
fn assert_same(what: &str, got: &[f32], want: &[f64]) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    if let Some(i) = (0..got.len()).find(|&i| got[i].to_bits() != (want[i] as f32).to_bits()) {
        panic!("{what}: element {i} is {} but expected {}", got[i], want[i] as f32);
    }
}

fn run_read(gpu: &Gpu, k: geoaware::gpu::Kernel, t: &Tensor) -> Vec<f32> {
    gpu.run_kernel(&k).unwrap();
    gpu.read(t).unwrap()
}

#[test]
fn sigmoid_forward_backward() {
    let Some(gpu) = gpu() else { return };
    // 1000: the vec4 path; 1001: the scalar path.
    for n_ in [1000usize, 1001] {
        // Include large magnitudes (stable for both signs).
        let mut x: Vec<f64> = rand_vec(10, n_).iter().map(|v| v * 6.0).collect();
        x[0] = 80.0;
        x[1] = -80.0;
        let tx = up(gpu, "x", &[n_], &x);
        let ty = gpu.tensor("y", &[n_]).unwrap();
        let y = ew::cpu::sigmoid_forward(&x);
        let got = run_read(gpu, ew::sigmoid_forward(gpu, &tx, &ty).unwrap(), &ty);
        assert_close("sigmoid y", &got, &y, 1e-7, 1e-6);
        // Backward from y.
        let dy = rand_vec(11, n_);
        let y32 = to64(&got);
        let want = ew::cpu::sigmoid_backward(&y32, &dy);
        let tdy = up(gpu, "dy", &[n_], &dy);
        let tdx = gpu.tensor("dx", &[n_]).unwrap();
        let got = run_read(gpu, ew::sigmoid_backward(gpu, &ty, &tdy, &tdx).unwrap(), &tdx);
        assert_close("sigmoid dx", &got, &want, 1e-7, 1e-6);
        // CPU backward vs finite differences (moderate x).
        let xs = rand_vec(12, 50);
        let d = rand_vec(13, 50);
        let an = ew::cpu::sigmoid_backward(&ew::cpu::sigmoid_forward(&xs), &d);
        let fd = finite_diff(&xs, 1e-5, |x| dot(&ew::cpu::sigmoid_forward(x), &d));
        assert_close64("sigmoid dx vs fd", &an, &fd, 1e-9, 1e-7);
    }
}

#[test]
fn copy_add_scale_axpy() {
    let Some(gpu) = gpu() else { return };
    // 1000: the vec4 path; 1001: the scalar path.
    for n_ in [1000usize, 1001] {
        let a = rand_vec(20, n_);
        let b = rand_vec(21, n_);
        let (ta, tb) = (up(gpu, "a", &[n_], &a), up(gpu, "b", &[n_], &b));
        let ty = gpu.tensor("y", &[n_]).unwrap();
        assert_close("copy", &run_read(gpu, ew::copy(gpu, &ta, &ty).unwrap(), &ty), &a, 0.0, 0.0);
        let got = run_read(gpu, ew::add(gpu, &ta, &tb, &ty).unwrap(), &ty);
        assert_close("add", &got, &ew::cpu::add(&a, &b), 1e-7, 1e-7);
        let got = run_read(gpu, ew::scale(gpu, &ta, &ty, -0.75).unwrap(), &ty);
        // f64 product of two f32 values is exact, so rounding it to f32 gives the f32 product.
        assert_same("scale", &got, &ew::cpu::scale(&a, -0.75));
        // axpy / accumulate: y += alpha x, in place on y (ty holds -0.75 a).
        let y0 = to64(&got);
        let got = run_read(gpu, ew::axpy(gpu, &tb, &ty, 0.5).unwrap(), &ty);
        let want = ew::cpu::axpy(&b, &y0, 0.5);
        assert_close("axpy", &got, &want, 1e-7, 1e-7);
        let got = run_read(gpu, ew::accumulate(gpu, &ta, &ty).unwrap(), &ty);
        assert_close("accumulate value", &got, &ew::cpu::axpy(&a, &want, 1.0), 1e-6, 1e-6);
        // add_backward is the identity: d_a = d_b = d_y (documented); nothing to run.
    }
}

/// Golden PyTorch behaviour (tools/golden_misc.py):
/// ```python
/// d = torch.nn.Dropout(0.3); d.train(); yd = d(xd)
/// (yd[yd != 0] / xd[yd != 0]).unique()   # [1.4285714626312256] = float32(1 / 0.7)
/// d.eval(); torch.equal(d(xd), xd)        # True
/// ```
const TORCH_DROPOUT_SCALE_P03: f32 = 1.428_571_462_631_225_6;

#[test]
fn dropout_scaling_fraction_and_seeds() {
    let Some(gpu) = gpu() else { return };
    let n = 100_000;
    let cfg = ew::DropoutCfg { p: 0.3 };
    assert_eq!(cfg.params(n, 0).scale, TORCH_DROPOUT_SCALE_P03);
    // Values in [1, 2) so no x is 0 and kept/dropped is visible.
    let x: Vec<f64> = rand_vec(30, n).iter().map(|v| (1.5 + 0.5 * v) as f32 as f64).collect();
    let tx = up(gpu, "x", &[n], &x);
    let ty = gpu.tensor("y", &[n]).unwrap();
    let k = ew::dropout_forward(gpu, &tx, &ty, cfg, 7).unwrap();
    let y7 = run_read(gpu, k.clone(), &ty);
    // GPU and CPU (same hash) agree exactly (the f64 product rounded to f32 is
    // the f32 product).
    assert_same("dropout y", &y7, &ew::cpu::dropout(&x, cfg, 7));
    // Kept elements are x / (1 - p) in f32, as PyTorch computes them.
    let mut kept = 0usize;
    for (i, &v) in y7.iter().enumerate() {
        if v != 0.0 {
            kept += 1;
            assert_eq!(v, x[i] as f32 * TORCH_DROPOUT_SCALE_P03, "element {i}");
        }
    }
    let frac = kept as f64 / n as f64;
    assert!((frac - 0.7).abs() < 0.01, "kept fraction {frac}");
    // Same seed repeats; another seed (set per step on the planned kernel) differs.
    assert!(run_read(gpu, k.clone(), &ty) == y7, "same seed must repeat");
    ew::set_dropout_seed(gpu, &k, n, cfg, 8);
    let y8 = run_read(gpu, k.clone(), &ty);
    let differ = y7.iter().zip(&y8).filter(|(a, b)| (**a == 0.0) != (**b == 0.0)).count();
    assert!(differ > n / 4, "seeds 7 and 8 differ in only {differ} mask entries");
    assert_same("dropout y seed 8", &y8, &ew::cpu::dropout(&x, cfg, 8));
    // Masks of two seeds are independent: P(both kept) ~ 0.49.
    let both = y7.iter().zip(&y8).filter(|(a, b)| **a != 0.0 && **b != 0.0).count() as f64 / n as f64;
    assert!((both - 0.49).abs() < 0.01, "joint keep fraction {both}");
    // The scalar path (an element count not a multiple of 4) computes the same mask.
    let tx1 = up(gpu, "x1", &[n - 1], &x[..n - 1]);
    let ty1 = gpu.tensor("y1", &[n - 1]).unwrap();
    let y1 = run_read(gpu, ew::dropout_forward(gpu, &tx1, &ty1, cfg, 7).unwrap(), &ty1);
    assert_same("dropout y scalar path", &y1, &ew::cpu::dropout(&x[..n - 1], cfg, 7));
    // p = 0 is the identity (what inference would compute; the caller plans nothing).
    let k0 = ew::dropout_forward(gpu, &tx, &ty, ew::DropoutCfg { p: 0.0 }, 7).unwrap();
    assert_close("dropout p=0", &run_read(gpu, k0, &ty), &x, 0.0, 0.0);
    // p = 1 drops everything.
    let k1 = ew::dropout_forward(gpu, &tx, &ty, ew::DropoutCfg { p: 1.0 }, 7).unwrap();
    assert!(run_read(gpu, k1, &ty).iter().all(|&v| v == 0.0));
    assert!(ew::dropout_forward(gpu, &tx, &ty, ew::DropoutCfg { p: 1.5 }, 7).is_err());
}

#[test]
fn dropout_backward_reuses_the_mask() {
    let Some(gpu) = gpu() else { return };
    // 1000: the vec4 path; 1001: the scalar path.
    for n_ in [1000usize, 1001] {
        let cfg = ew::DropoutCfg { p: 0.5 };
        let x = rand_vec(40, n_);
        let dy = rand_vec(41, n_);
        let (tx, tdy) = (up(gpu, "x", &[n_], &x), up(gpu, "dy", &[n_], &dy));
        let (ty, tdx) = (gpu.tensor("y", &[n_]).unwrap(), gpu.tensor("dx", &[n_]).unwrap());
        let kf = ew::dropout_forward(gpu, &tx, &ty, cfg, 1).unwrap();
        let kb = ew::dropout_backward(gpu, &tdy, &tdx, cfg, 1).unwrap();
        for seed in [123u32, 0xdead_beef] {
            ew::set_dropout_seed(gpu, &kf, n_, cfg, seed);
            ew::set_dropout_seed(gpu, &kb, n_, cfg, seed);
            let y = run_read(gpu, kf.clone(), &ty);
            let dx = run_read(gpu, kb.clone(), &tdx);
            let want = ew::cpu::dropout(&dy, cfg, seed);
            assert_same("dropout dx", &dx, &want);
            for i in 0..n_ {
                assert_eq!(y[i] == 0.0, dx[i] == 0.0, "mask differs at {i}");
            }
            // CPU backward vs finite differences of the CPU forward (mask fixed by seed).
            let fd = finite_diff(&x, 1e-6, |x| dot(&ew::cpu::dropout(x, cfg, seed), &dy));
            assert_close64("dropout dx vs fd", &want, &fd, 1e-8, 1e-8);
        }
    }
}

#[test]
fn concat_and_split_channels() {
    let Some(gpu) = gpu() else { return };
    // hw = 63: the scalar path; hw = 12: the vec4 path.
    for (h, w) in [(7usize, 9usize), (2, 6)] {
        let (n, c1, c2) = (3, 5, 3);
        let hw = h * w;
        let a = rand_vec(50, n * c1 * hw);
        let b = rand_vec(51, n * c2 * hw);
        let ta = up(gpu, "a", &[n, c1, h, w], &a);
        let tb = up(gpu, "b", &[n, c2, h, w], &b);
        let ty = gpu.tensor("y", &[n, c1 + c2, h, w]).unwrap();
        let got = run_read(gpu, ew::concat_channels(gpu, &ta, &tb, &ty).unwrap(), &ty);
        let want = ew::cpu::concat_channels(&a, &b, n, c1, c2, hw);
        assert_close("concat", &got, &want, 0.0, 0.0);
        // Split (backward) vs CPU and vs finite differences of the concat.
        let dy = rand_vec(52, n * (c1 + c2) * hw);
        let tdy = up(gpu, "dy", &[n, c1 + c2, h, w], &dy);
        let tda = gpu.tensor("da", &[n, c1, h, w]).unwrap();
        let tdb = gpu.tensor("db", &[n, c2, h, w]).unwrap();
        gpu.run_kernel(&ew::split_channels(gpu, &tdy, &tda, &tdb).unwrap()).unwrap();
        let (wa, wb) = ew::cpu::split_channels(&dy, n, c1, c2, hw);
        assert_close("split da", &gpu.read(&tda).unwrap(), &wa, 0.0, 0.0);
        assert_close("split db", &gpu.read(&tdb).unwrap(), &wb, 0.0, 0.0);
        let (sa, sb) = (&a[..c1 * hw * n], &b[..]);
        let fda = finite_diff(sa, 1e-6, |a| dot(&ew::cpu::concat_channels(a, sb, n, c1, c2, hw), &dy));
        let fdb = finite_diff(sb, 1e-6, |b| dot(&ew::cpu::concat_channels(sa, b, n, c1, c2, hw), &dy));
        assert_close64("split da vs fd", &wa, &fda, 1e-8, 1e-8);
        assert_close64("split db vs fd", &wb, &fdb, 1e-8, 1e-8);
        // Shape errors name the tensor.
        let bad = gpu.tensor("y_bad", &[n, c1 + c2 + 1, h, w]).unwrap();
        let e = ew::concat_channels(gpu, &ta, &tb, &bad).unwrap_err().to_string();
        assert!(e.contains("y_bad"), "{e}");
        let bad_b = gpu.tensor("b_bad", &[n, c2, h, w + 1]).unwrap();
        let e = ew::concat_channels(gpu, &ta, &bad_b, &ty).unwrap_err().to_string();
        assert!(e.contains("b_bad"), "{e}");
    }
}

#[test]
fn tile_spatial_forward_backward() {
    let Some(gpu) = gpu() else { return };
    // hw = 35: the scalar path; hw = 12: the vec4 path.
    for (h, w) in [(5usize, 7usize), (3, 4)] {
        let (n, a) = (3, 13);
        let v = rand_vec(60, n * a);
        let tv = up(gpu, "v", &[n, a], &v);
        let ty = gpu.tensor("y", &[n, a, h, w]).unwrap();
        let got = run_read(gpu, ew::tile_spatial(gpu, &tv, &ty).unwrap(), &ty);
        assert_close("tile", &got, &ew::cpu::tile_spatial(&v, h * w), 0.0, 0.0);
        let dy = rand_vec(61, n * a * h * w);
        let tdy = up(gpu, "dy", &[n, a, h, w], &dy);
        let tdv = gpu.tensor("dv", &[n, a]).unwrap();
        let got = run_read(gpu, ew::tile_spatial_backward(gpu, &tdy, &tdv).unwrap(), &tdv);
        let want = ew::cpu::tile_spatial_backward(&dy, h * w);
        assert_close("tile dv", &got, &want, 1e-6, 1e-6);
        let fd = finite_diff(&v, 1e-6, |v| dot(&ew::cpu::tile_spatial(v, h * w), &dy));
        assert_close64("tile dv vs fd", &want, &fd, 1e-8, 1e-8);
        let bad = gpu.tensor("dv_bad", &[n, a + 1]).unwrap();
        let e = ew::tile_spatial_backward(gpu, &tdy, &bad).unwrap_err().to_string();
        assert!(e.contains("dv_bad"), "{e}");
    }
}

#[test]
fn new_ops_are_deterministic() {
    let Some(gpu) = gpu() else { return };
    let dy = rand_vec(70, 3 * 13 * 35);
    let tdy = up(gpu, "dy", &[3, 13, 5, 7], &dy);
    let tdv = gpu.tensor("dv", &[3, 13]).unwrap();
    let k = ew::tile_spatial_backward(gpu, &tdy, &tdv).unwrap();
    let first = run_read(gpu, k.clone(), &tdv);
    for _ in 0..3 {
        assert_eq!(run_read(gpu, k.clone(), &tdv), first);
    }
}
