"""puj against Pinocchio and a naive numpy implementation, in one run, from Python.

The 16-DoF chain is the paper's 4-segment arm (``"paper"`` parametrization); Pinocchio gets the
equivalent PZ-RY-RX-PZ chain (``benches/_pinocchio_chain.py``), checked numerically against puj
(tip placement, every segment frame and the LOCAL_WORLD_ALIGNED frame Jacobian) before any
timing; the script aborts if they disagree.

Every cell is the median over ``repeat`` timeit runs (each run as many calls as fill its time
budget), on the same fixed, bent, seeded configuration, all in one process. Ratios are what
count (2-core, shared machine).

    .venv/bin/python benches/peers.py            # full
    .venv/bin/python benches/peers.py --quick    # a few seconds

Rows
  FK                  puj ``arm.forward(q)`` (all n+1 frames, as a new array);
                      Pinocchio ``forwardKinematics`` (all joint placements into ``data``);
                      numpy: loop over segments building 4×4 matrices.
  Jacobian            puj ``arm.jacobian(q)`` (analytic, includes FK);
                      Pinocchio ``computeFrameJacobian(..., LOCAL_WORLD_ALIGNED)`` (includes FK);
                      numpy: the paper's forward-difference Jacobian (17 FKs + rotation logs).
  Jacobian + pinv     puj ``arm.jacobian_pinv(q)`` (analytic J, damped least squares with
                      singularity-adaptive damping, one call);
                      Pinocchio ``computeFrameJacobian`` + ``numpy.linalg.pinv``;
                      numpy: FD Jacobian + ``numpy.linalg.pinv``.
  control tick        the whole tick of today's controller, measured frames (5, 4, 4) and a
                      tip target in, chamber pressures (4, 4) out, with puj's defaults
                      (docs/math.md, "Controller" and "Actuation"): frame → q (paper eq. 3),
                      the prediction over the loop's delays, the PID, the damped least squares
                      in the effort metric (d1 − d2 projected out, columns weighed by the
                      pressure they take) with the effort relaxation in the exact null space
                      of the task, K on the rates (θ1, θ2, arc length), the axial coupling, the
                      one-sided eq. (6)/(7) mapping, limits and back-calculation;
                      puj one call ``ctl.update(frames, target, dt)``;
                      Pinocchio + numpy: the same law in numpy (``TickModel``, ``np_tick``,
                      written from the docs, no puj call inside) with
                      ``computeFrameJacobian`` (LOCAL_WORLD_ALIGNED) at the predicted q and one
                      SVD for the damped solve and the null-space projector;
                      numpy: the same with the FD Jacobian and ``numpy.linalg.inv`` for the
                      relative frames.
                      Before timing, the three are run side by side for three ticks on a
                      moving arm from each of several start states, once as timed and once
                      with the damping forced on (``singular_threshold`` 2), and must command
                      the same pressures (Pinocchio to 1e-9 of the pressure change, the FD one
                      to 1e-4). The numpy ticks leave out puj's pressure faces inside the
                      solve, so the check and the timing run where no limit is active
                      (asserted).
"""

from __future__ import annotations

import argparse
import datetime
import platform
import sys
import timeit
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import puj  # noqa: E402

try:
    import pinocchio as pin  # noqa: E402

    from _pinocchio_chain import build_chain  # noqa: E402
except ImportError as e:  # pragma: no cover - the bench needs it
    sys.exit(f"peers.py needs Pinocchio (pip install pin): {e}")

SEGMENTS = 4
SEED = 20240517


# --------------------------------------------------------------------------------------------
# The naive numpy implementation (what a lab would write first).
# --------------------------------------------------------------------------------------------


def np_segment(d1: float, t1: float, t2: float, d2: float) -> np.ndarray:
    """Trans(z, d1) · Ry(θ1) · Rx(θ2) · Trans(z, d2) as a 4×4 product of 4×4 matrices."""
    c1, s1, c2, s2 = np.cos(t1), np.sin(t1), np.cos(t2), np.sin(t2)
    tz1 = np.eye(4)
    tz1[2, 3] = d1
    ry = np.array([[c1, 0, s1, 0], [0, 1, 0, 0], [-s1, 0, c1, 0], [0, 0, 0, 1.0]])
    rx = np.array([[1, 0, 0, 0], [0, c2, -s2, 0], [0, s2, c2, 0], [0, 0, 0, 1.0]])
    tz2 = np.eye(4)
    tz2[2, 3] = d2
    return tz1 @ ry @ rx @ tz2


def np_forward(q: np.ndarray) -> list[np.ndarray]:
    frames = [np.eye(4)]
    for i in range(len(q) // 4):
        frames.append(frames[-1] @ np_segment(*q[4 * i : 4 * i + 4]))
    return frames


def np_tip(q: np.ndarray) -> np.ndarray:
    t = np.eye(4)
    for i in range(len(q) // 4):
        t = t @ np_segment(*q[4 * i : 4 * i + 4])
    return t


def np_log(r: np.ndarray) -> np.ndarray:
    c = np.clip((np.trace(r) - 1) / 2, -1.0, 1.0)
    a = np.arccos(c)
    w = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    k = 0.5 if a < 1e-8 else a / (2 * np.sin(a))
    return k * w


def np_jacobian_fd(q: np.ndarray, step: float = 1e-6) -> np.ndarray:
    """The paper's finite-difference Jacobian: move each joint forward by ``step``."""
    t0 = np_tip(q)
    j = np.empty((6, len(q)))
    for k in range(len(q)):
        qh = q.copy()
        qh[k] += step
        t = np_tip(qh)
        j[:3, k] = (t[:3, 3] - t0[:3, 3]) / step
        j[3:, k] = np_log(t[:3, :3] @ t0[:3, :3].T) / step
    return j


# --------------------------------------------------------------------------------------------


def bent_configuration(rng: np.random.Generator, segments: int) -> np.ndarray:
    q = []
    for _ in range(segments):
        angles = rng.uniform(0.2, 0.9, 2) * rng.choice([-1.0, 1.0], 2)
        q += [rng.uniform(0.05, 0.09), angles[0], angles[1], rng.uniform(0.05, 0.09)]
    return np.array(q)


# --------------------------------------------------------------------------------------------
# The control tick in numpy: paper eq. (5) with what puj adds (docs/math.md, "Controller" and
# "Actuation"), written from the docs, with no puj call inside the tick.
# --------------------------------------------------------------------------------------------


# The tick's settings, written into the TOML that puj reads, and used as-is by the numpy ticks.
# Every key of today's law is set here (puj's defaults, the stiffness rounded, and a PID with
# all three terms), so both sides run the default controller: the effort relaxation, the
# prediction over the loop's delays, the middle turn and the axial coupling are all on. Two
# parts are off on both sides: the bending coupling between segments (the rounded diagonal
# stiffness has none) and the tip-load estimate (`load_estimation_s = 0`: ≈ 6 % of puj's tick,
# two n × n products per plane; not written again here).
TICK = {
    "epsilon_rad": 0.05,
    "kp": 0.8,
    "ki": 0.2,
    "kd": 0.05,
    "integral_limit": 0.05,
    "max_pressure_rate_pa_s": 5.0e5,
    "stiffness": [55.6, 55.6, 6.67e4],
    "damping": 0.02,
    "singular_threshold": 0.05,
    "effort_relaxation": 1.0,
    "measurement_latency_s": 0.01,
    "actuation_lag_s": 0.05,
    "load_estimation_s": 0.0,
    "axial_coupling": True,
    "a1_m": 0.05,
    "a2_m": 0.10,
    "chamber_area_m2": 5.0e-3,
    "max_pressure_pa": 2.5e5,
}
CONTROLLER_KEYS = (
    "kp ki kd integral_limit max_pressure_rate_pa_s stiffness damping singular_threshold"
    " effort_relaxation measurement_latency_s actuation_lag_s load_estimation_s"
    " axial_coupling"
).split()

# Within this much of zero (Pa) a bending component's share of the axial force is rounded off,
# |p| → √(p² + ε²) − ε (docs/math.md, "The axial coupling": "within 2 kPa of zero").
COUPLING_ROUNDING_PA = 2.0e3

# PUJ's idle direction d1 − d2 of a segment's columns (no pressure moves it), and I − u uᵀ.
IDLE = np.array([1.0, 0.0, 0.0, -1.0]) / np.sqrt(2.0)
IDLE_PROJECTION = np.eye(4) - np.outer(IDLE, IDLE)


def toml_value(v) -> str:
    return ("true" if v else "false") if isinstance(v, bool) else repr(v)


def tick_config(t: dict = TICK) -> puj.Config:
    controller = "".join(f"{k} = {toml_value(t[k])}\n" for k in CONTROLLER_KEYS)
    return puj.Config.from_toml(
        '[arm]\nsegments = 4\nparametrization = "paper"\n'
        f'[estimation]\nmethod = "paper"\nepsilon_rad = {t["epsilon_rad"]!r}\n'
        f"[actuation]\na1_m = {t['a1_m']!r}\na2_m = {t['a2_m']!r}\n"
        f"chamber_area_m2 = {t['chamber_area_m2']!r}\nmax_pressure_pa = {t['max_pressure_pa']!r}\n"
        f'[controller]\ntask = "position"\nmodel = "puj"\n{controller}'
    )


class TickModel:
    """The constants of :data:`TICK` in the form the numpy ticks use (docs/conventions.md,
    "Chambers": ``l_x = a1/2``, ``l_y = (a2 − a1)/2``; commands in ``[0, max_pressure_pa]``),
    and the per-segment pieces of the law. Arrays are per segment: ``q`` (n, 4) as
    ``(d1, θ1, θ2, d2)``, torques ``τ = (τ_y, τ_x, F_z)`` (n, 3) of eq. (7)."""

    def __init__(self, t: dict = TICK) -> None:
        self.n = SEGMENTS
        self.epsilon = t["epsilon_rad"]
        self.kp, self.ki, self.kd = t["kp"], t["ki"], t["kd"]
        self.integral_limit = t["integral_limit"]
        self.rate = t["max_pressure_rate_pa_s"]
        self.stiffness = np.broadcast_to(np.array(t["stiffness"]), (self.n, 3)).copy()
        self.lambda_max, self.sigma0 = t["damping"], t["singular_threshold"]
        self.beta = t["effort_relaxation"]
        self.delay = t["measurement_latency_s"] + t["actuation_lag_s"]
        self.coupling = t["axial_coupling"]
        self.lx = t["a1_m"] / 2
        self.ly = (t["a2_m"] - t["a1_m"]) / 2
        self.s = t["chamber_area_m2"]
        self.p_min, self.p_max = 0.0, t["max_pressure_pa"]
        # eq. (7): τ = diag(2 s l_y, 2 s l_x, 4 s) · (p_y, p_x, p_z)
        self.eq7 = np.array([2 * self.s * self.ly, 2 * self.s * self.lx, 4 * self.s])
        # The unit of the effort metric: the pressure of a unit bend (Pa/rad), over segments.
        self.bend_effort = float(np.mean(self.stiffness[:, 0] / self.eq7[0]))

    # eq. (7) and the one-sided eq. (6), vectorized over segments
    def torque(self, p: np.ndarray) -> np.ndarray:
        py = ((p[:, 0] + p[:, 2]) - (p[:, 1] + p[:, 3])) * 0.5
        px = ((p[:, 0] + p[:, 1]) - (p[:, 2] + p[:, 3])) * 0.5
        pz = (p.sum(axis=1) - 2 * np.abs(py) - 2 * np.abs(px)) * 0.25
        return np.stack([py, px, pz], axis=1) * self.eq7

    def pressures(self, tau: np.ndarray) -> tuple[np.ndarray, bool]:
        want = tau / self.eq7
        py, px, pz = want.T
        span = self.p_max - self.p_min
        bend = np.abs(py) + np.abs(px)
        k = np.where(bend > span, span / np.where(bend > 0, bend, 1.0), 1.0)
        py, px = py * k, px * k
        upper = np.maximum(self.p_max - (np.abs(py) + np.abs(px)), self.p_min)
        pz = np.clip(pz, self.p_min, upper)
        clamped = np.stack([py, px, pz], axis=1)
        limited = bool(np.any(np.abs(clamped - want) > 1e-9 * span))
        yp, ym, xp, xm = (np.maximum(v, 0.0) for v in (py, -py, px, -px))
        p = np.stack([pz + yp + xp, pz + ym + xp, pz + yp + xm, pz + ym + xm], axis=1)
        return np.clip(p, self.p_min, self.p_max), limited

    # ---- the axial coupling (docs/math.md, "Actuation") ------------------------------------
    def bending_axial_force(self, tau: np.ndarray) -> np.ndarray:
        """``2 s (|p_y| + |p_x|)`` with the magnitudes rounded off near zero, (n,)."""
        c = tau[:, :2] / self.eq7[:2]
        rounded = np.hypot(c, COUPLING_ROUNDING_PA) - COUPLING_ROUNDING_PA
        return 2 * self.s * rounded.sum(axis=1) if self.coupling else np.zeros(len(tau))

    def coupling_slopes(self, tau: np.ndarray) -> np.ndarray:
        """``(∂F_bend/∂τ_y, ∂F_bend/∂τ_x)`` per segment, (n, 2)."""
        c = tau[:, :2] / self.eq7[:2]
        slopes = c / np.hypot(c, COUPLING_ROUNDING_PA) / np.array([self.ly, self.lx])
        return slopes if self.coupling else np.zeros_like(slopes)

    def add_physical(self, tau: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Eq. (7)'s ``τ`` after the physical change ``d``: ``F_z`` gives up what the bend's
        pressures add to the axial force."""
        out = tau + d
        out[:, 2] += self.bending_axial_force(tau) - self.bending_axial_force(out)
        return out

    # ---- the rates the stiffness acts on (docs/math.md, Controller step 5) ----------------
    def rates(self, q: np.ndarray) -> np.ndarray:
        """``∂(θ1, θ2, L)/∂(d1, θ1, θ2, d2)`` per segment, (n, 3, 4), with the arc length
        ``L = (d1 + d2) g(θ)``, ``g(θ) = (θ/2) cot(θ/2)``, ``cos θ = cos θ1 cos θ2``. The
        closed form only: every pose here is bent (θ ≥ 0.2 rad)."""
        d1, t1, t2, d2 = q.T
        s1, c1, s2, c2 = np.sin(t1), np.cos(t1), np.sin(t2), np.cos(t2)
        theta = np.arccos(np.clip(c1 * c2, -1.0, 1.0))
        sin_theta, half = np.sin(theta), theta / 2
        g = half / np.tan(half)
        dg = 0.5 / np.tan(half) - 0.25 * theta / np.sin(half) ** 2
        # sin θ ∂θ/∂θ1 = sin θ1 cos θ2, sin θ ∂θ/∂θ2 = cos θ1 sin θ2
        dl1, dl2 = (d1 + d2) * dg * s1 * c2 / sin_theta, (d1 + d2) * dg * c1 * s2 / sin_theta
        r = np.zeros((len(q), 3, 4))
        r[:, 0, 1] = r[:, 1, 2] = 1.0
        r[:, 2, 0] = r[:, 2, 3] = g
        r[:, 2, 1], r[:, 2, 2] = dl1, dl2
        return r

    # ---- prediction over the loop's delays (Controller step 1) -----------------------------
    def predict(self, q: np.ndarray, previous: np.ndarray | None, dt: float):
        """``(q_p, memory)``: ``(θ1, θ2, d1 + d2)`` carried ahead by ``h = delay + dt`` along
        their change since ``previous`` (the last tick's ``q``), the split ``d1 − d2`` kept as
        measured; ``q_p = q`` on a first tick."""
        if previous is None:
            return q, q
        f = self.delay / dt + 1.0
        total, split = q[:, 0] + q[:, 3], q[:, 0] - q[:, 3]
        ahead = total + f * (total - (previous[:, 0] + previous[:, 3]))
        angles = q[:, 1:3] + f * (q[:, 1:3] - previous[:, 1:3])
        qp = np.column_stack([(ahead + split) / 2, angles, (ahead - split) / 2])
        return qp, q

    # ---- the solve in the actuation's metric (Controller step 4) ---------------------------
    def solve(self, j: np.ndarray, rates: np.ndarray, tau: np.ndarray, task_step, dt: float):
        """``Δq`` (n, 4) for the task step ``u·dt`` with the 3×4n position Jacobian ``j``: the
        damped least squares over the columns without ``d1 − d2`` and scaled by the effort
        metric, plus the effort relaxation in the exact null space of the task. A rank-deficient
        task skips the relaxation here when σ_min² ≤ 1e-10 Σσ² (puj tests its Cholesky pivots
        against the trace: the same decision except within rounding of that bound; never
        reached on the bent arms here)."""
        k = self.stiffness[:, :, None]  # (n, 3, 1)
        # The pressure components a unit step of each column takes, (n, 3, 4).
        d = k * rates
        d[:, 2] -= np.einsum("ni,nic->nc", self.coupling_slopes(tau), d[:, :2])
        dc = d / self.eq7[None, :, None]
        w = np.linalg.norm(dc, axis=1) / np.sqrt(1.0 - IDLE**2)  # (n, 4)
        scale = (self.bend_effort / np.maximum(w, 1e-3 * self.bend_effort)).ravel()
        # J̃ = J P S: the idle direction projected out of each segment's columns, then scaled.
        jw = (j.reshape(3, self.n, 4) @ IDLE_PROJECTION).reshape(3, -1) * scale
        # Nakamura–Hanafusa damping on the smallest singular value of J̃, by one SVD.
        uu, sigma, vt = np.linalg.svd(jw, full_matrices=False)
        smin = sigma[-1]
        lam2 = self.lambda_max**2 * (1 - (smin / self.sigma0) ** 2) if smin < self.sigma0 else 0.0
        z = vt.T @ (sigma / (sigma**2 + lam2) * (uu.T @ task_step))
        if self.beta > 0 and sigma[-1] ** 2 > 1e-10 * np.sum(sigma**2):
            # r per segment: the minimum-norm step whose physical forces K·rates(r) scale the
            # actuation (τ_y, τ_x, F_phys) by e^{−β dt}; r_z = S⁻¹ r, projected by I − J̃⁺J̃.
            a = -np.expm1(-self.beta * dt)
            force = tau.copy()
            force[:, 2] += self.bending_axial_force(tau)
            want = -a * force / self.stiffness  # (n, 3) rates (Δθ1, Δθ2, ΔL)
            y = np.linalg.solve(rates @ rates.transpose(0, 2, 1), want[..., None])
            r = (rates.transpose(0, 2, 1) @ y).ravel() / scale
            z += r - vt.T @ (vt @ r)
        return (scale * z).reshape(self.n, 4)


def np_eq3(t: np.ndarray, epsilon: float) -> list[float]:
    """Paper eq. (3) for one relative transform: ZYX Euler angles (α dropped), gated lengths."""
    r, ell = t[:3, :3], t[:3, 3]
    t1 = -np.arcsin(np.clip(r[2, 0], -1.0, 1.0))
    t2 = np.arctan2(r[2, 1], r[2, 2])
    s1, c1, s2, c2 = np.sin(t1), np.cos(t1), np.sin(t2), np.cos(t2)
    a1, a2 = abs(t1), abs(t2)
    if a2 > epsilon and a2 > a1:
        d2 = -ell[1] / s2
    elif a1 > epsilon and a1 >= a2:
        d2 = ell[0] / (s1 * c2)
    else:
        d = ell[2] / (1.0 + c1 * c2)
        return [d, t1, t2, d]
    return [ell[2] - d2 * c1 * c2, t1, t2, d2]


def q_from_frames(frames: np.ndarray, epsilon: float, naive: bool) -> np.ndarray:
    q = []
    for i in range(len(frames) - 1):
        a = frames[i]
        if naive:
            inv = np.linalg.inv(a)
        else:
            inv = np.eye(4)
            inv[:3, :3] = a[:3, :3].T
            inv[:3, 3] = -a[:3, :3].T @ a[:3, 3]
        q += np_eq3(inv @ frames[i + 1], epsilon)
    return np.array(q)


def turn_about_the_middle(q: np.ndarray, j: np.ndarray) -> np.ndarray:
    """The 6×4n Jacobian ``j`` at ``q`` (n, 4) with each bend column turning its segment about
    the segment's middle (docs/math.md, Controller step 4): its linear rows get ``ω × (s/2) a``,
    ``s = d1 − d2``, ``a`` the z axis of the segment's base frame."""
    j = j.copy()
    frames = np_forward(q.ravel())
    for i, seg in enumerate(q):
        a = frames[i][:3, 2] * 0.5 * (seg[0] - seg[3])
        for c in (4 * i + 1, 4 * i + 2):
            j[:3, c] += np.cross(j[3:, c], a)
    return j


def np_tick(
    m: TickModel, state: dict, frames, target, dt, jacobian, naive: bool
) -> tuple[np.ndarray, dict]:
    """One tick from ``state``; returns (pressures (n, 4), next state). ``jacobian(q)`` gives
    the 6×4n tip Jacobian in the base frame; ``naive`` inverts the frames with
    ``numpy.linalg.inv``."""
    q = q_from_frames(frames, m.epsilon, naive).reshape(m.n, 4)
    qp, memory = m.predict(q, state["q"], dt)
    j = turn_about_the_middle(qp, jacobian(qp.ravel()))[:3]
    r0t = frames[0][:3, :3].T
    e = r0t @ (np.asarray(target) - frames[-1][:3, 3])
    de = (e - state["e"]) / dt if state["active"] else np.zeros(3)
    integral = state["integral"].copy()
    grows = e * integral > 0
    integral = np.where(state["saturated"] & grows, integral, integral + e * dt)
    integral = np.clip(integral, -m.integral_limit, m.integral_limit)
    u = m.kp * e + m.kd * de + m.ki * integral
    rates = m.rates(qp)
    tau = state["torques"]
    dq = m.solve(j, rates, tau, u * dt, dt)
    # K·Δq is the physical change of (τ_y, τ_x, F) on the rates (Δθ1, Δθ2, ΔL).
    wanted = m.add_physical(tau, m.stiffness * np.einsum("nij,nj->ni", rates, dq))
    p, limited = m.pressures(wanted)
    last = state["pressures"]
    biggest = np.max(np.abs(p - last), axis=1, keepdims=True)
    step = m.rate * dt
    scale = np.where(biggest > step, step / np.where(biggest > 0, biggest, 1.0), 1.0)
    rate_limited = bool(np.any(biggest > step))
    p = np.clip(np.where(biggest > step, last + scale * (p - last), p), m.p_min, m.p_max)
    nxt = {
        "e": e,
        "active": True,
        "integral": integral,
        "saturated": limited or rate_limited,
        "torques": m.torque(p),  # back-calculation
        "pressures": p,
        "limited": limited,
        "q": memory,
    }
    return p, nxt


def np_start_state(m: TickModel, p0: np.ndarray) -> dict:
    return {
        "e": np.zeros(3),
        "active": False,
        "integral": np.zeros(3),
        "saturated": False,
        "torques": m.torque(p0),
        "pressures": p0.copy(),
        "limited": False,
        "q": None,
    }


def random_pose(rng: np.random.Generator) -> np.ndarray:
    w = rng.normal(size=3)
    a = np.linalg.norm(w)
    k = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]) / a
    t = np.eye(4)
    t[:3, :3] = np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * k @ k
    t[:3, 3] = rng.uniform(-1, 1, 3)
    return t


def start_pressures(rng: np.random.Generator, n: int) -> np.ndarray:
    """Mid-range pressures on the constraint plane (components p_y, p_x, p_z)."""
    py, px = rng.uniform(-3e4, 3e4, (2, n))
    pz = rng.uniform(6e4, 1e5, n)
    yp, ym, xp, xm = (np.maximum(v, 0.0) for v in (py, -py, px, -px))
    return np.stack([pz + yp + xp, pz + ym + xp, pz + yp + xm, pz + ym + xm], axis=1)


def check_tick_equivalence(arm, chain, rng, count: int, t: dict = TICK) -> tuple[float, float]:
    """Several ticks from several start states: puj vs the two numpy ticks, on the settings
    ``t``. Returns the worst relative differences (Pinocchio + numpy, naive numpy) of the
    commanded pressure change."""
    m, config = TickModel(t), tick_config(t)
    worst_pin = worst_np = 0.0
    for _ in range(count):
        q = bent_configuration(rng, SEGMENTS)
        # The arm moves between ticks (so that the prediction carries q ahead): per tick
        # ±2 mrad on each angle, ±0.5 mm on each length.
        motion = rng.uniform(-1.0, 1.0, q.shape) * np.tile([5e-4, 2e-3, 2e-3, 5e-4], SEGMENTS)
        world = random_pose(rng)
        p0 = start_pressures(rng, SEGMENTS)
        ctl = puj.TaskSpaceController(config)
        ctl.reset(p0)
        s_pin, s_np = np_start_state(m, p0), np_start_state(m, p0)
        for tick in range(3):
            frames = np.einsum("ij,njk->nik", world, arm.forward(q + tick * motion))
            target = frames[-1][:3, 3] + rng.uniform(-0.003, 0.003, 3)
            last = ctl.pressures
            p = ctl.update(frames, target, 0.05)
            p_pin, s_pin = np_tick(m, s_pin, frames, target, 0.05, chain.frame_jacobian, False)
            p_np, s_np = np_tick(m, s_np, frames, target, 0.05, np_jacobian_fd, True)
            if s_pin["limited"] or ctl.saturated:
                sys.exit("ABORT: tick check hit a limit (the numpy ticks have no second solve)")
            scale = float(np.max(np.abs(p - last)))
            d_pin = float(np.max(np.abs(p_pin - p))) / scale
            d_np = float(np.max(np.abs(p_np - p))) / scale
            if not (d_pin < 1e-9 and d_np < 1e-4):
                sys.exit(
                    f"ABORT: control ticks disagree (Pinocchio {d_pin:.2e}, numpy {d_np:.2e}"
                    f" of the pressure change {scale:.3e} Pa) at q={q!r}"
                )
            worst_pin, worst_np = max(worst_pin, d_pin), max(worst_np, d_np)
    return worst_pin, worst_np


def check_equivalence(arm: puj.Arm, chain, rng: np.random.Generator, count: int) -> float:
    """Max abs difference puj vs Pinocchio (frames, tip, Jacobian) and vs the numpy version."""
    worst = 0.0
    for _ in range(count):
        q = np.concatenate(
            [
                [rng.uniform(0.0, 0.12), *rng.uniform(-2.5, 2.5, 2), rng.uniform(0.0, 0.12)]
                for _ in range(SEGMENTS)
            ]
        )
        frames = arm.forward(q)
        checks = {
            "frames": (frames, chain.joint_frames(q)),
            "tip": (arm.tip(q), chain.tip_placement(q)),
            "jacobian": (arm.jacobian(q), chain.frame_jacobian(q)),
            "numpy frames": (frames, np.array(np_forward(q))),
        }
        for what, (a, b) in checks.items():
            d = float(np.max(np.abs(a - b)))
            if not d < 1e-12:
                sys.exit(f"ABORT: puj and the reference disagree on {what} by {d:.3e} at q={q!r}")
            worst = max(worst, d)
        d = float(np.max(np.abs(np_jacobian_fd(q) - arm.jacobian(q))))
        if not d < 1e-4:
            sys.exit(f"ABORT: numpy FD Jacobian is off puj's by {d:.3e} at q={q!r}")
    return worst


def median_us(stmt, budget_s: float, repeat: int, setup=None) -> tuple[float, int]:
    """Median per-call time (µs) over ``repeat`` runs of ``number`` calls, ``number`` chosen so
    that one run takes about ``budget_s``; returns (median, number). ``setup`` (untimed) runs
    before every run."""
    setup = setup or (lambda: None)
    setup()
    stmt()  # warm up (first-call allocations, caches)
    n, t = 1, 0.0
    while True:
        t = timeit.timeit(stmt, setup=setup, number=n)
        if t >= budget_s / 10 or n >= 1 << 20:
            break
        n *= 4
    number = max(1, int(n * budget_s / max(t, 1e-9)))
    times = timeit.repeat(stmt, setup=setup, number=number, repeat=repeat)
    return float(np.median(times)) / number * 1e6, number


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats (a few seconds)")
    args = ap.parse_args()
    budget, repeat = (0.005, 11) if args.quick else (0.02, 41)

    rng = np.random.default_rng(SEED)
    arm = puj.Arm(segments=SEGMENTS, parametrization="paper")
    chain = build_chain(SEGMENTS)
    model, data, tip = chain.model, chain.data, chain.tip
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

    worst = check_equivalence(arm, chain, rng, 20 if args.quick else 200)
    q = bent_configuration(rng, SEGMENTS)

    # The damped pseudo-inverse agrees with numpy's where the damping is zero (bent pose).
    jp = arm.jacobian_pinv(q)
    d = float(np.max(np.abs(jp - np.linalg.pinv(arm.jacobian(q)))))
    if not d < 1e-8:
        sys.exit(f"ABORT: puj jacobian_pinv differs from numpy.linalg.pinv by {d:.3e}")

    def pin_fk():
        pin.forwardKinematics(model, data, q)

    def pin_jac():
        return pin.computeFrameJacobian(model, data, q, tip, lwa)

    def pin_jac_pinv():
        return np.linalg.pinv(pin.computeFrameJacobian(model, data, q, tip, lwa))

    rows = [
        (
            "FK (all frames)",
            lambda: arm.forward(q),
            pin_fk,
            lambda: np_forward(q),
        ),
        (
            "Jacobian (6×16, incl. FK)",
            lambda: arm.jacobian(q),
            pin_jac,
            lambda: np_jacobian_fd(q),
        ),
        (
            "Jacobian + pseudo-inverse",
            lambda: arm.jacobian_pinv(q),
            pin_jac_pinv,
            lambda: np.linalg.pinv(np_jacobian_fd(q)),
        ),
    ]
    extra = [
        ("puj `arm.tip(q)`", lambda: arm.tip(q)),
        (
            "Pinocchio FK + `updateFramePlacement`",
            lambda: (
                pin.forwardKinematics(model, data, q),
                pin.updateFramePlacement(model, data, tip),
            ),
        ),
        ("`numpy.linalg.pinv(J)` alone (6×16)", lambda: np.linalg.pinv(jp.T)),
        ("puj `puj.pinv(J, damping=0.02)` (6×16)", lambda: puj.pinv(jp.T, damping=0.02)),
    ]

    # The control tick: the paper estimator (as the numpy ticks), a PID with all three terms.
    # Once on the timed settings (σ_min of the weighted Jacobian ≈ 0.12–0.17 there, no damping)
    # and once with the damping on at every tick (σ₀ = 2, λ² ≈ 2 % of σ_min²).
    checks = [
        check_tick_equivalence(arm, chain, rng, 5 if args.quick else 40, t)
        for t in (TICK, {**TICK, "singular_threshold": 2.0})
    ]
    tick_pin, tick_np = (max(c) for c in zip(*checks, strict=True))
    tm = TickModel()
    tick_frames = np.einsum("ij,njk->nik", random_pose(rng), arm.forward(q))
    tick_target = tick_frames[-1][:3, 3] + np.array([0.001, -0.0005, 0.0003])
    p0 = start_pressures(rng, SEGMENTS)
    # A short dt keeps every timed run (≤ ~10⁵ ticks from p0 on the same frames) clear of the
    # pressure and slew limits, so all three do the same work on every call.
    tick_dt = 1e-4
    ctl = puj.TaskSpaceController(tick_config())

    def puj_tick_setup():
        ctl.reset(p0)
        ctl.update(tick_frames, tick_target, tick_dt)

    def pin_jacobian(qq):
        return pin.computeFrameJacobian(model, data, qq, tip, lwa)

    s0 = np_tick(
        tm, np_start_state(tm, p0), tick_frames, tick_target, tick_dt, pin_jacobian, False
    )[1]
    tick_fns = (
        lambda: ctl.update(tick_frames, tick_target, tick_dt),
        lambda: np_tick(tm, s0, tick_frames, tick_target, tick_dt, pin_jacobian, False),
        lambda: np_tick(tm, s0, tick_frames, tick_target, tick_dt, np_jacobian_fd, True),
    )

    results = []
    calls = []
    for name, f_puj, f_pin, f_np in rows:
        (t_puj, n1), (t_pin, n2), (t_np, n3) = (
            median_us(f, budget, repeat) for f in (f_puj, f_pin, f_np)
        )
        results.append((name, t_puj, t_pin, t_np))
        calls += [n1, n2, n3]
    tick_times = []
    for f, setup in zip(tick_fns, (puj_tick_setup, None, None), strict=True):
        t, n = median_us(f, budget, repeat, setup)
        tick_times.append(t)
        calls.append(n)
    if ctl.saturated:
        sys.exit("ABORT: the timed puj ticks reached a limit; shorten dt")
    results.append(("control tick (frames → pressures)", *tick_times))
    extras = [(name, median_us(f, budget, repeat)[0]) for name, f in extra]

    today = datetime.date.today().isoformat()
    print(
        f"# peers.py{' --quick' if args.quick else ''}, {today};"
        f" Python {platform.python_version()},"
        f" numpy {np.__version__}, Pinocchio {pin.__version__}, puj {puj.__version__};"
        f" {platform.machine()}"
    )
    print(
        f"# control tick: frames (5, 4, 4) → pressures (4, 4), position task, PID"
        f" (kp 0.8, ki 0.2, kd 0.05), puj's defaults otherwise, no limit active; equivalence of"
        f" the commanded pressure change (undamped and damped): Pinocchio + numpy"
        f" {tick_pin:.1e}, FD numpy {tick_np:.1e} (relative)"
    )
    print(
        f"# 16-DoF chain; equivalence checked (max |Δ| = {worst:.1e});"
        f" per cell the median of {repeat} timeit runs of ~{budget * 1e3:g} ms each"
        f" ({min(calls)}–{max(calls)} calls per run)"
    )
    print()
    print(
        "| operation | puj (µs) | Pinocchio (µs) | naive numpy (µs) | puj / Pinocchio"
        " | puj / numpy |"
    )
    print("|---|---:|---:|---:|---:|---:|")
    for name, t_puj, t_pin, t_np in results:
        print(
            f"| {name} | {t_puj:.3f} | {t_pin:.3f} | {t_np:.1f} | {t_puj / t_pin:.2g}×"
            f" | {t_puj / t_np:.2g}× |"
        )
    print()
    print("| also measured | median (µs) |")
    print("|---|---:|")
    for name, t in extras:
        print(f"| {name} | {t:.3f} |")
    print()
    (_, jac_puj, jac_pin, _), (_, jp_puj, jp_pin, _) = results[1], results[2]
    goals = [
        ("puj Jacobian ≤ 0.6× Pinocchio frame Jacobian", jac_puj / jac_pin, 0.6),
        ("puj Jacobian + damped pinv ≤ 0.1× (Pinocchio + numpy.linalg.pinv)", jp_puj / jp_pin, 0.1),
    ]
    for text, ratio, bound in goals:
        print(f"- {text}: {ratio:.2f}× → {'MET' if ratio <= bound else 'MISSED'}")
    t_tick = results[3][1]
    print(
        f"- puj control tick, one Python call ≤ 1.5 µs median: {t_tick:.3f} µs → "
        f"{'MET' if t_tick <= 1.5 else 'MISSED'}"
    )


if __name__ == "__main__":
    main()
