//! Stage 3 of a tick: the PID law in task space, `u = kp e + kd ė + ki ∫e + ẋ_ref` (a task-space
//! velocity), with the derivative `ė = (e − e_prev)/dt` and the integral `∫e dt` clamped to
//! `±integral_limit` and not grown while the previous command saturated (conditional
//! integration). With `controller.feedforward_lead` the target velocity is timed to the loop's
//! delays first (`lead`); with `controller.feedforward_notch_hz` the arm's first mode is taken
//! out of it ([`Notch`]).

use nalgebra::Vector6;

use super::task::TaskError;
use super::{ControllerConfig, ControllerState};
use crate::error::{Result, check_finite};

/// The task command of one tick and the integral to store.
#[derive(Debug, Clone, Copy)]
pub(super) struct TaskCommand {
    /// `u` in the base frame (m/s, rad/s); inactive rows are zero.
    pub u: Vector6<f64>,
    /// The next `∫e dt`.
    pub integral: Vector6<f64>,
    /// The error the law acted on (inactive rows zero): the next tick's `e_prev`.
    pub error: Vector6<f64>,
    /// The feed-forward notch's next memory ([`ControllerState::notch`]).
    pub notch: [Vector6<f64>; 4],
}

/// The feed-forward's notch where the loop rings at the arm's first bending mode
/// (`controller.feedforward_notch_hz` `f`, `controller.feedforward_notch_width` `ζ_w`;
/// `docs/math.md`, Controller step 3): `H(s) = (s² + ω²)/(s² + 2ζ_w ω s + ω²)` at the
/// closed loop's frequency `ω` ([`ringing_rad_s`]), by the bilinear transform at the nominal
/// period `T = 1/rate_hz`, prewarped so that its zero lies there exactly. Its gain is 1 at
/// rest and 0 at `ω`; [`Notch::delay_s`] is its delay at low frequencies.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Notch {
    /// Numerator `b0, b1, b2` (per unit `a0`).
    b: [f64; 3],
    /// Denominator `a1, a2` (`a0 = 1`).
    a: [f64; 2],
    /// The group delay at zero frequency (s), which the lead takes back.
    pub delay_s: f64,
}

impl Notch {
    /// The notch of `c`, or `None` when `feedforward_notch_hz` is 0.
    pub fn new(c: &ControllerConfig) -> Option<Self> {
        if c.feedforward_notch_hz <= 0.0 {
            return None;
        }
        let t = 1.0 / c.rate_hz;
        let w = ringing_rad_s(c);
        // s = k (z − 1)/(z + 1), with k chosen so that z = e^{iωT} maps onto s = iω.
        let k = w / (0.5 * w * t).tan();
        let (k2, w2, bw) = (k * k, w * w, 2.0 * c.feedforward_notch_width * w * k);
        let a0 = k2 + bw + w2;
        let b = [(k2 + w2) / a0, 2.0 * (w2 - k2) / a0, (k2 + w2) / a0];
        let a = [2.0 * (w2 - k2) / a0, (k2 - bw + w2) / a0];
        // The group delay of B/A at z = 1, in periods: Σ j b_j / Σ b_j − Σ j a_j / Σ a_j.
        let periods =
            (b[1] + 2.0 * b[2]) / (b[0] + b[1] + b[2]) - (a[0] + 2.0 * a[1]) / (1.0 + a[0] + a[1]);
        Some(Self {
            b,
            a,
            delay_s: periods * t,
        })
    }

    /// One step (direct form I) on `x`, with the memory `m = [x₋₁, x₋₂, y₋₁, y₋₂]` (or, when
    /// `fresh`, the filter at rest on `x`: its output is then `x`, to rounding); returns the
    /// output and the next memory.
    #[inline]
    pub fn step(
        &self,
        x: &Vector6<f64>,
        m: &[Vector6<f64>; 4],
        fresh: bool,
    ) -> (Vector6<f64>, [Vector6<f64>; 4]) {
        let m = if fresh { [*x; 4] } else { *m };
        let y = x * self.b[0] + m[0] * self.b[1] + m[1] * self.b[2]
            - m[2] * self.a[0]
            - m[3] * self.a[1];
        (y, [*x, m[0], y, m[2]])
    }
}

/// Where the loop rings at the arm's first mode `ω_m = 2π feedforward_notch_hz` (rad/s): the
/// feedback integrates the error into the actuation at `kp`, behind the measurement's latency
/// `L`, the held command's `T/2` and the valves' lag `τ_v`, so it moves the mode's pole by
/// `δs ≈ (kp g/2) e^{−iφ}` (first order in `kp`), with the loop's phase lag
/// `φ = ω_m (L + T/2) + atan(ω_m τ_v)` and the lag's gain `g = 1/√(1 + (ω_m τ_v)²)` at the
/// mode: the ringing is `ω_m − (kp g/2) sin φ`. It is the mode itself for `kp = 0`, and never
/// below half of it.
pub(super) fn ringing_rad_s(c: &ControllerConfig) -> f64 {
    let w = std::f64::consts::TAU * c.feedforward_notch_hz;
    let lag = w * c.actuation_lag_s;
    let phase = w * (c.measurement_latency_s + 0.5 / c.rate_hz) + lag.atan();
    (w - 0.5 * c.kp / lag.hypot(1.0) * phase.sin()).max(0.5 * w)
}

/// How far ahead of the tick the command acts, on average over the period (s): the command is
/// held for `dt` and reaches the arm through the valves' first-order lag `τ_v`. A staircase of
/// increments `δ` at the ticks, filtered by the lag, stands `dt·e^{−a}/(1 − e^{−a})`
/// (`a = dt/τ_v`) behind its last step at the next tick, so the increment of a tick must be
/// the reference's motion over a period centred that far past the tick's middle:
/// `dt/2 + dt/(e^{dt/τ_v} − 1)`. It is `dt/2` without a lag and tends to `τ_v` for `τ_v ≫ dt`.
#[inline]
pub(super) fn lead_s(dt: f64, actuation_lag_s: f64) -> f64 {
    // `τ_v = 0`: `exp_m1(∞) = ∞`, so the second term is 0.
    0.5 * dt + dt / (dt / actuation_lag_s).exp_m1()
}

/// `u` from the error `err` of this tick, the previous `state`, the optional target velocity
/// `[v; ω]` (world frame) and the period `dt` (s).
#[inline]
pub(super) fn pid(
    c: &ControllerConfig,
    notch: Option<&Notch>,
    state: &ControllerState,
    err: &TaskError,
    target_velocity: Option<&Vector6<f64>>,
    dt: f64,
) -> Result<TaskCommand> {
    let active = &err.active;
    let (e, feedforward, notch) = lead(c, notch, state, err, target_velocity, dt);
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
    let mut u = e * c.kp + de * c.kd + integral * c.ki + feedforward;
    for r in 0..6 {
        if !active[r] {
            u[r] = 0.0;
        }
    }
    check_finite("task command", u.as_slice())?;
    Ok(TaskCommand {
        u,
        integral,
        error: e,
        notch,
    })
}

/// The error the law acts on and the feed-forward velocity, both in the base frame (inactive
/// rows zero). Without a target velocity: `e` and nothing. With one, `ẋ_ref` as given, or with
/// `controller.feedforward_lead` timed to the loop (`docs/math.md`, Controller step 3):
/// - the frames are `L = measurement_latency_s` old, so the error is taken against the
///   reference then, `e − R_0ᵀ ẋ_ref L` (to first order; the orientation rows with `ω L`);
/// - the command acts [`lead_s`] after the tick, so the feed-forward is the reference's
///   velocity then, `ẋ_ref + ẍ_ref·lead`, with `ẍ_ref = (ẋ_ref − ẋ_ref,prev)/dt` when the
///   previous tick had a target velocity (0 otherwise);
/// - with the [`Notch`], the velocity is taken [`Notch::delay_s`] further ahead and then
///   filtered, so that what the notch passes is not late.
///
/// With `ẋ_ref = 0` on this tick and the last, both are exactly `e` and 0. Returns the two
/// and the notch's next memory.
#[inline]
fn lead(
    c: &ControllerConfig,
    notch: Option<&Notch>,
    state: &ControllerState,
    err: &TaskError,
    target_velocity: Option<&Vector6<f64>>,
    dt: f64,
) -> (Vector6<f64>, Vector6<f64>, [Vector6<f64>; 4]) {
    let Some(v) = target_velocity else {
        return (err.e, Vector6::zeros(), [Vector6::zeros(); 4]);
    };
    let mut e = err.e;
    let mut ahead = *v;
    let timed = if c.feedforward_lead {
        e -= base_frame(err, v) * c.measurement_latency_s;
        lead_s(dt, c.actuation_lag_s)
    } else {
        0.0
    };
    let lead = timed + notch.map_or(0.0, |n| n.delay_s);
    if state.has_previous_velocity && lead != 0.0 {
        ahead += (v - state.previous_velocity) * (lead / dt);
    }
    let Some(notch) = notch else {
        return (e, base_frame(err, &ahead), [Vector6::zeros(); 4]);
    };
    let (passed, memory) = notch.step(&ahead, &state.notch, !state.has_previous_velocity);
    (e, base_frame(err, &passed), memory)
}

/// A world-frame velocity `[v; ω]` in the base frame, the angular rows only with orientation.
#[inline]
fn base_frame(err: &TaskError, v: &Vector6<f64>) -> Vector6<f64> {
    let mut out = Vector6::zeros();
    out.fixed_rows_mut::<3>(0)
        .copy_from(&(err.r0t * v.fixed_rows::<3>(0)));
    if err.orientation {
        out.fixed_rows_mut::<3>(3)
            .copy_from(&(err.r0t * v.fixed_rows::<3>(3)));
    }
    out
}
