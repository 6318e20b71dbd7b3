"""Model-accuracy study (paper §V-A, Figs. 6 and 7) on the simulated arm.

Every case produces segment frames from the Cosserat-rod simulator; each model is fitted to the
frames and run forward, and its tip is compared with the measured tip:

* ``puj_paper``              paper parametrization, the paper's eq. (3) with its ε gate;
* ``puj_paper_regularized``  paper parametrization, the default (gate-free) estimator;
* ``puj_torsion_free``       torsion-free parametrization, default estimator;
* ``puj_twist``              torsion-free with the unactuated twist γ per segment;
* ``pcc``                    piecewise constant curvature.

Cases: ``planar`` (no gravity, no load, pressure step in one plane, dynamic), ``gravity_load``
(the same with gravity and 500 g at the tip), ``helical`` (the paper's: every segment bends in
another, oblique direction with p1 + p4 = p2 + p3, pressures eased in; gravity and 500 g),
``helical_step`` (one chamber per segment, stepped from rest: strong transient torsion),
``ramp_x0`` (quasi-static ramp 0 → max pressure bending on the plane x = 0 with 500 g, exact
frames) and ``ramp_x0_mocap`` (the same frames as a motion-capture system sees them: pivot offsets
and marker noise).

Sweeps written to the report: the estimators under marker noise, the helical gap against the
torsional stiffness GJ/EI, and PCC's / PUJ's motion-capture error against load, stiffness and
pivot offset (the paper's Fig. 7 ratio).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import puj
from puj.sim.mocap import SimulatedMocap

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

MODELS = ("puj_paper", "puj_paper_regularized", "puj_torsion_free", "puj_twist", "pcc")
DYNAMIC_CASES = ("planar", "gravity_load", "helical", "helical_step")
CASES = (*DYNAMIC_CASES, "ramp_x0", "ramp_x0_mocap")
TIP_MASS_KG = 0.5
BAR = 1e5
#: Lateral noise of a segment's measured translation per unit marker noise with the simulated
#: motion capture (four markers on a 50 mm circle, 0.15 m segments): the base frame's rotation
#: noise times the segment length dominates; measured over the seeds of the noise sweep.
LATERAL_NOISE_PER_MARKER_NOISE = 2.7
#: The helical pressures are eased in over this fraction of the run (0: a step).
HELICAL_EASE_FRACTION = 0.5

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
    #: Marker noise levels of the estimator sweep (m) and seeds per level.
    noise_levels_m: tuple[float, ...] = (0.1e-3, 0.2e-3, 0.5e-3, 1e-3, 2e-3)
    noise_seeds: int = 8
    #: GJ/EI of the torsion sweep (0.5625 is the isotropic square rod of ν = 0.5).
    torsion_ratios: tuple[float, ...] = (0.5625, 1.0, 2.0, 5.0, 10.0, 30.0)
    #: Fig. 7 sweep: tip loads (kg), Young's moduli (Pa), pivot offsets (m).
    sweep_loads_kg: tuple[float, ...] = (0.0, 0.25, 0.5, 1.0, 1.5, 2.0)
    sweep_moduli_pa: tuple[float, ...] = (0.25e6, 0.5e6, 1e6, 2e6)
    sweep_offsets_m: tuple[float, ...] = (0.0, 0.002, 0.005, 0.01, 0.02)

    @staticmethod
    def for_run(quick: bool) -> Settings:
        if quick:
            return Settings(
                duration_s=2.0,
                sample_period_s=0.04,
                ramp_levels=6,
                noise_levels_m=(0.1e-3, 2e-3),
                noise_seeds=2,
                torsion_ratios=(0.5625, 10.0),
                sweep_loads_kg=(0.0, 1.0),
                sweep_moduli_pa=(0.5e6,),
                sweep_offsets_m=(0.0,),
            )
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
        # The paper's helical state: every segment bends obliquely (both bending components),
        # each in another direction (φ = 22.5° + 45°·i, a turning bend plane), through eq. (6),
        # so p1 + p4 = p2 + p3; |p_y| + |p_x| from 0.8 to 0.4 p_max.
        spans = np.linspace(0.8, 0.4, n) * p_max
        for i in range(n):
            phi = np.radians(22.5 + 45.0 * i)
            c, sn = np.cos(phi), np.sin(phi)
            k = spans[i] / (abs(c) + abs(sn))
            p[i] = puj.chambers_from_components(k * c, k * sn)
    elif case == "helical_step":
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
    """The fitted models, evaluated on batches of measured frames (S, n+1, 4, 4)."""

    def __init__(self, config: puj.Config) -> None:
        self.paper = puj.Arm(config, parametrization="paper")
        self.torsion_free = puj.Arm(config, parametrization="torsion_free")
        self.twist = puj.Arm(config, parametrization="torsion_free", twist=True)
        self.pcc = puj.PccArm(config)

    def tips(self, frames: F64, position_noise_m: float = 0.0) -> dict[str, F64]:
        """Model tips; ``position_noise_m`` is the frames' expected noise (0: exact frames)."""
        base = frames[:, 0]
        out: dict[str, F64] = {}
        for name, arm, method in (
            ("puj_paper", self.paper, "paper"),
            ("puj_paper_regularized", self.paper, "regularized"),
            ("puj_torsion_free", self.torsion_free, "regularized"),
            ("puj_twist", self.twist, "regularized"),
        ):
            q = arm.estimate(frames, method, position_noise_m=position_noise_m)
            out[name] = base @ arm.tip(q)
        pcc_tips = np.stack([self.pcc.forward(self.pcc.estimate(f))[-1] for f in frames])
        out["pcc"] = base @ pcc_tips
        return out


def evaluate(
    models: Models, frames: F64, position_noise_m: float = 0.0
) -> dict[str, tuple[F64, F64]]:
    """Position and orientation error series per model."""
    measured_tip = frames[:, -1]
    tips = models.tips(frames, position_noise_m)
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
    target = step_pressures(case, n, p_max)
    # The paper's helical case is eased in over half the run (a smooth ramp, then a hold);
    # every other case is a step.
    ease_s = HELICAL_EASE_FRACTION * s.duration_s if case == "helical" else 0.0
    sim.set_pressures(target if ease_s == 0.0 else 0.0 * target)
    count = int(round(s.duration_s / s.sample_period_s)) + 1
    times = np.empty(count)
    frames = np.empty((count, n + 1, 4, 4))
    for k in progress(range(count), count, f"{case:>13}"):
        if k:
            if ease_s > 0.0:
                x = min(1.0, (sim.time + s.sample_period_s) / ease_s)
                sim.set_pressures(target * 0.5 * (1.0 - np.cos(np.pi * x)))
            sim.step(s.sample_period_s)
        times[k] = sim.time
        frames[k] = sim.frames()
    return times, frames


def simulate_ramp(config: puj.Config, s: Settings) -> tuple[F64, F64]:
    """Pressure levels (S,) in Pa and static frames (S, n+1, 4, 4) of the x = 0 ramp."""
    p_max = config.max_pressure_pa
    levels = np.linspace(0.0, p_max, s.ramp_levels)
    return levels, simulate_ramp_statics(config, levels, TIP_MASS_KG)


def assumption_diagnostics(
    models: Models, frames: F64, position_noise_m: float = 0.0
) -> dict[str, float]:
    """How far the frames are from PUJ's assumptions: the largest twist about a segment's tip
    axis (over the run and in the last sample) and the largest position residual of one segment
    (torsion-free fit)."""
    _, d = models.torsion_free.estimate(
        frames, position_noise_m=position_noise_m, return_diagnostics=True
    )
    return {
        "max_twist_rad": float(np.abs(d["twist_rad"]).max()),
        "final_max_twist_rad": float(np.abs(d["twist_rad"][-1]).max()),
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


def simulate_ramp_statics(
    config: puj.Config, levels: F64, tip_mass_kg: float, label: str = "      ramp_x0"
) -> F64:
    """Static frames (S, n+1, 4, 4) of the x = 0 ramp at ``levels`` Pa with a tip mass."""
    from puj.sim import SoftArmSim

    sim = SoftArmSim(config)
    n = config.segments
    frames = np.empty((len(levels), n + 1, 4, 4))
    for k in progress(range(len(levels)), len(levels), label):
        state = sim.solve_static(ramp_pressures(levels[k], n), tip_mass=tip_mass_kg)
        if not state.converged:
            raise RuntimeError(
                f"{label.strip()}: static solve at {levels[k] / BAR:.2f} bar did not converge "
                f"(residual {state.residual:.2e})"
            )
        frames[k] = state.frames
    return frames


def noise_sweep(config: puj.Config, frames: F64, s: Settings) -> list[dict[str, float]]:
    """The gated ("robust", ε) and the regularized estimator (σ = the marker noise) on the same
    noisy frames of the loaded planar ramp (no pivot offset), against the true tip."""
    arm = puj.Arm(config, parametrization="paper")
    truth = frames[:, -1]
    # The exact split of the noise-free frames, against which the noisy (d1, d2) are compared.
    q_exact = arm.estimate(frames).reshape(len(frames), -1, 4)
    rows = []
    for sigma in s.noise_levels_m:
        errs: dict[str, list[F64]] = {
            "paper_eq3": [],
            "gated": [],
            "regularized": [],
            "regularized_lateral": [],
        }
        split: dict[str, list[F64]] = {k: [] for k in errs}
        for seed in range(s.noise_seeds):
            mocap = SimulatedMocap(noise_m=sigma, seed=1000 + seed)
            measured = np.stack([mocap.measure(f) for f in frames])
            base = measured[:, 0]
            for name, method, noise in (
                ("paper_eq3", "paper", 0.0),
                ("gated", "robust", 0.0),
                ("regularized", "regularized", sigma),
                ("regularized_lateral", "regularized", LATERAL_NOISE_PER_MARKER_NOISE * sigma),
            ):
                q = arm.estimate(measured, method, position_noise_m=noise)
                errs[name].append(tip_errors(truth, base @ arm.tip(q))[0])
                d = q.reshape(q_exact.shape)[..., [0, 3]] - q_exact[..., [0, 3]]
                split[name].append(d.ravel())
        row: dict[str, float] = {"marker_noise_m": sigma}
        for name, e in errs.items():
            a = np.concatenate(e)
            row[f"{name}_max_m"] = float(a.max())
            row[f"{name}_rmse_m"] = float(np.sqrt(np.mean(a**2)))
            row[f"{name}_split_rmse_m"] = float(np.sqrt(np.mean(np.concatenate(split[name]) ** 2)))
        rows.append(row)
    return rows


def helical_statics(config: puj.Config, models: Models) -> dict[str, float]:
    """The helical pressures held at rest (gravity, 500 g): max tip errors and the twist."""
    from puj.sim import SoftArmSim

    sim = SoftArmSim(config)
    p = step_pressures("helical", config.segments, config.max_pressure_pa)
    state = sim.solve_static(p, tip_mass=TIP_MASS_KG)
    if not state.converged:
        raise RuntimeError(f"helical statics did not converge (residual {state.residual:.2e})")
    frames = state.frames[None]
    errs = evaluate(models, frames)
    out = {f"{m}_position_error_m": float(errs[m][0][0]) for m in MODELS}
    out["max_twist_rad"] = assumption_diagnostics(models, frames)["max_twist_rad"]
    return out


def torsion_sweep(config: puj.Config, s: Settings) -> list[dict[str, float]]:
    """The helical case at rest against the torsional stiffness GJ/EI (via shear_modulus_pa)."""
    e = config.youngs_modulus_pa
    # Square section: J = 0.1406 a⁴ (Saint-Venant), I = a⁴/12, so GJ/EI = 1.6875 G/E.
    per_g = 0.140625 * 12.0 / e
    rows = []
    for ratio in s.torsion_ratios:
        g = ratio / per_g
        cfg = config.merged(f"[material]\nshear_modulus_pa = {g!r}\n")
        row = {"gj_over_ei": ratio, "shear_modulus_pa": g}
        row.update(helical_statics(cfg, Models(cfg)))
        rows.append(row)
    return rows


def ratio_sweep(config: puj.Config, s: Settings) -> list[dict[str, Any]]:
    """PCC's / PUJ's maximum motion-capture error on the x = 0 ramp (the Fig. 7 ratio) against
    tip load, Young's modulus and pivot offset (marker noise as in ``ramp_x0_mocap``)."""
    p_max = config.max_pressure_pa
    levels = np.linspace(0.0, p_max, max(6, s.ramp_levels // 3))
    rows = []
    grid = [(m, 1e6, s.pivot_offset_m) for m in s.sweep_loads_kg]
    grid += [(TIP_MASS_KG, e, s.pivot_offset_m) for e in s.sweep_moduli_pa if e != 1e6]
    grid += [(TIP_MASS_KG, 1e6, o) for o in s.sweep_offsets_m if o != s.pivot_offset_m]
    grid += [(m, e, 0.0) for m in s.sweep_loads_kg[-2:] for e in s.sweep_moduli_pa[:2]]
    for mass, modulus, offset in grid:
        cfg = config.merged(f"[material]\nyoungs_modulus_pa = {modulus!r}\n")
        models = Models(cfg)
        try:
            frames = simulate_ramp_statics(cfg, levels, mass, label="  ratio sweep")
        except RuntimeError as err:
            rows.append(
                {
                    "tip_mass_kg": mass,
                    "youngs_modulus_pa": modulus,
                    "pivot_offset_m": offset,
                    "error": str(err),
                }
            )
            continue
        mocap = SimulatedMocap(pivot_offset_m=offset, noise_m=s.marker_noise_m, seed=s.seed)
        measured = np.stack([mocap.measure(f) for f in frames])
        errs = evaluate(models, measured, s.marker_noise_m)
        exact = evaluate(models, frames)
        pcc_pos, pcc_ang = errs["pcc"][0].max(), errs["pcc"][1].max()
        puj_pos, puj_ang = errs["puj_paper"][0].max(), errs["puj_paper"][1].max()
        twist_pos = errs["puj_twist"][0].max()
        rows.append(
            {
                "tip_mass_kg": mass,
                "youngs_modulus_pa": modulus,
                "pivot_offset_m": offset,
                "pcc_max_position_m": float(pcc_pos),
                "puj_max_position_m": float(puj_pos),
                "ratio_position": float(pcc_pos / puj_pos),
                "ratio_orientation": float(pcc_ang / max(puj_ang, 1e-300)),
                "puj_twist_max_position_m": float(twist_pos),
                "ratio_position_puj_twist": float(pcc_pos / twist_pos),
                "pcc_exact_frames_max_position_m": float(exact["pcc"][0].max()),
            }
        )
    return rows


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
        series[case] = ("time_s", times, evaluate(models, frames))
        diagnostics[case] = assumption_diagnostics(models, frames)

    levels, frames = simulate_ramp(cfg, s)
    series["ramp_x0"] = ("pressure_pa", levels, evaluate(models, frames))
    diagnostics["ramp_x0"] = assumption_diagnostics(models, frames)
    mocap = SimulatedMocap(pivot_offset_m=s.pivot_offset_m, noise_m=s.marker_noise_m, seed=s.seed)
    measured = np.stack([mocap.measure(f) for f in frames])
    series["ramp_x0_mocap"] = ("pressure_pa", levels, evaluate(models, measured, s.marker_noise_m))
    diagnostics["ramp_x0_mocap"] = assumption_diagnostics(models, measured, s.marker_noise_m)

    for case, (xname, x, errs) in series.items():
        header = [xname]
        cols: list[F64] = [x]
        for m in MODELS:
            header += [f"{m}_position_error_m", f"{m}_orientation_error_rad"]
            cols += [errs[m][0], errs[m][1]]
        write_csv(out / f"{case}.csv", header, cols)

    noise = noise_sweep(cfg, frames, s)
    torsion = torsion_sweep(cfg, s)
    ratios = ratio_sweep(cfg, s)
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
        },
        "assumptions": diagnostics,
        "ratios_pcc_over_puj": _ratios(series),
        "paper_ratios": PAPER_RATIOS,
        "noise_sweep": noise,
        "torsion_sweep": torsion,
        "ratio_sweep": ratios,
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
        "puj_paper_regularized": "tab:olive",
        "puj_torsion_free": "tab:blue",
        "puj_twist": "tab:purple",
        "pcc": "tab:orange",
    }
    # Fig. 6 style: tip position error against time, one panel per dynamic case.
    fig, axes = plt.subplots(1, len(DYNAMIC_CASES), figsize=(18, 4), sharey=False)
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


def _mm(v: float) -> str:
    return f"{v * 1e3:.3g}"


def _report(summary: dict[str, Any]) -> str:
    c = summary["cases"]
    rows = []
    for case, per_model in c.items():
        for m, e in per_model.items():
            rows.append(
                [
                    case,
                    m,
                    _mm(e["max_position_error_m"]),
                    _mm(e["rmse_position_m"]),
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
    noise = markdown_table(
        [
            "marker noise (mm)",
            "eq. (3), ε gate: tip max / RMSE (mm)",
            "gated (`robust`): tip max / RMSE",
            "regularized, σ = noise: tip max / RMSE",
            "regularized, σ = 2.7 × noise: tip max / RMSE",
            "(d1, d2) RMSE (mm): eq. (3) / gated / regularized / 2.7×",
        ],
        [
            [
                f"{r['marker_noise_m'] * 1e3:g}",
                f"{_mm(r['paper_eq3_max_m'])} / {_mm(r['paper_eq3_rmse_m'])}",
                f"{_mm(r['gated_max_m'])} / {_mm(r['gated_rmse_m'])}",
                f"{_mm(r['regularized_max_m'])} / {_mm(r['regularized_rmse_m'])}",
                f"{_mm(r['regularized_lateral_max_m'])} / {_mm(r['regularized_lateral_rmse_m'])}",
                f"{_mm(r['paper_eq3_split_rmse_m'])} / {_mm(r['gated_split_rmse_m'])} / "
                f"{_mm(r['regularized_split_rmse_m'])} / "
                f"{_mm(r['regularized_lateral_split_rmse_m'])}",
            ]
            for r in summary["noise_sweep"]
        ],
    )
    torsion = markdown_table(
        ["GJ/EI", "twist (deg)", *(f"{m} (mm)" for m in MODELS), "PCC / puj_twist"],
        [
            [
                f"{r['gj_over_ei']:g}",
                f"{np.degrees(r['max_twist_rad']):.2f}",
                *(_mm(r[f"{m}_position_error_m"]) for m in MODELS),
                f"{r['pcc_position_error_m'] / max(r['puj_twist_position_error_m'], 1e-300):.3g}",
            ]
            for r in summary["torsion_sweep"]
        ],
    )
    sweep_rows = []
    for r in summary["ratio_sweep"]:
        head = [
            f"{r['tip_mass_kg']:g}",
            f"{r['youngs_modulus_pa'] / 1e6:g}",
            f"{r['pivot_offset_m'] * 1e3:g}",
        ]
        if "error" in r:
            sweep_rows.append([*head, "not converged", "", "", "", ""])
            continue
        sweep_rows.append(
            [
                *head,
                _mm(r["pcc_exact_frames_max_position_m"]),
                f"{_mm(r['pcc_max_position_m'])} / {_mm(r['puj_max_position_m'])}",
                f"{r['ratio_position']:.2f}",
                f"{r['ratio_orientation']:.2f}",
                f"{r['ratio_position_puj_twist']:.2f}",
            ]
        )
    fig7 = markdown_table(
        [
            "tip load (kg)",
            "E (MPa)",
            "pivot offset (mm)",
            "PCC error, exact frames (mm)",
            "mocap max error PCC / PUJ (mm)",
            "PCC/PUJ position",
            "PCC/PUJ orientation",
            "PCC/puj_twist position",
        ],
        sweep_rows,
    )
    st = summary["settings"]
    a = summary["assumptions"]
    exact = max(
        c[k][m]["max_position_error_m"]
        for k in ("planar", "gravity_load", "ramp_x0")
        for m in MODELS
        if m not in ("pcc", "puj_paper")
    )
    eq3 = max(c[k]["puj_paper"]["max_position_error_m"] for k in ("planar", "gravity_load"))
    pcc_planar = {
        k: c[k]["pcc"]["max_position_error_m"] * 1e3 for k in ("planar", "gravity_load", "ramp_x0")
    }
    mocap = c["ramp_x0_mocap"]
    r_mocap = summary["ratios_pcc_over_puj"]["ramp_x0_mocap"]
    hel, step = c["helical"], c["helical_step"]
    best_ratio = max(
        (r for r in summary["ratio_sweep"] if "error" not in r),
        key=lambda r: r["ratio_position"],
        default=None,
    )
    best = (
        "no sweep point converged"
        if best_ratio is None
        else (
            f"{best_ratio['ratio_position']:.2f}× at {best_ratio['tip_mass_kg']:g} kg, "
            f"E = {best_ratio['youngs_modulus_pa'] / 1e6:g} MPa, pivot offset "
            f"{best_ratio['pivot_offset_m'] * 1e3:g} mm"
        )
    )
    return f"""# Model accuracy: PUJ vs PCC on the simulated arm

Run: `puj experiment model-accuracy{" --quick" if st["quick"] else ""}`; dynamic cases
{st["duration_s"]} s sampled every {st["sample_period_s"]} s, ramp with {st["ramp_levels"]}
levels, tip mass {st["tip_mass_kg"]} kg; motion capture with a pivot offset of
{st["mocap_pivot_offset_m"] * 1e3:g} mm and {st["mocap_marker_noise_m"] * 1e3:g} mm marker noise.
Each model is fitted to the simulated segment frames and run forward; errors are of the tip.
Exact frames are fitted with `position_noise_m = 0`, motion-capture frames with the marker noise;
eq. (3) always with its gate ε = 0.05 rad.

{table}

## PCC's maximum error over PUJ's

{ratios}

## The estimators under marker noise

The loaded planar ramp (`ramp_x0`, 500 g) seen by motion capture without pivot offset, marker
noise σ on every marker coordinate, several seeds; error of the fitted tip against the true one.
The regularized estimator is told `position_noise_m = σ` (the marker noise), or the lateral
noise of a segment's measured translation, which this motion capture makes 2.7 σ (the base
frame's rotation noise times the segment length). The last column is the error of the
split `(d1, d2)` against the exact split of the noise-free frames (where the Jacobian's joints
sit): the gate imposes `d1 = d2` below ε even where the loaded arm has them tens of mm apart,
while without any pull (`σ = 0`) the split's noise grows as `σ/ψ²`.

{noise}

## The helical gap against the torsional stiffness

The helical pressures held at rest under gravity and 500 g, the shear modulus set by
`[material] shear_modulus_pa` so that GJ/EI takes the listed values (0.5625: the isotropic
square rod of ν = 0.5; a honeycomb is stiffer in torsion).

{torsion}

## Where this arm reaches the paper's Fig. 7 ratio

The x = 0 ramp through motion capture ({st["mocap_marker_noise_m"] * 1e3:g} mm marker noise)
with the tip load, Young's modulus and pivot offset varied; PUJ is the paper's eq. (3) as in
Fig. 7 (last column: the twist-aware PUJ with the default estimator). The paper: 3.7× (text)
and 6.7× (abstract) in position. Eq. (3) fails outright where the soft arm curls past its ZYX
range (E = 0.25 MPa with 1.5–2 kg).

{fig7}

Largest position ratio in the sweep: {best}.

## Reading the numbers against the paper

* **Planar cases** (`planar`, `gravity_load`, `ramp_x0`): the gate-free PUJ fits reproduce the
  tip to {exact:.1e} m at worst (the paper: RMSE < 1e-12), through the transient, under gravity
  and with 500 g, while PCC is off by up to {pcc_planar["planar"]:.1f} /
  {pcc_planar["gravity_load"]:.1f} / {pcc_planar["ramp_x0"]:.1f} mm. The paper's eq. (3) with
  its gate ε = 0.05 rad is off by up to {eq3 * 1e3:.2f} mm in the dynamic cases, at the samples
  where a segment's bend is below ε and `d1 = d2` is imposed.
* **Motion capture** (`ramp_x0_mocap`, the Fig. 7 analogue): PCC's maximum position error is
  {r_mocap["puj_paper"]["position"]:.2f}× the paper-PUJ's
  ({mocap["pcc"]["max_position_error_m"] * 1e3:.1f}
  vs {mocap["puj_paper"]["max_position_error_m"] * 1e3:.1f} mm) and its orientation error
  {r_mocap["puj_paper"]["orientation"]:.2f}×. Our PUJ error
  ({mocap["puj_paper"]["max_position_error_m"] / 0.6 * 100:.1f} % of the 0.6 m arm; the paper:
  3 %) comes from the pivot offset and marker noise, which every model inherits; PCC adds what
  constant curvature costs on this arm ({pcc_planar["ramp_x0"]:.1f} mm under 500 g). The sweep
  above shows the ratio grows with the load's share of the bending (heavier load, softer arm)
  and shrinks with the pivot offset.
* **Helical** (the paper's: oblique bends in every segment, p1 + p4 = p2 + p3, eased in, gravity,
  500 g): the twist about a segment's tip axis reaches
  {np.degrees(a["helical"]["max_twist_rad"]):.1f}°
  ({np.degrees(a["helical"]["final_max_twist_rad"]):.1f}° at the end). At most: `puj_twist`
  {_mm(hel["puj_twist"]["max_position_error_m"])} mm, the torsion-free PUJ
  {_mm(hel["puj_torsion_free"]["max_position_error_m"])} mm, PCC
  {_mm(hel["pcc"]["max_position_error_m"])} mm. The four-variable models lose the twist, which
  turns every later segment; what `puj_twist` leaves is the part of a twisted segment's
  translation outside its bending plane. `helical_step` (one chamber per segment,
  stepped from rest) twists up to {np.degrees(a["helical_step"]["max_twist_rad"]):.0f}°;
  there `puj_twist` reaches {_mm(step["puj_twist"]["max_position_error_m"])} mm and PCC
  {_mm(step["pcc"]["max_position_error_m"])} mm.
"""
