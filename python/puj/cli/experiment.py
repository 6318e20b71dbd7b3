"""``puj experiment NAME`` (one of the paper's studies) and ``puj calibrate`` (the stiffness
fit), both on the simulated arm."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from . import add_config_argument


def _experiment(args: argparse.Namespace) -> int:
    from ..experiments import get

    run = get(args.name)
    summary = run(Path(args.out), quick=args.quick, config=args.config)
    report = Path(args.out) / "report.md"
    if report.is_file():
        print(report.read_text())
    print(f"wrote {args.out}/summary.json ({summary.get('wall_time_s', 0.0):.1f} s)")
    return 0


def _calibrate(args: argparse.Namespace) -> int:
    from ..experiments import calibrate

    result = calibrate.run(Path(args.out), quick=args.quick, config=args.config)
    np.set_printoptions(precision=4, suppress=True)
    print("\nfitted stiffness per segment (k_θ1 N·m/rad, k_θ2 N·m/rad, k_d N/m):")
    print(result["stiffness"])
    print("R² of the fits:")
    print(result["r2"])
    print(f"\nwrote {args.out}; use it with Config.load(...).merged(open('{args.out}').read())")
    return 0


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Adds ``puj experiment`` and ``puj calibrate`` to the command line."""
    from ..experiments import EXPERIMENTS

    e = sub.add_parser("experiment", help="run one of the paper's studies on the simulated arm")
    e.add_argument("name", choices=sorted(EXPERIMENTS))
    e.add_argument("--out", required=True, help="output directory")
    e.add_argument("--quick", action="store_true", help="coarser and shorter (for tests)")
    add_config_argument(e)
    e.set_defaults(func=_experiment)

    c = sub.add_parser("calibrate", help="fit the diagonal stiffness K (simulated arm)")
    c.add_argument("--out", default="calibration.toml", help="TOML fragment to write")
    c.add_argument("--quick", action="store_true", help="shorter settling (for tests)")
    add_config_argument(c)
    c.set_defaults(func=_calibrate)
