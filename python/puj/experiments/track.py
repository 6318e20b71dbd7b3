"""Tracking a star (paper §V-B, Fig. 9) under unknown tip loads.

The reference is recorded, as in the paper, by inflating the (unloaded) simulated arm with a
predefined pressure sequence and sampling the tip pose at 50 Hz: 500 poses. The controller then
tracks it at 20 Hz — one reference pose per tick, about 25 s — with the reference's velocity at
each pose (a central difference), starting from the star's top vertex, for loads 0/100/200/500 g.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

import puj

from ._closed_loop import LOADS_KG, MODELS, Plant, controller, run_plant
from ._common import (
    F64,
    Timer,
    along_and_cross,
    markdown_table,
    prepare,
    progress,
    write_csv,
    write_json,
)

RECORD_HZ = 50.0


def star_components(count: int, outer: float, inner: float) -> F64:
    """Bending components (count, 2) = (p_y, p_x) tracing a five-pointed star that starts at
    its top vertex (tip towards −y... drawn as +y on the x–y plot), eased along each edge."""
    angles = np.pi / 2 + np.arange(11) * np.pi / 5  # 10 vertices, closed
    radii = np.where(np.arange(11) % 2 == 0, outer, inner)
    vx, vy = radii * np.cos(angles), radii * np.sin(angles)
    s = np.linspace(0, 10, count, endpoint=False)
    edge = np.floor(s).astype(int)
    u = 0.5 - 0.5 * np.cos(np.pi * (s - edge))  # smooth start and stop on every edge
    x = vx[edge] + u * (vx[edge + 1] - vx[edge])
    y = vy[edge] + u * (vy[edge + 1] - vy[edge])
    # A tip displacement along +x needs p_y > 0; along +y needs p_x < 0 (docs/conventions.md,
    # "Chambers").
    return np.stack([x, -y], axis=1)


def pressures_of(components: F64, n: int) -> F64:
    """Chamber pressures (n, 4) for one component pair, the same bend in every segment."""
    return np.stack([puj.chambers_from_components(components[0], components[1]) for _ in range(n)])


def record_reference(config: puj.Config, poses: int, quick: bool) -> tuple[F64, F64]:
    """Tip poses (poses, 4, 4) sampled at 50 Hz and the pressures (poses, n, 4) that made them."""
    from puj.sim import SoftArmSim

    sim = SoftArmSim(config)
    n = config.segments
    p_max = puj.TaskSpaceController(config).pressure_limits[1]
    comp = star_components(poses, outer=0.2 * p_max, inner=0.08 * p_max)
    p0 = pressures_of(comp[0], n)
    start = sim.solve_static(p0)
    sim.reset(start)
    out = np.empty((poses, 4, 4))
    pressures = np.empty((poses, n, 4))
    for k in progress(range(poses), poses, "record star"):
        pressures[k] = pressures_of(comp[k], n)
        sim.set_pressures(pressures[k])
        if k:
            sim.step(1.0 / RECORD_HZ)
        out[k] = sim.frames()[-1]
    return out, pressures


def run(
    out: Path,
    quick: bool = False,
    config: Path | None = None,
    loads: dict[str, float] | None = None,
    hold_s: float = 3.0,
) -> dict[str, Any]:
    out = prepare(out)
    cfg = puj.Config.load(config) if config else puj.Config.paper_arm()
    loads = LOADS_KG if loads is None else loads
    poses = 500
    timer = Timer()
    reference, ref_pressures = record_reference(cfg, poses, quick)
    plant_model = Plant()
    rate = puj.TaskSpaceController(cfg).rate_hz
    period = 1.0 / rate
    hold = int(round(hold_s * rate))
    xs = reference[:, :3, 3]
    # The reference's velocity at each pose (central differences, one-sided at the ends): the
    # controller times it to the loop's delays itself (`controller.feedforward_lead`).
    vel = np.gradient(xs, period, axis=0)
    results: dict[str, Any] = {"loads": {}}
    paths: dict[str, dict[str, F64]] = {}
    runs = [(load, model) for load in loads for model in MODELS]
    bar = iter(progress(range(len(runs) * (hold + poses)), len(runs) * (hold + poses), "track"))
    for load, model in runs:
        plant = plant_model.arm(cfg, loads[load], start_pressures=ref_pressures[0])
        ctl = controller(cfg, model)
        ctl.reset(ref_pressures[0])

        def follow(t: float) -> tuple[F64, F64 | None]:
            k = int(round(t / period))
            j = min(max(k - hold, 0), poses - 1)
            return xs[j], (vel[j] if k >= hold else None)

        tips = run_plant(
            cfg, ctl, plant, follow, (hold + poses) * period, lambda k, total: next(bar, None)
        ).tip_m
        tracked = tips[hold:]
        # Compare the tip after tick k with the reference of tick k + 1.
        e = tracked[:-1] - xs[1:]
        err = np.linalg.norm(e, axis=1)
        results["loads"].setdefault(load, {})[model] = {
            "rmse_m": float(np.sqrt(np.mean(err**2))),
            "max_error_m": float(err.max()),
            **along_and_cross(e, vel[1:]),
        }
        paths.setdefault(load, {})[model] = tracked
        write_csv(
            out / f"track_{load}_{model}.csv",
            ["tick", "x_m", "y_m", "z_m", "ref_x_m", "ref_y_m", "ref_z_m"],
            [np.arange(poses), *tracked.T, *xs.T],
        )
    next(bar, None)  # lets the bar count the last tick and close
    results["settings"] = {
        "poses": poses,
        "record_hz": RECORD_HZ,
        "rate_hz": rate,
        "hold_s": hold_s,
        "duration_s": poses * period,
        **plant_model.describe(),
    }
    results["reference_extent_m"] = (xs.max(axis=0) - xs.min(axis=0)).tolist()
    results["wall_time_s"] = timer.elapsed()
    write_json(out / "summary.json", results)
    plot(out / "fig9_track.png", xs, paths)
    (out / "report.md").write_text(report(results))
    return results


def plot(path: Path, xs: F64, paths: dict[str, dict[str, F64]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(
        1, len(paths), figsize=(max(4.0 * len(paths), 6.0), 4.6), squeeze=False
    )
    colors = {"puj": "tab:blue", "baseline": "tab:orange"}
    for ax, (load, per_model) in zip(axes[0], paths.items(), strict=True):
        ax.plot(xs[:, 0] * 1e3, xs[:, 1] * 1e3, "k--", lw=1.2, label="reference")
        for model, tr in per_model.items():
            ax.plot(tr[:, 0] * 1e3, tr[:, 1] * 1e3, color=colors[model], lw=1.2, label=model)
        ax.set_title(f"tip load {load}")
        ax.set_xlabel("x (mm)")
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("y (mm)")
    axes[0][0].legend(fontsize=8)
    fig.suptitle("Tracking a star at 20 Hz under unknown loads (cf. Fig. 9)", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def report(results: dict[str, Any]) -> str:
    rows = [
        [load, model]
        + [f"{m[k] * 1e3:.2f}" for k in ("rmse_m", "max_error_m", "along_rmse_m")]
        + [f"{m['along_mean_m'] * 1e3:+.2f}", f"{m['cross_rmse_m'] * 1e3:.2f}"]
        for load, per in results["loads"].items()
        for model, m in per.items()
    ]
    ext = results["reference_extent_m"]
    s = results["settings"]
    return (
        "# Tracking a star under unknown loads\n\n"
        f"{s['poses']} reference poses recorded at {s['record_hz']:g} Hz, tracked at "
        f"{s['rate_hz']:g} Hz ({s['duration_s']:.0f} s) after a {s['hold_s']:g} s hold at the top "
        f"vertex; the star spans {ext[0] * 1e3:.0f} × {ext[1] * 1e3:.0f} mm in x–y.\n\n"
        + markdown_table(
            [
                "load",
                "controller",
                "RMSE (mm)",
                "max error (mm)",
                "along the path, RMS (mm)",
                "along, mean (mm; < 0 behind)",
                "across the path, RMS (mm)",
            ],
            rows,
        )
        + "\n"
    )
