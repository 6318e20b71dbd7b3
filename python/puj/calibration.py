"""Stiffness calibration (``puj calibrate``): pressure steps per segment and component, each
held until the motion capture says the arm has settled, and the stiffness ``K`` that maps
``(θ1, θ2, d1 + d2)`` to ``(τ_y, τ_x, F_z)`` per segment, with the bending coupling between
segments (:func:`fit_coupled`), fitted by least squares.

The steps run as an open-loop program of the shared loop (:func:`puj.settle.run_steps`,
``Runner.run_program``): the same
supervisor as ``puj run`` clamps every command to ``[safety]``, slew-limits it, holds and vents
on a stale or untracked measurement, the recorder writes every tick (``--record``), Ctrl-C
stops and vents. The same code calibrates the simulated rig (``--sim``, simulated time) and the
``[mocap]``/``[valves]`` drivers (wall clock); see ``docs/calibration.md``.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

import puj

from .settle import Settling, Step, Untracked, pressure_cap, run_steps
from .util import F64

COMPONENTS = ("τ_y", "τ_x", "F_z")
STIFFNESS = ("k_θ1", "k_θ2", "k_d")


class Refused(ValueError):
    """The calibration cannot determine a value (under-excited, untracked): the message names
    the segment."""


def label(segment: int | None, component: int, level: float) -> str:
    """A step's name in the progress lines."""
    if segment is None:
        return "rest"
    return f"segment {segment + 1} {COMPONENTS[component]} {level:+.2f}"


@dataclass(frozen=True)
class Excitation:
    """Steps per segment and component: for each segment, ``±level`` of ``τ_y`` and ``τ_x``
    and ``+level`` of ``F_z`` for each of ``levels`` (fractions of the maximum pressure), the
    other segments vented; the rest (all vented) first and last. Each step's key is
    ``(segment or None, component 0 τ_y / 1 τ_x / 2 F_z, signed level)``."""

    levels: tuple[float, ...] = (0.15, 0.3)
    settling: Settling = field(default_factory=Settling)

    def steps(self, p_max: float, n: int, cap: float) -> list[Step]:
        """The steps, each pattern clamped to ``[0, cap]`` (what the supervisor lets through,
        so that the torques are those of the pressures applied)."""
        rest = Step(np.zeros((n, 4)), "rest", (None, 0, 0.0))
        out = [rest]
        for s in range(n):
            for lv in self.levels:
                for comp, sign in ((0, 1), (0, -1), (1, 1), (1, -1), (2, 1)):
                    c = np.zeros(3)
                    c[comp] = sign * lv * p_max
                    p = np.zeros((n, 4))
                    p[s] = np.clip(puj.chambers_from_components(*c), 0.0, cap)
                    key = (s, comp, sign * lv)
                    out.append(Step(p, label(*key), key))
        out.append(rest)
        return out


@dataclass
class Fit:
    """Per segment and component (n, 3): the stiffness, its standard error, the RMS residual
    of the compliance fit (rad or m), R², the number of steps it used, and the largest
    excitation (the largest |Δx| among them)."""

    stiffness: F64
    stderr: F64
    residual: F64
    r2: F64
    points: F64
    excursion: F64


def fit(
    rest: F64,
    rest_sem: F64,
    xs: F64,
    sems: F64,
    torques: F64,
    used: F64,
) -> Fit:
    """Least squares per segment and component of the compliance ``Δx = c · τ`` (the measured
    ``Δx = x − x_rest`` carries the noise, the torque is known), ``k = 1 / c``. ``xs``, ``sems``
    (P, n, 3): the settled coordinates and their standard errors; ``torques`` (P, n, 3) of the
    patterns; ``used`` (P, n, 3) bool: which step counts for which value (a segment's own steps;
    for ``k_d`` only those without bending, since eq. (7) counts only ``p_z`` in ``F_z`` although
    bending pressures lengthen a segment too). The standard error of ``c`` is the larger of the
    residual's (P − 1 degrees of freedom) and the measurement noise's (the settled means' own
    standard errors); ``k``'s is ``se(c) / c²``."""
    dx = xs - rest
    w = used.astype(float)
    stt = np.sum(w * torques**2, axis=0)
    c = np.sum(w * dx * torques, axis=0) / np.where(stt > 0, stt, np.inf)
    res = w * (dx - c * torques)
    m = w.sum(axis=0)
    dof = np.maximum(m - 1, 1)
    var_res = np.sum(res**2, axis=0) / dof
    var_noise = np.sum(w * (sems**2 + rest_sem**2), axis=0) / np.maximum(m, 1)
    var = np.where(m > 1, np.maximum(var_res, var_noise), var_noise)
    se_c = np.sqrt(var / np.where(stt > 0, stt, np.inf))
    with np.errstate(divide="ignore", invalid="ignore"):
        k = 1.0 / c
        se_k = se_c / c**2
    mean = np.sum(w * dx, axis=0) / np.maximum(m, 1)
    ss = np.sum(w * (dx - mean) ** 2, axis=0)
    r2 = 1 - np.sum(res**2, axis=0) / np.where(ss > 0, ss, 1.0)
    return Fit(
        stiffness=k,
        stderr=se_k,
        residual=np.sqrt(np.sum(res**2, axis=0) / np.maximum(m, 1)),
        r2=r2,
        points=m,
        excursion=np.max(np.abs(w * dx), axis=0),
    )


def fit_coupled(rest: F64, xs: F64, torques: F64) -> tuple[F64, F64]:
    """The bending stiffness with the segments coupled: per plane j, the compliance matrix
    ``Δθ_j = C_j τ_j`` (n × n) over every step and segment by least squares (the steps each
    bend one segment, and the others' response is what couples them), ``K_j = C_j⁻¹``.
    Returns the diagonal of each plane's ``K_j`` (n, 2) and the coupling (n × n: the two
    planes' off-diagonal parts, symmetrised and averaged; zero diagonal). With the arm hanging
    straight the two planes are alike, and the coupling is the weight below a bend
    (``controller.bending_coupling``)."""
    n = rest.shape[0]
    diag = np.zeros((n, 2))
    coupling = np.zeros((n, n))
    for j in range(2):
        c_t = np.linalg.lstsq(torques[:, :, j], xs[:, :, j] - rest[:, j], rcond=None)[0]
        k = np.linalg.inv(c_t.T)
        k = 0.5 * (k + k.T)
        diag[:, j] = np.diag(k)
        coupling += 0.5 * (k - np.diag(np.diag(k)))
    return diag, coupling


def check_determined(f: Fit, max_relative_se: float = 0.1) -> None:
    """Refuses (naming the segments) values the data cannot determine: no step, a stiffness
    that is not positive, or a standard error above ``max_relative_se`` of the value."""
    bad = []
    for s in range(f.stiffness.shape[0]):
        for j in range(3):
            k, se = f.stiffness[s, j], f.stderr[s, j]
            if f.points[s, j] == 0:
                why = "no step excites it"
            elif not (np.isfinite(k) and k > 0 and np.isfinite(se) and se <= max_relative_se * k):
                unit = "mm" if j == 2 else "mrad"
                why = (
                    f"the steps move it by at most {f.excursion[s, j] * 1e3:.2f} {unit}: "
                    f"k = {k:.4g} ± {se:.2g}, not determined to {max_relative_se:.0%}"
                )
            else:
                continue
            bad.append(f"segment {s + 1} {STIFFNESS[j]}: {why}")
    if bad:
        raise Refused(
            "calibrate: under-excited, raise the levels or check the chambers: " + "; ".join(bad)
        )


def calibrate(
    config: puj.Config,
    source: Any,
    sink: Any,
    clock: Any | None = None,
    exc: Excitation | None = None,
    record: str | os.PathLike[str] | None = None,
    report: Callable[[str], None] | None = None,
    max_relative_se: float = 0.1,
) -> dict[str, Any]:
    """Runs the excitation through :func:`puj.settle.run_steps` (``Runner.run_program``) on
    ``source``/``sink`` (and ``clock``: the rig's in simulation, else the wall clock) and fits
    ``K`` and the first mode. Returns
    ``{"stiffness", "coupling", "first_mode", "stderr", "residual", "r2", "steps", "held",
    "report"}``; raises
    :class:`Refused` naming the segment when a value is not determined or a body is not
    tracked, ``KeyboardInterrupt`` after a Ctrl-C (the run vented, the recording finished)."""
    exc = exc or Excitation()
    ctl = puj.TaskSpaceController(config)
    n = config.segments
    steps = exc.steps(ctl.pressure_limits[1], n, pressure_cap(config))
    say = None if report is None else (lambda line: report("calibrate: " + line))
    try:
        held, run = run_steps(
            config, source, sink, steps, clock=clock, settling=exc.settling, record=record,
            report=say,
        )  # fmt: skip
    except Untracked as e:
        raise Refused(f"calibrate: {e}") from None
    rest = [h for h in held if h.step.key[0] is None]
    work = [h for h in held if h.step.key[0] is not None]
    x_rest = np.mean([h.coords for h in rest], axis=0)
    sem_rest = np.sqrt(np.mean([h.sem**2 for h in rest], axis=0) / len(rest))
    xs = np.array([h.coords for h in work])
    sems = np.array([h.sem for h in work])
    torques = np.array([ctl.torques_of(h.step.pressures) for h in work])
    used = np.zeros_like(torques, dtype=bool)
    for i, h in enumerate(work):
        s, component, _ = h.step.key
        used[i, s, :2] = True  # bending: every step of the segment (τ = 0 is data too)
        used[i, s, 2] = component == 2
    f = fit(x_rest, sem_rest, xs, sems, torques, used)
    check_determined(f, max_relative_se)
    stiffness = f.stiffness.copy()
    stiffness[:, :2], coupling = fit_coupled(x_rest, xs, torques)
    return {
        "stiffness": stiffness,
        "coupling": coupling,
        "first_mode": first_mode(held),
        "stderr": f.stderr,
        "residual": f.residual,
        "r2": f.r2,
        "fit": f,
        "steps": len(steps),
        "held": held,
        "torques": torques,
        "rest": x_rest,
        "report": run,
    }


def to_toml(
    k: F64, stderr: F64 | None = None, coupling: F64 | None = None, mode: Mode | None = None
) -> str:
    """A ``[controller]`` fragment to lay over a configuration (``Config.merged``): the
    stiffness, the bending coupling when given (more than one segment), and the feed-forward's
    notch at the first mode when given."""
    rows = ",\n".join(f"  [{a:.6g}, {b:.6g}, {c:.6g}]" for a, b, c in k)
    se = ""
    if stderr is not None:
        se = "".join(
            f"# segment {i + 1}: ± {a:.2g}, {b:.2g}, {c:.2g} (standard errors)\n"
            for i, (a, b, c) in enumerate(stderr)
        )
    text = (
        "# Written by `puj calibrate`: (k_θ1, k_θ2, k_d) per segment,\n"
        "# N·m/rad, N·m/rad, N/m, fitted by least squares.\n"
        f"{se}[controller]\nstiffness = [\n{rows},\n]\n"
    )
    if coupling is not None and len(coupling) > 1:
        cells = [[f"{v:.6g}" for v in row] for row in coupling]
        for i in range(len(cells)):  # exactly symmetric, and a zero diagonal
            cells[i][i] = "0.0"
            for j in range(i):
                cells[i][j] = cells[j][i]
        body = ",\n".join("  [" + ", ".join(r) + "]" for r in cells)
        text += (
            "# The bending stiffness between segments (N·m/rad): the weight coupling them.\n"
            f"bending_coupling = [\n{body},\n]\n"
        )
    if mode is not None:
        text += (
            f"# The first mode the steps rang at (damping ratio {mode.zeta:.3f}, {mode.steps} "
            "steps): the feed-forward's notch.\n"
            f"feedforward_notch_hz = {mode.hz:.3f}\n"
        )
    return text


def fit_damped_cosine(t: F64, y: F64) -> tuple[float, float, float]:
    """``(ω_n rad/s, ζ, amplitude)`` of the damped cosine ``e^(−σt)(A cos ω_d t + B sin ω_d t)
    + C`` that fits samples ``y`` at times ``t`` (any spacing) best: a grid over ``(ω_d, σ)``,
    with ``A, B, C`` by linear least squares at each point (variable projection), refined on
    finer grids around the best point. ``ω_d`` is searched up to the samples' Nyquist
    frequency; the amplitude is ``√(A² + B²)``."""
    t = np.asarray(t, float) - t[0]
    y = np.asarray(y, float)
    nyquist = np.pi / float(np.median(np.diff(t)))

    def solve(wd: float, sigma: float) -> tuple[float, F64]:
        e = np.exp(-sigma * t)
        a = np.column_stack([e * np.cos(wd * t), e * np.sin(wd * t), np.ones_like(t)])
        coef = np.linalg.lstsq(a, y, rcond=None)[0]
        return float(np.sum((a @ coef - y) ** 2)), coef

    def best(points: list[tuple[float, float]]) -> tuple[float, float]:
        return min(points, key=lambda p: solve(*p)[0])

    # The frequency on a log grid up to Nyquist, undamped or at ζ ≈ 0.1; then ±10 % of it with
    # σ up to half of it; then twice the neighbouring cells of the best point, 20 × 20.
    wd, sigma = best([(w, z * w) for w in np.geomspace(0.2, 0.95 * nyquist, 60) for z in (0, 0.1)])
    dw, ds = 0.01 * wd, 0.0125 * wd
    wd, sigma = best(
        [(w, s) for w in np.linspace(0.9 * wd, 1.1 * wd, 21) for s in np.linspace(0, 0.5 * wd, 41)]
    )
    for _ in range(2):
        grid_w = np.linspace(max(wd - dw, 1e-3), wd + dw, 21)
        grid_s = np.linspace(max(sigma - ds, 0.0), sigma + ds, 21)
        dw, ds = grid_w[1] - grid_w[0], grid_s[1] - grid_s[0]
        wd, sigma = best([(float(w), float(s)) for w in grid_w for s in grid_s])
    _, coef = solve(wd, sigma)
    wn = float(np.hypot(wd, sigma))
    return wn, float(sigma / wn), float(np.hypot(coef[0], coef[1]))


@dataclass(frozen=True)
class Mode:
    """The arm's first bending mode as the steps' ringing shows it: the damped frequency (Hz,
    what ``controller.feedforward_notch_hz`` takes), the damping ratio, and how many steps it
    was fitted on."""

    hz: float
    zeta: float
    steps: int

    @property
    def two_zeta_omega_n(self) -> float:
        """``2ζω_n`` (1/s), with ``ω_n = 2π hz/√(1 − ζ²)``: the rate at which the mode's
        ringing decays, doubled, and what limits the loop's gain."""
        return float(2 * self.zeta * 2 * np.pi * self.hz / np.sqrt(1 - self.zeta**2))


def first_mode(held: list[Any]) -> Mode | None:
    """The first mode from the bending steps' tip paths (:class:`puj.settle.Held`): each path,
    from the end of its ramp until it settled, along its main direction, fitted with a damped
    cosine (:func:`fit_damped_cosine`); the frequency and damping are the medians over the
    steps weighted by the fitted amplitude, so that a step that barely moves the tip (the last
    segment's, where higher modes show) counts little. ``None`` without a bending step long
    enough to fit (8 samples)."""
    fits = []
    for h in held:
        s, component, _ = h.step.key
        if s is None or component == 2 or len(h.trace_s) < 8:
            continue
        x = h.trace_tip_m - h.tip_m
        direction = np.linalg.svd(x, full_matrices=False)[2][0]
        wn, zeta, amp = fit_damped_cosine(h.trace_s, x @ direction)
        if zeta < 0.5:
            fits.append((wn * np.sqrt(1 - zeta**2) / (2 * np.pi), zeta, amp))
    if not fits:
        return None
    f = np.array(fits)

    def weighted_median(v: F64) -> float:
        order = np.argsort(v)
        cum = np.cumsum(f[order, 2])
        return float(v[order][np.searchsorted(cum, 0.5 * cum[-1])])

    return Mode(weighted_median(f[:, 0]), weighted_median(f[:, 1]), len(fits))
