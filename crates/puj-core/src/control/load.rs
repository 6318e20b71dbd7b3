//! The tip-load estimate (`controller.load_estimation_s`; `docs/math.md`, "Actuation"): how
//! much mass hangs at the tip beyond what the calibrated stiffness knows, from the torques the
//! arm is held with.
//!
//! A mass `m` at the tip of the hanging arm adds `m g ∫ f_i f_j ds` to the bending stiffness
//! between segments i and j (the Hessian of its potential `−m g z_tip` at the straight arm,
//! `f_i(s)` the share of segment i's bend in the tangent's angle at arc length `s`: 0 before
//! the segment, rising linearly along it, 1 after it). That is `m g (L_j/2 + Σ_{k>j} L_k)` for
//! i < j and `m g (L_i/3 + Σ_{k>i} L_k)` on the diagonal: the weight times the lever from the
//! later bend to the tip. In each bending plane, at the measured bends `θ`, the held torque
//! `τ` carries `(diag(k_θ) + C) θ` by the calibration and `m H θ` by the load; with
//! `r = τ − (diag(k_θ) + C) θ` and `h = H θ`, `m = Σ hᵀr / Σ hᵀh` by least squares over the
//! ticks, each forgotten with the time constant. A ridge of a 5 mrad bend of every segment
//! held over the time constant shrinks it toward 0 near straight, where a tip load bends
//! nothing. It is bounded by ± the load that would double a segment's own stiffness, and may
//! be negative: what it estimates is the weight beyond what the calibration counted, and an
//! arm calibrated with its gripper on and run without it carries less.

use super::model::ControlKinematics;
use super::{ControllerState, Scratch, TaskSpaceController};

/// Standard gravity (m/s²): the load is a mass under it.
pub(super) const STANDARD_GRAVITY: f64 = 9.80665;

/// The bend (rad) of every segment whose hold over the time constant the ridge stands for.
const RIDGE_BEND_RAD: f64 = 0.005;

/// The load's bending stiffness per kilogram at the tip, `g ∫ f_i f_j ds` (N·m/rad/kg),
/// n × n row-major, for segments of `lengths` (m).
pub(super) fn load_stiffness(lengths: &[f64]) -> Vec<f64> {
    let n = lengths.len();
    // beyond[i]: arc length from the end of segment i to the tip.
    let mut beyond = vec![0.0; n];
    for i in (0..n.saturating_sub(1)).rev() {
        beyond[i] = beyond[i + 1] + lengths[i + 1];
    }
    let mut h = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            let later = i.max(j);
            let own = if i == j { 1.0 / 3.0 } else { 0.5 };
            h[i * n + j] = STANDARD_GRAVITY * (own * lengths[later] + beyond[later]);
        }
    }
    h
}

impl TaskSpaceController {
    /// The tip load (kg) this tick assumes, from the previous sums in `state`, the held torques
    /// and the estimate `q̂` in `scratch`; the new sums go to `sums`. 0 (and zero sums) when
    /// `controller.load_estimation_s` is 0.
    #[inline]
    pub(super) fn estimate_load<M: ControlKinematics>(
        &self,
        model: &M,
        state: &ControllerState,
        scratch: &mut Scratch,
        dt: f64,
        sums: &mut [f64; 2],
    ) -> f64 {
        let tau = self.config.load_estimation_s;
        if tau <= 0.0 {
            *sums = [0.0; 2];
            return 0.0;
        }
        let n = self.n;
        for (i, b) in scratch.bends.iter_mut().enumerate() {
            *b = model.bends(&scratch.q, i);
        }
        let (mut hr, mut hh) = (0.0, 0.0);
        for i in 0..n {
            let hrow = &self.load_stiffness[i * n..(i + 1) * n];
            for plane in 0..2 {
                let mut carried = self.stiffness[i][plane] * scratch.bends[i][plane];
                if !self.bending_coupling.is_empty() {
                    let crow = &self.bending_coupling[i * n..(i + 1) * n];
                    for (c, b) in crow.iter().zip(&scratch.bends) {
                        carried += c * b[plane];
                    }
                }
                let r = state.torques[i][plane] - carried;
                let h: f64 = hrow
                    .iter()
                    .zip(&scratch.bends)
                    .map(|(h, b)| h * b[plane])
                    .sum();
                hr += h * r;
                hh += h * h;
            }
        }
        let keep = (-dt / tau).exp();
        *sums = [
            keep * state.load_sums[0] + hr,
            keep * state.load_sums[1] + hh,
        ];
        let ridge = self.load_ridge / (1.0 - keep).max(f64::MIN_POSITIVE);
        (sums[0] / (sums[1] + ridge)).clamp(-self.max_load_kg, self.max_load_kg)
    }
}

/// `Σ_i (RIDGE_BEND_RAD Σ_j H_ij)²` over both planes: one tick's `hᵀh` of a bend of
/// `RIDGE_BEND_RAD` in every segment.
pub(super) fn load_ridge(h: &[f64], n: usize) -> f64 {
    2.0 * (0..n)
        .map(|i| (RIDGE_BEND_RAD * h[i * n..(i + 1) * n].iter().sum::<f64>()).powi(2))
        .sum::<f64>()
}

#[cfg(test)]
mod tests {
    use nalgebra::Vector3;

    use super::*;
    use crate::config::Parametrization;
    use crate::control::tests::{LinearPlant, config, on_circle, paper_like_coupling};
    use crate::control::{ControlModel, Task};

    /// The load's stiffness is the Hessian of its potential: for a planar arm of segments of
    /// uniform curvature, `−g ∂²z_tip/∂θ_i∂θ_j` at the straight arm, with `z_tip` integrated
    /// numerically (Simpson, 400 intervals per segment) and differentiated by central
    /// differences (1e-6 relative).
    #[test]
    fn load_stiffness_is_the_hessian_of_the_tip_weight() {
        let lengths = [0.2, 0.15, 0.12, 0.1];
        let n = lengths.len();
        let z = |theta: &[f64; 4]| -> f64 {
            let (mut total, mut angle) = (0.0, 0.0);
            for (l, t) in lengths.iter().zip(theta) {
                let m = 400;
                let step = l / m as f64;
                let f = |s: f64| (angle + t * s / l).cos();
                let mut sum = f(0.0) + f(*l);
                for k in 1..m {
                    sum += if k % 2 == 1 { 4.0 } else { 2.0 } * f(k as f64 * step);
                }
                total += sum * step / 3.0;
                angle += t;
            }
            total
        };
        let h = load_stiffness(&lengths);
        let e = 1e-3;
        for i in 0..n {
            for j in 0..n {
                let at = |a: f64, b: f64| {
                    let mut t = [0.0; 4];
                    t[i] += a;
                    t[j] += b;
                    z(&t)
                };
                let d2 = (at(e, e) - at(e, -e) - at(-e, e) + at(-e, -e)) / (4.0 * e * e);
                let want = -STANDARD_GRAVITY * d2;
                assert!(
                    (h[i * n + j] - want).abs() < 1e-6 * want.abs(),
                    "[{i}][{j}]: {} against {want}",
                    h[i * n + j]
                );
            }
        }
    }

    /// Tracking a circle on a linear plant that carries a tip load it was not told of (and
    /// the weight's coupling it was), the estimate the last tick reports (`StepInfo::load_kg`)
    /// finds the load within 5 %, for both models, and an unloaded plant's within 0.01 kg.
    /// With the estimate off (`load_estimation_s = 0`) every tick reports 0 (and keeps zero
    /// sums) on the loaded plant.
    #[test]
    fn the_estimate_finds_the_load_the_plant_carries() {
        for model in [ControlModel::Puj, ControlModel::Pcc] {
            for (load, estimation_s) in [(0.0, 2.0), (0.5, 2.0), (0.5, 0.0)] {
                let mut c = config(Task::Position, model, Parametrization::TorsionFree);
                c.controller.kp = 0.8;
                c.controller.bending_coupling = paper_like_coupling();
                c.controller.load_estimation_s = estimation_s;
                let ctl = TaskSpaceController::from_config(&c).unwrap();
                let mut plant = LinearPlant::new(&c).with_load(load);
                let mut state = ctl.state();
                let mut scratch = ctl.scratch();
                let centre = plant.observe(&state.torques)[4].translation.vector
                    - Vector3::new(0.0, 0.0, 0.02);
                let dt = 0.05;
                let mut info = Default::default();
                for k in 0..400 {
                    let (target, v) = on_circle(centre, 0.08, 8.0, k as f64 * dt);
                    let frames = plant.observe(&state.torques).to_vec();
                    info = ctl
                        .update(&mut state, &mut scratch, &frames, &target, Some(&v), dt)
                        .unwrap();
                    if estimation_s == 0.0 {
                        assert_eq!(info.load_kg.to_bits(), 0, "{model:?}, tick {k}");
                        assert_eq!(state.load_sums, [0.0; 2]);
                    }
                }
                let got = info.load_kg;
                if estimation_s == 0.0 {
                    continue;
                }
                let tolerance = if load == 0.0 { 0.01 } else { 0.05 * load };
                assert!(
                    (got - load).abs() < tolerance,
                    "{model:?}: {got} kg for {load} kg"
                );
            }
        }
    }
}
