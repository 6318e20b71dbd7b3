//! Tests of the model's feed-forward: what one tick's `K Δq` does to the arm. The axial force
//! of the bending pressures (eq. (7) leaves it out) and PUJ's arc length are checked against
//! independent forms (the PCC arc converted to PUJ joints), and one tick with a target velocity
//! and no feedback moves the tip of a plant that is linear in the physical forces by `v dt`,
//! in every direction, for both models.

use super::model::ControlKinematics;
use super::tests::{LinearPlant, config, paper_like_coupling};
use super::*;
use crate::config::Parametrization;
use crate::kinematics::CachedTrig;
use crate::pcc;
use crate::testing::runner;
use proptest::prelude::*;

/// PUJ's axial rate is the rate of the arc length of the circular segment its joints stand
/// for: along a path of PCC arcs `(φ, ψ, L)(t)` converted to PUJ joints ([`pcc::to_puj`]),
/// the rate columns times `q̇` give `(θ̇1, θ̇2, L̇)` (central differences, 1e-7 relative).
#[test]
fn puj_axial_rate_is_the_arc_length_rate() {
    for p in [Parametrization::Paper, Parametrization::TorsionFree] {
        let c = config(Task::Position, ControlModel::Puj, p);
        let arm = crate::kinematics::Arm::from_config(&c).unwrap();
        let arcs = (
            -3.0..3.0f64,
            0.0..1.2f64,
            0.12..0.2f64,
            prop::array::uniform3(-1.0..1.0f64),
        );
        runner(400, 41)
            .run(&arcs, |(phi, psi, l, v)| {
                let h = 1e-6;
                let at = |s: f64| pcc::to_puj(phi + s * v[0], psi + s * v[1], l + s * v[2], p);
                let (q, plus, minus) = (at(0.0), at(h), at(-h));
                let dq: Vec<f64> = plus
                    .iter()
                    .zip(minus)
                    .map(|(a, b)| (a - b) / (2.0 * h))
                    .collect();
                let q = q.repeat(4);
                let dq = [dq.clone(), vec![0.0; 12]].concat();
                let mut cols = [[Vector3::zeros(); 4]; 4];
                arm.rate_columns(&q, &mut [CachedTrig::default(); 4], &mut cols);
                let cols = cols[0];
                let r: Vector3<f64> = (0..4).map(|c| cols[c] * dq[c]).sum();
                let [t1, t2, dl] = [r[0], r[1], r[2]];
                prop_assert!((dl - v[2]).abs() < 1e-7, "{p:?}: L̇ {dl} against {}", v[2]);
                prop_assert!((t1 - dq[1]).abs() < 1e-12 && (t2 - dq[2]).abs() < 1e-12);
                Ok(())
            })
            .unwrap();
    }
}

/// The bend angle of PUJ's rate columns comes from `wide`'s vector `atan2` of (sin θ, cos θ):
/// within 2 ulps of libm's over θ in [0, π] (10⁵ seeded angles, bent, nearly straight and
/// nearly folded), exact at the ends.
#[test]
fn bend_angle_is_libm_atan2_to_2_ulps() {
    use proptest::prelude::RngCore;
    let mut rng = crate::testing::rng(0xA7);
    let mut unit = || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
    let pi = std::f64::consts::PI;
    let mut worst = 0.0f64;
    for case in 0..25_000 {
        let theta: [f64; 4] = std::array::from_fn(|_| match case % 3 {
            0 => unit() * pi,
            1 => 1e-3 * 10f64.powf(-12.0 * unit()),
            _ => pi - 1e-3 * 10f64.powf(-12.0 * unit()),
        });
        let (y, x) = (theta.map(f64::sin), theta.map(f64::cos));
        let got = wide::f64x4::from(y).atan2(wide::f64x4::from(x)).to_array();
        for k in 0..4 {
            let want = y[k].atan2(x[k]);
            worst = worst.max((got[k] - want).abs() / (want.next_up() - want));
        }
    }
    assert!(worst <= 2.0, "{worst} ulps");
    let ends =
        wide::f64x4::from([0.0, 0.0, 1.0, 1e-300]).atan2(wide::f64x4::from([1.0, -1.0, 0.0, -1.0]));
    assert_eq!(ends.to_array(), [0.0, pi, pi / 2.0, pi]);
}

/// A segment of segment-level forces inside the pressure limits, no component zero (the
/// coupling has a kink there).
pub(super) fn bent_state(ctl: &TaskSpaceController) -> ControllerState {
    let mut state = ctl.state();
    let components = [
        [6.0e4, 2.0e4, 1.5e4],
        [-3.0e4, 4.0e4, 2.0e4],
        [2.5e4, -1.5e4, 1.0e4],
        [-2.0e4, -2.5e4, 2.5e4],
    ];
    for (i, c) in components.iter().enumerate() {
        let p = Actuation::chambers_from_components(*c);
        state.pressures[i] = p;
        state.torques[i] = ctl.actuation().torque(p);
    }
    state
}

/// One tick with kp = 0 and a target velocity `v`: the tip of the linear plant moves by
/// `v dt` (to 0.5 % of the step) along x, y and z, wherever the model is the plant's: PUJ in
/// both parametrizations, and the PCC baseline on the torsion-free plant, whose segments are
/// exact circular arcs (the paper's joints are not: on that plant the baseline is ≈ 1 % off,
/// its model error). Leaving out the axial force of the bending pressures moves the tip along
/// z by ≈ 20 % too little.
#[test]
fn one_tick_of_feed_forward_moves_the_tip_by_v_dt() {
    let cases = [
        (ControlModel::Puj, Parametrization::Paper),
        (ControlModel::Puj, Parametrization::TorsionFree),
        (ControlModel::Pcc, Parametrization::TorsionFree),
    ];
    for (model, p) in cases {
        let mut c = config(Task::Position, model, p);
        c.controller.kp = 0.0;
        c.controller.effort_relaxation = 0.0;
        let miss = feed_forward_miss(&c, &mut LinearPlant::new(&c));
        assert!(miss < 0.005, "{model:?} {p:?}: off by {miss} of v dt");
    }
}

/// The largest relative miss `|moved − v dt| / |v dt|` over the three axes of one tick of
/// `c`'s controller (kp = 0 expected) from a bent state of `plant`, with a target velocity
/// along each axis in turn and the target where the tip is.
fn feed_forward_miss(c: &Config, plant: &mut LinearPlant) -> f64 {
    let ctl = TaskSpaceController::from_config(c).unwrap();
    let state = bent_state(&ctl);
    let frames = plant.observe(&state.torques).to_vec();
    let tip = frames[4].translation.vector;
    let dt = 0.05;
    let mut worst = 0.0_f64;
    for axis in 0..3 {
        let mut v = Vector6::zeros();
        v[axis] = 0.01;
        let mut next = state.clone();
        let mut scratch = ctl.scratch();
        let target = Target::Position(tip);
        let info = ctl
            .update(&mut next, &mut scratch, &frames, &target, Some(&v), dt)
            .unwrap();
        assert!(!info.pressure_limited && !info.rate_limited, "{info:?}");
        let moved = plant.observe(&next.torques)[4].translation.vector - tip;
        let want = v.fixed_rows::<3>(0) * dt;
        worst = worst.max((moved - want).norm() / want.norm());
    }
    worst
}

/// The weight's coupling between segments (`controller.bending_coupling`): on a plant whose
/// bends are `(diag(k_θ) + C)⁻¹ τ`, one tick of feed-forward moves the tip by `v dt` (0.5 %)
/// for both models when the controller knows `C`, and misses by more than 5 % in some
/// direction when it does not (the plant's `C` is that of the paper arm, ≈ 10 % of `k_θ`).
#[test]
fn the_bending_coupling_is_the_plants() {
    for model in [ControlModel::Puj, ControlModel::Pcc] {
        let mut c = config(Task::Position, model, Parametrization::TorsionFree);
        c.controller.kp = 0.0;
        c.controller.effort_relaxation = 0.0;
        c.controller.bending_coupling = paper_like_coupling();
        c.validate().unwrap();
        let mut plant = LinearPlant::new(&c);
        let mut unaware = c.clone();
        unaware.controller.bending_coupling.clear();
        let worst = [
            feed_forward_miss(&c, &mut plant),
            feed_forward_miss(&unaware, &mut plant),
        ];
        assert!(worst[0] < 0.005, "{model:?} with the coupling: {worst:?}");
        assert!(worst[1] > 0.05, "{model:?} without it: {worst:?}");
    }
}

/// The lead of the held, lagged command (`pid::lead_s`) against its limits and against the
/// staircase it stands for: increments `δ` at every tick, each reaching the arm through a
/// first-order lag `τ_v`, are at the next tick behind their sum by as much as a ramp would
/// be `lead − dt/2` later (summed directly over 400 ticks, 1e-12).
#[test]
fn the_lead_is_that_of_a_held_command_through_a_first_order_lag() {
    let dt = 0.05;
    assert_eq!(pid::lead_s(dt, 0.0), 0.5 * dt);
    assert!((pid::lead_s(dt, 100.0) - 100.0).abs() < 1e-4);
    for tau in [0.005, 0.02, 0.05, 0.2] {
        let a = (-dt / tau).exp();
        // Σ_{m ≥ 1} a^m: how many increments the lag still owes at the next tick.
        let owed: f64 = (1..400).map(|m| a.powi(m)).sum();
        let lead = pid::lead_s(dt, tau);
        assert!(
            (lead - 0.5 * dt - owed * dt).abs() < 1e-12,
            "τ_v {tau}: lead {lead}, staircase {}",
            0.5 * dt + owed * dt
        );
    }
}

/// With a zero target velocity on this tick and the last, the timed feed-forward adds
/// nothing: the command is bit for bit the one without a velocity, and the one of
/// `feedforward_lead = false`.
#[test]
fn with_zero_reference_velocity_the_lead_adds_nothing() {
    for model in [ControlModel::Puj, ControlModel::Pcc] {
        let (led, unled, state, frames) =
            lead_pair(&config(Task::Position, model, Parametrization::Paper));
        let target = Target::Position(frames[4].translation.vector + Vector3::new(0.01, 0.0, 0.0));
        let zero = Vector6::zeros();
        let want = two_ticks(&unled, &state, &frames, &target, None);
        assert_eq!(
            two_ticks(&led, &state, &frames, &target, Some(&zero)),
            want,
            "{model:?}"
        );
        assert_eq!(
            two_ticks(&led, &state, &frames, &target, None),
            want,
            "{model:?}"
        );
    }
}

/// `c`'s controller with the timed feed-forward and without it (eq. (5) as printed), a bent
/// state of the linear plant and the frames the plant shows in it.
fn lead_pair(
    c: &Config,
) -> (
    TaskSpaceController,
    TaskSpaceController,
    ControllerState,
    Vec<Pose>,
) {
    let mut plain = c.clone();
    plain.controller.feedforward_lead = false;
    let led = TaskSpaceController::from_config(c).unwrap();
    let unled = TaskSpaceController::from_config(&plain).unwrap();
    let state = bent_state(&led);
    let frames = LinearPlant::new(c).observe(&state.torques).to_vec();
    (led, unled, state, frames)
}

/// The pressures after two ticks of `ctl` from `state` on the same `frames`, toward `target`
/// at target velocity `v`.
fn two_ticks(
    ctl: &TaskSpaceController,
    state: &ControllerState,
    frames: &[Pose],
    target: &Target,
    v: Option<&Vector6<f64>>,
) -> Vec<[f64; 4]> {
    let (mut s, mut scratch) = (state.clone(), ctl.scratch());
    for _ in 0..2 {
        ctl.update(&mut s, &mut scratch, frames, target, v, 0.05)
            .unwrap();
    }
    s.pressures
}

/// At a constant target velocity `v` the timed feed-forward is `v` itself (no acceleration),
/// and the error is taken against the reference `measurement_latency_s` earlier: the command
/// equals that of eq. (5) as printed given the target `p_ref − v L`.
#[test]
fn at_constant_velocity_the_error_is_taken_against_the_reference_when_measured() {
    let c = config(Task::Position, ControlModel::Puj, Parametrization::Paper);
    let (led, unled, state, frames) = lead_pair(&c);
    let p = frames[4].translation.vector + Vector3::new(0.004, -0.002, 0.001);
    let v = Vector6::new(0.03, 0.01, -0.02, 0.0, 0.0, 0.0);
    let shifted = p - v.fixed_rows::<3>(0) * c.controller.measurement_latency_s;
    let a = two_ticks(&led, &state, &frames, &Target::Position(p), Some(&v));
    let b = two_ticks(
        &unled,
        &state,
        &frames,
        &Target::Position(shifted),
        Some(&v),
    );
    for (x, y) in a.as_flattened().iter().zip(b.as_flattened()) {
        assert!((x - y).abs() < 1e-6, "{x} against {y} Pa");
    }
}

/// The point of the lead: a smooth reference tracked through the loop's own delays. The
/// plant is linear in the physical forces (the model is exact), its chambers follow the
/// command through a first-order lag of `actuation_lag_s` (exact between ticks) and it is
/// measured `measurement_latency_s` late. Tracking `A (1 − cos ωt)` along x, y and z at
/// 20 Hz, the timed feed-forward leaves a fifth of the error of eq. (5) as printed, for both
/// models.
#[test]
fn the_lead_tracks_a_smooth_reference_through_latency_and_valve_lag() {
    let (dt, lag, latency) = (0.05, 0.05, 0.01);
    let rms = |model: ControlModel, lead: bool, axis: usize| {
        let mut c = config(Task::Position, model, Parametrization::TorsionFree);
        c.controller.kp = 0.8;
        c.controller.feedforward_lead = lead;
        c.controller.actuation_lag_s = lag;
        c.controller.measurement_latency_s = latency;
        let ctl = TaskSpaceController::from_config(&c).unwrap();
        let mut plant = LinearPlant::new(&c);
        let mut state = bent_state(&ctl);
        let mut scratch = ctl.scratch();
        let act = ctl.actuation();
        let torques = |p: &[[f64; 4]]| p.iter().map(|p| act.torque(*p)).collect::<Vec<_>>();
        // The chambers' pressures, relaxing toward the command.
        let mut chambers = state.pressures.clone();
        let relax = |from: &[[f64; 4]], to: &[[f64; 4]], t: f64| {
            let a = (-t / lag).exp();
            let mix =
                |f: &[f64; 4], t: &[f64; 4]| std::array::from_fn(|k| t[k] + (f[k] - t[k]) * a);
            from.iter()
                .zip(to)
                .map(|(f, t)| mix(f, t))
                .collect::<Vec<_>>()
        };
        let start = plant.observe(&state.torques)[4].translation.vector;
        let (amp, w) = (0.015, 2.0 * std::f64::consts::PI * 0.3);
        let reference = |t: f64| {
            let mut r = start;
            r[axis] += amp * (1.0 - (w * t).cos());
            let mut v = Vector6::zeros();
            v[axis] = amp * w * (w * t).sin();
            (r, v)
        };
        let mut sum = 0.0;
        let mut count = 0;
        for k in 0..80 {
            let t = k as f64 * dt;
            // What the motion capture saw `latency` ago.
            let seen = relax(&chambers, &state.pressures, dt - latency);
            let seen = if k == 0 { chambers.clone() } else { seen };
            let frames = plant.observe(&torques(&seen)).to_vec();
            if k > 0 {
                chambers = relax(&chambers, &state.pressures, dt);
            }
            let (r, v) = reference(t);
            let info = ctl
                .update(
                    &mut state,
                    &mut scratch,
                    &frames,
                    &Target::Position(r),
                    Some(&v),
                    dt,
                )
                .unwrap();
            assert!(!info.pressure_limited && !info.rate_limited, "{info:?}");
            // The tip when the next tick starts, against the reference then.
            let next = relax(&chambers, &state.pressures, dt);
            let tip = plant.observe(&torques(&next))[4].translation.vector;
            if k >= 20 {
                sum += (tip - reference(t + dt).0).norm_squared();
                count += 1;
            }
        }
        (sum / count as f64).sqrt()
    };
    for model in [ControlModel::Puj, ControlModel::Pcc] {
        for axis in 0..3 {
            let (led, unled) = (rms(model, true, axis), rms(model, false, axis));
            assert!(
                led < 0.2 * unled,
                "{model:?} axis {axis}: {:.3} mm led, {:.3} mm as printed",
                led * 1e3,
                unled * 1e3
            );
        }
    }
}

/// The tip of one segment whose curvature varies linearly along it, `κ(s) = κ0 + κ1 (s − L/2)`
/// in the x–z plane, by the trapezoid rule over 4000 steps: `(x, z)` and the tip angle.
fn linear_curvature_tip(l: f64, k0: f64, k1: f64) -> (f64, f64, f64) {
    let n = 4000;
    let phi = |s: f64| k0 * s + k1 * (0.5 * s * s - 0.5 * l * s);
    let (mut x, mut z) = (0.0, 0.0);
    for k in 0..n {
        let (a, b) = (l * k as f64 / n as f64, l * (k + 1) as f64 / n as f64);
        x += 0.5 * (b - a) * (phi(a).sin() + phi(b).sin());
        z += 0.5 * (b - a) * (phi(a).cos() + phi(b).cos());
    }
    (x, z, phi(l))
}

/// The actuation adds uniform curvature (the chambers' moment is the same all along a
/// segment), and the controller's bend columns of a PUJ segment with a split turn it about
/// its middle (`model::turn_about_the_middle`). Against an independent form: a segment of
/// linearly varying curvature, integrated numerically, fitted with the PUJ joints exactly,
/// and bent by a uniform `δκ` at constant length. The bend column (with the change of
/// `d1 + d2` that keeps the arc length) predicts the tip's motion to within 1.2 % of it,
/// and closer than a turn about the joint does: 4–10× up to 0.5 rad of bend, 2.4× at 0.8 rad
/// (the correction is first order in the bend; splits of 2–11 mm, both parametrizations: the
/// bend is planar).
#[test]
fn a_bend_of_the_actuation_turns_a_split_segment_about_its_middle() {
    let l = 0.15;
    for p in [Parametrization::Paper, Parametrization::TorsionFree] {
        let c = Config::with_segments(1, p).unwrap();
        let arm = crate::kinematics::Arm::from_config(&c).unwrap();
        for (theta, k1) in [(0.2, 2.0), (0.2, -2.0), (0.5, 3.0), (0.8, -3.0), (0.3, 6.0)] {
            let k0 = theta / l;
            let (x, z, t) = linear_curvature_tip(l, k0, k1);
            // The PUJ joints through that tip: d1 e_z + d2 (sin t, 0, cos t).
            let d2 = x / t.sin();
            let d1 = z - d2 * t.cos();
            let q = [d1, t, 0.0, d2];
            let h = 1e-6;
            let (x2, z2, _) = linear_curvature_tip(l, k0 + h / l, k1);
            let truth = Vector3::new(x2 - x, 0.0, z2 - z) / h;
            // Constant arc length: Δ(d1 + d2) = −(d1 + d2) g'(θ)/g(θ) Δθ, g = (θ/2)cot(θ/2).
            let g = |t: f64| 0.5 * t / (0.5 * t).tan();
            let dg = (g(t + 1e-6) - g(t - 1e-6)) / 2e-6;
            let dsum = -(d1 + d2) * dg / g(t);
            let mut data = arm.data();
            let (mut twisted, mut trig) = (Vec::new(), vec![CachedTrig::default()]);
            arm.jacobian_at(&q, &mut data, &mut twisted, &mut trig)
                .unwrap();
            let j = &data.jacobian;
            let col = |c: usize| j.fixed_view::<3, 1>(0, c).into_owned();
            let middle = col(1) + (col(0) + col(3)) * (0.5 * dsum);
            // The joint's own turn: the middle's minus its correction ω × (s/2) e_z.
            let w = j.fixed_view::<3, 1>(3, 1).into_owned();
            let joint = middle - w.cross(&(Vector3::z() * (0.5 * (d1 - d2))));
            let (em, ej) = ((middle - truth).norm(), (joint - truth).norm());
            assert!(
                em < 0.012 * truth.norm() && em < ej / 2.0,
                "{p:?} θ {t:.2}, split {:.1} mm: middle {em:.2e}, joint {ej:.2e}, |δp| {:.2e}",
                (d1 - d2) * 1e3,
                truth.norm()
            );
        }
    }
}

/// Turned about its middle, a straight segment's bend columns do not depend on how its length
/// is split between `d1` and `d2` (which its frames cannot tell: the estimate's split there is
/// the noise's), while turned about the joint (`Arm::jacobian`) they move with it by `s/2`.
/// 300 seeded arms, the straight segment anywhere in the chain, both parametrizations.
#[test]
fn a_straight_segments_columns_do_not_depend_on_its_split() {
    for p in [Parametrization::Paper, Parametrization::TorsionFree] {
        let c = Config::with_segments(4, p).unwrap();
        let arm = crate::kinematics::Arm::from_config(&c).unwrap();
        let seg = (0.06..0.09f64, -0.8..0.8f64, -0.8..0.8f64, 0.06..0.09f64);
        let arms = (prop::array::uniform4(seg), 0..4usize, 0.005..0.03f64);
        runner(300, 43)
            .run(&arms, |(segs, straight, split)| {
                // The straight segment's two bend columns, turned and about the joint.
                let columns = |s: f64| {
                    let mut q: Vec<f64> = segs.iter().flat_map(|g| [g.0, g.1, g.2, g.3]).collect();
                    let l = q[4 * straight] + q[4 * straight + 3];
                    q[4 * straight..4 * straight + 4].copy_from_slice(&[
                        0.5 * (l + s),
                        0.0,
                        0.0,
                        0.5 * (l - s),
                    ]);
                    let mut data = arm.data();
                    let (mut twisted, mut trig) = (Vec::new(), vec![CachedTrig::default(); 4]);
                    arm.jacobian_at(&q, &mut data, &mut twisted, &mut trig)
                        .unwrap();
                    let cols = 4 * straight + 1..4 * straight + 3;
                    let turned = data.jacobian.columns(cols.start, 2).into_owned();
                    arm.jacobian(&q, &mut data).unwrap();
                    (turned, data.jacobian.columns(cols.start, 2).into_owned())
                };
                let ((a, joint_a), (b, joint_b)) = (columns(0.0), columns(split));
                prop_assert!((&a - &b).amax() < 1e-12, "{a} vs {b}");
                prop_assert!((joint_a - joint_b).norm() > 0.7 * split);
                Ok(())
            })
            .unwrap();
    }
}
