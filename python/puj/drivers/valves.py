"""Valves: the ``[valves]`` section of a configuration as a sink of chamber pressures.

The drivers (Modbus TCP, puj's serial frame) are Rust (``crates/puj-io/src/valves``); this module
only opens them. Pressures are ``(n, 4)`` gauge Pa, order p1..p4 per segment; every command is
clamped to ``[0, valves.max_pressure_pa or actuation.max_pressure_pa]``, scaled to device units
and sent in one request. Non-finite pressures raise ``ValueError`` and never reach a valve.

>>> with open(puj.Config.load("arm.toml")) as v:   # doctest: +SKIP
...     v.write(np.full((4, 4), 0.5e5))
...     v.actual()                                   # read back, where the device has it

Errors: ``ConnectionError`` (connection lost), ``TimeoutError`` (no answer in
``valves.timeout_s``), ``puj.DeviceError`` (an ``OSError``: the device refused), each naming
the device.
"""

from __future__ import annotations

import os
from types import TracebackType

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._core import Config, ModbusServer
from .._core import Valves as _Valves
from . import as_config

__all__ = ["ModbusServer", "Valves", "open"]


class Valves:
    """An open valve driver; a context manager that vents and releases it on exit."""

    def __init__(self, inner: _Valves) -> None:
        self._inner = inner

    @property
    def backend(self) -> str:
        """``"modbus_tcp"``, ``"serial"`` or ``"none"``."""
        return self._inner.backend

    @property
    def segments(self) -> int:
        """Rows of a command."""
        return self._inner.segments

    @property
    def limit_pa(self) -> float:
        """Commands are clamped to ``[0, limit_pa]`` (Pa)."""
        return self._inner.limit_pa

    def write(self, pressures: ArrayLike) -> None:
        """Commands ``(n, 4)`` chamber pressures (Pa)."""
        self._inner.write(pressures)

    def vent(self) -> None:
        """All chambers to zero gauge; reconnects once if the connection is gone."""
        self._inner.vent()

    def actual(self) -> NDArray[np.float64] | None:
        """Actual pressures (Pa, ``(n, 4)``) read back at the last write, or None."""
        return self._inner.actual()

    def close(self) -> None:
        """Vents and releases the device."""
        self._inner.close()

    def __enter__(self) -> Valves:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def open(config: Config | str | os.PathLike[str]) -> Valves:  # noqa: A001 - the module's verb
    """Connects to the valves of ``config`` (a :class:`puj.Config` or a TOML path)."""
    return Valves(_Valves.open(as_config(config)))
