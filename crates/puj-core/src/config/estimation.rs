//! `[estimation]`: how measured frames become a configuration (`docs/math.md`, "Frames to q").

use serde::{Deserialize, Serialize};

use super::section::{Section, ValidationContext, within};
use crate::error::{Error, Result};

/// Default tolerance on `max |RᵀR − I|` and `|det R − 1|` for measured rotations.
pub const DEFAULT_ORTHONORMALITY_TOLERANCE: f64 = 1e-6;

/// How frames are turned into a configuration (`docs/math.md`, "Frames to q").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EstimationMethod {
    /// Angles that reproduce the measured tip axis exactly, lengths by least squares
    /// regularised toward `d1 = d2` by the expected position noise; no gate.
    #[default]
    Regularized,
    /// Angles as [`EstimationMethod::Regularized`], lengths by least squares, `d1 = d2` imposed
    /// below the bend ε (a hard gate).
    Robust,
    /// The paper's eq. (3) (ZYX Euler angles, α dropped; gates on angle magnitudes).
    Paper,
}

impl EstimationMethod {
    /// Parses `"regularized"`, `"robust"` or `"paper"`.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "regularized" => Ok(Self::Regularized),
            "robust" => Ok(Self::Robust),
            "paper" => Ok(Self::Paper),
            _ => Err(Error::UnknownName {
                argument: "method",
                value: name.to_owned(),
                expected: "\"regularized\", \"robust\", \"paper\"",
            }),
        }
    }

    /// The name used in config files and from Python.
    pub fn name(self) -> &'static str {
        match self {
            Self::Regularized => "regularized",
            Self::Robust => "robust",
            Self::Paper => "paper",
        }
    }
}

/// `[estimation]`: frame → configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimationConfig {
    /// Default estimator.
    pub method: EstimationMethod,
    /// Bends smaller than this (rad) are treated as straight, `d1 = d2` ("robust", "paper").
    pub epsilon_rad: f64,
    /// Expected noise of a measured segment-tip position (m, one standard deviation); the
    /// "regularized" estimator's pull toward `d1 = d2`. 0 for exact frames.
    pub position_noise_m: f64,
    /// Accepted deviation of measured rotations from orthonormality.
    pub orthonormality_tolerance: f64,
}

impl Default for EstimationConfig {
    fn default() -> Self {
        Self {
            method: EstimationMethod::Regularized,
            epsilon_rad: 0.05,
            position_noise_m: 0.0,
            orthonormality_tolerance: DEFAULT_ORTHONORMALITY_TOLERANCE,
        }
    }
}

impl Section for EstimationConfig {
    fn validate(&self, _ctx: &ValidationContext) -> Result<()> {
        within("estimation.epsilon_rad", self.epsilon_rad, 0.0, 1.0)?;
        within(
            "estimation.position_noise_m",
            self.position_noise_m,
            0.0,
            1.0,
        )?;
        within(
            "estimation.orthonormality_tolerance",
            self.orthonormality_tolerance,
            1e-15,
            0.5,
        )
    }
}
