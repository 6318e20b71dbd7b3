"""puj: Piecewise Universal Joint kinematics and task-space control for soft robot arms.

Arrays are float64 numpy arrays in SI units (m, rad, N, Pa). Poses are 4x4 homogeneous
matrices; a configuration is ``q = [d1, θ1, θ2, d2] * n`` (length 4n).
"""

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
]
