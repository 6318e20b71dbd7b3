"""Side-by-side benchmark of the puj Cosserat-rod simulator against PyElastica
(docs/architecture.md, "Performance").

The same rod in both: a cantilever under gravity, 50 elements, L = 0.2 m, radius 1 cm,
E = 1 MPa, ν = 0.5 (G = E/3), shear factor 27/28 (PyElastica 1.0's), ρ = 1100 kg/m³, clamped
at the base, axis along +z, gravity 9.81 m/s² along −x (a horizontal cantilever, ~40 % tip
deflection).
PyElastica clamps element 0's directors, so its rod gets one extra element whose centre sits at
the origin (see `elastica_run`); the naive set-up is printed too. A small-deflection run
(gravity / 100) checks both against q L⁴/(8EI) + q L²/(2kGA).
Both are damped uniformly (translational and rotational velocities decay at the same rate
2ζω1, ζ = 0.5, ω1 the first bending frequency) and run for the same simulated time, each at
its own stable step: puj at its automatic CFL step, PyElastica at the largest step of a √2
ladder that stays finite and bounded over a short trial run. Prints the settled tips (and
puj's static solve), their agreement, and wall time per simulated second with the ratio.

    .venv/bin/python benches/peers_sim.py [--settle 2.0]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

import puj
from puj.sim import SoftArmSim

L, R, E, RHO, N = 0.2, 0.01, 1.0e6, 1100.0, 50
G = E / 3.0
GRAVITY = np.array([-9.81, 0.0, 0.0])
ZETA = 0.5


def omega1() -> float:
    a = math.pi * R * R
    i = math.pi * R**4 / 4.0
    return 1.875104**2 * math.sqrt(E * i / (RHO * a * L**4))


def puj_sim() -> SoftArmSim:
    text = f"""
[arm]
segments = 1
segment_length_m = {L}
[material]
cross_section = "circle"
radius_m = {R}
density_kg_m3 = {RHO}
youngs_modulus_pa = {E}
poisson_ratio = 0.5
shear_coefficient = {27.0 / 28.0}
[sim]
elements_per_segment = {N}
damping_ratio = {ZETA}
gravity_m_s2 = [{GRAVITY[0]}, {GRAVITY[1]}, {GRAVITY[2]}]
"""
    return SoftArmSim(puj.Config.from_toml(text))


def elastica_run(
    dt: float,
    final_time: float,
    positions: bool = False,
    gravity: np.ndarray = GRAVITY,
    clamp_at_origin: bool = True,
):
    """PyElastica's rod under gravity for `final_time` at step `dt`.

    OneEndFixedBC fixes node 0 *and element 0's directors*; curvature lives on the Voronoi
    regions between element centres, so the rod's rotation is clamped at the centre of element
    0, half an element from node 0. `clamp_at_origin` (default) places that centre at the origin:
    N + 1 elements of length l' = L / (N + 1/2) starting at -l'/2, so the free rod runs from the
    clamp at s = 0 to the tip at s = L, the same problem as puj's (its clamp is node 0 with a
    half-length "ghost" Voronoi region); the half element inside the wall only loads the clamp.
    With `clamp_at_origin=False`, the naive set-up: N elements from the origin, an effective
    cantilever of length L - L/(2N) (stiffer: about 4 % less small-deflection tip deflection).
    """
    import elastica as ea

    class Sim(ea.BaseSystemCollection, ea.Constraints, ea.Forcing, ea.Damping):
        pass

    sim = Sim()
    if clamp_at_origin:
        n, le = N + 1, L / (N + 0.5)
        start = np.array([0.0, 0.0, -0.5 * le])
    else:
        n, le = N, L / N
        start = np.zeros(3)
    rod = ea.CosseratRod.straight_rod(
        n,
        start,
        np.array([0.0, 0.0, 1.0]),
        np.array([1.0, 0.0, 0.0]),
        n * le,
        R,
        RHO,
        youngs_modulus=E,
        shear_modulus=G,
    )
    sim.append(rod)
    sim.constrain(rod).using(
        ea.OneEndFixedBC, constrained_position_idx=(0,), constrained_director_idx=(0,)
    )
    sim.add_forcing_to(rod).using(ea.GravityForces, acc_gravity=gravity)
    sim.dampen(rod).using(
        ea.AnalyticalLinearDamper, uniform_damping_constant=2 * ZETA * omega1(), time_step=dt
    )
    sim.finalize()
    stepper = ea.PositionVerlet()
    steps = int(round(final_time / dt))
    t0 = time.perf_counter()
    t = np.float64(0.0)
    for _ in range(steps):
        t = stepper.step(sim, t, np.float64(dt))
    wall = time.perf_counter() - t0
    if positions:
        return rod.position_collection[:, -1].copy(), wall, steps, rod.position_collection.copy()
    return rod.position_collection[:, -1].copy(), wall, steps


def small_deflection_check(dt_e: float, settle: float) -> None:
    """Gravity / 100: a small-deflection cantilever under self-weight, tip deflection
    q L^4 / (8 EI) + q L^2 / (2 k G A) (Timoshenko shear term, k = 27/28), against puj statics,
    puj dynamics, and PyElastica with either clamp set-up."""
    g = GRAVITY / 100.0
    a = math.pi * R * R
    ei = E * math.pi * R**4 / 4.0
    q = RHO * a * np.linalg.norm(g)
    analytic = q * L**4 / (8 * ei) + q * L**2 / (2 * 27.0 / 28.0 * G * a)
    sim = puj_sim()
    st = -sim.solve_static(gravity=g).frames[-1][0, 3]
    sim.set_loads(gravity=g)
    sim.reset(None)
    sim.step(settle)
    dyn = -sim.centerline()[-1][0]
    el = -elastica_run(dt_e, settle, gravity=g)[0][0]
    el_naive = -elastica_run(dt_e, settle, gravity=g, clamp_at_origin=False)[0][0]
    print(f"small deflection (gravity/100): analytic tip deflection {analytic:.6e} m")
    for name, v in [
        ("puj statics (shooting)", st),
        ("puj dynamics (settled)", dyn),
        ("PyElastica, clamp at origin", el),
        ("PyElastica, naive clamp", el_naive),
    ]:
        print(f"  {name:28s}: {v:.6e} m ({100 * (v / analytic - 1):+.2f} %)")


def elastica_stable_dt(trial_time: float = 0.5) -> float:
    """Largest step of a √2 ladder whose trial run keeps every element within 5 % of its rest
    length and the tip on the gravity side (a blown-up rod fails both)."""
    dt = 4e-4
    while dt > 1e-7:
        try:
            with np.errstate(all="ignore"):
                tip, _, _, pos = elastica_run(dt, trial_time, positions=True)
            seg = np.linalg.norm(np.diff(pos, axis=1), axis=0)
            ok = np.all(np.isfinite(pos)) and np.all(np.abs(seg / (L / N) - 1.0) < 0.05)
            if ok and tip[0] < 0.0 and tip[2] > 0.0:
                return dt
        except Exception:  # noqa: BLE001 - any blow-up means unstable
            pass
        dt /= math.sqrt(2.0)
    raise RuntimeError("no stable PyElastica step found")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--settle", type=float, default=2.0, help="simulated seconds (default 2)")
    args = ap.parse_args()

    sim = puj_sim()
    static = sim.solve_static(gravity=GRAVITY)
    sim.set_loads(gravity=GRAVITY)
    h = sim.stable_time_step
    puj_wall = math.inf
    for _ in range(3):  # best of 3: this 2-core machine is shared
        sim.reset(None)
        t0 = time.perf_counter()
        sim.step(args.settle)
        puj_wall = min(puj_wall, time.perf_counter() - t0)
    puj_tip = sim.centerline()[-1]
    puj_steps = math.ceil(args.settle / h)

    dt_e = elastica_stable_dt()
    el_tip = elastica_run(dt_e, args.settle)[0]
    # Timing on the naive set-up: exactly N elements, like puj's (best of 2).
    el_naive_tip, el_wall, el_steps = elastica_run(dt_e, args.settle, clamp_at_origin=False)
    el_wall = min(el_wall, elastica_run(dt_e, args.settle, clamp_at_origin=False)[1])

    scale = np.linalg.norm(static.frames[-1][:3, 3] - np.array([0.0, 0.0, L]))
    agree = np.linalg.norm(puj_tip - el_tip) / scale
    agree_static = np.linalg.norm(puj_tip - static.frames[-1][:3, 3]) / scale
    print(f"rod: L={L} m, r={R} m, E={E:g} Pa, rho={RHO} kg/m^3, {N} elements, gravity -x")
    print(f"settle time {args.settle} s, damping ratio {ZETA} of omega1 = {omega1():.3f} rad/s")
    print(f"static tip (puj shooting)  : {np.array2string(static.frames[-1][:3, 3], precision=5)}")
    print(f"settled tip puj dynamics   : {np.array2string(puj_tip, precision=5)}")
    print(f"settled tip PyElastica     : {np.array2string(el_tip, precision=5)}")
    print(
        f"agreement puj vs PyElastica: {100 * agree:.2f} % of the tip displacement, "
        f"{100 * np.linalg.norm(puj_tip - el_tip) / L:.2f} % of L (goal < 3 %)"
    )
    print(
        f"(PyElastica naive clamp, tip {np.array2string(el_naive_tip, precision=5)}: "
        f"{100 * np.linalg.norm(puj_tip - el_naive_tip) / scale:.2f} %)"
    )
    print(f"agreement puj dyn vs static: {100 * agree_static:.2f} %")
    per_puj = puj_wall / args.settle
    per_el = el_wall / args.settle
    print(
        f"puj       : dt {h:.3e} s, {puj_steps} steps, {1e6 * puj_wall / puj_steps:.2f} us/step, "
        f"{per_puj:.4f} s wall per simulated s"
    )
    print(
        f"PyElastica: dt {dt_e:.3e} s, {el_steps} steps, {1e6 * el_wall / el_steps:.2f} us/step, "
        f"{per_el:.4f} s wall per simulated s"
    )
    print(
        f"speed ratio per simulated second (PyElastica / puj): {per_el / per_puj:.1f}x (goal >= 7x)"
    )
    small_deflection_check(dt_e, args.settle)


if __name__ == "__main__":
    main()
