"""Frames → q on the simulated arm: the gate-free default estimator is exact where Theorem 2.2
promises it (planar statics under gravity and load, the shipped configuration), the gated one is
not; the twist-aware model inverts its own forward kinematics; the regularized estimator is no
worse than the gate under marker noise."""

import numpy as np
import pytest

import puj
from puj.experiments import model_accuracy
from puj.sim import SoftArmSim

from conftest import CONFIGS, rot_z

CONFIG = CONFIGS / "paper_arm.toml"


def planar_loaded_frames(count: int, seed: int = 4) -> np.ndarray:
    """Static planar bends, p1 = p2 and p3 = p4 random in [0, 0.6·p_max] per segment, gravity
    and 500 g at the tip: (count, 5, 4, 4) frames."""
    cfg = puj.Config.load(CONFIG)
    sim = SoftArmSim(cfg)
    p_max = puj.TaskSpaceController(cfg).pressure_limits[1]
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        top, bottom = rng.uniform(0.0, 0.6 * p_max, (2, cfg.segments))
        p = np.stack([top, top, bottom, bottom], axis=1)
        state = sim.solve_static(p, tip_mass=0.5)
        assert state.converged, state.residual
        out.append(state.frames)
    return np.array(out)


@pytest.fixture(scope="module")
def planar_frames():
    return planar_loaded_frames(12)


def bends(frames: np.ndarray) -> np.ndarray:
    """Angle between every segment's base and tip axes, (S, n)."""
    rel = np.linalg.inv(frames[:, :-1]) @ frames[:, 1:]
    return np.arccos(np.clip(rel[..., 2, 2], -1.0, 1.0))


def tip_miss(arm: puj.Arm, frames: np.ndarray, q: np.ndarray) -> np.ndarray:
    tips = frames[:, 0] @ arm.tip(q)
    return np.linalg.norm(tips[:, :3, 3] - frames[:, -1, :3, 3], axis=-1)


def test_default_estimator_is_exact_on_loaded_planar_statics(planar_frames):
    arm = puj.Arm(CONFIG)
    q, d = arm.estimate(planar_frames, return_diagnostics=True)
    miss = tip_miss(arm, planar_frames, q)
    assert miss.max() <= 1e-9, miss
    assert np.all(d["position_residual_m"] < 1e-10)
    # The same frames through the gate: segments bent by less than ε = 0.05 rad are forced to
    # d1 = d2 and the tip misses by millimetres.
    assert (bends(planar_frames) < 0.05).any(), "the family must contain bends below the gate"
    gated = tip_miss(arm, planar_frames, arm.estimate(planar_frames, "robust"))
    assert gated.max() > 1e-4, gated


def test_twist_model_is_exact_on_its_own_forward_kinematics(rng):
    for parametrization in ("paper", "torsion_free"):
        arm = puj.Arm(segments=4, parametrization=parametrization, twist=True)
        assert arm.dof == 20 and arm.twist
        qs = []
        for _ in range(200):
            q = []
            for _ in range(4):
                bend = rng.uniform(0.0, 1.2) * rng.choice([-1, 1], 2)
                q += [rng.uniform(0.01, 0.15), *bend, rng.uniform(0.01, 0.15), rng.uniform(-3, 3)]
            qs.append(q)
        qs = np.array(qs)
        frames = arm.forward(qs)
        world = puj.segment_transform([0.3, 0.7, -1.1, 0.2])
        q_hat = arm.estimate(world @ frames)
        np.testing.assert_allclose(q_hat, qs, rtol=0, atol=1e-9)
        miss = np.linalg.norm(arm.tip(q_hat)[:, :3, 3] - frames[:, -1, :3, 3], axis=-1)
        assert miss.max() <= 1e-9
        # The four-variable model cannot: the twist turns every later segment.
        flat = puj.Arm(segments=4, parametrization=parametrization)
        q4 = flat.estimate(world @ frames)
        miss4 = np.linalg.norm(flat.tip(q4)[:, :3, 3] - frames[:, -1, :3, 3], axis=-1)
        assert miss4.max() > 1e-2


def test_twist_jacobian_matches_finite_differences(rng):
    for parametrization in ("paper", "torsion_free"):
        arm = puj.Arm(segments=3, parametrization=parametrization, twist=True)
        q = np.array([0.06, 0.4, -0.3, 0.08, 0.7, 0.05, -0.9, 0.2, 0.07, -1.2,
                      0.07, 0.1, 1.1, 0.06, 2.0])  # fmt: skip
        j = arm.jacobian(q)
        assert j.shape == (6, 15)
        np.testing.assert_allclose(arm.jacobian(q, "finite_difference", step=1e-7), j, atol=1e-5)


def test_segment_transform_takes_the_twist():
    t4 = puj.segment_transform([0.05, 0.3, -0.2, 0.07])
    t5 = puj.segment_transform([0.05, 0.3, -0.2, 0.07, 0.4])
    np.testing.assert_allclose(t5[:3, :3], t4[:3, :3] @ rot_z(0.4), atol=1e-15)
    np.testing.assert_allclose(t5[:3, 3], t4[:3, 3], atol=1e-15)


def test_position_noise_is_validated():
    arm = puj.Arm(segments=2)
    frames = arm.forward(arm.rest_configuration())
    with pytest.raises(ValueError, match=r"position_noise_m = -1 must lie in \[0, 1\]"):
        arm.estimate(frames, position_noise_m=-1.0)
    with pytest.raises(ValueError, match=r"estimation.position_noise_m = NaN must lie in \[0, 1\]"):
        puj.Config.from_toml("[arm]\nsegments = 2\n[estimation]\nposition_noise_m = nan\n")


def test_regularized_is_no_worse_than_the_gate_under_noise(planar_frames):
    settings = model_accuracy.Settings.for_run(quick=True)
    rows = model_accuracy.noise_sweep(puj.Config.paper_arm(), planar_frames, settings)
    assert [r["marker_noise_m"] for r in rows] == [0.1e-3, 2e-3]
    for r in rows:
        # The tip error against the true tip, every sample of every seed.
        assert r["regularized_rmse_m"] <= r["gated_rmse_m"], r


def test_twisted_controller_fits_the_twist():
    cfg = puj.Config.paper_arm()
    twisted = puj.Arm(cfg, twist=True)
    q = twisted.rest_configuration()
    q[1::5] = [0.2, -0.1, 0.15, 0.1]
    q[4::5] = [0.3, -0.2, 0.25, 0.1]
    frames = twisted.forward(q)
    target = frames[-1, :3, 3] + [0.01, 0.0, 0.0]
    out = {}
    for twist in (False, True):
        ctl = puj.TaskSpaceController(cfg, twist=twist)
        out[twist] = ctl.update(frames, target=target, dt=0.05)
        assert np.all(np.isfinite(out[twist]))
    # Same law, other Jacobian columns: the commands differ.
    assert np.abs(out[True] - out[False]).max() > 1.0
