"""A sweep's results in its directory: the journal, the table, the summary, the best fragment.

* ``runs.jsonl``: one JSON line per finished run, appended and flushed to disk as each run
  comes back (floats exactly, by their repr). It is what a resumed sweep reads; a line cut by
  a crash is ignored (that run is redone).
* ``results.parquet``: the same rows as columns (index, seed, status, error, wall_time_s, every
  spec key, every metric), rewritten atomically (temporary file, then rename).
* ``sweep.json``: which spec the directory belongs to (its digest), so a resume cannot mix two.
* ``summary.json``, ``best.toml``: see :func:`summarize` and :func:`best`.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from .spec import Spec, SpecError, Task, fragment

Row = dict[str, Any]
FIXED_COLUMNS = ("index", "seed", "status", "error", "wall_time_s")


class Journal:
    """The append-only record of finished runs in ``out``."""

    def __init__(self, out: Path, spec: Spec):
        self.out = out
        self.path = out / "runs.jsonl"
        meta_path = out / "sweep.json"
        digest = spec.digest()
        if meta_path.is_file():
            meta = json.loads(meta_path.read_text())
            if meta.get("digest") != digest:
                raise SpecError(
                    f"{out} holds the results of another sweep (spec {meta.get('source')!r}, "
                    f"digest {meta.get('digest')}; this spec's is {digest}): "
                    "give a new --out, or remove the directory"
                )
        else:
            out.mkdir(parents=True, exist_ok=True)
            _atomic_write(
                meta_path,
                json.dumps({"digest": digest, "source": spec.source, "runs": spec.n_runs}, indent=2)
                + "\n",
            )
            _atomic_write(out / "spec.toml", spec.text)
        self._file: Any = None

    def finished(self, tasks: list[Task]) -> dict[int, Row]:
        """Rows already recorded for these tasks (same index, seed and values)."""
        by_index = {t.index: t for t in tasks}
        rows: dict[int, Row] = {}
        if not self.path.is_file():
            return rows
        with self.path.open() as f:
            for line in f:
                if not line.endswith("\n"):
                    break  # the last line was cut: that run is redone
                try:
                    row = json.loads(line)
                except json.JSONDecodeError:
                    continue
                t = by_index.get(row.get("index"))
                if t is not None and row.get("seed") == t.seed and row.get("params") == t.params:
                    rows[t.index] = row
        return rows

    def append(self, row: Row) -> None:
        if self._file is None:
            _drop_cut_line(self.path)
            self._file = self.path.open("a")
        self._file.write(json.dumps(row, allow_nan=True) + "\n")
        self._file.flush()
        os.fsync(self._file.fileno())

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


def _drop_cut_line(path: Path) -> None:
    """Truncates ``path`` after its last newline (a line cut by a crash is dropped)."""
    if not path.is_file():
        return
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        with path.open("r+b") as f:
            f.truncate(data.rfind(b"\n") + 1)


def _atomic_write(path: Path, text: str | bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    if isinstance(text, bytes):
        tmp.write_bytes(text)
    else:
        tmp.write_text(text)
    os.replace(tmp, path)


def metric_names(spec: Spec, rows: list[Row]) -> list[str]:
    if spec.exp.metrics is not None:
        return list(spec.exp.metrics)
    names: dict[str, None] = {}
    for r in rows:
        names.update(dict.fromkeys(r["metrics"]))
    return list(names)


def write_table(out: Path, spec: Spec, rows: list[Row]) -> Path:
    """``results.parquet``: one row per finished run, by index; written atomically."""
    import pyarrow as pa  # type: ignore[import-untyped]
    import pyarrow.parquet as pq  # type: ignore[import-untyped]

    rows = sorted(rows, key=lambda r: r["index"])
    cols: dict[str, Any] = {
        "index": pa.array([r["index"] for r in rows], pa.int64()),
        "seed": pa.array([r["seed"] for r in rows], pa.int64()),
        "status": pa.array([r["status"] for r in rows], pa.string()),
        "error": pa.array([r["error"] for r in rows], pa.string()),
        "wall_time_s": pa.array([r["wall_time_s"] for r in rows], pa.float64()),
    }
    for key in [*spec.fixed, *spec.varied]:
        values = [r["params"].get(key) for r in rows]
        try:
            cols[key] = pa.array(values)
        except (pa.ArrowInvalid, pa.ArrowTypeError):
            cols[key] = pa.array([json.dumps(v) for v in values], pa.string())
    for m in metric_names(spec, rows):
        cols[m] = pa.array([r["metrics"].get(m) for r in rows], pa.float64())
    table = pa.table(cols)
    path = out / "results.parquet"
    tmp = path.with_name(path.name + ".tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)
    return path


def read_table(out: Path) -> list[dict[str, Any]]:
    """``results.parquet`` as a list of row dicts (by index)."""
    import pyarrow.parquet as pq  # type: ignore[import-untyped]

    return pq.read_table(Path(out) / "results.parquet").to_pylist()  # type: ignore[no-any-return]


def _score(values: list[float | None], goal: str) -> float:
    worst = math.inf if goal == "min" else -math.inf
    v = [x if x is not None and math.isfinite(x) else worst for x in values]
    return float(np.median(v)) if v else worst


def best(spec: Spec, rows: list[Row]) -> dict[str, Any] | None:
    """The best point by ``[objective]``: runs grouped by their varied configuration keys (by
    every varied key if none is a configuration key), scored by the median of the metric
    (a failed or non-finite run counts as the worst value); a point whose runs all succeeded
    beats any that has a failed run."""
    metric, goal = spec.objective_metric, spec.objective_goal
    if metric is None or not rows:
        return None
    cfg_keys = [k for k in spec.varied if "." in k]
    keys = cfg_keys or spec.varied
    groups: dict[str, list[Row]] = {}
    for r in rows:
        groups.setdefault(json.dumps([r["params"].get(k) for k in keys]), []).append(r)
    scored = []
    for gkey, rs in groups.items():
        vals = [r["metrics"].get(metric) if r["status"] == "ok" else None for r in rs]
        all_ok = all(r["status"] == "ok" for r in rs)
        s = _score(vals, goal)
        scored.append((not all_ok, s if goal == "min" else -s, gkey, rs))
    scored.sort(key=lambda x: (x[0], x[1]))
    failed, s, gkey, rs = scored[0]
    point = dict(zip(keys, json.loads(gkey), strict=True))
    config = {k: v for k, v in spec.fixed.items() if "." in k}
    config.update({k: v for k, v in point.items() if "." in k})
    return {
        "metric": metric,
        "goal": goal,
        "median": s if goal == "min" else -s,
        "runs": len(rs),
        "all_ok": not failed,
        "point": point,
        "config": config,
    }


def best_fragment(spec: Spec, b: dict[str, Any]) -> str:
    """``best.toml``: the best point's configuration keys, for :meth:`puj.Config.merged`."""
    head = (
        f"# The best point of the sweep {spec.source} by the median {b['metric']} "
        f"({b['goal']}) over its {b['runs']} runs: {b['median']:.6g}"
        + ("" if b["all_ok"] else " (no point had every run succeed)")
        + "\n"
    )
    head += "".join(f"# {k} = {json.dumps(v)}\n" for k, v in b["point"].items())
    head += "# Use: puj.Config.paper_arm().merged(open('best.toml').read())\n"
    return head + fragment(b["config"])


def summarize(
    spec: Spec,
    rows: list[Row],
    *,
    engine: str,
    workers: int,
    resumed: int,
    new_runs: int,
    wall_time_s: float,
    interrupted: bool,
) -> dict[str, Any]:
    """``summary.json``: counts by status, the metrics' medians and ranges over the successful
    runs, this invocation's speed, the best point and the first failures."""
    statuses: dict[str, int] = {}
    for r in rows:
        statuses[r["status"]] = statuses.get(r["status"], 0) + 1
    ok = [r for r in rows if r["status"] == "ok"]
    metrics: dict[str, Any] = {}
    for m in metric_names(spec, rows):
        v = np.array([r["metrics"].get(m, math.nan) for r in ok], dtype=float)
        v = v[np.isfinite(v)]
        metrics[m] = {"finite_runs": len(v)}
        if len(v):
            metrics[m].update(median=float(np.median(v)), min=float(v.min()), max=float(v.max()))
    failures = [
        {"index": r["index"], "status": r["status"], "params": r["params"], "error": r["error"]}
        for r in sorted(rows, key=lambda r: r["index"])
        if r["status"] != "ok"
    ]
    return {
        "spec": spec.source,
        "experiment": spec.experiment,
        "digest": spec.digest(),
        "runs": spec.n_runs,
        "finished": len(rows),
        "complete": len(rows) == spec.n_runs,
        "interrupted": interrupted,
        "status": statuses,
        "resumed_from_directory": resumed,
        "engine": engine,
        "workers": workers,
        "this_invocation": {
            "runs": new_runs,
            "wall_time_s": wall_time_s,
            "runs_per_minute": 60.0 * new_runs / wall_time_s if wall_time_s > 0 else None,
        },
        "metrics": metrics,
        "best": best(spec, rows),
        "failures": failures[:20],
        "failures_total": len(failures),
    }
