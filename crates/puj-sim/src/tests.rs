//! Validation of the simulator against analytic solutions (`docs/math.md`, "The simulator"). Every expected value
//! is computed here from closed-form formulas, never from the simulator's own output.

use std::f64::consts::PI;

use nalgebra::Vector3;
use proptest::prelude::*;

use super::*;
use puj_core::config::{Config, CrossSection, SegmentLengths};
use puj_core::kinematics::Arm;
use puj_core::pcc::{self, PccArm};

/// A slender isotropic circular rod of one or more segments, no gravity.
fn slender(segments: usize, length: f64, radius: f64, elements: usize) -> Config {
    let mut c = Config::with_segments(segments, Default::default()).unwrap();
    c.arm.segment_length_m = SegmentLengths::All(length / segments as f64);
    c.material.cross_section = CrossSection::Circle;
    c.material.radius_m = Some(radius);
    c.material.width_m = None;
    c.material.youngs_modulus_pa = 1.0e9;
    c.material.poisson_ratio = 0.5;
    c.sim.elements_per_segment = elements;
    c.sim.gravity_m_s2 = [0.0; 3];
    c.validate().unwrap();
    c
}

fn ei_circle(c: &Config) -> f64 {
    let r = c.material.radius_m.unwrap();
    c.material.youngs_modulus_pa * PI * r.powi(4) / 4.0
}

fn no_gravity() -> Loads {
    Loads::unloaded(Vector3::zeros())
}

#[test]
fn bisshopp_drucker_cantilever() {
    // α = P L² / EI → (deflection / L, shortening / L, tip angle).
    let table = [
        (0.5, 0.16214, 0.01592, 0.24453),
        (1.0, 0.30172, 0.05643, 0.46135),
        (2.0, 0.49346, 0.16064, 0.78175),
        (5.0, 0.71379, 0.38763, 1.21537),
        (10.0, 0.81061, 0.55500, 1.43029),
    ];
    let l = 1.0;
    let c = slender(1, l, 0.005, 40);
    let ei = ei_circle(&c);
    let mut sim = SoftArmSim::from_config(&c).unwrap();
    for (alpha, dx, short, angle) in table {
        let mut loads = no_gravity();
        loads.tip_force_n = Vector3::new(alpha * ei / (l * l), 0.0, 0.0);
        let s = sim.solve_static(&[[0.0; 4]], &loads).unwrap();
        assert!(s.converged, "α = {alpha}: residual {}", s.residual);
        let tip = s.frames[1];
        let p = tip.translation.vector;
        assert!(
            (p.x / l - dx).abs() < 0.002,
            "α = {alpha}: deflection {} vs {dx}",
            p.x / l
        );
        assert!(
            (1.0 - p.z / l - short).abs() < 0.002,
            "α = {alpha}: shortening {}",
            1.0 - p.z / l
        );
        let r = tip.rotation.matrix();
        let th = r[(0, 2)].atan2(r[(2, 2)]);
        assert!(
            (th - angle).abs() < 0.002,
            "α = {alpha}: angle {th} vs {angle}"
        );
    }
}

#[test]
fn pure_moment_gives_a_circle() {
    let l = 1.0;
    let c = slender(2, l, 0.005, 20);
    let ei = ei_circle(&c);
    let mut sim = SoftArmSim::from_config(&c).unwrap();
    for bend in [0.3, 2.0, 5.0] {
        let kappa = bend / l;
        let mut loads = no_gravity();
        loads.tip_moment_nm = Vector3::new(0.0, kappa * ei, 0.0);
        let s = sim.solve_static(&[[0.0; 4]; 2], &loads).unwrap();
        assert!(s.converged);
        let expected = Vector3::new(
            (1.0 - (kappa * l).cos()) / kappa,
            0.0,
            (kappa * l).sin() / kappa,
        );
        let err = (s.frames[2].translation.vector - expected).norm();
        assert!(err < 1e-6 * l, "bend {bend}: tip error {err}");
        for (p, sa) in s.centerline.iter().zip(&s.arc_length) {
            let e = Vector3::new(
                (1.0 - (kappa * sa).cos()) / kappa,
                0.0,
                (kappa * sa).sin() / kappa,
            );
            assert!((p - e).norm() < 1e-6 * l);
        }
    }
}

#[test]
fn end_moment_gives_a_helix() {
    // |M| at angle a to the rod axis: helix about the moment axis with curvature (M/EI) sin a
    // and torsion (M/EI) cos a, i.e. radius sin a · EI/M and axial advance s cos a; GJ ≠ EI.
    let l = 1.0;
    let c = slender(1, l, 0.005, 50);
    let ei = ei_circle(&c);
    let mut sim = SoftArmSim::from_config(&c).unwrap();
    for (mag, a) in [(4.0, 0.6f64), (9.0, 1.2), (2.0, 0.3)] {
        let m = mag * ei / l;
        let axis = Vector3::new(a.sin(), 0.0, a.cos());
        let mut loads = no_gravity();
        loads.tip_moment_nm = axis * m;
        let s = sim.solve_static(&[[0.0; 4]], &loads).unwrap();
        assert!(s.converged);
        let radius = a.sin() * ei / m;
        // At s = 0 the principal normal is −y, so the axis passes through −radius·e_y.
        let c0 = Vector3::new(0.0, -radius, 0.0);
        for (p, sa) in s.centerline.iter().zip(&s.arc_length) {
            let d = p - c0;
            let along = d.dot(&axis);
            let radial = (d - axis * along).norm();
            assert!(
                (radial - radius).abs() < 1e-7 * l,
                "radius {radial} vs {radius}"
            );
            assert!(
                (along - sa * a.cos()).abs() < 1e-7 * l,
                "advance {along} vs {}",
                sa * a.cos()
            );
        }
    }
}

#[test]
fn timoshenko_cantilever_matches_pyelastica_formula() {
    let mut c = Config::with_segments(1, Default::default()).unwrap();
    c.arm.segment_length_m = SegmentLengths::All(3.0);
    c.material.cross_section = CrossSection::Circle;
    c.material.radius_m = Some(0.25);
    c.material.width_m = None;
    c.material.youngs_modulus_pa = 1e6;
    c.material.shear_modulus_pa = Some(1e4);
    c.material.density_kg_m3 = 5000.0;
    c.material.shear_coefficient = Some(4.0 / 3.0);
    c.sim.elements_per_segment = 100;
    c.sim.gravity_m_s2 = [0.0; 3];
    let mut sim = SoftArmSim::from_config(&c).unwrap();
    let mut loads = no_gravity();
    let f = 15.0;
    loads.tip_force_n = Vector3::new(-f, 0.0, 0.0);
    let s = sim.solve_static(&[[0.0; 4]], &loads).unwrap();
    assert!(s.converged);
    let (l, ei, aga) = (
        3.0,
        1e6 * PI * 0.25f64.powi(4) / 4.0,
        4.0 / 3.0 * 1e4 * PI * 0.0625,
    );
    assert!((ei - 3067.96).abs() < 0.01 && (aga - 2617.99).abs() < 0.01);
    let y = |sa: f64| f * sa / aga + f * l * sa * sa / (2.0 * ei) - f * sa.powi(3) / (6.0 * ei);
    let tip = -s.frames[1].translation.x;
    assert!((y(l) - 0.06119).abs() < 1e-5);
    assert!((tip - y(l)).abs() < 0.005 * y(l), "tip {tip} vs {}", y(l));
    for (p, sa) in s.centerline.iter().zip(&s.arc_length) {
        assert!(
            (-p.x - y(*sa)).abs() < 0.01 * y(l),
            "s = {sa}: {} vs {}",
            -p.x,
            y(*sa)
        );
    }
}

/// `(φ, ψ, l)` of the arc of one paper-arm segment under pressures `p` alone, from the section
/// formulas (square w = 0.1 m, E = 1 MPa, s = 5e-3 m², a1 = 0.05, a2 = 0.10, L = 0.15).
fn paper_arc(p: [f64; 4]) -> (f64, f64, f64) {
    let (w, e, s, lx, ly, l) = (0.1f64, 1e6, 5e-3, 0.025, 0.025, 0.15);
    let ei = e * w.powi(4) / 12.0;
    let ea = e * w * w;
    let xy = [(-ly, lx), (ly, lx), (-ly, -lx), (ly, -lx)];
    let (mut f, mut mx, mut my) = (0.0, 0.0, 0.0);
    for (pj, (x, y)) in p.iter().zip(xy) {
        f += pj * s;
        mx += y * pj * s;
        my -= x * pj * s;
    }
    let ux = mx / ei;
    let uy = my / ei;
    (f64::atan2(-ux, uy), l * ux.hypot(uy), l * (1.0 + f / ea))
}

#[test]
fn single_chamber_signs_follow_design() {
    // p1 alone bends toward +x and −y: θ1 > 0, θ2 > 0 (paper convention).
    let mut c = Config::with_segments(1, Default::default()).unwrap();
    c.sim.gravity_m_s2 = [0.0; 3];
    let mut sim = SoftArmSim::from_config(&c).unwrap();
    let s = sim
        .solve_static(&[[2.0e5, 0.0, 0.0, 0.0]], &no_gravity())
        .unwrap();
    let p = s.frames[1].translation.vector;
    assert!(p.x > 0.01 && p.y < -0.01, "{p}");
    let arm = Arm::from_config(&c).unwrap();
    let mut q = vec![0.0; 4];
    arm.estimate_into(&s.frames, &mut q).unwrap();
    assert!(q[1] > 0.1 && q[2] > 0.1, "{q:?}");
    // Full-scale single pair (p1, p3 at max): about 64° per segment, as documented.
    let s = sim
        .solve_static(&[[2.5e5, 0.0, 2.5e5, 0.0]], &no_gravity())
        .unwrap();
    let z = s.frames[1].rotation.matrix().column(2).into_owned();
    let bend = z.z.acos().to_degrees();
    assert!((bend - 64.46).abs() < 0.05, "{bend}");
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, rng_seed: proptest::test_runner::RngSeed::Fixed(7), failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn actuation_alone_gives_exact_arcs(p in proptest::collection::vec(-1.0e5..2.5e5f64, 16)) {
        let mut c = Config::with_segments(4, Default::default()).unwrap();
        c.sim.gravity_m_s2 = [0.0; 3];
        // The Lie-group (RKMK4) shooting integrates a constant strain exactly, at any step
        // count: only round-off remains (~1e-15 m, rad); one step per element to show it.
        c.sim.static_steps_per_element = 1;
        let mut sim = SoftArmSim::from_config(&c).unwrap();
        let pr: Vec<[f64; 4]> = p.chunks(4).map(|r| [r[0], r[1], r[2], r[3]]).collect();
        let s = sim.solve_static(&pr, &no_gravity()).unwrap();
        prop_assert!(s.converged);
        for i in 0..4 {
            let (phi, psi, l) = paper_arc(pr[i]);
            let expected = pcc::transform(phi, psi, l);
            let got = s.frames[i].inverse() * s.frames[i + 1];
            let dp = (got.translation.vector - expected.translation.vector).norm();
            let dr = (got.rotation.matrix() - expected.rotation.matrix()).amax();
            prop_assert!(dp < 1e-12 && dr < 1e-12, "segment {i}: dp {dp:e} dr {dr:e}");
        }
    }
}

#[test]
fn puj_is_exact_under_gravity_and_tip_load_pcc_is_not() {
    let c = Config::with_segments(4, Default::default()).unwrap();
    let mut sim = SoftArmSim::from_config(&c).unwrap();
    let arm = Arm::from_config(&c).unwrap();
    let pcc_arm = PccArm::from_config(&c).unwrap();
    let mut loads = sim.loads();
    loads.tip_mass_kg = 0.5;
    // Planar bends (x–z plane): p1 = p3 bends toward +x, p2 = p4 toward −x.
    for pr in [
        [[2.0e5, 0.0, 2.0e5, 0.0]; 4],
        [
            [1.0e5, 0.0, 1.0e5, 0.0],
            [0.0, 1.5e5, 0.0, 1.5e5],
            [2.5e5, 0.0, 2.5e5, 0.0],
            [0.0, 0.5e5, 0.0, 0.5e5],
        ],
        [
            [2.5e5, 0.0, 2.5e5, 0.0],
            [2.5e5, 0.0, 2.5e5, 0.0],
            [0.0, 1.0e5, 0.0, 1.0e5],
            [0.5e5, 0.0, 0.5e5, 0.0],
        ],
    ] {
        let s = sim.solve_static(&pr, &loads).unwrap();
        assert!(s.converged, "residual {}", s.residual);
        let mut q = vec![0.0; 16];
        arm.estimate_into(&s.frames, &mut q).unwrap();
        let puj_err =
            (arm.tip(&q).unwrap().translation.vector - s.frames[4].translation.vector).norm();
        assert!(puj_err <= 1e-9, "{pr:?}: PUJ tip error {puj_err:e}");
        let mut cc = vec![0.0; 12];
        pcc_arm.estimate_into(&s.frames, 1e-6, &mut cc).unwrap();
        let mut f = vec![Pose::identity(); 5];
        pcc_arm.forward_into(&cc, &mut f).unwrap();
        let pcc_err = (f[4].translation.vector - s.frames[4].translation.vector).norm();
        assert!(
            pcc_err > 1e-3,
            "PCC tip error {pcc_err:e} should be visible"
        );
    }
}

#[test]
fn loaded_paper_arm_converges_cold_and_warm() {
    let c = Config::with_segments(4, Default::default()).unwrap();
    let mut sim = SoftArmSim::from_config(&c).unwrap();
    let mut loads = sim.loads();
    loads.tip_mass_kg = 0.5;
    loads.tip_force_n = Vector3::new(1.0, -2.0, 0.0);
    let pr = [
        [2.5e5, 0.0, 0.0, 1.0e5],
        [0.0, 2.0e5, 0.0, 0.0],
        [0.0, 0.0, 2.5e5, 2.5e5],
        [1.0e5; 4],
    ];
    sim.clear_warm_start();
    let cold = sim.solve_static(&pr, &loads).unwrap();
    assert!(cold.converged && cold.residual < 1e-9);
    // Base reaction balances the weights and tip force exactly (n' = −ρAg is exact in RK4).
    let w = 0.1 * 0.1 * 1000.0 * 0.6 + 0.5;
    let expected = Vector3::new(1.0, -2.0, 9.81 * w);
    assert!((cold.base_force_n - expected).norm() < 1e-9);
    let warm = sim.solve_static(&pr, &loads).unwrap();
    assert!(
        warm.converged && warm.iterations <= 1,
        "{}",
        warm.iterations
    );
    let mut pr2 = pr;
    pr2[1][1] = 2.1e5;
    let warm2 = sim.solve_static(&pr2, &loads).unwrap();
    assert!(
        warm2.converged && warm2.iterations <= 4,
        "{}",
        warm2.iterations
    );
    // A heavy load far from the guess still converges (continuation) and is reported.
    loads.tip_mass_kg = 20.0;
    loads.tip_force_n = Vector3::new(300.0, 0.0, 0.0);
    sim.clear_warm_start();
    let hard = sim.solve_static(&pr, &loads).unwrap();
    assert!(hard.converged, "residual {}", hard.residual);
}

#[test]
fn tip_spring_pulls_tip_towards_anchor() {
    let c = Config::with_segments(4, Default::default()).unwrap();
    let mut sim = SoftArmSim::from_config(&c).unwrap();
    let mut loads = sim.loads();
    let free = sim.solve_static(&[[0.0; 4]; 4], &loads).unwrap();
    let anchor = free.frames[4].translation.vector + Vector3::new(0.1, 0.0, 0.0);
    loads.tip_spring = Some(TipSpring {
        anchor_m: anchor,
        stiffness_n_m: 500.0,
    });
    let s = sim.solve_static(&[[0.0; 4]; 4], &loads).unwrap();
    assert!(s.converged);
    let tip = s.frames[4].translation.vector;
    assert!(tip.x > 0.005 && tip.x < 0.1);
    // The base reaction includes the spring force.
    let spring = (anchor - tip) * 500.0;
    let weight = Vector3::new(0.0, 0.0, 9.81 * 6.0);
    assert!((s.base_force_n - (spring + weight)).norm() < 1e-8);
}

#[test]
fn bad_input_is_rejected_with_names() {
    let c = Config::with_segments(2, Default::default()).unwrap();
    let mut sim = SoftArmSim::from_config(&c).unwrap();
    let l = sim.loads();
    let e = sim.solve_static(&[[0.0; 4]; 3], &l).unwrap_err();
    assert!(e.to_string().contains("pressures"), "{e}");
    let e = sim
        .solve_static(&[[0.0; 4], [0.0, 3.0e5, 0.0, 0.0]], &l)
        .unwrap_err();
    assert_eq!(
        e.to_string(),
        "pressures[1, 1] = 300000 is outside [-100000, 250000]"
    );
    let e = sim
        .set_pressures(&[[0.0; 4], [f64::NAN, 0.0, 0.0, 0.0]])
        .unwrap_err();
    assert!(e.to_string().contains("pressures[1, 0]"), "{e}");
    let mut bad = l;
    bad.tip_mass_kg = -1.0;
    assert!(
        sim.set_loads(&bad)
            .unwrap_err()
            .to_string()
            .contains("tip_mass")
    );
    bad = l;
    bad.gravity_m_s2.y = f64::INFINITY;
    assert!(
        sim.solve_static(&[[0.0; 4]; 2], &bad)
            .unwrap_err()
            .to_string()
            .contains("gravity[1]")
    );
    for dt in [0.0, -1.0, f64::NAN, 1e12] {
        assert!(sim.step(dt).unwrap_err().to_string().contains("dt"));
    }
}

// ---------------------------------------------------------------- dynamics

/// Tip x over time of an undamped cantilever released from a small static deflection.
fn release(c: &Config, duration: f64, samples_per_s: f64) -> (SoftArmSim, Vec<(f64, f64, f64)>) {
    let mut sim = SoftArmSim::from_config(c).unwrap();
    let ei = ei_circle(c);
    let l: f64 = c.segment_lengths().iter().sum();
    let mut loads = no_gravity();
    loads.tip_force_n = Vector3::new(0.01 * 3.0 * ei / (l * l), 0.0, 0.0);
    let n = c.arm.segments;
    let s = sim.solve_static(&vec![[0.0; 4]; n], &loads).unwrap();
    sim.reset(Some(&s)).unwrap();
    sim.set_loads(&no_gravity()).unwrap();
    let dt = 1.0 / samples_per_s;
    let mut out = Vec::new();
    while sim.time() < duration {
        sim.step(dt).unwrap();
        let tip = sim.centerline().last().copied().unwrap();
        out.push((sim.time(), tip.x, sim.energy()));
    }
    (sim, out)
}

fn dyn_rod() -> Config {
    let mut c = slender(1, 0.5, 0.01, 30);
    c.material.youngs_modulus_pa = 1e6;
    c.sim.damping_ratio = 0.0;
    c
}

fn f1_analytic(c: &Config) -> f64 {
    let r = c.material.radius_m.unwrap();
    let l: f64 = c.segment_lengths().iter().sum();
    let rho_a = c.material.density_kg_m3 * PI * r * r;
    1.875104f64.powi(2) / (2.0 * PI) * (ei_circle(c) / (rho_a * l.powi(4))).sqrt()
}

#[test]
fn first_natural_frequency_and_energy_conservation() {
    let c = dyn_rod();
    let f1 = f1_analytic(&c);
    let (_, trace) = release(&c, 10.2 / f1, 400.0 * f1);
    // Period from upward zero crossings (linear interpolation).
    let mut crossings = Vec::new();
    for w in trace.windows(2) {
        let ((t0, x0, _), (t1, x1, _)) = (w[0], w[1]);
        if x0 < 0.0 && x1 >= 0.0 {
            crossings.push(t0 + (t1 - t0) * (-x0) / (x1 - x0));
        }
    }
    assert!(crossings.len() >= 9, "{} crossings", crossings.len());
    let f = (crossings.len() - 1) as f64 / (crossings[crossings.len() - 1] - crossings[0]);
    assert!((f / f1 - 1.0).abs() < 0.02, "f = {f}, analytic {f1}");
    // Undamped: energy drift under 1 % of the initial (elastic) energy over ten periods.
    let e0 = trace[0].2;
    let worst = trace
        .iter()
        .map(|(_, _, e)| (e - e0).abs())
        .fold(0.0, f64::max);
    assert!(
        e0 > 0.0 && worst < 0.01 * e0,
        "energy drift {worst:e} of {e0:e}"
    );
}

#[test]
fn damped_dynamics_settle_onto_statics() {
    let mut c = Config::with_segments(4, Default::default()).unwrap();
    c.sim.damping_ratio = 1.0;
    let mut sim = SoftArmSim::from_config(&c).unwrap();
    let pr = [
        [2.0e5, 0.0, 0.0, 0.5e5],
        [0.0, 1.0e5, 0.0, 0.0],
        [0.0, 0.0, 1.5e5, 1.5e5],
        [0.5e5; 4],
    ];
    let mut loads = sim.loads();
    loads.tip_mass_kg = 0.5;
    let s = sim.solve_static(&pr, &loads).unwrap();
    assert!(s.converged);
    sim.reset(None).unwrap();
    sim.set_pressures(&pr).unwrap();
    sim.set_loads(&loads).unwrap();
    for _ in 0..300 {
        sim.step(0.01).unwrap();
    }
    let f = sim.frames();
    let l = 0.6;
    for i in 1..=4 {
        let dp = (f[i].translation.vector - s.frames[i].translation.vector).norm();
        let dr = puj_core::so3::angle(
            &(f[i].rotation.matrix().transpose() * s.frames[i].rotation.matrix()),
        );
        eprintln!("frame {i}: {dp:e} m, {dr:e} rad");
        // Discretisation error of the 10-element-per-segment rod (~7e-5 m, ~4e-4 rad here).
        assert!(dp < 0.0005 * l, "frame {i}: {dp:e} m");
        assert!(dr < 0.001, "frame {i}: {dr:e} rad");
    }
    // At rest.
    assert!(sim.rod().velocities().iter().all(|v| v.norm() < 1e-4));
}

/// Pressures with a different bend in every segment (p1 = p3 per segment, planar) and a
/// non-planar one.
fn mixed_pressures() -> [[f64; 4]; 4] {
    [
        [1.5e5, 0.0, 1.5e5, 0.0],
        [1.2e5, 0.3e5, 1.2e5, 0.0],
        [0.9e5, 0.0, 0.9e5, 0.7e5],
        [0.6e5, 0.0, 0.6e5, 0.0],
    ]
}

#[test]
fn frames_are_not_changed_by_pressures_alone() {
    // Reproduction of the frames bug: a straight rod at rest must report straight frames
    // after `set_pressures`, before any time step.
    let mut c = Config::with_segments(4, Default::default()).unwrap();
    c.sim.gravity_m_s2 = [0.0; 3];
    let mut sim = SoftArmSim::from_config(&c).unwrap();
    let arm = Arm::from_config(&c).unwrap();
    let rest = sim.solve_static(&[[0.0; 4]; 4], &no_gravity()).unwrap();
    assert!(rest.converged);
    sim.reset(Some(&rest)).unwrap();
    let before = sim.frames();
    for (i, f) in before.iter().enumerate() {
        let d = (f.rotation.matrix() - nalgebra::Matrix3::identity()).amax();
        assert!(d < 1e-12, "straight rod, frame {i}: rotation off by {d:e}");
    }
    let p = mixed_pressures();
    sim.set_pressures(&p).unwrap();
    let after = sim.frames();
    let mut q0 = vec![0.0; 16];
    let mut q1 = vec![0.0; 16];
    arm.estimate_into(&before, &mut q0).unwrap();
    arm.estimate_into(&after, &mut q1).unwrap();
    for i in 0..5 {
        let dp = (after[i].translation.vector - before[i].translation.vector).amax();
        let dr = (after[i].rotation.matrix() - before[i].rotation.matrix()).amax();
        assert!(dp < 1e-12 && dr < 1e-12, "frame {i}: {dp:e} m, {dr:e}");
    }
    let dq = q0
        .iter()
        .zip(&q1)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(dq < 1e-12, "PUJ fit changed by {dq:e}");

    // Same from a bent static state (gravity and a tip mass on), and for a load change.
    let mut loads = sim.loads();
    loads.gravity_m_s2 = Vector3::new(0.0, 0.0, 9.81);
    loads.tip_mass_kg = 0.5;
    let bent = sim.solve_static(&p, &loads).unwrap();
    assert!(bent.converged);
    sim.reset(Some(&bent)).unwrap();
    let before = sim.frames();
    arm.estimate_into(&before, &mut q0).unwrap();
    sim.set_pressures(&[[0.0, 2.5e5, 0.0, 2.5e5]; 4]).unwrap();
    loads.tip_mass_kg = 0.0;
    loads.tip_moment_nm = Vector3::new(0.3, 0.0, 0.0);
    sim.set_loads(&loads).unwrap();
    let after = sim.frames();
    arm.estimate_into(&after, &mut q1).unwrap();
    for i in 0..5 {
        let dp = (after[i].translation.vector - before[i].translation.vector).amax();
        let dr = (after[i].rotation.matrix() - before[i].rotation.matrix()).amax();
        assert!(
            dp < 1e-12 && dr < 1e-12,
            "bent, frame {i}: {dp:e} m, {dr:e}"
        );
    }
    let dq = q0
        .iter()
        .zip(&q1)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(dq < 1e-12, "bent: PUJ fit changed by {dq:e}");
}

#[test]
fn dynamic_frames_of_a_static_state_match_its_frames() {
    // The dynamic rod reset to a static state reports (nearly) the static frames: the
    // extrapolation to the segment ends reads the discrete shape consistently.
    let c = Config::with_segments(4, Default::default()).unwrap();
    let mut sim = SoftArmSim::from_config(&c).unwrap();
    let mut loads = sim.loads();
    for (tip_mass, g) in [(0.0, 0.0), (0.5, 9.81)] {
        loads.tip_mass_kg = tip_mass;
        loads.gravity_m_s2 = Vector3::new(g, 0.0, 0.0);
        let s = sim.solve_static(&mixed_pressures(), &loads).unwrap();
        assert!(s.converged);
        sim.reset(Some(&s)).unwrap();
        let f = sim.frames();
        for i in 1..=4 {
            let dr = puj_core::so3::angle(
                &(f[i].rotation.matrix().transpose() * s.frames[i].rotation.matrix()),
            );
            eprintln!("mass {tip_mass}, g {g}: frame {i}: {dr:e} rad");
            assert!(dr < 2e-4, "mass {tip_mass}, g {g}: frame {i}: {dr:e} rad");
        }
    }
}
