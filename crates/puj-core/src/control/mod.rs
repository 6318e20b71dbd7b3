//! The task-space controller of paper eq. (5) (`docs/math.md`, "Controller"). Its
//! `[controller]` section is [`crate::config::controller`] (re-exported here); its state and
//! buffers are in `state.rs`, and the kinematic model behind it (PUJ or the PCC baseline) in
//! `model.rs`, where everything that differs between the two lives. The stages of one tick are
//! in files of their own: the task error (`task.rs`), the PID law (`pid.rs`), the solve
//! (`solve.rs`, with the pressure faces of `limits.rs`, the effort metric and the null-space relaxation) and the
//! command (`command.rs`); this module ties them together.
//!
//! One tick, with measured frames `{S0..Sn}`, a target and the measured period `dt` (s):
//!
//! 1. `q̂` from the frames ([`Arm::estimate_with`](crate::kinematics::Arm::estimate_with), or the PCC fit for the baseline):
//!    the estimate stage, [`TaskSpaceController::estimate`]; then the configuration predicted
//!    over the loop's delays (`measurement_latency_s + actuation_lag_s + dt`) and the Jacobian
//!    there (`predict`);
//! 2. the task error in the base frame `{S0}`: `e = [p_ref − p_tip; log(R_ref R_tipᵀ)]`
//!    (m, rad), its derivative `ė = (e − e_prev)/dt` and integral `∫e dt` (with anti-windup);
//! 3. `Δq = J†(kp e + kd ė + ki ∫e + ẋ_ref)·dt` with a weighted, damped least-squares `J†`
//!    (the orientation rows of `J` and of the command are scaled by
//!    [`ControllerConfig::orientation_weight`], in m/rad); the bracket is a task-space
//!    *velocity*, so the gains are per second and the law does not depend on the control rate;
//!    with `controller.feedforward_lead` the error is taken against the reference when the
//!    frames were taken and `ẋ_ref` is the reference's velocity when the command acts
//!    (`pid.rs`), with `controller.feedforward_notch_hz` less what it holds at the arm's first
//!    mode; PUJ's bend columns turn a split segment about its middle, as the
//!    actuation's uniform curvature does (`model.rs`);
//!    a segment the step would carry across a face of its admissible pressure polytope is put
//!    onto the face and the task re-solved on the rest (`limits.rs`); the least squares is in
//!    the actuation's effort metric, and, when `controller.effort_relaxation` > 0, the
//!    actuation the task leaves free relaxes toward zero in the exact null space of the task
//!    rows;
//! 4. `Δτ = K·rates(Δq)` per segment, `(k_θ1 Δθ1, k_θ2 Δθ2, k_d ΔL)`, plus, with
//!    `controller.bending_coupling`, the other segments' bends in the same plane
//!    (`Σ_j c_ij Δθ_j`: the weight coupling them) and, with `controller.load_estimation_s`,
//!    those of the estimated tip load (`m̂ H`, `load.rs`), where `L` is the arc
//!    length the model's joints stand for (PUJ: `(d1 + d2)(θ/2)cot(θ/2)`; PCC: `l`), taken as
//!    the change of the segment's *physical* forces: with `controller.axial_coupling` the
//!    bending pressures' own axial force is counted and `F_z` takes the rest
//!    ([`Actuation::add_physical`](crate::actuation::Actuation::add_physical));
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
//! in place and leaves the state untouched on error (so the last command is held). A loop that
//! times or records the estimate on its own calls [`TaskSpaceController::estimate`] (stage 1,
//! writing `q̂` into [`Scratch::q`]) and then [`TaskSpaceController::update_estimated`] (stages
//! 2–6 on that estimate): the same command, bit for bit, as [`TaskSpaceController::update`]. Nothing on
//! the tick path allocates (checked by `crates/puj-core/tests/no_allocation.rs`). A non-finite value anywhere
//! (frames, target, dt, estimate, Jacobian, Δq, τ, pressures) returns an error instead of
//! becoming a command.

use nalgebra::{Matrix6xX, Vector3, Vector6};

mod command;
mod limits;
mod load;
mod model;
mod pid;
mod solve;
mod state;
mod task;

use crate::actuation::Actuation;
use crate::config::Config;
use crate::dls::DampedLeastSquares;
use crate::error::{Error, Result, check_finite, check_len};
use crate::estimation::Estimator;
use crate::kinematics::{ArmData, CachedTrig};
use crate::so3::{self, Pose};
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
    /// `controller.bending_coupling`, row-major n × n (empty without it).
    bending_coupling: Vec<f64>,
    /// A tip load's bending stiffness per kilogram, row-major n × n (`load.rs`).
    load_stiffness: Vec<f64>,
    /// The load estimate's ridge per tick (`load.rs`).
    load_ridge: f64,
    /// The largest load estimate (kg): the one that doubles a segment's own bending
    /// stiffness, the first to reach that.
    max_load_kg: f64,
    dls: DampedLeastSquares,
    config: ControllerConfig,
    /// The feed-forward's notch at the arm's first mode (`pid.rs`), if on.
    notch: Option<pid::Notch>,
    /// Row scale of the orientation rows in the least squares (m/rad).
    orientation_scale: f64,
    /// The pressure a unit bend takes, averaged over the segments (Pa/rad): the unit of the
    /// solve's effort norm (`solve.rs`).
    bend_effort: f64,
}

/// The measured inputs of one tick.
#[derive(Debug, Clone, Copy)]
pub struct TickInput<'a> {
    /// The measured frames `{S0..Sn}` (any common world frame, n + 1 poses).
    pub frames: &'a [Pose],
    /// What to reach (same world frame).
    pub target: &'a Target,
    /// The target velocity `[v; ω]` (m/s, rad/s, world frame; the angular part is used only
    /// for pose tasks), if any.
    pub target_velocity: Option<&'a Vector6<f64>>,
    /// The measured period (s, in `(0, MAX_DT_S]`).
    pub dt: f64,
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
        let actuation = Actuation::from_config(&config.actuation)?;
        let stiffness = c.stiffness_per_segment(config.arm.segments);
        let n = config.arm.segments;
        let load_stiffness = load::load_stiffness(&config.arm.segment_lengths());
        let max_load_kg = (0..n)
            .map(|i| stiffness[i][0].max(stiffness[i][1]) / load_stiffness[i * n + i])
            .fold(f64::INFINITY, f64::min);
        let bend_effort = stiffness
            .iter()
            .map(|&[k1, _, _]| actuation.components_from_torque([k1, 0.0, 0.0])[0].abs())
            .sum::<f64>()
            / stiffness.len() as f64;
        Ok(Self {
            dof: model.dof(),
            model,
            n: config.arm.segments,
            estimator: Estimator::from(&config.estimation),
            actuation,
            stiffness,
            bending_coupling: c.bending_coupling.iter().flatten().copied().collect(),
            load_ridge: load::load_ridge(&load_stiffness, n),
            load_stiffness,
            max_load_kg,
            bend_effort,
            dls,
            orientation_scale: c.orientation_weight,
            notch: pid::Notch::new(c),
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
            relax: vec![0.0; dof],
            projected: vec![0.0; dof],
            scale: vec![1.0; dof],
            rates: vec![[nalgebra::Vector3::zeros(); limits::MAX_COLUMNS]; self.n],
            coupling: vec![Default::default(); self.n],
            wanted: vec![[0.0; 3]; self.n],
            step_rates: vec![Vector3::zeros(); self.n],
            bends: vec![[0.0; 2]; self.n],
            load_kg: 0.0,
            predicted: vec![0.0; dof],
            twisted: vec![0.0; self.model.twisted_dof()],
            trig: vec![CachedTrig::default(); self.n],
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
        check_len(argument, s.pressures.len(), self.n)?;
        check_len(argument, s.previous_q.len(), 4 * self.n)
    }

    fn check_scratch(&self, s: &Scratch) -> Result<()> {
        let dof = self.model_dof();
        check_len("scratch.q", s.q.len(), dof)?;
        check_len("scratch.dq", s.dq.len(), dof)?;
        check_len("scratch.jacobian columns", s.data.jacobian.ncols(), dof)?;
        check_len("scratch.weighted columns", s.weighted.ncols(), dof)?;
        check_len("scratch.limits", s.limits.len(), self.n)?;
        check_len("scratch.relax", s.relax.len(), dof)?;
        check_len("scratch.projected", s.projected.len(), dof)?;
        check_len("scratch.scale", s.scale.len(), dof)?;
        check_len("scratch.rates", s.rates.len(), self.n)?;
        check_len("scratch.coupling", s.coupling.len(), self.n)?;
        check_len("scratch.wanted", s.wanted.len(), self.n)?;
        check_len("scratch.step_rates", s.step_rates.len(), self.n)?;
        check_len("scratch.bends", s.bends.len(), self.n)?;
        check_len("scratch.predicted", s.predicted.len(), dof)?;
        check_len("scratch.trig", s.trig.len(), self.n)?;
        check_len("scratch.frames", s.data.frames.len(), self.n + 1)
    }

    /// Checks the inputs of a step before any stage runs.
    fn check_inputs(
        &self,
        state: &ControllerState,
        next: &ControllerState,
        scratch: &Scratch,
        input: &TickInput<'_>,
    ) -> Result<()> {
        let TickInput {
            frames,
            target,
            target_velocity,
            dt,
        } = *input;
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
        Ok(())
    }

    /// One tick in place: on success `state` holds the new state and `state.pressures` the
    /// command (n × `[p1..p4]`, Pa); on error `state` is unchanged (hold its pressures).
    /// The arguments are those of [`TickInput`]. No allocation.
    pub fn update(
        &self,
        state: &mut ControllerState,
        scratch: &mut Scratch,
        frames: &[Pose],
        target: &Target,
        target_velocity: Option<&Vector6<f64>>,
        dt: f64,
    ) -> Result<StepInfo> {
        let input = TickInput {
            frames,
            target,
            target_velocity,
            dt,
        };
        self.in_place(state, scratch, |state, next, scratch| {
            self.step(state, next, scratch, &input)
        })
    }

    /// [`TaskSpaceController::update`] on the estimate that [`TaskSpaceController::estimate`]
    /// wrote into `scratch` from `input.frames`: stages 2–6 of the tick, in place. Together the
    /// two give the same state, command and errors as `update` (only which error is reported
    /// first may differ when several inputs are bad). No allocation.
    pub fn update_estimated(
        &self,
        state: &mut ControllerState,
        scratch: &mut Scratch,
        input: &TickInput<'_>,
    ) -> Result<StepInfo> {
        self.in_place(state, scratch, |state, next, scratch| {
            self.step_estimated(state, next, scratch, input)
        })
    }

    /// Runs `step` from `state` into the scratch's candidate state and keeps it on success.
    #[inline]
    fn in_place(
        &self,
        state: &mut ControllerState,
        scratch: &mut Scratch,
        step: impl FnOnce(&ControllerState, &mut ControllerState, &mut Scratch) -> Result<StepInfo>,
    ) -> Result<StepInfo> {
        let mut candidate = std::mem::replace(&mut scratch.candidate, ControllerState::zeros(0));
        let r = step(state, &mut candidate, scratch);
        if r.is_ok() {
            std::mem::swap(state, &mut candidate);
        }
        scratch.candidate = candidate;
        r
    }

    /// The estimate stage (stage 1 of a tick): `q̂` from the measured `frames` `{S0..Sn}`
    /// (n + 1 poses, any common world frame) into [`Scratch::q`] (4n for PUJ, 3n for the PCC
    /// baseline's `c`). The Jacobian is taken in the next stage, at the configuration predicted
    /// from it (`docs/math.md`, Controller step 1).
    /// [`TaskSpaceController::step_estimated`] and [`TaskSpaceController::update_estimated`]
    /// then run the rest of the tick on it. Fails on a non-finite or non-rigid frame (the
    /// estimator's rejection). No allocation.
    pub fn estimate(&self, scratch: &mut Scratch, frames: &[Pose]) -> Result<()> {
        self.check_scratch(scratch)?;
        check_len("frames", frames.len(), self.n + 1)?;
        match &self.model {
            Model::Puj(m) => Self::estimate_with(m, &self.estimator, scratch, frames),
            Model::Pcc(m) => Self::estimate_with(m, &self.estimator, scratch, frames),
        }
    }

    #[inline]
    fn estimate_with<M: ControlKinematics>(
        model: &M,
        estimator: &Estimator,
        scratch: &mut Scratch,
        frames: &[Pose],
    ) -> Result<()> {
        model.estimate(
            frames,
            estimator,
            &mut scratch.q,
            &mut scratch.twisted,
            &mut scratch.trig,
        )
    }

    /// The pure step: reads `state` and the tick's `input`, and writes the next state into
    /// `next` (whose `pressures` are the command). `next` must have been made by
    /// [`TaskSpaceController::state`]; on error its contents are unspecified and `state` is
    /// untouched. No allocation.
    pub fn step(
        &self,
        state: &ControllerState,
        next: &mut ControllerState,
        scratch: &mut Scratch,
        input: &TickInput<'_>,
    ) -> Result<StepInfo> {
        self.check_inputs(state, next, scratch, input)?;
        match &self.model {
            Model::Puj(m) => {
                Self::estimate_with(m, &self.estimator, scratch, input.frames)?;
                self.step_with(m, state, next, scratch, input)
            }
            Model::Pcc(m) => {
                Self::estimate_with(m, &self.estimator, scratch, input.frames)?;
                self.step_with(m, state, next, scratch, input)
            }
        }
    }

    /// [`TaskSpaceController::step`] without the estimate stage: stages 2–6 on the estimate
    /// that [`TaskSpaceController::estimate`] wrote into `scratch` from `input.frames` (the
    /// step cannot tell whether it did; an estimate of other frames gives a wrong command).
    /// No allocation.
    pub fn step_estimated(
        &self,
        state: &ControllerState,
        next: &mut ControllerState,
        scratch: &mut Scratch,
        input: &TickInput<'_>,
    ) -> Result<StepInfo> {
        self.check_inputs(state, next, scratch, input)?;
        match &self.model {
            Model::Puj(m) => self.step_with(m, state, next, scratch, input),
            Model::Pcc(m) => self.step_with(m, state, next, scratch, input),
        }
    }

    /// The configuration when this tick's command acts, into [`Scratch::predicted`], and the
    /// Jacobian there: `q̂` is `measurement_latency_s` old, and the command acts through the
    /// valves' lag (`actuation_lag_s`) over the coming period, so `q̂` is carried ahead by
    /// `h = latency + lag + dt` along its change over the last tick (by the model, in
    /// coordinates where that change is smooth). Before a first tick the prediction is `q̂`.
    /// `docs/math.md`, Controller step 1.
    #[inline]
    fn predict<M: ControlKinematics>(
        &self,
        model: &M,
        state: &ControllerState,
        scratch: &mut Scratch,
        dt: f64,
    ) -> Result<()> {
        let c = &self.config;
        let f = (c.measurement_latency_s + c.actuation_lag_s) / dt + 1.0;
        if state.has_previous_q && state.previous_q.len() >= self.dof {
            model.extrapolate(
                &scratch.q,
                &state.previous_q[..self.dof],
                f,
                &mut scratch.predicted,
            );
            check_finite("q (predicted)", &scratch.predicted)?;
        } else {
            scratch.predicted.copy_from_slice(&scratch.q);
        }
        model.jacobian_at(
            &scratch.predicted,
            &mut scratch.data,
            &mut scratch.twisted,
            &mut scratch.trig,
        )
    }

    /// Stages 2–6 on one model (monomorphized per model), inputs checked.
    #[inline]
    fn step_with<M: ControlKinematics>(
        &self,
        model: &M,
        state: &ControllerState,
        next: &mut ControllerState,
        scratch: &mut Scratch,
        input: &TickInput<'_>,
    ) -> Result<StepInfo> {
        let dt = input.dt;
        self.predict(model, state, scratch, dt)?;
        scratch.load_kg = self.estimate_load(model, state, scratch, dt, &mut next.load_sums);
        let err = task::task_error(
            &input.frames[0],
            &input.frames[self.n],
            input.target,
            self.config.task,
        )?;
        let cmd = pid::pid(
            &self.config,
            self.notch.as_ref(),
            state,
            &err,
            input.target_velocity,
            dt,
        )?;
        let lambda = self.solve(model, state, scratch, &err, &cmd.u, dt)?;
        let sat = self.command(state, next, scratch, dt)?;
        next.previous_q[..self.dof].copy_from_slice(&scratch.q);
        next.has_previous_q = true;
        next.integral = cmd.integral;
        next.previous_error = cmd.error;
        next.previous_active = err.active;
        next.previous_velocity = input
            .target_velocity
            .copied()
            .unwrap_or_else(Vector6::zeros);
        next.has_previous_velocity = input.target_velocity.is_some();
        next.notch = cmd.notch;
        next.saturated = sat.pressure_limited || sat.rate_limited;
        next.ticks = state.ticks.wrapping_add(1);
        if !next.is_finite() {
            return Err(Error::NonFinite {
                argument: "controller state",
                index: String::new(),
                value: f64::NAN,
            });
        }
        Ok(StepInfo {
            position_error_m: err.position_error_m,
            orientation_error_rad: err.orientation_error_rad,
            damping: lambda,
            pressure_limited: sat.pressure_limited,
            rate_limited: sat.rate_limited,
            load_kg: scratch.load_kg,
        })
    }
}

#[cfg(test)]
mod feedforward_tests;
#[cfg(test)]
mod fused_tests;
#[cfg(test)]
mod notch_tests;
#[cfg(test)]
mod redundancy_tests;
#[cfg(test)]
mod tests;
