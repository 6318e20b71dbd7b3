"""The loop every front end shares, from Python (implemented in Rust, ``puj-io``).

* :class:`Measurement`: one capture of the segment-end frames ``(n+1, 4, 4)`` with its receive
  stamp (local monotonic time, s), per-frame ``valid`` flags and a sequence number;
* :class:`SimulatedRig`: the simulated arm behind simulated motion capture (noise, pivot offset,
  latency) and valves (first-order lag) on simulated time — source, sink and clock at once;
* :class:`Runner`: read → check → update → limit → write → record at the controller's rate,
  with the safety supervisor (``[safety]``) between the controller and the sink;
* :class:`Trajectory`: a CSV reference ``t,x,y,z[,qx,qy,qz,qw]``;
* :func:`monotonic_s`: the time base of stamps and of the runner's wall clock (s); a Python
  source stamps what it receives with it.

Any object with ``read() -> Measurement | None`` is a source, any with ``write(pressures)`` and
``vent()`` a sink, any with ``now()`` and ``wait_until(t)`` a clock. See ``docs/architecture.md``.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from ._core import Measurement, Runner, RunReport, SimulatedRig, Trajectory, monotonic_s

__all__ = [
    "Clock",
    "Measurement",
    "RunReport",
    "Runner",
    "SimulatedRig",
    "Sink",
    "Source",
    "Trajectory",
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
