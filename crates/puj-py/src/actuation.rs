//! The eq. (6) chamber mapping (`puj.chambers_from_components`).

use numpy::PyArrayDyn;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use puj_core::actuation::Actuation;

use crate::convert::new_array;

/// The one-sided eq. (6): pressure components `(p_y, p_x, p_z)` (Pa) → chamber pressures
/// `[p1, p2, p3, p4]` (Pa), shape (4,); not clamped, `p1 + p4 = p2 + p3` exactly.
#[pyfunction]
#[pyo3(signature = (p_y, p_x, p_z=0.0))]
pub fn chambers_from_components<'py>(
    py: Python<'py>,
    p_y: f64,
    p_x: f64,
    p_z: f64,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    for (argument, v) in [("p_y", p_y), ("p_x", p_x), ("p_z", p_z)] {
        if !v.is_finite() {
            return Err(PyValueError::new_err(format!(
                "{argument} is not finite (got {v})"
            )));
        }
    }
    let p = Actuation::chambers_from_components([p_y, p_x, p_z]);
    new_array(py, &[4], |o| o.copy_from_slice(&p))
}
