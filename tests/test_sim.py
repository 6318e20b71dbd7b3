"""Tests of the Python layer of the simulator (puj.sim); the physics is validated in Rust."""

import math

import numpy as np
import pytest

import puj
from puj.sim import SoftArmSim


@pytest.fixture()
def sim():
    return SoftArmSim(puj.Config.paper_arm())


def test_static_state_shapes_and_hanging_weight(sim):
    s = sim.solve_static()
    assert s.converged and s.residual < 1e-9
    assert s.frames.shape == (5, 4, 4) and s.centerline.shape[1] == 3
    np.testing.assert_allclose(s.frames[0], np.eye(4))
    # Hanging straight, stretched by its own weight; base carries the weight (6 kg).
    assert s.frames[-1][2, 3] > 0.6 and abs(s.frames[-1][0, 3]) < 1e-12
    np.testing.assert_allclose(s.base_force, [0, 0, 6.0 * 9.81], rtol=1e-12)


def test_actuated_arc_matches_pcc_without_gravity(sim):
    p = np.zeros((4, 4))
    p[:, 0] = p[:, 2] = 2.5e5  # bends toward +x by M·L/EI = 1.125 rad per segment
    s = sim.solve_static(p, gravity=[0.0, 0.0, 0.0])
    rel = np.linalg.inv(s.frames[0]) @ s.frames[1]
    expected = puj.pcc.transform(0.0, 62.5 * 0.15 / (1e6 * 0.1**4 / 12), 0.15 * (1 + 2500.0 / 1e4))
    # The shooting integrates on SE(3) (RKMK4): a constant-strain arc is exact up to round-off.
    np.testing.assert_allclose(rel, expected, atol=1e-10)


def test_tip_load_and_loads_keywords(sim):
    a = sim.solve_static(tip_mass=0.5, gravity=[9.81, 0, 0])
    b = sim.solve_static(tip_force=[0.5 * 9.81, 0, 0], gravity=[9.81, 0, 0])
    np.testing.assert_allclose(a.frames, b.frames, atol=1e-9)
    c = sim.solve_static(tip_moment=[0.0, 5.0, 0.0], gravity=[0, 0, 0])
    assert c.frames[-1][0, 3] > 0.01


def test_dynamics_settle_and_time(sim):
    p = np.zeros((4, 4))
    p[:, 1] = 1.0e5
    s = sim.solve_static(p, tip_mass=0.5)
    sim.reset(s)
    assert sim.time == 0.0
    sim.step(0.05)
    assert math.isclose(sim.time, 0.05)
    f = sim.frames()
    assert f.shape == (5, 4, 4)
    assert np.linalg.norm(f[-1][:3, 3] - s.frames[-1][:3, 3]) < 2e-3
    sim.reset()
    np.testing.assert_allclose(sim.frames()[-1][:3, 3], [0, 0, 0.6], atol=1e-12)
    sim.set_pressures(p)
    sim.set_loads(tip_mass=0.5, tip_spring=([0.0, 0.0, 0.6], 10.0))
    sim.step(0.02)
    assert np.all(np.isfinite(sim.centerline()))


@pytest.mark.parametrize(
    ("call", "words"),
    [
        (lambda s: s.set_pressures(np.full((4, 4), 3.0e5)), ["pressures[0, 0]", "250000"]),
        (lambda s: s.set_pressures(np.full((4, 4), -2.0e5)), ["pressures[0, 0]", "-100000"]),
        (lambda s: s.set_pressures(np.zeros((3, 4))), ["pressures", "(4, 4)"]),
        (lambda s: s.solve_static(np.zeros(16)), ["pressures", "(4, 4)"]),
        (lambda s: s.solve_static(np.array([[0, 0, np.nan, 0]] * 4)), ["pressures[0, 2]"]),
        (lambda s: s.solve_static(tip_mass=-1.0), ["tip_mass"]),
        (lambda s: s.solve_static(tip_force=[0, np.inf, 0]), ["tip_force[1]"]),
        (lambda s: s.solve_static(tip_moment=[0, 0]), ["tip_moment", "(3,)"]),
        (lambda s: s.set_loads(gravity=[0, 0, np.nan]), ["gravity[2]"]),
        (lambda s: s.set_loads(tip_spring=([0, 0, 0], -1.0)), ["tip_spring.stiffness"]),
        (lambda s: s.set_loads(tip_spring=5.0), ["tip_spring"]),
        (lambda s: s.step(0.0), ["dt"]),
        (lambda s: s.step(float("nan")), ["dt"]),
        (lambda s: s.step(1e12), ["dt"]),
    ],
)
def test_bad_input_raises_value_error(sim, call, words):
    with pytest.raises(ValueError) as e:
        call(sim)
    for w in words:
        assert w in str(e.value)


def test_config_path(tmp_path):
    p = tmp_path / "arm.toml"
    p.write_text(puj.Config.paper_arm().to_toml())
    assert SoftArmSim(str(p)).n_segments == 4


def test_arm_3d_plot(sim):
    import matplotlib

    matplotlib.use("Agg")
    from puj.plots import arm_3d

    s = sim.solve_static(tip_mass=0.5)
    fig = arm_3d(s, title="test")
    fig2 = arm_3d(sim.frames(), centerline=sim.centerline())
    assert len(fig.axes) == 1 and len(fig2.axes) == 1
