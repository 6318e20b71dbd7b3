//! A Cosserat-rod simulator of a multi-segment pneumatic soft arm (`docs/math.md`, "The simulator"): the ground
//! truth of the model study and the plant of closed-loop tests.
//!
//! * [`rod`]: the immutable model ([`RodModel`], [`Section`]) and the material and actuation
//!   assumptions;
//! * [`statics`]: static equilibrium by shooting with Newton ([`StaticSolution`]);
//! * [`dynamics`]: a discrete Cosserat rod (nodes + elements) with a position-Verlet integrator
//!   ([`DynamicRod`]);
//! * [`SoftArmSim`]: the two behind one object, with pressures and loads that can change between
//!   steps.
//!
//! Frames: the base `{S0}` is the identity, the undeformed arm runs along +z, gravity defaults
//! to `(0, 0, 9.81)` m/s² (the arm hangs). Loads are dead loads in the base frame. Pressures are
//! `(n, 4)` gauge pressures (Pa) in the chamber order of `docs/conventions.md` ("Chambers").
//!
//! ```
//! use puj_core::Config;
//! use puj_sim::{Loads, SoftArmSim};
//! let config = Config::with_segments(4, Default::default()).unwrap();
//! let mut sim = SoftArmSim::from_config(&config).unwrap();
//! let mut loads = sim.loads();
//! loads.tip_mass_kg = 0.5;
//! let state = sim.solve_static(&[[0.0; 4]; 4], &loads).unwrap();
//! assert!(state.converged);
//! assert!(state.frames[4].translation.z > 0.6); // hanging, stretched by its weight
//! ```

// Index loops over nodes/elements/segments read clearer than zipped iterators here.
#![allow(clippy::needless_range_loop)]

pub mod dynamics;
pub mod rig;
pub mod rod;
pub mod statics;

use nalgebra::Vector3;

pub use dynamics::DynamicRod;
pub use rig::{Capture, RigOptions, SimulatedRig};
pub use rod::{RodModel, Section};
pub use statics::StaticSolution;

use puj_core::config::Config;
use puj_core::error::{Error, Result, check_non_negative};
use puj_core::so3::Pose;
use statics::StaticWorkspace;

/// A linear spring pulling the tip point towards an anchor: `F = −k (p_tip − anchor)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TipSpring {
    /// Anchor point (m, base frame).
    pub anchor_m: Vector3<f64>,
    /// Stiffness `k` (N/m), ≥ 0.
    pub stiffness_n_m: f64,
}

/// External loads, all dead loads in the base frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Loads {
    /// Point mass at the tip (kg), ≥ 0 (weight only; its rotational inertia is ignored).
    pub tip_mass_kg: f64,
    /// Force at the tip (N).
    pub tip_force_n: Vector3<f64>,
    /// Moment at the tip (N·m).
    pub tip_moment_nm: Vector3<f64>,
    /// Gravitational acceleration (m/s²).
    pub gravity_m_s2: Vector3<f64>,
    /// Optional tip spring (contact tasks).
    pub tip_spring: Option<TipSpring>,
}

impl Loads {
    /// No tip load, the given gravity.
    pub fn unloaded(gravity_m_s2: Vector3<f64>) -> Self {
        Self {
            tip_mass_kg: 0.0,
            tip_force_n: Vector3::zeros(),
            tip_moment_nm: Vector3::zeros(),
            gravity_m_s2,
            tip_spring: None,
        }
    }

    /// Checks finiteness and signs; errors name the field.
    pub fn check(&self) -> Result<()> {
        let finite3 = |argument: &'static str, v: &Vector3<f64>| -> Result<()> {
            match v.iter().position(|x| !x.is_finite()) {
                None => Ok(()),
                Some(i) => Err(Error::NonFinite {
                    argument,
                    index: format!("[{i}]"),
                    value: v[i],
                }),
            }
        };
        check_non_negative("tip_mass", self.tip_mass_kg)?;
        finite3("tip_force", &self.tip_force_n)?;
        finite3("tip_moment", &self.tip_moment_nm)?;
        finite3("gravity", &self.gravity_m_s2)?;
        if let Some(s) = &self.tip_spring {
            finite3("tip_spring.anchor", &s.anchor_m)?;
            check_non_negative("tip_spring.stiffness", s.stiffness_n_m)?;
        }
        Ok(())
    }
}

/// The simulator: an immutable [`RodModel`], the static solver's workspace (warm start), the
/// dynamic rod state, and the current pressures and loads.
#[derive(Debug, Clone)]
pub struct SoftArmSim {
    model: RodModel,
    statics: StaticWorkspace,
    rod: DynamicRod,
    pressures: Vec<[f64; 4]>,
    loads: Loads,
}

impl SoftArmSim {
    /// Builds the simulator; the dynamic rod starts straight at rest, unactuated, under the
    /// configured gravity.
    pub fn from_config(config: &Config) -> Result<Self> {
        let model = RodModel::from_config(config)?;
        let loads = Loads::unloaded(model.gravity_m_s2);
        let pressures = vec![[0.0; 4]; model.n_segments()];
        let rod = DynamicRod::new(&model, &pressures, &loads);
        Ok(Self {
            statics: StaticWorkspace::new(&model),
            rod,
            pressures,
            loads,
            model,
        })
    }

    /// The model.
    pub fn model(&self) -> &RodModel {
        &self.model
    }

    /// Number of segments `n`.
    pub fn n_segments(&self) -> usize {
        self.model.n_segments()
    }

    /// The current pressures `(n, 4)` (Pa).
    pub fn pressures(&self) -> &[[f64; 4]] {
        &self.pressures
    }

    /// The current loads of the dynamic rod.
    pub fn loads(&self) -> Loads {
        self.loads
    }

    /// Solves static equilibrium for `pressures` `(n, 4)` (Pa) and `loads`, warm-started from the
    /// last converged solve. Errors only on bad input; non-convergence is reported in the
    /// solution (`converged`, `residual`). Does not touch the dynamic state.
    pub fn solve_static(
        &mut self,
        pressures: &[[f64; 4]],
        loads: &Loads,
    ) -> Result<StaticSolution> {
        let mut out = StaticSolution::new(&self.model);
        self.solve_static_into(pressures, loads, &mut out)?;
        Ok(out)
    }

    /// Like [`SoftArmSim::solve_static`] into a preallocated solution (from
    /// [`StaticSolution::new`] for this model).
    pub fn solve_static_into(
        &mut self,
        pressures: &[[f64; 4]],
        loads: &Loads,
        out: &mut StaticSolution,
    ) -> Result<()> {
        self.model.check_pressures(pressures)?;
        loads.check()?;
        let fresh = StaticSolution::new(&self.model);
        if out.centerline.len() != fresh.centerline.len() || out.frames.len() != fresh.frames.len()
        {
            *out = fresh;
        }
        statics::solve(&self.model, &mut self.statics, pressures, loads, out);
        Ok(())
    }

    /// Forgets the static warm start: the next static solve is cold.
    pub fn clear_warm_start(&mut self) {
        self.statics.clear_warm_start();
    }

    /// Resets the dynamic rod: to a static state (positions and orientations from it, at rest,
    /// with the pressures and loads it was solved for), or, with `None`, straight at rest with
    /// zero pressures (loads kept). Time restarts at 0.
    pub fn reset(&mut self, state: Option<&StaticSolution>) -> Result<()> {
        match state {
            Some(s) => {
                self.model.check_pressures(&s.pressures)?;
                s.loads.check()?;
                if s.centerline.len() != StaticSolution::new(&self.model).centerline.len() {
                    return Err(Error::Shape {
                        argument: "state",
                        expected: "a static state of this simulator".into(),
                        got: format!("{} centreline points", s.centerline.len()),
                    });
                }
                self.pressures.copy_from_slice(&s.pressures);
                self.loads = s.loads;
                self.rod.set_actuation(&self.model, &self.pressures);
                self.rod.set_loads(&self.model, &self.loads);
                self.rod.reset_to_static(&self.model, s);
            }
            None => {
                self.pressures.iter_mut().for_each(|p| *p = [0.0; 4]);
                self.rod.set_actuation(&self.model, &self.pressures);
                self.rod.set_loads(&self.model, &self.loads);
                self.rod.reset_straight();
            }
        }
        Ok(())
    }

    /// Sets the chamber pressures `(n, 4)` (Pa) of the dynamic rod (takes effect at the next step).
    pub fn set_pressures(&mut self, pressures: &[[f64; 4]]) -> Result<()> {
        self.model.check_pressures(pressures)?;
        self.pressures.copy_from_slice(pressures);
        self.rod.set_actuation(&self.model, &self.pressures);
        Ok(())
    }

    /// Sets the loads of the dynamic rod.
    pub fn set_loads(&mut self, loads: &Loads) -> Result<()> {
        loads.check()?;
        self.loads = *loads;
        self.rod.set_loads(&self.model, &self.loads);
        Ok(())
    }

    /// Advances the dynamic rod by `dt` (s), in equal substeps no longer than the stable step.
    /// No allocation. Fails (state unchanged in meaning, but check `frames`) on a non-positive
    /// or absurdly long `dt`, or if the state becomes non-finite.
    pub fn step(&mut self, dt: f64) -> Result<()> {
        self.rod.advance(dt)
    }

    /// The largest internal substep (s) the integrator uses.
    pub fn stable_time_step(&self) -> f64 {
        self.rod.stable_time_step()
    }

    /// Simulated time (s) since the last reset.
    pub fn time(&self) -> f64 {
        self.rod.time()
    }

    /// Segment-end frames `(n + 1)` of the dynamic rod into `out`.
    pub fn frames_into(&self, out: &mut [Pose]) -> Result<()> {
        puj_core::error::check_len("frames", out.len(), self.n_segments() + 1)?;
        self.rod.frames_into(self.n_segments(), out);
        Ok(())
    }

    /// Segment-end frames `(n + 1)` of the dynamic rod.
    pub fn frames(&self) -> Vec<Pose> {
        let mut out = vec![Pose::identity(); self.n_segments() + 1];
        self.rod.frames_into(self.n_segments(), &mut out);
        out
    }

    /// Node positions of the dynamic rod (m, base frame), `n·E + 1` points.
    pub fn centerline(&self) -> &[Vector3<f64>] {
        self.rod.positions()
    }

    /// Mechanical energy of the dynamic rod (J): kinetic + elastic + gravity + tip force/spring
    /// potential (a dead tip moment has no potential and is left out).
    pub fn energy(&self) -> f64 {
        self.rod.energy(&self.loads)
    }

    /// Read access to the dynamic rod.
    pub fn rod(&self) -> &DynamicRod {
        &self.rod
    }
}

#[cfg(test)]
mod tests;
