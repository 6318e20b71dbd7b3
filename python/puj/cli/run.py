"""Closed-loop runs as the command line makes them: ``puj run``, ``puj replay``, ``puj plot``.

A run is the shared Rust loop (:mod:`puj.io`) on the simulated rig (``--sim``) or on the
configured drivers (``[mocap]``, ``[valves]``; e.g. ``configs/emulated.toml`` against
``puj emulate``), towards a fixed target or a CSV trajectory, optionally recorded to MCAP and
served live to Foxglove (``--live``; ``--sim --pace`` runs the simulated arm in real time).

The first Ctrl-C (or SIGTERM) stops the loop, which vents; later ones are ignored until the
summary is printed, and the run exits 0 with ``interrupted: the valves were vented``.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from .._core import Config, TaskSpaceController, Valves
from ..io import Runner, RunReport, SimulatedRig, Trajectory
from ..util import config_from, interrupt_once
from . import add_config_argument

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


def sim_rig(config: Config, seed: int = 0) -> SimulatedRig:
    """The rig of ``puj run --sim`` (:meth:`SimulatedRig.for_sim_run`)."""
    return SimulatedRig.for_sim_run(config, seed=seed)


def run(
    config: Config,
    *,
    sim: bool,
    target: np.ndarray | None,
    trajectory: Trajectory | None,
    duration_s: float,
    record: Path | None = None,
    progress: bool = True,
    valves_status: dict[str, Any] | None = None,
    live: str | None = None,
    pace: bool = False,
    wait: str | None = None,
) -> RunReport:
    """One run of the loop; the summary is printed by :func:`summary`.

    ``live``: ``"[HOST:]PORT"``, serve the run to Foxglove over its WebSocket protocol (the
    address is printed on stderr once it listens). ``pace`` (with ``sim``): hold simulated time
    to wall time. ``wait``: how the loop waits for each tick on the wall clock, ``"sleep"``,
    ``"hybrid:US"`` (default ``"hybrid:200"``) or ``"spin"`` (as ``puj-ctl run --wait``).

    ``sim``: on the simulated rig (simulated time). Otherwise on the drivers of the config:
    ``[mocap]`` (``puj.drivers.sources.open``: NatNet natively) and ``[valves]``
    (``puj.io.Valves``, native) on the wall clock — no Python inside the loop. The valves are
    vented and released on every way out; ``valves_status`` (if given) receives
    ``vent_attempts`` and ``last_vent_error`` for :func:`summary`.
    """
    reference: Any = trajectory if trajectory is not None else target
    if reference is None:
        raise ValueError("give --target X,Y,Z or --trajectory F.csv")
    if pace and not sim:
        raise ValueError("--pace: paces the simulated arm; give --sim too")
    if sim:
        rig = sim_rig(config)
        runner = _runner(config, rig, rig, record, live, pace, wait)
        return _run(runner, config, reference, duration_s, progress)
    source, valves = open_devices(config)
    try:
        runner = _runner(config, source, valves, record, live, pace, wait)
        report = _run(runner, config, reference, duration_s, progress)
    finally:
        try:
            valves.close()  # vents (again) and releases the device
        except OSError:
            pass  # counted: last_vent_error below
        if valves_status is not None:
            valves_status["vent_attempts"] = valves.vent_attempts
            valves_status["last_vent_error"] = valves.last_vent_error
    return report


def open_devices(config: Config) -> tuple[Any, Valves]:
    """The motion capture and valves of ``config`` for ``puj run`` without ``--sim``."""
    from ..drivers import sources

    missing = [s for s in ("mocap", "valves") if sources.backend(config, s) == "none"]
    if missing:
        raise ValueError(
            "puj run without --sim needs motion-capture and valve drivers: "
            + ", ".join(f'[{s}] backend is "none"' for s in missing)
            + " in the config; use --sim for the simulated arm, or configs/emulated.toml "
            "against `puj emulate`"
        )
    source = sources.open(config)
    wait = getattr(source, "wait_for_frame", None)
    if wait is not None:
        wait(2.0)  # so that the first tick has a measurement
    return source, Valves.open(config)


def _runner(
    config: Config,
    source: Any,
    sink: Any,
    record: Path | None,
    live: str | None,
    pace: bool,
    wait: str | None,
) -> Runner:
    runner = Runner(config, source, sink, record=record, live=live, pace=pace, wait=wait)
    if runner.live_address is not None:
        host, port = runner.live_address
        print(f"puj: live view on ws://{host}:{port} (Foxglove WebSocket)", file=sys.stderr)
    return runner


def _run(
    runner: Runner, config: Config, reference: Any, duration_s: float, progress: bool
) -> RunReport:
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
        # No progress callback without a bar: nothing in the loop calls Python.
        report = runner.run(reference, duration_s, progress=tick if bar is not None else None)
    finally:
        if bar is not None:
            bar.close()
    return report


def summary(
    report: RunReport, record: Path | None = None, valves_status: dict[str, Any] | None = None
) -> str:
    """A one-screen summary of a run (``valves_status``: see :func:`run`)."""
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
    j, w = report.jitter, report.input_to_write
    lines.append(
        f"period jitter (p50 / p99 / p99.9 / max µs): {j['p50_ns'] / 1e3:.1f} / "
        f"{j['p99_ns'] / 1e3:.1f} / {j['p999_ns'] / 1e3:.1f} / {j['max_ns'] / 1e3:.1f}"
    )
    if w["count"]:
        lines.append(
            f"measurement age at write (p50 / p99 µs): {w['p50_ns'] / 1e3:.1f} / "
            f"{w['p99_ns'] / 1e3:.1f}"
        )
    for e in report.events:
        lines.append(f"  t={e['time_s']:.3f} s  {e['from']} → {e['to']}: {e['cause']}")
    if report.live_dropped is not None:
        lines.append(f"live view: {report.live_dropped} messages dropped (queue full)")
    vent = vent_summary(report, valves_status)
    if report.interrupted:
        lines.append(f"interrupted: {vent}")
    last = (valves_status or {}).get("last_vent_error")
    if report.fault:
        lines.append(f"FAULT: {report.fault} ({vent})")
    if valves_status:
        lines.append(
            f"valves: {valves_status['vent_attempts']} vent attempts"
            + (f"; the last failed: {last}" if last else "; the last succeeded")
        )
    if record is not None:
        lines.append(f"recorded to {record}")
    return "\n".join(lines)


def vent_summary(report: RunReport, valves_status: dict[str, Any] | None = None) -> str:
    """What the last vent attempt returned, in the words ``puj-ctl`` prints: ``the valves were
    vented``, or ``venting FAILED after N attempts: <error naming the device>``. With
    ``valves_status`` (real valves) the valves' own count, which includes the closing vent."""
    if not valves_status:
        return str(report.vent["summary"])
    last = valves_status.get("last_vent_error")
    if last:
        return f"venting FAILED after {valves_status['vent_attempts']} attempts: {last}"
    return "the valves were vented"


def vent_failed(report: RunReport, valves_status: dict[str, Any] | None = None) -> bool:
    """Whether the last vent attempt failed (see :func:`vent_summary`)."""
    if valves_status:
        return bool(valves_status.get("last_vent_error"))
    return not report.vent["ok"]


def exit_code(report: RunReport, valves_status: dict[str, Any] | None = None) -> int:
    """0 for a clean end or an interruption with the valves vented; 1 for a latched fault or a
    vent that failed (the summary names the device)."""
    return 1 if report.fault or vent_failed(report, valves_status) else 0


def replay(path: Path, check: bool) -> int:
    """``puj replay``: re-runs the recorded controller and reports whether every command
    reproduces bit for bit; with ``check``, exit 1 unless it does."""
    from .._core import replay_recording

    r = replay_recording(path)
    cut = "" if r["complete"] else " (the file was cut: read up to its last complete chunk)"
    print(f"{path}: {r['recorded']} ticks recorded{cut}, {r['replayed']} replayed")
    if r["exact"]:
        print("every command reproduced exactly")
        return 0
    print(f"{r['mismatches']} ticks differ; first: tick {r['first_mismatch']}")
    return 1 if check else 0


def plot(path: Path, out: Path) -> list[Path]:
    """``puj plot``: tip vs target, pressures, the controller's tip-load estimate (recordings of
    layout version 3 on) and safety states over time, as PNGs in ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..recording import read

    rec = read(path)
    t = rec.ticks
    time = t["now_s"] - t["now_s"][0]
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []

    def save(fig: Any, name: str) -> None:
        fig.tight_layout()
        written.append(out / name)
        fig.savefig(written[-1], dpi=110)
        plt.close(fig)

    tip = t["frames"][:, -1, :3, 3]
    target = t["target"][:, :3, 3]
    fig, axes = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    for k, name in enumerate("xyz"):
        axes[k].plot(time, target[:, k] * 1e3, "k--", lw=1, label="target")
        axes[k].plot(time, tip[:, k] * 1e3, lw=1.2, label="tip (measured)")
        if "truth" in t and t["has_truth"].any():
            axes[k].plot(time, t["truth"][:, -1, k, 3] * 1e3, lw=0.8, label="tip (true)")
        axes[k].set_ylabel(f"{name} (mm)")
    axes[0].legend(loc="best", fontsize=8)
    err = np.linalg.norm(tip - target, axis=1)
    axes[3].semilogy(time, np.maximum(err, 1e-6) * 1e3)
    axes[3].set_ylabel("|error| (mm)")
    axes[3].set_xlabel("time (s)")
    save(fig, "tip.png")

    n = rec.n_segments
    fig, axes = plt.subplots(n, 1, figsize=(8, 2 * n + 1), sharex=True, squeeze=False)
    for i in range(n):
        ax = axes[i, 0]
        for c in range(4):
            ax.plot(time, t["command"][:, i, c] / 1e3, lw=1, label=f"p{c + 1}")
        ax.set_ylabel(f"seg {i + 1} (kPa)")
    axes[0, 0].legend(loc="best", fontsize=8, ncol=4)
    axes[-1, 0].set_xlabel("time (s)")
    save(fig, "pressures.png")

    if "load_kg" in t:  # not in files of layout versions 1 and 2
        fig, ax = plt.subplots(figsize=(8, 2.5))
        ran = t["controller_ran"]
        ax.plot(time, np.where(ran, t["load_kg"], np.nan), lw=1.2)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylabel("load (kg)")
        ax.set_xlabel("time (s)")
        ax.set_title("tip load the controller assumed (controller.load_estimation_s)")
        save(fig, "load.png")

    fig, ax = plt.subplots(figsize=(8, 2.5))
    ax.step(time, t["safety_state"], where="post")
    ax.set_yticks(range(4), STATES)
    for e in rec.events:
        if e.cause.startswith("puj-ctl summary "):  # puj-ctl's run summary, not a transition
            continue
        ax.annotate(e.cause, (e.now_s - t["now_s"][0], e.to_state), fontsize=7, rotation=10)
    ax.set_xlabel("time (s)")
    ax.set_title("safety state")
    save(fig, "safety.png")
    return written


def _run_command(args: argparse.Namespace) -> int:
    config = config_from(args.config)
    target = parse_target(args.target) if args.target else None
    trajectory = Trajectory.load(args.trajectory) if args.trajectory else None
    duration = args.duration
    if duration is None:
        duration = trajectory.duration_s if trajectory is not None else 8.0
    valves: dict[str, object] = {}
    # The first Ctrl-C stops the loop (which vents); a second one must not cut the closing
    # vent or the summary.
    with interrupt_once():
        report = run(
            config,
            sim=args.sim,
            target=target,
            trajectory=trajectory,
            duration_s=duration,
            record=args.record,
            valves_status=valves,
            live=args.live,
            pace=args.pace,
            wait=args.wait,
        )
        print(summary(report, args.record, valves), flush=True)
    if vent_failed(report, valves):
        # As puj-ctl: never a quiet exit while the valves may hold pressure.
        print(
            f"puj: the valves may not be vented: {vent_summary(report, valves)}",
            file=sys.stderr,
        )
    return exit_code(report, valves)


def _replay_command(args: argparse.Namespace) -> int:
    return replay(args.recording, args.check)


def _plot_command(args: argparse.Namespace) -> int:
    for p in plot(args.recording, args.out):
        print(f"wrote {p}")
    return 0


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Adds ``puj run``, ``puj replay`` and ``puj plot`` to the command line."""
    r = sub.add_parser("run", help="run the closed loop (--sim: on the simulated arm)")
    add_config_argument(r)
    r.add_argument("--sim", action="store_true", help="the simulated arm instead of drivers")
    goal = r.add_mutually_exclusive_group(required=True)
    goal.add_argument("--target", help="fixed tip target X,Y,Z in metres (world frame)")
    goal.add_argument(
        "--trajectory", type=Path, help="CSV with header t,x,y,z[,qx,qy,qz,qw] (s, m)"
    )
    r.add_argument("--duration", type=float, default=None, help="seconds (default 8)")
    r.add_argument("--record", type=Path, default=None, help="record every tick to this MCAP")
    r.add_argument(
        "--live",
        metavar="[HOST:]PORT",
        default=None,
        help="serve the run live to Foxglove (WebSocket) on HOST:PORT (host default 127.0.0.1)",
    )
    r.add_argument(
        "--pace", action="store_true", help="with --sim: run the simulated arm in real time"
    )
    r.add_argument(
        "--wait",
        metavar="MODE",
        default=None,
        help="how the loop waits for each tick on the wall clock: sleep, hybrid:US (sleep to US "
        "µs before the deadline, then spin; default hybrid:200) or spin (never sleep; a whole "
        "core); as puj-ctl run --wait",
    )
    r.set_defaults(func=_run_command)

    rp = sub.add_parser("replay", help="re-run the controller on a recording (bit-exact check)")
    rp.add_argument("recording", type=Path)
    rp.add_argument("--check", action="store_true", help="exit 1 unless every command matches")
    rp.set_defaults(func=_replay_command)

    pl = sub.add_parser("plot", help="plot a recording: tip vs target, pressures, load, safety")
    pl.add_argument("recording", type=Path)
    pl.add_argument("--out", type=Path, required=True, help="output directory")
    pl.set_defaults(func=_plot_command)
