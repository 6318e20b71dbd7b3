"""``puj valves set|vent|sweep``: bring-up of an arm's valves, chamber by chamber.

``puj valves sweep --check`` measures each chamber's effect with the motion capture of
``[mocap]`` instead of leaving it to the eye (:mod:`puj.channel_check`, through the shared
runner's supervisor; ``docs/valves.md``):
which segment bends, which way, how much; it suggests the corrected ``[valves] channels`` and
exits 1 on a mismatch.

Every pressure is clamped to ``[0, limit]`` with limit the smallest of
``actuation.max_pressure_pa``, ``valves.max_pressure_pa`` and ``safety.max_pressure_pa`` (when the
config has them); every
command vents all chambers on its way out, including Ctrl-C and SIGTERM. Commands are re-sent at
``--rate`` Hz so that a serial board's vent timeout does not fire while a pressure is held.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from .._core import Config
from ..drivers import valves as _valves
from ..util import config_from, interrupt_once
from . import add_config_argument


def limit_pa(config: Config, v: _valves.Valves) -> float:
    """The clamp of every bring-up command (Pa)."""
    limit = v.limit_pa
    safety = config.section("safety")
    if safety.get("max_pressure_pa") is not None:
        limit = min(limit, float(safety["max_pressure_pa"]))
    return limit


def chambers(v: _valves.Valves, chamber: tuple[int, int] | None) -> list[tuple[int, int]]:
    """``(segment, chamber)`` pairs, 0-based, addressed by ``--chamber S C`` (1-based)."""
    if chamber is None:
        return [(s, c) for s in range(v.segments) for c in range(4)]
    s, c = chamber
    if not (1 <= s <= v.segments and 1 <= c <= 4):
        raise ValueError(
            f"--chamber {s} {c}: segment must lie in [1, {v.segments}], chamber in [1, 4]"
        )
    return [(s - 1, c - 1)]


def _clamped(p: float, limit: float) -> float:
    if not np.isfinite(p):
        raise ValueError(f"pressure {p} is not finite")
    q = float(np.clip(p, 0.0, limit))
    if q != p:
        print(f"puj valves: {p:.0f} Pa clamped to {q:.0f} Pa (limit {limit:.0f} Pa)")
    return q


def _paced(rate_hz: float, duration_s: float) -> Iterator[float]:
    """Elapsed times at `rate_hz` for `duration_s` (s), sleeping in between."""
    t0 = time.monotonic()
    k = 0
    while True:
        t = k / rate_hz
        if t > duration_s:
            return
        time.sleep(max(0.0, t0 + t - time.monotonic()))
        yield t
        k += 1


def _command(v: _valves.Valves, cells: list[tuple[int, int]], p: float) -> np.ndarray:
    out = np.zeros((v.segments, 4))
    for s, c in cells:
        out[s, c] = p
    return out


def _with_valves(args: argparse.Namespace, body: Callable[[Config, _valves.Valves], Any]) -> int:
    """Opens the valves, runs ``body`` and vents on every way out; the exit status is what
    ``body`` returns (0 for None). A device error reaches :func:`puj.cli.main` (which names it)
    after the vent was attempted."""
    if not (np.isfinite(args.rate) and args.rate > 0.0):
        raise ValueError(f"--rate {args.rate} must be a finite number > 0")
    config = config_from(args.config)

    with interrupt_once():
        v = _valves.open(config)
        try:
            return int(body(config, v) or 0)
        except KeyboardInterrupt:
            print("\npuj valves: interrupted")
            return 130
        finally:
            try:
                v.close()  # vents and releases the device
                print("puj valves: vented")
            except OSError as e:
                print(f"puj: vent failed: {e}", file=sys.stderr)


def _set(args: argparse.Namespace) -> int:
    def body(config: Config, v: _valves.Valves) -> None:
        p = _clamped(args.pressure_pa, limit_pa(config, v))
        cmd = _command(v, chambers(v, args.chamber), p)
        print(f"puj valves: {p:.0f} Pa for {args.hold:g} s (Ctrl-C vents)")
        for _ in _paced(args.rate, args.hold):
            v.write(cmd)
        a = v.actual()
        if a is not None:
            print("actual (Pa):\n" + np.array2string(a, precision=0, suppress_small=True))

    return _with_valves(args, body)


def _vent(args: argparse.Namespace) -> int:
    return _with_valves(args, lambda config, v: v.vent())


def _sweep(args: argparse.Namespace) -> int:
    if args.check:
        from ..drivers import sources

        if sources.backend(config_from(args.config), "mocap") == "none":
            raise ValueError('sweep --check needs the motion capture: [mocap] backend is "none"')
        return _with_valves(args, lambda config, v: _check(args, config, v))

    def body(config: Config, v: _valves.Valves) -> None:
        top = _clamped(args.to, limit_pa(config, v))
        for s, c in chambers(v, args.chamber):
            print(
                f"puj valves: segment {s + 1} chamber {c + 1}: "
                f"0 → {top:.0f} → 0 Pa in {args.period:g} s"
            )
            for t in _paced(args.rate, args.period):
                p = top * (1.0 - abs(2.0 * t / args.period - 1.0))  # a triangle
                v.write(_command(v, [(s, c)], p))
            v.vent()

    return _with_valves(args, body)


def _check(args: argparse.Namespace, config: Config, v: _valves.Valves) -> int:
    """``sweep --check`` on open valves (``_with_valves`` vents on every way out)."""
    from .. import channel_check as cc
    from ..drivers import sources
    from ..settle import Settling

    top = _clamped(args.to, limit_pa(config, v))
    if top <= 0.0:
        raise ValueError(f"--to {args.to}: the check needs a pressure > 0")
    source = sources.open(config)
    try:
        wait = getattr(source, "wait_for_frame", None)
        if wait is not None:
            wait(2.0)
        cells = chambers(v, args.chamber)
        print(
            f"puj valves: checking {len(cells)} chambers at {top:.0f} Pa, each settled from "
            "the motion capture (Ctrl-C vents)",
            flush=True,
        )
        findings = cc.check(
            config, source, v, top, cells,
            settling=Settling(timeout_s=args.settle_timeout), record=args.record,
            report=lambda s: print(s, flush=True),
            progress=lambda s: print(f"puj valves: {s}", flush=True),
        )  # fmt: skip
    finally:
        close = getattr(source, "close", None)
        if close is not None:
            close()
    bad = [f for f in findings if f.verdict != cc.OK]
    if not bad:
        print(f"puj valves: the channel map is right ({len(findings)} chambers checked)")
        return 0
    fixed, notes = cc.corrected_channels(cc.channel_map(config), findings)
    print(f"puj valves: {len(bad)} of {len(findings)} chambers MISMATCH:")
    for f in bad:
        print(f"  {f.describe()}")
    for note in notes:
        print(f"  note: {note}")
    print("suggested [valves]:\n" + cc.toml_channels(fixed))
    return 1


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Adds ``puj valves …`` to the command line."""
    p = sub.add_parser("valves", help="bring-up: set, vent or sweep the valves of [valves]")
    vs = p.add_subparsers(dest="valves_command", required=True)

    def common(q: argparse.ArgumentParser) -> None:
        add_config_argument(q)
        q.add_argument("--rate", type=float, default=20.0, help="commands per second (default 20)")

    def chamber(q: argparse.ArgumentParser) -> None:
        q.add_argument(
            "--chamber",
            type=int,
            nargs=2,
            metavar=("S", "C"),
            default=None,
            help="one chamber: segment S (1..n), chamber C (1..4); default all",
        )

    s = vs.add_parser("set", help="hold one chamber or all at a pressure, then vent")
    s.add_argument("pressure_pa", type=float, help="gauge pressure (Pa), clamped to the limits")
    s.add_argument("--hold", type=float, default=5.0, help="seconds to hold (default 5)")
    chamber(s)
    common(s)
    s.set_defaults(func=_set)

    v = vs.add_parser("vent", help="vent every chamber")
    common(v)
    v.set_defaults(func=_vent)

    w = vs.add_parser("sweep", help="one chamber after the other: a slow 0 → max → 0 ramp")
    w.add_argument("--to", type=float, default=1.0e5, help="peak pressure (Pa, default 1e5)")
    w.add_argument("--period", type=float, default=4.0, help="seconds per chamber (default 4)")
    w.add_argument(
        "--check",
        action="store_true",
        help="measure each chamber's effect with [mocap]; exit 1 on a wrong channel map",
    )
    w.add_argument(
        "--settle-timeout",
        type=float,
        default=30.0,
        help="--check: seconds a chamber may take to settle (default 30)",
    )
    w.add_argument(
        "--record", type=Path, default=None, help="--check: record every tick to this MCAP"
    )
    chamber(w)
    common(w)
    w.set_defaults(func=_sweep)
