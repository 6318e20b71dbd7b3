"""Stiffness calibration (``puj calibrate``): excite the arm with pressure patterns, estimate the
PUJ configuration from the measured frames, and fit the diagonal stiffness ``K`` that maps
``(θ1, θ2, d1 + d2)`` to ``(τ_y, τ_x, F_z)`` per segment by least squares.

It talks to the arm only through a command sink, a measurement source and a clock, so the same
code calibrates the simulated arm (``puj.experiments.calibrate``) and a real one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

import puj

from .io import Clock, Sink, Source
from .util import F64, progress


@dataclass(frozen=True)
class Excitation:
    """Pressure patterns (fractions of the maximum pressure) applied to every segment at once."""

    levels: tuple[float, ...] = (0.15, 0.3)
    settle_s: float = 6.0
    average_s: float = 1.0

    def patterns(self, p_max: float, n: int) -> list[F64]:
        out = [np.zeros((n, 4))]
        for lv in self.levels:
            for py, px, pz in ((lv, 0, 0), (-lv, 0, 0), (0, lv, 0), (0, -lv, 0), (0, 0, lv)):
                p = puj.chambers_from_components(py * p_max, px * p_max, pz * p_max)
                out.append(np.tile(p, (n, 1)))
        return out


def measure(
    source: Source,
    sink: Sink,
    clock: Clock,
    pressures: F64,
    exc: Excitation,
    period: float,
    arm: puj.Arm,
) -> F64:
    """Commands ``pressures``, waits ``settle_s``, and returns the mean q over ``average_s``."""
    sink.write(pressures)
    t0 = clock.now()
    ticks = int(round((exc.settle_s + exc.average_s) / period))
    qs = []
    last = None
    for k in range(1, ticks + 1):
        clock.wait_until(t0 + k * period)
        last = source.read() or last
        if k * period >= exc.settle_s - 1e-9 and last is not None:
            qs.append(arm.estimate(last.frames))
    if not qs:
        raise RuntimeError("calibration: no measurement arrived while the pattern was held")
    return np.mean(qs, axis=0)


def fit(q_rest: F64, qs: F64, torques: F64) -> tuple[F64, F64]:
    """Diagonal least squares per segment and component: ``τ = k · (x − x_rest)`` with
    ``x = (θ1, θ2, d1 + d2)``. qs (P, 4n), torques (P, n, 3) → K (n, 3) and R² (n, 3).

    Eq. (7) counts only ``p_z`` in ``F_z``, although bending pressures lengthen a segment too;
    so that ``k_d`` means what the controller assumes, it is fitted on the patterns without
    bending (``τ_y = τ_x = 0``) only.
    """
    n = q_rest.size // 4

    def coords(q: F64) -> F64:
        q = q.reshape(-1, n, 4)
        return np.stack([q[..., 1], q[..., 2], q[..., 0] + q[..., 3]], axis=-1)

    dx = coords(qs) - coords(q_rest)
    w = np.ones_like(torques)
    w[..., 2] = np.all(torques[..., :2] == 0, axis=-1)
    k = np.sum(w * dx * torques, axis=0) / np.maximum(np.sum(w * dx * dx, axis=0), 1e-300)
    resid = w * (torques - k * dx)
    mean = np.sum(w * torques, axis=0) / np.maximum(w.sum(axis=0), 1)
    ss = np.sum(w * (torques - mean) ** 2, axis=0)
    r2 = 1 - np.sum(resid**2, axis=0) / np.where(ss > 0, ss, 1.0)
    return k, r2


def calibrate(
    config: puj.Config,
    source: Source,
    sink: Sink,
    clock: Clock,
    exc: Excitation | None = None,
) -> dict[str, Any]:
    """Runs the excitation and returns ``{"stiffness": (n, 3), "r2": (n, 3), ...}``."""
    exc = exc or Excitation()
    ctl = puj.TaskSpaceController(config)
    arm = puj.Arm(config)
    n = config.segments
    period = 1.0 / ctl.rate_hz
    patterns = exc.patterns(ctl.pressure_limits[1], n)
    qs = np.array(
        [
            measure(source, sink, clock, p, exc, period, arm)
            for p in progress(patterns, len(patterns), "calibrate")
        ]
    )
    torques = np.array([ctl.torques_of(p) for p in patterns])
    k, r2 = fit(qs[0], qs[1:], torques[1:])
    sink.vent()
    return {"stiffness": k, "r2": r2, "patterns": len(patterns), "q": qs}


def to_toml(k: F64) -> str:
    """A ``[controller]`` fragment to lay over a configuration (``Config.merged``)."""
    rows = ",\n".join(f"  [{a:.6g}, {b:.6g}, {c:.6g}]" for a, b, c in k)
    return (
        "# Written by `puj calibrate`: (k_θ1, k_θ2, k_d) per segment,\n"
        "# N·m/rad, N·m/rad, N/m, fitted by least squares.\n"
        f"[controller]\nstiffness = [\n{rows},\n]\n"
    )
