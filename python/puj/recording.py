"""Read a puj run recording (MCAP) into numpy arrays.

A pure-Python reader on the ``mcap`` package's non-seeking :class:`~mcap.stream_reader.StreamReader`
and numpy, independent of the Rust reader: it decodes the ticks from the layout the file
describes (the tick schema's JSON: field names, dtypes, shapes, offsets). It reads complete
files and files cut anywhere (a killed writer): every chunk before the cut comes back, a chunk
cut in the middle is lost whole. A file that ends with its summary and footer was finished, not
cut: a chunk of it that does not read back (a CRC mismatch) is an error naming the chunk, as in
the Rust reader. The format is documented in ``docs/recording.md``.

>>> rec = read("run.mcap")                                  # doctest: +SKIP
>>> rec.ticks["command"].shape                              # doctest: +SKIP
(T, n, 4)
"""

from __future__ import annotations

import json
import os
import struct
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Message, Metadata
from mcap.stream_reader import CRCValidationError, StreamReader
from numpy.typing import NDArray

__all__ = ["LAYOUT_VERSION", "STAGES", "Event", "Recording", "read", "SAFETY_STATES"]

#: Layout version written now; this reader reads versions 1 to it (version 2, written before the
#: tick recorded the load estimate, has no ``load_kg``; version 1, written before the estimate
#: stage, has no ``q_hat`` either and six stage times).
LAYOUT_VERSION = 3
#: Names of the stages timed in ``timings_ns``, in order (:attr:`Recording.stages` for a file).
STAGES = ("read", "check", "estimate", "update", "limit", "write", "record")
_STAGES_V1 = ("read", "check", "update", "limit", "write", "record")
#: Names of the safety states by their number.
SAFETY_STATES = ("run", "hold", "vented", "fault")

TICK_TOPIC = "/puj/tick"
EVENT_TOPIC = "/puj/event"
HEADER_METADATA = "puj.recording"
CONFIG_METADATA = "puj.config"
FORMAT_NAME = "puj-recording"
_EVENT_HEADER = struct.Struct("<IBBHQdI")  # version, from, to, reserved, tick, now_s, cause_len
_POSE_FIELDS = ("frames", "target", "truth")
_FLAG_FIELDS = (
    "fresh",
    "target_is_pose",
    "has_target_velocity",
    "controller_ran",
    "has_device_stamp",
    "pressure_limited",
    "rate_limited",
    "has_truth",
    "valid",
)


@dataclass(frozen=True)
class Event:
    """A safety-state transition or another notable event."""

    tick: int
    """Tick at which it happened."""
    now_s: float
    """Time on the run's clock (s)."""
    from_state: int
    """Safety state before (0 run, 1 hold, 2 vented, 3 fault)."""
    to_state: int
    """Safety state after."""
    cause: str
    """What caused it."""


@dataclass
class Recording:
    """A recording read back.

    ``ticks`` maps each field of the tick layout to an array of shape ``(T, ...)``: poses
    (``frames`` ``(T, n+1, 4, 4)``, ``target`` ``(T, 4, 4)``, ``truth`` ``(T, n+1, 4, 4)`` when
    recorded) as homogeneous matrices, flags as ``bool``, the rest in their layout dtype
    (``command`` and ``command_raw`` ``(T, n, 4)`` Pa, ``timings_ns`` ``(T, 7)`` in the order of
    :attr:`stages`, ``q_hat`` ``(T, 4n)`` — ``(T, 3n)`` for the PCC baseline — the configuration
    the controller's model estimated, ``load_kg`` ``(T,)`` the tip load the controller assumed,
    0 where it did not run or its estimate is off, …). ``device_stamp_s`` and
    ``target_velocity`` are NaN where absent, ``truth`` where ``has_truth`` is false, ``q_hat``
    where the estimate did not run. The arrays are the file's own fields: a version-2 file has
    no ``load_kg``, a version-1 file no ``q_hat`` either and six stage times
    (no ``estimate``).
    """

    n_segments: int
    version: int
    config_text: str
    header: dict[str, str]
    layout: dict[str, Any]
    ticks: dict[str, NDArray[Any]]
    events: list[Event] = field(default_factory=list)
    complete: bool = False
    """Whether the file ended with its footer (it was not cut)."""
    stop_reason: str | None = None
    """Why reading stopped early, for a file that is not complete."""

    def __len__(self) -> int:
        return int(self.ticks["tick"].shape[0])

    @property
    def stages(self) -> tuple[str, ...]:
        """Names of the stages timed in ``ticks["timings_ns"]``, in order."""
        return _STAGES_V1 if self.version == 1 else STAGES


def _tick_dtype(layout: dict[str, Any]) -> np.dtype[Any]:
    names, formats, offsets = [], [], []
    for f in layout["fields"]:
        names.append(f["name"])
        shape = tuple(f["shape"])
        formats.append((f["dtype"], shape) if shape else f["dtype"])
        offsets.append(f["offset"])
    return np.dtype(
        {"names": names, "formats": formats, "offsets": offsets, "itemsize": layout["size"]}
    )


def _homogeneous(rows: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(..., 3, 4)`` rows of ``[R | t]`` -> ``(..., 4, 4)`` homogeneous matrices."""
    out = np.zeros((*rows.shape[:-2], 4, 4))
    out[..., :3, :] = rows
    out[..., 3, 3] = 1.0
    return out


def _check_header(header: dict[str, str]) -> dict[str, Any]:
    if header.get("format") != FORMAT_NAME:
        raise ValueError(f"format {header.get('format')!r}, expected {FORMAT_NAME!r}")
    version = int(header["version"])
    if not 1 <= version <= LAYOUT_VERSION:
        raise ValueError(f"layout version {version}; this reader knows 1 to {LAYOUT_VERSION}")
    layout: dict[str, Any] = json.loads(header["tick_layout"])
    n = int(header["n_segments"])
    if layout["version"] != version or layout["n_segments"] != n:
        raise ValueError(f"tick_layout (version {layout['version']}, n {layout['n_segments']})")
    return layout


def read(path: str | os.PathLike[str]) -> Recording:
    """Read the recording at ``path`` (complete or cut). Raises ``ValueError`` for a file that is
    not a puj recording or has no header and configuration (cut inside its first records), and
    ``OSError`` naming the chunk for a finished file (summary and footer) that does not read
    back whole."""
    header: dict[str, str] | None = None
    layout: dict[str, Any] | None = None
    config_text: str | None = None
    topics: dict[int, str] = {}
    payloads: list[bytes] = []
    events: list[Event] = []
    footer = False
    stop_reason: str | None = None
    with open(path, "rb") as f:
        reader = StreamReader(f, skip_magic=False, emit_chunks=False, validate_crcs=True)
        try:
            for record in reader.records:
                if isinstance(record, Metadata):
                    if record.name == HEADER_METADATA:
                        header = dict(record.metadata)
                        layout = _check_header(header)
                    elif record.name == CONFIG_METADATA:
                        config_text = record.metadata.get("toml")
                elif isinstance(record, Channel):
                    topics[record.id] = record.topic
                elif isinstance(record, Message):
                    topic = topics.get(record.channel_id)
                    if layout is None:
                        raise ValueError(f"{path}: message before the {HEADER_METADATA} header")
                    if topic == TICK_TOPIC:
                        if len(record.data) != layout["size"]:
                            raise ValueError(
                                f"{path}: tick {len(payloads)} has {len(record.data)} bytes, "
                                f"the layout {layout['size']}"
                            )
                        payloads.append(record.data)
                    elif topic == EVENT_TOPIC:
                        events.append(_event(record.data, len(events)))
                elif isinstance(record, Footer):
                    footer = True
        except (McapError, CRCValidationError, struct.error, EOFError) as e:
            stop_reason = f"{type(e).__name__}: {e}"
            stopped_at = f.tell()
            f.seek(0)
            data = f.read()
            if _has_summary(data):
                raise OSError(
                    f"{path}: corrupt: {_where_in(data, stopped_at)}, {stop_reason}; the file "
                    "has its summary and footer, so it was finished, not cut"
                ) from e
    complete = footer and stop_reason is None
    if header is None or layout is None:
        raise ValueError(f"{path}: not a puj recording (no {HEADER_METADATA} metadata)")
    if config_text is None:
        raise ValueError(f"{path}: no {CONFIG_METADATA} metadata with a 'toml' entry")
    dtype = _tick_dtype(layout)
    raw = np.frombuffer(b"".join(payloads), dtype=dtype)
    if raw.size and (
        np.any(raw["version"] != layout["version"])
        or np.any(raw["n_segments"] != layout["n_segments"])
    ):
        raise ValueError(f"{path}: a tick's version or n differs from the header")
    ticks: dict[str, NDArray[Any]] = {}
    for name in dtype.names or ():
        a = np.ascontiguousarray(raw[name])
        if name in _POSE_FIELDS:
            a = _homogeneous(a)
        elif name in _FLAG_FIELDS:
            a = a.astype(bool)
        ticks[name] = a
    return Recording(
        n_segments=int(header["n_segments"]),
        version=int(header["version"]),
        config_text=config_text,
        header=header,
        layout=layout,
        ticks=ticks,
        events=events,
        complete=complete,
        stop_reason=None if complete else stop_reason,
    )


_MAGIC = b"\x89MCAP0\r\n"
_OP_FOOTER = 0x02
_OP_CHUNK = 0x06
_RECORD_HEAD = struct.Struct("<BQ")  # opcode, length


def _has_summary(data: bytes) -> bool:
    """Whether ``data`` ends with a footer record and the end magic, and the footer points at a
    summary section: a file the recorder finished."""
    at = len(data) - _RECORD_HEAD.size - 20 - len(_MAGIC)
    if at < len(_MAGIC) or data[-len(_MAGIC) :] != _MAGIC:
        return False
    op, length = _RECORD_HEAD.unpack_from(data, at)
    (summary_start,) = struct.unpack_from("<Q", data, at + _RECORD_HEAD.size)
    return op == _OP_FOOTER and length == 20 and summary_start != 0


def _where_in(data: bytes, pos: int) -> str:
    """Names what holds byte ``pos`` (where reading stopped): the chunk whose records end there or
    around it (walking the top-level records from the start magic), else the byte offset."""
    at, index = len(_MAGIC), 0
    found: tuple[int, int, int] | None = None
    while at + _RECORD_HEAD.size <= len(data) and at < pos:
        op, length = _RECORD_HEAD.unpack_from(data, at)
        end = at + _RECORD_HEAD.size + length
        if op == _OP_CHUNK:
            found = (index, at, end)
            index += 1
        if end > len(data):
            break
        at = end
    if found is not None and pos <= found[2]:
        return f"chunk {found[0]} (bytes {found[1]}..{found[2]})"
    return f"the record before byte {pos}"


def _event(data: bytes, index: int) -> Event:
    if len(data) < _EVENT_HEADER.size:
        raise ValueError(f"event {index}: {len(data)} bytes, expected >= {_EVENT_HEADER.size}")
    version, from_state, to_state, _, tick, now_s, length = _EVENT_HEADER.unpack_from(data)
    if not 1 <= version <= LAYOUT_VERSION or len(data) != _EVENT_HEADER.size + length:
        raise ValueError(f"event {index}: version {version}, cause length {length}")
    cause = data[_EVENT_HEADER.size :].decode("utf-8")
    return Event(tick, now_s, from_state, to_state, cause)
