"""The closed loop: read → update → write at a fixed rate, with the measured period passed in.

The loop talks to two interfaces, so that the same code drives the simulated arm and a real one:

* a :class:`MeasurementSource` gives ``(timestamp_s, frames (n+1, 4, 4))``;
* a :class:`CommandSink` takes chamber pressures ``(n, 4)`` in Pa.

:class:`SimulatedArm` implements both on top of the dynamic Cosserat-rod simulator: frames at the
control rate as a motion-capture system reports them (optional pivot offset, marker noise and
latency) and valves with a first-order pressure lag. A :class:`Clock` decides what "waiting for
the next tick" means: advancing the simulation, or sleeping on the wall clock.
"""

from __future__ import annotations

import math
import os
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from ._core import Config
from .mocap import SimulatedMocap

F64 = NDArray[np.float64]


class MeasurementSource(Protocol):
    def read(self) -> tuple[float, F64]:
        """The newest measurement: timestamp (s) and segment-end frames (n+1, 4, 4)."""
        ...


class CommandSink(Protocol):
    def write(self, pressures: F64) -> None:
        """Commands chamber pressures (n, 4) in Pa."""
        ...


class Clock(Protocol):
    def now(self) -> float: ...
    def wait(self, dt: float) -> None:
        """Returns when ``dt`` seconds have passed since the previous tick."""
        ...


class WallClock:
    """Real time: sleeps until the next period (drift-free, skips ticks it has overrun)."""

    def __init__(self) -> None:
        self._next = time.monotonic()

    def now(self) -> float:
        return time.monotonic()

    def wait(self, dt: float) -> None:
        self._next += dt
        delay = self._next - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        else:  # overrun: start the next period now instead of bursting to catch up
            self._next = time.monotonic()


@dataclass
class Valves:
    """First-order lag between commanded and actual chamber pressure (time constant in s)."""

    time_constant_s: float = 0.05
    actual: F64 | None = None

    def advance(self, command: F64, dt: float) -> F64:
        if self.actual is None:
            self.actual = np.zeros_like(command)
        if self.time_constant_s <= 0:
            self.actual = command.copy()
        else:
            a = 1.0 - math.exp(-dt / self.time_constant_s)
            self.actual = self.actual + a * (command - self.actual)
        return self.actual


@dataclass
class SimulatedArm:
    """The dynamic simulator behind simulated motion capture and simulated valves.

    Implements :class:`MeasurementSource`, :class:`CommandSink` and :class:`Clock` (waiting
    advances the simulation). Loads are unknown to the controller: they live only here.
    """

    config: Config | str | os.PathLike[str]
    tip_mass_kg: float = 0.0
    tip_spring: tuple[tuple[float, float, float], float] | None = None
    mocap: SimulatedMocap = field(default_factory=SimulatedMocap)
    latency_s: float = 0.0
    valves: Valves = field(default_factory=Valves)
    start_pressures: F64 | None = None

    def __post_init__(self) -> None:
        from .sim import SoftArmSim

        if not (math.isfinite(self.latency_s) and self.latency_s >= 0):
            raise ValueError(f"latency_s = {self.latency_s} must be a finite number ≥ 0")
        self.sim = SoftArmSim(self.config)
        n = self.sim.n_segments
        p0 = np.zeros((n, 4)) if self.start_pressures is None else np.asarray(self.start_pressures)
        rest = self.sim.solve_static(p0, tip_mass=self.tip_mass_kg)
        if not rest.converged:
            raise RuntimeError(f"initial static state did not converge ({rest.residual:.2e})")
        self.sim.reset(rest)
        self.sim.set_pressures(p0)
        self.sim.set_loads(tip_mass=self.tip_mass_kg, tip_spring=self.tip_spring)
        self.valves.actual = p0.astype(np.float64).copy()
        self._command = p0.astype(np.float64).copy()
        self._history: deque[tuple[float, F64]] = deque()
        self._record()

    def _record(self) -> None:
        self._history.append((self.sim.time, self.mocap.measure(self.sim.frames())))

    def now(self) -> float:
        return float(self.sim.time)

    def read(self) -> tuple[float, F64]:
        """The newest measurement at least ``latency_s`` old."""
        cutoff = self.sim.time - self.latency_s + 1e-12
        while len(self._history) > 1 and self._history[1][0] <= cutoff:
            self._history.popleft()
        return self._history[0]

    def write(self, pressures: F64) -> None:
        p = np.asarray(pressures, dtype=np.float64)
        if not np.isfinite(p).all():
            raise ValueError("pressures: non-finite command refused")
        self._command = p.copy()

    def wait(self, dt: float) -> None:
        self.sim.set_pressures(self.valves.advance(self._command, dt))
        self.sim.step(dt)
        self._record()

    def true_frames(self) -> F64:
        return self.sim.frames()

    def set_loads(
        self,
        tip_mass_kg: float | None = None,
        tip_spring: tuple[tuple[float, float, float], float] | None = None,
    ) -> None:
        """Changes the (unknown to the controller) loads mid-run: a tip mass (kg) and/or a
        spring ``(anchor (3,) m, stiffness N/m)`` pulling the tip towards its anchor."""
        if tip_mass_kg is not None:
            self.tip_mass_kg = tip_mass_kg
        self.tip_spring = tip_spring
        self.sim.set_loads(tip_mass=self.tip_mass_kg, tip_spring=self.tip_spring)


class Controller(Protocol):
    def update(
        self, frames: F64, target: F64, dt: float, target_velocity: F64 | None = None
    ) -> F64: ...


@dataclass
class Trace:
    """What one run of the loop recorded, one row per tick."""

    time_s: F64
    tip_m: F64  # (T, 3) true tip position (measured for hardware)
    target_m: F64  # (T, 3)
    pressures_pa: F64  # (T, n, 4)

    @property
    def error_m(self) -> F64:
        return np.linalg.norm(self.tip_m - self.target_m, axis=1)


Reference = Callable[[float], tuple[F64, F64 | None]]


def run(
    controller: Controller,
    source: MeasurementSource,
    sink: CommandSink,
    clock: Clock,
    reference: Reference,
    duration_s: float,
    rate_hz: float,
    truth: Callable[[], F64] | None = None,
    on_tick: Callable[[int, int], None] | None = None,
) -> Trace:
    """Runs read → update → write for ``duration_s`` at ``rate_hz``.

    ``reference(t)`` gives the target (a position (3,) or a pose (4, 4)) and its velocity (6,)
    or None; ``truth()`` the true frames to record (the measured ones when None).
    """
    period = 1.0 / rate_hz
    ticks = int(round(duration_s * rate_hz))
    t0 = clock.now()
    last = t0 - period
    times, tips, targets, commands = [], [], [], []
    for k in range(ticks):
        now = clock.now()
        dt = now - last if now > last else period
        last = now
        _, frames = source.read()
        target, velocity = reference(now - t0)
        p = controller.update(frames, target, dt, target_velocity=velocity)
        sink.write(p)
        f = truth() if truth is not None else frames
        times.append(now - t0)
        tips.append(f[-1][:3, 3])
        t = np.asarray(target)
        targets.append(t[:3, 3] if t.shape == (4, 4) else t)
        commands.append(p)
        clock.wait(period)
        if on_tick is not None:
            on_tick(k, ticks)
    return Trace(np.array(times), np.array(tips), np.array(targets), np.array(commands))
