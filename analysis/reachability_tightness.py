"""Tightness of the reachability grid: grid volume divided
by the Monte Carlo-reached volume, at 0.09 m and 0.045 m, for the LWR, the
OmniRob + LWR and the youBot, plus the Monte Carlo misses (must be 0).

The reached volume is the volume of the grid's cells that hold at least one
Monte Carlo point (random motions within the horizon, random points on every
link). A finite sample under-covers the truly reachable cells, so the ratio
is an upper bound on the true over-approximation; the table shows the
reached-cell count with half the motions to show how far the sample has
converged.

  python -m closerange.analysis.reachability_tightness [--motions 20000]
  [--starts 2]
  python -m closerange.analysis.reachability_tightness --convergence [--motions
  160000]

``--convergence`` shows how far the reference volume has converged: the
default grid's ratio with 1/8, 1/4, 1/2 and all of the motions.

``--reference`` compares grids with the converged, cached Monte Carlo
reference of ``closerange.analysis.reachability_reference`` (160 000 motions x
32
points per link) on the start states of the earlier
tables (t0, t1: this script's default run; c0, c1: ``--convergence --starts
2``), for the fourth pass, each step of the fifth and the 0.07 m last
collapse after it (the default).

  python -m closerange.analysis.reachability_tightness --reference
"""

import argparse
import time

import numpy as np

from closerange.analysis.benchutil import print_table
from closerange.analysis.reachability_montecarlo import (
    monte_carlo_reached_points,
)
from closerange.analysis.reachability_robots import make_robot
from closerange.systems.reachability.reachability_grid import (
    ReachabilityGridConfig,
    ReachabilityGridSystem,
)


def evaluate(
    robot_names=("lwr", "omnirob_lwr", "youbot"),
    resolutions=(0.09, 0.045),
    motions=20000,
    starts=2,
    points_per_body=4,
    seed=7,
    extra_configs=None,
):
    """Rows of (robot, start, resolution, config label, grid cells, reached
    cells (all motions), reached cells (half), ratio, misses, compute ms)."""
    rng = np.random.default_rng(seed)
    rows = []
    for name in robot_names:
        robot = make_robot(name)
        for start in range(starts):
            q0 = robot.random_state(rng)
            p_W, t = monte_carlo_reached_points(
                robot.plant,
                robot.scene_graph,
                [robot.instance],
                q0,
                0.5,
                motions,
                points_per_body,
                rng,
            )
            half = len(t) // 2
            configs = [
                (f"{s:g} m", ReachabilityGridConfig(resolution=s), True)
                for s in resolutions
            ]
            configs.append(
                (
                    "0.09 m, NOT inflated (as published)",
                    ReachabilityGridConfig(),
                    False,
                )
            )
            for label, config in (extra_configs or {}).get(name, []):
                configs.append((label, config, True))
            for label, config, inflate in configs:
                system = ReachabilityGridSystem(
                    robot.plant, robot.scene_graph, [robot.instance], config
                )
                plant_context = robot.plant.CreateDefaultContext()
                robot.plant.SetPositions(plant_context, q0)
                begin = time.perf_counter()
                grid = system.sweep_model.compute(
                    plant_context, inflate=inflate
                )
                elapsed = 1e3 * (time.perf_counter() - begin)
                misses = int(
                    np.count_nonzero(grid.min_time_at(p_W) > t + 1e-12)
                )
                # Monte Carlo points are ordered by motion: the first half
                # of the array is the first half of the motions.
                reached = len(np.unique(grid.cell_index(p_W), axis=0))
                reached_half = len(
                    np.unique(grid.cell_index(p_W[:half]), axis=0)
                )
                cells = grid.num_reachable_cells()
                rows.append(
                    (
                        name,
                        start,
                        label,
                        cells,
                        reached,
                        reached_half,
                        cells / reached,
                        misses,
                        elapsed,
                    )
                )
    return rows


def convergence(
    robot_names=("lwr", "omnirob_lwr", "youbot"),
    motions=160000,
    starts=1,
    points_per_body=4,
    seed=7,
):
    """Rows of (robot, start, grid cells, misses, ratio with 1/8, 1/4, 1/2
    and all of the motions) for the default grid; each robot's start states
    are drawn from its own generator (seed), so robots are independent."""
    rows = []
    for name in robot_names:
        rng = np.random.default_rng(seed)
        robot = make_robot(name)
        system = ReachabilityGridSystem(
            robot.plant,
            robot.scene_graph,
            [robot.instance],
            ReachabilityGridConfig(),
        )
        plant_context = robot.plant.CreateDefaultContext()
        for start in range(starts):
            q0 = robot.random_state(rng)
            p_W, t = monte_carlo_reached_points(
                robot.plant,
                robot.scene_graph,
                [robot.instance],
                q0,
                0.5,
                motions,
                points_per_body,
                rng,
            )
            robot.plant.SetPositions(plant_context, q0)
            grid = system.sweep_model.compute(plant_context)
            misses = int(np.count_nonzero(grid.min_time_at(p_W) > t + 1e-12))
            cells = grid.num_reachable_cells()
            ratios = []
            for fraction in (8, 4, 2, 1):
                # Points are ordered by motion: a prefix is a smaller run.
                reached = np.unique(
                    grid.cell_index(p_W[: len(t) // fraction]), axis=0
                )
                ratios.append(cells / len(reached))
            rows.append((name, start, cells, misses, *ratios))
    return rows


REFERENCE_MOTIONS = {"lwr": 160000, "omnirob_lwr": 160000, "youbot": 160000}


def against_reference(
    robot_names=("lwr", "omnirob_lwr", "youbot"),
    points_per_body=32,
    repeats=5,
    skip_missing=True,
):
    """Rows of (robot, start, reference cells, reached cells at 1/2 of the
    motions, then per configuration: ratio, misses, CPU ms median)."""
    import os

    from closerange.analysis.reachability_reference import (
        cached_reached_cells,
        reference_path,
        start_states,
    )

    # The fourth and fifth passes had a 0.06 m last collapse cell.
    last_006 = dict(world_collapse_resolution=0.06)
    configs = [
        (
            "fourth pass",
            ReachabilityGridConfig(
                inward_surface_balls=False, world_arc_marking=False, **last_006
            ),
        ),
        (
            "+ inward balls",
            ReachabilityGridConfig(
                world_arc_marking=False, surface_stick_out=0.0, **last_006
            ),
        ),
        (
            "+ per-shape spacing",
            ReachabilityGridConfig(world_arc_marking=False, **last_006),
        ),
        ("+ arc marking (fifth pass)", ReachabilityGridConfig(**last_006)),
        ("+ 0.07 m last collapse (default)", ReachabilityGridConfig()),
    ]
    rows = []
    for name in robot_names:
        robot = make_robot(name)
        context = robot.plant.CreateDefaultContext()
        models = [
            (
                label,
                ReachabilityGridSystem(
                    robot.plant, robot.scene_graph, [robot.instance], config
                ).sweep_model,
            )
            for label, config in configs
        ]
        fine = ReachabilityGridSystem(
            robot.plant,
            robot.scene_graph,
            [robot.instance],
            ReachabilityGridConfig(resolution=0.045),
        ).sweep_model
        for start, q0 in start_states(robot):
            if skip_missing and not os.path.exists(
                reference_path(
                    name,
                    start,
                    q0,
                    REFERENCE_MOTIONS[name],
                    points_per_body,
                    7,
                )
            ):
                continue  # Not computed yet (minutes per state).
            references = cached_reached_cells(
                robot,
                start,
                q0,
                REFERENCE_MOTIONS[name],
                points_per_body,
                seed=7,
                resolutions=(0.09, 0.045),
            )
            reference = references[0.09]
            robot.plant.SetPositions(context, q0)
            row = [
                name,
                start,
                len(reference.cells),
                int(reference.counts[-2]),
            ]
            for label, model in models:
                times = []
                for _ in range(repeats):
                    begin = time.process_time()
                    grid = model.compute(context)
                    times.append(1e3 * (time.process_time() - begin))
                cells, reached, ratio, misses = reference.compare(grid)
                row += [f"{ratio:.3f}", misses, f"{np.median(times[1:]):.1f}"]
            cells, reached, ratio, misses = references[0.045].compare(
                fine.compute(context)
            )
            row += [f"{ratio:.3f}", misses]
            rows.append(tuple(row))
    columns = ["robot", "start", "reached", "reached (1/2)"]
    for label, _ in configs:
        columns += [label, "misses", "CPU ms"]
    columns += ["default at 0.045 m", "misses"]
    return rows, columns


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument(
        "--motions",
        type=int,
        default=None,
        help="per start state (default 20000; 160000 with --convergence)",
    )
    parser.add_argument(
        "--starts",
        type=int,
        default=None,
        help="per robot (default 2; 1 with --convergence)",
    )
    parser.add_argument(
        "--robots", nargs="*", default=["lwr", "omnirob_lwr", "youbot"]
    )
    parser.add_argument(
        "--convergence",
        action="store_true",
        help="ratio of the default grid against 1/8 ... all "
        "of the motions (default 160000 motions, 1 start)",
    )
    parser.add_argument(
        "--reference",
        action="store_true",
        help="ratios against the converged cached reference "
        "(closerange.analysis.reachability_reference)",
    )
    args = parser.parse_args(argv)
    if args.reference:
        rows, columns = against_reference(args.robots)
        print_table(
            "Ratio at 0.09 m against the converged Monte Carlo "
            "reference (grid cells / reached cells)",
            rows,
            columns=columns,
        )
        return rows
    if args.convergence:
        motions = args.motions or 160000
        rows = convergence(args.robots, motions, args.starts or 1)
        print_table(
            f"Convergence of the reference volume: default grid at "
            f"0.09 m, ratio with a share of {motions} motions",
            rows,
            columns=(
                "robot",
                "start",
                "grid cells",
                "misses",
                "1/8",
                "1/4",
                "1/2",
                "all",
            ),
        )
        return rows
    fine = ReachabilityGridConfig(
        internal_resolution=0.015,
        sweep_spacing=0.01,
        surface_sample_spacing=0.015,
        sweep_polylines=True,
    )
    polyline = ReachabilityGridConfig(sweep_polylines=True)
    # The defaults before the second performance pass.
    sampled = ReachabilityGridConfig(
        polar_sweeps=False, surface_sample_spacing=0.04
    )
    internal003 = ReachabilityGridConfig(
        internal_resolution=0.03, sweep_spacing=0.03
    )
    # The defaults of the second performance pass: fixed polar cells
    # centred in their cells.
    fixed_polar = ReachabilityGridConfig(
        polar_cell_budget=0, polar_representative="centre"
    )
    budget40k = ReachabilityGridConfig(polar_cell_budget=40000)
    extra = {
        name: [
            ("0.09 m, second pass (fixed polar cells)", fixed_polar),
            ("0.09 m, polar_cell_budget 40000", budget40k),
            ("0.09 m, polyline sweeps", polyline),
            ("0.09 m, before the second pass (sampled sweeps)", sampled),
            ("0.09 m, 0.03 m internals", internal003),
        ]
        for name in args.robots
    }
    extra.setdefault("lwr", []).append(("0.09 m, fine internals", fine))
    motions, starts = args.motions or 20000, args.starts or 2
    rows = evaluate(
        args.robots, motions=motions, starts=starts, extra_configs=extra
    )
    for row in rows:
        if "NOT inflated" in row[2]:
            print(
                f"{row[0]} start {row[1]}: without the covering radii "
                f"{row[7]} Monte Carlo points are missed"
            )
    print_table(
        f"Reachability grid tightness, {motions} Monte Carlo motions "
        "per start state, 0.5 s horizon",
        rows,
        columns=(
            "robot",
            "start",
            "grid",
            "grid cells",
            "reached cells",
            "reached (half MC)",
            "ratio",
            "misses",
            "compute ms (first call)",
        ),
    )
    for resolution in ("0.09 m", "0.045 m"):
        ratios = [row[6] for row in rows if row[2] == resolution]
        if ratios:
            print(
                f"{resolution}: ratio median {np.median(ratios):.2f}, "
                f"max {np.max(ratios):.2f}; misses "
                f"{sum(row[7] for row in rows if row[2] == resolution)}"
            )
    return rows


if __name__ == "__main__":
    main()
