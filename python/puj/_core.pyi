"""Type stubs of the compiled extension ``puj._core`` (checked by ``mypy.stubtest``)."""

import os
from typing import Literal, final, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "Arm",
    "Config",
    "ConvergenceError",
    "PccArm",
    "SoftArmSim",
    "StaticState",
    "TaskSpaceController",
    "__version__",
    "pcc_from_transform",
    "pcc_to_puj",
    "pcc_transform",
    "pinv",
    "segment_transform",
]

__version__: str

_F64 = NDArray[np.float64]
_Parametrization = Literal["paper", "torsion_free"]

class ConvergenceError(RuntimeError):
    """An iterative solver stopped before meeting its tolerance."""

@final
class Config:
    """A validated puj configuration (TOML schema, parsed and checked in Rust)."""

    @staticmethod
    def load(path: str | os.PathLike[str]) -> Config: ...
    @staticmethod
    def from_toml(text: str) -> Config: ...
    @staticmethod
    def default(segments: int = 4, parametrization: str = "paper") -> Config: ...
    @staticmethod
    def paper_arm() -> Config: ...
    def merged(self, fragment: str) -> Config: ...
    def to_toml(self) -> str: ...
    @property
    def segments(self) -> int: ...
    @property
    def segment_lengths(self) -> list[float]: ...
    @property
    def parametrization(self) -> str: ...

@final
class Arm:
    """PUJ arm: n segments, each ``(d1, θ1, θ2, d2)`` in (m, rad, rad, m); with
    ``twist=True`` each ``(d1, θ1, θ2, d2, γ)`` (γ: unactuated twist about the tip axis, rad)
    and every ``4n`` below is ``5n``."""

    def __new__(
        cls,
        config: Config | str | os.PathLike[str] | None = None,
        *,
        segments: int | None = None,
        parametrization: str | None = None,
        twist: bool = False,
    ) -> Arm: ...
    @property
    def n_segments(self) -> int: ...
    @property
    def dof(self) -> int: ...
    @property
    def twist(self) -> bool: ...
    @property
    def parametrization(self) -> str: ...
    @property
    def segment_lengths(self) -> _F64: ...
    def rest_configuration(self) -> _F64: ...
    def forward(self, q: ArrayLike) -> _F64:
        """(4n,) → frames (n+1, 4, 4); batch (B, 4n) → (B, n+1, 4, 4)."""
    def tip(self, q: ArrayLike) -> _F64:
        """(4n,) → (4, 4); batch (B, 4n) → (B, 4, 4)."""
    @overload
    def estimate(
        self,
        frames: ArrayLike,
        method: str | None = None,
        *,
        epsilon_rad: float | None = None,
        position_noise_m: float | None = None,
        return_diagnostics: Literal[False] = False,
    ) -> _F64: ...
    @overload
    def estimate(
        self,
        frames: ArrayLike,
        method: str | None = None,
        *,
        epsilon_rad: float | None = None,
        position_noise_m: float | None = None,
        return_diagnostics: Literal[True],
    ) -> tuple[_F64, dict[str, _F64]]: ...
    def jacobian(self, q: ArrayLike, method: str = "analytic", *, step: float = 1e-6) -> _F64:
        """(4n,) → (6, 4n) rows [v; ω] in the base frame; batch (B, 4n) → (B, 6, 4n)."""
    def jacobian_pinv(
        self, q: ArrayLike, *, damping: float = 0.02, singular_threshold: float = 0.05
    ) -> _F64:
        """Damped least-squares inverse of the Jacobian at q, (4n, 6)."""

@final
class PccArm:
    """PCC arm: configuration ``c = [φ, ψ, l] * n`` (rad, rad, m)."""

    def __new__(
        cls,
        config: Config | str | os.PathLike[str] | None = None,
        *,
        segments: int | None = None,
    ) -> PccArm: ...
    @property
    def n_segments(self) -> int: ...
    @property
    def dof(self) -> int: ...
    def forward(self, c: ArrayLike) -> _F64: ...
    def estimate(self, frames: ArrayLike) -> _F64: ...
    def jacobian(self, c: ArrayLike) -> _F64: ...

def segment_transform(qi: ArrayLike, parametrization: str = "paper") -> _F64: ...
def pcc_transform(phi: float, psi: float, length: float) -> _F64: ...
def pcc_from_transform(t: ArrayLike) -> tuple[float, float, float]: ...
def pcc_to_puj(phi: float, psi: float, length: float, parametrization: str = "paper") -> _F64: ...
def pinv(
    j: ArrayLike,
    damping: float = 0.0,
    *,
    rtol: float | None = None,
    singular_threshold: float | None = None,
) -> _F64: ...

# ---- TaskSpaceController (crates/puj-py/src/control.rs) -------------------------------------

@final
class TaskSpaceController:
    """The task-space controller of paper eq. (5) (PUJ, or the PCC baseline), with its state.

    One ``update`` per control tick: measured frames in, chamber pressures (n, 4) in Pa out.
    With ``twist=True`` the PUJ model carries the twist γ per segment: frames are fitted with
    it and the solve uses the actuated columns of the Jacobian at that twisted configuration.
    """

    def __new__(
        cls, config: Config | str | os.PathLike[str] | None = None, *, twist: bool = False
    ) -> TaskSpaceController: ...
    def reset(self, pressures: ArrayLike | None = None) -> None:
        """Back to rest, or to holding ``pressures`` (n, 4) in Pa with their torques."""
    def torques_of(self, pressures: ArrayLike) -> _F64:
        """(τ_y, τ_x, F_z) per segment (n, 3) produced by pressures (n, 4), paper eq. (7)."""
    def update(
        self,
        frames: ArrayLike,
        target: ArrayLike,
        dt: float,
        target_velocity: ArrayLike | None = None,
    ) -> _F64:
        """frames (n+1, 4, 4), target (3,) or (4, 4), dt in s → pressures (n, 4) in Pa."""
    @property
    def n_segments(self) -> int: ...
    @property
    def rate_hz(self) -> float: ...
    @property
    def task(self) -> str: ...
    @property
    def model(self) -> str: ...
    @property
    def pressure_limits(self) -> tuple[float, float]: ...
    @property
    def pressures(self) -> _F64: ...
    @property
    def torques(self) -> _F64: ...
    @property
    def integral(self) -> _F64: ...
    @property
    def ticks(self) -> int: ...
    @property
    def saturated(self) -> bool: ...
    @property
    def position_error_m(self) -> float: ...
    @property
    def orientation_error_rad(self) -> float: ...

# ---- end TaskSpaceController ------------------------------------------------------------------

# ---- SoftArmSim (issue 3; owner: simulator) ------------------------------------------------------

@final
class StaticState:
    """A static equilibrium of the simulated arm."""

    @property
    def frames(self) -> _F64:
        """Segment-end frames (n+1, 4, 4); frames[0] is the base."""
    @property
    def centerline(self) -> _F64:
        """Centreline points (m, 3) in m, base frame."""
    @property
    def arc_length(self) -> _F64: ...
    @property
    def converged(self) -> bool: ...
    @property
    def residual(self) -> float: ...
    @property
    def iterations(self) -> int: ...
    @property
    def base_force(self) -> _F64: ...
    @property
    def base_moment(self) -> _F64: ...
    @property
    def pressures(self) -> _F64: ...

@final
class SoftArmSim:
    """Cosserat-rod simulation of the arm of `config` (a Config or a TOML path)."""

    def __new__(cls, config: Config | str | os.PathLike[str]) -> SoftArmSim: ...
    @property
    def n_segments(self) -> int: ...
    def solve_static(
        self,
        pressures: ArrayLike | None = None,
        *,
        tip_mass: float = 0.0,
        tip_force: ArrayLike | None = None,
        tip_moment: ArrayLike | None = None,
        gravity: ArrayLike | None = None,
        tip_spring: tuple[ArrayLike, float] | None = None,
    ) -> StaticState: ...
    def reset(self, state: StaticState | None = None) -> None: ...
    def set_pressures(self, p: ArrayLike) -> None: ...
    @property
    def pressures(self) -> _F64: ...
    def set_loads(
        self,
        *,
        tip_mass: float = 0.0,
        tip_force: ArrayLike | None = None,
        tip_moment: ArrayLike | None = None,
        gravity: ArrayLike | None = None,
        tip_spring: tuple[ArrayLike, float] | None = None,
    ) -> None: ...
    def step(self, dt: float) -> None: ...
    def frames(self) -> _F64: ...
    def centerline(self) -> _F64: ...
    def energy(self) -> float: ...
    @property
    def time(self) -> float: ...
    @property
    def stable_time_step(self) -> float: ...
    def clear_warm_start(self) -> None: ...

# ---- end SoftArmSim ------------------------------------------------------------------------------
