//! Torque ⇄ chamber-pressure mapping of a four-chamber pneumatic segment (paper eqs. 6–7, in the
//! one-sided form of `docs/math.md`, "Actuation").
//!
//! Per segment the controller works with the generalized forces `τ = (τ_y, τ_x, F_z)` (N·m, N·m,
//! N) that drive `(θ1, θ2, d1 + d2)`. Eq. (7) relates them to the pressure *components*
//! `(p_y, p_x, p_z)` (Pa):
//!
//! ```text
//! τ_y = 2·s·l_y·p_y,   τ_x = 2·s·l_x·p_x,   F_z = 4·s·p_z
//! ```
//!
//! and the one-sided eq. (6) distributes the components over the chambers `p1..p4` (Pa, gauge):
//! `p_y ≥ 0` inflates the first column `(p1, p3)`, `p_y < 0` the second `(p2, p4)` by `|p_y|`;
//! `p_x ≥ 0` inflates the first row `(p1, p2)`, `p_x < 0` the second `(p3, p4)`; `p_z` is added
//! to every chamber:
//!
//! ```text
//! p1 = p_z + p_y⁺ + p_x⁺     p2 = p_z + p_y⁻ + p_x⁺
//! p3 = p_z + p_y⁺ + p_x⁻     p4 = p_z + p_y⁻ + p_x⁻        (a⁺ = max(a, 0), a⁻ = max(−a, 0))
//! ```
//!
//! so `p1 + p4 = p2 + p3 = 2 p_z + |p_y| + |p_x|` holds for every `(p_y, p_x, p_z)`. The map is a
//! bijection between `R³` and the constraint plane; its inverse is
//! `p_y = ((p1 + p3) − (p2 + p4)) / 2`, `p_x = ((p1 + p2) − (p3 + p4)) / 2`,
//! `p_z = (Σp − 2|p_y| − 2|p_x|) / 4`.
//!
//! With the chamber layout of `docs/conventions.md` ("Chambers") (p1 at `(−l_y, +l_x)`, p2 at `(+l_y, +l_x)`, p3 at
//! `(−l_y, −l_x)`, p4 at `(+l_y, −l_x)`), the moments of the chamber forces `p_k·s` about the
//! segment axis are exactly `τ_y` and `τ_x` of eq. (7). Note that eq. (7)'s `F_z = 4 s p_z`
//! counts only the common-mode pressure: the bending pressures add a further axial force
//! `2 s (|p_y| + |p_x|)` ([`Actuation::chamber_wrench`] returns the physical total). The
//! mapping keeps eq. (7) as printed; the controller applies its physical changes through
//! [`Actuation::add_physical`], which accounts for that axial force (`docs/math.md`,
//! "Actuation": the axial coupling).
//!
//! ## Limits (the clamping rule)
//!
//! The image of a component triple lies in `[p_z, p_z + |p_y| + |p_x|]` chamber-wise (one
//! chamber always gets exactly `p_z`, one gets `p_z + |p_y| + |p_x|`). [`Actuation::clamp`]
//! therefore enforces the limits `[p_min, p_max]` on the components, never on single chambers,
//! so the result always stays on the constraint plane:
//! 1. if the bending span `|p_y| + |p_x|` exceeds `p_max − p_min`, `(p_y, p_x)` is scaled down
//!    uniformly to that span (the bending *direction* `τ_y : τ_x` is kept);
//! 2. `p_z` is clamped into `[p_min, p_max − |p_y| − |p_x|]` (the axial force gives way first).
//!
//! Priority is thus bending direction, then bending magnitude, then elongation: the tip position
//! of a long arm depends on bending far more than on elongation.

use crate::config::ActuationConfig;
use crate::error::{Error, Result, check_finite, check_len};

/// Components are kept within ±this (Pa) before scaling, so overflowing inputs stay finite.
const HUGE_PA: f64 = 1.0e300;

/// Within this much of zero (Pa) a bending component's share of the axial force is rounded
/// off ([`Actuation::bending_axial_force`]).
pub const COUPLING_ROUNDING_PA: f64 = 2.0e3;

/// `√(p² + ε²)` with ε = [`COUPLING_ROUNDING_PA`], by one square root (no `hypot`: `p²`
/// cannot overflow below 10¹⁵⁰ Pa, and beyond that the root is `|p|` to the last bit).
#[inline(always)]
fn rounded_norm(p: f64) -> f64 {
    const E2: f64 = COUPLING_ROUNDING_PA * COUPLING_ROUNDING_PA;
    if p.abs() < 1e150 {
        (p * p + E2).sqrt()
    } else {
        p.abs()
    }
}

/// `√(p² + ε²) − ε` of the [`rounded_norm`] `h` of `p`, as `p² / (h + ε)`: `|p|` less ε away
/// from zero, without the cancellation near it.
#[inline(always)]
fn rounded_abs(p: f64, h: f64) -> f64 {
    p / (h + COUPLING_ROUNDING_PA) * p
}

/// The derivative of [`rounded_abs`], `p / √(p² + ε²)`, of the [`rounded_norm`] `h` of `p`.
#[inline(always)]
fn rounded_sign(p: f64, h: f64) -> f64 {
    p / h
}

/// The coupling of a segment's bending pressures into its axial force at one eq. (7) torque:
/// [`Actuation::bending_axial_force`] and [`Actuation::coupling_slopes`] together (two square
/// roots), what the controller takes once per segment and tick.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Coupling {
    /// The axial force of the bending pressures (N).
    pub force: f64,
    /// Its slopes `(∂F_bend/∂τ_y, ∂F_bend/∂τ_x)` (1/m).
    pub slopes: [f64; 2],
}

/// Relative change (of `p_max − p_min`) below which [`Actuation::clamp`] reports no saturation.
pub const SATURATION_TOLERANCE: f64 = 1e-9;

/// The chamber geometry and pressure range of a segment (the same for every segment).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Actuation {
    /// Effective chamber area `s` (m²).
    area: f64,
    /// Lever arm of the `τ_x` pair, `l_x = a1 / 2` (m).
    lx: f64,
    /// Lever arm of the `τ_y` pair, `l_y = (a2 − a1) / 2` (m).
    ly: f64,
    /// Chamber centroids `(x, y)` (m), order p1..p4.
    centroids: [[f64; 2]; 4],
    /// Lowest chamber pressure commanded (Pa).
    p_min: f64,
    /// Highest chamber pressure commanded (Pa).
    p_max: f64,
}

impl Actuation {
    /// The mapping of `[actuation]` with the controller's pressure range `[0, max_pressure_pa]`
    /// (the valves cannot pull a vacuum; `min_pressure_pa` is the simulator's bound).
    ///
    /// The lever arms are taken from the chamber centroids,
    /// `l_y = (−x1 + x2 − x3 + x4) / 4` and `l_x = (y1 + y2 − y3 − y4) / 4`, which equal
    /// `(a2 − a1)/2` and `a1/2` for the default layout. An overridden, asymmetric layout is thus
    /// averaged (its cross-coupling between `τ_x` and `τ_y` is ignored).
    pub fn from_config(config: &ActuationConfig) -> Result<Self> {
        Self::with_limits(config, 0.0, config.max_pressure_pa)
    }

    /// Like [`Actuation::from_config`] with an explicit pressure range `[p_min, p_max]` (Pa).
    pub fn with_limits(config: &ActuationConfig, p_min: f64, p_max: f64) -> Result<Self> {
        let c = config.centroids();
        let ly = (-c[0][0] + c[1][0] - c[2][0] + c[3][0]) / 4.0;
        let lx = (c[0][1] + c[1][1] - c[2][1] - c[3][1]) / 4.0;
        for (key, v) in [("l_x (from actuation)", lx), ("l_y (from actuation)", ly)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::Config(format!(
                    "{key} = {v} must be > 0: p1, p3 must lie on the −x side and p1, p2 on the +y side"
                )));
            }
        }
        let area = config.chamber_area_m2;
        if !(area.is_finite() && area > 0.0) {
            return Err(Error::Config(format!(
                "actuation.chamber_area_m2 = {area} must be a finite number > 0"
            )));
        }
        if !(p_min.is_finite() && p_max.is_finite() && p_min < p_max) {
            return Err(Error::OutOfRange {
                argument: "p_min",
                index: String::new(),
                value: p_min,
                min: f64::NEG_INFINITY,
                max: p_max,
            });
        }
        Ok(Self {
            area,
            lx,
            ly,
            centroids: c,
            p_min,
            p_max,
        })
    }

    /// Effective chamber area `s` (m²).
    pub fn area(&self) -> f64 {
        self.area
    }

    /// `(l_x, l_y)` (m).
    pub fn lever_arms(&self) -> (f64, f64) {
        (self.lx, self.ly)
    }

    /// `(p_min, p_max)` (Pa).
    pub fn limits(&self) -> (f64, f64) {
        (self.p_min, self.p_max)
    }

    /// Largest `(|τ_y|, |τ_x|, F_z)` reachable one at a time (N·m, N·m, N).
    pub fn max_torques(&self) -> [f64; 3] {
        let span = self.p_max - self.p_min;
        [
            2.0 * self.area * self.ly * span,
            2.0 * self.area * self.lx * span,
            4.0 * self.area * self.p_max,
        ]
    }

    /// Eq. (7) inverted: `τ = (τ_y, τ_x, F_z)` → `(p_y, p_x, p_z)` (Pa). Not clamped.
    #[inline]
    pub fn components_from_torque(&self, tau: [f64; 3]) -> [f64; 3] {
        [
            tau[0] / (2.0 * self.area * self.ly),
            tau[1] / (2.0 * self.area * self.lx),
            tau[2] / (4.0 * self.area),
        ]
    }

    /// Eq. (7): `(p_y, p_x, p_z)` (Pa) → `τ = (τ_y, τ_x, F_z)` (N·m, N·m, N).
    #[inline(always)]
    pub fn torque_from_components(&self, c: [f64; 3]) -> [f64; 3] {
        [
            2.0 * self.area * self.ly * c[0],
            2.0 * self.area * self.lx * c[1],
            4.0 * self.area * c[2],
        ]
    }

    /// The one-sided eq. (6): components → chamber pressures `[p1, p2, p3, p4]` (Pa). Not
    /// clamped; satisfies `p1 + p4 = p2 + p3` exactly (up to rounding).
    #[inline]
    pub fn chambers_from_components(c: [f64; 3]) -> [f64; 4] {
        let [py, px, pz] = c;
        let (yp, ym) = (py.max(0.0), (-py).max(0.0));
        let (xp, xm) = (px.max(0.0), (-px).max(0.0));
        [pz + yp + xp, pz + ym + xp, pz + yp + xm, pz + ym + xm]
    }

    /// Inverse of eq. (6): chamber pressures → `(p_y, p_x, p_z)` (Pa). Exact on the constraint
    /// plane; off it, `p_y`, `p_x` are the column/row differences and `p_z` is fitted to the
    /// mean pressure.
    #[inline(always)]
    pub fn components_from_chambers(p: [f64; 4]) -> [f64; 3] {
        let py = ((p[0] + p[2]) - (p[1] + p[3])) * 0.5;
        let px = ((p[0] + p[1]) - (p[2] + p[3])) * 0.5;
        let pz = (p[0] + p[1] + p[2] + p[3] - 2.0 * py.abs() - 2.0 * px.abs()) * 0.25;
        [py, px, pz]
    }

    /// `(p1 + p4) − (p2 + p3)` (Pa): zero for pressures produced by this mapping.
    #[inline]
    pub fn constraint_residual(p: [f64; 4]) -> f64 {
        (p[0] + p[3]) - (p[1] + p[2])
    }

    /// Applies the clamping rule of the module docs to `(p_y, p_x, p_z)`; returns the clamped
    /// components and whether anything was changed by more than [`SATURATION_TOLERANCE`] of
    /// the range (NaN input counts as saturated). Finite in, finite out (NaN stays NaN).
    #[inline]
    pub fn clamp(&self, c: [f64; 3]) -> ([f64; 3], bool) {
        let span = self.p_max - self.p_min;
        let mut py = c[0].clamp(-HUGE_PA, HUGE_PA);
        let mut px = c[1].clamp(-HUGE_PA, HUGE_PA);
        let bend = py.abs() + px.abs();
        if bend > span {
            let k = span / bend;
            py *= k;
            px *= k;
        }
        // Rounding may leave |py| + |px| a hair above span; the upper bound below keeps pz ≥ p_min.
        let upper = (self.p_max - (py.abs() + px.abs())).max(self.p_min);
        let pz = c[2].clamp(-HUGE_PA, HUGE_PA).clamp(self.p_min, upper);
        // Changes below 1e-9 of the range (rounding, ±1e-14 Pa requests) do not count.
        let tol = SATURATION_TOLERANCE * span;
        let saturated =
            !((py - c[0]).abs() <= tol && (px - c[1]).abs() <= tol && (pz - c[2]).abs() <= tol);
        ([py, px, pz], saturated)
    }

    /// `τ` (N·m, N·m, N) → chamber pressures `[p1..p4]` (Pa) within `[p_min, p_max]` and on the
    /// constraint plane, by the clamping rule; also whether the limits were active.
    #[inline]
    pub fn pressures(&self, tau: [f64; 3]) -> ([f64; 4], bool) {
        let (c, saturated) = self.clamp(self.components_from_torque(tau));
        let mut p = Self::chambers_from_components(c);
        // Guard against rounding just outside the range (never more than a few ulps).
        for v in &mut p {
            *v = v.clamp(self.p_min, self.p_max);
        }
        (p, saturated)
    }

    /// Chamber pressures `[p1..p4]` (Pa) → `τ = (τ_y, τ_x, F_z)` via the inverse of eqs. (6)–(7).
    #[inline(always)]
    pub fn torque(&self, p: [f64; 4]) -> [f64; 3] {
        self.torque_from_components(Self::components_from_chambers(p))
    }

    /// The physical wrench of the chamber forces `p_k·s` acting along +z at the centroids:
    /// `(M_y, M_x, F_axial)` with `M = Σ r_k × (p_k s e_z)` (N·m) and `F_axial = s Σ p_k` (N).
    /// `M_y`, `M_x` equal eq. (7)'s `τ_y`, `τ_x` for the default layout.
    pub fn chamber_wrench(&self, p: [f64; 4]) -> [f64; 3] {
        let (mut mx, mut my, mut f) = (0.0, 0.0, 0.0);
        for (pk, [x, y]) in p.iter().zip(self.centroids) {
            let fk = pk * self.area;
            // (x, y, 0) × (0, 0, f) = (y f, −x f, 0).
            mx += y * fk;
            my -= x * fk;
            f += fk;
        }
        [my, mx, f]
    }

    /// The axial force of the bending pressures that eq. (7)'s `F_z` leaves out,
    /// `2 s (|p_y| + |p_x|)` (N), for eq. (7)'s `tau`: the chambers' physical axial force is
    /// `F_z + bending_axial_force(tau)` ([`Actuation::chamber_wrench`]). The magnitudes are
    /// rounded off within [`COUPLING_ROUNDING_PA`] of zero (`√(p² + ε²) − ε`): a component
    /// dithering about zero (a planar task's other bend, under marker noise) would otherwise
    /// pump the axial force on every sign change.
    #[inline]
    pub fn bending_axial_force(&self, tau: [f64; 3]) -> f64 {
        self.coupling(tau).force
    }

    /// Eq. (7)'s `tau` after the *physical* change `d = (Δτ_y, Δτ_x, ΔF)`: a bend also changes
    /// the axial force of the bending pressures, so `F_z` takes the rest
    /// (`docs/math.md`, "Actuation": the axial coupling).
    #[inline]
    pub fn add_physical(&self, tau: [f64; 3], d: [f64; 3]) -> [f64; 3] {
        self.add_physical_at(tau, self.bending_axial_force(tau), d)
    }

    /// [`Actuation::add_physical`] with `force`, the [`Actuation::bending_axial_force`] of
    /// `tau` (one segment's, reused over a tick).
    #[inline]
    pub fn add_physical_at(&self, tau: [f64; 3], force: f64, d: [f64; 3]) -> [f64; 3] {
        let (y, x) = (tau[0] + d[0], tau[1] + d[1]);
        let f = tau[2] + d[2] + force - self.bending_axial_force([y, x, 0.0]);
        [y, x, f]
    }

    /// [`Actuation::add_physical`] to first order at `tau`: the change of eq. (7)'s `τ` for the
    /// physical change `d` (linear in `d`).
    #[inline]
    pub fn physical_rate(&self, tau: [f64; 3], d: [f64; 3]) -> [f64; 3] {
        Self::physical_rate_with(self.coupling_slopes(tau), d)
    }

    /// The slopes `(∂F_bend/∂τ_y, ∂F_bend/∂τ_x)` of the bending pressures' axial force at
    /// `tau`, for [`Actuation::physical_rate_with`].
    #[inline]
    pub fn coupling_slopes(&self, tau: [f64; 3]) -> [f64; 2] {
        self.coupling(tau).slopes
    }

    /// The force and slopes of the bending pressures' axial force at `tau` ([`Coupling`]).
    #[inline]
    pub fn coupling(&self, tau: [f64; 3]) -> Coupling {
        let c = self.components_from_torque(tau);
        let (hy, hx) = (rounded_norm(c[0]), rounded_norm(c[1]));
        Coupling {
            force: 2.0 * self.area * (rounded_abs(c[0], hy) + rounded_abs(c[1], hx)),
            slopes: [
                rounded_sign(c[0], hy) / self.ly,
                rounded_sign(c[1], hx) / self.lx,
            ],
        }
    }

    /// [`Actuation::physical_rate`] with the slopes of [`Actuation::coupling_slopes`].
    #[inline]
    pub fn physical_rate_with(slopes: [f64; 2], d: [f64; 3]) -> [f64; 3] {
        [d[0], d[1], d[2] - slopes[0] * d[0] - slopes[1] * d[1]]
    }

    /// Batch over segments: `tau` (3n, per segment `τ_y, τ_x, F_z`) → `pressures` (4n, per
    /// segment `p1..p4`). Returns whether any limit was active. Errors on non-finite `tau`.
    /// No allocation.
    pub fn pressures_into(&self, tau: &[f64], pressures: &mut [f64]) -> Result<bool> {
        let n = tau.len() / 3;
        check_len("tau", tau.len(), 3 * n)?;
        check_len("pressures", pressures.len(), 4 * n)?;
        check_finite("tau", tau)?;
        let mut any = false;
        for i in 0..n {
            let (p, s) = self.pressures([tau[3 * i], tau[3 * i + 1], tau[3 * i + 2]]);
            pressures[4 * i..4 * i + 4].copy_from_slice(&p);
            any |= s;
        }
        Ok(any)
    }

    /// Batch inverse: `pressures` (4n) → `tau` (3n). Errors on non-finite pressures. No
    /// allocation.
    pub fn torques_into(&self, pressures: &[f64], tau: &mut [f64]) -> Result<()> {
        let n = pressures.len() / 4;
        check_len("pressures", pressures.len(), 4 * n)?;
        check_len("tau", tau.len(), 3 * n)?;
        check_finite("pressures", pressures)?;
        for i in 0..n {
            let p = [
                pressures[4 * i],
                pressures[4 * i + 1],
                pressures[4 * i + 2],
                pressures[4 * i + 3],
            ];
            tau[3 * i..3 * i + 3].copy_from_slice(&self.torque(p));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::runner;
    use proptest::prelude::*;

    fn paper() -> Actuation {
        Actuation::from_config(&ActuationConfig::default()).unwrap()
    }

    /// Torques from well inside to far outside the reachable range, plus hostile magnitudes.
    fn torque() -> impl Strategy<Value = [f64; 3]> {
        let m = paper().max_torques();
        let comp = |lim: f64| {
            prop_oneof![
                4 => -1.5 * lim..1.5 * lim,
                1 => -1e6 * lim..1e6 * lim,
                1 => prop_oneof![Just(0.0), Just(1e308), Just(-1e308), Just(f64::MAX), Just(f64::MIN)],
            ]
        };
        (comp(m[0]), comp(m[1]), (-0.5 * m[2])..(1.5 * m[2])).prop_map(|(a, b, c)| [a, b, c])
    }

    #[test]
    fn paper_values() {
        let a = paper();
        assert_eq!(a.lever_arms(), (0.025, 0.025));
        // 2 · 5e-3 m² · 0.025 m · 2.5e5 Pa = 62.5 N·m.
        let m = a.max_torques();
        assert!(
            (m[0] - 62.5).abs() < 1e-9 && (m[1] - 62.5).abs() < 1e-9,
            "{m:?}"
        );
        let (p, sat) = a.pressures([10.0, 0.0, 0.0]);
        assert!(!sat);
        // p_y = 10 / (2 · 5e-3 · 0.025) = 40 kPa on p1, p3.
        for (got, want) in p.iter().zip([4e4, 0.0, 4e4, 0.0]) {
            assert!((got - want).abs() < 1e-9, "{p:?}");
        }
        let (p, _) = a.pressures([0.0, -10.0, 0.0]);
        for (got, want) in p.iter().zip([0.0, 0.0, 4e4, 4e4]) {
            assert!((got - want).abs() < 1e-9, "{p:?}");
        }
    }

    /// A physical change `d` of the segment's forces, applied through eq. (7)'s components by
    /// [`Actuation::add_physical`], changes the chambers' physical wrench (the forces `p_k s` at
    /// the centroids) by `d` (exactly in the moments; in the axial force up to the rounding off
    /// within [`COUPLING_ROUNDING_PA`] of zero); [`Actuation::physical_rate`] is its derivative.
    #[test]
    fn physical_changes_move_the_chamber_wrench_by_themselves() {
        let a = paper();
        let inside = (
            prop_oneof![-4.0e4..-2.0e4f64, 2.0e4..4.0e4f64],
            prop_oneof![-4.0e4..-2.0e4f64, 2.0e4..4.0e4f64],
            2.0e4..6.0e4f64,
            prop::array::uniform3(-1.0..1.0f64),
        );
        runner(2000, 23)
            .run(&inside, |(py, px, pz, d)| {
                let tau = a.torque_from_components([py, px, pz]);
                // Small enough to keep the signs of p_y and p_x (|Δp| ≤ 400 Pa).
                let d = [d[0] * 0.01, d[1] * 0.01, d[2] * 2.0];
                let (before, s0) = a.pressures(tau);
                let (after, s1) = a.pressures(a.add_physical(tau, d));
                prop_assert!(!s0 && !s1);
                let (w0, w1) = (a.chamber_wrench(before), a.chamber_wrench(after));
                // The rounding off near zero leaves out ≤ ε²/(2 p²) of a bend's axial share
                // (0.5 % at 20 kPa).
                let share = 2.0 * a.area() * (d[0].abs() / (2.0 * a.area() * a.ly))
                    + 2.0 * a.area() * (d[1].abs() / (2.0 * a.area() * a.lx));
                for k in 0..3 {
                    let tol = if k == 2 { 1e-9 + 0.01 * share } else { 1e-9 };
                    prop_assert!(
                        (w1[k] - w0[k] - d[k]).abs() < tol,
                        "{k}: {w0:?} {w1:?} {d:?}"
                    );
                }
                // The rate is the change to first order (the change is ≤ 1 % of ε).
                let exact = a.add_physical(tau, d);
                let rate = a.physical_rate(tau, d);
                for k in 0..3 {
                    prop_assert!((exact[k] - tau[k] - rate[k]).abs() < 1e-4 * (1.0 + share));
                }
                Ok(())
            })
            .unwrap();
    }

    #[test]
    fn signs_follow_the_layout() {
        // p1, p3 (−x side) inflated lengthen the −x side: τ_y > 0 (bends toward +x).
        let a = paper();
        let t = a.torque([1e5, 0.0, 1e5, 0.0]);
        assert!(t[0] > 0.0 && t[1].abs() < 1e-9);
        let t = a.torque([1e5, 1e5, 0.0, 0.0]);
        assert!(t[1] > 0.0 && t[0].abs() < 1e-9);
    }

    #[test]
    fn round_trip_inside_limits() {
        let a = paper();
        for tau in [[10.0, -20.0, 300.0], [-5.0, 7.0, 0.0], [20.0, 20.0, 300.0]] {
            let (p, sat) = a.pressures(tau);
            assert!(!sat, "{tau:?} → {p:?}");
            let back = a.torque(p);
            for k in 0..3 {
                assert!(
                    (back[k] - tau[k]).abs() < 1e-9 * (1.0 + tau[k].abs()),
                    "{tau:?}"
                );
            }
        }
    }

    #[test]
    fn inverse_is_exact_on_the_constraint_plane() {
        let mut r = runner(2000, 7);
        r.run(
            &(-3e5..3e5f64, -3e5..3e5f64, -3e5..3e5f64),
            |(py, px, pz)| {
                let p = Actuation::chambers_from_components([py, px, pz]);
                let c = Actuation::components_from_chambers(p);
                prop_assert!((c[0] - py).abs() < 1e-9);
                prop_assert!((c[1] - px).abs() < 1e-9);
                prop_assert!((c[2] - pz).abs() < 1e-9);
                prop_assert!(Actuation::constraint_residual(p).abs() < 1e-9);
                Ok(())
            },
        )
        .unwrap();
    }

    #[test]
    fn properties_of_the_clamped_mapping() {
        let a = paper();
        let (lo, hi) = a.limits();
        let mut r = runner(20_000, 42);
        r.run(&torque(), |tau| {
            let (p, sat) = a.pressures(tau);
            for (k, v) in p.iter().enumerate() {
                prop_assert!(v.is_finite(), "p{} = {v} for {tau:?}", k + 1);
                prop_assert!(*v >= lo && *v <= hi, "p{} = {v} for {tau:?}", k + 1);
            }
            let res = Actuation::constraint_residual(p);
            prop_assert!(res.abs() <= 1e-9 * hi, "constraint {res} for {tau:?}");
            // The chamber moments reproduce eq. (7) for the realised components.
            let c = Actuation::components_from_chambers(p);
            let w = a.chamber_wrench(p);
            let t7 = a.torque_from_components(c);
            prop_assert!(
                (w[0] - t7[0]).abs() < 1e-9 * (1.0 + t7[0].abs()),
                "{w:?} {t7:?}"
            );
            prop_assert!(
                (w[1] - t7[1]).abs() < 1e-9 * (1.0 + t7[1].abs()),
                "{w:?} {t7:?}"
            );
            // The axial force of eq. (7) is the common mode; the physical one adds bending.
            let fz = a.area() * (4.0 * c[2] + 2.0 * c[0].abs() + 2.0 * c[1].abs());
            prop_assert!((w[2] - fz).abs() < 1e-9 * (1.0 + fz.abs()));
            // Bending direction is kept whenever the bend can be realised at all.
            let want = a.components_from_torque(tau);
            if want[0].is_finite()
                && want[1].is_finite()
                && want[0].abs() < 1e290
                && want[1].abs() < 1e290
            {
                let cross = c[0] * want[1] - c[1] * want[0];
                let scale = (c[0].abs() + c[1].abs()) * (want[0].abs() + want[1].abs());
                prop_assert!(
                    cross.abs() <= 1e-9 * scale + 1e-12,
                    "direction {c:?} {want:?}"
                );
            }
            if !sat {
                let back = a.torque(p);
                for k in 0..3 {
                    prop_assert!((back[k] - tau[k]).abs() < 1e-7 * (1.0 + tau[k].abs()));
                }
            }
            Ok(())
        })
        .unwrap();
    }

    #[test]
    fn moments_reproduce_eq7_for_unclamped_components() {
        let a = paper();
        let mut r = runner(5000, 3);
        r.run(
            &(-1e5..1e5f64, -1e5..1e5f64, 0.0..5e4f64),
            |(py, px, pz)| {
                let p = Actuation::chambers_from_components([py, px, pz]);
                let w = a.chamber_wrench(p);
                let t = a.torque_from_components([py, px, pz]);
                prop_assert!((w[0] - t[0]).abs() < 1e-9 && (w[1] - t[1]).abs() < 1e-9);
                Ok(())
            },
        )
        .unwrap();
    }

    #[test]
    fn nonzero_lower_limit_is_respected() {
        let a = Actuation::with_limits(&ActuationConfig::default(), -5e4, 2e5).unwrap();
        let (p, sat) = a.pressures([0.0, 0.0, -1e9]);
        assert!(sat);
        assert_eq!(p, [-5e4; 4]);
        let (p, sat) = a.pressures([1e9, -1e9, 1e9]);
        assert!(sat);
        assert!(p.iter().all(|v| (-5e4..=2e5).contains(v)), "{p:?}");
        assert!(Actuation::constraint_residual(p).abs() < 1e-6);
    }

    #[test]
    fn batch_rejects_non_finite() {
        let a = paper();
        let mut p = [0.0; 8];
        let e = a.pressures_into(&[0.0, 1.0, 2.0, f64::NAN, 0.0, 0.0], &mut p);
        assert!(matches!(e, Err(Error::NonFinite { .. })), "{e:?}");
        assert!(a.pressures_into(&[0.0; 6], &mut p[..7]).is_err());
        let mut tau = [0.0; 6];
        a.pressures_into(&[1.0, 2.0, 3.0, -4.0, 5.0, 600.0], &mut p)
            .unwrap();
        a.torques_into(&p, &mut tau).unwrap();
        assert!((tau[5] - 600.0).abs() < 1e-9);
    }

    #[test]
    fn bad_layout_is_rejected() {
        let c = ActuationConfig {
            chamber_centroids_m: Some([[0.02, 0.02], [-0.02, 0.02], [0.02, -0.02], [-0.02, -0.02]]),
            ..ActuationConfig::default()
        };
        assert!(Actuation::from_config(&c).is_err());
    }
}
