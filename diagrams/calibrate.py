"""``closerange calibrate NAME_OR_YAML [--out DIR]``: the arm-as-target
camera calibration of seed §3.3 as a command.

Runs a calibration scenario (a YAML whose ``diagram:`` is
``arm_calibration``, e.g. the shipped ``omnirob_calibration``): the arm moves
through the chosen poses, each camera's cloud is registered to the arm model,
and the calibrated mounts are written to ``DIR/calibration.yaml`` (X_PS of
every camera in its parent frame, ready for a DepthCameraConfig), with
``replay.html``, ``log.npz`` and the plots. Prints the errors against the
simulated truth, the plate baseline and the self-filter counts.
"""

import sys
from pathlib import Path

from closerange.systems.calibration.arm_calibration import CalibrationError
from closerange.systems.common.config import ConfigError


def calibrate(name_or_path, out_dir, progress=True):
    """Runs the calibration scenario; returns the runner's RunResult."""
    from closerange.diagrams.runner import run_scenario
    from closerange.diagrams.scenario import load_scenario

    module, _ = load_scenario(name_or_path)
    if module.__name__ != "closerange.diagrams.arm_calibration":
        raise ConfigError(
            f"scenario {name_or_path!r} has diagram = "
            f"{module.__name__.split('.')[-1]!r}; a calibration scenario "
            "has 'diagram: arm_calibration'"
        )
    return run_scenario(name_or_path, out_dir, progress=progress)


def main(args):
    """Entry point from closerange.diagrams.cli (``args.scenario``,
    ``args.out``)."""
    from closerange.diagrams.arm_calibration import print_summary

    out_dir = (
        Path(args.out)
        if getattr(args, "out", None)
        else Path("out") / (Path(args.scenario).stem + "_calibration")
    )
    try:
        result = calibrate(
            args.scenario, out_dir, progress=not getattr(args, "quiet", False)
        )
    except CalibrationError as error:
        print(
            f"closerange calibrate: calibration failed: {error}",
            file=sys.stderr,
        )
        return 1
    print_summary(result.log, result.scenario)
    print(f"calibrated mounts: {out_dir / 'calibration.yaml'}")
    for path in result.files:
        print(f"  {path}")
    return 0
