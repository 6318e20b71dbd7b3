"""The channel map checked by the motion capture (``puj valves sweep --check``): each chamber is
pressurised in turn, and the settled change of every segment's bend says which segment it
moved, in which direction and by how much.

The model's expectation for chamber ``c`` of segment ``s`` at pressure ``p`` is the bend
``Δ(θ1, θ2) = (τ_y / k_θ1, τ_x / k_θ2)`` of that segment alone, with ``(τ_y, τ_x)`` of paper
eq. (7) (``TaskSpaceController.torques_of``) and ``k`` the ``[controller] stiffness``. In the
2 × 2 layout the four chambers of a segment bend it along four diagonals 90° apart, so the
direction of a measured bend names the chamber. A chamber whose measured bend is

* largest on its own segment and closest in direction to its own expected bend: ``ok``;
* largest on another segment: ``wrong segment`` (a swapped channel or tube between segments);
* on its own segment but closer to another chamber's direction: ``wrong direction`` (crossed
  tubes within the segment);
* below ``dead_fraction`` of the expected bend everywhere: ``dead`` (a dead valve, a tube off).

The corrected map gives each physical chamber the channel that moved it; a chamber nothing
moved gets the channel that moved nothing when exactly one is left (its valve is dead: the
channel is right but the valve is not), and is left as configured otherwise.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

import puj

from .settle import Settling, Step, pressure_cap, run_steps
from .util import F64

OK, WRONG_SEGMENT, WRONG_DIRECTION, DEAD = "ok", "wrong segment", "wrong direction", "dead"


def channel_map(config: puj.Config) -> list[list[int]]:
    """``[valves] channels`` of ``config`` (default: segment s, chamber c → 4 s + c)."""
    ch = config.section("valves").get("channels")
    n = config.segments
    if ch is None:
        return [[4 * s + c for c in range(4)] for s in range(n)]
    return [[int(v) for v in row] for row in ch]


def expected_bends(config: puj.Config, pressure_pa: float) -> F64:
    """``(n, 4, 2)``: the bend ``Δ(θ1, θ2)`` (rad) of segment s when its chamber c alone holds
    ``pressure_pa`` (module documentation)."""
    ctl = puj.TaskSpaceController(config)
    k = np.asarray(config.section("controller")["stiffness"], dtype=float)
    n = config.segments
    out = np.zeros((n, 4, 2))
    for s in range(n):
        for c in range(4):
            p = np.zeros((n, 4))
            p[s, c] = pressure_pa
            tau = ctl.torques_of(p)[s]
            out[s, c] = tau[:2] / k[s, :2]
    return out


@dataclass(frozen=True)
class Finding:
    """One chamber's check. ``segment``, ``chamber`` (0-based) are the commanded ones,
    ``channel`` its configured device output; ``moved`` the physical ``(segment, chamber)`` the
    measurement points to (None: nothing moved); ``bend`` the measured ``Δ(θ1, θ2)`` per
    segment ``(n, 2)`` rad, ``expected`` the model's for the commanded chamber ``(2,)``."""

    segment: int
    chamber: int
    channel: int
    moved: tuple[int, int] | None
    bend: F64
    expected: F64

    @property
    def verdict(self) -> str:
        if self.moved is None:
            return DEAD
        if self.moved[0] != self.segment:
            return WRONG_SEGMENT
        return OK if self.moved[1] == self.chamber else WRONG_DIRECTION

    @property
    def ratio(self) -> float:
        """Measured over expected bend magnitude, on the segment that moved most."""
        m = float(np.max(np.linalg.norm(self.bend, axis=1)))
        return m / max(float(np.linalg.norm(self.expected)), 1e-12)

    def describe(self) -> str:
        s, c = self.segment + 1, self.chamber + 1
        i = int(np.argmax(np.linalg.norm(self.bend, axis=1)))
        b = self.bend[i]
        head = f"segment {s} chamber {c} (channel {self.channel}): "
        if self.moved is None:
            return head + (
                f"DEAD: the largest bend, {np.linalg.norm(b) * 1e3:.1f} mrad on segment {i + 1}, "
                f"is {self.ratio:.0%} of the {np.linalg.norm(self.expected) * 1e3:.0f} mrad "
                "expected"
            )
        ms, mc = self.moved
        what = (
            f"bends segment {ms + 1} by {np.linalg.norm(b) * 1e3:.0f} mrad towards "
            f"{np.degrees(np.arctan2(b[1], b[0])):.0f}° in (θ1, θ2) ({self.ratio:.0%} of the model)"
        )
        if self.verdict == OK:
            return head + "ok: " + what
        return head + f"{self.verdict.upper()}: {what}, as chamber {mc + 1} of segment {ms + 1}"


def classify(
    segment: int,
    chamber: int,
    channel: int,
    bend: F64,
    expected: F64,
    dead_fraction: float = 0.25,
) -> Finding:
    """The finding for commanded ``(segment, chamber)`` from the measured bends ``(n, 2)`` and
    the model's expected bends ``(n, 4, 2)`` at the same pressure."""
    bend = np.asarray(bend, dtype=float)
    mags = np.linalg.norm(bend, axis=1)
    own = expected[segment, chamber]
    i = int(np.argmax(mags))
    moved: tuple[int, int] | None = None
    if mags[i] >= dead_fraction * np.linalg.norm(own):
        dirs = expected[i] / np.linalg.norm(expected[i], axis=1, keepdims=True)
        moved = (i, int(np.argmax(dirs @ (bend[i] / mags[i]))))
    return Finding(segment, chamber, channel, moved, bend, own)


def corrected_channels(
    channels: list[list[int]], findings: list[Finding]
) -> tuple[list[list[int]], list[str]]:
    """The channel map the findings point to, and notes on what it cannot settle."""
    out = [row[:] for row in channels]
    notes: list[str] = []
    assigned: dict[tuple[int, int], int] = {}
    for f in findings:
        if f.moved is None:
            continue
        if f.moved in assigned:
            notes.append(
                f"channels {assigned[f.moved]} and {f.channel} both move segment "
                f"{f.moved[0] + 1} chamber {f.moved[1] + 1}: check the tubes by hand"
            )
            continue
        assigned[f.moved] = f.channel
    checked = {(f.segment, f.chamber) for f in findings}
    if len(checked) < sum(len(r) for r in channels):
        notes.append("only some chambers were checked: the others are left as configured")
    for (s, c), ch in assigned.items():
        out[s][c] = ch
    dead = [f.channel for f in findings if f.moved is None]
    used = set(assigned.values())
    unmoved = [(s, c) for s, c in sorted(checked) if (s, c) not in assigned]
    if len(dead) == 1 and len(unmoved) == 1:
        s, c = unmoved[0]
        out[s][c] = dead[0]
        notes.append(
            f"segment {s + 1} chamber {c + 1}: nothing moved it; channel {dead[0]} moved "
            "nothing, so its valve (or tube) is dead: repair it, the channel is kept"
        )
    else:
        for s, c in unmoved:
            if out[s][c] in used:
                notes.append(
                    f"segment {s + 1} chamber {c + 1}: no channel moved it, and its configured "
                    f"channel {out[s][c]} drives another chamber"
                )
        if dead:
            notes.append("channels that moved nothing: " + ", ".join(map(str, dead)))
    return out, notes


def toml_channels(channels: list[list[int]]) -> str:
    """``channels = [[…], …]`` for a ``[valves]`` section."""
    return "channels = [" + ", ".join("[" + ", ".join(map(str, r)) + "]" for r in channels) + "]"


def check(
    config: puj.Config,
    source: Any,
    sink: Any,
    pressure_pa: float,
    cells: list[tuple[int, int]],
    *,
    clock: Any | None = None,
    settling: Settling | None = None,
    record: str | os.PathLike[str] | None = None,
    report: Callable[[str], None] = print,
    progress: Callable[[str], None] | None = None,
    dead_fraction: float = 0.25,
) -> list[Finding]:
    """Pressurises each ``(segment, chamber)`` of ``cells`` in turn to ``pressure_pa`` (clamped
    to the pressure cap), back to 0 Pa after each, every pattern held until settled — through
    :func:`puj.settle.run_steps` (the runner's supervisor, recorder and vents) — and classifies
    each chamber's effect against the rest before it: one ``report`` line per chamber at the
    end, one ``progress`` line per settled step while it runs. Raises as ``run_steps`` does."""
    n = config.segments
    p_on = min(pressure_pa, pressure_cap(config))
    expected = expected_bends(config, p_on)
    channels = channel_map(config)
    rest = np.zeros((n, 4))
    steps = [Step(rest, "all vented", None)]
    for s, c in cells:
        p = np.zeros((n, 4))
        p[s, c] = p_on
        steps += [
            Step(p, f"segment {s + 1} chamber {c + 1} at {p_on:.0f} Pa", (s, c)),
            Step(rest, "all vented", None),
        ]
    held, _ = run_steps(
        config, source, sink, steps, clock=clock, settling=settling, record=record,
        report=progress,
    )  # fmt: skip
    findings = []
    for before, on in zip(held[0::2], held[1::2], strict=False):
        s, c = on.step.key
        bend = on.coords[:, :2] - before.coords[:, :2]
        f = classify(s, c, channels[s][c], bend, expected, dead_fraction)
        report(f"{f.describe()} (settled in {on.settle_s:.1f} s)")
        findings.append(f)
    return findings
