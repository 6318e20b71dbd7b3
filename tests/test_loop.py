"""The closed-loop runner and its simulated plant: valve lag, latency, and a loop that reaches a
target under a load the controller does not know."""

import math

import numpy as np
import pytest

import puj
from puj.loop import SimulatedArm, Valves, run
from puj.mocap import SimulatedMocap


def test_valves_follow_a_first_order_lag():
    v = Valves(time_constant_s=0.1)
    cmd = np.full((2, 4), 1e5)
    v.actual = np.zeros((2, 4))
    for _ in range(10):
        out = v.advance(cmd, 0.01)
    np.testing.assert_allclose(out, 1e5 * (1 - math.exp(-0.1 / 0.1)), rtol=1e-12)


def test_latency_delays_measurements():
    arm = SimulatedArm(puj.Config.paper_arm(), latency_s=0.05)
    p = np.zeros((4, 4))
    p[:, 0] = p[:, 2] = 1e5
    arm.write(p)
    arm.valves.time_constant_s = 0.0
    stamps = []
    for _ in range(6):
        arm.wait(0.02)
        stamps.append(arm.read()[0])
    # Each measurement is the newest one at least 50 ms old.
    for t_meas, t_now in zip(stamps, np.arange(1, 7) * 0.02, strict=True):
        assert t_now - 0.05 - 0.02 - 1e-9 <= t_meas <= t_now - 0.05 + 1e-9 or t_meas == 0.0


def test_non_finite_commands_never_reach_the_valves():
    arm = SimulatedArm(puj.Config.paper_arm())
    with pytest.raises(ValueError, match="non-finite"):
        arm.write(np.full((4, 4), np.nan))


def test_closed_loop_reaches_a_target_under_an_unknown_load():
    cfg = puj.Config.paper_arm()
    from puj.sim import SoftArmSim

    p = np.zeros((4, 4))
    p[:, 0] = p[:, 2] = 0.5e5
    goal = SoftArmSim(cfg).solve_static(p).frames[-1][:3, 3]  # reachable, found unloaded
    plant = SimulatedArm(cfg, tip_mass_kg=0.3, mocap=SimulatedMocap(noise_m=0.2e-3, seed=4))
    ctl = puj.TaskSpaceController(cfg)
    trace = run(
        ctl, plant, plant, plant, lambda t: (goal, None), 10.0, ctl.rate_hz, truth=plant.true_frames
    )
    start, end = trace.error_m[0], trace.error_m[-20:].mean()
    assert start > 0.05
    assert end < 3e-3, end
    assert np.isfinite(trace.pressures_pa).all()
    assert trace.pressures_pa.min() >= 0 and trace.pressures_pa.max() <= 2.5e5
