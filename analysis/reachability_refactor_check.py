"""Same-process check of the reachability refactor (one production path):
the defaults of an earlier commit's ``RobotSweepModel`` against today's, on
the same random states of the LWR, the OmniRob + LWR and the youBot, timed
interleaved (old, new, old, new, ...; CPU time), and their grids compared
cell for cell.

The earlier commit's ``systems/reachability`` and
``systems/common/surface_sampling.py`` are extracted with ``git show`` into
a temporary package, so this runs from any later checkout:

  python -m closerange.analysis.reachability_refactor_check [--commit 6d086ea]
"""

import argparse
import importlib
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from closerange.analysis.benchutil import print_table
from tests.fixtures.reachability_robots import make_robot


def import_old(commit, folder):
    """The commit's reachability_grid module, as package ``old_reach``."""
    package = Path(folder) / "old_reach"
    package.mkdir()
    files = subprocess.run(
        ["git", "ls-tree", "--name-only", commit, "systems/reachability/"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.split()
    files = [f for f in files if f.endswith(".py")]
    files.append("systems/common/surface_sampling.py")
    for file in files:
        text = subprocess.run(
            ["git", "show", f"{commit}:{file}"],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
        text = text.replace("closerange.systems.reachability", "old_reach")
        # No on-disk numba cache for the copy: its types must never reach
        # the cache of today's kernels.
        text = text.replace("cache=True", "cache=False")
        text = text.replace(
            "closerange.systems.common.surface_sampling",
            "old_reach.surface_sampling",
        )
        (package / Path(file).name).write_text(text)
    sys.path.insert(0, str(folder))
    return importlib.import_module("old_reach.reachability_grid")


def compare(old_module, robot_names, num_states=20, repeats=3):
    from closerange.systems.reachability.reachability_grid import (
        ReachabilityGridConfig,
        RobotSweepModel,
    )

    rows = []
    for name in robot_names:
        robot = make_robot(name)
        args = (robot.plant, robot.scene_graph, [robot.instance])
        old = old_module.RobotSweepModel(
            *args, old_module.ReachabilityGridConfig()
        )
        new = RobotSweepModel(*args, ReachabilityGridConfig())
        rng = np.random.default_rng(2024)
        context = robot.plant.CreateDefaultContext()
        times = {"old": [], "new": []}
        cells = {"old": 0, "new": 0}
        identical = 0
        for k in range(num_states):
            robot.plant.SetPositions(context, robot.random_state(rng))
            for _ in range(repeats):
                for label, model in (("old", old), ("new", new)):
                    begin = time.process_time()
                    grid = model.compute(context)
                    times[label].append(time.process_time() - begin)
                    if label == "old":
                        old_grid = grid
            cells["old"] += old_grid.num_reachable_cells()
            cells["new"] += grid.num_reachable_cells()
            same = (
                np.array_equal(old_grid.lower_index, grid.lower_index)
                and np.array_equal(old_grid.min_time, grid.min_time)
                and old_grid.covering_radius == grid.covering_radius
            )
            identical += same
        # The first state's calls warm the caches and JIT.
        old_ms = 1e3 * np.median(times["old"][repeats:])
        new_ms = 1e3 * np.median(times["new"][repeats:])
        rows.append(
            (
                name,
                f"{identical} / {num_states}",
                old_ms,
                new_ms,
                new_ms / old_ms,
                cells["new"] / cells["old"],
            )
        )
    print_table(
        f"Old defaults vs new, {num_states} states x {repeats}, interleaved "
        "(CPU medians)",
        rows,
        columns=(
            "robot",
            "identical grids",
            "old ms",
            "new ms",
            "new / old",
            "cells new / old",
        ),
    )
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--commit", default="6d086ea")
    parser.add_argument("--states", type=int, default=20)
    parser.add_argument(
        "--robots", nargs="*", default=["omnirob_lwr", "lwr", "youbot"]
    )
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as folder:
        old_module = import_old(args.commit, folder)
        return compare(old_module, args.robots, args.states)


if __name__ == "__main__":
    main()
