//! `puj.Arm` and `puj.segment_transform`: PUJ kinematics from Python.

use std::sync::Mutex;

use nalgebra::MatrixXx6;
use numpy::{PyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use puj_core::estimation::Estimator;
use puj_core::kinematics::write_row_major;
use puj_core::{Arm, ArmData, DampedLeastSquares, EstimationMethod, Pose, SegmentDiagnostics};
use puj_io::thread::lock;

use crate::convert::{
    IntoPy, array, new_array, read_poses, shape_error, to_vec, with_slice, write_pose, write_poses,
};

/// A PUJ arm model: n segments, each `(d1, θ1, θ2, d2)` in (m, rad, rad, m); with
/// `twist=True` each `(d1, θ1, θ2, d2, γ)`, γ the unactuated twist about the tip axis (rad).
#[pyclass(name = "Arm", module = "puj._core", frozen)]
pub struct PyArm {
    arm: Arm,
    data: Mutex<ArmData>,
}

/// `(batch, item)` for an array of items of `item_len` values: `(item_len,)` or `(B, item_len)`.
fn batch_of(argument: &str, shape: &[usize], item: &[usize]) -> PyResult<Option<usize>> {
    let k = item.len();
    if shape == item {
        Ok(None)
    } else if shape.len() == k + 1 && &shape[1..] == item {
        Ok(Some(shape[0]))
    } else {
        let dims = item
            .iter()
            .map(|d| d.to_string())
            .collect::<Vec<_>>()
            .join(", ");
        let single = if k == 1 {
            format!("({dims},)")
        } else {
            format!("({dims})")
        };
        Err(shape_error(
            argument,
            &format!("{single} or (B, {dims})"),
            shape,
        ))
    }
}

impl PyArm {
    fn with_data<R>(&self, f: impl FnOnce(&mut ArmData) -> R) -> R {
        f(&mut lock(&self.data))
    }

    fn frames_shape(&self, batch: Option<usize>) -> Vec<usize> {
        let n1 = self.arm.n_segments() + 1;
        match batch {
            None => vec![n1, 4, 4],
            Some(b) => vec![b, n1, 4, 4],
        }
    }

    fn estimator(
        &self,
        method: Option<&str>,
        epsilon_rad: Option<f64>,
        position_noise_m: Option<f64>,
    ) -> PyResult<Estimator> {
        let mut e = Estimator::from(self.arm.estimation());
        if let Some(m) = method {
            e.method = EstimationMethod::parse(m).py()?;
        }
        if let Some(eps) = epsilon_rad {
            if !(eps.is_finite() && (0.0..=1.0).contains(&eps)) {
                return Err(PyValueError::new_err(format!(
                    "epsilon_rad = {eps} must lie in [0, 1]"
                )));
            }
            e.epsilon_rad = eps;
        }
        if let Some(s) = position_noise_m {
            if !(s.is_finite() && (0.0..=1.0).contains(&s)) {
                return Err(PyValueError::new_err(format!(
                    "position_noise_m = {s} must lie in [0, 1]"
                )));
            }
            e.position_noise_m = s;
        }
        Ok(e)
    }
}

#[pymethods]
impl PyArm {
    #[new]
    #[pyo3(signature = (config=None, *, segments=None, parametrization=None, twist=false))]
    fn new(
        config: Option<&Bound<'_, PyAny>>,
        segments: Option<usize>,
        parametrization: Option<&str>,
        twist: bool,
    ) -> PyResult<Self> {
        let c = crate::config::resolve(config, segments, parametrization)?;
        let arm = Arm::from_config(&c).py()?.with_twist(twist);
        let data = Mutex::new(arm.data());
        Ok(Self { arm, data })
    }

    /// Number of segments n.
    #[getter]
    fn n_segments(&self) -> usize {
        self.arm.n_segments()
    }

    /// Degrees of freedom, 4n (5n with the twist).
    #[getter]
    fn dof(&self) -> usize {
        self.arm.dof()
    }

    /// Whether each segment carries the twist γ.
    #[getter]
    fn twist(&self) -> bool {
        self.arm.has_twist()
    }

    /// `"paper"` or `"torsion_free"`.
    #[getter]
    fn parametrization(&self) -> &'static str {
        self.arm.parametrization().name()
    }

    /// Rest length of every segment (m), shape (n,).
    #[getter]
    fn segment_lengths<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let l = self.arm.segment_lengths();
        new_array(py, &[l.len()], |o| o.copy_from_slice(l))
    }

    /// The straight configuration at rest length, shape (4n,).
    fn rest_configuration<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let q = self.arm.rest_configuration();
        new_array(py, &[q.len()], |o| o.copy_from_slice(&q))
    }

    /// Frames `T_0^0 … T_0^n`: q (4n,) → (n+1, 4, 4); batch (B, 4n) → (B, n+1, 4, 4).
    fn forward<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let qa = array(q, "q")?;
        let dof = self.arm.dof();
        let n1 = self.arm.n_segments() + 1;
        match batch_of("q", qa.shape(), &[dof])? {
            None => with_slice(&qa, |qs| {
                self.with_data(|d| -> PyResult<_> {
                    self.arm.forward(qs, d).py()?;
                    new_array(py, &self.frames_shape(None), |o| write_poses(&d.frames, o))
                })
            })?,
            Some(b) => {
                let qs = to_vec(&qa)?;
                let frames = py
                    .detach(|| {
                        let mut frames = vec![Pose::identity(); b * n1];
                        self.arm.forward_batch(&qs, &mut frames).map(|_| frames)
                    })
                    .py()?;
                new_array(py, &self.frames_shape(Some(b)), |o| write_poses(&frames, o))
            }
        }
    }

    /// Tip pose `T_0^n`: q (4n,) → (4, 4); batch (B, 4n) → (B, 4, 4).
    fn tip<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let qa = array(q, "q")?;
        let dof = self.arm.dof();
        match batch_of("q", qa.shape(), &[dof])? {
            None => {
                let t = with_slice(&qa, |qs| self.arm.tip(qs))?.py()?;
                new_array(py, &[4, 4], |o| write_pose(&t, o))
            }
            Some(b) => {
                let qs = to_vec(&qa)?;
                let tips = py
                    .detach(|| {
                        let mut tips = vec![Pose::identity(); b];
                        self.arm.tip_batch(&qs, &mut tips).map(|_| tips)
                    })
                    .py()?;
                new_array(py, &[b, 4, 4], |o| write_poses(&tips, o))
            }
        }
    }

    /// Configuration from measured frames {S0..Sn} in any common world frame.
    ///
    /// frames (n+1, 4, 4) → q (4n,); batch (B, n+1, 4, 4) → (B, 4n). `method` is
    /// `"regularized"` (default: each tip axis exactly, `(d1, d2)` by least squares pulled toward
    /// `d1 = d2` by `position_noise_m`, no gate), `"robust"` (the same with the ε gate) or
    /// `"paper"` (eq. 3). With
    /// `return_diagnostics=True` also returns a dict of per-segment arrays `twist_rad`,
    /// `position_residual_m`, `axis_error_rad`, each (n,) or (B, n).
    #[pyo3(signature = (frames, method=None, *, epsilon_rad=None, position_noise_m=None, return_diagnostics=false))]
    fn estimate<'py>(
        &self,
        py: Python<'py>,
        frames: &Bound<'py, PyAny>,
        method: Option<&str>,
        epsilon_rad: Option<f64>,
        position_noise_m: Option<f64>,
        return_diagnostics: bool,
    ) -> PyResult<Bound<'py, PyAny>> {
        let est = self.estimator(method, epsilon_rad, position_noise_m)?;
        let fa = array(frames, "frames")?;
        let n = self.arm.n_segments();
        let dof = self.arm.dof();
        let batch = batch_of("frames", fa.shape(), &[n + 1, 4, 4])?;
        let b = batch.unwrap_or(1);
        let tol = est.orthonormality_tolerance;
        let run = |fs: &[f64]| -> Result<(Vec<f64>, Vec<SegmentDiagnostics>), puj_core::Error> {
            let poses = read_poses(fs, tol, n + 1)?;
            let mut q = vec![0.0; b * dof];
            let mut diag = vec![SegmentDiagnostics::default(); b * n];
            self.arm
                .estimate_batch(&poses, &est, &mut q, Some(&mut diag))
                .map_err(|e| match batch {
                    // A single configuration is not a batch: report the error itself.
                    None => e.root().clone(),
                    Some(_) => e,
                })?;
            Ok((q, diag))
        };
        let (q, diag) = match batch {
            None => with_slice(&fa, run)?,
            Some(_) => {
                let fs = to_vec(&fa)?;
                py.detach(|| run(&fs))
            }
        }
        .py()?;
        let (qshape, dshape) = match batch {
            None => (vec![dof], vec![n]),
            Some(b) => (vec![b, dof], vec![b, n]),
        };
        let qarr = new_array(py, &qshape, |o| o.copy_from_slice(&q))?;
        if !return_diagnostics {
            return Ok(qarr.into_any());
        }
        let d = pyo3::types::PyDict::new(py);
        type Field = (&'static str, fn(&SegmentDiagnostics) -> f64);
        let fields: [Field; 3] = [
            ("twist_rad", |s| s.twist_rad),
            ("position_residual_m", |s| s.position_residual_m),
            ("axis_error_rad", |s| s.axis_error_rad),
        ];
        for (name, get) in fields {
            let a = new_array(py, &dshape, |o| {
                for (v, s) in o.iter_mut().zip(&diag) {
                    *v = get(s);
                }
            })?;
            d.set_item(name, a)?;
        }
        Ok((qarr, d).into_pyobject(py)?.into_any())
    }

    /// Tip Jacobian (6, 4n), rows `[vx, vy, vz, ωx, ωy, ωz]` in the base frame; batch
    /// (B, 4n) → (B, 6, 4n). `method="analytic"` (default) or `"finite_difference"` (the
    /// paper's forward differences with `step`).
    #[pyo3(signature = (q, method="analytic", *, step=1e-6))]
    fn jacobian<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        method: &str,
        step: f64,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let fd = match method {
            "analytic" => false,
            "finite_difference" => true,
            _ => {
                return Err(PyValueError::new_err(format!(
                    "method: unknown value {method:?}; expected one of \"analytic\", \"finite_difference\""
                )));
            }
        };
        if !(step.is_finite() && step > 0.0 && step < 1.0) {
            return Err(PyValueError::new_err(format!(
                "step = {step} must lie in (0, 1)"
            )));
        }
        let qa = array(q, "q")?;
        let dof = self.arm.dof();
        let fd_step = fd.then_some(step);
        match batch_of("q", qa.shape(), &[dof])? {
            None => with_slice(&qa, |qs| {
                self.with_data(|d| -> PyResult<_> {
                    match fd_step {
                        None => self.arm.jacobian(qs, d),
                        Some(h) => self.arm.jacobian_finite_difference(qs, h, d),
                    }
                    .py()?;
                    new_array(py, &[6, dof], |o| write_row_major(&d.jacobian, o))
                })
            })?,
            Some(b) => {
                let qs = to_vec(&qa)?;
                let out = py
                    .detach(|| {
                        let mut d = self.arm.data();
                        let mut out = vec![0.0; b * 6 * dof];
                        self.arm
                            .jacobian_batch(&qs, fd_step, &mut d, &mut out)
                            .map(|_| out)
                    })
                    .py()?;
                new_array(py, &[b, 6, dof], |o| o.copy_from_slice(&out))
            }
        }
    }

    /// Damped least-squares inverse of the analytic Jacobian at q, shape (4n, 6), in one call.
    /// Damping `λ² = damping² (1 − (σ_min/singular_threshold)²)` below the threshold, else 0.
    #[pyo3(signature = (q, *, damping=0.02, singular_threshold=0.05))]
    fn jacobian_pinv<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
        damping: f64,
        singular_threshold: f64,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let dls = DampedLeastSquares {
            damping,
            singular_threshold,
        };
        dls.validate().py()?;
        let qa = array(q, "q")?;
        let dof = self.arm.dof();
        if qa.shape() != [dof] {
            return Err(shape_error("q", &format!("({dof},)"), qa.shape()));
        }
        let mut pinv = MatrixXx6::<f64>::zeros(dof);
        with_slice(&qa, |qs| {
            self.with_data(|d| -> PyResult<()> {
                self.arm.jacobian(qs, d).py()?;
                dls.pinv_into(&d.jacobian, &[true; 6], &mut pinv).py()?;
                Ok(())
            })
        })??;
        new_array(py, &[dof, 6], |o| {
            for r in 0..dof {
                for c in 0..6 {
                    o[r * 6 + c] = pinv[(r, c)];
                }
            }
        })
    }

    fn __repr__(&self) -> String {
        format!(
            "Arm(segments={}, parametrization={:?}, twist={})",
            self.arm.n_segments(),
            self.arm.parametrization().name(),
            if self.arm.has_twist() {
                "True"
            } else {
                "False"
            }
        )
    }
}

/// Transform of one segment `qi = (d1, θ1, θ2, d2)` or, with the twist, `(d1, θ1, θ2, d2, γ)`
/// → (4, 4).
#[pyfunction]
#[pyo3(signature = (qi, parametrization="paper"))]
pub fn segment_transform<'py>(
    py: Python<'py>,
    qi: &Bound<'py, PyAny>,
    parametrization: &str,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let p = crate::convert::parametrization(parametrization)?;
    let a = array(qi, "qi")?;
    if a.shape() != [4] && a.shape() != [5] {
        return Err(shape_error("qi", "(4,) or (5,)", a.shape()));
    }
    let q = with_slice(&a, |s| {
        let mut q = [0.0; 5];
        q[..s.len()].copy_from_slice(s);
        q
    })?;
    puj_core::error::check_finite("qi", &q).py()?;
    let t = puj_core::segment_transform_twist(q, p);
    new_array(py, &[4, 4], |o| write_pose(&t, o))
}
