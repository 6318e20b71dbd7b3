"""The Pinocchio model equivalent to a PUJ arm with the ``"paper"`` parametrization.

A PUJ segment is ``Trans(z, d1) · Ry(θ1) · Rx(θ2) · Trans(z, d2)`` (paper eq. 2), so the arm is
the serial chain of 4n one-DoF joints PZ, RY, RX, PZ, …, every joint placed at the identity
relative to its parent joint (the joint motion itself carries the whole transform), with the
configuration vector in the same order as puj's ``q = [d1, θ1, θ2, d2, …]``. A ``"tip"`` frame
sits at the last joint with identity placement, so its placement is puj's tip frame and its
``LOCAL_WORLD_ALIGNED`` frame Jacobian (rows ``[v; ω]`` in base axes, v of the tip origin) is
puj's analytic Jacobian.

With ``twist=True`` every segment ends in an RZ joint: ``PZ, RY, RX, PZ, RZ`` is
``Trans(z, d1) · Ry(θ1) · Rx(θ2) · Trans(z, d2) · Rz(γ)``, puj's twist-aware segment
``(d1, θ1, θ2, d2, γ)`` (the z translation and the z rotation commute).

Used by ``benches/peers.py`` and ``tests/test_pinocchio.py``; importing needs ``pinocchio``
(PyPI ``pin``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

JOINTS_PER_SEGMENT = ("PZ", "RY", "RX", "PZ")
JOINTS_PER_TWISTED_SEGMENT = ("PZ", "RY", "RX", "PZ", "RZ")


@dataclass
class PujChain:
    """A Pinocchio model/data pair for an n-segment PUJ arm, and the tip frame id."""

    model: pin.Model
    data: pin.Data
    tip: int
    joints_per_segment: int = 4

    @property
    def nq(self) -> int:
        return self.model.nq

    def tip_placement(self, q: np.ndarray) -> np.ndarray:
        """Tip frame as a (4, 4) homogeneous matrix (runs forward kinematics)."""
        pin.forwardKinematics(self.model, self.data, q)
        return pin.updateFramePlacement(self.model, self.data, self.tip).homogeneous

    def joint_frames(self, q: np.ndarray) -> np.ndarray:
        """``T_0^0 … T_0^n`` as (n+1, 4, 4): the base and the frame after every segment's d2."""
        pin.forwardKinematics(self.model, self.data, q)
        k = self.joints_per_segment
        n = self.model.nq // k
        out = np.empty((n + 1, 4, 4))
        out[0] = np.eye(4)
        for i in range(n):
            # Joint ids start at 1 (0 is the universe); the last joint of segment i is k(i + 1).
            out[i + 1] = self.data.oMi[k * i + k].homogeneous
        return out

    def frame_jacobian(self, q: np.ndarray) -> np.ndarray:
        """The tip's (6, 4n) frame Jacobian in ``LOCAL_WORLD_ALIGNED`` (includes FK)."""
        return pin.computeFrameJacobian(
            self.model, self.data, q, self.tip, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )


def build_chain(segments: int = 4, twist: bool = False) -> PujChain:
    """The PZ-RY-RX-PZ chain of ``segments`` PUJ segments (``"paper"`` parametrization), or
    PZ-RY-RX-PZ-RZ with ``twist``."""
    if segments < 1:
        raise ValueError(f"segments = {segments} must be ≥ 1")
    model = pin.Model()
    makers = {
        "PZ": pin.JointModelPZ,
        "RY": pin.JointModelRY,
        "RX": pin.JointModelRX,
        "RZ": pin.JointModelRZ,
    }
    kinds = JOINTS_PER_TWISTED_SEGMENT if twist else JOINTS_PER_SEGMENT
    parent = 0
    identity = pin.SE3.Identity()
    # Generous limits: puj has none, and Pinocchio's FK ignores them anyway.
    for i in range(segments):
        for k, kind in enumerate(kinds):
            parent = model.addJoint(
                parent,
                makers[kind](),
                identity,
                f"seg{i}_{k}_{kind}",
                np.array([1e3]),
                np.array([1e3]),
                np.array([-10.0]),
                np.array([10.0]),
            )
    tip = model.addFrame(pin.Frame("tip", parent, identity, pin.FrameType.OP_FRAME))
    return PujChain(model=model, data=model.createData(), tip=tip, joints_per_segment=len(kinds))
