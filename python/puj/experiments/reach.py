"""Reaching (paper §V-B, Fig. 8): ten targets from random inflations, reached from rest under
tip loads the controller does not know, by the PUJ controller and by the PCC baseline.

Outputs: ``summary.json`` (``{"loads": {"0g": {"puj": {"mean_steady_error_m",
"settling_time_s"}, "baseline": {...}}, ...}}``), ``reach.csv`` (one row per run),
``errors_<load>.csv`` (error against time), ``fig8_reach.png``, ``report.md``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

import puj

from ._closed_loop import (
    LOADS_KG,
    MODELS,
    Plant,
    controller,
    run_plant,
    settling_time,
    steady_error,
)
from ._common import F64, Timer, markdown_table, prepare, progress, write_csv, write_json


def targets(config: puj.Config, count: int, seed: int) -> tuple[F64, F64]:
    """Tip positions (count, 3) of random inflations (static, unloaded) and their pressures."""
    from puj.sim import SoftArmSim

    rng = np.random.default_rng(seed)
    sim = SoftArmSim(config)
    n = config.segments
    p_max = puj.TaskSpaceController(config).pressure_limits[1]
    out: list[F64] = []
    pressures: list[F64] = []
    while len(out) < count:
        p = np.empty((n, 4))
        for i in range(n):
            # |p_y| + |p_x| ≤ 0.5 p_max leaves room to carry loads the target did not have.
            r, a = rng.uniform(0.1, 0.5) * p_max, rng.uniform(0, 2 * np.pi)
            py, px = r * np.cos(a), r * np.sin(a)
            s = (abs(py) + abs(px)) / r
            p[i] = puj.chambers_from_components(py / s, px / s)
        state = sim.solve_static(p)
        if state.converged:
            out.append(state.frames[-1][:3, 3])
            pressures.append(p)
    return np.array(out), np.array(pressures)


def run(out: Path, quick: bool = False, config: Path | None = None) -> dict[str, Any]:
    out = prepare(out)
    cfg = puj.Config.load(config) if config else puj.Config.paper_arm()
    count, duration, window = (3, 8.0, 1.0) if quick else (10, 12.0, 2.0)
    plant_model = Plant()
    timer = Timer()
    goals, _ = targets(cfg, count, seed=2026)
    rows: list[list[Any]] = []
    curves: dict[str, dict[str, list[F64]]] = {k: {m: [] for m in MODELS} for k in LOADS_KG}
    runs = [(load, model, k) for load in LOADS_KG for model in MODELS for k in range(count)]
    times: F64 = np.zeros(0)
    for load, model, k in progress(runs, len(runs), "reach"):
        plant = plant_model.arm(cfg, LOADS_KG[load])
        ctl = controller(cfg, model)
        goal = goals[k]
        trace = run_plant(cfg, ctl, plant, lambda t, g=goal: (g, None), duration)
        err = trace.error_m
        times = trace.time_s
        curves[load][model].append(err)
        rows.append(
            [
                load,
                model,
                k,
                *goal,
                steady_error(trace.time_s, err, window),
                settling_time(trace.time_s, err),
                err.max(),
            ]
        )
    write_csv(
        out / "reach.csv",
        [
            "load",
            "model",
            "target",
            "x_m",
            "y_m",
            "z_m",
            "steady_error_m",
            "settling_time_s",
            "max_error_m",
        ],
        [list(c) for c in zip(*rows, strict=True)],
    )
    summary: dict[str, Any] = {
        "loads": {},
        "targets_m": goals,
        "settings": {
            "targets": count,
            "duration_s": duration,
            "steady_window_s": window,
            "rate_hz": puj.TaskSpaceController(cfg).rate_hz,
            **plant_model.describe(),
        },
    }
    for load in LOADS_KG:
        summary["loads"][load] = {}
        for model in MODELS:
            sel = [r for r in rows if r[0] == load and r[1] == model]
            st = np.array([r[7] for r in sel])
            summary["loads"][load][model] = {
                "mean_steady_error_m": float(np.mean([r[6] for r in sel])),
                "settling_time_s": float(np.nanmean(st)) if np.isfinite(st).any() else None,
                "unsettled_runs": int(np.isnan(st).sum()),
            }
        for model in MODELS:
            e = np.array(curves[load][model])
            write_csv(
                out / f"errors_{load}_{model}.csv",
                ["time_s", *[f"target{k}_error_m" for k in range(count)]],
                [times, *e],
            )
    summary["wall_time_s"] = timer.elapsed()
    write_json(out / "summary.json", summary)
    _plot(out, times, curves)
    (out / "report.md").write_text(_report(summary))
    return summary


def _plot(out: Path, t: F64, curves: dict[str, dict[str, list[F64]]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(curves), figsize=(4 * len(curves), 3.6), sharey=True)
    colors = {"puj": "tab:blue", "baseline": "tab:orange"}
    for ax, (load, per_model) in zip(axes, curves.items(), strict=True):
        for model, errs in per_model.items():
            for k, e in enumerate(errs):
                ax.plot(
                    t,
                    e * 1e3,
                    color=colors[model],
                    alpha=0.6,
                    lw=1,
                    label=model if k == 0 else None,
                )
        ax.set_title(f"tip load {load}")
        ax.set_xlabel("time (s)")
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("distance to target (mm)")
    axes[0].legend()
    fig.suptitle("Reaching random targets under unknown tip loads (cf. Fig. 8)")
    fig.tight_layout()
    fig.savefig(out / "fig8_reach.png", dpi=120)
    plt.close(fig)


def _report(summary: dict[str, Any]) -> str:
    rows = []
    for load, per in summary["loads"].items():
        for model, m in per.items():
            st = m["settling_time_s"]
            rows.append(
                [
                    load,
                    model,
                    f"{m['mean_steady_error_m'] * 1e3:.2f}",
                    "—" if st is None else f"{st:.2f}",
                    m["unsettled_runs"],
                ]
            )
    table = markdown_table(
        [
            "load",
            "controller",
            "mean steady-state error (mm)",
            "mean 10 % settling time (s)",
            "runs not settled",
        ],
        rows,
    )
    s = summary["settings"]
    return (
        "# Reaching random targets under unknown loads\n\n"
        f"{s['targets']} targets, {s['duration_s']} s per run at {s['rate_hz']} Hz; steady-state "
        f"error averaged over the last {s['steady_window_s']} s. Motion capture noise "
        f"{s['mocap_marker_noise_m'] * 1e3:g} mm per marker, cameras at {s['capture_hz']:g} Hz, "
        f"latency {s['latency_s'] * 1e3:g} ms, "
        f"valve time constant {s['valve_time_constant_s'] * 1e3:g} ms.\n\n{table}\n\n"
        "The paper reports on hardware 6.75 mm (PUJ) and 16.07 mm (baseline) mean steady-state "
        "error, and 3.34 s and 6.88 s 10 % settling time.\n"
    )
