"""Where the runs run: a local process pool (the default) or a Ray cluster.

Both call :func:`execute` on each :class:`~puj.sweep.spec.Task` and hand every result row to
``on_result`` in the calling process as soon as it is back, in completion order. A run's result
depends on its task alone (its seed comes from the spec's seed and its index), so both engines
give the same rows. Ctrl-C (KeyboardInterrupt) cancels what has not started, stops the workers
and re-raises; what was handed to ``on_result`` is kept by the caller.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import signal
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

from .._core import Config
from .experiments import RunFailed, get_experiment
from .spec import Task

ENGINES = ("local", "ray")
Row = dict[str, Any]


def execute(task: Task) -> Row:
    """Runs one task and returns its row: index, seed, status (``ok``, ``diverged``,
    ``fault``, ``error``), error (None or the message), wall time (s), params, metrics."""
    start = time.perf_counter()
    status, error, metrics = "ok", None, {}
    try:
        exp = get_experiment(task.experiment)
        config = Config.from_toml(task.config_toml)
        workdir = Path(task.workdir) if task.workdir else None
        metrics = exp.run(config, dict(task.experiment_params), task.seed, task.quick, workdir)
    except RunFailed as e:
        status, error, metrics = e.status, str(e), e.metrics
    except Exception as e:  # a run that raises is a result, not the end of the sweep
        status = "error"
        error = f"{type(e).__name__}: {e}"
        tb = traceback.extract_tb(e.__traceback__)
        if tb:
            error += f" (at {Path(tb[-1].filename).name}:{tb[-1].lineno})"
    return {
        "index": task.index,
        "seed": task.seed,
        "status": status,
        "error": error,
        "wall_time_s": time.perf_counter() - start,
        "params": task.params,
        "metrics": {k: float(v) for k, v in metrics.items()},
    }


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1)


def _worker_init() -> None:
    # The parent handles Ctrl-C; a worker must not die half-way through writing a row.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_local(tasks: Iterable[Task], workers: int, on_result: Callable[[Row], None]) -> None:
    """A :class:`concurrent.futures.ProcessPoolExecutor` of ``workers`` fresh (spawned)
    processes; at most ``2 × workers`` tasks in flight."""
    ctx = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init)
    it: Iterator[Task] = iter(tasks)
    pending: set[Future[Row]] = set()
    try:
        _fill(it, pending, 2 * workers, lambda t: pool.submit(execute, t))
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in done:
                try:
                    row = f.result()
                except BrokenProcessPool as e:
                    raise RuntimeError(
                        f"a worker process died ({e}); the finished runs are kept: run the same "
                        "sweep again to resume. (From a script, call puj.sweep.run under "
                        "`if __name__ == '__main__':`: the workers are spawned and import it.)"
                    ) from None
                on_result(row)
            _fill(it, pending, 2 * workers, lambda t: pool.submit(execute, t))
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        for p in list((getattr(pool, "_processes", None) or {}).values()):
            p.terminate()
        for p in list((getattr(pool, "_processes", None) or {}).values()):
            p.join(5)
        raise
    pool.shutdown(wait=True)


def _fill(it: Iterator[Task], pending: set[Any], limit: int, submit: Callable[[Task], Any]) -> None:
    while len(pending) < limit:
        try:
            task = next(it)
        except StopIteration:
            return
        pending.add(submit(task))


def run_ray(
    tasks: Iterable[Task],
    workers: int,
    on_result: Callable[[Row], None],
    address: str | None = None,
) -> None:
    """Ray tasks of one CPU each: on the cluster at ``address`` (``ray.init(address=...)``), on
    a Ray instance this process already started, or on a local instance of ``workers`` CPUs
    started (and shut down) here. The workers need puj installed (the same version)."""
    try:
        import ray
    except ImportError:
        raise ValueError(
            "--engine ray needs Ray: pip install 'puj[ray]' (or --engine local)"
        ) from None
    started = False
    if not ray.is_initialized():
        if address:
            ray.init(address=address, log_to_driver=False, logging_level=logging.WARNING)
        else:
            ray.init(
                num_cpus=workers,
                include_dashboard=False,
                log_to_driver=False,
                logging_level=logging.WARNING,
            )
        started = True
    try:
        cpus = int(ray.cluster_resources().get("CPU", workers)) or workers
        remote = ray.remote(num_cpus=1, max_retries=0)(execute)
        it: Iterator[Task] = iter(tasks)
        pending: dict[Any, Task] = {}

        def submit(t: Task) -> Any:
            ref = remote.remote(t)
            pending[ref] = t
            return ref

        refs: set[Any] = set()
        try:
            _fill(it, refs, 2 * cpus, submit)
            while refs:
                ready, _ = ray.wait(list(refs), num_returns=1)
                for ref in ready:
                    refs.discard(ref)
                    task = pending.pop(ref)
                    try:
                        row = ray.get(ref)
                    except ray.exceptions.RayError as e:  # the worker died: the run failed
                        row = {
                            "index": task.index,
                            "seed": task.seed,
                            "status": "error",
                            "error": f"{type(e).__name__}: {str(e).splitlines()[0]}",
                            "wall_time_s": float("nan"),
                            "params": task.params,
                            "metrics": {},
                        }
                    on_result(row)
                _fill(it, refs, 2 * cpus, submit)
        except BaseException:
            for ref in refs:
                ray.cancel(ref, force=True)
            raise
    finally:
        if started:
            ray.shutdown()
