"""Plots of a sweep: each metric against each varied key with its spread, and heatmaps of two.

* ``<metric>_vs_<key>.png``: every run (dots; failed runs as red crosses), the median at each
  value of the key and the spread of the other keys at it (interquartile band, min–max band).
* ``map.png``: the heatmap keys (``[plot] heatmap``, or the first two varied keys) as x and y,
  one panel per metric, each cell the median over the other keys; a cell with a failed run is
  marked with its count of failures (e.g. ``2×``). Not drawn when an axis has more than
  :data:`MAX_CELLS` distinct values (a random key).
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from .results import Row
from .spec import Spec


def _label(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return v if isinstance(v, str) else json.dumps(v)


def _numeric(values: list[Any]) -> bool:
    return all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)


def _metric_values(rows: list[Row], metric: str) -> np.ndarray:
    return np.array([r["metrics"].get(metric, math.nan) for r in rows], dtype=float)


def plot_all(out: Path, spec: Spec, rows: list[Row], metrics: list[str]) -> list[Path]:
    """Writes the plots for ``metrics`` and returns their paths."""
    if not rows or not metrics or not spec.varied:
        return []
    import matplotlib

    matplotlib.use("Agg")
    written = []
    for key in spec.varied:
        for m in metrics:
            written.append(_line(out, spec, rows, key, m))
    keys = spec.heatmap or (spec.varied[:2] if len(spec.varied) >= 2 else None)
    if keys is not None and all(
        len({json.dumps(r["params"].get(k)) for r in rows}) <= MAX_CELLS for k in keys
    ):
        written.append(_map(out, rows, keys[0], keys[1], metrics))
    return written


#: A heatmap axis with more distinct values than this (a random key) is not drawn.
MAX_CELLS = 60


def _line(out: Path, spec: Spec, rows: list[Row], key: str, metric: str) -> Path:
    import matplotlib.pyplot as plt

    xs_raw = [r["params"].get(key) for r in rows]
    ok = np.array([r["status"] == "ok" for r in rows])
    y = _metric_values(rows, metric)
    numeric = _numeric(xs_raw)
    if numeric:
        x = np.array(xs_raw, dtype=float)
        ticks = None
    else:
        labels = list(dict.fromkeys(_label(v) for v in xs_raw))
        pos = {lab: i for i, lab in enumerate(labels)}
        x = np.array([pos[_label(v)] for v in xs_raw], dtype=float)
        ticks = labels
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    uniq = np.unique(x)
    if len(uniq) <= 40:
        med, q1, q3, lo, hi = [], [], [], [], []
        for u in uniq:
            v = y[(x == u) & ok]
            v = v[np.isfinite(v)]
            if len(v) == 0:
                v = np.array([math.nan])
            med.append(np.median(v))
            q1.append(np.percentile(v, 25))
            q3.append(np.percentile(v, 75))
            lo.append(v.min())
            hi.append(v.max())
        ax.fill_between(uniq, lo, hi, color="tab:blue", alpha=0.12, lw=0, label="min–max")
        ax.fill_between(uniq, q1, q3, color="tab:blue", alpha=0.3, lw=0, label="quartiles")
        ax.plot(uniq, med, "o-", color="tab:blue", lw=1.5, ms=4, label="median")
    jitter = 0.0 if numeric else 0.08
    rng = np.random.default_rng(0)
    ax.plot(
        x[ok] + jitter * rng.standard_normal(ok.sum()),
        y[ok],
        ".",
        color="k",
        alpha=0.35,
        ms=3,
        label="runs",
    )
    if (~ok).any():
        # Failed runs at their value, or on the top edge where they have none.
        yf = y[~ok]
        top = ax.get_ylim()[1]
        ax.plot(
            x[~ok],
            np.where(np.isfinite(yf), yf, top),
            "x",
            color="tab:red",
            ms=6,
            clip_on=False,
            label=f"failed ({(~ok).sum()})",
        )
    if ticks is not None:
        ax.set_xticks(range(len(ticks)), ticks)
    pos_y = y[ok & np.isfinite(y)]
    if len(pos_y) and (pos_y > 0).all() and pos_y.max() / pos_y.min() > 100:
        ax.set_yscale("log")
    ax.set_xlabel(key)
    ax.set_ylabel(metric)
    ax.set_title(f"{metric} vs {key} ({spec.experiment}, {len(rows)} runs)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    path = out / f"{_safe(metric)}_vs_{_safe(key)}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _map(out: Path, rows: list[Row], kx: str, ky: str, metrics: list[str]) -> Path:
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    xs = sorted({json.dumps(r["params"].get(kx)) for r in rows}, key=_order)
    ys = sorted({json.dumps(r["params"].get(ky)) for r in rows}, key=_order)
    fig, axes = plt.subplots(
        1, len(metrics), figsize=(0.5 + 4.6 * len(metrics), 4.2), squeeze=False
    )
    for ax, m in zip(axes[0], metrics, strict=True):
        grid = np.full((len(ys), len(xs)), math.nan)
        fails = np.zeros((len(ys), len(xs)), dtype=int)
        cells: dict[tuple[str, str], list[Row]] = {}
        for r in rows:
            key = (json.dumps(r["params"].get(kx)), json.dumps(r["params"].get(ky)))
            cells.setdefault(key, []).append(r)
        for j, yv in enumerate(ys):
            for i, xv in enumerate(xs):
                cell = cells.get((xv, yv), [])
                fails[j, i] = sum(r["status"] != "ok" for r in cell)
                v = _metric_values(cell, m)
                v = v[np.isfinite(v)]
                if len(v):
                    grid[j, i] = np.median(v)
        finite = grid[np.isfinite(grid)]
        norm = None
        if len(finite) and (finite > 0).all() and finite.max() / finite.min() > 30:
            norm = LogNorm(vmin=finite.min(), vmax=finite.max())
        im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis", norm=norm)
        fig.colorbar(im, ax=ax, shrink=0.85)
        for j in range(len(ys)):
            for i in range(len(xs)):
                if fails[j, i]:
                    ax.text(
                        i,
                        j,
                        f"{fails[j, i]}×",
                        ha="center",
                        va="center",
                        color="red",
                        fontsize=8,
                        fontweight="bold",
                    )
                elif not np.isfinite(grid[j, i]):
                    ax.text(i, j, "–", ha="center", va="center", color="gray", fontsize=8)
        ax.set_xticks(range(len(xs)), [_label(json.loads(v)) for v in xs], rotation=45, fontsize=8)
        ax.set_yticks(range(len(ys)), [_label(json.loads(v)) for v in ys], fontsize=8)
        ax.set_xlabel(kx)
        ax.set_ylabel(ky)
        ax.set_title(f"median {m}", fontsize=10)
    fig.tight_layout()
    path = out / "map.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _order(v: str) -> tuple[int, float, str]:
    x = json.loads(v)
    if isinstance(x, int | float) and not isinstance(x, bool):
        return (0, float(x), "")
    return (1, 0.0, v)
