"""The live view of ``puj-ctl run --sim --pace --live``: a WebSocket client offering the
Foxglove WebSocket protocol (``foxglove.websocket.v1``, now named ``foxglove.sdk.v1``; the
``websockets`` package, no puj code) gets ``serverInfo`` and an
``advertise`` naming the FrameTransforms channel, subscribes, and receives the transforms at the
loop's rate; a client that connects, subscribes and never reads does not slow the loop."""

from __future__ import annotations

import json
import re
import struct
import subprocess
import threading
import time

import pytest
from test_ctl import ctl_binary

sync_client = pytest.importorskip("websockets.sync.client")

# The Foxglove WebSocket protocol, offered under both its names as Foxglove does; the server
# (the `foxglove` crate's) answers with the current one.
SUBPROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]
SUBPROTOCOL = "foxglove.sdk.v1"
TARGET = "0.03,-0.01,0.585"


def start(tmp_path, rate_hz: float, duration_s: float):
    """``puj-ctl run --sim --pace --live 127.0.0.1:0``: the process and the view's port."""
    summary = tmp_path / "summary.json"
    proc = subprocess.Popen(
        [str(ctl_binary()), "run", "--sim", "--pace", "--target", TARGET]
        + ["--rate", str(rate_hz), "--duration", str(duration_s)]
        + ["--live", "127.0.0.1:0", "--summary-json", str(summary)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stderr is not None
    for line in proc.stderr:
        m = re.search(r"live view on ws://127\.0\.0\.1:(\d+)", line)
        if m:
            # Keep draining stderr so the child never blocks on it.
            threading.Thread(target=proc.stderr.read, daemon=True).start()
            return proc, int(m.group(1)), summary
    proc.kill()
    raise AssertionError("puj-ctl printed no live view address")


def handshake(ws) -> dict:
    info = json.loads(ws.recv(timeout=5))
    assert info["op"] == "serverInfo"
    while True:
        msg = json.loads(ws.recv(timeout=5))
        if msg["op"] == "advertise":
            break
    tf = next(c for c in msg["channels"] if c["topic"] == "/tf")
    assert tf["schemaName"] == "foxglove.FrameTransforms" and tf["encoding"] == "protobuf"
    ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": tf["id"]}]}))
    return tf


def finish(proc) -> None:
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0, out


def test_a_client_receives_the_transforms_at_the_loops_rate(tmp_path):
    rate = 50.0
    proc, port, summary = start(tmp_path, rate, 6.0)
    try:
        with sync_client.connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS) as ws:
            assert ws.subprotocol == SUBPROTOCOL
            handshake(ws)
            stamps = []
            t0 = time.monotonic()
            while time.monotonic() - t0 < 2.0:
                data = ws.recv(timeout=5)
                if isinstance(data, bytes) and data[0] == 1:  # message data
                    (sub,) = struct.unpack_from("<I", data, 1)
                    assert sub == 1
                    stamps.append(struct.unpack_from("<Q", data, 5)[0])
    finally:
        finish(proc)
    # About 2 s of ticks at 50 Hz, in order, one period apart in the run's time.
    assert 70 <= len(stamps) <= 130, len(stamps)
    steps = {round((b - a) * 1e-9 * rate) for a, b in zip(stamps, stamps[1:], strict=False)}
    assert steps == {1}, steps
    s = json.loads(summary.read_text())
    assert s["live_view"] == {"dropped": 0}
    assert s["overruns"] == 0


def test_a_client_that_never_reads_does_not_slow_the_loop(tmp_path):
    proc, port, summary = start(tmp_path, 50.0, 4.0)
    try:
        # Subscribes to every channel, then never reads until the run is over.
        with sync_client.connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS) as ws:
            info = json.loads(ws.recv(timeout=5))
            assert info["op"] == "serverInfo"
            msg = json.loads(ws.recv(timeout=5))
            assert msg["op"] == "advertise"
            subs = [{"id": i, "channelId": c["id"]} for i, c in enumerate(msg["channels"])]
            ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            finish(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
    s = json.loads(summary.read_text())
    assert s["ticks"] == 200
    assert s["overruns"] == 0
    assert s["live_view"]["dropped"] == 0  # the loop's queue never filled: counted, zero
