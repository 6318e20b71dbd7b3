"""puj.TaskSpaceController from Python: shapes, limits, a closed loop on a linear plant, and bad
input (ValueError, state unchanged)."""

import numpy as np
import pytest

import puj

# Default stiffness of [controller] (EI/L, EI/L, EA/L of a paper segment) and rest length.
K_BEND = 1.0e6 * 1.0e-4 / 12.0 / 0.15
K_AXIAL = 1.0e6 * 1.0e-2 / 0.15
LENGTH = 0.15
P_MAX = 2.5e5


def plant_q(torques: np.ndarray) -> np.ndarray:
    """A static linear plant q = q_rest + K⁻¹ τ (d1 = d2 share the elongation)."""
    q = []
    for ty, tx, fz in torques:
        d = 0.5 * (LENGTH + fz / K_AXIAL)
        q += [d, ty / K_BEND, tx / K_BEND, d]
    return np.array(q)


def config(**controller) -> puj.Config:
    """Default config with `[controller]` overrides; kp = 2/s unless given (fast tests)."""
    controller = {"kp": 2.0} | controller
    lines = ["[arm]", "segments = 4", "[controller]"]
    for k, v in controller.items():
        lines.append(f"{k} = {v!r}" if not isinstance(v, str) else f'{k} = "{v}"')
    return puj.Config.from_toml("\n".join(lines) + "\n")


@pytest.fixture
def arm():
    return puj.Arm()


def reachable_target(arm) -> np.ndarray:
    """The tip pose under admissible (interior) pressures."""
    torques = np.array(
        [[8.0, -3.0, 400.0], [-6.0, 4.0, 300.0], [5.0, 5.0, 200.0], [-4.0, -7.0, 0.0]]
    )
    return arm.tip(plant_q(torques))


def state(ctl) -> tuple:
    return (ctl.pressures.copy(), ctl.torques.copy(), ctl.integral.copy(), ctl.ticks)


def assert_same_state(a: tuple, b: tuple) -> None:
    for x, y in zip(a[:3], b[:3], strict=True):
        np.testing.assert_array_equal(x, y)
    assert a[3] == b[3]


def test_construction_and_properties(tmp_path):
    ctl = puj.TaskSpaceController()
    assert ctl.n_segments == 4
    assert ctl.task == "position" and ctl.model == "puj"
    assert ctl.rate_hz == 20.0
    assert ctl.pressure_limits == (0.0, P_MAX)
    assert ctl.pressures.shape == (4, 4) and not ctl.pressures.any()
    assert ctl.torques.shape == (4, 3)
    assert ctl.integral.shape == (6,)
    assert "TaskSpaceController" in repr(ctl)
    path = tmp_path / "arm.toml"
    path.write_text('[arm]\nsegments = 3\n[controller]\ntask = "pose"\nmodel = "pcc"\n')
    c3 = puj.TaskSpaceController(str(path))
    assert (c3.n_segments, c3.task, c3.model) == (3, "pose", "pcc")
    assert puj.TaskSpaceController(puj.Config.load(path)).n_segments == 3


def test_config_errors_name_the_key():
    with pytest.raises(ValueError, match="controller.kp"):
        config(kp=-1.0)
    with pytest.raises(ValueError, match="kpp"):
        puj.Config.from_toml("[arm]\nsegments = 4\n[controller]\nkpp = 1\n")
    with pytest.raises(ValueError, match="controller.stiffness"):
        puj.Config.from_toml("[arm]\nsegments = 4\n[controller]\nstiffness = [[1, 2, 3]]\n")
    with pytest.raises(ValueError, match="task"):
        config(task="orientation")


def test_update_returns_admissible_pressures(arm):
    ctl = puj.TaskSpaceController()
    frames = arm.forward(arm.rest_configuration())
    p = ctl.update(frames, [0.1, -0.05, 0.55], 0.05)
    assert p.shape == (4, 4) and p.dtype == np.float64
    assert np.all(p >= 0.0) and np.all(p <= P_MAX)
    np.testing.assert_allclose(p[:, 0] + p[:, 3], p[:, 1] + p[:, 2], atol=1e-6)
    assert p.any()
    np.testing.assert_array_equal(p, ctl.pressures)
    assert ctl.ticks == 1
    assert ctl.position_error_m == pytest.approx(np.linalg.norm([0.1, -0.05, -0.05]))


@pytest.mark.parametrize(
    ("task", "model", "target_kind"),
    [
        ("position", "puj", "position"),
        ("pose", "puj", "pose"),
        ("pose", "puj", "position"),
        ("position", "pcc", "position"),
    ],
)
def test_closed_loop_on_a_linear_plant_converges(arm, task, model, target_kind):
    ctl = puj.TaskSpaceController(config(task=task, model=model))
    goal = reachable_target(arm)
    target = goal if target_kind == "pose" else goal[:3, 3]
    q = arm.rest_configuration()
    for _ in range(200):
        ctl.update(arm.forward(q), target, 0.05)
        q = plant_q(ctl.torques)
    tip = arm.tip(q)
    assert np.linalg.norm(tip[:3, 3] - goal[:3, 3]) < 1e-5
    if target_kind == "pose" and task == "pose":
        r = tip[:3, :3].T @ goal[:3, :3]
        assert np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1)) < 1e-4


def test_frames_in_another_world_frame(arm):
    """Frames and target in a mocap frame give the same command as in the base frame."""
    goal = reachable_target(arm)[:3, 3]
    frames = arm.forward(plant_q(np.array([[3.0, 1.0, 100.0]] * 4)))
    c = np.cos(0.7)
    world = np.array(
        [[c, -np.sin(0.7), 0, 0.3], [np.sin(0.7), c, 0, -1.2], [0, 0, 1, 2.0], [0, 0, 0, 1]]
    )
    a, b = puj.TaskSpaceController(), puj.TaskSpaceController()
    pa = a.update(frames, goal, 0.05)
    pb = b.update(world @ frames, (world @ np.append(goal, 1.0))[:3], 0.05)
    np.testing.assert_allclose(pa, pb, atol=1e-6)


def test_slew_limit_and_reset(arm):
    rate = 1.0e5
    ctl = puj.TaskSpaceController(config(max_pressure_rate_pa_s=rate))
    frames = arm.forward(arm.rest_configuration())
    last = ctl.pressures
    for dt in [0.05, 0.01, 0.2, 0.001]:
        p = ctl.update(frames, [0.4, 0.2, 0.2], dt)
        assert np.max(np.abs(p - last)) <= rate * dt * (1 + 1e-12) + 1e-9
        last = p
    assert ctl.saturated
    ctl.reset()
    assert ctl.ticks == 0 and not ctl.pressures.any() and not ctl.torques.any()
    assert not ctl.saturated


def test_target_velocity_shapes(arm):
    frames = arm.forward(arm.rest_configuration())
    a, b, c = (puj.TaskSpaceController() for _ in range(3))
    p0 = a.update(frames, [0.0, 0.0, 0.6], 0.05)
    assert not p0.any()  # already there
    p1 = b.update(frames, [0.0, 0.0, 0.6], 0.05, target_velocity=[0.1, 0.0, 0.0])
    p2 = c.update(frames, [0.0, 0.0, 0.6], 0.05, target_velocity=np.array([0.1, 0, 0, 0, 0, 0.0]))
    assert p1.any()
    np.testing.assert_allclose(p1, p2)
    assert a.update(frames, [0.0, 0.0, 0.6], 0.05, target_velocity=None).shape == (4, 4)


def _bad_frames(good: np.ndarray):
    nan = good.copy()
    nan[2, 0, 3] = np.nan
    yield nan, r"frames\[2\]\[0, 3\] is not finite"
    inf = good.copy()
    inf[4, 1, 1] = np.inf
    yield inf, "not finite"
    skew = good.copy()
    skew[1, :3, :3] *= 1.01
    yield skew, r"frames\[1\].*orthonormal"
    last_row = good.copy()
    last_row[3, 3, 0] = 0.5
    yield last_row, r"frames\[3\].*last row"
    huge = good.copy()
    huge[4, :3, 3] = 1e308
    yield huge, None  # finite but absurd: either an error or admissible pressures
    yield good[:4], r"frames: expected shape \(5, 4, 4\)"
    yield good.reshape(5, 16), "frames"
    yield "frames", "frames"


def test_bad_frames_raise_and_leave_state_unchanged(arm):
    ctl = puj.TaskSpaceController(config(task="pose", ki=0.5, kd=0.1))
    goal = reachable_target(arm)
    q = arm.rest_configuration()
    for _ in range(5):
        ctl.update(arm.forward(q), goal, 0.05)
        q = plant_q(ctl.torques)
    good = arm.forward(q)
    for bad, pattern in _bad_frames(good):
        before = state(ctl)
        if pattern is None:
            try:
                p = ctl.update(bad, goal, 0.05)
            except ValueError:
                assert_same_state(before, state(ctl))
            else:
                assert np.all(np.isfinite(p)) and np.all((p >= 0) & (p <= P_MAX))
                ctl.reset()
                for _ in range(5):
                    ctl.update(arm.forward(q), goal, 0.05)
            continue
        with pytest.raises(ValueError, match=pattern):
            ctl.update(bad, goal, 0.05)
        assert_same_state(before, state(ctl))
    ctl.update(good, goal, 0.05)  # still works


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"target": [np.nan, 0.0, 0.5]}, r"target\[0\] is not finite"),
        ({"target": np.zeros(4)}, r"target: expected shape \(3,\) or \(4, 4\)"),
        ({"target": np.eye(4) * 2}, "target"),
        ({"target": np.diag([1.01, 1.0, 1.0, 1.0])}, r"target\[0\].*orthonormal"),
        ({"target": np.diag([1.0, 1.0, 1.0, 1.5])}, r"target\[0\].*last row"),
        ({"dt": 0.0}, "dt"),
        ({"dt": -0.05}, "dt"),
        ({"dt": float("nan")}, "dt"),
        ({"dt": 5.0}, "dt"),
        ({"target_velocity": [0.0, 0.1]}, r"target_velocity: expected shape"),
        ({"target_velocity": [0.0, np.inf, 0.0]}, "target_velocity"),
    ],
)
def test_bad_arguments_raise_and_leave_state_unchanged(arm, kwargs, pattern):
    ctl = puj.TaskSpaceController()
    frames = arm.forward(arm.rest_configuration())
    ctl.update(frames, [0.05, 0.0, 0.58], 0.05)
    before = state(ctl)
    args = {"frames": frames, "target": [0.05, 0.0, 0.58], "dt": 0.05} | kwargs
    with pytest.raises(ValueError, match=pattern):
        ctl.update(**args)
    assert_same_state(before, state(ctl))


def test_random_hostile_frames_never_give_bad_pressures():
    rng = np.random.default_rng(5)
    ctl = puj.TaskSpaceController(config(task="pose", ki=0.5))
    target = np.eye(4)
    target[:3, 3] = [0.1, 0.1, 0.5]
    for _ in range(300):
        frames = np.tile(np.eye(4), (5, 1, 1))
        frames[:, :3, 3] = rng.normal(size=(5, 3)) * 10.0 ** rng.integers(-2, 300)
        if rng.random() < 0.3:
            frames[rng.integers(5), rng.integers(3), rng.integers(4)] = rng.choice(
                [np.nan, np.inf, -np.inf, 1e300]
            )
        before = state(ctl)
        try:
            p = ctl.update(frames, target, float(rng.uniform(1e-4, 1.0)))
        except ValueError:
            assert_same_state(before, state(ctl))
            continue
        assert np.all(np.isfinite(p)) and np.all((p >= 0) & (p <= P_MAX))
