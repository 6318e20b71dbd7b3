//! numpy ⇄ Rust conversion and the one place where core errors become Python exceptions.

use numpy::{PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::{PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use puj_core::so3::{Pose, pose_from_matrix};
use puj_core::{Error, Parametrization};

pyo3::create_exception!(
    _core,
    ConvergenceError,
    pyo3::exceptions::PyRuntimeError,
    "An iterative solver stopped before meeting its tolerance."
);

/// Converts a core error: bad input → `ValueError`, non-convergence → `ConvergenceError`,
/// file problems → `OSError`.
pub fn err(e: Error) -> PyErr {
    let msg = e.to_string();
    exception(&e, msg)
}

fn exception(e: &Error, msg: String) -> PyErr {
    match e.root() {
        Error::NotConverged { .. } => ConvergenceError::new_err(msg),
        Error::Io { .. } => PyOSError::new_err(msg),
        _ => PyValueError::new_err(msg),
    }
}

/// Extension trait turning `puj_core::Result` into `PyResult`.
pub trait IntoPy<T> {
    fn py(self) -> PyResult<T>;
}

impl<T> IntoPy<T> for Result<T, Error> {
    fn py(self) -> PyResult<T> {
        self.map_err(err)
    }
}

/// A C-contiguous float64 array: the argument itself when it already is one, otherwise
/// `numpy.ascontiguousarray(obj, dtype=float64)`.
pub fn array<'py>(
    obj: &Bound<'py, PyAny>,
    argument: &str,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    if let Ok(a) = obj.cast::<PyArrayDyn<f64>>()
        && a.is_c_contiguous()
    {
        return Ok(a.clone());
    }
    let py = obj.py();
    let kwargs = PyDict::new(py);
    kwargs.set_item("dtype", "float64")?;
    let converted = py
        .import("numpy")?
        .call_method("ascontiguousarray", (obj,), Some(&kwargs))
        .map_err(|e| {
            PyValueError::new_err(format!(
                "{argument}: expected an array of real numbers, got {} ({e})",
                obj.get_type()
                    .name()
                    .map(|n| n.to_string())
                    .unwrap_or_default()
            ))
        })?;
    converted
        .cast_into::<PyArrayDyn<f64>>()
        .map_err(|_| PyValueError::new_err(format!("{argument}: could not convert to float64")))
}

/// A copy of the array's data (for work done without the GIL).
pub fn to_vec(a: &Bound<'_, PyArrayDyn<f64>>) -> PyResult<Vec<f64>> {
    a.to_vec()
        .map_err(|e| PyRuntimeError::new_err(format!("array is not contiguous: {e}")))
}

/// Runs `f` on the array's data without copying. The GIL is held for the whole call and no
/// Python code runs inside `f`, so nothing can mutate the buffer meanwhile.
pub fn with_slice<R>(a: &Bound<'_, PyArrayDyn<f64>>, f: impl FnOnce(&[f64]) -> R) -> PyResult<R> {
    // SAFETY: see above; the array is C-contiguous (checked by `array`).
    let s = unsafe { a.as_slice() }
        .map_err(|e| PyRuntimeError::new_err(format!("array is not contiguous: {e}")))?;
    Ok(f(s))
}

/// A new zeroed float64 array of `shape`, filled by `f`.
pub fn new_array<'py>(
    py: Python<'py>,
    shape: &[usize],
    f: impl FnOnce(&mut [f64]),
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let out = PyArrayDyn::<f64>::zeros(py, shape, false);
    // SAFETY: freshly created, C-contiguous, not shared with anything yet.
    let s = unsafe { out.as_slice_mut() }
        .map_err(|e| PyRuntimeError::new_err(format!("array is not contiguous: {e}")))?;
    f(s);
    Ok(out)
}

/// `ValueError` for an argument of the wrong shape.
pub fn shape_error(argument: &str, expected: &str, got: &[usize]) -> PyErr {
    PyValueError::new_err(format!(
        "{argument}: expected shape {expected}, got {}",
        fmt_shape(got)
    ))
}

pub fn fmt_shape(s: &[usize]) -> String {
    match s.len() {
        1 => format!("({},)", s[0]),
        _ => format!(
            "({})",
            s.iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// Writes a pose as 16 row-major homogeneous-matrix entries.
#[inline]
pub fn write_pose(p: &Pose, out: &mut [f64]) {
    let r = p.rotation.matrix();
    let t = &p.translation.vector;
    for i in 0..3 {
        out[4 * i] = r[(i, 0)];
        out[4 * i + 1] = r[(i, 1)];
        out[4 * i + 2] = r[(i, 2)];
        out[4 * i + 3] = t[i];
    }
    out[12..16].copy_from_slice(&[0.0, 0.0, 0.0, 1.0]);
}

/// Reads 16 row-major entries as a validated pose (`argument[index]` in errors).
#[inline]
pub fn read_pose(
    m: &[f64],
    tolerance: f64,
    argument: &'static str,
    index: usize,
) -> Result<Pose, Error> {
    pose_from_matrix(
        &nalgebra::Matrix4::from_row_slice(m),
        tolerance,
        argument,
        index,
    )
}

/// Parses a parametrization name.
pub fn parametrization(name: &str) -> PyResult<Parametrization> {
    Parametrization::parse(name).py()
}

/// Reads `poses_per_item`-sized groups of row-major 4×4 matrices as validated poses; errors name
/// the batch item when there is more than one group.
pub fn read_poses(m: &[f64], tolerance: f64, poses_per_item: usize) -> Result<Vec<Pose>, Error> {
    let count = m.len() / 16;
    let batch = count > poses_per_item;
    (0..count)
        .map(|k| {
            let (item, index) = (k / poses_per_item, k % poses_per_item);
            read_pose(&m[16 * k..16 * k + 16], tolerance, "frames", index)
                .map_err(|e| if batch { e.in_batch(item) } else { e })
        })
        .collect()
}

/// Writes poses as consecutive row-major 4×4 matrices.
pub fn write_poses(poses: &[Pose], out: &mut [f64]) {
    for (p, o) in poses.iter().zip(out.chunks_exact_mut(16)) {
        write_pose(p, o);
    }
}
