"""PCC against its closed form (Webster & Jones 2010) and the PUJ equivalence of Lemma 2.1."""

import numpy as np
import pytest

import puj

from conftest import rot_y, rot_z, vee

# The four out-of-plane segments of docs/math.md ("Lemma 2.1 and the twist it leaves"):
# (φ, ψ, length).
OUT_OF_PLANE = [(0.4, 0.9, 0.15), (-1.3, 0.7, 0.14), (2.2, 1.1, 0.16), (0.9, 0.5, 0.15)]


def closed_form(phi, psi, length):
    r = rot_z(phi) @ rot_y(psi) @ rot_z(-phi)
    rho = length / psi
    p = rho * np.array(
        [(1 - np.cos(psi)) * np.cos(phi), (1 - np.cos(psi)) * np.sin(phi), np.sin(psi)]
    )
    return r, p


def test_transform_is_the_closed_form(rng):
    for _ in range(200):
        phi, psi, length = (
            rng.uniform(-np.pi, np.pi),
            rng.uniform(0.05, 3.0),
            rng.uniform(0.05, 0.3),
        )
        t = puj.pcc.transform(phi, psi, length)
        r, p = closed_form(phi, psi, length)
        np.testing.assert_allclose(t[:3, :3], r, atol=1e-15)
        np.testing.assert_allclose(t[:3, 3], p, atol=1e-15)
        np.testing.assert_array_equal(t[3], [0, 0, 0, 1])


@pytest.mark.parametrize("psi", [0.0, 1e-12, 1e-8, 1e-5, 1e-3, 9.99e-3, 1.001e-2])
def test_small_bend_limit(psi):
    phi, length = 0.8, 0.2
    t = puj.pcc.transform(phi, psi, length)
    # Stable closed form: (1 − cos ψ)/ψ = 2 sin²(ψ/2)/ψ → ψ/2; sin ψ/ψ → 1.
    f = 2 * np.sin(psi / 2) ** 2 / psi if psi > 0 else 0.0
    g = np.sin(psi) / psi if psi > 0 else 1.0
    expect = length * np.array([f * np.cos(phi), f * np.sin(phi), g])
    np.testing.assert_allclose(t[:3, 3], expect, rtol=1e-13, atol=1e-18)
    assert np.isfinite(t).all()


def test_fit_inverts_transform(rng):
    for _ in range(500):
        phi, psi, length = rng.uniform(-3.1, 3.1), rng.uniform(0.01, 3.0), rng.uniform(0.05, 0.3)
        back = puj.pcc.from_transform(puj.pcc.transform(phi, psi, length))
        np.testing.assert_allclose(back, (phi, psi, length), atol=1e-12)
    # Straight: φ is undefined and reported as 0.
    assert puj.pcc.from_transform(puj.pcc.transform(1.0, 0.0, 0.1)) == pytest.approx((0, 0, 0.1))


def twist_deg(phi, psi):
    q = puj.pcc.to_puj(phi, psi, 0.15, "paper")
    r_puj = puj.segment_transform(q)[:3, :3]
    r_pcc = puj.pcc.transform(phi, psi, 0.15)[:3, :3]
    m = r_puj.T @ r_pcc
    return np.degrees(abs(np.arctan2(m[1, 0], m[0, 0])))


def test_paper_lemma_matches_position_and_tip_axis_but_not_twist(rng):
    for _ in range(300):
        phi, psi, length = rng.uniform(-3.1, 3.1), rng.uniform(0.01, 1.5), rng.uniform(0.05, 0.3)
        t_pcc = puj.pcc.transform(phi, psi, length)
        q = puj.pcc.to_puj(phi, psi, length, "paper")
        assert q[0] == q[3]
        np.testing.assert_allclose(q[0], length / psi * np.tan(psi / 2), rtol=1e-12)
        t_puj = puj.segment_transform(q, "paper")
        np.testing.assert_allclose(t_puj[:3, 3], t_pcc[:3, 3], atol=1e-14)
        np.testing.assert_allclose(t_puj[:3, 2], t_pcc[:3, 2], atol=1e-14)
    # The twist left about the tip axis (docs/math.md, "Lemma 2.1 and the twist it leaves").
    assert twist_deg(0.3, 0.5) == pytest.approx(2.0, abs=0.05)
    assert twist_deg(1.2, 1.0) == pytest.approx(14.5, abs=0.05)
    assert twist_deg(np.pi / 4, np.pi / 2) == pytest.approx(45.0, abs=1e-9)
    assert twist_deg(0.0, 0.8) < 1e-12 and twist_deg(np.pi / 2, 0.8) < 1e-12


def test_torsion_free_reproduces_the_whole_pcc_frame(rng):
    for _ in range(300):
        phi, psi, length = rng.uniform(-3.1, 3.1), rng.uniform(0.0, 2.5), rng.uniform(0.05, 0.3)
        q = puj.pcc.to_puj(phi, psi, length, "torsion_free")
        np.testing.assert_allclose(
            puj.segment_transform(q, "torsion_free"),
            puj.pcc.transform(phi, psi, length),
            atol=1e-14,
        )


def out_of_plane_tip_errors():
    pcc = puj.PccArm(segments=4)
    c = np.array(OUT_OF_PLANE).ravel()
    tip = pcc.forward(c)[-1]
    errors = {}
    for p in ("paper", "torsion_free"):
        arm = puj.Arm(segments=4, parametrization=p)
        q = np.concatenate([puj.pcc.to_puj(*s, parametrization=p) for s in OUT_OF_PLANE])
        errors[p] = np.linalg.norm(arm.tip(q)[:3, 3] - tip[:3, 3])
        # Fitting the PCC arm's frames gives the same configuration.
        np.testing.assert_allclose(arm.estimate(pcc.forward(c)), q, atol=1e-12)
    return errors


def test_out_of_plane_pcc_arm_torsion_free_exact_paper_off():
    e = out_of_plane_tip_errors()
    assert e["torsion_free"] < 1e-12
    # docs/math.md, "Lemma 2.1": the paper parametrization is 27 mm off at the tip (in README).
    assert e["paper"] == pytest.approx(0.027, abs=0.0015)


def test_pcc_arm_fit_and_jacobian(rng):
    pcc = puj.PccArm(segments=3)
    c = np.array([0.4, 0.9, 0.15, -1.3, 0.7, 0.14, 2.2, 1.1, 0.16])
    np.testing.assert_allclose(pcc.estimate(pcc.forward(c)), c, atol=1e-12)
    j = pcc.jacobian(c)
    assert j.shape == (6, 9)
    h = 1e-6
    r0 = pcc.forward(c)[-1][:3, :3]
    for k in range(9):
        d = np.zeros(9)
        d[k] = h
        tp, tm = pcc.forward(c + d)[-1], pcc.forward(c - d)[-1]
        np.testing.assert_allclose(j[:3, k], (tp[:3, 3] - tm[:3, 3]) / (2 * h), atol=1e-8)
        np.testing.assert_allclose(
            j[3:, k], vee((tp[:3, :3] - tm[:3, :3]) / (2 * h) @ r0.T), atol=1e-8
        )
