"""The ``puj`` command line.

puj demo                                   the main job: star tracking on the simulated arm
puj experiment NAME --out DIR [--quick]    one of the paper's studies (see --help)
puj calibrate [--out FILE]                 fit the stiffness K on the (simulated) arm
puj run [--sim] [--config F] (--target X,Y,Z | --trajectory F.csv) [--duration S]
        [--record F.mcap]                  the closed loop (--sim: simulated arm; else the
                                           drivers of [mocap] and [valves])
puj replay F.mcap [--check]                re-run a recording; --check: exit 1 unless exact
puj plot F.mcap --out DIR                  tip vs target, pressures, safety states (PNG)
puj valves set|vent|sweep [--config F]     bring-up of the valves of [valves] (see --help)
puj mocap check [--config F] [--duration S]
                                           bring-up of the motion capture of [mocap]
puj emulate [--config F] [--natnet-port P] [--command-port P] [--modbus-port P] [--duration S]
                                           the simulated arm behind NatNet and Modbus TCP
puj mocap register [--config F] [--samples N] [--out F.toml]
                                           [mocap] registration and offsets from the rest pose
puj sweep SPEC.toml --out DIR [--engine local|ray] [--address ADDR] [--workers N]
                                           one experiment over many configurations
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np


def _experiment(args: argparse.Namespace) -> int:
    from .experiments import get

    run = get(args.name)
    summary = run(Path(args.out), quick=args.quick, config=args.config)
    report = Path(args.out) / "report.md"
    if report.is_file():
        print(report.read_text())
    print(f"wrote {args.out}/summary.json ({summary.get('wall_time_s', 0.0):.1f} s)")
    return 0


def _demo(args: argparse.Namespace) -> int:
    from . import demo

    summary = demo.run(Path(args.out), config=args.config)
    print()
    print(demo.main_summary(summary, Path(args.out)))
    return 0


def _calibrate(args: argparse.Namespace) -> int:
    from .experiments import calibrate

    result = calibrate.run(Path(args.out), quick=args.quick, config=args.config)
    np.set_printoptions(precision=4, suppress=True)
    print("\nfitted stiffness per segment (k_θ1 N·m/rad, k_θ2 N·m/rad, k_d N/m):")
    print(result["stiffness"])
    print("R² of the fits:")
    print(result["r2"])
    print(f"\nwrote {args.out}; use it with Config.load(...).merged(open('{args.out}').read())")
    return 0


def _run(args: argparse.Namespace) -> int:
    from . import runs
    from .io import Trajectory

    config = runs.config_from(args.config)
    target = runs.parse_target(args.target) if args.target else None
    trajectory = Trajectory.load(args.trajectory) if args.trajectory else None
    duration = args.duration
    if duration is None:
        duration = trajectory.duration_s if trajectory is not None else 8.0
    valves: dict[str, object] = {}
    report = runs.run(
        config,
        sim=args.sim,
        target=target,
        trajectory=trajectory,
        duration_s=duration,
        record=args.record,
        valves_status=valves,
    )
    print(runs.summary(report, args.record, valves))
    return runs.exit_code(report)


def _replay(args: argparse.Namespace) -> int:
    from . import runs

    return runs.replay(args.recording, args.check)


def _plot(args: argparse.Namespace) -> int:
    from . import runs

    for p in runs.plot(args.recording, args.out):
        print(f"wrote {p}")
    return 0


def _sweep(args: argparse.Namespace) -> int:
    from . import sweep

    summary = sweep.run(
        args.spec, args.out, engine=args.engine, address=args.address, workers=args.workers
    )
    print(sweep.describe(summary, Path(args.out)))
    return 130 if summary["interrupted"] else 0


CONFIG_HELP = "configuration TOML (default: the shipped paper arm)"


def parser() -> argparse.ArgumentParser:
    from .experiments import EXPERIMENTS

    p = argparse.ArgumentParser(
        prog="puj", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = p.add_subparsers(dest="command", required=True)

    d = sub.add_parser("demo", help="track a star with an unknown 200 g load (simulated arm)")
    d.add_argument("--out", default="puj-demo", help="output directory (default ./puj-demo)")
    d.add_argument("--config", type=Path, default=None, help=CONFIG_HELP)
    d.set_defaults(func=_demo)

    e = sub.add_parser("experiment", help="run one of the paper's studies on the simulated arm")
    e.add_argument("name", choices=sorted(EXPERIMENTS))
    e.add_argument("--out", required=True, help="output directory")
    e.add_argument("--quick", action="store_true", help="coarser and shorter (for tests)")
    e.add_argument("--config", type=Path, default=None, help=CONFIG_HELP)
    e.set_defaults(func=_experiment)

    c = sub.add_parser("calibrate", help="fit the diagonal stiffness K (simulated arm)")
    c.add_argument("--out", default="calibration.toml", help="TOML fragment to write")
    c.add_argument("--quick", action="store_true", help="shorter settling (for tests)")
    c.add_argument("--config", type=Path, default=None, help=CONFIG_HELP)
    c.set_defaults(func=_calibrate)

    r = sub.add_parser("run", help="run the closed loop (--sim: on the simulated arm)")
    r.add_argument("--config", type=Path, default=None, help=CONFIG_HELP)
    r.add_argument("--sim", action="store_true", help="the simulated arm instead of drivers")
    goal = r.add_mutually_exclusive_group(required=True)
    goal.add_argument("--target", help="fixed tip target X,Y,Z in metres (world frame)")
    goal.add_argument(
        "--trajectory", type=Path, help="CSV with header t,x,y,z[,qx,qy,qz,qw] (s, m)"
    )
    r.add_argument("--duration", type=float, default=None, help="seconds (default 8)")
    r.add_argument("--record", type=Path, default=None, help="record every tick to this MCAP")
    r.set_defaults(func=_run)

    rp = sub.add_parser("replay", help="re-run the controller on a recording (bit-exact check)")
    rp.add_argument("recording", type=Path)
    rp.add_argument("--check", action="store_true", help="exit 1 unless every command matches")
    rp.set_defaults(func=_replay)

    pl = sub.add_parser("plot", help="plot a recording: tip vs target, pressures, safety")
    pl.add_argument("recording", type=Path)
    pl.add_argument("--out", type=Path, required=True, help="output directory")
    pl.set_defaults(func=_plot)
    sw = sub.add_parser("sweep", help="one experiment over many configurations (local or Ray)")
    sw.add_argument("spec", type=Path, help="sweep spec TOML (examples: configs/sweeps/)")
    sw.add_argument("--out", type=Path, required=True, help="output directory (resumes)")
    sw.add_argument("--engine", choices=["local", "ray"], default="local")
    sw.add_argument("--address", default=None, help="Ray cluster address (--engine ray)")
    sw.add_argument("--workers", type=int, default=None, help="processes (default: CPUs)")
    sw.set_defaults(func=_sweep)
    from . import emulate_cli, mocap_check, mocap_register, valves_cli

    valves_cli.add_parser(sub, CONFIG_HELP)
    emulate_cli.add_parser(sub, CONFIG_HELP)
    mocap_register.add_register(mocap_check.add_parser(sub, CONFIG_HELP), CONFIG_HELP)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, OSError) as e:
        print(f"puj: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
