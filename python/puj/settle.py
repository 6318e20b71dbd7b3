"""Held steps: pressure patterns commanded one after the other through the shared loop, each
held until the motion capture says the arm has settled — what the bring-up measurements
(``puj valves sweep --check``, ``puj calibrate``) are made of.

:func:`run_steps` runs the steps as an open-loop program of the runner (``Runner.run_program``):
the same supervisor as ``puj run`` clamps every command to ``[safety]``, slew-limits it, holds
and vents on a stale or untracked measurement; the recorder records every tick; Ctrl-C stops;
every way out vents. The same code drives the simulated rig (simulated time) and the drivers
(wall clock).

Settled means: over the last ``window_s`` of fresh estimates (at least ``min_samples``, none
before the slew could have reached the pattern), every segment's coordinates ``(θ1, θ2, d1 +
d2)`` move by less than ``tolerance_rad`` (bends) and ``tolerance_m`` (length): both the RMS of
their motion in the window and the difference between the means of its two halves (a creep).
The motion's RMS is the window's variance less the measurement noise's, estimated from
successive differences (``var(x) − mean(Δx²)/2``: white noise contributes ``σ²`` to both, a
motion that is slow against the sampling almost only to the first), so a noisy marker set does
not look like motion and an oscillation averaged over a whole period does not look settled.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

import puj

from .io import Runner
from .util import F64


class NotSettled(OSError):
    """A step did not settle within the timeout (an ``OSError``: like a device failure, the
    command line reports it and exits 1)."""


class Untracked(OSError):
    """A body was not tracked, so the supervisor held, then vented; ``bodies`` are their
    indices (0 = base, i = segment i's end)."""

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

    def __post_init__(self) -> None:
        for name in ("window_s", "tolerance_rad", "tolerance_m", "timeout_s"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} = {v} must be a finite number > 0")


def coords(q: F64, n: int) -> F64:
    """PUJ configurations ``(…, 4n)`` → ``(…, n, 3)``: ``(θ1, θ2, d1 + d2)`` per segment."""
    q = np.asarray(q).reshape(*np.shape(q)[:-1], n, 4)
    return np.stack([q[..., 1], q[..., 2], q[..., 0] + q[..., 3]], axis=-1)


def pressure_cap(config: puj.Config) -> float:
    """The cap of every command (Pa): the smallest configured ``max_pressure_pa``."""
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


def settled(w: F64, st: Settling) -> bool:
    """Whether the window ``w`` (samples, n, 3) is settled (module documentation)."""
    h = len(w) // 2
    drift = np.abs(w[:h].mean(axis=0) - w[h:].mean(axis=0))
    noise = 0.5 * np.mean(np.diff(w, axis=0) ** 2, axis=0)
    motion = np.sqrt(np.maximum(w.var(axis=0) - noise, 0.0))
    tol = np.array([st.tolerance_rad, st.tolerance_rad, st.tolerance_m])
    return bool(np.all(drift < tol) and np.all(motion < tol))


@dataclass(frozen=True)
class Step:
    """One pattern to hold: its pressures (n, 4) Pa (clamped by the caller to what the
    supervisor lets through), its name in the progress lines, and what it means to the caller."""

    pressures: F64
    label: str
    key: Any = None


@dataclass
class Held:
    """A settled step: the mean coordinates ``(n, 3)``, the standard error of that mean (the
    window's spread over √samples), the tip (m), when it settled (s since the step began), and
    the tip's path from the end of the ramp until then: its times (s since the ramp ended) and
    positions ``(T, 3)`` (m), fresh measurements only."""

    step: Step
    coords: F64
    sem: F64
    tip_m: F64
    settle_s: float
    trace_s: F64
    trace_tip_m: F64


class Program:
    """The steps as the runner's open-loop program: each step's pattern is commanded (the
    supervisor slew-limits it), then the fresh estimates are collected until the last
    ``window_s`` of them is settled; then the next step, and None after the last (the run ends,
    vented). A step that does not settle within ``timeout_s`` raises :class:`NotSettled`."""

    def __init__(
        self,
        steps: list[Step],
        n: int,
        slew_pa_s: float,
        settling: Settling,
        report: Callable[[str], None] | None = None,
    ) -> None:
        if not steps:
            raise ValueError("steps: none to hold")
        self.steps, self.n, self.slew, self.st = steps, n, slew_pa_s, settling
        self.report = report
        self.held: list[Held] = []
        self.i = 0
        self._begin(0.0, np.zeros((n, 4)))

    def _begin(self, t: float, previous: F64) -> None:
        self.t0 = t
        ramp = float(np.max(np.abs(self.steps[self.i].pressures - previous))) / self.slew
        self.ready = t + ramp
        self.times: list[float] = []
        self.xs: list[F64] = []
        self.tips: list[F64] = []

    def __call__(self, t: float, m: puj.io.Measurement, fresh: bool, q: F64 | None) -> F64 | None:
        step = self.steps[self.i]
        if fresh and q is not None and np.all(np.isfinite(q)) and t >= self.ready:
            self.times.append(t)
            self.xs.append(coords(q, self.n))
            self.tips.append(m.frames[-1, :3, 3].copy())
            w0 = int(np.searchsorted(self.times, t - self.st.window_s))
            w = np.array(self.xs[w0:])
            if (
                t - self.ready >= self.st.window_s
                and len(w) >= max(self.st.min_samples, 2)
                and settled(w, self.st)
            ):
                took = self.times[w0] - self.t0
                self.held.append(
                    Held(step, w.mean(axis=0), w.std(axis=0) / np.sqrt(len(w)),
                         np.mean(self.tips[w0:], axis=0), took,
                         np.array(self.times) - self.ready, np.array(self.tips))
                )  # fmt: skip
                if self.report is not None:
                    self.report(
                        f"{self.i + 1}/{len(self.steps)} {step.label}: settled after {took:.1f} s"
                    )
                self.i += 1
                if self.i == len(self.steps):
                    return None
                self._begin(t, step.pressures)
                return self.steps[self.i].pressures
        if t - self.t0 > self.st.timeout_s:
            raise NotSettled(f"{step.label} did not settle within {self.st.timeout_s:g} s")
        return step.pressures


def run_steps(
    config: puj.Config,
    source: Any,
    sink: Any,
    steps: list[Step],
    *,
    clock: Any | None = None,
    settling: Settling | None = None,
    record: str | os.PathLike[str] | None = None,
    report: Callable[[str], None] | None = None,
) -> tuple[list[Held], Any]:
    """Holds ``steps`` in turn through ``Runner.run_program`` on ``source``/``sink`` (``clock``:
    the rig's in simulation, else the wall clock), and returns the held steps and the run's
    report. Raises ``KeyboardInterrupt`` after a Ctrl-C (vented, the recording finished),
    :class:`Untracked` naming the body when the supervisor vented on an untracked one,
    :class:`NotSettled` for a step that did not settle, ``OSError`` for any other fault."""
    st = settling or Settling()
    program = Program(steps, config.segments, slew_rate(config), st, report)
    runner = Runner(config, source, sink, clock=clock, record=record)
    run = runner.run_program(program, len(steps) * (st.timeout_s + 1.0) + 10.0)
    if run.interrupted:
        raise KeyboardInterrupt
    if run.fault:
        bodies = sorted({int(i) for i in re.findall(r"frame (\d+) not valid", run.fault)})
        if bodies:
            names = ", ".join(f"segment {i}'s body" if i else "the base's body" for i in bodies)
            raise Untracked(f"{names} not tracked (vented): {run.fault}", bodies)
        raise OSError(f"the run ended in a fault (vented): {run.fault}")
    return program.held, run
