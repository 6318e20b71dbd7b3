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
fn bent_state(ctl: &TaskSpaceController) -> ControllerState {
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

/// `c`'s feed-forward notch at `f` Hz and width `zeta`, at 20 Hz.
/// With `kp = 0` the loop does not move the mode, so the notch sits on `f` itself.
fn notch(f: f64, zeta: f64) -> pid::Notch {
    let mut c = config(Task::Position, ControlModel::Puj, Parametrization::Paper).controller;
    (c.rate_hz, c.feedforward_notch_hz, c.feedforward_notch_width) = (20.0, f, zeta);
    c.kp = 0.0;
    pid::Notch::new(&c).unwrap()
}

/// The notch's steady response to `x_k = sin(Ω k T)` on every row, after 2000 ticks: its gain
/// and phase (rad), from the least-squares fit `y ≈ s sin + c cos` over the next 2000 ticks.
fn notch_response(n: &pid::Notch, f_in: f64) -> (f64, f64) {
    let (dt, w) = (0.05, std::f64::consts::TAU * f_in);
    let mut m = [Vector6::zeros(); 4];
    let (mut normal, mut rhs) = (nalgebra::Matrix2::zeros(), nalgebra::Vector2::zeros());
    for k in 0..4000 {
        let (sin, cos) = (w * k as f64 * dt).sin_cos();
        let (y, next) = n.step(&Vector6::repeat(sin), &m, k == 0);
        m = next;
        if k >= 2000 {
            let basis = nalgebra::Vector2::new(sin, cos);
            normal += basis * basis.transpose();
            rhs += basis * y[3];
        }
    }
    let sc = normal.lu().solve(&rhs).unwrap();
    (sc[0].hypot(sc[1]), sc[1].atan2(sc[0]))
}

/// The notch is the analog `(s² + ω²)/(s² + 2ζ_w ω s + ω²)` through the bilinear map, which
/// takes the digital frequency Ω to `ω tan(ΩT/2)/tan(ωT/2)`: its steady gain and phase on
/// sines at 20 Hz equal the analog prototype's at the mapped frequency (1e-6), it takes out
/// its own frequency (1e-9 of the input) and passes a constant from the first tick, exactly.
#[test]
fn the_notch_is_the_analog_notch_through_the_bilinear_map() {
    let dt = 0.05;
    for (f, zeta) in [(1.55, 0.2), (0.7, 0.05), (3.0, 1.0), (9.0, 0.3)] {
        let n = notch(f, zeta);
        let w = std::f64::consts::TAU * f;
        for f_in in [0.05, 0.3, 1.0, 0.8 * f, f, 1.25 * f, 6.0] {
            let wa = w * (std::f64::consts::PI * f_in * dt).tan() / (0.5 * w * dt).tan();
            let (re, im) = (w * w - wa * wa, 2.0 * zeta * w * wa);
            let (gain, phase) = notch_response(&n, f_in);
            let want_gain = re.abs() / re.hypot(im);
            assert!(
                (gain - want_gain).abs() < 1e-6,
                "f {f} ζ {zeta} at {f_in} Hz: gain {gain}, analog {want_gain}"
            );
            if want_gain > 1e-3 {
                let want_phase = -im.atan2(re) + if re < 0.0 { std::f64::consts::PI } else { 0.0 };
                let d = (phase - want_phase + std::f64::consts::PI)
                    .rem_euclid(std::f64::consts::TAU)
                    - std::f64::consts::PI;
                assert!(
                    d.abs() < 1e-6,
                    "f {f} ζ {zeta} at {f_in} Hz: phase {phase}, analog {want_phase}"
                );
            }
        }
        assert!(
            notch_response(&n, f).0 < 1e-9,
            "f {f}: its own frequency passes"
        );
        let x = Vector6::new(0.1, -0.2, 0.3, 0.0, 0.01, -0.02);
        let (mut y, mut m) = n.step(&x, &[Vector6::zeros(); 4], true);
        for _ in 0..50 {
            assert!(
                (y - x).amax() < 1e-15,
                "f {f}: a constant is not passed: {y} for {x}"
            );
            (y, m) = n.step(&x, &m, false);
        }
    }
}

/// `Notch::delay_s` is the notch's lag on a ramp: after the transient, a ramp comes out
/// `delay_s` late (1e-9 s). That is the analog notch's `2ζ_w/ω` times the bilinear map's
/// slope at rest, `(ωT/2)/tan(ωT/2)`: `ζ_w T/tan(ωT/2)` (1e-12 s).
#[test]
fn the_notch_delay_is_its_lag_on_a_ramp() {
    let dt = 0.05;
    for (f, zeta) in [(1.55, 0.2), (0.7, 0.05), (3.0, 1.0)] {
        let n = notch(f, zeta);
        let mut m = [Vector6::zeros(); 4];
        let mut lag = 0.0;
        for k in 0..3000 {
            let t = k as f64 * dt;
            let (y, next) = n.step(&Vector6::repeat(t), &m, k == 0);
            m = next;
            lag = t - y[0];
        }
        assert!(
            (lag - n.delay_s).abs() < 1e-9,
            "f {f} ζ {zeta}: lag {lag} s, delay_s {}",
            n.delay_s
        );
        let mapped = zeta * dt / (0.5 * std::f64::consts::TAU * f * dt).tan();
        assert!(
            (n.delay_s - mapped).abs() < 1e-12,
            "f {f}: {} against {mapped}",
            n.delay_s
        );
    }
}

/// What the notch passes is not late: on a reference whose velocity ramps (constant
/// acceleration, well below the mode), the controller with the notch commands, tick for tick
/// once the notch has settled, the pressures of the one without it (1e-6 of a tick's change).
#[test]
fn the_notched_feed_forward_is_on_time_below_the_mode() {
    let c = config(Task::Position, ControlModel::Puj, Parametrization::Paper);
    let mut off = c.clone();
    off.controller.feedforward_notch_hz = 0.0;
    let mut on = c.clone();
    on.controller.feedforward_notch_hz = 1.55;
    let run = |c: &Config| {
        let ctl = TaskSpaceController::from_config(c).unwrap();
        let state = bent_state(&ctl);
        let frames = LinearPlant::new(c).observe(&state.torques).to_vec();
        let target = Target::Position(frames[4].translation.vector);
        let (mut s, mut scratch) = (state, ctl.scratch());
        let mut steps = Vec::new();
        for k in 0..200 {
            let v = Vector6::new(1e-4, -5e-5, 2e-5, 0.0, 0.0, 0.0) * (k as f64 * 0.05);
            let before = s.pressures.clone();
            ctl.update(&mut s, &mut scratch, &frames, &target, Some(&v), 0.05)
                .unwrap();
            let step: Vec<f64> = s
                .pressures
                .as_flattened()
                .iter()
                .zip(before.as_flattened())
                .map(|(a, b)| a - b)
                .collect();
            steps.push(step);
        }
        steps
    };
    let (a, b) = (run(&on), run(&off));
    for k in 160..200 {
        let scale = b[k].iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let d = a[k]
            .iter()
            .zip(&b[k])
            .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
        assert!(
            scale > 1.0,
            "tick {k}: the reference moves the command ({scale} Pa)"
        );
        assert!(d < 1e-6 * scale, "tick {k}: {d} Pa apart of {scale} Pa");
    }
}

/// For any rate, mode below Nyquist and width (seeded): the notch is at rest on a constant, takes
/// out a sine at its own frequency once its transient has died (1e-8 of the input), and lags a
/// ramp by `delay_s = ζ_w T/tan(ωT/2)` (1e-9 of the period).
#[test]
fn the_notch_holds_its_design_at_any_rate() {
    let designs = (5.0..1000.0f64, 0.02..0.45f64, 0.05..2.0f64);
    runner(48, 47)
        .run(&designs, |(rate, fraction, zeta)| {
            let f = fraction * rate;
            let mut c =
                config(Task::Position, ControlModel::Puj, Parametrization::Paper).controller;
            (c.rate_hz, c.feedforward_notch_hz, c.feedforward_notch_width) = (rate, f, zeta);
            c.kp = 0.0; // the notch on `f` itself (the loop's shift: the next test)
            let n = pid::Notch::new(&c).unwrap();
            let (t, w) = (1.0 / rate, std::f64::consts::TAU * f);
            // The analog poles `s = ω(−ζ_w ± √(ζ_w² − 1))` land on `z = (k + s)/(k − s)`; the
            // transient dies by the larger |z| per tick: 30 of its time constants.
            let k = w / (0.5 * w * t).tan();
            let root = nalgebra::Complex::new(zeta * zeta - 1.0, 0.0).sqrt();
            let radius = [1.0, -1.0]
                .map(|sign| {
                    let s = (root * sign - zeta) * w;
                    ((s + k) / (-s + k)).norm()
                })
                .into_iter()
                .fold(0.0f64, f64::max);
            let settle = (30.0 / -radius.ln()).ceil() as usize;
            let (mut m, mut worst) = ([Vector6::zeros(); 4], 0.0f64);
            for k in 0..settle + 200 {
                let x = Vector6::repeat((w * k as f64 * t).sin());
                let (y, next) = n.step(&x, &m, k == 0);
                m = next;
                if k >= settle {
                    worst = worst.max(y[0].abs());
                }
            }
            prop_assert!(worst < 1e-8, "rate {rate} f {f} ζ {zeta}: {worst} passes");
            let mut m = [Vector6::zeros(); 4];
            let mut lag = 0.0;
            for k in 0..settle + 10 {
                let (y, next) = n.step(&Vector6::repeat(k as f64 * t), &m, k == 0);
                m = next;
                lag = k as f64 * t - y[0];
            }
            let want = zeta * t / (0.5 * w * t).tan();
            prop_assert!(
                (lag - want).abs() < 1e-9 * t,
                "rate {rate} f {f} ζ {zeta}: lag {lag}, {want}"
            );
            prop_assert!((n.delay_s - want).abs() < 1e-9 * t);
            Ok(())
        })
        .unwrap();
}

/// The steady amplitude of `x` in a loop that integrates its error at `kp` into a command
/// (held over the period `t`, acting through a first-order lag `lag`) that drives a mode
/// `ẍ + 2ζω ẋ + ω² x = ω² a`, measured `latency` late, when the reference is `sin(w_in t)`:
/// by the least-squares fit of a sine and a cosine over the last 40 s of 100 (RK4, 100 steps
/// per period).
fn closed_loop_gain(
    mode: (f64, f64),
    kp: f64,
    (latency, t, lag): (f64, f64, f64),
    w_in: f64,
) -> f64 {
    let (w, zeta) = mode;
    let h = t / 100.0;
    let deriv = |s: [f64; 3], c: f64| {
        [
            s[1],
            w * w * (s[2] - s[0]) - 2.0 * zeta * w * s[1],
            (c - s[2]) / lag,
        ]
    };
    let (mut s, mut c) = ([0.0f64; 3], 0.0);
    let delay = (latency / h).round() as usize;
    let mut past = std::collections::VecDeque::from(vec![0.0; delay + 1]);
    let (mut normal, mut rhs) = (nalgebra::Matrix2::zeros(), nalgebra::Vector2::zeros());
    let steps = (100.0 / h) as usize;
    for i in 0..steps {
        if i % 100 == 0 {
            let r = (w_in * i as f64 * h).sin();
            c += kp * (r - past[0]) * t;
        }
        let k1 = deriv(s, c);
        let at = |k: [f64; 3], f: f64| std::array::from_fn(|j| s[j] + f * h * k[j]);
        let k2 = deriv(at(k1, 0.5), c);
        let k3 = deriv(at(k2, 0.5), c);
        let k4 = deriv(at(k3, 1.0), c);
        s = std::array::from_fn(|j| s[j] + h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]));
        past.pop_front();
        past.push_back(s[0]);
        let time = (i + 1) as f64 * h;
        if time > 60.0 {
            let basis = nalgebra::Vector2::new((w_in * time).sin(), (w_in * time).cos());
            normal += basis * basis.transpose();
            rhs += basis * s[0];
        }
    }
    normal.lu().solve(&rhs).unwrap().norm()
}

/// The notch sits where the loop rings ([`pid::ringing_rad_s`]): on a lightly damped mode
/// behind the loop's latency, held command and valve lag, the closed loop's resonance (the peak
/// of the tip's response to a sine, found on a 0.1 % grid) lies within 1 % of it (the first
/// order leaves 0.5 %), while the open-loop mode is 2–6 % away.
#[test]
fn the_notch_sits_where_the_loop_rings() {
    let delays = (0.01, 0.05, 0.05);
    for (f, zeta, kp) in [(1.60, 0.045, 0.8), (1.55, 0.09, 1.6), (1.23, 0.04, 0.6)] {
        let mut c = config(Task::Position, ControlModel::Puj, Parametrization::Paper).controller;
        (c.rate_hz, c.kp, c.feedforward_notch_hz) = (20.0, kp, f);
        (c.measurement_latency_s, c.actuation_lag_s) = (delays.0, delays.2);
        let w = std::f64::consts::TAU * f;
        let want = pid::ringing_rad_s(&c);
        let mode = (w, zeta);
        let peak = (0..=120)
            .map(|i| w * (0.90 + 0.001 * i as f64))
            .map(|w_in| (w_in, closed_loop_gain(mode, kp, delays, w_in)))
            .fold((0.0, 0.0), |best, x| if x.1 > best.1 { x } else { best });
        assert!(
            (peak.0 / want - 1.0).abs() < 0.01,
            "f {f} ζ {zeta} kp {kp}: the loop peaks at {:.4} rad/s, the notch at {want:.4}",
            peak.0
        );
        let off = want / w - 1.0;
        assert!(
            (-0.06..-0.02).contains(&off),
            "f {f}: the loop moves the mode by {off:.4}"
        );
    }
}
