//! `puj.pinv`: Moore–Penrose and damped pseudo-inverses of any (m, n) matrix.

use nalgebra::DMatrix;
use numpy::{PyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;

use puj_core::pinv as core_pinv;

use crate::convert::{IntoPy, array, new_array, shape_error, to_vec};

/// Pseudo-inverse of J (m, n) → (n, m).
///
/// `damping = 0` gives Moore–Penrose by SVD (singular values ≤ `rtol·σ_max` dropped; default
/// `max(m, n)·ε`). `damping > 0` gives damped least squares `Jᵀ(JJᵀ + λ²I)⁻¹`, with constant λ,
/// or, when `singular_threshold` σ₀ is given, `λ² = damping²(1 − (σ_min/σ₀)²)` for σ_min < σ₀.
#[pyfunction]
#[pyo3(signature = (j, damping=0.0, *, rtol=None, singular_threshold=None))]
pub fn pinv<'py>(
    py: Python<'py>,
    j: &Bound<'py, PyAny>,
    damping: f64,
    rtol: Option<f64>,
    singular_threshold: Option<f64>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let a = array(j, "J")?;
    let shape = a.shape().to_vec();
    if shape.len() != 2 {
        return Err(shape_error("J", "(m, n)", &shape));
    }
    let (m, n) = (shape[0], shape[1]);
    let data = to_vec(&a)?;
    let jm = DMatrix::from_row_slice(m, n, &data);
    let out = py
        .detach(|| {
            if damping == 0.0 {
                return core_pinv::pinv_svd(&jm, rtol);
            }
            let lambda = match singular_threshold {
                None => damping,
                Some(s0) => {
                    let dls = core_pinv::DampedLeastSquares {
                        damping,
                        singular_threshold: s0,
                    };
                    dls.validate()?;
                    let smin = jm.singular_values().min();
                    if (m.min(n) as f64) > 0.0 && smin < s0 {
                        (damping * damping * (1.0 - (smin / s0).powi(2))).sqrt()
                    } else {
                        0.0
                    }
                }
            };
            core_pinv::pinv_damped(&jm, lambda)
        })
        .py()?;
    new_array(py, &[n, m], |o| {
        for r in 0..n {
            for c in 0..m {
                o[r * m + c] = out[(r, c)];
            }
        }
    })
}
