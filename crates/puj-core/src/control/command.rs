//! Stages 5 and 6 of a tick: `Δτ = K Δq` per segment (with the bending coupling between
//! segments), pressures by the eq. (6)–(7) mapping
//! (limits `[0, max_pressure_pa]`), the slew-rate limit `|Δp| ≤ max_pressure_rate_pa_s · dt`,
//! and back-calculation: the stored `τ` is what the commanded pressures produce.

use nalgebra::Vector3;

use super::{ControllerState, Scratch, TaskSpaceController};
use crate::actuation::Coupling;
use crate::error::{Error, Result};

/// Which limits the command of one tick hit.
#[derive(Debug, Clone, Copy)]
pub(super) struct Saturation {
    /// A pressure limit was active (in the solve or in the mapping), before the slew limit.
    pub pressure_limited: bool,
    /// The slew-rate limit was active.
    pub rate_limited: bool,
}

impl TaskSpaceController {
    /// Writes the pressures and torques of `next` from the solve's `τ + K Δq` in `scratch`
    /// and the previous `state`, at period `dt` (s).
    #[inline]
    pub(super) fn command(
        &self,
        state: &ControllerState,
        next: &mut ControllerState,
        scratch: &Scratch,
        dt: f64,
    ) -> Result<Saturation> {
        let c = &self.config;
        let rate = c.max_pressure_rate_pa_s * dt;
        let (p_lo, p_hi) = self.actuation.limits();
        let mut pressure_limited = false;
        let mut rate_limited = false;
        // Every field of `next` is written below, so nothing is copied from `state`.
        for i in 0..self.n {
            let wanted = scratch.wanted[i];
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
        Ok(Saturation {
            pressure_limited,
            rate_limited,
        })
    }

    /// `τ + K Δq` of segment i, from every segment's rates `(Δθ1, Δθ2, ΔL)` of the step
    /// (`step_rates`): its own through its stiffness, the other segments' bends through
    /// `controller.bending_coupling`. `K Δq` is the physical change of the segment's
    /// generalized forces, so eq. (7)'s `F_z` also takes the axial force the bend's pressures
    /// change ([`Actuation::add_physical`], with `controller.axial_coupling`; `coupling` is the
    /// segment's at `state`'s torque).
    #[inline]
    pub(super) fn wanted_torque(
        &self,
        i: usize,
        state: &ControllerState,
        coupling: &Coupling,
        step_rates: &[Vector3<f64>],
        load_kg: f64,
    ) -> [f64; 3] {
        let [k1, k2, kd] = self.stiffness[i];
        let r = step_rates[i];
        let mut d = [k1 * r[0], k2 * r[1], kd * r[2]];
        let n = self.n;
        if !self.bending_coupling.is_empty() {
            let row = &self.bending_coupling[i * n..(i + 1) * n];
            for (c, rj) in row.iter().zip(step_rates) {
                d[0] += c * rj[0];
                d[1] += c * rj[1];
            }
        }
        if load_kg != 0.0 {
            let row = &self.load_stiffness[i * n..(i + 1) * n];
            for (h, rj) in row.iter().zip(step_rates) {
                let mh = load_kg * h;
                d[0] += mh * rj[0];
                d[1] += mh * rj[1];
            }
        }
        let t = state.torques[i];
        if self.config.axial_coupling {
            self.actuation.add_physical_at(t, coupling.force, d)
        } else {
            [t[0] + d[0], t[1] + d[1], t[2] + d[2]]
        }
    }
}
