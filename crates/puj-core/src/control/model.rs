//! The kinematic model behind the controller: what one tick needs of it ([`ControlKinematics`]),
//! implemented by the PUJ [`Arm`] and by the PCC baseline [`PccArm`]. Everything that differs
//! between the two lives here; the step is generic over it and dispatched once per tick.

use crate::config::{Config, ControlModel};
use crate::error::{Result, check_finite, check_len};
use crate::estimation::Estimator;
use crate::kinematics::{Arm, ArmData};
use crate::pcc::PccArm;
use crate::so3::Pose;

use super::limits::{MAX_COLUMNS, SegmentLimits};

/// What the controller step needs of a kinematic model with configuration vector `q`.
pub(super) trait ControlKinematics {
    /// `q` from the measured frames `{S0..Sn}` (rejecting non-finite estimates), then the 6×dof
    /// tip Jacobian at `q` into `data.jacobian` (and the model frames into `data.frames`).
    /// `twisted` is the buffer of a model with unactuated variables (the twist-aware PUJ: its
    /// full 5n configuration); empty otherwise.
    fn estimate_and_jacobian(
        &self,
        frames: &[Pose],
        estimator: &Estimator,
        q: &mut [f64],
        data: &mut ArmData,
        twisted: &mut [f64],
    ) -> Result<()>;

    /// Columns of segment i in `q`: `(first, count)`, count at most [`MAX_COLUMNS`].
    fn segment_columns(&self, i: usize) -> (usize, usize);

    /// A unit direction of segment i's columns that no actuation moves, if the model has one.
    fn idle_direction(&self, _i: usize) -> Option<[f64; MAX_COLUMNS]> {
        None
    }

    /// The changes `(Δθ1, Δθ2, Δ(d1 + d2))` of segment i that the stiffness acts on, for the
    /// step `dq` taken at `q` (linear in `dq`).
    fn actuation_rates(&self, i: usize, q: &[f64], dq: &[f64]) -> [f64; 3];
}

/// The PUJ arm. With the twist (`(d1, θ1, θ2, d2, γ)` per segment) the configuration is
/// estimated in full into `twisted` and the Jacobian's actuated columns are taken at that
/// measured, twisted configuration; `q` is then its actuated part `(d1, θ1, θ2, d2)`.
impl ControlKinematics for Arm {
    #[inline]
    fn estimate_and_jacobian(
        &self,
        frames: &[Pose],
        estimator: &Estimator,
        q: &mut [f64],
        data: &mut ArmData,
        twisted: &mut [f64],
    ) -> Result<()> {
        if self.has_twist() {
            check_len("scratch.twisted", twisted.len(), self.dof())?;
            self.estimate_with(frames, estimator, twisted, None)?;
            check_finite("q (estimated from frames)", twisted)?;
            self.jacobian_actuated(twisted, data)?;
            for (a, t) in q.chunks_exact_mut(4).zip(twisted.chunks_exact(5)) {
                a.copy_from_slice(&t[..4]);
            }
            return Ok(());
        }
        self.estimate_with(frames, estimator, q, None)?;
        check_finite("q (estimated from frames)", q)?;
        self.jacobian(q, data)
    }

    #[inline]
    fn segment_columns(&self, i: usize) -> (usize, usize) {
        (4 * i, 4)
    }

    /// `d1 − d2`: the stiffness acts on `d1 + d2` only.
    fn idle_direction(&self, _i: usize) -> Option<[f64; MAX_COLUMNS]> {
        let h = std::f64::consts::FRAC_1_SQRT_2;
        Some([h, 0.0, 0.0, -h])
    }

    #[inline]
    fn actuation_rates(&self, i: usize, _q: &[f64], dq: &[f64]) -> [f64; 3] {
        let d = &dq[4 * i..4 * i + 4];
        [d[1], d[2], d[0] + d[3]]
    }
}

/// The PCC baseline: `c = (φ, ψ, l)` per segment, the PCC Jacobian, and the PCC rates mapped to
/// `(θ1, θ2, d1 + d2)` rates by linearising the torsion-free bend vector
/// `(θ1, θ2) = ψ (cos φ, −sin φ)`, with the arc length `l` standing in for `d1 + d2`; the same
/// stiffness and actuation as PUJ are then used.
impl ControlKinematics for PccArm {
    #[inline]
    fn estimate_and_jacobian(
        &self,
        frames: &[Pose],
        estimator: &Estimator,
        q: &mut [f64],
        data: &mut ArmData,
        _twisted: &mut [f64],
    ) -> Result<()> {
        self.estimate_into(frames, estimator.orthonormality_tolerance, q)?;
        check_finite("c (PCC fit of frames)", q)?;
        self.jacobian_into(q, &mut data.frames, &mut data.jacobian)
    }

    #[inline]
    fn segment_columns(&self, i: usize) -> (usize, usize) {
        (3 * i, 3)
    }

    #[inline]
    fn actuation_rates(&self, i: usize, q: &[f64], dq: &[f64]) -> [f64; 3] {
        let (phi, psi) = (q[3 * i], q[3 * i + 1]);
        let d = &dq[3 * i..3 * i + 3];
        let (s, co) = phi.sin_cos();
        // (θ1, θ2) = ψ (cos φ, −sin φ), linearised; d1 + d2 ↔ arc length.
        [
            co * d[1] - psi * s * d[0],
            -s * d[1] - psi * co * d[0],
            d[2],
        ]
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
