//! `puj.sim.SoftArmSim` and its static `StaticState`: the Cosserat-rod simulator from Python.
//! Only conversion lives here; solves and steps run without the GIL.

use nalgebra::Vector3;
use numpy::{PyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use puj_sim::{Loads, SoftArmSim, StaticSolution, TipSpring};

use crate::convert::{IntoPy, array, new_array, shape_error, to_vec, write_poses};

/// `(3,)` vector argument (finiteness is checked by the core, naming the argument).
fn vec3(obj: &Bound<'_, PyAny>, argument: &str) -> PyResult<Vector3<f64>> {
    let a = array(obj, argument)?;
    if a.shape() != [3] {
        return Err(shape_error(argument, "(3,)", a.shape()));
    }
    let v = to_vec(&a)?;
    Ok(Vector3::new(v[0], v[1], v[2]))
}

/// `(n, 4)` pressures (Pa).
fn pressures(obj: &Bound<'_, PyAny>, n: usize) -> PyResult<Vec<[f64; 4]>> {
    let a = array(obj, "pressures")?;
    if a.shape() != [n, 4] {
        return Err(shape_error("pressures", &format!("({n}, 4)"), a.shape()));
    }
    let v = to_vec(&a)?;
    Ok(v.chunks_exact(4)
        .map(|r| [r[0], r[1], r[2], r[3]])
        .collect())
}

fn frames_array<'py>(
    py: Python<'py>,
    frames: &[puj_core::Pose],
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    new_array(py, &[frames.len(), 4, 4], |o| write_poses(frames, o))
}

fn points_array<'py>(
    py: Python<'py>,
    points: &[Vector3<f64>],
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    new_array(py, &[points.len(), 3], |o| {
        for (p, chunk) in points.iter().zip(o.chunks_exact_mut(3)) {
            chunk.copy_from_slice(p.as_slice());
        }
    })
}

/// A static equilibrium of the simulated arm.
#[pyclass(name = "StaticState", module = "puj._core", frozen)]
pub struct PyStaticState {
    inner: StaticSolution,
}

#[pymethods]
impl PyStaticState {
    /// Segment-end frames `T_0^0 … T_0^n`, shape (n+1, 4, 4); frames[0] is the base.
    #[getter]
    fn frames<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        frames_array(py, &self.inner.frames)
    }

    /// Centreline points (m, base frame), shape (m, 3).
    #[getter]
    fn centerline<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        points_array(py, &self.inner.centerline)
    }

    /// Reference arc length of every centreline point (m), shape (m,).
    #[getter]
    fn arc_length<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let s = &self.inner.arc_length;
        new_array(py, &[s.len()], |o| o.copy_from_slice(s))
    }

    /// Whether the boundary residual met the tolerance.
    #[getter]
    fn converged(&self) -> bool {
        self.inner.converged
    }

    /// Scaled tip residual (∞-norm; forces in EI/L², moments in EI/L).
    #[getter]
    fn residual(&self) -> f64 {
        self.inner.residual
    }

    /// Newton iterations used.
    #[getter]
    fn iterations(&self) -> usize {
        self.inner.iterations
    }

    /// Internal force at the base (N, base frame), shape (3,).
    #[getter]
    fn base_force<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let v = self.inner.base_force_n;
        new_array(py, &[3], |o| o.copy_from_slice(v.as_slice()))
    }

    /// Internal moment at the base (N·m, base frame), shape (3,).
    #[getter]
    fn base_moment<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let v = self.inner.base_moment_nm;
        new_array(py, &[3], |o| o.copy_from_slice(v.as_slice()))
    }

    /// The pressures (Pa) this state was solved for, shape (n, 4).
    #[getter]
    fn pressures<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let p = &self.inner.pressures;
        new_array(py, &[p.len(), 4], |o| {
            for (row, chunk) in p.iter().zip(o.chunks_exact_mut(4)) {
                chunk.copy_from_slice(row);
            }
        })
    }

    fn __repr__(&self) -> String {
        format!(
            "StaticState(converged={}, residual={:.3e}, iterations={}, tip={:?})",
            if self.inner.converged {
                "True"
            } else {
                "False"
            },
            self.inner.residual,
            self.inner.iterations,
            self.inner
                .frames
                .last()
                .map(|f| [f.translation.x, f.translation.y, f.translation.z])
                .unwrap_or_default()
        )
    }
}

/// A Cosserat-rod simulation of the arm of `config` (a `puj.Config` or a TOML path): static
/// solves and a dynamic rod stepped in time. SI units; pressures (n, 4) in Pa.
#[pyclass(name = "SoftArmSim", module = "puj._core")]
pub struct PySoftArmSim {
    sim: SoftArmSim,
}

impl PySoftArmSim {
    fn loads(
        &self,
        tip_mass: f64,
        tip_force: Option<&Bound<'_, PyAny>>,
        tip_moment: Option<&Bound<'_, PyAny>>,
        gravity: Option<&Bound<'_, PyAny>>,
        tip_spring: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Loads> {
        let mut l = Loads::unloaded(self.sim.model().gravity_m_s2);
        l.tip_mass_kg = tip_mass;
        if let Some(f) = tip_force {
            l.tip_force_n = vec3(f, "tip_force")?;
        }
        if let Some(m) = tip_moment {
            l.tip_moment_nm = vec3(m, "tip_moment")?;
        }
        if let Some(g) = gravity {
            l.gravity_m_s2 = vec3(g, "gravity")?;
        }
        if let Some(s) = tip_spring {
            let (anchor, k): (Bound<'_, PyAny>, f64) = s.extract().map_err(|_| {
                PyValueError::new_err(
                    "tip_spring: expected (anchor (3,) in m, stiffness in N/m) or None",
                )
            })?;
            l.tip_spring = Some(TipSpring {
                anchor_m: vec3(&anchor, "tip_spring.anchor")?,
                stiffness_n_m: k,
            });
        }
        l.check().py()?;
        Ok(l)
    }
}

#[pymethods]
impl PySoftArmSim {
    #[new]
    fn new(config: &Bound<'_, PyAny>) -> PyResult<Self> {
        let c = crate::config::resolve(Some(config), None, None)?;
        Ok(Self {
            sim: SoftArmSim::from_config(&c).py()?,
        })
    }

    /// Number of segments n.
    #[getter]
    fn n_segments(&self) -> usize {
        self.sim.n_segments()
    }

    /// Static equilibrium for `pressures` (n, 4) Pa (None: all zero) under dead loads in the
    /// base frame: a tip mass (kg), tip force (N), tip moment (N·m) and gravity (m/s², None: the
    /// config's). Warm-started from the last converged solve; check `.converged`.
    #[pyo3(signature = (pressures=None, *, tip_mass=0.0, tip_force=None, tip_moment=None, gravity=None, tip_spring=None))]
    #[allow(clippy::too_many_arguments)]
    fn solve_static(
        &mut self,
        py: Python<'_>,
        pressures: Option<&Bound<'_, PyAny>>,
        tip_mass: f64,
        tip_force: Option<&Bound<'_, PyAny>>,
        tip_moment: Option<&Bound<'_, PyAny>>,
        gravity: Option<&Bound<'_, PyAny>>,
        tip_spring: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<PyStaticState> {
        let n = self.sim.n_segments();
        let p = match pressures {
            Some(p) => self::pressures(p, n)?,
            None => vec![[0.0; 4]; n],
        };
        let loads = self.loads(tip_mass, tip_force, tip_moment, gravity, tip_spring)?;
        let sim = &mut self.sim;
        let inner = py.detach(|| sim.solve_static(&p, &loads)).py()?;
        Ok(PyStaticState { inner })
    }

    /// Resets the dynamic rod to a static state (its pressures and loads included), or with
    /// None straight at rest with zero pressures (loads kept). Time restarts at 0.
    #[pyo3(signature = (state=None))]
    fn reset(&mut self, state: Option<PyRef<'_, PyStaticState>>) -> PyResult<()> {
        self.sim.reset(state.as_ref().map(|s| &s.inner)).py()
    }

    /// Sets the chamber pressures (n, 4) in Pa, within [min_pressure_pa, max_pressure_pa].
    fn set_pressures(&mut self, p: &Bound<'_, PyAny>) -> PyResult<()> {
        let p = pressures(p, self.sim.n_segments())?;
        self.sim.set_pressures(&p).py()
    }

    /// The current pressures (Pa), shape (n, 4).
    #[getter]
    fn pressures<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let p = self.sim.pressures();
        new_array(py, &[p.len(), 4], |o| {
            for (row, chunk) in p.iter().zip(o.chunks_exact_mut(4)) {
                chunk.copy_from_slice(row);
            }
        })
    }

    /// Sets all loads of the dynamic rod (unspecified ones: none; gravity None: the config's).
    /// `tip_spring` is `(anchor (3,), stiffness N/m)`: force −k (p_tip − anchor).
    #[pyo3(signature = (*, tip_mass=0.0, tip_force=None, tip_moment=None, gravity=None, tip_spring=None))]
    fn set_loads(
        &mut self,
        tip_mass: f64,
        tip_force: Option<&Bound<'_, PyAny>>,
        tip_moment: Option<&Bound<'_, PyAny>>,
        gravity: Option<&Bound<'_, PyAny>>,
        tip_spring: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        let l = self.loads(tip_mass, tip_force, tip_moment, gravity, tip_spring)?;
        self.sim.set_loads(&l).py()
    }

    /// Advances the dynamic rod by `dt` seconds (substepped internally for stability).
    fn step(&mut self, py: Python<'_>, dt: f64) -> PyResult<()> {
        let sim = &mut self.sim;
        py.detach(|| sim.step(dt)).py()
    }

    /// Segment-end frames of the dynamic rod, shape (n+1, 4, 4).
    fn frames<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        frames_array(py, &self.sim.frames())
    }

    /// Node positions of the dynamic rod (m), shape (n·E+1, 3).
    fn centerline<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        points_array(py, self.sim.centerline())
    }

    /// Mechanical energy of the dynamic rod (J).
    fn energy(&self) -> f64 {
        self.sim.energy()
    }

    /// Simulated time since the last reset (s).
    #[getter]
    fn time(&self) -> f64 {
        self.sim.time()
    }

    /// Largest internal substep (s).
    #[getter]
    fn stable_time_step(&self) -> f64 {
        self.sim.stable_time_step()
    }

    /// Forgets the static warm start.
    fn clear_warm_start(&mut self) {
        self.sim.clear_warm_start();
    }
}

/// Adds `SoftArmSim` and `StaticState` to the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySoftArmSim>()?;
    m.add_class::<PyStaticState>()?;
    Ok(())
}
