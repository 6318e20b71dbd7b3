"""The standard channels of a recording, read with the ``mcap`` package and
``mcap-protobuf-support`` only (no puj code decodes them): the transforms, the scene, the
pressures and the safety log equal what ``puj.recording.read`` returns from the puj channels."""

from __future__ import annotations

import json
import re

import jsonschema
import mcap.reader as mcap_reader
import mcap_protobuf.decoder as protobuf_decoder
import numpy as np
import pytest

from conftest import puj_cli

STATES = ["run", "hold", "stopped", "fault"]


def quaternion_matrix(q) -> np.ndarray:
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A simulated run of 8 s (160 ticks), recorded: its path and the puj reader's view."""
    path = tmp_path_factory.mktemp("foxglove") / "run.mcap"
    out = puj_cli(
        "run", "--sim", "--target", "0.1,0,0.55", "--duration", "8", "--record", str(path)
    )
    assert out.returncode == 0, out.stderr
    from puj.recording import read

    return path, read(path)


def decoded(path, topic):
    with open(path, "rb") as f:
        reader = mcap_reader.make_reader(f, decoder_factories=[protobuf_decoder.DecoderFactory()])
        return [(s, c, m, p) for s, c, m, p in reader.iter_decoded_messages(topics=[topic])]


def raw(path, topic):
    with open(path, "rb") as f:
        reader = mcap_reader.make_reader(f)
        return [(s, c, m) for s, c, m in reader.iter_messages(topics=[topic])]


def test_every_schema_is_embedded(recorded):
    path, _ = recorded
    with open(path, "rb") as f:
        summary = mcap_reader.make_reader(f).get_summary()
    assert summary is not None
    by_topic = {c.topic: (c, summary.schemas[c.schema_id]) for c in summary.channels.values()}
    want = {
        "/tf": ("foxglove.FrameTransforms", "protobuf", "protobuf"),
        "/puj/scene": ("foxglove.SceneUpdate", "protobuf", "protobuf"),
        "/puj/log": ("foxglove.Log", "protobuf", "protobuf"),
        "/puj/pressures": ("puj.Pressures", "jsonschema", "json"),
    }
    for topic, (name, schema_encoding, message_encoding) in want.items():
        channel, schema = by_topic[topic]
        assert (schema.name, schema.encoding, channel.message_encoding) == (
            name,
            schema_encoding,
            message_encoding,
        )
        assert len(schema.data) > 100
    json.loads(by_topic["/puj/pressures"][1].data)
    # The puj channels are still there, unchanged in name and encoding.
    assert by_topic["/puj/tick"][0].message_encoding == "puj-binary"


def test_frame_transforms_are_the_recorded_frames(recorded):
    path, rec = recorded
    msgs = decoded(path, "/tf")
    assert len(msgs) == len(rec) == 160
    n = rec.n_segments
    names = ["base"] + [f"segment{i}" for i in range(1, n + 1)]
    true_names = ["true_" + x for x in names]
    for k, (_, _, message, tf) in enumerate(msgs):
        assert message.log_time == int(rec.ticks["now_s"][k] * 1e9)
        by_child = {t.child_frame_id: t for t in tf.transforms}
        assert list(by_child) == names + ["target"] + true_names
        frames = list(rec.ticks["frames"][k]) + [rec.ticks["target"][k]]
        frames += list(rec.ticks["truth"][k])
        for name, frame in zip(names + ["target"] + true_names, frames, strict=True):
            t = by_child[name]
            assert t.parent_frame_id == "world"
            v = t.translation
            assert [v.x, v.y, v.z] == list(frame[:3, 3])
            np.testing.assert_allclose(quaternion_matrix(t.rotation), frame[:3, :3], atol=1e-12)


def test_the_scene_draws_the_arm_through_the_frames_and_the_target(recorded):
    path, rec = recorded
    msgs = decoded(path, "/puj/scene")
    assert len(msgs) == len(rec)
    _, _, _, scene = msgs[-1]
    (arm,) = scene.entities
    assert arm.id == "arm" and arm.frame_id == "world"
    points = [[p.x, p.y, p.z] for p in arm.lines[0].points]
    assert points == rec.ticks["frames"][-1][:, :3, 3].tolist()
    target = arm.spheres[0].pose.position
    assert [target.x, target.y, target.z] == rec.ticks["target"][-1][:3, 3].tolist()


def test_json_pressures_equal_the_commands(recorded):
    path, rec = recorded
    msgs = raw(path, "/puj/pressures")
    assert len(msgs) == len(rec)
    for k, (_, _, message) in enumerate(msgs):
        p = json.loads(message.data)
        assert p["tick"] == k
        command = np.array([s["command"] for s in p["segments"]], dtype=float)
        assert np.array_equal(command, rec.ticks["command"][k])
        # null (NaN) where the controller did not run
        raw_cmd = np.array([s["command_raw"] for s in p["segments"]], dtype=float)
        assert np.array_equal(raw_cmd, rec.ticks["command_raw"][k], equal_nan=True)
        assert p["position_error_m"] == rec.ticks["position_error_m"][k]
        assert p["load_kg"] == rec.ticks["load_kg"][k]
        assert p["safety_state"] == rec.ticks["safety_state"][k]
        assert p["safety"] == STATES[p["safety_state"]]
    assert np.any(rec.ticks["command"] > 0), "the run commanded pressures"
    assert np.any(rec.ticks["load_kg"] != 0), "the controller estimated a load"


def test_json_pressures_follow_their_embedded_schema(recorded):
    """Every message of ``/puj/pressures`` validates against the JSON schema the file embeds
    for it (the ``jsonschema`` package), every property it has is in the schema, and the
    schema's properties are all in the messages."""
    path, _ = recorded
    msgs = raw(path, "/puj/pressures")
    schema = json.loads(msgs[0][0].data)
    validator = jsonschema.Draft202012Validator(schema)
    validator.check_schema(schema)
    for _, _, message in msgs:
        p = json.loads(message.data)
        validator.validate(p)
        assert set(p) == set(schema["properties"])


@pytest.fixture(scope="module")
def held_then_vented(tmp_path_factory):
    """A run whose source stops after 1 s: run -> hold -> fault, recorded in-process."""
    from test_io import StoppingSource

    import puj
    from puj.io import Runner, SimulatedRig
    from puj.recording import read

    config = puj.Config.paper_arm()
    path = tmp_path_factory.mktemp("foxglove") / "held.mcap"
    rig = SimulatedRig(config)
    source = StoppingSource(rig, stop_after_s=1.0)
    Runner(config, source, rig, clock=rig, record=path).run(np.array([0.02, 0.0, 0.6]), 3.0)
    rec = read(path)
    assert [e.to_state for e in rec.events] == [1, 3]  # hold, fault
    return path, rec


@pytest.mark.parametrize("run", ["recorded", "held_then_vented"])
def test_safety_transitions_are_log_messages(run, request):
    path, rec = request.getfixturevalue(run)
    logs = [log for _, _, _, log in decoded(path, "/puj/log")]
    assert len(rec.events) >= 1
    assert len(logs) == len(rec.events)
    for log, ev in zip(logs, rec.events, strict=True):
        assert log.name == "puj.safety"
        assert ev.cause in log.message
        assert f"{STATES[ev.from_state]} -> {STATES[ev.to_state]}" in log.message
        assert log.timestamp.seconds * 10**9 + log.timestamp.nanos == int(ev.now_s * 1e9)
        assert log.level == {0: 2, 1: 3, 2: 2, 3: 4}[ev.to_state]  # INFO, WARNING, INFO, ERROR


def test_the_layout_shows_channels_and_fields_the_recording_has(recorded):
    """docs/foxglove-layout.json: every topic and plotted field is in the file."""
    from pathlib import Path

    path, _ = recorded
    layout = json.loads(
        (Path(__file__).parent.parent / "docs" / "foxglove-layout.json").read_text()
    )
    with open(path, "rb") as f:
        summary = mcap_reader.make_reader(f).get_summary()
    topics = {c.topic for c in summary.channels.values()}
    panels = layout["configById"]
    kinds = {key.split("!")[0] for key in panels}
    assert {"3D", "Plot", "RosOut"} <= kinds
    assert set(panels["3D!puj-arm"]["topics"]) <= topics
    assert panels["RosOut!puj-log"]["topicToRender"] in topics
    sample = json.loads(raw(path, "/puj/pressures")[-1][2].data)
    for key, panel in panels.items():
        for p in panel.get("paths", []):
            topic, _, field = p["value"].partition(".")
            assert topic in topics, (key, p)
            value = sample
            for part in re.findall(r"(\w+)|\[(\d+)\]", field):
                value = value[part[0]] if part[0] else value[int(part[1])]
            assert isinstance(value, int | float), (key, p, value)
