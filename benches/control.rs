//! Criterion latency bench of the whole controller tick (`docs/architecture.md`,
//! "Performance": goal ≤ 400 ns on one core): frame → q, Jacobian, weighted damped least squares, PID, K, the eq. (6)–(7) mapping,
//! limits. The pure step is timed from a fixed state, so every iteration does the same work.
//!
//! ```text
//! cargo bench -p puj-core --bench control -- --warm-up-time 1 --measurement-time 3
//! ```

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;
use puj_core::control::{ControlModel, Target, Task, TaskSpaceController};
use puj_core::{Arm, Config, Parametrization, Pose};

/// A bent configuration of the 4-segment paper arm (fixed, so runs are comparable).
const Q: [f64; 16] = [
    0.07, 0.35, -0.25, 0.08, 0.08, -0.45, 0.15, 0.07, 0.075, 0.25, 0.3, 0.075, 0.07, -0.2, -0.5,
    0.08,
];

fn tick(c: &mut Criterion) {
    for (label, task, model, bent) in [
        ("puj_position", Task::Position, ControlModel::Puj, true),
        ("puj_pose", Task::Pose, ControlModel::Puj, true),
        ("puj_pose_straight", Task::Pose, ControlModel::Puj, false),
        ("pcc_position", Task::Position, ControlModel::Pcc, true),
        ("pcc_pose", Task::Pose, ControlModel::Pcc, true),
    ] {
        let mut config = Config::with_segments(4, Parametrization::Paper).unwrap();
        config.controller.task = task;
        config.controller.model = model;
        config.controller.ki = 0.2;
        config.controller.kd = 0.05;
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
        goal.translation.vector += Vector3::new(0.01, -0.005, 0.003);
        let target = match task {
            Task::Position => Target::Position(goal.translation.vector),
            Task::Pose => Target::Pose(goal),
        };
        let mut scratch = ctl.scratch();
        let mut state = ctl.state();
        // A state with history (integral, previous error, pressures).
        for _ in 0..5 {
            ctl.update(&mut state, &mut scratch, &frames, &target, None, 0.05)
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
                        black_box(&frames),
                        black_box(&target),
                        None,
                        0.05,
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
