"""Matplotlib figures of the arm (Agg-safe: no window is opened; call ``fig.savefig``)."""

from __future__ import annotations

from typing import Any

import numpy as np


def arm_3d(
    state_or_frames: Any,
    centerline: np.ndarray | None = None,
    *,
    axis_length: float = 0.05,
    title: str | None = None,
    ax: Any = None,
    color: str = "tab:blue",
    label: str | None = None,
):
    """A 3D figure of the arm: the centreline and the segment-end frames as RGB triads.

    ``state_or_frames`` is a static state of :class:`puj.sim.SoftArmSim` (``.frames`` and
    ``.centerline`` are used) or an array of frames ``(n+1, 4, 4)``; ``centerline`` ``(m, 3)``
    overrides or supplies the curve. ``axis_length`` (m) sizes the triads. The base frame's z
    axis points along the undeformed arm, so the z axis is drawn downward (the arm hangs).
    Returns the figure; pass ``ax`` (a 3D axes) to draw into an existing one.
    """
    from matplotlib.figure import Figure

    if hasattr(state_or_frames, "frames"):
        frames = np.asarray(state_or_frames.frames, dtype=float)
        if centerline is None:
            centerline = np.asarray(state_or_frames.centerline, dtype=float)
    else:
        frames = np.asarray(state_or_frames, dtype=float)
    if frames.ndim != 3 or frames.shape[1:] != (4, 4):
        raise ValueError(f"frames: expected shape (n+1, 4, 4), got {frames.shape}")
    if centerline is None:
        centerline = frames[:, :3, 3]
    centerline = np.asarray(centerline, dtype=float)
    if centerline.ndim != 2 or centerline.shape[1] != 3:
        raise ValueError(f"centerline: expected shape (m, 3), got {centerline.shape}")

    if ax is None:
        fig = Figure(figsize=(6, 6))
        ax = fig.add_subplot(projection="3d")
    else:
        fig = ax.figure
    ax.plot(*centerline.T, color=color, lw=3, label=label)
    for f in frames:
        o = f[:3, 3]
        for k, c in enumerate(("tab:red", "tab:green", "tab:blue")):
            e = o + axis_length * f[:3, k]
            ax.plot([o[0], e[0]], [o[1], e[1]], [o[2], e[2]], color=c, lw=1.5)
    ax.scatter(*frames[:, :3, 3].T, color="k", s=12)
    pts = np.vstack([centerline, frames[:, :3, 3]])
    mid = 0.5 * (pts.max(0) + pts.min(0))
    half = 0.5 * max(float(np.ptp(pts, axis=0).max()), 1e-3) + axis_length
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] + half, mid[2] - half)  # z down: the arm hangs
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    if title:
        ax.set_title(title)
    if label:
        ax.legend()
    return fig
