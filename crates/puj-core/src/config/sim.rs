//! `[sim]`: discretisation and environment of the Cosserat-rod simulator (crate `puj-sim`).

use serde::{Deserialize, Serialize};

use super::section::{Section, ValidationContext, within};
use crate::error::{Error, Result};

/// `[sim]`: discretisation and environment of the Cosserat-rod simulator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// Rod elements per segment (dynamics) and integration steps per segment (statics).
    pub elements_per_segment: usize,
    /// Fraction of critical damping of the first bending mode (0 allowed).
    pub damping_ratio: f64,
    /// Gravity in the base frame (m/s²); the paper's arm hangs, so +z.
    pub gravity_m_s2: [f64; 3],
    /// RK4 steps per rod element in the static (shooting) solve, 1..=64.
    pub static_steps_per_element: usize,
    /// Convergence tolerance of the static solve on the scaled boundary residual (dimensionless:
    /// tip forces in units of `EI/L²`, tip moments in units of `EI/L`, `L` the arm length).
    pub static_tolerance: f64,
    /// Newton iteration cap of one static solve (continuation stages each get this many).
    pub static_max_iterations: usize,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            elements_per_segment: 10,
            damping_ratio: 0.05,
            gravity_m_s2: [0.0, 0.0, 9.81],
            static_steps_per_element: 2,
            static_tolerance: 1e-9,
            static_max_iterations: 50,
        }
    }
}

impl Section for SimConfig {
    fn validate(&self, _ctx: &ValidationContext) -> Result<()> {
        if self.elements_per_segment == 0 || self.elements_per_segment > 1000 {
            return Err(Error::Config(format!(
                "sim.elements_per_segment = {} must lie in [1, 1000]",
                self.elements_per_segment
            )));
        }
        within("sim.damping_ratio", self.damping_ratio, 0.0, 10.0)?;
        if self.static_steps_per_element == 0 || self.static_steps_per_element > 64 {
            return Err(Error::Config(format!(
                "sim.static_steps_per_element = {} must lie in [1, 64]",
                self.static_steps_per_element
            )));
        }
        within("sim.static_tolerance", self.static_tolerance, 1e-15, 1e-2)?;
        if self.static_max_iterations == 0 || self.static_max_iterations > 10_000 {
            return Err(Error::Config(format!(
                "sim.static_max_iterations = {} must lie in [1, 10000]",
                self.static_max_iterations
            )));
        }
        for (i, g) in self.gravity_m_s2.iter().enumerate() {
            if !g.is_finite() {
                return Err(Error::Config(format!(
                    "sim.gravity_m_s2[{i}] = {g} must be finite"
                )));
            }
        }
        Ok(())
    }
}
