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
pub use section::Section;
pub use sim::SimConfig;
pub use valves::ValvesConfig;

/// Declares [`Config`]: the required `[arm]` and the optional sections, in validation order,
/// each field named after its TOML table and typed by its leaf's [`Section`].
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
            /// Checks every value against its bounds, each section once; errors name the key.
            pub fn validate(&self) -> Result<()> {
                self.arm.validate()?;
                let n = self.arm.segments;
                $( Section::validate(&self.$name, n)?; )*
                self.validate_across()
            }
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
    /// The checks that relate keys of different sections.
    fn validate_across(&self) -> Result<()> {
        self.safety.validate_against(self.actuation.max_pressure_pa)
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
        Self::from_toml(PAPER_ARM_TOML).unwrap_or_default()
    }

    /// This configuration with the keys of a TOML `fragment` laid over it (tables merge key by
    /// key; other values replace), validated like a file. E.g. `"[controller]\nmodel = \"pcc\""`.
    pub fn merged(&self, fragment: &str) -> Result<Self> {
        let over: toml::Table =
            toml::from_str(fragment).map_err(|e| Error::Config(e.to_string()))?;
        let mut base: toml::Table =
            toml::from_str(&self.to_toml()).map_err(|e| Error::Config(e.to_string()))?;
        merge_tables(&mut base, over);
        Self::from_toml(&toml::to_string(&base).map_err(|e| Error::Config(e.to_string()))?)
    }

    /// Serializes back to TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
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
mod tests {
    use super::*;

    #[test]
    fn minimal_config_gets_defaults() {
        let c = Config::from_toml("[arm]\nsegments = 3\n").unwrap();
        assert_eq!(c.segment_lengths(), vec![0.15; 3]);
        assert_eq!(c.estimation.epsilon_rad, 0.05);
    }

    #[test]
    fn per_segment_lengths() {
        let c = Config::from_toml("[arm]\nsegments = 2\nsegment_length_m = [0.1, 0.2]\n").unwrap();
        assert_eq!(c.segment_lengths(), vec![0.1, 0.2]);
        let e = Config::from_toml("[arm]\nsegments = 3\nsegment_length_m = [0.1, 0.2]\n");
        assert!(e.unwrap_err().to_string().contains("arm.segment_length_m"));
    }

    #[test]
    fn unknown_keys_are_named() {
        let e = Config::from_toml("[arm]\nsegments = 3\nsegmnets = 4\n").unwrap_err();
        assert!(e.to_string().contains("segmnets"), "{e}");
        let e = Config::from_toml("[arm]\nsegments = 3\n[estimaton]\n").unwrap_err();
        assert!(e.to_string().contains("estimaton"), "{e}");
    }

    #[test]
    fn wrong_types_are_named() {
        let e = Config::from_toml("[arm]\nsegments = \"four\"\n").unwrap_err();
        assert!(e.to_string().contains("segments"), "{e}");
        let e = Config::from_toml("[arm]\nsegments = 4\nparametrization = \"pcc\"\n").unwrap_err();
        assert!(e.to_string().contains("parametrization"), "{e}");
    }

    #[test]
    fn bounds_are_named() {
        let e = Config::from_toml("[arm]\nsegments = 0\n").unwrap_err();
        assert!(e.to_string().contains("arm.segments = 0"), "{e}");
        let e =
            Config::from_toml("[arm]\nsegments = 2\nsegment_length_m = [0.1, -1]\n").unwrap_err();
        assert!(
            e.to_string().contains("arm.segment_length_m[1] = -1"),
            "{e}"
        );
    }

    #[test]
    fn shipped_paper_arm_parses() {
        let c = Config::from_toml(PAPER_ARM_TOML).unwrap();
        assert_eq!(c, Config::paper_arm());
        assert_eq!(c.segment_lengths(), vec![0.15; 4]);
    }

    #[test]
    fn merged_overrides_only_the_given_keys() {
        let c = Config::paper_arm();
        let m = c.merged("[estimation]\nepsilon_rad = 0.01\n").unwrap();
        assert_eq!(m.estimation.epsilon_rad, 0.01);
        assert_eq!(m.estimation.method, c.estimation.method);
        assert_eq!(m.material, c.material);
        let e = c.merged("[estimation]\nepsilonrad = 0.01\n").unwrap_err();
        assert!(e.to_string().contains("epsilonrad"), "{e}");
    }

    #[test]
    fn round_trips_through_toml() {
        let c = Config::with_segments(4, Parametrization::TorsionFree).unwrap();
        assert_eq!(Config::from_toml(&c.to_toml()).unwrap(), c);
    }
}
