"""puj: Piecewise Universal Joint kinematics and task-space control for soft robot arms.

Arrays are float64 numpy arrays in SI units (m, rad, N, Pa). Poses are 4x4 homogeneous
matrices; a configuration is ``q = [d1, θ1, θ2, d2] * n`` (length 4n).

The loop and its tools are submodules that ``import puj`` alone gives (loaded on first use):
``puj.io`` (the loop), ``puj.recording`` (MCAP recordings), ``puj.drivers`` (motion capture
and valves), ``puj.sim`` (the simulator), ``puj.registration`` (motion-capture registration).
"""

from __future__ import annotations

import importlib
from typing import Any

from . import pcc, sim
from ._core import (
    Arm,
    Config,
    ConvergenceError,
    DeviceError,
    PccArm,
    TaskSpaceController,
    __version__,
    chambers_from_components,
    pinv,
    segment_transform,
)

#: Submodules imported on first attribute access (PEP 562), so that ``import puj`` stays quick.
_LAZY = ("drivers", "io", "recording", "registration")

__all__ = [
    "Arm",
    "Config",
    "ConvergenceError",
    "DeviceError",
    "PccArm",
    "TaskSpaceController",
    "__version__",
    "chambers_from_components",
    "pcc",
    "pinv",
    "sim",
    "segment_transform",
    *_LAZY,
]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'puj' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
