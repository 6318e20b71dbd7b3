//! Damped least squares for 6-row task Jacobians, fixed size and without allocation: the
//! per-tick solve of the controller (`docs/math.md`, "Pseudo-inverses"). The general,
//! allocating pseudo-inverses are in [`crate::pinv`].

use nalgebra::{Matrix6, Matrix6xX, MatrixXx6, Vector6};

use crate::error::{Error, Result, check_finite, check_len, check_non_negative};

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
            check_non_negative(argument, v)?;
        }
        Ok(())
    }

    /// Factorizes `JJᵀ + λ²I` on the active rows; returns the Gram matrix with the inverse of
    /// its Cholesky factor, λ and σ_min. σ_min is exact when it is below σ₀; otherwise σ₀ (a lower bound)
    /// is returned, as λ = 0 then.
    #[inline]
    fn factor(&self, j: &Matrix6xX<f64>, active: &[bool; 6]) -> Result<(Gram, f64, f64)> {
        // One branch-free pass over the contiguous storage (an integer OR of "exponent all
        // ones" vectorizes; nalgebra's matrix iterator does not), then locate the culprit.
        let data = j.as_slice();
        if !all_finite(data)
            && let Some(k) = data.iter().position(|v| !v.is_finite())
        {
            return Err(Error::NonFinite {
                argument: "J",
                index: format!("[{}, {}]", k % 6, k / 6),
                value: data[k],
            });
        }
        let s0 = self.singular_threshold;
        self.factor_gram(Gram::new(j, active, s0 * s0))
    }

    /// [`DampedLeastSquares::factor`] from the Gram matrix on.
    #[inline]
    fn factor_gram(&self, mut g: Gram) -> Result<(Gram, f64, f64)> {
        let s0 = self.singular_threshold;
        if g.m == 0 {
            return Err(Error::Incompatible("no active task rows".into()));
        }
        // Try λ = 0 first: factor A itself. tr(A⁻¹) = ‖L⁻¹‖²_F = Σ 1/λᵢ ≥ 1/λ_min, so
        // tr(A⁻¹)·σ₀² ≤ 1 proves σ_min ≥ σ₀ (λ = 0 exactly) with the factor the inverse needs
        // anyway: the common, well-conditioned case costs one 6×6 Cholesky and no eigenvalue.
        let undamped = cholesky6(&g.a, 0.0).map(|l| lower_inverse6(&l));
        if let Some(w) = undamped
            && (s0 == 0.0 || w.norm_squared() * s0 * s0 <= 1.0)
        {
            g.w = w;
            return Ok((g, 0.0, s0));
        }
        let smin = if s0 > 0.0 {
            g.smallest_eigenvalue().max(0.0).sqrt()
        } else {
            0.0
        };
        // λ² is continuous at σ_min = σ₀ (it is 0 there), so the boundary needs no care.
        let lambda = if smin < s0 {
            (self.damping * self.damping * (1.0 - (smin / s0).powi(2))).sqrt()
        } else {
            0.0
        };
        let w = match (lambda > 0.0, undamped) {
            (false, Some(w)) => Some(w),
            _ => cholesky6(&g.a, lambda * lambda).map(|l| lower_inverse6(&l)),
        };
        match w {
            Some(w) => g.w = w,
            None => {
                let smin = if s0 > 0.0 {
                    smin
                } else {
                    g.smallest_eigenvalue().max(0.0).sqrt()
                };
                return Err(Error::Incompatible(format!(
                    "J Jᵀ is singular (σ_min = {smin:.3e}) and damping is zero"
                )));
            }
        }
        Ok((g, lambda, smin))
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
        // The controller's masks (position rows, or all six) first try a compact M×M solve
        // that only succeeds when it proves λ = 0; everything else takes the general path.
        // When the full mask cannot prove λ = 0, its Gram matrix is handed on, not recomputed.
        const POSITION: [bool; 6] = [true, true, true, false, false, false];
        let mut gram = None;
        match *active {
            POSITION => {
                let mut a = [[0.0; 3]; 3];
                if let Prefix::Solved = self.solve_undamped_prefix::<3>(j, u, dq, &mut a) {
                    return Ok(0.0);
                }
            }
            [true, true, true, true, true, true] => {
                let mut a = [[0.0; 6]; 6];
                match self.solve_undamped_prefix::<6>(j, u, dq, &mut a) {
                    Prefix::Solved => return Ok(0.0),
                    Prefix::Gram => gram = Some(Gram::from_upper(&a)),
                    Prefix::Nothing => {}
                }
            }
            _ => {}
        }
        let (g, lambda, _) = match gram {
            Some(g) => self.factor_gram(g)?,
            None => self.factor(j, active)?,
        };
        let mut y = *u;
        for r in 0..6 {
            if !active[r] {
                y[r] = 0.0;
            }
        }
        // y = (A + λ²I)⁻¹ u = Wᵀ (W u) with W = L⁻¹ (inactive rows are decoupled and their
        // right-hand side is zero, so they stay zero).
        let y = g.w.tr_mul(&(g.w * y));
        for (d, col) in dq.iter_mut().zip(j.as_slice().chunks_exact(6)) {
            *d = Vector6::from_column_slice(col).dot(&y);
        }
        Ok(lambda)
    }

    /// `dq = J†u` on the first `M` rows when the bound `tr((J_M J_Mᵀ)⁻¹)·σ₀² ≤ 1` proves
    /// `σ_min ≥ σ₀` (so λ = 0); otherwise `dq` is unspecified and the general path decides λ,
    /// and [`Prefix::Gram`] says that `gram` holds the upper triangle of `J_M J_Mᵀ` (J finite). The same arithmetic as the general path on the active block
    /// (inactive rows there are decoupled and contribute exact zeros), without the padding,
    /// the 6×6 sizes or the Gram copy. No allocation.
    #[inline]
    // Index loops on purpose: they spell out the factorization as in `cholesky6`.
    #[allow(clippy::needless_range_loop)]
    fn solve_undamped_prefix<const M: usize>(
        &self,
        j: &Matrix6xX<f64>,
        u: &Vector6<f64>,
        dq: &mut [f64],
        a: &mut [[f64; M]; M],
    ) -> Prefix {
        let data = j.as_slice();
        if !all_finite(data) {
            return Prefix::Nothing;
        }
        // Upper triangle of the Gram matrix, accumulated column by column as in `Gram::new`.
        *a = [[0.0f64; M]; M];
        for col in data.chunks_exact(6) {
            for r in 0..M {
                for c in r..M {
                    a[r][c] += col[r] * col[c];
                }
            }
        }
        // Cholesky L Lᵀ = A (as `cholesky6`, reading the upper triangle).
        let mut l = [[0.0f64; M]; M];
        for c in 0..M {
            let mut d = a[c][c];
            for k in 0..c {
                d -= l[c][k] * l[c][k];
            }
            if !(d > 0.0 && d.is_finite()) {
                return Prefix::Gram;
            }
            let d = d.sqrt();
            l[c][c] = d;
            let inv = 1.0 / d;
            for r in c + 1..M {
                let mut s = a[c][r];
                for k in 0..c {
                    s -= l[r][k] * l[c][k];
                }
                l[r][c] = s * inv;
            }
        }
        // W = L⁻¹ (forward substitution as `lower_inverse6`) and tr(A⁻¹) = ‖W‖²_F.
        // The diagonal reciprocals first, so the substitution multiplies instead of dividing
        // (a chain of M(M−1)/2 dependent divisions is most of a 6×6 inverse's latency).
        let mut w = [[0.0f64; M]; M];
        let mut trace_inv = 0.0;
        for c in 0..M {
            w[c][c] = 1.0 / l[c][c];
            trace_inv += w[c][c] * w[c][c];
        }
        for c in 0..M {
            for r in c + 1..M {
                let mut s = 0.0;
                for k in c..r {
                    s -= l[r][k] * w[k][c];
                }
                w[r][c] = s * w[r][r];
                trace_inv += w[r][c] * w[r][c];
            }
        }
        let s0 = self.singular_threshold;
        if !(s0 == 0.0 || trace_inv * s0 * s0 <= 1.0) {
            return Prefix::Gram;
        }
        // y = Wᵀ (W u), then dq_k = J[:, k] · y.
        let mut v = [0.0f64; M];
        for c in 0..M {
            for r in c..M {
                v[r] += w[r][c] * u[c];
            }
        }
        let mut y = [0.0f64; M];
        for r in 0..M {
            let mut s = 0.0;
            for k in r..M {
                s += w[k][r] * v[k];
            }
            y[r] = s;
        }
        for (d, col) in dq.iter_mut().zip(data.chunks_exact(6)) {
            let mut s = 0.0;
            for r in 0..M {
                s += col[r] * y[r];
            }
            *d = s;
        }
        Prefix::Solved
    }

    /// The whole damped pseudo-inverse `J† = Jᵀ(JJᵀ + λ²I)⁻¹` (n×6) into `out`; returns λ.
    /// Columns of inactive rows are zero. No allocation.
    pub fn pinv_into(
        &self,
        j: &Matrix6xX<f64>,
        active: &[bool; 6],
        out: &mut MatrixXx6<f64>,
    ) -> Result<f64> {
        check_len("out rows", out.nrows(), j.ncols())?;
        let (g, lambda, _) = self.factor(j, active)?;
        let mut inv = g.w.tr_mul(&g.w);
        for (r, _) in active.iter().enumerate().filter(|(_, on)| !**on) {
            inv.row_mut(r).fill(0.0);
            inv.column_mut(r).fill(0.0);
        }
        // Row k of J† is (inv · J[:, k])ᵀ (inv is symmetric); `out` is column-major n×6.
        let n = j.ncols();
        let o = out.as_mut_slice();
        for (k, col) in j.as_slice().chunks_exact(6).enumerate() {
            let v = inv * Vector6::from_column_slice(col);
            for c in 0..6 {
                o[c * n + k] = v[c];
            }
        }
        Ok(lambda)
    }

    /// Smallest singular value of the active rows of `J` (0 when no row is active).
    pub fn smallest_singular_value(j: &Matrix6xX<f64>, active: &[bool; 6]) -> f64 {
        let g = Gram::new(j, active, 0.0);
        if g.m == 0 {
            return 0.0;
        }
        g.smallest_eigenvalue().max(0.0).sqrt()
    }
}

/// Outcome of [`DampedLeastSquares::solve_undamped_prefix`].
enum Prefix {
    /// λ = 0 proven and `dq` written.
    Solved,
    /// Not proven; the Gram matrix is valid.
    Gram,
    /// Not proven; nothing valid (non-finite J).
    Nothing,
}

/// The Gram matrix `A = J Jᵀ` of the active rows. Inactive rows and columns are zero except
/// their diagonal, which holds a value above every active eigenvalue (and above the shift
/// σ₀²), so the spectrum is the active one plus that value, the factorizations stay decoupled
/// and the smallest eigenvalue is the active rows' smallest.
#[derive(Debug, Clone, Copy)]
struct Gram {
    a: Matrix6<f64>,
    /// `L⁻¹` of the Cholesky factor `L Lᵀ = A + λ²I`, filled by [`DampedLeastSquares::factor`].
    w: Matrix6<f64>,
    m: usize,
    /// Trace of the active block (≥ its largest eigenvalue).
    trace: f64,
}

impl Gram {
    #[inline]
    fn new(j: &Matrix6xX<f64>, active: &[bool; 6], shift: f64) -> Self {
        // Upper triangle of Σ_k j_k j_kᵀ over the contiguous column-major storage (21 scalar
        // accumulators: no bounds checks, no redundant lower half).
        let mut acc = [0.0f64; 21];
        for col in j.as_slice().chunks_exact(6) {
            let mut i = 0;
            for r in 0..6 {
                for c in r..6 {
                    acc[i] += col[r] * col[c];
                    i += 1;
                }
            }
        }
        let mut a = Matrix6::zeros();
        let mut i = 0;
        for r in 0..6 {
            for c in r..6 {
                a[(r, c)] = acc[i];
                a[(c, r)] = acc[i];
                i += 1;
            }
        }
        let m = active.iter().filter(|b| **b).count();
        let mut trace = 0.0;
        for r in 0..6 {
            if active[r] {
                trace += a[(r, r)];
            }
        }
        if m < 6 {
            let pad = 2.0 * trace + shift + 1.0;
            for r in 0..6 {
                if !active[r] {
                    a.row_mut(r).fill(0.0);
                    a.column_mut(r).fill(0.0);
                    a[(r, r)] = pad;
                }
            }
        }
        Self {
            a,
            w: Matrix6::zeros(),
            m,
            trace,
        }
    }

    /// The Gram matrix of all six rows from its upper triangle (as [`Gram::new`] builds it).
    #[inline]
    fn from_upper(u: &[[f64; 6]; 6]) -> Self {
        let mut a = Matrix6::zeros();
        let mut trace = 0.0;
        for r in 0..6 {
            for c in r..6 {
                a[(r, c)] = u[r][c];
                a[(c, r)] = u[r][c];
            }
            trace += u[r][r];
        }
        Self {
            a,
            w: Matrix6::zeros(),
            m: 6,
            trace,
        }
    }

    /// Smallest eigenvalue of the active block (symmetric positive semidefinite up to
    /// rounding).
    ///
    /// Newton's method on the characteristic polynomial `p(μ) = det(A − μI)` started below the
    /// spectrum: `μ ← μ + 1 / tr((A − μI)⁻¹)`, with `tr((A − μI)⁻¹) = ‖L⁻¹‖²_F` from the
    /// Cholesky factor `L`. Because every root is real, the iterates increase monotonically and
    /// never pass the smallest root (`1/Σᵢ 1/(λᵢ − μ) ≤ λ_min − μ`), converging quadratically
    /// once λ_min is separated from λ₂. If the iteration stalls (a tight cluster of small
    /// eigenvalues) the full symmetric eigen-decomposition is used instead.
    fn smallest_eigenvalue(&self) -> f64 {
        let trace = self.trace;
        if !trace.is_finite() {
            return f64::NAN;
        }
        if trace <= 0.0 {
            return 0.0;
        }
        // Start just below zero (A ⪰ 0): A − μ₀I is then safely positive definite.
        let tiny = trace * 1e-12;
        let mut mu = -tiny;
        for _ in 0..40 {
            let Some(l) = cholesky6(&self.a, -mu) else {
                // Within rounding of λ_min; at the start only for an indefinite A.
                return if mu > -tiny {
                    mu
                } else {
                    self.eigen_fallback()
                };
            };
            let w = lower_inverse6(&l);
            let step = 1.0 / w.norm_squared();
            mu += step;
            if step <= 1e-15 * trace + 1e-13 * mu.abs() {
                return mu;
            }
        }
        self.eigen_fallback()
    }

    #[cold]
    fn eigen_fallback(&self) -> f64 {
        self.a.symmetric_eigenvalues().min()
    }
}

/// Whether no entry is NaN or ±∞ (exponent bits all ones), without early exit.
#[inline]
fn all_finite(data: &[f64]) -> bool {
    const EXP: u64 = 0x7FF0_0000_0000_0000;
    let bad = data
        .iter()
        .fold(0u64, |acc, v| acc | u64::from(v.to_bits() & EXP == EXP));
    bad == 0
}

/// Lower Cholesky factor of `a + shift·I` (symmetric 6×6); `None` unless every pivot is
/// positive and finite.
#[inline(always)]
fn cholesky6(a: &Matrix6<f64>, shift: f64) -> Option<Matrix6<f64>> {
    let mut l = Matrix6::zeros();
    for c in 0..6 {
        let mut d = a[(c, c)] + shift;
        for k in 0..c {
            d -= l[(c, k)] * l[(c, k)];
        }
        if !(d > 0.0 && d.is_finite()) {
            return None;
        }
        let d = d.sqrt();
        l[(c, c)] = d;
        let inv = 1.0 / d;
        for r in c + 1..6 {
            let mut s = a[(r, c)];
            for k in 0..c {
                s -= l[(r, k)] * l[(c, k)];
            }
            l[(r, c)] = s * inv;
        }
    }
    Some(l)
}

/// `L⁻¹` of a lower-triangular 6×6 with positive diagonal, by forward substitution.
#[inline(always)]
fn lower_inverse6(l: &Matrix6<f64>) -> Matrix6<f64> {
    let mut w = Matrix6::zeros();
    for c in 0..6 {
        w[(c, c)] = 1.0 / l[(c, c)];
        for r in c + 1..6 {
            let mut s = 0.0;
            for k in c..r {
                s -= l[(r, k)] * w[(k, c)];
            }
            w[(r, c)] = s / l[(r, r)];
        }
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pinv::{pinv_damped, pinv_svd};
    use nalgebra::DMatrix;

    fn sample() -> DMatrix<f64> {
        DMatrix::from_fn(6, 9, |r, c| {
            ((r * 7 + c * 3) % 11) as f64 * 0.1 - 0.4 + (r == c) as u8 as f64
        })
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
    /// Reference: the smallest eigenvalue by nalgebra's full symmetric eigen-decomposition.
    fn reference_smallest(j: &Matrix6xX<f64>, active: &[bool; 6]) -> f64 {
        let rows: Vec<usize> = (0..6).filter(|r| active[*r]).collect();
        let a = DMatrix::from_fn(rows.len(), rows.len(), |r, c| {
            j.row(rows[r]).dot(&j.row(rows[c]))
        });
        a.symmetric_eigenvalues().min().max(0.0).sqrt()
    }

    fn lcg(state: &mut u64) -> f64 {
        *state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    #[test]
    fn smallest_singular_value_matches_eigen_decomposition() {
        let mut s = 0x5EED_0042u64;
        let masks = [
            [true; 6],
            [true, true, true, false, false, false],
            [false, true, false, true, true, true],
            [false, false, false, false, false, true],
        ];
        for case in 0..2000 {
            let mut j = Matrix6xX::from_fn(16, |_, _| lcg(&mut s));
            match case % 5 {
                // Rank deficient: one row a combination of two others.
                1 => {
                    let r = j.row(0) * 0.3 - j.row(2) * 1.7;
                    j.row_mut(4).copy_from(&r);
                }
                // Nearly singular: one row almost zero.
                2 => {
                    let r = j.row(5) * 1e-4;
                    j.row_mut(5).copy_from(&r);
                }
                // A cluster: two tiny, nearly equal singular values.
                3 => {
                    let (a, b) = (j.row(3) * 1e-3, j.row(1) * 1.0001e-3);
                    j.row_mut(3).copy_from(&a);
                    j.row_mut(1).copy_from(&b);
                }
                // Badly scaled.
                4 => j *= 1e-5,
                _ => {}
            }
            let active = masks[case % masks.len()];
            let got = DampedLeastSquares::smallest_singular_value(&j, &active);
            let want = reference_smallest(&j, &active);
            // Both work on JJᵀ, whose eigenvalues carry an absolute rounding of ~ε·‖J‖²:
            // compare eigenvalues (σ²), not σ (√ of rounding noise at a rank deficiency).
            let scale = j.norm_squared();
            assert!(
                (got * got - want * want).abs() <= 1e-13 * scale,
                "case {case}: {got:e} vs {want:e}"
            );
        }
        assert_eq!(
            DampedLeastSquares::smallest_singular_value(&Matrix6xX::zeros(16), &[true; 6]),
            0.0
        );
    }

    #[test]
    fn adaptive_damping_follows_its_formula_near_singularity() {
        let mut s = 0x5EED_0043u64;
        let dls = DampedLeastSquares {
            damping: 0.05,
            singular_threshold: 0.2,
        };
        for case in 0..500 {
            let mut j = Matrix6xX::from_fn(16, |_, _| lcg(&mut s));
            let k = 1e-3 + 0.05 * (case as f64 / 500.0);
            let r = j.row(case % 6) * k;
            j.row_mut(case % 6).copy_from(&r);
            let smin = reference_smallest(&j, &[true; 6]);
            let expect = if smin < 0.2 {
                0.05 * (1.0 - (smin / 0.2).powi(2)).sqrt()
            } else {
                0.0
            };
            let mut out = MatrixXx6::zeros(16);
            let lambda = dls.pinv_into(&j, &[true; 6], &mut out).unwrap();
            assert!(
                (lambda - expect).abs() < 1e-12,
                "case {case}: {lambda} {expect}"
            );
            let jd = DMatrix::from_fn(6, 16, |r, c| j[(r, c)]);
            let closed = pinv_damped(&jd, lambda).unwrap();
            let diff = (DMatrix::from_fn(16, 6, |r, c| out[(r, c)]) - &closed).amax();
            assert!(diff < 1e-9 * closed.amax().max(1.0), "case {case}: {diff}");
            let u = Vector6::new(0.1, -0.2, 0.3, 0.05, -0.01, 0.2);
            let mut dq = vec![0.0; 16];
            dls.solve(&j, &[true; 6], &u, &mut dq).unwrap();
            let want = &closed * nalgebra::DVector::from_column_slice(u.as_slice());
            for i in 0..16 {
                assert!((dq[i] - want[i]).abs() < 1e-9 * want.amax().max(1.0));
            }
        }
    }

    #[test]
    fn compact_solve_agrees_with_the_general_path() {
        // `solve` takes the compact M×M path for the position and full masks whenever it
        // proves λ = 0; `pinv_into` always takes the general 6×6 path.
        let mut s = 0x5EED_0044u64;
        let dls = DampedLeastSquares::default();
        let masks = [[true; 6], [true, true, true, false, false, false]];
        let mut compact = 0;
        for case in 0..400 {
            let mut j = Matrix6xX::from_fn(16, |_, _| lcg(&mut s));
            // From well conditioned to singular, so both paths and the boundary are hit.
            let k = [1.0, 0.2, 0.06, 0.04, 1e-3, 0.0][case % 6];
            let r = j.row(case % 3) * k;
            j.row_mut(case % 3).copy_from(&r);
            let active = masks[case % 2];
            let u = Vector6::new(0.1, -0.2, 0.3, 0.05, -0.01, 0.2);
            let mut dq = vec![0.0; 16];
            let lambda = dls.solve(&j, &active, &u, &mut dq).unwrap();
            let mut out = MatrixXx6::zeros(16);
            let lambda_general = dls.pinv_into(&j, &active, &mut out).unwrap();
            assert!((lambda - lambda_general).abs() < 1e-12, "case {case}");
            let mut probe = vec![0.0; 16];
            let solved = if case % 2 == 0 {
                dls.solve_undamped_prefix::<6>(&j, &u, &mut probe, &mut [[0.0; 6]; 6])
            } else {
                dls.solve_undamped_prefix::<3>(&j, &u, &mut probe, &mut [[0.0; 3]; 3])
            };
            compact += usize::from(matches!(solved, Prefix::Solved));
            let mut uu = u;
            for r in 0..6 {
                if !active[r] {
                    uu[r] = 0.0;
                }
            }
            let want = &out * uu;
            for i in 0..16 {
                assert!(
                    (dq[i] - want[i]).abs() <= 1e-12 * want.amax().max(1.0),
                    "case {case} [{i}]: {} vs {}",
                    dq[i],
                    want[i]
                );
            }
        }
        assert!(compact > 100, "{compact}");
    }

    #[test]
    fn zero_damping_on_a_singular_jacobian_is_an_error() {
        let mut j = Matrix6xX::from_fn(16, |r, c| ((r * 5 + c * 3) % 7) as f64 - 3.0);
        j.row_mut(5).fill(0.0);
        let dls = DampedLeastSquares {
            damping: 0.0,
            singular_threshold: 0.05,
        };
        let mut out = MatrixXx6::zeros(16);
        assert!(matches!(
            dls.pinv_into(&j, &[true; 6], &mut out),
            Err(Error::Incompatible(_))
        ));
        // With damping it is finite.
        let dls = DampedLeastSquares::default();
        let lambda = dls.pinv_into(&j, &[true; 6], &mut out).unwrap();
        assert!((lambda - 0.02).abs() < 1e-15);
        assert!(out.iter().all(|v| v.is_finite()));
        assert!(out.column(5).iter().all(|v| *v == 0.0));
    }
}
