"""Valve drivers against independent peers on loopback.

* Modbus TCP: puj's sink writes to a pymodbus server (a separate process); pymodbus's client
  reads the server's registers after each write. The server is killed mid-run: the write fails
  naming the device, and the vent is attempted (a new connection is tried once).
* puj's Modbus server (the emulated arm's) is written and read by pymodbus's client.
* Serial: puj's sink writes frames into one end of a socat pty pair; an independent reader on
  the other end checks sync, CRC-16/IBM-3740 (``binascii.crc_hqx``), sequence and values, and
  sends the acknowledgements (docs/serial-protocol.md).
"""

from __future__ import annotations

import binascii
import os
import shutil
import signal
import socket
import struct
import subprocess
import sys
import termios
import threading
import time
import tty
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

import puj
from puj.drivers import valves

from conftest import PUJ, puj_cli, require

require("pymodbus")
from pymodbus.client import ModbusTcpClient  # noqa: E402

SERVER = """
import sys
from pymodbus.datastore import ModbusDeviceContext, ModbusSequentialDataBlock, ModbusServerContext
from pymodbus.server import StartTcpServer

port, n = int(sys.argv[1]), int(sys.argv[2])
hr = ModbusSequentialDataBlock(1, [0] * n)
ir = ModbusSequentialDataBlock(1, [100 * i + 7 for i in range(n)])
StartTcpServer(ModbusServerContext(devices=ModbusDeviceContext(hr=hr, ir=ir)),
               address=("127.0.0.1", port))
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_listening(port: int, proc: subprocess.Popen[bytes]) -> None:
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"pymodbus server exited: {proc.stderr.read()!r}")  # type: ignore[union-attr]
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            return
        except OSError:
            time.sleep(0.05)
    raise RuntimeError(f"pymodbus server not listening on {port}")


@pytest.fixture
def pymodbus_server() -> Iterator[tuple[int, subprocess.Popen[bytes]]]:
    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, "-c", SERVER, str(port), "32"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        wait_listening(port, proc)
        yield port, proc
    finally:
        proc.kill()
        proc.wait(timeout=10)


def modbus_config(port: int, extra: str = "") -> puj.Config:
    return puj.Config.paper_arm().merged(
        f"""
[valves]
backend = "modbus_tcp"
timeout_s = 0.5
channels = [[3, 2, 1, 0], [4, 5, 6, 7], [8, 9, 10, 11], [12, 13, 14, 15]]
{extra}
[valves.modbus]
port = {port}
"""
    )


def read_holding(client: ModbusTcpClient, n: int = 16) -> list[int]:
    r = client.read_holding_registers(0, count=n)
    assert not r.isError(), r
    return list(r.registers)


def test_sink_writes_scaled_channels_that_pymodbus_holds(pymodbus_server) -> None:
    port, _ = pymodbus_server
    client = ModbusTcpClient("127.0.0.1", port=port)
    assert client.connect()
    rng = np.random.default_rng(7)
    with valves.open(modbus_config(port, "[valves.scaling]\ndevice_max = 2000")) as v:
        assert v.backend == "modbus_tcp"
        for _ in range(20):
            p = rng.uniform(-0.2e5, 3.0e5, size=(4, 4))
            v.write(p)
            regs = read_holding(client)
            # Independent expectation: clamp to [0, 2.5 bar], mbar, round, clamp to 2000.
            mbar = np.clip(np.rint(np.clip(p, 0.0, 2.5e5) * 0.01), 0, 2000).astype(int)
            expected = [0] * 16
            for s, row in enumerate([[3, 2, 1, 0], [4, 5, 6, 7], [8, 9, 10, 11], [12, 13, 14, 15]]):
                for c, ch in enumerate(row):
                    expected[ch] = int(mbar[s, c])
            assert regs == expected
            # Input registers i hold 100 i + 7 (mbar): read back through the channel map.
            a = v.actual()
            assert a is not None
            assert a[0, 0] == pytest.approx((100 * 3 + 7) * 100.0)
            assert a[2, 1] == pytest.approx((100 * 9 + 7) * 100.0)
        v.vent()
        assert read_holding(client) == [0] * 16
        with pytest.raises(ValueError, match=r"pressures\[1\]\[2\]"):
            v.write(np.where(np.arange(16).reshape(4, 4) == 6, np.nan, 1.0e5))
        assert read_holding(client) == [0] * 16, "a non-finite command never reaches the valves"
        with pytest.raises(ValueError, match="pressures"):
            v.write(np.zeros((3, 4)))
    client.close()


def test_killed_server_fails_the_write_naming_the_device_and_vent_is_attempted(
    pymodbus_server,
) -> None:
    port, proc = pymodbus_server
    v = valves.open(modbus_config(port))
    v.write(np.full((4, 4), 1.0e5))
    proc.kill()
    proc.wait(timeout=10)
    with pytest.raises((ConnectionError, TimeoutError), match=f"modbus 127.0.0.1:{port}"):
        for _ in range(3):  # the first write after the kill may still reach the socket buffer
            v.write(np.full((4, 4), 1.0e5))
    # The vent reconnects once: the refusal is the proof that it tried.
    with pytest.raises(ConnectionError, match=f"modbus 127.0.0.1:{port}.*connection lost"):
        v.vent()
    # With a server back on the port, the vent's reconnect succeeds and writes zeros.
    proc2 = subprocess.Popen(
        [sys.executable, "-c", SERVER, str(port), "32"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        wait_listening(port, proc2)
        client = ModbusTcpClient("127.0.0.1", port=port)
        assert client.connect()
        client.write_registers(0, [555] * 16)
        v.vent()
        assert read_holding(client) == [0] * 16
        client.close()
    finally:
        proc2.kill()
        proc2.wait(timeout=10)


def test_unreachable_terminal_fails_open_naming_it() -> None:
    port = free_port()
    with pytest.raises(ConnectionError, match=f"modbus 127.0.0.1:{port}"):
        valves.open(modbus_config(port))


def test_puj_modbus_server_against_pymodbus_client() -> None:
    server = valves.ModbusServer(0, holding=24, input=8)
    try:
        client = ModbusTcpClient("127.0.0.1", port=server.port)
        assert client.connect()
        assert not client.write_registers(2, [11, 22, 33]).isError()
        assert server.holding()[:6] == [0, 0, 11, 22, 33, 0]
        assert not client.write_register(23, 65535).isError()
        assert server.holding()[23] == 65535
        assert read_holding(client, 6) == [0, 0, 11, 22, 33, 0]
        server.set_input(3, [7, 8])
        r = client.read_input_registers(2, count=3)
        assert list(r.registers) == [0, 7, 8]
        assert client.read_holding_registers(20, count=5).isError(), "beyond the bank"
        assert server.writes == 2
        client.close()
        # And puj's own sink on it: the VTEM preset's control words.
        c = modbus_config(server.port).merged('[valves.modbus]\npreset = "festo_vtem"\n')
        c = c.merged("[valves]\nchannels = [[0,1,2,3],[4,5,6,7],[8,9,10,11],[12,13,14,15]]\n")
        with pytest.raises(puj.DeviceError, match="IllegalDataAddress"):
            valves.open(c).write(np.zeros((4, 4)))  # read-back needs 24 input registers
    finally:
        server.stop()
    with pytest.raises(RuntimeError, match="stopped"):
        server.holding()


# ---- serial ----------------------------------------------------------------------------------

SYNC = b"\xa5\x5a"


def crc16(data: bytes) -> int:
    """CRC-16/IBM-3740: binascii's CRC-CCITT with initial value 0xFFFF."""
    return binascii.crc_hqx(data, 0xFFFF)


class Board:
    """An independent firmware double: parses frames, checks CRC and sequence, acks."""

    def __init__(self, fd: int, channels: int) -> None:
        self.fd, self.channels = fd, channels
        self.frames: list[tuple[int, int, list[int]]] = []
        self.errors: list[str] = []
        self.mute = False  # stop acking (a hung board)
        self.corrupt_ack = False
        self.wrong_seq = False  # ack another frame's number
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()

    def read_exact(self, n: int, buf: bytearray) -> bytes | None:
        while len(buf) < n:
            if self.stop.is_set():
                return None
            try:
                chunk = os.read(self.fd, 256)
            except BlockingIOError:
                time.sleep(0.001)
                continue
            except OSError:
                return None
            buf.extend(chunk)
        out = bytes(buf[:n])
        del buf[:n]
        return out

    def run(self) -> None:
        buf = bytearray()
        while not self.stop.is_set():
            head = self.read_exact(8, buf)
            if head is None:
                return
            if head[:2] != SYNC or head[2] != 0x01:
                self.errors.append(f"bad header {head.hex()}")
                continue
            seq, vent_ms, n = struct.unpack_from("<HHB", head, 3)
            body = self.read_exact(2 * n + 2, buf)
            if body is None:
                return
            frame = head + body
            (crc,) = struct.unpack_from("<H", frame, len(frame) - 2)
            if crc != crc16(frame[2:-2]):
                self.errors.append(f"bad CRC in frame {seq}")
                continue
            values = list(struct.unpack_from(f"<{n}H", frame, 8))
            if self.frames and seq != (self.frames[-1][0] + 1) % 65536:
                self.errors.append(f"sequence gap {self.frames[-1][0]} -> {seq}")
            self.frames.append((seq, vent_ms, values))
            if self.mute:
                continue
            status = 0x04 if n != self.channels else 0
            ack = b"\x81" + struct.pack("<HB", (seq + 7 * self.wrong_seq) % 65536, status)
            c = crc16(ack) ^ (0x0001 if self.corrupt_ack else 0)
            os.write(self.fd, SYNC + ack + struct.pack("<H", c))


@pytest.fixture
def pty_pair(tmp_path: Path) -> Iterator[tuple[str, int]]:
    socat = shutil.which("socat")
    if socat is None:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail("socat is missing (.ci/run installs it)")
        pytest.skip("socat is not installed")
    host, board = tmp_path / "host", tmp_path / "board"
    proc = subprocess.Popen(
        [socat, f"pty,raw,echo=0,link={host}", f"pty,raw,echo=0,link={board}"],
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 10.0
        while not (host.exists() and board.exists()):
            if time.monotonic() > deadline:
                raise RuntimeError("socat made no pty pair")
            time.sleep(0.02)
        fd = os.open(board, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(fd)
        termios.tcflush(fd, termios.TCIOFLUSH)
        try:
            yield str(host), fd
        finally:
            os.close(fd)
    finally:
        proc.kill()
        proc.wait(timeout=10)


def serial_config(port: str, extra: str = "") -> puj.Config:
    return puj.Config.paper_arm().merged(
        f"""
[valves]
backend = "serial"
timeout_s = 0.5
{extra}
[valves.serial]
port = "{port}"
vent_timeout_s = 0.3
"""
    )


def test_serial_frames_carry_crc_sequence_and_scaled_values(pty_pair) -> None:
    path, fd = pty_pair
    board = Board(fd, channels=16)
    try:
        v = valves.open(serial_config(path))
        rng = np.random.default_rng(3)
        sent = []
        for _ in range(50):
            p = rng.uniform(0.0, 2.4e5, size=(4, 4))
            v.write(p)
            sent.append(np.rint(p * 0.01).astype(int).ravel().tolist())
        v.vent()
        assert board.errors == []
        assert len(board.frames) == 51
        seqs = [f[0] for f in board.frames]
        assert seqs == list(range(1, 52)), "one frame per call, numbered from 1"
        assert all(f[1] == 300 for f in board.frames), "vent timeout in ms"
        assert [f[2] for f in board.frames[:50]] == sent
        assert board.frames[-1][2] == [0] * 16
        # A board that stops answering: a timeout naming the port.
        board.mute = True
        with pytest.raises(TimeoutError, match=f"serial {path}"):
            v.write(np.zeros((4, 4)))
        board.mute = False
        board.corrupt_ack = True
        with pytest.raises(puj.DeviceError, match="bad CRC"):
            v.write(np.zeros((4, 4)))
        board.corrupt_ack = False
        board.wrong_seq = True
        with pytest.raises(puj.DeviceError, match=r"acknowledgement for frame \d+ while waiting"):
            v.write(np.zeros((4, 4)))
        board.wrong_seq = False
        v.write(np.zeros((4, 4)))
        v.close()
    finally:
        board.stop.set()
        board.thread.join(timeout=5)


def test_serial_board_with_other_channel_count_rejects(pty_pair) -> None:
    path, fd = pty_pair
    board = Board(fd, channels=8)
    try:
        v = valves.open(serial_config(path))
        with pytest.raises(puj.DeviceError, match="did not apply frame 1.*channel count"):
            v.write(np.zeros((4, 4)))
    finally:
        board.stop.set()
        board.thread.join(timeout=5)


# ---- bring-up commands ------------------------------------------------------------------------


def test_cli_set_is_clamped_and_ctrl_c_vents(tmp_path: Path) -> None:
    server = valves.ModbusServer(0, holding=16, input=16)
    try:
        cfg = tmp_path / "arm.toml"
        cfg.write_text(modbus_config(server.port, "[valves.scaling]\ndevice_max = 6000").to_toml())
        proc = subprocess.Popen(
            [*PUJ, "valves", "set", "9e5", "--chamber", "2", "3"]
            + ["--hold", "60", "--config", str(cfg)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            deadline = time.monotonic() + 30.0
            while server.writes < 3 and time.monotonic() < deadline:
                time.sleep(0.02)
            held = server.holding()
            # Segment 2, chamber 3 is channel 6; 9 bar clamped to actuation.max_pressure_pa.
            assert held[6] == 2500, held
            assert sum(held) == 2500
            proc.send_signal(signal.SIGINT)
            out, err = proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        assert proc.returncode == 130, (out, err)
        assert "clamped to 250000 Pa" in out
        assert "vented" in out
        assert server.holding() == [0] * 16
    finally:
        server.stop()


def test_cli_unresolvable_terminal_fails_naming_it_without_a_traceback(tmp_path: Path) -> None:
    cfg = tmp_path / "arm.toml"
    cfg.write_text(
        modbus_config(502)
        .merged('[valves.modbus]\naddress = "no-such-host.invalid:502"\n')
        .to_toml()
    )
    out = puj_cli("valves", "vent", "--config", str(cfg), timeout=60)
    assert out.returncode == 1, out.stdout + out.stderr
    assert "Traceback" not in out.stderr, out.stderr
    assert out.stderr.startswith("puj: ") and "no-such-host.invalid" in out.stderr, out.stderr


def test_cli_sweep_ramps_one_chamber_and_vents(tmp_path: Path) -> None:
    server = valves.ModbusServer(0, holding=16, input=16)
    try:
        cfg = tmp_path / "arm.toml"
        cfg.write_text(modbus_config(server.port).to_toml())
        from puj.cli import main

        seen: list[list[int]] = []
        stop = threading.Event()

        def watch() -> None:
            while not stop.is_set():
                seen.append(server.holding())
                time.sleep(0.005)

        t = threading.Thread(target=watch)
        t.start()
        try:
            rc = main(
                ["valves", "sweep", "--to", "1e5", "--period", "0.5", "--chamber", "1", "1"]
                + ["--rate", "40", "--config", str(cfg)]
            )
        finally:
            stop.set()
            t.join()
        assert rc == 0
        ch3 = [h[3] for h in seen]  # segment 1 chamber 1 is channel 3 in this map
        assert max(ch3) > 800 and max(ch3) <= 1000
        assert all(sum(h) == h[3] for h in seen), "only the swept chamber moves"
        assert server.holding() == [0] * 16
    finally:
        server.stop()


def test_silent_terminal_times_out_naming_it() -> None:
    # A listener that completes the TCP handshake (backlog) but never answers a request.
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(4)
        port = s.getsockname()[1]
        v = valves.open(modbus_config(port).merged("[valves]\ntimeout_s = 0.2"))
        with pytest.raises(TimeoutError, match=f"modbus 127.0.0.1:{port}: no answer within 0.2 s"):
            v.write(np.zeros((4, 4)))
