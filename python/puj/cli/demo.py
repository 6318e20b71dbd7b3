"""``puj demo``: the main job. The PUJ task-space controller tracks a star with a 200 g tip load
it does not know, on the simulated paper arm, beside the PCC baseline; writes plots and
``summary.json`` under ``./puj-demo/`` and prints a summary table."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

import puj

from ..util import config_from
from . import add_config_argument


def run(out: Path = Path("puj-demo"), config: Path | None = None) -> dict[str, Any]:
    from ..experiments import track

    cfg = config_from(config)
    summary = track.run(out, quick=False, config=config, loads={"200g": 0.2})
    _snapshot(out / "arm_under_load.png", cfg)
    summary["plots"] = ["fig9_track.png", "arm_under_load.png"]
    track.write_json(out / "summary.json", summary)
    return summary


def _snapshot(path: Path, cfg: puj.Config) -> None:
    """The simulated arm at the star's top vertex carrying the 200 g load."""
    import matplotlib

    matplotlib.use("Agg")
    from puj.plots import arm_3d
    from puj.sim import SoftArmSim

    from ..experiments.track import pressures_of, star_components

    p_max = puj.TaskSpaceController(cfg).pressure_limits[1]
    p = pressures_of(star_components(1, 0.2 * p_max, 0.08 * p_max)[0], cfg.segments)
    sim = SoftArmSim(cfg)
    loaded = sim.solve_static(p, tip_mass=0.2)
    fig = arm_3d(
        loaded, label="200 g at the tip", title="Simulated paper arm at the star's top vertex"
    )
    fig.savefig(path, dpi=120)


def table(summary: dict[str, Any]) -> str:
    lines = [f"{'controller':<10} {'RMSE (mm)':>10} {'max error (mm)':>15}"]
    for model, m in summary["loads"]["200g"].items():
        lines.append(f"{model:<10} {m['rmse_m'] * 1e3:>10.2f} {m['max_error_m'] * 1e3:>15.2f}")
    return "\n".join(lines)


def main_summary(summary: dict[str, Any], out: Path) -> str:
    ext = np.array(summary["reference_extent_m"]) * 1e3
    return (
        f"Star tracking with an unknown 200 g tip load ({summary['settings']['poses']} poses at "
        f"{summary['settings']['rate_hz']:g} Hz, star {ext[0]:.0f} × {ext[1]:.0f} mm):\n\n"
        f"{table(summary)}\n\nPlots and summary.json in {out}/ "
        f"({summary['wall_time_s']:.1f} s)"
    )


def _demo(args: argparse.Namespace) -> int:
    summary = run(Path(args.out), config=args.config)
    print()
    print(main_summary(summary, Path(args.out)))
    return 0


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Adds ``puj demo`` to the command line."""
    d = sub.add_parser("demo", help="track a star with an unknown 200 g load (simulated arm)")
    d.add_argument("--out", default="puj-demo", help="output directory (default ./puj-demo)")
    add_config_argument(d)
    d.set_defaults(func=_demo)
