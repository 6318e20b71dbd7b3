//! Tests of the controller: convergence on a linear plant, limits, hostile inputs, the
//! the configuration keys and the estimate stage (the effort metric, the effort relaxation and
//! the prediction are tested in `redundancy_tests.rs`).

use super::*;
use crate::config::Parametrization;
use crate::kinematics::Arm;
use crate::testing::runner;
use proptest::prelude::*;

/// A static plant that is linear in the physical generalized forces: bends `θ = K⁻¹ τ` (per
/// plane, with `controller.bending_coupling` when the config has it), and
/// the arc length `L = l + F / k_d` under the chambers' whole axial force `F` (eq. (7)'s `F_z`
/// and that of the bending pressures); each segment is the circular arc of those, as PUJ joints
/// (`d1 = d2 = (L/θ) tan(θ/2)`), observed through its PUJ forward kinematics.
pub(super) struct LinearPlant {
    arm: Arm,
    actuation: Actuation,
    stiffness: Vec<[f64; 3]>,
    /// `controller.bending_coupling` (empty: none): the bends solve `(diag(k_θ) + C) θ = τ`
    /// per plane.
    coupling: Vec<Vec<f64>>,
    /// A tip load (kg) the controller is not told of: `load_kg · H` (`load.rs`) joins each
    /// plane's matrix.
    load_kg: f64,
    frames: Vec<Pose>,
}

impl LinearPlant {
    pub(super) fn new(config: &Config) -> Self {
        let arm = Arm::from_config(config).unwrap();
        let n = arm.n_segments();
        Self {
            actuation: Actuation::from_config(&config.actuation).unwrap(),
            stiffness: config.controller.stiffness_per_segment(n),
            coupling: config.controller.bending_coupling.clone(),
            load_kg: 0.0,
            frames: vec![Pose::identity(); n + 1],
            arm,
        }
    }

    /// Each segment's bends `(θ1, θ2)` under `torques`.
    fn bends(&self, torques: &[[f64; 3]]) -> Vec<[f64; 2]> {
        let n = torques.len();
        let mut out: Vec<[f64; 2]> = torques
            .iter()
            .zip(&self.stiffness)
            .map(|(t, k)| [t[0] / k[0], t[1] / k[1]])
            .collect();
        if !self.coupling.is_empty() || self.load_kg != 0.0 {
            let h = super::load::load_stiffness(self.arm.segment_lengths());
            for plane in 0..2 {
                let k = nalgebra::DMatrix::from_fn(n, n, |i, j| {
                    let own = if i == j {
                        self.stiffness[i][plane]
                    } else {
                        0.0
                    };
                    let c = self.coupling.get(i).map_or(0.0, |row| row[j]);
                    own + c + self.load_kg * h[i * n + j]
                });
                let t = nalgebra::DVector::from_fn(n, |i, _| torques[i][plane]);
                let theta = k.lu().solve(&t).unwrap();
                for (o, th) in out.iter_mut().zip(theta.iter()) {
                    o[plane] = *th;
                }
            }
        }
        out
    }

    fn q(&self, torques: &[[f64; 3]]) -> Vec<f64> {
        let mut q = Vec::new();
        let bends = self.bends(torques);
        for (i, (t, k)) in torques.iter().zip(&self.stiffness).enumerate() {
            let l = self.arm.segment_lengths()[i];
            let [t1, t2] = bends[i];
            let arc = l + (t[2] + self.actuation.bending_axial_force(*t)) / k[2];
            // The angle between the segment's end axes (paper: cos θ = cos θ1 cos θ2).
            let theta = match self.arm.parametrization() {
                Parametrization::Paper => (t1.cos() * t2.cos()).clamp(-1.0, 1.0).acos(),
                Parametrization::TorsionFree => t1.hypot(t2),
            };
            let d = if theta < 1e-8 {
                0.5 * arc
            } else {
                arc / theta * (0.5 * theta).tan()
            };
            q.extend_from_slice(&[d, t1, t2, d]);
        }
        q
    }

    /// The same plant carrying `kg` at its tip.
    pub(super) fn with_load(mut self, kg: f64) -> Self {
        self.load_kg = kg;
        self
    }

    pub(super) fn observe(&mut self, torques: &[[f64; 3]]) -> &[Pose] {
        let q = self.q(torques);
        self.arm.forward_into(&q, &mut self.frames).unwrap();
        &self.frames
    }
}

/// A bending coupling like the paper arm's (`controller.bending_coupling`, N·m/rad): ≈ 10 % of
/// its `k_θ` between the upper segments, falling toward the tip.
pub(super) fn paper_like_coupling() -> Vec<Vec<f64>> {
    vec![
        vec![0.0, 7.0, 2.7, 0.4],
        vec![7.0, 0.0, 2.6, 0.4],
        vec![2.7, 2.6, 0.0, 0.3],
        vec![0.4, 0.4, 0.3, 0.0],
    ]
}

/// The target and its velocity at time `t` (s) on a horizontal circle of `radius` (m) about
/// `centre`, one lap per `period` (s), starting on +x.
pub(super) fn on_circle(
    centre: Vector3<f64>,
    radius: f64,
    period: f64,
    t: f64,
) -> (Target, Vector6<f64>) {
    let w = 2.0 * std::f64::consts::PI / period;
    let (s, c) = (w * t).sin_cos();
    let target = Target::Position(centre + radius * Vector3::new(c, s, 0.0));
    let v = Vector6::new(-radius * w * s, radius * w * c, 0.0, 0.0, 0.0, 0.0);
    (target, v)
}

pub(super) fn config(task: Task, model: ControlModel, p: Parametrization) -> Config {
    let mut c = Config::with_segments(4, p).unwrap();
    // The convergence checks below assume kp = 2/s (e⁻² per second).
    c.controller.kp = 2.0;
    c.controller.task = task;
    c.controller.model = model;
    c
}

/// A state holding `pressures` (n × `[p1..p4]`, Pa) projected onto the admissible set first,
/// with the torques they produce.
pub(super) fn holding(ctl: &TaskSpaceController, pressures: &[[f64; 4]]) -> ControllerState {
    let mut state = ctl.state();
    for (i, p) in pressures.iter().enumerate() {
        let (q, _) = ctl.actuation().pressures(ctl.actuation().torque(*p));
        state.pressures[i] = q;
        state.torques[i] = ctl.actuation().torque(q);
    }
    state
}

/// A reachable target: the tip of the plant under admissible pressures.
pub(super) fn reachable(plant: &mut LinearPlant, ctl: &TaskSpaceController) -> Pose {
    let pressures = [
        [1.1e5, 0.3e5, 0.9e5, 0.1e5],
        [0.3e5, 0.9e5, 0.2e5, 0.8e5],
        [0.5e5, 0.5e5, 0.2e5, 0.2e5],
        [0.15e5, 0.65e5, 0.35e5, 0.85e5],
    ];
    plant.observe(&holding(ctl, &pressures).torques)[4]
}

fn run_to(
    ctl: &TaskSpaceController,
    plant: &mut LinearPlant,
    target: &Target,
    ticks: usize,
) -> (ControllerState, StepInfo) {
    let mut state = ctl.state();
    let mut scratch = ctl.scratch();
    let mut info = StepInfo::default();
    for _ in 0..ticks {
        let frames = plant.observe(&state.torques).to_vec();
        info = ctl
            .update(&mut state, &mut scratch, &frames, target, None, 0.05)
            .unwrap();
    }
    let frames = plant.observe(&state.torques).to_vec();
    // One more tick to measure the final error.
    let mut s = state.clone();
    info = ctl
        .update(&mut s, &mut scratch, &frames, target, None, 0.05)
        .unwrap_or(info);
    (state, info)
}

#[test]
fn converges_on_a_linear_plant_position() {
    for p in [Parametrization::Paper, Parametrization::TorsionFree] {
        let c = config(Task::Position, ControlModel::Puj, p);
        let ctl = TaskSpaceController::from_config(&c).unwrap();
        let mut plant = LinearPlant::new(&c);
        let goal = reachable(&mut plant, &ctl);
        let target = Target::Position(goal.translation.vector);
        let (state, info) = run_to(&ctl, &mut plant, &target, 200);
        assert!(info.position_error_m < 1e-4, "{p:?}: {info:?} {state:?}");
        assert!(!state.saturated, "{state:?}");
    }
}

/// Every model and task converges like `exp(−kp t)` to a reachable target on the linear
/// plant (kp = 2/s at 20 Hz: a factor e⁻² per second).
#[test]
fn converges_on_a_linear_plant() {
    for (task, model, p) in [
        (Task::Position, ControlModel::Puj, Parametrization::Paper),
        (
            Task::Position,
            ControlModel::Puj,
            Parametrization::TorsionFree,
        ),
        (Task::Pose, ControlModel::Puj, Parametrization::Paper),
        (Task::Pose, ControlModel::Puj, Parametrization::TorsionFree),
        (
            Task::Position,
            ControlModel::Pcc,
            Parametrization::TorsionFree,
        ),
        (Task::Pose, ControlModel::Pcc, Parametrization::TorsionFree),
        (Task::Position, ControlModel::Pcc, Parametrization::Paper),
    ] {
        let c = config(task, model, p);
        let ctl = TaskSpaceController::from_config(&c).unwrap();
        let mut plant = LinearPlant::new(&c);
        let goal = reachable(&mut plant, &ctl);
        let target = Target::Pose(goal);
        let mut state = ctl.state();
        let mut scratch = ctl.scratch();
        let mut errors = Vec::new();
        for _ in 0..=200 {
            let frames = plant.observe(&state.torques).to_vec();
            let info = ctl
                .update(&mut state, &mut scratch, &frames, &target, None, 0.05)
                .unwrap();
            errors.push(info);
        }
        let first = errors[0].position_error_m;
        assert!(first > 0.1, "{first}");
        let at = |k: usize| errors[k].position_error_m;
        // After 3 s at least e⁻⁴ (of the e⁻⁶ ideal), after 10 s below a micrometre.
        assert!(
            at(60) < first * (-4.0f64).exp(),
            "{task:?} {model:?} {p:?}: {}",
            at(60)
        );
        assert!(
            at(200) < 1e-6,
            "{task:?} {model:?} {p:?}: {:?}",
            errors[200]
        );
        if task == Task::Pose {
            assert!(
                errors[200].orientation_error_rad < 1e-6,
                "{:?}",
                errors[200]
            );
        }
    }
}

#[test]
fn position_target_with_pose_task_controls_position_only() {
    let c = config(Task::Pose, ControlModel::Puj, Parametrization::Paper);
    let ctl = TaskSpaceController::from_config(&c).unwrap();
    let mut plant = LinearPlant::new(&c);
    let goal = reachable(&mut plant, &ctl);
    let (state, info) = run_to(
        &ctl,
        &mut plant,
        &Target::Position(goal.translation.vector),
        200,
    );
    assert!(info.position_error_m < 1e-6, "{info:?}");
    assert_eq!(
        state.previous_active,
        [true, true, true, false, false, false]
    );
}

#[test]
fn unreachable_target_saturates_without_windup() {
    let mut c = config(Task::Position, ControlModel::Puj, Parametrization::Paper);
    c.controller.ki = 1.0;
    let ctl = TaskSpaceController::from_config(&c).unwrap();
    let mut plant = LinearPlant::new(&c);
    // 2 m sideways from a 0.6 m arm.
    let target = Target::Position(Vector3::new(2.0, 0.0, 0.3));
    let mut state = ctl.state();
    let mut scratch = ctl.scratch();
    let max = ctl.actuation().max_torques();
    for _ in 0..400 {
        let frames = plant.observe(&state.torques).to_vec();
        ctl.update(&mut state, &mut scratch, &frames, &target, None, 0.05)
            .unwrap();
        for r in 0..6 {
            assert!(state.integral[r].abs() <= c.controller.integral_limit + 1e-15);
        }
        for t in &state.torques {
            assert!(t[0].abs() <= max[0] + 1e-9 && t[1].abs() <= max[1] + 1e-9);
            assert!(t[2] <= max[2] + 1e-9);
        }
    }
    assert!(state.saturated);
    // Back to a reachable target: recovers quickly (no stored windup in τ).
    let goal = reachable(&mut plant, &ctl);
    let target = Target::Position(goal.translation.vector);
    let mut last = f64::INFINITY;
    for _ in 0..300 {
        let frames = plant.observe(&state.torques).to_vec();
        last = ctl
            .update(&mut state, &mut scratch, &frames, &target, None, 0.05)
            .unwrap()
            .position_error_m;
    }
    assert!(last < 1e-3, "{last}");
}

#[test]
fn slew_limit_uses_measured_dt() {
    let c = config(Task::Position, ControlModel::Puj, Parametrization::Paper);
    let ctl = TaskSpaceController::from_config(&c).unwrap();
    let mut plant = LinearPlant::new(&c);
    let target = Target::Position(Vector3::new(0.3, -0.2, 0.4));
    let mut state = ctl.state();
    let mut scratch = ctl.scratch();
    let rate = c.controller.max_pressure_rate_pa_s;
    let mut any_limited = false;
    for (k, dt) in [0.05, 0.001, 0.2, 0.01, 0.05, 1.0, 0.003]
        .iter()
        .cycle()
        .take(60)
        .enumerate()
    {
        let frames = plant.observe(&state.torques).to_vec();
        let before = state.pressures.clone();
        let info = ctl
            .update(&mut state, &mut scratch, &frames, &target, None, *dt)
            .unwrap();
        for (a, b) in before.iter().zip(&state.pressures) {
            for j in 0..4 {
                let d = (a[j] - b[j]).abs();
                assert!(
                    d <= rate * dt * (1.0 + 1e-12) + 1e-9,
                    "tick {k}: {d} > {}",
                    rate * dt
                );
            }
        }
        any_limited |= info.rate_limited;
    }
    assert!(any_limited);
}

#[test]
fn bad_input_is_an_error_and_leaves_state_unchanged() {
    let c = config(Task::Pose, ControlModel::Puj, Parametrization::Paper);
    let ctl = TaskSpaceController::from_config(&c).unwrap();
    let mut plant = LinearPlant::new(&c);
    let goal = reachable(&mut plant, &ctl);
    let target = Target::Pose(goal);
    let mut state = ctl.state();
    let mut scratch = ctl.scratch();
    for _ in 0..5 {
        let frames = plant.observe(&state.torques).to_vec();
        ctl.update(&mut state, &mut scratch, &frames, &target, None, 0.05)
            .unwrap();
    }
    let good = plant.observe(&state.torques).to_vec();
    let saved = state.clone();
    type Case = (Vec<Pose>, Target, Option<Vector6<f64>>, f64);
    let mut cases: Vec<Case> = Vec::new();
    let mut nan = good.clone();
    nan[2].translation.vector.x = f64::NAN;
    cases.push((nan, target, None, 0.05));
    let mut inf = good.clone();
    inf[4].translation.vector.z = f64::INFINITY;
    cases.push((inf, target, None, 0.05));
    let mut skew = good.clone();
    skew[1] = so3::pose(skew[1].rotation.matrix() * 1.01, skew[1].translation.vector);
    cases.push((skew, target, None, 0.05));
    cases.push((good[..3].to_vec(), target, None, 0.05));
    for dt in [0.0, -0.05, f64::NAN, f64::INFINITY, 5.0] {
        cases.push((good.clone(), target, None, dt));
    }
    cases.push((
        good.clone(),
        Target::Position(Vector3::new(f64::NAN, 0.0, 0.0)),
        None,
        0.05,
    ));
    let mut bad_target = goal;
    bad_target.translation.vector.y = f64::INFINITY;
    cases.push((good.clone(), Target::Pose(bad_target), None, 0.05));
    let v = Vector6::new(0.0, 0.0, f64::NAN, 0.0, 0.0, 0.0);
    cases.push((good.clone(), target, Some(v), 0.05));
    for (k, (frames, target, v, dt)) in cases.iter().enumerate() {
        let r = ctl.update(&mut state, &mut scratch, frames, target, v.as_ref(), *dt);
        assert!(r.is_err(), "case {k} accepted");
        assert_eq!(state, saved, "case {k} changed the state");
    }
    // And the controller still works afterwards.
    ctl.update(&mut state, &mut scratch, &good, &target, None, 0.05)
        .unwrap();
}

/// A random rotation from a random rotation vector.
fn rotation(w: [f64; 3]) -> nalgebra::Matrix3<f64> {
    so3::exp(&Vector3::new(w[0], w[1], w[2]))
}

#[test]
fn hostile_measurements_never_become_bad_commands() {
    for model in [ControlModel::Puj, ControlModel::Pcc] {
        let mut c = config(Task::Pose, model, Parametrization::Paper);
        c.controller.ki = 0.5;
        c.controller.kd = 0.1;
        let ctl = TaskSpaceController::from_config(&c).unwrap();
        let (lo, hi) = ctl.actuation().limits();
        let rate = c.controller.max_pressure_rate_pa_s;
        let scale = prop_oneof![
            Just(0.1),
            Just(1.0),
            Just(1e3),
            Just(1e150),
            Just(1e300),
            Just(f64::MAX)
        ];
        let entry = prop_oneof![
            20 => -1.0..1.0f64,
            1 => Just(f64::NAN),
            1 => Just(f64::INFINITY),
            1 => Just(f64::NEG_INFINITY),
        ];
        let frame = (
            proptest::array::uniform3(-4.0..4.0f64),
            proptest::array::uniform3(entry.clone()),
            scale.clone(),
            0.0..1.0f64,
        );
        let strat = (
            proptest::collection::vec(frame, 5),
            proptest::array::uniform3(-1.0..1.0f64),
            proptest::array::uniform3(-4.0..4.0f64),
            prop_oneof![Just(1e-4), Just(0.05), Just(0.5), 1e-6..1.0f64],
            1..6usize,
        );
        let mut r = runner(3000, 11);
        r.run(&strat, |(fs, tp, tw, dt, ticks)| {
            let frames: Vec<Pose> = fs
                .iter()
                .map(|(w, p, s, skew)| {
                    let mut m = rotation(*w);
                    if *skew > 0.9 {
                        m[(0, 1)] += skew - 0.9;
                    }
                    so3::pose(m, Vector3::new(p[0], p[1], p[2]) * *s)
                })
                .collect();
            let target = Target::Pose(so3::pose(rotation(tw), Vector3::new(tp[0], tp[1], tp[2])));
            let mut state = ctl.state();
            let mut scratch = ctl.scratch();
            for _ in 0..ticks {
                let before = state.clone();
                match ctl.update(&mut state, &mut scratch, &frames, &target, None, dt) {
                    Ok(_) => {
                        for (a, b) in before.pressures.iter().zip(&state.pressures) {
                            prop_assert!(Actuation::constraint_residual(*b).abs() < 1e-6);
                            for j in 0..4 {
                                prop_assert!(b[j].is_finite());
                                prop_assert!(b[j] >= lo && b[j] <= hi, "{b:?}");
                                prop_assert!(
                                    (a[j] - b[j]).abs() <= rate * dt * (1.0 + 1e-12) + 1e-9
                                );
                            }
                        }
                        prop_assert!(state.integral.iter().all(
                            |v| v.is_finite() && v.abs() <= c.controller.integral_limit + 1e-15
                        ));
                    }
                    Err(_) => prop_assert_eq!(&state, &before),
                }
            }
            Ok(())
        })
        .unwrap();
    }
}

/// `from_config` checks every section of a configuration built in code (not parsed).
#[test]
fn from_config_checks_every_section() {
    for model in [ControlModel::Puj, ControlModel::Pcc] {
        let good = config(Task::Position, model, Parametrization::Paper);
        type Edit = (fn(&mut Config), &'static str);
        let edits: [Edit; 7] = [
            (|c| c.arm.segments = 0, "arm.segments"),
            (|c| c.estimation.epsilon_rad = 2.0, "estimation.epsilon_rad"),
            (|c| c.material.poisson_ratio = 0.7, "material.poisson_ratio"),
            (
                |c| c.actuation.max_pressure_pa = 0.0,
                "actuation.max_pressure_pa",
            ),
            (|c| c.sim.damping_ratio = -1.0, "sim.damping_ratio"),
            (|c| c.controller.kp = -1.0, "controller.kp"),
            (|c| c.controller.damping = f64::NAN, "controller.damping"),
        ];
        for (edit, key) in edits {
            let mut c = good.clone();
            edit(&mut c);
            let e = TaskSpaceController::from_config(&c).unwrap_err();
            assert!(e.to_string().contains(key), "{model:?} {key}: {e}");
        }
    }
}

#[test]
fn config_keys_are_named() {
    let base = "[arm]\nsegments = 2\n[controller]\n";
    let c = Config::from_toml(&format!(
        "{base}kp = 1.5\ntask = \"pose\"\nmodel = \"pcc\"\n"
    ))
    .unwrap();
    assert_eq!(c.controller.kp, 1.5);
    assert_eq!(c.controller.task, Task::Pose);
    assert_eq!(c.controller.model, ControlModel::Pcc);
    assert!(c.controller.feedforward_lead, "on by default");
    let c = Config::from_toml(&format!("{base}feedforward_lead = false\n")).unwrap();
    assert!(!c.controller.feedforward_lead);
    let c = Config::from_toml(&format!("{base}stiffness = [50, 60, 70000]\n")).unwrap();
    assert_eq!(c.controller.stiffness, Stiffness::All([50.0, 60.0, 7e4]));
    let c = Config::from_toml(&format!(
        "{base}stiffness = [[50, 60, 70000], [40.0, 40.0, 6e4]]\n"
    ))
    .unwrap();
    assert_eq!(c.controller.stiffness_per_segment(2)[1], [40.0, 40.0, 6e4]);
    for (text, key) in [
        ("kp = -1\n", "controller.kp"),
        ("rate_hz = 0\n", "controller.rate_hz"),
        ("stiffness = [1, 0, 3]\n", "controller.stiffness[1]"),
        ("stiffness = [[1, 2, 3]]\n", "controller.stiffness"),
        ("damping = -0.1\n", "controller.damping"),
        (
            "max_pressure_rate_pa_s = 0\n",
            "controller.max_pressure_rate_pa_s",
        ),
        ("orientation_weight = 0\n", "controller.orientation_weight"),
        ("effort_relaxation = -1\n", "controller.effort_relaxation"),
        ("effort_relaxation = 1e3\n", "controller.effort_relaxation"),
        (
            "measurement_latency_s = -0.01\n",
            "controller.measurement_latency_s",
        ),
        ("actuation_lag_s = 2\n", "controller.actuation_lag_s"),
        ("actuation_lag_s = nan\n", "controller.actuation_lag_s"),
        ("feedforward_lead = 1\n", "feedforward_lead"),
        ("kpp = 1\n", "kpp"),
        ("task = \"orientation\"\n", "task"),
    ] {
        let e = Config::from_toml(&format!("{base}{text}")).unwrap_err();
        assert!(e.to_string().contains(key), "{text}: {e}");
    }
    let c = Config::with_segments(3, Parametrization::Paper).unwrap();
    assert_eq!(Config::from_toml(&c.to_toml()).unwrap(), c);
}

/// The estimate stage on its own followed by the rest of the tick gives, bit for bit, the
/// state, command and estimate of `update`, for both models and tasks, on converging and on
/// saturating ticks; and the stages refuse what `update` refuses.
#[test]
fn estimate_then_update_estimated_is_update() {
    for (task, model) in [
        (Task::Position, ControlModel::Puj),
        (Task::Pose, ControlModel::Puj),
        (Task::Position, ControlModel::Pcc),
        (Task::Pose, ControlModel::Pcc),
    ] {
        let mut c = config(task, model, Parametrization::Paper);
        c.controller.ki = 0.5;
        c.controller.effort_relaxation = 1.0;
        let ctl = TaskSpaceController::from_config(&c).unwrap();
        let mut plant = LinearPlant::new(&c);
        let mut goal = reachable(&mut plant, &ctl);
        goal.translation.vector.x += 0.3; // far enough that the limits act on some ticks
        let target = Target::Pose(goal);
        let v = Vector6::new(0.01, 0.0, -0.01, 0.0, 0.01, 0.0);
        let (mut a, mut b) = (ctl.state(), ctl.state());
        let (mut xa, mut xb) = (ctl.scratch(), ctl.scratch());
        let mut limited = 0;
        for k in 0..120 {
            let frames = plant.observe(&a.torques).to_vec();
            let vel = (k % 3 == 0).then_some(&v);
            let ia = ctl
                .update(&mut a, &mut xa, &frames, &target, vel, 0.05)
                .unwrap();
            ctl.estimate(&mut xb, &frames).unwrap();
            let q = xb.q.clone();
            let input = TickInput {
                frames: &frames,
                target: &target,
                target_velocity: vel,
                dt: 0.05,
            };
            let ib = ctl.update_estimated(&mut b, &mut xb, &input).unwrap();
            assert_eq!(ia, ib, "{task:?} {model:?} tick {k}");
            assert_eq!(a, b, "{task:?} {model:?} tick {k}");
            assert_eq!(xa.q, q, "the estimate of tick {k}");
            limited += usize::from(ia.pressure_limited || ia.rate_limited);
        }
        assert!(limited > 0, "{task:?} {model:?}: no tick on a limit");
        // The stages refuse what update refuses, and leave the state as it was.
        let mut frames = plant.observe(&a.torques).to_vec();
        frames[2].translation.vector.x = f64::NAN;
        assert!(ctl.estimate(&mut xb, &frames).is_err());
        assert!(ctl.estimate(&mut xb, &frames[..3]).is_err());
        let good = plant.observe(&a.torques).to_vec();
        ctl.estimate(&mut xb, &good).unwrap();
        let saved = b.clone();
        let input = TickInput {
            frames: &good,
            target: &target,
            target_velocity: None,
            dt: f64::NAN,
        };
        assert!(ctl.update_estimated(&mut b, &mut xb, &input).is_err());
        assert_eq!(b, saved);
    }
}
