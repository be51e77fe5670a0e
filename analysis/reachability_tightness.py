"""Tightness of the reachability grid against a converged Monte Carlo
reference (tests/reference/reachability_reached_cells.py: 160 000 random
motions x 32 random points per collision shape and motion per start state,
posed by Drake's forward kinematics), at 0.09 m cells and a 0.5 s horizon,
on our robots (LWR, OmniRob + LWR, youBot) and on robots no one here tuned
for (the iiwa 14 with mesh collision everywhere, the UR3e with cylinder and
with sphere collision; skipped where ../shared is absent).

Per robot and start state: the grid's cells, the reference's reached cells
(and with half the motions, to show how far it has converged), their ratio
(an upper bound on the true over-approximation: every reached cell is truly
reachable) and the misses (cells whose grid time exceeds the earliest
reached time; must be 0). References are cached under
``out/reachability_reference`` (about 0.5-1 min per start state to build on
a quiet machine, once).

  python -m closerange.analysis.reachability_tightness [--robots ...]

docs/reachability.md shows the table (block ``reachability_tightness``,
written by ``make evidence``).
"""

import argparse
import time

import numpy as np
import pytest

from closerange.analysis.benchutil import print_table
from closerange.systems.reachability.reachability_grid import (
    ReachabilityGridConfig,
    RobotSweepModel,
)
from tests.fixtures.reachability_robots import ROBOTS, make_robot
from tests.reference.reachability_reached_cells import (
    MOTIONS,
    POINTS,
    cached_reached_cells,
    start_states,
)


def tightness(robot, model=None, count=4):
    """Rows (start, grid cells, reached cells, reached with half the
    motions, ratio, misses) of ``robot``'s default grid on ``count`` start
    states against the cached converged reference (built if missing)."""
    if model is None:
        model = RobotSweepModel(
            robot.plant,
            robot.scene_graph,
            [robot.instance],
            ReachabilityGridConfig(),
        )
    context = robot.plant.CreateDefaultContext()
    rows = []
    for label, q0 in start_states(robot, count):
        reference = cached_reached_cells(robot, label, q0)[0.09]
        robot.plant.SetPositions(context, q0)
        cells, reached, ratio, misses = reference.compare(
            model.compute(context)
        )
        half = int(reference.counts[-2])
        rows.append((label, cells, reached, half, ratio, misses))
    return rows


def evaluate(names=ROBOTS):
    """Table rows over ``names`` (robots whose models are absent are
    skipped)."""
    rows = []
    for name in names:
        try:
            robot = make_robot(name)
        except pytest.skip.Exception as why:
            print(f"{name}: skipped ({why})")
            continue
        begin = time.process_time()
        model = RobotSweepModel(
            robot.plant,
            robot.scene_graph,
            [robot.instance],
            ReachabilityGridConfig(),
        )
        build = time.process_time() - begin
        for label, cells, reached, half, ratio, misses in tightness(
            robot, model
        ):
            rows.append(
                (
                    name,
                    label,
                    model.cell_budget,
                    cells,
                    f"{reached} ({half})",
                    f"{ratio:.3f}",
                    misses,
                    f"{build:.1f}",
                )
            )
    return rows


COLUMNS = (
    "robot",
    "start",
    "cell budget",
    "grid cells",
    "reached cells (½ of the motions)",
    "ratio",
    "misses",
    "model build CPU s",
)


def markdown(rows):
    """The table of ``rows`` and a sentence with the largest ratio per
    robot and the misses in all."""
    lines = [
        "| " + " | ".join(COLUMNS) + " |",
        "|" + "---|" * len(COLUMNS),
    ]
    lines += ["| " + " | ".join(str(v) for v in row) + " |" for row in rows]
    by_robot = {}
    for row in rows:
        by_robot.setdefault(row[0], []).append(float(row[5]))
    lines += [
        "",
        f"Reference: {MOTIONS} motions x {POINTS} points per collision "
        "shape and motion per start state. Largest ratio per robot: "
        + ", ".join(
            f"{name} {max(values):.3f}" for name, values in by_robot.items()
        )
        + f"; misses in all: {sum(int(row[6]) for row in rows)}.",
    ]
    return "\n".join(lines)


def evidence(context):
    """Evidence producer of block ``reachability_tightness`` in
    docs/reachability.md: every robot (third-party ones where ../shared is
    present), four start states each."""
    return markdown(evaluate())


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--robots", nargs="*", default=list(ROBOTS))
    args = parser.parse_args(argv)
    rows = evaluate(args.robots)
    print_table(
        "Reachability grid (0.09 m, 0.5 s) against the converged Monte "
        "Carlo reference",
        rows,
        columns=COLUMNS,
    )
    ratios = [float(row[5]) for row in rows]
    return {"max_ratio": max(ratios) if ratios else np.nan}


if __name__ == "__main__":
    main()
