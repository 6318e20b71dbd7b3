"""`puj sweep` speed: runs per minute of a reach-gain sweep and the per-task overhead of each
engine, against a direct in-process call in the same run.

    python benches/sweep.py [--workers 2] [--tasks 300] [--repeats 5] [--rounds 3]

* Overhead: ``--tasks`` runs of the ``noop`` experiment (it parses the run's configuration and
  draws one number), called directly in this process, on the local pool and on a local Ray
  instance of ``--workers`` CPUs. Per task = the time between the first and the last result
  / (N − 1), so pool spawning and ``ray.init`` are left out (reported on their own); medians
  over ``--repeats`` interleaved repeats.
* Throughput: 24 runs of the closed-loop ``step`` (12 s each: kp 0.6–1.2 × 0, 500 g × three
  targets, as ``configs/sweeps/gains.toml``) serially in this process and through
  ``puj.sweep.run`` on each engine (start-up included, ``ray.init`` not), ``--rounds``
  interleaved rounds.
"""

from __future__ import annotations

import argparse
import logging
import statistics
import tempfile
import time
from pathlib import Path

from puj import sweep
from puj.sweep.engines import execute, run_local, run_ray
from puj.sweep.results import read_table

NOOP = 'experiment = "noop"\nseed = 1\n[grid]\nx = [{xs}]\n'
GAINS = """
experiment = "step"
seed = 2026
[grid]
"controller.kp" = [0.6, 0.8, 1.0, 1.2]
tip_mass_kg = [0.0, 0.5]
target = [0, 1, 2]
"""


def timed(fn) -> float:  # type: ignore[no-untyped-def]
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def steady_per_task(engine, tasks) -> float:  # type: ignore[no-untyped-def]
    """Seconds per task between the first and the last result: start-up left out."""
    stamps: list[float] = []
    engine(tasks, lambda row: stamps.append(time.perf_counter()))
    return (stamps[-1] - stamps[0]) / (len(stamps) - 1)


def direct(tasks, on_result) -> None:  # type: ignore[no-untyped-def]
    for t in tasks:
        on_result(execute(t))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--tasks", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    w, n = args.workers, args.tasks
    tasks = sweep.parse(NOOP.format(xs=", ".join(str(float(i)) for i in range(n)))).tasks()

    import ray

    t_init = timed(
        lambda: ray.init(
            num_cpus=w, include_dashboard=False, log_to_driver=False, logging_level=logging.WARNING
        )
    )
    engines = {
        "direct in-process call": direct,
        "local pool, 1 worker": lambda ts, cb: run_local(ts, 1, cb),
        f"local pool, {w} workers": lambda ts, cb: run_local(ts, w, cb),
        "Ray, 1 task at a time": None,
        f"Ray, {w} CPUs": lambda ts, cb: run_ray(ts, w, cb),
    }
    per: dict[str, list[float]] = {k: [] for k in engines}
    one_local: list[float] = []
    for _ in range(args.repeats):  # interleaved, so that load changes hit every engine alike
        for name, eng in engines.items():
            if eng is None:
                continue
            per[name].append(steady_per_task(eng, tasks))
        one_local.append(timed(lambda: run_local(tasks[:1], w, lambda r: None)))
    del per["Ray, 1 task at a time"]
    base = statistics.median(per["direct in-process call"])
    print(f"## Per-task cost (noop, {n} tasks, median of {args.repeats} interleaved repeats)\n")
    print("| | per task (µs) | × direct call | overhead per task (µs) |")
    print("|---|---:|---:|---:|")
    for name, v in per.items():
        m = statistics.median(v)
        print(f"| {name} | {m * 1e6:.0f} | {m / base:.1f} | {(m - base) * 1e6:.0f} |")
    print(
        f"\nstart-up: a local pool of {w} with one task {statistics.median(one_local):.2f} s; "
        f"ray.init ({w} CPUs) {t_init:.2f} s\n"
    )

    spec = sweep.parse(GAINS)
    gains = spec.tasks()
    k = len(gains)
    walls: dict[str, list[float]] = {"serial, in-process": [], "local": [], "ray": []}
    inner: dict[str, list[float]] = {key: [] for key in walls}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            rows: list[dict] = []
            t = time.perf_counter()
            direct(gains, rows.append)
            walls["serial, in-process"].append(time.perf_counter() - t)
            inner["serial, in-process"] += [x["wall_time_s"] for x in rows]
            for eng in ("local", "ray"):
                out = Path(tmp) / f"{eng}{r}"
                t = time.perf_counter()
                sweep.run(spec, out, engine=eng, workers=w, progress=False, plots=False)
                walls[eng].append(time.perf_counter() - t)
                inner[eng] += [x["wall_time_s"] for x in read_table(out)]
    ray.shutdown()
    t0 = statistics.median(walls["serial, in-process"])
    print(
        f"## Reach-gain sweep ({k} closed-loop runs of 12 s, {w} workers, "
        f"median of {args.rounds} interleaved rounds)\n"
    )
    print("| | wall (s) | runs/min | × serial | median run inside its worker (s) |")
    print("|---|---:|---:|---:|---:|")
    for name, v in walls.items():
        t = statistics.median(v)
        print(
            f"| {name} | {t:.1f} | {60 * k / t:.0f} | {t0 / t:.2f} | "
            f"{statistics.median(inner[name]):.3f} |"
        )


if __name__ == "__main__":
    main()
