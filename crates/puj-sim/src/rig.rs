//! The simulated rig: the dynamic simulator behind simulated motion capture and simulated valves,
//! on simulated time. `puj-io` makes it a source, a sink and a clock of the loop.
//!
//! * Motion capture: each segment-end frame is seen as an OptiTrack-style rigid body whose pivot
//!   sits `pivot_offset_m` off the segment centre in the end-cap plane (a direction drawn once
//!   per body), fitted (Kabsch) to four markers with Gaussian noise `noise_m` per coordinate;
//!   a capture becomes readable `latency_s` after it was taken. The cameras run on their own
//!   clock, a capture every `1 / capture_hz` of simulated time, whoever advances the rig and
//!   however far; with `capture_hz = 0` a capture ends each advance instead (the rate of the
//!   caller, e.g. the emulator's frame clock).
//! * Valves: a first-order lag of time constant `valve_time_constant_s` between the commanded
//!   and the actual chamber pressures.
//! * Loads (tip mass, tip spring) live only here: the controller does not know them.
//!
//! Everything random is drawn from one seeded generator, so a rig run is reproducible.

use std::collections::VecDeque;

use nalgebra::{Matrix3, Rotation3, Translation3, Vector3};
use puj_core::error::{Error, Result, check_non_negative};
use puj_core::{Config, Pose};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::{Loads, SoftArmSim, TipSpring};

/// Times closer than this (s) are one instant: a tick due at a capture instant, computed in
/// another order, still sees that capture.
const CAPTURE_TIME_TOLERANCE_S: f64 = 1e-9;

/// The fastest motion capture the rig simulates (Hz): above any camera's rate, and each capture
/// costs a rod step and a fit.
const MAX_CAPTURE_HZ: f64 = 10_000.0;

/// The most captures a rig keeps made (readable or spare); past it a long latency at a high
/// rate allocates more as it runs.
const MAX_CAPTURE_POOL: usize = 1024;

/// How the rig measures and actuates (the controller knows none of it).
#[derive(Debug, Clone, PartialEq)]
pub struct RigOptions {
    /// Point mass at the tip (kg).
    pub tip_mass_kg: f64,
    /// A spring pulling the tip towards an anchor (contact tasks).
    pub tip_spring: Option<TipSpring>,
    /// Distance of each rigid body's pivot from its segment centre, in the end-cap plane (m).
    pub pivot_offset_m: f64,
    /// Radius of the marker ring around each pivot (m), > 0.
    pub marker_radius_m: f64,
    /// Standard deviation of the noise on every marker coordinate (m).
    pub noise_m: f64,
    /// Time from capture to availability (s).
    pub latency_s: f64,
    /// Frame rate of the motion capture (Hz): captures at `k / capture_hz` of simulated time.
    /// 0: one capture at the end of every [`SimulatedRig::advance_to`].
    pub capture_hz: f64,
    /// Valve time constant (s); 0 makes the valves ideal.
    pub valve_time_constant_s: f64,
    /// Pressures at the start, `n × [p1..p4]` (Pa): the arm starts at their static equilibrium.
    pub start_pressures: Option<Vec<[f64; 4]>>,
    /// Seed of the noise and of the pivot directions.
    pub seed: u64,
}

impl Default for RigOptions {
    fn default() -> Self {
        Self {
            tip_mass_kg: 0.0,
            tip_spring: None,
            pivot_offset_m: 0.0,
            marker_radius_m: 0.05,
            noise_m: 0.0,
            latency_s: 0.0,
            capture_hz: 0.0,
            valve_time_constant_s: 0.05,
            start_pressures: None,
            seed: 0,
        }
    }
}

impl RigOptions {
    fn check(&self) -> Result<()> {
        for (argument, v) in [
            ("tip_mass_kg", self.tip_mass_kg),
            ("pivot_offset_m", self.pivot_offset_m),
            ("noise_m", self.noise_m),
            ("latency_s", self.latency_s),
            ("capture_hz", self.capture_hz),
            ("valve_time_constant_s", self.valve_time_constant_s),
        ] {
            check_non_negative(argument, v)?;
        }
        if self.capture_hz > MAX_CAPTURE_HZ {
            return Err(Error::OutOfRange {
                argument: "capture_hz",
                index: String::new(),
                value: self.capture_hz,
                min: 0.0,
                max: MAX_CAPTURE_HZ,
            });
        }
        if !(self.marker_radius_m.is_finite() && self.marker_radius_m > 0.0) {
            return Err(Error::OutOfRange {
                argument: "marker_radius_m",
                index: String::new(),
                value: self.marker_radius_m,
                min: f64::MIN_POSITIVE,
                max: f64::INFINITY,
            });
        }
        Ok(())
    }
}

/// One motion-capture frame of all n + 1 bodies.
#[derive(Debug, Clone, PartialEq)]
pub struct Capture {
    /// When it was taken (s, simulated time).
    pub time_s: f64,
    /// Capture counter, from 1.
    pub seq: u64,
    /// Measured frames `{S0..Sn}` (the fitted rigid-body poses).
    pub frames: Vec<Pose>,
}

/// The simulated arm with its motion capture and valves. See the module documentation.
#[derive(Debug, Clone)]
pub struct SimulatedRig {
    sim: SoftArmSim,
    loads: Loads,
    options: RigOptions,
    command: Vec<[f64; 4]>,
    actual: Vec<[f64; 4]>,
    truth: Vec<Pose>,
    /// Captures not yet superseded, oldest first; the front one is the newest readable.
    history: VecDeque<Capture>,
    spare: Vec<Capture>,
    seq: u64,
    rng: ChaCha8Rng,
    offsets: Vec<Vector3<f64>>,
    template: [Vector3<f64>; 4],
}

impl SimulatedRig {
    /// The arm of `config` at the static equilibrium of `options.start_pressures` (zeros by
    /// default) under its loads, at time 0, with one capture taken.
    pub fn new(config: &Config, options: RigOptions) -> Result<Self> {
        options.check()?;
        let mut sim = SoftArmSim::from_config(config)?;
        let n = sim.n_segments();
        let p0 = options
            .start_pressures
            .clone()
            .unwrap_or_else(|| vec![[0.0; 4]; n]);
        puj_core::error::check_len("start_pressures", p0.len(), n)?;
        let mut loads = sim.loads();
        loads.tip_mass_kg = options.tip_mass_kg;
        loads.tip_spring = options.tip_spring;
        let rest = sim.solve_static(&p0, &loads)?;
        if !rest.converged {
            return Err(Error::NotConverged {
                solver: "initial static state of the simulated rig",
                iterations: rest.iterations,
                residual: rest.residual,
                tolerance: config.sim.static_tolerance,
            });
        }
        sim.reset(Some(&rest))?;
        sim.set_loads(&loads)?;
        let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
        let offsets = (0..=n)
            .map(|_| {
                let a: f64 = rng.random_range(0.0..std::f64::consts::TAU);
                options.pivot_offset_m * Vector3::new(a.cos(), a.sin(), 0.0)
            })
            .collect();
        // Four markers, asymmetric so that the fit is unique: three on a ring in the end-cap
        // plane, one above the pivot.
        let r = options.marker_radius_m;
        let ring = |deg: f64| {
            let a = deg.to_radians();
            Vector3::new(r * a.cos(), r * a.sin(), 0.0)
        };
        let template = [
            ring(0.0),
            ring(100.0),
            ring(215.0),
            Vector3::new(0.0, 0.0, 0.5 * r),
        ];
        // Every capture that can still be read, and the spares, made here: a run allocates no
        // capture (those within the latency of now, the newest one past it, one being taken).
        let pool = if options.capture_hz > 0.0 {
            ((options.latency_s * options.capture_hz).ceil() as usize + 3).min(MAX_CAPTURE_POOL)
        } else {
            8
        };
        let truth = sim.frames();
        let spare = (0..pool)
            .map(|_| Capture {
                time_s: 0.0,
                seq: 0,
                frames: truth.clone(),
            })
            .collect();
        let mut rig = Self {
            truth,
            sim,
            loads,
            command: p0.clone(),
            actual: p0,
            history: VecDeque::with_capacity(pool + 1),
            spare,
            seq: 0,
            rng,
            offsets,
            template,
            options,
        };
        rig.capture();
        Ok(rig)
    }

    /// Number of segments n.
    pub fn n_segments(&self) -> usize {
        self.sim.n_segments()
    }

    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.sim.time()
    }

    /// The options the rig was built with (loads as changed by [`SimulatedRig::set_loads`]).
    pub fn options(&self) -> &RigOptions {
        &self.options
    }

    /// The simulator.
    pub fn sim(&self) -> &SoftArmSim {
        &self.sim
    }

    /// True segment-end frames now (n + 1).
    pub fn true_frames(&self) -> &[Pose] {
        &self.truth
    }

    /// The commanded pressures (n × 4, Pa).
    pub fn commanded(&self) -> &[[f64; 4]] {
        &self.command
    }

    /// The valves' actual pressures (n × 4, Pa).
    pub fn actual(&self) -> &[[f64; 4]] {
        &self.actual
    }

    /// The newest capture that is at least `latency_s` old (always one: the first capture is
    /// readable from the start). Older ones are dropped.
    pub fn latest(&mut self) -> &Capture {
        self.drop_superseded();
        &self.history[0]
    }

    /// Moves the captures that can no longer be the newest readable one to the spares.
    fn drop_superseded(&mut self) {
        let cutoff = self.sim.time() - self.options.latency_s + 1e-12;
        while self.history.len() > 1 && self.history[1].time_s <= cutoff {
            if let Some(c) = self.history.pop_front() {
                self.spare.push(c);
            }
        }
    }

    /// Commands chamber pressures (n × 4, Pa); non-finite or out-of-range values are refused.
    pub fn command(&mut self, pressures: &[[f64; 4]]) -> Result<()> {
        puj_core::error::check_len("pressures", pressures.len(), self.n_segments())?;
        self.sim.model().check_pressures(pressures)?;
        self.command.copy_from_slice(pressures);
        Ok(())
    }

    /// Commands zero gauge pressure on every chamber.
    pub fn vent(&mut self) {
        self.command.iter_mut().for_each(|p| *p = [0.0; 4]);
    }

    /// Advances the simulation to `time_s` (nothing if it is not ahead): the valves move towards
    /// the command and the rod is stepped, through every capture instant on the way
    /// (`capture_hz`), or with a capture at the end (`capture_hz = 0`).
    pub fn advance_to(&mut self, time_s: f64) -> Result<()> {
        let ahead = time_s - self.sim.time();
        if ahead.is_nan() || ahead <= 0.0 {
            return Ok(());
        }
        let rate = self.options.capture_hz;
        if rate == 0.0 {
            self.step_to(time_s)?;
            self.capture();
            return Ok(());
        }
        // Capture k + 1 is taken at k / rate (the first at time 0, by `new`).
        loop {
            let next = self.seq as f64 / rate;
            if next > time_s + CAPTURE_TIME_TOLERANCE_S {
                break;
            }
            self.step_to(next.min(time_s))?;
            self.capture();
        }
        if time_s - self.sim.time() > CAPTURE_TIME_TOLERANCE_S {
            self.step_to(time_s)?;
        }
        Ok(())
    }

    /// The valves and the rod advanced to `time_s` (nothing if it is not ahead).
    fn step_to(&mut self, time_s: f64) -> Result<()> {
        let dt = time_s - self.sim.time();
        if dt.is_nan() || dt <= 0.0 {
            return Ok(());
        }
        let tc = self.options.valve_time_constant_s;
        let a = if tc > 0.0 {
            1.0 - (-dt / tc).exp()
        } else {
            1.0
        };
        for (p, c) in self.actual.iter_mut().zip(&self.command) {
            for k in 0..4 {
                p[k] += a * (c[k] - p[k]);
            }
        }
        self.sim.set_pressures(&self.actual)?;
        self.sim.step(dt)?;
        self.sim.frames_into(&mut self.truth)?;
        Ok(())
    }

    /// Changes the (unknown to the controller) loads: a tip mass (kg) and a tip spring.
    pub fn set_loads(&mut self, tip_mass_kg: f64, tip_spring: Option<TipSpring>) -> Result<()> {
        let mut loads = self.loads;
        loads.tip_mass_kg = tip_mass_kg;
        loads.tip_spring = tip_spring;
        self.sim.set_loads(&loads)?;
        self.loads = loads;
        self.options.tip_mass_kg = tip_mass_kg;
        self.options.tip_spring = tip_spring;
        Ok(())
    }

    fn capture(&mut self) {
        self.seq += 1;
        let mut c = self.spare.pop().unwrap_or_else(|| Capture {
            time_s: 0.0,
            seq: 0,
            frames: vec![Pose::identity(); self.truth.len()],
        });
        c.time_s = self.sim.time();
        c.seq = self.seq;
        for i in 0..self.truth.len() {
            let t = self.truth[i];
            c.frames[i] = self.measure(&t, i);
        }
        self.history.push_back(c);
        self.drop_superseded();
    }

    /// The rigid body of frame `i` as the mocap fits it to noisy markers.
    fn measure(&mut self, t: &Pose, i: usize) -> Pose {
        let r = t.rotation;
        let pivot = t.translation.vector + r * self.offsets[i];
        let noise = self.options.noise_m;
        let mut observed = [Vector3::zeros(); 4];
        for (o, m) in observed.iter_mut().zip(&self.template) {
            *o = r * m + pivot;
            if noise > 0.0 {
                for k in 0..3 {
                    let z: f64 = self.rng.sample(StandardNormal);
                    o[k] += noise * z;
                }
            }
        }
        fit_rigid(&self.template, &observed)
    }
}

/// Least-squares rigid transform with `observed ≈ R·template + p` (Kabsch), for k ≥ 3
/// non-collinear points.
pub fn fit_rigid(template: &[Vector3<f64>], observed: &[Vector3<f64>]) -> Pose {
    let k = template.len() as f64;
    let ct = template.iter().sum::<Vector3<f64>>() / k;
    let co = observed.iter().sum::<Vector3<f64>>() / k;
    let mut h = Matrix3::zeros();
    for (t, o) in template.iter().zip(observed) {
        h += (t - ct) * (o - co).transpose();
    }
    let svd = h.svd(true, true);
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return Pose::from_parts(Translation3::from(co - ct), Rotation3::identity());
    };
    let d = (vt.transpose() * u.transpose()).determinant().signum();
    let r = vt.transpose() * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * u.transpose();
    let r = Rotation3::from_matrix_unchecked(r);
    Pose::from_parts(Translation3::from(co - r * ct), r)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kabsch_recovers_a_known_transform() {
        let r = Rotation3::from_scaled_axis(Vector3::new(0.3, -0.7, 1.1));
        let p = Vector3::new(0.1, -0.2, 0.5);
        let template = [
            Vector3::new(0.05, 0.0, 0.0),
            Vector3::new(-0.01, 0.04, 0.0),
            Vector3::new(-0.03, -0.03, 0.0),
            Vector3::new(0.0, 0.0, 0.025),
        ];
        let observed: Vec<_> = template.iter().map(|t| r * t + p).collect();
        let f = fit_rigid(&template, &observed);
        assert!((f.rotation.matrix() - r.matrix()).norm() < 1e-12);
        assert!((f.translation.vector - p).norm() < 1e-12);
    }

    #[test]
    fn noise_free_rig_sees_the_true_frames_after_the_latency() {
        let config = Config::paper_arm();
        let options = RigOptions {
            latency_s: 0.01,
            ..RigOptions::default()
        };
        let mut rig = SimulatedRig::new(&config, options).unwrap();
        rig.command(&[[1.0e5, 0.0, 1.0e5, 0.0]; 4]).unwrap();
        rig.advance_to(0.05).unwrap();
        let before = rig.true_frames().to_vec();
        rig.advance_to(0.055).unwrap();
        assert_eq!(
            rig.latest().time_s,
            0.0,
            "the capture of 0.05 s is readable at 0.06 s"
        );
        rig.advance_to(0.06).unwrap();
        let c = rig.latest().clone();
        assert_eq!(c.time_s, 0.05);
        for (m, t) in c.frames.iter().zip(&before) {
            assert!((m.translation.vector - t.translation.vector).norm() < 1e-12);
        }
        rig.advance_to(0.08).unwrap();
        assert_eq!(
            rig.latest().time_s,
            0.06,
            "the newest capture at least 10 ms old"
        );
    }

    /// With `capture_hz` the cameras keep their own clock: one 50 ms advance takes six
    /// captures at 120 Hz (only those still readable are kept), each of the arm at its instant
    /// (the rod stepped in pieces equals the rod stepped to each instant on its own), and a
    /// tick at 50 ms with 10 ms latency reads the capture of 33.3 ms, not the one of 0 s.
    #[test]
    fn cameras_capture_at_their_own_rate_however_the_rig_is_advanced() {
        let config = Config::paper_arm();
        let options = RigOptions {
            latency_s: 0.01,
            capture_hz: 120.0,
            ..RigOptions::default()
        };
        let command = [[1.0e5, 0.0, 1.0e5, 0.0]; 4];
        let mut rig = SimulatedRig::new(&config, options.clone()).unwrap();
        rig.command(&command).unwrap();
        rig.advance_to(0.05).unwrap();
        assert_eq!(rig.seq, 7, "captures at 0, 1/120, …, 6/120");
        // Those that can still be read: the newest one at least 10 ms old, and the later ones.
        let times: Vec<f64> = rig.history.iter().map(|c| c.time_s).collect();
        let expected: Vec<f64> = (4..=6).map(|k| k as f64 / 120.0).collect();
        assert_eq!(times.len(), expected.len(), "{times:?}");
        for (t, e) in times.iter().zip(&expected) {
            assert!((t - e).abs() < 1e-12, "{times:?}");
        }
        let seen = rig.latest().clone();
        assert!((seen.time_s - 4.0 / 120.0).abs() < 1e-12, "{}", seen.time_s);
        // The same instant reached by an advance of its own, without the cameras.
        let mut alone = SimulatedRig::new(
            &config,
            RigOptions {
                capture_hz: 0.0,
                ..options.clone()
            },
        )
        .unwrap();
        alone.command(&command).unwrap();
        alone.advance_to(1.0 / 120.0).unwrap();
        alone.advance_to(2.0 / 120.0).unwrap();
        alone.advance_to(3.0 / 120.0).unwrap();
        alone.advance_to(4.0 / 120.0).unwrap();
        for (m, t) in seen.frames.iter().zip(alone.true_frames()) {
            assert!((m.translation.vector - t.translation.vector).norm() < 1e-12);
        }
        // Advances that straddle capture instants take each one once, at its time.
        let mut rig = SimulatedRig::new(&config, options).unwrap();
        rig.command(&command).unwrap();
        for t in [0.003, 0.0125, 0.0126, 0.05] {
            rig.advance_to(t).unwrap();
        }
        assert_eq!(rig.seq, 7, "captures at 0, 1/120, …, 6/120");
        for bad in [-1.0, f64::INFINITY, 2.0 * MAX_CAPTURE_HZ] {
            let options = RigOptions {
                capture_hz: bad,
                ..RigOptions::default()
            };
            assert!(options.check().is_err(), "{bad}");
        }
    }

    #[test]
    fn valves_lag_the_command_by_their_time_constant() {
        let config = Config::paper_arm();
        let mut rig = SimulatedRig::new(&config, RigOptions::default()).unwrap();
        rig.command(&[[1.0e5; 4]; 4]).unwrap();
        rig.advance_to(0.05).unwrap();
        let expected = 1.0e5 * (1.0 - (-1.0f64).exp());
        assert!((rig.actual()[2][1] - expected).abs() < 1e-6);
        assert!(rig.command(&[[f64::NAN; 4]; 4]).is_err());
    }

    #[test]
    fn pivot_offset_moves_the_measured_origin_in_the_end_cap_plane() {
        let config = Config::paper_arm();
        let options = RigOptions {
            pivot_offset_m: 0.02,
            ..RigOptions::default()
        };
        let mut rig = SimulatedRig::new(&config, options).unwrap();
        let truth = rig.true_frames().to_vec();
        let c = rig.latest().clone();
        for (m, t) in c.frames.iter().zip(&truth) {
            let d = t.inverse_transform_point(&m.translation.vector.into());
            assert!((d.coords.norm() - 0.02).abs() < 1e-12, "{d:?}");
            assert!(d.z.abs() < 1e-12);
        }
    }
}
