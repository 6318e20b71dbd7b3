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

import importlib
from typing import Any

from .._core import Config, NatNetSource
from . import config_section

__all__ = ["backend", "open"]


def backend(config: Config, section: str) -> str:
    """``[section] backend`` of ``config`` (``"none"`` when absent)."""
    return str(config_section(config, section).get("backend", "none"))


def open(config: Config) -> Any:  # noqa: A001 - the module's verb
    """Connects to the motion capture of ``config``; errors name the server or the key."""
    b = backend(config, "mocap")
    if b == "natnet":
        return NatNetSource(config)
    if b == "motioncapture":
        try:
            mc = importlib.import_module("puj.drivers.motioncapture")
        except ImportError as e:
            raise ValueError(
                f'mocap.backend = "motioncapture" needs the libmotioncapture driver: {e} '
                "(pip install 'puj[motioncapture]')"
            ) from None
        opener = getattr(mc, "open", None)
        if opener is None:
            raise ValueError("puj.drivers.motioncapture has no open(config)")
        return opener(config)
    raise ValueError(
        f'mocap.backend = "{b}": no motion capture configured '
        '(set [mocap] backend = "natnet" or "motioncapture")'
    )
