//! `puj.io.Trajectory`: a piecewise-linear reference from CSV.

use std::path::PathBuf;

use nalgebra::Vector6;
use numpy::PyArrayDyn;
use pyo3::exceptions::{PyOSError, PyValueError};
use pyo3::prelude::*;

use puj_core::control::Target;
use puj_io::Reference;
use puj_io::reference::Trajectory;

use crate::convert::new_array;
use crate::error::io_err;

/// A piecewise-linear trajectory of tip positions (optionally poses) from a CSV file or text
/// with a header `t,x,y,z` or `t,x,y,z,qx,qy,qz,qw` (s, m, unit quaternion).
#[pyclass(name = "Trajectory", module = "puj._core", frozen)]
pub struct PyTrajectory {
    pub(crate) inner: Trajectory,
}

#[pymethods]
impl PyTrajectory {
    /// Parses CSV text.
    #[staticmethod]
    fn from_csv(text: &str) -> PyResult<Self> {
        Ok(Self {
            inner: Trajectory::from_csv(text).map_err(io_err)?,
        })
    }

    /// Reads a CSV file.
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        let text = std::fs::read_to_string(&path)
            .map_err(|e| PyOSError::new_err(format!("{}: {e}", path.display())))?;
        Trajectory::from_csv(&text)
            .map(|inner| Self { inner })
            .map_err(|e| PyValueError::new_err(format!("{}: {e}", path.display())))
    }

    /// Duration from the first to the last sample (s).
    #[getter]
    fn duration_s(&self) -> f64 {
        self.inner.duration_s()
    }

    /// `(target, velocity)` at `t_s`: a position (3,) or pose (4, 4), and `[v; ω]` (6,).
    fn at<'py>(
        &self,
        py: Python<'py>,
        t_s: f64,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyArrayDyn<f64>>)> {
        let (t, v) = self.inner.clone().at(t_s).map_err(io_err)?;
        let v = v.unwrap_or_else(Vector6::zeros);
        let target = match t {
            Target::Position(p) => new_array(py, &[3], |o| o.copy_from_slice(p.as_slice()))?,
            Target::Pose(p) => new_array(py, &[4, 4], |o| crate::convert::write_pose(&p, o))?,
        };
        Ok((
            target.into_any(),
            new_array(py, &[6], |o| o.copy_from_slice(v.as_slice()))?,
        ))
    }
}
