//! `[actuation]`: chamber geometry and pressure limits (`docs/conventions.md`, "Chambers").

use serde::{Deserialize, Serialize};

use super::section::{Section, ValidationContext, positive, pressure_limit, within};
use crate::error::{Error, Result};

/// `[actuation]`: chamber geometry (`docs/conventions.md`, "Chambers") and pressure limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActuationConfig {
    /// Chamber spacing `a1` (m): `l_x = a1 / 2`.
    pub a1_m: f64,
    /// Chamber spacing `a2` (m): `l_y = (a2 − a1) / 2`.
    pub a2_m: f64,
    /// Effective area `s` on which a chamber's pressure acts (m²).
    pub chamber_area_m2: f64,
    /// Chamber centroids `(x, y)` in the segment frame (m), order p1..p4; overrides a1/a2.
    pub chamber_centroids_m: Option<[[f64; 2]; 4]>,
    /// Highest gauge pressure a valve may command (Pa).
    pub max_pressure_pa: f64,
    /// Lowest gauge pressure the simulator accepts (Pa); the controller commands ≥ 0.
    pub min_pressure_pa: f64,
}

impl Default for ActuationConfig {
    fn default() -> Self {
        Self {
            a1_m: 0.05,
            a2_m: 0.10,
            chamber_area_m2: 5.0e-3,
            chamber_centroids_m: None,
            max_pressure_pa: 2.5e5,
            min_pressure_pa: -1.0e5,
        }
    }
}

impl ActuationConfig {
    /// `(l_x, l_y)` = `(a1 / 2, (a2 − a1) / 2)` (m).
    pub fn lever_arms(&self) -> (f64, f64) {
        (self.a1_m / 2.0, (self.a2_m - self.a1_m) / 2.0)
    }

    /// Chamber centroids `(x, y)` (m), order p1..p4: the override, or the layout of
    /// `docs/conventions.md` ("Chambers").
    pub fn centroids(&self) -> [[f64; 2]; 4] {
        if let Some(c) = self.chamber_centroids_m {
            return c;
        }
        let (lx, ly) = self.lever_arms();
        [[-ly, lx], [ly, lx], [-ly, -lx], [ly, -lx]]
    }
}

impl Section for ActuationConfig {
    fn validate(&self, _ctx: &ValidationContext) -> Result<()> {
        positive("actuation.a1_m", self.a1_m)?;
        positive("actuation.a2_m", self.a2_m)?;
        if self.a2_m <= self.a1_m && self.chamber_centroids_m.is_none() {
            return Err(Error::Config(format!(
                "actuation.a2_m = {} must exceed actuation.a1_m = {}",
                self.a2_m, self.a1_m
            )));
        }
        positive("actuation.chamber_area_m2", self.chamber_area_m2)?;
        if let Some(c) = self.chamber_centroids_m {
            for (i, xy) in c.iter().enumerate() {
                for (j, v) in xy.iter().enumerate() {
                    if !v.is_finite() {
                        return Err(Error::Config(format!(
                            "actuation.chamber_centroids_m[{i}][{j}] = {v} must be finite"
                        )));
                    }
                }
            }
        }
        pressure_limit("actuation.max_pressure_pa", self.max_pressure_pa)?;
        within(
            "actuation.min_pressure_pa",
            self.min_pressure_pa,
            -1.0e5,
            self.max_pressure_pa,
        )
    }
}
