"""``puj experiment NAME``: one of the paper's studies on the simulated arm."""

from __future__ import annotations

import argparse
from pathlib import Path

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


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Adds ``puj experiment`` to the command line."""
    from ..experiments import EXPERIMENTS

    e = sub.add_parser("experiment", help="run one of the paper's studies on the simulated arm")
    e.add_argument("name", choices=sorted(EXPERIMENTS))
    e.add_argument("--out", required=True, help="output directory")
    e.add_argument("--quick", action="store_true", help="coarser and shorter (for tests)")
    add_config_argument(e)
    e.set_defaults(func=_experiment)
