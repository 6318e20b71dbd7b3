"""``puj identify RECORDING.mcap``: the simulator fitted to a recording (:mod:`puj.identify`):
the Young's modulus, the damping ratio and the valve time constant that make the simulated arm,
driven by the recorded commands, reproduce the recorded frames. Writes a ``[material]``/``[sim]``
fragment (``--out``) and the recorded against the simulated tip (``--plot``)."""

from __future__ import annotations

import argparse
from pathlib import Path


def _identify(args: argparse.Namespace) -> int:
    from ..identify import PARAMETERS, identify_file, plot

    if not args.recording.is_file():
        raise ValueError(f"{args.recording}: no such file")
    r = identify_file(
        args.recording,
        latency_s=args.latency,
        mocap_rate_hz=args.mocap_rate,
        start_s=args.start,
        duration_s=args.duration,
        report=lambda s: print(s, flush=True),
    )
    for name, v, se in zip(PARAMETERS, r.params, r.stderr, strict=True):
        print(f"  {name} = {v:.5g} ± {se:.2g}")
    print(
        f"RMS position residual {r.residual_m * 1e3:.3f} mm; {r.evaluations} simulations in "
        f"{r.wall_s:.1f} s"
    )
    if args.out is not None:
        args.out.write_text(r.to_toml())
        print(f"wrote {args.out}")
    if args.plot is not None:
        plot(r, args.plot)
        print(f"wrote {args.plot}")
    return 0


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Adds ``puj identify`` to the command line."""
    p = sub.add_parser(
        "identify", help="fit E, damping ratio and valve time constant to a recording"
    )
    p.add_argument("recording", type=Path)
    p.add_argument("--out", type=Path, default=None, help="[material]/[sim] fragment to write")
    p.add_argument("--plot", type=Path, default=None, help="PNG: recorded vs simulated tip")
    p.add_argument(
        "--latency", type=float, default=0.01, help="the motion capture's latency (s, 0.01)"
    )
    p.add_argument(
        "--mocap-rate",
        type=float,
        default=None,
        help="frames per second the arm was captured at (default: the tick rate for a "
        "recording of the simulated rig, else 120)",
    )
    p.add_argument("--start", type=float, default=0.0, help="fit from this time (s)")
    p.add_argument("--duration", type=float, default=None, help="fit this long (s; to the end)")
    p.set_defaults(func=_identify)
