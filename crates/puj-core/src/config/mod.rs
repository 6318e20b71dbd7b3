//! The one configuration schema of `puj`, read from TOML (serde + toml, unknown keys rejected).
//!
//! ```toml
//! [arm]
//! segments = 4
//! segment_length_m = 0.15          # one value, or one per segment
//! parametrization = "paper"        # or "torsion_free"
//!
//! [estimation]
//! method = "robust"                # or "paper" (the paper's eq. 3)
//! epsilon_rad = 0.05
//! ```
//!
//! Each section is a leaf module that owns its type, its defaults and the checks of its keys
//! ([`Section`]) and imports nothing from here or from the algorithms; [`Config`] only lists
//! the sections (`docs/architecture.md`, "Configuration"). Every section but `[arm]` has
//! defaults (the paper's arm). A new section is a new leaf file plus two lines here: its
//! `pub mod` and its entry in the `sections!` list.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

pub mod actuation;
pub mod arm;
pub mod controller;
pub mod estimation;
pub mod material;
pub mod mocap;
pub mod safety;
pub mod section;
pub mod sim;
pub mod valves;

pub use actuation::ActuationConfig;
pub use arm::{ArmConfig, MAX_SEGMENTS, Parametrization, SegmentLengths};
pub use controller::{ControlModel, ControllerConfig, Stiffness, Task};
pub use estimation::{EstimationConfig, EstimationMethod};
pub use material::{CrossSection, MaterialConfig};
pub use mocap::MocapConfig;
pub use safety::SafetyConfig;
pub use section::{MAX_GAUGE_PRESSURE_PA, Section, ValidationContext};
pub use sim::SimConfig;
pub use valves::ValvesConfig;

/// Declares [`Config`]: the required `[arm]` and the optional sections, in validation order,
/// each field named after its TOML table and typed by its leaf's [`Section`]. A section that
/// supplies a value of the [`ValidationContext`] comes before the sections that read it.
macro_rules! sections {
    ($($name:ident: $ty:ty),* $(,)?) => {
        /// The whole configuration. Only `[arm]` is required.
        #[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
        #[serde(deny_unknown_fields)]
        pub struct Config {
            /// `[arm]`: see [`ArmConfig`].
            pub arm: ArmConfig,
            $(
                #[doc = concat!("`[", stringify!($name), "]`: see its leaf module [`", stringify!($name), "`].")]
                #[serde(default)]
                pub $name: $ty,
            )*
        }

        impl Config {
            /// Checks every value against its bounds, each section once in the arm's
            /// [`ValidationContext`]; errors name the key.
            pub fn validate(&self) -> Result<()> {
                self.arm.validate()?;
                let ctx = self.validation_context();
                $( Section::validate(&self.$name, &ctx)?; )*
                Ok(())
            }

            /// The TOML names of the optional sections, in validation order.
            pub const SECTIONS: &'static [&'static str] = &[$(stringify!($name)),*];
        }
    };
}

sections! {
    estimation: EstimationConfig,
    material: MaterialConfig,
    actuation: ActuationConfig,
    sim: SimConfig,
    controller: ControllerConfig,
    safety: SafetyConfig,
    mocap: MocapConfig,
    valves: ValvesConfig,
}

impl Config {
    /// What the sections are checked against: the arm's segment count, `controller.rate_hz`
    /// and `actuation.max_pressure_pa`.
    pub fn validation_context(&self) -> ValidationContext {
        ValidationContext {
            segments: self.arm.segments,
            rate_hz: self.controller.rate_hz,
            actuation_max_pressure_pa: self.actuation.max_pressure_pa,
        }
    }

    /// The hard cap on every chamber command (Pa): the smallest pressure limit any section
    /// declares. The limits are
    ///
    /// * `actuation.max_pressure_pa`: what the chambers are built for; the controller's own
    ///   pressure mapping saturates at it;
    /// * `safety.max_pressure_pa` (optional): what the safety supervisor lets through to the
    ///   valves (at most `actuation.max_pressure_pa`);
    /// * `valves.max_pressure_pa` (optional): the valve driver's clamp before scaling to
    ///   device units (e.g. the regulators' range).
    ///
    /// The supervisor clamps every command to this cap, so no section can raise another's
    /// limit. Each is at most [`MAX_GAUGE_PRESSURE_PA`].
    pub fn pressure_cap_pa(&self) -> f64 {
        [self.safety.max_pressure_pa, self.valves.max_pressure_pa]
            .into_iter()
            .flatten()
            .fold(self.actuation.max_pressure_pa, f64::min)
    }
}

fn merge_tables(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge_tables(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// The text of `configs/paper_arm.toml`.
pub const PAPER_ARM_TOML: &str = include_str!("../../../../configs/paper_arm.toml");

impl Config {
    /// Parses and validates TOML text.
    pub fn from_toml(text: &str) -> Result<Self> {
        let c: Config = toml::from_str(text).map_err(|e| Error::Config(e.to_string()))?;
        c.validate()?;
        Ok(c)
    }

    /// Reads, parses and validates a TOML file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| Error::Io {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        Self::from_toml(&text).map_err(|e| match e {
            Error::Config(m) => Error::Config(format!("{}: {m}", path.display())),
            other => other,
        })
    }

    /// The shipped configuration of the paper's four-segment arm (`configs/paper_arm.toml`,
    /// compiled in).
    pub fn paper_arm() -> Self {
        // Never a silent fallback to defaults: `config::tests::shipped_paper_arm_parses` keeps
        // the shipped file valid.
        Self::from_toml(PAPER_ARM_TOML).expect("configs/paper_arm.toml is a valid configuration")
    }

    /// This configuration with the keys of a TOML `fragment` laid over it (tables merge key by
    /// key; other values replace), validated like a file. E.g. `"[controller]\nmodel = \"pcc\""`.
    pub fn merged(&self, fragment: &str) -> Result<Self> {
        let over: toml::Table =
            toml::from_str(fragment).map_err(|e| Error::Config(e.to_string()))?;
        let mut base = self.to_table()?;
        merge_tables(&mut base, over);
        Self::from_toml(&toml::to_string(&base).map_err(|e| Error::Config(e.to_string()))?)
    }

    /// Serializes back to TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// [`Config::to_toml`] read back as a table: every section with every default spelled
    /// out. (Through the text, so that the wheel carries one TOML serializer.)
    pub fn to_table(&self) -> Result<toml::Table> {
        toml::from_str(&self.to_toml()).map_err(|e| Error::Config(e.to_string()))
    }

    /// A default configuration with `segments` segments of the paper's length.
    pub fn with_segments(segments: usize, parametrization: Parametrization) -> Result<Self> {
        let c = Config {
            arm: ArmConfig {
                segments,
                parametrization,
                ..ArmConfig::default()
            },
            ..Config::default()
        };
        c.validate()?;
        Ok(c)
    }

    /// Rest length of every segment (m), one per segment.
    pub fn segment_lengths(&self) -> Vec<f64> {
        self.arm.segment_lengths()
    }
}

#[cfg(test)]
mod tests;
