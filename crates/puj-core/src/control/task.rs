//! Stage 2 of a tick: the task error in the base frame `{S0}`,
//! `e = [p_ref − p_tip; log(R_ref R_tipᵀ)]` (m, rad), and which of its rows are part of the task.

use nalgebra::{Matrix3, Vector3, Vector6};

use super::{Target, Task};
use crate::error::{Result, check_finite};
use crate::so3::{self, Pose};

/// The task error of one tick and the rows it acts on.
#[derive(Debug, Clone, Copy)]
pub(super) struct TaskError {
    /// `e` in the base frame (m, rad); inactive rows are zero.
    pub e: Vector6<f64>,
    /// Rows of `e` that are part of the task: position always, orientation for a pose task
    /// with a pose target.
    pub active: [bool; 6],
    /// Whether the orientation rows are active.
    pub orientation: bool,
    /// `R_0ᵀ`: world → base rotation.
    pub r0t: Matrix3<f64>,
    /// `|p_ref − p_tip|` (m).
    pub position_error_m: f64,
    /// Angle of `R_ref R_tipᵀ` (rad); 0 without orientation rows.
    pub orientation_error_rad: f64,
}

/// The error of the measured tip `tip` against `target`, in the frame of the measured `base`.
#[inline]
pub(super) fn task_error(
    base: &Pose,
    tip: &Pose,
    target: &Target,
    task: Task,
) -> Result<TaskError> {
    let r0t = base.rotation.matrix().transpose();
    let (p_ref, r_ref) = match target {
        Target::Position(p) => (*p, None),
        Target::Pose(t) => (t.translation.vector, Some(t.rotation.matrix())),
    };
    let orientation = task == Task::Pose && r_ref.is_some();
    let active = [true, true, true, orientation, orientation, orientation];
    let ep: Vector3<f64> = r0t * (p_ref - tip.translation.vector);
    let mut e = Vector6::zeros();
    e.fixed_rows_mut::<3>(0).copy_from(&ep);
    let mut orientation_error = 0.0;
    if let (true, Some(rr)) = (orientation, r_ref) {
        let er = so3::log(&(rr * tip.rotation.matrix().transpose()));
        orientation_error = er.norm();
        e.fixed_rows_mut::<3>(3).copy_from(&(r0t * er));
    }
    check_finite("task error", e.as_slice())?;
    Ok(TaskError {
        e,
        active,
        orientation,
        r0t,
        position_error_m: ep.norm(),
        orientation_error_rad: orientation_error,
    })
}
