//! `puj.io.Measurement`: one capture of the segment-end frames, and the array helpers of the
//! loop's bindings (pressures, frames, vectors).

use nalgebra::Vector3;
use numpy::{PyArray1, PyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use puj_core::Pose;
use puj_core::so3::DEFAULT_ORTHONORMALITY_TOLERANCE;
use puj_io::Measurement;

use crate::convert::{IntoPy, array, new_array, read_pose, shape_error, with_slice, write_poses};

pub(crate) fn vec3(obj: &Bound<'_, PyAny>, argument: &str) -> PyResult<Vector3<f64>> {
    let a = array(obj, argument)?;
    match a.shape() {
        [3] => with_slice(&a, |s| Vector3::new(s[0], s[1], s[2])),
        other => Err(shape_error(argument, "(3,)", other)),
    }
}

/// `(n, 4)` pressures (Pa) from an array.
pub(crate) fn read_pressures(obj: &Bound<'_, PyAny>, n: Option<usize>) -> PyResult<Vec<[f64; 4]>> {
    let a = array(obj, "pressures")?;
    match a.shape() {
        [m, 4] if n.is_none_or(|n| n == *m) => with_slice(&a, |s| {
            s.chunks_exact(4)
                .map(|c| [c[0], c[1], c[2], c[3]])
                .collect()
        }),
        other => Err(shape_error(
            "pressures",
            &n.map_or("(n, 4)".to_owned(), |n| format!("({n}, 4)")),
            other,
        )),
    }
}

pub(crate) fn pressures_array<'py>(
    py: Python<'py>,
    p: &[[f64; 4]],
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    new_array(py, &[p.len(), 4], |o| o.copy_from_slice(p.as_flattened()))
}

pub(crate) fn frames_array<'py>(
    py: Python<'py>,
    f: &[Pose],
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    new_array(py, &[f.len(), 4, 4], |o| write_poses(f, o))
}

/// One capture of the segment-end frames: `stamp_s` (local monotonic receive time, s),
/// `frames` (n+1, 4, 4), `valid` (n+1,) bool, `seq`, and the device's own stamp if any.
#[pyclass(name = "Measurement", module = "puj._core", frozen)]
pub struct PyMeasurement {
    pub(crate) inner: Measurement,
}

impl PyMeasurement {
    /// Wraps a measurement a native source produced.
    pub(crate) fn from_inner(inner: Measurement) -> Self {
        Self { inner }
    }
}

#[pymethods]
impl PyMeasurement {
    /// Frames marked valid must be finite rigid transforms (orthonormal rotations, last row
    /// `[0, 0, 0, 1]`); frames marked invalid are not read.
    #[new]
    #[pyo3(signature = (stamp_s, frames, valid=None, seq=0, device_stamp_s=None))]
    fn new(
        stamp_s: f64,
        frames: &Bound<'_, PyAny>,
        valid: Option<Vec<bool>>,
        seq: u64,
        device_stamp_s: Option<f64>,
    ) -> PyResult<Self> {
        if !stamp_s.is_finite() {
            return Err(PyValueError::new_err(format!(
                "stamp_s = {stamp_s} must be finite"
            )));
        }
        let a = array(frames, "frames")?;
        let k = match a.shape() {
            [k, 4, 4] if *k >= 2 => *k,
            other => return Err(shape_error("frames", "(n+1, 4, 4)", other)),
        };
        let valid = valid.unwrap_or_else(|| vec![true; k]);
        if valid.len() != k {
            return Err(PyValueError::new_err(format!(
                "valid: expected {k} flags (one per frame), got {}",
                valid.len()
            )));
        }
        let frames = with_slice(&a, |s| {
            (0..k)
                .map(|i| {
                    if valid[i] {
                        read_pose(
                            &s[16 * i..16 * i + 16],
                            DEFAULT_ORTHONORMALITY_TOLERANCE,
                            "frames",
                            i,
                        )
                    } else {
                        Ok(Pose::identity())
                    }
                })
                .collect::<Result<Vec<_>, _>>()
        })?
        .py()?;
        Ok(Self {
            inner: Measurement {
                stamp_s,
                device_stamp_s,
                seq,
                frames,
                valid,
            },
        })
    }

    #[getter]
    fn stamp_s(&self) -> f64 {
        self.inner.stamp_s
    }

    #[getter]
    fn device_stamp_s(&self) -> Option<f64> {
        self.inner.device_stamp_s
    }

    #[getter]
    fn seq(&self) -> u64 {
        self.inner.seq
    }

    /// (n+1, 4, 4) float64.
    #[getter]
    fn frames<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        frames_array(py, &self.inner.frames)
    }

    /// (n+1,) bool.
    #[getter]
    fn valid<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        PyArray1::from_slice(py, &self.inner.valid)
    }

    fn __repr__(&self) -> String {
        format!(
            "Measurement(stamp_s={}, seq={}, frames={}, valid={}/{})",
            self.inner.stamp_s,
            self.inner.seq,
            self.inner.frames.len(),
            self.inner.valid.iter().filter(|v| **v).count(),
            self.inner.valid.len()
        )
    }
}
