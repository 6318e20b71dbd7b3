"""The simulated arm's first mode, as a step response shows it: what limits the loop's gain.

Every segment's first chamber is stepped to a quarter of the largest pressure, open loop, with
fast valves and exact frames; the tip's motion after the step, along its main direction, is
fitted with a damped cosine (:func:`puj.calibration.fit_damped_cosine`). ``puj calibrate``
finds the same mode from its own steps and writes it as ``controller.feedforward_notch_hz``.
It prints the frequency, the damping ratio and ``2ζω_n`` (1/s). The task-space loop
integrates its error into the actuation, so its gain at the mode is about ``kp/(2ζω_n)``: a
``kp`` near ``2ζω_n`` rings (README, "Held-out arms").

    python examples/first_mode.py [CONFIG.toml]
"""

import sys

import numpy as np

import puj
from puj.calibration import fit_damped_cosine
from puj.io import SimulatedRig


def step_response(cfg: puj.Config, dt: float = 0.01, duration_s: float = 15.0) -> np.ndarray:
    rig = SimulatedRig(cfg, noise_m=0.0, latency_s=0.0, valve_time_constant_s=1e-3)
    p = np.zeros((cfg.segments, 4))
    rig.write(p)
    t = 2.0
    rig.wait_until(t)
    p[:, 0] = 0.25 * float(cfg.section("actuation")["max_pressure_pa"])
    rig.write(p)
    tips = []
    for _ in range(int(duration_s / dt)):
        t += dt
        rig.wait_until(t)
        tips.append(rig.true_frames()[-1, :3, 3].copy())
    x = np.array(tips)
    x -= x[-int(3.0 / dt) :].mean(axis=0)  # about where it settles
    return x @ np.linalg.svd(x, full_matrices=False)[2][0]


if __name__ == "__main__":
    cfg = puj.Config.load(sys.argv[1]) if len(sys.argv) > 1 else puj.Config.paper_arm()
    dt = 0.01
    y = step_response(cfg, dt)
    wn, zeta, _ = fit_damped_cosine(np.arange(len(y)) * dt, y)
    kp = float(cfg.section("controller")["kp"])
    print(
        f"first mode {wn * np.sqrt(1 - zeta**2) / (2 * np.pi):.2f} Hz, damping ratio {zeta:.3f}, "
        f"2ζω_n = {2 * zeta * wn:.2f} /s; controller.kp = {kp:g} /s"
    )
