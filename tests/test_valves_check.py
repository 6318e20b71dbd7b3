"""``puj valves sweep --check`` against ``puj emulate`` over loopback sockets: an emulated arm
whose own ``[valves] channels`` differ from the config's (two chambers swapped between
segments, one segment's tubes crossed) and with a dead valve (``--dead-chamber``) is found
chamber by chamber, the suggested ``channels`` are the emulator's wiring, and the check exits 1;
on a correct map it exits 0. Every way out leaves the registers at zero (read by pymodbus).

The emulated arms are damped more (``[sim] damping_ratio``) than the paper's so that each
chamber settles in about a second: the check detects the settling, it does not wait a fixed
time.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from conftest import EMULATED_CONFIG, emulated, holding, puj_cli, require

require("pymodbus")
from pymodbus.client import ModbusTcpClient  # noqa: E402

WIRING = [[8, 1, 2, 3], [4, 5, 6, 7], [0, 9, 10, 11], [14, 13, 12, 15]]


@contextmanager
def emulate(tmp_path: Path, fragment: str, *flags: str) -> Iterator[tuple[dict[str, int], Path]]:
    """``puj emulate`` of ``configs/emulated.toml`` with ``fragment`` laid over it, on
    ephemeral ports; yields its ports and a config file (the unchanged emulated config at those
    ports) for the command under test."""
    emu_cfg = tmp_path / "emulated_arm.toml"
    emu_cfg.write_text(EMULATED_CONFIG.merged(fragment).to_toml())
    with emulated(emu_cfg, tmp_path / "controller.toml", *flags, duration_s=300) as (_, ports, cfg):
        yield ports, cfg


DAMPED = "[sim]\ndamping_ratio = 0.4\n"


def registers_at_zero(ports: dict[str, int]) -> bool:
    client = ModbusTcpClient("127.0.0.1", port=ports["modbus"])
    assert client.connect()
    try:
        return holding(client) == [0] * 16
    finally:
        client.close()


def test_check_finds_swapped_crossed_and_dead_and_suggests_the_wiring(tmp_path):
    wiring = "channels = [" + ", ".join(str(r) for r in WIRING) + "]"
    with emulate(tmp_path, DAMPED + f"[valves]\n{wiring}\n", "--dead-chamber", "2", "2") as (
        ports,
        cfg,
    ):
        out = puj_cli("valves", "sweep", "--check", "--config", str(cfg), timeout=400)
        text = out.stdout + out.stderr
        assert out.returncode == 1, text
        assert re.search(r"segment 1 chamber 1 \(channel 0\): WRONG SEGMENT: bends segment 3", text)
        assert re.search(r"segment 3 chamber 1 \(channel 8\): WRONG SEGMENT: bends segment 1", text)
        assert re.search(r"segment 4 chamber 1 \(channel 12\): WRONG DIRECTION.*chamber 3 of", text)
        assert re.search(r"segment 4 chamber 3 \(channel 14\): WRONG DIRECTION.*chamber 1 of", text)
        assert re.search(r"segment 2 chamber 2 \(channel 5\): DEAD", text)
        assert "5 of 16 chambers MISMATCH" in text
        assert f"suggested [valves]:\n{wiring}" in text, text
        assert "vented" in text and registers_at_zero(ports)


def test_check_passes_on_a_correct_map(tmp_path):
    with emulate(tmp_path, DAMPED) as (ports, cfg):
        out = puj_cli("valves", "sweep", "--check", "--config", str(cfg), timeout=400)
        text = out.stdout + out.stderr
        assert out.returncode == 0, text
        assert text.count(": ok: bends segment") == 16, text
        assert "the channel map is right (16 chambers checked)" in text
        assert registers_at_zero(ports)


def test_check_needs_the_motion_capture_and_names_a_bad_dead_chamber(tmp_path):
    cfg = tmp_path / "no_mocap.toml"
    cfg.write_text(EMULATED_CONFIG.merged('[mocap]\nbackend = "none"\n').to_toml())
    out = puj_cli("valves", "sweep", "--check", "--config", str(cfg))
    assert out.returncode != 0 and "[mocap] backend" in out.stderr, out.stderr
    out = puj_cli("emulate", "--dead-chamber", "5", "1", "--duration", "0")
    assert out.returncode == 2 and "--dead-chamber 5 1" in out.stderr, out.stderr
