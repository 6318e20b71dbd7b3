//! Tests of the model's feed-forward: what one tick's `K Δq` does to the arm. The axial force
//! of the bending pressures (eq. (7) leaves it out) and PUJ's arc length are checked against
//! independent forms (the PCC arc converted to PUJ joints), and one tick with a target velocity
//! and no feedback moves the tip of a plant that is linear in the physical forces by `v dt`,
//! in every direction, for both models.

use super::model::ControlKinematics;
use super::tests::{LinearPlant, config};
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
        let ctl = TaskSpaceController::from_config(&c).unwrap();
        let mut plant = LinearPlant::new(&c);
        let state = bent_state(&ctl);
        let frames = plant.observe(&state.torques).to_vec();
        let tip = frames[4].translation.vector;
        let dt = 0.05;
        for axis in 0..3 {
            let mut v = Vector6::zeros();
            v[axis] = 0.01;
            let mut next = state.clone();
            let mut scratch = ctl.scratch();
            let info = ctl
                .update(
                    &mut next,
                    &mut scratch,
                    &frames,
                    &Target::Position(tip),
                    Some(&v),
                    dt,
                )
                .unwrap();
            assert!(!info.pressure_limited && !info.rate_limited, "{info:?}");
            let moved = plant.observe(&next.torques)[4].translation.vector - tip;
            let want = v.fixed_rows::<3>(0) * dt;
            assert!(
                (moved - want).norm() < 0.005 * want.norm(),
                "{model:?} {p:?} axis {axis}: moved {moved:?} for {want:?}"
            );
        }
    }
}
