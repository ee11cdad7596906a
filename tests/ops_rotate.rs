//! Latent rotation of points: GPU vs CPU, backward vs finite differences,
//! the SPEC's formulas (y = P R^T, dP = dY R) on a known rotation.

mod common;
use common::*;
use geoaware::gpu::{Gpu, Tensor};
use geoaware::ops::rotate::{self, cpu};

fn up(gpu: &Gpu, name: &str, shape: &[usize], v: &[f64]) -> Tensor {
    gpu.tensor_from(name, shape, &to32(v)).unwrap()
}

/// A proper rotation from three angles (row-major 3x3).
fn rotation(a: f64, b: f64, c: f64) -> Vec<f64> {
    let rz = [[a.cos(), -a.sin(), 0.0], [a.sin(), a.cos(), 0.0], [0.0, 0.0, 1.0]];
    let ry = [[b.cos(), 0.0, b.sin()], [0.0, 1.0, 0.0], [-b.sin(), 0.0, b.cos()]];
    let rx = [[1.0, 0.0, 0.0], [0.0, c.cos(), -c.sin()], [0.0, c.sin(), c.cos()]];
    let mul = |p: [[f64; 3]; 3], q: [[f64; 3]; 3]| {
        let mut r = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                r[i][j] = (0..3).map(|k| p[i][k] * q[k][j]).sum();
            }
        }
        r
    };
    mul(mul(rz, ry), rx).iter().flatten().map(|&v| v as f32 as f64).collect()
}

#[test]
fn rotate_matches_cpu_and_finite_differences() {
    let Some(gpu) = gpu() else { return };
    let (b, np) = (3, 201); // 603 points: not a multiple of the workgroup
    let p = rand_vec(1, b * np * 3);
    let r: Vec<f64> = (0..b).flat_map(|s| rotation(0.3 + s as f64, -0.7 * s as f64, 1.1)).collect();
    let (tp, tr) = (up(gpu, "p", &[b, np, 3], &p), up(gpu, "r", &[b, 3, 3], &r));
    let ty = gpu.tensor("y", &[b, np, 3]).unwrap();
    gpu.run_kernel(&rotate::rotate_points_forward(gpu, &tp, &tr, &ty).unwrap()).unwrap();
    assert_close("rotate y", &gpu.read(&ty).unwrap(), &cpu::forward(&p, &r, b, np), 1e-6, 1e-6);
    let dy = rand_vec(2, b * np * 3);
    let tdy = up(gpu, "dy", &[b, np, 3], &dy);
    let tdp = gpu.tensor("dp", &[b, np, 3]).unwrap();
    gpu.run_kernel(&rotate::rotate_points_backward(gpu, &tdy, &tr, &tdp).unwrap()).unwrap();
    let want = cpu::backward(&dy, &r, b, np);
    assert_close("rotate dp", &gpu.read(&tdp).unwrap(), &want, 1e-6, 1e-6);
    let fd = finite_diff(&p, 1e-6, |p| dot(&cpu::forward(p, &r, b, np), &dy));
    assert_close64("rotate dp vs fd", &want, &fd, 1e-8, 1e-8);
}

#[test]
fn rotate_follows_the_spec_convention() {
    // R = rotation by 90 degrees about z: R (1, 0, 0) = (0, 1, 0).
    let r = vec![0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0];
    let p = vec![1.0, 0.0, 0.0, 0.0, 2.0, 3.0];
    assert_eq!(cpu::forward(&p, &r, 1, 2), vec![0.0, 1.0, 0.0, -2.0, 0.0, 3.0]);
    // dP = dY R: the transpose, i.e. the inverse rotation of the gradient.
    assert_eq!(cpu::backward(&[0.0, 1.0, 0.0], &r, 1, 1), vec![1.0, 0.0, 0.0]);
    let Some(gpu) = gpu() else { return };
    let (tp, tr) = (up(gpu, "p", &[1, 2, 3], &p), up(gpu, "r", &[1, 3, 3], &r));
    let ty = gpu.tensor("y", &[1, 2, 3]).unwrap();
    gpu.run_kernel(&rotate::rotate_points_forward(gpu, &tp, &tr, &ty).unwrap()).unwrap();
    assert_eq!(gpu.read(&ty).unwrap(), vec![0.0, 1.0, 0.0, -2.0, 0.0, 3.0]);
}

#[test]
fn shape_mismatch_is_an_error_naming_the_tensor() {
    let Some(gpu) = gpu() else { return };
    let p = gpu.tensor("p", &[2, 5, 3]).unwrap();
    let r_bad = gpu.tensor("r_bad", &[3, 3, 3]).unwrap();
    let y = gpu.tensor("y", &[2, 5, 3]).unwrap();
    let e = rotate::rotate_points_forward(gpu, &p, &r_bad, &y).unwrap_err().to_string();
    assert!(e.contains("r_bad"), "{e}");
    let r = gpu.tensor("r", &[2, 3, 3]).unwrap();
    let dp_bad = gpu.tensor("dp_bad", &[2, 4, 3]).unwrap();
    let e = rotate::rotate_points_backward(gpu, &y, &r, &dp_bad).unwrap_err().to_string();
    assert!(e.contains("dp_bad"), "{e}");
    let p4 = gpu.tensor("p4", &[2, 5, 4]).unwrap();
    let e = rotate::rotate_points_forward(gpu, &p4, &r, &y).unwrap_err().to_string();
    assert!(e.contains("p4"), "{e}");
}
