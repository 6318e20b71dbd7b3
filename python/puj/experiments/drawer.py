"""Opening a drawer (paper §V-B, Fig. 10): reach the handle (target 1), grab it, then pull to a
second target against the drawer's spring, which the controller does not know.

The drawer is a spring of stiffness ``k`` anchored at the closed handle position and attached
to the tip once it has reached the handle; pulling the handle to target 2 takes a force
``k · |x − handle|``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

import puj
from puj.io import SimulatedRig

from ._closed_loop import MODELS, Plant, controller, run_plant
from ._common import F64, Timer, markdown_table, prepare, progress, write_csv, write_json

SPRING_N_M = 60.0
PULL_M = np.array([-0.06, 0.0, -0.02])  # towards the arm's axis and up: opening the drawer


def handle_position(config: puj.Config) -> F64:
    """A handle the arm can reach: the unloaded static tip with every segment bent towards +x."""
    from puj.sim import SoftArmSim

    n = config.segments
    p_max = puj.TaskSpaceController(config).pressure_limits[1]
    p = np.stack([puj.chambers_from_components(0.3 * p_max, 0.05 * p_max) for _ in range(n)])
    state = SoftArmSim(config).solve_static(p)
    if not state.converged:
        raise RuntimeError(f"handle pose did not converge ({state.residual:.2e})")
    return state.frames[-1][:3, 3].copy()


def run(out: Path, quick: bool = False, config: Path | None = None) -> dict[str, Any]:
    out = prepare(out)
    cfg = puj.Config.load(config) if config else puj.Config.paper_arm()
    reach_s, pull_s = (8.0, 10.0) if quick else (10.0, 15.0)
    timer = Timer()
    handle = handle_position(cfg)
    target2 = handle + PULL_M
    plant_model = Plant()
    rate = puj.TaskSpaceController(cfg).rate_hz
    period = 1.0 / rate
    ticks = int(round((reach_s + pull_s) * rate))
    grab = int(round(reach_s * rate))
    summary: dict[str, Any] = {
        "handle_m": handle,
        "target2_m": target2,
        "spring_n_per_m": SPRING_N_M,
        "controllers": {},
    }
    series = {}
    for model in progress(MODELS, len(MODELS), "drawer"):
        plant = plant_model.arm(cfg, 0.0)
        ctl = controller(cfg, model)
        grabbed = False

        def goal(t: float, plant: SimulatedRig = plant) -> F64:
            nonlocal grabbed
            if int(round(t / period)) < grab:
                return handle
            if not grabbed:
                # Grab the handle where it is: the drawer spring now acts on the tip.
                plant.set_loads(tip_spring=(tuple(handle), SPRING_N_M))
                grabbed = True
            return target2

        trace = run_plant(cfg, ctl, plant, goal, ticks * period)
        t, tip = trace.time_s, trace.tip_m
        force = np.zeros(ticks)
        force[grab:] = SPRING_N_M * np.linalg.norm(tip[grab:] - handle, axis=1)
        err1 = np.linalg.norm(tip[:grab] - handle, axis=1)
        err2 = np.linalg.norm(tip[grab:] - target2, axis=1)
        last = t[grab:] >= t[-1] - 2.0
        summary["controllers"][model] = {
            "handle_error_at_grab_m": float(err1[-1]),
            "steady_error_target2_m": float(err2[last].mean()),
            "final_force_n": float(force[-1]),
            "max_force_n": float(force.max()),
        }
        series[model] = (t, tip, force)
        write_csv(
            out / f"drawer_{model}.csv",
            ["time_s", "x_m", "y_m", "z_m", "force_n"],
            [t, *tip.T, force],
        )
    summary["settings"] = {
        "reach_s": reach_s,
        "pull_s": pull_s,
        "rate_hz": rate,
        **plant_model.describe(),
    }
    summary["wall_time_s"] = timer.elapsed()
    write_json(out / "summary.json", summary)
    _plot(out, series, handle, target2, reach_s)
    rows = [
        [
            m,
            f"{v['handle_error_at_grab_m'] * 1e3:.2f}",
            f"{v['steady_error_target2_m'] * 1e3:.2f}",
            f"{v['final_force_n']:.2f}",
        ]
        for m, v in summary["controllers"].items()
    ]
    (out / "report.md").write_text(
        "# Opening a drawer against an unknown spring\n\n"
        f"Spring {SPRING_N_M:g} N/m anchored at the handle; pull "
        f"{np.linalg.norm(PULL_M) * 1e3:.0f} mm after {reach_s:g} s of reaching.\n\n"
        + markdown_table(
            [
                "controller",
                "handle error at grab (mm)",
                "steady error at target 2 (mm)",
                "force held (N)",
            ],
            rows,
        )
        + "\n"
    )
    return summary


def _plot(out: Path, series, handle: F64, target2: F64, reach_s: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 3.8))
    colors = {"puj": "tab:blue", "baseline": "tab:orange"}
    for model, (t, tip, force) in series.items():
        goal = np.where((t < reach_s)[:, None], handle, target2)
        a.plot(t, np.linalg.norm(tip - goal, axis=1) * 1e3, color=colors[model], label=model)
        b.plot(t, force, color=colors[model], label=model)
    for ax in (a, b):
        ax.axvline(reach_s, color="k", lw=0.8, ls=":")
        ax.set_xlabel("time (s)")
        ax.grid(alpha=0.3)
    a.set_yscale("log")
    a.set_ylabel("distance to current target (mm)")
    b.set_ylabel("spring force on the tip (N)")
    a.legend()
    fig.suptitle("Reach the handle, grab, pull against the drawer (cf. Fig. 10)")
    fig.tight_layout()
    fig.savefig(out / "fig10_drawer.png", dpi=120)
    plt.close(fig)
