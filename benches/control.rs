//! Criterion latency bench of the whole controller tick (`docs/architecture.md`,
//! "Performance": goal ≤ 400 ns on one core): frame → q, Jacobian, weighted damped least squares, PID, K, the eq. (6)–(7) mapping,
//! limits. The pure step is timed from a fixed state, so every iteration does the same work.
//!
//! ```text
//! cargo bench -p puj-core --bench control -- --warm-up-time 1 --measurement-time 3
//! ```

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Vector3, Vector6};
use puj_core::control::{ControlModel, Target, Task, TaskSpaceController, TickInput};
use puj_core::{Arm, Config, Parametrization, Pose};

/// A bent configuration of the 4-segment paper arm (fixed, so runs are comparable).
const Q: [f64; 16] = [
    0.07, 0.35, -0.25, 0.08, 0.08, -0.45, 0.15, 0.07, 0.075, 0.25, 0.3, 0.075, 0.07, -0.2, -0.5,
    0.08,
];

/// Pressures (Pa) with a chamber at 0 or 250 kPa in every segment (`p1 + p4 = p2 + p3`).
const LIMITS: [[f64; 4]; 4] = [
    [0.0, 1.03e5, 1.47e5, 2.5e5],
    [2.33e5, 1.15e5, 1.18e5, 0.0],
    [2.5e5, 1.06e5, 1.44e5, 0.0],
    [2.5e5, 0.96e5, 1.54e5, 0.0],
];

fn tick(c: &mut Criterion) {
    // (label, task, model, bent, on the limits, controller.effort_relaxation)
    // A label ending in `_coupled` adds the shipped paper arm's `controller.bending_coupling`.
    for (label, task, model, bent, on_limits, relax) in [
        (
            "puj_position",
            Task::Position,
            ControlModel::Puj,
            true,
            false,
            1.0,
        ),
        (
            "puj_position_coupled",
            Task::Position,
            ControlModel::Puj,
            true,
            false,
            1.0,
        ),
        // Tracking: a target velocity on every tick, so that the lead and the feed-forward's
        // notch at the first mode run (the other rows hold a fixed target, with none).
        (
            "puj_position_tracking",
            Task::Position,
            ControlModel::Puj,
            true,
            false,
            1.0,
        ),
        ("puj_pose", Task::Pose, ControlModel::Puj, true, false, 1.0),
        (
            "puj_pose_straight",
            Task::Pose,
            ControlModel::Puj,
            false,
            false,
            1.0,
        ),
        (
            "pcc_position",
            Task::Position,
            ControlModel::Pcc,
            true,
            false,
            1.0,
        ),
        ("pcc_pose", Task::Pose, ControlModel::Pcc, true, false, 1.0),
        // Three segments with a chamber on its limit and a far target: the solve slides along
        // the pressure limits (several passes).
        (
            "puj_position_on_limits",
            Task::Position,
            ControlModel::Puj,
            true,
            true,
            1.0,
        ),
        // Without the effort relaxation (the shipped default is 1/s), off and on the limits.
        (
            "puj_position_unrelaxed",
            Task::Position,
            ControlModel::Puj,
            true,
            false,
            0.0,
        ),
        (
            "puj_position_on_limits_unrelaxed",
            Task::Position,
            ControlModel::Puj,
            true,
            true,
            0.0,
        ),
    ] {
        let mut config = Config::with_segments(4, Parametrization::Paper).unwrap();
        config.controller.task = task;
        config.controller.model = model;
        config.controller.ki = 0.2;
        config.controller.kd = 0.05;
        config.controller.effort_relaxation = relax;
        if label.ends_with("_coupled") {
            config.controller.bending_coupling = Config::paper_arm().controller.bending_coupling;
        }
        let ctl = TaskSpaceController::from_config(&config).unwrap();
        let arm = Arm::from_config(&config).unwrap();
        let q = if bent {
            Q.to_vec()
        } else {
            arm.rest_configuration()
        };
        let mut frames = vec![Pose::identity(); 5];
        arm.forward_into(&q, &mut frames).unwrap();
        let mut goal = frames[4];
        goal.translation.vector += if on_limits {
            Vector3::new(-0.05, 0.04, 0.03)
        } else {
            Vector3::new(0.01, -0.005, 0.003)
        };
        let target = match task {
            Task::Position => Target::Position(goal.translation.vector),
            Task::Pose => Target::Pose(goal),
        };
        let velocity = Vector6::new(0.05, -0.02, 0.01, 0.0, 0.0, 0.0);
        let velocity = label.ends_with("_tracking").then_some(&velocity);
        let mut scratch = ctl.scratch();
        let mut state = ctl.state();
        if on_limits {
            state
                .start_from(ctl.actuation(), &LIMITS)
                .expect("admissible pressures");
        }
        // A state with history (integral, previous error, pressures).
        for _ in 0..5 {
            ctl.update(&mut state, &mut scratch, &frames, &target, velocity, 0.05)
                .unwrap();
        }
        let mut next = ctl.state();
        c.bench_function(&format!("control_tick/{label}"), |b| {
            b.iter(|| {
                black_box(
                    ctl.step(
                        black_box(&state),
                        &mut next,
                        &mut scratch,
                        &TickInput {
                            frames: black_box(&frames),
                            target: black_box(&target),
                            target_velocity: black_box(velocity),
                            dt: 0.05,
                        },
                    )
                    .unwrap(),
                );
                black_box(&next.pressures);
            })
        });
    }
}

criterion_group!(benches, tick);
criterion_main!(benches);
