//! Criterion latency benches of the single-configuration hot paths (`docs/architecture.md`, "Performance") on the paper's
//! 4-segment, 16-DoF arm in a fixed, bent, seeded configuration.
//!
//! Targets (one core): FK ≤ 60 ns, FK + Jacobian ≤ 120 ns, damped pseudo-inverse ≤ 150 ns,
//! frame → q ≤ 60 ns. Run:
//!
//! ```text
//! cargo bench -p puj-core --bench core -- --warm-up-time 1 --measurement-time 3
//! ```

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{DMatrix, Matrix6xX, MatrixXx6, Vector6};
use puj_core::pinv::{pinv_damped, pinv_svd};
use puj_core::{Arm, DampedLeastSquares, Parametrization, PccArm, Pose};

const SEGMENTS: usize = 4;
const SEED: u64 = 0x5EED_2024;

/// SplitMix64: a tiny seeded generator so the configuration is the same on every machine.
struct SplitMix(u64);

impl SplitMix {
    fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }
    /// Magnitude in [lo, hi], random sign: bent away from the straight pose.
    fn bent(&mut self, lo: f64, hi: f64) -> f64 {
        let m = self.uniform(lo, hi);
        if self.next_f64() < 0.5 { -m } else { m }
    }
}

/// A bent PUJ configuration: d in [0.05, 0.09] m, |θ| in [0.2, 0.9] rad.
fn bent_q(rng: &mut SplitMix) -> Vec<f64> {
    (0..SEGMENTS)
        .flat_map(|_| {
            [
                rng.uniform(0.05, 0.09),
                rng.bent(0.2, 0.9),
                rng.bent(0.2, 0.9),
                rng.uniform(0.05, 0.09),
            ]
        })
        .collect()
}

/// A bent PCC configuration: φ in (−π, π), ψ in [0.3, 1.1] rad, l in [0.13, 0.17] m.
fn bent_c(rng: &mut SplitMix) -> Vec<f64> {
    (0..SEGMENTS)
        .flat_map(|_| {
            [
                rng.uniform(-3.0, 3.0),
                rng.uniform(0.3, 1.1),
                rng.uniform(0.13, 0.17),
            ]
        })
        .collect()
}

fn name(p: Parametrization) -> &'static str {
    p.name()
}

fn kinematics(c: &mut Criterion) {
    // Same-run baseline: the 2n = 8 `sin_cos` calls that paper-parametrized FK cannot avoid.
    let angles: Vec<f64> = {
        let mut rng = SplitMix(SEED);
        bent_q(&mut rng)
            .chunks(4)
            .flat_map(|s| [s[1], s[2]])
            .collect()
    };
    c.bench_function("baseline/sin_cos_x8", |b| {
        b.iter(|| {
            let mut acc = 0.0;
            for a in black_box(&angles) {
                let (s, co) = a.sin_cos();
                acc += s + co;
            }
            black_box(acc)
        })
    });

    for p in [Parametrization::Paper, Parametrization::TorsionFree] {
        let mut rng = SplitMix(SEED);
        let arm = Arm::new(SEGMENTS, p).unwrap();
        let q = bent_q(&mut rng);
        let mut data = arm.data();

        c.bench_function(&format!("fk/{}", name(p)), |b| {
            b.iter(|| {
                arm.forward(black_box(&q), &mut data).unwrap();
                black_box(&data.frames);
            })
        });

        c.bench_function(&format!("tip/{}", name(p)), |b| {
            b.iter(|| black_box(arm.tip(black_box(&q)).unwrap()))
        });

        c.bench_function(&format!("jacobian_analytic/{}", name(p)), |b| {
            b.iter(|| {
                arm.jacobian(black_box(&q), &mut data).unwrap();
                black_box(&data.jacobian);
            })
        });

        c.bench_function(&format!("jacobian_fd/{}", name(p)), |b| {
            b.iter(|| {
                arm.jacobian_finite_difference(black_box(&q), 1e-6, &mut data)
                    .unwrap();
                black_box(&data.jacobian);
            })
        });

        // Frame → q on the frames this configuration produces (any world frame works alike).
        arm.forward(&q, &mut data).unwrap();
        let frames: Vec<Pose> = data.frames.clone();
        let mut q_est = vec![0.0; arm.dof()];
        arm.estimate_into(&frames, &mut q_est).unwrap();
        assert!(
            q_est.iter().zip(&q).all(|(a, b)| (a - b).abs() < 1e-9),
            "estimate(forward(q)) != q for {p:?}"
        );
        c.bench_function(&format!("estimate/{}", name(p)), |b| {
            b.iter(|| {
                arm.estimate_into(black_box(&frames), &mut q_est).unwrap();
                black_box(&q_est);
            })
        });
    }
}

fn pseudo_inverse(c: &mut Criterion) {
    for p in [Parametrization::Paper, Parametrization::TorsionFree] {
        let mut rng = SplitMix(SEED);
        let arm = Arm::new(SEGMENTS, p).unwrap();
        let q = bent_q(&mut rng);
        let mut data = arm.data();
        arm.jacobian(&q, &mut data).unwrap();
        let j: Matrix6xX<f64> = data.jacobian.clone();
        let jd = DMatrix::from_fn(6, arm.dof(), |r, k| j[(r, k)]);
        let dls = DampedLeastSquares::default();
        let active = [true; 6];
        let mut out = MatrixXx6::<f64>::zeros(arm.dof());
        let u = Vector6::new(0.01, -0.02, 0.005, 0.1, -0.05, 0.02);
        let mut dq = vec![0.0; arm.dof()];

        c.bench_function(&format!("pinv_svd/{}", name(p)), |b| {
            b.iter(|| black_box(pinv_svd(black_box(&jd), None).unwrap()))
        });
        c.bench_function(&format!("pinv_damped_const/{}", name(p)), |b| {
            b.iter(|| black_box(pinv_damped(black_box(&jd), 0.02).unwrap()))
        });
        c.bench_function(&format!("dls_pinv_into/{}", name(p)), |b| {
            b.iter(|| {
                black_box(dls.pinv_into(black_box(&j), &active, &mut out).unwrap());
                black_box(&out);
            })
        });
        c.bench_function(&format!("dls_solve/{}", name(p)), |b| {
            b.iter(|| {
                black_box(
                    dls.solve(black_box(&j), &active, black_box(&u), &mut dq)
                        .unwrap(),
                );
                black_box(&dq);
            })
        });
        c.bench_function(&format!("jacobian_dls_pinv/{}", name(p)), |b| {
            b.iter(|| {
                arm.jacobian(black_box(&q), &mut data).unwrap();
                black_box(dls.pinv_into(&data.jacobian, &active, &mut out).unwrap());
                black_box(&out);
            })
        });
    }

    // The straight pose is singular (d1, d2 columns coincide): the damped path must still hold.
    let arm = Arm::new(SEGMENTS, Parametrization::Paper).unwrap();
    let mut data = arm.data();
    arm.jacobian(&arm.rest_configuration(), &mut data).unwrap();
    let j = data.jacobian.clone();
    let dls = DampedLeastSquares::default();
    let mut out = MatrixXx6::<f64>::zeros(arm.dof());
    c.bench_function("dls_pinv_into/paper_straight", |b| {
        b.iter(|| {
            black_box(dls.pinv_into(black_box(&j), &[true; 6], &mut out).unwrap());
            black_box(&out);
        })
    });
}

fn pcc(c: &mut Criterion) {
    let mut rng = SplitMix(SEED);
    let arm = PccArm::new(SEGMENTS).unwrap();
    let cfg = bent_c(&mut rng);
    let mut frames = vec![Pose::identity(); SEGMENTS + 1];
    let mut jac = Matrix6xX::<f64>::zeros(arm.dof());
    c.bench_function("pcc_fk", |b| {
        b.iter(|| {
            arm.forward_into(black_box(&cfg), &mut frames).unwrap();
            black_box(&frames);
        })
    });
    c.bench_function("pcc_jacobian", |b| {
        b.iter(|| {
            arm.jacobian_into(black_box(&cfg), &mut frames, &mut jac)
                .unwrap();
            black_box(&jac);
        })
    });
    arm.forward_into(&cfg, &mut frames).unwrap();
    let measured = frames.clone();
    let mut c_est = vec![0.0; arm.dof()];
    c.bench_function("pcc_estimate", |b| {
        b.iter(|| {
            arm.estimate_into(black_box(&measured), 1e-6, &mut c_est)
                .unwrap();
            black_box(&c_est);
        })
    });
}

criterion_group!(benches, kinematics, pseudo_inverse, pcc);
criterion_main!(benches);
