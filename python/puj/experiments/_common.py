"""Shared plumbing of the experiments: progress, output files, error metrics."""

from __future__ import annotations

import csv
import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

# Re-exported for the experiments: the package's array type and progress bar.
from puj.util import F64 as F64
from puj.util import progress as progress


def prepare(out: Path) -> Path:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    return out


def write_json(path: Path, obj: Any) -> None:
    path.write_text(json.dumps(obj, indent=2, sort_keys=False, default=_jsonable) + "\n")


def _jsonable(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serializable: {type(o).__name__}")


def write_csv(path: Path, header: Sequence[str], columns: Sequence[Any]) -> None:
    """One column per header entry; every column has the same length."""
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for row in zip(*columns, strict=True):
            w.writerow([v if isinstance(v, str) else f"{v:.12g}" for v in row])


def tip_errors(measured_tip: F64, model_tip: F64) -> tuple[F64, F64]:
    """Position error (m) and orientation error (rad, angle between the tip z axes, as the paper
    defines it) for tips of shape (..., 4, 4)."""
    pos = np.linalg.norm(measured_tip[..., :3, 3] - model_tip[..., :3, 3], axis=-1)
    za, zb = measured_tip[..., :3, 2], model_tip[..., :3, 2]
    cross = np.linalg.norm(np.cross(za, zb), axis=-1)
    ang = np.arctan2(cross, np.sum(za * zb, axis=-1))
    return pos, ang


def along_and_cross(error: F64, velocity: F64, still: float = 0.05) -> dict[str, float]:
    """Tracking errors (N, 3) split along and across the path, with the reference's velocity
    (N, 3) at the same samples: ``along = e·t`` for the unit tangent ``t`` (negative: behind
    the reference) and ``cross = e − along·t``. Where the reference moves slower than
    ``still`` of its top speed (a vertex it stops at) the tangent is undefined and all of the
    error counts as cross. ``along_rmse² + cross_rmse² = rmse²`` exactly."""
    speed = np.linalg.norm(velocity, axis=1)
    moving = speed > still * speed.max(initial=0.0)
    tangent = np.zeros_like(velocity)
    tangent[moving] = velocity[moving] / speed[moving, None]
    along = np.sum(error * tangent, axis=1)
    cross = error - along[:, None] * tangent
    return {
        "along_rmse_m": float(np.sqrt(np.mean(along**2))),
        "along_mean_m": float(np.mean(along[moving])) if moving.any() else 0.0,
        "cross_rmse_m": float(np.sqrt(np.mean(np.sum(cross**2, axis=1)))),
    }


class Timer:
    def __init__(self) -> None:
        self.start = time.perf_counter()

    def elapsed(self) -> float:
        return time.perf_counter() - self.start


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)
