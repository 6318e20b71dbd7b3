//! The controller's memory between ticks ([`ControllerState`]), its preallocated buffers
//! ([`Scratch`]) and the diagnostics of one tick ([`StepInfo`]).

use nalgebra::{Matrix6xX, Vector6};

use crate::actuation::Actuation;
use crate::error::{Error, Result, check_len, non_finite_bits};
use crate::kinematics::{ArmData, CachedTrig};

#[cfg(doc)]
use super::TaskSpaceController;

/// The controller's memory between ticks. Create with [`TaskSpaceController::state`].
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerState {
    /// `∫e dt` in the base frame (m·s, rad·s); rows `[x, y, z, rx, ry, rz]`.
    pub integral: Vector6<f64>,
    /// The error of the previous tick (m, rad), base frame; inactive rows are zero.
    pub previous_error: Vector6<f64>,
    /// Rows of `previous_error` that were part of the task (all false before the first tick).
    pub previous_active: [bool; 6],
    /// The target velocity `[v; ω]` of the previous tick (world frame), from which the next
    /// tick takes the reference's acceleration; valid when
    /// [`ControllerState::has_previous_velocity`].
    pub previous_velocity: Vector6<f64>,
    /// Whether the previous tick had a target velocity.
    pub has_previous_velocity: bool,
    /// The feed-forward notch's memory (`controller.feedforward_notch_hz`; `pid.rs`): its
    /// last two inputs and its last two outputs (world frame, like the velocity); valid when
    /// [`ControllerState::has_previous_velocity`].
    pub notch: [Vector6<f64>; 4],
    /// Accumulated generalized forces per segment `(τ_y, τ_x, F_z)` (N·m, N·m, N), always those
    /// of [`ControllerState::pressures`].
    pub torques: Vec<[f64; 3]>,
    /// The last commanded chamber pressures per segment `[p1..p4]` (Pa).
    pub pressures: Vec<[f64; 4]>,
    /// Whether the last command hit the pressure limits or the slew-rate limit.
    pub saturated: bool,
    /// The configuration estimated at the last tick (the model's `q̂` in its first 4n or 3n
    /// entries), from which the next tick predicts; valid when
    /// [`ControllerState::has_previous_q`].
    pub previous_q: Vec<f64>,
    /// Whether `previous_q` holds an estimate (false before the first tick after a reset).
    pub has_previous_q: bool,
    /// The tip-load estimate's running sums `(Σ hᵀr, Σ hᵀh)` (`controller.load_estimation_s`;
    /// `load.rs`), exponentially forgotten.
    pub load_sums: [f64; 2],
    /// Completed ticks since the last reset.
    pub ticks: u64,
}

impl ControllerState {
    /// The state at rest for `n` segments: zero pressures, zero τ, empty memory.
    pub fn zeros(n: usize) -> Self {
        Self {
            integral: Vector6::zeros(),
            previous_error: Vector6::zeros(),
            previous_active: [false; 6],
            previous_velocity: Vector6::zeros(),
            has_previous_velocity: false,
            notch: [Vector6::zeros(); 4],
            torques: vec![[0.0; 3]; n],
            pressures: vec![[0.0; 4]; n],
            saturated: false,
            previous_q: vec![0.0; 4 * n],
            has_previous_q: false,
            load_sums: [0.0; 2],
            ticks: 0,
        }
    }

    /// Back to rest without reallocating.
    pub fn reset(&mut self) {
        self.integral = Vector6::zeros();
        self.previous_error = Vector6::zeros();
        self.previous_active = [false; 6];
        self.previous_velocity = Vector6::zeros();
        self.has_previous_velocity = false;
        self.notch = [Vector6::zeros(); 4];
        self.torques.iter_mut().for_each(|t| *t = [0.0; 3]);
        self.pressures.iter_mut().for_each(|p| *p = [0.0; 4]);
        self.saturated = false;
        self.previous_q.fill(0.0);
        self.has_previous_q = false;
        self.load_sums = [0.0; 2];
        self.ticks = 0;
    }

    /// Back to rest, then holding `pressures` (n × `[p1..p4]`, Pa) as the last command with
    /// the torques they produce, so that a loop can take over an arm that is already
    /// inflated. Pressures must lie within the actuation limits and keep `p1 + p4 = p2 + p3`.
    pub fn start_from(&mut self, actuation: &Actuation, pressures: &[[f64; 4]]) -> Result<()> {
        check_len("pressures", pressures.len(), self.pressures.len())?;
        let (lo, hi) = actuation.limits();
        for (i, p) in pressures.iter().enumerate() {
            for (k, v) in p.iter().enumerate() {
                if !(v.is_finite() && *v >= lo && *v <= hi) {
                    return Err(Error::OutOfRange {
                        argument: "pressures",
                        index: format!("[{i}, {k}]"),
                        value: *v,
                        min: lo,
                        max: hi,
                    });
                }
            }
            let r = Actuation::constraint_residual(*p);
            if r.abs() > 1e-9 * hi.max(1.0) {
                return Err(Error::Incompatible(format!(
                    "pressures[{i}] break p1 + p4 = p2 + p3 by {r:.3e} Pa"
                )));
            }
        }
        self.reset();
        for (i, p) in pressures.iter().enumerate() {
            self.pressures[i] = *p;
            self.torques[i] = actuation.torque(*p);
        }
        Ok(())
    }

    pub(super) fn is_finite(&self) -> bool {
        // Branch-free (`non_finite_bits`): this runs twice per tick.
        let bits = non_finite_bits(self.integral.as_slice())
            | non_finite_bits(self.previous_error.as_slice())
            | non_finite_bits(self.previous_velocity.as_slice())
            | self
                .notch
                .iter()
                .fold(0, |b, v| b | non_finite_bits(v.as_slice()))
            | non_finite_bits(self.torques.as_flattened())
            | non_finite_bits(self.pressures.as_flattened())
            | non_finite_bits(&self.previous_q)
            | non_finite_bits(&self.load_sums);
        bits >> 63 == 0
    }
}

/// Preallocated buffers of one controller (Pinocchio's `Data`): one per control loop.
#[derive(Debug, Clone)]
pub struct Scratch {
    /// Model frames and Jacobian (6×4n for PUJ, 6×3n for PCC).
    pub data: ArmData,
    /// The weighted Jacobian handed to the solver.
    pub(super) weighted: Matrix6xX<f64>,
    /// `q̂` (4n) or `c` (3n).
    pub q: Vec<f64>,
    /// `Δq` (same length as `q`).
    pub dq: Vec<f64>,
    /// The candidate next state of [`TaskSpaceController::update`].
    pub(super) candidate: ControllerState,
    /// The pressure-limit faces active in this tick's solve, per segment.
    pub(super) limits: Vec<super::limits::SegmentLimits>,
    /// The effort-relaxation step of each segment, in the solve's coordinates (`q`'s length;
    /// unused when `controller.effort_relaxation` is 0).
    pub(super) relax: Vec<f64>,
    /// Its part in the null space of the (reduced) task, added to `Δq`.
    pub(super) projected: Vec<f64>,
    /// Each segment's rate columns at the predicted configuration (n; filled by the solve,
    /// used by the command).
    pub(super) rates: Vec<[nalgebra::Vector3<f64>; super::limits::MAX_COLUMNS]>,
    /// Each segment's coupling of its bending pressures at the state's torque (n; filled by
    /// the solve).
    pub(super) coupling: Vec<crate::actuation::Coupling>,
    /// Each segment's `τ + K Δq` of the solve's `Δq` (n): what the command maps to pressures.
    pub(super) wanted: Vec<[f64; 3]>,
    /// Each segment's rates `(Δθ1, Δθ2, ΔL)` of the solve's `Δq` (n).
    pub(super) step_rates: Vec<nalgebra::Vector3<f64>>,
    /// Each segment's bends `(θ1, θ2)` at `q̂` (n; the load estimate's).
    pub(super) bends: Vec<[f64; 2]>,
    /// The tip load this tick's step assumes (kg; `load.rs`).
    pub load_kg: f64,
    /// The solve's column scale (`q`'s length): the effort of a unit bend over that of a
    /// unit step of each column.
    pub(super) scale: Vec<f64>,
    /// The configuration when this tick's command acts (`q`'s length; `docs/math.md`,
    /// Controller step 1): the solve's Jacobian and rates are taken there.
    pub predicted: Vec<f64>,
    /// The measured twist-aware configuration (5n) when the PUJ model carries the twist.
    pub(super) twisted: Vec<f64>,
    /// Per segment, the estimated paper angles with their sines and cosines (n entries): the
    /// paper PUJ model's FK and Jacobian reuse them where the predicted angles are the
    /// estimated ones (the fused tick).
    pub(super) trig: Vec<CachedTrig>,
}

/// Diagnostics of one tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepInfo {
    /// `|p_ref − p_tip|` (m).
    pub position_error_m: f64,
    /// Angle of `R_ref R_tipᵀ` (rad); 0 for a position target.
    pub orientation_error_rad: f64,
    /// Damping λ the least-squares solve used.
    pub damping: f64,
    /// Whether a pressure limit was active (before the slew limit).
    pub pressure_limited: bool,
    /// Whether the slew-rate limit was active.
    pub rate_limited: bool,
    /// The tip load (kg) the tick assumed beyond what the calibration counted: the estimate
    /// of `controller.load_estimation_s` (`load.rs`) that the solve and the command used, as
    /// [`Scratch::load_kg`] holds it after the tick; 0 when the estimate is off
    /// (`load_estimation_s = 0`). Its sums are in [`ControllerState::load_sums`], so a replay
    /// gives it bit for bit.
    pub load_kg: f64,
}
