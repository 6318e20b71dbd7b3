"""The ``puj`` command line: ``puj experiment NAME --out DIR [--quick]`` and friends."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path


def _experiment(args: argparse.Namespace) -> int:
    from .experiments import get

    run = get(args.name)
    summary = run(Path(args.out), quick=args.quick, config=args.config)
    print(f"\nwrote {args.out}/summary.json ({summary.get('wall_time_s', 0.0):.1f} s)")
    report = Path(args.out) / "report.md"
    if report.is_file():
        print(report.read_text())
    return 0


def parser() -> argparse.ArgumentParser:
    from .experiments import EXPERIMENTS

    p = argparse.ArgumentParser(prog="puj", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    e = sub.add_parser("experiment", help="run one of the paper's studies on the simulated arm")
    e.add_argument("name", choices=sorted(EXPERIMENTS))
    e.add_argument("--out", required=True, help="output directory")
    e.add_argument("--quick", action="store_true", help="coarser and shorter (for tests)")
    e.add_argument("--config", type=Path, default=None,
                   help="configuration TOML (default: the shipped paper arm)")
    e.set_defaults(func=_experiment)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, OSError) as e:
        print(f"puj: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
