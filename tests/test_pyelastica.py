"""The simulator against PyElastica on the same rod (benches/peers_sim.py's set-up: a 0.2 m
cantilever under gravity, 50 elements): the settled tips agree, and both match the
small-deflection beam formula."""

import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import require

require("elastica")

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benches"))
import peers_sim as peer  # noqa: E402


@pytest.fixture(scope="module")
def settled():
    sim = peer.puj_sim()
    static = sim.solve_static(gravity=peer.GRAVITY)
    sim.set_loads(gravity=peer.GRAVITY)
    sim.step(2.0)
    elastica_tip = peer.elastica_run(1e-4, 2.0)[0]
    return static, sim.centerline()[-1], elastica_tip


def test_settled_tip_agrees_with_pyelastica(settled):
    static, puj_tip, elastica_tip = settled
    scale = np.linalg.norm(static.frames[-1][:3, 3] - [0.0, 0.0, peer.L])
    assert np.linalg.norm(puj_tip - elastica_tip) / scale < 0.03
    # Dynamics settle onto the shooting statics.
    assert np.linalg.norm(puj_tip - static.frames[-1][:3, 3]) / scale < 0.003


def test_small_deflection_matches_the_beam_formula():
    g = peer.GRAVITY / 100
    area = np.pi * peer.R**2
    ei = peer.E * np.pi * peer.R**4 / 4
    kga = 27.0 / 28.0 * peer.G * area
    q = peer.RHO * area * np.linalg.norm(g)
    analytic = q * peer.L**4 / (8 * ei) + q * peer.L**2 / (2 * kga)
    puj_tip = peer.puj_sim().solve_static(gravity=g).frames[-1][:3, 3]
    elastica_tip = peer.elastica_run(1e-4, 2.0, gravity=g)[0]
    assert abs(-puj_tip[0] - analytic) < 1e-3 * analytic
    assert abs(-elastica_tip[0] - analytic) < 1e-2 * analytic
