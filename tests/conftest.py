"""Shared helpers for the test suite: independent numpy reference formulas, and the emulated
arm (``puj emulate`` on ephemeral ports) for the tests that run a front end against it."""

from __future__ import annotations

import importlib
import json
import os
import re
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import puj
from puj.io import Runner, RunReport, SimulatedRig

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"
SHARED = ROOT.parent / "shared"


def require(module: str):
    """Imports a peer library; skips without it locally, but fails in CI (CI=true), where the
    test extra installs it and a silent skip would hide a broken peer check."""
    if os.environ.get("CI", "").lower() == "true":
        return importlib.import_module(module)
    return pytest.importorskip(module)


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def homogeneous(r: np.ndarray, p) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = r
    t[:3, 3] = p
    return t


def random_pose(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random rotation (via a unit quaternion) and a translation within 2 m."""
    q = rng.normal(size=4)
    x, y, z, w = q / np.linalg.norm(q)
    r = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    return homogeneous(r, rng.uniform(-2, 2, size=3))


def vee(w: np.ndarray) -> np.ndarray:
    return np.array([w[2, 1], w[0, 2], w[1, 0]])


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)


# ---- the emulated arm ---------------------------------------------------------------------

EMULATED = CONFIGS / "emulated.toml"
EMULATED_CONFIG = puj.Config.load(EMULATED)
PUJ = [sys.executable, "-m", "puj.cli"]


def reachable_target(pressures: list[float], config: puj.Config = EMULATED_CONFIG) -> np.ndarray:
    """The tip of the static equilibrium under known pressures: a target the arm can reach."""
    state = puj.sim.SoftArmSim(config).solve_static(np.tile(pressures, (4, 1)), tip_mass=0.0)
    return np.asarray(state.frames[-1][:3, 3])


GOAL = reachable_target([6.0e4, 1.0e4, 7.0e4, 0.0])


def ctl_binary() -> Path:
    """The newest puj-ctl built under target/ (scripts/check.sh builds it with profile ``ci``;
    a ``--release`` build serves too); skipped only outside CI."""
    target = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    name = "puj-ctl.exe" if os.name == "nt" else "puj-ctl"
    built = [p for p in (target / "ci" / name, target / "release" / name) if p.exists()]
    if built:
        return max(built, key=lambda p: p.stat().st_mtime)
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(f"puj-ctl is not built under {target}: cargo build -p puj-ctl --profile ci")
    pytest.skip(f"puj-ctl is not built under {target} (cargo build -p puj-ctl --profile ci)")


def puj_cli(
    *args: str, timeout: float = 120, cwd: Path | None = None
) -> subprocess.CompletedProcess[str]:
    """``puj ARGS`` of this interpreter, run to completion with its output captured as text."""
    return subprocess.run([*PUJ, *args], capture_output=True, text=True, timeout=timeout, cwd=cwd)


def puj_ok(
    *args: str, timeout: float = 300, cwd: Path | None = None
) -> subprocess.CompletedProcess[str]:
    """:func:`puj_cli` that must exit 0 (the tail of stderr otherwise)."""
    r = puj_cli(*args, timeout=timeout, cwd=cwd)
    assert r.returncode == 0, r.stderr[-3000:]
    return r


@contextmanager
def long_sim_run(
    record: Path, min_bytes: int = 1, stdout: int = subprocess.PIPE, stderr: int = subprocess.PIPE
) -> Iterator[subprocess.Popen[str]]:
    """``puj run --sim`` recording to ``record`` for far longer than any test (simulated time
    is faster than the wall clock, still minutes), yielded once the recording holds
    ``min_bytes`` (the loop is running); killed on exit if still alive."""
    p = subprocess.Popen(
        [*PUJ, "run", "--sim", "--target", "0.05,0,0.6", "--duration", "100000"]
        + ["--record", str(record)],
        stdout=stdout,
        stderr=stderr,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60
        while not (record.is_file() and record.stat().st_size >= min_bytes):
            assert p.poll() is None, p.communicate()
            assert time.monotonic() < deadline, f"the run did not record {min_bytes} bytes"
            time.sleep(0.02)
        yield p
    finally:
        kill(p)


def in_process_run(duration_s: float) -> RunReport:
    """The run to ``GOAL`` in-process on the emulator's rig (that of ``puj run --sim``, seed 0)
    on simulated time: what a front end against ``puj emulate`` is compared with."""
    rig = SimulatedRig.for_sim_run(EMULATED_CONFIG, seed=0)
    return Runner(EMULATED_CONFIG, rig, rig).run(GOAL, duration_s)


def check_converges_like_in_process(name: str, record: Path, stdout: str, capsys: Any) -> Any:
    """The checks of a front end's 8 s driver run to ``GOAL`` against ``puj emulate``,
    recorded to ``record``: it printed its measured final error and no simulated one; its last
    measured tip is within 3 mm of ``GOAL``, the in-process run's (:func:`in_process_run`)
    within 2 mm, the two within 4 mm of each other; every tick but the first (which may come
    before the first frame) was controlled on a valid, fresh measurement, and at least 150 of
    the 160 slots ran (a loaded machine may make the loop skip some). Returns the recording."""
    from puj.recording import read

    assert "final error (simulated" not in stdout, "a driver run knows no truth"
    printed = re.search(r"final error \(measured\): ([0-9.]+) mm", stdout)
    assert printed is not None, stdout
    r = read(record)
    tip = r.ticks["frames"][-1, -1, :3, 3]
    error = float(np.linalg.norm(tip - GOAL))
    report = in_process_run(8.0)
    sim_tip = report.trace["tip_m"][-1]
    sim_error = float(np.linalg.norm(sim_tip - GOAL))
    with capsys.disabled():
        print(
            f"\nfinal tip error: {name} {error * 1e3:.2f} mm (printed {printed.group(1)} mm), "
            f"in-process {sim_error * 1e3:.2f} mm (true {report.final_true_error_m * 1e3:.2f} "
            f"mm); tips {np.linalg.norm(tip - sim_tip) * 1e3:.2f} mm apart"
        )
    assert sim_error < 2e-3
    assert error < 3e-3
    assert np.linalg.norm(tip - sim_tip) < 4e-3
    assert r.complete and len(r) >= 150
    assert np.all(r.ticks["safety_state"][1:] == 0), r.events
    return r


def at_ports(ports: dict[str, int]) -> puj.Config:
    """``configs/emulated.toml`` pointed at an emulator's ports."""
    return EMULATED_CONFIG.merged(
        f"[mocap]\ncommand_port = {ports['command']}\ndata_port = {ports['data']}\n"
        f"[valves.modbus]\nport = {ports['modbus']}\n"
    )


def kill(p: subprocess.Popen[str]) -> None:
    if p.poll() is None:
        p.kill()
    p.wait(timeout=10)


@contextmanager
def emulated(
    config: Path, front_config: Path, *flags: str, duration_s: int = 120
) -> Iterator[tuple[subprocess.Popen[str], dict[str, int], Path]]:
    """``puj emulate --config config`` on ephemeral ports (with ``flags``); yields the process,
    its ports and ``front_config``, written as ``configs/emulated.toml`` at those ports for a
    front end (``puj run``, ``puj-ctl run``, ``puj calibrate``, ...) against it."""
    p = subprocess.Popen(
        [*PUJ, "emulate", "--config", str(config), "--duration", str(duration_s)]
        + ["--command-port", "0", "--natnet-port", "0", "--modbus-port", "0", *flags],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        ports = None
        assert p.stdout is not None
        for line in p.stdout:
            if line.startswith("ports: "):
                ports = json.loads(line[len("ports: ") :])
                break
        assert ports is not None, p.stderr.read() if p.stderr else ""
        front_config.write_text(at_ports(ports).to_toml())
        yield p, ports, front_config
    finally:
        kill(p)


@pytest.fixture
def emulator(tmp_path: Path) -> Iterator[tuple[subprocess.Popen[str], dict[str, int], Path]]:
    """``puj emulate`` on ephemeral ports; yields the process, its ports and a config file for
    a front end (``puj run``, ``puj-ctl run``) against it."""
    with emulated(EMULATED, tmp_path / "run.toml") as e:
        yield e


def holding(client: Any) -> list[int]:
    """The 16 holding registers of the emulated valves, read by a pymodbus client."""
    r = client.read_holding_registers(0, count=16)
    assert not r.isError(), r
    return list(r.registers)


def wait_pressurized(client: Any, run: subprocess.Popen[str]) -> list[int]:
    """Polls the registers until the run commands pressure (at most 20 s)."""
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        assert run.poll() is None, run.communicate()
        regs = holding(client)
        if any(regs):
            return regs
        time.sleep(0.05)
    raise AssertionError(f"the run never pressurized the emulated valves: {run.args}")


@contextmanager
def pressurized(
    ports: dict[str, int], args: list[str]
) -> Iterator[tuple[Any, subprocess.Popen[str]]]:
    """A pymodbus client connected to the emulator's valves and the front end ``args`` started
    against it, yielded once the run commands pressure; the run is killed and the client
    closed on exit."""
    from pymodbus.client import ModbusTcpClient

    client = ModbusTcpClient("127.0.0.1", port=ports["modbus"])
    assert client.connect()
    run = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_pressurized(client, run)
        yield client, run
    finally:
        kill(run)
        client.close()
