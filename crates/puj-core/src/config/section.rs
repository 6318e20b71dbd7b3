//! What every configuration section shares: the [`Section`] contract, the arm's
//! [`ValidationContext`] it is checked in, and the bound checks whose errors name the key
//! (`section.key = value must …`).

use crate::error::{Error, Result};

/// Highest gauge pressure any section may declare (Pa): 1 MPa = 10 bar, well above any soft
/// actuator (the shipped arm runs at 2.5 bar). `actuation.max_pressure_pa`,
/// `safety.max_pressure_pa` and `valves.max_pressure_pa` above it are refused as physically
/// absurd (a typo, or a unit slip such as kPa for Pa).
pub const MAX_GAUGE_PRESSURE_PA: f64 = 1.0e6;

/// What a section may need to know about the rest of the configuration to check its keys.
/// Built by [`Config::validate`](super::Config::validate) after `[arm]` is checked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValidationContext {
    /// `arm.segments`, already checked to lie in `[1, MAX_SEGMENTS]`.
    pub segments: usize,
    /// `controller.rate_hz` (Hz). Checked by `[controller]`, which `Config` validates before
    /// the sections that read it (`[valves]`).
    pub rate_hz: f64,
    /// `actuation.max_pressure_pa` (Pa). Checked by `[actuation]`, which `Config` validates
    /// before the sections that read it (`[safety]`).
    pub actuation_max_pressure_pa: f64,
}

impl ValidationContext {
    /// The context of an arm of `segments` segments with the default other sections.
    pub fn with_segments(segments: usize) -> Self {
        Self {
            segments,
            rate_hz: super::ControllerConfig::default().rate_hz,
            actuation_max_pressure_pa: super::ActuationConfig::default().max_pressure_pa,
        }
    }
}

/// One `[section]` of the configuration, owned by its leaf module: its type, its defaults
/// (`Default`, used when the section is absent) and the checks of its own keys.
pub trait Section: Default {
    /// Checks every value against its bounds in the arm's context; errors name the key as
    /// `section.key`.
    fn validate(&self, ctx: &ValidationContext) -> Result<()>;
}

/// `key = v` (Pa) must be finite, `> 0` and at most [`MAX_GAUGE_PRESSURE_PA`].
pub(crate) fn pressure_limit(key: &str, v: f64) -> Result<()> {
    satisfies(
        key,
        v,
        v > 0.0 && v <= MAX_GAUGE_PRESSURE_PA,
        "in (0, 1e6] Pa (at most 10 bar gauge)",
    )
}

/// `key = v` must be finite and `> 0`.
pub(crate) fn positive(key: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Error::Config(format!(
            "{key} = {v} must be a finite number > 0"
        )))
    }
}

/// `key = v` must be finite and in `[min, max]`.
pub(crate) fn within(key: &str, v: f64, min: f64, max: f64) -> Result<()> {
    if v.is_finite() && v >= min && v <= max {
        Ok(())
    } else {
        Err(Error::Config(format!(
            "{key} = {v} must lie in [{min}, {max}]"
        )))
    }
}

/// `key = v` must be finite and satisfy `ok`, described by `bound` (e.g. `"in (0, 1e5]"`).
pub(crate) fn satisfies(key: &str, v: f64, ok: bool, bound: &str) -> Result<()> {
    if v.is_finite() && ok {
        Ok(())
    } else {
        Err(Error::Config(format!("{key} = {v} must be {bound}")))
    }
}
