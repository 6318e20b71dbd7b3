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
  control tick        the whole tick of the paper's eq. (5) controller, measured frames (5, 4, 4)
                      and a tip target in, chamber pressures (4, 4) out: frame → q, Jacobian,
                      pseudo-inverse, PID, K, the one-sided eq. (6)/(7) mapping, limits;
                      puj one call ``ctl.update(frames, target, dt)``;
                      Pinocchio + numpy: q from frames in numpy (paper eq. 3, ZYX Euler),
                      ``computeFrameJacobian`` (LOCAL_WORLD_ALIGNED), ``numpy.linalg.pinv``,
                      PID, mapping and limits in numpy;
                      numpy: the same with the FD Jacobian and ``numpy.linalg.inv`` for the
                      relative frames.
                      Before timing, the three are run side by side for several ticks from
                      several start states and must command the same pressures (Pinocchio to
                      1e-9 of the pressure change, the FD one to 1e-4). The numpy ticks leave
                      out puj's saturation-aware second solve, so the check and the timing run
                      where no limit is active (asserted).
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
# The control tick in numpy (paper eq. 5 with puj's conventions: docs/math.md,
# "Controller" and "Actuation").
# --------------------------------------------------------------------------------------------


# The tick's settings, written into the TOML that puj reads, and used as-is by the numpy ticks.
TICK = {
    "epsilon_rad": 0.05,
    "kp": 0.8,
    "ki": 0.2,
    "kd": 0.05,
    "integral_limit": 0.05,
    "max_pressure_rate_pa_s": 5.0e5,
    "stiffness": [55.6, 55.6, 6.67e4],
    "a1_m": 0.05,
    "a2_m": 0.10,
    "chamber_area_m2": 5.0e-3,
    "max_pressure_pa": 2.5e5,
}


def tick_config() -> puj.Config:
    t = TICK
    return puj.Config.from_toml(
        '[arm]\nsegments = 4\nparametrization = "paper"\n'
        f'[estimation]\nmethod = "paper"\nepsilon_rad = {t["epsilon_rad"]!r}\n'
        f"[actuation]\na1_m = {t['a1_m']!r}\na2_m = {t['a2_m']!r}\n"
        f"chamber_area_m2 = {t['chamber_area_m2']!r}\nmax_pressure_pa = {t['max_pressure_pa']!r}\n"
        f'[controller]\ntask = "position"\nmodel = "puj"\nkp = {t["kp"]!r}\nki = {t["ki"]!r}\n'
        f"kd = {t['kd']!r}\nintegral_limit = {t['integral_limit']!r}\n"
        f"max_pressure_rate_pa_s = {t['max_pressure_rate_pa_s']!r}\n"
        f"stiffness = {t['stiffness']!r}\n"
    )


class TickModel:
    """The constants of :data:`TICK` in the form the numpy ticks use (docs/conventions.md,
    "Chambers": ``l_x = a1/2``, ``l_y = (a2 − a1)/2``; commands in ``[0, max_pressure_pa]``)."""

    def __init__(self) -> None:
        t = TICK
        self.n = SEGMENTS
        self.epsilon = t["epsilon_rad"]
        self.kp, self.ki, self.kd = t["kp"], t["ki"], t["kd"]
        self.integral_limit = t["integral_limit"]
        self.rate = t["max_pressure_rate_pa_s"]
        self.stiffness = np.broadcast_to(np.array(t["stiffness"]), (self.n, 3)).copy()
        self.lx = t["a1_m"] / 2
        self.ly = (t["a2_m"] - t["a1_m"]) / 2
        self.s = t["chamber_area_m2"]
        self.p_min, self.p_max = 0.0, t["max_pressure_pa"]

    # eq. (7) and the one-sided eq. (6), vectorized over segments
    def torque(self, p: np.ndarray) -> np.ndarray:
        py = ((p[:, 0] + p[:, 2]) - (p[:, 1] + p[:, 3])) * 0.5
        px = ((p[:, 0] + p[:, 1]) - (p[:, 2] + p[:, 3])) * 0.5
        pz = (p.sum(axis=1) - 2 * np.abs(py) - 2 * np.abs(px)) * 0.25
        return np.stack(
            [2 * self.s * self.ly * py, 2 * self.s * self.lx * px, 4 * self.s * pz], axis=1
        )

    def pressures(self, tau: np.ndarray) -> tuple[np.ndarray, bool]:
        py = tau[:, 0] / (2 * self.s * self.ly)
        px = tau[:, 1] / (2 * self.s * self.lx)
        pz = tau[:, 2] / (4 * self.s)
        want = np.stack([py, px, pz], axis=1)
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


def np_tick(
    m: TickModel, state: dict, frames, target, dt, jacobian, naive: bool
) -> tuple[np.ndarray, dict]:
    """One tick from ``state``; returns (pressures (n, 4), next state). ``jacobian(q)`` gives
    the 6×4n tip Jacobian in the base frame; ``naive`` inverts the frames with
    ``numpy.linalg.inv``."""
    q = q_from_frames(frames, m.epsilon, naive)
    j = jacobian(q)[:3]
    r0t = frames[0][:3, :3].T
    e = r0t @ (np.asarray(target) - frames[-1][:3, 3])
    de = (e - state["e"]) / dt if state["active"] else np.zeros(3)
    integral = state["integral"].copy()
    grows = e * integral > 0
    integral = np.where(state["saturated"] & grows, integral, integral + e * dt)
    integral = np.clip(integral, -m.integral_limit, m.integral_limit)
    u = m.kp * e + m.kd * de + m.ki * integral
    dq = np.linalg.pinv(j) @ (u * dt)
    dq = dq.reshape(m.n, 4)
    wanted = state["torques"] + m.stiffness * np.stack(
        [dq[:, 1], dq[:, 2], dq[:, 0] + dq[:, 3]], axis=1
    )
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


def check_tick_equivalence(arm, chain, rng, count: int) -> tuple[float, float]:
    """Several ticks from several start states: puj vs the two numpy ticks. Returns the worst
    relative differences (Pinocchio + numpy, naive numpy) of the commanded pressure change."""
    m, config = TickModel(), tick_config()
    worst_pin = worst_np = 0.0
    for _ in range(count):
        q = bent_configuration(rng, SEGMENTS)
        world = random_pose(rng)
        frames = np.einsum("ij,njk->nik", world, arm.forward(q))
        p0 = start_pressures(rng, SEGMENTS)
        ctl = puj.TaskSpaceController(config)
        ctl.reset(p0)
        s_pin, s_np = np_start_state(m, p0), np_start_state(m, p0)
        for _tick in range(3):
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
    tick_pin, tick_np = check_tick_equivalence(arm, chain, rng, 5 if args.quick else 40)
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
        f" (kp 0.8, ki 0.2, kd 0.05), no limit active; equivalence of the commanded pressure"
        f" change: Pinocchio + numpy {tick_pin:.1e}, FD numpy {tick_np:.1e} (relative)"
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
            f"| {name} | {t_puj:.3f} | {t_pin:.3f} | {t_np:.1f} | {t_puj / t_pin:.2f}×"
            f" | {t_puj / t_np:.4f}× |"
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
