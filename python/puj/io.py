"""The loop every front end shares, from Python (implemented in Rust, ``puj-io``).

* :class:`Measurement`: one capture of the segment-end frames ``(n+1, 4, 4)`` with its receive
  stamp (local monotonic time, s), per-frame ``valid`` flags and a sequence number;
* :class:`SimulatedRig`: the simulated arm behind simulated motion capture (noise, pivot offset,
  latency) and valves (first-order lag) on simulated time — source, sink and clock at once;
* :class:`Runner`: read → check → update → limit → write → record at the controller's rate,
  with the safety supervisor (``[safety]``) between the controller and the sink; optionally
  recorded (``record=``), served live to Foxglove (``live="[HOST:]PORT"``, see
  ``docs/recording.md``) and paced to wall time (``pace=True``);
* :class:`Trajectory`: a CSV reference ``t,x,y,z[,qx,qy,qz,qw]``;
* :class:`NatNetSource`: the segment-end frames from the NatNet server of ``[mocap]`` (Rust);
  ``read()`` and ``info()`` (server, version, bodies, latency);
* :class:`Valves`: the valve driver of ``[valves]`` (Rust; ``puj.drivers.valves.open``);
* :class:`Emulator`: the simulated arm in real time behind a NatNet and a Modbus TCP server on
  127.0.0.1 (``puj emulate``, ``docs/emulate.md``).
* :func:`monotonic_s`: the time base of stamps and of the runner's wall clock (s); a Python
  source stamps what it receives with it.

Any object with ``read() -> Measurement | None`` is a source, any with ``write(pressures)`` and
``vent()`` a sink, any with ``now()`` and ``wait_until(t)`` a clock. The rig, ``NatNetSource``
and ``Valves`` are native: the runner uses them without calling Python. See
``docs/architecture.md``.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from ._core import (
    SIM_CAPTURE_HZ,
    Emulator,
    Measurement,
    NatNetSource,
    Runner,
    RunReport,
    SimulatedRig,
    Trajectory,
    Valves,
    monotonic_s,
)

__all__ = [
    "SIM_CAPTURE_HZ",
    "Clock",
    "Emulator",
    "Measurement",
    "NatNetSource",
    "RunReport",
    "Runner",
    "SimulatedRig",
    "Sink",
    "Source",
    "Trajectory",
    "Valves",
    "monotonic_s",
]


class Source(Protocol):
    """Where measurements come from."""

    def read(self) -> Measurement | None:
        """The newest measurement since the previous call, or None if nothing new arrived."""
        ...


class Sink(Protocol):
    """Where pressure commands go."""

    def write(self, pressures: NDArray[np.float64]) -> None:
        """Commands chamber pressures (n, 4) in Pa."""
        ...

    def vent(self) -> None:
        """Vents every chamber."""
        ...


class Clock(Protocol):
    """The loop's time (s) and absolute waits."""

    def now(self) -> float: ...

    def wait_until(self, deadline_s: float) -> None: ...
