"""Shared pieces of the closed-loop experiments: controllers, plants, metrics."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

import puj
from puj.loop import SimulatedArm, Trace, Valves, run
from puj.mocap import SimulatedMocap

from ._common import F64

MODELS = ("puj", "baseline")
LOADS_KG = {"0g": 0.0, "100g": 0.1, "200g": 0.2, "500g": 0.5}


@dataclass(frozen=True)
class Plant:
    """How the simulated arm is measured and actuated (the controller knows none of it)."""

    mocap_noise_m: float = 0.2e-3
    mocap_pivot_offset_m: float = 0.0
    latency_s: float = 0.01
    valve_time_constant_s: float = 0.05
    seed: int = 11

    def describe(self) -> dict[str, float]:
        return {
            "mocap_marker_noise_m": self.mocap_noise_m,
            "mocap_pivot_offset_m": self.mocap_pivot_offset_m,
            "latency_s": self.latency_s,
            "valve_time_constant_s": self.valve_time_constant_s,
        }

    def arm(
        self, config: puj.Config, tip_mass_kg: float, start_pressures: F64 | None = None
    ) -> SimulatedArm:
        return SimulatedArm(
            config,
            tip_mass_kg=tip_mass_kg,
            mocap=SimulatedMocap(
                pivot_offset_m=self.mocap_pivot_offset_m, noise_m=self.mocap_noise_m, seed=self.seed
            ),
            latency_s=self.latency_s,
            valves=Valves(self.valve_time_constant_s),
            start_pressures=start_pressures,
        )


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


def chambers(py: float, px: float, pz: float = 0.0) -> F64:
    """Chamber pressures [p1..p4] (Pa) of bending components (DESIGN.md §4.7, one-sided)."""
    a, b, c, d = max(py, 0.0), max(-py, 0.0), max(px, 0.0), max(-px, 0.0)
    return np.array([a + c + pz, b + c + pz, a + d + pz, b + d + pz])


def run_plant(
    config: puj.Config,
    ctl: puj.TaskSpaceController,
    plant: SimulatedArm,
    reference,
    duration_s: float,
    on_tick=None,
) -> Trace:
    return run(
        ctl,
        plant,
        plant,
        plant,
        reference,
        duration_s,
        ctl.rate_hz,
        truth=plant.true_frames,
        on_tick=on_tick,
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
