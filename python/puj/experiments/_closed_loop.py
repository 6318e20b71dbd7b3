"""Shared pieces of the closed-loop experiments: controllers, plants, metrics."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

import puj
from puj.io import SIM_CAPTURE_HZ, Runner, SimulatedRig

from ._common import F64

MODELS = ("puj", "baseline")
LOADS_KG = {"0g": 0.0, "100g": 0.1, "200g": 0.2, "500g": 0.5}


@dataclass(frozen=True)
class Plant:
    """How the simulated arm is measured and actuated (the controller knows none of it)."""

    mocap_noise_m: float = 0.2e-3
    mocap_pivot_offset_m: float = 0.0
    latency_s: float = 0.01
    # The cameras' own frame rate (`puj run --sim`'s): at 20 Hz a tick then reads a capture
    # 10 ms + up to one camera frame old, not the previous tick's.
    capture_hz: float = SIM_CAPTURE_HZ
    valve_time_constant_s: float = 0.05
    seed: int = 11

    def describe(self) -> dict[str, float]:
        return {
            "mocap_marker_noise_m": self.mocap_noise_m,
            "mocap_pivot_offset_m": self.mocap_pivot_offset_m,
            "latency_s": self.latency_s,
            "capture_hz": self.capture_hz,
            "valve_time_constant_s": self.valve_time_constant_s,
        }

    def arm(
        self, config: puj.Config, tip_mass_kg: float, start_pressures: F64 | None = None
    ) -> SimulatedRig:
        return SimulatedRig(
            config,
            tip_mass_kg=tip_mass_kg,
            pivot_offset_m=self.mocap_pivot_offset_m,
            noise_m=self.mocap_noise_m,
            seed=self.seed,
            latency_s=self.latency_s,
            capture_hz=self.capture_hz,
            valve_time_constant_s=self.valve_time_constant_s,
            start_pressures=start_pressures,
        )


@dataclass
class Trace:
    """One closed-loop run, one row per tick: the true tip after the tick (the simulated arm),
    the target and the command of the tick."""

    time_s: F64
    tip_m: F64  # (T, 3)
    target_m: F64  # (T, 3)
    pressures_pa: F64  # (T, n, 4)

    @property
    def error_m(self) -> F64:
        return np.linalg.norm(self.tip_m - self.target_m, axis=1)


def controller(
    config: puj.Config, model: str, position_noise_m: float = Plant.mocap_noise_m
) -> puj.TaskSpaceController:
    """The PUJ controller, or the same law on the PCC Jacobian (``model="baseline"``). Its
    estimator expects the plant's motion-capture noise (``[estimation] position_noise_m``)."""
    name = {"puj": "puj", "baseline": "pcc"}[model]
    return puj.TaskSpaceController(
        config.merged(
            f'[controller]\nmodel = "{name}"\n'
            f"[estimation]\nposition_noise_m = {position_noise_m!r}\n"
        )
    )


def run_plant(
    config: puj.Config,
    ctl: puj.TaskSpaceController,
    plant: SimulatedRig,
    reference: Any,
    duration_s: float,
    on_tick: Callable[[int, int], object] | None = None,
) -> Trace:
    """Runs the shared loop (:class:`puj.io.Runner`) of ``ctl`` on ``plant`` for ``duration_s``.

    ``reference`` is anything ``Runner.run`` takes. The run has one tick more than
    ``duration_s`` asks for, so that row k holds the true tip *after* tick k (the loop records
    the arm at the start of each tick).
    """
    ticks = int(round(duration_s * ctl.rate_hz))
    runner = Runner(config, plant, plant, controller=ctl)
    report = runner.run(reference, (ticks + 1) / ctl.rate_hz, progress=on_tick, progress_every=1)
    if report.fault:
        raise RuntimeError(f"closed-loop run faulted: {report.fault}")
    tr = report.trace
    return Trace(
        tr["time_s"][:ticks],
        tr["true_tip_m"][1 : ticks + 1],
        tr["target_m"][:ticks],
        tr["pressures_pa"][:ticks],
    )


def settling_time(t: F64, err: F64, fraction: float = 0.1) -> float:
    """First time after which the error stays within ``fraction`` of its initial value."""
    bound = fraction * err[0]
    outside = np.nonzero(err > bound)[0]
    if len(outside) == 0:
        return 0.0
    k = outside[-1] + 1
    return float(t[k]) if k < len(t) else math.nan


def steady_error(t: F64, err: F64, window_s: float) -> float:
    """Mean error over the last ``window_s`` seconds."""
    return float(err[t >= t[-1] - window_s].mean())
