"""PUJ forward kinematics, estimation and Jacobians against the paper's formulas and finite
differences."""

import numpy as np
import pytest

import puj

from conftest import homogeneous, random_pose, rot_x, rot_y, vee


def eq2(d1, t1, t2, d2):
    """The matrix printed as eq. (2) of the paper."""
    c1, s1, c2, s2 = np.cos(t1), np.sin(t1), np.cos(t2), np.sin(t2)
    return np.array(
        [
            [c1, s1 * s2, s1 * c2, d2 * s1 * c2],
            [0, c2, -s2, -d2 * s2],
            [-s1, c1 * s2, c1 * c2, d1 + d2 * c1 * c2],
            [0, 0, 0, 1],
        ]
    )


def test_segment_transform_is_eq2_entry_by_entry(rng):
    for _ in range(200):
        qi = np.concatenate([[rng.uniform(0, 0.2)], rng.uniform(-3, 3, 2), [rng.uniform(0, 0.2)]])
        np.testing.assert_allclose(puj.segment_transform(qi), eq2(*qi), rtol=0, atol=1e-15)


def test_arm_forward_is_the_product_of_eq2(rng):
    arm = puj.Arm(segments=4)
    q = rng.uniform(-1, 1, 16)
    frames = arm.forward(q)
    assert frames.shape == (5, 4, 4) and frames.dtype == np.float64
    expect = np.eye(4)
    np.testing.assert_array_equal(frames[0], expect)
    for i in range(4):
        expect = expect @ eq2(*q[4 * i : 4 * i + 4])
        np.testing.assert_allclose(frames[i + 1], expect, atol=1e-14)
    np.testing.assert_allclose(arm.tip(q), expect, atol=1e-14)


def test_torsion_free_planar_bends_are_ry_and_rx(rng):
    for a in rng.uniform(-2.5, 2.5, 50):
        ty = puj.segment_transform([0.04, a, 0.0, 0.06], "torsion_free")
        np.testing.assert_allclose(ty[:3, :3], rot_y(a), atol=1e-15)
        np.testing.assert_allclose(ty[:3, 3], [0, 0, 0.04] + 0.06 * rot_y(a)[:, 2], atol=1e-15)
        tx = puj.segment_transform([0.04, 0.0, a, 0.06], "torsion_free")
        np.testing.assert_allclose(tx[:3, :3], rot_x(a), atol=1e-15)
        # Planar bends are identical in both parametrizations.
        np.testing.assert_allclose(ty, puj.segment_transform([0.04, a, 0.0, 0.06]), atol=1e-15)


def test_torsion_free_is_a_rotation_about_an_in_plane_axis(rng):
    for _ in range(50):
        t1, t2 = rng.uniform(-1.5, 1.5, 2)
        r = puj.segment_transform([0.05, t1, t2, 0.05], "torsion_free")[:3, :3]
        axis = np.array([t2, t1, 0.0]) / np.hypot(t1, t2)
        # Rodrigues with angle |(θ1, θ2)| about the in-plane axis.
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        a = np.hypot(t1, t2)
        np.testing.assert_allclose(
            r, np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * k @ k, atol=1e-14
        )


def random_configurations(rng, count, segments):
    """Seeded configurations: both signs of both angles, each |θ| in [0.06, 1.5] rad (bends
    above the ε = 0.05 gate), a quarter of the segments planar, lengths 1–15 cm."""
    q = np.empty((count, segments, 4))
    mag = rng.uniform(0.06, 1.5, size=(count, segments, 2))
    sign = rng.choice([-1.0, 1.0], size=(count, segments, 2))
    ang = mag * sign
    planar = rng.uniform(size=(count, segments)) < 0.25
    which = rng.integers(0, 2, size=(count, segments))
    ang[planar & (which == 0), 0] = 0.0
    ang[planar & (which == 1), 1] = 0.0
    q[..., 0] = rng.uniform(0.01, 0.15, size=(count, segments))
    q[..., 3] = rng.uniform(0.01, 0.15, size=(count, segments))
    q[..., 1:3] = ang
    return q.reshape(count, 4 * segments)


@pytest.mark.parametrize("parametrization", ["paper", "torsion_free"])
def test_estimate_inverts_forward_on_10000_configurations(rng, parametrization):
    arm = puj.Arm(segments=4, parametrization=parametrization)
    q = random_configurations(rng, 10_000, 4)
    frames = arm.forward(q)
    # Place every arm anywhere in a world frame.
    world = np.stack([random_pose(rng) for _ in range(len(q))])
    measured = np.einsum("bij,bkjl->bkil", world, frames)
    methods = ["robust", "paper"] if parametrization == "paper" else ["robust"]
    for method in methods:
        est, diag = arm.estimate(measured, method, return_diagnostics=True)
        err = np.abs(est - q).max(axis=1)
        worst = int(err.argmax())
        assert err[worst] < 1e-9, f"{method}: worst q {q[worst]} -> {est[worst]}"
        assert diag["position_residual_m"].max() < 1e-9
        assert np.abs(diag["twist_rad"]).max() < 1e-9


@pytest.mark.parametrize(
    ("parametrization", "method"),
    [("paper", "robust"), ("paper", "paper"), ("torsion_free", "robust")],
)
def test_straight_segments_give_equal_lengths(parametrization, method):
    arm = puj.Arm(segments=3, parametrization=parametrization)
    q = np.array([0.05, 0, 0, 0.05, 0.07, 0.02, -0.01, 0.09, 0.1, 0.0, 0.0, 0.02])
    est = arm.estimate(arm.forward(q), method)
    for i in (0, 2):  # straight and almost straight (below ε) segments
        assert est[4 * i] == est[4 * i + 3]
    # A straight segment of total length 0.12 m splits 0.06 / 0.06.
    assert est[8] == pytest.approx(0.06, abs=1e-15)


def test_paper_gates_use_magnitudes():
    """Two negative angles fall into the 'straight' case of eq. (3) as printed."""
    arm = puj.Arm(segments=1)
    q = np.array([0.04, -0.5, -0.3, 0.09])
    np.testing.assert_allclose(arm.estimate(arm.forward(q), "paper"), q, atol=1e-12)


def tip_central_differences(arm, q, h=1e-6):
    j = np.zeros((6, len(q)))
    t0 = arm.tip(q)
    for k in range(len(q)):
        dq = np.zeros(len(q))
        dq[k] = h
        tp, tm = arm.tip(q + dq), arm.tip(q - dq)
        j[:3, k] = (tp[:3, 3] - tm[:3, 3]) / (2 * h)
        j[3:, k] = vee((tp[:3, :3] - tm[:3, :3]) / (2 * h) @ t0[:3, :3].T)
    return j


@pytest.mark.parametrize("parametrization", ["paper", "torsion_free"])
def test_analytic_jacobian_matches_central_differences(rng, parametrization):
    arm = puj.Arm(segments=4, parametrization=parametrization)
    for q in random_configurations(rng, 30, 4):
        np.testing.assert_allclose(
            arm.jacobian(q), tip_central_differences(arm, q), rtol=0, atol=1e-8
        )
    # Including the straight, singular pose.
    q0 = arm.rest_configuration()
    np.testing.assert_allclose(arm.jacobian(q0), tip_central_differences(arm, q0), atol=1e-8)


@pytest.mark.parametrize("parametrization", ["paper", "torsion_free"])
def test_paper_finite_difference_jacobian_agrees(rng, parametrization):
    arm = puj.Arm(segments=4, parametrization=parametrization)
    q = random_configurations(rng, 1, 4)[0]
    fd = arm.jacobian(q, "finite_difference", step=1e-7)
    np.testing.assert_allclose(fd, arm.jacobian(q), atol=2e-6)


def test_batch_equals_single(rng):
    arm = puj.Arm(segments=4, parametrization="torsion_free")
    q = random_configurations(rng, 7, 4)
    np.testing.assert_array_equal(arm.forward(q)[3], arm.forward(q[3]))
    np.testing.assert_array_equal(arm.tip(q)[5], arm.tip(q[5]))
    np.testing.assert_array_equal(arm.jacobian(q)[2], arm.jacobian(q[2]))
    f = arm.forward(q)
    np.testing.assert_array_equal(arm.estimate(f)[4], arm.estimate(f[4]))


def test_straight_pose_is_singular_and_damped_pinv_is_finite():
    arm = puj.Arm(segments=4)
    q0 = arm.rest_configuration()
    j = arm.jacobian(q0)
    # d1 and d2 of each segment move the tip identically; no joint turns about z.
    np.testing.assert_array_equal(j[:, 0], j[:, 3])
    assert np.linalg.matrix_rank(j) < 6
    jp = arm.jacobian_pinv(q0)
    assert jp.shape == (16, 6) and np.isfinite(jp).all()
    # Away from the singularity the damping vanishes: the DLS inverse is Moore–Penrose.
    q = q0 + np.tile([0.0, 0.6, -0.4, 0.0], 4)
    np.testing.assert_allclose(arm.jacobian_pinv(q), np.linalg.pinv(arm.jacobian(q)), atol=1e-9)


def test_world_frame_placement_does_not_change_q(rng):
    arm = puj.Arm(segments=2)
    q = np.array([0.05, 0.3, -0.2, 0.06, 0.04, -0.7, 0.5, 0.08])
    f = arm.forward(q)
    w = random_pose(rng)
    np.testing.assert_allclose(arm.estimate(w @ f), q, atol=1e-12)
    np.testing.assert_allclose(homogeneous(np.eye(3), [0, 0, 0]), f[0])
