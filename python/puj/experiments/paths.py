"""Held-out paths: tracking references the controller was not designed on, under unknown loads.

Each path is an open-loop pressure program for the (unloaded) simulated arm, so every pose on
it is reachable: the arm is driven through the program in real time, its tip recorded at
``RECORD_HZ``, and the recording becomes the reference, with its exact velocity (a central
difference of the recording). The controller tracks it at its own rate behind the simulated
motion capture and valves (:class:`~puj.experiments._closed_loop.Plant`), for every load and
for both laws. The set is meant to be wide, not kind to either model:

- ``circle`` — every segment bends the same way, turning: the tip circles (3 laps);
- ``eight`` — a figure-eight, a 1:2 Lissajous of the same bend (3 laps);
- ``s_circle`` — the lower half bends against the upper half (an S), turning (3 laps);
- ``s_sweep`` — an S whose halves swap sides, the tip sweeping across (3 laps);
- ``spiral`` — one segment after another winds up: large, non-constant curvature;
- ``random`` — smooth random pressure programs per segment (three seeds).

A closed path starts with a quarter lap of lead-in, over which its amplitude grows from rest,
so that its three laps are the same reference. Reported per path, load and law: the tip RMSE
and maximum error (lead-in included), and for the closed paths the mean chamber pressure of each
lap (drift: lap 3 against lap 1).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import puj

from ._closed_loop import MODELS, Plant, controller, run_plant
from ._common import F64, Timer, markdown_table, prepare, progress, write_json

RECORD_HZ = 50.0
LEAD_IN = 0.25  # laps of a closed path before lap 1, its amplitude growing from rest
LOADS_KG = {"0g": 0.0, "200g": 0.2, "500g": 0.5}


@dataclass(frozen=True)
class Program:
    """An open-loop pressure program: ``components(s, n)`` gives the (n, 2) bending components
    (p_y, p_x) per segment at phase ``s`` in [-lead_in, laps), in units of the largest
    pressure."""

    name: str
    lap_s: float
    laps: int
    components: Callable[[float, int], F64]

    @property
    def closed(self) -> bool:
        return self.laps > 1

    @property
    def lead_in(self) -> float:
        """Laps before the first (closed paths only)."""
        return LEAD_IN if self.closed else 0.0


def _same(n: int, y: float, x: float) -> F64:
    return np.tile([y, x], (n, 1))


def _halves(n: int, y: float, x: float, upper: float) -> F64:
    """The lower half bent by (y, x), the upper half by ``upper`` times it."""
    c = _same(n, y, x)
    c[n // 2 :] *= upper
    return c


def _ease(s: float) -> float:
    """Grows the amplitude over the lead-in (phase ``-LEAD_IN`` to 0), so that the arm starts
    at rest and every lap is the same."""
    return min(max((s + LEAD_IN) / LEAD_IN, 0.0), 1.0)


def _turn(s: float, radius: float) -> tuple[float, float]:
    a = 2 * np.pi * s
    return radius * _ease(s) * np.cos(a), radius * _ease(s) * np.sin(a)


def _circle(s: float, n: int) -> F64:
    return _same(n, *_turn(s, 0.15))


def _eight(s: float, n: int) -> F64:
    e = _ease(s)
    return _same(n, 0.15 * e * np.sin(2 * np.pi * s), 0.12 * e * np.sin(4 * np.pi * s))


def _s_circle(s: float, n: int) -> F64:
    y, x = _turn(s, 0.3)
    return _halves(n, y, x, -0.6)


def _s_sweep(s: float, n: int) -> F64:
    return _halves(n, 0.3 * _ease(s) * np.sin(2 * np.pi * s), 0.05, -0.8)


def _random(seed: int) -> Callable[[float, int], F64]:
    harmonics = 3
    k = np.arange(1, harmonics + 1)

    def draw(rng: np.random.Generator, rows: int) -> tuple[F64, F64]:
        a = rng.normal(size=(rows, 2, harmonics)) / k
        return a, rng.uniform(0, 2 * np.pi, size=(rows, 2, harmonics))

    # The first four segments from the seed's stream, any further segment i from a stream of
    # its own, so that a segment's program does not depend on how many segments the arm has.
    a, ph = draw(np.random.default_rng(seed), 4)
    rows: dict[int, tuple[F64, F64]] = {}

    def comp(s: float, n: int) -> F64:
        for i in range(len(a) + len(rows), n):
            rows[i] = draw(np.random.default_rng((seed, i)), 1)
        aa = np.concatenate([a[:n], *(rows[i][0] for i in range(4, n))])
        pp = np.concatenate([ph[:n], *(rows[i][1] for i in range(4, n))])
        v = (aa * np.sin(2 * np.pi * k * s / 4 + pp)).sum(axis=-1)
        return 0.12 * v * (1 - np.exp(-4 * s))

    return comp


def _spiral(s: float, n: int) -> F64:
    # Segment i winds up during [i/n, (i+1)/n) of the path and holds; the bend turns throughout.
    c = np.zeros((n, 2))
    for i in range(n):
        u = float(np.clip(s * n - i, 0.0, 1.0))
        amp = 0.3 * u * u * (3 - 2 * u)
        ang = 2 * np.pi * (s + 0.25 * i)
        c[i] = amp * np.cos(ang), amp * np.sin(ang)
    return c


def programs() -> list[Program]:
    """The held-out set."""
    return [
        Program("circle", 8.0, 3, _circle),
        Program("eight", 10.0, 3, _eight),
        Program("s_circle", 8.0, 3, _s_circle),
        Program("s_sweep", 8.0, 3, _s_sweep),
        Program("spiral", 16.0, 1, _spiral),
        *(Program(f"random{k}", 20.0, 1, _random(k)) for k in (1, 2, 3)),
    ]


def record(config: puj.Config, path: Program) -> tuple[F64, F64, F64]:
    """Times (T,), tips (T, 3) and the pressures (T, n, 4) of the open-loop program."""
    from puj.sim import SoftArmSim

    sim = SoftArmSim(config)
    n = config.segments
    p_max = puj.TaskSpaceController(config).pressure_limits[1]

    def pressures(t: float) -> F64:
        comp = path.components(t / path.lap_s - path.lead_in, n) * p_max
        return np.stack([puj.chambers_from_components(c[0], c[1]) for c in comp])

    count = int(round(path.lap_s * (path.laps + path.lead_in) * RECORD_HZ)) + 1
    t = np.arange(count) / RECORD_HZ
    sim.reset(sim.solve_static(pressures(0.0)))
    tips = np.empty((count, 3))
    ps = np.empty((count, n, 4))
    for k in range(count):
        ps[k] = pressures(t[k])
        sim.set_pressures(ps[k])
        if k:
            sim.step(1.0 / RECORD_HZ)
        tips[k] = sim.frames()[-1][:3, 3]
    return t, tips, ps


def track(
    config: puj.Config,
    path: Program,
    recorded: tuple[F64, F64, F64],
    load_kg: float,
    model: str,
    plant: Plant,
    hold_s: float = 2.0,
) -> dict[str, Any]:
    t_rec, tips, ps = recorded
    vel = np.gradient(tips, t_rec, axis=0)
    rig = plant.arm(config, load_kg, start_pressures=ps[0])
    ctl = controller(config, model)
    ctl.reset(ps[0])
    rate = ctl.rate_hz
    duration = t_rec[-1]

    def interp(a: F64, t: float) -> F64:
        return np.array([np.interp(t, t_rec, a[:, j]) for j in range(3)])

    def follow(t: float) -> tuple[F64, F64 | None]:
        s = t - hold_s
        if s <= 0:
            return tips[0], None
        return interp(tips, min(s, duration)), (interp(vel, s) if s < duration else None)

    trace = run_plant(config, ctl, rig, follow, hold_s + duration)
    hold = int(round(hold_s * rate))
    # Row k is the tip after tick k: compare it with the reference one period later.
    t_ticks = trace.time_s[hold:] - hold_s + 1.0 / rate
    ok = t_ticks <= duration
    ref = np.stack([np.interp(t_ticks[ok], t_rec, tips[:, j]) for j in range(3)], axis=1)
    err = np.linalg.norm(trace.tip_m[hold:][ok] - ref, axis=1)
    out: dict[str, Any] = {
        "rmse_m": float(np.sqrt(np.mean(err**2))),
        "max_error_m": float(err.max()),
    }
    if path.closed:
        p = trace.pressures_pa[hold:][ok]
        lap = np.minimum(
            np.floor(t_ticks[ok] / path.lap_s - path.lead_in).astype(int), path.laps - 1
        )
        out["lap_mean_pressure_pa"] = [float(p[lap == k].mean()) for k in range(path.laps)]
    return out


def run(
    out: Path,
    quick: bool = False,
    config: Path | None = None,
    loads: dict[str, float] | None = None,
    only: list[str] | None = None,
) -> dict[str, Any]:
    out = prepare(out)
    cfg = puj.Config.load(config) if config else puj.Config.paper_arm()
    loads = LOADS_KG if loads is None else loads
    timer = Timer()
    plant = Plant()
    chosen = [p for p in programs() if only is None or p.name in only]
    if quick:
        chosen = chosen[:2]
        loads = dict(list(loads.items())[:2])
    results: dict[str, Any] = {"paths": {}}
    runs = [(p, load, m) for p in chosen for load in loads for m in MODELS]
    recorded = {p.name: record(cfg, p) for p in progress(chosen, len(chosen), "record")}
    for p, load, m in progress(runs, len(runs), "paths"):
        r = track(cfg, p, recorded[p.name], loads[load], m, plant)
        results["paths"].setdefault(p.name, {}).setdefault(load, {})[m] = r
    results["settings"] = {"record_hz": RECORD_HZ, **plant.describe()}
    results["wall_time_s"] = timer.elapsed()
    write_json(out / "summary.json", results)
    (out / "report.md").write_text(report(results))
    return results


def report(results: dict[str, Any]) -> str:
    rows = []
    for name, per_load in results["paths"].items():
        for load, per in per_load.items():
            a, b = per["puj"], per["baseline"]
            ratio = a["rmse_m"] / b["rmse_m"]
            drift = ""
            if "lap_mean_pressure_pa" in a:
                drift = " / ".join(
                    f"{m['lap_mean_pressure_pa'][-1] / m['lap_mean_pressure_pa'][0] - 1:+.0%}"
                    for m in (a, b)
                )
            rows.append(
                [
                    name,
                    load,
                    f"{a['rmse_m'] * 1e3:.2f}",
                    f"{b['rmse_m'] * 1e3:.2f}",
                    f"{ratio:.2f}" + ("" if ratio < 1 else " (not ahead)"),
                    drift,
                ]
            )
    return (
        "# Held-out paths\n\n"
        + markdown_table(
            [
                "path",
                "load",
                "PUJ RMSE (mm)",
                "baseline RMSE (mm)",
                "PUJ / baseline",
                "lap 3 / lap 1 mean pressure (PUJ / baseline)",
            ],
            rows,
        )
        + "\n"
    )
