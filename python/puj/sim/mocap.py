"""Simulated motion capture: what a marker-based system would report of the simulator.

`SimulatedMocap` turns true segment-end frames into what a marker-based system (OptiTrack-style
virtual rigid bodies) reports: each rigid body's pivot sits off the segment centre by a fixed
offset in the end-cap plane (the paper's "offset between the marked point and the actual point
of interest"), and its pose is fitted (Kabsch) to markers with Gaussian noise.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..util import F64


def fit_rigid(template: F64, observed: F64) -> F64:
    """Least-squares rigid transform (4, 4) with ``observed ≈ R @ template + p`` (Kabsch).

    template, observed: (k, 3) marker positions, k ≥ 3 and not collinear.
    """
    ct, co = template.mean(axis=0), observed.mean(axis=0)
    h = (template - ct).T @ (observed - co)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    t = np.eye(4)
    t[:3, :3] = r
    t[:3, 3] = co - r @ ct
    return t


@dataclass
class SimulatedMocap:
    """Marker-based measurement of segment-end frames.

    pivot_offset_m: distance (m) of each rigid body's reported pivot from the segment centre, in
        the end-cap plane, in a direction drawn once per body (seeded).
    marker_radius_m: markers sit on a circle of this radius (m) around the pivot.
    noise_m: standard deviation (m) of the Gaussian noise on every marker coordinate.
    """

    pivot_offset_m: float = 0.0
    marker_radius_m: float = 0.05
    noise_m: float = 0.0
    seed: int = 0
    _rng: np.random.Generator = field(init=False, repr=False)
    _offsets: F64 | None = field(init=False, default=None, repr=False)
    _template: F64 = field(init=False, repr=False)

    def __post_init__(self) -> None:
        for name in ("pivot_offset_m", "marker_radius_m", "noise_m"):
            v = getattr(self, name)
            if not np.isfinite(v) or v < 0:
                raise ValueError(f"{name} = {v} must be a finite number ≥ 0")
        if self.marker_radius_m == 0:
            raise ValueError("marker_radius_m = 0 must be > 0 (markers would coincide)")
        self._rng = np.random.default_rng(self.seed)
        # Four markers, asymmetric so that the fit is unique, in the end-cap plane and one above.
        a = np.radians([0.0, 100.0, 215.0])
        ring = np.stack([np.cos(a), np.sin(a), np.zeros(3)], axis=1) * self.marker_radius_m
        self._template = np.vstack([ring, [[0.0, 0.0, 0.5 * self.marker_radius_m]]])

    def _pivot_offsets(self, count: int) -> F64:
        if self._offsets is None or len(self._offsets) != count:
            ang = self._rng.uniform(0, 2 * np.pi, size=count)
            self._offsets = self.pivot_offset_m * np.stack(
                [np.cos(ang), np.sin(ang), np.zeros(count)], axis=1
            )
        return self._offsets

    def measure(self, frames: F64) -> F64:
        """Measured frames (n+1, 4, 4) from the true frames (n+1, 4, 4)."""
        frames = np.asarray(frames, dtype=np.float64)
        if frames.ndim != 3 or frames.shape[1:] != (4, 4):
            raise ValueError(f"frames: expected shape (n+1, 4, 4), got {frames.shape}")
        offsets = self._pivot_offsets(len(frames))
        out = np.empty_like(frames)
        for i, t in enumerate(frames):
            # The body's pivot frame: the segment frame shifted by the offset, same rotation.
            body = t.copy()
            body[:3, 3] = t[:3, 3] + t[:3, :3] @ offsets[i]
            markers = (body[:3, :3] @ self._template.T).T + body[:3, 3]
            if self.noise_m > 0:
                markers = markers + self._rng.normal(scale=self.noise_m, size=markers.shape)
            out[i] = fit_rigid(self._template, markers)
        return out
