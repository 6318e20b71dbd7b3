"""Sweeps: one experiment over many configurations, on a local process pool or a Ray cluster.

``puj sweep SPEC.toml --out DIR [--engine local|ray] [--address ADDR] [--workers N]`` runs
every run of a spec (:mod:`puj.sweep.spec`; examples under ``configs/sweeps/``, the format in
``docs/sweep.md``) and writes under ``DIR``: ``results.parquet`` (one row per run: index,
seed, status, error, wall time, the spec's keys, the metrics), ``summary.json``, ``best.toml``
(the best configuration as a fragment for :meth:`puj.Config.merged`), the plots
(:mod:`puj.sweep.plots`) and the journal it resumes from (:mod:`puj.sweep.results`).

Every run is seeded from the spec's seed and its index only, so the same spec gives the same
rows on either engine and on any number of workers. A run that raises, diverges or faults is
recorded with its error and the sweep goes on; running the same command again skips the
finished runs; Ctrl-C stops the workers and keeps what finished.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

from . import results
from .engines import ENGINES, default_workers, execute, run_local, run_ray
from .experiments import SWEEP_EXPERIMENTS, RunFailed
from .spec import Spec, SpecError, Task, load, parse

__all__ = [
    "ENGINES",
    "SWEEP_EXPERIMENTS",
    "RunFailed",
    "Spec",
    "SpecError",
    "Task",
    "execute",
    "load",
    "parse",
    "run",
]

#: Seconds between rewrites of ``results.parquet`` while a sweep runs.
TABLE_EVERY_S = 10.0


def run(
    spec: Spec | str | Path,
    out: str | Path,
    *,
    engine: str = "local",
    address: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    plots: bool = True,
) -> dict[str, Any]:
    """Runs (or resumes) a sweep into ``out`` and returns its summary (``summary.json``).

    Raises :class:`SpecError` before anything runs if the spec or any run's configuration is
    invalid. On Ctrl-C the summary says ``"interrupted": true`` and everything that finished
    is written; the KeyboardInterrupt is not re-raised.
    """
    if engine not in ENGINES:
        raise SpecError(f"--engine {engine!r}: expected one of {', '.join(ENGINES)}")
    if workers is not None and workers < 1:
        raise SpecError(f"--workers {workers}: expected ≥ 1")
    if address and engine != "ray":
        raise SpecError("--address is for --engine ray")
    if not isinstance(spec, Spec):
        spec = load(spec)
    out = Path(out)
    n_workers = workers or default_workers()
    tasks = spec.tasks(out / "runs")  # validates every run's configuration
    journal = results.Journal(out, spec)
    done = journal.finished(tasks)
    resumed = len(done)
    todo = [t for t in tasks if t.index not in done]
    rows = dict(done)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(
            total=len(tasks),
            initial=resumed,
            unit="run",
            desc=f"sweep {spec.experiment}",
            file=sys.stderr,
            dynamic_ncols=True,
            mininterval=0.5,
        )
    failed = 0
    last_table = time.monotonic()
    start = time.perf_counter()

    def on_result(row: dict[str, Any]) -> None:
        nonlocal failed, last_table
        journal.append(row)
        rows[row["index"]] = row
        if row["status"] != "ok":
            failed += 1
        if bar is not None:
            bar.update(1)
            if failed:
                bar.set_postfix(failed=failed, refresh=False)
        if time.monotonic() - last_table > TABLE_EVERY_S:
            results.write_table(out, spec, list(rows.values()))
            last_table = time.monotonic()

    interrupted = False
    try:
        if todo:
            if engine == "local":
                run_local(todo, n_workers, on_result)
            else:
                run_ray(todo, n_workers, on_result, address)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        journal.close()
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - start
    all_rows = [rows[k] for k in sorted(rows)]
    results.write_table(out, spec, all_rows)
    summary = results.summarize(
        spec,
        all_rows,
        engine=engine,
        workers=n_workers,
        resumed=resumed,
        new_runs=len(rows) - resumed,
        wall_time_s=wall,
        interrupted=interrupted,
    )
    b = summary["best"]
    if b is not None:
        results._atomic_write(out / "best.toml", results.best_fragment(spec, b))
    if plots and not interrupted:
        metrics = spec.plot_metrics or results.metric_names(spec, all_rows)[:3]
        summary["plots"] = [p.name for p in _plots(out, spec, all_rows, metrics)]
    import json

    results._atomic_write(out / "summary.json", json.dumps(summary, indent=2, default=str) + "\n")
    return summary


def _plots(out: Path, spec: Spec, rows: list[dict[str, Any]], metrics: list[str]) -> list[Path]:
    from .plots import plot_all

    return plot_all(out, spec, rows, metrics)


def describe(summary: dict[str, Any], out: Path) -> str:
    """A few lines for the terminal."""
    s = summary
    inv = s["this_invocation"]
    lines = [
        f"{s['finished']}/{s['runs']} runs finished"
        + (
            f" ({s['resumed_from_directory']} from an earlier invocation)"
            if s["resumed_from_directory"]
            else ""
        )
        + (
            ": " + ", ".join(f"{n} {k}" for k, n in sorted(s["status"].items()))
            if s["status"]
            else ""
        )
    ]
    if inv["runs"] and inv["runs_per_minute"]:
        lines.append(
            f"{inv['runs']} runs in {inv['wall_time_s']:.1f} s on {s['engine']} "
            f"({s['workers']} workers): {inv['runs_per_minute']:.1f} runs/min"
        )
    for f in s["failures"][:3]:
        lines.append(f"  run {f['index']} {f['status']}: {f['error']}")
    b = s["best"]
    if b is not None:
        point = ", ".join(f"{k} = {v}" for k, v in b["point"].items())
        lines.append(f"best by median {b['metric']} ({b['goal']}): {point} → {b['median']:.4g}")
        lines.append(f"wrote {out / 'best.toml'}")
    if s["interrupted"]:
        lines.append("interrupted: the finished runs are kept; run the same command to resume")
    lines.append(f"wrote {out / 'results.parquet'} and {out / 'summary.json'}")
    return "\n".join(lines)
