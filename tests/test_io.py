"""The shared Rust loop from Python: runner, supervisor rules, Python devices, the CLI."""

from __future__ import annotations

import subprocess
import time

import numpy as np
import pytest

import puj
from puj.io import Measurement, Runner, SimulatedRig

from conftest import long_sim_run, puj_cli, reachable_target

CFG = puj.Config.paper_arm()
PERIOD = 1.0 / puj.TaskSpaceController(CFG).rate_hz


class StoppingSource:
    """The rig's measurements until ``stop_after_s``, then nothing new."""

    def __init__(self, rig: SimulatedRig, stop_after_s: float, nan_after_s: float = np.inf):
        self.rig, self.stop_after_s, self.nan_after_s = rig, stop_after_s, nan_after_s

    def read(self) -> Measurement | None:
        m = self.rig.read()
        if m is None or self.rig.now() > self.stop_after_s + 1e-9:
            return None
        if self.rig.now() > self.nan_after_s + 1e-9:
            frames = m.frames
            frames[2, 0, 3] = np.nan
            return Measurement(m.stamp_s, frames, seq=m.seq)
        return m


class FlakySink:
    """Forwards to the rig; raises on the ``fail_at``-th write; counts vents."""

    def __init__(self, rig: SimulatedRig, fail_at: int):
        self.rig, self.fail_at, self.writes, self.vents = rig, fail_at, 0, 0

    def write(self, p: np.ndarray) -> None:
        self.writes += 1
        if self.writes >= self.fail_at:
            raise ConnectionError("valve terminal went away")
        self.rig.write(p)

    def vent(self) -> None:
        self.vents += 1
        self.rig.vent()


def test_runner_converges_on_the_simulated_rig():
    rig = SimulatedRig(CFG, noise_m=0.2e-3, latency_s=0.01, seed=2)
    goal = reachable_target([6.0e4, 1.0e4, 7.0e4, 0.0], CFG)
    report = Runner(CFG, rig, rig).run(goal, 8.0)
    assert report.ticks == 160 and report.overruns == 0
    assert report.final_true_error_m < 2e-3
    assert report.final_state == "stopped"
    assert np.all(rig.commanded == 0.0), "vented at the end"
    tr = report.trace
    assert tr["pressures_pa"].shape == (160, 4, 4) and tr["true_tip_m"].shape == (160, 3)
    assert np.all(np.isfinite(tr["pressures_pa"]))
    assert np.all(tr["pressures_pa"] >= 0) and np.all(tr["pressures_pa"] <= 2.5e5)
    # Every stage timed, the estimate on its own between check and update.
    stages = ["read", "check", "estimate", "update", "limit", "write", "record"]
    assert list(report.stages) == stages
    assert all(report.stages[s]["max_ns"] > 0 for s in stages)


def test_python_source_that_stops_holds_then_vents_within_hold_s_plus_two_periods():
    rig = SimulatedRig(CFG)
    source = StoppingSource(rig, stop_after_s=1.0)
    report = Runner(CFG, source, rig, clock=rig).run(np.array([0.02, 0.0, 0.6]), 3.0)
    assert [e["to"] for e in report.events] == ["hold", "fault"]
    first_missing = 1.0 + PERIOD
    vent = report.events[1]["time_s"]
    assert vent - first_missing <= 0.25 + 2 * PERIOD + 1e-9
    assert "stale" in report.fault
    assert np.all(rig.commanded == 0.0)


def test_nan_frames_vent():
    rig = SimulatedRig(CFG)
    source = StoppingSource(rig, stop_after_s=np.inf, nan_after_s=0.5)
    report = Runner(CFG, source, rig, clock=rig).run(np.array([0.02, 0.0, 0.6]), 2.0)
    assert report.final_state == "fault"
    assert "frames[2]" in report.fault and "source" in report.fault, report.fault
    assert np.all(rig.commanded == 0.0)


def test_a_sink_that_raises_vents_with_a_clear_message():
    rig = SimulatedRig(CFG)
    sink = FlakySink(rig, fail_at=5)
    report = Runner(CFG, rig, sink, clock=rig).run(np.array([0.03, 0.0, 0.6]), 2.0)
    assert report.final_state == "fault"
    assert "ConnectionError" in report.fault and "valve terminal went away" in report.fault
    assert sink.vents >= 1 and np.all(rig.commanded == 0.0)


def test_devices_without_the_methods_are_rejected_by_name():
    rig = SimulatedRig(CFG)
    with pytest.raises(TypeError, match=r"sink: object has no write\(\) method"):
        Runner(CFG, rig, object())
    with pytest.raises(ValueError, match="duration_s"):
        Runner(CFG, rig, rig).run(np.zeros(3), float("nan"))


def test_the_wait_mode_reaches_the_runner_and_a_bad_one_is_named():
    # Paced: the simulated arm on wall time, waiting as `wait` says; every mode reaches every
    # deadline, so each run has its ticks.
    for mode in ["sleep", "hybrid:50", "spin", None]:
        rig = SimulatedRig(CFG)
        report = Runner(CFG, rig, rig, pace=True, wait=mode).run(np.array([0.0, 0.0, 0.6]), 0.2)
        assert report.ticks == 4 and report.overruns == 0, mode
    for bad in ["warm", "hybrid:-1", ""]:
        with pytest.raises(ValueError, match=r"wait: .*expected sleep, spin, hybrid or hybrid:US"):
            Runner(CFG, SimulatedRig(CFG), SimulatedRig(CFG), wait=bad)
    r = puj_cli("run", "--sim", "--pace", "--target", "0,0,0.6", "--wait", "warm", timeout=60)
    assert r.returncode == 2 and '"warm": expected sleep, spin' in r.stderr, r.stderr
    assert "Traceback" not in r.stderr


def test_trajectory_reference_and_bad_csv(tmp_path):
    rig = SimulatedRig(CFG)
    csv = tmp_path / "t.csv"
    csv.write_text("t,x,y,z\n0,0,0,0.6\n2,0.03,0,0.6\n")
    report = Runner(CFG, rig, rig).run(puj.io.Trajectory.load(csv), 2.0)
    assert np.allclose(report.trace["target_m"][-1], [0.03 * 1.95 / 2, 0, 0.6])
    csv.write_text("t,x,y,z\n0,0,0,0.6\n1,0,zero,0.6\n")
    with pytest.raises(ValueError, match="line 3: column 3"):
        puj.io.Trajectory.load(csv)


def test_puj_run_sim_converges_and_prints_the_summary():
    goal = reachable_target([6.0e4, 1.0e4, 7.0e4, 0.0], CFG)
    target = ",".join(f"{v:.6f}" for v in goal)
    out = puj_cli("run", "--sim", "--target", target, "--duration", "8")
    assert out.returncode == 0, out.stderr
    line = next(x for x in out.stdout.splitlines() if x.startswith("final error (simulated"))
    assert float(line.split(":")[1].split()[0]) < 2.0, out.stdout


def test_record_then_replay_is_bit_exact_and_plots(tmp_path):
    rec = tmp_path / "r.mcap"
    out = puj_cli("run", "--sim", "--target", "0.1,0,0.55", "--duration", "8", "--record", str(rec))
    assert out.returncode == 0, out.stderr
    assert "final error (simulated arm)" in out.stdout
    from puj.recording import read

    r = read(rec)  # the independent reader (the `mcap` package)
    assert r.complete and len(r) == 160
    assert np.all(np.diff(r.ticks["now_s"]) > 0)
    assert np.all(r.ticks["command"] >= 0) and np.all(r.ticks["command"] <= 2.5e5)
    assert puj.Config.from_toml(r.config_text) == CFG
    # The controller's estimate, 4n per tick, finite on every controlled tick.
    q = r.ticks["q_hat"]
    assert q.shape == (160, 16)
    assert np.all(np.isfinite(q[r.ticks["controller_ran"]]))
    assert r.ticks["timings_ns"].shape == (160, 7) and r.stages[2] == "estimate"
    out = puj_cli("replay", str(rec), "--check")
    assert out.returncode == 0 and "reproduced exactly" in out.stdout, out.stdout + out.stderr
    out = puj_cli("plot", str(rec), "--out", str(tmp_path / "plots"))
    assert out.returncode == 0, out.stderr
    for name in ("tip.png", "pressures.png", "load.png", "safety.png"):
        assert (tmp_path / "plots" / name).stat().st_size > 10_000


def test_the_recorded_load_is_what_the_controller_reports_each_tick(tmp_path):
    """With 0.5 kg at the simulated rig's tip, a recorded run's ``load_kg`` (read by the ``mcap``
    package's reader) and its ``trace["load_kg"]`` are, tick for tick and bit for bit, the
    ``TaskSpaceController.load_kg`` of a controller stepped here over the recorded frames,
    targets and periods; the estimate weighs the load (0.43 kg after 10 s toward one bent
    target); ``reset`` clears the getter."""
    from puj.recording import read

    path = tmp_path / "loaded.mcap"
    rig = SimulatedRig(CFG, tip_mass_kg=0.5, noise_m=0.2e-3, latency_s=0.01, seed=7)
    report = Runner(CFG, rig, rig, clock=rig, record=path).run(np.array([0.08, 0.03, 0.55]), 10.0)
    assert report.ticks == 200 and report.fault is None
    t = read(path).ticks
    assert np.array_equal(t["load_kg"], report.trace["load_kg"])
    ctl = puj.TaskSpaceController(CFG)
    stepped = np.zeros(len(t["tick"]))
    for k in np.flatnonzero(t["controller_ran"]):
        v = t["target_velocity"][k] if t["has_target_velocity"][k] else None
        target = t["target"][k] if t["target_is_pose"][k] else t["target"][k][:3, 3]
        ctl.update(t["frames"][k], target, float(t["dt_s"][k]), target_velocity=v)
        stepped[k] = ctl.load_kg
    assert t["controller_ran"].sum() > 190
    assert t["load_kg"].view(np.uint64).tolist() == stepped.view(np.uint64).tolist()
    assert 0.3 < t["load_kg"][-1] < 0.6, t["load_kg"][-1]
    ctl.reset()
    assert ctl.load_kg == 0.0


def test_a_recording_carries_the_config_and_start_of_its_own_run(tmp_path):
    rec = tmp_path / "r.mcap"
    other = CFG.merged("[controller]\nkp = 0.6\n")
    start = np.tile([2.0e4, 0.0, 2.0e4, 0.0], (4, 1))
    rig = SimulatedRig(other, noise_m=0.3e-3, seed=5, start_pressures=start)
    Runner(other, rig, rig, record=rec).run(np.array([0.03, 0.01, 0.6]), 2.0)
    from puj.recording import read

    assert "kp = 0.6" in read(rec).config_text
    # Replayed under its own gains and from its own start pressures: exact.
    assert puj_cli("replay", str(rec), "--check").returncode == 0


def test_kill_9_mid_run_leaves_a_file_readable_up_to_the_last_flush(tmp_path):
    import signal

    rec = tmp_path / "killed.mcap"
    # The puj and the standard channels: about 4 kB a tick, so 1 MB is a few hundred ticks.
    with long_sim_run(rec, 1_000_000, subprocess.DEVNULL, subprocess.DEVNULL) as p:
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=10)
    from puj.recording import read

    r = read(rec)
    assert not r.complete, "killed: no footer"
    assert len(r) > 100
    assert np.array_equal(r.ticks["tick"], np.arange(len(r)))
    out = puj_cli("replay", str(rec), "--check")
    assert out.returncode == 0 and "cut" in out.stdout, out.stdout + out.stderr


def test_monotonic_s_is_time_monotonic():
    """Stamps agree across languages: a Python source may stamp with ``time.monotonic()``."""
    from puj.io import monotonic_s

    a = time.monotonic()
    b = monotonic_s()
    c = time.monotonic()
    assert a - 0.01 < b < c + 0.01, (a, b, c)


class UnventableSink:
    """Writes reach the rig; every vent fails the way a silent valve terminal does."""

    def __init__(self, rig: SimulatedRig):
        self.rig = rig

    def write(self, pressures: np.ndarray) -> None:
        self.rig.write(pressures)

    def vent(self) -> None:
        raise TimeoutError("valves 10.0.0.7:502: no answer within 0.1 s")


def test_the_report_says_what_the_last_vent_returned():
    rig = SimulatedRig(CFG)
    ok = Runner(CFG, rig, rig).run(np.array([0.03, 0.0, 0.6]), 0.5)
    assert ok.vent == {
        "ok": True,
        "attempts": 1,
        "error": None,
        "summary": "the valves were vented",
    }
    rig = SimulatedRig(CFG)
    failed = Runner(CFG, rig, UnventableSink(rig), clock=rig).run(np.array([0.03, 0.0, 0.6]), 0.5)
    assert not failed.vent["ok"] and failed.vent["attempts"] == 2, failed.vent
    assert "valves 10.0.0.7:502" in failed.vent["error"], failed.vent
    assert failed.vent["summary"].startswith("venting FAILED after 2 attempts"), failed.vent


def _frames_at(rig: SimulatedRig, t_s: float) -> np.ndarray:
    rig.wait_until(t_s)
    m = rig.read()
    assert m is not None
    return m.frames


def test_the_sim_run_rig_is_the_documented_one_and_the_defaults_are_an_ideal_capture():
    """``SimulatedRig.for_sim_run`` is the rig of ``puj run --sim`` (0.2 mm noise, cameras at
    120 Hz with 10 ms latency, 50 ms valves); options left out of ``SimulatedRig`` are the
    simulator's own defaults: no noise, no latency, a capture per advance."""
    sim_run = _frames_at(SimulatedRig.for_sim_run(CFG, seed=3), 0.1)
    spelled = _frames_at(
        SimulatedRig(
            CFG,
            noise_m=0.2e-3,
            latency_s=0.01,
            capture_hz=120.0,
            valve_time_constant_s=0.05,
            seed=3,
        ),
        0.1,
    )
    np.testing.assert_array_equal(sim_run, spelled)
    ideal = SimulatedRig(CFG, seed=3)
    np.testing.assert_allclose(_frames_at(ideal, 0.1), ideal.true_frames(), atol=1e-12)
    assert np.abs(sim_run - ideal.true_frames()).max() > 1e-5, "the sim-run rig is noisy"
    from puj.cli.run import sim_rig

    np.testing.assert_array_equal(_frames_at(sim_rig(CFG, seed=3), 0.1), sim_run)


def test_the_cameras_run_on_their_own_clock_with_capture_hz():
    """With ``capture_hz`` a tick at 50 ms behind 10 ms latency reads the capture of 33.3 ms
    (120 Hz), not the previous tick's of 0 s; a bad rate is refused by name."""
    for hz, taken in [(120.0, 4 / 120), (0.0, 0.0)]:
        rig = SimulatedRig(CFG, latency_s=0.01, capture_hz=hz)
        rig.write(np.full((4, 4), 5.0e4))
        rig.wait_until(0.05)
        m = rig.read()
        assert m is not None and m.device_stamp_s == pytest.approx(taken, abs=1e-12), hz
        assert m.stamp_s == pytest.approx(taken + 0.01, abs=1e-12)
    with pytest.raises(ValueError, match="capture_hz"):
        SimulatedRig(CFG, capture_hz=-1.0)


class Stop(Exception):
    """Raised by a progress callback."""


def test_an_exception_raised_by_the_progress_callback_is_raised_as_it_was():
    rig = SimulatedRig(CFG)
    raised = Stop("enough")

    def progress(tick: int, total: int) -> None:
        if tick >= 10:
            raise raised

    with pytest.raises(Stop) as e:
        Runner(CFG, rig, rig).run(np.array([0.03, 0.0, 0.6]), 2.0, progress=progress)
    assert e.value is raised
    assert np.all(rig.commanded == 0.0), "vented"
