//! Pseudo-inverses (DESIGN.md §4.5): Moore–Penrose by SVD, and damped least squares whose
//! damping grows as the Jacobian approaches a singularity (the straight arm is one).

use nalgebra::{DMatrix, Matrix6, Matrix6xX, MatrixXx6, Vector6};

use crate::error::{Error, Result, check_finite, check_len};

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
    if !(rtol.is_finite() && rtol >= 0.0) {
        return Err(Error::OutOfRange {
            argument: "rtol",
            index: String::new(),
            value: rtol,
            min: 0.0,
            max: f64::INFINITY,
        });
    }
    damped_svd(j, 0.0, rtol)
}

/// Damped least-squares inverse `Jᵀ(JJᵀ + λ²I)⁻¹` with a constant `damping` λ ≥ 0, computed
/// through the SVD (`σ / (σ² + λ²)` per singular value). Allocates.
pub fn pinv_damped(j: &DMatrix<f64>, damping: f64) -> Result<DMatrix<f64>> {
    check_matrix("J", j)?;
    if !(damping.is_finite() && damping >= 0.0) {
        return Err(Error::OutOfRange {
            argument: "damping",
            index: String::new(),
            value: damping,
            min: 0.0,
            max: f64::INFINITY,
        });
    }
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
        let w = s / (s * s + l2);
        // out += w · v_k u_kᵀ
        out.ger(w, &vt.row(k).transpose(), &u.column(k), 1.0);
    }
    Ok(out)
}

/// Damped least squares for 6-row task Jacobians, without allocation: the damping is
/// `λ² = λ_max² · (1 − (σ_min/σ₀)²)` when the smallest singular value of the active rows
/// `σ_min` is below `σ₀ = singular_threshold`, and zero otherwise (Nakamura & Hanafusa 1986).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DampedLeastSquares {
    /// λ_max, applied at an exact singularity (units of J).
    pub damping: f64,
    /// σ₀: below this smallest singular value the damping starts (units of J).
    pub singular_threshold: f64,
}

impl Default for DampedLeastSquares {
    fn default() -> Self {
        Self {
            damping: 0.02,
            singular_threshold: 0.05,
        }
    }
}

impl DampedLeastSquares {
    /// Checks the settings (both finite and ≥ 0).
    pub fn validate(&self) -> Result<()> {
        for (argument, v) in [
            ("damping", self.damping),
            ("singular_threshold", self.singular_threshold),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::OutOfRange {
                    argument,
                    index: String::new(),
                    value: v,
                    min: 0.0,
                    max: f64::INFINITY,
                });
            }
        }
        Ok(())
    }

    /// `A = J Jᵀ` on the active rows (inactive rows and columns zero), and the active count.
    #[inline]
    fn gram(j: &Matrix6xX<f64>, active: &[bool; 6]) -> (Matrix6<f64>, usize) {
        let mut a = Matrix6::zeros();
        for r in 0..6 {
            if !active[r] {
                continue;
            }
            for c in r..6 {
                if !active[c] {
                    continue;
                }
                let v = j.row(r).dot(&j.row(c));
                a[(r, c)] = v;
                a[(c, r)] = v;
            }
        }
        (a, active.iter().filter(|b| **b).count())
    }

    /// The damping λ for a Gram matrix with `m` active rows.
    #[inline]
    fn damping_for(&self, a: &Matrix6<f64>, m: usize) -> (f64, f64) {
        let mut ev = a.symmetric_eigenvalues();
        ev.as_mut_slice().sort_unstable_by(|x, y| y.total_cmp(x));
        let smin = ev[m.saturating_sub(1)].max(0.0).sqrt();
        let s0 = self.singular_threshold;
        let l2 = if smin < s0 {
            self.damping * self.damping * (1.0 - (smin / s0).powi(2))
        } else {
            0.0
        };
        (l2.sqrt(), smin)
    }

    /// Factorizes `JJᵀ + λ²I` (inactive rows → identity); returns the factor, λ and σ_min.
    #[inline]
    fn factor(
        &self,
        j: &Matrix6xX<f64>,
        active: &[bool; 6],
    ) -> Result<(nalgebra::Cholesky<f64, nalgebra::U6>, f64, f64)> {
        if let Some(k) = j.iter().position(|v| !v.is_finite()) {
            return Err(Error::NonFinite {
                argument: "J",
                index: format!("[{}, {}]", k % 6, k / 6),
                value: j[k],
            });
        }
        let (mut a, m) = Self::gram(j, active);
        if m == 0 {
            return Err(Error::Incompatible("no active task rows".into()));
        }
        let (lambda, smin) = self.damping_for(&a, m);
        for r in 0..6 {
            a[(r, r)] += if active[r] { lambda * lambda } else { 1.0 };
        }
        let chol = a.cholesky().ok_or_else(|| {
            Error::Incompatible(format!(
                "J Jᵀ is singular (σ_min = {smin:.3e}) and damping is zero"
            ))
        })?;
        Ok((chol, lambda, smin))
    }

    /// `dq = J†·u` on the active rows (inactive entries of `u` are ignored); returns λ used.
    /// `dq` must have `J.ncols()` entries. No allocation.
    pub fn solve(
        &self,
        j: &Matrix6xX<f64>,
        active: &[bool; 6],
        u: &Vector6<f64>,
        dq: &mut [f64],
    ) -> Result<f64> {
        check_len("dq", dq.len(), j.ncols())?;
        check_finite("u", u.as_slice())?;
        let (chol, lambda, _) = self.factor(j, active)?;
        let mut y = *u;
        for r in 0..6 {
            if !active[r] {
                y[r] = 0.0;
            }
        }
        chol.solve_mut(&mut y);
        for (k, d) in dq.iter_mut().enumerate() {
            *d = j.column(k).dot(&y);
        }
        Ok(lambda)
    }

    /// The whole damped pseudo-inverse `J† = Jᵀ(JJᵀ + λ²I)⁻¹` (n×6) into `out`; returns λ.
    /// No allocation.
    pub fn pinv_into(
        &self,
        j: &Matrix6xX<f64>,
        active: &[bool; 6],
        out: &mut MatrixXx6<f64>,
    ) -> Result<f64> {
        check_len("out rows", out.nrows(), j.ncols())?;
        let (chol, lambda, _) = self.factor(j, active)?;
        let mut inv = chol.inverse();
        for r in 0..6 {
            if !active[r] {
                inv.row_mut(r).fill(0.0);
                inv.column_mut(r).fill(0.0);
            }
        }
        // out = Jᵀ · inv
        out.gemm_tr(1.0, j, &inv, 0.0);
        Ok(lambda)
    }

    /// Smallest singular value of the active rows of `J`.
    pub fn smallest_singular_value(j: &Matrix6xX<f64>, active: &[bool; 6]) -> f64 {
        let (a, m) = Self::gram(j, active);
        let mut ev = a.symmetric_eigenvalues();
        ev.as_mut_slice().sort_unstable_by(|x, y| y.total_cmp(x));
        ev[m.saturating_sub(1)].max(0.0).sqrt()
    }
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

    #[test]
    fn adaptive_damping_is_zero_when_well_conditioned() {
        let j = Matrix6xX::from_fn(9, |r, c| sample()[(r, c)]);
        let dls = DampedLeastSquares {
            damping: 0.1,
            singular_threshold: 1e-3,
        };
        let mut out = MatrixXx6::zeros(9);
        let lambda = dls.pinv_into(&j, &[true; 6], &mut out).unwrap();
        assert_eq!(lambda, 0.0);
        let p = pinv_svd(&DMatrix::from_fn(6, 9, |r, c| j[(r, c)]), None).unwrap();
        assert!((DMatrix::from_fn(9, 6, |r, c| out[(r, c)]) - p).amax() < 1e-10);
    }

    #[test]
    fn inactive_rows_are_ignored() {
        let j = Matrix6xX::from_fn(9, |r, c| sample()[(r, c)]);
        let dls = DampedLeastSquares {
            damping: 0.0,
            singular_threshold: 0.0,
        };
        let active = [true, true, true, false, false, false];
        let u = Vector6::new(0.1, -0.2, 0.3, 9.0, 9.0, 9.0);
        let mut dq = vec![0.0; 9];
        dls.solve(&j, &active, &u, &mut dq).unwrap();
        let jp = DMatrix::from_fn(3, 9, |r, c| j[(r, c)]);
        let expect =
            pinv_svd(&jp, None).unwrap() * nalgebra::DVector::from_row_slice(&[0.1, -0.2, 0.3]);
        for k in 0..9 {
            assert!((dq[k] - expect[k]).abs() < 1e-10);
        }
    }
}
