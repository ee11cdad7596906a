//! Element-wise kernels: GPU vs CPU reference, backward vs finite differences.

mod common;
use common::*;
use geoaware::ops::elementwise as ew;

// 1000 is not a multiple of the workgroup size (256).
const N: usize = 1000;

#[test]
fn relu_forward_matches_cpu() {
    let Some(gpu) = gpu() else { return };
    let x = rand_vec(1, N);
    let tx = gpu.tensor_from("x", &[N], &to32(&x)).unwrap();
    let ty = gpu.tensor("y", &[N]).unwrap();
    gpu.run_kernel(&ew::relu_forward(gpu, &tx, &ty).unwrap()).unwrap();
    assert_close("relu y", &gpu.read(&ty).unwrap(), &ew::cpu::relu_forward(&x), 0.0, 0.0);
}

#[test]
fn relu_backward_matches_cpu_and_finite_differences() {
    let Some(gpu) = gpu() else { return };
    let x = rand_vec(2, N);
    let dy = rand_vec(3, N);
    let y = ew::cpu::relu_forward(&x);
    let ty = gpu.tensor_from("y", &[N], &to32(&y)).unwrap();
    let tdy = gpu.tensor_from("dy", &[N], &to32(&dy)).unwrap();
    let tdx = gpu.tensor("dx", &[N]).unwrap();
    gpu.run_kernel(&ew::relu_backward(gpu, &ty, &tdy, &tdx).unwrap()).unwrap();
    let want = ew::cpu::relu_backward(&y, &dy);
    assert_close("relu dx", &gpu.read(&tdx).unwrap(), &want, 0.0, 0.0);
    // Finite differences away from the kink.
    let fd = finite_diff(&x, 1e-6, |x| dot(&ew::cpu::relu_forward(x), &dy));
    assert_close64("relu dx vs fd", &want, &fd, 1e-6, 1e-6);
}

#[test]
fn shape_mismatch_is_an_error_naming_the_tensor() {
    let Some(gpu) = gpu() else { return };
    let tx = gpu.tensor("x", &[10]).unwrap();
    let ty = gpu.tensor("y_short", &[9]).unwrap();
    let e = ew::relu_forward(gpu, &tx, &ty).unwrap_err().to_string();
    assert!(e.contains("y_short"), "{e}");
}
