"""The simulated arm's first mode, as a step response shows it: what limits the loop's gain.

Every segment's first chamber is stepped to a quarter of the largest pressure, open loop, with
fast valves and exact frames; the tip's motion after the step, along its main direction, is
fitted with a damped cosine (:func:`first_mode`). It prints the frequency, the damping ratio
and ``2ζω_n`` (1/s). The task-space loop integrates its error into the actuation, so its gain
at the mode is about ``kp/(2ζω_n)``: a ``kp`` near ``2ζω_n`` rings (README, "Held-out arms").

    python examples/first_mode.py [CONFIG.toml]
"""

import sys

import numpy as np

import puj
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


def first_mode(y: np.ndarray, dt: float) -> tuple[float, float]:
    """(ω_n rad/s, ζ) of the damped cosine ``e^(−σt)(A cos ω_d t + B sin ω_d t) + C`` that fits
    ``y`` best: a grid over ``(ω_d, σ)`` around the spectrum's peak, with ``A, B, C`` by linear
    least squares at each point (variable projection), refined once on a finer grid."""
    t = np.arange(len(y)) * dt
    spectrum = np.abs(np.fft.rfft(y))
    wd0 = 2 * np.pi * np.fft.rfftfreq(len(y), dt)[1 + np.argmax(spectrum[1:])]

    def residual(wd: float, sigma: float) -> float:
        e = np.exp(-sigma * t)
        a = np.column_stack([e * np.cos(wd * t), e * np.sin(wd * t), np.ones_like(t)])
        return float(np.sum((a @ np.linalg.lstsq(a, y, rcond=None)[0] - y) ** 2))

    wds, sigmas = np.linspace(0.7 * wd0, 1.3 * wd0, 61), np.linspace(0.0, 0.5 * wd0, 61)
    for _ in range(2):
        cost = np.array([[residual(wd, s) for s in sigmas] for wd in wds])
        i, j = np.unravel_index(np.argmin(cost), cost.shape)
        wd, sigma = wds[i], sigmas[j]
        dw, ds = wds[1] - wds[0], sigmas[1] - sigmas[0]
        wds = np.linspace(wd - dw, wd + dw, 41)
        sigmas = np.linspace(max(sigma - ds, 0.0), sigma + ds, 41)
    wn = float(np.hypot(wd, sigma))
    return wn, float(sigma / wn)


if __name__ == "__main__":
    cfg = puj.Config.load(sys.argv[1]) if len(sys.argv) > 1 else puj.Config.paper_arm()
    dt = 0.01
    wn, zeta = first_mode(step_response(cfg, dt), dt)
    kp = float(cfg.section("controller")["kp"])
    print(
        f"first mode {wn * np.sqrt(1 - zeta**2) / (2 * np.pi):.2f} Hz, damping ratio {zeta:.3f}, "
        f"2ζω_n = {2 * zeta * wn:.2f} /s; controller.kp = {kp:g} /s"
    )
