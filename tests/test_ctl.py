"""puj-ctl (the standalone Rust controller) beside the Python front end: one loop, one recording
format. A recording made by either replays bit for bit in the other, and on the simulated arm
both command the same pressures bit for bit.

Against the emulated arm (``puj emulate``, a subprocess on ephemeral 127.0.0.1 ports), the
binary on its real drivers converges like the same run in-process on the simulated rig,
SIGTERM leaves the holding registers at zero (read by pymodbus), and an emulator that is not
there is the device exit code naming the device."""

from __future__ import annotations

import json
import re
import signal
import subprocess

import numpy as np
import pytest

from puj.io import Emulator
from puj.recording import read

from conftest import (
    EMULATED_CONFIG,
    GOAL,
    at_ports,
    check_converges_like_in_process,
    ctl_binary,
    holding,
    pressurized,
    require,
)
from conftest import puj_cli as puj

SUMMARY = "puj-ctl summary "


def ctl(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(ctl_binary()), *args], capture_output=True, text=True, timeout=timeout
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


# ---- against the emulated arm ---------------------------------------------------------------

EXIT_DEVICE = 4  # docs/puj-ctl.md, "Exit codes"


def test_puj_ctl_on_the_emulated_arm_converges_like_the_in_process_run(emulator, tmp_path, capsys):
    _, _, cfg = emulator
    rec, summary = tmp_path / "ctl.mcap", tmp_path / "summary.json"
    target = ",".join(f"{v:.6f}" for v in GOAL)
    out = ctl(
        "run", "--config", str(cfg), "--target", target, "--duration", "8",
        "--record", str(rec), "--summary-json", str(summary),
    )  # fmt: skip
    assert out.returncode == 0, out.stdout + out.stderr
    assert "running on the configured drivers" in out.stderr, out.stderr
    r = check_converges_like_in_process("puj-ctl on the emulator", rec, out.stdout, capsys)
    s = json.loads(summary.read_text())
    w = s["histograms_ns"]["input_to_write"]
    with capsys.disabled():
        print(
            f"input to write p50 {w['p50_ns'] / 1e3:.1f} µs, p99 {w['p99_ns'] / 1e3:.1f} µs "
            f"({w['count']} writes)"
        )
    assert s["ticks"] == len(r)
    assert s["final_state"] == "stopped" and s["fault"] is None
    # Fresh NatNet frames reached the valves: their age at the write is measured, and it is the
    # age of a received packet (at least the loop's own compute, well under a period).
    assert w["count"] >= 140 and 0 < w["p50_ns"] < 50e6, w
    # A wall-clock recording of the binary replays bit for bit in the Python package.
    out = puj("replay", str(rec), "--check")
    assert out.returncode == 0 and "reproduced exactly" in out.stdout, out.stdout + out.stderr


def test_sigterm_of_puj_ctl_on_the_emulated_arm_vents_and_exits_0(emulator):
    require("pymodbus")
    _, ports, cfg = emulator
    args = [str(ctl_binary()), "run", "--config", str(cfg), "--target", "0.05,0,0.58"]
    with pressurized(ports, [*args, "--duration", "60"]) as (client, run):
        run.send_signal(signal.SIGTERM)
        stdout, stderr = run.communicate(timeout=20)
        assert run.returncode == 0, stdout + stderr
        assert re.search(r"^ticks \d+ at 20 Hz", stdout, re.M), stdout
        assert "stop requested (vented)" in stdout, stdout
        assert "interrupted: the valves were vented" in stdout and "FAULT" not in stdout, stdout
        assert holding(client) == [0] * 16


def test_puj_ctl_without_the_emulator_is_the_device_exit_naming_the_device(tmp_path):
    with Emulator(EMULATED_CONFIG) as emu:
        ports = emu.ports  # bound, then released: nothing listens there any more
    cfg = tmp_path / "gone.toml"
    cfg.write_text(at_ports(ports).to_toml())
    out = ctl("run", "--config", str(cfg), "--target", "0.05,0,0.58", "--duration", "1")
    assert out.returncode == EXIT_DEVICE, out.stdout + out.stderr
    assert f"modbus 127.0.0.1:{ports['modbus']}" in out.stderr, out.stderr
    assert out.stdout == "", "nothing ran, so there is no summary"
    out = ctl("check", "--config", str(cfg))
    assert out.returncode == EXIT_DEVICE, out.stdout + out.stderr
    assert f"mocap: FAILED: natnet 127.0.0.1:{ports['command']}" in out.stdout, out.stdout
    assert f"valves: FAILED: modbus 127.0.0.1:{ports['modbus']}" in out.stdout, out.stdout
