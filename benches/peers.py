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


def median_us(stmt, budget_s: float, repeat: int) -> tuple[float, int]:
    """Median per-call time (µs) over ``repeat`` runs of ``number`` calls, ``number`` chosen so
    that one run takes about ``budget_s``; returns (median, number)."""
    stmt()  # warm up (first-call allocations, caches)
    n, t = 1, 0.0
    while True:
        t = timeit.timeit(stmt, number=n)
        if t >= budget_s / 10 or n >= 1 << 20:
            break
        n *= 4
    number = max(1, int(n * budget_s / max(t, 1e-9)))
    times = timeit.repeat(stmt, number=number, repeat=repeat)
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

    results = []
    calls = []
    for name, f_puj, f_pin, f_np in rows:
        (t_puj, n1), (t_pin, n2), (t_np, n3) = (
            median_us(f, budget, repeat) for f in (f_puj, f_pin, f_np)
        )
        results.append((name, t_puj, t_pin, t_np))
        calls += [n1, n2, n3]
    extras = [(name, median_us(f, budget, repeat)[0]) for name, f in extra]

    today = datetime.date.today().isoformat()
    print(
        f"# peers.py{' --quick' if args.quick else ''}, {today};"
        f" Python {platform.python_version()},"
        f" numpy {np.__version__}, Pinocchio {pin.__version__}, puj {puj.__version__};"
        f" {platform.machine()}"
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


if __name__ == "__main__":
    main()
