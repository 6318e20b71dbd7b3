//! Criterion benches of the Cosserat-rod simulator (`docs/architecture.md`, "Performance"): one dynamic substep of the
//! paper arm and of the 50-element peer rod, and static solves of the loaded paper arm, cold
//! (no warm start) and warm (warm-started from a neighbouring solve, as in a control loop).
//!
//! `cargo bench -p puj-sim --bench sim`

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;
use puj_core::config::{CrossSection, SegmentLengths};
use puj_core::{Config, Parametrization};
use puj_sim::{Loads, SoftArmSim, StaticSolution};

fn paper_arm() -> (SoftArmSim, Loads, Vec<[f64; 4]>) {
    let c = Config::with_segments(4, Parametrization::Paper).unwrap();
    let sim = SoftArmSim::from_config(&c).unwrap();
    let mut loads = sim.loads();
    loads.tip_mass_kg = 0.5;
    let p = vec![
        [2.0e5, 0.0, 0.0, 0.5e5],
        [0.0, 1.0e5, 0.0, 0.0],
        [0.0, 0.0, 1.5e5, 1.5e5],
        [0.5e5; 4],
    ];
    (sim, loads, p)
}

/// The peer rod of `benches/peers_sim.py`: L 0.2 m, radius 1 cm, E 1 MPa, ρ 1100 kg/m³, 50 elements.
fn peer_rod() -> SoftArmSim {
    let mut c = Config::with_segments(1, Parametrization::Paper).unwrap();
    c.arm.segment_length_m = SegmentLengths::All(0.2);
    c.material.cross_section = CrossSection::Circle;
    c.material.radius_m = Some(0.01);
    c.material.width_m = None;
    c.material.density_kg_m3 = 1100.0;
    c.material.shear_coefficient = Some(4.0 / 3.0);
    c.sim.elements_per_segment = 50;
    c.sim.damping_ratio = 0.1;
    SoftArmSim::from_config(&c).unwrap()
}

fn bench(c: &mut Criterion) {
    let (mut sim, loads, p) = paper_arm();
    let mut out = StaticSolution::new(sim.model());
    c.bench_function("sim/static_cold_paper_arm_loaded", |b| {
        b.iter(|| {
            sim.clear_warm_start();
            sim.solve_static_into(black_box(&p), &loads, &mut out)
                .unwrap();
            assert!(out.converged);
        })
    });
    let mut p2 = p.clone();
    let mut k = 0u32;
    c.bench_function("sim/static_warm_paper_arm_loaded", |b| {
        b.iter(|| {
            // Alternate between two pressure sets 0.05 bar apart (a control tick's change).
            k += 1;
            p2[0][0] = p[0][0] + if k % 2 == 0 { 5.0e3 } else { 0.0 };
            sim.solve_static_into(black_box(&p2), &loads, &mut out)
                .unwrap();
            assert!(out.converged);
        })
    });

    let (mut sim, loads, p) = paper_arm();
    sim.set_pressures(&p).unwrap();
    sim.set_loads(&loads).unwrap();
    let h = sim.stable_time_step();
    c.bench_function("sim/dynamic_substep_paper_arm_40_elements", |b| {
        b.iter(|| sim.step(black_box(h)).unwrap())
    });

    let mut rod = peer_rod();
    let mut loads = rod.loads();
    loads.gravity_m_s2 = Vector3::new(9.81, 0.0, 0.0);
    rod.set_loads(&loads).unwrap();
    let h = rod.stable_time_step();
    c.bench_function("sim/dynamic_substep_peer_rod_50_elements", |b| {
        b.iter(|| rod.step(black_box(h)).unwrap())
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
