"""NaturalPoint's own NatNet SDK Python client (PyPI ``natnetsdk``) against ``puj emulate``.

The SDK client is where labs start from: in unicast it subscribes with a KEEPALIVE that is the
4-byte header with size 0 plus a trailing NUL, sent from its command socket, and reads the frames
there. It runs in a process of its own (its ``shutdown()`` can block joining a thread), ended by
``os._exit`` after a bounded time, and killed if it outlives that. Everything is on 127.0.0.1.

What the SDK decodes is compared with what the emulator serves, read by puj's decoder from a
socket of this process subscribed to the same stream: the same frames (by frame number) carry the
same bodies with bit-identical positions and rotations.
"""

from __future__ import annotations

import json
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from puj.drivers import natnet

from conftest import kill, require

require("natnetsdk")

# The SDK's client, unicast, on the emulator's command port: records the rigid bodies of each
# frame until it has `frames` of them or `seconds` passed, writes them as JSON, exits at once.
SDK_CLIENT = r"""
import json, os, sys, time
from natnetsdk.NatNetClient import NatNetClient

port, out, want, seconds = int(sys.argv[1]), sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
client = NatNetClient()
client.set_client_address("127.0.0.1")
client.set_server_address("127.0.0.1")
client.set_use_multicast(False)
client.command_port = port
client.set_print_level(0)
bodies, frames = [], {}
client.rigid_body_listener = lambda i, pos, rot: bodies.append([i, list(pos), list(rot)])

def on_frame(d):
    frames[d["frame_number"]] = bodies[:]
    bodies.clear()

client.new_frame_listener = on_frame
ok = client.run()
deadline = time.monotonic() + seconds
while ok and len(frames) < want and time.monotonic() < deadline:
    time.sleep(0.01)
try:
    # A copy: the SDK's data thread goes on adding frames while this one writes.
    got = dict(frames)
    with open(out, "w") as f:
        json.dump(
            {"run": ok, "connected": client.connected(), "server": client.get_application_name(),
             "version": client.get_nat_net_version_server(), "frames": got},
            f,
        )
finally:
    os._exit(0)  # the SDK's threads are not daemons: without this the process never ends
"""


def _packet(message_id: int, payload: bytes = b"") -> bytes:
    return struct.pack("<HH", message_id, len(payload)) + payload


def _ask(sock: socket.socket, to: tuple[str, int], request: bytes, kind: str, version) -> Any:
    """Sends `request` until a reply of `kind` comes back (at most 5 s); returns it decoded."""
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        sock.sendto(request, to)
        try:
            while True:
                m = natnet.decode(sock.recv(65536), version)
                if m["kind"] == kind:
                    return m
        except TimeoutError:
            pass
    raise AssertionError(f"the emulator sent no {kind}")


def test_natnet_sdk_client_receives_the_emulated_frames_in_unicast(emulator, tmp_path: Path):
    _, ports, _ = emulator
    server = ("127.0.0.1", ports["command"])
    # puj's view of the stream: a socket of this process, subscribed like the SDK.
    own = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    own.bind(("127.0.0.1", 0))
    own.settimeout(0.1)
    connect = b"puj test".ljust(256, b"\0") + bytes([0, 1, 0, 0, 4, 1, 0, 0])
    info = _ask(own, server, _packet(0, connect), "server_info", (3, 0))
    version = tuple(info["natnet_version"][:2])
    defs = _ask(own, server, _packet(4), "model_defs", version)
    ids = {d["name"]: d["id"] for d in defs["descriptions"] if d["type"] == "rigid_body"}
    assert len(ids) == 5, defs

    out, log = tmp_path / "sdk.json", tmp_path / "sdk.log"
    served: dict[int, dict[int, tuple[list[float], list[float]]]] = {}

    def sdk_log() -> str:
        """The client's output without its per-frame lines."""
        lines = log.read_text().splitlines()
        return "\n".join(line for line in lines if line and not line.startswith("MoCap Frame"))

    with open(log, "w") as log_file:
        sdk = subprocess.Popen(
            [sys.executable, "-c", SDK_CLIENT, str(ports["command"]), str(out), "60", "10"],
            stdout=log_file,
            stderr=subprocess.STDOUT,
            text=True,
        )
        try:
            keepalive_at = 0.0
            deadline = time.monotonic() + 30  # the client's own bound is 10 s
            while sdk.poll() is None and time.monotonic() < deadline:
                if time.monotonic() >= keepalive_at:
                    own.sendto(_packet(10), server)
                    keepalive_at = time.monotonic() + 1.0
                try:
                    m = natnet.decode(own.recv(65536), version)
                except TimeoutError:
                    continue
                if m["kind"] == "frame_of_data":
                    served[m["frame_number"]] = {
                        b["id"]: (list(b["position"]), list(b["rotation"]))
                        for b in m["rigid_bodies"]
                    }
            assert sdk.poll() == 0, f"the SDK client did not finish cleanly: {sdk_log()}"
        finally:
            kill(sdk)
            own.close()

    got = json.loads(out.read_text())
    assert got["run"] and got["connected"], sdk_log()
    assert list(got["version"][:2]) == list(version)
    frames = {int(n): bodies for n, bodies in got["frames"].items()}
    assert len(frames) >= 30, f"the SDK client received {len(frames)} frames: {sdk_log()}"
    for bodies in frames.values():
        assert sorted(b[0] for b in bodies) == sorted(ids.values())
    common = sorted(set(frames) & set(served))
    assert len(common) >= 10, (sorted(frames)[:5], sorted(served)[:5])
    for n in common:
        sdk_bodies = {i: (pos, rot) for i, pos, rot in frames[n]}
        assert sdk_bodies == served[n], f"frame {n}"
    # Plausible: the arm at rest hangs straight, its bodies one segment length (0.15 m) apart.
    order = [ids[k] for k in ("base", "segment1", "segment2", "segment3", "segment4")]
    positions = np.array([dict((i, p) for i, p, _ in frames[common[-1]])[i] for i in order])
    gaps = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    assert np.allclose(gaps, 0.15, atol=0.01), gaps
