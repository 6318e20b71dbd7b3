//! The one configuration schema of `puj`, read from TOML (serde + toml, unknown keys rejected).
//!
//! ```toml
//! [arm]
//! segments = 4
//! segment_length_m = 0.15          # one value, or one per segment
//! parametrization = "paper"        # or "torsion_free"
//!
//! [estimation]
//! method = "regularized"           # or "robust" (gated), "paper" (the paper's eq. 3)
//! position_noise_m = 0.0
//! epsilon_rad = 0.05
//! ```
//!
//! `[material]`, `[actuation]` and `[sim]` describe the physical arm for the simulator; every
//! section but `[arm]` has defaults (the paper's arm, DESIGN.md §5).

use std::path::Path;

use serde::{Deserialize, Deserializer, Serialize};

use crate::error::{Error, Result};
use crate::so3::DEFAULT_ORTHONORMALITY_TOLERANCE;

/// How the rotation of a PUJ segment is parametrized by `(θ1, θ2)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Parametrization {
    /// The paper's eq. (2): `Ry(θ1)·Rx(θ2)`.
    #[default]
    Paper,
    /// `exp([θ2, θ1, 0]^)`: a rotation about an axis in the segment's base xy plane.
    TorsionFree,
}

impl Parametrization {
    /// Parses `"paper"` or `"torsion_free"`.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "paper" => Ok(Self::Paper),
            "torsion_free" => Ok(Self::TorsionFree),
            _ => Err(Error::UnknownName {
                argument: "parametrization",
                value: name.to_owned(),
                expected: "\"paper\", \"torsion_free\"",
            }),
        }
    }

    /// The name used in config files and from Python.
    pub fn name(self) -> &'static str {
        match self {
            Self::Paper => "paper",
            Self::TorsionFree => "torsion_free",
        }
    }
}

/// How frames are turned into a configuration (DESIGN.md §4.3).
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

/// Segment lengths: one value for all segments, or one per segment (m).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum SegmentLengths {
    All(f64),
    Each(Vec<f64>),
}

impl<'de> Deserialize<'de> for SegmentLengths {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = SegmentLengths;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a length in metres or an array with one length per segment")
            }
            fn visit_f64<E: serde::de::Error>(self, v: f64) -> std::result::Result<Self::Value, E> {
                Ok(SegmentLengths::All(v))
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> std::result::Result<Self::Value, E> {
                Ok(SegmentLengths::All(v as f64))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> std::result::Result<Self::Value, E> {
                Ok(SegmentLengths::All(v as f64))
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut seq: A,
            ) -> std::result::Result<Self::Value, A::Error> {
                let mut out = Vec::new();
                while let Some(v) = seq.next_element::<f64>()? {
                    out.push(v);
                }
                Ok(SegmentLengths::Each(out))
            }
        }
        d.deserialize_any(V)
    }
}

fn default_length() -> SegmentLengths {
    SegmentLengths::All(0.15)
}

/// `[arm]`: the kinematic structure.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmConfig {
    /// Number of segments, 1..=64.
    pub segments: usize,
    /// Rest length of each segment (m).
    #[serde(default = "default_length")]
    pub segment_length_m: SegmentLengths,
    /// Rotation parametrization of the PUJ model.
    #[serde(default)]
    pub parametrization: Parametrization,
}

impl Default for ArmConfig {
    fn default() -> Self {
        Self {
            segments: 4,
            segment_length_m: default_length(),
            parametrization: Parametrization::Paper,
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

/// `[actuation]`: chamber geometry (DESIGN.md §4.7) and pressure limits.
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

    /// Chamber centroids `(x, y)` (m), order p1..p4: the override, or DESIGN.md §4.7's layout.
    pub fn centroids(&self) -> [[f64; 2]; 4] {
        if let Some(c) = self.chamber_centroids_m {
            return c;
        }
        let (lx, ly) = self.lever_arms();
        [[-ly, lx], [ly, lx], [-ly, -lx], [ly, -lx]]
    }
}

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

/// The whole configuration. Only `[arm]` is required.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    pub arm: ArmConfig,
    #[serde(default)]
    pub estimation: EstimationConfig,
    #[serde(default)]
    pub material: MaterialConfig,
    #[serde(default)]
    pub actuation: ActuationConfig,
    #[serde(default)]
    pub sim: SimConfig,
    /// `[controller]`: the task-space controller (see [`crate::control`]).
    #[serde(default)]
    pub controller: crate::control::ControllerConfig,
}

fn positive(key: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Error::Config(format!(
            "{key} = {v} must be a finite number > 0"
        )))
    }
}

fn within(key: &str, v: f64, min: f64, max: f64) -> Result<()> {
    if v.is_finite() && v >= min && v <= max {
        Ok(())
    } else {
        Err(Error::Config(format!(
            "{key} = {v} must lie in [{min}, {max}]"
        )))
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

/// Most segments an arm may have.
pub const MAX_SEGMENTS: usize = 64;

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
        match &self.arm.segment_length_m {
            SegmentLengths::All(l) => vec![*l; self.arm.segments],
            SegmentLengths::Each(v) => v.clone(),
        }
    }

    /// Checks every value against its bounds; errors name the key.
    pub fn validate(&self) -> Result<()> {
        let n = self.arm.segments;
        if n == 0 || n > MAX_SEGMENTS {
            return Err(Error::Config(format!(
                "arm.segments = {n} must lie in [1, {MAX_SEGMENTS}]"
            )));
        }
        match &self.arm.segment_length_m {
            SegmentLengths::All(l) => positive("arm.segment_length_m", *l)?,
            SegmentLengths::Each(v) => {
                if v.len() != n {
                    return Err(Error::Config(format!(
                        "arm.segment_length_m has {} entries but arm.segments = {n}",
                        v.len()
                    )));
                }
                for (i, l) in v.iter().enumerate() {
                    positive(&format!("arm.segment_length_m[{i}]"), *l)?;
                }
            }
        }
        within(
            "estimation.epsilon_rad",
            self.estimation.epsilon_rad,
            0.0,
            1.0,
        )?;
        within(
            "estimation.position_noise_m",
            self.estimation.position_noise_m,
            0.0,
            1.0,
        )?;
        within(
            "estimation.orthonormality_tolerance",
            self.estimation.orthonormality_tolerance,
            1e-15,
            0.5,
        )?;
        let m = &self.material;
        match m.cross_section {
            CrossSection::Square => match m.width_m {
                Some(w) => positive("material.width_m", w)?,
                None => {
                    return Err(Error::Config(
                        "material.width_m is required for cross_section = \"square\"".into(),
                    ));
                }
            },
            CrossSection::Circle => match m.radius_m {
                Some(r) => positive("material.radius_m", r)?,
                None => {
                    return Err(Error::Config(
                        "material.radius_m is required for cross_section = \"circle\"".into(),
                    ));
                }
            },
        }
        positive("material.density_kg_m3", m.density_kg_m3)?;
        positive("material.youngs_modulus_pa", m.youngs_modulus_pa)?;
        within("material.poisson_ratio", m.poisson_ratio, -0.999, 0.5)?;
        if let Some(g) = m.shear_modulus_pa {
            positive("material.shear_modulus_pa", g)?;
        }
        if let Some(k) = m.shear_coefficient {
            positive("material.shear_coefficient", k)?;
        }
        let a = &self.actuation;
        positive("actuation.a1_m", a.a1_m)?;
        positive("actuation.a2_m", a.a2_m)?;
        if a.a2_m <= a.a1_m && a.chamber_centroids_m.is_none() {
            return Err(Error::Config(format!(
                "actuation.a2_m = {} must exceed actuation.a1_m = {}",
                a.a2_m, a.a1_m
            )));
        }
        positive("actuation.chamber_area_m2", a.chamber_area_m2)?;
        if let Some(c) = a.chamber_centroids_m {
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
        positive("actuation.max_pressure_pa", a.max_pressure_pa)?;
        within(
            "actuation.min_pressure_pa",
            a.min_pressure_pa,
            -1.0e5,
            a.max_pressure_pa,
        )?;
        let s = &self.sim;
        if s.elements_per_segment == 0 || s.elements_per_segment > 1000 {
            return Err(Error::Config(format!(
                "sim.elements_per_segment = {} must lie in [1, 1000]",
                s.elements_per_segment
            )));
        }
        within("sim.damping_ratio", s.damping_ratio, 0.0, 10.0)?;
        if s.static_steps_per_element == 0 || s.static_steps_per_element > 64 {
            return Err(Error::Config(format!(
                "sim.static_steps_per_element = {} must lie in [1, 64]",
                s.static_steps_per_element
            )));
        }
        within("sim.static_tolerance", s.static_tolerance, 1e-15, 1e-2)?;
        if s.static_max_iterations == 0 || s.static_max_iterations > 10_000 {
            return Err(Error::Config(format!(
                "sim.static_max_iterations = {} must lie in [1, 10000]",
                s.static_max_iterations
            )));
        }
        for (i, g) in s.gravity_m_s2.iter().enumerate() {
            if !g.is_finite() {
                return Err(Error::Config(format!(
                    "sim.gravity_m_s2[{i}] = {g} must be finite"
                )));
            }
        }
        self.controller.validate(n)?;
        Ok(())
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
