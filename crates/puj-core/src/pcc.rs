//! Piecewise constant curvature (Webster & Jones 2010), the comparison model (`docs/math.md`, "PCC").
//!
//! A segment is `(φ, ψ, l)`: bending-plane angle φ (rad), bend angle ψ ≥ 0 (rad) and arc length
//! `l` (m). `R = Rz(φ)·Ry(ψ)·Rz(−φ)` and `p = (l/ψ)·((1−cos ψ)cos φ, (1−cos ψ)sin φ, sin ψ)`.

use nalgebra::{Matrix6xX, Vector3};

use crate::config::{Config, Parametrization};
use crate::error::{Result, check_finite, check_len};
use crate::kinematics::set_column;
use crate::so3::{self, Pose};

/// Below this bend angle (rad) the closed forms switch to Taylor series.
const SMALL_BEND: f64 = 1e-2;

/// `f(ψ) = (1 − cos ψ)/ψ`, `g(ψ) = sin ψ / ψ` and their derivatives, with series near zero.
#[inline]
fn arc_functions(psi: f64) -> (f64, f64, f64, f64) {
    if psi.abs() < SMALL_BEND {
        let p2 = psi * psi;
        let f = psi * (0.5 - p2 / 24.0 + p2 * p2 / 720.0 - p2 * p2 * p2 / 40320.0);
        let g = 1.0 - p2 / 6.0 + p2 * p2 / 120.0 - p2 * p2 * p2 / 5040.0;
        let df = 0.5 - p2 / 8.0 + p2 * p2 / 144.0 - p2 * p2 * p2 / 5760.0;
        let dg = psi * (-1.0 / 3.0 + p2 / 30.0 - p2 * p2 / 840.0);
        (f, g, df, dg)
    } else {
        let (s, c) = psi.sin_cos();
        let p2 = psi * psi;
        // 1 − cos ψ = 2 sin²(ψ/2) keeps full precision for small ψ.
        let one_minus_c = 2.0 * (psi / 2.0).sin().powi(2);
        let f = one_minus_c / psi;
        let g = s / psi;
        (f, g, (psi * s - one_minus_c) / p2, (psi * c - s) / p2)
    }
}

/// The rotation vector of the PCC rotation: `ψ·(−sin φ, cos φ, 0)`.
#[inline]
fn rotation_vector(phi: f64, psi: f64) -> Vector3<f64> {
    let (s, c) = phi.sin_cos();
    Vector3::new(-psi * s, psi * c, 0.0)
}

/// Segment transform of a PCC arc.
#[inline]
pub fn transform(phi: f64, psi: f64, length: f64) -> Pose {
    let (f, g, _, _) = arc_functions(psi);
    let (s, c) = phi.sin_cos();
    let p = Vector3::new(f * c, f * s, g) * length;
    so3::pose(so3::exp(&rotation_vector(phi, psi)), p)
}

/// Fits `(φ, ψ, l)` to a segment transform: φ and ψ from the tip z axis, `l` by least squares
/// on the tip position. ψ ∈ [0, π], φ ∈ (−π, π] (0 when straight).
pub fn from_transform(t: &Pose) -> (f64, f64, f64) {
    let z = t.rotation.matrix().column(2);
    let s = z.x.hypot(z.y);
    let psi = s.atan2(z.z);
    let phi = if s < 1e-15 { 0.0 } else { z.y.atan2(z.x) };
    let (f, g, _, _) = arc_functions(psi);
    let (sp, cp) = phi.sin_cos();
    let u = Vector3::new(f * cp, f * sp, g);
    let l = u.dot(&t.translation.vector) / u.norm_squared();
    (phi, psi, l)
}

/// `(l/ψ)·tan(ψ/2)`, the PUJ prismatic length that reproduces the arc (Lemma 2.1).
#[inline]
fn half_length(psi: f64, length: f64) -> f64 {
    if psi.abs() < SMALL_BEND {
        let p2 = psi * psi;
        length * (0.5 + p2 / 24.0 + p2 * p2 / 240.0 + 17.0 * p2 * p2 * p2 / 40320.0)
    } else {
        length * (psi / 2.0).tan() / psi
    }
}

/// The PUJ configuration `(d1, θ1, θ2, d2)` of a PCC arc. For `"torsion_free"` the whole frame is
/// reproduced; for `"paper"` (Lemma 2.1) the tip position and tip axis are, but not the twist
/// about the tip axis.
pub fn to_puj(phi: f64, psi: f64, length: f64, parametrization: Parametrization) -> [f64; 4] {
    let d = half_length(psi, length);
    let (sf, cf) = phi.sin_cos();
    let (sp, cp) = psi.sin_cos();
    match parametrization {
        Parametrization::Paper => [
            d,
            (cf * sp).atan2(cp),
            -(sf * sp).clamp(-1.0, 1.0).asin(),
            d,
        ],
        Parametrization::TorsionFree => [d, psi * cf, -psi * sf, d],
    }
}

/// An immutable PCC arm; its configuration is `c = [φ¹, ψ¹, l¹, …]`, length `3n`.
#[derive(Debug, Clone, PartialEq)]
pub struct PccArm {
    lengths: Vec<f64>,
    /// The PUJ joint angles the arm's bends are expressed in ([`PccArm::puj_bend_jacobian`]).
    parametrization: Parametrization,
}

impl PccArm {
    /// A PCC arm with the segment count (and rest lengths) of `config`.
    pub fn from_config(config: &Config) -> Result<Self> {
        config.validate()?;
        Ok(Self {
            lengths: config.segment_lengths(),
            parametrization: config.arm.parametrization,
        })
    }

    /// An arm of `segments` segments of 0.15 m rest length.
    pub fn new(segments: usize) -> Result<Self> {
        Self::from_config(&Config::with_segments(segments, Parametrization::Paper)?)
    }

    pub fn n_segments(&self) -> usize {
        self.lengths.len()
    }

    /// Degrees of freedom, `3n`.
    pub fn dof(&self) -> usize {
        3 * self.lengths.len()
    }

    /// The PUJ joint angles the arm's bends are expressed in.
    pub fn parametrization(&self) -> Parametrization {
        self.parametrization
    }

    /// Rest lengths (m).
    pub fn segment_lengths(&self) -> &[f64] {
        &self.lengths
    }

    /// `∂(θ1, θ2)/∂(φ, ψ)` of the PUJ joints of an arc ([`to_puj`] in the arm's
    /// parametrization) at `(φ, ψ)`: the columns `[∂/∂φ, ∂/∂ψ]`.
    #[inline]
    pub fn puj_bend_jacobian(&self, phi: f64, psi: f64) -> [[f64; 2]; 2] {
        let (sf, cf) = phi.sin_cos();
        let (sp, cp) = psi.sin_cos();
        match self.parametrization {
            // θ1 = atan2(cos φ sin ψ, cos ψ), θ2 = −asin(sin φ sin ψ).
            Parametrization::Paper => {
                let (a, b) = (cf * sp, cp);
                let norm = a * a + b * b;
                let root = (1.0 - sf * sf * sp * sp).max(f64::MIN_POSITIVE).sqrt();
                // ∂a/∂φ = −sf sp, ∂a/∂ψ = cf cp, ∂b/∂φ = 0, ∂b/∂ψ = −sp.
                [
                    [b * (-sf * sp) / norm, -(cf * sp) / root],
                    [(b * cf * cp + a * sp) / norm, -(sf * cp) / root],
                ]
            }
            // (θ1, θ2) = ψ (cos φ, −sin φ).
            Parametrization::TorsionFree => [[-psi * sf, -psi * cf], [cf, -sf]],
        }
    }

    fn check_c(&self, c: &[f64]) -> Result<()> {
        check_len("c", c.len(), self.dof())?;
        check_finite("c", c)
    }

    /// Fills `frames[0..=n]` with `T_0^i`. No allocation.
    pub fn forward_into(&self, c: &[f64], frames: &mut [Pose]) -> Result<()> {
        self.check_c(c)?;
        check_len("frames", frames.len(), self.n_segments() + 1)?;
        frames[0] = Pose::identity();
        for i in 0..self.n_segments() {
            frames[i + 1] = frames[i] * transform(c[3 * i], c[3 * i + 1], c[3 * i + 2]);
        }
        Ok(())
    }

    /// Fits every segment of measured frames `{S0..Sn}` (any world frame). No allocation.
    pub fn estimate_into(&self, frames: &[Pose], tolerance: f64, c: &mut [f64]) -> Result<()> {
        check_len("frames", frames.len(), self.n_segments() + 1)?;
        check_len("c", c.len(), self.dof())?;
        for (i, f) in frames.iter().enumerate() {
            so3::check_rotation(f, tolerance, "frames", i)?;
        }
        for i in 0..self.n_segments() {
            let (phi, psi, l) = from_transform(&(frames[i].inverse() * frames[i + 1]));
            c[3 * i..3 * i + 3].copy_from_slice(&[phi, psi, l]);
        }
        Ok(())
    }

    /// The 6×3n tip Jacobian (rows `[v; ω]` in the base frame) into `jacobian`, using `frames`
    /// (n + 1 poses) as scratch. No allocation.
    pub fn jacobian_into(
        &self,
        c: &[f64],
        frames: &mut [Pose],
        jacobian: &mut Matrix6xX<f64>,
    ) -> Result<()> {
        self.forward_into(c, frames)?;
        check_len("jacobian columns", jacobian.ncols(), self.dof())?;
        let tip = frames[self.n_segments()].translation.vector;
        for i in 0..self.n_segments() {
            let (phi, psi, l) = (c[3 * i], c[3 * i + 1], c[3 * i + 2]);
            let ra = *frames[i].rotation.matrix();
            let pa = frames[i].translation.vector;
            let (f, g, df, dg) = arc_functions(psi);
            let (s, co) = phi.sin_cos();
            let jl = so3::left_jacobian(&rotation_vector(phi, psi));
            // Spatial angular velocities (segment base frame) per unit rate of φ, ψ.
            let w_phi = jl * Vector3::new(-psi * co, -psi * s, 0.0);
            let w_psi = Vector3::new(-s, co, 0.0);
            // Segment tip velocity (segment base frame).
            let p_phi = Vector3::new(-f * s, f * co, 0.0) * l;
            let p_psi = Vector3::new(df * co, df * s, dg) * l;
            let p_l = Vector3::new(f * co, f * s, g);
            // The downstream tip moves with the segment tip plus the segment's rotation about it.
            let seg_tip = pa + ra * (Vector3::new(f * co, f * s, g) * l);
            let lever = tip - seg_tip;
            let (wp, wq) = (ra * w_phi, ra * w_psi);
            set_column(jacobian, 3 * i, ra * p_phi + wp.cross(&lever), wp);
            set_column(jacobian, 3 * i + 1, ra * p_psi + wq.cross(&lever), wq);
            set_column(jacobian, 3 * i + 2, ra * p_l, Vector3::zeros());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::segment_transform;

    #[test]
    fn closed_form_matches_rotations() {
        let (phi, psi, l) = (0.7, 1.2, 0.15);
        let t = transform(phi, psi, l);
        let r = so3::rot_z(phi) * so3::rot_y(psi) * so3::rot_z(-phi);
        assert!((t.rotation.matrix() - r).amax() < 1e-14);
        let rho = l / psi;
        let p = Vector3::new(
            rho * (1.0 - psi.cos()) * phi.cos(),
            rho * (1.0 - psi.cos()) * phi.sin(),
            rho * psi.sin(),
        );
        assert!((t.translation.vector - p).amax() < 1e-15);
    }

    #[test]
    fn series_is_continuous_at_switch() {
        for psi in [SMALL_BEND * (1.0 - 1e-9), SMALL_BEND * (1.0 + 1e-9)] {
            let a = arc_functions(psi);
            let (s, c) = psi.sin_cos();
            // Closed forms via half-angle identities, accurate at small ψ.
            let f = 2.0 * (psi / 2.0).sin().powi(2) / psi;
            assert!((a.0 - f).abs() < 1e-15 * f, "{} {f}", a.0);
            assert!((a.1 - s / psi).abs() < 1e-15);
            let _ = c;
        }
        let t = transform(0.3, 0.0, 0.2);
        assert!((t.translation.vector - Vector3::new(0.0, 0.0, 0.2)).norm() < 1e-16);
    }

    /// `puj_bend_jacobian` is the derivative of `to_puj`'s angles (central differences), in
    /// both parametrizations, bent and nearly straight.
    #[test]
    fn puj_bend_jacobian_is_the_derivative_of_to_puj() {
        for p in [Parametrization::Paper, Parametrization::TorsionFree] {
            let arm = PccArm::from_config(&Config::with_segments(4, p).unwrap()).unwrap();
            for (phi, psi) in [(0.3, 0.8), (-2.5, 0.4), (1.9, 1e-3), (0.0, 1.1)] {
                let j = arm.puj_bend_jacobian(phi, psi);
                let h = 1e-6;
                for (k, (dphi, dpsi)) in [(h, 0.0), (0.0, h)].into_iter().enumerate() {
                    let plus = to_puj(phi + dphi, psi + dpsi, 0.15, p);
                    let minus = to_puj(phi - dphi, psi - dpsi, 0.15, p);
                    for a in 0..2 {
                        let fd = (plus[1 + a] - minus[1 + a]) / (2.0 * h);
                        assert!(
                            (j[k][a] - fd).abs() < 1e-8,
                            "{p:?} ({phi}, {psi}) col {k}: {j:?} vs {fd}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn to_puj_torsion_free_is_the_whole_frame() {
        for &(phi, psi, l) in &[(0.4, 0.9, 0.15), (-1.3, 0.7, 0.14), (2.2, 1.1, 0.16)] {
            let q = to_puj(phi, psi, l, Parametrization::TorsionFree);
            let a = segment_transform(q, Parametrization::TorsionFree).to_homogeneous();
            let b = transform(phi, psi, l).to_homogeneous();
            assert!((a - b).amax() < 1e-14);
        }
    }
}
