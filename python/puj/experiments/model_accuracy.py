"""Model-accuracy study (paper §V-A, Figs. 6 and 7) on the simulated arm.

Every case produces segment frames from the Cosserat-rod simulator; each model is fitted to the
frames and run forward, and its tip is compared with the measured tip:

* ``puj_paper``         paper parametrization, the paper's eq. (3) estimator;
* ``puj_paper_robust``  paper parametrization, the robust estimator;
* ``puj_torsion_free``  torsion-free parametrization, robust estimator;
* ``pcc``               piecewise constant curvature.

Cases: ``planar`` (no gravity, no load, pressure step in one plane, dynamic), ``gravity_load``
(the same with gravity and 500 g at the tip), ``helical`` (every segment bends in another,
oblique direction; gravity and 500 g), ``ramp_x0`` (quasi-static ramp 0 → max pressure bending on
the plane x = 0 with 500 g, exact frames) and ``ramp_x0_mocap`` (the same frames as a
motion-capture system sees them: pivot offsets and marker noise).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import puj
from puj.mocap import SimulatedMocap

from ._common import (
    F64,
    Timer,
    markdown_table,
    prepare,
    progress,
    tip_errors,
    write_csv,
    write_json,
)

MODELS = ("puj_paper", "puj_paper_robust", "puj_torsion_free", "pcc")
DYNAMIC_CASES = ("planar", "gravity_load", "helical")
CASES = (*DYNAMIC_CASES, "ramp_x0", "ramp_x0_mocap")
TIP_MASS_KG = 0.5
BAR = 1e5

#: The paper's ratios of PCC's to PUJ's maximum error on the real robot (Fig. 7 text, abstract).
PAPER_RATIOS = {
    "text_fig7": {"position": 3.7, "orientation": 4.6},
    "abstract": {"position": 6.7, "orientation": 4.6},
}


@dataclass(frozen=True)
class Settings:
    duration_s: float
    sample_period_s: float
    ramp_levels: int
    pivot_offset_m: float = 0.01
    marker_noise_m: float = 0.5e-3
    seed: int = 7
    #: Straight-segment gate of the estimators for exact (noise-free) frames. The configured
    #: ε (the paper's 0.05 rad) guards against measurement noise; exact frames need none, and
    #: with it every planar sample whose bend is below ε would carry the error of an imposed
    #: d1 = d2. The mocap case uses the configured ε.
    exact_epsilon_rad: float = 1e-6

    @staticmethod
    def for_run(quick: bool) -> Settings:
        if quick:
            return Settings(duration_s=2.0, sample_period_s=0.04, ramp_levels=6)
        return Settings(duration_s=5.0, sample_period_s=0.005, ramp_levels=51)


def step_pressures(case: str, n: int, p_max: float) -> F64:
    """Chamber pressures (n, 4) in Pa, order p1..p4 (docs/conventions.md), for a dynamic case."""
    p = np.zeros((n, 4))
    if case in ("planar", "gravity_load"):
        # First column (p1, p3): every segment bends toward +x, in the plane y = 0.
        levels = np.linspace(0.6, 0.3, n) * p_max
        p[:, 0] = levels
        p[:, 2] = levels
    elif case == "helical":
        # One chamber per segment, turning from segment to segment: oblique bends (φ = ±45°,
        # ±135°), each in another direction, with moments close to the planar case's.
        order = [0, 1, 3, 2]
        levels = np.linspace(1.0, 0.5, n) * p_max
        for i in range(n):
            p[i, order[i % 4]] = levels[i]
    else:
        raise ValueError(f"case: unknown dynamic case {case!r}")
    return p


def ramp_pressures(level: float, n: int) -> F64:
    """First row (p1, p2) at ``level`` Pa: bending about x, on the plane x = 0."""
    p = np.zeros((n, 4))
    p[:, 0] = level
    p[:, 1] = level
    return p


class Models:
    """The four fitted models, evaluated on batches of measured frames (S, n+1, 4, 4)."""

    def __init__(self, config: puj.Config) -> None:
        self.paper = puj.Arm(config, parametrization="paper")
        self.torsion_free = puj.Arm(config, parametrization="torsion_free")
        self.pcc = puj.PccArm(config)

    def tips(self, frames: F64, epsilon_rad: float | None = None) -> dict[str, F64]:
        base = frames[:, 0]
        out: dict[str, F64] = {}
        for name, arm, method in (
            ("puj_paper", self.paper, "paper"),
            ("puj_paper_robust", self.paper, "robust"),
            ("puj_torsion_free", self.torsion_free, "robust"),
        ):
            q = arm.estimate(frames, method, epsilon_rad=epsilon_rad)
            out[name] = base @ arm.tip(q)
        pcc_tips = np.stack([self.pcc.forward(self.pcc.estimate(f))[-1] for f in frames])
        out["pcc"] = base @ pcc_tips
        return out


def evaluate(
    models: Models, frames: F64, epsilon_rad: float | None = None
) -> dict[str, tuple[F64, F64]]:
    """Position and orientation error series per model."""
    measured_tip = frames[:, -1]
    tips = models.tips(frames, epsilon_rad)
    return {name: tip_errors(measured_tip, tip) for name, tip in tips.items()}


def simulate_dynamic(config: puj.Config, case: str, s: Settings) -> tuple[F64, F64]:
    """Sample times (S,) and true segment frames (S, n+1, 4, 4) through the step response."""
    from puj.sim import SoftArmSim

    sim = SoftArmSim(config)
    n = config.segments
    p_max = config.max_pressure_pa
    loaded = case != "planar"
    gravity = None if loaded else (0.0, 0.0, 0.0)
    mass = TIP_MASS_KG if loaded else 0.0
    rest = sim.solve_static(None, tip_mass=mass, gravity=gravity)
    if not rest.converged:
        raise RuntimeError(f"{case}: rest state did not converge (residual {rest.residual:.2e})")
    sim.reset(rest)
    sim.set_loads(tip_mass=mass, gravity=gravity if gravity is not None else config.gravity_m_s2)
    sim.set_pressures(step_pressures(case, n, p_max))
    count = int(round(s.duration_s / s.sample_period_s)) + 1
    times = np.empty(count)
    frames = np.empty((count, n + 1, 4, 4))
    for k in progress(range(count), count, f"{case:>13}"):
        if k:
            sim.step(s.sample_period_s)
        times[k] = sim.time
        frames[k] = sim.frames()
    return times, frames


def simulate_ramp(config: puj.Config, s: Settings) -> tuple[F64, F64]:
    """Pressure levels (S,) in Pa and static frames (S, n+1, 4, 4) of the x = 0 ramp."""
    from puj.sim import SoftArmSim

    sim = SoftArmSim(config)
    n = config.segments
    p_max = config.max_pressure_pa
    levels = np.linspace(0.0, p_max, s.ramp_levels)
    frames = np.empty((len(levels), n + 1, 4, 4))
    for k in progress(range(len(levels)), len(levels), "      ramp_x0"):
        state = sim.solve_static(ramp_pressures(levels[k], n), tip_mass=TIP_MASS_KG)
        if not state.converged:
            raise RuntimeError(
                f"ramp_x0: static solve at {levels[k] / BAR:.2f} bar did not converge "
                f"(residual {state.residual:.2e})"
            )
        frames[k] = state.frames
    return levels, frames


def assumption_diagnostics(
    models: Models, frames: F64, epsilon_rad: float | None
) -> dict[str, float]:
    """How far the frames are from PUJ's assumptions: the largest twist about a segment's tip
    axis and the largest position residual of one segment (torsion-free fit)."""
    _, d = models.torsion_free.estimate(frames, epsilon_rad=epsilon_rad, return_diagnostics=True)
    return {
        "max_twist_rad": float(np.abs(d["twist_rad"]).max()),
        "max_segment_position_residual_m": float(d["position_residual_m"].max()),
    }


def summarize(errors: dict[str, tuple[F64, F64]]) -> dict[str, dict[str, float]]:
    return {
        name: {
            "max_position_error_m": float(pos.max()),
            "rmse_position_m": float(np.sqrt(np.mean(pos**2))),
            "max_orientation_error_rad": float(ang.max()),
        }
        for name, (pos, ang) in errors.items()
    }


def run(out: Path, quick: bool = False, config: Path | None = None) -> dict[str, Any]:
    """Runs every case, writes the outputs under ``out`` and returns the summary."""
    out = prepare(out)
    cfg = puj.Config.load(config) if config else puj.Config.paper_arm()
    s = Settings.for_run(quick)
    models = Models(cfg)
    timer = Timer()
    series: dict[str, tuple[str, F64, dict[str, tuple[F64, F64]]]] = {}
    diagnostics: dict[str, dict[str, float]] = {}

    for case in DYNAMIC_CASES:
        times, frames = simulate_dynamic(cfg, case, s)
        series[case] = ("time_s", times, evaluate(models, frames, s.exact_epsilon_rad))
        diagnostics[case] = assumption_diagnostics(models, frames, s.exact_epsilon_rad)
        if case == "planar":
            # The same frames with the configured (noise-guard) ε, for the report.
            planar_paper_eps = summarize(evaluate(models, frames))

    levels, frames = simulate_ramp(cfg, s)
    series["ramp_x0"] = ("pressure_pa", levels, evaluate(models, frames, s.exact_epsilon_rad))
    diagnostics["ramp_x0"] = assumption_diagnostics(models, frames, s.exact_epsilon_rad)
    mocap = SimulatedMocap(pivot_offset_m=s.pivot_offset_m, noise_m=s.marker_noise_m, seed=s.seed)
    measured = np.stack([mocap.measure(f) for f in frames])
    series["ramp_x0_mocap"] = ("pressure_pa", levels, evaluate(models, measured))
    diagnostics["ramp_x0_mocap"] = assumption_diagnostics(models, measured, None)

    for case, (xname, x, errs) in series.items():
        header = [xname]
        cols: list[F64] = [x]
        for m in MODELS:
            header += [f"{m}_position_error_m", f"{m}_orientation_error_rad"]
            cols += [errs[m][0], errs[m][1]]
        write_csv(out / f"{case}.csv", header, cols)

    summary: dict[str, Any] = {
        "cases": {case: summarize(errs) for case, (_, _, errs) in series.items()},
        "settings": {
            "quick": quick,
            "duration_s": s.duration_s,
            "sample_period_s": s.sample_period_s,
            "ramp_levels": s.ramp_levels,
            "tip_mass_kg": TIP_MASS_KG,
            "mocap_pivot_offset_m": s.pivot_offset_m,
            "mocap_marker_noise_m": s.marker_noise_m,
            "exact_frames_epsilon_rad": s.exact_epsilon_rad,
        },
        "planar_with_configured_epsilon": planar_paper_eps,
        "assumptions": diagnostics,
        "ratios_pcc_over_puj": _ratios(series),
        "paper_ratios": PAPER_RATIOS,
        "wall_time_s": timer.elapsed(),
    }
    write_json(out / "summary.json", summary)
    _plots(out, series)
    (out / "report.md").write_text(_report(summary))
    return summary


def _ratios(series: dict[str, tuple[str, F64, dict[str, tuple[F64, F64]]]]) -> dict[str, Any]:
    """PCC's maximum error over each PUJ model's, per case (the paper's 3.7× / 4.6×)."""
    out: dict[str, Any] = {}
    for case, (_, _, errs) in series.items():
        pcc_pos, pcc_ang = errs["pcc"][0].max(), errs["pcc"][1].max()
        out[case] = {
            m: {
                "position": float(pcc_pos / max(errs[m][0].max(), 1e-300)),
                "orientation": float(pcc_ang / max(errs[m][1].max(), 1e-300)),
            }
            for m in MODELS
            if m != "pcc"
        }
    return out


def _plots(out: Path, series: dict[str, tuple[str, F64, dict[str, tuple[F64, F64]]]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colors = {
        "puj_paper": "tab:green",
        "puj_paper_robust": "tab:olive",
        "puj_torsion_free": "tab:blue",
        "pcc": "tab:orange",
    }
    # Fig. 6 style: tip position error against time, one panel per dynamic case.
    fig, axes = plt.subplots(1, 3, figsize=(14, 4), sharey=False)
    for ax, case in zip(axes, DYNAMIC_CASES, strict=True):
        _, t, errs = series[case]
        for m in MODELS:
            # Exact fits are drawn at the floor of the log axis.
            ax.plot(t, np.maximum(errs[m][0] * 1e3, 1e-13), label=m, color=colors[m], lw=1.4)
        ax.set_title(case)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("tip position error (mm)")
        ax.set_yscale("log")
        ax.set_ylim(1e-13, 1e3)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("Tip position error of the fitted models through a pressure step (cf. Fig. 6)")
    fig.tight_layout()
    fig.savefig(out / "fig6_position_error.png", dpi=120)
    plt.close(fig)

    # Fig. 7 style: position and orientation error against pressure on the x = 0 ramp.
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    for col, case in enumerate(("ramp_x0", "ramp_x0_mocap")):
        _, p, errs = series[case]
        for m in MODELS:
            axes[0, col].plot(p / BAR, errs[m][0] * 1e3, "o-", ms=3, label=m, color=colors[m])
            axes[1, col].plot(p / BAR, np.degrees(errs[m][1]), "o-", ms=3, label=m, color=colors[m])
        axes[0, col].set_title(
            "exact frames" if case == "ramp_x0" else "as motion capture sees them"
        )
        axes[0, col].set_ylabel("tip position error (mm)")
        axes[1, col].set_ylabel("tip orientation error (deg)")
        axes[1, col].set_xlabel("pressure (bar)")
        for r in range(2):
            axes[r, col].grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("Bending on the plane x = 0 with 500 g at the tip (cf. Fig. 7)")
    fig.tight_layout()
    fig.savefig(out / "fig7_ramp_error.png", dpi=120)
    plt.close(fig)


def _report(summary: dict[str, Any]) -> str:
    c = summary["cases"]
    rows = []
    for case, per_model in c.items():
        for m, e in per_model.items():
            rows.append(
                [
                    case,
                    m,
                    f"{e['max_position_error_m'] * 1e3:.3g}",
                    f"{e['rmse_position_m'] * 1e3:.3g}",
                    f"{np.degrees(e['max_orientation_error_rad']):.3g}",
                ]
            )
    table = markdown_table(
        ["case", "model", "max position error (mm)", "RMSE (mm)", "max orientation error (deg)"],
        rows,
    )
    ratio_rows = []
    for case, per_model in summary["ratios_pcc_over_puj"].items():
        for m, r in per_model.items():
            ratio_rows.append([case, m, f"{r['position']:.3g}", f"{r['orientation']:.3g}"])
    ratios = markdown_table(
        ["case", "PUJ model", "PCC/PUJ max position", "PCC/PUJ max orientation"], ratio_rows
    )
    st = summary["settings"]
    a = summary["assumptions"]
    exact = max(
        c[k][m]["max_position_error_m"]
        for k in ("planar", "gravity_load", "ramp_x0")
        for m in MODELS
        if m != "pcc"
    )
    pcc_planar = {
        k: c[k]["pcc"]["max_position_error_m"] * 1e3 for k in ("planar", "gravity_load", "ramp_x0")
    }
    mocap = c["ramp_x0_mocap"]
    r_mocap = summary["ratios_pcc_over_puj"]["ramp_x0_mocap"]
    eps = summary["planar_with_configured_epsilon"]["puj_paper_robust"]["max_position_error_m"]
    hel = c["helical"]
    return f"""# Model accuracy: PUJ vs PCC on the simulated arm

Run: `puj experiment model-accuracy{" --quick" if st["quick"] else ""}`; dynamic cases
{st["duration_s"]} s sampled every {st["sample_period_s"]} s, ramp with {st["ramp_levels"]}
levels, tip mass {st["tip_mass_kg"]} kg; motion capture with a pivot offset of
{st["mocap_pivot_offset_m"] * 1e3:g} mm and {st["mocap_marker_noise_m"] * 1e3:g} mm marker noise.
Each model is fitted to the simulated segment frames and run forward; errors are of the tip.

{table}

## PCC's maximum error over PUJ's

{ratios}

## Reading the numbers against the paper

* **Planar cases** (`planar`, `gravity_load`, `ramp_x0`): every PUJ variant reproduces the tip
  to {exact:.1e} m at worst (the paper: RMSE < 1e-12), through the transient, under gravity and
  with 500 g, while PCC is off by up to {pcc_planar["planar"]:.1f} /
  {pcc_planar["gravity_load"]:.1f}
  / {pcc_planar["ramp_x0"]:.1f} mm. The segment frames are planar and untwisted, so they lie in
  PUJ's state space whatever the curvature profile. For noise-free frames the straight-segment
  gate of the estimators is {st["exact_frames_epsilon_rad"]:g} rad; with the configured ε
  (the paper's 0.05 rad, a guard against measurement noise) the planar case has a PUJ error of
  up to {eps * 1e3:.2f} mm, at the samples right after the step where a segment's bend is still
  below ε and `d1 = d2` is imposed.
* **Motion capture** (`ramp_x0_mocap`, the Fig. 7 analogue): PCC's maximum position error is
  {r_mocap["puj_paper"]["position"]:.2f}× the paper-PUJ's
  ({mocap["pcc"]["max_position_error_m"] * 1e3:.1f}
  vs {mocap["puj_paper"]["max_position_error_m"] * 1e3:.1f} mm) and its orientation error
  {r_mocap["puj_paper"]["orientation"]:.2f}× — the paper reports 3.7× / 4.6× in the text of
  Fig. 7 and 6.7× / 4.6× in its abstract, on the real robot. Our PUJ error here
  ({mocap["puj_paper"]["max_position_error_m"] / 0.6 * 100:.1f} % of the 0.6 m arm; the paper:
  3 %) comes from the pivot offset and marker noise, which every model inherits; PCC adds only
  the {pcc_planar["ramp_x0"]:.1f} mm its constant-curvature assumption costs on this arm, so the
  ratio is smaller than on the paper's robot. PCC and the torsion-free PUJ have *identical* tip
  axes by construction (both turn each segment by the rotation that maps its base axis onto its
  measured tip axis), so their orientation ratio is exactly 1; the paper parametrization with
  eq. (3) drops the ZYX angle α and loses tip direction when the measured frames are twisted.
* **Helical** (oblique bends, gravity, 500 g): torsion dominates. The twist about a segment's
  tip axis reaches {np.degrees(a["helical"]["max_twist_rad"]):.0f}° in the transient (a few
  degrees at rest), and neither model has a torsion variable, so the robust PUJ
  ({hel["puj_paper_robust"]["rmse_position_m"] * 1e3:.1f} mm RMSE) and PCC
  ({hel["pcc"]["rmse_position_m"] * 1e3:.1f} mm) are close; the paper's eq. (3)
  ({hel["puj_paper"]["rmse_position_m"] * 1e3:.1f} mm) does worse because its ZYX angles do not
  reproduce the tip axes of twisted frames. The paper found PUJ clearly better than PCC here; on
  our isotropic rod (GJ/EI = 0.56 for the square section, ν = 0.5) the twist is larger than on
  the paper's honeycomb arm, which its Assumption 2 relies on.
"""
