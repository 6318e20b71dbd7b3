"""The emulated arm: ``puj emulate`` and ``puj run`` on the real drivers, over loopback sockets.

* The closed loop through NatNet and Modbus TCP (``puj run`` against ``puj emulate``, both
  subprocesses) converges like the same run in-process on the simulated rig.
* SIGINT of ``puj run`` leaves the emulator's holding registers at zero, read by pymodbus's
  client (an independent Modbus implementation).
* Killing the emulator makes ``puj run`` attempt the vent and exit non-zero naming the cause.
* A stale stream and an untracked body reach the supervisor as hold, then vent.
* ``puj mocap check`` lists the bodies and a rate near the emulator's; ``puj mocap register``
  on NatNet recovers the emulator's registration; ``puj valves vent`` zeroes its registers.

Servers listen on 127.0.0.1 with ephemeral ports; every subprocess is killed in ``finally``.
"""

from __future__ import annotations

import re
import signal
import threading
import time

import numpy as np
import pytest

import puj
from puj.io import Emulator, NatNetSource, Runner, Valves

from conftest import (
    EMULATED,
    EMULATED_CONFIG,
    GOAL,
    PUJ,
    at_ports,
    check_converges_like_in_process,
    holding,
    pressurized,
    puj_cli,
    require,
)

require("pymodbus")
from pymodbus.client import ModbusTcpClient  # noqa: E402

CFG = EMULATED_CONFIG


def test_emulated_config_is_the_paper_arm_with_devices():
    text = EMULATED.read_text()
    devices = text[text.index("\n[mocap]") :]
    assert text.count("\n[mocap]") == 1 and "\n[valves]" in devices
    assert puj.Config.paper_arm().merged(devices) == CFG, (
        "configs/emulated.toml drifted from configs/paper_arm.toml"
    )


def test_emulated_run_converges_like_the_in_process_run(emulator, tmp_path, capsys):
    _, _, cfg = emulator
    rec = tmp_path / "emulated.mcap"
    target = ",".join(f"{v:.6f}" for v in GOAL)
    out = puj_cli(
        "run", "--config", str(cfg), "--target", target, "--duration", "8", "--record", str(rec)
    )
    assert out.returncode == 0, out.stdout + out.stderr
    check_converges_like_in_process("emulated", rec, out.stdout, capsys)
    # A wall-clock run replays bit for bit like a simulated one.
    out = puj_cli("replay", str(rec), "--check")
    assert out.returncode == 0 and "reproduced exactly" in out.stdout, out.stdout + out.stderr


def long_run(cfg) -> list[str]:
    """``puj run`` against the emulator for 60 s (ended by the test)."""
    return [*PUJ, "run", "--config", str(cfg), "--target", "0.05,0,0.58", "--duration", "60"]


def test_sigint_of_puj_run_leaves_the_registers_at_zero(emulator):
    _, ports, cfg = emulator
    with pressurized(ports, long_run(cfg)) as (client, run):
        run.send_signal(signal.SIGINT)
        stdout, stderr = run.communicate(timeout=20)
        assert run.returncode == 0, stdout + stderr
        assert "interrupted" in stdout and "the last succeeded" in stdout, stdout
        assert holding(client) == [0] * 16


def test_killing_the_emulator_makes_puj_run_vent_and_fail_naming_the_cause(emulator):
    emu, ports, cfg = emulator
    with pressurized(ports, long_run(cfg)) as (client, run):
        client.close()
        emu.send_signal(signal.SIGKILL)
        emu.wait(timeout=10)
        stdout, stderr = run.communicate(timeout=30)
        assert run.returncode == 1, stdout + stderr
        fault = re.search(r"FAULT: (.*)", stdout)
        assert fault is not None, stdout
        # The cause names the device that went away (the valves' or the stream's server).
        names = [f"modbus 127.0.0.1:{ports['modbus']}", f"natnet 127.0.0.1:{ports['command']}"]
        assert any(n in fault.group(1) for n in names), stdout
        assert "venting FAILED after" in fault.group(1), stdout
        attempts = re.search(r"valves: (\d+) vent attempts; the last failed: (.*)", stdout)
        assert attempts is not None and int(attempts.group(1)) >= 1, stdout
        assert f"modbus 127.0.0.1:{ports['modbus']}" in attempts.group(2), stdout


def test_stale_stream_and_untracked_body_hold_then_vent():
    with Emulator(CFG, noise_m=0.0) as emu:
        config = at_ports(emu.ports)
        for break_it, cause in [
            (lambda: emu.set_streaming(False), "natnet 127.0.0.1"),
            (lambda: emu.set_tracked(3, False), "frame 3 not valid"),
        ]:
            emu.set_streaming(True)
            emu.set_tracked(3, True)
            source, valves = NatNetSource(config), Valves.open(config)
            timer = threading.Timer(1.0, break_it)
            timer.start()
            try:
                report = Runner(config, source, valves).run(np.array([0.03, 0.0, 0.59]), 10.0)
            finally:
                timer.cancel()
            events = report.events
            if events[0]["cause"] == "no measurement yet":  # a first tick before the first frame
                assert events[1]["to"] == "run", events
                events = events[2:]
            assert [e["to"] for e in events] == ["hold", "fault"], report.events
            assert events[0]["cause"].startswith(
                "measurement stale" if "natnet" in cause else "frame 3"
            ), report.events
            # Stale: the source's deadline or the supervisor's hold_s, whichever ends first.
            assert cause in report.fault or "measurement stale" in report.fault, report.fault
            assert report.ticks < 40, "vented within the hold and stale deadlines, not at the end"
            # Vented: the registers and the rig's command are zero; the valves still answer.
            assert emu.registers() == [0] * 16
            valves.close()
            assert valves.last_vent_error is None and valves.vent_attempts >= 2


def test_registers_written_by_pymodbus_drive_the_rig():
    with Emulator(CFG, noise_m=0.0) as emu:
        client = ModbusTcpClient("127.0.0.1", port=emu.ports["modbus"])
        assert client.connect()
        try:
            # 1200 mbar on channel 5 = segment 2, chamber 2 (default map: 4 s + c).
            client.write_registers(0, [0] * 5 + [1200] + [0] * 10)
            deadline = time.monotonic() + 5
            while time.monotonic() < deadline and emu.commanded()[1, 1] == 0:
                time.sleep(0.01)
            expected = np.zeros((4, 4))
            expected[1, 1] = 1.2e5
            assert np.array_equal(emu.commanded(), expected)
            while time.monotonic() < deadline and emu.actual()[1, 1] < 1.19e5:
                time.sleep(0.01)
            r = client.read_input_registers(0, count=16)
            assert not r.isError() and abs(r.registers[5] - 1200) <= 10, r
            # Beyond the regulator's range (2.5 bar): saturated, never refused.
            client.write_registers(5, [9000])
            while time.monotonic() < deadline and emu.commanded()[1, 1] < 2.5e5:
                time.sleep(0.01)
            assert emu.commanded()[1, 1] == 2.5e5
        finally:
            client.close()
        assert emu.stats()["error"] is None


def test_puj_mocap_check_lists_the_bodies_and_the_rate(emulator):
    _, _, cfg = emulator
    out = puj_cli("mocap", "check", "--config", str(cfg), "--duration", "2", timeout=60)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "puj emulated arm" in out.stdout and "version: 4.1.0.0" in out.stdout
    for i, name in enumerate(["base", "segment1", "segment2", "segment3", "segment4"]):
        assert f"{name} (id {i + 1})" in out.stdout
        assert re.search(rf"  {name}: valid 100\.0 %", out.stdout), out.stdout
    rate = re.search(r"rate ([0-9.]+) Hz", out.stdout)
    assert rate is not None, out.stdout
    assert float(rate.group(1)) == pytest.approx(120.0, rel=0.05), out.stdout
    assert re.search(r"latency p50 [0-9.]+ ms", out.stdout), out.stdout


def test_puj_mocap_register_on_natnet_recovers_the_emulators_registration(emulator, tmp_path):
    from puj.drivers.frames import from_transform_config

    _, _, cfg = emulator
    out_file = tmp_path / "reg.toml"
    out = puj_cli(
        "mocap",
        "register",
        "--config",
        str(cfg),
        "--samples",
        "30",
        "--out",
        str(out_file),
        timeout=60,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    text = out_file.read_text()
    assert text.startswith("# puj mocap register: 30 samples from natnet"), text
    found = puj.Config.load(cfg).merged(text).section("mocap")
    known = from_transform_config(CFG.section("mocap")["registration"])
    reg = from_transform_config(found["registration"])
    # The emulator streams the straight, vented arm through the config's registration with
    # 0.2 mm marker noise (the base body's rotation noise moves the registration by a few mm
    # at the 1.5 m of the world origin).
    assert np.linalg.norm(reg[:3, 3] - known[:3, 3]) < 5e-3, (reg, known)
    np.testing.assert_allclose(reg[:3, :3], known[:3, :3], atol=5e-3)
    for o in found["offsets"]:
        assert np.linalg.norm(from_transform_config(o)[:3, 3]) < 5e-3, found["offsets"]


def test_puj_valves_vent_on_the_emulators_modbus(emulator):
    _, ports, cfg = emulator
    client = ModbusTcpClient("127.0.0.1", port=ports["modbus"])
    assert client.connect()
    try:
        client.write_registers(0, [500] * 16)
        assert holding(client) == [500] * 16
        out = puj_cli("valves", "vent", "--config", str(cfg), timeout=60)
        assert out.returncode == 0, out.stdout + out.stderr
        assert "puj valves: vented" in out.stdout
        assert holding(client) == [0] * 16
    finally:
        client.close()


def test_puj_run_with_an_unresolvable_terminal_names_it_without_a_traceback(emulator, tmp_path):
    _, ports, _ = emulator
    cfg = tmp_path / "bad-valves.toml"
    cfg.write_text(
        at_ports(ports).merged('[valves.modbus]\naddress = "no-such-host.invalid:502"\n').to_toml()
    )
    out = puj_cli(
        "run", "--config", str(cfg), "--target", "0.05,0,0.58", "--duration", "1", timeout=60
    )
    assert out.returncode == 1, out.stdout + out.stderr
    assert "Traceback" not in out.stderr, out.stderr
    assert out.stderr.startswith("puj: ") and "no-such-host.invalid" in out.stderr, out.stderr


def test_puj_run_without_sim_or_drivers_names_what_is_missing():
    out = puj_cli("run", "--target", "0.05,0,0.58", "--duration", "1", timeout=60)
    assert out.returncode == 2
    assert '[mocap] backend is "none"' in out.stderr and "[valves]" in out.stderr, out.stderr


def test_options_left_out_are_the_emulators_defaults():
    with Emulator(CFG, seed=1) as emu:
        assert emu.mocap_rate_hz == 120.0
    with Emulator(CFG, mocap_rate_hz=60.0) as emu:
        assert emu.mocap_rate_hz == 60.0


def test_unreachable_emulator_fails_puj_run_naming_the_server(tmp_path):
    with Emulator(CFG) as emu:
        ports = emu.ports
    cfg = tmp_path / "gone.toml"
    cfg.write_text(at_ports(ports).to_toml())
    out = puj_cli(
        "run", "--config", str(cfg), "--target", "0.05,0,0.58", "--duration", "1", timeout=60
    )
    assert out.returncode == 1, out.stdout + out.stderr
    assert f"natnet 127.0.0.1:{ports['command']}" in out.stderr, out.stderr
    assert "Traceback" not in out.stderr, out.stderr


class ScriptedSource:
    """A Python source like the libmotioncapture driver: a frame every 10 ms of wall time
    (frame numbers count them), body 1 tracked in every other frame, then a stale spell."""

    def __init__(self, stale_after_s: float) -> None:
        self.t0 = time.monotonic()
        self.seq = 0
        self.stale_after_s = stale_after_s

    def read(self) -> puj.io.Measurement | None:
        now = time.monotonic()
        if now - self.t0 > self.stale_after_s:
            raise TimeoutError("scripted: no frame")
        seq = int((now - self.t0) / 0.01)
        if seq == self.seq:
            return None
        self.seq = seq
        return puj.io.Measurement(
            now, np.tile(np.eye(4), (3, 1, 1)), valid=[True, seq % 2 == 0, True], seq=seq
        )

    def info(self) -> dict[str, object]:
        return {
            "backend": "scripted",
            "server": "script",
            "version": "1.0",
            "bodies": [{"name": "a", "id": 1}, {"name": "b", "id": 2}, {"id": 7}],
        }


def test_mocap_check_works_on_any_source_with_read_and_info():
    import io

    from puj.cli.mocap import check

    out = io.StringIO()
    s = check(ScriptedSource(stale_after_s=1.0), 1.3, every_s=0.5, out=out)
    text = out.getvalue()
    assert "server: script" in text and "bodies: a (id 1), b (id 2), ? (id 7)" in text
    assert s.rate_hz == pytest.approx(100.0, rel=0.05), text
    names = [b["name"] for b in s.bodies]
    assert names == ["a", "b", "id 7"]
    assert s.bodies[0]["valid_fraction"] == 1.0
    assert s.bodies[1]["valid_fraction"] == pytest.approx(0.5, abs=0.05)
    assert s.stale_errors >= 1 and "stale: scripted: no frame" in text
    assert s.ok and s.latency_ms == {}


def test_dead_chambers_out_of_range_are_errors_naming_the_argument():
    for bad in ([(4, 0)], [(0, 4)], [(-1, 0)]):
        with pytest.raises(ValueError, match="dead_chambers"):
            Emulator(CFG, dead_chambers=bad)
