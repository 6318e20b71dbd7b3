//! `[arm]`: the kinematic structure (segment count, rest lengths, parametrization).

use serde::{Deserialize, Deserializer, Serialize};

use super::section::positive;
use crate::error::{Error, Result};

/// Most segments an arm may have.
pub const MAX_SEGMENTS: usize = 64;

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

/// `[arm]`: the kinematic structure. The one required section: the others are checked against
/// its segment count.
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

impl ArmConfig {
    /// Rest length of every segment (m), one per segment.
    pub fn segment_lengths(&self) -> Vec<f64> {
        match &self.segment_length_m {
            SegmentLengths::All(l) => vec![*l; self.segments],
            SegmentLengths::Each(v) => v.clone(),
        }
    }

    /// Checks the segment count and lengths; errors name the key (`arm.segments`, …).
    pub fn validate(&self) -> Result<()> {
        let n = self.segments;
        if n == 0 || n > MAX_SEGMENTS {
            return Err(Error::Config(format!(
                "arm.segments = {n} must lie in [1, {MAX_SEGMENTS}]"
            )));
        }
        match &self.segment_length_m {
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
        Ok(())
    }
}
