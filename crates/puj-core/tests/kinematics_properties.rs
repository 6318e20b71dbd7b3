//! Seeded property tests of the kinematic core: estimation inverts forward kinematics, the
//! analytic Jacobians match central differences, the PCC fit inverts the PCC transform, and no
//! input — however hostile — makes anything panic.

use nalgebra::{DMatrix, Matrix6xX, Vector3};
use proptest::prelude::*;
use proptest::test_runner::{Config as PtConfig, RngSeed};

use puj_core::pinv::{DampedLeastSquares, pinv_svd};
use puj_core::so3::{self, Pose};
use puj_core::{Arm, EstimationMethod, Estimator, Parametrization, PccArm, pcc};

fn config(cases: u32, seed: u64) -> PtConfig {
    PtConfig {
        cases,
        rng_seed: RngSeed::Fixed(seed),
        failure_persistence: None,
        ..PtConfig::default()
    }
}

/// An angle with magnitude in [0.06, 1.5] rad (above the ε = 0.05 gate), either sign.
fn bend() -> impl Strategy<Value = f64> {
    (0.06..1.5f64, any::<bool>()).prop_map(|(m, neg)| if neg { -m } else { m })
}

/// A segment (d1, θ1, θ2, d2); a quarter of them planar.
fn segment() -> impl Strategy<Value = [f64; 4]> {
    (0.01..0.15f64, bend(), bend(), 0.01..0.15f64, 0..8u8).prop_map(|(d1, t1, t2, d2, k)| match k {
        0 => [d1, 0.0, t2, d2],
        1 => [d1, t1, 0.0, d2],
        _ => [d1, t1, t2, d2],
    })
}

fn world() -> impl Strategy<Value = Pose> {
    (
        prop::array::uniform3(-3.0..3.0f64),
        prop::array::uniform3(-2.0..2.0f64),
    )
        .prop_map(|(w, p)| so3::pose(so3::exp(&Vector3::from(w)), Vector3::from(p)))
}

/// Forward kinematics of `q` on `arm`, moved into the world frame `w`, estimated back with
/// `method`: asserts `q` is recovered to 1e-9 and returns the frames and the estimate.
fn fit(
    arm: &Arm,
    p: Parametrization,
    method: EstimationMethod,
    q: &[f64],
    w: &Pose,
) -> (Vec<Pose>, Vec<f64>) {
    let mut frames = vec![Pose::identity(); arm.n_segments() + 1];
    arm.forward_into(q, &mut frames).unwrap();
    for f in frames.iter_mut() {
        *f = w * *f;
    }
    let est = Estimator {
        method,
        epsilon_rad: 0.05,
        position_noise_m: 0.0,
        orthonormality_tolerance: 1e-6,
    };
    let mut q_hat = vec![0.0; q.len()];
    arm.estimate_with(&frames, &est, &mut q_hat, None).unwrap();
    for (k, (a, b)) in q.iter().zip(&q_hat).enumerate() {
        assert!(
            (a - b).abs() < 1e-9,
            "{p:?} {method:?} q[{k}]: {a} vs {b}; q = {q:?}"
        );
    }
    (frames, q_hat)
}

fn roundtrip(p: Parametrization, method: EstimationMethod, segs: &[[f64; 4]], w: &Pose) {
    let arm = Arm::new(segs.len(), p).unwrap();
    let q: Vec<f64> = segs.iter().flatten().copied().collect();
    fit(&arm, p, method, &q, w);
}

proptest! {
    #![proptest_config(config(10_000, 0x5EED_0001))]
    #[test]
    fn estimate_inverts_forward_paper(segs in prop::collection::vec(segment(), 4), w in world()) {
        roundtrip(Parametrization::Paper, EstimationMethod::Regularized, &segs, &w);
        roundtrip(Parametrization::Paper, EstimationMethod::Robust, &segs, &w);
        roundtrip(Parametrization::Paper, EstimationMethod::Paper, &segs, &w);
    }
}

proptest! {
    #![proptest_config(config(10_000, 0x5EED_0002))]
    #[test]
    fn estimate_inverts_forward_torsion_free(segs in prop::collection::vec(segment(), 4), w in world()) {
        roundtrip(Parametrization::TorsionFree, EstimationMethod::Regularized, &segs, &w);
        roundtrip(Parametrization::TorsionFree, EstimationMethod::Robust, &segs, &w);
    }
}

/// Frames from the twist-aware model's own forward kinematics with random twists, in a random
/// world frame, are fitted exactly (q to 1e-9, tip to 1e-9 m).
fn roundtrip_twist(p: Parametrization, method: EstimationMethod, segs: &[[f64; 5]], w: &Pose) {
    let arm = Arm::new(segs.len(), p).unwrap().with_twist(true);
    let q: Vec<f64> = segs.iter().flatten().copied().collect();
    let (frames, q_hat) = fit(&arm, p, method, &q, w);
    let tip = w * arm.tip(&q_hat).unwrap();
    let miss = (tip.translation.vector - frames[segs.len()].translation.vector).norm();
    assert!(miss < 1e-9, "{p:?} tip {miss}");
}

fn twisted_segment() -> impl Strategy<Value = [f64; 5]> {
    (segment(), -3.0..3.0f64).prop_map(|(s, g)| [s[0], s[1], s[2], s[3], g])
}

proptest! {
    #![proptest_config(config(5_000, 0x5EED_0011))]
    #[test]
    fn estimate_inverts_forward_with_twist(
        segs in prop::collection::vec(twisted_segment(), 4),
        w in world(),
    ) {
        for p in [Parametrization::Paper, Parametrization::TorsionFree] {
            roundtrip_twist(p, EstimationMethod::Regularized, &segs, &w);
            roundtrip_twist(p, EstimationMethod::Robust, &segs, &w);
        }
    }
}

fn central_difference_jacobian(arm: &Arm, q: &[f64]) -> Matrix6xX<f64> {
    let h = 1e-6;
    let r0t = arm.tip(q).unwrap().rotation.matrix().transpose();
    Matrix6xX::from_fn(q.len(), |r, k| {
        let (mut qp, mut qm) = (q.to_vec(), q.to_vec());
        qp[k] += h;
        qm[k] -= h;
        let (tp, tm) = (arm.tip(&qp).unwrap(), arm.tip(&qm).unwrap());
        if r < 3 {
            (tp.translation.vector[r] - tm.translation.vector[r]) / (2.0 * h)
        } else {
            let w = (tp.rotation.matrix() - tm.rotation.matrix()) / (2.0 * h) * r0t;
            [w[(2, 1)], w[(0, 2)], w[(1, 0)]][r - 3]
        }
    })
}

proptest! {
    #![proptest_config(config(500, 0x5EED_0003))]
    #[test]
    fn analytic_jacobian_matches_central_differences(
        segs in prop::collection::vec(segment(), 1..6), tf in any::<bool>()
    ) {
        let p = if tf { Parametrization::TorsionFree } else { Parametrization::Paper };
        let arm = Arm::new(segs.len(), p).unwrap();
        let q: Vec<f64> = segs.iter().flatten().copied().collect();
        let mut data = arm.data();
        arm.jacobian(&q, &mut data).unwrap();
        let fd = central_difference_jacobian(&arm, &q);
        let err = (&data.jacobian - fd).amax();
        prop_assert!(err < 1e-8, "{p:?} err {err} at {q:?}");
    }

    #[test]
    fn twist_jacobian_matches_central_differences(
        segs in prop::collection::vec(twisted_segment(), 1..6), tf in any::<bool>()
    ) {
        let p = if tf { Parametrization::TorsionFree } else { Parametrization::Paper };
        let arm = Arm::new(segs.len(), p).unwrap().with_twist(true);
        let q: Vec<f64> = segs.iter().flatten().copied().collect();
        let mut data = arm.data();
        arm.jacobian(&q, &mut data).unwrap();
        let fd = central_difference_jacobian(&arm, &q);
        let err = (&data.jacobian - fd).amax();
        prop_assert!(err < 1e-8, "{p:?} err {err} at {q:?}");
    }

    #[test]
    fn pcc_fit_inverts_transform(phi in -3.1..3.1f64, psi in 0.0..3.0f64, l in 0.01..0.5f64) {
        let (a, b, c) = pcc::from_transform(&pcc::transform(phi, psi, l));
        prop_assert!((c - l).abs() < 1e-12);
        prop_assert!((b - psi).abs() < 1e-9);
        if psi > 1e-6 {
            prop_assert!((a - phi).abs() < 1e-9, "{phi} {psi}: {a}");
        }
    }

    #[test]
    fn pcc_to_torsion_free_puj_is_exact(phi in -3.1..3.1f64, psi in 0.0..3.0f64, l in 0.01..0.5f64) {
        let q = pcc::to_puj(phi, psi, l, Parametrization::TorsionFree);
        let a = puj_core::segment_transform(q, Parametrization::TorsionFree).to_homogeneous();
        let b = pcc::transform(phi, psi, l).to_homogeneous();
        prop_assert!((a - b).amax() < 1e-12);
    }

    #[test]
    fn pcc_jacobian_matches_central_differences(
        c in prop::collection::vec((-3.0..3.0f64, 0.0..2.5f64, 0.05..0.3f64), 1..5)
    ) {
        let arm = PccArm::new(c.len()).unwrap();
        let cv: Vec<f64> = c.iter().flat_map(|&(a, b, l)| [a, b, l]).collect();
        let mut frames = vec![Pose::identity(); c.len() + 1];
        let mut j = Matrix6xX::zeros(cv.len());
        arm.jacobian_into(&cv, &mut frames, &mut j).unwrap();
        let tip = |x: &[f64]| {
            let mut f = vec![Pose::identity(); c.len() + 1];
            arm.forward_into(x, &mut f).unwrap();
            f[c.len()]
        };
        let h = 1e-6;
        let r0t = tip(&cv).rotation.matrix().transpose();
        for k in 0..cv.len() {
            let (mut p, mut m) = (cv.clone(), cv.clone());
            p[k] += h;
            m[k] -= h;
            let (tp, tm) = (tip(&p), tip(&m));
            let v = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
            let w = (tp.rotation.matrix() - tm.rotation.matrix()) / (2.0 * h) * r0t;
            let w = Vector3::new(w[(2, 1)], w[(0, 2)], w[(1, 0)]);
            for r in 0..3 {
                prop_assert!((j[(r, k)] - v[r]).abs() < 1e-7, "col {k} row {r}");
                prop_assert!((j[(r + 3, k)] - w[r]).abs() < 1e-7, "col {k} row {}", r + 3);
            }
        }
    }

    #[test]
    fn damped_pinv_is_finite_and_exact_when_well_conditioned(
        entries in prop::collection::vec(-1.0..1.0f64, 6 * 16), scale in 1e-6..1e3f64
    ) {
        let j = Matrix6xX::from_column_slice(&entries) * scale;
        let dls = DampedLeastSquares { damping: 0.05, singular_threshold: 1e-3 };
        let mut out = nalgebra::MatrixXx6::zeros(16);
        let lambda = dls.pinv_into(&j, &[true; 6], &mut out).unwrap();
        prop_assert!(out.iter().all(|v| v.is_finite()));
        if lambda == 0.0 {
            let svd = pinv_svd(&DMatrix::from_fn(6, 16, |r, c| j[(r, c)]), None).unwrap();
            let err = (DMatrix::from_fn(16, 6, |r, c| out[(r, c)]) - &svd).amax();
            prop_assert!(err < 1e-8 * svd.amax().max(1.0), "err {err}");
        }
    }
}

/// Any f64, with the special values over-represented.
fn hostile() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(f64::MAX),
        Just(-f64::MIN_POSITIVE),
        Just(0.0),
        any::<f64>(),
        -10.0..10.0f64,
    ]
}

proptest! {
    #![proptest_config(config(3_000, 0x5EED_0004))]
    #[test]
    fn hostile_input_never_panics(q in prop::collection::vec(hostile(), 0..20),
                                  m in prop::collection::vec(hostile(), 80)) {
        for p in [Parametrization::Paper, Parametrization::TorsionFree] {
            let arm = Arm::new(4, p).unwrap();
            let mut data = arm.data();
            let _ = arm.forward(&q, &mut data);
            let _ = arm.jacobian(&q, &mut data);
            let _ = arm.jacobian_finite_difference(&q, 1e-6, &mut data);
            let _ = arm.tip(&q);
            let frames: Vec<Pose> = (0..5)
                .map(|i| {
                    let mm = nalgebra::Matrix4::from_row_slice(&m[16 * i..16 * i + 16]);
                    so3::pose(mm.fixed_view::<3, 3>(0, 0).into_owned(),
                              mm.fixed_view::<3, 1>(0, 3).into_owned())
                })
                .collect();
            let mut out = vec![0.0; 16];
            let r = arm.estimate_into(&frames, &mut out);
            if r.is_ok() {
                prop_assert!(out.iter().all(|v| !v.is_nan()));
            }
        }
        if q.len() == 12 {
            let pcc = PccArm::new(4).unwrap();
            let mut f = vec![Pose::identity(); 5];
            let _ = pcc.forward_into(&q, &mut f);
        }
    }
}
