//! Batch norm 2d / 1d: GPU vs CPU reference (train and eval, forward and
//! backward), CPU backward vs finite differences, golden PyTorch values,
//! determinism, shape errors.

mod common;
use common::*;
use geoaware::gpu::{Gpu, Tensor};
use geoaware::ops::norm::{self as bn, cpu, BnCfg};

fn up(gpu: &Gpu, name: &str, shape: &[usize], v: &[f64]) -> Tensor {
    gpu.tensor_from(name, shape, &to32(v)).unwrap()
}

struct Setup {
    x: Vec<f64>,
    gamma: Vec<f64>,
    beta: Vec<f64>,
    rm: Vec<f64>,
    rv: Vec<f64>,
}

fn setup(seed: u64, numel: usize, c: usize) -> Setup {
    Setup {
        // Offset so the mean is far from 0 (exercises the shifted sums).
        x: rand_vec(seed, numel).iter().map(|v| 3.0 + 2.0 * v).collect(),
        gamma: rand_vec(seed + 1, c).iter().map(|v| 1.0 + 0.5 * v).collect(),
        beta: rand_vec(seed + 2, c),
        rm: rand_vec(seed + 3, c),
        rv: rand_vec(seed + 4, c).iter().map(|v| 1.0 + 0.5 * v).collect(),
    }
}

/// Train forward, eval forward, train backward, eval backward on `shape`,
/// plain and with the ReLU fused.
fn check_all(gpu: &Gpu, shape: &[usize]) {
    check_all_relu(gpu, shape, false);
    check_all_relu(gpu, shape, true);
}

fn relu(v: &[f64]) -> Vec<f64> {
    v.iter().map(|&z| z.max(0.0)).collect()
}

/// With `relu`: the CPU references of batch norm followed by ReLU. The
/// backward's mask is the GPU forward's (`y > 0`), so a `z` within rounding
/// of 0 cannot flip it, and the fused backward must reproduce it.
fn check_all_relu(gpu: &Gpu, shape: &[usize], relu_on: bool) {
    let (n, c) = (shape[0], shape[1]);
    let hw: usize = shape[2..].iter().product();
    let numel = n * c * hw;
    let s = setup(21, numel, c);
    let cfg = BnCfg { eps: 1e-3, momentum: 0.1, relu: relu_on };
    let act = |v: &[f64]| if relu_on { relu(v) } else { v.to_vec() };
    let tx = up(gpu, "x", shape, &s.x);
    let tg = up(gpu, "gamma", &[c], &s.gamma);
    let tb = up(gpu, "beta", &[c], &s.beta);
    let trm = up(gpu, "running_mean", &[c], &s.rm);
    let trv = up(gpu, "running_var", &[c], &s.rv);
    let tmean = gpu.tensor("mean", &[c]).unwrap();
    let trstd = gpu.tensor("rstd", &[c]).unwrap();
    let ty = gpu.tensor("y", shape).unwrap();
    let what = format!("{shape:?} relu {relu_on}");

    let plan = bn::batch_norm_forward_train(gpu, &tx, &tg, &tb, &trm, &trv, &tmean, &trstd, &ty, &cfg).unwrap();
    gpu.run(&plan).unwrap();
    let want = cpu::forward_train(&s.x, n, c, hw, &s.gamma, &s.beta, &s.rm, &s.rv, 1e-3, 0.1);
    let y_train = gpu.read(&ty).unwrap();
    assert_close(&format!("{what} y train"), &y_train, &act(&want.y), 1e-5, 1e-4);
    if relu_on {
        // Both signs occur, so the mask below is tested.
        assert!(y_train.contains(&0.0) && y_train.iter().any(|&v| v > 0.0), "{what}");
    }
    assert_close(&format!("{what} mean"), &gpu.read(&tmean).unwrap(), &want.mean, 1e-5, 1e-5);
    assert_close(&format!("{what} rstd"), &gpu.read(&trstd).unwrap(), &want.rstd, 1e-5, 1e-4);
    assert_close(&format!("{what} running_mean"), &gpu.read(&trm).unwrap(), &want.running_mean, 1e-5, 1e-5);
    assert_close(&format!("{what} running_var"), &gpu.read(&trv).unwrap(), &want.running_var, 1e-5, 1e-4);

    // Eval forward with the updated running statistics.
    let rm1 = to64(&gpu.read(&trm).unwrap());
    let rv1 = to64(&gpu.read(&trv).unwrap());
    gpu.run_kernel(&bn::batch_norm_forward_eval(gpu, &tx, &tg, &tb, &trm, &trv, &ty, &cfg).unwrap()).unwrap();
    let want_eval = cpu::forward_eval(&s.x, n, c, hw, &s.gamma, &s.beta, &rm1, &rv1, 1e-3);
    assert_close(&format!("{what} y eval"), &gpu.read(&ty).unwrap(), &act(&want_eval), 1e-5, 1e-5);

    // Train backward.
    let dy = rand_vec(31, numel);
    let tdy = up(gpu, "d_y", shape, &dy);
    let tdx = gpu.tensor("d_x", shape).unwrap();
    let tdg = up(gpu, "d_gamma", &[c], &vec![9.0; c]);
    let tdb = up(gpu, "d_beta", &[c], &vec![9.0; c]);
    let plan = bn::batch_norm_backward(gpu, &tx, &tdy, &tmean, &trstd, &tg, &tb, &tdx, &tdg, &tdb, &cfg).unwrap();
    gpu.run(&plan).unwrap();
    // The gradient reaching the batch norm's output through the ReLU.
    let dz: Vec<f64> = if relu_on {
        dy.iter().zip(&y_train).map(|(&d, &y)| if y > 0.0 { d } else { 0.0 }).collect()
    } else {
        dy.clone()
    };
    let (dx, dg, db) = cpu::backward_train(&s.x, &dz, n, c, hw, &s.gamma, 1e-3);
    assert_close(&format!("{what} d_x"), &gpu.read(&tdx).unwrap(), &dx, 1e-5, 1e-4);
    assert_close(&format!("{what} d_gamma"), &gpu.read(&tdg).unwrap(), &dg, 1e-4, 1e-4);
    assert_close(&format!("{what} d_beta"), &gpu.read(&tdb).unwrap(), &db, 1e-4, 1e-4);

    // Eval backward.
    gpu.run_kernel(&bn::batch_norm_backward_eval(gpu, &tdy, &tg, &trv, &tdx, &cfg).unwrap()).unwrap();
    let want = cpu::backward_eval(&dy, n, c, hw, &s.gamma, &rv1, 1e-3);
    assert_close(&format!("{what} d_x eval"), &gpu.read(&tdx).unwrap(), &want, 1e-6, 1e-5);
}

#[test]
fn batch_norm_2d_matches_cpu() {
    let Some(gpu) = gpu() else { return };
    check_all(gpu, &[3, 5, 7, 9]);
    // Many elements per channel: several partial sums per channel.
    check_all(gpu, &[3, 2, 37, 41]);
    // HW % 16 == 0 (the 16-elements-per-invocation plane kernels), with more
    // than one workgroup per plane (HW / 16 > 64), and HW = 72 (>= 64, not a
    // multiple of 16: the one-element plane kernels).
    check_all(gpu, &[2, 3, 40, 32]);
    check_all(gpu, &[3, 2, 8, 9]);
}

#[test]
fn batch_norm_1d_matches_cpu() {
    let Some(gpu) = gpu() else { return };
    check_all(gpu, &[3, 7]);
    check_all(gpu, &[300, 5]);
    check_all(gpu, &[4, 3, 5]); // [N, C, L]
}

#[test]
fn cpu_backward_matches_finite_differences() {
    let (n, c, hw) = (3, 2, 5);
    let s = setup(41, n * c * hw, c);
    let dy = rand_vec(42, n * c * hw);
    let eps = 1e-3;
    let fwd = |x: &[f64], g: &[f64], b: &[f64]| cpu::forward_train(x, n, c, hw, g, b, &s.rm, &s.rv, eps, 0.1).y;
    let (dx, dg, db) = cpu::backward_train(&s.x, &dy, n, c, hw, &s.gamma, eps);
    let h = 1e-6;
    let fd_x = finite_diff(&s.x, h, |x| dot(&fwd(x, &s.gamma, &s.beta), &dy));
    let fd_g = finite_diff(&s.gamma, h, |g| dot(&fwd(&s.x, g, &s.beta), &dy));
    let fd_b = finite_diff(&s.beta, h, |b| dot(&fwd(&s.x, &s.gamma, b), &dy));
    assert_close64("d_x vs fd", &dx, &fd_x, 1e-6, 1e-5);
    assert_close64("d_gamma vs fd", &dg, &fd_g, 1e-6, 1e-5);
    assert_close64("d_beta vs fd", &db, &fd_b, 1e-6, 1e-5);
    // Batch norm then ReLU (what the fused kernels are checked against): the
    // batch norm's backward of d_y masked by y > 0.
    let fwd_relu = |x: &[f64]| relu(&fwd(x, &s.gamma, &s.beta));
    let z = fwd(&s.x, &s.gamma, &s.beta);
    assert!(z.iter().any(|&v| v < 0.0) && z.iter().any(|&v| v > 0.0));
    let dz: Vec<f64> = dy.iter().zip(&z).map(|(&d, &z)| if z > 0.0 { d } else { 0.0 }).collect();
    let (dx_r, _, _) = cpu::backward_train(&s.x, &dz, n, c, hw, &s.gamma, eps);
    let fd_r = finite_diff(&s.x, h, |x| dot(&fwd_relu(x), &dy));
    assert_close64("relu d_x vs fd", &dx_r, &fd_r, 1e-6, 1e-5);
    // Eval mode: y is affine in x.
    let fd_e =
        finite_diff(&s.x, h, |x| dot(&cpu::forward_eval(x, n, c, hw, &s.gamma, &s.beta, &s.rm, &s.rv, eps), &dy));
    assert_close64("eval d_x vs fd", &cpu::backward_eval(&dy, n, c, hw, &s.gamma, &s.rv, eps), &fd_e, 1e-6, 1e-5);
}

// Golden values from tools/golden_dense.py (PyTorch 2.15, CPU):
//   x = torch.tensor([((i*7) % 13)/8 - 0.75 for i in range(24)]).reshape(2, 3, 2, 2)
//   bn = torch.nn.BatchNorm2d(3); bn.weight = [1.5, -0.5, 2.0]; bn.bias = [0.25, 0.0, -1.0]
//   bn.train(); y = bn(x)            -> BN2D_Y_TRAIN, bn.running_mean, bn.running_var
//   bn.eval();  bn(x)                -> BN2D_Y_EVAL
const BN2D_X: [f64; 24] = [
    -7.500000000e-01,
    1.250000000e-01,
    -6.250000000e-01,
    2.500000000e-01,
    -5.000000000e-01,
    3.750000000e-01,
    -3.750000000e-01,
    5.000000000e-01,
    -2.500000000e-01,
    6.250000000e-01,
    -1.250000000e-01,
    7.500000000e-01,
    0.000000000e+00,
    -7.500000000e-01,
    1.250000000e-01,
    -6.250000000e-01,
    2.500000000e-01,
    -5.000000000e-01,
    3.750000000e-01,
    -3.750000000e-01,
    5.000000000e-01,
    -2.500000000e-01,
    6.250000000e-01,
    -1.250000000e-01,
];
const BN2D_Y_TRAIN: [f64; 24] = [
    -1.450790405e+00,
    1.724018335e+00,
    -9.972463846e-01,
    2.177562475e+00,
    5.669301152e-01,
    -4.913394451e-01,
    4.157487750e-01,
    -6.425208449e-01,
    -3.267720461e+00,
    9.653578997e-01,
    -2.662994862e+00,
    1.570083380e+00,
    1.270474195e+00,
    -1.450790405e+00,
    1.724018335e+00,
    -9.972463846e-01,
    -3.401580751e-01,
    5.669301152e-01,
    -4.913394451e-01,
    4.157487750e-01,
    3.606324196e-01,
    -3.267720461e+00,
    9.653578997e-01,
    -2.662994862e+00,
];
const BN2D_RUNNING_MEAN: [f64; 3] = [-2.812500112e-02, -3.125000047e-03, 2.187499963e-02];
const BN2D_RUNNING_VAR: [f64; 3] = [9.195312262e-01, 9.195312262e-01, 9.195312262e-01];
const BN2D_Y_EVAL: [f64; 24] = [
    -8.791916370e-01,
    4.895254970e-01,
    -6.836606264e-01,
    6.850565672e-01,
    2.590786219e-01,
    -1.971604526e-01,
    1.939015985e-01,
    -2.623374462e-01,
    -1.567039967e+00,
    2.579162717e-01,
    -1.306331873e+00,
    5.186243057e-01,
    2.939944863e-01,
    -8.791916370e-01,
    4.895254970e-01,
    -6.836606264e-01,
    -1.319834441e-01,
    2.590786219e-01,
    -1.971604526e-01,
    1.939015985e-01,
    -2.791762352e-03,
    -1.567039967e+00,
    2.579162717e-01,
    -1.306331873e+00,
];

// x1 = torch.tensor([((i*7) % 13)/8 - 0.75 for i in range(12)]).reshape(4, 3) * 2
// bn1 = torch.nn.BatchNorm1d(3); bn1.weight = [0.5, 1.0, -2.0]; bn1.bias = [0.0, 0.5, 1.0]
// bn1.train(); bn1(x1) -> BN1D_Y_TRAIN, running stats; bn1.eval(); bn1(x1) -> BN1D_Y_EVAL
const BN1D_X: [f64; 12] = [
    -1.500000000e+00,
    2.500000000e-01,
    -1.250000000e+00,
    5.000000000e-01,
    -1.000000000e+00,
    7.500000000e-01,
    -7.500000000e-01,
    1.000000000e+00,
    -5.000000000e-01,
    1.250000000e+00,
    -2.500000000e-01,
    1.500000000e+00,
];
const BN1D_Y_TRAIN: [f64; 12] = [
    -6.437234879e-01,
    8.429939747e-01,
    3.574893951e+00,
    2.926015854e-01,
    -8.719757795e-01,
    -1.704063416e-01,
    -2.926015854e-01,
    1.871975780e+00,
    2.170406342e+00,
    6.437234879e-01,
    1.570060551e-01,
    -1.574893951e+00,
];
const BN1D_RUNNING_MEAN: [f64; 3] = [-1.250000019e-02, 0.000000000e+00, 1.250000019e-02];
const BN1D_RUNNING_VAR: [f64; 3] = [1.052083373e+00, 9.708333015e-01, 1.052083373e+00];
const BN1D_Y_EVAL: [f64; 12] = [
    -7.251031995e-01,
    7.537262440e-01,
    3.461694956e+00,
    2.498254776e-01,
    -5.149050951e-01,
    -4.380198419e-01,
    -3.595049381e-01,
    1.514905095e+00,
    1.999301910e+00,
    6.154237390e-01,
    2.462737262e-01,
    -1.900412798e+00,
];

#[allow(clippy::too_many_arguments)]
fn golden(
    gpu: &Gpu,
    shape: &[usize],
    x: &[f64],
    gamma: &[f64],
    beta: &[f64],
    y_train: &[f64],
    rm: &[f64],
    rv: &[f64],
    y_eval: &[f64],
) {
    let c = shape[1];
    let cfg = BnCfg::default();
    let tx = up(gpu, "x", shape, x);
    let tg = up(gpu, "gamma", &[c], gamma);
    let tb = up(gpu, "beta", &[c], beta);
    let trm = up(gpu, "running_mean", &[c], &vec![0.0; c]);
    let trv = up(gpu, "running_var", &[c], &vec![1.0; c]);
    let tmean = gpu.tensor("mean", &[c]).unwrap();
    let trstd = gpu.tensor("rstd", &[c]).unwrap();
    let ty = gpu.tensor("y", shape).unwrap();
    gpu.run(&bn::batch_norm_forward_train(gpu, &tx, &tg, &tb, &trm, &trv, &tmean, &trstd, &ty, &cfg).unwrap()).unwrap();
    assert_close("golden y train", &gpu.read(&ty).unwrap(), y_train, 1e-5, 1e-5);
    assert_close("golden running_mean", &gpu.read(&trm).unwrap(), rm, 1e-6, 1e-6);
    assert_close("golden running_var (unbiased)", &gpu.read(&trv).unwrap(), rv, 1e-6, 1e-6);
    gpu.run_kernel(&bn::batch_norm_forward_eval(gpu, &tx, &tg, &tb, &trm, &trv, &ty, &cfg).unwrap()).unwrap();
    assert_close("golden y eval", &gpu.read(&ty).unwrap(), y_eval, 1e-5, 1e-5);
}

#[test]
fn golden_pytorch_batch_norm_2d() {
    let Some(gpu) = gpu() else { return };
    golden(
        gpu,
        &[2, 3, 2, 2],
        &BN2D_X,
        &[1.5, -0.5, 2.0],
        &[0.25, 0.0, -1.0],
        &BN2D_Y_TRAIN,
        &BN2D_RUNNING_MEAN,
        &BN2D_RUNNING_VAR,
        &BN2D_Y_EVAL,
    );
}

#[test]
fn golden_pytorch_batch_norm_1d() {
    let Some(gpu) = gpu() else { return };
    golden(
        gpu,
        &[4, 3],
        &BN1D_X,
        &[0.5, 1.0, -2.0],
        &[0.0, 0.5, 1.0],
        &BN1D_Y_TRAIN,
        &BN1D_RUNNING_MEAN,
        &BN1D_RUNNING_VAR,
        &BN1D_Y_EVAL,
    );
}

#[test]
fn deterministic_run_to_run() {
    let Some(gpu) = gpu() else { return };
    let shape = [3, 4, 33, 17];
    let c = 4;
    let s = setup(51, 3 * 4 * 33 * 17, c);
    let tx = up(gpu, "x", &shape, &s.x);
    let tdy = up(gpu, "d_y", &shape, &rand_vec(52, 3 * 4 * 33 * 17));
    let tg = up(gpu, "gamma", &[c], &s.gamma);
    let tb = up(gpu, "beta", &[c], &s.beta);
    let ch = |n: &str| gpu.tensor(n, &[c]).unwrap();
    let (trm, trv, tmean, trstd, tdg, tdb) = (ch("rm"), ch("rv"), ch("mean"), ch("rstd"), ch("dg"), ch("db"));
    let ty = gpu.tensor("y", &shape).unwrap();
    let tdx = gpu.tensor("dx", &shape).unwrap();
    let mut plan =
        bn::batch_norm_forward_train(gpu, &tx, &tg, &tb, &trm, &trv, &tmean, &trstd, &ty, &BnCfg::default()).unwrap();
    let cfg = BnCfg::default();
    plan.extend(bn::batch_norm_backward(gpu, &tx, &tdy, &tmean, &trstd, &tg, &tb, &tdx, &tdg, &tdb, &cfg).unwrap());
    gpu.run(&plan).unwrap();
    let first = (gpu.read(&ty).unwrap(), gpu.read(&tdx).unwrap(), gpu.read(&tdg).unwrap());
    gpu.run(&plan).unwrap();
    assert_eq!(first, (gpu.read(&ty).unwrap(), gpu.read(&tdx).unwrap(), gpu.read(&tdg).unwrap()));
}

#[test]
fn shape_mismatch_is_an_error_naming_the_tensor() {
    let Some(gpu) = gpu() else { return };
    let x = gpu.tensor("x", &[2, 3, 4, 4]).unwrap();
    let y = gpu.tensor("y", &[2, 3, 4, 4]).unwrap();
    let ok = gpu.tensor("ok", &[3]).unwrap();
    let bad = gpu.tensor("gamma_bad", &[4]).unwrap();
    let cfg = BnCfg::default();
    let e = bn::batch_norm_forward_train(gpu, &x, &bad, &ok, &ok, &ok, &ok, &ok, &y, &cfg).unwrap_err().to_string();
    assert!(e.contains("gamma_bad"), "{e}");
    let y_bad = gpu.tensor("y_bad", &[2, 3, 4, 5]).unwrap();
    let e = bn::batch_norm_forward_eval(gpu, &x, &ok, &ok, &ok, &ok, &y_bad, &cfg).unwrap_err().to_string();
    assert!(e.contains("y_bad"), "{e}");
    let dx_bad = gpu.tensor("dx_bad", &[2, 3, 4, 3]).unwrap();
    let e = bn::batch_norm_backward(gpu, &x, &y, &ok, &ok, &ok, &ok, &dx_bad, &ok, &ok, &cfg).unwrap_err().to_string();
    assert!(e.contains("dx_bad"), "{e}");
    let e = bn::batch_norm_backward(gpu, &x, &y, &ok, &ok, &ok, &bad, &y, &ok, &ok, &cfg).unwrap_err().to_string();
    assert!(e.contains("gamma_bad"), "{e}");
    let x1 = gpu.tensor("x_1d_bad", &[5]).unwrap();
    let e = bn::batch_norm_backward_eval(gpu, &x1, &ok, &ok, &x1, &cfg).unwrap_err().to_string();
    assert!(e.contains("x_1d_bad"), "{e}");
}

/// `nn::BnRecalibration`: a training-mode plan with `bn_momentum = 1` leaves
/// each batch's statistics in the running buffers; the recalibration writes
/// the plain average of the batch means and of the unbiased batch variances
/// (CPU reference), where the layer's own momentum (0.1) would have weighted
/// the last batches.
#[test]
fn recalibration_averages_the_batch_statistics() {
    use geoaware::nn::layers::BatchNorm;
    use geoaware::nn::{BnRecalibration, Ctx, Layer, ParamSet, Params};
    let Some(gpu) = gpu() else { return };
    let (n, c, hw) = (4, 3, 10);
    let shape = [n, c, 2, 5];
    let run = |momentum: Option<f32>| {
        let mut ps = ParamSet::new();
        let mut layer = BatchNorm::new(&mut ps, "bn", c);
        let params = Params::allocate(gpu, ps, 1).unwrap();
        let x = gpu.tensor("x", &shape).unwrap();
        let mut ctx = Ctx::new(gpu, &params, true);
        ctx.bn_momentum = momentum;
        layer.forward(&mut ctx, &x).unwrap();
        let mut recal = BnRecalibration::new(std::mem::take(&mut ctx.bn_records));
        let mut batches = Vec::new();
        for k in 0..5u64 {
            // A different offset per batch and channel, so that the batches' statistics differ.
            let v: Vec<f64> = rand_vec(70 + k, n * c * hw)
                .iter()
                .enumerate()
                .map(|(i, r)| (k as f64 + (i / hw % c) as f64) + (1.0 + k as f64) * r)
                .collect();
            gpu.write(&x, &to32(&v)).unwrap();
            gpu.run(&ctx.fwd).unwrap();
            recal.add(gpu, &params).unwrap();
            batches.push(v);
        }
        (recal.finish(gpu, &params).unwrap(), batches)
    };
    let (stats, batches) = run(Some(1.0));
    // CPU: per batch and channel the mean and the unbiased variance, averaged over the batches.
    let (mut want_m, mut want_v) = (vec![0.0; c], vec![0.0; c]);
    for v in &batches {
        for ch in 0..c {
            let vals: Vec<f64> = (0..n).flat_map(|i| (0..hw).map(move |j| v[(i * c + ch) * hw + j])).collect();
            let m = vals.iter().sum::<f64>() / vals.len() as f64;
            let var = vals.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (vals.len() - 1) as f64;
            want_m[ch] += m / batches.len() as f64;
            want_v[ch] += var / batches.len() as f64;
        }
    }
    assert_eq!(stats.len(), 2);
    assert_eq!((stats[0].0.as_str(), stats[1].0.as_str()), ("bn.running_mean", "bn.running_var"));
    for ch in 0..c {
        assert!((stats[0].1[ch] as f64 - want_m[ch]).abs() < 1e-4, "mean {ch}: {:?} vs {want_m:?}", stats[0].1);
        assert!((stats[1].1[ch] as f64 - want_v[ch]).abs() < 1e-3, "var {ch}: {:?} vs {want_v:?}", stats[1].1);
    }
    // Control: with the layer's own momentum the buffers hold a running
    // average, far from the plain average (so the check above can fail).
    let (ema, _) = run(None);
    let off = (0..c).map(|ch| (ema[0].1[ch] as f64 - want_m[ch]).abs()).fold(0.0, f64::max);
    assert!(off > 0.5, "the momentum-0.1 buffers are {off} from the average");
}

/// `BatchNorm::with_relu` (the fused passes) gives bit for bit what
/// `BatchNorm` then `Relu` gives, in training and inference mode, forward and
/// backward (`d_x`, `d_gamma`, `d_beta`).
#[test]
fn fused_relu_layer_equals_batch_norm_then_relu() {
    use geoaware::nn::layers::{BatchNorm, Relu, Sequential};
    use geoaware::nn::{Ctx, Layer, ParamSet, Params};
    let Some(gpu) = gpu() else { return };
    let shape = [2, 3, 8, 8];
    let numel = 2 * 3 * 8 * 8;
    for train in [true, false] {
        let mut results = Vec::new();
        for fused in [false, true] {
            let mut ps = ParamSet::new();
            let bn = BatchNorm::new(&mut ps, "bn", 3);
            let (gamma, beta) = (bn.gamma, bn.beta);
            let mut seq = Sequential::new();
            if fused {
                seq.push(bn.with_relu());
            } else {
                seq.push(bn).push(Relu::new("relu"));
            }
            let params = Params::allocate(gpu, ps, 3).unwrap();
            let x = up(gpu, "x", &shape, &rand_vec(61, numel));
            let d_y = up(gpu, "d_y", &shape, &rand_vec(62, numel));
            let mut ctx = Ctx::new(gpu, &params, train);
            let y = seq.forward(&mut ctx, &x).unwrap();
            let d_x = seq.backward(&mut ctx, &d_y).unwrap();
            gpu.run(&ctx.fwd).unwrap();
            gpu.run(&ctx.bwd).unwrap();
            let y = gpu.read(&y).unwrap();
            assert!(y.contains(&0.0) && y.iter().any(|&v| v > 0.0), "train {train}");
            let grads = (gpu.read(params.grad(gamma)).unwrap(), gpu.read(params.grad(beta)).unwrap());
            results.push((y, gpu.read(&d_x).unwrap(), grads));
        }
        assert_eq!(results[0], results[1], "train {train}");
    }
}

/// `conv2d_forward_bn_stats` then `batch_norm_forward_train_partials`: the
/// batch statistics written by the convolution's own kernel (one part per
/// 8 x 8 tile) give the CPU reference's output, mean, rstd and running
/// statistics, on tiles cut by the image's bottom row (h % 8 != 0) and right
/// edge (w % 8 == 4), with one and two output channels a lane (o <= 8, o > 8,
/// a partial second block), and a mean far from 0 (outputs about 50 +- 1).
/// The subgroup family writes them; the plain family returns none and its
/// plan is the plain forward (then the batch norm's own pass runs). An input
/// of zeros (a layer after dead ReLUs) gives each channel its bias exactly,
/// and the batch norm then gives beta exactly, as its own pass does.
#[test]
fn conv_tile_statistics_match_cpu() {
    use geoaware::ops::conv::{self, Conv2dCfg};
    let cfg3 = Conv2dCfg { stride: 1, pad: 1 };
    for (family, gpu) in gpus() {
        // (n, c, h, w, o, bias)
        for &(n, c, h, w, o, bias) in &[
            (2, 3, 12, 12, 8, true),
            (3, 5, 8, 20, 20, true),
            (1, 4, 9, 4, 16, false),
            (2, 8, 16, 16, 24, true),
            (2, 3, 12, 12, 20, true),
        ] {
            let zeros = o == 20 && h == 12;
            let what = format!("{family} n{n} c{c} {h}x{w} o{o} bias {bias}");
            let xs = [n, c, h, w];
            let ws = [o, c, 3, 3];
            let xv = rand_vec(71, n * c * h * w);
            let wv: Vec<f64> = rand_vec(72, o * c * 9).iter().map(|v| 0.3 * v).collect();
            // The bias (or, without one, an input offset) puts the mean near 50.
            let bv: Vec<f64> = rand_vec(73, o).iter().map(|v| 50.0 + v).collect();
            let xv: Vec<f64> = if zeros {
                vec![0.0; xv.len()]
            } else if bias {
                xv
            } else {
                xv.iter().map(|v| v + 20.0).collect()
            };
            let yv = conv::cpu::conv2d_forward(&xv, xs, &wv, ws, bias.then_some(&bv[..]), cfg3);
            let s = setup(74, n * o * h * w, o);
            let want = cpu::forward_train(&yv, n, o, h * w, &s.gamma, &s.beta, &s.rm, &s.rv, 1e-3, 0.1);

            let tx = up(gpu, "x", &xs, &xv);
            let tw = up(gpu, "w", &ws, &wv);
            let tbias = up(gpu, "b", &[o], &bv);
            let ty = gpu.tensor("y", &[n, o, h, w]).unwrap();
            let (plan, stats) =
                conv::conv2d_forward_bn_stats(gpu, &tx, &tw, bias.then_some(&tbias), &ty, cfg3).unwrap();
            gpu.run(&plan).unwrap();
            assert_close(&format!("{what} conv"), &gpu.read(&ty).unwrap(), &yv, 1e-4, 1e-5);
            let Some(stats) = stats else {
                assert_eq!(family, "plain", "{what}: the subgroup family writes the statistics");
                continue;
            };
            assert_eq!(family, "subgroup", "{what}");
            assert_eq!(stats.parts, n * h.div_ceil(8) * w.div_ceil(8), "{what}");
            let tg = up(gpu, "gamma", &[o], &s.gamma);
            let tb = up(gpu, "beta", &[o], &s.beta);
            let trm = up(gpu, "running_mean", &[o], &s.rm);
            let trv = up(gpu, "running_var", &[o], &s.rv);
            let tmean = gpu.tensor("mean", &[o]).unwrap();
            let trstd = gpu.tensor("rstd", &[o]).unwrap();
            let tz = gpu.tensor("z", &[n, o, h, w]).unwrap();
            let cfg = BnCfg { eps: 1e-3, momentum: 0.1, relu: false };
            let plan = bn::batch_norm_forward_train_partials(
                gpu, &ty, &stats, &tg, &tb, &trm, &trv, &tmean, &trstd, &tz, &cfg,
            )
            .unwrap();
            gpu.run(&plan).unwrap();
            // The counts sum to each channel's elements.
            let parts = gpu.read(&stats.tensor).unwrap();
            for ch in 0..o {
                let count: f32 = (0..stats.parts).map(|q| parts[(ch * stats.parts + q) * bn::PARTIAL_LEN]).sum();
                assert_eq!(count as usize, n * h * w, "{what} channel {ch}");
            }
            if zeros {
                let (tz, mean) = (gpu.read(&tz).unwrap(), gpu.read(&tmean).unwrap());
                for ch in 0..o {
                    assert_eq!(mean[ch], bv[ch] as f32, "{what}: channel {ch}'s mean is its bias");
                    let plane = &tz[ch * h * w..(ch + 1) * h * w];
                    assert!(plane.iter().all(|&v| v == s.beta[ch] as f32), "{what}: channel {ch} is beta");
                }
            }
            assert_close(&format!("{what} y"), &gpu.read(&tz).unwrap(), &want.y, 1e-4, 1e-4);
            assert_close(&format!("{what} mean"), &gpu.read(&tmean).unwrap(), &want.mean, 1e-4, 1e-6);
            assert_close(&format!("{what} rstd"), &gpu.read(&trstd).unwrap(), &want.rstd, 1e-5, 1e-4);
            assert_close(&format!("{what} running_mean"), &gpu.read(&trm).unwrap(), &want.running_mean, 1e-4, 1e-6);
            assert_close(&format!("{what} running_var"), &gpu.read(&trv).unwrap(), &want.running_var, 1e-5, 1e-4);
        }
    }
}

/// Partial statistics of another tensor, or of the wrong size, are refused
/// with an error naming both tensors.
#[test]
fn partial_statistics_of_another_tensor_are_refused() {
    use geoaware::ops::norm::BnPartials;
    let Some(gpu) = gpu() else { return };
    let x = gpu.tensor("x", &[2, 3, 4, 4]).unwrap();
    let other = gpu.tensor("other", &[2, 3, 4, 4]).unwrap();
    let c1 = |name: &str| gpu.tensor(name, &[3]).unwrap();
    let (g, b, rm, rv, m, r) = (c1("g"), c1("b"), c1("rm"), c1("rv"), c1("m"), c1("r"));
    let y = gpu.tensor("y", &[2, 3, 4, 4]).unwrap();
    let cfg = BnCfg::default();
    let wrong_of = BnPartials { of: other.clone(), tensor: gpu.tensor("st", &[3 * 2 * 4]).unwrap(), parts: 2 };
    let e = bn::batch_norm_forward_train_partials(gpu, &x, &wrong_of, &g, &b, &rm, &rv, &m, &r, &y, &cfg)
        .err()
        .expect("statistics of another tensor");
    assert!(e.to_string().contains("'other'") && e.to_string().contains("'x'"), "{e}");
    let wrong_size = BnPartials { of: x.clone(), tensor: gpu.tensor("st", &[3 * 2 * 2]).unwrap(), parts: 2 };
    let e = bn::batch_norm_forward_train_partials(gpu, &x, &wrong_size, &g, &b, &rm, &rv, &m, &r, &y, &cfg)
        .err()
        .expect("statistics of the wrong size");
    assert!(e.to_string().contains("'st'") && e.to_string().contains("[24]"), "{e}");
}
