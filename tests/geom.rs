//! src/geom.rs: the rotation fit (Horn) and the 4x4 symmetric eigen-solver.

use geoaware::geom::*;
use geoaware::rng::Rng;

fn random_rotation(rng: &mut Rng) -> M3 {
    let axis = [rng.normal(), rng.normal(), rng.normal()];
    rot_axis(axis, rng.range(0.1, 3.0))
}

fn max_diff(a: &M3, b: &M3) -> f64 {
    a.iter().flatten().zip(b.iter().flatten()).map(|(p, q)| (p - q).abs()).fold(0.0, f64::max)
}

#[test]
fn best_rotation_recovers_a_known_rotation() {
    let mut rng = Rng::new(5);
    for _ in 0..20 {
        let r = random_rotation(&mut rng);
        let x: Vec<V3> = (0..30).map(|_| [rng.normal(), rng.normal(), rng.normal()]).collect();
        let y: Vec<V3> = x.iter().map(|p| mat_vec(&r, p)).collect();
        let est = best_rotation(&x, &y);
        assert!(max_diff(&est, &r) < 1e-9, "{est:?} vs {r:?}");
        assert!(rotation_angle_deg(&mat_mul(&est, &transpose(&r))) < 1e-6);
    }
}

#[test]
fn best_rotation_with_noise_is_close_and_never_reflects() {
    let mut rng = Rng::new(6);
    let r = random_rotation(&mut rng);
    let x: Vec<V3> = (0..200).map(|_| [rng.normal(), rng.normal(), rng.normal()]).collect();
    let y: Vec<V3> = x.iter().map(|p| add(mat_vec(&r, p), [0.05 * rng.normal(), 0.05 * rng.normal(), 0.0])).collect();
    let est = best_rotation(&x, &y);
    assert!(rotation_angle_deg(&mat_mul(&est, &transpose(&r))) < 2.0);
    // A mirrored copy: the best proper rotation leaves a residual, det stays +1.
    let m: Vec<V3> = x.iter().map(|p| [-p[0], p[1], p[2]]).collect();
    let est = best_rotation(&x, &m);
    assert!((det(&est) - 1.0).abs() < 1e-9);
    let res: f64 = x.iter().zip(&m).map(|(p, q)| norm(sub(mat_vec(&est, p), q))).sum::<f64>() / x.len() as f64;
    assert!(res > 0.3, "a reflection cannot be fitted by a rotation ({res})");
    assert_eq!(best_rotation(&[], &[]), IDENTITY);
}

#[test]
fn rotation_angle_and_eigen_solver() {
    assert!((rotation_angle_deg(&rot_z(0.5)) - 0.5f64.to_degrees()).abs() < 1e-9);
    assert!((rotation_angle_deg(&rot_x(std::f64::consts::PI)) - 180.0).abs() < 1e-6);
    let a = [[4.0, 1.0, 0.5, 0.0], [1.0, 3.0, 0.2, 0.1], [0.5, 0.2, 2.0, 0.3], [0.0, 0.1, 0.3, 1.0]];
    let (vals, vecs) = sym_eigen4(&a);
    for k in 0..4 {
        for i in 0..4 {
            let av: f64 = (0..4).map(|j| a[i][j] * vecs[j][k]).sum();
            assert!((av - vals[k] * vecs[i][k]).abs() < 1e-10, "A v = lambda v");
        }
    }
    assert!((vals.iter().sum::<f64>() - 10.0).abs() < 1e-10, "trace");
}
