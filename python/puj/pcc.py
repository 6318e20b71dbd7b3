"""Piecewise constant curvature (PCC), the comparison model.

A segment is ``(phi, psi, length)``: bending-plane angle φ (rad), bend angle ψ ≥ 0 (rad) and
arc length (m), with ``R = Rz(φ) Ry(ψ) Rz(-φ)``.
"""

from ._core import PccArm
from ._core import pcc_from_transform as from_transform
from ._core import pcc_to_puj as to_puj
from ._core import pcc_transform as transform

__all__ = ["PccArm", "from_transform", "to_puj", "transform"]
