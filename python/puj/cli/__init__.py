"""The ``puj`` command line.

puj demo                                   the main job: star tracking on the simulated arm
puj experiment NAME --out DIR [--quick]    one of the paper's studies (see --help)
puj calibrate [--sim] [--config F] [--out F.toml] [--report DIR] [--record F.mcap] [--quick]
                                           fit the stiffness K (--sim: on the simulated arm;
                                           else through the drivers of [mocap] and [valves])
puj identify F.mcap [--out F.toml] [--plot F.png]
                                           fit E, damping ratio, valve time constant to it
puj run [--sim] [--config F] (--target X,Y,Z | --trajectory F.csv) [--duration S]
        [--record F.mcap]                  the closed loop (--sim: simulated arm; else the
                                           drivers of [mocap] and [valves])
puj replay F.mcap [--check]                re-run a recording; --check: exit 1 unless exact
puj plot F.mcap --out DIR                  tip vs target, pressures, load estimate, safety (PNG)
puj valves set|vent|sweep [--config F]     bring-up of the valves of [valves] (see --help)
puj mocap check [--config F] [--duration S]
                                           bring-up of the motion capture of [mocap]
puj emulate [--config F] [--natnet-port P] [--command-port P] [--modbus-port P] [--duration S]
                                           the simulated arm behind NatNet and Modbus TCP
puj mocap register [--config F] [--samples N] [--out F.toml]
                                           [mocap] registration and offsets from the rest pose
puj sweep SPEC.toml --out DIR [--engine local|ray] [--address ADDR] [--workers N]
                                           one experiment over many configurations

exit status: 0 done (a run stopped by Ctrl-C or SIGTERM included: it vented and reports);
1 a device or file failed (the message names it), a run ended in a fault, a check failed;
2 a bad argument, configuration or input file (the message names the key or argument);
130 interrupted before the work was done. Errors are one line `puj: <message>` on stderr.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from puj._core import ConvergenceError

#: Exit statuses of ``puj`` (README.md, "The loop"; docs/architecture.md).
EXIT_FAILED = 1  # a device or file error, a run that ended in a fault, a check that failed
EXIT_INPUT = 2  # a bad argument, configuration or input file (argparse's usage errors too)
EXIT_INTERRUPTED = 130

CONFIG_HELP = "configuration TOML (default: the shipped paper arm)"


def config_file(text: str) -> Path:
    """The ``--config`` argument: a file that exists (a usage error, exit 2, otherwise)."""
    path = Path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"{text}: no such file")
    return path


def add_config_argument(p: argparse.ArgumentParser) -> None:
    """``--config F``, read by :func:`puj.util.config_from` (the paper arm without it)."""
    p.add_argument("--config", type=config_file, default=None, help=CONFIG_HELP)


def parser() -> argparse.ArgumentParser:
    from . import calibrate, demo, emulate, experiment, identify, mocap, run, sweep, valves

    p = argparse.ArgumentParser(
        prog="puj", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = p.add_subparsers(dest="command", required=True)
    demo.add_parser(sub)
    experiment.add_parser(sub)
    calibrate.add_parser(sub)
    identify.add_parser(sub)
    run.add_parser(sub)
    sweep.add_parser(sub)
    valves.add_parser(sub)
    emulate.add_parser(sub)
    mocap.add_parser(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Runs one command; the one place where its errors become a message and an exit status:
    a bad argument, configuration or input (``ValueError``) exits 2, a device or file failure
    (``OSError``: ``TimeoutError``, ``ConnectionError``, ``puj.DeviceError``) and a solver that
    did not converge (``puj.ConvergenceError``) exit 1."""
    args = parser().parse_args(argv)
    try:
        return int(args.func(args))
    except ValueError as e:
        print(f"puj: {e}", file=sys.stderr)
        return EXIT_INPUT
    except OSError as e:
        print(f"puj: {e}", file=sys.stderr)
        return EXIT_FAILED
    except ConvergenceError as e:
        print(f"puj: {e}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print("puj: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
