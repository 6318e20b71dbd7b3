//! Stage 3 of a tick: the PID law in task space, `u = kp e + kd ė + ki ∫e + ẋ_ref` (a task-space
//! velocity), with the derivative `ė = (e − e_prev)/dt` and the integral `∫e dt` clamped to
//! `±integral_limit` and not grown while the previous command saturated (conditional
//! integration). With `controller.feedforward_lead` the target velocity is timed to the loop's
//! delays first (`lead`).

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
    state: &ControllerState,
    err: &TaskError,
    target_velocity: Option<&Vector6<f64>>,
    dt: f64,
) -> Result<TaskCommand> {
    let active = &err.active;
    let (e, feedforward) = lead(c, state, err, target_velocity, dt);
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
    })
}

/// The error the law acts on and the feed-forward velocity, both in the base frame (inactive
/// rows zero). Without a target velocity: `e` and nothing. With one, `ẋ_ref` as given, or with
/// `controller.feedforward_lead` timed to the loop (`docs/math.md`, Controller step 3):
/// - the frames are `L = measurement_latency_s` old, so the error is taken against the
///   reference then, `e − R_0ᵀ ẋ_ref L` (to first order; the orientation rows with `ω L`);
/// - the command acts [`lead_s`] after the tick, so the feed-forward is the reference's
///   velocity then, `ẋ_ref + ẍ_ref·lead`, with `ẍ_ref = (ẋ_ref − ẋ_ref,prev)/dt` when the
///   previous tick had a target velocity (0 otherwise).
///
/// With `ẋ_ref = 0` on this tick and the last, both are exactly `e` and 0.
#[inline]
fn lead(
    c: &ControllerConfig,
    state: &ControllerState,
    err: &TaskError,
    target_velocity: Option<&Vector6<f64>>,
    dt: f64,
) -> (Vector6<f64>, Vector6<f64>) {
    let Some(v) = target_velocity else {
        return (err.e, Vector6::zeros());
    };
    let mut e = err.e;
    let mut ahead = *v;
    if c.feedforward_lead {
        if state.has_previous_velocity {
            ahead += (v - state.previous_velocity) * (lead_s(dt, c.actuation_lag_s) / dt);
        }
        e -= base_frame(err, v) * c.measurement_latency_s;
    }
    (e, base_frame(err, &ahead))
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
