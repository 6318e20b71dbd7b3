"""puj.drivers.natnet.decode on the real NatNet 3.0 capture, checked against ``struct``."""

import struct

import pytest

from puj.drivers import natnet

from conftest import SHARED

DATA = SHARED / "data" / "natnet-3.0"


def packet(name: str) -> bytes:
    return (DATA / name).read_bytes()


def test_frame_matches_struct_reading():
    p = packet("mocapframe_packet_v3.bin")
    m = natnet.decode(p)
    assert m["kind"] == "frame_of_data"
    assert m["frame_number"] == struct.unpack_from("<i", p, 4)[0] == 162734
    # Independent reading: header 4, frame 4, marker sets 4, 5 unlabeled markers (4 + 60),
    # rigid-body count 4, then id, position, quaternion, error, params.
    rid, *vals = struct.unpack_from("<i3f4ffh", p, 4 + 4 + 4 + 64 + 4)
    (body,) = m["rigid_bodies"]
    assert body["id"] == rid == 2
    assert list(body["position"]) == pytest.approx(vals[0:3], abs=0)
    assert list(body["rotation"]) == pytest.approx(vals[3:7], abs=0)
    assert body["mean_error"] == pytest.approx(vals[7], abs=0)
    assert body["tracking_valid"] is True
    assert len(m["labeled_markers"]) == 6
    assert m["timestamp_s"] == pytest.approx(1356.12, abs=0.005)


def test_server_info_and_model_definitions():
    s = natnet.decode(packet("serverinfo_packet_v3.bin"))
    assert (s["kind"], s["name"], s["natnet_version"]) == ("server_info", "Motive", (3, 0, 0, 0))
    assert (s["data_port"], s["multicast_group"]) == (1511, "239.255.42.99")
    d = natnet.decode(packet("modeldef_packet_v3.bin"))
    (rb,) = [x for x in d["descriptions"] if x["type"] == "rigid_body"]
    assert (rb["name"], rb["id"], len(rb["markers"])) == ("RaceQuad", 2, 5)


def test_bad_packets_raise_value_error_naming_the_offset():
    p = packet("mocapframe_packet_v3.bin")
    with pytest.raises(ValueError, match="header declares 332"):
        natnet.decode(p[:-1])
    cut = p[:100]
    cut = cut[:2] + struct.pack("<H", len(cut) - 4) + cut[4:]
    with pytest.raises(
        ValueError, match=r"byte 76: rigid body count 1 .* needs more than the 20 bytes left"
    ):
        natnet.decode(cut)
    with pytest.raises(ValueError, match="version major = 300"):
        natnet.decode(p, (300, 0))
    with pytest.raises(ValueError, match="not supported"):
        natnet.decode(p, (2, 9))
