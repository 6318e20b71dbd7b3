//! `puj.TaskSpaceController`: the eq. (5) controller from Python, one call per tick.
//!
//! Only conversion lives here. The tick is a few hundred nanoseconds of Rust, so the GIL is kept
//! (releasing it would cost more than the work); frames are read straight from the numpy buffer
//! into preallocated poses.

use std::sync::Mutex;

use nalgebra::{Vector3, Vector6};
use numpy::{PyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;

use puj_core::Pose;
use puj_core::control::{ControllerState, Scratch, StepInfo, Target, TaskSpaceController};
use puj_io::thread::lock;

use crate::convert::{IntoPy, array, new_array, shape_error, with_slice};

/// A row-major 4×4 `m` as a pose, checking what the core step does not: every entry finite
/// (the first culprit row-major, as `read_pose` reports it) and the last row `[0, 0, 0, 1]`
/// within `tolerance`. Orthonormality of the rotation is left to the core, which checks it on
/// every tick anyway ([`TaskSpaceController::step`] via `Arm::estimate_with` for frames, and for
/// a target pose), with the same `argument` and `index` in the error; checking it here too would
/// do that work twice per tick.
fn read_pose_for_step(
    m: &[f64],
    tolerance: f64,
    argument: &'static str,
    index: usize,
) -> Result<Pose, puj_core::Error> {
    const EXP: u64 = 0x7FF0_0000_0000_0000;
    let bad = m
        .iter()
        .fold(0u64, |acc, v| acc | u64::from(v.to_bits() & EXP == EXP));
    if bad != 0
        && let Some(k) = m.iter().position(|v| !v.is_finite())
    {
        return Err(puj_core::Error::NonFinite {
            argument,
            index: format!("[{index}][{}, {}]", k / 4, k % 4),
            value: m[k],
        });
    }
    let last = m[12]
        .abs()
        .max(m[13].abs())
        .max(m[14].abs())
        .max((m[15] - 1.0).abs());
    if last > tolerance {
        return Err(puj_core::Error::NotHomogeneous {
            argument,
            index,
            deviation: last,
            tolerance,
        });
    }
    Ok(puj_core::so3::pose(
        nalgebra::Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]),
        Vector3::new(m[3], m[7], m[11]),
    ))
}

struct Inner {
    state: ControllerState,
    scratch: Scratch,
    poses: Vec<Pose>,
    last: StepInfo,
}

/// The PUJ (or PCC baseline) task-space controller of paper eq. (5), with its state.
#[pyclass(name = "TaskSpaceController", module = "puj._core", frozen)]
pub struct PyTaskSpaceController {
    config: puj_core::Config,
    ctl: TaskSpaceController,
    inner: Mutex<Inner>,
}

impl PyTaskSpaceController {
    /// The config it was built from and a copy of its state (for `puj.io.Runner`).
    pub fn snapshot(&self) -> (puj_core::Config, puj_core::control::ControllerState) {
        (self.config.clone(), self.with_inner(|i| i.state.clone()))
    }

    fn with_inner<R>(&self, f: impl FnOnce(&mut Inner) -> R) -> R {
        f(&mut lock(&self.inner))
    }
}

/// `target`: a position (3,) or a pose (4, 4), in the frames' world frame.
fn read_target(obj: &Bound<'_, PyAny>, tolerance: f64) -> PyResult<Target> {
    let a = array(obj, "target")?;
    match a.shape() {
        [3] => with_slice(&a, |s| Target::Position(Vector3::new(s[0], s[1], s[2]))),
        [4, 4] => Ok(Target::Pose(
            with_slice(&a, |s| read_pose_for_step(s, tolerance, "target", 0))?.py()?,
        )),
        other => Err(shape_error("target", "(3,) or (4, 4)", other)),
    }
}

/// `target_velocity`: linear (3,) or linear + angular (6,), m/s and rad/s.
fn read_velocity(obj: &Bound<'_, PyAny>) -> PyResult<Vector6<f64>> {
    let a = array(obj, "target_velocity")?;
    match a.shape() {
        [3] => with_slice(&a, |s| Vector6::new(s[0], s[1], s[2], 0.0, 0.0, 0.0)),
        [6] => with_slice(&a, Vector6::from_column_slice),
        other => Err(shape_error("target_velocity", "(3,) or (6,)", other)),
    }
}

#[pymethods]
impl PyTaskSpaceController {
    /// Builds the controller from `config` (a `Config`, a TOML path, or None for the defaults):
    /// `[arm]`, `[estimation]`, `[actuation]` and `[controller]`.
    #[new]
    #[pyo3(signature = (config=None, *, twist=false))]
    fn new(config: Option<&Bound<'_, PyAny>>, twist: bool) -> PyResult<Self> {
        let c = crate::config::resolve(config, None, None)?;
        let ctl = TaskSpaceController::from_config(&c).py()?.with_twist(twist);
        let inner = Inner {
            state: ctl.state(),
            scratch: ctl.scratch(),
            poses: vec![Pose::identity(); ctl.n_segments() + 1],
            last: StepInfo::default(),
        };
        Ok(Self {
            config: c,
            ctl,
            inner: Mutex::new(inner),
        })
    }

    /// Back to rest: zero pressures and torques, empty integral and derivative memory. With
    /// `pressures` (n, 4) in Pa, the controller instead starts from that command (and the
    /// torques it produces), to take over an arm that is already inflated.
    #[pyo3(signature = (pressures=None))]
    fn reset(&self, pressures: Option<&Bound<'_, PyAny>>) -> PyResult<()> {
        let n = self.ctl.n_segments();
        let start = match pressures {
            None => None,
            Some(obj) => {
                let a = array(obj, "pressures")?;
                if a.shape() != [n, 4] {
                    return Err(shape_error("pressures", &format!("({n}, 4)"), a.shape()));
                }
                Some(with_slice(&a, |s| {
                    s.chunks_exact(4)
                        .map(|c| [c[0], c[1], c[2], c[3]])
                        .collect::<Vec<_>>()
                })?)
            }
        };
        self.with_inner(|i| -> PyResult<()> {
            match &start {
                None => i.state.reset(),
                Some(p) => i.state.start_from(self.ctl.actuation(), p).py()?,
            }
            i.last = StepInfo::default();
            Ok(())
        })
    }

    /// The generalized forces `(τ_y, τ_x, F_z)` per segment (n, 3) (N·m, N·m, N) that chamber
    /// pressures (n, 4) in Pa produce under the controller's mapping (paper eq. 7).
    fn torques_of<'py>(
        &self,
        py: Python<'py>,
        pressures: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let n = self.ctl.n_segments();
        let a = array(pressures, "pressures")?;
        if a.shape() != [n, 4] {
            return Err(shape_error("pressures", &format!("({n}, 4)"), a.shape()));
        }
        let mut tau = vec![0.0; 3 * n];
        with_slice(&a, |s| self.ctl.actuation().torques_into(s, &mut tau))?.py()?;
        new_array(py, &[n, 3], |o| o.copy_from_slice(&tau))
    }

    /// One control tick. `frames` (n+1, 4, 4) as measured (any world frame), `target` a tip
    /// position (3,) or pose (4, 4) in that frame, `dt` the measured period (s, in (0, 1]),
    /// `target_velocity` an optional feed-forward (3,) or (6,) (m/s, rad/s). Returns the
    /// chamber pressures (n, 4) in Pa, order p1..p4. Bad input raises ValueError and leaves
    /// the controller's state unchanged.
    #[pyo3(signature = (frames, target, dt, target_velocity=None))]
    fn update<'py>(
        &self,
        py: Python<'py>,
        frames: &Bound<'py, PyAny>,
        target: &Bound<'py, PyAny>,
        dt: f64,
        target_velocity: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let n = self.ctl.n_segments();
        let tol = self.ctl.estimator().orthonormality_tolerance;
        let fa = array(frames, "frames")?;
        if fa.shape() != [n + 1, 4, 4] {
            return Err(shape_error(
                "frames",
                &format!("({}, 4, 4)", n + 1),
                fa.shape(),
            ));
        }
        let target = read_target(target, tol)?;
        let velocity = match target_velocity {
            None => None,
            Some(v) if v.is_none() => None,
            Some(v) => Some(read_velocity(v)?),
        };
        self.with_inner(|inner| -> PyResult<_> {
            with_slice(&fa, |s| -> Result<(), puj_core::Error> {
                for (i, p) in inner.poses.iter_mut().enumerate() {
                    *p = read_pose_for_step(&s[16 * i..16 * i + 16], tol, "frames", i)?;
                }
                Ok(())
            })?
            .py()?;
            inner.last = self
                .ctl
                .update(
                    &mut inner.state,
                    &mut inner.scratch,
                    &inner.poses,
                    &target,
                    velocity.as_ref(),
                    dt,
                )
                .py()?;
            new_array(py, &[n, 4], |o| {
                for (p, chunk) in inner.state.pressures.iter().zip(o.chunks_exact_mut(4)) {
                    chunk.copy_from_slice(p);
                }
            })
        })
    }

    /// Number of segments n.
    #[getter]
    fn n_segments(&self) -> usize {
        self.ctl.n_segments()
    }

    /// Nominal control rate (Hz) from `[controller] rate_hz`.
    #[getter]
    fn rate_hz(&self) -> f64 {
        self.ctl.config().rate_hz
    }

    /// `"position"` or `"pose"`.
    #[getter]
    fn task(&self) -> &'static str {
        self.ctl.config().task.name()
    }

    /// `"puj"` or `"pcc"` (the baseline).
    #[getter]
    fn model(&self) -> &'static str {
        self.ctl.config().model.name()
    }

    /// `(p_min, p_max)` of the commands (Pa).
    #[getter]
    fn pressure_limits(&self) -> (f64, f64) {
        self.ctl.actuation().limits()
    }

    /// The last command (n, 4) in Pa (zeros after reset).
    #[getter]
    fn pressures<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let n = self.ctl.n_segments();
        self.with_inner(|i| {
            new_array(py, &[n, 4], |o| {
                for (p, chunk) in i.state.pressures.iter().zip(o.chunks_exact_mut(4)) {
                    chunk.copy_from_slice(p);
                }
            })
        })
    }

    /// Accumulated generalized forces (n, 3): `(τ_y, τ_x, F_z)` per segment (N·m, N·m, N).
    #[getter]
    fn torques<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let n = self.ctl.n_segments();
        self.with_inner(|i| {
            new_array(py, &[n, 3], |o| {
                for (t, chunk) in i.state.torques.iter().zip(o.chunks_exact_mut(3)) {
                    chunk.copy_from_slice(t);
                }
            })
        })
    }

    /// `∫e dt` (6,) in the base frame (m·s, rad·s).
    #[getter]
    fn integral<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        self.with_inner(|i| new_array(py, &[6], |o| o.copy_from_slice(i.state.integral.as_slice())))
    }

    /// Completed ticks since the last reset.
    #[getter]
    fn ticks(&self) -> u64 {
        self.with_inner(|i| i.state.ticks)
    }

    /// Whether the last command hit a pressure or slew-rate limit.
    #[getter]
    fn saturated(&self) -> bool {
        self.with_inner(|i| i.state.saturated)
    }

    /// Tip position error of the last successful tick (m).
    #[getter]
    fn position_error_m(&self) -> f64 {
        self.with_inner(|i| i.last.position_error_m)
    }

    /// Tip orientation error of the last successful tick (rad; 0 for position targets).
    #[getter]
    fn orientation_error_rad(&self) -> f64 {
        self.with_inner(|i| i.last.orientation_error_rad)
    }

    /// The tip load (kg) the last successful tick assumed beyond what the calibration counted
    /// (its `StepInfo::load_kg`): the estimate of `controller.load_estimation_s` (0 when it is
    /// off, and after `reset`).
    #[getter]
    fn load_kg(&self) -> f64 {
        self.with_inner(|i| i.last.load_kg)
    }

    fn __repr__(&self) -> String {
        format!(
            "TaskSpaceController(segments={}, model={:?}, task={:?})",
            self.ctl.n_segments(),
            self.ctl.config().model.name(),
            self.ctl.config().task.name()
        )
    }
}
