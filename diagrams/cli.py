"""The ``closerange`` command.

closerange list
closerange run NAME_OR_YAML [--duration S] [--seed N] [--out DIR] [--meshcat]
    [--no-replay] [--record BAG]
closerange validate NAME_OR_YAML --samples N [--seed S] [--backend local|ray]
    [--address ADDR] [--workers W] [--duration S] --out DIR
closerange calibrate NAME_OR_YAML [--out DIR]
closerange place NAME_OR_YAML --mounts MOUNTS.yaml [--out DIR]
    [--backend local|ray] [--workers W] [--address ADDR] [--no-replay]
closerange replay BAG --scenario NAME_OR_YAML [--out DIR] [--playback YAML]
closerange import SOURCE... --out BAG [--intrinsics FX FY CX CY] [--rate HZ]
closerange warmup

A bad command line, scenario file or name in a scenario ends in one or two
lines on stderr naming the field, value or file, and exit code 2; add
``--debug`` for the traceback. Any other exception is a bug and shows its
traceback.
"""

import argparse
import math
import os
import sys
from pathlib import Path

from closerange.systems.common.config import ConfigError

EXIT_USAGE = 2
EXIT_BROKEN_PIPE = 141  # 128 + SIGPIPE, what a shell reports for `| head`
EXIT_INTERRUPTED = 130  # 128 + SIGINT


class _UsageError(Exception):
    """A command line argparse rejects (raised instead of exiting)."""


class _Parser(argparse.ArgumentParser):
    """argparse, with one-line errors (argparse prints the whole usage)."""

    def error(self, message):
        raise _UsageError(f"{self.prog}: {message} (see {self.prog} --help)")


def _seconds(text):
    """argparse type of --duration: a finite number of seconds > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a number of seconds"
        ) from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(
            f"{text!r}: must be a finite number of seconds > 0"
        )
    return value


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
    from closerange.diagrams.runner import run_scenario
    from closerange.diagrams.warmup import first_run_notice, numba_compile_time

    out_dir = (
        Path(args.out) if args.out else Path("out") / Path(args.scenario).stem
    )
    notice = first_run_notice()
    if notice:
        print(notice, flush=True)
    with numba_compile_time() as compiled:
        result = run_scenario(
            args.scenario,
            out_dir,
            duration=args.duration,
            progress=not args.quiet,
            live_meshcat=args.meshcat,
            seed=args.seed,
            replay=not args.no_replay,
            record=args.record,
            renderer=args.renderer or "scenario",
        )
    print(
        f"simulated {result.scenario.duration:g} s in "
        f"{result.wall_time:.1f} s wall time; wrote:"
    )
    if compiled.seconds >= 1.0:
        print(
            f"  (numba compiled kernels for {compiled.seconds:.0f} s of "
            "this run; cached, the next run skips that)"
        )
    for path in result.files:
        print(f"  {path}")
    if args.meshcat and sys.stdin.isatty():
        input(
            f"Meshcat still serving at {result.meshcat.web_url()}; "
            "press Enter to quit."
        )
    return 0


def _integer_at_least(minimum):
    """An argparse type: an integer >= ``minimum``, else a one-line error."""

    def parse(text):
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{text!r} is not an integer"
            ) from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{text!r}: must be >= {minimum}")
        return value

    return parse


# --seed; --samples and --workers.
_seed = _integer_at_least(0)
_count = _integer_at_least(1)


def _cmd_validate(args):
    from closerange.diagrams.validate import main

    return main(args)


def _cmd_calibrate(args):
    from closerange.diagrams import calibrate

    return calibrate.main(args)


def _cmd_place(args):
    from closerange.diagrams import place

    return place.main(args)


def _cmd_replay(args):
    from closerange.diagrams.recording import replay_command

    return replay_command(args)


def _cmd_import(args):
    from closerange.systems.recording.real_frames import import_command

    return import_command(args)


def _cmd_warmup(args):
    from closerange.diagrams.warmup import warm_up

    warm_up(verbose=not args.quiet)
    return 0


def make_parser():
    # --debug is accepted before or after the command.
    common = _Parser(add_help=False)
    common.add_argument(
        "--debug",
        action="store_true",
        default=argparse.SUPPRESS,
        help="show the traceback of an error",
    )
    parser = _Parser(
        prog="closerange",
        description="Close-range safety monitoring for pHRI (SAPHARI D4.1.1)"
        " in Drake.",
        parents=[common],
    )
    commands = parser.add_subparsers(dest="command", required=True)
    commands.add_parser(
        "list", help="show the shipped scenarios", parents=[common]
    )
    run = commands.add_parser(
        "run", help="simulate a scenario", parents=[common]
    )
    run.add_argument(
        "scenario",
        help="a name from `closerange list` or a path to a scenario YAML",
    )
    run.add_argument(
        "--duration",
        type=_seconds,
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
    run.add_argument(
        "--seed",
        type=_seed,
        default=None,
        help="run sample N of the scenario's randomize: section (the "
        "scene `closerange validate` ran as that seed)",
    )
    run.add_argument(
        "--no-replay",
        action="store_true",
        help="record no Meshcat replay (no replay.html; faster)",
    )
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.add_argument(
        "--renderer",
        choices=("vtk", "gl"),
        default=None,
        help="render engine of the sensors (default: the scenario's "
        "renderer:; gl starts Xvfb where DISPLAY is unset)",
    )
    run.add_argument(
        "--record",
        default=None,
        metavar="BAG",
        help="also write the run's sensor streams to a ROS 2 bag (MCAP), "
        "e.g. run.mcap",
    )
    replay = commands.add_parser(
        "replay",
        help="play a recorded bag through a scenario's diagram",
        parents=[common],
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
        "--duration",
        type=_seconds,
        default=None,
        help="[s] (default: the bag's span, or the scenario's duration "
        "for a single frame)",
    )
    replay.add_argument("--quiet", action="store_true", help="no progress bar")
    validate = commands.add_parser(
        "validate",
        help="Monte Carlo validation over a randomized scenario",
        parents=[common],
    )
    validate.add_argument(
        "scenario", help="a randomized scenario (name or YAML path)"
    )
    validate.add_argument(
        "--samples", type=_count, required=True, help="number of samples"
    )
    validate.add_argument(
        "--seed",
        type=_seed,
        default=0,
        help="seed of the first sample (samples are seeds S .. S+N-1)",
    )
    validate.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="local: a process pool on this machine (default); ray: tasks "
        "on a Ray cluster (--address or RAY_ADDRESS; else a local one)",
    )
    validate.add_argument(
        "--address",
        default=None,
        help="Ray cluster to join (default: $RAY_ADDRESS, else start one)",
    )
    validate.add_argument(
        "--workers",
        type=_count,
        default=None,
        help="worker processes (default: the machine's cores)",
    )
    validate.add_argument(
        "--duration",
        type=_seconds,
        default=None,
        help="simulated time per sample [s] (default: the scenario's)",
    )
    validate.add_argument(
        "--sample-timeout",
        type=_seconds,
        default=None,
        help="wall seconds after which a sample is stopped and recorded "
        "as an error (default: none)",
    )
    validate.add_argument(
        "--samples-per-worker",
        type=_count,
        default=8,
        help="samples a worker process runs before a fresh one replaces "
        "it (default 8; building a diagram leaks memory)",
    )
    validate.add_argument(
        "--out", required=True, help="results folder (reruns resume it)"
    )
    validate.add_argument(
        "--quiet", action="store_true", help="no progress bar"
    )
    calibrate = commands.add_parser(
        "calibrate",
        help="extrinsic camera calibration with the arm as the "
        "target (seed §3.3)",
        parents=[common],
    )
    calibrate.add_argument("scenario")
    calibrate.add_argument("--out", default=None)
    calibrate.add_argument(
        "--quiet", action="store_true", help="no progress bar"
    )
    place = commands.add_parser(
        "place",
        help="choose sensor mounts that watch the close range",
        parents=[common],
    )
    place.add_argument("scenario")
    place.add_argument("--mounts", required=True, help="candidate mounts YAML")
    place.add_argument("--out", default=None)
    place.add_argument("--quiet", action="store_true", help="no progress bar")
    place.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="where the frames are evaluated: local process pool "
        "(default) or Ray (as closerange validate)",
    )
    place.add_argument("--address", default=None, help="Ray cluster to join")
    place.add_argument(
        "--workers",
        type=_count,
        default=None,
        help="worker processes (default: the machine's cores)",
    )
    place.add_argument(
        "--no-replay", action="store_true", help="no replay.html"
    )
    imp = commands.add_parser(
        "import",
        help="real depth frames (organised .pcd, 16-bit TIFF/PNG with "
        "OpenNI .xml intrinsics) into a bag for replay",
        parents=[common],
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
    warmup = commands.add_parser(
        "warmup",
        help="compile the numba kernels once (make does this at install)",
        parents=[common],
    )
    warmup.add_argument(
        "--quiet", action="store_true", help="no per-kernel lines"
    )
    return parser


def main(argv=None):
    try:
        args = make_parser().parse_args(argv)
    except _UsageError as error:
        print(error, file=sys.stderr)
        return EXIT_USAGE
    handlers = {
        "list": _cmd_list,
        "run": _cmd_run,
        "validate": _cmd_validate,
        "calibrate": _cmd_calibrate,
        "place": _cmd_place,
        "import": _cmd_import,
        "replay": _cmd_replay,
        "warmup": _cmd_warmup,
    }
    debug = getattr(args, "debug", False)
    try:
        return handlers[args.command](args)
    except ConfigError as error:
        if debug:
            raise
        print(f"closerange {args.command}: {error}", file=sys.stderr)
        if getattr(error, "debug_hint", False):
            print(
                "  (closerange --debug ... shows the traceback)",
                file=sys.stderr,
            )
        return EXIT_USAGE
    except BrokenPipeError:
        # The reader went away (`closerange list | head`): stop quietly,
        # and keep Python from failing again when it flushes at exit.
        _detach_stdout()
        return EXIT_BROKEN_PIPE
    except KeyboardInterrupt:
        if debug:
            raise
        print(f"closerange {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


def _detach_stdout():
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):
        pass  # not a real file (a test's capture): nothing is flushed


if __name__ == "__main__":
    sys.exit(main())
