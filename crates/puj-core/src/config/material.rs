//! `[material]`: the rod's cross-section and material, for the simulator.

use serde::{Deserialize, Serialize};

use super::section::{Section, ValidationContext, positive, within};
use crate::error::{Error, Result};

/// Shape of the cross-section.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CrossSection {
    Square,
    Circle,
}

/// `[material]`: the rod's cross-section and material.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MaterialConfig {
    pub cross_section: CrossSection,
    /// Side of a square section (m).
    pub width_m: Option<f64>,
    /// Radius of a circular section (m).
    pub radius_m: Option<f64>,
    pub density_kg_m3: f64,
    pub youngs_modulus_pa: f64,
    pub poisson_ratio: f64,
    /// Overrides `G = E / (2(1 + ν))` when given (Pa).
    pub shear_modulus_pa: Option<f64>,
    /// Shear stiffness is `shear_coefficient · G · A`; default 5/6 (square), 9/10 (circle).
    pub shear_coefficient: Option<f64>,
}

impl Default for MaterialConfig {
    fn default() -> Self {
        Self {
            cross_section: CrossSection::Square,
            width_m: Some(0.10),
            radius_m: None,
            density_kg_m3: 1000.0,
            youngs_modulus_pa: 1.0e6,
            poisson_ratio: 0.5,
            shear_modulus_pa: None,
            shear_coefficient: None,
        }
    }
}

impl Section for MaterialConfig {
    fn validate(&self, _ctx: &ValidationContext) -> Result<()> {
        match self.cross_section {
            CrossSection::Square => match self.width_m {
                Some(w) => positive("material.width_m", w)?,
                None => {
                    return Err(Error::Config(
                        "material.width_m is required for cross_section = \"square\"".into(),
                    ));
                }
            },
            CrossSection::Circle => match self.radius_m {
                Some(r) => positive("material.radius_m", r)?,
                None => {
                    return Err(Error::Config(
                        "material.radius_m is required for cross_section = \"circle\"".into(),
                    ));
                }
            },
        }
        positive("material.density_kg_m3", self.density_kg_m3)?;
        positive("material.youngs_modulus_pa", self.youngs_modulus_pa)?;
        within("material.poisson_ratio", self.poisson_ratio, -0.999, 0.5)?;
        if let Some(g) = self.shear_modulus_pa {
            positive("material.shear_modulus_pa", g)?;
        }
        if let Some(k) = self.shear_coefficient {
            positive("material.shear_coefficient", k)?;
        }
        Ok(())
    }
}
