//! Dense products: GPU (tiled and general paths, split-K) vs the CPU
//! reference, CPU backward vs finite differences, determinism, shape errors.

mod common;
use common::*;
use geoaware::gpu::{Gpu, Plan, Step, Tensor};
use geoaware::ops::matmul::{self as mm, cpu, MmOptions, MmPath, MmTuning};

const TOL: f64 = 2e-5;

fn up(gpu: &Gpu, name: &str, shape: &[usize], v: &[f64]) -> Tensor {
    gpu.tensor_from(name, shape, &to32(v)).unwrap()
}

fn general() -> MmOptions {
    MmOptions { path: MmPath::General, ..Default::default() }
}

fn split(path: MmPath, splits: u32, wg: u32) -> MmOptions {
    let tuning = MmTuning { splits: Some(splits), wg, ..Default::default() };
    MmOptions { path, tuning }
}

/// Options every forward/backward case runs with: default, the plain tiled
/// kernel with forced split-K (uneven last split, small workgroups), the
/// subgroup twin (when the adapter has usable subgroups) with and without
/// split-K, and the general path.
fn variants(gpu: &Gpu) -> Vec<(&'static str, MmOptions)> {
    let mut v = vec![
        ("auto", MmOptions::default()),
        ("tiled", MmOptions { path: MmPath::Tiled, ..Default::default() }),
        ("split3", split(MmPath::Tiled, 3, 16)),
        ("split5 wg4", split(MmPath::Tiled, 5, 4)),
        ("general", general()),
    ];
    if gpu.caps.subgroups_usable() {
        v.push(("subgroup", MmOptions { path: MmPath::Subgroup, ..Default::default() }));
        v.push(("subgroup split3", split(MmPath::Subgroup, 3, 16)));
    } else if std::env::var("REQUIRE_SUBGROUPS").as_deref() == Ok("1") {
        panic!("REQUIRE_SUBGROUPS=1 but the adapter has no usable subgroups");
    }
    v
}

/// Kernel labels of a plan.
fn labels(p: &Plan) -> Vec<String> {
    p.steps.iter().filter_map(|s| if let Step::Kernel(k) = s { Some(k.label.clone()) } else { None }).collect()
}

fn run(gpu: &Gpu, p: &Plan) {
    gpu.run(p).unwrap();
}

// Shapes: (M, K, N), none a multiple of the 8 x 8 tile everywhere. With K, N
// multiples of 4 the forward and input backward are tiled, with M, K, N
// multiples of 4 the weight backward too; (20, 8, 4) puts the lanes on rows.
// (6, 16, 10) tiles only the forward (B^T with N % 4 != 0: partial planes);
// (3, 7, 5) is general everywhere.
// (40, 24, 68) and (37, 20, 44) span several workgroups of the subgroup kernel
// with lanes on rows (32 rows x 32 columns each) in both directions; the
// others (fewer than 32 rows of C) run its lanes-on-columns twins (16 rows x
// 64 columns per workgroup above 8 rows, 8 x 64 up to 8): partial row blocks
// everywhere, and A read transposed in the weight backward of (12, 44, 20)
// (C = d_w has N = 20 rows: the 16-row kernel) and (20, 8, 4) (4 rows: the
// 8-row kernel).
// The next four fill whole row and column blocks of the subgroup kernels
// somewhere (their FULL_ROWS / FULL_COLS stores, without bounds checks):
// (64, 20, 64) both in the forward (lanes on rows), rows only in the input
// backward; (16, 12, 64) both in the forward with the bias added in the
// kernel (lanes on columns, one split), rows only in the input backward;
// (32, 8, 20) rows only; (8, 16, 128) columns only in the forward and rows
// only in the weight backward (128 rows of d_w). (12, 20, 8) reads A
// transposed in the 8-row lanes-on-columns kernel with all 8 rows present
// (C = d_w has 8 rows; the shapes above with fewer than 32 rows of d_w run
// the 16-row kernel, or have 4 rows). The lanes-on-rows kernel walks column
// blocks first when inner <= 64 (every shape above with >= 32 rows of C);
// (40, 72, 36) walks row blocks first in the forward (inner 72, 2 x 2 blocks).
const SHAPES: &[(usize, usize, usize)] = &[
    (5, 12, 20),
    (3, 36, 12),
    (12, 44, 20),
    (20, 8, 4),
    (3, 7, 5),
    (6, 16, 10),
    (40, 24, 68),
    (37, 20, 44),
    (64, 20, 64),
    (16, 12, 64),
    (32, 8, 20),
    (8, 16, 128),
    (12, 20, 8),
    (40, 72, 36),
];

/// Whether the auto plan of each product (fwd, bwd_in, bwd_w, matmul) is tiled.
fn expect_tiled(m: usize, k: usize, n: usize) -> [bool; 4] {
    [k % 4 == 0, k % 4 == 0 && n % 4 == 0, m % 4 == 0 && k % 4 == 0 && n % 4 == 0, k % 4 == 0 && n % 4 == 0]
}

fn check_path(what: &str, p: &Plan, name: &str, tiled: bool) {
    let l = labels(p);
    let sg = |s: &String| s.contains(".sg(") || s.contains(".sg_cols(") || s.contains(".sg_cols16(");
    let is_tiled = l.iter().any(|s| s.contains(".tile(") || sg(s));
    if name.starts_with("subgroup") {
        assert_eq!(l.iter().any(sg), tiled, "{what} {name}: {l:?}");
    } else if name == "tiled" || name.starts_with("split") {
        assert!(!l.iter().any(sg), "{what} {name}: {l:?}");
    }
    if name == "general" {
        assert!(!is_tiled, "{what} {name}: {l:?}");
    } else {
        assert_eq!(is_tiled, tiled, "{what} {name}: {l:?}");
    }
}

#[test]
fn linear_forward_matches_cpu() {
    let Some(gpu) = gpu() else { return };
    for &(m, k, n) in SHAPES {
        let x = rand_vec(1, m * k);
        let w = rand_vec(2, n * k);
        let b = rand_vec(3, n);
        let (tx, tw, tb) = (up(gpu, "x", &[m, k], &x), up(gpu, "w", &[n, k], &w), up(gpu, "b", &[n], &b));
        let ty = gpu.tensor("y", &[m, n]).unwrap();
        for (name, opt) in variants(gpu) {
            for bias in [true, false] {
                let p = mm::linear_forward_with(gpu, &tx, &tw, bias.then_some(&tb), &ty, &opt).unwrap();
                check_path("fwd", &p, name, expect_tiled(m, k, n)[0]);
                run(gpu, &p);
                let want = cpu::linear_forward(&x, &w, bias.then_some(&b[..]), m, k, n);
                assert_close(&format!("y {m}x{k}x{n} {name} bias={bias}"), &gpu.read(&ty).unwrap(), &want, TOL, TOL);
            }
        }
    }
}

/// The shapes the fused epilogues run on: one of each kernel and layout
/// (lanes on columns with 8 and 16 rows, lanes on rows walking columns first
/// and rows first, partial planes, the general kernel), to keep the number of
/// pipelines the tests compile down.
const EPILOGUE_SHAPES: &[(usize, usize, usize)] =
    &[(5, 12, 20), (12, 44, 20), (40, 24, 68), (40, 72, 36), (6, 16, 10), (3, 7, 5)];

/// The ReLU6 fused into the forward (`linear_forward_relu6`): on every path, in the
/// kernel that writes y (the product itself, or mm_reduce after split-K).
/// Inputs scaled so that outputs fall below 0 and above 6 in every shape.
#[test]
fn linear_forward_relu6_matches_cpu() {
    let Some(gpu) = gpu() else { return };
    for &(m, k, n) in EPILOGUE_SHAPES {
        let x: Vec<f64> = rand_vec(11, m * k).iter().map(|v| 6.0 * v).collect();
        let w = rand_vec(12, n * k);
        let b: Vec<f64> = rand_vec(13, n).iter().map(|v| 3.0 + 4.0 * v).collect();
        let (tx, tw, tb) = (up(gpu, "x", &[m, k], &x), up(gpu, "w", &[n, k], &w), up(gpu, "b", &[n], &b));
        let ty = gpu.tensor("y", &[m, n]).unwrap();
        let pre = cpu::linear_forward(&x, &w, Some(&b), m, k, n);
        assert!(pre.iter().any(|&v| v < 0.0) && pre.iter().any(|&v| v > 6.0), "{m}x{k}x{n}: no value clamped");
        let want: Vec<f64> = pre.iter().map(|v| v.clamp(0.0, 6.0)).collect();
        for (name, opt) in variants(gpu) {
            let p = mm::linear_forward_relu6_with(gpu, &tx, &tw, Some(&tb), &ty, &opt).unwrap();
            check_path("fwd relu6", &p, name, expect_tiled(m, k, n)[0]);
            run(gpu, &p);
            assert_close(&format!("relu6 y {m}x{k}x{n} {name}"), &gpu.read(&ty).unwrap(), &want, TOL, TOL);
        }
        run(gpu, &mm::linear_forward_relu6(gpu, &tx, &tw, Some(&tb), &ty).unwrap());
        assert_close(&format!("linear_forward_relu6 {m}x{k}x{n}"), &gpu.read(&ty).unwrap(), &want, TOL, TOL);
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
        for (name, opt) in variants(gpu) {
            gpu.write(&tdx, &vec![7.0; m * k]).unwrap(); // overwritten, not accumulated
            let p = mm::linear_backward_input_with(gpu, &tdy, &tw, &tdx, &opt).unwrap();
            check_path("bwd_in", &p, name, expect_tiled(m, k, n)[1]);
            run(gpu, &p);
            assert_close(&format!("dx {m}x{k}x{n} {name}"), &gpu.read(&tdx).unwrap(), &want, TOL, TOL);
        }
    }
}

/// The backward of a ReLU6 before the layer fused into the input gradient
/// (`linear_backward_input_relu6`): d_x = (d_y w) [0 < m < 6] on every path
/// (the mask in the product's stores, in mm_reduce after split-K, in the
/// general kernel). m cycles through -1, 0, 3, 6 and 7.5, so both edges of
/// the mask (0 and 6 are masked) and both sides of it occur in every shape.
#[test]
fn linear_backward_input_relu6_matches_cpu() {
    let Some(gpu) = gpu() else { return };
    for &(m, k, n) in EPILOGUE_SHAPES {
        let dy = rand_vec(14, m * n);
        let w = rand_vec(15, n * k);
        let mk: Vec<f64> = (0..m * k).map(|i| [-1.0, 0.0, 3.0, 6.0, 7.5][(i * 7 + i / k) % 5]).collect();
        let (tdy, tw, tm) = (up(gpu, "dy", &[m, n], &dy), up(gpu, "w", &[n, k], &w), up(gpu, "m", &[m, k], &mk));
        let tdx = gpu.tensor("dx", &[m, k]).unwrap();
        let full = cpu::linear_backward_input(&dy, &w, m, k, n);
        let want: Vec<f64> = full.iter().zip(&mk).map(|(&d, &v)| if v > 0.0 && v < 6.0 { d } else { 0.0 }).collect();
        for (name, opt) in variants(gpu) {
            gpu.write(&tdx, &vec![7.0; m * k]).unwrap();
            let p = mm::linear_backward_input_relu6_with(gpu, &tdy, &tw, &tdx, &tm, &opt).unwrap();
            check_path("bwd_in relu6", &p, name, expect_tiled(m, k, n)[1]);
            run(gpu, &p);
            assert_close(&format!("masked dx {m}x{k}x{n} {name}"), &gpu.read(&tdx).unwrap(), &want, TOL, TOL);
        }
    }
    let (tdy, tw) = (gpu.tensor("dy", &[4, 8]).unwrap(), gpu.tensor("w", &[8, 4]).unwrap());
    let (tdx, bad) = (gpu.tensor("dx", &[4, 4]).unwrap(), gpu.tensor("m_bad", &[4, 5]).unwrap());
    let e = mm::linear_backward_input_relu6(gpu, &tdy, &tw, &tdx, &bad).unwrap_err().to_string();
    assert!(e.contains("m_bad"), "{e}");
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
        for (name, opt) in variants(gpu) {
            gpu.write(&tdw, &vec![7.0; n * k]).unwrap();
            gpu.write(&tdb, &vec![7.0; n]).unwrap();
            let p = mm::linear_backward_weight_with(gpu, &tx, &tdy, &tdw, Some(&tdb), &opt).unwrap();
            check_path("bwd_w", &p, name, expect_tiled(m, k, n)[2]);
            run(gpu, &p);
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
        for (name, opt) in variants(gpu) {
            let p = mm::matmul_with(gpu, &ta, &tb, &tc, &opt).unwrap();
            check_path("matmul", &p, name, expect_tiled(m, k, n)[3]);
            run(gpu, &p);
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
    for (family, gpu) in gpus() {
        // Long inner dimension, small output: the auto plan splits K.
        let (m, k, n) = (4, 4100, 12);
        let kernel = if family == "subgroup" { ".sg_cols(" } else { ".tile(" };
        let x = rand_vec(16, m * k);
        let w = rand_vec(17, n * k);
        let (tx, tw) = (up(gpu, "x", &[m, k], &x), up(gpu, "w", &[n, k], &w));
        let ty = gpu.tensor("y", &[m, n]).unwrap();
        let p = mm::linear_forward(gpu, &tx, &tw, None, &ty).unwrap();
        let l = labels(&p);
        assert!(
            l.len() == 2 && l[0].contains(kernel) && l[1].contains(".reduce("),
            "{family}: expected {kernel} and reduce: {l:?}"
        );
        run(gpu, &p);
        let first = gpu.read(&ty).unwrap();
        for _ in 0..3 {
            run(gpu, &p);
            assert_eq!(gpu.read(&ty).unwrap(), first, "results differ run to run");
        }
        assert_close("y large K", &first, &cpu::linear_forward(&x, &w, None, m, k, n), 2e-4, 2e-4);
    }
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

#[test]
fn subgroup_family_picks_its_kernel_by_the_rows_of_c() {
    for (family, gpu) in gpus() {
        if family != "subgroup" {
            continue;
        }
        // C = y[m, 64]: lanes on columns with 8 rows a workgroup up to 8 rows,
        // 16 rows a workgroup below 4 L (L: the workgroup's lanes, the
        // adapter's subgroup size; 32 rows at lavapipe's 8), lanes on rows from 4 L.
        let rows = 4 * gpu.caps.subgroup_lanes() as usize;
        for (m, kernel) in [
            (3, ".sg_cols("),
            (8, ".sg_cols("),
            (9, ".sg_cols16("),
            (16, ".sg_cols16("),
            (rows - 1, ".sg_cols16("),
            (rows, ".sg("),
        ] {
            let x = rand_vec(m as u64, m * 8);
            let w = rand_vec(5, 64 * 8);
            let (tx, tw) = (up(gpu, "x", &[m, 8], &x), up(gpu, "w", &[64, 8], &w));
            let ty = gpu.tensor("y", &[m, 64]).unwrap();
            let p = mm::linear_forward(gpu, &tx, &tw, None, &ty).unwrap();
            let l = labels(&p);
            assert!(l.len() == 1 && l[0].contains(kernel), "m = {m}: expected {kernel}: {l:?}");
            run(gpu, &p);
            assert_close("forward", &gpu.read(&ty).unwrap(), &cpu::linear_forward(&x, &w, None, m, 8, 64), TOL, TOL);
        }
    }
}

#[test]
fn lanes_on_rows_kernel_orders_its_blocks_by_the_inner_length() {
    for (family, gpu) in gpus() {
        if family != "subgroup" {
            continue;
        }
        // y[m, n] = x[m, k] w^T: 2 row blocks of 4 L rows (40 rows at
        // lavapipe's 8 lanes), 2 or 3 column blocks.
        let m = 5 * gpu.caps.subgroup_lanes() as usize;
        for (k, n, cols_first) in [(24, 68, true), (64, 36, true), (68, 36, false), (72, 68, false)] {
            let x = rand_vec(k as u64, m * k);
            let w = rand_vec(n as u64, n * k);
            let (tx, tw) = (up(gpu, "x", &[m, k], &x), up(gpu, "w", &[n, k], &w));
            let ty = gpu.tensor("y", &[m, n]).unwrap();
            let p = mm::linear_forward(gpu, &tx, &tw, None, &ty).unwrap();
            let l = labels(&p);
            assert!(l.len() == 1 && l[0].contains(".sg("), "k = {k}: {l:?}");
            assert_eq!(l[0].contains("cols first"), cols_first, "k = {k}: {l:?}");
            run(gpu, &p);
            assert_close(
                &format!("forward k = {k}"),
                &gpu.read(&ty).unwrap(),
                &cpu::linear_forward(&x, &w, None, m, k, n),
                TOL,
                TOL,
            );
        }
    }
}
