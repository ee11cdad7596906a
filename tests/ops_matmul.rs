//! Dense products: GPU (tiled and general paths, split-K) vs the CPU
//! reference, CPU backward vs finite differences, determinism, shape errors.

mod common;
use common::*;
use geoaware::gpu::{Gpu, Plan, Tensor};
use geoaware::ops::matmul::{self as mm, cpu, MmOptions, MmPath, MmTuning};

const TOL: f64 = 2e-5;

fn up(gpu: &Gpu, name: &str, shape: &[usize], v: &[f64]) -> Tensor {
    gpu.tensor_from(name, shape, &to32(v)).unwrap()
}

fn general() -> MmOptions {
    MmOptions { path: MmPath::General, ..Default::default() }
}

fn tuned(col_tile: (u32, u32), row_tile: (u32, u32), splits: Option<u32>) -> MmOptions {
    let tuning = MmTuning { col_tile, row_tile, splits, small_rows_tile: None, ..Default::default() };
    MmOptions { path: MmPath::Auto, tuning }
}

fn ktiled(k_tile: (u32, u32), splits: Option<u32>, wg: u32) -> MmOptions {
    let tuning = MmTuning { k_tile: Some(k_tile), splits, wg, ..Default::default() };
    MmOptions { path: MmPath::Auto, tuning }
}

/// Options every forward/backward case runs with: default, forced split-K,
/// every tile shape, and the general path.
fn variants() -> Vec<(&'static str, MmOptions)> {
    vec![
        ("auto", MmOptions::default()),
        ("split3", tuned((8, 2), (4, 2), Some(3))),
        ("r8c1/r2c4", tuned((8, 1), (2, 4), Some(2))),
        ("r16c1/r1c4", tuned((16, 1), (1, 4), None)),
        ("r4c4/r4c4 split5", tuned((4, 4), (4, 4), Some(5))),
        ("ktile r4c2", ktiled((4, 2), None, 4)),
        ("ktile r1c4 splits 7", ktiled((1, 4), Some(7), 4)),
        ("ktile r2c4 one split", ktiled((2, 4), Some(1), 4)),
        ("ktile r4c4", ktiled((4, 4), None, 4)),
        ("ktile r8c1", ktiled((8, 1), None, 4)),
        ("general", general()),
    ]
}

fn run(gpu: &Gpu, p: &Plan) {
    gpu.run(p).unwrap();
}

// Shapes: (M, K, N). The first two are tiled-path shapes (K, N multiples of 4,
// M and N not multiples of the 8-row tile), the last two fall back to the
// general path (K or N not a multiple of 4).
const SHAPES: &[(usize, usize, usize)] = &[(5, 12, 20), (3, 36, 12), (3, 7, 5), (6, 16, 10)];

#[test]
fn linear_forward_matches_cpu() {
    let Some(gpu) = gpu() else { return };
    for &(m, k, n) in SHAPES {
        let x = rand_vec(1, m * k);
        let w = rand_vec(2, n * k);
        let b = rand_vec(3, n);
        let (tx, tw, tb) = (up(gpu, "x", &[m, k], &x), up(gpu, "w", &[n, k], &w), up(gpu, "b", &[n], &b));
        let ty = gpu.tensor("y", &[m, n]).unwrap();
        for (name, opt) in variants() {
            for bias in [true, false] {
                let p = mm::linear_forward_with(gpu, &tx, &tw, bias.then_some(&tb), &ty, &opt).unwrap();
                run(gpu, &p);
                let want = cpu::linear_forward(&x, &w, bias.then_some(&b[..]), m, k, n);
                assert_close(&format!("y {m}x{k}x{n} {name} bias={bias}"), &gpu.read(&ty).unwrap(), &want, TOL, TOL);
            }
        }
    }
}

#[test]
fn linear_backward_input_matches_cpu() {
    let Some(gpu) = gpu() else { return };
    for &(m, k, n) in SHAPES {
        let dy = rand_vec(4, m * n);
        let w = rand_vec(5, n * k);
        let (tdy, tw) = (up(gpu, "dy", &[m, n], &dy), up(gpu, "w", &[n, k], &w));
        let tdx = gpu.tensor("dx", &[m, k]).unwrap();
        let want = cpu::linear_backward_input(&dy, &w, m, k, n);
        for (name, opt) in variants() {
            gpu.write(&tdx, &vec![7.0; m * k]).unwrap(); // overwritten, not accumulated
            run(gpu, &mm::linear_backward_input_with(gpu, &tdy, &tw, &tdx, &opt).unwrap());
            assert_close(&format!("dx {m}x{k}x{n} {name}"), &gpu.read(&tdx).unwrap(), &want, TOL, TOL);
        }
    }
}

#[test]
fn linear_backward_weight_matches_cpu() {
    let Some(gpu) = gpu() else { return };
    for &(m, k, n) in SHAPES {
        let x = rand_vec(6, m * k);
        let dy = rand_vec(7, m * n);
        let (tx, tdy) = (up(gpu, "x", &[m, k], &x), up(gpu, "dy", &[m, n], &dy));
        let tdw = gpu.tensor("dw", &[n, k]).unwrap();
        let tdb = gpu.tensor("db", &[n]).unwrap();
        let (want_w, want_b) = cpu::linear_backward_weight(&x, &dy, m, k, n);
        for (name, opt) in variants() {
            gpu.write(&tdw, &vec![7.0; n * k]).unwrap();
            gpu.write(&tdb, &vec![7.0; n]).unwrap();
            run(gpu, &mm::linear_backward_weight_with(gpu, &tx, &tdy, &tdw, Some(&tdb), &opt).unwrap());
            assert_close(&format!("dw {m}x{k}x{n} {name}"), &gpu.read(&tdw).unwrap(), &want_w, TOL, TOL);
            assert_close(&format!("db {m}x{k}x{n} {name}"), &gpu.read(&tdb).unwrap(), &want_b, TOL, TOL);
        }
        run(gpu, &mm::linear_backward_weight(gpu, &tx, &tdy, &tdw, None).unwrap());
        assert_close("dw without bias", &gpu.read(&tdw).unwrap(), &want_w, TOL, TOL);
    }
}

#[test]
fn matmul_matches_cpu() {
    // (M, K, N): tiled (K, N multiples of 4; M odd), then general.
    for &(m, k, n) in &[(9, 8, 12), (17, 20, 4), (3, 5, 7), (4, 8, 6)] {
        let Some(gpu) = gpu() else { return };
        let a = rand_vec(8, m * k);
        let b = rand_vec(9, k * n);
        let (ta, tb) = (up(gpu, "a", &[m, k], &a), up(gpu, "b", &[k, n], &b));
        let tc = gpu.tensor("c", &[m, n]).unwrap();
        let want = cpu::matmul(&a, &b, m, k, n);
        for (name, opt) in variants() {
            run(gpu, &mm::matmul_with(gpu, &ta, &tb, &tc, &opt).unwrap());
            assert_close(&format!("c {m}x{k}x{n} {name}"), &gpu.read(&tc).unwrap(), &want, TOL, TOL);
        }
    }
}

#[test]
fn cpu_backward_matches_finite_differences() {
    let (m, k, n) = (3, 5, 4);
    let x = rand_vec(10, m * k);
    let w = rand_vec(11, n * k);
    let b = rand_vec(12, n);
    let dy = rand_vec(13, m * n);
    let h = 1e-6;
    let fd_x = finite_diff(&x, h, |x| dot(&cpu::linear_forward(x, &w, Some(&b), m, k, n), &dy));
    let fd_w = finite_diff(&w, h, |w| dot(&cpu::linear_forward(&x, w, Some(&b), m, k, n), &dy));
    let fd_b = finite_diff(&b, h, |b| dot(&cpu::linear_forward(&x, &w, Some(b), m, k, n), &dy));
    assert_close64("dx vs fd", &cpu::linear_backward_input(&dy, &w, m, k, n), &fd_x, 1e-6, 1e-6);
    let (dw, db) = cpu::linear_backward_weight(&x, &dy, m, k, n);
    assert_close64("dw vs fd", &dw, &fd_w, 1e-6, 1e-6);
    assert_close64("db vs fd", &db, &fd_b, 1e-6, 1e-6);
    // matmul: c = a b, scalar dot(c, g); d_a = g b^T, d_b = a^T g.
    let a = rand_vec(14, m * k);
    let bm = rand_vec(15, k * n);
    let fd_a = finite_diff(&a, h, |a| dot(&cpu::matmul(a, &bm, m, k, n), &dy));
    // d_a[i, t] = sum_j g[i, j] b[t, j] = linear_backward_input with w = b^T ([n, k]).
    let mut bt = vec![0.0; n * k];
    for t in 0..k {
        for j in 0..n {
            bt[j * k + t] = bm[t * n + j];
        }
    }
    assert_close64("matmul da vs fd", &cpu::linear_backward_input(&dy, &bt, m, k, n), &fd_a, 1e-6, 1e-6);
}

#[test]
fn split_k_is_deterministic_and_large_k_is_accurate() {
    let Some(gpu) = gpu() else { return };
    // Long inner dimension, small output: the auto plan splits K.
    let (m, k, n) = (4, 4100, 12);
    let x = rand_vec(16, m * k);
    let w = rand_vec(17, n * k);
    let (tx, tw) = (up(gpu, "x", &[m, k], &x), up(gpu, "w", &[n, k], &w));
    let ty = gpu.tensor("y", &[m, n]).unwrap();
    let p = mm::linear_forward(gpu, &tx, &tw, None, &ty).unwrap();
    assert!(p.steps.len() >= 3, "expected transpose, tile and reduce steps");
    run(gpu, &p);
    let first = gpu.read(&ty).unwrap();
    for _ in 0..3 {
        run(gpu, &p);
        assert_eq!(gpu.read(&ty).unwrap(), first, "results differ run to run");
    }
    assert_close("y large K", &first, &cpu::linear_forward(&x, &w, None, m, k, n), 2e-4, 2e-4);
}

#[test]
fn shape_mismatch_is_an_error_naming_the_tensor() {
    let Some(gpu) = gpu() else { return };
    let x = gpu.tensor("x", &[4, 8]).unwrap();
    let w = gpu.tensor("w_bad", &[6, 9]).unwrap();
    let y = gpu.tensor("y", &[4, 6]).unwrap();
    let e = mm::linear_forward(gpu, &x, &w, None, &y).unwrap_err().to_string();
    assert!(e.contains("w_bad"), "{e}");
    let w = gpu.tensor("w", &[6, 8]).unwrap();
    let b = gpu.tensor("b_bad", &[5]).unwrap();
    let e = mm::linear_forward(gpu, &x, &w, Some(&b), &y).unwrap_err().to_string();
    assert!(e.contains("b_bad"), "{e}");
    let dx = gpu.tensor("dx_bad", &[4, 7]).unwrap();
    let e = mm::linear_backward_input(gpu, &y, &w, &dx).unwrap_err().to_string();
    assert!(e.contains("dx_bad"), "{e}");
    let dw = gpu.tensor("dw_bad", &[8, 6]).unwrap();
    let e = mm::linear_backward_weight(gpu, &x, &y, &dw, None).unwrap_err().to_string();
    assert!(e.contains("dw_bad"), "{e}");
    let c = gpu.tensor("c_bad", &[4, 4]).unwrap();
    let bm = gpu.tensor("bm", &[8, 5]).unwrap();
    let e = mm::matmul(gpu, &x, &bm, &c).unwrap_err().to_string();
    assert!(e.contains("c_bad"), "{e}");
}
