"""Identification of the simulator from a recording (``puj identify``): the Young's modulus, the
damping ratio and the valve time constant that make the simulated arm, driven by the recorded
pressure commands at their recorded times, reproduce the recorded frames.

The recording's own configuration is the model (geometry, chambers, gravity). One evaluation
replays it on a :class:`puj.io.SimulatedRig` without marker noise, with the motion capture's
latency ``latency_s`` and frame rate ``mocap_rate_hz`` (inputs: the recording does not say them;
see :func:`capture_rate`) and the candidate parameters: at each recorded tick the rig is
advanced to the tick's time, its newest capture compared with the recorded frames (every segment
end's position, base frame, fresh and valid ticks only), and the tick's command written. The fit
first finds E alone from the ticks where the command has been held for ``hold_s`` (the arm at
rest: damping and valves do not matter there; a grid ×0.5 … ×2 of the recording's E refined by a
parabola), so that the lightly damped ringing, whose phase makes the full cost wavy in E, does
not trap it; then Levenberg–Marquardt on the logarithms of the three parameters over every fresh
tick, with a forward-difference Jacobian; the uncertainty is the standard error from ``σ²
(JᵀJ)⁻¹`` with σ² the residual variance (it treats the residuals as independent: the model error
is not, so it is a lower bound), the residual the RMS position error (m).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

import puj

from .io import SIM_CAPTURE_HZ, SimulatedRig
from .recording import Recording, read
from .util import F64

PARAMETERS = ("youngs_modulus_pa", "damping_ratio", "valve_time_constant_s")


@dataclass(frozen=True)
class Replay:
    """What a recording gives the fit: its config, tick times (s since the first), commands
    (T, n, 4), the recorded positions (T, n, 3) of the segment ends and which ticks count."""

    config: puj.Config
    t: F64
    command: F64
    positions: F64
    use: np.ndarray

    @staticmethod
    def of(rec: Recording, start_s: float = 0.0, duration_s: float | None = None) -> Replay:
        """The replay of ``rec`` from ``start_s`` for ``duration_s`` (default: to the end)."""
        if rec.config_text is None:
            raise ValueError("identify: the recording has no configuration")
        tk = rec.ticks
        t = tk["now_s"] - tk["now_s"][0]
        end = np.inf if duration_s is None else start_s + duration_s
        use = tk["fresh"].astype(bool) & np.all(tk["valid"], axis=1) & (t >= start_s) & (t <= end)
        if use.sum() < 20:
            raise ValueError(
                f"identify: {int(use.sum())} fresh, valid ticks in the window; need at least 20"
            )
        last = int(np.nonzero(use)[0][-1]) + 1
        return Replay(
            config=puj.Config.from_toml(rec.config_text),
            t=t[:last],
            command=np.asarray(tk["command"][:last], dtype=float),
            positions=np.asarray(tk["frames"][:last, 1:, :3, 3], dtype=float),
            use=use[:last],
        )


def simulate(rp: Replay, params: F64, latency_s: float, mocap_rate_hz: float = 120.0) -> F64:
    """The rig's measured segment-end positions (T, n, 3) at the recorded ticks under the
    recorded commands, for ``params`` = (E Pa, ζ, valve τ s), captured at ``mocap_rate_hz``."""
    e, zeta, tau = (float(v) for v in params)
    cfg = rp.config.merged(
        f"[material]\nyoungs_modulus_pa = {e!r}\n[sim]\ndamping_ratio = {zeta!r}\n"
    )
    rig = SimulatedRig(
        cfg,
        noise_m=0.0,
        latency_s=latency_s,
        valve_time_constant_s=tau,
    )
    out = np.full(rp.positions.shape, np.nan)
    t0 = rig.now()
    last = None
    t = 0.0
    dt = 1.0 / mocap_rate_hz
    for k, tk in enumerate(rp.t):
        # Captures at the motion capture's rate, as a camera streams them: the newest one at
        # least `latency_s` old is what the tick read.
        while t + dt < tk:
            t += dt
            rig.wait_until(t0 + t)
        t = tk
        rig.wait_until(t0 + tk)
        m = rig.read()
        last = m if m is not None else last
        if last is not None:
            out[k] = last.frames[1:, :3, 3]
        rig.write(rp.command[k])
    return out


def capture_rate(rec: Recording) -> float:
    """The rate the recorded arm was captured at, as far as the recording tells: a recording of
    the simulated rig (it carries the truth, and its capture times on the rig's clock) whose
    every capture was taken at a tick was captured once per tick (the rig with
    ``capture_hz = 0``, and ``puj run --sim`` before 2026-12-22); any other at
    ``SIM_CAPTURE_HZ`` (120 Hz: the cameras of ``puj run --sim`` now, ``puj emulate``'s
    default, a common camera rate)."""
    tk = rec.ticks
    if bool(np.any(tk["has_truth"])):
        now = np.asarray(tk["now_s"], dtype=float)  # increasing
        taken = np.asarray(tk["device_stamp_s"], dtype=float)[
            np.asarray(tk["has_device_stamp"]) != 0
        ]
        # The tick nearest each capture, on either side of where it would sort.
        i = np.clip(np.searchsorted(now, taken), 1, len(now) - 1)
        nearest = np.minimum(np.abs(taken - now[i - 1]), np.abs(taken - now[i]))
        if len(now) > 1 and np.all(nearest < 1e-9):
            return float(1.0 / np.median(np.diff(now)))
    return SIM_CAPTURE_HZ


@dataclass
class Identified:
    """The fitted parameters, their standard errors, the RMS position residual (m), the
    evaluations made, the wall time (s), and the recorded and simulated tips (T, 3)."""

    params: F64
    stderr: F64
    residual_m: float
    evaluations: int
    wall_s: float
    t: F64
    recorded_tip: F64
    simulated_tip: F64
    use: np.ndarray

    def to_toml(self) -> str:
        e, z, tau = self.params
        se = self.stderr
        return (
            "# Written by `puj identify`: the simulator fitted to a recording\n"
            f"# (RMS position residual {self.residual_m * 1e3:.2f} mm).\n"
            f"[material]\nyoungs_modulus_pa = {e:.6g}   # ± {se[0]:.2g}\n"
            f"[sim]\ndamping_ratio = {z:.4g}   # ± {se[1]:.2g}\n"
            f"# valve time constant: {tau:.4g} s ± {se[2]:.2g} (puj.io.SimulatedRig /\n"
            "# puj.io.Emulator valve_time_constant_s; the configuration has no key for it)\n"
        )


def identify(
    rec: Recording,
    latency_s: float = 0.01,
    mocap_rate_hz: float | None = None,
    initial: tuple[float, float, float] | None = None,
    start_s: float = 0.0,
    duration_s: float | None = None,
    max_iterations: int = 25,
    hold_s: float = 2.0,
    report: Callable[[str], None] | None = None,
) -> Identified:
    """Fits (E, ζ, valve τ) to ``rec`` (module documentation). ``initial``: the start (default:
    the recording's E and ζ, τ = 50 ms)."""
    if not (np.isfinite(latency_s) and latency_s >= 0):
        raise ValueError(f"latency_s = {latency_s} must be a finite number ≥ 0")
    if mocap_rate_hz is None:
        mocap_rate_hz = capture_rate(rec)
    if not (np.isfinite(mocap_rate_hz) and mocap_rate_hz > 0):
        raise ValueError(f"mocap_rate_hz = {mocap_rate_hz} must be a finite number > 0")
    t_start = time.monotonic()
    rp = Replay.of(rec, start_s, duration_s)
    cfg = rp.config
    if initial is None:
        initial = (
            float(cfg.section("material")["youngs_modulus_pa"]),
            float(cfg.section("sim")["damping_ratio"]),
            0.05,
        )
    evaluations = 0
    # The ticks of a held command (the same for `hold_s`): the arm is at rest there, whatever
    # its damping and valves, so they fix E alone.
    changed = np.r_[True, np.any(np.diff(rp.command, axis=0) != 0, axis=(1, 2))]
    since = rp.t - np.maximum.accumulate(np.where(changed, rp.t, -np.inf))
    static = rp.use & (since >= hold_s)

    def residual(x: F64, mask: np.ndarray = rp.use) -> F64:
        nonlocal evaluations
        evaluations += 1
        sim = simulate(rp, np.exp(x), latency_s, mocap_rate_hz)
        r = (sim - rp.positions)[mask].ravel()
        return np.where(np.isfinite(r), r, 1.0)  # no capture yet: a large miss

    x = np.log(np.asarray(initial, dtype=float))
    # 1. E from the held ticks: a grid (×0.5 … ×2), refined by a parabola through the best
    #    point and its neighbours (in log E).
    mask = static if static.sum() >= 20 else rp.use
    grid = np.log(np.geomspace(0.5, 2.0, 13))
    costs = []
    for g in grid:
        re = residual(x + np.array([g, 0.0, 0.0]), mask)
        costs.append(float(re @ re))
    i = int(np.clip(np.argmin(costs), 1, len(grid) - 2))
    c0, c1, c2 = costs[i - 1 : i + 2]
    h_grid = grid[1] - grid[0]
    curv = c0 - 2 * c1 + c2
    shift = 0.5 * h_grid * (c0 - c2) / curv if curv > 0 else 0.0
    x[0] += grid[i] + float(np.clip(shift, -h_grid, h_grid))
    # 2. All three on every fresh tick.
    r = residual(x)
    cost = float(r @ r)
    lam = 1e-3
    h = 1e-3
    jac = np.zeros((r.size, 3))
    for it in range(max_iterations):
        for j in range(3):
            dx = np.zeros(3)
            dx[j] = h
            jac[:, j] = (residual(x + dx) - r) / h
        g = jac.T @ r
        a = jac.T @ jac
        improved = False
        for _ in range(6):
            step = np.linalg.solve(a + lam * np.diag(np.diag(a)), -g)
            r_new = residual(x + step)
            c_new = float(r_new @ r_new)
            if c_new < cost:
                x, r, improved = x + step, r_new, True
                rel = (cost - c_new) / cost
                cost = c_new
                lam = max(lam / 10, 1e-7)
                break
            lam *= 10
        if report is not None:
            p = np.exp(x)
            report(
                f"identify: iteration {it + 1}: E {p[0]:.4g} Pa, ζ {p[1]:.4g}, "
                f"valve τ {p[2] * 1e3:.1f} ms, RMS {np.sqrt(cost / r.size) * 1e3:.3f} mm"
            )
        if not improved or rel < 1e-6 or np.max(np.abs(step)) < 1e-5:
            break
    p = np.exp(x)
    dof = max(r.size - 3, 1)
    cov = (cost / dof) * np.linalg.pinv(jac.T @ jac)
    se = p * np.sqrt(np.maximum(np.diag(cov), 0.0))  # d exp(x) = exp(x) dx
    sim = simulate(rp, p, latency_s, mocap_rate_hz)
    return Identified(
        params=p,
        stderr=se,
        residual_m=float(np.sqrt(cost / r.size)),
        evaluations=evaluations + 1,
        wall_s=time.monotonic() - t_start,
        t=rp.t,
        recorded_tip=rp.positions[:, -1],
        simulated_tip=sim[:, -1],
        use=rp.use,
    )


def identify_file(path: str | os.PathLike[str], **kwargs: Any) -> Identified:
    """:func:`identify` on the recording at ``path``."""
    return identify(read(path), **kwargs)


def plot(result: Identified, out: str | os.PathLike[str]) -> None:
    """The recorded against the simulated tip (x, y, z over time) as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(9, 6.5), sharex=True)
    u = result.use
    for k, name in enumerate("xyz"):
        ax = axes[k]
        ax.plot(result.t[u], result.recorded_tip[u, k] * 1e3, ".", ms=2, label="recorded")
        ax.plot(result.t, result.simulated_tip[:, k] * 1e3, "-", lw=1, label="simulated")
        ax.set_ylabel(f"tip {name} (mm)")
    axes[0].legend(fontsize=8)
    e, z, tau = result.params
    axes[0].set_title(
        f"E = {e / 1e6:.3f} MPa, ζ = {z:.3f}, valve τ = {tau * 1e3:.1f} ms; "
        f"RMS {result.residual_m * 1e3:.2f} mm",
        fontsize=9,
    )
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
