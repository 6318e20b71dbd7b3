//! The task-space controller of paper eq. (5) (`docs/math.md`, "Controller"). Its
//! `[controller]` section is [`crate::config::controller`] (re-exported here); its state and
//! buffers are in `state.rs`, and the kinematic model behind it (PUJ or the PCC baseline) in
//! `model.rs`, where everything that differs between the two lives.
//!
//! One tick, with measured frames `{S0..Sn}`, a target and the measured period `dt` (s):
//!
//! 1. `q̂` from the frames ([`Arm::estimate_with`](crate::kinematics::Arm::estimate_with), or the PCC fit for the baseline);
//! 2. the task error in the base frame `{S0}`: `e = [p_ref − p_tip; log(R_ref R_tipᵀ)]`
//!    (m, rad), its derivative `ė = (e − e_prev)/dt` and integral `∫e dt` (with anti-windup);
//! 3. `Δq = J†(kp e + kd ė + ki ∫e + ẋ_ref)·dt` with a weighted, damped least-squares `J†`
//!    (the orientation rows of `J` and of the command are scaled by
//!    [`ControllerConfig::orientation_weight`], in m/rad); the bracket is a task-space
//!    *velocity*, so the gains are per second and the law does not depend on the control rate;
//!    a segment the step would carry across a face of its admissible pressure polytope is put
//!    onto the face and the task re-solved on the rest (`limits.rs`), and, when
//!    `controller.bending_relaxation` > 0, the bends the task leaves free relax toward straight
//!    in the exact null space of the task rows;
//! 4. `Δτ = K Δq` per segment, `(τ_y, τ_x, F_z) += (k_θ1 Δθ1, k_θ2 Δθ2, k_d (Δd1 + Δd2))`;
//! 5. pressures by the eq. (6)–(7) mapping ([`Actuation`], limits `[0, max_pressure_pa]`), then
//!    the slew-rate limit `|Δp| ≤ max_pressure_rate_pa_s · dt`;
//! 6. anti-windup: the stored `τ` is recomputed from the pressures actually commanded
//!    (back-calculation), and the integral is clamped to `±integral_limit` and not grown while the
//!    previous command was saturated or rate-limited (conditional integration).
//!
//! Because `τ` accumulates, the proportional term already acts like an integrator on the
//! actuation: on a static plant `τ = K q` it removes steady-state error (also under a constant
//! unknown load) with `ki = 0`. `ki` adds a second integrator and slows the response; it is
//! there for the paper's PID form and ramp disturbances.
//!
//! The step is pure: [`TaskSpaceController::step`] reads the previous [`ControllerState`] and
//! writes the next one into a preallocated state; [`TaskSpaceController::update`] does the same
//! in place and leaves the state untouched on error (so the last command is held). Nothing on
//! the tick path allocates (checked by `crates/puj-core/tests/no_allocation.rs`). A non-finite value anywhere
//! (frames, target, dt, estimate, Jacobian, Δq, τ, pressures) returns an error instead of
//! becoming a command.

use nalgebra::{Matrix6, Matrix6xX, Vector3, Vector6};

mod limits;
mod model;
mod state;

use crate::actuation::Actuation;
use crate::config::Config;
use crate::dls::DampedLeastSquares;
use crate::error::{Error, Result, check_finite, check_len};
use crate::estimation::Estimator;
use crate::kinematics::ArmData;
use crate::so3::{self, Pose};
use limits::{Face, MAX_COLUMNS};
use model::{ControlKinematics, Model};

pub use state::{ControllerState, Scratch, StepInfo};

pub use crate::config::controller::{
    ControlModel, ControllerConfig, PAPER_AXIAL_STIFFNESS, PAPER_BENDING_STIFFNESS, Stiffness, Task,
};

/// Longest accepted control period (s); a longer gap is an error, not a giant step.
pub const MAX_DT_S: f64 = 1.0;

/// What to reach: a tip position (m) or a tip pose, in the same world frame as the measured
/// frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Target {
    Position(Vector3<f64>),
    Pose(Pose),
}

/// The immutable controller model: kinematics, estimator, gains, stiffness and actuation.
#[derive(Debug, Clone, PartialEq)]
pub struct TaskSpaceController {
    model: Model,
    n: usize,
    /// Length of the model's configuration vector (4n or 3n).
    dof: usize,
    estimator: Estimator,
    actuation: Actuation,
    stiffness: Vec<[f64; 3]>,
    dls: DampedLeastSquares,
    config: ControllerConfig,
    /// Row scale of the orientation rows in the least squares (m/rad).
    orientation_scale: f64,
}

impl TaskSpaceController {
    /// Builds the controller of `config` (`[arm]`, `[estimation]`, `[actuation]`, `[controller]`).
    pub fn from_config(config: &Config) -> Result<Self> {
        // The model's constructor checks the whole configuration, each section once
        // (`Config::validate`, `[controller]` included); nothing below checks it again.
        let model = Model::from_config(config)?;
        let c = &config.controller;
        // `controller.damping` and `controller.singular_threshold` are finite and ≥ 0.
        let dls = DampedLeastSquares {
            damping: c.damping,
            singular_threshold: c.singular_threshold,
        };
        Ok(Self {
            dof: model.dof(),
            model,
            n: config.arm.segments,
            estimator: Estimator::from(&config.estimation),
            actuation: Actuation::from_config(&config.actuation)?,
            stiffness: c.stiffness_per_segment(config.arm.segments),
            dls,
            orientation_scale: c.orientation_weight,
            config: c.clone(),
        })
    }

    /// Number of segments n.
    pub fn n_segments(&self) -> usize {
        self.n
    }

    /// The `[controller]` settings in use.
    pub fn config(&self) -> &ControllerConfig {
        &self.config
    }

    /// The torque ⇄ pressure mapping in use.
    pub fn actuation(&self) -> &Actuation {
        &self.actuation
    }

    /// The estimator settings used for frame → q.
    pub fn estimator(&self) -> &Estimator {
        &self.estimator
    }

    /// Configuration-space size of the model: 4n (PUJ) or 3n (PCC).
    pub fn model_dof(&self) -> usize {
        self.dof
    }

    /// A state at rest.
    pub fn state(&self) -> ControllerState {
        ControllerState::zeros(self.n)
    }

    /// Buffers for [`TaskSpaceController::step`] / [`TaskSpaceController::update`].
    pub fn scratch(&self) -> Scratch {
        let dof = self.model_dof();
        Scratch {
            data: ArmData {
                frames: vec![Pose::identity(); self.n + 1],
                jacobian: Matrix6xX::zeros(dof),
            },
            weighted: Matrix6xX::zeros(dof),
            q: vec![0.0; dof],
            dq: vec![0.0; dof],
            candidate: self.state(),
            limits: (0..self.n).map(|i| self.model.segment_limits(i)).collect(),
            unit: vec![0.0; dof],
            relax: vec![0.0; dof],
            projected: vec![0.0; dof],
            twisted: vec![0.0; self.model.twisted_dof()],
        }
    }

    /// This controller on the twist-aware PUJ model (`twist = true`): frames → `(d1, θ1, θ2,
    /// d2, γ)` per segment, and the solve uses the actuated columns of the Jacobian at that
    /// measured, twisted configuration. No effect on the PCC baseline.
    pub fn with_twist(mut self, twist: bool) -> Self {
        if let Model::Puj(arm) = self.model {
            self.model = Model::Puj(arm.with_twist(twist));
        }
        self.dof = self.model.dof();
        self
    }

    fn check_state(&self, argument: &'static str, s: &ControllerState) -> Result<()> {
        check_len(argument, s.torques.len(), self.n)?;
        check_len(argument, s.pressures.len(), self.n)
    }

    fn check_scratch(&self, s: &Scratch) -> Result<()> {
        let dof = self.model_dof();
        check_len("scratch.q", s.q.len(), dof)?;
        check_len("scratch.dq", s.dq.len(), dof)?;
        check_len("scratch.jacobian columns", s.data.jacobian.ncols(), dof)?;
        check_len("scratch.weighted columns", s.weighted.ncols(), dof)?;
        check_len("scratch.limits", s.limits.len(), self.n)?;
        check_len("scratch.unit", s.unit.len(), dof)?;
        check_len("scratch.relax", s.relax.len(), dof)?;
        check_len("scratch.projected", s.projected.len(), dof)?;
        check_len("scratch.frames", s.data.frames.len(), self.n + 1)
    }

    /// `τ + K Δq` of segment i, with the model's `(Δθ1, Δθ2, Δ(d1 + d2))`.
    #[inline]
    fn wanted_torque<M: ControlKinematics>(
        &self,
        model: &M,
        i: usize,
        state: &ControllerState,
        q: &[f64],
        dq: &[f64],
    ) -> [f64; 3] {
        let [k1, k2, kd] = self.stiffness[i];
        let [dt1, dt2, dl] = model.actuation_rates(i, q, dq);
        let t = state.torques[i];
        [t[0] + k1 * dt1, t[1] + k2 * dt2, t[2] + kd * dl]
    }

    /// The model's `(Δθ1, Δθ2, Δ(d1 + d2))` per unit step of each of segment i's columns (the
    /// rates are linear in `Δq`); `unit` is a zero vector of `q`'s length, left zero.
    #[inline]
    fn rate_columns<M: ControlKinematics>(
        model: &M,
        i: usize,
        q: &[f64],
        unit: &mut [f64],
    ) -> [Vector3<f64>; MAX_COLUMNS] {
        let (start, len) = model.segment_columns(i);
        let mut r = [Vector3::zeros(); MAX_COLUMNS];
        for (c, rc) in r.iter_mut().enumerate().take(len) {
            unit[start + c] = 1.0;
            *rc = Vector3::from(model.actuation_rates(i, q, unit));
            unit[start + c] = 0.0;
        }
        r
    }

    /// `∂(normal · Δc)/∂Δq_j` of segment i over its columns: how each column moves the
    /// segment's components across `face` (Pa per unit of `q`).
    #[inline]
    fn face_gradient<M: ControlKinematics>(
        &self,
        model: &M,
        i: usize,
        face: Face,
        q: &[f64],
        unit: &mut [f64],
    ) -> [f64; MAX_COLUMNS] {
        let (_, len) = model.segment_columns(i);
        let [k1, k2, kd] = self.stiffness[i];
        let n = face.normal();
        let mut g = [0.0; MAX_COLUMNS];
        for (gc, r) in g
            .iter_mut()
            .zip(Self::rate_columns(model, i, q, unit))
            .take(len)
        {
            let dc = self
                .actuation
                .components_from_torque([k1 * r[0], k2 * r[1], kd * r[2]]);
            *gc = n[0] * dc[0] + n[1] * dc[1] + n[2] * dc[2];
        }
        g
    }

    /// The minimum-norm step of segment i's columns that scales its bending torques
    /// `(τ_y, τ_x)` by `1 − a` and leaves its axial force (`K·rates(Δq) = −a (τ_y, τ_x, 0)`),
    /// over its columns; zero where the rates cannot realise it (the PCC model's straight
    /// segment, whose bending plane is undefined).
    fn relax_step<M: ControlKinematics>(
        &self,
        model: &M,
        i: usize,
        a: f64,
        state: &ControllerState,
        q: &[f64],
        unit: &mut [f64],
    ) -> [f64; MAX_COLUMNS] {
        let (_, len) = model.segment_columns(i);
        let [k1, k2, _] = self.stiffness[i];
        let t = state.torques[i];
        let want = Vector3::new(-a * t[0] / k1, -a * t[1] / k2, 0.0);
        let r = Self::rate_columns(model, i, q, unit); // R (3 × len), column by column
        let mut rrt = nalgebra::Matrix3::zeros();
        for rc in &r[..len] {
            rrt += rc * rc.transpose();
        }
        let mut out = [0.0; MAX_COLUMNS];
        if let Some(inv) = rrt
            .try_inverse()
            .filter(|_| rrt.determinant().abs() > 1e-12)
        {
            let y = inv * want;
            for (o, rc) in out.iter_mut().zip(&r[..len]) {
                *o = rc.dot(&y);
            }
        }
        out
    }

    /// One tick in place: on success `state` holds the new state and `state.pressures` the
    /// command (n × `[p1..p4]`, Pa); on error `state` is unchanged (hold its pressures).
    /// No allocation.
    pub fn update(
        &self,
        state: &mut ControllerState,
        scratch: &mut Scratch,
        frames: &[Pose],
        target: &Target,
        target_velocity: Option<&Vector6<f64>>,
        dt: f64,
    ) -> Result<StepInfo> {
        let mut candidate = std::mem::replace(&mut scratch.candidate, ControllerState::zeros(0));
        let r = self.step(
            state,
            &mut candidate,
            scratch,
            frames,
            target,
            target_velocity,
            dt,
        );
        if r.is_ok() {
            std::mem::swap(state, &mut candidate);
        }
        scratch.candidate = candidate;
        r
    }

    /// The pure step: reads `state`, the measured `frames` `{S0..Sn}` (any common world frame,
    /// n + 1 poses), the `target` (same world frame), an optional target velocity
    /// `[v; ω]` (m/s, rad/s, world frame; the angular part is used only for pose tasks) and
    /// the measured period `dt` (s, in `(0, MAX_DT_S]`), and writes the next state into `next`
    /// (whose `pressures` are the command). `next` must have been made by
    /// [`TaskSpaceController::state`]; on error its contents are unspecified and `state` is
    /// untouched. No allocation.
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &self,
        state: &ControllerState,
        next: &mut ControllerState,
        scratch: &mut Scratch,
        frames: &[Pose],
        target: &Target,
        target_velocity: Option<&Vector6<f64>>,
        dt: f64,
    ) -> Result<StepInfo> {
        match &self.model {
            Model::Puj(m) => {
                self.step_with(m, state, next, scratch, frames, target, target_velocity, dt)
            }
            Model::Pcc(m) => {
                self.step_with(m, state, next, scratch, frames, target, target_velocity, dt)
            }
        }
    }

    /// [`TaskSpaceController::step`] on one model (monomorphized per model).
    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn step_with<M: ControlKinematics>(
        &self,
        model: &M,
        state: &ControllerState,
        next: &mut ControllerState,
        scratch: &mut Scratch,
        frames: &[Pose],
        target: &Target,
        target_velocity: Option<&Vector6<f64>>,
        dt: f64,
    ) -> Result<StepInfo> {
        // ---- inputs -------------------------------------------------------------------
        if !(dt.is_finite() && dt > 0.0 && dt <= MAX_DT_S) {
            return Err(Error::OutOfRange {
                argument: "dt",
                index: String::new(),
                value: dt,
                min: f64::MIN_POSITIVE,
                max: MAX_DT_S,
            });
        }
        self.check_state("state", state)?;
        self.check_state("next state", next)?;
        self.check_scratch(scratch)?;
        check_len("frames", frames.len(), self.n + 1)?;
        let tol = self.estimator.orthonormality_tolerance;
        match target {
            Target::Position(p) => check_finite("target", p.as_slice())?,
            Target::Pose(t) => so3::check_rotation(t, tol, "target", 0)?,
        }
        if let Some(v) = target_velocity {
            check_finite("target_velocity", v.as_slice())?;
        }
        if !state.is_finite() {
            return Err(Error::NonFinite {
                argument: "state",
                index: String::new(),
                value: f64::NAN,
            });
        }

        // ---- frame → q, Jacobian --------------------------------------------------------
        model.estimate_and_jacobian(
            frames,
            &self.estimator,
            &mut scratch.q,
            &mut scratch.data,
            &mut scratch.twisted,
        )?;

        // ---- task error in the base frame ----------------------------------------------
        let base = &frames[0];
        let tip = &frames[self.n];
        let r0t = base.rotation.matrix().transpose();
        let (p_ref, r_ref) = match target {
            Target::Position(p) => (*p, None),
            Target::Pose(t) => (t.translation.vector, Some(t.rotation.matrix())),
        };
        let orientation = self.config.task == Task::Pose && r_ref.is_some();
        let active = [true, true, true, orientation, orientation, orientation];
        let ep = r0t * (p_ref - tip.translation.vector);
        let mut e = Vector6::zeros();
        e.fixed_rows_mut::<3>(0).copy_from(&ep);
        let mut orientation_error = 0.0;
        if let (true, Some(rr)) = (orientation, r_ref) {
            let er = so3::log(&(rr * tip.rotation.matrix().transpose()));
            orientation_error = er.norm();
            e.fixed_rows_mut::<3>(3).copy_from(&(r0t * er));
        }
        check_finite("task error", e.as_slice())?;

        // ---- PID in task space ---------------------------------------------------------
        let c = &self.config;
        let mut de = Vector6::zeros();
        let mut integral = state.integral;
        for r in 0..6 {
            if !active[r] {
                integral[r] = 0.0;
                continue;
            }
            if state.previous_active[r] {
                de[r] = (e[r] - state.previous_error[r]) / dt;
            }
            // Conditional integration: do not grow the integral while the actuation saturates.
            let grows = e[r] * integral[r] > 0.0;
            if !(state.saturated && grows) {
                integral[r] += e[r] * dt;
            }
            integral[r] = integral[r].clamp(-c.integral_limit, c.integral_limit);
        }
        let mut u = e * c.kp + de * c.kd + integral * c.ki;
        if let Some(v) = target_velocity {
            let lin = r0t * v.fixed_rows::<3>(0);
            let ang = r0t * v.fixed_rows::<3>(3);
            for k in 0..3 {
                u[k] += lin[k];
                if orientation {
                    u[3 + k] += ang[k];
                }
            }
        }
        for r in 0..6 {
            if !active[r] {
                u[r] = 0.0;
            }
        }
        check_finite("task command", u.as_slice())?;

        // ---- Δq = J†(u dt), weighted damped least squares ------------------------------
        let w = self.orientation_scale;
        let mut uw = u * dt;
        // Inactive rows are ignored by the solve, so only active orientation rows are scaled.
        weigh(
            &scratch.data.jacobian,
            orientation,
            w,
            &mut scratch.weighted,
        );
        if orientation {
            for r in 3..6 {
                uw[r] *= w;
            }
        }
        // Bending relaxation: r scales every segment's bending torques by
        // exp(−bending_relaxation dt); its part in the exact null space of the task rows is
        // added to the step, so the task sees none of it whatever the damping.
        let relaxing = c.bending_relaxation > 0.0;
        if relaxing {
            let a = -(-c.bending_relaxation * dt).exp_m1();
            for i in 0..self.n {
                let r = self.relax_step(model, i, a, state, &scratch.q, &mut scratch.unit);
                let (start, len) = model.segment_columns(i);
                scratch.relax[start..start + len].copy_from_slice(&r[..len]);
            }
            check_finite("bending relaxation", &scratch.relax)?;
        }
        for l in &mut scratch.limits {
            l.clear();
        }
        let mut lambda = self
            .dls
            .solve(&scratch.weighted, &active, &uw, &mut scratch.dq)?;
        if relaxing {
            add_relaxation(scratch, &active);
        }
        check_finite("Δq", &scratch.dq)?;

        // ---- pressure limits inside the solve (limits.rs) -------------------------------
        // A segment the step would carry across a face of its admissible polytope is sent
        // exactly onto the face, and the solve is repeated over the directions tangent to it,
        // so the other joints take over; each pass adds at least one face, at most two per
        // segment.
        let bounds = self.actuation.limits();
        for _pass in 0..2 * self.n {
            let mut added = false;
            for i in 0..self.n {
                let wanted = self.wanted_torque(model, i, state, &scratch.q, &scratch.dq);
                let want = self.actuation.components_from_torque(wanted);
                if !want.iter().all(|v| v.is_finite()) {
                    continue; // reported below as a non-finite τ
                }
                for face in limits::crossed(want, bounds).into_iter().flatten() {
                    if scratch.limits[i].has(face) {
                        continue;
                    }
                    let now = self.actuation.components_from_torque(state.torques[i]);
                    let g = self.face_gradient(model, i, face, &scratch.q, &mut scratch.unit);
                    let len = scratch.limits[i].len;
                    added |= scratch.limits[i].add(face, &g[..len], -face.excess(now, bounds));
                }
            }
            if !added {
                break;
            }
            weigh(
                &scratch.data.jacobian,
                orientation,
                w,
                &mut scratch.weighted,
            );
            let mut rhs = uw;
            for l in scratch.limits.iter().filter(|l| l.is_active()) {
                l.apply(&mut scratch.weighted, &mut rhs);
            }
            lambda = self
                .dls
                .solve(&scratch.weighted, &active, &rhs, &mut scratch.dq)?;
            if relaxing {
                add_relaxation(scratch, &active);
            }
            for l in scratch.limits.iter().filter(|l| l.is_active()) {
                l.expand(&mut scratch.dq);
            }
            check_finite("Δq", &scratch.dq)?;
        }

        // ---- Δτ = K Δq, mapping, limits ------------------------------------------------
        let rate = c.max_pressure_rate_pa_s * dt;
        let (p_lo, p_hi) = self.actuation.limits();
        let mut pressure_limited = false;
        let mut rate_limited = false;
        // Every field of `next` is written below, so nothing is copied from `state`.
        for i in 0..self.n {
            let wanted = self.wanted_torque(model, i, state, &scratch.q, &scratch.dq);
            if !wanted.iter().all(|v| v.is_finite()) {
                return Err(Error::NonFinite {
                    argument: "τ",
                    index: format!("[{i}]"),
                    value: wanted
                        .iter()
                        .copied()
                        .find(|v| !v.is_finite())
                        .unwrap_or(0.0),
                });
            }
            let (mut p, limited) = self.actuation.pressures(wanted);
            pressure_limited |= limited || scratch.limits[i].is_active();
            // Slew limit: scale the whole change of this segment, which keeps p1 + p4 = p2 + p3
            // and the bounds (a convex combination of two admissible commands).
            let last = state.pressures[i];
            let mut biggest = 0.0_f64;
            for k in 0..4 {
                biggest = biggest.max((p[k] - last[k]).abs());
            }
            if biggest > rate {
                let a = rate / biggest;
                for k in 0..4 {
                    p[k] = last[k] + a * (p[k] - last[k]);
                }
                rate_limited = true;
            }
            for v in &mut p {
                *v = v.clamp(p_lo, p_hi);
            }
            next.pressures[i] = p;
            // Back-calculation: τ is what the commanded pressures produce.
            next.torques[i] = self.actuation.torque(p);
        }
        next.integral = integral;
        next.previous_error = e;
        next.previous_active = active;
        next.saturated = pressure_limited || rate_limited;
        next.ticks = state.ticks.wrapping_add(1);
        if !next.is_finite() {
            return Err(Error::NonFinite {
                argument: "controller state",
                index: String::new(),
                value: f64::NAN,
            });
        }
        Ok(StepInfo {
            position_error_m: ep.norm(),
            orientation_error_rad: orientation_error,
            damping: lambda,
            pressure_limited,
            rate_limited,
        })
    }
}

/// `out` = the Jacobian `j` with its orientation rows scaled by `w` (when `orientation`).
fn weigh(j: &Matrix6xX<f64>, orientation: bool, w: f64, out: &mut Matrix6xX<f64>) {
    out.copy_from(j);
    if orientation {
        for r in 3..6 {
            out.row_mut(r).scale_mut(w);
        }
    }
}

/// `Δq += (I − J⁺J) r` with the solve's (weighted, reduced) Jacobian. Segments on a face do
/// not relax (relaxing along a face fights the clamp at its kinks): their part of `r` is
/// zero, and the others' relaxation is projected onto the null space of the reduced task, so a
/// segment on a face may slide along it to make room.
fn add_relaxation(scratch: &mut Scratch, active: &[bool; 6]) {
    scratch.projected.copy_from_slice(&scratch.relax);
    for l in scratch.limits.iter().filter(|l| l.is_active()) {
        scratch.projected[l.start..l.start + l.len].fill(0.0);
    }
    relax_in_null_space(&scratch.weighted, active, &mut scratch.projected);
    for (d, r) in scratch.dq.iter_mut().zip(&scratch.projected) {
        *d += r;
    }
}

/// `r ← (I − Jᵀ(J Jᵀ)⁻¹J) r` over the active rows of `j`: the part of `r` that moves no
/// active task row. Where `J Jᵀ` is not positive definite (a rank-deficient task), `r` is set to
/// zero: no relaxation that tick. No allocation.
fn relax_in_null_space(j: &Matrix6xX<f64>, active: &[bool; 6], r: &mut [f64]) {
    let mut g = Matrix6::identity();
    let mut jr = Vector6::zeros();
    for a in (0..6).filter(|&a| active[a]) {
        jr[a] = j.row(a).iter().zip(r.iter()).map(|(x, y)| x * y).sum();
        for b in (0..6).filter(|&b| active[b]) {
            g[(a, b)] = j.row(a).dot(&j.row(b));
        }
    }
    match g.cholesky() {
        Some(ch) => {
            let y = ch.solve(&jr);
            for (c, rc) in r.iter_mut().enumerate() {
                *rc -= (0..6)
                    .filter(|&a| active[a])
                    .map(|a| j[(a, c)] * y[a])
                    .sum::<f64>();
            }
        }
        None => r.fill(0.0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Parametrization;
    use crate::kinematics::Arm;
    use crate::testing::runner;
    use proptest::prelude::*;

    /// A static linear plant `q = q_rest + K⁻¹ τ` (d1 = d2 share the elongation), observed
    /// through its PUJ forward kinematics.
    struct LinearPlant {
        arm: Arm,
        stiffness: Vec<[f64; 3]>,
        frames: Vec<Pose>,
    }

    impl LinearPlant {
        fn new(config: &Config) -> Self {
            let arm = Arm::from_config(config).unwrap();
            let n = arm.n_segments();
            Self {
                stiffness: config.controller.stiffness_per_segment(n),
                frames: vec![Pose::identity(); n + 1],
                arm,
            }
        }

        fn q(&self, torques: &[[f64; 3]]) -> Vec<f64> {
            let mut q = Vec::new();
            for (i, (t, k)) in torques.iter().zip(&self.stiffness).enumerate() {
                let l = self.arm.segment_lengths()[i];
                let d = 0.5 * (l + t[2] / k[2]);
                q.extend_from_slice(&[d, t[0] / k[0], t[1] / k[1], d]);
            }
            q
        }

        fn observe(&mut self, torques: &[[f64; 3]]) -> &[Pose] {
            let q = self.q(torques);
            self.arm.forward_into(&q, &mut self.frames).unwrap();
            &self.frames
        }
    }

    fn config(task: Task, model: ControlModel, p: Parametrization) -> Config {
        let mut c = Config::with_segments(4, p).unwrap();
        // The convergence checks below assume kp = 2/s (e⁻² per second).
        c.controller.kp = 2.0;
        c.controller.task = task;
        c.controller.model = model;
        c
    }

    /// A reachable target: the tip of the plant under admissible pressures.
    fn reachable(plant: &mut LinearPlant, ctl: &TaskSpaceController) -> Pose {
        let pressures = [
            [1.1e5, 0.3e5, 0.9e5, 0.1e5],
            [0.3e5, 0.9e5, 0.2e5, 0.8e5],
            [0.5e5, 0.5e5, 0.2e5, 0.2e5],
            [0.15e5, 0.65e5, 0.35e5, 0.85e5],
        ];
        let torques: Vec<[f64; 3]> = pressures
            .iter()
            .map(|p| {
                // Project onto the constraint plane and the limits first.
                let (q, _) = ctl.actuation().pressures(ctl.actuation().torque(*p));
                ctl.actuation().torque(q)
            })
            .collect();
        plant.observe(&torques)[4]
    }

    fn run_to(
        ctl: &TaskSpaceController,
        plant: &mut LinearPlant,
        target: &Target,
        ticks: usize,
    ) -> (ControllerState, StepInfo) {
        let mut state = ctl.state();
        let mut scratch = ctl.scratch();
        let mut info = StepInfo::default();
        for _ in 0..ticks {
            let frames = plant.observe(&state.torques).to_vec();
            info = ctl
                .update(&mut state, &mut scratch, &frames, target, None, 0.05)
                .unwrap();
        }
        let frames = plant.observe(&state.torques).to_vec();
        // One more tick to measure the final error.
        let mut s = state.clone();
        info = ctl
            .update(&mut s, &mut scratch, &frames, target, None, 0.05)
            .unwrap_or(info);
        (state, info)
    }

    #[test]
    fn converges_on_a_linear_plant_position() {
        for p in [Parametrization::Paper, Parametrization::TorsionFree] {
            let c = config(Task::Position, ControlModel::Puj, p);
            let ctl = TaskSpaceController::from_config(&c).unwrap();
            let mut plant = LinearPlant::new(&c);
            let goal = reachable(&mut plant, &ctl);
            let target = Target::Position(goal.translation.vector);
            let (state, info) = run_to(&ctl, &mut plant, &target, 200);
            assert!(info.position_error_m < 1e-4, "{p:?}: {info:?} {state:?}");
            assert!(!state.saturated, "{state:?}");
        }
    }

    /// Every model and task converges like `exp(−kp t)` to a reachable target on the linear
    /// plant (kp = 2/s at 20 Hz: a factor e⁻² per second).
    #[test]
    fn converges_on_a_linear_plant() {
        for (task, model, p) in [
            (Task::Position, ControlModel::Puj, Parametrization::Paper),
            (
                Task::Position,
                ControlModel::Puj,
                Parametrization::TorsionFree,
            ),
            (Task::Pose, ControlModel::Puj, Parametrization::Paper),
            (Task::Pose, ControlModel::Puj, Parametrization::TorsionFree),
            (
                Task::Position,
                ControlModel::Pcc,
                Parametrization::TorsionFree,
            ),
            (Task::Pose, ControlModel::Pcc, Parametrization::TorsionFree),
            (Task::Position, ControlModel::Pcc, Parametrization::Paper),
        ] {
            let c = config(task, model, p);
            let ctl = TaskSpaceController::from_config(&c).unwrap();
            let mut plant = LinearPlant::new(&c);
            let goal = reachable(&mut plant, &ctl);
            let target = Target::Pose(goal);
            let mut state = ctl.state();
            let mut scratch = ctl.scratch();
            let mut errors = Vec::new();
            for _ in 0..=200 {
                let frames = plant.observe(&state.torques).to_vec();
                let info = ctl
                    .update(&mut state, &mut scratch, &frames, &target, None, 0.05)
                    .unwrap();
                errors.push(info);
            }
            let first = errors[0].position_error_m;
            assert!(first > 0.1, "{first}");
            let at = |k: usize| errors[k].position_error_m;
            // After 3 s at least e⁻⁴ (of the e⁻⁶ ideal), after 10 s below a micrometre.
            assert!(
                at(60) < first * (-4.0f64).exp(),
                "{task:?} {model:?} {p:?}: {}",
                at(60)
            );
            assert!(
                at(200) < 1e-6,
                "{task:?} {model:?} {p:?}: {:?}",
                errors[200]
            );
            if task == Task::Pose {
                assert!(
                    errors[200].orientation_error_rad < 1e-6,
                    "{:?}",
                    errors[200]
                );
            }
        }
    }

    #[test]
    fn position_target_with_pose_task_controls_position_only() {
        let c = config(Task::Pose, ControlModel::Puj, Parametrization::Paper);
        let ctl = TaskSpaceController::from_config(&c).unwrap();
        let mut plant = LinearPlant::new(&c);
        let goal = reachable(&mut plant, &ctl);
        let (state, info) = run_to(
            &ctl,
            &mut plant,
            &Target::Position(goal.translation.vector),
            200,
        );
        assert!(info.position_error_m < 1e-6, "{info:?}");
        assert_eq!(
            state.previous_active,
            [true, true, true, false, false, false]
        );
    }

    #[test]
    fn unreachable_target_saturates_without_windup() {
        let mut c = config(Task::Position, ControlModel::Puj, Parametrization::Paper);
        c.controller.ki = 1.0;
        let ctl = TaskSpaceController::from_config(&c).unwrap();
        let mut plant = LinearPlant::new(&c);
        // 2 m sideways from a 0.6 m arm.
        let target = Target::Position(Vector3::new(2.0, 0.0, 0.3));
        let mut state = ctl.state();
        let mut scratch = ctl.scratch();
        let max = ctl.actuation().max_torques();
        for _ in 0..400 {
            let frames = plant.observe(&state.torques).to_vec();
            ctl.update(&mut state, &mut scratch, &frames, &target, None, 0.05)
                .unwrap();
            for r in 0..6 {
                assert!(state.integral[r].abs() <= c.controller.integral_limit + 1e-15);
            }
            for t in &state.torques {
                assert!(t[0].abs() <= max[0] + 1e-9 && t[1].abs() <= max[1] + 1e-9);
                assert!(t[2] <= max[2] + 1e-9);
            }
        }
        assert!(state.saturated);
        // Back to a reachable target: recovers quickly (no stored windup in τ).
        let goal = reachable(&mut plant, &ctl);
        let target = Target::Position(goal.translation.vector);
        let mut last = f64::INFINITY;
        for _ in 0..300 {
            let frames = plant.observe(&state.torques).to_vec();
            last = ctl
                .update(&mut state, &mut scratch, &frames, &target, None, 0.05)
                .unwrap()
                .position_error_m;
        }
        assert!(last < 1e-3, "{last}");
    }

    #[test]
    fn slew_limit_uses_measured_dt() {
        let c = config(Task::Position, ControlModel::Puj, Parametrization::Paper);
        let ctl = TaskSpaceController::from_config(&c).unwrap();
        let mut plant = LinearPlant::new(&c);
        let target = Target::Position(Vector3::new(0.3, -0.2, 0.4));
        let mut state = ctl.state();
        let mut scratch = ctl.scratch();
        let rate = c.controller.max_pressure_rate_pa_s;
        let mut any_limited = false;
        for (k, dt) in [0.05, 0.001, 0.2, 0.01, 0.05, 1.0, 0.003]
            .iter()
            .cycle()
            .take(60)
            .enumerate()
        {
            let frames = plant.observe(&state.torques).to_vec();
            let before = state.pressures.clone();
            let info = ctl
                .update(&mut state, &mut scratch, &frames, &target, None, *dt)
                .unwrap();
            for (a, b) in before.iter().zip(&state.pressures) {
                for j in 0..4 {
                    let d = (a[j] - b[j]).abs();
                    assert!(
                        d <= rate * dt * (1.0 + 1e-12) + 1e-9,
                        "tick {k}: {d} > {}",
                        rate * dt
                    );
                }
            }
            any_limited |= info.rate_limited;
        }
        assert!(any_limited);
    }

    #[test]
    fn bad_input_is_an_error_and_leaves_state_unchanged() {
        let c = config(Task::Pose, ControlModel::Puj, Parametrization::Paper);
        let ctl = TaskSpaceController::from_config(&c).unwrap();
        let mut plant = LinearPlant::new(&c);
        let goal = reachable(&mut plant, &ctl);
        let target = Target::Pose(goal);
        let mut state = ctl.state();
        let mut scratch = ctl.scratch();
        for _ in 0..5 {
            let frames = plant.observe(&state.torques).to_vec();
            ctl.update(&mut state, &mut scratch, &frames, &target, None, 0.05)
                .unwrap();
        }
        let good = plant.observe(&state.torques).to_vec();
        let saved = state.clone();
        type Case = (Vec<Pose>, Target, Option<Vector6<f64>>, f64);
        let mut cases: Vec<Case> = Vec::new();
        let mut nan = good.clone();
        nan[2].translation.vector.x = f64::NAN;
        cases.push((nan, target, None, 0.05));
        let mut inf = good.clone();
        inf[4].translation.vector.z = f64::INFINITY;
        cases.push((inf, target, None, 0.05));
        let mut skew = good.clone();
        skew[1] = so3::pose(skew[1].rotation.matrix() * 1.01, skew[1].translation.vector);
        cases.push((skew, target, None, 0.05));
        cases.push((good[..3].to_vec(), target, None, 0.05));
        for dt in [0.0, -0.05, f64::NAN, f64::INFINITY, 5.0] {
            cases.push((good.clone(), target, None, dt));
        }
        cases.push((
            good.clone(),
            Target::Position(Vector3::new(f64::NAN, 0.0, 0.0)),
            None,
            0.05,
        ));
        let mut bad_target = goal;
        bad_target.translation.vector.y = f64::INFINITY;
        cases.push((good.clone(), Target::Pose(bad_target), None, 0.05));
        let v = Vector6::new(0.0, 0.0, f64::NAN, 0.0, 0.0, 0.0);
        cases.push((good.clone(), target, Some(v), 0.05));
        for (k, (frames, target, v, dt)) in cases.iter().enumerate() {
            let r = ctl.update(&mut state, &mut scratch, frames, target, v.as_ref(), *dt);
            assert!(r.is_err(), "case {k} accepted");
            assert_eq!(state, saved, "case {k} changed the state");
        }
        // And the controller still works afterwards.
        ctl.update(&mut state, &mut scratch, &good, &target, None, 0.05)
            .unwrap();
    }

    /// A random rotation from a random rotation vector.
    fn rotation(w: [f64; 3]) -> nalgebra::Matrix3<f64> {
        so3::exp(&Vector3::new(w[0], w[1], w[2]))
    }

    #[test]
    fn hostile_measurements_never_become_bad_commands() {
        for model in [ControlModel::Puj, ControlModel::Pcc] {
            let mut c = config(Task::Pose, model, Parametrization::Paper);
            c.controller.ki = 0.5;
            c.controller.kd = 0.1;
            let ctl = TaskSpaceController::from_config(&c).unwrap();
            let (lo, hi) = ctl.actuation().limits();
            let rate = c.controller.max_pressure_rate_pa_s;
            let scale = prop_oneof![
                Just(0.1),
                Just(1.0),
                Just(1e3),
                Just(1e150),
                Just(1e300),
                Just(f64::MAX)
            ];
            let entry = prop_oneof![
                20 => -1.0..1.0f64,
                1 => Just(f64::NAN),
                1 => Just(f64::INFINITY),
                1 => Just(f64::NEG_INFINITY),
            ];
            let frame = (
                proptest::array::uniform3(-4.0..4.0f64),
                proptest::array::uniform3(entry.clone()),
                scale.clone(),
                0.0..1.0f64,
            );
            let strat = (
                proptest::collection::vec(frame, 5),
                proptest::array::uniform3(-1.0..1.0f64),
                proptest::array::uniform3(-4.0..4.0f64),
                prop_oneof![Just(1e-4), Just(0.05), Just(0.5), 1e-6..1.0f64],
                1..6usize,
            );
            let mut r = runner(3000, 11);
            r.run(&strat, |(fs, tp, tw, dt, ticks)| {
                let frames: Vec<Pose> = fs
                    .iter()
                    .map(|(w, p, s, skew)| {
                        let mut m = rotation(*w);
                        if *skew > 0.9 {
                            m[(0, 1)] += skew - 0.9;
                        }
                        so3::pose(m, Vector3::new(p[0], p[1], p[2]) * *s)
                    })
                    .collect();
                let target =
                    Target::Pose(so3::pose(rotation(tw), Vector3::new(tp[0], tp[1], tp[2])));
                let mut state = ctl.state();
                let mut scratch = ctl.scratch();
                for _ in 0..ticks {
                    let before = state.clone();
                    match ctl.update(&mut state, &mut scratch, &frames, &target, None, dt) {
                        Ok(_) => {
                            for (a, b) in before.pressures.iter().zip(&state.pressures) {
                                prop_assert!(Actuation::constraint_residual(*b).abs() < 1e-6);
                                for j in 0..4 {
                                    prop_assert!(b[j].is_finite());
                                    prop_assert!(b[j] >= lo && b[j] <= hi, "{b:?}");
                                    prop_assert!(
                                        (a[j] - b[j]).abs() <= rate * dt * (1.0 + 1e-12) + 1e-9
                                    );
                                }
                            }
                            prop_assert!(
                                state.integral.iter().all(|v| v.is_finite()
                                    && v.abs() <= c.controller.integral_limit + 1e-15)
                            );
                        }
                        Err(_) => prop_assert_eq!(&state, &before),
                    }
                }
                Ok(())
            })
            .unwrap();
        }
    }

    /// `from_config` checks every section of a configuration built in code (not parsed).
    #[test]
    fn from_config_checks_every_section() {
        for model in [ControlModel::Puj, ControlModel::Pcc] {
            let good = config(Task::Position, model, Parametrization::Paper);
            type Edit = (fn(&mut Config), &'static str);
            let edits: [Edit; 7] = [
                (|c| c.arm.segments = 0, "arm.segments"),
                (|c| c.estimation.epsilon_rad = 2.0, "estimation.epsilon_rad"),
                (|c| c.material.poisson_ratio = 0.7, "material.poisson_ratio"),
                (
                    |c| c.actuation.max_pressure_pa = 0.0,
                    "actuation.max_pressure_pa",
                ),
                (|c| c.sim.damping_ratio = -1.0, "sim.damping_ratio"),
                (|c| c.controller.kp = -1.0, "controller.kp"),
                (|c| c.controller.damping = f64::NAN, "controller.damping"),
            ];
            for (edit, key) in edits {
                let mut c = good.clone();
                edit(&mut c);
                let e = TaskSpaceController::from_config(&c).unwrap_err();
                assert!(e.to_string().contains(key), "{model:?} {key}: {e}");
            }
        }
    }

    /// `Σ τ_y²/k_θ1 + τ_x²/k_θ2` (J): the bending effort a command holds.
    fn bending_energy(ctl: &TaskSpaceController, state: &ControllerState) -> f64 {
        state
            .torques
            .iter()
            .zip(&ctl.stiffness)
            .map(|(t, k)| t[0] * t[0] / k[0] + t[1] * t[1] / k[1])
            .sum()
    }

    /// `I − J⁺J` of the active rows by SVD (nalgebra's general pseudo-inverse): the
    /// independent reference of `relax_in_null_space`.
    fn null_projector(j: &Matrix6xX<f64>, active: &[bool; 6]) -> nalgebra::DMatrix<f64> {
        let rows: Vec<usize> = (0..6).filter(|&r| active[r]).collect();
        let ja = nalgebra::DMatrix::from_fn(rows.len(), j.ncols(), |r, c| j[(rows[r], c)]);
        let pinv = ja.clone().pseudo_inverse(1e-12).unwrap();
        nalgebra::DMatrix::identity(j.ncols(), j.ncols()) - pinv * ja
    }

    /// The relaxation changes the step only in the null space of the task, by exactly
    /// `(I − J⁺J) r` (checked against an SVD pseudo-inverse), and moves the bends toward
    /// straight: on random admissible commands of both models and tasks, with no limit active.
    #[test]
    fn bending_relaxation_is_the_null_space_projection_of_r() {
        let cases = [
            (Task::Position, ControlModel::Puj),
            (Task::Pose, ControlModel::Puj),
            (Task::Position, ControlModel::Pcc),
        ];
        let pressures = prop::collection::vec(prop::array::uniform4(0.05e5..1.2e5f64), 4);
        let offset = prop::array::uniform3(-0.01..0.01f64);
        let mut r = runner(300, 23);
        let checked = std::cell::Cell::new(0);
        r.run(&(0..cases.len(), pressures, offset), |(k, p, off)| {
            let (task, model) = cases[k];
            let mut c = config(task, model, Parametrization::Paper);
            let off_ctl = TaskSpaceController::from_config(&c).unwrap();
            c.controller.bending_relaxation = 2.0;
            let ctl = TaskSpaceController::from_config(&c).unwrap();
            let mut plant = LinearPlant::new(&c);
            let mut state = ctl.state();
            for (i, pi) in p.iter().enumerate() {
                let (q, _) = ctl.actuation().pressures(ctl.actuation().torque(*pi));
                state.pressures[i] = q;
                state.torques[i] = ctl.actuation().torque(q);
            }
            let frames = plant.observe(&state.torques).to_vec();
            let mut goal = frames[4];
            goal.translation.vector += Vector3::from(off);
            let target = Target::Pose(goal);
            let (mut s0, mut s1) = (ctl.state(), ctl.state());
            let (mut x0, mut x1) = (off_ctl.scratch(), ctl.scratch());
            let i0 = off_ctl.step(&state, &mut s0, &mut x0, &frames, &target, None, 0.05);
            let i1 = ctl.step(&state, &mut s1, &mut x1, &frames, &target, None, 0.05);
            let (Ok(i0), Ok(i1)) = (i0, i1) else {
                return Ok(());
            };
            if i0.pressure_limited || i1.pressure_limited {
                return Ok(());
            }
            let active = [
                true,
                true,
                true,
                task == Task::Pose,
                task == Task::Pose,
                task == Task::Pose,
            ];
            let mut j = x1.data.jacobian.clone();
            if task == Task::Pose {
                for row in 3..6 {
                    j.row_mut(row).scale_mut(ctl.orientation_scale);
                }
            }
            let diff = nalgebra::DVector::from_iterator(
                x1.dq.len(),
                x1.dq.iter().zip(&x0.dq).map(|(a, b)| a - b),
            );
            let expected =
                null_projector(&j, &active) * nalgebra::DVector::from_column_slice(&x1.relax);
            let scale = nalgebra::DVector::from_column_slice(&x1.relax)
                .norm()
                .max(1e-12);
            prop_assert!(
                (&diff - &expected).norm() <= 1e-8 * scale,
                "{diff} vs {expected}"
            );
            // Along r: a projection never points against what it projects.
            prop_assert!(diff.dot(&nalgebra::DVector::from_column_slice(&x1.relax)) >= -1e-15);
            checked.set(checked.get() + 1);
            Ok(())
        })
        .unwrap();
        assert!(
            checked.get() > 100,
            "only {} cases without a limit",
            checked.get()
        );
    }

    /// From an S-shaped arm (alternate segments bent opposite ways, as tracking leaves it) to a
    /// fixed reachable target on the linear plant: the relaxed loop converges as well (to
    /// 0.1 mm; with segments on a pressure limit the clamp and the relaxation leave a residual
    /// of ≈ 20 µm here), to a straighter arm: lower bending effort.
    #[test]
    fn bending_relaxation_converges_to_a_straighter_arm() {
        let mut c = config(Task::Position, ControlModel::Puj, Parametrization::Paper);
        let off_ctl = TaskSpaceController::from_config(&c).unwrap();
        c.controller.bending_relaxation = 1.0;
        let ctl = TaskSpaceController::from_config(&c).unwrap();
        let mut plant = LinearPlant::new(&c);
        let goal = reachable(&mut plant, &ctl);
        let target = Target::Position(goal.translation.vector);
        let s_shape = [
            [0.9e5, 0.1e5, 0.6e5, 0.4e5],
            [0.1e5, 0.9e5, 0.4e5, 0.6e5],
            [0.9e5, 0.1e5, 0.6e5, 0.4e5],
            [0.1e5, 0.9e5, 0.4e5, 0.6e5],
        ];
        let run = |ctl: &TaskSpaceController, plant: &mut LinearPlant| {
            let mut state = ctl.state();
            for (i, p) in s_shape.iter().enumerate() {
                let (q, _) = ctl.actuation().pressures(ctl.actuation().torque(*p));
                state.pressures[i] = q;
                state.torques[i] = ctl.actuation().torque(q);
            }
            let mut scratch = ctl.scratch();
            let mut info = StepInfo::default();
            for _ in 0..600 {
                let frames = plant.observe(&state.torques).to_vec();
                info = ctl
                    .update(&mut state, &mut scratch, &frames, &target, None, 0.05)
                    .unwrap();
            }
            (state, info, scratch)
        };
        let (s0, i0, _) = run(&off_ctl, &mut plant);
        let (s1, i1, _) = run(&ctl, &mut plant);
        assert!(
            i0.position_error_m < 1e-4 && i1.position_error_m < 1e-4,
            "{i0:?} {i1:?}"
        );
        let (e0, e1) = (bending_energy(&off_ctl, &s0), bending_energy(&ctl, &s1));
        assert!(e1 < 0.7 * e0, "bending effort {e1} J relaxed vs {e0} J");
    }

    #[test]
    fn config_keys_are_named() {
        let base = "[arm]\nsegments = 2\n[controller]\n";
        let c = Config::from_toml(&format!(
            "{base}kp = 1.5\ntask = \"pose\"\nmodel = \"pcc\"\n"
        ))
        .unwrap();
        assert_eq!(c.controller.kp, 1.5);
        assert_eq!(c.controller.task, Task::Pose);
        assert_eq!(c.controller.model, ControlModel::Pcc);
        let c = Config::from_toml(&format!("{base}stiffness = [50, 60, 70000]\n")).unwrap();
        assert_eq!(c.controller.stiffness, Stiffness::All([50.0, 60.0, 7e4]));
        let c = Config::from_toml(&format!(
            "{base}stiffness = [[50, 60, 70000], [40.0, 40.0, 6e4]]\n"
        ))
        .unwrap();
        assert_eq!(c.controller.stiffness_per_segment(2)[1], [40.0, 40.0, 6e4]);
        for (text, key) in [
            ("kp = -1\n", "controller.kp"),
            ("rate_hz = 0\n", "controller.rate_hz"),
            ("stiffness = [1, 0, 3]\n", "controller.stiffness[1]"),
            ("stiffness = [[1, 2, 3]]\n", "controller.stiffness"),
            ("damping = -0.1\n", "controller.damping"),
            (
                "max_pressure_rate_pa_s = 0\n",
                "controller.max_pressure_rate_pa_s",
            ),
            ("orientation_weight = 0\n", "controller.orientation_weight"),
            ("bending_relaxation = -1\n", "controller.bending_relaxation"),
            (
                "bending_relaxation = 1e3\n",
                "controller.bending_relaxation",
            ),
            ("kpp = 1\n", "kpp"),
            ("task = \"orientation\"\n", "task"),
        ] {
            let e = Config::from_toml(&format!("{base}{text}")).unwrap_err();
            assert!(e.to_string().contains(key), "{text}: {e}");
        }
        let c = Config::with_segments(3, Parametrization::Paper).unwrap();
        assert_eq!(Config::from_toml(&c.to_toml()).unwrap(), c);
    }
}
