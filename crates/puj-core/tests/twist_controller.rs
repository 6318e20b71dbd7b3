//! The controller on the twist-aware PUJ model: it estimates `(d1, θ1, θ2, d2, γ)` from twisted
//! frames and solves with the actuated columns of the Jacobian at that twisted configuration.

use nalgebra::{DMatrix, Vector3};
use puj_core::control::{Target, TaskSpaceController};
use puj_core::{Arm, Config, Parametrization, Pose};

#[test]
fn twisted_controller_uses_the_actuated_columns_at_the_measured_twist() {
    let config = Config::with_segments(3, Parametrization::Paper).unwrap();
    let twisted = Arm::from_config(&config).unwrap().with_twist(true);
    // No split (d1 = d2): the bend columns of a split segment turn about its middle, tested
    // in the controller's feed-forward tests; here only the twist's columns are at stake.
    let q5 = [
        0.07, 0.3, -0.2, 0.07, 0.4, 0.08, -0.4, 0.1, 0.08, -0.6, 0.075, 0.2, 0.3, 0.075, 0.9,
    ];
    let mut frames = vec![Pose::identity(); 4];
    twisted.forward_into(&q5, &mut frames).unwrap();
    let target = Target::Position(frames[3].translation.vector + Vector3::new(0.01, 0.0, 0.0));

    let ctl = TaskSpaceController::from_config(&config)
        .unwrap()
        .with_twist(true);
    let mut state = ctl.state();
    let mut scratch = ctl.scratch();
    ctl.update(&mut state, &mut scratch, &frames, &target, None, 0.05)
        .unwrap();
    // Expected: the 6×15 Jacobian of the twist-aware model at q5, twist columns removed.
    let mut data = twisted.data();
    twisted.jacobian(&q5, &mut data).unwrap();
    let full = DMatrix::from_fn(6, 15, |r, c| data.jacobian[(r, c)]);
    let actuated = DMatrix::from_fn(6, 12, |r, c| full[(r, (c / 4) * 5 + c % 4)]);
    let used = DMatrix::from_fn(6, 12, |r, c| scratch.data.jacobian[(r, c)]);
    assert!((&used - &actuated).amax() < 1e-12, "{used} vs {actuated}");
    for (i, q) in scratch.q.chunks(4).enumerate() {
        for k in 0..4 {
            assert!((q[k] - q5[5 * i + k]).abs() < 1e-12);
        }
    }

    // The four-variable controller sees other columns: the twist turns the later segments.
    let plain = TaskSpaceController::from_config(&config).unwrap();
    let mut s2 = plain.scratch();
    let mut st2 = plain.state();
    plain
        .update(&mut st2, &mut s2, &frames, &target, None, 0.05)
        .unwrap();
    let other = DMatrix::from_fn(6, 12, |r, c| s2.data.jacobian[(r, c)]);
    assert!((&other - &actuated).amax() > 1e-3);
    assert!(state.pressures.iter().flatten().all(|p| p.is_finite()));
}
