"""The world → base registration and the per-body offsets of ``[mocap]`` from the arm at its
straight rest pose (what ``puj mocap register`` writes).

Convention (``docs/motioncapture.md``). Frame ``i`` of the arm is
``S_i = registration · T_w_bi · offset_i⁻¹`` (``T_w_bi``: body ``i``'s pose in the mocap world;
``offset_i``: the pose of its pivot in segment-end frame ``i``; ``registration``: the mocap world
in the base frame). With the arm straight and vented, each ``S_i`` must be the model's rest frame
``S_i_rest`` (the arm's kinematics at its rest configuration: straight, rest lengths). One pose
cannot tell a body's offset from the registration, so the base body's offset ``offset_0`` is
fixed (identity, or the one the config gives) and

* ``registration = S_0_rest · offset_0 · T̄_w_b0⁻¹``,
* ``offset_i = S_i_rest⁻¹ · registration · T̄_w_bi`` (which returns ``offset_0`` for the base),

with ``T̄`` the average of N measured poses: positions by their mean, rotations by the
quaternion average (the unit eigenvector of ``Σ q qᵀ`` with the largest eigenvalue, which is
the rotation nearest to all samples in the chordal sense and does not depend on the signs of the
quaternions). The spread of the samples about that average, and the residual of the mapped
frames against the rest frames, are reported.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._core import Arm, Config
from .drivers import MocapSource, open_source
from .drivers.frames import (
    from_transform_config,
    invert,
    matrix_to_quat,
    quat_to_matrix,
    rotation_angle,
    to_transform_config,
)
from .io import Measurement
from .util import F64

__all__ = [
    "Registration",
    "average_pose",
    "average_rotation",
    "collect",
    "raw_config",
    "register",
    "rest_frames",
    "run",
]

#: Laid over a config so that a source reports the bodies' raw poses in the mocap world.
RAW_FRAGMENT = """[mocap]
offsets = []
registration = { translation_m = [0.0, 0.0, 0.0], rotation_xyzw = [0.0, 0.0, 0.0, 1.0] }
"""


def average_rotation(rotations: ArrayLike) -> F64:
    """Quaternion average (3, 3) of rotation matrices (N, 3, 3), N ≥ 1."""
    r = np.asarray(rotations, dtype=np.float64)
    if r.ndim != 3 or r.shape[1:] != (3, 3) or len(r) == 0:
        raise ValueError(f"rotations: expected shape (N, 3, 3) with N >= 1, got {r.shape}")
    q = matrix_to_quat(r)
    _, vecs = np.linalg.eigh(q.T @ q)
    return quat_to_matrix(vecs[:, -1])


def average_pose(poses: ArrayLike) -> F64:
    """Average (4, 4) of rigid transforms (N, 4, 4): mean translation, quaternion-average
    rotation."""
    t = np.asarray(poses, dtype=np.float64)
    if t.ndim != 3 or t.shape[1:] != (4, 4) or len(t) == 0:
        raise ValueError(f"poses: expected shape (N, 4, 4) with N >= 1, got {t.shape}")
    out = np.eye(4)
    out[:3, :3] = average_rotation(t[:, :3, :3])
    out[:3, 3] = t[:, :3, 3].mean(axis=0)
    return out


@dataclass(frozen=True)
class Registration:
    """What :func:`register` found. Shapes: ``k = n + 1`` bodies, base first."""

    #: (4, 4) the mocap world in the arm's base frame
    registration: F64
    #: (k, 4, 4) the pose of body i's pivot in segment-end frame i
    offsets: F64
    #: (k, 4, 4) the averaged raw body poses in the mocap world
    mean_poses: F64
    #: (k,) RMS distance (m) of the sampled body positions from their mean
    spread_m: F64
    #: (k,) RMS angle (rad) of the sampled body rotations from their average
    spread_rad: F64
    #: (k,) largest distance (m) over the samples between a mapped frame and its rest frame
    residual_m: F64
    #: (k,) largest angle (rad) over the samples between a mapped frame and its rest frame
    residual_rad: F64
    samples: int

    def to_toml(self, header: str = "") -> str:
        """A ``[mocap]`` fragment with ``registration`` and ``offsets``, for
        ``Config.merged`` (floats written exactly, as Python's shortest repr)."""

        def t(m: F64) -> str:
            c = to_transform_config(m)
            tr = ", ".join(repr(v) for v in c["translation_m"])
            rot = ", ".join(repr(v) for v in c["rotation_xyzw"])
            return f"{{ translation_m = [{tr}], rotation_xyzw = [{rot}] }}"

        lines = [f"# {line}" if line else "#" for line in header.splitlines()]
        lines += ["[mocap]", f"registration = {t(self.registration)}", "offsets = ["]
        lines += [f"    {t(o)}," for o in self.offsets]
        lines.append("]")
        return "\n".join(lines) + "\n"

    def summary(self, names: list[str] | None = None) -> str:
        """A table per body: spread and residual (mm, deg), offset translation (mm)."""
        names = names or [f"body {i}" for i in range(len(self.offsets))]
        width = max(len(n) for n in names)
        rows = [
            f"{'body':<{width}}  spread mm  spread °  residual mm  residual °  |offset| mm",
        ]
        for i, n in enumerate(names):
            spread = f"{self.spread_m[i] * 1e3:9.3f}  {np.degrees(self.spread_rad[i]):8.3f}"
            residual = f"{self.residual_m[i] * 1e3:11.3f}  {np.degrees(self.residual_rad[i]):10.3f}"
            offset = f"{np.linalg.norm(self.offsets[i][:3, 3]) * 1e3:11.1f}"
            rows.append(f"{n:<{width}}  {spread}  {residual}  {offset}")
        return "\n".join(rows)


def register(
    samples: ArrayLike, rest: ArrayLike, base_offset: ArrayLike | None = None
) -> Registration:
    """The registration and offsets from raw body poses at the rest pose.

    samples: (N, k, 4, 4) raw body poses in the mocap world (N measurements of k = n + 1
        bodies, base first; read with identity offsets and registration).
    rest: (k, 4, 4) the model's rest frames (base first; ``rest_frames(config)``).
    base_offset: (4, 4) the base body's pivot in the base frame (default identity).
    """
    s = np.asarray(samples, dtype=np.float64)
    rest_a = np.asarray(rest, dtype=np.float64)
    if s.ndim != 4 or s.shape[2:] != (4, 4) or len(s) == 0:
        raise ValueError(f"samples: expected shape (N, k, 4, 4) with N >= 1, got {s.shape}")
    if rest_a.shape != s.shape[1:]:
        raise ValueError(
            f"rest: expected shape {s.shape[1:]} (one rest frame per body), got {rest_a.shape}"
        )
    if not np.all(np.isfinite(s)):
        bad = np.argwhere(~np.isfinite(s))[0]
        raise ValueError(f"samples[{bad[0]}, {bad[1]}] is not finite")
    o0 = np.eye(4) if base_offset is None else np.asarray(base_offset, dtype=np.float64)
    if o0.shape != (4, 4):
        raise ValueError(f"base_offset: expected shape (4, 4), got {o0.shape}")
    n, k = s.shape[:2]
    mean = np.array([average_pose(s[:, i]) for i in range(k)])
    reg = rest_a[0] @ o0 @ invert(mean[0])
    offsets = np.array([invert(rest_a[i]) @ reg @ mean[i] for i in range(k)])
    offsets_inv = [invert(o) for o in offsets]

    spread_m = np.sqrt(np.mean(np.sum((s[:, :, :3, 3] - mean[:, :3, 3]) ** 2, axis=2), axis=0))
    # the rotation of each sample relative to its body's average: R̄ᵀ R
    rel = np.einsum("kba,nkbc->nkac", mean[:, :3, :3], s[:, :, :3, :3])
    spread_rad = np.sqrt(np.mean(rotation_angle(rel) ** 2, axis=0))
    # each sample mapped with the result, relative to its rest frame: S_rest⁻¹ · R · T · O⁻¹
    left = np.array([invert(rest_a[i]) @ reg for i in range(k)])
    err = np.einsum("kab,nkbc,kcd->nkad", left, s, np.array(offsets_inv))
    res_m = np.linalg.norm(err[:, :, :3, 3], axis=2).max(axis=0)
    res_rad = rotation_angle(err[:, :, :3, :3]).max(axis=0)
    return Registration(reg, offsets, mean, spread_m, spread_rad, res_m, res_rad, n)


def rest_frames(config: Config) -> F64:
    """The model's straight rest frames (n+1, 4, 4): the arm's kinematics at its rest
    configuration (straight, every segment at rest length)."""
    arm = Arm(config)
    frames: F64 = arm.forward(arm.rest_configuration())
    return frames


def raw_config(config: Config) -> Config:
    """``config`` with identity offsets and registration: its source reports raw poses."""
    return config.merged(RAW_FRAGMENT)


def collect(
    source: MocapSource,
    count: int,
    timeout_s: float,
    names: list[str] | None = None,
    clock: Callable[[], float] = time.monotonic,
) -> F64:
    """``count`` measurements with every frame valid, as (count, k, 4, 4); measurements with
    an invalid frame are skipped. Raises ``TimeoutError`` after ``timeout_s`` naming the bodies
    that were invalid."""
    if count < 1:
        raise ValueError(f"--samples = {count} must be >= 1")
    out: list[F64] = []
    invalid: NDArray[np.int64] | None = None
    seen = 0
    wait = getattr(source, "wait", None)
    deadline = clock() + timeout_s
    while len(out) < count:
        if clock() > deadline:
            raise TimeoutError(_shortfall(len(out), count, timeout_s, seen, invalid, names))
        m: Measurement | None = source.read()
        if m is not None:
            valid = np.asarray(m.valid, dtype=bool)
            if invalid is None:
                invalid = np.zeros(len(valid), dtype=np.int64)
            seen += 1
            invalid += ~valid
            if valid.all():
                out.append(np.array(m.frames))
                continue
        # nothing new, or a frame with an invalid body (a stale stream repeats those): wait
        if wait is not None:
            wait(min(0.1, max(0.0, deadline - clock())))
        else:
            time.sleep(0.002)
    return np.array(out)


def _shortfall(
    got: int,
    count: int,
    timeout_s: float,
    seen: int,
    invalid: NDArray[np.int64] | None,
    names: list[str] | None,
) -> str:
    msg = f"{got} of {count} samples with every body valid after {timeout_s} s"
    if invalid is None or seen == 0:
        return msg + " (no measurement arrived: is the system streaming?)"
    bad = [
        f"mocap.bodies[{i}]{' = ' + repr(names[i]) if names else ''} invalid in "
        f"{100 * c / seen:.0f} % of {seen}"
        for i, c in enumerate(invalid)
        if c
    ]
    return msg + ("; " + ", ".join(bad) if bad else "")


def run(
    config: Config,
    samples: int,
    out: Path,
    timeout_s: float = 30.0,
    open_source_fn: Callable[[Config], MocapSource] = open_source,
) -> Registration:
    """``puj mocap register``: reads ``samples`` raw measurements from ``config``'s motion
    capture, computes the registration and offsets and writes the fragment to ``out``."""
    section = config.section("mocap")
    names = [str(b) for b in section.get("bodies", [])]
    offsets = section.get("offsets") or []
    base_offset = from_transform_config(offsets[0]) if offsets else np.eye(4)
    rest = rest_frames(config)
    source = open_source_fn(raw_config(config))
    try:
        raw = collect(source, samples, timeout_s, names)
        info: dict[str, Any] = source.info()
    finally:
        source.close()
    result = register(raw, rest, base_offset)
    server = info.get("server") or info.get("kind") or ""
    header = (
        f"puj mocap register: {samples} samples from {info.get('backend', '?')} {server}\n"
        f"convention: S_i = registration · T_w_bi · offset_i⁻¹ equals the rest frame S_i_rest;\n"
        f"registration from the base body with offset_0 = "
        f"{'the config offsets[0]' if offsets else 'identity'}\n"
        f"largest residual {result.residual_m.max() * 1e3:.3f} mm, "
        f"{np.degrees(result.residual_rad.max()):.3f} deg"
    )
    out.write_text(result.to_toml(header))
    return result
