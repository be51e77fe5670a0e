"""The ``closerange`` command.

closerange list
closerange run NAME_OR_YAML [--duration S] [--out DIR] [--meshcat]
closerange calibrate NAME_OR_YAML [--out DIR]
closerange run NAME_OR_YAML --record BAG
closerange replay BAG --scenario NAME_OR_YAML [--out DIR] [--playback YAML]
closerange import SOURCE... --out BAG [--intrinsics FX FY CX CY] [--rate HZ]
"""

import argparse
import sys
from pathlib import Path

from closerange.systems.common.config import ConfigError


def _cmd_list(args):
    from closerange.diagrams.scenario import (
        scenario_description,
        scenario_names,
    )

    names = scenario_names()
    width = max((len(n) for n in names), default=0)
    for name in names:
        print(f"{name:<{width}}  {scenario_description(name)}")
    return 0


def _cmd_run(args):
    from closerange.diagrams.runner import make_meshcat, run_scenario

    meshcat = make_meshcat(live=args.meshcat)
    out_dir = (
        Path(args.out) if args.out else Path("out") / Path(args.scenario).stem
    )
    result = run_scenario(
        args.scenario,
        out_dir,
        duration=args.duration,
        meshcat=meshcat,
        progress=not args.quiet,
        record=args.record,
    )
    print(
        f"simulated {result.scenario.duration:g} s in "
        f"{result.wall_time:.1f} s wall time; wrote:"
    )
    for path in result.files:
        print(f"  {path}")
    if args.meshcat and sys.stdin.isatty():
        input(
            f"Meshcat still serving at {meshcat.web_url()}; "
            "press Enter to quit."
        )
    return 0


def _cmd_calibrate(args):
    try:
        from closerange.diagrams import calibrate
    except ModuleNotFoundError:
        print(
            "closerange calibrate: not available in this build",
            file=sys.stderr,
        )
        return 2
    return calibrate.main(args)


def _cmd_replay(args):
    from closerange.diagrams.recording import replay_command

    return replay_command(args)


def _cmd_import(args):
    from closerange.systems.recording.real_frames import import_command

    return import_command(args)


def make_parser():
    parser = argparse.ArgumentParser(
        prog="closerange",
        description="Close-range safety monitoring for pHRI (SAPHARI D4.1.1)"
        " in Drake.",
    )
    commands = parser.add_subparsers(dest="command", required=True)
    commands.add_parser("list", help="show the shipped scenarios")
    run = commands.add_parser("run", help="simulate a scenario")
    run.add_argument(
        "scenario",
        help="a name from `closerange list` or a path to a scenario YAML",
    )
    run.add_argument(
        "--duration",
        type=float,
        default=None,
        help="simulated time [s] (default: the scenario's)",
    )
    run.add_argument(
        "--out",
        default=None,
        help="output directory (default: out/<scenario>)",
    )
    run.add_argument(
        "--meshcat",
        action="store_true",
        help="serve a live Meshcat on localhost while running",
    )
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.add_argument(
        "--record",
        default=None,
        metavar="BAG",
        help="also write the run's sensor streams to a ROS 2 bag (MCAP), "
        "e.g. run.mcap",
    )
    replay = commands.add_parser(
        "replay", help="play a recorded bag through a scenario's diagram"
    )
    replay.add_argument("bag", help="ROS 1 .bag, ROS 2 bag folder or .mcap")
    replay.add_argument(
        "--scenario", required=True, help="name or YAML of the diagram"
    )
    replay.add_argument("--out", default=None, help="output directory")
    replay.add_argument(
        "--playback",
        default=None,
        help="YAML mapping the bag's topics to the scenario's sensors "
        "(default: the topics closerange run --record writes)",
    )
    replay.add_argument(
        "--duration", type=float, default=None, help="[s] (default: the bag's)"
    )
    replay.add_argument("--quiet", action="store_true", help="no progress bar")
    calibrate = commands.add_parser(
        "calibrate",
        help="extrinsic camera calibration with the arm as the "
        "target (seed §3.3)",
    )
    calibrate.add_argument("scenario")
    calibrate.add_argument("--out", default=None)
    imp = commands.add_parser(
        "import",
        help="real depth frames (organised .pcd, 16-bit TIFF/PNG with "
        "OpenNI .xml intrinsics) into a bag for replay",
    )
    imp.add_argument("sources", nargs="+", help=".pcd files or depth images")
    imp.add_argument("--out", required=True, help="bag to write")
    imp.add_argument(
        "--intrinsics",
        type=float,
        nargs=4,
        metavar=("FX", "FY", "CX", "CY"),
        default=None,
        help="[px] (default: the .xml beside each image, or fitted to an "
        "organised cloud)",
    )
    imp.add_argument(
        "--rate", type=float, default=None, help="[Hz] for unstamped files"
    )
    imp.add_argument("--topic", default="/camera/depth/image")
    imp.add_argument(
        "--format", choices=("mcap", "sqlite3", "ros1"), default="mcap"
    )
    return parser


def main(argv=None):
    args = make_parser().parse_args(argv)
    handlers = {
        "list": _cmd_list,
        "run": _cmd_run,
        "calibrate": _cmd_calibrate,
        "import": _cmd_import,
        "replay": _cmd_replay,
    }
    try:
        return handlers[args.command](args)
    except ConfigError as e:
        print(f"closerange: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
