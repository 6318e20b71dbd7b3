"""``puj mocap check`` and ``puj mocap register``: the bring-up of the motion capture of
``[mocap]``, on any backend (NatNet, libmotioncapture).

``puj mocap check``: is the motion capture of ``[mocap]`` streaming what the loop needs?

Connects (``puj.drivers.sources.open``), prints the server, its version and the configured
bodies, then, live every ``--every`` seconds, the frame rate and per body its rate of valid
(tracked) frames and the latency, and at the end a summary. Works on any source with ``read()``
and ``info()`` (the NatNet client, the libmotioncapture driver).

The frame rate counts the device's frame numbers over the local receive stamps (a frame the
poll missed still counts; a gap the device skipped does not); a body's rate counts the frames
read in which it was valid. Latency is what the source's ``info()["latency_s"]`` says (NatNet:
camera exposure → transmit as the server stamps it, plus the time from arrival to the read).

Exit status: 0 when frames arrived and every body was valid in at least one, 1 otherwise.

``puj mocap register``: the registration and body offsets from the straight rest pose
(:mod:`puj.registration`), written as a ``[mocap]`` fragment.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from .. import registration
from ..util import config_from, interrupt_once
from . import add_config_argument

__all__ = ["add_parser", "check"]


@dataclass
class _Body:
    name: str
    valid: int = 0
    seen: int = 0


@dataclass
class Summary:
    """What a check saw."""

    server: str
    version: str
    duration_s: float
    frames: int
    rate_hz: float
    dropped: int
    stale_errors: int
    bodies: list[dict[str, Any]] = field(default_factory=list)
    latency_ms: dict[str, float] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.frames > 0 and all(b["valid_frames"] > 0 for b in self.bodies)


def _version(info: dict[str, Any]) -> str:
    v = info.get("natnet_version", info.get("version"))
    if isinstance(v, (tuple, list)):
        return ".".join(str(x) for x in v)
    return "?" if v is None else str(v)


def _names(info: dict[str, Any], count: int) -> list[str]:
    bodies = info.get("bodies") or []
    names = []
    for i in range(count):
        b = bodies[i] if i < len(bodies) else {}
        name, ident = b.get("name"), b.get("id")
        names.append(name if name else (f"id {ident}" if ident is not None else f"body {i}"))
    return names


def _rate(first: tuple[float, int] | None, last: tuple[float, int] | None) -> float:
    if first is None or last is None or last[0] <= first[0]:
        return math.nan
    return (last[1] - first[1]) / (last[0] - first[0])


def check(
    source: Any,
    duration_s: float,
    *,
    every_s: float = 1.0,
    out: TextIO | None = None,
    poll_s: float = 5e-4,
) -> Summary:
    """Reads ``source`` for ``duration_s`` seconds, printing live lines to ``out`` (default:
    the ``sys.stdout`` of the call)."""
    if out is None:
        out = sys.stdout
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"duration {duration_s} must be a finite number > 0")
    if not (math.isfinite(every_s) and every_s > 0):
        raise ValueError(f"every {every_s} must be a finite number > 0")
    info = source.info()
    server, version = str(info.get("server", "?")), _version(info)
    print(f"server: {server} ({info.get('device', info.get('backend', '?'))})", file=out)
    print(f"version: {version}", file=out)
    configured = info.get("bodies") or []
    listed = ", ".join(
        (b.get("name") or "?") + (f" (id {b['id']})" if b.get("id") is not None else "")
        for b in configured
    )
    print(f"bodies: {listed or '(as streamed)'}", file=out)
    out.flush()

    bodies: list[_Body] = []
    first: tuple[float, int] | None = None
    last: tuple[float, int] | None = None
    window_first: tuple[float, int] | None = None
    window_valid: list[int] = []
    frames = dropped = stale = 0
    latencies: list[float] = []
    window_lat: list[float] = []
    t0 = time.monotonic()
    next_print = t0 + every_s
    while True:
        now = time.monotonic()
        if now - t0 >= duration_s:
            break
        try:
            m = source.read()
        except TimeoutError as e:
            stale += 1
            print(f"  stale: {e}", file=out, flush=True)
            time.sleep(0.1)
            continue
        if m is not None:
            valid = np.asarray(m.valid, dtype=bool)
            if not bodies:
                bodies = [_Body(n) for n in _names(info, len(valid))]
                window_valid = [0] * len(bodies)
            stamp, seq = float(m.stamp_s), int(m.seq)
            if last is not None and seq > last[1] + 1:
                dropped += seq - last[1] - 1
            if first is None:
                first = (stamp, seq)
            if window_first is None:
                window_first = (stamp, seq)
            last = (stamp, seq)
            frames += 1
            for w, b in enumerate(bodies):
                b.seen += 1
                if w < len(valid) and valid[w]:
                    b.valid += 1
                    window_valid[w] += 1
            lat = source.info().get("latency_s")
            if lat is not None and math.isfinite(lat):
                latencies.append(float(lat))
                window_lat.append(float(lat))
        else:
            time.sleep(poll_s)
        if now >= next_print:
            span = every_s
            rate = _rate(window_first, last)
            parts = [f"t={now - t0:5.1f} s", f"{rate:6.1f} Hz"]
            for b, w in zip(bodies, window_valid, strict=True):
                parts.append(f"{b.name} {w / span:5.1f} Hz valid")
            if window_lat:
                parts.append(f"latency {1e3 * float(np.median(window_lat)):.1f} ms")
            if not bodies:
                parts.append("no frames")
            print("  " + "  ".join(parts), file=out, flush=True)
            window_first, window_lat = None, []
            window_valid = [0] * len(bodies)
            next_print += every_s
    elapsed = time.monotonic() - t0
    summary = Summary(
        server=server,
        version=version,
        duration_s=elapsed,
        frames=frames,
        rate_hz=_rate(first, last),
        dropped=dropped,
        stale_errors=stale,
        bodies=[
            {
                "name": b.name,
                "valid_frames": b.valid,
                "frames": b.seen,
                "valid_fraction": b.valid / b.seen if b.seen else 0.0,
                "rate_hz": b.valid / elapsed,
            }
            for b in bodies
        ],
    )
    if latencies:
        a = np.asarray(latencies) * 1e3
        summary.latency_ms = {
            "p50": float(np.median(a)),
            "p99": float(np.percentile(a, 99)),
            "max": float(a.max()),
        }
    print(format_summary(summary), file=out, flush=True)
    return summary


def format_summary(s: Summary) -> str:
    """The closing summary of a check."""
    lines = [
        f"summary: {s.frames} frames in {s.duration_s:.1f} s, rate {s.rate_hz:.1f} Hz, "
        f"{s.dropped} dropped, {s.stale_errors} stale"
    ]
    for b in s.bodies:
        lines.append(
            f"  {b['name']}: valid {100 * b['valid_fraction']:.1f} % "
            f"({b['valid_frames']}/{b['frames']}), {b['rate_hz']:.1f} Hz valid"
        )
    if s.latency_ms:
        lat = s.latency_ms
        lines.append(
            f"  latency p50 {lat['p50']:.1f} ms, p99 {lat['p99']:.1f} ms, max {lat['max']:.1f} ms"
        )
    lines.append("OK" if s.ok else "NOT OK: no frames, or a body was never tracked")
    return "\n".join(lines)


def _check(args: argparse.Namespace) -> int:
    from ..drivers import sources

    config = config_from(args.config)

    try:
        with interrupt_once():
            source = sources.open(config)
            try:
                s = check(source, args.duration, every_s=args.every)
            finally:
                source.close()
            return 0 if s.ok else 1
    except KeyboardInterrupt:
        print("puj mocap check: interrupted")
        return 130


def _register(args: argparse.Namespace) -> int:
    config = config_from(args.config)
    names = [str(b) for b in config.section("mocap").get("bodies", [])]
    print(
        f"puj mocap register: averaging {args.samples} measurements; the arm must be straight "
        "at rest (valves vented) and still"
    )
    result = registration.run(config, args.samples, args.out, args.timeout)
    print(result.summary(names or None))
    worst_mm = result.spread_m.max() * 1e3
    if worst_mm > 1.0 or np.degrees(result.spread_rad.max()) > 0.5:
        print(
            f"warning: the samples spread by up to {worst_mm:.2f} mm / "
            f"{np.degrees(result.spread_rad.max()):.2f} deg: was the arm still?"
        )
    print(f"wrote {args.out}; use it with Config.load(...).merged(open('{args.out}').read())")
    return 0


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Adds ``puj mocap check`` and ``puj mocap register`` to the command line."""
    p = sub.add_parser("mocap", help="bring-up of the motion capture of [mocap] (see --help)")
    ms = p.add_subparsers(dest="mocap_command", required=True)
    c = ms.add_parser("check", help="connect; print server, version, bodies, rates, latency")
    add_config_argument(c)
    c.add_argument("--duration", type=float, default=5.0, help="seconds (default 5)")
    c.add_argument("--every", type=float, default=1.0, help="live line every S s (default 1)")
    c.set_defaults(func=_check)

    r = ms.add_parser(
        "register",
        help="registration and body offsets from the straight rest pose ([mocap] fragment)",
        description=registration.__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_config_argument(r)
    r.add_argument("--samples", type=int, default=200, help="measurements to average (default 200)")
    r.add_argument(
        "--out",
        type=Path,
        default=Path("mocap_registration.toml"),
        help="[mocap] TOML fragment to write (default mocap_registration.toml)",
    )
    r.add_argument(
        "--timeout", type=float, default=30.0, help="give up after this many seconds (30)"
    )
    r.set_defaults(func=_register)
