//! What every configuration section shares: the [`Section`] contract and the bound checks whose
//! errors name the key (`section.key = value must …`).

use crate::error::{Error, Result};

/// One `[section]` of the configuration, owned by its leaf module: its type, its defaults
/// (`Default`, used when the section is absent) and the checks of its own keys.
pub trait Section: Default {
    /// Checks every value against its bounds; errors name the key as `section.key`.
    /// `segments` is `arm.segments`, already checked to lie in `[1, MAX_SEGMENTS]`.
    fn validate(&self, segments: usize) -> Result<()>;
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
