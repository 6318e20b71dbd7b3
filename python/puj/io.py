"""The loop every front end shares, from Python (implemented in Rust, ``puj-io``).

* :class:`Measurement`: one capture of the segment-end frames ``(n+1, 4, 4)`` with its receive
  stamp (local monotonic time, s), per-frame ``valid`` flags and a sequence number;
* :class:`SimulatedRig`: the simulated arm behind simulated motion capture (noise, pivot offset,
  latency) and valves (first-order lag) on simulated time — source, sink and clock at once;
* :class:`Runner`: read → check → update → limit → write → record at the controller's rate,
  with the safety supervisor (``[safety]``) between the controller and the sink;
* :class:`Trajectory`: a CSV reference ``t,x,y,z[,qx,qy,qz,qw]``.

Any object with ``read() -> Measurement | None`` is a source, any with ``write(pressures)`` and
``vent()`` a sink, any with ``now()`` and ``wait_until(t)`` a clock. See ``docs/architecture.md``.
"""

from __future__ import annotations

from ._core import Measurement, RunReport, Runner, SimulatedRig, Trajectory

__all__ = ["Measurement", "RunReport", "Runner", "SimulatedRig", "Trajectory"]
