"""The libmotioncapture backend against libmotioncapture's own ``mock`` kind.

The mock streams the rigid bodies its ``rigid_bodies`` option lists at ``frequency`` Hz; the
poses below are hand-chosen (axis-angle rotations, whose quaternion is
``(sin(a/2)·axis, cos(a/2))``), and the expected segment frames ``registration · T · offset⁻¹``
are computed here with numpy from the same rotations. Where a test needs to control when frames
arrive, the real mock sits behind a gate that lets one frame through per release, and the
source runs on a clock the test sets.
"""

from __future__ import annotations

import re
import threading
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

import puj
from puj.drivers import open_source
from puj.drivers.motioncapture import MotionCaptureSource
from puj.io import Runner, monotonic_s

from conftest import CONFIGS, ROOT, homogeneous, require, rot_x, rot_y, rot_z

motioncapture = require("motioncapture")

NAMES = ["base", "s1", "s2", "s3", "tip"]
AXES = {"x": (rot_x, 0), "y": (rot_y, 1), "z": (rot_z, 2)}


def axis_angle(axis: str, a: float) -> tuple[np.ndarray, list[float]]:
    """Rotation matrix and quaternion [x, y, z, w] of angle a about a coordinate axis."""
    rot, k = AXES[axis]
    q = [0.0, 0.0, 0.0, float(np.cos(a / 2))]
    q[k] = float(np.sin(a / 2))
    return rot(a), q


# body: (position m, axis, angle rad) in the mocap world
BODY_POSES = {
    "base": ([0.5, -0.2, 1.1], "z", 0.4),
    "s1": ([0.52, -0.18, 0.95], "x", 0.2),
    "s2": ([0.55, -0.1, 0.80], "y", -0.3),
    "s3": ([0.6, 0.0, 0.66], "z", 1.0),
    "tip": ([0.7, 0.05, 0.5], "x", 2.5),
}
# registration: the mocap world in the base frame
REG_P, REG_AXIS, REG_A = [0.1, -0.2, 0.3], "y", 0.5
# per body: (translation m, axis, angle) of the pivot in its segment-end frame
OFFSETS = [
    ([0.0, 0.0, 0.0], "z", 0.0),
    ([0.0, 0.0, 0.01], "z", 0.0),
    ([0.0, 0.0, 0.0], "z", 0.5),
    ([0.01, 0.0, 0.0], "x", -0.3),
    ([0.0, -0.02, 0.005], "y", 0.7),
]


def mock_bodies(poses: dict[str, tuple[list[float], str, float]]) -> str:
    """libmotioncapture's mock option: ``name(x,y,z,qw,qx,qy,qz);…``."""
    parts = []
    for name, (p, axis, a) in poses.items():
        _, (qx, qy, qz, qw) = axis_angle(axis, a)
        parts.append(f"{name}({p[0]},{p[1]},{p[2]},{qw},{qx},{qy},{qz})")
    return ";".join(parts)


def transform_toml(p: list[float], axis: str, a: float) -> str:
    _, q = axis_angle(axis, a)
    return f"{{ translation_m = {list(map(float, p))}, rotation_xyzw = {q} }}"


def config(
    poses: dict[str, tuple[list[float], str, float]] = BODY_POSES,
    names: list[str] = NAMES,
    frequency: int = 100,
    stale_after_s: float = 0.1,
    mapping: bool = True,
) -> puj.Config:
    lines = [
        "[mocap]",
        'backend = "motioncapture"',
        'kind = "mock"',
        f"bodies = {names!r}".replace("'", '"'),
        f"stale_after_s = {stale_after_s}",
        f'options = {{ rigid_bodies = "{mock_bodies(poses)}", frequency = "{frequency}" }}',
    ]
    if mapping:
        lines.append(f"registration = {transform_toml(REG_P, REG_AXIS, REG_A)}")
        lines.append("offsets = [" + ", ".join(transform_toml(*o) for o in OFFSETS) + "]")
    return puj.Config.paper_arm().merged("\n".join(lines) + "\n")


def expected_frame(name: str, i: int) -> np.ndarray:
    p, axis, a = BODY_POSES[name]
    t = homogeneous(axis_angle(axis, a)[0], p)
    reg = homogeneous(axis_angle(REG_AXIS, REG_A)[0], REG_P)
    op, oaxis, oa = OFFSETS[i]
    off = homogeneous(axis_angle(oaxis, oa)[0], op)
    return reg @ t @ np.linalg.inv(off)


class Gate:
    """The real mock behind a gate: each frame waits for one release (or fails on demand)."""

    def __init__(self) -> None:
        self.sem = threading.Semaphore(0)
        self.fail: Exception | None = None
        self.inner: Any = None

    def connect(self, kind: str, options: dict[str, str]) -> Gate:
        self.inner = motioncapture.connect(kind, options)
        return self

    def waitForNextFrame(self) -> None:  # noqa: N802 (libmotioncapture's name)
        self.sem.acquire()
        if self.fail is not None:
            raise self.fail
        self.inner.waitForNextFrame()

    @property
    def rigidBodies(self) -> Any:  # noqa: N802
        return self.inner.rigidBodies


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def gated() -> Iterator[tuple[MotionCaptureSource, Gate, FakeClock]]:
    gate, clock = Gate(), FakeClock()
    source = MotionCaptureSource(config(), connect=gate.connect, clock=clock)
    yield source, gate, clock
    gate.sem.release(1000)
    source.close()


def next_frame(source: MotionCaptureSource, gate: Gate) -> Any:
    gate.sem.release()
    assert source.wait(10.0)
    return source.read()


def test_frames_arrive_and_map_to_the_hand_computed_poses() -> None:
    with open_source(config()) as source:
        assert isinstance(source, MotionCaptureSource)
        assert source.wait(10.0)
        m = source.read()
        assert m is not None
        assert m.valid.all()
        assert m.seq >= 1
        assert m.stamp_s <= monotonic_s()  # stamped on the loop's time base
        for i, name in enumerate(NAMES):
            # float32 poses in libmotioncapture
            np.testing.assert_allclose(m.frames[i], expected_frame(name, i), atol=1e-6)
        info = source.info()
        assert info["backend"] == "motioncapture" and info["kind"] == "mock"
        assert info["bodies"] == [{"name": n, "id": None} for n in NAMES]
        assert sorted(info["streamed"]) == sorted(NAMES)
        assert info["frames"] >= 1 and info["running"]


def test_identity_mapping_reports_raw_poses() -> None:
    with MotionCaptureSource(config(mapping=False)) as source:
        assert source.wait(10.0)
        m = source.read()
        for i, name in enumerate(NAMES):
            p, axis, a = BODY_POSES[name]
            np.testing.assert_allclose(
                m.frames[i], homogeneous(axis_angle(axis, a)[0], p), atol=1e-6
            )


def test_missing_body_is_invalid_with_the_identity_pose() -> None:
    poses = {k: v for k, v in BODY_POSES.items() if k != "s2"}
    with MotionCaptureSource(config(poses)) as source:
        assert source.wait(10.0)
        m = source.read()
        assert m.valid.tolist() == [True, True, False, True, True]
        np.testing.assert_array_equal(m.frames[2], np.eye(4))
        np.testing.assert_allclose(m.frames[3], expected_frame("s3", 3), atol=1e-6)


def test_nothing_new_is_none_and_each_frame_is_read_once(gated) -> None:
    source, gate, clock = gated
    assert source.read() is None  # no frame yet, not stale yet
    m1 = next_frame(source, gate)
    assert m1.valid.all() and m1.seq == 1 and m1.stamp_s == 0.0
    assert source.read() is None
    clock.t = 0.05
    m2 = next_frame(source, gate)
    assert m2.seq == 2 and m2.stamp_s == 0.05 and m2.valid.all()


def test_a_late_frame_is_invalid_and_a_dead_stream_times_out(gated) -> None:
    source, gate, clock = gated  # stale_after_s = 0.1
    assert next_frame(source, gate).valid.all()
    clock.t = 0.09
    assert source.read() is None
    # A frame received at 0.09 but read at 0.2 (> 0.1 s later) is stale: all invalid.
    clock.t = 0.09
    gate.sem.release()
    assert source.wait(10.0)
    clock.t = 0.2
    late = source.read()
    assert late.seq == 2 and late.stamp_s == 0.09 and not late.valid.any()
    # A fresh frame is valid again.
    fresh = next_frame(source, gate)
    assert fresh.seq == 3 and fresh.valid.all()
    # Nothing more for 0.1 s: a dead stream, a timeout naming the system and the key.
    clock.t = 0.2 + 0.1001
    with pytest.raises(TimeoutError, match=r"no frame within 0.1 s \(mocap.stale_after_s\)"):
        source.read()


def test_no_frame_since_opening_times_out(gated) -> None:
    source, _, clock = gated
    assert source.read() is None
    clock.t = 0.11
    with pytest.raises(TimeoutError, match="mocap.stale_after_s"):
        source.read()


def test_close_stops_the_worker_thread() -> None:
    source = MotionCaptureSource(config())
    assert source.wait(10.0)
    assert source.running
    source.close()
    assert not source.running
    source.close()  # idempotent


def test_a_failing_stream_raises_connection_error(gated) -> None:
    source, gate, _ = gated
    assert next_frame(source, gate).valid.all()
    gate.fail = RuntimeError("connection to the server lost")
    gate.sem.release()
    assert source.wait(10.0)
    with pytest.raises(ConnectionError, match="motioncapture mock.*connection to the server lost"):
        source.read()
    source.close()
    assert not source.running


@pytest.mark.parametrize("missing", [None, "s2"])
def test_runs_as_a_source_of_the_runner(missing: str | None) -> None:
    """The arm at rest: the mock streams the model's rest frames (identity mapping) and the
    loop holds the rest target without a fault or a stale measurement; with a body missing,
    the supervisor sees that frame invalid and vents."""
    base = puj.Config.paper_arm()
    arm = puj.Arm(base)
    rest = arm.forward(arm.rest_configuration())
    poses = {n: (list(rest[i][:3, 3]), "z", 0.0) for i, n in enumerate(NAMES) if n != missing}
    cfg = config(poses, mapping=False)

    class Sink:
        def __init__(self) -> None:
            self.writes: list[np.ndarray] = []
            self.vents = 0

        def write(self, p: np.ndarray) -> None:
            self.writes.append(np.array(p))

        def vent(self) -> None:
            self.vents += 1

    sink = Sink()
    with MotionCaptureSource(cfg) as source:
        report = Runner(cfg, source, sink).run(rest[-1][:3, 3], 0.6)
    assert sink.vents >= 1  # every way out vents
    if missing is None:
        assert report.fault is None, report.events
        assert report.ticks >= 5
        causes = " ".join(str(e["cause"]) for e in report.events[1:])
        assert "stale" not in causes and "not valid" not in causes
        assert sink.writes and all(np.all(np.isfinite(w)) for w in sink.writes)
    else:
        assert report.fault is not None and "frame 2 not valid" in report.fault


@pytest.mark.parametrize(
    ("fragment", "key"),
    [
        ('backend = "motioncapture"\nbodies = ["a", "b", "c", "d", "e"]', "mocap.kind"),
        ('kind = "vicom"', "mocap.kind"),
        (
            'backend = "motioncapture"\nkind = "vicon"\nbodies = ["a", "b", "c", "d", "e"]',
            "mocap.hostname",
        ),
        (
            'backend = "motioncapture"\nkind = "mock"\nbodies = ["a", "b", 3, "d", "e"]',
            "mocap.bodies[2]",
        ),
        (
            'backend = "motioncapture"\nkind = "mock"\nbodies = ["a", "b"]',
            "mocap.bodies",
        ),
        ('options = { hostname = "h" }', "mocap.options.hostname"),
        ("stale_after_s = 0.0", "mocap.stale_after_s"),
    ],
)
def test_config_errors_name_the_key(fragment: str, key: str) -> None:
    with pytest.raises(ValueError, match=key.replace("[", r"\[").replace("]", r"\]")):
        puj.Config.paper_arm().merged("[mocap]\n" + fragment + "\n")


def test_source_errors_name_the_key() -> None:
    natnet = puj.Config.paper_arm().merged(
        '[mocap]\nbackend = "natnet"\nbodies = [1, 2, 3, 4, 5]\n'
    )
    with pytest.raises(ValueError, match='mocap.backend = "natnet" is not "motioncapture"'):
        MotionCaptureSource(natnet)
    with pytest.raises(ValueError, match='mocap.backend = "none"'):
        open_source(puj.Config.paper_arm())
    # A kind the schema knows but this wheel was built without.
    nokov = puj.Config.paper_arm().merged(
        '[mocap]\nbackend = "motioncapture"\nkind = "nokov"\nhostname = "127.0.0.1"\n'
        'bodies = ["a", "b", "c", "d", "e"]\n'
    )
    with pytest.raises(ValueError, match='mocap.kind = "nokov"'):
        MotionCaptureSource(nokov)

    # A failing connect names the system and the keys to check.
    def refuse(kind: str, options: dict[str, str]) -> Any:
        raise RuntimeError("no route to host")

    with pytest.raises(ConnectionError, match="mocap.hostname"):
        MotionCaptureSource(config(), connect=refuse)


def test_open_source_dispatches_natnet_to_puj_io(monkeypatch: pytest.MonkeyPatch) -> None:
    natnet = puj.Config.paper_arm().merged(
        '[mocap]\nbackend = "natnet"\nbodies = [1, 2, 3, 4, 5]\n'
    )
    monkeypatch.delattr(puj.io, "NatNetSource", raising=False)
    with pytest.raises(ValueError, match="NatNetSource"):
        open_source(natnet)

    class Fake:
        def __init__(self, config: puj.Config) -> None:
            self.config = config

    monkeypatch.setattr(puj.io, "NatNetSource", Fake, raising=False)
    s = open_source(natnet)
    assert isinstance(s, Fake) and s.config.to_toml() == natnet.to_toml()


def test_the_readme_real_arm_config_is_valid() -> None:
    """The worked example of "Running on a real arm", laid over the shipped model, loads, and
    a registration fragment merges into it."""
    text = (ROOT / "README.md").read_text().split("## Running on a real arm", 1)[1]
    example = re.search(r"```toml\n(.*?)```", text, re.S).group(1)
    cfg = puj.Config.from_toml((CONFIGS / "paper_arm.toml").read_text() + "\n" + example)
    mocap = cfg.section("mocap")
    assert mocap["backend"] == "natnet" and len(mocap["bodies"]) == cfg.segments + 1
    assert cfg.section("valves")["modbus"]["preset"] == "festo_cpx_vppm"
    assert cfg.section("safety")["max_pressure_pa"] == 1.2e5
    cfg.merged("[mocap]\nregistration = { translation_m = [0.0, 0.0, 0.1] }\noffsets = []\n")


def test_a_connect_that_hangs_times_out_naming_the_host() -> None:
    release = threading.Event()
    started = threading.Event()

    def hang(kind: str, options: dict[str, str]) -> Gate:
        started.set()
        release.wait(10.0)  # blocks like an unreachable host (without the GIL here)
        return Gate()

    cfg = config().merged('[mocap]\nkind = "vicon"\nhostname = "127.0.0.1"\n')
    with pytest.raises(TimeoutError, match="motioncapture vicon at 127.0.0.1.*mocap.hostname"):
        MotionCaptureSource(cfg, connect=hang, connect_timeout_s=0.05)
    assert started.is_set()
    release.set()  # the worker returns from connect, sees the stop and ends


def test_puj_run_opens_the_motioncapture_source_and_waits_for_a_first_frame() -> None:
    """The path of ``puj run`` without ``--sim`` (``drivers.sources.open``, then
    ``wait_for_frame``): the libmotioncapture backend opens and the first tick has a frame."""
    from puj.drivers import sources

    source = sources.open(config())
    try:
        assert isinstance(source, MotionCaptureSource)
        source.wait_for_frame(10.0)
        m = source.read()
        assert m is not None and m.valid.all()
    finally:
        source.close()


def test_wait_for_frame_times_out_naming_the_system(gated) -> None:
    source, _, _ = gated  # the gate releases no frame
    with pytest.raises(TimeoutError, match="no frame within 0.05 s"):
        source.wait_for_frame(0.05)
