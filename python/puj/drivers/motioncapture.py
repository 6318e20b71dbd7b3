"""libmotioncapture (Vicon, Qualisys, VRPN, OptiTrack, …) as a source of segment-end frames.

``pip install 'puj[motioncapture]'`` brings the ``motioncapture`` package (the Python build of
libmotioncapture). The ``[mocap]`` section selects it and says what to connect to::

    [mocap]
    backend = "motioncapture"
    kind = "vicon"                 # a libmotioncapture kind: vicon, qualisys, vrpn, mock, …
    hostname = "192.168.1.10"      # passed to libmotioncapture as "hostname"
    options = { }                  # further string options of that kind (e.g. port)
    bodies = ["base", "seg1", "seg2", "seg3", "seg4"]    # names, base first
    stale_after_s = 0.1

The SDK's calls block (``waitForNextFrame`` until the next frame; ``connect`` holds the GIL
while it connects), so every SDK call runs in one worker thread, which keeps only the newest
frame; :meth:`MotionCaptureSource.read` hands that frame over without blocking. Frames are
stamped with :func:`puj.io.monotonic_s` on receipt (the loop's time base; libmotioncapture's
Python API has no device stamps). Frame ``i`` is
``S_i = registration · T_w_b · offset_i⁻¹`` as for NatNet (``docs/motioncapture.md``).

Validity: libmotioncapture leaves an occluded or untracked body out of a frame; such a body, a
non-finite pose or a zero quaternion gives ``valid[i] = False`` and the identity pose, never
the previous pose. A frame older than ``[mocap] stale_after_s`` when it is read has every frame
invalid (the supervisor holds, then vents); no frame at all for ``stale_after_s`` (since the
previous one, or since opening) is a dead stream: :meth:`read` raises ``TimeoutError`` naming the
system, as the NatNet source does, and the loop vents at once and latches. A failure of the
SDK in the worker (connection lost) is raised by the next :meth:`read` as ``ConnectionError``.
"""

from __future__ import annotations

import atexit
import importlib
import os
import threading
import weakref
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import TracebackType
from typing import Any

import numpy as np

from .._core import Config, Measurement, monotonic_s
from ..util import F64
from . import as_config
from .frames import from_transform_config, invert, map_body, quat_to_matrix, transform_list

__all__ = ["MotionCaptureSource"]

#: ``connect(kind, options)``: libmotioncapture's factory, or a stand-in with its interface.
Connect = Callable[[str, dict[str, str]], Any]


#: Open sources, closed at exit: a worker thread still inside the SDK while the interpreter
#: finalizes would abort the process when the SDK call returns and takes the GIL back.
_OPEN: weakref.WeakSet[MotionCaptureSource] = weakref.WeakSet()


@atexit.register
def _close_all() -> None:
    for source in list(_OPEN):
        source.close()


@dataclass(frozen=True)
class _Frame:
    seq: int
    stamp_s: float
    #: configured bodies present in the frame: name → (position (3,) m, quaternion [x, y, z, w])
    poses: dict[str, tuple[F64, F64]] = field(default_factory=dict)
    #: every body name the frame carried
    streamed: tuple[str, ...] = ()


def _sdk_connect() -> Connect:
    try:
        motioncapture = importlib.import_module("motioncapture")  # untyped (pybind11)
    except ImportError as e:
        raise ValueError(
            'mocap.backend = "motioncapture" needs the motioncapture package: '
            "pip install 'puj[motioncapture]'"
        ) from e
    sdk_connect: Connect = motioncapture.connect
    return sdk_connect


class MotionCaptureSource:
    """Segment-end frames ``(n+1, 4, 4)`` from a libmotioncapture system; a source of
    :class:`puj.io.Runner`, and a context manager that closes on exit.

    config: a ``Config`` (or TOML path) with ``[mocap] backend = "motioncapture"``.
    connect: ``connect(kind, options)`` returning an object with ``waitForNextFrame()`` and
        ``rigidBodies`` (default: ``motioncapture.connect``; tests wrap it).
    clock: the time base of the stamps (s; default :func:`puj.io.monotonic_s`).
    connect_timeout_s: how long the constructor waits for the SDK to connect (s).
    """

    def __init__(
        self,
        config: Config | str | os.PathLike[str],
        *,
        connect: Connect | None = None,
        clock: Callable[[], float] | None = None,
        connect_timeout_s: float = 30.0,
    ) -> None:
        section = as_config(config).section("mocap")
        backend = section.get("backend", "none")
        if backend != "motioncapture":
            raise ValueError(f'mocap.backend = "{backend}" is not "motioncapture"')
        # The Rust schema has checked the keys: kind, hostname, bodies (names, n + 1), the
        # transforms and stale_after_s.
        self._kind: str = section["kind"]
        self._hostname: str = section.get("hostname", "")
        self._names: list[str] = [str(b) for b in section["bodies"]]
        self._options: dict[str, str] = {str(k): str(v) for k, v in section["options"].items()}
        if self._hostname:
            self._options["hostname"] = self._hostname
        self._stale_after_s = float(section["stale_after_s"])
        self._registration = from_transform_config(section.get("registration"))
        self._offsets_inv = [
            invert(o)
            for o in transform_list(section.get("offsets"), len(self._names), "mocap.offsets")
        ]
        self._clock = clock or monotonic_s
        sdk_connect = connect or _sdk_connect()

        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._connected = threading.Event()
        self._latest: _Frame | None = None
        self._error: BaseException | None = None
        self._consumed = 0
        self._opened_s = self._clock()  # reset once connected
        self._thread = threading.Thread(
            target=self._work,
            args=(sdk_connect,),
            name=f"puj-motioncapture-{self._kind}",
            daemon=True,
        )
        self._thread.start()
        _OPEN.add(self)
        # `connect` holds the GIL while it runs, so this wait only returns once it has.
        if not self._connected.wait(connect_timeout_s):
            self._stop.set()
            raise TimeoutError(
                f"{self._where()}: no connection within {connect_timeout_s} s "
                "(check mocap.hostname and that the system streams)"
            )
        if self._error is not None:
            self._thread.join()
            if "Unknown motion capture type" in str(self._error):
                raise ValueError(
                    f'mocap.kind = "{self._kind}": this build of the motioncapture package '
                    f"does not include it ({self._error})"
                ) from self._error
            raise ConnectionError(
                f"{self._where()}: libmotioncapture could not connect: {self._error} "
                "(check mocap.kind, mocap.hostname and mocap.options)"
            ) from self._error
        self._opened_s = self._clock()  # the staleness deadline runs from the connection

    # -- worker thread -------------------------------------------------------------------------

    def _work(self, sdk_connect: Connect) -> None:
        try:
            mc = sdk_connect(self._kind, dict(self._options))
        except Exception as e:  # the SDK raises RuntimeError; anything else is reported too
            self._error = e
            self._connected.set()
            return
        self._connected.set()
        wanted = set(self._names)
        seq = 0
        try:
            while not self._stop.is_set():
                mc.waitForNextFrame()  # blocks without the GIL
                bodies: Mapping[str, Any] = mc.rigidBodies
                stamp = self._clock()
                poses = {}
                for name, b in bodies.items():
                    if name in wanted:
                        r = b.rotation
                        poses[name] = (
                            np.asarray(b.position, dtype=np.float64).reshape(3),
                            np.array([r.x, r.y, r.z, r.w], dtype=np.float64),
                        )
                seq += 1
                frame = _Frame(seq, stamp, poses, tuple(sorted(bodies)))
                with self._cond:
                    self._latest = frame
                    self._cond.notify_all()
        except Exception as e:
            with self._cond:
                self._error = e
                self._cond.notify_all()
        finally:
            del mc  # the SDK object is released on the thread that used it

    # -- the source ----------------------------------------------------------------------------

    def _where(self) -> str:
        host = f" at {self._hostname}" if self._hostname else ""
        return f"motioncapture {self._kind}{host}"

    def _frames(self, f: _Frame) -> tuple[F64, list[bool]]:
        frames = np.tile(np.eye(4), (len(self._names), 1, 1))
        valid = [False] * len(self._names)
        for i, name in enumerate(self._names):
            pose = f.poses.get(name)
            if pose is None:
                continue
            p, q = pose
            norm = float(np.linalg.norm(q))
            if not (np.all(np.isfinite(p)) and np.isfinite(norm) and norm > 1e-6):
                continue
            t = np.eye(4)
            t[:3, :3] = quat_to_matrix(q)
            t[:3, 3] = p
            frames[i] = map_body(self._registration, t, self._offsets_inv[i])
            valid[i] = True
        return frames, valid

    def read(self) -> Measurement | None:
        """The newest frame since the previous call as a measurement (all frames invalid if it
        is older than ``stale_after_s``), or None if nothing new arrived yet; ``TimeoutError``
        when no frame came for ``stale_after_s``."""
        with self._cond:
            f, err = self._latest, self._error
        if err is not None:
            raise ConnectionError(f"{self._where()}: the stream failed: {err}") from err
        now = self._clock()
        if f is not None and f.seq != self._consumed:
            self._consumed = f.seq
            frames, valid = self._frames(f)
            if now - f.stamp_s > self._stale_after_s:
                valid = [False] * len(valid)
            return Measurement(f.stamp_s, frames, valid, f.seq)
        last = f.stamp_s if f is not None else self._opened_s
        if now - last > self._stale_after_s:
            raise TimeoutError(
                f"{self._where()}: no frame within {self._stale_after_s} s (mocap.stale_after_s)"
            )
        return None

    def wait(self, timeout_s: float) -> bool:
        """Blocks until a frame that :meth:`read` has not returned yet is there (or the stream
        failed); False after ``timeout_s`` without one."""
        with self._cond:
            return self._cond.wait_for(
                lambda: (
                    self._error is not None
                    or (self._latest is not None and self._latest.seq != self._consumed)
                ),
                timeout_s,
            )

    def wait_for_frame(self, timeout_s: float) -> None:
        """Blocks until a frame :meth:`read` has not returned yet is there, so that a loop's
        first tick has a measurement (as ``NatNetSource.wait_for_frame``); ``TimeoutError``
        naming the system after ``timeout_s`` without one."""
        if not self.wait(timeout_s):
            raise TimeoutError(f"{self._where()}: no frame within {timeout_s} s")

    def info(self) -> dict[str, Any]:
        """``backend``, ``kind``, ``server`` (the hostname), ``bodies`` (configured, base
        first, as ``{"name", "id"}`` like every source's; libmotioncapture has no ids: None),
        ``streamed`` (the names in the newest frame), ``frames`` (received so far) and
        ``running`` (the worker thread is alive)."""
        with self._cond:
            f = self._latest
        return {
            "backend": "motioncapture",
            "kind": self._kind,
            "server": self._hostname,
            "bodies": [{"name": n, "id": None} for n in self._names],
            "streamed": list(f.streamed) if f is not None else [],
            "frames": f.seq if f is not None else 0,
            "stale_after_s": self._stale_after_s,
            "running": self.running,
        }

    @property
    def running(self) -> bool:
        """Whether the worker thread is alive."""
        return self._thread.is_alive()

    def close(self, timeout_s: float = 2.0) -> None:
        """Stops the worker thread: it ends after the SDK call in progress returns, waited for
        up to ``timeout_s`` (the thread is a daemon, so a hung SDK cannot keep the process)."""
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout_s)

    def __enter__(self) -> MotionCaptureSource:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
