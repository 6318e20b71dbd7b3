"""Motion-capture sources by ``[mocap] backend``: what ``puj run`` and ``puj mocap check`` read.

* ``"natnet"``: :class:`puj.io.NatNetSource`, the Rust client (a native source: the loop reads it
  without Python);
* ``"motioncapture"``: the libmotioncapture driver (``puj.drivers.motioncapture``, optional extra
  ``puj[motioncapture]``), a Python source with the same ``read()`` and ``info()``.

Every source has ``read() -> Measurement | None`` (the newest capture since the previous call)
and ``info() -> dict`` (``backend``, ``server``, ``natnet_version`` or the SDK's version,
``bodies``: ``[{"name", "id"}]`` in frame order, and ``latency_s`` where the backend knows it).
"""

from __future__ import annotations

from .._core import Config
from . import MocapSource, open_source

__all__ = ["backend", "open"]


def backend(config: Config, section: str) -> str:
    """``[section] backend`` of ``config`` (``"none"`` when absent)."""
    return str(config.section(section).get("backend", "none"))


def open(config: Config) -> MocapSource:  # noqa: A001 - the module's verb
    """Connects to the motion capture of ``config`` (:func:`puj.drivers.open_source`); errors
    name the server or the key."""
    return open_source(config)
