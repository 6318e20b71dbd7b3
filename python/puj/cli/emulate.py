"""``puj emulate``: the simulated arm in real time behind the protocols of a real one.

A NatNet server (motion capture: the segment bodies of ``[mocap] bodies`` at ``--rate`` Hz, with
the simulated marker noise and latency) and a Modbus TCP server (valves: the holding registers
of the ``[valves]`` register map, decoded through its channel map and scaling, drive the
simulated chambers; the input registers carry their actual pressures), both on 127.0.0.1.
``puj run --config configs/emulated.toml`` closes the loop against it over real sockets; see
``docs/emulate.md``.

The emulated arm is the one of its own ``--config``: its material, geometry and ``[valves]
channels`` may differ from those of the controller's config (a stiffer arm, a miswired rig);
``--dead-chamber S C`` (repeatable) makes a chamber's valve dead.

Ports default to the config's (``[mocap] command_port``/``data_port``, ``[valves.modbus]
port``); 0 picks a free one. The bound ports are printed (the last line before the run is
``ports: {"command": …, "data": …, "modbus": …}``, JSON). Runs until SIGINT/SIGTERM or
``--duration``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

from ..io import Emulator
from ..util import config_from, interrupt_once
from . import add_config_argument


def _emulate(args: argparse.Namespace) -> int:
    config = config_from(args.config)
    mocap = config.section("mocap")
    modbus = config.section("valves").get("modbus", {})

    def port(flag: int | None, default: int) -> int:
        p = default if flag is None else flag
        if not 0 <= p <= 65535:
            raise ValueError(f"port {p} must lie in [0, 65535]")
        return p

    if args.duration is not None and not (math.isfinite(args.duration) and args.duration >= 0):
        raise ValueError(f"--duration {args.duration} must be a finite number ≥ 0")
    dead = []
    for s, c in args.dead_chamber or []:
        if not (1 <= s <= config.segments and 1 <= c <= 4):
            raise ValueError(
                f"--dead-chamber {s} {c}: segment must lie in [1, {config.segments}], "
                "chamber in [1, 4]"
            )
        dead.append((s - 1, c - 1))
    multicast = bool(mocap.get("multicast", False)) and mocap.get("backend", "none") != "none"
    emu = Emulator(
        config,
        command_port=port(args.command_port, int(mocap.get("command_port", 0))),
        data_port=port(args.natnet_port, int(mocap.get("data_port", 0))),
        modbus_port=port(args.modbus_port, int(modbus.get("port", 0))),
        mocap_rate_hz=args.rate,
        multicast=multicast,
        noise_m=args.noise,
        latency_s=args.latency,
        seed=args.seed,
        dead_chambers=dead,
    )

    with interrupt_once():
        try:
            p = emu.ports
            names = ", ".join(f"{n} ({i})" for n, i in emu.bodies)
            print(f"puj emulate: {config.segments}-segment arm on 127.0.0.1")
            print(
                f"  natnet: command port {p['command']}, data port {p['data']} "
                f"({'multicast' if multicast else 'unicast'}, {emu.mocap_rate_hz:g} Hz); "
                f"bodies {names}"
            )
            print(f"  modbus: port {p['modbus']}")
            if dead:
                cells = ", ".join(f"segment {s + 1} chamber {c + 1}" for s, c in dead)
                print(f"  dead valves: {cells}")
            print("ports: " + json.dumps(p), flush=True)
            t0 = time.monotonic()
            while args.duration is None or time.monotonic() - t0 < args.duration:
                time.sleep(0.05)
                err = emu.stats()["error"]
                if err:
                    print(f"puj emulate: error: {err}", file=sys.stderr)
                    return 1
            return 0
        except KeyboardInterrupt:
            return 0
        finally:
            s = emu.stats()
            emu.stop()
            print(
                f"puj emulate: stopped after {s['sim_time_s']:.1f} s: {s['ticks']} ticks "
                f"({s['overruns']} skipped), {s['frames_sent']} frames sent, "
                f"{s['modbus_writes']} Modbus writes",
                flush=True,
            )


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Adds ``puj emulate`` to the command line."""
    e = sub.add_parser(
        "emulate", help="the simulated arm in real time behind NatNet and Modbus TCP (127.0.0.1)"
    )
    add_config_argument(e)
    e.add_argument(
        "--natnet-port", type=int, default=None, help="NatNet data port (default [mocap] data_port)"
    )
    e.add_argument(
        "--command-port",
        type=int,
        default=None,
        help="NatNet command port (default [mocap] command_port)",
    )
    e.add_argument(
        "--modbus-port", type=int, default=None, help="Modbus TCP port (default [valves.modbus])"
    )
    e.add_argument("--duration", type=float, default=None, help="seconds (default: until Ctrl-C)")
    e.add_argument(
        "--rate", type=float, default=None, help="mocap frames per second (default: the emulator's)"
    )
    e.add_argument(
        "--noise", type=float, default=None, help="marker noise (m; default: as puj run --sim)"
    )
    e.add_argument(
        "--latency", type=float, default=None, help="mocap latency (s; default: as puj run --sim)"
    )
    e.add_argument("--seed", type=int, default=0, help="seed of the noise (default 0)")
    e.add_argument(
        "--dead-chamber",
        type=int,
        nargs=2,
        action="append",
        metavar=("S", "C"),
        help="segment S (1..n), chamber C (1..4) of the emulated arm has a dead valve "
        "(stays at 0 Pa); repeatable",
    )
    e.set_defaults(func=_emulate)
