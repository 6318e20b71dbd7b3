//! `[controller]`: the task-space controller's gains, task, model, stiffness and limits
//! (the algorithm is [`crate::control`]; the law is in `docs/math.md`, "Controller").

use serde::{Deserialize, Serialize};

use super::section::{Section, ValidationContext, satisfies};
use crate::error::{Error, Result};

/// What the controller regulates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Task {
    /// Tip position only (3 task rows).
    #[default]
    Position,
    /// Tip position and orientation (6 task rows).
    Pose,
}

impl Task {
    /// Parses `"position"` or `"pose"`.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "position" => Ok(Self::Position),
            "pose" => Ok(Self::Pose),
            _ => Err(Error::UnknownName {
                argument: "task",
                value: name.to_owned(),
                expected: "\"position\", \"pose\"",
            }),
        }
    }

    /// The name used in config files and from Python.
    pub fn name(self) -> &'static str {
        match self {
            Self::Position => "position",
            Self::Pose => "pose",
        }
    }
}

/// Which kinematic model supplies `q̂` and `J`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ControlModel {
    /// The PUJ model (the paper's controller).
    #[default]
    Puj,
    /// The PCC model (our baseline): `c = (φ, ψ, l)` per segment, PCC Jacobian; the PCC rates
    /// are mapped to the rates `(θ1, θ2, L)` the stiffness acts on by the exact derivative of
    /// the PUJ angles of the same arc (`pcc::to_puj`, in the arm's parametrization), with the
    /// arc length `l` for `L`; then the same stiffness and actuation are used.
    Pcc,
}

impl ControlModel {
    /// Parses `"puj"` or `"pcc"`.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "puj" => Ok(Self::Puj),
            "pcc" => Ok(Self::Pcc),
            _ => Err(Error::UnknownName {
                argument: "model",
                value: name.to_owned(),
                expected: "\"puj\", \"pcc\"",
            }),
        }
    }

    /// The name used in config files and from Python.
    pub fn name(self) -> &'static str {
        match self {
            Self::Puj => "puj",
            Self::Pcc => "pcc",
        }
    }
}

/// Per-segment stiffness `(k_θ1, k_θ2, k_d)` in (N·m/rad, N·m/rad, N/m), `k_d` acting on the
/// segment's arc length (`docs/math.md`, Controller): one triple for every segment or one
/// triple per segment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Stiffness {
    All([f64; 3]),
    Each(Vec<[f64; 3]>),
}

/// Bending stiffness of one paper segment, `EI / L` with `EI = E w⁴/12 = 1e6 · 0.1⁴ / 12 ≈
/// 8.33 N·m²` and `L = 0.15 m` (N·m/rad).
pub const PAPER_BENDING_STIFFNESS: f64 = 1.0e6 * 1.0e-4 / 12.0 / 0.15;
/// Axial stiffness of one paper segment, `EA / L = 1e6 · 0.01 / 0.15` (N/m).
pub const PAPER_AXIAL_STIFFNESS: f64 = 1.0e6 * 1.0e-2 / 0.15;

/// `[controller]`: the task-space controller. Defaults are plausible for the paper's arm
/// (4 × 0.15 m, 0.10 m square section, E = 1 MPa, chambers 5e-3 m² at 0.025 m, 2.5 bar) and
/// untuned against the simulator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// Nominal control rate (Hz); the paper runs at 20 Hz. The step itself uses the measured
    /// `dt`; the rate is for runners and for `dt` sanity (default 20).
    pub rate_hz: f64,
    /// Proportional gain (1/s): the error decays like `exp(−kp t)` on an ideal static plant.
    /// Default 0.8: on the simulated paper arm (first bending mode ≈ 1.4 Hz, damping ratio
    /// 0.05) at 20 Hz this settled to 10 % in ≈ 4 s with < 1 mm steady error (0 and 0.5 kg
    /// tip loads, 3 random targets); kp = 1 already rang at ≈ 2 mm and kp = 2 diverged. The
    /// lightly damped first mode, not the kinematics, limits the gain.
    pub kp: f64,
    /// Integral gain (1/s²) on `∫e dt` (default 0: the accumulated τ already integrates).
    pub ki: f64,
    /// Derivative gain (dimensionless) on `ė` (default 0). In the accumulated form `kd` acts
    /// as a direct (proportional) path from `e` to `τ` with loop gain ≈ `kd` at every
    /// frequency, so it excites the arm's resonance: keep it ≲ 0.05 on a lightly damped arm.
    pub kd: f64,
    /// `"position"` (default) or `"pose"`.
    pub task: Task,
    /// Weight of the orientation rows relative to the position rows (m/rad): an orientation
    /// error of 1 rad counts like a position error of this many metres (default 0.3, half the
    /// paper arm's length; much smaller values make the orientation rows look singular to the
    /// damped least squares and slow the orientation down).
    pub orientation_weight: f64,
    /// `(k_θ1, k_θ2, k_d)` per segment (N·m/rad, N·m/rad, N/m); default
    /// `[EI/L, EI/L, EA/L] ≈ [55.6, 55.6, 6.67e4]` for the paper segment.
    pub stiffness: Stiffness,
    /// Largest damping λ of the damped least squares (units of J; default 0.02).
    pub damping: f64,
    /// Smallest singular value of the (weighted) Jacobian below which damping starts
    /// (default 0.05).
    pub singular_threshold: f64,
    /// Bound on each component of `∫e dt` (m·s for position, rad·s for orientation;
    /// default 0.05).
    pub integral_limit: f64,
    /// Largest change of a chamber pressure per second (Pa/s; default 5e5, the full 2.5 bar in
    /// half a second).
    pub max_pressure_rate_pa_s: f64,
    /// `"puj"` (default) or `"pcc"` (the baseline).
    pub model: ControlModel,
    /// Effort relaxation (1/s; default 1): the rate at which the actuation the task leaves
    /// free relaxes toward zero, in the exact null space of the task rows. The arm has more
    /// joints than task rows; without it whatever the free directions accumulate stays, and the
    /// arm drifts into costlier shapes lap after lap. With it, the configuration a target is
    /// held in is the least-effort one the task allows. 0 turns it off.
    /// `docs/math.md`, Controller step 4.
    pub effort_relaxation: f64,
    /// How old a measurement is when the tick starts (s; default 0.01): the motion capture's
    /// latency. With [`ControllerConfig::actuation_lag_s`] and the period it sets how far ahead
    /// the configuration is predicted (`docs/math.md`, Controller step 1).
    pub measurement_latency_s: f64,
    /// How long a command takes to act (s; default 0.05): the valves' time constant.
    pub actuation_lag_s: f64,
    /// Whether the model counts the axial force of the bending pressures (default true): the
    /// chambers push `F = s Σp`, while eq. (7)'s `F_z` counts the common mode only, so with
    /// `false` every bend also stretches the arm unmodelled (the paper's eq. (7) as printed).
    /// With it the feed-forward is right (half the tracking error on the held-out paths); on
    /// targets that need large bends against the arm's own lengthening it can stall where the
    /// printed form pushes through (`docs/math.md`, "Actuation").
    pub axial_coupling: bool,
    /// Whether the target velocity is timed to the loop's delays (default true; `docs/math.md`,
    /// Controller step 3): the error is taken against where the reference was when the frames
    /// were taken (`measurement_latency_s` ago), and the feed-forward is the reference's
    /// velocity when the command acts, `dt/2 + dt/(e^{dt/τ_v} − 1)` ahead (the held command
    /// through the valves' lag `τ_v = actuation_lag_s`), with its acceleration from the
    /// velocities of this tick and the last. `false` is eq. (5) as printed: `ẋ_ref` as given.
    pub feedforward_lead: bool,
    /// The bending stiffness between segments, `c_ij` (N·m/rad; n × n, symmetric, zero
    /// diagonal; default none): a bend rate `Δθ_j` of segment j changes segment i's bending
    /// torque in the same plane by `c_ij Δθ_j`, so each plane's stiffness is
    /// `diag(k_θ) + C` with `k_θ` from [`ControllerConfig::stiffness`]. It is the weight of
    /// the arm coupling its segments once they bend: on the paper arm a bend of every segment
    /// together takes 10–17 % more torque in the upper segments than their own stiffness
    /// says. `puj calibrate` fits it from the same steps as the stiffness (`docs/math.md`,
    /// "Actuation"; `docs/calibration.md`).
    pub bending_coupling: Vec<Vec<f64>>,
    /// The forgetting time (s) of the tip-load estimate (default 30; 0 turns it off). A load
    /// at the tip adds its weight below every bend: the bending stiffness between segments i
    /// and j grows by `m g` times the lever from the later of the two bends to the tip
    /// (`docs/math.md`, "Actuation"). The mass `m` beyond what the calibration counted is
    /// estimated from what the held torques carry beyond `diag(k_θ) + C` at the measured
    /// bends, by least squares over this time, shrunk toward 0 while the arm is nearly
    /// straight (where a tip load bends nothing). Long enough to average over a few motions
    /// (the model's other errors change with the shape); a changed load is the feedback's
    /// meanwhile.
    pub load_estimation_s: f64,
    /// The arm's first bending mode (Hz; default 0: off), where the feed-forward has a notch;
    /// `puj calibrate` finds it in its steps' ringing and writes it (the shipped paper arm:
    /// 1.55 Hz). The default is off because the mode is the arm's own: a notch at another
    /// arm's mode costs instead (`docs/decisions.md`). A reference that carries motion at that
    /// frequency (one recorded from the arm itself rings there; a corner or a start excites
    /// it) would, commanded as a quasi-static velocity, drive the lightly damped mode at
    /// resonance; the notch takes that part out of `ẋ_ref` and leaves it to the feedback. It
    /// sits where the loop rings, the mode moved by `kp` behind the loop's delays, and its
    /// delay at low frequencies is taken back by timing the velocity that much earlier
    /// (`docs/math.md`, Controller step 3). Below half of `rate_hz`.
    pub feedforward_notch_hz: f64,
    /// The notch's width, as the damping ratio of its poles (default 0.2): the band it takes
    /// out is `2 ζ_w f` wide, its delay at low frequencies `≈ 2 ζ_w / (2π f)`.
    pub feedforward_notch_width: f64,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            rate_hz: 20.0,
            kp: 0.8,
            ki: 0.0,
            kd: 0.0,
            task: Task::Position,
            orientation_weight: 0.3,
            stiffness: Stiffness::All([
                PAPER_BENDING_STIFFNESS,
                PAPER_BENDING_STIFFNESS,
                PAPER_AXIAL_STIFFNESS,
            ]),
            damping: 0.02,
            singular_threshold: 0.05,
            integral_limit: 0.05,
            max_pressure_rate_pa_s: 5.0e5,
            model: ControlModel::Puj,
            effort_relaxation: 1.0,
            measurement_latency_s: 0.01,
            actuation_lag_s: 0.05,
            axial_coupling: true,
            feedforward_lead: true,
            bending_coupling: Vec::new(),
            load_estimation_s: 30.0,
            feedforward_notch_hz: 0.0,
            feedforward_notch_width: 0.2,
        }
    }
}

impl ControllerConfig {
    /// The stiffness triple of every segment.
    pub fn stiffness_per_segment(&self, segments: usize) -> Vec<[f64; 3]> {
        match &self.stiffness {
            Stiffness::All(t) => vec![*t; segments],
            Stiffness::Each(v) => v.clone(),
        }
    }
}

impl Section for ControllerConfig {
    /// Checks every value; errors name the key (`controller.kp`, …).
    fn validate(&self, ctx: &ValidationContext) -> Result<()> {
        let segments = ctx.segments;
        satisfies(
            "controller.rate_hz",
            self.rate_hz,
            self.rate_hz > 0.0 && self.rate_hz <= 1.0e5,
            "in (0, 1e5]",
        )?;
        for (key, v) in [
            ("controller.kp", self.kp),
            ("controller.ki", self.ki),
            ("controller.kd", self.kd),
        ] {
            satisfies(key, v, (0.0..=1.0e4).contains(&v), "in [0, 1e4]")?;
        }
        satisfies(
            "controller.orientation_weight",
            self.orientation_weight,
            self.orientation_weight > 0.0 && self.orientation_weight <= 1.0e3,
            "in (0, 1e3]",
        )?;
        let check_triple = |key: String, t: &[f64; 3]| -> Result<()> {
            for (k, v) in t.iter().enumerate() {
                satisfies(
                    &format!("{key}[{k}]"),
                    *v,
                    *v > 0.0 && *v <= 1.0e12,
                    "a finite stiffness in (0, 1e12]",
                )?;
            }
            Ok(())
        };
        match &self.stiffness {
            Stiffness::All(t) => check_triple("controller.stiffness".into(), t)?,
            Stiffness::Each(v) => {
                if v.len() != segments {
                    return Err(Error::Config(format!(
                        "controller.stiffness has {} triples but arm.segments = {segments} \
                         (give one [k_θ1, k_θ2, k_d] triple, or one per segment)",
                        v.len()
                    )));
                }
                for (i, t) in v.iter().enumerate() {
                    check_triple(format!("controller.stiffness[{i}]"), t)?;
                }
            }
        }
        satisfies(
            "controller.damping",
            self.damping,
            self.damping >= 0.0,
            "finite and ≥ 0",
        )?;
        satisfies(
            "controller.singular_threshold",
            self.singular_threshold,
            self.singular_threshold >= 0.0,
            "finite and ≥ 0",
        )?;
        satisfies(
            "controller.integral_limit",
            self.integral_limit,
            self.integral_limit >= 0.0,
            "finite and ≥ 0",
        )?;
        satisfies(
            "controller.max_pressure_rate_pa_s",
            self.max_pressure_rate_pa_s,
            self.max_pressure_rate_pa_s > 0.0,
            "a finite number > 0",
        )?;
        satisfies(
            "controller.effort_relaxation",
            self.effort_relaxation,
            (0.0..=100.0).contains(&self.effort_relaxation),
            "in [0, 100] (1/s)",
        )?;
        for (key, v) in [
            (
                "controller.measurement_latency_s",
                self.measurement_latency_s,
            ),
            ("controller.actuation_lag_s", self.actuation_lag_s),
        ] {
            satisfies(key, v, (0.0..=1.0).contains(&v), "in [0, 1] (s)")?;
        }
        satisfies(
            "controller.load_estimation_s",
            self.load_estimation_s,
            (0.0..=1.0e3).contains(&self.load_estimation_s),
            "in [0, 1e3] (s; 0: off)",
        )?;
        satisfies(
            "controller.feedforward_notch_hz",
            self.feedforward_notch_hz,
            self.feedforward_notch_hz >= 0.0 && self.feedforward_notch_hz < 0.5 * self.rate_hz,
            "0 (off) or a frequency below half of controller.rate_hz (Hz)",
        )?;
        satisfies(
            "controller.feedforward_notch_width",
            self.feedforward_notch_width,
            (0.01..=2.0).contains(&self.feedforward_notch_width),
            "in [0.01, 2]",
        )?;
        self.validate_coupling(segments)
    }
}

impl ControllerConfig {
    /// `controller.bending_coupling`: none, or n rows of n finite values, symmetric, with a
    /// zero diagonal, that leave each bending plane's `diag(k_θ) + C` positive definite.
    fn validate_coupling(&self, segments: usize) -> Result<()> {
        let c = &self.bending_coupling;
        if c.is_empty() {
            return Ok(());
        }
        let key = "controller.bending_coupling";
        if c.len() != segments {
            return Err(Error::Config(format!(
                "{key} has {} rows but arm.segments = {segments} (give n rows of n values, or none)",
                c.len()
            )));
        }
        if let Some((i, row)) = c.iter().enumerate().find(|(_, r)| r.len() != segments) {
            return Err(Error::Config(format!(
                "{key}[{i}] has {} values but arm.segments = {segments}",
                row.len()
            )));
        }
        for (i, row) in c.iter().enumerate() {
            for (j, &v) in row.iter().enumerate() {
                let name = format!("{key}[{i}][{j}]");
                satisfies(
                    &name,
                    v,
                    v.abs() <= 1.0e12,
                    "a finite stiffness in [-1e12, 1e12]",
                )?;
                if i == j && v != 0.0 {
                    return Err(Error::Config(format!(
                        "{name} = {v} must be 0: a segment's own bending stiffness is in \
                         controller.stiffness"
                    )));
                }
                let w = c[j][i];
                if (v - w).abs() > 1e-6 * v.abs().max(w.abs()) {
                    return Err(Error::Config(format!(
                        "{name} = {v} but {key}[{j}][{i}] = {w}: the coupling must be symmetric"
                    )));
                }
            }
        }
        let k = self.stiffness_per_segment(segments);
        for (plane, name) in ["θ1", "θ2"].iter().enumerate() {
            let m = nalgebra::DMatrix::from_fn(segments, segments, |i, j| {
                if i == j { k[i][plane] } else { c[i][j] }
            });
            if m.cholesky().is_none() {
                return Err(Error::Config(format!(
                    "{key} with controller.stiffness is not positive definite in the bending \
                     plane of {name}: a bend would take no torque"
                )));
            }
        }
        Ok(())
    }
}
