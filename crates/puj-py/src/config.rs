//! `puj.Config`: the TOML schema, parsed and validated in Rust.

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyString};

use puj_core::Config;

use crate::convert::{IntoPy, parametrization};

/// A validated puj configuration (see `configs/paper_arm.toml`).
#[pyclass(name = "Config", module = "puj._core", frozen, eq)]
#[derive(Clone, PartialEq)]
pub struct PyConfig {
    pub inner: Config,
}

#[pymethods]
impl PyConfig {
    /// Reads and validates a TOML file; errors name the offending key.
    #[staticmethod]
    fn load(path: std::path::PathBuf) -> PyResult<Self> {
        Ok(Self {
            inner: Config::load(path).py()?,
        })
    }

    /// Parses and validates TOML text; errors name the offending key.
    #[staticmethod]
    fn from_toml(text: &str) -> PyResult<Self> {
        Ok(Self {
            inner: Config::from_toml(text).py()?,
        })
    }

    /// The default configuration for `segments` segments of 0.15 m.
    #[staticmethod]
    #[pyo3(signature = (segments=4, parametrization="paper"))]
    fn default(segments: usize, parametrization: &str) -> PyResult<Self> {
        let p = crate::convert::parametrization(parametrization)?;
        Ok(Self {
            inner: Config::with_segments(segments, p).py()?,
        })
    }

    /// The shipped configuration of the paper's four-segment arm (`configs/paper_arm.toml`).
    #[staticmethod]
    fn paper_arm() -> Self {
        Self {
            inner: Config::paper_arm(),
        }
    }

    /// A copy with the keys of a TOML fragment laid over it, validated like a file, e.g.
    /// ``config.merged('[controller]\nmodel = "pcc"')``.
    fn merged(&self, fragment: &str) -> PyResult<Self> {
        Ok(Self {
            inner: self.inner.merged(fragment).py()?,
        })
    }

    /// The whole configuration as TOML text (every default spelled out).
    fn to_toml(&self) -> String {
        self.inner.to_toml()
    }

    /// Section `name` (e.g. ``"mocap"``, ``"valves"``) as a dict with every default spelled
    /// out, as in `to_toml`; unknown names raise `ValueError` listing the sections.
    fn section<'py>(&self, py: Python<'py>, name: &str) -> PyResult<Bound<'py, PyAny>> {
        let table = self.inner.to_table().py()?;
        match table.get(name) {
            Some(section @ toml::Value::Table(_)) => toml_to_py(py, section),
            _ => Err(PyValueError::new_err(format!(
                "section {name:?}: not a section of the configuration (one of {})",
                table
                    .iter()
                    .filter(|(_, v)| v.is_table())
                    .map(|(k, _)| k.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ))),
        }
    }

    /// Number of segments.
    #[getter]
    fn segments(&self) -> usize {
        self.inner.arm.segments
    }

    /// Rest length of every segment (m).
    #[getter]
    fn segment_lengths(&self) -> Vec<f64> {
        self.inner.segment_lengths()
    }

    /// `"paper"` or `"torsion_free"`.
    #[getter]
    fn parametrization(&self) -> &'static str {
        self.inner.arm.parametrization.name()
    }

    /// `actuation.max_pressure_pa`: the highest gauge pressure a valve may command (Pa).
    #[getter]
    fn max_pressure_pa(&self) -> f64 {
        self.inner.actuation.max_pressure_pa
    }

    /// `material.youngs_modulus_pa`: Young's modulus of the rod (Pa).
    #[getter]
    fn youngs_modulus_pa(&self) -> f64 {
        self.inner.material.youngs_modulus_pa
    }

    /// `sim.gravity_m_s2`: gravity in the base frame (m/s²).
    #[getter]
    fn gravity_m_s2(&self) -> (f64, f64, f64) {
        let [x, y, z] = self.inner.sim.gravity_m_s2;
        (x, y, z)
    }

    fn __repr__(&self) -> String {
        format!(
            "Config(segments={}, parametrization={:?})",
            self.inner.arm.segments,
            self.inner.arm.parametrization.name()
        )
    }
}

/// A TOML value as the Python object `tomllib` would give (dates as their text).
fn toml_to_py<'py>(py: Python<'py>, value: &toml::Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match value {
        toml::Value::String(s) => PyString::new(py, s).into_any(),
        toml::Value::Integer(i) => i.into_pyobject(py)?.into_any(),
        toml::Value::Float(f) => f.into_pyobject(py)?.into_any(),
        toml::Value::Boolean(b) => b.into_pyobject(py)?.to_owned().into_any(),
        toml::Value::Datetime(d) => PyString::new(py, &d.to_string()).into_any(),
        toml::Value::Array(items) => {
            let list = PyList::empty(py);
            for item in items {
                list.append(toml_to_py(py, item)?)?;
            }
            list.into_any()
        }
        toml::Value::Table(table) => {
            let dict = PyDict::new(py);
            for (k, v) in table {
                dict.set_item(k, toml_to_py(py, v)?)?;
            }
            dict.into_any()
        }
    })
}

/// The configuration an `Arm(config=None, *, segments=None, parametrization=None)` call means:
/// `config` is a `Config`, a path to a TOML file, or `None` (defaults); explicit keywords
/// override the file.
pub fn resolve(
    config: Option<&Bound<'_, PyAny>>,
    segments: Option<usize>,
    parametrization_name: Option<&str>,
) -> PyResult<Config> {
    let mut c = match config {
        None => Config::default(),
        Some(obj) => {
            if let Ok(c) = obj.cast::<PyConfig>() {
                c.get().inner.clone()
            } else if obj.is_instance_of::<PyString>() || obj.hasattr("__fspath__")? {
                Config::load(obj.extract::<std::path::PathBuf>()?).py()?
            } else {
                return Err(pyo3::exceptions::PyTypeError::new_err(format!(
                    "config: expected puj.Config, a path or None, got {}",
                    obj.get_type().name()?
                )));
            }
        }
    };
    if let Some(n) = segments
        && n != c.arm.segments
    {
        if config.is_some() {
            return Err(pyo3::exceptions::PyValueError::new_err(format!(
                "segments = {n} contradicts the config's arm.segments = {}",
                c.arm.segments
            )));
        }
        c.arm.segments = n;
    }
    if let Some(p) = parametrization_name {
        c.arm.parametrization = parametrization(p)?;
    }
    c.validate().py()?;
    Ok(c)
}
