"""A converged Monte Carlo reference for the reachability grid's tightness:
the cells of the world lattice that reached points fall in, with the
earliest reached time per cell.

The Monte Carlo of ``closerange.analysis.reachability_montecarlo`` (random
motions
within the horizon, random points on every link's collision shapes, posed by
Drake's forward kinematics) is run in chunks, and only each lattice cell's
smallest reached time is kept. The lattice is the grid's own (cubes of edge
s anchored at W's origin), so for any grid of that resolution:

- reached cells: the cells holding a reached point (every one is truly
  reachable, so the count is a lower bound of the true one and the ratio an
  upper bound of the true over-approximation);
- misses: the cells whose grid time exceeds the earliest reached time, which
  is zero exactly when no reached point is missed (all points of a cell share
  the cell's grid time).

Streaming keeps memory flat, so many more motions and points per link fit
than the point arrays allow; the reached-cell count at 1/8, 1/4 and 1/2 of
the motions shows how far the reference has converged. References are cached
under ``out/reachability_reference`` (keyed by robot, start state, motions,
points per link and seed), so grid configurations can be compared in
milliseconds.

  python -m closerange.analysis.reachability_reference [--motions 160000]
  [--points 32]
"""

import argparse
import dataclasses
import hashlib
import os
import time
import zlib

import numpy as np

from closerange.analysis.reachability_montecarlo import (
    monte_carlo_reached_points,
)

CACHE = os.path.join("out", "reachability_reference")


@dataclasses.dataclass
class ReachedCells:
    """Reached cells of the lattice of edge ``resolution`` [m] anchored at
    W's origin: ``cells`` (K, 3) int64 world cell indices, ``min_times``
    (K,) the earliest reached time [s] in each, and ``counts`` the number of
    reached cells after each of ``checkpoints`` motions."""

    resolution: float
    cells: np.ndarray
    min_times: np.ndarray
    checkpoints: np.ndarray
    counts: np.ndarray

    def compare(self, grid):
        """(grid cells, reached cells, ratio, misses) for a grid of this
        resolution."""
        if not np.isclose(grid.resolution, self.resolution):
            raise ValueError(
                f"grid resolution {grid.resolution!r} is not "
                f"the reference's {self.resolution!r}"
            )
        centres = (self.cells + 0.5) * self.resolution
        misses = int(
            np.count_nonzero(
                grid.min_time_at(centres) > self.min_times + 1e-12
            )
        )
        cells = grid.num_reachable_cells()
        return cells, len(self.cells), cells / len(self.cells), misses


def _merge(cells, times, new_cells, new_times):
    """Union of two (cell, earliest time) sets."""
    all_cells = np.vstack([cells, new_cells])
    all_times = np.concatenate([times, new_times])
    unique, inverse = np.unique(all_cells, axis=0, return_inverse=True)
    earliest = np.full(len(unique), np.inf)
    np.minimum.at(earliest, inverse.ravel(), all_times)
    return unique, earliest


def reached_cells(
    plant,
    scene_graph,
    model_instances,
    q0,
    horizon,
    n_motions,
    points_per_body,
    rng,
    resolutions,
    chunk=10000,
    checkpoints=None,
):
    """``ReachedCells`` per resolution in ``resolutions`` from ``n_motions``
    random motions (in chunks of ``chunk``) with ``points_per_body`` fresh
    random points per body and motion."""
    checkpoints = sorted(set(checkpoints or ()) | {n_motions})
    state = {s: (np.zeros((0, 3), np.int64), np.zeros(0)) for s in resolutions}
    counts = {s: [] for s in resolutions}
    plant_context = plant.CreateDefaultContext()
    done = 0
    while done < n_motions:
        step = min(chunk, n_motions - done)
        # Land exactly on every checkpoint.
        upcoming = [c for c in checkpoints if c > done]
        step = min(step, upcoming[0] - done)
        p_W, t = monte_carlo_reached_points(
            plant,
            scene_graph,
            model_instances,
            q0,
            horizon,
            step,
            points_per_body,
            rng,
            plant_context,
        )
        for s in resolutions:
            index = np.floor(p_W / s).astype(np.int64)
            unique, inverse = np.unique(index, axis=0, return_inverse=True)
            earliest = np.full(len(unique), np.inf)
            np.minimum.at(earliest, inverse.ravel(), t)
            state[s] = _merge(*state[s], unique, earliest)
        done += step
        if done in checkpoints:
            for s in resolutions:
                counts[s].append(len(state[s][0]))
    return {
        s: ReachedCells(
            resolution=s,
            cells=state[s][0],
            min_times=state[s][1],
            checkpoints=np.array(checkpoints),
            counts=np.array(counts[s]),
        )
        for s in resolutions
    }


def reference_path(
    robot_name,
    start,
    q0,
    n_motions,
    points_per_body,
    seed,
    horizon=0.5,
    cache=CACHE,
):
    """The cache file of one reference."""
    key = hashlib.sha1(np.asarray(q0, float).tobytes()).hexdigest()[:10]
    name = (
        f"{robot_name}_{start}_{key}_{n_motions}m_{points_per_body}p_"
        f"s{seed}_h{horizon:g}"
    )
    return os.path.join(cache, name + ".npz")


def cached_reached_cells(
    robot,
    start,
    q0,
    n_motions,
    points_per_body,
    seed,
    resolutions=(0.09, 0.045),
    horizon=0.5,
    cache=CACHE,
):
    """``reached_cells`` for one of
    ``closerange.analysis.reachability_robots``'
    robots at start state ``q0``, from the cache when it holds this robot,
    state, motions, points per link and seed (the rng is seeded with
    (seed, CRC of the start label)), else computed and stored."""
    path = reference_path(
        robot.name, start, q0, n_motions, points_per_body, seed, horizon, cache
    )
    result = {}
    if os.path.exists(path):
        data = np.load(path)
        for s in resolutions:
            tag = f"{s:g}"
            if f"cells_{tag}" not in data:
                break
            result[s] = ReachedCells(
                resolution=s,
                cells=data[f"cells_{tag}"],
                min_times=data[f"times_{tag}"],
                checkpoints=data["checkpoints"],
                counts=data[f"counts_{tag}"],
            )
        else:
            return result
    rng = np.random.default_rng([seed, zlib.crc32(str(start).encode())])
    checkpoints = [n_motions // 8, n_motions // 4, n_motions // 2]
    result = reached_cells(
        robot.plant,
        robot.scene_graph,
        [robot.instance],
        q0,
        horizon,
        n_motions,
        points_per_body,
        rng,
        resolutions,
        checkpoints=checkpoints,
    )
    os.makedirs(cache, exist_ok=True)
    arrays = {"checkpoints": result[resolutions[0]].checkpoints}
    for s, reference in result.items():
        tag = f"{s:g}"
        arrays[f"cells_{tag}"] = reference.cells
        arrays[f"times_{tag}"] = reference.min_times
        arrays[f"counts_{tag}"] = reference.counts
    np.savez_compressed(path, **arrays)
    return result


def start_states(robot, cache=CACHE):
    """The robot's start states of the earlier tightness tables, as
    (label, q0): ``t0``, ``t1`` of
    ``closerange.analysis.reachability_tightness``'s
    default run and ``c0``, ``c1`` of its ``--convergence --starts 2`` run
    (both seed 7; their draws follow the Monte Carlo runs that consumed the
    generator in between, which are replayed once and cached)."""
    path = os.path.join(cache, "start_states.npz")
    stored = dict(np.load(path)) if os.path.exists(path) else {}
    labels = [f"{robot.name}_{label}" for label in ("t0", "t1", "c0", "c1")]
    if not all(label in stored for label in labels):
        from closerange.analysis.reachability_robots import ROBOTS, make_robot

        # The default run: one generator through the robots in order.
        rng = np.random.default_rng(7)
        for name in ROBOTS:
            other = robot if name == robot.name else make_robot(name)
            for start in range(2):
                q0 = other.random_state(rng)
                stored[f"{name}_t{start}"] = q0
                monte_carlo_reached_points(
                    other.plant,
                    other.scene_graph,
                    [other.instance],
                    q0,
                    0.5,
                    20000,
                    4,
                    rng,
                )
            if name == robot.name:
                break
        # --convergence: one generator per robot, 160000 motions.
        rng = np.random.default_rng(7)
        q0 = robot.random_state(rng)
        stored[f"{robot.name}_c0"] = q0
        monte_carlo_reached_points(
            robot.plant,
            robot.scene_graph,
            [robot.instance],
            q0,
            0.5,
            160000,
            4,
            rng,
        )
        stored[f"{robot.name}_c1"] = robot.random_state(rng)
        os.makedirs(cache, exist_ok=True)
        np.savez(path, **stored)
    return [(label.rsplit("_", 1)[1], stored[label]) for label in labels]


def main(argv=None):
    from closerange.analysis.benchutil import print_table
    from closerange.analysis.reachability_robots import make_robot

    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--motions", type=int, default=160000)
    parser.add_argument(
        "--points",
        type=int,
        default=32,
        help="random points per body and motion",
    )
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument(
        "--robots", nargs="*", default=["lwr", "omnirob_lwr", "youbot"]
    )
    args = parser.parse_args(argv)
    rows = []
    for name in args.robots:
        robot = make_robot(name)
        for start, q0 in start_states(robot):
            begin = time.process_time()
            result = cached_reached_cells(
                robot, start, q0, args.motions, args.points, args.seed
            )
            elapsed = time.process_time() - begin
            for s, reference in result.items():
                rows.append(
                    (
                        name,
                        start,
                        f"{s:g} m",
                        *[int(c) for c in reference.counts],
                        f"{elapsed:.0f}",
                    )
                )
    m = args.motions
    print_table(
        f"Reached cells of the Monte Carlo reference, {args.points} "
        "points per link and motion",
        rows,
        columns=(
            "robot",
            "start",
            "lattice",
            f"{m // 8}",
            f"{m // 4}",
            f"{m // 2}",
            f"{m}",
            "CPU s (0: cached)",
        ),
    )
    return rows


if __name__ == "__main__":
    main()
