//! Frame → configuration (`docs/math.md`, "Frames to q"): the gate-free regularized default,
//! the gated "robust" estimator and the paper's eq. (3), with per-segment diagnostics of how far
//! a measurement is from the model's assumptions.

use nalgebra::{Matrix3, Vector3};

use crate::config::{EstimationConfig, EstimationMethod, Parametrization};
use crate::error::{Error, Result, check_len};
use crate::kinematics::{Arm, CachedTrig, SegmentTrig, paper_trig, segment_rotation};
use crate::so3::{self, Pose};

/// How well one segment's measured transform fits the model.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SegmentDiagnostics {
    /// Rotation about the tip axis left between measured and modelled frame (rad, signed).
    pub twist_rad: f64,
    /// Distance between measured and modelled segment tip (m).
    pub position_residual_m: f64,
    /// Angle between measured and modelled tip axes (rad); zero for the robust estimator.
    pub axis_error_rad: f64,
}

/// Angles `(θ1, θ2)` whose rotation maps `e_z` exactly onto the measured tip axis `z`.
#[inline]
pub fn tip_axis_angles(z: &Vector3<f64>, parametrization: Parametrization) -> (f64, f64) {
    match parametrization {
        // z = (s1 c2, −s2, c1 c2): θ2 = −asin(z_y), θ1 = atan2(z_x, z_z).
        Parametrization::Paper => (z.x.atan2(z.z), 0.0 - z.y.clamp(-1.0, 1.0).asin()),
        // The swing rotation: axis e_z × z = (−z_y, z_x, 0), angle ∠(e_z, z).
        Parametrization::TorsionFree => {
            let s = z.x.hypot(z.y);
            let angle = s.atan2(z.z);
            let k = if s < 1e-12 { 1.0 } else { angle / s };
            (k * z.x, -k * z.y)
        }
    }
}

/// The [`SegmentTrig`] of the paper angles [`tip_axis_angles`] gives for the tip axis `z`,
/// from `z` itself: `θ1 = atan2(z_x, z_z)` has `(sin, cos) = (z_x, z_z)/√(z_x² + z_z²)` and
/// `θ2 = −asin(z_y)` has `(−z_y, √((1 − z_y)(1 + z_y)))` (`z_y` clamped to [−1, 1]), whatever
/// `|z|`. Exact up to rounding (a few ulps; libm's `sin_cos` of the rounded angles differs from
/// these by as much), and four square roots and two divisions instead of two `sin_cos`.
/// `z_x = z_z = 0` (an undefined θ1) falls back to `sin_cos` of the angle.
#[inline]
pub(crate) fn tip_axis_trig(z: &Vector3<f64>, theta1: f64) -> SegmentTrig {
    let y = z.y.clamp(-1.0, 1.0);
    let h = (z.x * z.x + z.z * z.z).sqrt();
    let (s1, c1) = if h > 0.0 && h.is_finite() {
        (z.x / h, z.z / h)
    } else {
        theta1.sin_cos()
    };
    [s1, c1, 0.0 - y, ((1.0 - y) * (1.0 + y)).sqrt()]
}

/// `(d1, d2)` from the segment translation `l` and modelled tip axis `z`. Least squares on
/// `l = d1·e_z + d2·z`; when the bend `∠(e_z, z)` is at most ε (`cos_epsilon = cos ε`) the two prismatic joints
/// coincide and the split `d1 = d2` is imposed (least squares again).
#[inline]
fn lengths_least_squares(l: &Vector3<f64>, z: &Vector3<f64>, cos_epsilon: f64) -> (f64, f64) {
    let c = z.z;
    // The bend ∠(e_z, z) is at most ε exactly when cos ∠ = z_z ≥ cos ε (|z| = 1).
    if c >= cos_epsilon {
        let d = (l.z + z.dot(l)) / (2.0 + 2.0 * c);
        return (d, d);
    }
    // Normal equations [[1, c], [c, 1]] [d1, d2] = [l_z, z·l].
    let (b1, b2) = (l.z, z.dot(l));
    let det = 1.0 - c * c;
    ((b1 - c * b2) / det, (b2 - c * b1) / det)
}

/// `(d1, d2)` without a gate: the maximum a-posteriori split of `l = d1·e_z + d2·z + n` with
/// position noise `n ~ N(0, σ²I)` and the prior `(d1 − d2)/2 ~ N(0, (|l|/2)²)`.
///
/// In `u = (d1 + d2)/2`, `v = (d1 − d2)/2` the model is `l = u·(e_z + z) + v·(e_z − z)`, two
/// orthogonal directions, so `u = (e_z + z)·l / |e_z + z|²` (the gate's equal split) and
/// `v = (e_z − z)·l / (|e_z − z|² + (2σ/|l|)²)`: the least-squares `v` shrunk by
/// `ψ²/(ψ² + (2σ/|l|)²)` (`|e_z − z| ≈ ψ`, the bend). With `σ = 0` this is exact least squares
/// for every bend (and `v = 0` on an exactly straight segment); with `σ > 0` it is smooth in the
/// frames, and the position it gives up is at most `|v|·σ/|l| ≤ σ/2`.
#[inline]
fn lengths_regularized(l: &Vector3<f64>, z: &Vector3<f64>, noise: f64) -> (f64, f64) {
    let c = z.z;
    let u = (l.z + z.dot(l)) / (2.0 + 2.0 * c);
    // |e_z − z|² written so that small bends keep their digits.
    let (ex, ey, ez) = (z.x, z.y, 1.0 - c);
    let dd = ex * ex + ey * ey + ez * ez;
    let num = ez * l.z - ex * l.x - ey * l.y;
    let prior = if noise > 0.0 {
        let r = 2.0 * noise / l.norm();
        r * r
    } else {
        0.0
    };
    let den = dd + prior;
    let v = if den > 0.0 && den.is_finite() {
        num / den
    } else {
        0.0
    };
    (u + v, u - v)
}

/// The paper's eq. (3) for one segment, gates on angle magnitudes (`|θ| > ε`).
fn paper_eq3(r: &Matrix3<f64>, l: &Vector3<f64>, epsilon: f64) -> [f64; 4] {
    // ZYX Euler angles (α, β, γ) of R = Rz(α)Ry(β)Rx(γ); α is dropped.
    let beta = -(r[(2, 0)].clamp(-1.0, 1.0)).asin();
    let gamma = r[(2, 1)].atan2(r[(2, 2)]);
    let (t1, t2) = (beta, gamma);
    let (s1, c1) = t1.sin_cos();
    let (s2, c2) = t2.sin_cos();
    let (a1, a2) = (t1.abs(), t2.abs());
    let d2;
    if a2 > epsilon && a2 > a1 {
        d2 = -l.y / s2;
    } else if a1 > epsilon && a1 >= a2 {
        d2 = l.x / (s1 * c2);
    } else {
        let d = l.z / (1.0 + c1 * c2);
        return [d, t1, t2, d];
    }
    [l.z - d2 * c1 * c2, t1, t2, d2]
}

/// Estimates one segment's `(d1, θ1, θ2, d2)` from its relative transform `T_{i−1}^i`, with
/// the per-segment diagnostics ("regularized" with exact-frame settings, `σ = 0`).
pub fn estimate_segment(
    t: &Pose,
    parametrization: Parametrization,
    method: EstimationMethod,
    epsilon: f64,
) -> Result<([f64; 4], SegmentDiagnostics)> {
    let q = segment_configuration(t, parametrization, method, epsilon, epsilon.cos(), 0.0)?;
    let d = diagnose(
        t.rotation.matrix(),
        &t.translation.vector,
        q,
        parametrization,
    );
    Ok((q, d))
}

/// One segment's `(d1, θ1, θ2, d2)`.
#[inline]
fn segment_configuration(
    t: &Pose,
    parametrization: Parametrization,
    method: EstimationMethod,
    epsilon: f64,
    cos_epsilon: f64,
    position_noise_m: f64,
) -> Result<[f64; 4]> {
    segment_configuration_trig(
        t,
        parametrization,
        method,
        epsilon,
        cos_epsilon,
        position_noise_m,
        None,
        None,
    )
}

/// [`tip_axis_angles`], with the paper's `θ1 = atan2(z_x, z_z)` given when `theta1` is.
#[inline(always)]
fn axis_angles(z: &Vector3<f64>, p: Parametrization, theta1: Option<f64>) -> (f64, f64) {
    match (p, theta1) {
        (Parametrization::Paper, Some(t1)) => (t1, 0.0 - z.y.clamp(-1.0, 1.0).asin()),
        _ => tip_axis_angles(z, p),
    }
}

/// [`segment_configuration`]; with `trig`, also the sines and cosines of its paper angles
/// (`parametrization` paper only); `theta1`, the paper's θ1 of the tip axis when already
/// computed (by `estimate_impl`, four segments at a time).
#[inline]
#[allow(clippy::too_many_arguments)]
fn segment_configuration_trig(
    t: &Pose,
    parametrization: Parametrization,
    method: EstimationMethod,
    epsilon: f64,
    cos_epsilon: f64,
    position_noise_m: f64,
    theta1: Option<f64>,
    trig: Option<&mut SegmentTrig>,
) -> Result<[f64; 4]> {
    let r = t.rotation.matrix();
    let l = &t.translation.vector;
    match (method, parametrization) {
        (EstimationMethod::Paper, Parametrization::Paper) => {
            let q = paper_eq3(r, l, epsilon);
            if let Some(t) = trig {
                *t = paper_trig(q[1], q[2]);
            }
            Ok(q)
        }
        (EstimationMethod::Paper, Parametrization::TorsionFree) => Err(Error::Incompatible(
            "method \"paper\" (the paper's eq. 3) is defined for parametrization \"paper\"; \
             use method \"regularized\" or \"robust\" for \"torsion_free\""
                .into(),
        )),
        (EstimationMethod::Regularized, p) => {
            let z = r.column(2).into_owned();
            let (t1, t2) = axis_angles(&z, p, theta1);
            if let Some(t) = trig {
                *t = tip_axis_trig(&z, t1);
            }
            let (d1, d2) = lengths_regularized(l, &z, position_noise_m);
            Ok([d1, t1, t2, d2])
        }
        (EstimationMethod::Robust, p) => {
            let z = r.column(2).into_owned();
            let (t1, t2) = axis_angles(&z, p, theta1);
            if let Some(t) = trig {
                *t = tip_axis_trig(&z, t1);
            }
            let (d1, d2) = lengths_least_squares(l, &z, cos_epsilon);
            Ok([d1, t1, t2, d2])
        }
    }
}

/// Rotation about the modelled tip axis from the modelled to the measured frame (rad).
#[inline]
fn twist_about_tip(r_model: &Matrix3<f64>, r_meas: &Matrix3<f64>) -> f64 {
    let m = r_model.transpose() * r_meas;
    (m[(1, 0)] - m[(0, 1)]).atan2(m[(0, 0)] + m[(1, 1)])
}

fn diagnose(
    r_meas: &Matrix3<f64>,
    l_meas: &Vector3<f64>,
    q: [f64; 4],
    parametrization: Parametrization,
) -> SegmentDiagnostics {
    let r_model = segment_rotation(q[1], q[2], parametrization);
    let zm = r_model.column(2).into_owned();
    let p_model = Vector3::new(0.0, 0.0, q[0]) + zm * q[3];
    let z_meas = r_meas.column(2).into_owned();
    // Relative rotation in the modelled tip frame; its z-rotation part is the twist.
    SegmentDiagnostics {
        twist_rad: twist_about_tip(&r_model, r_meas),
        position_residual_m: (l_meas - p_model).norm(),
        axis_error_rad: zm.cross(&z_meas).norm().atan2(zm.dot(&z_meas)),
    }
}

/// Estimation settings in effect for one call.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimator {
    pub method: EstimationMethod,
    /// Straight-segment gate of "robust" and "paper" (rad).
    pub epsilon_rad: f64,
    /// Expected position noise of a measured frame (m) for "regularized"; 0 for exact frames.
    pub position_noise_m: f64,
    pub orthonormality_tolerance: f64,
}

impl From<&EstimationConfig> for Estimator {
    fn from(c: &EstimationConfig) -> Self {
        Self {
            method: c.method,
            epsilon_rad: c.epsilon_rad,
            position_noise_m: c.position_noise_m,
            orthonormality_tolerance: c.orthonormality_tolerance,
        }
    }
}

impl Arm {
    /// Estimates `q` (length 4n, or 5n with the twist) from measured frames `{S0..Sn}` given in any common world frame,
    /// with the arm's default settings. No allocation.
    pub fn estimate_into(&self, frames: &[Pose], q: &mut [f64]) -> Result<()> {
        self.estimate_with(frames, &Estimator::from(self.estimation()), q, None)
    }

    /// Batch estimation: `frames` holds B·(n + 1) poses, `q` receives B·dof values and
    /// `diagnostics`, if given, B·n entries. Errors name the batch item.
    pub fn estimate_batch(
        &self,
        frames: &[Pose],
        estimator: &Estimator,
        q: &mut [f64],
        mut diagnostics: Option<&mut [SegmentDiagnostics]>,
    ) -> Result<()> {
        let (n, dof) = (self.n_segments(), self.dof());
        let b = crate::kinematics::batch_len("frames", frames.len(), n + 1)?;
        check_len("q", q.len(), b * dof)?;
        if let Some(d) = diagnostics.as_deref() {
            check_len("diagnostics", d.len(), b * n)?;
        }
        for k in 0..b {
            let d = diagnostics
                .as_deref_mut()
                .map(|d| &mut d[k * n..(k + 1) * n]);
            self.estimate_with(
                &frames[k * (n + 1)..(k + 1) * (n + 1)],
                estimator,
                &mut q[k * dof..(k + 1) * dof],
                d,
            )
            .map_err(|e| e.in_batch(k))?;
        }
        Ok(())
    }

    /// Like [`Arm::estimate_into`] with explicit settings and optional per-segment diagnostics
    /// (`diagnostics` must then hold `n` entries). Frames are checked for orthonormality.
    ///
    /// With the twist ([`Arm::with_twist`]) each segment's `γ` is the rotation about the
    /// modelled tip axis that the four-variable fit leaves; its `twist_rad` diagnostic (what
    /// is left after `γ`) is then zero.
    pub fn estimate_with(
        &self,
        frames: &[Pose],
        estimator: &Estimator,
        q: &mut [f64],
        diagnostics: Option<&mut [SegmentDiagnostics]>,
    ) -> Result<()> {
        self.estimate_impl(frames, estimator, q, diagnostics, None)
    }

    /// [`Arm::estimate_with`] without diagnostics that also writes each segment's estimated
    /// paper angles with their sines and cosines into `trig` (n entries), which FK and the
    /// Jacobian at the same angles reuse (the fused tick, [`Arm::jacobian_with_trig`]). The
    /// paper parametrization without the twist only ([`Arm::takes_trig`]). No allocation.
    pub(crate) fn estimate_with_trig(
        &self,
        frames: &[Pose],
        estimator: &Estimator,
        q: &mut [f64],
        trig: &mut [CachedTrig],
    ) -> Result<()> {
        debug_assert!(self.takes_trig());
        check_len("trig", trig.len(), self.n_segments())?;
        self.estimate_impl(frames, estimator, q, None, Some(trig))
    }

    #[inline]
    fn estimate_impl(
        &self,
        frames: &[Pose],
        estimator: &Estimator,
        q: &mut [f64],
        mut diagnostics: Option<&mut [SegmentDiagnostics]>,
        mut trig: Option<&mut [CachedTrig]>,
    ) -> Result<()> {
        let n = self.n_segments();
        check_len("frames", frames.len(), n + 1)?;
        check_len("q", q.len(), self.dof())?;
        if let Some(d) = diagnostics.as_deref() {
            check_len("diagnostics", d.len(), n)?;
        }
        for (i, f) in frames.iter().enumerate() {
            so3::check_rotation(f, estimator.orthonormality_tolerance, "frames", i)?;
        }
        // Only the gated estimator reads cos ε (a libm call per tick otherwise).
        let cos_epsilon = match estimator.method {
            EstimationMethod::Robust => estimator.epsilon_rad.cos(),
            _ => f64::NAN,
        };
        // The paper's θ1 = atan2(z_x, z_z) of the tip axes by one vector `atan2` per four
        // segments (within 2 ulps of libm's, test `vector_atan2_is_libm_to_2_ulps`).
        let vector_theta1 = self.parametrization() == Parametrization::Paper
            && estimator.method != EstimationMethod::Paper;
        for first in (0..n).step_by(4) {
            let m = (n - first).min(4);
            let rels: [Pose; 4] = std::array::from_fn(|k| match k < m {
                true => frames[first + k].inverse() * frames[first + k + 1],
                false => Pose::identity(),
            });
            let theta1 = vector_theta1.then(|| {
                let z = rels.map(|r| {
                    let m = r.rotation.matrix();
                    (m[(0, 2)], m[(2, 2)])
                });
                let x = wide::f64x4::from(z.map(|z| z.0));
                x.atan2(wide::f64x4::from(z.map(|z| z.1))).to_array()
            });
            for (k, rel) in rels.iter().enumerate().take(m) {
                let i = first + k;
                self.estimate_segment_into(
                    i,
                    rel,
                    estimator,
                    cos_epsilon,
                    theta1.map(|t| t[k]),
                    q,
                    diagnostics.as_deref_mut(),
                    trig.as_deref_mut(),
                )?;
            }
        }
        Ok(())
    }

    /// Segment i of [`Arm::estimate_impl`] from its relative pose `rel` into `q` (and its
    /// diagnostics, trig cache entry).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn estimate_segment_into(
        &self,
        i: usize,
        rel: &Pose,
        estimator: &Estimator,
        cos_epsilon: f64,
        theta1: Option<f64>,
        q: &mut [f64],
        diagnostics: Option<&mut [SegmentDiagnostics]>,
        trig: Option<&mut [CachedTrig]>,
    ) -> Result<()> {
        let mut t = [0.0; 4];
        let qi = segment_configuration_trig(
            rel,
            self.parametrization(),
            estimator.method,
            estimator.epsilon_rad,
            cos_epsilon,
            estimator.position_noise_m,
            theta1,
            trig.is_some().then_some(&mut t),
        )?;
        if let Some(c) = trig {
            c[i] = CachedTrig::new(qi[1], qi[2], t);
        }
        let k = self.segment_dof();
        q[k * i..k * i + 4].copy_from_slice(&qi);
        if self.has_twist() {
            let r_model = segment_rotation(qi[1], qi[2], self.parametrization());
            q[k * i + 4] = twist_about_tip(&r_model, rel.rotation.matrix());
        }
        if let Some(d) = diagnostics {
            d[i] = diagnose(
                rel.rotation.matrix(),
                &rel.translation.vector,
                qi,
                self.parametrization(),
            );
            if self.has_twist() {
                d[i].twist_rad = 0.0;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::segment_transform;

    /// The estimate's θ1 = atan2(z_x, z_z), by `wide`'s vector `atan2`, against libm's on 10⁵
    /// seeded tip axes over the sphere (near the poles and near z_x = z_z = 0 included): within
    /// 2 ulps (of π where the result is ±π), and the edge cases exact.
    #[test]
    fn vector_atan2_is_libm_to_2_ulps() {
        use proptest::prelude::RngCore;
        let mut rng = crate::testing::rng(0xE5);
        let mut u = || 2.0 * ((rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64) - 1.0;
        let mut worst = 0.0f64;
        for case in 0..25_000 {
            let (x, z): ([f64; 4], [f64; 4]) = match case % 3 {
                0 => (std::array::from_fn(|_| u()), std::array::from_fn(|_| u())),
                1 => (
                    std::array::from_fn(|_| 1e-9 * u()),
                    std::array::from_fn(|_| u()),
                ),
                _ => (
                    std::array::from_fn(|_| u()),
                    std::array::from_fn(|_| 1e-9 * u()),
                ),
            };
            let got = wide::f64x4::from(x).atan2(wide::f64x4::from(z)).to_array();
            for k in 0..4 {
                let want = x[k].atan2(z[k]);
                let ulp = want.abs().next_up() - want.abs();
                worst = worst.max((got[k] - want).abs() / ulp);
            }
        }
        assert!(worst <= 2.0, "{worst} ulps");
        let (x, z) = ([0.0, 0.0, 1.0, -1.0], [1.0, -1.0, 0.0, 0.0]);
        let got = wide::f64x4::from(x).atan2(wide::f64x4::from(z)).to_array();
        assert_eq!(got, std::array::from_fn(|k| x[k].atan2(z[k])));
    }

    #[test]
    fn paper_gates_compare_magnitudes() {
        // Two negative angles: the printed eq. (3) would take the "straight" branch.
        let q = [0.05, -0.6, -0.3, 0.09];
        let t = segment_transform(q, Parametrization::Paper);
        let (e, _) =
            estimate_segment(&t, Parametrization::Paper, EstimationMethod::Paper, 0.05).unwrap();
        for k in 0..4 {
            assert!((e[k] - q[k]).abs() < 1e-12, "{k}: {e:?}");
        }
    }

    #[test]
    fn straight_segment_splits_evenly() {
        let t = segment_transform([0.07, 0.0, 0.0, 0.07], Parametrization::Paper);
        for m in [EstimationMethod::Paper, EstimationMethod::Robust] {
            let (e, d) = estimate_segment(&t, Parametrization::Paper, m, 0.05).unwrap();
            assert_eq!(e[0], e[3]);
            assert!((e[0] - 0.07).abs() < 1e-15);
            assert!(d.position_residual_m < 1e-15);
        }
    }

    #[test]
    fn twist_is_reported() {
        let base = segment_transform([0.05, 0.4, 0.2, 0.06], Parametrization::Paper);
        let twisted = so3::pose(
            base.rotation.matrix() * so3::rot_z(0.1),
            base.translation.vector,
        );
        let (_, d) = estimate_segment(
            &twisted,
            Parametrization::Paper,
            EstimationMethod::Robust,
            0.05,
        )
        .unwrap();
        assert!((d.twist_rad - 0.1).abs() < 1e-12, "{d:?}");
        assert!(d.axis_error_rad < 1e-12);
    }

    fn regularized(t: &Pose, noise: f64) -> [f64; 4] {
        segment_configuration(
            t,
            Parametrization::Paper,
            EstimationMethod::Regularized,
            0.05,
            0.05f64.cos(),
            noise,
        )
        .unwrap()
    }

    #[test]
    fn regularized_is_exact_on_small_bends_without_noise() {
        // Unequal lengths at bends far below the gate: the gated estimator forces d1 = d2.
        for &(t1, t2) in &[
            (1e-4, 0.0),
            (0.0, -3e-3),
            (0.02, 0.01),
            (-0.04, 0.03),
            (0.7, -0.5),
        ] {
            for p in [Parametrization::Paper, Parametrization::TorsionFree] {
                let q = [0.05, t1, t2, 0.09];
                let t = segment_transform(q, p);
                let e = segment_configuration(
                    &t,
                    p,
                    EstimationMethod::Regularized,
                    0.05,
                    0.05f64.cos(),
                    0.0,
                )
                .unwrap();
                for k in 0..4 {
                    assert!((e[k] - q[k]).abs() < 1e-9, "{p:?} {q:?}: {e:?}");
                }
            }
        }
        // Exactly straight: the split is not observable; the equal split is returned.
        let e = regularized(
            &segment_transform([0.05, 0.0, 0.0, 0.09], Parametrization::Paper),
            0.0,
        );
        assert_eq!([e[0], e[3]], [0.07, 0.07]);
    }

    /// q along frames whose bend grows from 0 to 0.1 rad in steps `h`, with d1 ≠ d2.
    fn largest_step(h: f64, method: EstimationMethod, noise: f64) -> f64 {
        let steps = (0.1 / h).round() as usize;
        let mut prev: Option<[f64; 4]> = None;
        let mut largest = 0.0f64;
        for k in 0..=steps {
            let psi = k as f64 * h;
            let t = segment_transform([0.05, 0.6 * psi, 0.8 * psi, 0.09], Parametrization::Paper);
            let e = segment_configuration(
                &t,
                Parametrization::Paper,
                method,
                0.05,
                0.05f64.cos(),
                noise,
            )
            .unwrap();
            if let Some(p) = prev {
                for j in 0..4 {
                    largest = largest.max((e[j] - p[j]).abs());
                }
            }
            prev = Some(e);
        }
        largest
    }

    #[test]
    fn regularized_is_continuous_in_the_bend() {
        let sigma = 0.5e-3;
        // |dv/dψ| ≤ |v|·9/(8√3·a) with a = 2σ/|l| (|l| ≥ 0.14 m here), |v| = 0.02 m.
        let a = 2.0 * sigma / 0.14;
        let slope = 0.02 * 9.0 / (8.0 * 3f64.sqrt() * a) + 1.0;
        for h in [1e-3, 1e-4] {
            let jump = largest_step(h, EstimationMethod::Regularized, sigma);
            assert!(jump <= 1.05 * slope * h, "h = {h}: {jump} > {}", slope * h);
            // The gate jumps by |d1 − d2|/2 = 0.02 m at ε, however fine the step.
            let gated = largest_step(h, EstimationMethod::Robust, sigma);
            assert!(gated >= 0.0199, "h = {h}: gated {gated}");
        }
    }

    #[test]
    fn regularization_costs_at_most_the_noise() {
        // On exact frames the shrink of d1 − d2 moves the modelled tip by ≤ |v|·σ/|l|.
        let sigma = 1e-3;
        for k in 0..200 {
            let psi = 1e-4 * 1.05f64.powi(k);
            let q = [0.03, psi, -0.5 * psi, 0.11];
            let t = segment_transform(q, Parametrization::Paper);
            let e = regularized(&t, sigma);
            let m = segment_transform(e, Parametrization::Paper);
            let miss = (m.translation.vector - t.translation.vector).norm();
            let bound = 0.04 * sigma / t.translation.vector.norm();
            assert!(
                miss <= bound * (1.0 + 1e-9) + 1e-15,
                "ψ = {psi}: {miss} > {bound}"
            );
        }
    }
}
