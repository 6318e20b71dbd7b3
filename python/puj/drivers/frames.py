"""Rigid transforms of the ``[mocap]`` section and the body → segment-frame mapping.

A transform in the config is ``{ translation_m = [x, y, z], rotation_xyzw = [x, y, z, w] }``;
here it is a 4×4 homogeneous matrix. Frame ``i`` of the arm is
``S_i = registration · T_w_b · offset_i⁻¹`` with ``T_w_b`` body ``i``'s pose in the mocap world,
``offset_i`` the pose of its pivot in segment-end frame ``i`` and ``registration`` the mocap world
in the arm's base frame (the convention of the Rust NatNet source, ``docs/natnet.md``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..util import F64

__all__ = [
    "from_transform_config",
    "invert",
    "map_body",
    "matrix_to_quat",
    "quat_to_matrix",
    "rotation_angle",
    "to_transform_config",
    "transform_list",
]


def quat_to_matrix(q_xyzw: ArrayLike) -> F64:
    """Rotation matrix (3, 3) of a quaternion ``[x, y, z, w]`` (normalised here; any sign)."""
    x, y, z, w = np.asarray(q_xyzw, dtype=np.float64) / np.linalg.norm(q_xyzw)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat(r: ArrayLike) -> F64:
    """Unit quaternion ``[x, y, z, w]`` (w ≥ 0) of a rotation matrix (3, 3), or of a stack
    (..., 3, 3) → (..., 4).

    The largest of the four squared components is taken from the trace or a diagonal element
    (Shepperd's method), so the result is accurate for every rotation.
    """
    m = np.asarray(r, dtype=np.float64)
    d0, d1, d2 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    t = d0 + d1 + d2
    k = np.argmax(np.stack([t, d0, d1, d2], axis=-1), axis=-1)
    s = 2.0 * np.sqrt(np.maximum(1.0 + np.choose(k, [t, 2 * d0 - t, 2 * d1 - t, 2 * d2 - t]), 0))
    s = np.where(s > 0, s, 1.0)
    a21, a12 = m[..., 2, 1], m[..., 1, 2]
    a02, a20 = m[..., 0, 2], m[..., 2, 0]
    a10, a01 = m[..., 1, 0], m[..., 0, 1]
    cands = np.stack(
        [
            # k = 0: w largest
            np.stack([(a21 - a12) / s, (a02 - a20) / s, (a10 - a01) / s, s / 4], axis=-1),
            # k = 1: x largest
            np.stack([s / 4, (a01 + a10) / s, (a02 + a20) / s, (a21 - a12) / s], axis=-1),
            # k = 2: y largest
            np.stack([(a01 + a10) / s, s / 4, (a12 + a21) / s, (a02 - a20) / s], axis=-1),
            # k = 3: z largest
            np.stack([(a02 + a20) / s, (a12 + a21) / s, s / 4, (a10 - a01) / s], axis=-1),
        ],
        axis=0,
    )
    q = np.take_along_axis(cands, k[None, ..., None], axis=0)[0]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    out: F64 = np.where(q[..., 3:4] < 0, -q, q)
    return out


def rotation_angle(r: ArrayLike) -> F64:
    """Rotation angle (rad, in [0, π]) of a rotation matrix (3, 3) or a stack (..., 3, 3);
    accurate near 0 (from the quaternion, not from the trace alone)."""
    q = matrix_to_quat(r)
    out: F64 = 2.0 * np.arctan2(np.linalg.norm(q[..., :3], axis=-1), np.abs(q[..., 3]))
    return out


def from_transform_config(t: Mapping[str, Any] | None) -> F64:
    """4×4 matrix of a config transform (missing keys: zero translation, identity rotation)."""
    out = np.eye(4)
    if t is None:
        return out
    out[:3, :3] = quat_to_matrix(t.get("rotation_xyzw", [0.0, 0.0, 0.0, 1.0]))
    out[:3, 3] = np.asarray(t.get("translation_m", [0.0, 0.0, 0.0]), dtype=np.float64)
    return out


def to_transform_config(t: ArrayLike) -> dict[str, list[float]]:
    """A 4×4 rigid transform as ``{"translation_m": [...], "rotation_xyzw": [...]}``."""
    m = np.asarray(t, dtype=np.float64)
    return {
        "translation_m": [float(v) for v in m[:3, 3]],
        "rotation_xyzw": [float(v) for v in matrix_to_quat(m[:3, :3])],
    }


def invert(t: ArrayLike) -> F64:
    """Inverse of a rigid transform (4, 4): ``[Rᵀ, −Rᵀp]``."""
    m = np.asarray(t, dtype=np.float64)
    out = np.eye(4)
    out[:3, :3] = m[:3, :3].T
    out[:3, 3] = -m[:3, :3].T @ m[:3, 3]
    return out


def map_body(registration: F64, body: F64, offset_inv: F64) -> F64:
    """``S = registration · T_w_b · offset⁻¹`` (all 4×4)."""
    out: F64 = registration @ body @ offset_inv
    return out


def transform_list(items: Sequence[Mapping[str, Any]] | None, count: int, key: str) -> list[F64]:
    """``count`` matrices from a config list of transforms (empty or missing: all identity)."""
    if not items:
        return [np.eye(4) for _ in range(count)]
    if len(items) != count:
        raise ValueError(f"{key} has {len(items)} entries, expected {count} (one per body)")
    return [from_transform_config(t) for t in items]
