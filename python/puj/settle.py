"""Holding a pressure pattern on an arm until the motion capture says it has settled: what the
bring-up measurements (``puj valves sweep --check``, ``puj calibrate`` on drivers) are made of.

A :class:`Hold` talks to the arm through a command sink, a measurement source and a clock (the
protocols of :mod:`puj.io`), so the same code drives the simulated rig in simulated time and the
configured drivers on the wall clock. Every command it writes is clamped to ``[0, cap]`` (the
smallest of ``actuation``, ``valves`` and ``safety`` ``max_pressure_pa``) and reaches it at most
at the slew rate (``safety.max_pressure_rate_pa_s``, else ``controller.max_pressure_rate_pa_s``),
re-sent at ``rate_hz`` so that a serial board's vent timeout does not fire. The caller vents.

Settled means: over the last ``window_s`` of fresh measurements (at least ``min_samples``),
every segment's coordinates ``(θ1, θ2, d1 + d2)`` move by less than ``tolerance_rad`` (bends)
and ``tolerance_m`` (length): both the RMS of their motion in the window and the difference
between the means of its two halves (a creep). The motion's RMS is the window's variance less
the measurement noise's, estimated from successive differences (``var(x) − mean(Δx²)/2``: white
noise contributes ``σ²`` to both, a motion that is slow against the frame rate almost only to
the first), so a noisy marker set does not look like motion and an oscillation averaged over a
whole period does not look settled. A measurement whose bodies are not all tracked is not
used; if no usable measurement arrives for ``untracked_after_s`` the hold fails naming the
bodies.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

import puj

from .io import Clock, Sink, Source
from .util import F64


class WallClock:
    """The monotonic wall clock (``time.monotonic``), sleeping until a deadline."""

    def now(self) -> float:
        return time.monotonic()

    def wait_until(self, deadline_s: float) -> None:
        time.sleep(max(0.0, deadline_s - time.monotonic()))


class NotSettled(OSError):
    """The arm did not settle within the timeout (an ``OSError``: like a device failure, the
    command line reports it and exits 1)."""


class Untracked(OSError):
    """Bodies stayed untracked; ``bodies`` are their indices (0 = base, i = segment i's end)."""

    def __init__(self, message: str, bodies: list[int]) -> None:
        super().__init__(message)
        self.bodies = bodies


@dataclass(frozen=True)
class Settling:
    """When a held pattern counts as settled (see the module documentation)."""

    window_s: float = 1.0
    tolerance_rad: float = 2e-3
    tolerance_m: float = 3e-4
    timeout_s: float = 30.0
    min_samples: int = 8
    untracked_after_s: float = 1.0
    rate_hz: float = 20.0

    def __post_init__(self) -> None:
        for name in ("window_s", "tolerance_rad", "tolerance_m", "timeout_s", "rate_hz"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} = {v} must be a finite number > 0")


def coords(q: F64, n: int) -> F64:
    """PUJ configurations ``(…, 4n)`` → ``(…, n, 3)``: ``(θ1, θ2, d1 + d2)`` per segment."""
    q = np.asarray(q).reshape(*np.shape(q)[:-1], n, 4)
    return np.stack([q[..., 1], q[..., 2], q[..., 0] + q[..., 3]], axis=-1)


def pressure_cap(config: puj.Config) -> float:
    """The cap of every bring-up command (Pa): the smallest configured ``max_pressure_pa``."""
    caps = [float(config.section("actuation")["max_pressure_pa"])]
    for s in ("valves", "safety"):
        v = config.section(s).get("max_pressure_pa")
        if v is not None:
            caps.append(float(v))
    return min(caps)


def slew_rate(config: puj.Config) -> float:
    """The largest change per chamber per second (Pa/s) of the supervisor's limits."""
    v = config.section("safety").get("max_pressure_rate_pa_s")
    if v is None:
        v = config.section("controller")["max_pressure_rate_pa_s"]
    return float(v)


@dataclass
class Sample:
    """What a settled hold measured: the mean coordinates ``(n, 3)`` over the settled window,
    their standard deviation, the frames' mean ``(n+1, 4, 4)`` position part, and the time it
    took (s)."""

    coords: F64
    std: F64
    tip_m: F64
    settle_s: float
    samples: int


def _settled(w: F64, st: Settling) -> bool:
    """Whether the window ``w`` (samples, n, 3) is settled (module documentation)."""
    h = len(w) // 2
    drift = np.abs(w[:h].mean(axis=0) - w[h:].mean(axis=0))
    noise = 0.5 * np.mean(np.diff(w, axis=0) ** 2, axis=0)
    motion = np.sqrt(np.maximum(w.var(axis=0) - noise, 0.0))
    tol = np.array([st.tolerance_rad, st.tolerance_rad, st.tolerance_m])
    return bool(np.all(drift < tol) and np.all(motion < tol))


class Hold:
    """Drives ``sink`` towards pressure patterns and measures the settled arm (see the module)."""

    def __init__(
        self,
        config: puj.Config,
        source: Source,
        sink: Sink,
        clock: Clock | None = None,
        settling: Settling | None = None,
    ) -> None:
        self.config = config
        self.source, self.sink = source, sink
        self.clock: Clock = clock or WallClock()
        self.settling = settling or Settling()
        self.n = config.segments
        self.cap = pressure_cap(config)
        self.slew = slew_rate(config)
        self.arm = puj.Arm(config)
        self.command = np.zeros((self.n, 4))

    def _write(self, p: F64) -> None:
        self.command = p
        self.sink.write(p)

    def hold(self, target: F64) -> Sample:
        """Ramps to ``target`` (clamped) at the slew rate, then holds it until settled."""
        st = self.settling
        target = np.clip(np.asarray(target, dtype=float).reshape(self.n, 4), 0.0, self.cap)
        if not np.all(np.isfinite(target)):
            raise ValueError("pressures must be finite")
        period = 1.0 / st.rate_hz
        step = self.slew * period
        t = self.clock.now()
        while not np.array_equal(self.command, target):
            self._write(self.command + np.clip(target - self.command, -step, step))
            t += period
            self.clock.wait_until(t)
            self.source.read()  # keep the source's queue short while ramping
        t_start = self.clock.now()
        times: list[float] = []
        xs: list[F64] = []
        tips: list[F64] = []
        last_valid = t_start
        poll = min(period, 1.0 / 240.0)
        next_write = t_start + period
        t = t_start
        while True:
            t += poll
            self.clock.wait_until(t)
            now = self.clock.now()
            if now >= next_write:
                self._write(self.command)
                next_write += period
            m = self.source.read()
            if m is not None:
                if np.all(m.valid):
                    last_valid = now
                    frames = m.frames
                    times.append(now)
                    xs.append(coords(self.arm.estimate(frames), self.n))
                    tips.append(frames[-1, :3, 3].copy())
                else:
                    bad = [i for i, v in enumerate(m.valid) if not v]
                    if now - last_valid > st.untracked_after_s:
                        raise Untracked(
                            "untracked for "
                            f"{now - last_valid:.1f} s: "
                            + ", ".join("the base" if i == 0 else f"segment {i}" for i in bad),
                            bad,
                        )
            if now - t_start > st.timeout_s:
                raise NotSettled(
                    f"the arm did not settle within {st.timeout_s:g} s "
                    f"(pattern max {target.max():.0f} Pa)"
                )
            if not times or times[-1] - t_start < st.window_s:
                continue
            i0 = int(np.searchsorted(times, times[-1] - st.window_s))
            w = np.array(xs[i0:])
            if len(w) < max(st.min_samples, 2):
                continue
            if _settled(w, st):
                return Sample(
                    coords=w.mean(axis=0),
                    std=w.std(axis=0),
                    tip_m=np.mean(tips[i0:], axis=0),
                    settle_s=times[i0] - t_start,
                    samples=len(w),
                )

    def vent(self) -> None:
        """Vents the sink at once (the way out); the command is zero from here."""
        self.command = np.zeros((self.n, 4))
        self.sink.vent()
