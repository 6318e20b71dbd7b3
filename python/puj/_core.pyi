"""Type stubs of the compiled extension ``puj._core`` (checked by ``mypy.stubtest``)."""

import os
from collections.abc import Callable, Sequence
from typing import Any, Literal, final, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray
from typing_extensions import disjoint_base

__all__ = [
    "Arm",
    "Config",
    "ConvergenceError",
    "DeviceError",
    "Emulator",
    "Measurement",
    "ModbusServer",
    "NatNetSource",
    "NativeDevice",
    "PccArm",
    "RunReport",
    "Runner",
    "SimulatedRig",
    "SoftArmSim",
    "SIM_CAPTURE_HZ",
    "StaticState",
    "TaskSpaceController",
    "Trajectory",
    "Valves",
    "__version__",
    "chambers_from_components",
    "monotonic_s",
    "natnet_decode",
    "pcc_from_transform",
    "pcc_to_puj",
    "pcc_transform",
    "pinv",
    "replay_recording",
    "segment_transform",
]

__version__: str
SIM_CAPTURE_HZ: float

_F64 = NDArray[np.float64]
_Parametrization = Literal["paper", "torsion_free"]

class ConvergenceError(RuntimeError):
    """An iterative solver stopped before meeting its tolerance."""

class DeviceError(OSError):
    """A device (motion capture, valves) failed; the message names it."""

@disjoint_base
class NativeDevice:
    """The base class of the devices the runner drives without Python."""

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
    def section(self, name: str) -> dict[str, Any]: ...
    @property
    def segments(self) -> int: ...
    @property
    def segment_lengths(self) -> list[float]: ...
    @property
    def parametrization(self) -> str: ...
    @property
    def max_pressure_pa(self) -> float: ...
    @property
    def youngs_modulus_pa(self) -> float: ...
    @property
    def gravity_m_s2(self) -> tuple[float, float, float]: ...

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
def chambers_from_components(p_y: float, p_x: float, p_z: float = 0.0) -> _F64: ...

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
    @property
    def load_kg(self) -> float: ...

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

# ---- the loop (puj.io) ---------------------------------------------------------------------------

@final
class Measurement:
    """One capture: receive stamp (s, local monotonic), frames (n+1, 4, 4), valid (n+1,) bool."""

    def __new__(
        cls,
        stamp_s: float,
        frames: ArrayLike,
        valid: Sequence[bool] | None = None,
        seq: int = 0,
        device_stamp_s: float | None = None,
    ) -> Measurement: ...
    @property
    def stamp_s(self) -> float: ...
    @property
    def device_stamp_s(self) -> float | None: ...
    @property
    def seq(self) -> int: ...
    @property
    def frames(self) -> _F64: ...
    @property
    def valid(self) -> NDArray[np.bool_]: ...

@final
class SimulatedRig(NativeDevice):
    """The simulated arm with simulated motion capture and valves: source, sink and clock."""

    def __new__(
        cls,
        config: Config | str | os.PathLike[str] | None = None,
        *,
        tip_mass_kg: float | None = None,
        tip_spring: tuple[ArrayLike, float] | None = None,
        pivot_offset_m: float | None = None,
        marker_radius_m: float | None = None,
        noise_m: float | None = None,
        latency_s: float | None = None,
        capture_hz: float | None = None,
        valve_time_constant_s: float | None = None,
        start_pressures: ArrayLike | None = None,
        seed: int = 0,
    ) -> SimulatedRig: ...
    @staticmethod
    def for_sim_run(
        config: Config | str | os.PathLike[str] | None = None, *, seed: int = 0
    ) -> SimulatedRig: ...
    @property
    def n_segments(self) -> int: ...
    def now(self) -> float: ...
    def wait_until(self, deadline_s: float) -> None: ...
    def read(self) -> Measurement | None: ...
    def write(self, pressures: ArrayLike) -> None: ...
    def vent(self) -> None: ...
    def true_frames(self) -> _F64: ...
    @property
    def commanded(self) -> _F64: ...
    @property
    def actual(self) -> _F64: ...
    def set_loads(
        self, tip_mass_kg: float | None = None, tip_spring: tuple[ArrayLike, float] | None = None
    ) -> None: ...

@final
class Trajectory:
    """A piecewise-linear reference from CSV: ``t,x,y,z`` or ``t,x,y,z,qx,qy,qz,qw``."""

    @staticmethod
    def from_csv(text: str) -> Trajectory: ...
    @staticmethod
    def load(path: str | os.PathLike[str]) -> Trajectory: ...
    @property
    def duration_s(self) -> float: ...
    def at(self, t_s: float) -> tuple[_F64, _F64]: ...

@final
class RunReport:
    """What a run did (see ``puj.io``)."""

    @property
    def ticks(self) -> int: ...
    @property
    def overruns(self) -> int: ...
    @property
    def max_lateness_s(self) -> float: ...
    @property
    def final_error_m(self) -> float: ...
    @property
    def final_true_error_m(self) -> float | None: ...
    @property
    def fault(self) -> str | None: ...
    @property
    def interrupted(self) -> bool: ...
    @property
    def final_state(self) -> str: ...
    @property
    def events(self) -> list[dict[str, Any]]: ...
    @property
    def stages(self) -> dict[str, dict[str, int]]: ...
    @property
    def jitter(self) -> dict[str, int]: ...
    @property
    def input_to_write(self) -> dict[str, int]: ...
    @property
    def vent(self) -> dict[str, Any]: ...
    @property
    def live_dropped(self) -> int | None: ...
    @property
    def trace(self) -> dict[str, Any]: ...

def monotonic_s() -> float:
    """Seconds on ``CLOCK_MONOTONIC``, equal to ``time.monotonic()`` (what drivers stamp
    measurements with)."""

def replay_recording(path: str | os.PathLike[str]) -> dict[str, Any]: ...

@final
class Runner:
    """read → check → update → limit → write → record, with the safety supervisor."""

    def __new__(
        cls,
        config: Config | str | os.PathLike[str],
        source: Any,
        sink: Any,
        *,
        clock: Any | None = None,
        controller: TaskSpaceController | None = None,
        record: str | os.PathLike[str] | None = None,
        live: str | None = None,
        pace: bool = False,
        wait: str | None = None,
    ) -> Runner: ...
    @property
    def live_address(self) -> tuple[str, int] | None: ...
    def run(
        self,
        reference: Any,
        duration_s: float,
        *,
        progress: Callable[[int, int], object] | None = None,
        progress_every: int = 10,
    ) -> RunReport: ...
    def run_program(
        self,
        program: Callable[[float, Measurement, bool, _F64 | None], ArrayLike | None],
        duration_s: float,
        *,
        progress: Callable[[int, int], object] | None = None,
        progress_every: int = 10,
    ) -> RunReport: ...

# ---- Valves (crates/puj-py/src/valves.rs) --------------------------------------------------------

@final
class Valves(NativeDevice):
    """The valves of a configuration's ``[valves]`` section."""

    @staticmethod
    def open(config: Config) -> Valves: ...
    @property
    def backend(self) -> Literal["modbus_tcp", "serial", "none"]: ...
    @property
    def segments(self) -> int: ...
    @property
    def limit_pa(self) -> float: ...
    def write(self, pressures: ArrayLike) -> None: ...
    def vent(self) -> None: ...
    def close(self) -> None: ...
    def actual(self) -> _F64 | None: ...
    @property
    def vent_attempts(self) -> int: ...
    @property
    def last_vent_error(self) -> str | None: ...

@final
class ModbusServer:
    """A Modbus TCP server on 127.0.0.1 in a background thread."""

    def __new__(cls, port: int = 0, holding: int = 16, input: int = 16) -> ModbusServer: ...
    @property
    def port(self) -> int: ...
    @property
    def writes(self) -> int: ...
    def holding(self) -> list[int]: ...
    def set_input(self, start: int, values: list[int]) -> None: ...
    def stop(self) -> None: ...

# ---- end Valves ----------------------------------------------------------------------------------
# ---- NatNet (puj.drivers.natnet) -----------------------------------------------------------------

def natnet_decode(packet: bytes, version: tuple[int, int] = ...) -> dict[str, Any]: ...

@final
class NatNetSource(NativeDevice):
    """Segment-end frames from the NatNet server of ``[mocap]`` (a native source of Runner)."""

    def __new__(cls, config: Config | str | os.PathLike[str]) -> NatNetSource: ...
    def read(self) -> Measurement | None: ...
    def wait_for_frame(self, timeout_s: float = 2.0) -> None: ...
    def info(self) -> dict[str, Any]: ...
    def close(self) -> None: ...

# ---- end NatNet ----------------------------------------------------------------------------------
# ---- Emulator (crates/puj-py/src/emulate.rs) -----------------------------------------------------

@final
class Emulator:
    """The simulated arm in real time behind NatNet and Modbus TCP servers on 127.0.0.1."""

    def __new__(
        cls,
        config: Config | str | os.PathLike[str] | None = None,
        *,
        command_port: int = 0,
        data_port: int = 0,
        modbus_port: int = 0,
        mocap_rate_hz: float | None = None,
        natnet_version: tuple[int, int] | None = None,
        multicast: bool = False,
        noise_m: float | None = None,
        latency_s: float | None = None,
        valve_time_constant_s: float | None = None,
        pivot_offset_m: float | None = None,
        tip_mass_kg: float | None = None,
        seed: int = 0,
        dead_chambers: Sequence[tuple[int, int]] = ...,
    ) -> Emulator: ...
    @property
    def mocap_rate_hz(self) -> float: ...
    @property
    def ports(self) -> dict[str, int]: ...
    @property
    def bodies(self) -> list[tuple[str, int]]: ...
    def registers(self) -> list[int]: ...
    def commanded(self) -> _F64: ...
    def actual(self) -> _F64: ...
    def true_frames(self) -> _F64: ...
    def stats(self) -> dict[str, Any]: ...
    def set_tracked(self, index: int, tracked: bool) -> None: ...
    def set_streaming(self, on: bool) -> None: ...
    def stop(self) -> None: ...
    def __enter__(self) -> Emulator: ...
    def __exit__(self, *_args: object) -> None: ...

# ---- end Emulator --------------------------------------------------------------------------------
