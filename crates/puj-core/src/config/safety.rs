//! `[safety]`: the limits and deadlines of the safety supervisor that sits between the controller
//! and the valves (used by `puj-io`'s `safety` module; see `docs/architecture.md`).

use serde::{Deserialize, Serialize};

use super::section::{Section, ValidationContext, pressure_limit};
use crate::error::{Error, Result};

/// `[safety]`: what the supervisor lets through to the valves, and when it holds or vents.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// A measurement whose receive stamp is older than this many control periods is stale
    /// (default 2).
    pub stale_after_periods: f64,
    /// How long the last good command is held while measurements are stale or a frame is
    /// invalid before the valves are vented and the fault latched (s, default 0.25).
    pub hold_s: f64,
    /// Consecutive overrun ticks that vent and latch a fault (default 5).
    pub max_overrun_streak: u32,
    /// Highest pressure any command may carry (Pa); default `actuation.max_pressure_pa`, and
    /// never above it.
    pub max_pressure_pa: Option<f64>,
    /// Largest change of any chamber's command per second (Pa/s); default
    /// `controller.max_pressure_rate_pa_s`.
    pub max_pressure_rate_pa_s: Option<f64>,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            stale_after_periods: 2.0,
            hold_s: 0.25,
            max_overrun_streak: 5,
            max_pressure_pa: None,
            max_pressure_rate_pa_s: None,
        }
    }
}

impl Section for SafetyConfig {
    /// Also checks `safety.max_pressure_pa` against `actuation.max_pressure_pa` (from `ctx`).
    fn validate(&self, ctx: &ValidationContext) -> Result<()> {
        let bad = |key: &str, v: f64, bound: &str| {
            Err(Error::Config(format!("safety.{key} = {v} must be {bound}")))
        };
        let s = self.stale_after_periods;
        if !(s.is_finite() && (1.0..=1.0e4).contains(&s)) {
            return bad("stale_after_periods", s, "in [1, 1e4]");
        }
        if !(self.hold_s.is_finite() && (0.0..=60.0).contains(&self.hold_s)) {
            return bad("hold_s", self.hold_s, "in [0, 60]");
        }
        if self.max_overrun_streak == 0 {
            return Err(Error::Config(
                "safety.max_overrun_streak = 0 must be ≥ 1".to_owned(),
            ));
        }
        if let Some(p) = self.max_pressure_pa {
            pressure_limit("safety.max_pressure_pa", p)?;
            let a = ctx.actuation_max_pressure_pa;
            if p > a {
                return bad(
                    "max_pressure_pa",
                    p,
                    &format!("in (0, actuation.max_pressure_pa = {a}]"),
                );
            }
        }
        if let Some(r) = self.max_pressure_rate_pa_s {
            if !(r.is_finite() && r > 0.0) {
                return bad("max_pressure_rate_pa_s", r, "a finite number > 0");
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_bounds_are_named() {
        let ctx = ValidationContext::with_segments(4);
        SafetyConfig::default().validate(&ctx).unwrap();
        let c = SafetyConfig {
            max_pressure_pa: Some(3.0e5),
            ..SafetyConfig::default()
        };
        let e = c.validate(&ctx).unwrap_err().to_string();
        assert!(e.contains("safety.max_pressure_pa = 300000"), "{e}");
        let c = SafetyConfig {
            stale_after_periods: 0.5,
            ..SafetyConfig::default()
        };
        let e = c.validate(&ctx).unwrap_err().to_string();
        assert!(e.contains("safety.stale_after_periods = 0.5"), "{e}");
    }
}
