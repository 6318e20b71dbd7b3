"""The recording format from Python: files written by the Rust recorder, read by the pure-Python
reader ``puj.recording`` (the ``mcap`` package's non-seeking reader and numpy), checked value for
value (bit for bit) against the synthetic generator re-implemented here from its documentation;
files cut anywhere and a writer killed with SIGKILL. The files come from the test-only example
``write_synthetic`` of puj-io (feature ``test-util``), built once per session with cargo."""

import json
import math
import os
import shutil
import signal
import struct
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.exceptions import McapError

from puj.recording import read

from conftest import puj_cli

MASK = (1 << 64) - 1
CONFIG = "# config text\n[arm]\nn = 4 # µ → ü\n"


class SplitMix64:
    """Steele, Lea & Flood's SplitMix64."""

    def __init__(self, state: int):
        self.state = state & MASK

    def __call__(self) -> int:
        self.state = (self.state + 0x9E3779B97F4A7C15) & MASK
        z = self.state
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
        return z ^ (z >> 31)


def synthetic(n: int, truth: bool, seed: int, i: int) -> dict:
    """Tick ``i`` of the synthetic recording as documented in ``puj_io::record::synthetic_tick``:
    floats as their 64-bit patterns, flags as bools."""
    g = SplitMix64(seed ^ ((i * 0xD1B54A32D192ED03) & MASK))
    e: dict = {"tick": i}

    def floats(k):
        return [g() for _ in range(k)]

    def flag():
        return bool(g() & 1)

    e["now_s"], e["dt_s"], e["lateness_s"], e["stamp_s"] = floats(4)
    e["has_device_stamp"] = flag()
    if e["has_device_stamp"]:
        e["device_stamp_s"] = g()
    e["seq"] = g()
    e["frames"] = floats((n + 1) * 12)
    e["valid"] = [flag() for _ in range(n + 1)]
    e["fresh"] = flag()
    e["target"] = floats(12)
    e["target_is_pose"] = flag()
    e["has_target_velocity"] = flag()
    if e["has_target_velocity"]:
        e["target_velocity"] = floats(6)
    e["controller_ran"] = flag()
    e["command_raw"] = floats(n * 4)
    e["command"] = floats(n * 4)
    e["safety_state"] = g() % 4
    e["position_error_m"], e["orientation_error_rad"], e["damping"] = floats(3)
    e["pressure_limited"] = flag()
    e["rate_limited"] = flag()
    e["timings_ns"] = [g() & 0xFFFFFFFF for _ in range(7)]
    e["has_truth"] = truth and flag()
    if e["has_truth"]:
        e["truth"] = floats((n + 1) * 12)
    e["q_hat"] = floats(4 * n)
    (e["load_kg"],) = floats(1)
    return e


ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def writer() -> str:
    """Path of the ``write_synthetic`` example, built (release) once per session."""
    cargo = shutil.which("cargo") or shutil.which("cargo", path=str(Path.home() / ".cargo" / "bin"))
    if cargo is None:
        pytest.skip("cargo is not installed: the synthetic recordings come from a puj-io example")
    cmd = [
        cargo,
        "build",
        "-p",
        "puj-io",
        "--example",
        "write_synthetic",
        "--features",
        "test-util",
        "--profile",
        "ci",  # scripts/check.sh's test build: its dependencies are built already
        "--locked",
        "--message-format=json-render-diagnostics",
    ]
    out = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.PIPE, text=True, check=True).stdout
    for line in out.splitlines():
        msg = json.loads(line)
        if msg.get("reason") == "compiler-artifact" and msg["target"]["name"] == "write_synthetic":
            if msg.get("executable"):
                return msg["executable"]
    raise AssertionError("cargo built no write_synthetic executable")


def write_test_recording(
    writer: str,
    path: os.PathLike[str] | str,
    n_ticks: int,
    seed: int,
    *,
    n_segments: int = 4,
    truth: bool = True,
    period_s: float = 0.0,
    config_text: str = "",
) -> None:
    """Writes ``n_ticks`` ticks of the synthetic recording to ``path`` (finished file)."""
    subprocess.run(
        writer_args(writer, path, n_ticks, seed, n_segments, truth, period_s, config_text),
        check=True,
    )


def writer_args(writer, path, n_ticks, seed, n_segments, truth, period_s, config_text=""):
    args = [writer, str(path), str(n_ticks), str(seed), "--n-segments", str(n_segments)]
    args += ["--period-s", repr(period_s), "--config-text", config_text]
    return args + ([] if truth else ["--no-truth"])


def bits(a) -> list[int]:
    return [int(x) for x in np.ascontiguousarray(a, dtype=np.float64).view(np.uint64).ravel()]


def pose_rows(a) -> list[int]:
    """Bit patterns of rows 0..2 of ``(..., 4, 4)`` matrices; the last rows must be [0, 0, 0, 1]."""
    a = np.asarray(a)
    np.testing.assert_array_equal(
        a[..., 3, :], np.broadcast_to([0.0, 0.0, 0.0, 1.0], a[..., 3, :].shape)
    )
    return bits(a[..., :3, :])


def check_tick(rec, k: int, e: dict) -> None:
    t = {name: a[k] for name, a in rec.ticks.items()}
    assert int(t["tick"]) == e["tick"]
    for name in (
        "now_s",
        "dt_s",
        "lateness_s",
        "stamp_s",
        "position_error_m",
        "damping",
        "load_kg",
    ):
        assert bits(t[name]) == [e[name]], name
    assert bits(t["orientation_error_rad"]) == [e["orientation_error_rad"]]
    assert int(t["seq"]) == e["seq"]
    for name in ("has_device_stamp", "fresh", "target_is_pose", "has_target_velocity"):
        assert bool(t[name]) is e[name], name
    for name in ("controller_ran", "pressure_limited", "rate_limited", "has_truth"):
        assert bool(t[name]) is e[name], name
    if e["has_device_stamp"]:
        assert bits(t["device_stamp_s"]) == [e["device_stamp_s"]]
    else:
        assert np.isnan(t["device_stamp_s"])
    assert pose_rows(t["frames"]) == e["frames"]
    assert t["frames"].shape == (rec.n_segments + 1, 4, 4)
    assert t["valid"].tolist() == e["valid"]
    assert pose_rows(t["target"]) == e["target"]
    if e["has_target_velocity"]:
        assert bits(t["target_velocity"]) == e["target_velocity"]
    assert t["command"].shape == (rec.n_segments, 4)
    assert bits(t["command_raw"]) == e["command_raw"]
    assert bits(t["command"]) == e["command"]
    assert int(t["safety_state"]) == e["safety_state"]
    assert t["timings_ns"].tolist() == e["timings_ns"]
    assert t["q_hat"].shape == (4 * rec.n_segments,)
    assert bits(t["q_hat"]) == e["q_hat"]
    if e["has_truth"]:
        assert pose_rows(t["truth"]) == e["truth"]


def check_events(rec, n_ticks: int, seed: int, truth: bool) -> None:
    want = [i for i in range(n_ticks) if i % 7 == 3]
    assert [ev.tick for ev in rec.events] == want[: len(rec.events)]
    for ev in rec.events:
        i = ev.tick
        assert (ev.from_state, ev.to_state) == (i % 4, (i + 1) % 4)
        assert ev.cause == f"synthetic event {i} → {(i + 1) % 4}"
        now_bits = synthetic(rec.n_segments, truth, seed, i)["now_s"]
        if math.isnan(ev.now_s):
            assert math.isnan(struct.unpack("<d", struct.pack("<Q", now_bits))[0])
        else:
            assert struct.unpack("<Q", struct.pack("<d", ev.now_s))[0] == now_bits


@pytest.mark.parametrize(("n", "truth", "n_ticks"), [(4, True, 150), (1, False, 40), (3, True, 0)])
def test_rust_written_file_reads_back_bit_exact(writer, tmp_path, n, truth, n_ticks):
    path = tmp_path / "synthetic.mcap"
    seed = 0x5EED + n
    write_test_recording(writer, path, n_ticks, seed, n_segments=n, truth=truth, config_text=CONFIG)
    rec = read(path)
    assert rec.complete and rec.stop_reason is None
    assert (rec.n_segments, rec.version, rec.config_text) == (n, 3, CONFIG)
    assert rec.stages == ("read", "check", "estimate", "update", "limit", "write", "record")
    assert len(rec) == n_ticks
    assert rec.ticks["frames"].shape == (n_ticks, n + 1, 4, 4)
    assert ("truth" in rec.ticks) is truth
    for k in range(n_ticks):
        check_tick(rec, k, synthetic(n, truth, seed, k))
    check_events(rec, n_ticks, seed, truth)
    assert len(rec.events) == len([i for i in range(n_ticks) if i % 7 == 3])


def test_cut_files_read_back_a_prefix(writer, tmp_path):
    path = tmp_path / "full.mcap"
    n, seed, n_ticks = 2, 3, 60
    write_test_recording(writer, path, n_ticks, seed, n_segments=n, truth=False, period_s=0.002)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    counts = []
    for off in range(0, len(data), 263):
        cut.write_bytes(data[:off])
        try:
            rec = read(cut)
        except ValueError as e:
            # Only a file cut inside its first records (header, configuration) is refused.
            assert not counts, (off, e)
            continue
        assert not rec.complete and rec.stop_reason
        counts.append(len(rec))
        for k in range(len(rec)):
            check_tick(rec, k, synthetic(n, False, seed, k))
        check_events(rec, n_ticks, seed, False)
    assert counts == sorted(counts)
    assert len(set(counts)) > 3  # several chunks
    assert counts[-1] == n_ticks  # the summary after the last chunk is not needed
    cut.write_bytes(data[:20])
    with pytest.raises(ValueError, match="not a puj recording"):
        read(cut)


def test_sigkilled_writer_leaves_a_file_read_back_to_its_last_flush(writer, tmp_path):
    """Ticks are paced by >= 1 ms sleeps and flushed every 50 ms of wall time, so at most
    50 + 1 ticks recorded before the last one seen can be missing after SIGKILL."""
    path = tmp_path / "killed.mcap"
    args = writer_args(writer, path, 10**7, 11, n_segments=2, truth=False, period_s=0.001)
    proc = subprocess.Popen([*args, "--progress"], stdout=subprocess.PIPE, text=True)
    last = -1
    deadline = time.monotonic() + 60
    try:
        assert proc.stdout is not None
        while last < 300 and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            last = int(line)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
        proc.stdout.close()  # type: ignore[union-attr]
    assert proc.returncode == -signal.SIGKILL
    assert last >= 300, "the writer did not get going"
    rec = read(path)
    assert not rec.complete
    assert len(rec) >= last + 1 - 51, (len(rec), last)
    for k in range(len(rec)):
        check_tick(rec, k, synthetic(2, False, 11, k))
    check_events(rec, len(rec), 11, False)
    # The standard channels are cut at the same chunk: one transform, scene and pressure
    # message per tick read back, the transforms' translations the recorded frames.
    standard = standard_messages_of_a_cut_file(path)
    assert len(standard["/tf"]) == len(standard["/puj/scene"]) == len(rec)
    assert [json.loads(m)["tick"] for m in standard["/puj/pressures"]] == list(range(len(rec)))
    assert len(standard["/puj/log"]) == len(rec.events)
    from mcap_protobuf.decoder import DecoderFactory

    decode = DecoderFactory().decoder_for("protobuf", tf_schema(path))
    assert decode is not None
    for k, data in enumerate(standard["/tf"]):
        tf = decode(data)
        got = [[t.translation.x, t.translation.y, t.translation.z] for t in tf.transforms[:3]]
        assert np.array_equal(got, rec.ticks["frames"][k][:, :3, 3], equal_nan=True)


def standard_messages_of_a_cut_file(path) -> dict[str, list[bytes]]:
    """The messages of the standard channels of a file without summary, front to back, up to
    the cut (the ``mcap`` package's non-seeking reader)."""
    from mcap.reader import NonSeekingReader

    out: dict[str, list[bytes]] = {
        t: [] for t in ("/tf", "/puj/scene", "/puj/pressures", "/puj/log")
    }
    with open(path, "rb") as f:
        try:
            for _, channel, message in NonSeekingReader(f).iter_messages(log_time_order=False):
                if channel.topic in out:
                    out[channel.topic].append(message.data)
        except (McapError, struct.error, EOFError):  # the cut: a record ends early
            pass
    return out


def tf_schema(path):
    from mcap.reader import NonSeekingReader

    with open(path, "rb") as f:
        try:
            for schema, _, _ in NonSeekingReader(f).iter_messages(
                topics=["/tf"], log_time_order=False
            ):
                return schema
        except (McapError, struct.error, EOFError):
            pass
    raise AssertionError("no /tf message")


def corrupt_finished_file(writer, path) -> str:
    """Writes a finished 160-tick file to ``path`` and flips 64 bytes inside the chunk in the
    middle of the file (as the Rust reader's test does); returns what an error must name:
    ``corrupt: chunk I (bytes START..END)``."""
    write_test_recording(writer, path, 160, 21, n_segments=2, truth=False, period_s=0.001)
    data = bytearray(path.read_bytes())
    # The top-level records (opcode u8, length u64, body) after the magic; 0x06 is a chunk.
    pos, chunks = 8, []
    while pos + 9 <= len(data):
        op, length = data[pos], struct.unpack_from("<Q", data, pos + 1)[0]
        if op == 0x06:
            chunks.append((pos, pos + 9 + length))
        pos += 9 + length
    index = next(i for i, (_, end) in enumerate(chunks) if end > len(data) // 2)
    at = chunks[index][1] - 200  # inside the chunk's last message
    data[at : at + 64] = bytes(b ^ 0xFF for b in data[at : at + 64])
    path.write_bytes(bytes(data))
    start, end = chunks[index]
    return f"corrupt: chunk {index} (bytes {start}..{end})"


def test_replay_check_refuses_a_finished_file_with_a_corrupt_chunk(writer, tmp_path):
    """A file with its summary and footer is not cut: 64 flipped bytes in the middle make
    ``puj replay --check`` fail with the chunk named, not replay the chunks before it."""
    path = tmp_path / "corrupt.mcap"
    named = corrupt_finished_file(writer, path)
    r = puj_cli("replay", str(path), "--check")
    assert r.returncode != 0, r.stdout
    assert named in r.stderr, r.stderr
    assert str(path) in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_read_refuses_a_finished_file_with_a_corrupt_chunk_like_the_rust_reader(writer, tmp_path):
    """The Python reader agrees with the Rust one: the same corrupt finished file is an error
    naming the chunk, not a cut file read up to it; without its summary and footer the same
    bytes read as cut, up to the chunk before the corrupt one."""
    path = tmp_path / "corrupt.mcap"
    named = corrupt_finished_file(writer, path)
    with pytest.raises(OSError, match="crc|CRC") as e:
        read(path)
    assert named in str(e.value) and str(path) in str(e.value), e.value
    assert "finished, not cut" in str(e.value)
    data = path.read_bytes()
    end = int(named.rsplit("..", 1)[1].rstrip(")"))
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:end])
    rec = read(cut)
    assert not rec.complete and rec.stop_reason
    assert 0 < len(rec) < 160
    for k in range(len(rec)):
        check_tick(rec, k, synthetic(2, False, 21, k))


def test_a_version_1_recording_reads_and_a_newer_law_refuses_to_replay_it():
    """A file recorded before the estimate stage (layout version 1: no ``q_hat``, six stage
    times) reads back with its own fields. It was recorded by an older controller law (its
    config has ``controller.bending_relaxation``, since replaced): ``puj replay --check``
    refuses it with a config error naming that key, no traceback."""
    path = ROOT / "crates" / "puj-io" / "tests" / "data" / "v1_paper_arm.mcap"
    rec = read(path)
    assert rec.complete and rec.version == 1 and len(rec) == 30
    assert "q_hat" not in rec.ticks
    assert rec.ticks["timings_ns"].shape == (30, 6)
    assert rec.stages == ("read", "check", "update", "limit", "write", "record")
    out = puj_cli("replay", str(path), "--check")
    assert out.returncode == 2 and "bending_relaxation" in out.stderr, out.stdout + out.stderr
    assert "Traceback" not in out.stderr


def test_a_version_2_recording_reads_without_the_load_and_replays_exactly(tmp_path):
    """A file recorded before the tick recorded the load estimate (layout version 2, by
    ``puj-ctl run --sim`` of that version: the same controller law) reads back with its own
    fields, no ``load_kg``, its estimate and seven stage times; ``puj replay --check``
    reproduces every tick; ``puj plot`` draws it without the load figure."""
    path = ROOT / "crates" / "puj-io" / "tests" / "data" / "v2_paper_arm.mcap"
    rec = read(path)
    assert rec.complete and rec.version == 2 and len(rec) == 30
    assert "load_kg" not in rec.ticks
    assert rec.ticks["q_hat"].shape == (30, 16)
    assert np.all(np.isfinite(rec.ticks["q_hat"]))
    assert rec.ticks["timings_ns"].shape == (30, 7) and rec.stages[2] == "estimate"
    fields = [f["name"] for f in rec.layout["fields"]]
    assert fields[fields.index("damping") + 1] == "q_hat"
    out = puj_cli("replay", str(path), "--check")
    assert out.returncode == 0 and "reproduced exactly" in out.stdout, out.stdout + out.stderr
    out = puj_cli("plot", str(path), "--out", str(tmp_path))
    assert out.returncode == 0, out.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pressures.png", "safety.png", "tip.png"]
