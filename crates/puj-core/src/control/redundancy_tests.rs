//! Tests of the redundancy resolution and the prediction: the solve's effort metric and idle
//! direction, the effort relaxation (a null-space projection, toward less effort), laps
//! without drift, the prediction of the configuration, and that the model is the only thing
//! `controller.model` changes.

use super::model::{ControlKinematics, Model};
use super::tests::{LinearPlant, config, holding, on_circle, reachable};
use super::*;
use crate::config::Parametrization;
use crate::kinematics::CachedTrig;
use crate::testing::runner;
use proptest::prelude::*;

/// The mean chamber pressure (Pa) of a command.
fn mean_pressure(state: &ControllerState) -> f64 {
    state.pressures.as_flattened().iter().sum::<f64>() / (4.0 * state.pressures.len() as f64)
}

/// Three laps of a circle (radius 40 mm, 8 s a lap, with its velocity as feed-forward) around
/// a reachable tip on the linear plant, from rest. Returns the mean chamber pressure of each
/// lap and the commands at the end of each lap (the same point of the circle).
fn laps(ctl: &TaskSpaceController, plant: &mut LinearPlant) -> ([f64; 3], [ControllerState; 3]) {
    let centre = reachable(plant, ctl).translation.vector;
    let (period, dt, radius) = (8.0, 0.05, 0.04);
    let per_lap = (period / dt) as usize;
    let mut state = ctl.state();
    let mut scratch = ctl.scratch();
    let mut means = [0.0; 3];
    let mut ends = [ctl.state(), ctl.state(), ctl.state()];
    // Reach the circle's start first, then go round.
    let start = centre + Vector3::new(radius, 0.0, 0.0);
    for _ in 0..200 {
        let frames = plant.observe(&state.torques).to_vec();
        ctl.update(
            &mut state,
            &mut scratch,
            &frames,
            &Target::Position(start),
            None,
            dt,
        )
        .unwrap();
    }
    for (lap, (mean, end)) in means.iter_mut().zip(&mut ends).enumerate() {
        for k in 0..per_lap {
            let t = ((lap * per_lap + k + 1) as f64) * dt;
            let (target, v) = on_circle(centre, radius, period, t);
            let frames = plant.observe(&state.torques).to_vec();
            ctl.update(&mut state, &mut scratch, &frames, &target, Some(&v), dt)
                .unwrap();
            *mean += mean_pressure(&state) / per_lap as f64;
        }
        *end = state.clone();
    }
    (means, ends)
}

/// On the linear plant, three laps of a circle with both laws: with the effort relaxation
/// (the default) the mean chamber pressure of lap 3 is within 10 % of lap 1's and the command
/// at the end of lap 3 is the one at the end of lap 2 (the configuration is a function of the
/// target); without it the arm keeps drifting: the end-of-lap commands still move by more.
#[test]
fn laps_leave_no_drift_on_the_linear_plant() {
    for model in [ControlModel::Puj, ControlModel::Pcc] {
        let mut c = config(Task::Position, model, Parametrization::Paper);
        c.controller.kp = 0.8;
        let ctl = TaskSpaceController::from_config(&c).unwrap();
        c.controller.effort_relaxation = 0.0;
        let free = TaskSpaceController::from_config(&c).unwrap();
        let mut plant = LinearPlant::new(&c);
        let (means, ends) = laps(&ctl, &mut plant);
        let (_, free_ends) = laps(&free, &mut plant);
        let change = |e: &[ControllerState; 3]| -> f64 {
            e[2].pressures
                .as_flattened()
                .iter()
                .zip(e[1].pressures.as_flattened())
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max)
        };
        assert!(
            (means[2] / means[0] - 1.0).abs() < 0.1,
            "{model:?}: lap means {means:?}"
        );
        let (relaxed, drifting) = (change(&ends), change(&free_ends));
        assert!(relaxed < 500.0, "{model:?}: lap 2 → 3 moved {relaxed} Pa");
        assert!(
            drifting > 2.0 * relaxed,
            "{model:?}: without relaxation {drifting} Pa, with {relaxed} Pa"
        );
    }
}

/// The solve never asks for the split `d1 − d2` of a PUJ segment (no pressure moves it): the
/// idle component of every segment's step is zero, on random admissible commands and
/// targets, off and on the limits.
#[test]
fn the_puj_step_has_no_idle_component() {
    let c = config(Task::Position, ControlModel::Puj, Parametrization::Paper);
    let ctl = TaskSpaceController::from_config(&c).unwrap();
    let pressures = prop::collection::vec(prop::array::uniform4(0.0..2.0e5f64), 4);
    let offset = prop::array::uniform3(-0.1..0.1f64);
    let mut r = runner(300, 31);
    r.run(&(pressures, offset), |(p, off)| {
        let mut plant = LinearPlant::new(&c);
        let state = holding(&ctl, &p);
        let frames = plant.observe(&state.torques).to_vec();
        let target = Target::Position(frames[4].translation.vector + Vector3::from(off));
        let mut scratch = ctl.scratch();
        let mut next = ctl.state();
        let input = TickInput {
            frames: &frames,
            target: &target,
            target_velocity: None,
            dt: 0.05,
        };
        if ctl.step(&state, &mut next, &mut scratch, &input).is_err() {
            return Ok(());
        }
        let size = scratch.dq.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for seg in scratch.dq.chunks_exact(4) {
            prop_assert!((seg[0] - seg[3]).abs() <= 1e-12 * size.max(1e-9), "{seg:?}");
        }
        Ok(())
    })
    .unwrap();
}

/// The solve's column scale is the pressure of a unit bend over that of a unit step of the
/// column, by hand, on straight segments at rest (where `L = d1 + d2` and no bending pressure
/// couples into the axial force): PUJ's bends 1 (equal stiffness in every segment), each
/// elongation column `w_bend / (√2 · k_d / (4 s))` (it moves along `(1, 0, 0, 1)/√2`); the PCC
/// bend direction of a straight segment is capped at 10³.
#[test]
fn effort_scale_by_hand() {
    for model in [ControlModel::Puj, ControlModel::Pcc] {
        let c = config(Task::Position, model, Parametrization::Paper);
        let ctl = TaskSpaceController::from_config(&c).unwrap();
        let a = ctl.actuation();
        let [k1, _, kd] = c.controller.stiffness_per_segment(4)[0];
        let bend = a.components_from_torque([k1, 0.0, 0.0])[0];
        let axial = a.components_from_torque([0.0, 0.0, kd])[2];
        let mut s = ctl.scratch();
        let (q, scale) = match &ctl.model {
            Model::Puj(m) => {
                let q = [0.075, 0.0, 0.0, 0.075].repeat(4);
                let mut rates = [[Vector3::zeros(); 4]; 4];
                m.rate_columns(&q, &mut [CachedTrig::default(); 4], &mut rates);
                ctl.effort_scale(m, &[Default::default(); 4], &rates, &mut s.scale);
                (q, s.scale.clone())
            }
            Model::Pcc(m) => {
                let q = [0.3, 0.0, 0.15].repeat(4);
                let mut rates = [[Vector3::zeros(); 4]; 4];
                m.rate_columns(&q, &mut [CachedTrig::default(); 4], &mut rates);
                ctl.effort_scale(m, &[Default::default(); 4], &rates, &mut s.scale);
                (q, s.scale.clone())
            }
        };
        let want: Vec<f64> = match model {
            ControlModel::Puj => [
                bend / (std::f64::consts::SQRT_2 * axial),
                1.0,
                1.0,
                bend / (std::f64::consts::SQRT_2 * axial),
            ]
            .repeat(4),
            ControlModel::Pcc => [1e3, 1.0, bend / axial].repeat(4),
        };
        for (g, w) in scale.iter().zip(&want) {
            assert!(
                (g - w).abs() <= 1e-12 * w,
                "{model:?} at {q:?}: {scale:?} vs {want:?}"
            );
        }
    }
}

/// The prediction carries the configuration along its last change by
/// `f = (latency + lag)/dt + 1` periods: PUJ's `(θ1, θ2, d1 + d2)` linearly, with the split
/// `d1 − d2` kept as measured, not extrapolated; PCC's bend vector linearly, also through
/// straight (where `φ` turns by π).
#[test]
fn extrapolation_by_model() {
    let c = config(Task::Position, ControlModel::Puj, Parametrization::Paper);
    let arm = crate::kinematics::Arm::from_config(&c).unwrap();
    let (now, before) = ([0.08, 0.2, -0.1, 0.06], [0.07, 0.1, -0.1, 0.09]);
    let mut out = [0.0f64; 4];
    // d1 + d2 went 0.16 → 0.14: two periods ahead it is 0.10; θ1 0.1 → 0.2 → 0.4. The split
    // went −0.02 → 0.02 and stays 0.02.
    arm.extrapolate(&now, &before, 2.0, &mut out);
    let want = [0.06, 0.4, -0.1, 0.04];
    for (g, w) in out.iter().zip(want) {
        assert!((g - w).abs() < 1e-15, "{out:?} vs {want:?}");
    }
    let pcc = crate::pcc::PccArm::from_config(&c).unwrap();
    // ψ (cos φ, sin φ): (0.1, 0) now, (0.3, 0) before: two steps ahead is (−0.3, 0): φ = π.
    let mut out = [0.0f64; 3];
    let now = [0.0, 0.1, 0.15];
    pcc.extrapolate(&now, &[0.0, 0.3, 0.14], 2.0, &mut out);
    assert!(
        (out[0].abs() - std::f64::consts::PI).abs() < 1e-12,
        "{out:?}"
    );
    assert!(
        (out[1] - 0.3).abs() < 1e-12 && (out[2] - 0.17).abs() < 1e-12,
        "{out:?}"
    );
}

/// On an arm at rest (the same frames every tick) the prediction adds nothing: controllers
/// with a long and a zero horizon give the same commands bit for bit, and a zero target
/// velocity is no velocity. On a moving arm the horizons differ (the test can fail).
#[test]
fn a_resting_arm_is_not_extrapolated() {
    let mut c = config(Task::Position, ControlModel::Puj, Parametrization::Paper);
    let long = TaskSpaceController::from_config(&c).unwrap();
    c.controller.measurement_latency_s = 0.0;
    c.controller.actuation_lag_s = 0.0;
    let short = TaskSpaceController::from_config(&c).unwrap();
    let mut plant = LinearPlant::new(&c);
    let goal = reachable(&mut plant, &long);
    let target = Target::Position(goal.translation.vector + Vector3::new(0.02, 0.0, 0.0));
    let frames = plant.observe(&[[20.0, -10.0, 100.0]; 4]).to_vec();
    let zero = Vector6::zeros();
    let (mut a, mut b) = (long.state(), short.state());
    let (mut xa, mut xb) = (long.scratch(), short.scratch());
    for _ in 0..20 {
        long.update(&mut a, &mut xa, &frames, &target, None, 0.05)
            .unwrap();
        short
            .update(&mut b, &mut xb, &frames, &target, Some(&zero), 0.05)
            .unwrap();
        assert_eq!(a.pressures, b.pressures);
    }
    // Moving: the plant follows the commands.
    let (mut a, mut b) = (long.state(), short.state());
    let mut differ = false;
    for _ in 0..20 {
        let fa = plant.observe(&a.torques).to_vec();
        long.update(&mut a, &mut xa, &fa, &target, None, 0.05)
            .unwrap();
        let fb = plant.observe(&b.torques).to_vec();
        short
            .update(&mut b, &mut xb, &fb, &target, None, 0.05)
            .unwrap();
        differ |= a.pressures != b.pressures;
    }
    assert!(differ);
}

/// `controller.model` changes the model and nothing else: the settings, stiffness, actuation,
/// estimator and effort unit of the two laws are the same.
#[test]
fn switching_the_model_changes_only_the_model() {
    let c = Config::paper_arm();
    let mut b = c.clone();
    b.controller.model = ControlModel::Pcc;
    let (puj, pcc) = (
        TaskSpaceController::from_config(&c).unwrap(),
        TaskSpaceController::from_config(&b).unwrap(),
    );
    assert!(matches!(puj.model, Model::Puj(_)) && matches!(pcc.model, Model::Pcc(_)));
    let mut settings = pcc.config().clone();
    settings.model = ControlModel::Puj;
    assert_eq!(&settings, puj.config());
    assert_eq!(puj.actuation(), pcc.actuation());
    assert_eq!(puj.estimator(), pcc.estimator());
    assert_eq!(puj.stiffness, pcc.stiffness);
    assert_eq!(puj.bend_effort, pcc.bend_effort);
    assert_eq!(
        (puj.dls.damping, puj.dls.singular_threshold),
        (pcc.dls.damping, pcc.dls.singular_threshold)
    );
    assert_eq!(puj.orientation_scale, pcc.orientation_scale);
}

/// `Σ τ_y²/k_θ1 + τ_x²/k_θ2` (J): the bending effort a command holds.
fn bending_energy(ctl: &TaskSpaceController, state: &ControllerState) -> f64 {
    state
        .torques
        .iter()
        .zip(&ctl.stiffness)
        .map(|(t, k)| t[0] * t[0] / k[0] + t[1] * t[1] / k[1])
        .sum()
}

/// `I − J⁺J` of the active rows by SVD (nalgebra's general pseudo-inverse): the
/// independent reference of `relax_in_null_space`.
fn null_projector(j: &Matrix6xX<f64>, active: &[bool; 6]) -> nalgebra::DMatrix<f64> {
    let rows: Vec<usize> = (0..6).filter(|&r| active[r]).collect();
    let ja = nalgebra::DMatrix::from_fn(rows.len(), j.ncols(), |r, c| j[(rows[r], c)]);
    let pinv = ja.clone().pseudo_inverse(1e-12).unwrap();
    nalgebra::DMatrix::identity(j.ncols(), j.ncols()) - pinv * ja
}

/// The relaxation changes the step only in the null space of the task, by exactly
/// `(I − J⁺J) r` (checked against an SVD pseudo-inverse), and moves the bends toward
/// straight: on random admissible commands of both models and tasks, with no limit active.
#[test]
fn effort_relaxation_is_the_null_space_projection_of_r() {
    let cases = [
        (Task::Position, ControlModel::Puj),
        (Task::Pose, ControlModel::Puj),
        (Task::Position, ControlModel::Pcc),
    ];
    let pressures = prop::collection::vec(prop::array::uniform4(0.05e5..1.2e5f64), 4);
    let offset = prop::array::uniform3(-0.01..0.01f64);
    let mut r = runner(300, 23);
    let checked = std::cell::Cell::new(0);
    r.run(&(0..cases.len(), pressures, offset), |(k, p, off)| {
        let (task, model) = cases[k];
        let mut c = config(task, model, Parametrization::Paper);
        c.controller.effort_relaxation = 0.0;
        let off_ctl = TaskSpaceController::from_config(&c).unwrap();
        c.controller.effort_relaxation = 2.0;
        let ctl = TaskSpaceController::from_config(&c).unwrap();
        let mut plant = LinearPlant::new(&c);
        let state = holding(&ctl, &p);
        let frames = plant.observe(&state.torques).to_vec();
        let mut goal = frames[4];
        goal.translation.vector += Vector3::from(off);
        let target = Target::Pose(goal);
        let (mut s0, mut s1) = (ctl.state(), ctl.state());
        let (mut x0, mut x1) = (off_ctl.scratch(), ctl.scratch());
        let input = TickInput {
            frames: &frames,
            target: &target,
            target_velocity: None,
            dt: 0.05,
        };
        let i0 = off_ctl.step(&state, &mut s0, &mut x0, &input);
        let i1 = ctl.step(&state, &mut s1, &mut x1, &input);
        let (Ok(i0), Ok(i1)) = (i0, i1) else {
            return Ok(());
        };
        if i0.pressure_limited || i1.pressure_limited {
            return Ok(());
        }
        let active = [
            true,
            true,
            true,
            task == Task::Pose,
            task == Task::Pose,
            task == Task::Pose,
        ];
        // The solve's Jacobian, rebuilt here: orientation rows weighted, PUJ's idle direction
        // d1 − d2 projected out of each segment's columns, columns in effort units.
        let mut j = x1.data.jacobian.clone();
        if task == Task::Pose {
            for row in 3..6 {
                j.row_mut(row).scale_mut(ctl.orientation_scale);
            }
        }
        if model == ControlModel::Puj {
            // P = I − u uᵀ per segment, u = (1, 0, 0, −1)/√2 over (d1, θ1, θ2, d2).
            let mut p = nalgebra::DMatrix::<f64>::identity(16, 16);
            for i in (0..16).step_by(4) {
                let (a, b) = (i, i + 3);
                p[(a, a)] = 0.5;
                p[(b, b)] = 0.5;
                p[(a, b)] = 0.5;
                p[(b, a)] = 0.5;
            }
            j = &j * p;
        }
        let s = nalgebra::DVector::from_column_slice(&x1.scale);
        for (mut col, sj) in j.column_iter_mut().zip(s.iter()) {
            col *= *sj;
        }
        // In the solve's coordinates z (Δq = s ∘ z) the relaxation is x1.relax.
        let diff = nalgebra::DVector::from_iterator(
            x1.dq.len(),
            x1.dq.iter().zip(&x0.dq).map(|(a, b)| a - b),
        )
        .component_div(&s);
        let r_z = nalgebra::DVector::from_column_slice(&x1.relax);
        let expected = null_projector(&j, &active) * &r_z;
        let scale = r_z.norm().max(1e-12);
        prop_assert!(
            (&diff - &expected).norm() <= 1e-8 * scale,
            "{diff} vs {expected}"
        );
        // Along r: a projection never points against what it projects.
        prop_assert!(diff.dot(&r_z) >= -1e-15);
        checked.set(checked.get() + 1);
        Ok(())
    })
    .unwrap();
    assert!(
        checked.get() > 100,
        "only {} cases without a limit",
        checked.get()
    );
}

/// From an S-shaped arm (alternate segments bent opposite ways, as tracking leaves it) to a
/// fixed reachable target on the linear plant: the relaxed loop converges as well (to
/// 0.1 mm; with segments on a pressure limit the clamp and the relaxation leave a residual
/// of ≈ 20 µm here), to a straighter arm: lower bending effort.
#[test]
fn effort_relaxation_converges_to_a_straighter_arm() {
    let mut c = config(Task::Position, ControlModel::Puj, Parametrization::Paper);
    c.controller.effort_relaxation = 0.0;
    let off_ctl = TaskSpaceController::from_config(&c).unwrap();
    c.controller.effort_relaxation = 1.0;
    let ctl = TaskSpaceController::from_config(&c).unwrap();
    let mut plant = LinearPlant::new(&c);
    let goal = reachable(&mut plant, &ctl);
    let target = Target::Position(goal.translation.vector);
    let s_shape = [
        [0.9e5, 0.1e5, 0.6e5, 0.4e5],
        [0.1e5, 0.9e5, 0.4e5, 0.6e5],
        [0.9e5, 0.1e5, 0.6e5, 0.4e5],
        [0.1e5, 0.9e5, 0.4e5, 0.6e5],
    ];
    let run = |ctl: &TaskSpaceController, plant: &mut LinearPlant| {
        let mut state = holding(ctl, &s_shape);
        let mut scratch = ctl.scratch();
        let mut info = StepInfo::default();
        for _ in 0..600 {
            let frames = plant.observe(&state.torques).to_vec();
            info = ctl
                .update(&mut state, &mut scratch, &frames, &target, None, 0.05)
                .unwrap();
        }
        (state, info, scratch)
    };
    let (s0, i0, _) = run(&off_ctl, &mut plant);
    let (s1, i1, _) = run(&ctl, &mut plant);
    assert!(
        i0.position_error_m < 1e-4 && i1.position_error_m < 1e-4,
        "{i0:?} {i1:?}"
    );
    let (e0, e1) = (bending_energy(&off_ctl, &s0), bending_energy(&ctl, &s1));
    assert!(e1 < 0.7 * e0, "bending effort {e1} J relaxed vs {e0} J");
}
