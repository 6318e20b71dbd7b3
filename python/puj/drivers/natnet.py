"""NatNet (OptiTrack Motive) from Python: the Rust decoder of ``puj-io``.

``decode(packet, version)`` reads one UDP packet (header included) of NatNet 3.0 through 4.2 and
returns a dict with ``"kind"`` (``"frame_of_data"``, ``"model_defs"``, ``"server_info"``,
``"keep_alive"``, …) and the message's fields: a frame's ``rigid_bodies`` carry ``id``,
``position`` (m), ``rotation`` ``(qx, qy, qz, qw)``, ``mean_error`` (m) and ``tracking_valid``.
A truncated, oversized or garbage packet raises ``ValueError`` naming the byte offset and what
was expected there. Layouts: ``docs/natnet.md``.
"""

from __future__ import annotations

from typing import Any

from .. import _core

__all__ = ["decode"]


def decode(packet: bytes, version: tuple[int, int] = (3, 0)) -> dict[str, Any]:
    """Decodes one NatNet packet sent at ``version`` ``(major, minor)`` (the server's version
    from its SERVERINFO; SERVERINFO itself decodes at any version)."""
    return _core.natnet_decode(bytes(packet), (int(version[0]), int(version[1])))
