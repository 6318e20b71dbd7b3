"""``puj calibrate``: the stiffness ``K`` per segment and the bending coupling between
segments, fitted from pressure steps held until the motion capture says the arm settled
(:mod:`puj.calibration`), through the shared runner and supervisor. ``--sim``: on the simulated
arm (simulated time); otherwise on the ``[mocap]``/``[valves]`` drivers of the config, as ``puj
run`` without ``--sim``. Writes the ``[controller] stiffness``, ``bending_coupling`` and
``feedforward_notch_hz`` (the first mode the steps rang at) fragment
(``--out``), a report (``--report DIR``: Markdown + PNG) and, with ``--record F.mcap``, every
tick of the session. Every way out vents; the first Ctrl-C stops the steps (vented, the
recording finished) and exits 130.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from ..util import interrupt_once
from . import EXIT_INTERRUPTED, add_config_argument

# The loop integrates its error into the actuation, so its gain at the first mode is about
# kp/(2ζω_n). The paper arm diverges from 1.2–1.4 and is shipped at 0.45; `long3` (1.2) rings,
# `taper4` (0.89) rings for the first seconds (README, "Held-out arms").
RINGING_GAIN = 0.8
SHIPPED_GAIN = 0.45


def _calibrate(args: argparse.Namespace) -> int:
    from ..calibration import STIFFNESS
    from ..experiments import calibrate

    if not (np.isfinite(args.settle_timeout) and args.settle_timeout > 0):
        raise ValueError(f"--settle-timeout {args.settle_timeout} must be a finite number > 0")
    with interrupt_once():
        try:
            result = calibrate.run(
                Path(args.out),
                quick=args.quick,
                config=args.config,
                sim=args.sim,
                record=args.record,
                report_dir=args.report,
                settle_timeout_s=args.settle_timeout,
                progress=True,
            )
        except KeyboardInterrupt:
            print("puj calibrate: interrupted: the valves were vented", file=sys.stderr)
            if args.record is not None:
                print(f"puj calibrate: recorded to {args.record}", file=sys.stderr)
            return EXIT_INTERRUPTED
    k, se, f = result["stiffness"], result["stderr"], result["fit"]
    print("\nfitted stiffness per segment (± standard error; N·m/rad, N·m/rad, N/m):")
    for s in range(k.shape[0]):
        cells = ", ".join(f"{STIFFNESS[j]} {k[s, j]:.5g} ± {se[s, j]:.2g}" for j in range(3))
        print(f"  segment {s + 1}: {cells}")
    print(
        "residual RMS (mrad, mrad, mm): "
        + "; ".join(f"{r[0] * 1e3:.2f}, {r[1] * 1e3:.2f}, {r[2] * 1e3:.3f}" for r in f.residual)
    )
    coupling = result["coupling"]
    if len(coupling) > 1:
        print("bending coupling between segments (N·m/rad):")
        for s, row in enumerate(coupling):
            print(f"  segment {s + 1}: " + ", ".join(f"{v:.4g}" for v in row))
    mode = result["first_mode"]
    if mode is not None:
        print(
            f"first mode: {mode.hz:.3f} Hz, damping ratio {mode.zeta:.3f} "
            f"({mode.steps} steps' ringing; controller.feedforward_notch_hz)"
        )
        kp = float(result["config"].section("controller")["kp"])
        gain = kp / mode.two_zeta_omega_n
        print(
            f"the loop's gain at it: kp/(2ζω_n) = {kp:g}/{mode.two_zeta_omega_n:.2f} = {gain:.2f}"
        )
        if gain > RINGING_GAIN:
            print(
                f"warning: above {RINGING_GAIN:g} the loop rings at the first mode (README, "
                f"'Held-out arms'); the paper arm's shipped {SHIPPED_GAIN:g} is controller.kp = "
                f"{SHIPPED_GAIN * mode.two_zeta_omega_n:.2f} /s here"
            )
    else:
        print("first mode: not found (no bending step rang long enough to fit)")
    print(f"{result['steps']} steps in {result['wall_time_s']:.1f} s")
    if "vent_attempts" in result:
        print(f"valves: vented ({result['vent_attempts']} vent attempts)")
    for p in result.get("written", []):
        print(f"wrote {p}")
    if args.record is not None:
        print(f"recorded to {args.record}")
    print(f"wrote {args.out}; lay it over the config: Config.load(...).merged(open(...).read())")
    return 0


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Adds ``puj calibrate`` to the command line."""
    c = sub.add_parser(
        "calibrate",
        help="fit the stiffness K and its coupling (--sim: the simulated arm; else the drivers)",
    )
    add_config_argument(c)
    c.add_argument("--sim", action="store_true", help="the simulated arm instead of drivers")
    c.add_argument("--out", default="calibration.toml", help="TOML fragment to write")
    c.add_argument("--report", type=Path, default=None, help="directory for the report")
    c.add_argument("--record", type=Path, default=None, help="record every tick to this MCAP")
    c.add_argument("--quick", action="store_true", help="one level per component (shorter)")
    c.add_argument(
        "--settle-timeout",
        type=float,
        default=30.0,
        help="seconds a step may take to settle (default 30)",
    )
    c.set_defaults(func=_calibrate)
