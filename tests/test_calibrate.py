"""``puj calibrate`` through the shared runner (``Runner.run_program``).

* The fit: exact synthetic responses give the stiffness exactly and a zero residual; noisy
  ones give it within a few of its standard errors; too small a response is refused naming the
  segment and the value.
* On the simulated rig (simulated time): a segment whose chambers do nothing is refused naming
  it; an untracked body is refused naming it (the supervisor vented).
* Against ``puj emulate`` of an arm 30 % stiffer than the controller's model (E = 1.3 MPa, the
  controller's config 1.0 MPa), with the emulator's marker noise and latency: the drivers'
  calibration finds K within 5 % of ``puj calibrate --sim`` on that arm's model, writes the
  fragment, the report and a readable recording, and leaves the registers at zero (pymodbus);
  ``puj identify`` on that recording finds the emulated arm's E within 5 %, its damping ratio
  and valve time constant within 15 %;
  a SIGINT in the middle vents, exits 130 and the recording stays readable.
"""

from __future__ import annotations

import signal
import subprocess
import time

import numpy as np
import pytest
import tomllib
from test_valves_check import emulate, registers_at_zero

import puj
from puj.calibration import Excitation, Refused, calibrate, check_determined, fit
from puj.identify import identify
from puj.io import Measurement, SimulatedRig
from puj.recording import read

from conftest import EMULATED_CONFIG, PUJ, puj_cli, require

CFG = puj.Config.paper_arm()


def _synthetic(k: np.ndarray, noise: float, rng: np.random.Generator):
    """Responses of segments with stiffness ``k`` (n, 3) to ±τ steps per segment."""
    n = k.shape[0]
    torques, used = [], []
    for s in range(n):
        for comp, tau in ((0, 10.0), (0, -10.0), (1, 10.0), (1, -10.0), (2, 800.0), (2, 1600.0)):
            t = np.zeros((n, 3))
            t[s, comp] = tau
            u = np.zeros((n, 3), dtype=bool)
            u[s, :2] = True
            u[s, 2] = comp == 2
            torques.append(t)
            used.append(u)
    torques, used = np.array(torques), np.array(used)
    rest = np.array([[0.01, -0.02, 0.3]] * n)
    xs = rest + torques / k + noise * rng.standard_normal(torques.shape)
    sems = np.full(torques.shape, noise)  # each settled mean's standard error: the noise
    return rest, xs, sems, torques, used


def test_fit_recovers_a_known_stiffness_with_honest_standard_errors(rng):
    k = np.array([[80.0, 75.0, 6.7e4], [60.0, 61.0, 6.6e4]])
    rest, xs, sems, torques, used = _synthetic(k, 0.0, rng)
    f = fit(rest, np.zeros_like(rest), xs, sems * 0, torques, used)
    np.testing.assert_allclose(f.stiffness, k, rtol=1e-12)
    np.testing.assert_allclose(f.residual, 0.0, atol=1e-15)
    np.testing.assert_array_equal(f.points, [[6, 6, 2], [6, 6, 2]])
    # With noise: each value within a few standard errors, about one on average (the noise
    # floor keeps the 2-point k_d's error from being a 1-degree-of-freedom guess).
    z = []
    for _ in range(200):
        rest, xs, sems, torques, used = _synthetic(k, 1e-4, rng)
        f = fit(rest, np.zeros_like(rest), xs, sems, torques, used)
        z.append((f.stiffness - k) / f.stderr)
    z = np.array(z)
    rms = np.sqrt(np.mean(z**2, axis=0))
    assert np.abs(z).max() < 5 and np.all((0.4 < rms) & (rms < 1.3)), rms


def test_too_small_a_response_is_refused_naming_the_segment(rng):
    k = np.array([[80.0, 75.0, 6.7e4], [60.0, 61.0, 6.6e4]])
    rest, xs, sems, torques, used = _synthetic(k, 1e-4, rng)
    xs[:, 1, 0] = rest[1, 0] + 1e-4 * rng.standard_normal(len(xs))  # segment 2's θ1 never moves
    f = fit(rest, np.zeros_like(rest), xs, sems, torques, used)
    with pytest.raises(Refused, match="segment 2 k_θ1") as e:
        check_determined(f)
    assert "segment 1" not in str(e.value)


class DeadSegment:
    """The rig's valves with every chamber of ``segment`` dead."""

    def __init__(self, rig: SimulatedRig, segment: int):
        self.rig, self.segment = rig, segment

    def write(self, p: np.ndarray) -> None:
        q = np.array(p, dtype=float)
        q[self.segment] = 0.0
        self.rig.write(q)

    def vent(self) -> None:
        self.rig.vent()


QUICK = Excitation(levels=(0.3,))


def test_a_segment_that_does_not_move_is_refused_naming_it():
    rig = SimulatedRig.for_sim_run(CFG)
    with pytest.raises(Refused, match="under-excited") as e:
        calibrate(CFG, rig, DeadSegment(rig, 2), rig, QUICK)
    msg = str(e.value)
    assert "segment 3 k_θ1" in msg and "segment 3 k_d" in msg
    assert "segment 1" not in msg and "segment 4" not in msg
    np.testing.assert_array_equal(rig.commanded, 0.0)  # vented


def test_an_untracked_body_is_refused_naming_it():
    rig = SimulatedRig.for_sim_run(CFG)

    class LosesSegment2:
        def read(self) -> Measurement | None:
            m = rig.read()
            if m is None or rig.now() < 20.0:
                return m
            return Measurement(m.stamp_s, m.frames, [True, True, False, True, True])

    with pytest.raises(Refused, match="segment 2's body not tracked"):
        calibrate(CFG, LosesSegment2(), rig, rig, QUICK)
    np.testing.assert_array_equal(rig.commanded, 0.0)


def stiffness_of(fragment) -> np.ndarray:
    return np.array(tomllib.loads(fragment.read_text())["controller"]["stiffness"])


STIFF = "[material]\nyoungs_modulus_pa = 1.3e6\n"


def test_drivers_calibration_of_a_stiffer_emulated_arm_matches_its_simulation(tmp_path, capsys):
    require("pymodbus")
    sim_model = tmp_path / "stiff_model.toml"
    sim_model.write_text(EMULATED_CONFIG.merged(STIFF).to_toml())
    out = puj_cli(
        "calibrate", "--sim", "--quick", "--config", str(sim_model),
        "--out", str(tmp_path / "k_sim.toml"),
    )  # fmt: skip
    assert out.returncode == 0, out.stdout + out.stderr
    k_sim = stiffness_of(tmp_path / "k_sim.toml")
    with emulate(tmp_path, STIFF) as (ports, cfg):
        rec = tmp_path / "calibration.mcap"
        t0 = time.monotonic()
        out = puj_cli(
            "calibrate", "--quick", "--config", str(cfg), "--out", str(tmp_path / "k.toml"),
            "--report", str(tmp_path / "report"), "--record", str(rec), timeout=600,
        )  # fmt: skip
        wall = time.monotonic() - t0
        assert out.returncode == 0, out.stdout + out.stderr
        assert registers_at_zero(ports)
    assert "valves: vented" in out.stdout and "22/22 rest: settled" in out.stdout
    k = stiffness_of(tmp_path / "k.toml")
    ratio = k / k_sim
    with capsys.disabled():
        print(f"\ndrivers / sim K (stiffer emulated arm, {wall:.0f} s):\n{np.round(ratio, 4)}")
    assert np.all(np.abs(ratio - 1) < 0.05), ratio
    # 30 % stiffer than the controller's model: its own K is that much above the model's.
    k_model = np.asarray(EMULATED_CONFIG.section("controller")["stiffness"])
    assert np.all(k[:, 2] / k_model[:, 2] > 1.25)
    r = read(rec)
    assert r.complete and len(r) > 100
    assert np.all(r.ticks["command"][-1] == 0)  # the last step: the rest
    assert np.isfinite(r.ticks["q_hat"][-10:]).all()
    assert (tmp_path / "report" / "calibration.png").stat().st_size > 1000
    assert "k_θ1" in (tmp_path / "report" / "calibration.md").read_text()
    # `puj identify` on the calibration's recording (its first 40 s: the steps of segments 1
    # and 2) finds the emulated arm: E = 1.3 MPa, ζ = 0.1, 50 ms valves.
    found = identify(r, latency_s=0.01, duration_s=40.0)
    error = found.params / np.array([1.3e6, 0.1, 0.05]) - 1
    with capsys.disabled():
        print(f"identify: {found.params}, errors {np.round(error, 4)}, {found.wall_s:.0f} s")
    assert np.all(np.abs(error) < [0.05, 0.15, 0.15]), (found.params, error)


def test_sigint_mid_calibration_vents_and_the_recording_stays_readable(tmp_path):
    require("pymodbus")
    with emulate(tmp_path, "") as (ports, cfg):
        rec = tmp_path / "cut.mcap"
        p = subprocess.Popen(
            [*PUJ, "calibrate", "--config", str(cfg), "--record", str(rec)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            assert p.stdout is not None
            for line in p.stdout:
                if line.startswith("calibrate: 3/"):
                    break
            p.send_signal(signal.SIGINT)
            stdout, stderr = p.communicate(timeout=30)
        finally:
            if p.poll() is None:
                p.kill()
                p.wait()
        assert p.returncode == 130, stdout + stderr
        assert "interrupted: the valves were vented" in stderr, stderr
        assert registers_at_zero(ports)
    # Readable, the steps under way when it stopped, the stop and its vent recorded last.
    r = read(rec)
    assert len(r) > 20 and np.any(r.ticks["command"] > 0)
    assert r.events[-1].cause == "stop requested (vented)", [e.cause for e in r.events]
