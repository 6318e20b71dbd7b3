"""``puj sweep SPEC.toml --out DIR``: one experiment over many configurations (local or Ray)."""

from __future__ import annotations

import argparse
from pathlib import Path


def _sweep(args: argparse.Namespace) -> int:
    from .. import sweep

    summary = sweep.run(
        args.spec, args.out, engine=args.engine, address=args.address, workers=args.workers
    )
    print(sweep.describe(summary, Path(args.out)))
    return 130 if summary["interrupted"] else 0


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Adds ``puj sweep`` to the command line."""
    sw = sub.add_parser("sweep", help="one experiment over many configurations (local or Ray)")
    sw.add_argument("spec", type=Path, help="sweep spec TOML (examples: configs/sweeps/)")
    sw.add_argument("--out", type=Path, required=True, help="output directory (resumes)")
    sw.add_argument("--engine", choices=["local", "ray"], default="local")
    sw.add_argument("--address", default=None, help="Ray cluster address (--engine ray)")
    sw.add_argument("--workers", type=int, default=None, help="processes (default: CPUs)")
    sw.set_defaults(func=_sweep)
