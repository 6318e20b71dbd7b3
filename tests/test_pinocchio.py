"""puj's "paper" arm against Pinocchio on the equivalent PZ-RY-RX-PZ chain: forward kinematics
(every segment frame and the tip placement) and the analytic Jacobian against Pinocchio's
LOCAL_WORLD_ALIGNED frame Jacobian of the tip."""

import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import require

require("pinocchio")

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benches"))
import puj  # noqa: E402

from _pinocchio_chain import build_chain  # noqa: E402

TOL = 1e-12


def random_q(rng: np.random.Generator, segments: int) -> np.ndarray:
    """Both signs of both angles, large bends included, lengths from 0 to 0.15 m."""
    q = []
    for _ in range(segments):
        q += [rng.uniform(0.0, 0.15), *rng.uniform(-3.0, 3.0, 2), rng.uniform(0.0, 0.15)]
    return np.array(q)


@pytest.mark.parametrize("segments", [1, 4, 6])
def test_forward_kinematics_matches_pinocchio(rng, segments):
    arm = puj.Arm(segments=segments, parametrization="paper")
    chain = build_chain(segments)
    for _ in range(60):
        q = random_q(rng, segments)
        np.testing.assert_allclose(arm.forward(q), chain.joint_frames(q), rtol=0, atol=TOL)
        np.testing.assert_allclose(arm.tip(q), chain.tip_placement(q), rtol=0, atol=TOL)


@pytest.mark.parametrize("segments", [1, 4, 6])
def test_analytic_jacobian_matches_pinocchio_frame_jacobian(rng, segments):
    arm = puj.Arm(segments=segments, parametrization="paper")
    chain = build_chain(segments)
    for _ in range(60):
        q = random_q(rng, segments)
        np.testing.assert_allclose(arm.jacobian(q), chain.frame_jacobian(q), rtol=0, atol=TOL)


def test_straight_pose_matches_pinocchio():
    arm = puj.Arm(segments=4, parametrization="paper")
    chain = build_chain(4)
    q = arm.rest_configuration()
    np.testing.assert_allclose(arm.jacobian(q), chain.frame_jacobian(q), rtol=0, atol=TOL)
    np.testing.assert_allclose(arm.tip(q), chain.tip_placement(q), rtol=0, atol=TOL)


def test_batch_jacobian_matches_pinocchio(rng):
    arm = puj.Arm(segments=4, parametrization="paper")
    chain = build_chain(4)
    qs = np.array([random_q(rng, 4) for _ in range(50)])
    js = arm.jacobian(qs)
    for q, j in zip(qs, js, strict=True):
        np.testing.assert_allclose(j, chain.frame_jacobian(q), rtol=0, atol=TOL)


def random_twisted_q(rng: np.random.Generator, segments: int) -> np.ndarray:
    q = []
    for _ in range(segments):
        q += [*random_q(rng, 1), rng.uniform(-3.0, 3.0)]
    return np.array(q)


@pytest.mark.parametrize("segments", [1, 4])
def test_twist_model_matches_pinocchio_pz_ry_rx_pz_rz(rng, segments):
    arm = puj.Arm(segments=segments, parametrization="paper", twist=True)
    chain = build_chain(segments, twist=True)
    assert arm.dof == chain.nq == 5 * segments
    for _ in range(60):
        q = random_twisted_q(rng, segments)
        np.testing.assert_allclose(arm.forward(q), chain.joint_frames(q), rtol=0, atol=TOL)
        np.testing.assert_allclose(arm.jacobian(q), chain.frame_jacobian(q), rtol=0, atol=TOL)
    qs = np.array([random_twisted_q(rng, segments) for _ in range(20)])
    for q, j in zip(qs, arm.jacobian(qs), strict=True):
        np.testing.assert_allclose(j, chain.frame_jacobian(q), rtol=0, atol=TOL)
