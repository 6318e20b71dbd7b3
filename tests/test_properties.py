"""Hypothesis property tests of the Python API (derandomized: a fixed seed per test), against
independent numpy formulas."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import puj

from conftest import rot_y, rot_z

FIXED = settings(derandomize=True, max_examples=300, deadline=None)

lengths = st.floats(0.01, 0.15)
bends = st.one_of(st.floats(0.06, 1.5), st.floats(-1.5, -0.06))
segments = st.tuples(lengths, bends, bends, lengths)


@FIXED
@given(st.lists(segments, min_size=1, max_size=6), st.sampled_from(["paper", "torsion_free"]))
def test_estimate_inverts_forward(segs, parametrization):
    arm = puj.Arm(segments=len(segs), parametrization=parametrization)
    q = np.array(segs, dtype=float).ravel()
    np.testing.assert_allclose(arm.estimate(arm.forward(q)), q, atol=1e-9)


@FIXED
@given(st.floats(-3.1, 3.1), st.floats(0.0, 3.0), st.floats(0.01, 0.5))
def test_pcc_transform_and_fit(phi, psi, length):
    t = puj.pcc.transform(phi, psi, length)
    r = rot_z(phi) @ rot_y(psi) @ rot_z(-phi)
    np.testing.assert_allclose(t[:3, :3], r, atol=1e-14)
    f = 2 * np.sin(psi / 2) ** 2 / psi if psi > 0 else 0.0
    g = np.sin(psi) / psi if psi > 0 else 1.0
    p = length * np.array([f * np.cos(phi), f * np.sin(phi), g])
    np.testing.assert_allclose(t[:3, 3], p, atol=1e-15)
    phi2, psi2, l2 = puj.pcc.from_transform(t)
    assert abs(psi2 - psi) < 1e-9 and abs(l2 - length) < 1e-12
    if psi > 1e-6:
        assert abs(np.angle(np.exp(1j * (phi2 - phi)))) < 1e-9


@FIXED
@given(st.lists(st.floats(-1.0, 1.0), min_size=6 * 8, max_size=6 * 8), st.floats(1e-3, 1e3))
def test_pinv_is_the_moore_penrose_inverse(entries, scale):
    j = np.array(entries).reshape(6, 8) * scale
    p = puj.pinv(j)
    np.testing.assert_allclose(
        p, np.linalg.pinv(j, rcond=8 * np.finfo(float).eps), atol=1e-9 * max(1.0, np.abs(p).max())
    )


@FIXED
@given(st.lists(st.floats(0.0, 2.5e5), min_size=3, max_size=3))
def test_controller_commands_stay_admissible(components):
    """Whatever the target, the first command keeps p1 + p4 = p2 + p3 and the limits."""
    ctl = puj.TaskSpaceController(puj.Config.paper_arm())
    arm = puj.Arm(puj.Config.paper_arm())
    frames = arm.forward(arm.rest_configuration() + np.tile([0, 0.2, -0.1, 0], 4))
    target = np.array(components) / 2.5e5 - 0.5
    for _ in range(3):
        p = ctl.update(frames, target, 0.05)
        assert np.isfinite(p).all()
        assert (p >= 0).all() and (p <= 2.5e5).all()
        np.testing.assert_allclose(p[:, 0] + p[:, 3], p[:, 1] + p[:, 2], atol=1e-6)
