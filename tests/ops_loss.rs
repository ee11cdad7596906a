//! Losses and reductions: GPU vs CPU reference, gradient vs finite
//! differences, golden PyTorch values, accumulate variants, determinism,
//! shape errors.

mod common;
use common::*;
use geoaware::gpu::{Gpu, Plan, Tensor};
use geoaware::ops::loss::{self as ls, cpu};

fn up(gpu: &Gpu, name: &str, shape: &[usize], v: &[f64]) -> Tensor {
    gpu.tensor_from(name, shape, &to32(v)).unwrap()
}

type LossFn = fn(&Gpu, &Tensor, &Tensor, &Tensor, &Tensor, f32) -> geoaware::gpu::Result<Plan>;
type CpuFn = fn(&[f64], &[f64], f64) -> (f64, Vec<f64>);

const CASES: &[(&str, LossFn, LossFn, CpuFn)] =
    &[("l1", ls::l1_loss, ls::l1_loss_acc, cpu::l1_loss), ("l2", ls::l2_loss, ls::l2_loss_acc, cpu::l2_loss)];

#[test]
fn losses_match_cpu() {
    let Some(gpu) = gpu() else { return };
    // 1 element, fewer than one part, and several parts with a ragged tail.
    for &n in &[1usize, 37, 3 * 5 * 7 * 11] {
        let pred = rand_vec(61, n);
        let mut target = rand_vec(62, n);
        target[0] = pred[0]; // sign(0) = 0 for L1
        let (tp, tt) = (up(gpu, "pred", &[n], &pred), up(gpu, "target", &[n], &target));
        let tl = gpu.tensor("loss", &[1]).unwrap();
        let td = gpu.tensor("d_pred", &[n]).unwrap();
        for &(name, f, f_acc, c) in CASES {
            let w = 0.75;
            let (l, g) = c(&pred, &target, w);
            gpu.write(&td, &vec![5.0; n]).unwrap();
            gpu.run(&f(gpu, &tp, &tt, &tl, &td, w as f32).unwrap()).unwrap();
            assert_close(&format!("{name} loss n={n}"), &gpu.read(&tl).unwrap(), &[l], 1e-6, 1e-5);
            assert_close(&format!("{name} grad n={n}"), &gpu.read(&td).unwrap(), &g, 1e-7, 1e-5);
            // Accumulating variant adds onto what is there.
            let base = rand_vec(63, n);
            gpu.write(&td, &to32(&base)).unwrap();
            gpu.run(&f_acc(gpu, &tp, &tt, &tl, &td, w as f32).unwrap()).unwrap();
            let want: Vec<f64> = base.iter().zip(&g).map(|(a, b)| a + b).collect();
            assert_close(&format!("{name}_acc grad n={n}"), &gpu.read(&td).unwrap(), &want, 1e-6, 1e-5);
            assert_close(&format!("{name}_acc loss n={n}"), &gpu.read(&tl).unwrap(), &[l], 1e-6, 1e-5);
        }
    }
}

#[test]
fn cpu_gradients_match_finite_differences() {
    let pred = rand_vec(64, 23);
    let target = rand_vec(65, 23);
    for &(name, _, _, c) in CASES {
        let (_, g) = c(&pred, &target, 1.7);
        let fd = finite_diff(&pred, 1e-6, |p| c(p, &target, 1.7).0);
        assert_close64(&format!("{name} grad vs fd"), &g, &fd, 1e-6, 1e-6);
    }
}

// Golden values from tools/golden_dense.py (PyTorch 2.15, CPU):
//   pred = torch.tensor([0.5, -1.0, 2.0, 0.25, 3.0, -0.5, 1.0], requires_grad=True)
//   target = torch.tensor([0.0, -1.0, 1.5, 1.0, -2.0, 0.5, 1.0])
//   l1 = torch.nn.L1Loss()(pred, target); l1.backward()  -> L1, pred.grad
//   l2 = torch.nn.MSELoss()(pred, target); l2.backward() -> MSE, pred.grad
const PRED: [f64; 7] = [0.5, -1.0, 2.0, 0.25, 3.0, -0.5, 1.0];
const TARGET: [f64; 7] = [0.0, -1.0, 1.5, 1.0, -2.0, 0.5, 1.0];
const L1: f64 = 1.107142806e+00;
const L1_GRAD: [f64; 7] = [
    1.428571492e-01,
    0.000000000e+00,
    1.428571492e-01,
    -1.428571492e-01,
    1.428571492e-01,
    -1.428571492e-01,
    0.000000000e+00,
];
const MSE: f64 = 3.866071463e+00;
const MSE_GRAD: [f64; 7] = [
    1.428571492e-01,
    0.000000000e+00,
    1.428571492e-01,
    -2.142857313e-01,
    1.428571463e+00,
    -2.857142985e-01,
    0.000000000e+00,
];

#[test]
fn golden_pytorch_l1_and_mse() {
    let Some(gpu) = gpu() else { return };
    let (tp, tt) = (up(gpu, "pred", &[7], &PRED), up(gpu, "target", &[7], &TARGET));
    let tl = gpu.tensor("loss", &[1]).unwrap();
    let td = gpu.tensor("d_pred", &[7]).unwrap();
    gpu.run(&ls::l1_loss(gpu, &tp, &tt, &tl, &td, 1.0).unwrap()).unwrap();
    assert_close("L1Loss", &gpu.read(&tl).unwrap(), &[L1], 1e-6, 1e-6);
    assert_close("L1Loss grad", &gpu.read(&td).unwrap(), &L1_GRAD, 1e-7, 1e-6);
    gpu.run(&ls::l2_loss(gpu, &tp, &tt, &tl, &td, 1.0).unwrap()).unwrap();
    assert_close("MSELoss", &gpu.read(&tl).unwrap(), &[MSE], 1e-6, 1e-6);
    assert_close("MSELoss grad", &gpu.read(&td).unwrap(), &MSE_GRAD, 1e-7, 1e-6);
}

#[test]
fn sum_and_mean_match_cpu_and_are_deterministic() {
    let Some(gpu) = gpu() else { return };
    for &n in &[1usize, 255, 100_003] {
        let x = rand_vec(66, n);
        let tx = up(gpu, "x", &[n], &x);
        let out = gpu.tensor("out", &[1]).unwrap();
        let p = ls::sum(gpu, &tx, &out).unwrap();
        gpu.run(&p).unwrap();
        let first = gpu.read(&out).unwrap();
        assert_close(&format!("sum n={n}"), &first, &[cpu::sum(&x)], 1e-4, 1e-5);
        gpu.run(&p).unwrap();
        assert_eq!(gpu.read(&out).unwrap(), first, "sum differs run to run");
        gpu.run(&ls::mean(gpu, &tx, &out).unwrap()).unwrap();
        assert_close(&format!("mean n={n}"), &gpu.read(&out).unwrap(), &[cpu::mean(&x)], 1e-7, 1e-5);
    }
}

#[test]
fn shape_mismatch_is_an_error_naming_the_tensor() {
    let Some(gpu) = gpu() else { return };
    let p = gpu.tensor("pred", &[10]).unwrap();
    let t = gpu.tensor("target_short", &[9]).unwrap();
    let l = gpu.tensor("loss", &[1]).unwrap();
    let d = gpu.tensor("d_pred", &[10]).unwrap();
    let e = ls::l1_loss(gpu, &p, &t, &l, &d, 1.0).unwrap_err().to_string();
    assert!(e.contains("target_short"), "{e}");
    let l2 = gpu.tensor("loss_bad", &[2]).unwrap();
    let e = ls::l2_loss(gpu, &p, &p, &l2, &d, 1.0).unwrap_err().to_string();
    assert!(e.contains("loss_bad"), "{e}");
    let e = ls::sum(gpu, &p, &l2).unwrap_err().to_string();
    assert!(e.contains("loss_bad"), "{e}");
}
