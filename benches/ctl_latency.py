"""Loop latency of the two front ends on the emulated arm: ``puj-ctl run`` (the standalone
binary) and ``puj run`` (the Python command line), one after the other, each at every control
rate of ``--rates``, each run against a ``puj emulate`` of its own (NatNet at ``--mocap-rate``
frames per second and Modbus TCP, on ephemeral 127.0.0.1 ports).

    cargo build -p puj-ctl --release
    .venv/bin/python benches/ctl_latency.py [--duration 60] [--rates 200,1000]
                                            [--mocap-rate 1000] [--read-back] [--realtime]
                                            [--variants "--wait sleep;--wait spin --cpu 1"]
                                            [--repeat N] [--no-puj-run] [--out F.json]

``--variants`` runs ``puj-ctl`` once per set of extra flags (``;``-separated; an empty set is
the defaults), each set ``--repeat`` times, the sets interleaved so that a change of the
machine's load spreads over all of them; ``--no-puj-run`` leaves out the Python front end.

Both front ends get the same config (``configs/emulated.toml`` at the emulator's ports with
``[controller] rate_hz`` set to the rate and, unless ``--read-back``, ``[valves.modbus]
read_back = false``; ``puj-ctl`` also gets ``--rate``), the same target and duration, and
record the run (``--record``). Every figure comes from the recordings, one
code path for both, per tick:

* period jitter: ``|dt_s − 1/rate|`` (ticks after the first);
* input → write, on the ticks that wrote a command computed from a fresh measurement: the age
  of the measurement when the valve write starts, ``now_s − stamp_s`` (the wait from the
  NatNet packet's local receive stamp to the start of the tick) plus the read, check, estimate,
  update and limit stages of the tick (the time from the start of the tick to the write). This
  is the ``input to write`` histogram of the run's summary (its p50/p99 as printed are kept in
  the JSON beside); the Modbus round trip is not in it;
* the loop's own share of it (read → write start: read + check + estimate + update + limit), the
  latency the binary adds to a packet that is waiting when the tick starts;
* the write round trip: the write stage, one Modbus FC16 request and its response (with
  ``--read-back``, then one FC4 read of the actual pressures as well).

``[safety] max_overrun_streak`` is ``--max-overrun-streak`` (default 10⁶, so that a run on a
loaded machine lasts its duration and its overruns are counted rather than ending it in a
fault). Ticks and overruns are those the front end prints; ``puj-ctl``'s loop thread CPU share
(its CPU time over the run's wall time, the cost of a wait that spins) and its involuntary
context switches come from its ``--summary-json``. Each run's emulator line (ticks, skipped steps)
and its CPU time are printed beside the load average. The script checks the binary's goal: the
loop's share p99 ≤ 20 µs, and no overrun at 1 kHz.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

import puj
from puj.recording import read

ROOT = Path(__file__).resolve().parents[1]
EMULATED = ROOT / "configs" / "emulated.toml"
PUJ = [sys.executable, "-m", "puj.cli"]
GOAL_ADDED_P99_US = 20.0
QUANTILES = {"p50": 50.0, "p99": 99.0, "p99.9": 99.9}


def ctl_binary() -> Path:
    target = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    exe = target / "release" / ("puj-ctl.exe" if os.name == "nt" else "puj-ctl")
    if not exe.exists():
        sys.exit(f"{exe} is not built: cargo build -p puj-ctl --release")
    return exe


def reachable_target(config: puj.Config) -> str:
    """The tip of the static equilibrium under known pressures, as ``x,y,z``."""
    state = puj.sim.SoftArmSim(config).solve_static(
        np.tile([6.0e4, 1.0e4, 7.0e4, 0.0], (config.segments, 1)), tip_mass=0.0
    )
    return ",".join(f"{v:.6f}" for v in state.frames[-1][:3, 3])


def start_emulator(mocap_rate: float, duration_s: float) -> tuple[subprocess.Popen[str], Any]:
    p = subprocess.Popen(
        [*PUJ, "emulate", "--config", str(EMULATED), "--rate", f"{mocap_rate:g}"]
        + ["--command-port", "0", "--natnet-port", "0", "--modbus-port", "0"]
        + ["--duration", f"{duration_s:g}"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert p.stdout is not None
    for line in p.stdout:
        if line.startswith("ports: "):
            return p, json.loads(line[len("ports: ") :])
    p.kill()
    sys.exit(f"puj emulate did not start: {p.communicate()[1]}")


def stop_emulator(p: subprocess.Popen[str]) -> str:
    """Stops the emulator; returns its closing line (ticks, skipped slots, frames, writes)."""
    if p.poll() is None:
        p.send_signal(signal.SIGTERM)
    try:
        out, _ = p.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        p.kill()
        out, _ = p.communicate()
    lines = [line for line in out.splitlines() if line.startswith("puj emulate: stopped")]
    return lines[-1] if lines else "(no closing line)"


def process_cpu_s(pid: int) -> float:
    """User + system CPU time of a live process and its reaped children (s); NaN if unknown."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return float("nan")
    # Fields 14-17 of proc(5) (utime, stime, cutime, cstime), here from index 11 on.
    return sum(int(f) for f in fields[11:15]) / os.sysconf("SC_CLK_TCK")


def quantiles_us(values_ns: np.ndarray) -> dict[str, float]:
    if values_ns.size == 0:
        return {k: float("nan") for k in [*QUANTILES, "max"]}
    # Nearest rank, as the HDR histograms of the summaries report quantiles.
    q = {
        k: float(np.percentile(values_ns, p, method="inverted_cdf") / 1e3)
        for k, p in QUANTILES.items()
    }
    q["max"] = float(values_ns.max() / 1e3)
    return q


def from_recording(path: Path, rate_hz: float) -> dict[str, Any]:
    """The per-tick figures of one run (see the module's docstring)."""
    r = read(path)
    t = r.ticks
    state = t["safety_state"].astype(int)
    written = (state == 0) | (state == 1)  # run or hold: a command was written, not a vent
    fresh = (t["fresh"] == 1) & written
    timings = t["timings_ns"].astype(np.int64)
    stage = {name: k for k, name in enumerate(r.stages)}
    loop_ns = timings[fresh, : stage["write"]].sum(axis=1)  # read … limit
    wait_ns = (t["now_s"][fresh] - t["stamp_s"][fresh]) * 1e9
    return {
        "recorded_ticks": len(r),
        "holds": sum(1 for e in r.events if e.to_state == 1 and e.from_state != 1),
        "jitter_us": quantiles_us(np.abs(t["dt_s"][1:] - 1.0 / rate_hz) * 1e9),
        "fresh_writes": int(fresh.sum()),
        "input_to_write_us": quantiles_us(wait_ns + loop_ns),
        "wait_for_tick_us": quantiles_us(wait_ns),
        "loop_us": quantiles_us(loop_ns.astype(float)),
        "write_round_trip_us": quantiles_us(timings[written, stage["write"]].astype(float)),
        "stages_us": {
            name: quantiles_us(timings[fresh, stage[name]].astype(float))
            for name in r.stages[: stage["write"]]
        },
    }


def run_one(
    front_end: str, config: Path, rate: float, target: str, duration: float, work: Path
) -> dict[str, Any]:
    rec = work / f"{re.sub(r'[^A-Za-z0-9]+', '_', front_end)}-{rate:g}.mcap"
    common = ["--config", str(config), "--target", target, "--duration", f"{duration:g}"]
    summary = rec.with_suffix(".json")
    if front_end.startswith("puj-ctl"):
        cmd = [str(ctl_binary()), "run", *common, "--rate", f"{rate:g}", "--record", str(rec)]
        cmd += ["--summary-json", str(summary)]
        cmd += front_end.split()[1:]  # "puj-ctl --realtime"
    else:
        cmd = [*PUJ, "run", *common, "--record", str(rec)]
    t0 = time.monotonic()
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=duration * 3 + 60)
    wall = time.monotonic() - t0
    head = re.search(r"^ticks (\d+)(?: at [0-9.]+ Hz)?, overruns (\d+)", out.stdout, re.M)
    if head is None or not rec.exists():
        sys.exit(f"{front_end} at {rate:g} Hz failed ({out.returncode}):\n{out.stdout}{out.stderr}")
    # The front end's own summary of the same histogram, for comparison.
    printed = re.search(
        r"input to write \(µs\): p50 ([0-9.]+), p99 ([0-9.]+)"
        r"|measurement age at write \(p50 / p99 µs\): ([0-9.]+) / ([0-9.]+)",
        out.stdout,
    )
    fault = re.search(r"^FAULT: (.*)$", out.stdout, re.M)
    realtime = re.search(r"^realtime: (.*)$", out.stdout, re.M)
    row: dict[str, Any] = {
        "front_end": front_end,
        "rate_hz": rate,
        "exit_code": out.returncode,
        "wall_s": wall,
        "ticks": int(head.group(1)),
        "overruns": int(head.group(2)),
        "fault": fault.group(1) if fault else None,
        "realtime": realtime.group(1) if realtime else None,
        "printed_input_to_write_us": (
            [float(g) for g in printed.groups() if g is not None] if printed else None
        ),
    }
    loop = json.loads(summary.read_text())["loop_thread"] if summary.exists() else {}
    row["loop_cpu_share"] = loop.get("cpu_share")
    row["loop_involuntary_switches"] = loop.get("involuntary_switches")
    row["load_average_1min"] = os.getloadavg()[0]
    row.update(from_recording(rec, rate))
    rec.unlink()
    return row


def cell(q: dict[str, float], keys: tuple[str, ...]) -> str:
    return " / ".join(f"{q[k]:.1f}" for k in keys)


def table(rows: list[dict[str, Any]]) -> str:
    lines = [
        "| front end | rate (Hz) | ticks | overruns | holds | period jitter p50 / p99 / p99.9 / "
        "max (µs) | input → write p50 / p99 (µs) | of it, loop read → write start p50 / p99 "
        "(µs) | update p50 / p99 (µs) | write round trip p50 / p99 (µs) | loop CPU (% of a "
        "core) | preempted | load |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        share = r.get("loop_cpu_share")
        lines.append(
            f"| {r['front_end']} | {r['rate_hz']:g} | {r['ticks']} | {r['overruns']} | "
            f"{r['holds']} | {cell(r['jitter_us'], ('p50', 'p99', 'p99.9', 'max'))} | "
            f"{cell(r['input_to_write_us'], ('p50', 'p99'))} | "
            f"{cell(r['loop_us'], ('p50', 'p99'))} | "
            f"{cell(r['stages_us']['update'], ('p50', 'p99'))} | "
            f"{cell(r['write_round_trip_us'], ('p50', 'p99'))} | "
            f"{'—' if share is None else f'{100 * share:.1f}'} | "
            f"{r.get('loop_involuntary_switches') if share is not None else '—'} | "
            f"{r['load_average_1min']:.1f} |"
        )
    return "\n".join(lines)


def verdicts(rows: list[dict[str, Any]]) -> list[str]:
    out = []
    for r in rows:
        if not r["front_end"].startswith("puj-ctl"):
            continue
        added = r["loop_us"]["p99"]
        ok = added <= GOAL_ADDED_P99_US
        stages = ", ".join(f"{k} {q['p99']:.1f}" for k, q in r["stages_us"].items())
        line = (
            f"{r['front_end']} at {r['rate_hz']:g} Hz: added latency (read → write start) p99 "
            f"{added:.1f} µs ({stages}), goal ≤ {GOAL_ADDED_P99_US:g} µs: "
            f"{'met' if ok else 'NOT met'}"
        )
        if r["rate_hz"] >= 1000:
            line += (
                f"; overruns {r['overruns']}, goal 0: {'met' if r['overruns'] == 0 else 'NOT met'}"
            )
        if r["fault"]:
            line += f"; FAULT: {r['fault']}"
        if r["realtime"]:
            line += f"; realtime: {r['realtime']}"
        out.append(line)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=60.0, help="seconds per run (default 60)")
    ap.add_argument(
        "--rates", default="200,1000", help="control rates (Hz), comma separated (200,1000)"
    )
    ap.add_argument(
        "--mocap-rate",
        type=float,
        default=1000.0,
        help="the emulator's NatNet frames per second (default 1000)",
    )
    ap.add_argument(
        "--read-back",
        action="store_true",
        help="keep [valves.modbus] read_back = true (an FC4 read after each write)",
    )
    ap.add_argument(
        "--realtime",
        action="store_true",
        help="run puj-ctl with --realtime (memory lock, SCHED_FIFO, a pinned CPU, as permitted)",
    )
    ap.add_argument(
        "--variants",
        default=None,
        help="puj-ctl's extra flags, one set per run, ';'-separated (default: none, or --realtime)",
    )
    ap.add_argument(
        "--max-overrun-streak",
        type=int,
        default=1_000_000,
        help="[safety] max_overrun_streak of the runs (default 1000000: a loaded machine's "
        "overruns are counted, not a fault that ends the run; the shipped default is 5)",
    )
    ap.add_argument("--repeat", type=int, default=1, help="runs of each front end (default 1)")
    ap.add_argument("--no-puj-run", action="store_true", help="leave out the Python front end")
    ap.add_argument("--out", type=Path, default=None, help="write the results as JSON")
    args = ap.parse_args(argv)
    rates = [float(r) for r in args.rates.split(",") if r.strip()]
    exe = ctl_binary()
    if args.variants is not None:
        sets = [v.strip() for v in args.variants.split(";")]
    else:
        sets = ["--realtime" if args.realtime else ""]
    front_ends = [f"puj-ctl {v}".strip() for v in sets]
    if not args.no_puj_run:
        front_ends.append("puj run")
    front_ends = front_ends * max(args.repeat, 1)
    load_before = os.getloadavg()
    rows: list[dict[str, Any]] = []
    base = puj.Config.load(EMULATED)
    target = reachable_target(base)
    with tempfile.TemporaryDirectory(prefix="puj-ctl-latency-") as tmp:
        work = Path(tmp)
        for rate in rates:
            for fe in front_ends:
                # An emulator of its own for every run: the runs do not share its state (and a
                # Modbus server that stopped during one run cannot fail the next).
                emu, ports = start_emulator(args.mocap_rate, args.duration * 3 + 30)
                try:
                    config = work / f"rate-{rate:g}.toml"
                    config.write_text(
                        base.merged(
                            f"[controller]\nrate_hz = {rate!r}\n"
                            f"[mocap]\ncommand_port = {ports['command']}\n"
                            f"data_port = {ports['data']}\n"
                            f"[valves.modbus]\nport = {ports['modbus']}\n"
                            f"read_back = {'true' if args.read_back else 'false'}\n"
                            f"[safety]\nmax_overrun_streak = {args.max_overrun_streak}\n"
                        ).to_toml()
                    )
                    print(f"{fe} at {rate:g} Hz for {args.duration:g} s …", file=sys.stderr)
                    row = run_one(fe, config, rate, target, args.duration, work)
                finally:
                    emulator_cpu_s = process_cpu_s(emu.pid)
                    emulator_line = stop_emulator(emu)
                row["emulator"] = emulator_line
                row["emulator_cpu_s"] = emulator_cpu_s
                rows.append(row)
    load_after = os.getloadavg()
    print(table(rows))
    print()
    for v in verdicts(rows):
        print(v)
    for r in rows:
        print(f"{r['front_end']}: {r['emulator']}; its CPU time {r['emulator_cpu_s']:.1f} s")
    print(
        f"\n{args.duration:g} s per run; emulator at {args.mocap_rate:g} frames/s; "
        f"{os.cpu_count()} CPUs, load average {load_before[0]:.2f} before, "
        f"{load_after[0]:.2f} after; {exe}"
    )
    if args.out is not None:
        args.out.write_text(
            json.dumps(
                {
                    "duration_s": args.duration,
                    "mocap_rate_hz": args.mocap_rate,
                    "read_back": args.read_back,
                    "cpus": os.cpu_count(),
                    "load_average": {"before": load_before, "after": load_after},
                    "runs": rows,
                },
                indent=1,
            )
        )
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
