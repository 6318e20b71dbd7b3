//! PUJ forward kinematics (paper eqs. 1–2) and the arm model.
//!
//! A segment's configuration is `qᵢ = (d1, θ1, θ2, d2)` (m, rad, rad, m); the arm's is
//! `q = [q¹; …; qⁿ]`, length `4n`. The segment transform is
//! `Trans(z, d1) · R(θ1, θ2) · Trans(z, d2)` where `R` is `Ry(θ1)·Rx(θ2)` for
//! [`Parametrization::Paper`] and `exp([θ2, θ1, 0]^)` for [`Parametrization::TorsionFree`].
//!
//! The twist-aware model ([`Arm::with_twist`]) adds an unactuated twist `γ` about each
//! segment's tip axis: `qᵢ = (d1, θ1, θ2, d2, γ)`, `T = Trans(z, d1) · R(θ1, θ2) · Rz(γ) ·
//! Trans(z, d2)`, `q` of length `5n`.

use nalgebra::{Matrix3, Matrix6xX, Vector3};

use crate::config::{Config, EstimationConfig, Parametrization};
use crate::error::{Result, check_finite, check_len};
use crate::so3::{self, Pose};

/// Rotation of one segment for the given parametrization.
#[inline]
pub fn segment_rotation(
    theta1: f64,
    theta2: f64,
    parametrization: Parametrization,
) -> Matrix3<f64> {
    match parametrization {
        Parametrization::Paper => paper_rotation(paper_trig(theta1, theta2)),
        Parametrization::TorsionFree => {
            // exp([w]×) for w = (θ2, θ1, 0): I + a [w]× + b [w]×², written out.
            let (wx, wy) = (theta2, theta1);
            let (a, b, _) = so3::rodrigues_coefficients(wx.hypot(wy));
            let bxy = b * wx * wy;
            Matrix3::new(
                1.0 - b * wy * wy,
                bxy,
                a * wy,
                bxy,
                1.0 - b * wx * wx,
                -a * wx,
                -a * wy,
                a * wx,
                1.0 - b * (wx * wx + wy * wy),
            )
        }
    }
}

/// `[sin θ1, cos θ1, sin θ2, cos θ2]` of one segment: all the trigonometry of its paper
/// rotation.
pub type SegmentTrig = [f64; 4];

/// [`SegmentTrig`] of `(θ1, θ2)` by libm's `sin_cos`.
#[inline]
pub fn paper_trig(theta1: f64, theta2: f64) -> SegmentTrig {
    let (s1, c1) = theta1.sin_cos();
    let (s2, c2) = theta2.sin_cos();
    [s1, c1, s2, c2]
}

/// Largest angle magnitude (rad) given to [`paper_trig_x4`]'s vector `sin_cos`: up to here it
/// is within 2 ulps (2.3e-16 absolute) of libm's (test `vector_trig_is_libm_to_2_ulps`);
/// beyond, its range reduction loses digits, and libm is used.
const VECTOR_TRIG_MAX_RAD: f64 = 1e6;

/// [`SegmentTrig`] of four segments' angles `(θ1[k], θ2[k])` at once, by `wide`'s vectorised
/// `sin_cos` (a polynomial after a three-part range reduction, both vectors of angles in
/// one pass), or by [`paper_trig`] when an angle exceeds [`VECTOR_TRIG_MAX_RAD`] (or is not
/// finite).
#[inline]
pub(crate) fn paper_trig_x4(theta1: [f64; 4], theta2: [f64; 4]) -> [SegmentTrig; 4] {
    let in_range = theta1
        .iter()
        .chain(&theta2)
        .fold(true, |ok, t| ok & (t.abs() <= VECTOR_TRIG_MAX_RAD));
    if !in_range {
        return std::array::from_fn(|k| paper_trig(theta1[k], theta2[k]));
    }
    let (s1, c1) = wide::f64x4::from(theta1).sin_cos();
    let (s2, c2) = wide::f64x4::from(theta2).sin_cos();
    let [s1, c1, s2, c2] = [s1, c1, s2, c2].map(|v| v.to_array());
    std::array::from_fn(|k| [s1[k], c1[k], s2[k], c2[k]])
}

/// The paper angles `(θ1, θ2)` of segments `first..first + 4` of `q` (4 values per segment;
/// zero past the last segment).
#[inline(always)]
fn paper_angles_x4(q: &[f64], first: usize, n: usize) -> ([f64; 4], [f64; 4]) {
    let mut t = ([0.0; 4], [0.0; 4]);
    for k in 0..(n - first).min(4) {
        let i = first + k;
        (t.0[k], t.1[k]) = (q[4 * i + 1], q[4 * i + 2]);
    }
    t
}

/// Transform of one paper segment `(d1, ·, ·, d2)` from its [`SegmentTrig`].
#[inline(always)]
fn paper_segment(d1: f64, d2: f64, trig: SegmentTrig) -> Pose {
    let r = paper_rotation(trig);
    let p = Vector3::new(0.0, 0.0, d1) + r.column(2) * d2;
    so3::pose(r, p)
}

/// One segment's paper angles `(θ1, θ2)` with their [`SegmentTrig`]: what the estimate
/// computed, reused by FK and the Jacobian at the same angles (the fused tick). Empty
/// (matching no angles) until filled.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct CachedTrig {
    angles: [f64; 2],
    trig: SegmentTrig,
}

impl Default for CachedTrig {
    fn default() -> Self {
        Self {
            angles: [f64::NAN; 2],
            trig: [f64::NAN; 4],
        }
    }
}

impl CachedTrig {
    /// The entry of `(θ1, θ2)` with its sines and cosines `trig`.
    pub(crate) fn new(theta1: f64, theta2: f64, trig: SegmentTrig) -> Self {
        Self {
            angles: [theta1, theta2],
            trig,
        }
    }

    /// Whether the entry is that of `(θ1, θ2)`, bit for bit.
    #[inline(always)]
    pub(crate) fn holds(&self, theta1: f64, theta2: f64) -> bool {
        let [a1, a2] = self.angles;
        a1.to_bits() == theta1.to_bits() && a2.to_bits() == theta2.to_bits()
    }

    /// The sines and cosines of `(θ1, θ2)`: the cached ones when the entry
    /// [holds](CachedTrig::holds) them, else [`paper_trig`] (then cached).
    #[inline]
    pub(crate) fn get(&mut self, theta1: f64, theta2: f64) -> SegmentTrig {
        if !self.holds(theta1, theta2) {
            *self = Self::new(theta1, theta2, paper_trig(theta1, theta2));
        }
        self.trig
    }
}

/// `Ry(θ1)·Rx(θ2)`, the rotation block of eq. (2), from the angles' sines and cosines.
#[inline]
pub fn paper_rotation([s1, c1, s2, c2]: SegmentTrig) -> Matrix3<f64> {
    Matrix3::new(c1, s1 * s2, s1 * c2, 0.0, c2, -s2, -s1, c1 * s2, c1 * c2)
}

/// Columns `J_l(w)·e_y` and `J_l(w)·e_x` of the SO(3) left Jacobian at `w = (θ2, θ1, 0)`: the
/// angular velocities (segment base frame) per unit rate of θ1 and of θ2 (torsion-free).
#[inline]
fn torsion_free_rate_axes(theta1: f64, theta2: f64) -> (Vector3<f64>, Vector3<f64>) {
    let (wx, wy) = (theta2, theta1);
    let (_, b, c) = so3::rodrigues_coefficients(wx.hypot(wy));
    let cxy = c * wx * wy;
    (
        Vector3::new(cxy, 1.0 - c * wx * wx, b * wx),
        Vector3::new(1.0 - c * wy * wy, cxy, -b * wy),
    )
}

/// Transform `T_{i−1}^i` of one segment, `qi = (d1, θ1, θ2, d2)`.
#[inline]
pub fn segment_transform(qi: [f64; 4], parametrization: Parametrization) -> Pose {
    let [d1, t1, t2, d2] = qi;
    let r = segment_rotation(t1, t2, parametrization);
    let p = Vector3::new(0.0, 0.0, d1) + r.column(2) * d2;
    so3::pose(r, p)
}

/// Transform of one twist-aware segment, `qi = (d1, θ1, θ2, d2, γ)`:
/// `Trans(z, d1) · R(θ1, θ2) · Rz(γ) · Trans(z, d2)`.
#[inline]
pub fn segment_transform_twist(qi: [f64; 5], parametrization: Parametrization) -> Pose {
    let [d1, t1, t2, d2, g] = qi;
    let r = segment_rotation(t1, t2, parametrization) * so3::rot_z(g);
    let p = Vector3::new(0.0, 0.0, d1) + r.column(2) * d2;
    so3::pose(r, p)
}

/// Segment `i` of `q` with `S` values per segment (4, or 5 with the twist).
#[inline(always)]
fn segment_of<const S: usize>(q: &[f64], i: usize, parametrization: Parametrization) -> Pose {
    let b = S * i;
    if S == 5 {
        segment_transform_twist(
            [q[b], q[b + 1], q[b + 2], q[b + 3], q[b + 4]],
            parametrization,
        )
    } else {
        segment_transform([q[b], q[b + 1], q[b + 2], q[b + 3]], parametrization)
    }
}

/// Preallocated results of the kinematic algorithms (Pinocchio's `Data`): reuse one per thread.
#[derive(Debug, Clone)]
pub struct ArmData {
    /// `T_0^0 … T_0^n`: the base (identity) and the tip frame of every segment.
    pub frames: Vec<Pose>,
    /// The 6×4n tip Jacobian, rows `[vx, vy, vz, ωx, ωy, ωz]` in the base frame.
    pub jacobian: Matrix6xX<f64>,
}

/// An immutable PUJ arm model, built once from a [`Config`].
#[derive(Debug, Clone, PartialEq)]
pub struct Arm {
    parametrization: Parametrization,
    lengths: Vec<f64>,
    estimation: EstimationConfig,
    twist: bool,
}

impl Arm {
    /// Builds the model from a validated configuration.
    pub fn from_config(config: &Config) -> Result<Self> {
        config.validate()?;
        Ok(Self {
            parametrization: config.arm.parametrization,
            lengths: config.segment_lengths(),
            estimation: config.estimation.clone(),
            twist: false,
        })
    }

    /// This model with (`true`) or without the unactuated twist `γ` per segment; with it a
    /// segment is `(d1, θ1, θ2, d2, γ)` and `q`, the Jacobian's columns, have `5n` entries.
    pub fn with_twist(mut self, twist: bool) -> Self {
        self.twist = twist;
        self
    }

    /// Whether the model carries a twist per segment.
    pub fn has_twist(&self) -> bool {
        self.twist
    }

    /// Values per segment: 4, or 5 with the twist.
    pub fn segment_dof(&self) -> usize {
        if self.twist { 5 } else { 4 }
    }

    /// An arm of `segments` segments of the paper's length (0.15 m), default estimation.
    pub fn new(segments: usize, parametrization: Parametrization) -> Result<Self> {
        Self::from_config(&Config::with_segments(segments, parametrization)?)
    }

    /// Number of segments `n`.
    pub fn n_segments(&self) -> usize {
        self.lengths.len()
    }

    /// Degrees of freedom, `4n` (`5n` with the twist).
    pub fn dof(&self) -> usize {
        self.segment_dof() * self.lengths.len()
    }

    /// The rotation parametrization.
    pub fn parametrization(&self) -> Parametrization {
        self.parametrization
    }

    /// Rest length of each segment (m).
    pub fn segment_lengths(&self) -> &[f64] {
        &self.lengths
    }

    /// Default estimation settings (from `[estimation]`).
    pub fn estimation(&self) -> &EstimationConfig {
        &self.estimation
    }

    /// The straight configuration at rest length: `d1 = d2 = l/2`, angles (and twist) zero.
    pub fn rest_configuration(&self) -> Vec<f64> {
        let k = self.segment_dof();
        self.lengths
            .iter()
            .flat_map(|l| [l / 2.0, 0.0, 0.0, l / 2.0, 0.0].into_iter().take(k))
            .collect()
    }

    /// Scratch buffers sized for this arm.
    pub fn data(&self) -> ArmData {
        ArmData {
            frames: vec![Pose::identity(); self.n_segments() + 1],
            jacobian: Matrix6xX::zeros(self.dof()),
        }
    }

    pub(crate) fn check_q(&self, q: &[f64]) -> Result<()> {
        check_len("q", q.len(), self.dof())?;
        check_finite("q", q)
    }

    /// Forward kinematics: fills `frames[0..=n]` with `T_0^i` (`frames[0]` is the identity).
    /// `frames` must hold `n + 1` poses. No allocation. The paper arm without the twist takes
    /// its sines and cosines four segments at a time from a vectorised `sin_cos` (within 2 ulps
    /// of libm's, which [`segment_transform`] uses).
    pub fn forward_into(&self, q: &[f64], frames: &mut [Pose]) -> Result<()> {
        self.check_q(q)?;
        check_len("frames", frames.len(), self.n_segments() + 1)?;
        if self.twist {
            self.forward_unchecked::<5>(q, frames);
        } else {
            self.forward_unchecked::<4>(q, frames);
        }
        Ok(())
    }

    #[inline(always)]
    fn forward_unchecked<const S: usize>(&self, q: &[f64], frames: &mut [Pose]) {
        frames[0] = Pose::identity();
        if S == 4 && self.parametrization == Parametrization::Paper {
            return self.for_paper_segments(q, |i, t| frames[i + 1] = frames[i] * t);
        }
        for i in 0..self.n_segments() {
            frames[i + 1] = frames[i] * segment_of::<S>(q, i, self.parametrization);
        }
    }

    /// Calls `f(i, T_{i}^{i+1})` for each segment i in order of the paper-parametrized arm
    /// without the twist at `q`, the sines and cosines four segments at a time
    /// ([`paper_trig_x4`]).
    #[inline(always)]
    fn for_paper_segments(&self, q: &[f64], mut f: impl FnMut(usize, Pose)) {
        let n = self.n_segments();
        for first in (0..n).step_by(4) {
            let (t1, t2) = paper_angles_x4(q, first, n);
            for (k, trig) in paper_trig_x4(t1, t2)
                .into_iter()
                .enumerate()
                .take(n - first)
            {
                let i = first + k;
                f(i, paper_segment(q[4 * i], q[4 * i + 3], trig));
            }
        }
    }

    /// Forward kinematics into `data.frames`.
    pub fn forward(&self, q: &[f64], data: &mut ArmData) -> Result<()> {
        self.forward_into(q, &mut data.frames)
    }

    /// Tip pose `T_0^n`.
    pub fn tip(&self, q: &[f64]) -> Result<Pose> {
        self.check_q(q)?;
        Ok(if self.twist {
            self.tip_unchecked::<5>(q)
        } else {
            self.tip_unchecked::<4>(q)
        })
    }

    #[inline(always)]
    fn tip_unchecked<const S: usize>(&self, q: &[f64]) -> Pose {
        let mut t = Pose::identity();
        if S == 4 && self.parametrization == Parametrization::Paper {
            self.for_paper_segments(q, |_, s| t *= s);
            return t;
        }
        for i in 0..self.n_segments() {
            t *= segment_of::<S>(q, i, self.parametrization);
        }
        t
    }

    /// Batch forward kinematics: `qs` holds B configurations (B·4n values), `frames` receives
    /// B·(n + 1) poses. Errors name the batch item.
    pub fn forward_batch(&self, qs: &[f64], frames: &mut [Pose]) -> Result<()> {
        let (dof, n1) = (self.dof(), self.n_segments() + 1);
        let b = batch_len("q", qs.len(), dof)?;
        check_len("frames", frames.len(), b * n1)?;
        for (k, (q, f)) in qs
            .chunks_exact(dof)
            .zip(frames.chunks_exact_mut(n1))
            .enumerate()
        {
            self.forward_into(q, f).map_err(|e| e.in_batch(k))?;
        }
        Ok(())
    }

    /// Batch tip poses: B configurations in, B poses out.
    pub fn tip_batch(&self, qs: &[f64], tips: &mut [Pose]) -> Result<()> {
        let dof = self.dof();
        let b = batch_len("q", qs.len(), dof)?;
        check_len("tips", tips.len(), b)?;
        for (k, (q, t)) in qs.chunks_exact(dof).zip(tips.iter_mut()).enumerate() {
            *t = self.tip(q).map_err(|e| e.in_batch(k))?;
        }
        Ok(())
    }

    /// Batch Jacobians, written row-major as B × (6 × 4n) values (the layout of a numpy array
    /// of shape (B, 6, 4n)); `finite_difference_step` selects the paper's numerical Jacobian.
    pub fn jacobian_batch(
        &self,
        qs: &[f64],
        finite_difference_step: Option<f64>,
        data: &mut ArmData,
        out: &mut [f64],
    ) -> Result<()> {
        let dof = self.dof();
        let b = batch_len("q", qs.len(), dof)?;
        check_len("out", out.len(), b * 6 * dof)?;
        for (k, (q, o)) in qs
            .chunks_exact(dof)
            .zip(out.chunks_exact_mut(6 * dof))
            .enumerate()
        {
            match finite_difference_step {
                None => self.jacobian(q, data),
                Some(h) => self.jacobian_finite_difference(q, h, data),
            }
            .map_err(|e| e.in_batch(k))?;
            write_row_major(&data.jacobian, o);
        }
        Ok(())
    }

    /// Analytic tip Jacobian (`docs/math.md`, "Jacobians") into `data.jacobian`; also fills `data.frames`.
    /// Columns follow `q`; rows are `[v; ω]` in the base frame. No allocation.
    pub fn jacobian(&self, q: &[f64], data: &mut ArmData) -> Result<()> {
        self.forward_into(q, &mut data.frames)?;
        check_len("jacobian columns", data.jacobian.ncols(), self.dof())?;
        if self.twist {
            self.jacobian_unchecked::<5, 5>(q, data);
        } else {
            self.jacobian_unchecked::<4, 4>(q, data);
        }
        Ok(())
    }

    /// [`Arm::jacobian`] of the paper-parametrized arm without the twist, with each
    /// segment's sines and cosines taken from `trig` (n entries) where it holds that
    /// segment's angles of `q` ([`CachedTrig::get`]: the estimate's, in the fused tick), else
    /// computed: the same products as `Arm::jacobian`, so with an empty cache the same frames
    /// and Jacobian bit for bit. `q` is checked as there. No allocation.
    pub(crate) fn jacobian_with_trig(
        &self,
        q: &[f64],
        trig: &mut [CachedTrig],
        data: &mut ArmData,
    ) -> Result<()> {
        debug_assert!(self.parametrization == Parametrization::Paper && !self.twist);
        self.check_q(q)?;
        let n = self.n_segments();
        check_len("trig", trig.len(), n)?;
        check_len("frames", data.frames.len(), n + 1)?;
        check_len("jacobian columns", data.jacobian.ncols(), self.dof())?;
        // The entries that do not hold their segment's angles, four segments at a time.
        for first in (0..n).step_by(4) {
            let m = (n - first).min(4);
            let (t1, t2) = paper_angles_x4(q, first, n);
            if (0..m).all(|k| trig[first + k].holds(t1[k], t2[k])) {
                continue;
            }
            for (k, x) in paper_trig_x4(t1, t2).into_iter().enumerate().take(m) {
                if !trig[first + k].holds(t1[k], t2[k]) {
                    trig[first + k] = CachedTrig::new(t1[k], t2[k], x);
                }
            }
        }
        data.frames[0] = Pose::identity();
        for (i, t) in trig.iter().enumerate() {
            let segment = paper_segment(q[4 * i], q[4 * i + 3], t.trig);
            data.frames[i + 1] = data.frames[i] * segment;
        }
        self.jacobian_unchecked::<4, 4>(q, data);
        Ok(())
    }

    /// Whether [`Arm::jacobian_with_trig`] applies: the paper parametrization, no twist.
    pub(crate) fn takes_trig(&self) -> bool {
        self.parametrization == Parametrization::Paper && !self.twist
    }

    /// The 6×4n Jacobian of the actuated joints `(d1, θ1, θ2, d2)` of every segment at a
    /// twist-aware configuration `q` (5n values, [`Arm::with_twist`]) into `data.jacobian`
    /// (4n columns); also fills `data.frames`. What a controller moves on a twisted arm; the
    /// twist columns are left out. No allocation.
    pub fn jacobian_actuated(&self, q: &[f64], data: &mut ArmData) -> Result<()> {
        if !self.twist {
            return Err(crate::error::Error::Incompatible(
                "jacobian_actuated needs the twist-aware model (Arm::with_twist(true))".into(),
            ));
        }
        self.forward_into(q, &mut data.frames)?;
        check_len(
            "jacobian columns",
            data.jacobian.ncols(),
            4 * self.n_segments(),
        )?;
        self.jacobian_unchecked::<5, 4>(q, data);
        Ok(())
    }

    /// The analytic Jacobian from `q` (`S` values per segment) and its frames in
    /// `data.frames`, `C` columns per segment (`C = 4` leaves out the twist).
    #[inline(always)]
    fn jacobian_unchecked<const S: usize, const C: usize>(&self, q: &[f64], data: &mut ArmData) {
        let tip = data.frames[self.n_segments()].translation.vector;
        for i in 0..self.n_segments() {
            let base = &data.frames[i];
            let ra = base.rotation.matrix();
            let (d1, t1, t2) = (q[S * i], q[S * i + 1], q[S * i + 2]);
            let z_a = ra.column(2).into_owned();
            let joint = base.translation.vector + z_a * d1;
            let lever = tip - joint;
            let (w1, w2) = match self.parametrization {
                // θ1 turns about y of frame i−1, θ2 about x after the θ1 turn, which is the x
                // axis of frame i (Rx leaves it fixed) before the twist: Ry(θ1)·e_x.
                Parametrization::Paper if S == 5 => {
                    let (s1, c1) = t1.sin_cos();
                    (ra.column(1).into_owned(), ra * Vector3::new(c1, 0.0, -s1))
                }
                Parametrization::Paper => (
                    ra.column(1).into_owned(),
                    data.frames[i + 1].rotation.matrix().column(0).into_owned(),
                ),
                Parametrization::TorsionFree => {
                    let (a1, a2) = torsion_free_rate_axes(t1, t2);
                    (ra * a1, ra * a2)
                }
            };
            let z_tip = data.frames[i + 1].rotation.matrix().column(2).into_owned();
            let c = C * i;
            set_column(&mut data.jacobian, c, z_a, Vector3::zeros());
            set_column(&mut data.jacobian, c + 1, w1.cross(&lever), w1);
            set_column(&mut data.jacobian, c + 2, w2.cross(&lever), w2);
            set_column(&mut data.jacobian, c + 3, z_tip, Vector3::zeros());
            if C == 5 {
                // γ turns about the tip axis through the segment's tip.
                let arm = tip - data.frames[i + 1].translation.vector;
                set_column(&mut data.jacobian, c + 4, z_tip.cross(&arm), z_tip);
            }
        }
    }

    /// The paper's finite-difference Jacobian: each joint moved forward by `step`, the tip
    /// velocity read from the change of the tip pose (angular part by the rotation log).
    /// Uses `data.frames` as scratch; no allocation.
    pub fn jacobian_finite_difference(
        &self,
        q: &[f64],
        step: f64,
        data: &mut ArmData,
    ) -> Result<()> {
        self.check_q(q)?;
        check_len("jacobian columns", data.jacobian.ncols(), self.dof())?;
        let t0 = self.tip(q)?;
        if self.twist {
            self.jacobian_fd_unchecked::<5>(q, step, &t0, data);
        } else {
            self.jacobian_fd_unchecked::<4>(q, step, &t0, data);
        }
        data.frames[self.n_segments()] = t0;
        Ok(())
    }

    #[inline(always)]
    fn jacobian_fd_unchecked<const S: usize>(
        &self,
        q: &[f64],
        step: f64,
        t0: &Pose,
        data: &mut ArmData,
    ) {
        let r0t = t0.rotation.matrix().transpose();
        let mut qh = [0.0; S];
        for i in 0..self.n_segments() {
            for k in 0..S {
                qh.copy_from_slice(&q[S * i..S * i + S]);
                qh[k] += step;
                // Tip after moving one joint: prefix · moved segment · suffix.
                let mut t = Pose::identity();
                for j in 0..self.n_segments() {
                    t *= if j == i {
                        segment_of::<S>(&qh, 0, self.parametrization)
                    } else {
                        segment_of::<S>(q, j, self.parametrization)
                    };
                }
                let v = (t.translation.vector - t0.translation.vector) / step;
                let w = so3::log(&(t.rotation.matrix() * r0t)) / step;
                set_column(&mut data.jacobian, S * i + k, v, w);
            }
        }
    }
}

/// The number of items of `per` values in `len` values.
pub(crate) fn batch_len(argument: &'static str, len: usize, per: usize) -> Result<usize> {
    if per == 0 || len % per != 0 {
        return Err(crate::error::Error::Shape {
            argument,
            expected: format!("a multiple of {per} values"),
            got: format!("{len} values"),
        });
    }
    Ok(len / per)
}

/// Writes a 6×m matrix row-major into `out` (6·m values).
#[inline]
pub fn write_row_major(j: &Matrix6xX<f64>, out: &mut [f64]) {
    let m = j.ncols();
    for r in 0..6 {
        for c in 0..m {
            out[r * m + c] = j[(r, c)];
        }
    }
}

#[inline]
pub(crate) fn set_column(j: &mut Matrix6xX<f64>, c: usize, v: Vector3<f64>, w: Vector3<f64>) {
    let mut col = j.column_mut(c);
    col[0] = v.x;
    col[1] = v.y;
    col[2] = v.z;
    col[3] = w.x;
    col[4] = w.y;
    col[5] = w.z;
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    /// The matrix printed as eq. (2) of the paper, entry by entry.
    fn eq2(d1: f64, t1: f64, t2: f64, d2: f64) -> [[f64; 4]; 3] {
        let (s1, c1, s2, c2) = (t1.sin(), t1.cos(), t2.sin(), t2.cos());
        [
            [c1, s1 * s2, s1 * c2, d2 * s1 * c2],
            [0.0, c2, -s2, -d2 * s2],
            [-s1, c1 * s2, c1 * c2, d1 + d2 * c1 * c2],
        ]
    }

    /// [`paper_trig_x4`]'s vector `sin_cos` against libm's, on 4·10⁵ seeded angles: within
    /// 2 ulps of the value for |θ| ≤ 2π (the arm's range, the points next to the multiples of
    /// π/2 included), and within 2⁻⁵² absolute (1 ulp of 1) up to [`VECTOR_TRIG_MAX_RAD`],
    /// where, next to a multiple of π/2, the range reduction leaves tens of ulps of a tiny value.
    /// Beyond it, and for non-finite angles, libm's own values.
    #[test]
    fn vector_trig_is_libm_to_2_ulps() {
        use proptest::prelude::RngCore;
        let mut rng = crate::testing::rng(0x57);
        let mut uniform = |lo: f64, hi: f64| {
            lo + (hi - lo) * ((rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
        };
        let ulp = |v: f64| (v.abs().next_up() - v.abs()).max(f64::from_bits(1));
        let (mut relative, mut absolute) = (0.0f64, 0.0f64);
        for case in 0..100_000 {
            let angle = |u: &mut dyn FnMut(f64, f64) -> f64| match case % 5 {
                0 => u(-2.0 * PI, 2.0 * PI),
                1 => u(-1.0, 1.0) * 10f64.powf(u(-300.0, 0.0)),
                2 => (u(0.0, 4.0).floor() * FRAC_PI_2) * (1.0 + u(-1e-12, 1e-12)),
                3 => (u(0.0, 6.3e5).floor() * FRAC_PI_2) * (1.0 + u(-1e-12, 1e-12)),
                _ => u(-VECTOR_TRIG_MAX_RAD, VECTOR_TRIG_MAX_RAD),
            };
            let t1: [f64; 4] = std::array::from_fn(|_| angle(&mut uniform));
            let t2: [f64; 4] = std::array::from_fn(|_| angle(&mut uniform));
            for (k, got) in paper_trig_x4(t1, t2).iter().enumerate() {
                for (g, w) in got.iter().zip(paper_trig(t1[k], t2[k])) {
                    absolute = absolute.max((g - w).abs());
                    if case % 5 < 3 {
                        relative = relative.max((g - w).abs() / ulp(w));
                    }
                }
            }
        }
        assert!(relative <= 2.0, "{relative} ulps for |θ| ≤ 2π");
        assert!(absolute <= f64::EPSILON, "{absolute:e} absolute");
        let far = [2e6, -1e300, f64::INFINITY, f64::NAN];
        let got = paper_trig_x4(far, [0.1; 4]);
        for (k, g) in got.iter().enumerate() {
            let w = paper_trig(far[k], 0.1);
            assert_eq!(g.map(f64::to_bits), w.map(f64::to_bits), "{}", far[k]);
        }
    }

    #[test]
    fn segment_transform_is_eq2() {
        for &(d1, t1, t2, d2) in &[
            (0.07, 0.3, -0.4, 0.08),
            (0.02, -1.2, 0.9, 0.11),
            (0.1, 2.5, -1.4, 0.0),
        ] {
            let m = segment_transform([d1, t1, t2, d2], Parametrization::Paper).to_homogeneous();
            let e = eq2(d1, t1, t2, d2);
            for r in 0..3 {
                for c in 0..4 {
                    assert!((m[(r, c)] - e[r][c]).abs() < 1e-15, "({r},{c})");
                }
            }
        }
    }

    #[test]
    fn torsion_free_planar_bends_are_elementary_rotations() {
        for a in [-1.3, -0.2, 0.5, 1.9] {
            let ty = segment_transform([0.05, a, 0.0, 0.07], Parametrization::TorsionFree);
            assert!((ty.rotation.matrix() - so3::rot_y(a)).amax() < 1e-15);
            let tx = segment_transform([0.05, 0.0, a, 0.07], Parametrization::TorsionFree);
            assert!((tx.rotation.matrix() - so3::rot_x(a)).amax() < 1e-15);
        }
    }

    #[test]
    fn torsion_free_closed_forms_match_the_exponential_map() {
        for &(t1, t2) in &[
            (0.3, -0.4),
            (1e-7, 2e-7),
            (0.0, 0.0),
            (-1.9, 1.2),
            (2.5, 0.0),
        ] {
            let w = Vector3::new(t2, t1, 0.0);
            let r = segment_rotation(t1, t2, Parametrization::TorsionFree);
            assert!((r - so3::exp(&w)).amax() < 1e-15, "{t1} {t2}");
            let jl = so3::left_jacobian(&w);
            let (a1, a2) = torsion_free_rate_axes(t1, t2);
            assert!((a1 - jl.column(1)).amax() < 1e-15);
            assert!((a2 - jl.column(0)).amax() < 1e-15);
        }
    }

    #[test]
    fn straight_arm_is_a_line() {
        let arm = Arm::new(4, Parametrization::Paper).unwrap();
        let tip = arm.tip(&arm.rest_configuration()).unwrap();
        assert!((tip.translation.vector - Vector3::new(0.0, 0.0, 0.6)).norm() < 1e-15);
    }

    #[test]
    fn twist_turns_about_the_tip_axis() {
        for p in [Parametrization::Paper, Parametrization::TorsionFree] {
            let plain = segment_transform([0.05, 0.4, -0.7, 0.08], p);
            let twisted = segment_transform_twist([0.05, 0.4, -0.7, 0.08, 0.9], p);
            assert!((twisted.translation.vector - plain.translation.vector).norm() < 1e-15);
            let expected = plain.rotation.matrix() * so3::rot_z(0.9);
            assert!((twisted.rotation.matrix() - expected).amax() < 1e-15);
        }
    }

    #[test]
    fn jacobian_matches_central_differences() {
        let q4 = [
            0.06, 0.4, -0.3, 0.08, 0.05, -0.9, 0.2, 0.07, 0.07, 0.1, 1.1, 0.06,
        ];
        let q5 = [
            0.06, 0.4, -0.3, 0.08, 0.3, 0.05, -0.9, 0.2, 0.07, -0.8, 0.07, 0.1, 1.1, 0.06, 1.4,
        ];
        for (p, twist) in [
            (Parametrization::Paper, false),
            (Parametrization::TorsionFree, false),
            (Parametrization::Paper, true),
            (Parametrization::TorsionFree, true),
        ] {
            let arm = Arm::new(3, p).unwrap().with_twist(twist);
            let q: &[f64] = if twist { &q5 } else { &q4 };
            let mut data = arm.data();
            arm.jacobian(q, &mut data).unwrap();
            let h = 1e-6;
            for k in 0..arm.dof() {
                let (mut qp, mut qm) = (q.to_vec(), q.to_vec());
                qp[k] += h;
                qm[k] -= h;
                let (tp, tm) = (arm.tip(&qp).unwrap(), arm.tip(&qm).unwrap());
                let v = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
                let dr = (tp.rotation.matrix() - tm.rotation.matrix()) / (2.0 * h);
                let wh = dr * arm.tip(q).unwrap().rotation.matrix().transpose();
                let w = Vector3::new(wh[(2, 1)], wh[(0, 2)], wh[(1, 0)]);
                let col = data.jacobian.column(k);
                for r in 0..3 {
                    assert!((col[r] - v[r]).abs() < 1e-8, "{p:?} col {k} row {r}");
                    assert!(
                        (col[r + 3] - w[r]).abs() < 1e-8,
                        "{p:?} col {k} row {}",
                        r + 3
                    );
                }
            }
            let mut fd = arm.data();
            arm.jacobian_finite_difference(q, 1e-7, &mut fd).unwrap();
            let diff = (&fd.jacobian - &data.jacobian).amax();
            assert!(diff < 1e-5, "{p:?} {diff} {}", fd.jacobian);
        }
    }
}
