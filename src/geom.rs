//! Small 3-vector / 3x3-matrix helpers (f64), shared by the studio's
//! kinematics and primitives and the loader's camera math. Vector arguments
//! take a `V3` or a `&V3` (`impl Borrow<V3>`); matrices are row-major
//! `[[f64; 3]; 3]` (`m[row][col]`).

use std::borrow::Borrow;

/// A 3-vector.
pub type V3 = [f64; 3];
/// A 3x3 matrix, rows.
pub type M3 = [[f64; 3]; 3];

pub fn add(a: impl Borrow<V3>, b: impl Borrow<V3>) -> V3 {
    let (a, b) = (a.borrow(), b.borrow());
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
pub fn sub(a: impl Borrow<V3>, b: impl Borrow<V3>) -> V3 {
    let (a, b) = (a.borrow(), b.borrow());
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
pub fn scale(a: impl Borrow<V3>, s: f64) -> V3 {
    let a = a.borrow();
    [a[0] * s, a[1] * s, a[2] * s]
}
pub fn dot(a: impl Borrow<V3>, b: impl Borrow<V3>) -> f64 {
    let (a, b) = (a.borrow(), b.borrow());
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
pub fn cross(a: impl Borrow<V3>, b: impl Borrow<V3>) -> V3 {
    let (a, b) = (a.borrow(), b.borrow());
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
pub fn norm(a: impl Borrow<V3>) -> f64 {
    let a = a.borrow();
    dot(a, a).sqrt()
}
/// `a / |a|`, or `fallback` when `a` is (nearly) zero.
pub fn normalize_or(a: V3, fallback: V3) -> V3 {
    let n = norm(a);
    if n < 1e-9 {
        fallback
    } else {
        scale(a, 1.0 / n)
    }
}
pub fn lerp(a: V3, b: V3, s: f64) -> V3 {
    add(a, scale(sub(b, a), s))
}
pub fn mat_vec(m: &M3, v: impl Borrow<V3>) -> V3 {
    let v = v.borrow();
    [dot(m[0], v), dot(m[1], v), dot(m[2], v)]
}
pub fn mat_mul(a: &M3, b: &M3) -> M3 {
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            r[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    r
}
pub fn transpose(a: &M3) -> M3 {
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            r[i][j] = a[j][i];
        }
    }
    r
}
/// The `k`-th row-major 3x3 matrix of a flat f32 array (`[.., 3, 3]` tensors).
pub fn m3_at(flat: &[f32], k: usize) -> M3 {
    let r = &flat[9 * k..9 * k + 9];
    [0, 1, 2].map(|i| [0, 1, 2].map(|j| r[3 * i + j] as f64))
}
pub const IDENTITY: M3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// Rotation by `angle` radians about the unit `axis` (right-handed).
pub fn rot_axis(axis: V3, angle: f64) -> M3 {
    let [x, y, z] = normalize_or(axis, [0.0, 0.0, 1.0]);
    let (s, c) = angle.sin_cos();
    let t = 1.0 - c;
    [
        [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
        [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
        [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
    ]
}
pub fn rot_x(a: f64) -> M3 {
    rot_axis([1.0, 0.0, 0.0], a)
}
pub fn rot_y(a: f64) -> M3 {
    rot_axis([0.0, 1.0, 0.0], a)
}
/// Rotation about z by `a` radians: `[[cos, -sin, 0], [sin, cos, 0], [0, 0, 1]]`.
pub fn rot_z(a: f64) -> M3 {
    let (s, c) = a.sin_cos();
    [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
}
/// Column `j` of `m`.
pub fn col(m: &M3, j: usize) -> V3 {
    [m[0][j], m[1][j], m[2][j]]
}
/// The matrix with the given columns.
pub fn from_cols(a: V3, b: V3, c: V3) -> M3 {
    [[a[0], b[0], c[0]], [a[1], b[1], c[1]], [a[2], b[2], c[2]]]
}
pub fn det(m: &M3) -> f64 {
    dot(m[0], cross(m[1], m[2]))
}
/// Smooth 0 -> 1 step (cubic Hermite) of `x` in [0, 1], clamped.
pub fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}
pub fn deg(d: f64) -> f64 {
    d.to_radians()
}

/// Inverse by the adjugate; `None` when `|det| < 1e-300` or not finite.
pub fn inverse(a: &M3) -> Option<M3> {
    let d = det(a);
    if !d.is_finite() || d.abs() < 1e-300 {
        return None;
    }
    let c = |r0: usize, c0: usize, r1: usize, c1: usize| a[r0][c0] * a[r1][c1] - a[r0][c1] * a[r1][c0];
    let adj = [
        [c(1, 1, 2, 2), -c(0, 1, 2, 2), c(0, 1, 1, 2)],
        [-c(1, 0, 2, 2), c(0, 0, 2, 2), -c(0, 0, 1, 2)],
        [c(1, 0, 2, 1), -c(0, 0, 2, 1), c(0, 0, 1, 1)],
    ];
    Some(adj.map(|r| r.map(|v| v / d)))
}

/// Largest `|a - b|` entry.
pub fn max_abs_diff(a: &M3, b: &M3) -> f64 {
    (0..9).map(|i| (a[i / 3][i % 3] - b[i / 3][i % 3]).abs()).fold(0.0, f64::max)
}

/// Eigen-decomposition of a symmetric 4x4 matrix by cyclic Jacobi rotations:
/// (eigenvalues, eigenvectors as the columns of the second matrix), unsorted.
pub fn sym_eigen4(a: &[[f64; 4]; 4]) -> ([f64; 4], [[f64; 4]; 4]) {
    let mut m = *a;
    let mut v = [[0.0; 4]; 4];
    for (i, row) in v.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    for _sweep in 0..50 {
        let off: f64 = (0..4)
            .flat_map(|i| (0..4).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| m[i][j] * m[i][j])
            .sum();
        let scale: f64 = (0..4).map(|i| m[i][i] * m[i][i]).sum::<f64>() + off;
        if off <= 1e-30 * scale.max(1e-300) {
            break;
        }
        for p in 0..3 {
            for q in p + 1..4 {
                if m[p][q].abs() < 1e-300 {
                    continue;
                }
                let theta = (m[q][q] - m[p][p]) / (2.0 * m[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..4 {
                    let (mkp, mkq) = (m[k][p], m[k][q]);
                    m[k][p] = c * mkp - s * mkq;
                    m[k][q] = s * mkp + c * mkq;
                }
                for k in 0..4 {
                    let (mpk, mqk) = (m[p][k], m[q][k]);
                    m[p][k] = c * mpk - s * mqk;
                    m[q][k] = s * mpk + c * mqk;
                }
                for row in v.iter_mut() {
                    let (vp, vq) = (row[p], row[q]);
                    row[p] = c * vp - s * vq;
                    row[q] = s * vp + c * vq;
                }
            }
        }
    }
    ([m[0][0], m[1][1], m[2][2], m[3][3]], v)
}

/// The rotation of the unit quaternion `(w, x, y, z)` (normalised here).
pub fn quat_to_mat(q: [f64; 4]) -> M3 {
    let n = (q.iter().map(|v| v * v).sum::<f64>()).sqrt().max(1e-300);
    let [w, x, y, z] = q.map(|v| v / n);
    [
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
    ]
}

/// The proper rotation `R` (det +1, never a reflection) minimising
/// `sum_k |y_k - R x_k|^2` over paired points (no centring, no scale), by
/// Horn's quaternion method. Fewer than 2 usable pairs give the identity.
pub fn best_rotation(x: &[V3], y: &[V3]) -> M3 {
    let mut s = [[0.0; 3]; 3];
    for (a, b) in x.iter().zip(y) {
        for i in 0..3 {
            for j in 0..3 {
                s[i][j] += a[i] * b[j];
            }
        }
    }
    let (sxx, sxy, sxz) = (s[0][0], s[0][1], s[0][2]);
    let (syx, syy, syz) = (s[1][0], s[1][1], s[1][2]);
    let (szx, szy, szz) = (s[2][0], s[2][1], s[2][2]);
    let n = [
        [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
        [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
        [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
        [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz],
    ];
    if !n.iter().flatten().all(|v| v.is_finite()) || n.iter().flatten().all(|v| *v == 0.0) {
        return IDENTITY;
    }
    let (vals, vecs) = sym_eigen4(&n);
    let k = (0..4).max_by(|&a, &b| vals[a].total_cmp(&vals[b])).unwrap_or(0);
    quat_to_mat([vecs[0][k], vecs[1][k], vecs[2][k], vecs[3][k]])
}

/// The angle of a rotation matrix, degrees in [0, 180] (`atan2(sin, cos)`,
/// accurate near 0 unlike `acos` of the trace).
pub fn rotation_angle_deg(r: &M3) -> f64 {
    let c = (r[0][0] + r[1][1] + r[2][2] - 1.0) / 2.0;
    let s = 0.5 * norm([r[2][1] - r[1][2], r[0][2] - r[2][0], r[1][0] - r[0][1]]);
    s.atan2(c).to_degrees()
}

/// The rotation of a rotation vector (Rodrigues; OpenCV's `rvec`): angle
/// `|v|` radians about `v / |v|`; the identity for `v = 0`.
pub fn rodrigues(v: V3) -> M3 {
    let a = norm(v);
    if a < 1e-300 {
        IDENTITY
    } else {
        rot_axis(scale(v, 1.0 / a), a)
    }
}

/// The rotation vector of a rotation matrix (inverse of [`rodrigues`]),
/// angle in [0, pi]; stable near 0 and near pi.
pub fn rotation_vector(r: &M3) -> V3 {
    let angle = rotation_angle_deg(r).to_radians();
    let w = [r[2][1] - r[1][2], r[0][2] - r[2][0], r[1][0] - r[0][1]];
    if angle < 1e-8 {
        return scale(w, 0.5);
    }
    if angle < std::f64::consts::PI - 1e-4 {
        return scale(w, angle / (2.0 * angle.sin()));
    }
    // Near pi: the axis from the largest diagonal of (R + I) / 2 = k k^T.
    let b = |i: usize, j: usize| (r[i][j] + if i == j { 1.0 } else { 0.0 }) / 2.0;
    let i = (0..3).max_by(|&a, &c| b(a, a).total_cmp(&b(c, c))).unwrap_or(0);
    let mut k = [b(0, i), b(1, i), b(2, i)];
    k = scale(k, 1.0 / b(i, i).max(1e-300).sqrt());
    // Pick the sign that agrees with the skew part (which vanishes at pi exactly).
    if dot(k, w) < 0.0 {
        k = scale(k, -1.0);
    }
    scale(normalize_or(k, [0.0, 0.0, 1.0]), angle)
}
