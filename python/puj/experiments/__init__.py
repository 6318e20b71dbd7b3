"""Experiments that reproduce and extend the paper's studies on the simulated arm.

Each experiment is a module with ``run(out: Path, quick: bool, config: Path | None) -> dict``
that writes its outputs (``summary.json``, CSV series, PNG plots, ``report.md``) under ``out``
and returns the summary. ``puj experiment NAME --out DIR [--quick]`` runs one.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

#: Experiment name → module (imported lazily, so the CLI starts fast).
EXPERIMENTS = {
    "model-accuracy": "puj.experiments.model_accuracy",
    "reach": "puj.experiments.reach",
    "track": "puj.experiments.track",
    "drawer": "puj.experiments.drawer",
    "paths": "puj.experiments.paths",
}


def get(name: str) -> Callable[..., dict[str, Any]]:
    """The ``run`` function of experiment ``name``."""
    if name not in EXPERIMENTS:
        known = ", ".join(sorted(EXPERIMENTS))
        raise ValueError(f"experiment: unknown name {name!r}; expected one of {known}")
    return importlib.import_module(EXPERIMENTS[name]).run  # type: ignore[no-any-return]
