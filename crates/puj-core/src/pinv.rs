//! General pseudo-inverses of any m×n matrix, which allocate (`docs/math.md`,
//! "Pseudo-inverses"): Moore–Penrose by SVD and the constant-damping inverse. The fixed-size,
//! allocation-free damped solve of the control tick is [`crate::dls`].

use nalgebra::DMatrix;

use crate::error::{Error, Result, check_non_negative};

pub use crate::dls::DampedLeastSquares;

fn check_matrix(argument: &'static str, j: &DMatrix<f64>) -> Result<()> {
    if j.nrows() == 0 || j.ncols() == 0 {
        return Err(Error::Shape {
            argument,
            expected: "a non-empty matrix".into(),
            got: format!("shape ({}, {})", j.nrows(), j.ncols()),
        });
    }
    match j.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(k) => Err(Error::NonFinite {
            argument,
            // Column-major storage: k = r + c·rows.
            index: format!("[{}, {}]", k % j.nrows(), k / j.nrows()),
            value: j[k],
        }),
    }
}

/// Moore–Penrose pseudo-inverse of an m×n matrix by SVD. Singular values at or below
/// `rtol · σ_max` count as zero; `rtol = None` uses `max(m, n) · ε` (as numpy does). Allocates.
pub fn pinv_svd(j: &DMatrix<f64>, rtol: Option<f64>) -> Result<DMatrix<f64>> {
    check_matrix("J", j)?;
    let rtol = rtol.unwrap_or(j.nrows().max(j.ncols()) as f64 * f64::EPSILON);
    check_non_negative("rtol", rtol)?;
    damped_svd(j, 0.0, rtol)
}

/// Damped least-squares inverse `Jᵀ(JJᵀ + λ²I)⁻¹` with a constant `damping` λ ≥ 0, computed
/// through the SVD (`σ / (σ² + λ²)` per singular value). Allocates.
pub fn pinv_damped(j: &DMatrix<f64>, damping: f64) -> Result<DMatrix<f64>> {
    check_matrix("J", j)?;
    check_non_negative("damping", damping)?;
    let rtol = j.nrows().max(j.ncols()) as f64 * f64::EPSILON;
    damped_svd(j, damping, rtol)
}

fn damped_svd(j: &DMatrix<f64>, damping: f64, rtol: f64) -> Result<DMatrix<f64>> {
    let svd = j.clone().svd(true, true);
    let (u, vt) = match (svd.u, svd.v_t) {
        (Some(u), Some(vt)) => (u, vt),
        _ => {
            return Err(Error::NotConverged {
                solver: "SVD",
                iterations: 0,
                residual: f64::NAN,
                tolerance: 0.0,
            });
        }
    };
    let smax = svd.singular_values.max();
    let l2 = damping * damping;
    let mut out = DMatrix::zeros(j.ncols(), j.nrows());
    for (k, &s) in svd.singular_values.iter().enumerate() {
        if s <= rtol * smax || s == 0.0 {
            continue;
        }
        // σ / (σ² + λ²), written so that σ² cannot underflow: a matrix of tiny entries
        // (σ ≈ 1e-183) has a finite pseudo-inverse.
        let w = 1.0 / (s + l2 / s);
        // out += w · v_k u_kᵀ
        out.ger(w, &vt.row(k).transpose(), &u.column(k), 1.0);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> DMatrix<f64> {
        DMatrix::from_fn(6, 9, |r, c| {
            ((r * 7 + c * 3) % 11) as f64 * 0.1 - 0.4 + (r == c) as u8 as f64
        })
    }

    #[test]
    fn tiny_entries_have_a_finite_pseudo_inverse() {
        // σ² underflows for σ ≈ 1e-183; the inverse is the scaled inverse of the scaled matrix.
        let scale = 3.3e-183;
        let p = pinv_svd(&(sample() * scale), None).unwrap();
        let want = pinv_svd(&sample(), None).unwrap() / scale;
        assert!(p.iter().all(|v| v.is_finite()));
        assert!((p - &want).norm() <= 1e-12 * want.norm());
        let d = pinv_damped(&(sample() * scale), 1e-190).unwrap();
        assert!(d.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn svd_pinv_satisfies_penrose_conditions() {
        let j = sample();
        let p = pinv_svd(&j, None).unwrap();
        assert!((&j * &p * &j - &j).amax() < 1e-12);
        assert!((&p * &j * &p - &p).amax() < 1e-12);
        assert!(((&j * &p).transpose() - &j * &p).amax() < 1e-12);
        assert!(((&p * &j).transpose() - &p * &j).amax() < 1e-12);
    }

    #[test]
    fn rank_deficient_is_handled() {
        let mut j = sample();
        let r0 = j.row(0).into_owned();
        j.row_mut(5).copy_from(&(r0 * 2.0));
        let p = pinv_svd(&j, None).unwrap();
        assert!((&j * &p * &j - &j).amax() < 1e-12);
    }

    #[test]
    fn damped_matches_closed_form() {
        let j = sample();
        let l = 0.3;
        let p = pinv_damped(&j, l).unwrap();
        let a = &j * j.transpose() + DMatrix::identity(6, 6) * l * l;
        let closed = j.transpose() * a.try_inverse().unwrap();
        assert!((p - closed).amax() < 1e-12);
    }
}
