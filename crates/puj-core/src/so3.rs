//! Small SO(3)/SE(3) helpers shared by the kinematic models: elementary rotations, the
//! exponential and logarithm maps, the left Jacobian, and validated conversion from 4×4
//! homogeneous matrices.

use nalgebra::{Matrix3, Matrix4, Rotation3, Translation3, Vector3};

use crate::error::{Error, Result};

/// A rigid transform (rotation matrix + translation, metres). The type of every frame in `puj`.
pub type Pose = nalgebra::IsometryMatrix3<f64>;

pub use crate::config::estimation::DEFAULT_ORTHONORMALITY_TOLERANCE;

/// Below this angle (rad) the exp/log/Jacobian maps switch to Taylor series.
const SMALL_ANGLE: f64 = 1e-4;

/// Rotation about the x axis by `a` rad.
#[inline]
pub fn rot_x(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c)
}

/// Rotation about the y axis by `a` rad.
#[inline]
pub fn rot_y(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
}

/// Rotation about the z axis by `a` rad.
#[inline]
pub fn rot_z(a: f64) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// The skew-symmetric matrix `[w]×` with `[w]× v = w × v`.
#[inline]
pub fn hat(w: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -w.z, w.y, w.z, 0.0, -w.x, -w.y, w.x, 0.0)
}

/// `(sin θ / θ, (1 − cos θ) / θ², (θ − sin θ) / θ³)` for `θ = |w|`, with series near zero.
#[inline]
pub fn rodrigues_coefficients(theta: f64) -> (f64, f64, f64) {
    if theta < SMALL_ANGLE {
        let t2 = theta * theta;
        (1.0 - t2 / 6.0, 0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0)
    } else {
        let (s, c) = theta.sin_cos();
        let t2 = theta * theta;
        (s / theta, (1.0 - c) / t2, (theta - s) / (t2 * theta))
    }
}

/// The exponential map: the rotation by `|w|` rad about `w / |w|`.
#[inline]
pub fn exp(w: &Vector3<f64>) -> Matrix3<f64> {
    let theta = w.norm();
    let (a, b, _) = rodrigues_coefficients(theta);
    let k = hat(w);
    Matrix3::identity() + k * a + k * k * b
}

/// The left Jacobian of SO(3): `d/dt exp(w) = [J_l(w) ẇ]× exp(w)`.
#[inline]
pub fn left_jacobian(w: &Vector3<f64>) -> Matrix3<f64> {
    let theta = w.norm();
    let (_, b, c) = rodrigues_coefficients(theta);
    let k = hat(w);
    Matrix3::identity() + k * b + k * k * c
}

/// The logarithm map: the rotation vector `w` (|w| ≤ π) with `exp(w) = r`, accurate for
/// small angles (where `acos` of the trace loses half the digits) and near π.
pub fn log(r: &Matrix3<f64>) -> Vector3<f64> {
    // v = sin θ · k, c = cos θ.
    let v = Vector3::new(
        r[(2, 1)] - r[(1, 2)],
        r[(0, 2)] - r[(2, 0)],
        r[(1, 0)] - r[(0, 1)],
    ) * 0.5;
    let c = ((r[(0, 0)] + r[(1, 1)] + r[(2, 2)] - 1.0) * 0.5).clamp(-1.0, 1.0);
    let s = v.norm();
    let theta = s.atan2(c);
    if c > -0.9 {
        // θ < ~2.69 rad: the antisymmetric part gives the axis accurately.
        return if s < 1e-12 {
            v * (1.0 + theta * theta / 6.0)
        } else {
            v * (theta / s)
        };
    }
    // Near π: k kᵀ = (sym(R) − c I) / (1 − c); take the best-conditioned column.
    let sym = (r + r.transpose()) * 0.5;
    let kk = (sym - Matrix3::identity() * c) / (1.0 - c);
    let i = (0..3)
        .max_by(|&a, &b| kk[(a, a)].total_cmp(&kk[(b, b)]))
        .unwrap_or(0);
    let mut k = kk.column(i).into_owned() / kk[(i, i)].max(f64::MIN_POSITIVE).sqrt();
    if k.dot(&v) < 0.0 {
        k = -k;
    }
    k.normalize() * theta
}

/// The rotation angle (rad) of `r`, in `[0, π]`, accurate also for small angles.
pub fn angle(r: &Matrix3<f64>) -> f64 {
    log(r).norm()
}

/// Builds a pose from a rotation matrix and a translation.
#[inline]
pub fn pose(r: Matrix3<f64>, p: Vector3<f64>) -> Pose {
    Pose::from_parts(Translation3::from(p), Rotation3::from_matrix_unchecked(r))
}

/// Deviation of `r` from a proper rotation: `max(max |RᵀR − I|, |det R − 1|)`.
pub fn orthonormality_deviation(r: &Matrix3<f64>) -> f64 {
    // (RᵀR)ᵢⱼ = cᵢ·cⱼ over the columns cᵢ, summed in the same order as the matrix product;
    // RᵀR is symmetric, so the six upper entries carry every value of the nine.
    let c = [r.column(0), r.column(1), r.column(2)];
    let dot = |i: usize, j: usize| c[i][0] * c[j][0] + c[i][1] * c[j][1] + c[i][2] * c[j][2];
    let mut m = 0.0_f64;
    for i in 0..3 {
        m = m.max((dot(i, i) - 1.0).abs());
        for j in i + 1..3 {
            m = m.max(dot(i, j).abs());
        }
    }
    m.max((r.determinant() - 1.0).abs())
}

/// Converts a 4×4 homogeneous matrix into a [`Pose`], checking finiteness, the last row and
/// orthonormality of the rotation (within `tolerance`). `argument` and `index` name the input
/// in errors.
pub fn pose_from_matrix(
    m: &Matrix4<f64>,
    tolerance: f64,
    argument: &'static str,
    index: usize,
) -> Result<Pose> {
    for r in 0..4 {
        for c in 0..4 {
            let v = m[(r, c)];
            if !v.is_finite() {
                return Err(Error::NonFinite {
                    argument,
                    index: format!("[{index}][{r}, {c}]"),
                    value: v,
                });
            }
        }
    }
    let last = (m[(3, 0)].abs())
        .max(m[(3, 1)].abs())
        .max(m[(3, 2)].abs())
        .max((m[(3, 3)] - 1.0).abs());
    if last > tolerance {
        return Err(Error::NotHomogeneous {
            argument,
            index,
            deviation: last,
            tolerance,
        });
    }
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    let deviation = orthonormality_deviation(&r);
    if deviation > tolerance || deviation.is_nan() {
        return Err(Error::NotOrthonormal {
            argument,
            index,
            deviation,
            tolerance,
        });
    }
    Ok(pose(r, m.fixed_view::<3, 1>(0, 3).into_owned()))
}

/// Checks an already converted pose: finite, and its rotation orthonormal within `tolerance`.
#[inline]
pub fn check_rotation(
    p: &Pose,
    tolerance: f64,
    argument: &'static str,
    index: usize,
) -> Result<()> {
    let r = p.rotation.matrix();
    let t = &p.translation.vector;
    // One branch-free pass over the 12 numbers; the culprit is located only on failure.
    let finite = crate::error::all_finite(r.as_slice()) & crate::error::all_finite(t.as_slice());
    if !finite && let Some(k) = r.iter().chain(t.iter()).position(|v| !v.is_finite()) {
        // Column-major 3×3 block first, then the translation column.
        let (row, col) = if k < 9 { (k % 3, k / 3) } else { (k - 9, 3) };
        let value = if k < 9 { r[(row, col)] } else { t[row] };
        return Err(Error::NonFinite {
            argument,
            index: format!("[{index}][{row}, {col}]"),
            value,
        });
    }
    let deviation = orthonormality_deviation(r);
    if deviation > tolerance || deviation.is_nan() {
        return Err(Error::NotOrthonormal {
            argument,
            index,
            deviation,
            tolerance,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn orthonormality_deviation_is_the_matrix_form() {
        let mut x = 0x5EED_0045u64;
        let mut next = || {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((x >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        for k in 0..2000 {
            let w = Vector3::new(next(), next(), next()) * 3.0;
            let noise = [1e-3, 1e-7, 1e-12, 0.0][k % 4];
            let mut r = exp(&w) + Matrix3::from_fn(|_, _| next() * noise);
            if k % 97 == 0 {
                r[(k % 3, (k / 3) % 3)] = [f64::NAN, f64::INFINITY][k % 2];
            }
            let e = r.transpose() * r - Matrix3::identity();
            let want = e
                .iter()
                .fold(0.0_f64, |m, v| m.max(v.abs()))
                .max((r.determinant() - 1.0).abs());
            let got = orthonormality_deviation(&r);
            assert!(
                got == want || (got.is_nan() && want.is_nan()),
                "{k}: {got} {want}"
            );
        }
    }

    #[test]
    fn exp_matches_elementary_rotations() {
        for a in [-2.0, -0.3, 0.0, 1e-6, 0.7, 3.0] {
            assert!((exp(&Vector3::new(a, 0.0, 0.0)) - rot_x(a)).amax() < 1e-14);
            assert!((exp(&Vector3::new(0.0, a, 0.0)) - rot_y(a)).amax() < 1e-14);
            assert!((exp(&Vector3::new(0.0, 0.0, a)) - rot_z(a)).amax() < 1e-14);
        }
    }

    #[test]
    fn left_jacobian_matches_finite_differences() {
        let w = Vector3::new(0.3, -0.8, 0.5);
        let jl = left_jacobian(&w);
        let h = 1e-6;
        for k in 0..3 {
            let mut dw = Vector3::zeros();
            dw[k] = h;
            let d = (exp(&(w + dw)) - exp(&(w - dw))) / (2.0 * h) * exp(&w).transpose();
            let omega = Vector3::new(d[(2, 1)], d[(0, 2)], d[(1, 0)]);
            assert!((omega - jl.column(k)).amax() < 1e-8, "column {k}");
        }
    }

    #[test]
    fn log_inverts_exp() {
        let w = Vector3::new(0.4, -1.1, 0.9);
        assert!((log(&exp(&w)) - w).amax() < 1e-12);
        let tiny = Vector3::new(1e-9, -2e-9, 0.0);
        assert!((log(&exp(&tiny)) - tiny).amax() < 1e-22);
        for w in [
            Vector3::new(0.0, 3.1, 0.0),
            Vector3::new(1.2, -2.5, 1.0).normalize() * (std::f64::consts::PI - 1e-4),
            Vector3::new(1.0, 1.0, 0.0).normalize() * std::f64::consts::PI,
        ] {
            let back = exp(&log(&exp(&w)));
            assert!((back - exp(&w)).amax() < 1e-9, "{w}");
        }
    }

    #[test]
    fn non_orthonormal_is_rejected_with_index() {
        let mut m = Matrix4::identity();
        m[(0, 1)] = 0.1;
        let e = pose_from_matrix(&m, 1e-6, "frames", 3).unwrap_err();
        assert!(matches!(e, Error::NotOrthonormal { index: 3, .. }));
        m[(0, 1)] = f64::NAN;
        let e = pose_from_matrix(&m, 1e-6, "frames", 2).unwrap_err();
        assert_eq!(e.to_string(), "frames[2][0, 1] is not finite (got NaN)");
    }
}
