//! The fused tick against the straightforward one (issue 21). The fused tick takes the sines and
//! cosines of the paper angles from the estimate (`estimation::tip_axis_trig`) wherever the
//! predicted angles are the estimated ones, and projects the relaxation onto the null space
//! with a fixed-size factorization (`solve::relax_in_null_space`). The straightforward tick,
//! kept here as the reference: FK's own `sin_cos` of every angle (`kinematics::paper_trig_x4`,
//! vectorised, within 2 ulps of libm's; an empty trig cache, so
//! `Arm::jacobian_with_trig` is `Arm::jacobian` bit for bit) and the former projection by
//! nalgebra's generic Cholesky of the padded 6×6 Gram matrix ([`reference_relax_in_null_space`],
//! switched in by [`REFERENCE`]). The rest of the tick is the same code on both sides.

use std::cell::Cell;

use nalgebra::{Matrix6, Matrix6xX, Vector3, Vector6};

use super::*;
use crate::config::{EstimationMethod, Parametrization};
use crate::estimation::{tip_axis_angles, tip_axis_trig};
use crate::kinematics::{Arm, CachedTrig, paper_trig};

thread_local! {
    /// While set, the solve projects the relaxation with [`reference_relax_in_null_space`].
    pub(super) static REFERENCE: Cell<bool> = const { Cell::new(false) };
}

/// The former `relax_in_null_space`: `r ← (I − Jᵀ(J Jᵀ)⁻¹J) r` over the active rows, by
/// nalgebra's Cholesky of the Gram matrix padded with the identity on the inactive rows; zero
/// where it is not positive definite, now with the shipped rank tolerance (it took any
/// positive pivot, so a numerically singular Gram matrix, σ_min² ≈ ±10⁻¹⁷ on the face passes,
/// was decided by rounding).
pub(super) fn reference_relax_in_null_space(j: &Matrix6xX<f64>, active: &[bool; 6], r: &mut [f64]) {
    let mut g = Matrix6::identity();
    let mut jr = Vector6::zeros();
    for a in (0..6).filter(|&a| active[a]) {
        jr[a] = j.row(a).iter().zip(r.iter()).map(|(x, y)| x * y).sum();
        for b in (0..6).filter(|&b| active[b]) {
            g[(a, b)] = j.row(a).dot(&j.row(b));
        }
    }
    let trace: f64 = (0..6).filter(|&a| active[a]).map(|a| g[(a, a)]).sum();
    let floor = solve::RANK_TOLERANCE * trace;
    // The same rank decision as the shipped projection: a pivot (the squared diagonal of the
    // factor) at most `floor`.
    match g
        .cholesky()
        .filter(|ch| (0..6).all(|a| !active[a] || ch.l_dirty()[(a, a)].powi(2) > floor))
    {
        Some(ch) => {
            let y = ch.solve(&jr);
            for (c, rc) in r.iter_mut().enumerate() {
                *rc -= (0..6)
                    .filter(|&a| active[a])
                    .map(|a| j[(a, c)] * y[a])
                    .sum::<f64>();
            }
        }
        None => r.fill(0.0),
    }
}

/// The seeded generator of `testing` ([`crate::testing::rng`]), with the draws below.
struct Rng(proptest::test_runner::TestRng);

impl Rng {
    fn new(seed: u8) -> Self {
        Self(crate::testing::rng(seed))
    }
    fn next_f64(&mut self) -> f64 {
        use proptest::prelude::RngCore;
        (self.0.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }
    fn below(&mut self, n: usize) -> usize {
        ((self.next_f64() * n as f64) as usize).min(n - 1)
    }
    /// A bend angle: bent, nearly straight, or exactly straight.
    fn angle(&mut self) -> f64 {
        let sign = if self.next_f64() < 0.5 { -1.0 } else { 1.0 };
        match self.below(4) {
            0 | 1 => self.uniform(-1.2, 1.2),
            2 => sign * 10f64.powf(self.uniform(-9.0, -3.0)),
            _ => 0.0,
        }
    }
}

/// A random PUJ configuration of `n` segments; `straight` makes every bend zero.
fn configuration(rng: &mut Rng, n: usize, straight: bool) -> Vec<f64> {
    (0..n)
        .flat_map(|_| {
            let d1 = rng.uniform(0.05, 0.09);
            let (t1, t2) = if straight {
                (0.0, 0.0)
            } else {
                (rng.angle(), rng.angle())
            };
            [d1, t1, t2, rng.uniform(0.05, 0.09)]
        })
        .collect()
}

/// Random admissible pressures of one segment; with `on_limit`, one chamber at a bound.
fn pressures(rng: &mut Rng, hi: f64, on_limit: bool) -> [f64; 4] {
    // p1 + p4 = p2 + p3: pick p2, p3, then p1 within what keeps p4 in [0, hi].
    let (p2, p3) = (rng.uniform(0.0, hi), rng.uniform(0.0, hi));
    let s = p2 + p3;
    let (lo1, hi1) = ((s - hi).max(0.0), s.min(hi));
    let p1 = if on_limit {
        if rng.next_f64() < 0.5 { lo1 } else { hi1 }
    } else {
        rng.uniform(lo1, hi1)
    };
    [p1, p2, p3, s - p1]
}

/// The bound on the other ticks: a few ulps of the trig, through a well-conditioned solve
/// (measured: 2.0e-11, as much as the straightforward tick moves with one frame coordinate an
/// ulp off; 3.3e-12 against 1.5e-12 before the axial coupling made the command depend on the
/// bend's pressures).
const WELL_CONDITIONED_BOUND: f64 = 5e-11;

/// The bound on ill-conditioned ticks (segments on the pressure faces, whose re-solves run on
/// the columns left free, or damped ones, σ_min < σ₀): there the solve and the relaxation's
/// projection amplify an ulp of difference in the Jacobian by up to cond(J Jᵀ), and the
/// straightforward tick moves as much between two inputs one ulp apart.
/// (measured: 1.7e-5, against 2.2e-6 for an ulp off.)
const ILL_CONDITIONED_BOUND: f64 = 5e-5;

/// The fused tick against the straightforward one on 10⁵ seeded inputs: bent, nearly straight
/// and straight arms (position and pose tasks, the pose task singular there), at rest (the
/// predicted angles are the estimated ones: the estimate's sines and cosines are used) and
/// moving (they are not), with pressures on a limit and far targets that put segments on the
/// faces, with and without the relaxation. Given the same sines and cosines, command, next
/// state and diagnostics are the same bit for bit; with FK's, they differ (relative,
/// absolute below 1) by at most [`WELL_CONDITIONED_BOUND`], or [`ILL_CONDITIONED_BOUND`] on
/// the faces and damped ticks, as much as the straightforward tick moves between inputs an ulp
/// apart (printed with `--nocapture`).
#[test]
fn fused_tick_equals_the_straightforward_tick() {
    const CASES: usize = 100_000;
    let mut rng = Rng::new(0x21);
    // The default estimator ("regularized") with σ = 0 splits a numerically straight segment's
    // length at random (0/0: d1 − d2 of ±10¹⁴ m seen), so every input here has σ > 0 or the
    // gated "robust" estimator.
    let ctls: Vec<TaskSpaceController> = [
        (Task::Position, 1.0, EstimationMethod::Regularized),
        (Task::Pose, 1.0, EstimationMethod::Robust),
        (Task::Position, 0.0, EstimationMethod::Robust),
        (Task::Pose, 0.0, EstimationMethod::Regularized),
    ]
    .iter()
    .map(|&(task, relax, method)| {
        let mut c = Config::with_segments(4, Parametrization::Paper).unwrap();
        c.estimation.method = method;
        c.estimation.position_noise_m = 2e-4;
        c.controller.task = task;
        c.controller.ki = 0.2;
        c.controller.kd = 0.05;
        c.controller.effort_relaxation = relax;
        TaskSpaceController::from_config(&c).unwrap()
    })
    .collect();
    let arm = Arm::new(4, Parametrization::Paper).unwrap();
    let hi = ctls[0].actuation().limits().1;
    let mut frames = vec![Pose::identity(); 5];
    let mut before = vec![Pose::identity(); 5];
    let mut worst = [(0.0f64, 0usize); 2];
    let mut ulp = [0.0f64; 2];
    let (mut used, mut moved, mut limited, mut singular, mut errors) = (0, 0, 0, 0, 0);
    for case in 0..CASES {
        let ctl = &ctls[case % ctls.len()];
        let straight = rng.below(8) == 0;
        let q = configuration(&mut rng, 4, straight);
        arm.forward_into(&q, &mut frames).unwrap();
        let mut state = ctl.state();
        let on_limit = rng.below(3) == 0;
        let p: Vec<[f64; 4]> = (0..4).map(|_| pressures(&mut rng, hi, on_limit)).collect();
        state.start_from(ctl.actuation(), &p).unwrap();
        state.integral = Vector6::from_fn(|_, _| rng.uniform(-1e-3, 1e-3));
        // History: none, at rest (the last estimate is of these frames), or moving.
        let mut scratch = ctl.scratch();
        match rng.below(3) {
            0 => {}
            k => {
                let mut q0 = q.clone();
                if k == 2 {
                    for v in &mut q0 {
                        *v += rng.uniform(-1e-3, 1e-3);
                    }
                }
                arm.forward_into(&q0, &mut before).unwrap();
                ctl.estimate(&mut scratch, &before).unwrap();
                state.previous_q.copy_from_slice(&scratch.q);
                state.has_previous_q = true;
            }
        }
        let mut goal = frames[4];
        let reach = if rng.below(2) == 0 { 0.01 } else { 0.08 };
        goal.translation.vector += Vector3::from_fn(|_, _| rng.uniform(-reach, reach));
        let target = match ctl.config().task {
            Task::Position => Target::Position(goal.translation.vector),
            Task::Pose => Target::Pose(goal),
        };
        let input = TickInput {
            frames: &frames,
            target: &target,
            target_velocity: None,
            dt: rng.uniform(1e-3, 0.05),
        };
        let mut fused = ctl.state();
        let got = ctl.step(&state, &mut fused, &mut scratch, &input);
        // The estimate's trig serves the segments whose predicted angles are the estimated ones.
        let same = |k: usize| scratch.predicted[k].to_bits() == scratch.q[k].to_bits();
        let reused = (0..4)
            .filter(|i| same(4 * i + 1) && same(4 * i + 2))
            .count();
        if got.is_ok() {
            used += usize::from(reused == 4);
            moved += usize::from(reused < 4);
        }
        // The straightforward tick on `frames`: FK's trig (an empty cache), or, with
        // `same_trig`, the estimate's (then only the reimplemented solve pieces can differ).
        let straightforward = |frames: &[Pose], same_trig: bool| {
            let mut next = ctl.state();
            let mut rs = ctl.scratch();
            let input = TickInput { frames, ..input };
            REFERENCE.with(|r| r.set(true));
            let info = ctl.estimate(&mut rs, frames).and_then(|()| {
                if !same_trig {
                    rs.trig.fill(CachedTrig::default());
                }
                ctl.step_estimated(&state, &mut next, &mut rs, &input)
            });
            REFERENCE.with(|r| r.set(false));
            info.map(|i| (i, next))
        };
        let (got, (want, reference)) = match (got, straightforward(&frames, false)) {
            (Ok(g), Ok(w)) => (g, w),
            (Err(g), Err(w)) => {
                assert_eq!(g.to_string(), w.to_string(), "case {case}");
                errors += 1;
                continue;
            }
            (g, w) => panic!("case {case}: fused {g:?}, straightforward {w:?}"),
        };
        // Everything but the trig is the former arithmetic, bit for bit.
        let (same, same_state) = straightforward(&frames, true).unwrap();
        assert_eq!(got, same, "case {case}");
        assert_eq!(fused, same_state, "case {case}");
        limited += usize::from(want.pressure_limited);
        singular += usize::from(want.damping > 0.0);
        assert_eq!(got.pressure_limited, want.pressure_limited, "case {case}");
        assert_eq!(got.rate_limited, want.rate_limited, "case {case}");
        assert_eq!(fused.saturated, reference.saturated, "case {case}");
        let flat = |s: &ControllerState, i: &StepInfo| -> Vec<f64> {
            let mut v = s.pressures.as_flattened().to_vec();
            v.extend(s.torques.as_flattened());
            v.extend(s.integral.iter());
            v.extend(s.previous_error.iter());
            v.extend(&s.previous_q);
            v.extend([i.position_error_m, i.orientation_error_rad, i.damping]);
            v
        };
        let difference = |a: &[f64], b: &[f64]| {
            a.iter()
                .zip(b)
                .map(|(x, y)| (x - y).abs() / x.abs().max(y.abs()).max(1.0))
                .fold(0.0f64, f64::max)
        };
        let b = flat(&reference, &want);
        let diff = difference(&flat(&fused, &got), &b);
        // How far the straightforward tick itself moves when one frame coordinate moves by
        // an ulp: the scale of a rounding difference at this input.
        let mut nudged = frames.clone();
        nudged[2].translation.vector.x = nudged[2].translation.vector.x.next_up();
        let sensitivity = match straightforward(&nudged, false) {
            Ok((i, s)) => difference(&flat(&s, &i), &b),
            Err(_) => 0.0,
        };
        let k = usize::from(want.damping > 0.0 || want.pressure_limited);
        if diff > worst[k].0 {
            worst[k] = (diff, case);
        }
        ulp[k] = ulp[k].max(sensitivity);
    }
    eprintln!(
        "largest relative difference fused vs straightforward: well-conditioned {:?}, on \
         faces or damped {:?}; the straightforward tick against itself with one frame \
         coordinate 1 ulp off: {:e}, {:e}",
        worst[0], worst[1], ulp[0], ulp[1]
    );
    assert!(
        worst[0].0 <= WELL_CONDITIONED_BOUND,
        "well conditioned: {:?}",
        worst[0]
    );
    assert!(
        worst[1].0 <= ILL_CONDITIONED_BOUND,
        "on faces or damped: {:?}",
        worst[1]
    );
    // The inputs reach every branch that matters.
    assert!(used > CASES / 4, "estimate's trig used in {used} cases");
    assert!(moved > CASES / 10, "{moved} cases moving");
    assert!(limited > CASES / 10, "{limited} cases on the faces");
    assert!(singular > CASES / 100, "{singular} damped cases");
    assert!(errors < CASES / 100, "{errors} errors");
}

/// The estimate's sines and cosines of the paper angles (from the tip axis) are libm's of the
/// rounded angles to a few ulps: ≤ 4.5e-16 on 10⁵ unit and slightly non-unit axes over the
/// whole sphere, the bends near the pole and near `z_y = ±1` included.
#[test]
fn tip_axis_trig_is_sin_cos_of_the_angles() {
    let mut rng = Rng::new(0x7A);
    let mut worst = 0.0f64;
    for k in 0..100_000 {
        let z = match k % 4 {
            0 => Vector3::new(
                rng.uniform(-1.0, 1.0),
                rng.uniform(-1.0, 1.0),
                rng.uniform(-1.0, 1.0),
            ),
            1 => Vector3::new(
                rng.uniform(-1e-6, 1e-6),
                rng.uniform(-1e-6, 1e-6),
                rng.uniform(-1.0, 1.0).signum(),
            ),
            2 => Vector3::new(rng.uniform(-1e-4, 1e-4), 1.0, rng.uniform(-1e-4, 1e-4)),
            _ => Vector3::new(rng.angle(), rng.angle(), 1.0),
        };
        let z = z.normalize() * (1.0 + rng.uniform(-1e-7, 1e-7));
        let (t1, t2) = tip_axis_angles(&z, Parametrization::Paper);
        let got = tip_axis_trig(&z, t1);
        let want = paper_trig(t1, t2);
        for (g, w) in got.iter().zip(&want) {
            worst = worst.max((g - w).abs());
        }
    }
    assert!(worst <= 4.5e-16, "largest difference {worst:e}");
}

/// The fixed-size projection is the former one bit for bit on 10⁵ random Jacobians, from well
/// conditioned to rank-deficient (one row a combination of two others, up to rounding), every
/// mask.
#[test]
fn null_space_projection_equals_the_reference() {
    let mut rng = Rng::new(0x4E);
    for k in 0..100_000 {
        let cols = 12 + 4 * rng.below(2);
        let mut j = Matrix6xX::from_fn(cols, |_, _| rng.uniform(-1.0, 1.0));
        // Shrink one row toward a combination of the others: ill-conditioned, not singular.
        let t = if k % 7 == 0 {
            0.0
        } else {
            10f64.powf(rng.uniform(-8.0, 0.0))
        };
        let mix = j.row(0) * 0.5 + j.row(1) * 0.5;
        let row = j.row(2) * t + mix * (1.0 - t);
        j.set_row(2, &row);
        let mask = match k % 3 {
            0 => [true, true, true, false, false, false],
            1 => [true; 6],
            _ => std::array::from_fn(|_| rng.below(2) == 0),
        };
        let r: Vec<f64> = (0..cols).map(|_| rng.uniform(-1.0, 1.0)).collect();
        let (mut a, mut b) = (r.clone(), r.clone());
        solve::relax_in_null_space(&j, &mask, &mut a);
        reference_relax_in_null_space(&j, &mask, &mut b);
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(x.to_bits(), y.to_bits(), "case {k}: {x} vs {y}");
        }
    }
}
