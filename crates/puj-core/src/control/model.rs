//! The kinematic model behind the controller: what one tick needs of it ([`ControlKinematics`]),
//! implemented by the PUJ [`Arm`] and by the PCC baseline [`PccArm`]. Everything that differs
//! between the two lives here; the step is generic over it and dispatched once per tick.

use nalgebra::Vector3;

use crate::config::{Config, ControlModel, Parametrization};
use crate::error::{Result, check_finite, check_len};
use crate::estimation::Estimator;
use crate::kinematics::{Arm, ArmData, CachedTrig};
use crate::pcc::PccArm;
use crate::so3::Pose;

use super::limits::{MAX_COLUMNS, SegmentLimits};

/// What the controller step needs of a kinematic model with configuration vector `q`.
pub(super) trait ControlKinematics {
    /// `q` from the measured frames `{S0..Sn}` (rejecting non-finite estimates). `twisted` is
    /// the buffer of a model with unactuated variables (the twist-aware PUJ: its full 5n
    /// configuration, estimated with `q`); empty otherwise.
    /// `trig` (n entries) is the cache of sines and cosines a model may fill for
    /// [`ControlKinematics::jacobian_at`] (the paper PUJ arm: the fused tick).
    fn estimate(
        &self,
        frames: &[Pose],
        estimator: &Estimator,
        q: &mut [f64],
        twisted: &mut [f64],
        trig: &mut [CachedTrig],
    ) -> Result<()>;

    /// The 6×dof tip Jacobian at `q` into `data.jacobian` (and the model frames into
    /// `data.frames`); a model with unactuated variables takes them from `twisted` (as
    /// [`ControlKinematics::estimate`] left them) and its actuated part from `q`.
    fn jacobian_at(
        &self,
        q: &[f64],
        data: &mut ArmData,
        twisted: &mut [f64],
        trig: &mut [CachedTrig],
    ) -> Result<()>;

    /// `out = q + f (q − previous)`: the configuration `f` periods ahead of `q`, from the
    /// change over the last period, in coordinates where that change is smooth.
    fn extrapolate(&self, q: &[f64], previous: &[f64], f: f64, out: &mut [f64]) {
        for ((o, a), b) in out.iter_mut().zip(q).zip(previous) {
            *o = a + f * (a - b);
        }
    }

    /// Number of segments n.
    fn n_segments(&self) -> usize;

    /// Columns of segment i in `q`: `(first, count)`, count at most [`MAX_COLUMNS`].
    fn segment_columns(&self, i: usize) -> (usize, usize);

    /// A unit direction of segment i's columns that no actuation moves, if the model has one.
    fn idle_direction(&self, _i: usize) -> Option<[f64; MAX_COLUMNS]> {
        None
    }

    /// Per segment i, into `out[i]`, the rates `(Δθ1, Δθ2, ΔL)` that the stiffness acts on of
    /// a unit step of each of its columns at `q` (the first `segment_columns(i).1` entries).
    /// `trig` (n entries) is the cache of sines and cosines (the paper PUJ arm's: as
    /// [`ControlKinematics::jacobian_at`] left it at the same `q`, so no `sin_cos` here).
    fn rate_columns(
        &self,
        q: &[f64],
        trig: &mut [CachedTrig],
        out: &mut [[Vector3<f64>; MAX_COLUMNS]],
    );

    /// Segment i's bends `(θ1, θ2)` at `q`: the rates' angles themselves (PUJ's joints; the
    /// PUJ joints of the baseline's arc).
    fn bends(&self, q: &[f64], i: usize) -> [f64; 2];
}

/// Where the actuation turns a PUJ segment. The chambers' pressure is a moment that is the
/// same all along the segment, so a change of it adds *uniform* curvature, and the part of
/// the shape that is not an arc (the split `s = d1 − d2`, from the load's moment varying
/// along the segment) stays. A uniform increment `δκ` turns what lies beyond the segment by
/// `δθ = δκ L` about the segment's middle: to first order in the bend, the tip moves by
/// `δθ × (p − m)` with `m` at `L/2` along the segment, where the joint's rotation turns it
/// about the joint, `s/2` further along. So each bend column's linear rows get
/// `ω_j × (s/2) a`, with `ω_j` the column's angular rows and `a` the direction of the
/// segment's first link (its base frame's z axis): the same rotation about a point `s/2`
/// behind the joint. With `s = 0` (an arc: PUJ is then exact) the columns are unchanged.
#[inline]
fn turn_about_the_middle(q: &[f64], data: &mut ArmData) {
    for (i, seg) in q.chunks_exact(4).enumerate() {
        let half = 0.5 * (seg[0] - seg[3]);
        if half == 0.0 {
            continue;
        }
        let a = data.frames[i].rotation * Vector3::z() * half;
        for c in [4 * i + 1, 4 * i + 2] {
            let w = data.jacobian.fixed_view::<3, 1>(3, c).into_owned();
            let mut v = data.jacobian.fixed_view_mut::<3, 1>(0, c);
            v += w.cross(&a);
        }
    }
}

/// The PUJ arm. With the twist (`(d1, θ1, θ2, d2, γ)` per segment) the configuration is
/// estimated in full into `twisted` and the Jacobian's actuated columns are taken at that
/// measured, twisted configuration; `q` is then its actuated part `(d1, θ1, θ2, d2)`.
impl ControlKinematics for Arm {
    #[inline]
    fn estimate(
        &self,
        frames: &[Pose],
        estimator: &Estimator,
        q: &mut [f64],
        twisted: &mut [f64],
        trig: &mut [CachedTrig],
    ) -> Result<()> {
        if self.takes_trig() {
            self.estimate_with_trig(frames, estimator, q, trig)?;
            return check_finite("q (estimated from frames)", q);
        }
        if self.has_twist() {
            check_len("scratch.twisted", twisted.len(), self.dof())?;
            self.estimate_with(frames, estimator, twisted, None)?;
            check_finite("q (estimated from frames)", twisted)?;
            for (a, t) in q.chunks_exact_mut(4).zip(twisted.chunks_exact(5)) {
                a.copy_from_slice(&t[..4]);
            }
            return Ok(());
        }
        self.estimate_with(frames, estimator, q, None)?;
        check_finite("q (estimated from frames)", q)
    }

    /// The paper arm reuses the estimate's sines and cosines for the segments whose predicted
    /// angles are the estimated ones (all of them at rest).
    #[inline]
    fn jacobian_at(
        &self,
        q: &[f64],
        data: &mut ArmData,
        twisted: &mut [f64],
        trig: &mut [CachedTrig],
    ) -> Result<()> {
        if self.takes_trig() {
            self.jacobian_with_trig(q, trig, data)?;
        } else if self.has_twist() {
            for (t, a) in twisted.chunks_exact_mut(5).zip(q.chunks_exact(4)) {
                t[..4].copy_from_slice(a);
            }
            self.jacobian_actuated(twisted, data)?;
        } else {
            self.jacobian(q, data)?;
        }
        turn_about_the_middle(q, data);
        Ok(())
    }

    fn n_segments(&self) -> usize {
        Arm::n_segments(self)
    }

    #[inline]
    fn segment_columns(&self, i: usize) -> (usize, usize) {
        (4 * i, 4)
    }

    #[inline]
    fn bends(&self, q: &[f64], i: usize) -> [f64; 2] {
        [q[4 * i + 1], q[4 * i + 2]]
    }

    /// On `(θ1, θ2, d1 + d2)`, what the actuation moves. The split `d1 − d2` is moved by no
    /// pressure, and the estimate resolves it only as well as the marker noise allows: it is
    /// kept as measured, not extrapolated. (Since the bends turn a segment about its middle,
    /// `turn_about_the_middle`, the step hardly depends on it: a straight segment's columns
    /// not at all.)
    fn extrapolate(&self, q: &[f64], previous: &[f64], f: f64, out: &mut [f64]) {
        for ((o, a), b) in out
            .chunks_exact_mut(4)
            .zip(q.chunks_exact(4))
            .zip(previous.chunks_exact(4))
        {
            let (sum, split) = (a[0] + a[3], a[0] - a[3]);
            let ahead = sum + f * (sum - (b[0] + b[3]));
            o.copy_from_slice(&[
                0.5 * (ahead + split),
                a[1] + f * (a[1] - b[1]),
                a[2] + f * (a[2] - b[2]),
                0.5 * (ahead - split),
            ]);
        }
    }

    /// `d1 − d2`: the stiffness acts on `d1 + d2` only.
    fn idle_direction(&self, _i: usize) -> Option<[f64; MAX_COLUMNS]> {
        let h = std::f64::consts::FRAC_1_SQRT_2;
        Some([h, 0.0, 0.0, -h])
    }

    /// `(Δθ1, Δθ2, ΔL)`: the axial stiffness acts on the arc length `L` of the circular
    /// segment the joints stand for, not on `d1 + d2` (a bent arc's tangent lengths are
    /// `d1 = d2 = (L/θ) tan(θ/2)`): `L = (d1 + d2) g(θ)` with `g(θ) = (θ/2) cot(θ/2)`, so
    /// `ΔL = g Δ(d1 + d2) + (d1 + d2) g'(θ) Δθ` (`docs/math.md`, Controller). Four segments
    /// at a time: their bend angles θ by one vector `atan2`.
    #[inline]
    fn rate_columns(
        &self,
        q: &[f64],
        trig: &mut [CachedTrig],
        out: &mut [[Vector3<f64>; MAX_COLUMNS]],
    ) {
        let (n, p) = (Arm::n_segments(self), self.parametrization());
        for first in (0..n).step_by(4) {
            let m = (n - first).min(4);
            // Padding past the last segment: a straight bend (θ = 0).
            let mut bends = [Bend {
                sin_cos: [0.0, 1.0],
                ..Bend::default()
            }; 4];
            for (k, b) in bends.iter_mut().enumerate().take(m) {
                let i = first + k;
                *b = bend(q[4 * i + 1], q[4 * i + 2], p, &mut trig[i]);
            }
            if p == Parametrization::Paper {
                let theta = wide::f64x4::from(bends.map(|b| b.sin_cos[0]))
                    .atan2(wide::f64x4::from(bends.map(|b| b.sin_cos[1])));
                for (b, t) in bends.iter_mut().zip(theta.to_array()) {
                    b.theta = t;
                }
            }
            for (k, b) in bends.iter().enumerate().take(m) {
                let i = first + k;
                let sum = q[4 * i] + q[4 * i + 3];
                let (g, [w1, w2]) = arc_factor(b, p);
                let r = &mut out[i];
                r[0] = Vector3::new(0.0, 0.0, g);
                r[1] = Vector3::new(1.0, 0.0, sum * w1);
                r[2] = Vector3::new(0.0, 1.0, sum * w2);
                r[3] = Vector3::new(0.0, 0.0, g);
            }
        }
    }
}

/// A segment's bend: the angle θ between its base and tip axes (`cos θ = cos θ1 cos θ2` for
/// the paper's `Ry(θ1) Rx(θ2)`, `θ = |(θ1, θ2)|` torsion-free), for the paper its sine and
/// cosine, and `grad`, the gradient of θ times sin θ (paper: `(s1 c2, c1 s2)`) or times θ
/// (torsion-free: `(θ1, θ2)`).
#[derive(Debug, Clone, Copy, Default)]
struct Bend {
    theta: f64,
    sin_cos: [f64; 2],
    grad: [f64; 2],
}

/// The [`Bend`] of `(θ1, θ2)`; for the paper without θ (left to one vector `atan2` of
/// `sin_cos`, θ in [0, π]), the sines and cosines of `(θ1, θ2)` from `trig`
/// ([`CachedTrig::get`]) and sin θ by one square root.
#[inline(always)]
fn bend(t1: f64, t2: f64, p: Parametrization, trig: &mut CachedTrig) -> Bend {
    match p {
        Parametrization::Paper => {
            let [s1, c1, s2, c2] = trig.get(t1, t2);
            let x = s1 * c2;
            Bend {
                theta: f64::NAN,
                sin_cos: [(x * x + s2 * s2).sqrt(), c1 * c2],
                grad: [x, c1 * s2],
            }
        }
        Parametrization::TorsionFree => Bend {
            theta: t1.hypot(t2),
            sin_cos: [0.0; 2],
            grad: [t1, t2],
        },
    }
}

/// `g(θ) = (θ/2) cot(θ/2)` of a segment's [`Bend`], and `(w1, w2)` with
/// `g'(θ) Δθ = w1 Δθ1 + w2 Δθ2`. The paper's sine and cosine of θ/2 follow from sin θ and
/// cos θ (θ in [0, π]): no libm call.
#[inline(always)]
fn arc_factor(b: &Bend, p: Parametrization) -> (f64, [f64; 2]) {
    // `h` is g'(θ) over sin θ (paper) or over θ (torsion-free), smooth through 0.
    let (theta, [sin, cos], grad) = (b.theta, b.sin_cos, b.grad);
    let (g, h) = if theta < 1e-3 {
        let t2 = theta * theta;
        let h = match p {
            Parametrization::Paper => -1.0 / 6.0 - t2 / 30.0,
            Parametrization::TorsionFree => -1.0 / 6.0 - t2 / 180.0,
        };
        (1.0 - t2 / 12.0, h)
    } else {
        let half = 0.5 * theta;
        let ((s, c), norm) = match p {
            // The half angle in [0, π/2] by the better conditioned of
            // cos²(θ/2) = (1 + cos θ)/2 and sin²(θ/2) = (1 − cos θ)/2, with
            // sin θ = 2 sin(θ/2) cos(θ/2).
            Parametrization::Paper if cos >= 0.0 => {
                let c = (0.5 * (1.0 + cos)).sqrt();
                ((sin / (2.0 * c), c), sin)
            }
            Parametrization::Paper => {
                let s = (0.5 * (1.0 - cos)).sqrt();
                ((s, sin / (2.0 * s)), sin)
            }
            Parametrization::TorsionFree => (half.sin_cos(), theta),
        };
        let dg = 0.5 * c / s - 0.25 * theta / (s * s);
        (half * c / s, dg / norm)
    };
    (g, [h * grad[0], h * grad[1]])
}

/// The PCC baseline: `c = (φ, ψ, l)` per segment, the PCC Jacobian, and the PCC rates mapped to
/// the rates `(θ1, θ2, L)` the stiffness acts on: the PUJ joint angles of the same arc
/// ([`crate::pcc::to_puj`], linearised) and the arc length `l` itself; the same stiffness and
/// actuation as PUJ are then used.
impl ControlKinematics for PccArm {
    #[inline]
    fn estimate(
        &self,
        frames: &[Pose],
        estimator: &Estimator,
        q: &mut [f64],
        _twisted: &mut [f64],
        _trig: &mut [CachedTrig],
    ) -> Result<()> {
        self.estimate_into(frames, estimator.orthonormality_tolerance, q)?;
        check_finite("c (PCC fit of frames)", q)
    }

    #[inline]
    fn jacobian_at(
        &self,
        q: &[f64],
        data: &mut ArmData,
        _twisted: &mut [f64],
        _trig: &mut [CachedTrig],
    ) -> Result<()> {
        self.jacobian_into(q, &mut data.frames, &mut data.jacobian)
    }

    /// On the bend vector `ψ (cos φ, sin φ)` and the length: `φ` jumps where a segment passes
    /// straight, the bend vector does not (a straight prediction keeps the measured `φ`).
    fn extrapolate(&self, q: &[f64], previous: &[f64], f: f64, out: &mut [f64]) {
        for ((o, a), b) in out
            .chunks_exact_mut(3)
            .zip(q.chunks_exact(3))
            .zip(previous.chunks_exact(3))
        {
            let (sa, ca) = a[0].sin_cos();
            let (sb, cb) = b[0].sin_cos();
            let x = a[1] * ca + f * (a[1] * ca - b[1] * cb);
            let y = a[1] * sa + f * (a[1] * sa - b[1] * sb);
            let psi = x.hypot(y);
            o[0] = if psi > 1e-12 { y.atan2(x) } else { a[0] };
            o[1] = psi;
            o[2] = a[2] + f * (a[2] - b[2]);
        }
    }

    fn n_segments(&self) -> usize {
        PccArm::n_segments(self)
    }

    #[inline]
    fn segment_columns(&self, i: usize) -> (usize, usize) {
        (3 * i, 3)
    }

    #[inline]
    fn bends(&self, q: &[f64], i: usize) -> [f64; 2] {
        let c = &q[3 * i..3 * i + 3];
        let p = crate::pcc::to_puj(c[0], c[1], c[2], self.parametrization());
        [p[1], p[2]]
    }

    /// The PUJ bend rates of the PCC step (`PccArm::puj_bend_jacobian`, in the arm's
    /// parametrization) and the arc length's.
    #[inline]
    fn rate_columns(
        &self,
        q: &[f64],
        _trig: &mut [CachedTrig],
        out: &mut [[Vector3<f64>; MAX_COLUMNS]],
    ) {
        for (i, r) in out.iter_mut().enumerate().take(self.n_segments()) {
            let (phi, psi) = (q[3 * i], q[3 * i + 1]);
            let [[a1, a2], [b1, b2]] = self.puj_bend_jacobian(phi, psi);
            r[0] = Vector3::new(a1, a2, 0.0);
            r[1] = Vector3::new(b1, b2, 0.0);
            r[2] = Vector3::new(0.0, 0.0, 1.0);
        }
    }
}

/// The model of one controller, chosen by `controller.model`.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum Model {
    Puj(Arm),
    Pcc(PccArm),
}

impl Model {
    /// The model of `config`; validates the whole configuration (each section once).
    pub(super) fn from_config(config: &Config) -> Result<Self> {
        Ok(match config.controller.model {
            ControlModel::Puj => Self::Puj(Arm::from_config(config)?),
            ControlModel::Pcc => Self::Pcc(PccArm::from_config(config)?),
        })
    }

    /// Length of the model's actuated configuration vector (4n for PUJ, with or without the
    /// twist; 3n for PCC).
    pub(super) fn dof(&self) -> usize {
        match self {
            Self::Puj(m) => 4 * m.n_segments(),
            Self::Pcc(m) => m.dof(),
        }
    }

    /// The limits of segment i with no face active.
    pub(super) fn segment_limits(&self, i: usize) -> SegmentLimits {
        let ((start, len), idle) = match self {
            Self::Puj(m) => (m.segment_columns(i), m.idle_direction(i)),
            Self::Pcc(m) => (m.segment_columns(i), m.idle_direction(i)),
        };
        SegmentLimits::new(start, len, idle)
    }

    /// Length of the unactuated model's buffer (5n for the twist-aware PUJ, else 0).
    pub(super) fn twisted_dof(&self) -> usize {
        match self {
            Self::Puj(m) if m.has_twist() => m.dof(),
            _ => 0,
        }
    }
}
