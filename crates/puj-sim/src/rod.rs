//! The immutable rod model: cross-section properties, segment lengths, chamber geometry and
//! simulator settings, built once from a [`Config`].
//!
//! Material assumptions (documented here once):
//! * linear elastic (Kirchhoff–Love/Timoshenko-type Cosserat rod), uniform section along the
//!   whole arm, the same material in every segment;
//! * shear modulus `G = E / (2(1 + ν))` unless `material.shear_modulus_pa` is given; shear
//!   stiffness `k·G·A` with `k = material.shear_coefficient` (default 5/6 square, 9/10 circle);
//! * torsion constant `J = 0.140577·w⁴` (Saint-Venant) for a square of side `w`, `π r⁴ / 2` for
//!   a circle; rotational inertia uses the polar second moment `I1 + I2`;
//! * dead loads: gravity acts on the reference (unstretched) mass per length `ρA`.
//!
//! Actuation assumptions: each chamber `j` of a segment pushes with the axial force
//! `F_j = p_j · s` (`s` = `actuation.chamber_area_m2`) at its centroid `(x_j, y_j)` in the
//! segment's cross-section frame. Summed, this is an internal body-frame preload
//! `F_act = Σ F_j` (axial) and `m_act = Σ (y_j F_j, −x_j F_j, 0)`, entering the constitutive law
//! as `m = K_bt u − m_act`, `n = K_se (v − e3) − F_act e3`. With no external load a segment is
//! then an exact arc of curvature `K_bt⁻¹ m_act` and stretch `1 + F_act / EA`.

use nalgebra::Vector3;

use puj_core::config::{Config, CrossSection, MaterialConfig};
use puj_core::error::{Error, Result};

/// Saint-Venant torsion coefficient of a square section: `J = β w⁴`.
const SQUARE_TORSION_BETA: f64 = 0.140_577;

/// `1.8751…`, the first root of `1 + cos β cosh β = 0` (clamped–free beam).
pub const CANTILEVER_BETA1: f64 = 1.875_104_068_711_961;

/// Cross-section and material of the rod (uniform along the arm).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Section {
    /// Area `A` (m²).
    pub area_m2: f64,
    /// Second moments `(I1, I2)` about the section's x and y axes (m⁴).
    pub second_moments_m4: [f64; 2],
    /// Torsion constant `J` (m⁴).
    pub torsion_constant_m4: f64,
    /// `(k·G·A, k·G·A, E·A)` (N): shear x, shear y, extension.
    pub shear_extension_stiffness_n: Vector3<f64>,
    /// `(E·I1, E·I2, G·J)` (N·m²): bending about x, about y, torsion.
    pub bending_torsion_stiffness_nm2: Vector3<f64>,
    /// Mass per unit reference length `ρA` (kg/m).
    pub linear_density_kg_m: f64,
    /// Rotational inertia per unit length `ρ(I1, I2, I1 + I2)` (kg·m).
    pub rotational_density_kg_m: Vector3<f64>,
}

impl Section {
    /// Section properties from `[material]` (validated by the config).
    pub fn from_material(m: &MaterialConfig) -> Result<Self> {
        let (area, i, j, k_default) = match m.cross_section {
            CrossSection::Square => {
                let w = m.width_m.ok_or_else(|| {
                    Error::Config("material.width_m is required for a square section".into())
                })?;
                let w4 = w.powi(4);
                (w * w, w4 / 12.0, SQUARE_TORSION_BETA * w4, 5.0 / 6.0)
            }
            CrossSection::Circle => {
                let r = m.radius_m.ok_or_else(|| {
                    Error::Config("material.radius_m is required for a circular section".into())
                })?;
                let r4 = r.powi(4);
                (
                    std::f64::consts::PI * r * r,
                    std::f64::consts::FRAC_PI_4 * r4,
                    std::f64::consts::FRAC_PI_2 * r4,
                    0.9,
                )
            }
        };
        let e = m.youngs_modulus_pa;
        let g = m
            .shear_modulus_pa
            .unwrap_or(e / (2.0 * (1.0 + m.poisson_ratio)));
        let k = m.shear_coefficient.unwrap_or(k_default);
        let rho = m.density_kg_m3;
        Ok(Self {
            area_m2: area,
            second_moments_m4: [i, i],
            torsion_constant_m4: j,
            shear_extension_stiffness_n: Vector3::new(k * g * area, k * g * area, e * area),
            bending_torsion_stiffness_nm2: Vector3::new(e * i, e * i, g * j),
            linear_density_kg_m: rho * area,
            rotational_density_kg_m: Vector3::new(rho * i, rho * i, 2.0 * rho * i),
        })
    }

    /// The smaller bending stiffness `min(EI1, EI2)` (N·m²).
    pub fn bending_stiffness_nm2(&self) -> f64 {
        self.bending_torsion_stiffness_nm2
            .x
            .min(self.bending_torsion_stiffness_nm2.y)
    }
}

/// The immutable simulator model of an arm (Pinocchio's `Model`): everything a solve or a time
/// step reads but never writes.
#[derive(Debug, Clone, PartialEq)]
pub struct RodModel {
    /// Cross-section and material.
    pub section: Section,
    /// Rest length of each segment (m), `n` entries.
    pub lengths: Vec<f64>,
    /// Chamber centroids `(x, y)` (m) in the segment cross-section frame, order p1..p4.
    pub centroids: [[f64; 2]; 4],
    /// Effective chamber area `s` (m²).
    pub chamber_area_m2: f64,
    /// Accepted gauge pressure range `[min, max]` (Pa).
    pub pressure_range_pa: [f64; 2],
    /// Rod elements per segment (dynamics).
    pub elements_per_segment: usize,
    /// RK4 steps per element (statics).
    pub static_steps_per_element: usize,
    /// Scaled residual tolerance of the static solve.
    pub static_tolerance: f64,
    /// Newton iteration cap of the static solve.
    pub static_max_iterations: usize,
    /// Fraction of critical damping of the first bending mode.
    pub damping_ratio: f64,
    /// Default gravity (m/s², base frame).
    pub gravity_m_s2: Vector3<f64>,
}

impl RodModel {
    /// Builds the model from a configuration (validated here).
    pub fn from_config(config: &Config) -> Result<Self> {
        config.validate()?;
        let a = &config.actuation;
        let s = &config.sim;
        Ok(Self {
            section: Section::from_material(&config.material)?,
            lengths: config.segment_lengths(),
            centroids: a.centroids(),
            chamber_area_m2: a.chamber_area_m2,
            pressure_range_pa: [a.min_pressure_pa, a.max_pressure_pa],
            elements_per_segment: s.elements_per_segment,
            static_steps_per_element: s.static_steps_per_element,
            static_tolerance: s.static_tolerance,
            static_max_iterations: s.static_max_iterations,
            damping_ratio: s.damping_ratio,
            gravity_m_s2: Vector3::from(s.gravity_m_s2),
        })
    }

    /// Number of segments `n`.
    pub fn n_segments(&self) -> usize {
        self.lengths.len()
    }

    /// Total rest length of the arm (m).
    pub fn total_length(&self) -> f64 {
        self.lengths.iter().sum()
    }

    /// Internal actuation of one segment from its chamber pressures `p` (Pa, order p1..p4):
    /// `(F_act (N), m_act (N·m, body frame))`, see the module docs.
    pub fn actuation(&self, p: &[f64; 4]) -> (f64, Vector3<f64>) {
        let mut f = 0.0;
        let mut m = Vector3::zeros();
        for (pj, [x, y]) in p.iter().zip(self.centroids.iter()) {
            let fj = pj * self.chamber_area_m2;
            f += fj;
            m.x += y * fj;
            m.y -= x * fj;
        }
        (f, m)
    }

    /// Checks a pressure array `(n, 4)` (Pa): finite and within the accepted range.
    pub fn check_pressures(&self, pressures: &[[f64; 4]]) -> Result<()> {
        let n = self.n_segments();
        if pressures.len() != n {
            return Err(Error::Shape {
                argument: "pressures",
                expected: format!("({n}, 4)"),
                got: format!("({}, 4)", pressures.len()),
            });
        }
        let [lo, hi] = self.pressure_range_pa;
        for (i, row) in pressures.iter().enumerate() {
            for (j, &v) in row.iter().enumerate() {
                if !v.is_finite() {
                    return Err(Error::NonFinite {
                        argument: "pressures",
                        index: format!("[{i}, {j}]"),
                        value: v,
                    });
                }
                if v < lo || v > hi {
                    return Err(Error::OutOfRange {
                        argument: "pressures",
                        index: format!("[{i}, {j}]"),
                        value: v,
                        min: lo,
                        max: hi,
                    });
                }
            }
        }
        Ok(())
    }

    /// First bending natural frequency (rad/s) of the arm as a uniform clamped–free
    /// Euler–Bernoulli beam, `β1² sqrt(EI / (ρ A L⁴))` (tip mass and actuation ignored). The
    /// damping ratio is defined relative to this frequency.
    pub fn first_bending_frequency_rad_s(&self) -> f64 {
        let l = self.total_length();
        CANTILEVER_BETA1
            * CANTILEVER_BETA1
            * (self.section.bending_stiffness_nm2()
                / (self.section.linear_density_kg_m * l.powi(4)))
            .sqrt()
    }
}
