"""Device drivers of puj: thin facades over the Rust drivers of ``puj-io``, and the Python-only
libmotioncapture backend.

:func:`open_source` opens the motion capture that ``[mocap] backend`` names:

* ``"natnet"``: OptiTrack Motive over NatNet, :class:`puj.io.NatNetSource` (Rust);
* ``"motioncapture"``: Vicon, Qualisys, VRPN, … through libmotioncapture,
  :class:`puj.drivers.motioncapture.MotionCaptureSource` (``pip install 'puj[motioncapture]'``).

Either is a source of :class:`puj.io.Runner` with ``read()``, ``info()`` and ``close()``.
"""

from __future__ import annotations

import importlib
import os
from typing import Any, Protocol

from .._core import Config, Measurement

__all__ = ["MocapSource", "as_config", "open_source"]

#: Submodules imported on first attribute access (PEP 562): ``puj.drivers.natnet.decode`` works
#: after ``import puj`` alone.
_LAZY = ("frames", "motioncapture", "natnet", "sources", "valves")


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'puj.drivers' has no attribute {name!r}")


class MocapSource(Protocol):
    """A motion-capture source: the loop's ``Source`` plus what the bring-up tools show."""

    def read(self) -> Measurement | None:
        """The newest measurement since the previous call, or None if nothing new arrived."""
        ...

    def info(self) -> dict[str, Any]:
        """``backend``, the server (or kind), ``bodies`` and backend-specific facts."""
        ...

    def close(self) -> None:
        """Releases the connection (idempotent)."""
        ...


def as_config(config: Config | str | os.PathLike[str]) -> Config:
    """A ``Config``, loading a TOML path."""
    return config if isinstance(config, Config) else Config.load(config)


def open_source(config: Config | str | os.PathLike[str]) -> MocapSource:
    """Opens (connects) the motion capture of ``[mocap] backend``.

    Raises ``ValueError`` naming ``mocap.backend`` when it is ``"none"``, or when the backend's
    driver is not available in this installation (with what to install).
    """
    config = as_config(config)
    backend = config.section("mocap").get("backend", "none")
    if backend == "natnet":
        from .. import io

        natnet = getattr(io, "NatNetSource", None)  # the Rust client, when this build has it
        if natnet is None:
            raise ValueError(
                'mocap.backend = "natnet": this build of puj has no puj.io.NatNetSource '
                "(the NatNet client of puj-io); rebuild puj with its natnet feature"
            )
        source: MocapSource = natnet(config)
        return source
    if backend == "motioncapture":
        from .motioncapture import MotionCaptureSource

        return MotionCaptureSource(config)
    raise ValueError(
        f'mocap.backend = "{backend}": no motion capture is configured '
        '(set [mocap] backend = "natnet" or "motioncapture", and its bodies)'
    )
