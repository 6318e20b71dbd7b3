"""What one sweep run does: the sweep experiments and `puj experiment`'s, behind one interface.

A sweep experiment takes a validated configuration, its parameters and the run's seed, and
returns its metrics (name → float). It raises :class:`RunFailed` for a run that ran but did not
work (the loop diverged, the supervisor latched a fault), with the metrics it has; any other
exception is a run that raised. Both are recorded and the sweep goes on.

* ``step``: the closed loop of ``puj run --sim`` (:class:`puj.io.Runner` on
  :class:`puj.io.SimulatedRig`: 0.2 mm marker noise, cameras at 120 Hz with 10 ms latency,
  50 ms valves) from rest to one target, under a tip load the controller does not know;
  settling, overshoot, ringing and final error of the true tip.
* ``noop``: does nothing but draw one number from the run's seed (engine overhead, tests).
* any name of ``puj experiment`` (``reach``, ``track``, ...): that study on the run's
  configuration, its ``summary.json`` numbers as metrics (they seed themselves; ``quick`` is
  its ``--quick``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._core import SIM_CAPTURE_HZ, Config


class RunFailed(Exception):
    """A run that ran but failed (``status`` ``"diverged"`` or ``"fault"``), with its metrics."""

    def __init__(self, status: str, message: str, metrics: dict[str, float]):
        super().__init__(message)
        self.status = status
        self.metrics = metrics


RunFn = Callable[[Config, dict[str, Any], int, bool, "Path | None"], dict[str, float]]


@dataclass(frozen=True)
class Experiment:
    """A runnable sweep experiment: parameters with defaults, the metrics it reports (None:
    known only after a run), a configuration fragment its parameters imply, and ``run``."""

    name: str
    run: RunFn
    defaults: dict[str, Any] = field(default_factory=dict)
    metrics: tuple[str, ...] | None = None
    writes_files: bool = False
    implied_config: Callable[[dict[str, Any]], str] | None = None

    def config_defaults(self, params: dict[str, Any]) -> str:
        """Configuration laid under the spec's own keys (the spec's keys win)."""
        return self.implied_config(params) if self.implied_config else ""


# ---- step ---------------------------------------------------------------------------------

STEP_DEFAULTS: dict[str, Any] = {
    "target": 0,  # index into the targets drawn with target_seed (as `puj experiment reach`)
    "target_seed": 2026,
    "target_m": [],  # or an explicit tip target [x, y, z] (m, world frame)
    "tip_mass_kg": 0.0,
    "noise_m": 0.2e-3,  # motion-capture marker noise (m), as `puj run --sim`
    "latency_s": 0.01,
    "capture_hz": SIM_CAPTURE_HZ,  # the cameras' frame rate, as `puj run --sim` (0: per tick)
    "valve_time_constant_s": 0.05,
    "pivot_offset_m": 0.0,
    "tell_estimator": True,  # estimation.position_noise_m = noise_m (unless the spec sets it)
    "duration_s": 12.0,  # quick: a third
    "window_s": 2.0,  # the final window of steady_error_m and ringing_m (quick: a third)
    "settle_fraction": 0.1,  # settling_time_s: within this fraction of the initial error
    "settle_band_m": 1e-3,  # band_settling_time_s: within this distance
    "diverged_fraction": 0.5,  # diverged: error in the final window above this × initial
}
STEP_METRICS = (
    "initial_error_m",
    "final_error_m",
    "steady_error_m",
    "max_error_m",
    "settling_time_s",
    "band_settling_time_s",
    "overshoot_m",
    "ringing_m",
    "safety_events",
)


def _step_config(params: dict[str, Any]) -> str:
    if not params.get("tell_estimator", True):
        return ""
    return f"[estimation]\nposition_noise_m = {float(params['noise_m'])!r}\n"


def step_target(config: Config, params: dict[str, Any]) -> np.ndarray:
    """The run's tip target (3,) m: ``target_m``, or target number ``target`` of the random
    inflations drawn with ``target_seed`` (static, unloaded, as ``puj experiment reach``)."""
    if len(params["target_m"]):
        t = np.asarray(params["target_m"], dtype=float)
        if t.shape != (3,) or not np.isfinite(t).all():
            raise ValueError(f"target_m = {params['target_m']!r}: expected three finite numbers")
        return t
    from ..experiments.reach import targets

    k = int(params["target"])
    if k < 0:
        raise ValueError(f"target = {k} must be ≥ 0")
    goals, _ = targets(config, k + 1, seed=int(params["target_seed"]))
    return np.asarray(goals[k])


def run_step(
    config: Config, params: dict[str, Any], seed: int, quick: bool, workdir: Path | None
) -> dict[str, float]:
    from ..experiments._closed_loop import settling_time
    from ..io import Runner, SimulatedRig

    p = params
    duration = float(p["duration_s"]) / (3.0 if quick else 1.0)
    window = float(p["window_s"]) / (3.0 if quick else 1.0)
    target = step_target(config, p)
    rig = SimulatedRig(
        config,
        tip_mass_kg=float(p["tip_mass_kg"]),
        pivot_offset_m=float(p["pivot_offset_m"]),
        noise_m=float(p["noise_m"]),
        latency_s=float(p["latency_s"]),
        capture_hz=float(p["capture_hz"]),
        valve_time_constant_s=float(p["valve_time_constant_s"]),
        seed=seed,
    )
    report = Runner(config, rig, rig).run(target, duration)
    tr = report.trace
    t = np.asarray(tr["time_s"])
    # Row k of true_tip_m is the arm at the start of tick k (before its command).
    err_vec = np.asarray(tr["target_m"]) - np.asarray(tr["true_tip_m"])
    err = np.linalg.norm(err_vec, axis=1)
    e0 = float(err[0])
    u = err_vec[0] / e0 if e0 > 0 else np.zeros(3)
    last = t >= t[-1] - window
    finite = bool(np.isfinite(err).all())
    band = float(p["settle_band_m"])
    outside = np.nonzero(~(err <= band))[0]
    if len(outside) == 0:
        band_t = 0.0
    else:
        k = outside[-1] + 1
        band_t = float(t[k]) if k < len(t) else math.nan
    metrics = {
        "initial_error_m": e0,
        "final_error_m": float(err[-1]),
        "steady_error_m": float(err[last].mean()),
        "max_error_m": float(err.max()),
        "settling_time_s": settling_time(t, err, float(p["settle_fraction"])),
        "band_settling_time_s": band_t,
        # How far the tip passed the target along the way it came (m).
        "overshoot_m": float(max(0.0, -(err_vec @ u).min())),
        "ringing_m": float(np.ptp(err[last])),
        "safety_events": float(sum(1 for e in report.events if e["to"] not in ("stopped",))),
    }
    if report.fault:
        raise RunFailed("fault", f"the supervisor latched a fault: {report.fault}", metrics)
    worst = float(err[last].max()) if finite else math.inf
    if worst > float(p["diverged_fraction"]) * e0:
        raise RunFailed(
            "diverged",
            f"diverged: the error in the last {window:g} s reaches {worst * 1e3:.3g} mm "
            f"(> {p['diverged_fraction']} × the initial {e0 * 1e3:.3g} mm)",
            metrics,
        )
    return metrics


# ---- noop ---------------------------------------------------------------------------------


def run_noop(
    config: Config, params: dict[str, Any], seed: int, quick: bool, workdir: Path | None
) -> dict[str, float]:
    if params["sleep_s"] > 0:
        time.sleep(float(params["sleep_s"]))
    return {"draw": float(np.random.default_rng(seed).random()), "x": float(params["x"])}


# ---- `puj experiment` ---------------------------------------------------------------------


def _wrapped(name: str) -> RunFn:
    def run(
        config: Config, params: dict[str, Any], seed: int, quick: bool, workdir: Path | None
    ) -> dict[str, float]:
        from ..experiments import get

        if workdir is None:
            raise ValueError(f"experiment {name!r} writes files: it needs a run directory")
        workdir.mkdir(parents=True, exist_ok=True)
        cfg_path = workdir / "config.toml"
        cfg_path.write_text(config.to_toml())
        summary = get(name)(workdir, quick=quick, config=cfg_path)
        return flatten_numbers(summary)

    return run


def flatten_numbers(obj: Any, prefix: str = "") -> dict[str, float]:
    """The finite-or-not scalar numbers of a nested summary, keys joined by ``/`` (no dots, so
    a metric is never mistaken for a configuration key); wall times are left out (they are not
    results)."""
    out: dict[str, float] = {}
    if isinstance(obj, dict):
        for k, v in obj.items():
            if str(k) == "wall_time_s":
                continue
            out.update(flatten_numbers(v, f"{prefix}{k}/"))
    elif isinstance(obj, bool):
        out[prefix.rstrip("/")] = float(obj)
    elif isinstance(obj, int | float | np.integer | np.floating):
        out[prefix.rstrip("/")] = float(obj)
    return out


def get_experiment(name: str) -> Experiment:
    """The sweep experiment ``name`` (a sweep experiment or one of `puj experiment`'s)."""
    from ..experiments import EXPERIMENTS

    if name in SWEEP_EXPERIMENTS:
        return SWEEP_EXPERIMENTS[name]
    if name in EXPERIMENTS:
        return Experiment(name, _wrapped(name), writes_files=True)
    known = ", ".join([*SWEEP_EXPERIMENTS, *sorted(EXPERIMENTS)])
    raise ValueError(f"experiment = {name!r}: unknown; expected one of {known}")


SWEEP_EXPERIMENTS: dict[str, Experiment] = {
    "step": Experiment("step", run_step, STEP_DEFAULTS, STEP_METRICS, implied_config=_step_config),
    "noop": Experiment("noop", run_noop, {"x": 0.0, "sleep_s": 0.0}, ("draw", "x")),
}
