"""A converged Monte Carlo reference for the reachability grid's tightness:
the cells of the world lattice that reached points fall in, with the
earliest reached time per cell.

The Monte Carlo of ``tests.reference.reachability_montecarlo`` (random
motions within the horizon, random points on every link's collision shapes,
posed by Drake's forward kinematics) is run in chunks, and only each
lattice cell's earliest reached time is kept. The lattice is the grid's own
(cubes of edge s anchored at W's origin), so for any grid of that
resolution:

- reached cells: the cells holding a reached point (every one is truly
  reachable, so the count is a lower bound of the true one and the ratio
  grid cells / reached cells an upper bound of the true over-approximation);
- misses: the cells whose grid time exceeds the earliest reached time, zero
  exactly when no reached point is missed (all points of a cell share the
  cell's grid time).

Streaming keeps memory flat, so many more motions and points per link fit
than the point arrays allow; the reached-cell counts at 1/8, 1/4 and 1/2 of
the motions show how far the reference has converged. References are cached
under ``out/reachability_reference`` (keyed by robot, start state, motions,
points per link and seed), so grids can be compared in milliseconds; a
missing cache entry is rebuilt.
"""

import dataclasses
import hashlib
import os
import zlib

import numpy as np

from tests.reference.reachability_montecarlo import (
    monte_carlo_reached_points,
)

CACHE = os.path.join("out", "reachability_reference")
# The converged protocol: motions per start state and random points per
# collision shape and motion.
MOTIONS = 160000
POINTS = 32
# Cell indices are packed into one int64 key, 21 bits per axis.
_OFFSET = 1 << 20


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


def _keys(index):
    shifted = index + _OFFSET
    return (shifted[:, 0] << 42) | (shifted[:, 1] << 21) | shifted[:, 2]


def _cells(keys):
    mask = (1 << 21) - 1
    return (
        np.column_stack([keys >> 42, (keys >> 21) & mask, keys & mask]).astype(
            np.int64
        )
        - _OFFSET
    )


def _earliest(keys, times):
    """Unique keys and the smallest time of each."""
    order = np.lexsort((times, keys))
    keys, times = keys[order], times[order]
    first = np.ones(len(keys), bool)
    first[1:] = keys[1:] != keys[:-1]
    return keys[first], times[first]


def reached_cells(
    robot,
    q0,
    n_motions,
    points_per_body,
    rng,
    resolutions,
    horizon=0.5,
    chunk=5000,
):
    """``ReachedCells`` per resolution in ``resolutions`` from ``n_motions``
    random motions of ``robot`` (a ``tests.fixtures.reachability_robots``
    Robot) from q0, in chunks of ``chunk``, with ``points_per_body`` fresh
    random points per collision shape and motion."""
    checkpoints = [n_motions // 8, n_motions // 4, n_motions // 2, n_motions]
    state = {s: (np.zeros(0, np.int64), np.zeros(0)) for s in resolutions}
    counts = {s: [] for s in resolutions}
    plant_context = robot.plant.CreateDefaultContext()
    done = 0
    while done < n_motions:
        upcoming = [c for c in checkpoints if c > done]
        step = min(chunk, n_motions - done, upcoming[0] - done)
        p_W, t = monte_carlo_reached_points(
            robot.plant,
            robot.scene_graph,
            [robot.instance],
            q0,
            horizon,
            step,
            points_per_body,
            rng,
            plant_context,
        )
        for s in resolutions:
            keys = _keys(np.floor(p_W / s).astype(np.int64))
            old_keys, old_times = state[s]
            state[s] = _earliest(
                np.concatenate([old_keys, keys]),
                np.concatenate([old_times, t]),
            )
        done += step
        if done in checkpoints:
            for s in resolutions:
                counts[s].append(len(state[s][0]))
    return {
        s: ReachedCells(
            resolution=s,
            cells=_cells(state[s][0]),
            min_times=state[s][1],
            checkpoints=np.array(checkpoints),
            counts=np.array(counts[s]),
        )
        for s in resolutions
    }


def start_states(robot, count=4, seed=7):
    """``count`` start states of ``robot``, labelled ``s0``, ``s1``, ...:
    ``robot.random_state`` with one generator seeded by (seed, CRC of the
    robot's name)."""
    rng = np.random.default_rng([seed, zlib.crc32(robot.name.encode())])
    return [(f"s{k}", robot.random_state(rng)) for k in range(count)]


def cached_reached_cells(
    robot,
    start,
    q0,
    n_motions=MOTIONS,
    points_per_body=POINTS,
    seed=7,
    resolutions=(0.09,),
    horizon=0.5,
    cache=CACHE,
):
    """``reached_cells`` of ``robot`` at start state ``q0`` (labelled
    ``start``), from the cache when it holds this robot, state, motions,
    points per link, seed and every resolution, else computed (the rng
    seeded with (seed, CRC of the label and the robot's name)) and
    stored."""
    key = hashlib.sha1(np.asarray(q0, float).tobytes()).hexdigest()[:10]
    path = os.path.join(
        cache,
        f"{robot.name}_{start}_{key}_{n_motions}m_{points_per_body}p_"
        f"s{seed}_h{horizon:g}.npz",
    )
    if os.path.exists(path):
        data = np.load(path)
        if all(f"cells_{s:g}" in data for s in resolutions):
            return {
                s: ReachedCells(
                    resolution=s,
                    cells=data[f"cells_{s:g}"],
                    min_times=data[f"times_{s:g}"],
                    checkpoints=data["checkpoints"],
                    counts=data[f"counts_{s:g}"],
                )
                for s in resolutions
            }
    rng = np.random.default_rng(
        [seed, zlib.crc32(f"{robot.name}_{start}".encode())]
    )
    result = reached_cells(
        robot, q0, n_motions, points_per_body, rng, resolutions, horizon
    )
    os.makedirs(cache, exist_ok=True)
    arrays = {"checkpoints": result[resolutions[0]].checkpoints}
    for s, reference in result.items():
        arrays[f"cells_{s:g}"] = reference.cells
        arrays[f"times_{s:g}"] = reference.min_times
        arrays[f"counts_{s:g}"] = reference.counts
    # Written aside and renamed: a concurrent reader never sees half a file.
    partial = f"{path}.{os.getpid()}.partial.npz"
    np.savez_compressed(partial, **arrays)
    os.replace(partial, path)
    return result
