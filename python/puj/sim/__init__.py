"""The Cosserat-rod simulator of the arm (docs/math.md, "The simulator"), implemented in Rust.

``SoftArmSim(config)`` (a :class:`puj.Config` or a TOML path):

* ``solve_static(pressures=None, *, tip_mass=0.0, tip_force=None, tip_moment=None,
  gravity=None)`` → :class:`StaticState` with ``.frames`` (n+1, 4, 4) (segment-end frames, as a
  mocap system sees them; ``frames[0]`` is the base), ``.centerline`` (m, 3), ``.converged``,
  ``.residual``;
* ``reset(state=None)``, ``set_pressures(p)``, ``set_loads(tip_mass=…, tip_force=…,
  tip_moment=…, gravity=…, tip_spring=(anchor, k))``, ``step(dt)``, ``frames()``,
  ``centerline()``, ``time``.

Units are SI; pressures are gauge pressures of shape (n, 4) in Pa in the chamber order of
docs/conventions.md ("Chambers"), within ``[actuation.min_pressure_pa,
actuation.max_pressure_pa]``. Loads are dead loads in the base frame; gravity defaults to the
config's ``(0, 0, 9.81)`` (the arm hangs). Bad input raises ``ValueError`` naming the
argument, the index and the bound.

:mod:`puj.sim.mocap` is the simulated motion capture the experiments measure the simulator
with (:class:`puj.sim.mocap.SimulatedMocap`).
"""

from .._core import SoftArmSim, StaticState

__all__ = ["SoftArmSim", "StaticState"]
