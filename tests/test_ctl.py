"""puj-ctl (the standalone Rust controller) beside the Python front end: one loop, one recording
format. A recording made by either replays bit for bit in the other, and on the simulated arm
both command the same pressures bit for bit."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from puj.recording import read

ROOT = Path(__file__).resolve().parent.parent
SUMMARY = "puj-ctl summary "


def ctl_binary() -> Path:
    """target/release/puj-ctl (scripts/check.sh builds it); skipped only outside CI."""
    target = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    exe = target / "release" / ("puj-ctl.exe" if os.name == "nt" else "puj-ctl")
    if exe.exists():
        return exe
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(f"{exe} is missing: cargo build -p puj-ctl --release --locked")
    pytest.skip(f"{exe} is not built (cargo build -p puj-ctl --release)")


def ctl(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(ctl_binary()), *args], capture_output=True, text=True, timeout=timeout
    )


def puj(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "puj.cli", *args], capture_output=True, text=True, timeout=timeout
    )


def test_a_puj_ctl_recording_replays_bit_exact_in_python(tmp_path):
    rec = tmp_path / "ctl.mcap"
    out = ctl(
        "run", "--sim", "--target", "0.03,-0.01,0.585", "--duration", "4", "--record", str(rec)
    )
    assert out.returncode == 0, out.stderr
    r = read(rec)  # the independent reader (the `mcap` package)
    assert r.complete and len(r) == 80
    summary = [e for e in r.events if e.cause.startswith(SUMMARY)]
    assert len(summary) == 1 and r.events[-1] is summary[0]
    s = json.loads(summary[0].cause[len(SUMMARY) :])
    assert s["ticks"] == len(r) and s["final_state"] == "stopped"
    assert set(s["histograms_ns"]["period_jitter"]) >= {"p50_ns", "p99_ns", "p99.9_ns", "max_ns"}
    out = puj("replay", str(rec), "--check")
    assert out.returncode == 0 and "reproduced exactly" in out.stdout, out.stdout + out.stderr


def test_a_puj_run_recording_replays_bit_exact_in_puj_ctl(tmp_path):
    rec = tmp_path / "py.mcap"
    out = puj(
        "run", "--sim", "--target", "0.03,-0.01,0.585", "--duration", "4", "--record", str(rec)
    )
    assert out.returncode == 0, out.stderr
    out = ctl("replay", str(rec), "--check")
    assert out.returncode == 0, out.stdout + out.stderr
    assert "80 ticks recorded, 80 replayed" in out.stdout
    assert "every command reproduced exactly" in out.stdout


@pytest.mark.parametrize("goal", ["target", "trajectory"])
def test_both_front_ends_command_the_same_pressures_on_the_simulated_arm(tmp_path, goal):
    if goal == "target":
        args = ["--target", "0.02,0.01,0.58", "--duration", "3"]
    else:
        csv = tmp_path / "t.csv"
        csv.write_text("t,x,y,z\n0,0,0,0.59\n1.5,0.03,-0.02,0.58\n3,0,0.03,0.585\n")
        args = ["--trajectory", str(csv)]
    a, b = tmp_path / "ctl.mcap", tmp_path / "py.mcap"
    assert ctl("run", "--sim", *args, "--record", str(a)).returncode == 0
    assert puj("run", "--sim", *args, "--record", str(b)).returncode == 0
    ra, rb = read(a), read(b)
    assert ra.config_text == rb.config_text
    assert len(ra) == len(rb) == 60
    for field in ("frames", "truth", "target", "command", "safety_state", "now_s", "dt_s"):
        assert np.array_equal(ra.ticks[field], rb.ticks[field]), field
    assert np.array_equal(ra.ticks["command_raw"], rb.ticks["command_raw"], equal_nan=True)
    # The same transitions; puj-ctl adds its summary as the last event.
    assert [(e.tick, e.to_state, e.cause) for e in ra.events[:-1]] == [
        (e.tick, e.to_state, e.cause) for e in rb.events
    ]


def test_puj_plot_reads_a_puj_ctl_recording(tmp_path):
    rec = tmp_path / "ctl.mcap"
    assert (
        ctl(
            "run", "--sim", "--target", "0.02,0,0.58", "--duration", "2", "--record", str(rec)
        ).returncode
        == 0
    )
    out = puj("plot", str(rec), "--out", str(tmp_path / "plots"))
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "plots" / "safety.png").stat().st_size > 10_000
