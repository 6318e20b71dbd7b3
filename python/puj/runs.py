"""Closed-loop runs as the command line makes them: ``puj run``, ``puj replay``, ``puj plot``.

A run is the shared Rust loop (:mod:`puj.io`) on the simulated rig (``--sim``) or on the
configured drivers, towards a fixed target or a CSV trajectory, optionally recorded to MCAP.
"""

from __future__ import annotations

import math
import os
import signal
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from ._core import Config, TaskSpaceController
from .io import Runner, RunReport, SimulatedRig, Trajectory

STATES = ("run", "hold", "stopped", "fault")


def parse_target(text: str) -> np.ndarray:
    """``"X,Y,Z"`` (m) → (3,) array; errors name the argument."""
    parts = text.split(",")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise ValueError(f"--target {text!r}: expected three numbers X,Y,Z in metres") from None
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise ValueError(f"--target {text!r}: expected three finite numbers X,Y,Z in metres")
    return np.array(values)


@contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM raises KeyboardInterrupt inside the block, so the loop stops and vents."""

    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    try:
        previous = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def sim_rig(config: Config, seed: int = 0) -> SimulatedRig:
    """The rig of ``puj run --sim``: 0.2 mm marker noise, 10 ms latency, 50 ms valves."""
    return SimulatedRig(config, noise_m=0.2e-3, latency_s=0.01, seed=seed)


def run(
    config: Config,
    *,
    sim: bool,
    target: np.ndarray | None,
    trajectory: Trajectory | None,
    duration_s: float,
    record: Path | None = None,
    progress: bool = True,
) -> RunReport:
    """One run of the loop; the summary is printed by :func:`summary`."""
    if not sim:
        raise ValueError(
            "puj run without --sim needs motion-capture and valve drivers ([mocap], [valves]); "
            "use --sim for the simulated arm"
        )
    reference: Any = trajectory if trajectory is not None else target
    if reference is None:
        raise ValueError("give --target X,Y,Z or --trajectory F.csv")
    rig = sim_rig(config)
    runner = Runner(config, rig, rig, record=record)
    bar = None
    if progress and sys.stderr.isatty():
        from tqdm import tqdm

        rate = TaskSpaceController(config).rate_hz
        bar = tqdm(total=int(round(duration_s * rate)), unit="tick")

    def tick(k: int, total: int) -> None:
        if bar is not None:
            bar.n = k
            bar.refresh()

    try:
        with sigterm_as_interrupt():
            report = runner.run(reference, duration_s, progress=tick)
    finally:
        if bar is not None:
            bar.close()
    return report


def summary(report: RunReport, record: Path | None = None) -> str:
    """A one-screen summary of a run."""
    lines = [
        f"ticks {report.ticks}, overruns {report.overruns}, "
        f"max lateness {report.max_lateness_s * 1e3:.2f} ms",
    ]
    if report.final_true_error_m is not None:
        lines.append(f"final error (simulated arm): {report.final_true_error_m * 1e3:.2f} mm")
    if math.isfinite(report.final_error_m):
        lines.append(f"final error (measured): {report.final_error_m * 1e3:.2f} mm")
    st = report.stages
    lines.append(
        "per tick (p50 / p99 µs): "
        + ", ".join(f"{k} {v['p50_ns'] / 1e3:.1f}/{v['p99_ns'] / 1e3:.1f}" for k, v in st.items())
    )
    for e in report.events:
        lines.append(f"  t={e['time_s']:.3f} s  {e['from']} → {e['to']}: {e['cause']}")
    if report.interrupted:
        lines.append("interrupted: the valves were vented")
    if report.fault:
        lines.append(f"FAULT: {report.fault} (the valves were vented)")
    if record is not None:
        lines.append(f"recorded to {record}")
    return "\n".join(lines)


def exit_code(report: RunReport) -> int:
    """0 for a clean end or an interruption, 1 for a latched fault."""
    return 1 if report.fault else 0


def config_from(path: os.PathLike[str] | str | None) -> Config:
    return Config.paper_arm() if path is None else Config.load(path)
