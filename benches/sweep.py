"""`puj sweep` speed: runs per minute of a reach-gain sweep and the per-task overhead of each
engine, against a direct in-process call in the same run.

    python benches/sweep.py [--workers 2] [--tasks 200] [--repeats 5]

* Overhead: ``--tasks`` runs of the ``noop`` experiment (it draws one number), called directly
  in this process, on the local pool and on a local Ray instance of ``--workers`` CPUs. Per
  task = (time of N tasks − time of 1 task) / (N − 1), so pool spawning and ``ray.init`` are
  left out (they are reported on their own); medians over ``--repeats``.
* Throughput: 24 runs of the closed-loop ``step`` (12 s each: kp 0.6–1.2 × 0, 500 g × three
  targets, as ``configs/sweeps/gains.toml``) serially in this process, then on each engine.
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


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--tasks", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    w, n = args.workers, args.tasks
    tasks = sweep.parse(NOOP.format(xs=", ".join(str(float(i)) for i in range(n)))).tasks()
    sink: list[dict] = []

    def direct(ts):  # type: ignore[no-untyped-def]
        return lambda: [sink.append(execute(t)) for t in ts]

    def per_task(run) -> tuple[float, list[float]]:  # type: ignore[no-untyped-def]
        one, many = [], []
        for _ in range(args.repeats):
            one.append(timed(run(tasks[:1])))
            many.append(timed(run(tasks)))
        per = [(m - o) / (n - 1) for m, o in zip(many, one, strict=True)]
        return statistics.median(per), one

    d_per, _ = per_task(direct)
    l_per, l_one = per_task(lambda ts: lambda: run_local(ts, w, sink.append))

    import ray

    t_init = timed(
        lambda: ray.init(
            num_cpus=w, include_dashboard=False, log_to_driver=False, logging_level=logging.WARNING
        )
    )
    r_per, _ = per_task(lambda ts: lambda: run_ray(ts, w, sink.append))

    print(f"## Per-task overhead (noop, {n} tasks, {w} workers, median of {args.repeats})\n")
    print("| | per task (µs) | × direct call |")
    print("|---|---:|---:|")
    print(f"| direct in-process call | {d_per * 1e6:.1f} | 1.0 |")
    print(f"| local pool | {l_per * 1e6:.1f} | {l_per / d_per:.0f} |")
    print(f"| Ray (local instance) | {r_per * 1e6:.1f} | {r_per / d_per:.0f} |")
    print(
        f"\nstart-up: local pool with one task {statistics.median(l_one):.2f} s; "
        f"ray.init {t_init:.2f} s\n"
    )

    spec = sweep.parse(GAINS)
    gains = spec.tasks()
    t_serial = timed(direct(gains))
    with tempfile.TemporaryDirectory() as tmp:
        t_local = timed(
            lambda: sweep.run(spec, Path(tmp) / "l", workers=w, progress=False, plots=False)
        )
        t_ray = timed(
            lambda: sweep.run(
                spec, Path(tmp) / "r", engine="ray", workers=w, progress=False, plots=False
            )
        )
    ray.shutdown()
    k = len(gains)
    print(f"## Reach-gain sweep ({k} closed-loop runs of 12 s, {w} workers)\n")
    print("| | wall (s) | runs/min | × serial |")
    print("|---|---:|---:|---:|")
    for name, t in (("serial, in-process", t_serial), ("local", t_local), ("ray", t_ray)):
        print(f"| {name} | {t:.1f} | {60 * k / t:.0f} | {t_serial / t:.2f} |")


if __name__ == "__main__":
    main()
