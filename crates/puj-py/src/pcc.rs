//! `puj.PccArm` and the `puj.pcc` functions: the constant-curvature comparison model.

use numpy::{PyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use puj_core::kinematics::write_row_major;
use puj_core::so3::DEFAULT_ORTHONORMALITY_TOLERANCE;
use puj_core::{PccArm, Pose, pcc};

use crate::convert::{
    IntoPy, array, new_array, read_pose, read_poses, shape_error, to_vec, with_slice, write_pose,
    write_poses,
};

fn finite(argument: &str, v: f64) -> PyResult<f64> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(PyValueError::new_err(format!(
            "{argument} is not finite (got {v})"
        )))
    }
}

/// PCC segment transform `(φ, ψ, l)` (rad, rad, m) → (4, 4).
#[pyfunction]
pub fn pcc_transform<'py>(
    py: Python<'py>,
    phi: f64,
    psi: f64,
    length: f64,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let t = pcc::transform(
        finite("phi", phi)?,
        finite("psi", psi)?,
        finite("length", length)?,
    );
    new_array(py, &[4, 4], |o| write_pose(&t, o))
}

/// Fits `(φ, ψ, l)` to a segment transform (4, 4): ψ ∈ [0, π], l by least squares.
#[pyfunction]
pub fn pcc_from_transform(t: &Bound<'_, PyAny>) -> PyResult<(f64, f64, f64)> {
    let a = array(t, "T")?;
    if a.shape() != [4, 4] {
        return Err(shape_error("T", "(4, 4)", a.shape()));
    }
    let pose = with_slice(&a, |s| {
        read_pose(s, DEFAULT_ORTHONORMALITY_TOLERANCE, "T", 0)
    })?
    .py()?;
    Ok(pcc::from_transform(&pose))
}

/// The PUJ configuration `(d1, θ1, θ2, d2)` equivalent to a PCC arc, shape (4,).
#[pyfunction]
#[pyo3(signature = (phi, psi, length, parametrization="paper"))]
pub fn pcc_to_puj<'py>(
    py: Python<'py>,
    phi: f64,
    psi: f64,
    length: f64,
    parametrization: &str,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let p = crate::convert::parametrization(parametrization)?;
    let q = pcc::to_puj(
        finite("phi", phi)?,
        finite("psi", psi)?,
        finite("length", length)?,
        p,
    );
    new_array(py, &[4], |o| o.copy_from_slice(&q))
}

/// A PCC arm; configuration `c = [φ¹, ψ¹, l¹, …]` of length 3n (rad, rad, m).
#[pyclass(name = "PccArm", module = "puj._core", frozen)]
pub struct PyPccArm {
    arm: PccArm,
}

#[pymethods]
impl PyPccArm {
    #[new]
    #[pyo3(signature = (config=None, *, segments=None))]
    fn new(config: Option<&Bound<'_, PyAny>>, segments: Option<usize>) -> PyResult<Self> {
        let c = crate::config::resolve(config, segments, None)?;
        Ok(Self {
            arm: PccArm::from_config(&c).py()?,
        })
    }

    #[getter]
    fn n_segments(&self) -> usize {
        self.arm.n_segments()
    }

    /// Degrees of freedom, 3n.
    #[getter]
    fn dof(&self) -> usize {
        self.arm.dof()
    }

    /// Frames `T_0^0 … T_0^n`: c (3n,) → (n+1, 4, 4).
    fn forward<'py>(
        &self,
        py: Python<'py>,
        c: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let ca = array(c, "c")?;
        let n1 = self.arm.n_segments() + 1;
        if ca.shape() != [self.arm.dof()] {
            return Err(shape_error(
                "c",
                &format!("({},)", self.arm.dof()),
                ca.shape(),
            ));
        }
        let mut frames = vec![Pose::identity(); n1];
        with_slice(&ca, |cs| self.arm.forward_into(cs, &mut frames))?.py()?;
        new_array(py, &[n1, 4, 4], |o| write_poses(&frames, o))
    }

    /// Fits every segment to measured frames (n+1, 4, 4) → c (3n,).
    fn estimate<'py>(
        &self,
        py: Python<'py>,
        frames: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let fa = array(frames, "frames")?;
        let n1 = self.arm.n_segments() + 1;
        if fa.shape() != [n1, 4, 4] {
            return Err(shape_error("frames", &format!("({n1}, 4, 4)"), fa.shape()));
        }
        let fs = to_vec(&fa)?;
        let tol = DEFAULT_ORTHONORMALITY_TOLERANCE;
        let poses = read_poses(&fs, tol, n1).py()?;
        let mut c = vec![0.0; self.arm.dof()];
        self.arm.estimate_into(&poses, tol, &mut c).py()?;
        new_array(py, &[c.len()], |o| o.copy_from_slice(&c))
    }

    /// Tip Jacobian (6, 3n), rows `[v; ω]` in the base frame.
    fn jacobian<'py>(
        &self,
        py: Python<'py>,
        c: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let ca = array(c, "c")?;
        let dof = self.arm.dof();
        if ca.shape() != [dof] {
            return Err(shape_error("c", &format!("({dof},)"), ca.shape()));
        }
        let mut frames = vec![Pose::identity(); self.arm.n_segments() + 1];
        let mut j = nalgebra::Matrix6xX::zeros(dof);
        with_slice(&ca, |cs| self.arm.jacobian_into(cs, &mut frames, &mut j))?.py()?;
        new_array(py, &[6, dof], |o| write_row_major(&j, o))
    }

    fn __repr__(&self) -> String {
        format!("PccArm(segments={})", self.arm.n_segments())
    }
}
