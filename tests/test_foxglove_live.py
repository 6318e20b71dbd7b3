"""The live view of ``puj run --sim --pace --live`` and ``puj-ctl run --sim --pace --live``: a
WebSocket client offering the Foxglove WebSocket protocol (``foxglove.websocket.v1``, now named
``foxglove.sdk.v1``; the ``websockets`` package, no puj code) gets ``serverInfo`` and an
``advertise`` naming the FrameTransforms channel, subscribes, and receives the transforms at the
loop's rate; a client that connects, subscribes and never reads does not slow the loop, and the
summary counts what the view dropped."""

from __future__ import annotations

import json
import re
import struct
import subprocess
import threading
import time
from pathlib import Path

import pytest

import puj

from conftest import PUJ, ctl_binary

sync_client = pytest.importorskip("websockets.sync.client")
ws_exceptions = pytest.importorskip("websockets.exceptions")

# The Foxglove WebSocket protocol, offered under both its names as Foxglove does; the server
# (the `foxglove` crate's, 0.25) answers with the current one and refuses the old name alone.
SUBPROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]
SUBPROTOCOL = "foxglove.sdk.v1"
TARGET = "0.03,-0.01,0.585"
RATE_HZ = 50.0
FRONT_ENDS = ["puj", "puj-ctl"]


def command(front: str, tmp_path: Path, duration_s: float) -> list[str]:
    """``run --sim --pace --live 127.0.0.1:0`` (any free port; the front end prints the one it
    bound) at :data:`RATE_HZ` for ``duration_s``, in ``front``'s words."""
    common = ["run", "--sim", "--pace", "--target", TARGET, "--duration", str(duration_s)]
    common += ["--live", "127.0.0.1:0"]
    if front == "puj-ctl":
        summary = tmp_path / "summary.json"
        return [str(ctl_binary()), *common, "--rate", str(RATE_HZ), "--summary-json", str(summary)]
    config = tmp_path / "arm.toml"
    config.write_text(
        puj.Config.paper_arm().merged(f"[controller]\nrate_hz = {RATE_HZ}\n").to_toml()
    )
    return [*PUJ, *common, "--config", str(config)]


def start(argv: list[str]) -> tuple[subprocess.Popen[str], int]:
    """Starts ``argv``; the process and the port of the live view it announced on stderr."""
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stderr is not None
    # A child that never announces is killed after 60 s, which ends the loop below.
    watchdog = threading.Timer(60, proc.kill)
    watchdog.start()
    for line in proc.stderr:
        m = re.search(r"live view on ws://127\.0\.0\.1:(\d+)", line)
        if m:
            watchdog.cancel()
            # Keep draining stderr so the child never blocks on it.
            threading.Thread(target=proc.stderr.read, daemon=True).start()
            return proc, int(m.group(1))
    watchdog.cancel()
    proc.kill()
    raise AssertionError(f"{argv[0]} printed no live view address")


def handshake(ws) -> dict:
    """``serverInfo``, then the ``advertise`` with ``/tf`` as FrameTransforms; subscribes to it
    as subscription 1."""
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


def finish(proc: subprocess.Popen[str]) -> str:
    """Waits for the run's end (bounded); its stdout, after checking it exited 0."""
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0, out
    return out


def summary(front: str, out: str, tmp_path: Path) -> tuple[int, int, int | None]:
    """(ticks, overruns, messages the live view dropped) from the front end's summary."""
    if front == "puj-ctl":
        s = json.loads((tmp_path / "summary.json").read_text())
        return s["ticks"], s["overruns"], (s["live_view"] or {}).get("dropped")
    m = re.search(r"^ticks (\d+), overruns (\d+),", out, re.M)
    assert m, out
    d = re.search(r"^live view: (\d+) messages dropped \(queue full\)$", out, re.M)
    return int(m.group(1)), int(m.group(2)), int(d.group(1)) if d else None


@pytest.mark.parametrize("front", FRONT_ENDS)
def test_a_client_receives_the_transforms_at_the_loops_rate(front, tmp_path):
    proc, port = start(command(front, tmp_path, 6.0))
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
        out = finish(proc)
    # About 2 s of ticks at 50 Hz, in order, one period apart in the run's time.
    assert 70 <= len(stamps) <= 130, len(stamps)
    steps = {round((b - a) * 1e-9 * RATE_HZ) for a, b in zip(stamps, stamps[1:], strict=False)}
    assert steps == {1}, steps
    ticks, overruns, dropped = summary(front, out, tmp_path)
    assert (ticks, overruns, dropped) == (300, 0, 0)


@pytest.mark.parametrize("front", FRONT_ENDS)
def test_a_client_that_never_reads_does_not_slow_the_loop(front, tmp_path):
    proc, port = start(command(front, tmp_path, 4.0))
    try:
        # Subscribes to every channel, then never reads until the run is over: with a queue of
        # one frame the client stops reading the socket as soon as one frame waits.
        url = f"ws://127.0.0.1:{port}"
        with sync_client.connect(url, subprotocols=SUBPROTOCOLS, max_queue=1) as ws:
            info = json.loads(ws.recv(timeout=5))
            assert info["op"] == "serverInfo"
            msg = json.loads(ws.recv(timeout=5))
            assert msg["op"] == "advertise"
            subs = [{"id": i, "channelId": c["id"]} for i, c in enumerate(msg["channels"])]
            assert len(subs) == 4
            ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            out = finish(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
    ticks, overruns, dropped = summary(front, out, tmp_path)
    assert ticks == 200
    assert overruns == 0
    # Counted (the summary has the line), and zero: the loop's queue never filled.
    assert dropped == 0


def test_a_client_offering_only_the_old_subprotocol_name_is_refused(tmp_path):
    """What the `foxglove` crate 0.25 serves (docs/recording.md, "The live view"): only
    ``foxglove.sdk.v1``; a client offering ``foxglove.websocket.v1`` alone gets HTTP 400."""
    proc, port = start(command("puj", tmp_path, 2.0))
    try:
        with pytest.raises(ws_exceptions.InvalidStatus) as refused:
            sync_client.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.websocket.v1"])
        assert refused.value.response.status_code == 400
    finally:
        finish(proc)


def test_the_runner_binds_its_view_names_a_bad_address_and_counts_nothing_without_one():
    """``Runner(live=…)`` from Python: the bound address, the errors of a bad or taken address,
    and ``live_dropped`` only with a view."""
    config = puj.Config.paper_arm()
    rig = puj.io.SimulatedRig.for_sim_run(config)
    runner = puj.io.Runner(config, rig, rig, live="127.0.0.1:0")
    host, port = runner.live_address
    assert host == "127.0.0.1" and port > 0
    with pytest.raises(OSError, match=f"live view 127.0.0.1:{port}"):
        puj.io.Runner(config, rig, rig, live=f"127.0.0.1:{port}")  # taken
    with pytest.raises(ValueError, match="--live.*port"):
        puj.io.Runner(config, rig, rig, live="127.0.0.1:http")
    report = runner.run([0.03, -0.01, 0.585], 0.5)
    assert (report.ticks, report.live_dropped) == (10, 0)
    plain = puj.io.Runner(config, rig, rig)
    assert plain.live_address is None
    assert plain.run([0.03, -0.01, 0.585], 0.5).live_dropped is None
