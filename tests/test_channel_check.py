"""The channel check's measurement (``puj.channel_check``) and the settling it is made of
(``puj.settle``), on the simulated rig in simulated time.

* The model's expected bend of one chamber is eq. (7)'s torque over the stiffness, by hand.
* ``classify`` names the segment and the chamber a measured bend points to, or none.
* ``corrected_channels`` inverts a miswiring and fills the one dead chamber.
* Through a miswired sink on the simulated rig, the check finds a channel swapped between
  segments, crossed tubes and a dead valve, and the corrected map is the wiring.
* A settled hold (through the runner) measures the arm's rest under the pattern (its mean over
  many seconds later), not an oscillation averaged over a period; an arm that never settles and
  an untracked body are errors naming what happened.
"""

from __future__ import annotations

import numpy as np
import pytest

import puj
from puj import channel_check as cc
from puj.io import SimulatedRig
from puj.settle import NotSettled, Settling, Step, Untracked, coords, run_steps

CFG = puj.Config.paper_arm()
K = np.asarray(CFG.section("controller")["stiffness"])


def test_expected_bend_is_the_chambers_torque_over_the_stiffness():
    e = cc.expected_bends(CFG, 1.0e5)
    # Chamber 1 of segment 1: both bending torques s·l·p = 5e-3 m² · 25 mm · 1e5 Pa = 12.5 N·m.
    np.testing.assert_allclose(e[0, 0], [12.5 / K[0, 0], 12.5 / K[0, 1]], rtol=1e-9)
    # The four chambers bend along four diagonals, 90° apart.
    d = e[2] / np.linalg.norm(e[2], axis=1, keepdims=True)
    g = d @ d.T
    np.testing.assert_allclose(np.abs(g[~np.eye(4, dtype=bool)]).max(), 1.0, atol=1e-9)
    assert sorted(np.round(np.degrees(np.arctan2(d[:, 1], d[:, 0]))).tolist()) == [
        -135,
        -45,
        45,
        135,
    ]


def test_classify_names_segment_and_chamber_or_none():
    e = cc.expected_bends(CFG, 1.0e5)
    n = CFG.segments

    def bend(seg: int, vec: np.ndarray) -> np.ndarray:
        b = np.full((n, 2), 1e-3)  # some noise and coupling on every segment
        b[seg] = vec
        return b

    assert cc.classify(1, 2, 6, bend(1, 1.2 * e[1, 2]), e).verdict == cc.OK
    f = cc.classify(1, 2, 6, bend(3, 0.9 * e[3, 2]), e)
    assert (f.verdict, f.moved) == (cc.WRONG_SEGMENT, (3, 2))
    f = cc.classify(1, 2, 6, bend(1, e[1, 1]), e)
    assert (f.verdict, f.moved) == (cc.WRONG_DIRECTION, (1, 1))
    f = cc.classify(1, 2, 6, bend(1, 0.1 * e[1, 2]), e)
    assert (f.verdict, f.moved) == (cc.DEAD, None)
    assert "DEAD" in f.describe() and "channel 6" in f.describe()


def _finding(s: int, c: int, ch: int, moved: tuple[int, int] | None) -> cc.Finding:
    return cc.Finding(s, c, ch, moved, np.zeros((2, 2)), np.ones(2))


def test_corrected_channels_invert_the_wiring_and_fill_the_one_dead_chamber():
    channels = [[0, 1, 2, 3], [4, 5, 6, 7]]
    wiring = [[4, 1, 3, 2], [0, 5, 6, 7]]  # physical chamber → the channel that drives it
    dead = (1, 2)
    drives = {ch: (s, c) for s, row in enumerate(wiring) for c, ch in enumerate(row)}
    findings = [
        _finding(s, c, ch, None if drives[ch] == dead else drives[ch])
        for s, row in enumerate(channels)
        for c, ch in enumerate(row)
    ]
    fixed, notes = cc.corrected_channels(channels, findings)
    assert fixed == wiring
    assert len(notes) == 1 and "channel 6 moved nothing" in notes[0]
    # Two dead channels: nothing to infer, both named.
    findings[0] = _finding(0, 0, 0, None)
    fixed, notes = cc.corrected_channels(channels, findings)
    assert "channels that moved nothing: 0, 6" in notes
    assert cc.toml_channels(wiring) == "channels = [[4, 1, 3, 2], [0, 5, 6, 7]]"


class Miswired:
    """The rig's valves behind a wiring: physical chamber (s, c) gets the command of channel
    ``wiring[s][c]`` of the default map (4 s + c); ``dead`` chambers get nothing."""

    def __init__(self, rig: SimulatedRig, wiring: list[list[int]], dead: set[tuple[int, int]]):
        self.rig, self.wiring, self.dead = rig, wiring, dead

    def write(self, p: np.ndarray) -> None:
        flat = np.asarray(p).ravel()
        q = np.array([[flat[ch] for ch in row] for row in self.wiring])
        for s, c in self.dead:
            q[s, c] = 0.0
        self.rig.write(q)

    def vent(self) -> None:
        self.rig.vent()


def test_check_on_a_miswired_simulated_arm_finds_each_fault():
    rig = SimulatedRig.for_sim_run(CFG)
    wiring = [[8, 1, 2, 3], [4, 5, 6, 7], [0, 9, 10, 11], [14, 13, 12, 15]]
    sink = Miswired(rig, wiring, {(1, 1)})
    cells = [(0, 0), (2, 0), (3, 0), (3, 2), (1, 1), (1, 0)]
    lines: list[str] = []
    steps: list[str] = []
    found = cc.check(
        CFG, rig, sink, 1.0e5, cells, clock=rig, report=lines.append, progress=steps.append
    )
    by = {(f.segment, f.chamber): f for f in found}
    assert by[0, 0].verdict == cc.WRONG_SEGMENT and by[0, 0].moved == (2, 0)
    assert by[2, 0].verdict == cc.WRONG_SEGMENT and by[2, 0].moved == (0, 0)
    assert by[3, 0].verdict == cc.WRONG_DIRECTION and by[3, 0].moved == (3, 2)
    assert by[3, 2].verdict == cc.WRONG_DIRECTION and by[3, 2].moved == (3, 0)
    assert by[1, 1].verdict == cc.DEAD
    assert by[1, 0].verdict == cc.OK
    # The measured bend is the model's within its gravity and geometry (±50 %).
    assert all(0.5 < f.ratio < 1.5 for f in found if f.moved is not None)
    fixed, _ = cc.corrected_channels(cc.channel_map(CFG), found)
    assert fixed == wiring
    assert len(lines) == len(cells) and len(steps) == 2 * len(cells) + 1
    # Vented at 0 Pa after the last: the rig holds nothing.
    np.testing.assert_array_equal(rig.commanded, np.zeros((4, 4)))


def test_a_settled_hold_measures_the_rest_not_an_oscillation():
    p = np.zeros((4, 4))
    p[0, 0] = 1.5e5
    rig = SimulatedRig.for_sim_run(CFG)
    (held,), _ = run_steps(CFG, rig, rig, [Step(p, "one chamber")], clock=rig)
    assert 0.5 < held.settle_s < 15.0, held.settle_s  # ζ = 0.1: the arm rings for seconds
    # The rest under the pattern: another rig's mean over 5 s after 15 s.
    other, arm = SimulatedRig.for_sim_run(CFG, seed=1), puj.Arm(CFG)
    other.write(p)
    later = []
    for k in range(1, 2401):
        other.wait_until(k / 120)
        m = other.read()
        if m is not None and k > 1800:
            later.append(coords(arm.estimate(m.frames), 4))
    rest = np.mean(later, axis=0)
    assert np.abs(held.coords[:, :2] - rest[:, :2]).max() < 3e-3
    assert np.abs(held.coords[:, 2] - rest[:, 2]).max() < 5e-4


def test_an_arm_that_does_not_settle_and_an_untracked_body_are_errors():
    rig = SimulatedRig.for_sim_run(CFG)
    tight = Settling(tolerance_rad=1e-9, tolerance_m=1e-12, timeout_s=3.0)
    rest = [Step(np.zeros((4, 4)), "the rest")]
    with pytest.raises(NotSettled, match="the rest did not settle within 3 s"):
        run_steps(CFG, rig, rig, rest, clock=rig, settling=tight)
    np.testing.assert_array_equal(rig.commanded, 0.0)

    class Untracking:
        def read(self) -> puj.io.Measurement | None:
            m = rig.read()
            if m is None:
                return None
            valid = np.ones(5, dtype=bool)
            valid[2] = False
            return puj.io.Measurement(m.stamp_s, m.frames, valid.tolist())

    with pytest.raises(Untracked, match="segment 2's body not tracked") as e:
        run_steps(CFG, Untracking(), rig, rest, clock=rig)
    assert e.value.bodies == [2]
    with pytest.raises(ValueError, match="window_s"):
        Settling(window_s=0.0)
