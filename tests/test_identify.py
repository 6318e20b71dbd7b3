"""``puj identify``: the simulator fitted to synthetic recordings with known parameters.

The recordings are runs of an open-loop step program (``Runner.run_program``) on a simulated
rig whose Young's modulus, damping ratio and valve time constant differ from those of the
config the run (and so the recording) carries, with marker noise; the identification starts
from the recording's config and must find the rig's.
"""

from __future__ import annotations

import numpy as np
import pytest

import puj
from puj.identify import capture_rate, identify
from puj.io import Runner, SimulatedRig
from puj.recording import read

from conftest import puj_cli

# Sharp steps (the slew limit far above them), so that the valves' lag shows.
CFG = puj.Config.paper_arm().merged("[safety]\nmax_pressure_rate_pa_s = 1.0e8\n")


def steps(t: float, m: object, fresh: bool, q: object) -> np.ndarray | None:
    """1.5 s on, 1.5 s off, one segment after the other, for 12 s."""
    if t > 12.0:
        return None
    p = np.zeros((4, 4))
    k = int(t // 1.5)
    if k % 2 == 1:
        p[(k // 2) % 4] = puj.chambers_from_components(6e4 * (-1) ** (k // 2), 3e4, 2e4)
    return p


def record(path, e: float, zeta: float, tau: float, seed: int = 4):
    truth = CFG.merged(f"[material]\nyoungs_modulus_pa = {e}\n[sim]\ndamping_ratio = {zeta}\n")
    rig = SimulatedRig(truth, noise_m=0.2e-3, latency_s=0.01, valve_time_constant_s=tau, seed=seed)
    report = Runner(CFG, rig, rig, record=path).run_program(steps, 20.0)
    assert report.fault is None
    return read(path)


@pytest.mark.parametrize(
    ("e", "zeta", "tau"), [(1.15e6, 0.15, 0.08), (0.8e6, 0.06, 0.03)], ids=["stiffer", "softer"]
)
def test_identify_finds_the_rigs_parameters(tmp_path, e, zeta, tau):
    rec = record(tmp_path / "steps.mcap", e, zeta, tau)
    r = identify(rec, latency_s=0.01)
    error = r.params / np.array([e, zeta, tau]) - 1
    assert np.all(np.abs(error) < [0.02, 0.05, 0.05]), (r.params, error)
    assert np.all(r.stderr > 0) and np.all(r.stderr < 0.05 * r.params)
    assert r.residual_m < 0.5e-3  # the marker noise, not a model error
    # The fragment lays over the recording's config with the fitted values.
    cfg = CFG.merged(r.to_toml())
    assert abs(cfg.section("material")["youngs_modulus_pa"] / e - 1) < 0.02
    assert abs(cfg.section("sim")["damping_ratio"] / zeta - 1) < 0.05


def test_the_cli_writes_the_fragment_and_the_plot_and_names_bad_input(tmp_path):
    rec = tmp_path / "steps.mcap"
    record(rec, 1.15e6, 0.15, 0.08)
    out, png = tmp_path / "fitted.toml", tmp_path / "tip.png"
    r = puj_cli("identify", str(rec), "--out", str(out), "--plot", str(png), "--duration", "6")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "youngs_modulus_pa = " in r.stdout and "RMS position residual" in r.stdout
    assert "[material]" in out.read_text() and png.stat().st_size > 1000
    r = puj_cli("identify", str(tmp_path / "missing.mcap"))
    assert r.returncode == 2 and "missing.mcap" in r.stderr
    r = puj_cli("identify", str(rec), "--start", "100")
    assert r.returncode == 2 and "fresh, valid ticks" in r.stderr, r.stderr


@pytest.mark.parametrize(("hz", "rate"), [(0.0, 20.0), (120.0, 120.0)])
def test_a_sim_recording_says_how_often_it_was_captured(tmp_path, hz, rate):
    """Captures all at ticks: once per tick (the loop's 20 Hz); at 120 Hz, between them."""
    rig = SimulatedRig(CFG, noise_m=0.2e-3, latency_s=0.01, capture_hz=hz, seed=1)
    path = tmp_path / "rate.mcap"
    Runner(CFG, rig, rig, record=path).run_program(steps, 2.0)
    assert capture_rate(read(path)) == pytest.approx(rate)
