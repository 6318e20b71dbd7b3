"""What the Python package takes from Rust instead of re-implementing it: the eq. (6) chamber
mapping and the configuration's values."""

import importlib
import math
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import puj

FIXED = settings(derandomize=True, max_examples=300, deadline=None)
PA = st.floats(-3e5, 3e5, allow_nan=False)


@FIXED
@given(PA, PA, PA)
def test_chambers_keep_the_constraint_and_invert(py, px, pz):
    p = puj.chambers_from_components(py, px, pz)
    assert p.shape == (4,) and p.dtype == np.float64
    p1, p2, p3, p4 = p
    # The paper's constraint p1 + p4 = p2 + p3, and the column/row/common-mode inverse.
    assert math.isclose(p1 + p4, p2 + p3, rel_tol=0, abs_tol=1e-9)
    assert math.isclose(((p1 + p3) - (p2 + p4)) / 2, py, abs_tol=1e-9)
    assert math.isclose(((p1 + p2) - (p3 + p4)) / 2, px, abs_tol=1e-9)
    assert math.isclose((p.sum() - 2 * abs(py) - 2 * abs(px)) / 4, pz, abs_tol=1e-9)
    # One-sided: one chamber carries exactly p_z, none less.
    assert math.isclose(p.min(), pz, abs_tol=1e-9)


def test_chambers_follow_the_layout():
    # p_y > 0 inflates the first column (p1, p3); p_x > 0 the first row (p1, p2).
    np.testing.assert_array_equal(puj.chambers_from_components(2.0, 0.0), [2, 0, 2, 0])
    np.testing.assert_array_equal(puj.chambers_from_components(-2.0, 0.0), [0, 2, 0, 2])
    np.testing.assert_array_equal(puj.chambers_from_components(0.0, 3.0), [3, 3, 0, 0])
    np.testing.assert_array_equal(puj.chambers_from_components(0.0, -3.0, 1.0), [1, 1, 4, 4])


def test_chambers_agree_with_the_controllers_torque_mapping():
    # The controller's inverse mapping (eq. 7 after the inverse of eq. 6) of these pressures gives
    # back τ proportional to the components: τ_y ∝ p_y, τ_x ∝ p_x, F_z ∝ p_z.
    ctl = puj.TaskSpaceController(puj.Config.paper_arm())
    base = ctl.torques_of(np.tile(puj.chambers_from_components(1e4, 0.0, 0.0), (4, 1)))[0]
    assert base[0] > 0 and base[1] == 0 and base[2] == 0
    tau = ctl.torques_of(np.tile(puj.chambers_from_components(2e4, -1e4, 5e3), (4, 1)))[0]
    np.testing.assert_allclose(tau[0], 2 * base[0], rtol=1e-12)


@pytest.mark.parametrize("name", ["p_y", "p_x", "p_z"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_chambers_reject_non_finite(name, bad):
    args = {"p_y": 0.0, "p_x": 0.0, "p_z": 0.0, name: bad}
    with pytest.raises(ValueError, match=name):
        puj.chambers_from_components(**args)


def test_config_getters_read_the_given_values():
    # Values given in TOML text, read back through the getters, not through to_toml().
    c = puj.Config.from_toml(
        "[arm]\nsegments = 3\n[actuation]\nmax_pressure_pa = 1.5e5\n"
        "[sim]\ngravity_m_s2 = [0.0, -9.81, 0.5]\n"
    )
    assert c.max_pressure_pa == 1.5e5
    assert c.gravity_m_s2 == (0.0, -9.81, 0.5)
    m = c.merged("[actuation]\nmax_pressure_pa = 3e5\n")
    assert m.max_pressure_pa == 3e5 and m.gravity_m_s2 == (0.0, -9.81, 0.5)
    # Defaults when the sections are absent: the paper arm's 2.5 bar, hanging along +z.
    d = puj.Config.from_toml("[arm]\nsegments = 2\n")
    assert d.max_pressure_pa == 2.5e5
    assert d.gravity_m_s2 == (0.0, 0.0, 9.81)


def test_config_sections_are_the_given_values_with_the_defaults():
    # A value given in the text, and a default the text leaves out, both in the section.
    c = puj.Config.from_toml('[arm]\nsegments = 3\n[controller]\nkp = 0.61\nmodel = "pcc"\n')
    ctl = c.section("controller")
    assert ctl["kp"] == 0.61 and ctl["model"] == "pcc"
    assert ctl["feedforward_notch_width"] == 0.2
    assert c.section("arm")["segments"] == 3
    # Every section as tomllib reads the whole configuration's text.
    tomllib = importlib.import_module("tomllib" if sys.version_info >= (3, 11) else "tomli")
    whole = tomllib.loads(c.to_toml())
    tables = [k for k, v in whole.items() if isinstance(v, dict)]
    assert "controller" in tables and "valves" in tables
    for name in tables:
        assert c.section(name) == whole[name], name
    with pytest.raises(ValueError, match=r'section "nope".*controller'):
        c.section("nope")
