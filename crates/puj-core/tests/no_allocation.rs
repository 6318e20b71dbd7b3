//! The per-tick paths allocate nothing (`docs/architecture.md`, "Model and scratch"): a counting global allocator around the
//! single-configuration kinematics (FK, frame → q, Jacobians, damped pseudo-inverse) and around
//! [`TaskSpaceController::update`] for both models and both tasks, in steady state and while the
//! pressure and slew limits are active. Counting is per thread, so the tests may run in parallel.

use nalgebra::{MatrixXx6, Vector3, Vector6};
use puj_core::control::{ControlModel, Target, Task, TaskSpaceController, TickInput};
use puj_core::testing::{CountingAllocator, allocations};
use puj_core::{
    Arm, Config, DampedLeastSquares, Estimator, Parametrization, Pose, SegmentDiagnostics,
};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

#[test]
fn kinematics_paths_do_not_allocate() {
    assert!(allocations(|| drop(std::hint::black_box(vec![0u8; 16]))) >= 1);
    let q = [
        0.07, 0.3, -0.2, 0.08, 0.08, -0.4, 0.1, 0.07, 0.075, 0.2, 0.3, 0.075, 0.07, 0.0, -0.5, 0.08,
    ];
    for p in [Parametrization::Paper, Parametrization::TorsionFree] {
        let arm = Arm::new(4, p).unwrap();
        let mut data = arm.data();
        let mut measured = vec![Pose::identity(); 5];
        arm.forward_into(&q, &mut measured).unwrap();
        let mut q_hat = [0.0; 16];
        let mut diagnostics = [SegmentDiagnostics::default(); 4];
        let estimator = Estimator::from(arm.estimation());
        let dls = DampedLeastSquares::default();
        let mut pinv = MatrixXx6::zeros(16);
        let mut dq = [0.0; 16];
        let u = Vector6::new(0.01, -0.02, 0.0, 0.1, 0.0, 0.0);
        let straight = arm.rest_configuration();
        let mut straight_data = arm.data();
        arm.jacobian(&straight, &mut straight_data).unwrap();
        let n = allocations(|| {
            for _ in 0..100 {
                arm.forward(&q, &mut data).unwrap();
                let _ = std::hint::black_box(arm.tip(&q).unwrap());
                arm.estimate_into(&measured, &mut q_hat).unwrap();
                arm.estimate_with(&measured, &estimator, &mut q_hat, Some(&mut diagnostics))
                    .unwrap();
                arm.jacobian(&q, &mut data).unwrap();
                arm.jacobian_finite_difference(&q, 1e-7, &mut data).unwrap();
                dls.pinv_into(&data.jacobian, &[true; 6], &mut pinv)
                    .unwrap();
                dls.solve(&data.jacobian, &[true; 6], &u, &mut dq).unwrap();
                // The singular straight pose takes the damped branch.
                dls.pinv_into(&straight_data.jacobian, &[true; 6], &mut pinv)
                    .unwrap();
            }
        });
        assert_eq!(n, 0, "{p:?}: {n} allocations");

        // The twist-aware model: (d1, θ1, θ2, d2, γ) per segment.
        let arm = Arm::new(4, p).unwrap().with_twist(true);
        let mut data = arm.data();
        let q5: Vec<f64> = q
            .chunks(4)
            .enumerate()
            .flat_map(|(i, s)| [s[0], s[1], s[2], s[3], 0.2 * i as f64 - 0.3])
            .collect();
        arm.forward_into(&q5, &mut measured).unwrap();
        let mut q_hat = [0.0; 20];
        let n = allocations(|| {
            for _ in 0..100 {
                arm.forward(&q5, &mut data).unwrap();
                let _ = std::hint::black_box(arm.tip(&q5).unwrap());
                arm.estimate_with(&measured, &estimator, &mut q_hat, Some(&mut diagnostics))
                    .unwrap();
                arm.jacobian(&q5, &mut data).unwrap();
                arm.jacobian_finite_difference(&q5, 1e-7, &mut data)
                    .unwrap();
            }
        });
        assert_eq!(n, 0, "{p:?} twist: {n} allocations");
    }
}

#[test]
fn controller_tick_does_not_allocate() {
    // The counter itself works.
    assert!(allocations(|| drop(std::hint::black_box(vec![0u8; 16]))) >= 1);
    for (task, model, rate, twist) in [
        (Task::Position, ControlModel::Puj, 5e5, false),
        (Task::Pose, ControlModel::Puj, 5e5, false),
        (Task::Pose, ControlModel::Puj, 1e3, false),
        (Task::Position, ControlModel::Pcc, 5e5, false),
        (Task::Pose, ControlModel::Pcc, 1e3, false),
        (Task::Position, ControlModel::Puj, 5e5, true),
        (Task::Pose, ControlModel::Puj, 1e3, true),
    ] {
        let mut config = Config::with_segments(4, Parametrization::Paper).unwrap();
        config.controller.task = task;
        config.controller.model = model;
        config.controller.ki = 0.5;
        config.controller.kd = 0.05;
        config.controller.max_pressure_rate_pa_s = rate;
        let ctl = TaskSpaceController::from_config(&config)
            .unwrap()
            .with_twist(twist);
        let arm = Arm::from_config(&config).unwrap();
        let mut state = ctl.state();
        let mut scratch = ctl.scratch();
        let mut frames = vec![Pose::identity(); 5];
        let q = [
            0.07, 0.3, -0.2, 0.08, 0.08, -0.4, 0.1, 0.07, 0.075, 0.2, 0.3, 0.075, 0.07, 0.0, -0.5,
            0.08,
        ];
        arm.forward_into(&q, &mut frames).unwrap();
        // Far away: the limits are active on many ticks.
        let far = Target::Position(Vector3::new(0.9, 0.4, 0.1));
        let mut pose = frames[4];
        pose.translation.vector.x += 0.02;
        let near = Target::Pose(pose);
        let v = Vector6::new(0.01, 0.0, -0.01, 0.0, 0.01, 0.0);
        // Warm up once outside the count (nothing should be lazily allocated, but be fair).
        ctl.update(&mut state, &mut scratch, &frames, &near, None, 0.05)
            .unwrap();
        let mut bad = frames.clone();
        bad[3].translation.vector.y = f64::NAN;
        let n = allocations(|| {
            for k in 0..200 {
                let target = if k % 50 < 25 { &far } else { &near };
                let vel = if k % 3 == 0 { Some(&v) } else { None };
                let dt = [0.05, 0.01, 0.2][k % 3];
                if k % 2 == 0 {
                    ctl.update(&mut state, &mut scratch, &frames, target, vel, dt)
                        .unwrap();
                } else {
                    // The estimate stage on its own, then the rest of the tick.
                    ctl.estimate(&mut scratch, &frames).unwrap();
                    let input = TickInput {
                        frames: &frames,
                        target,
                        target_velocity: vel,
                        dt,
                    };
                    ctl.update_estimated(&mut state, &mut scratch, &input)
                        .unwrap();
                }
            }
        });
        assert_eq!(
            n, 0,
            "{task:?} {model:?} twist {twist}: {n} allocations in 200 ticks"
        );
        assert!(state.ticks > 200);
        // The error path may format a message, but the state must stay as it was.
        let saved = state.clone();
        assert!(
            ctl.update(&mut state, &mut scratch, &bad, &near, None, 0.05)
                .is_err()
        );
        assert_eq!(state, saved);
    }
}
