"""Fault injection against the emulated arm, for both front ends (``puj run`` and the binary
``puj-ctl run``), each a subprocess on the real drivers over 127.0.0.1:

* motion capture frozen (the emulator's stream paused for good);
* frames dropped for longer than ``safety.hold_s`` (the stream paused, then resumed);
* the emulator killed (``puj emulate``, SIGKILL);
* a Modbus peer that stops answering (a TCP relay to the emulator's valves that goes silent);
* a NatNet peer that sends garbage (a UDP relay to the emulator's stream that starts sending
  random bytes, and one that answers the handshake with them).

Each run must end vented — the emulator's holding registers read back as zero by pymodbus —
or say truthfully that it could not, naming the device, with the documented exit status
(``docs/puj-ctl.md``, the README's CLI section). Each test measures the time from the fault to
the vent (the registers at zero) and to the exit; ``docs/faults.md`` has the table, written to
``$PUJ_FAULTS_TABLE`` (Markdown) when that is set.

The emulator runs in-process (``puj.io.Emulator``) where the test needs its stream switch or
its registers, as the subprocess ``puj emulate`` where it is killed. Runs are 20 s long and end
within a second or two of the fault, so a vent that came only from the end of the run fails.
"""

from __future__ import annotations

import json
import os
import random
import re
import selectors
import signal
import socket
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

import puj
from puj.io import Emulator

from conftest import EMULATED_CONFIG, PUJ, at_ports, ctl_binary, kill, require

require("pymodbus")
from pymodbus.client import ModbusTcpClient  # noqa: E402

FRONT_ENDS = ["puj run", "puj-ctl run"]
TARGET = "0.05,0,0.58"
DURATION_S = 20.0
EXIT_FAULT = {"puj run": 1, "puj-ctl run": 1}  # a fault latched, the valves vented
# The valves could not be vented (or a device did not open): puj-ctl's device status; puj has
# one status for every failure.
EXIT_DEVICE = {"puj run": 1, "puj-ctl run": 4}
HOLD_S = 0.25  # [safety] hold_s (default)
STALE_AFTER_S = 0.25  # [mocap] stale_after_s of configs/emulated.toml
# Fault → vent and fault → exit, at most: the deadline of the fault (stale_after_s, hold_s, a
# valve timeout) plus margin for a loaded machine. A vent only at the end of the run is 20 s.
PROMPT_S = 3.0

#: The rows of docs/faults.md: (fault, front end, what happened, fault → vent, → exit, status).
RESULTS: list[tuple[str, str, str, str, str, int]] = []


@pytest.fixture(scope="module", autouse=True)
def table() -> Iterator[None]:
    """Writes the measured rows as a Markdown table to ``$PUJ_FAULTS_TABLE``, if set."""
    yield
    path = os.environ.get("PUJ_FAULTS_TABLE")
    if path and RESULTS:
        lines = [
            "| fault | front end | what happens | fault → vent | fault → exit | exit |",
            "|---|---|---|---:|---:|---:|",
        ]
        lines += [f"| {f} | `{fe}` | {w} | {v} | {x} | {c} |" for f, fe, w, v, x, c in RESULTS]
        Path(path).write_text("\n".join(lines) + "\n")


@dataclass
class Ended:
    """How a front end's run ended after a fault injected at ``t_fault`` (monotonic s)."""

    front: str
    code: int
    stdout: str
    stderr: str
    vent_s: float | None  # fault → every register zero (None: never, or not observed)
    exit_s: float  # fault → the process exited
    summary: dict[str, Any] | None  # puj-ctl's --summary-json

    def fault_line(self) -> str:
        m = re.search(r"^FAULT: (.*)$", self.stdout, re.M)
        assert m is not None, self.dump()
        return m.group(1)

    def dump(self) -> str:
        return f"{self.front}: exit {self.code}\n{self.stdout}\n{self.stderr}"

    def row(self, fault: str, what: str, from_start: bool = False) -> None:
        """A row of the table; ``from_start``: the times count from the start of the process
        (a fault there from the beginning)."""
        ms = lambda s: "—" if s is None else f"{s * 1e3:.0f} ms"  # noqa: E731
        exit_s = ms(self.exit_s) + (" from the start" if from_start else "")
        RESULTS.append((fault, self.front, what, ms(self.vent_s), exit_s, self.code))


def config_file(tmp_path: Path, config: puj.Config) -> Path:
    path = tmp_path / "run.toml"
    path.write_text(config.to_toml())
    return path


def start(front: str, cfg: Path, tmp_path: Path) -> subprocess.Popen[str]:
    """``front`` (``"puj run"`` or ``"puj-ctl run"``) on the drivers of ``cfg``, 20 s."""
    args = ["--config", str(cfg), "--target", TARGET, "--duration", str(DURATION_S)]
    if front == "puj run":
        cmd = [*PUJ, "run", *args]
    else:
        cmd = [str(ctl_binary()), "run", *args, "--summary-json", str(tmp_path / "summary.json")]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_pressurized(run: subprocess.Popen[str], registers: Callable[[], list[int]]) -> None:
    """Until the run commands pressure (at most 30 s: a loaded machine starts Python slowly)."""
    deadline = time.monotonic() + 30
    while not any(registers()):
        if run.poll() is not None:
            out, err = run.communicate()
            raise AssertionError(f"the run ended before commanding pressure:\n{out}\n{err}")
        assert time.monotonic() < deadline, "the run never pressurized the emulated valves"
        time.sleep(0.005)


def watch(
    front: str,
    run: subprocess.Popen[str],
    t_fault: float,
    tmp_path: Path,
    registers: Callable[[], list[int] | None] | None = None,
) -> Ended:
    """Waits for ``run`` to exit (at most 30 s), polling ``registers`` for the vent."""
    vent_s = None
    deadline = t_fault + 30
    while run.poll() is None:
        assert time.monotonic() < deadline, "the run did not end after the fault"
        if vent_s is None and registers is not None:
            regs = registers()
            if regs is not None and not any(regs):
                vent_s = time.monotonic() - t_fault
        time.sleep(0.002)
    exit_s = time.monotonic() - t_fault
    if vent_s is None and registers is not None:
        regs = registers()
        if regs is not None and not any(regs):
            vent_s = exit_s  # vented as the process ended (between two polls)
    stdout, stderr = run.communicate(timeout=10)
    summary = None
    path = tmp_path / "summary.json"
    if front == "puj-ctl run" and path.is_file():
        summary = json.loads(path.read_text())
    ended = Ended(front, run.returncode, stdout, stderr, vent_s, exit_s, summary)
    assert "Traceback" not in stderr and "panicked" not in stderr, ended.dump()
    return ended


def pymodbus_holding(port: int) -> list[int]:
    """The 16 holding registers as an independent Modbus client reads them."""
    client = ModbusTcpClient("127.0.0.1", port=port)
    assert client.connect()
    try:
        r = client.read_holding_registers(0, count=16)
        assert not r.isError(), r
        return list(r.registers)
    finally:
        client.close()


def assert_vented(e: Ended) -> None:
    """The front end says the valves were vented, and nothing about a failed vent."""
    assert "the valves were vented" in e.stdout, e.dump()
    assert not re.search(r"(?i)vent\w* (attempts?; the last )?failed", e.stdout), e.dump()
    if e.summary is not None:
        assert e.summary["vent"]["ok"] is True, e.summary


def assert_not_vented(e: Ended, device: str) -> None:
    """The front end says the vent failed, naming ``device``, and never that it vented."""
    assert "the valves were vented" not in e.stdout, e.dump()
    assert re.search(rf"(?i)fail\w*.*: {re.escape(device)}", e.stdout), e.dump()
    if e.summary is not None:
        vent = e.summary["vent"]
        assert vent["ok"] is False and device in vent["error"], vent
        assert vent["attempts"] >= 1, vent
    # Both say it on stderr too, naming the device: the message of the exit status.
    assert re.search(
        rf"^puj(-ctl)?: the valves may not be vented: .*{re.escape(device)}", e.stderr, re.M
    ), e.dump()


# ---- motion capture frozen, frames dropped -------------------------------------------------


@pytest.mark.parametrize("front", FRONT_ENDS)
def test_frozen_motion_capture_vents_naming_the_stream(front, tmp_path):
    """The stream stops for good: the source's deadline (``mocap.stale_after_s``) fails it,
    naming the NatNet server; the run vents at once and exits with the fault status."""
    with Emulator(EMULATED_CONFIG, noise_m=0.0) as emu:
        ports = emu.ports
        run = start(front, config_file(tmp_path, at_ports(ports)), tmp_path)
        try:
            wait_pressurized(run, emu.registers)
            t_fault = time.monotonic()
            emu.set_streaming(False)
            e = watch(front, run, t_fault, tmp_path, emu.registers)
        finally:
            kill(run)
        assert e.code == EXIT_FAULT[front], e.dump()
        assert f"natnet 127.0.0.1:{ports['command']}" in e.fault_line(), e.dump()
        assert_vented(e)
        assert pymodbus_holding(ports["modbus"]) == [0] * 16
        assert e.vent_s is not None and e.vent_s < PROMPT_S, e.vent_s
        assert e.exit_s < PROMPT_S, e.exit_s
        e.row("motion capture frozen", f"source fails after `stale_after_s` → {e.fault_line()}")


@pytest.mark.parametrize("front", FRONT_ENDS)
def test_frames_dropped_longer_than_hold_s_latch_a_fault_that_stays_vented(front, tmp_path):
    """The stream pauses for 1 s, longer than ``hold_s``, under a source deadline longer than
    the pause: the supervisor holds, then latches a fault after ``hold_s`` and vents; the frames
    that come back do not re-pressurize the arm."""
    with Emulator(EMULATED_CONFIG, noise_m=0.0) as emu:
        ports = emu.ports
        config = at_ports(ports).merged(
            f"[mocap]\nstale_after_s = 5.0\n[safety]\nhold_s = {HOLD_S}\n"
        )
        run = start(front, config_file(tmp_path, config), tmp_path)
        try:
            wait_pressurized(run, emu.registers)
            t_fault = time.monotonic()
            emu.set_streaming(False)
            resume = threading.Timer(1.0, emu.set_streaming, args=(True,))
            resume.start()
            try:
                e = watch(front, run, t_fault, tmp_path, emu.registers)
            finally:
                resume.cancel()
        finally:
            kill(run)
        assert e.code == EXIT_FAULT[front], e.dump()
        assert "hold_s" in e.fault_line() and "stale" in e.fault_line(), e.dump()
        assert_vented(e)
        assert e.vent_s is not None and HOLD_S <= e.vent_s < PROMPT_S, e.vent_s
        emu.set_streaming(True)
        time.sleep(0.2)  # frames flow again; the run is over and the valves stay vented
        assert pymodbus_holding(ports["modbus"]) == [0] * 16
        e.row(f"frames dropped for 1 s > `hold_s` = {HOLD_S} s", f"hold → {e.fault_line()}")


# ---- the emulator killed --------------------------------------------------------------------


@pytest.mark.parametrize("front", FRONT_ENDS)
def test_killed_emulator_is_reported_as_not_vented_naming_the_valves(front, emulator, tmp_path):
    """``puj emulate`` dies (SIGKILL): the next valve write fails, the run latches a fault, and
    every vent is refused — nothing listens any more. The front end must say so, naming the
    valves, and exit with the device status."""
    emu, ports, cfg = emulator
    modbus = f"modbus 127.0.0.1:{ports['modbus']}"
    client = ModbusTcpClient("127.0.0.1", port=ports["modbus"])
    assert client.connect()
    run = start(front, cfg, tmp_path)
    try:
        wait_pressurized(run, lambda: pymodbus_holding(ports["modbus"]))
        client.close()
        t_fault = time.monotonic()
        emu.send_signal(signal.SIGKILL)
        e = watch(front, run, t_fault, tmp_path)
    finally:
        kill(run)
        client.close()
    assert e.code == EXIT_DEVICE[front], e.dump()
    names = [modbus, f"natnet 127.0.0.1:{ports['command']}"]
    assert any(n in e.fault_line() for n in names), e.dump()
    assert_not_vented(e, modbus)
    assert e.exit_s < PROMPT_S, e.exit_s
    e.row("emulator killed (SIGKILL)", f"{e.fault_line()}")


@pytest.mark.parametrize("front", FRONT_ENDS)
def test_frozen_emulator_is_reported_as_not_vented_naming_the_valves(front, emulator, tmp_path):
    """``puj emulate`` hangs (SIGSTOP): its sockets stay open, nothing answers. The valve write
    times out first (``valves.timeout_s`` < ``mocap.stale_after_s``), every vent times out
    too, and the front end must say so, naming the valves, with the device status."""
    emu, ports, cfg = emulator
    modbus = f"modbus 127.0.0.1:{ports['modbus']}"
    run = start(front, cfg, tmp_path)
    try:
        wait_pressurized(run, lambda: pymodbus_holding(ports["modbus"]))
        t_fault = time.monotonic()
        emu.send_signal(signal.SIGSTOP)
        e = watch(front, run, t_fault, tmp_path)
    finally:
        kill(run)
    assert e.code == EXIT_DEVICE[front], e.dump()
    assert modbus in e.fault_line() and "no answer within 0.1 s" in e.fault_line(), e.dump()
    assert_not_vented(e, modbus)
    assert e.exit_s < PROMPT_S, e.exit_s
    e.row("emulator frozen (SIGSTOP)", f"{e.fault_line()}; every vent times out")


# ---- a Modbus peer that stops answering -----------------------------------------------------


class SilentModbus:
    """A TCP relay to a Modbus server that goes silent on ``silence()``: from then on it
    accepts connections and reads requests but never answers, as a hung valve terminal."""

    def __init__(self, upstream_port: int) -> None:
        self.upstream = upstream_port
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.port = self.listener.getsockname()[1]
        self.silent = threading.Event()
        self.closed = threading.Event()
        self.sockets: list[socket.socket] = [self.listener]
        self.threads = [threading.Thread(target=self._accept, daemon=True)]
        self.threads[0].start()

    def silence(self) -> None:
        self.silent.set()

    def _accept(self) -> None:
        while not self.closed.is_set():
            try:
                conn, _ = self.listener.accept()
            except OSError:
                return
            self.sockets.append(conn)
            if self.silent.is_set():
                self._spawn(conn, None)
                continue
            up = socket.create_connection(("127.0.0.1", self.upstream))
            self.sockets.append(up)
            self._spawn(conn, up)
            self._spawn(up, conn)

    def _spawn(self, src: socket.socket, dst: socket.socket | None) -> None:
        t = threading.Thread(target=self._pump, args=(src, dst), daemon=True)
        self.threads.append(t)
        t.start()

    def _pump(self, src: socket.socket, dst: socket.socket | None) -> None:
        while True:
            try:
                data = src.recv(4096)
            except OSError:
                return
            if not data:
                return
            if dst is not None and not self.silent.is_set():
                try:
                    dst.sendall(data)
                except OSError:
                    return

    def close(self) -> None:
        self.closed.set()
        for s in self.sockets:
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            s.close()
        for t in self.threads:
            t.join(timeout=2)


@pytest.mark.parametrize("front", FRONT_ENDS)
def test_modbus_peer_that_stops_answering_is_reported_as_not_vented(front, tmp_path):
    """The valve terminal stops answering mid-run: the write times out (``valves.timeout_s``),
    the run latches a fault, and every vent times out as well. The registers still hold the
    last command — the arm is pressurized — and the front end must say the vent failed, naming
    the terminal, with the device status."""
    with Emulator(EMULATED_CONFIG, noise_m=0.0) as emu:
        ports = emu.ports
        relay = SilentModbus(ports["modbus"])
        modbus = f"modbus 127.0.0.1:{relay.port}"
        config = at_ports(ports).merged(f"[valves.modbus]\nport = {relay.port}\n")
        run = start(front, config_file(tmp_path, config), tmp_path)
        try:
            wait_pressurized(run, emu.registers)
            t_fault = time.monotonic()
            relay.silence()
            e = watch(front, run, t_fault, tmp_path, emu.registers)
        finally:
            kill(run)
            relay.close()
        assert e.code == EXIT_DEVICE[front], e.dump()
        assert modbus in e.fault_line() and "no answer within 0.1 s" in e.fault_line(), e.dump()
        assert_not_vented(e, modbus)
        # Truthful: the zeros never reached the valves.
        assert any(pymodbus_holding(ports["modbus"])), "the vent got through after all"
        assert e.vent_s is None
        assert e.exit_s < PROMPT_S, e.exit_s
        e.row("Modbus peer stops answering", f"{e.fault_line()}; every vent times out")


@pytest.mark.parametrize("front", FRONT_ENDS)
def test_modbus_peer_that_never_answers_fails_the_first_write_naming_it(front, tmp_path):
    """A listener that accepts and never answers: the connection opens, the first write times
    out, and the run ends at once, saying the vent failed too, with the device status."""
    with Emulator(EMULATED_CONFIG, noise_m=0.0) as emu:
        ports = emu.ports
        relay = SilentModbus(ports["modbus"])
        relay.silence()
        modbus = f"modbus 127.0.0.1:{relay.port}"
        config = at_ports(ports).merged(f"[valves.modbus]\nport = {relay.port}\n")
        t_start = time.monotonic()
        run = start(front, config_file(tmp_path, config), tmp_path)
        try:
            e = watch(front, run, t_start, tmp_path)
        finally:
            kill(run)
            relay.close()
        assert e.code == EXIT_DEVICE[front], e.dump()
        assert modbus in e.fault_line() and "no answer within 0.1 s" in e.fault_line(), e.dump()
        assert_not_vented(e, modbus)
        e.row("Modbus peer never answers", f"{e.fault_line()}", from_start=True)


# ---- a NatNet peer that sends garbage -------------------------------------------------------


class GarbageNatNet:
    """A UDP relay in front of a NatNet server's command port (one upstream socket per client
    socket, so the server's unicast frames and replies come back through it). Once
    ``garble()`` is called — or from the start with ``garbled=True`` — every datagram that
    would go to a client is replaced by random bytes of random length (seeded)."""

    def __init__(self, server_port: int | None, garbled: bool = False) -> None:
        self.server = ("127.0.0.1", server_port) if server_port is not None else None
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.garbled = threading.Event()
        if garbled:
            self.garbled.set()
        self.rng = random.Random(18)
        self.sent = 0
        self.selector = selectors.DefaultSelector()
        self.selector.register(self.sock, selectors.EVENT_READ, None)
        self.upstream: dict[tuple[str, int], socket.socket] = {}
        self.closed = threading.Event()
        self.thread = threading.Thread(target=self._relay, daemon=True)
        self.thread.start()

    def garble(self) -> None:
        self.garbled.set()

    def _garbage(self) -> bytes:
        return self.rng.randbytes(self.rng.randrange(1, 300))

    def _to_client(self, data: bytes, client: tuple[str, int]) -> None:
        if self.garbled.is_set():
            data = self._garbage()
            self.sent += 1
        self.sock.sendto(data, client)

    def _relay(self) -> None:
        while not self.closed.is_set():
            for key, _ in self.selector.select(timeout=0.05):
                s: socket.socket = key.fileobj  # type: ignore[assignment]
                try:
                    data, addr = s.recvfrom(65536)
                except OSError:
                    continue
                if key.data is not None:  # from the server, for the client key.data
                    self._to_client(data, key.data)
                elif self.server is None:  # no server: answer every request with garbage
                    self._to_client(data, addr)
                else:
                    up = self.upstream.get(addr)
                    if up is None:
                        up = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                        up.bind(("127.0.0.1", 0))
                        self.upstream[addr] = up
                        self.selector.register(up, selectors.EVENT_READ, addr)
                    up.sendto(data, self.server)

    def close(self) -> None:
        self.closed.set()
        self.thread.join(timeout=2)
        for s in [self.sock, *self.upstream.values()]:
            s.close()
        self.selector.close()


def garbage_config(ports: dict[str, int], relay: GarbageNatNet) -> puj.Config:
    return at_ports(ports).merged(f"[mocap]\ncommand_port = {relay.port}\n")


@pytest.mark.parametrize("front", FRONT_ENDS)
def test_natnet_peer_that_starts_sending_garbage_vents_naming_the_stream(front, tmp_path):
    """The NatNet stream turns to random bytes mid-run: no frame decodes, the source fails after
    ``mocap.stale_after_s`` saying the packets were undecodable (they did come), and the run
    vents through the valves that still answer."""
    with Emulator(EMULATED_CONFIG, noise_m=0.0) as emu:
        ports = emu.ports
        relay = GarbageNatNet(ports["command"])
        natnet = f"natnet 127.0.0.1:{relay.port}"
        run = start(front, config_file(tmp_path, garbage_config(ports, relay)), tmp_path)
        try:
            wait_pressurized(run, emu.registers)
            t_fault = time.monotonic()
            relay.garble()
            e = watch(front, run, t_fault, tmp_path, emu.registers)
        finally:
            kill(run)
            relay.close()
        assert relay.sent > 10, "the relay sent no garbage"
        assert e.code == EXIT_FAULT[front], e.dump()
        assert natnet in e.fault_line() and "undecodable" in e.fault_line(), e.dump()
        assert_vented(e)
        assert pymodbus_holding(ports["modbus"]) == [0] * 16
        assert e.vent_s is not None and e.vent_s < PROMPT_S, e.vent_s
        assert e.exit_s < PROMPT_S, e.exit_s
        e.row("NatNet peer sends garbage mid-run", f"{e.fault_line()}")


@pytest.mark.parametrize("front", FRONT_ENDS)
def test_natnet_peer_that_answers_the_handshake_with_garbage_is_named(front, tmp_path):
    """A peer on the command port that answers CONNECT with random bytes: the run does not
    start, the message names the server and shows the bytes, and nothing was commanded."""
    with Emulator(EMULATED_CONFIG, noise_m=0.0) as emu:
        ports = emu.ports
        relay = GarbageNatNet(None, garbled=True)
        natnet = f"natnet 127.0.0.1:{relay.port}"
        t_start = time.monotonic()
        run = start(front, config_file(tmp_path, garbage_config(ports, relay)), tmp_path)
        try:
            e = watch(front, run, t_start, tmp_path)
        finally:
            kill(run)
            relay.close()
        assert e.code == EXIT_DEVICE[front], e.dump()
        assert e.stdout == "", "nothing ran, so there is no summary"
        message = e.stderr.strip().splitlines()[-1]
        assert natnet in message and "undecodable reply to CONNECT" in message, e.dump()
        assert re.search(r"first bytes( [0-9a-f]{2})+", message), e.dump()
        assert emu.registers() == [0] * 16
        e.row("NatNet peer answers the handshake with garbage", message, from_start=True)
