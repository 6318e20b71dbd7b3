//! Stage 3 of a tick: the PID law in task space, `u = kp e + kd ė + ki ∫e + ẋ_ref` (a task-space
//! velocity), with the derivative `ė = (e − e_prev)/dt` and the integral `∫e dt` clamped to
//! `±integral_limit` and not grown while the previous command saturated (conditional
//! integration).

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
    let (e, active) = (&err.e, &err.active);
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
        let lin = err.r0t * v.fixed_rows::<3>(0);
        let ang = err.r0t * v.fixed_rows::<3>(3);
        for k in 0..3 {
            u[k] += lin[k];
            if err.orientation {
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
    Ok(TaskCommand { u, integral })
}
