"""The last sweep marked straight into the world grid
(``closerange.systems.reachability._arc_kernels``) against a brute-force
reference: each member ball swept along its arc in steps of about 1 mrad,
every cell within r_i of a swept centre found by exact box-point
distances."""

import numpy as np
import pytest

from closerange.systems.reachability import _arc_kernels as arc_kernels
from closerange.systems.reachability import _sweep_kernels as kernels
from closerange.systems.reachability._arc_kernels import Arcs


def _brute_force(
    rho, phi, z, r, t, o_W, e_lo, e_hi, speed, s, lo, shape, levels, steps=1500
):
    """Per cell: the earliest time any swept ball centre comes within r_i of
    the cell (inf: never), sampled at ``steps`` rotations, and per cell the
    largest margin by which it is met (how deep inside r_i)."""
    best = np.full(shape, np.inf)
    depth = np.full(shape, -np.inf)
    idx = np.stack(
        np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), -1
    ).reshape(-1, 3)
    box_lo = (idx + lo) * s
    for i in range(len(rho)):
        theta = np.linspace(e_lo, e_hi, steps)
        c = np.column_stack(
            [
                o_W[0] + rho[i] * np.cos(phi[i] + theta),
                o_W[1] + rho[i] * np.sin(phi[i] + theta),
                np.full(steps, z[i]),
            ]
        )
        for k in range(steps):
            gap = np.maximum(0, np.maximum(box_lo - c[k], c[k] - box_lo - s))
            dist = np.linalg.norm(gap, axis=1)
            met = dist <= r[i]
            time = max(t[i], abs(theta[k]) / speed)
            flat = best.reshape(-1)
            flat[met] = np.minimum(flat[met], time)
            d = depth.reshape(-1)
            d[:] = np.maximum(d, r[i] - dist)
    return best, depth


@pytest.mark.parametrize("seed", range(4))
def test_arc_marking_covers_brute_force_and_is_tight(seed):
    rng = np.random.default_rng(seed)
    s = 0.09
    levels = 0.05 * np.arange(11)
    n = 12
    o_W = np.array([0.13, -0.07, 0.0])
    rho = rng.uniform(0.0, 0.6, n)
    rho[0] = 0.0  # on the axis
    rho[1] = 0.03  # within r of the axis
    phi = rng.uniform(0, 2 * np.pi, n)
    z = rng.uniform(-0.3, 0.5, n)
    r = rng.uniform(0.02, 0.16, n)
    t = np.floor(rng.uniform(0, 0.3, n) / 0.05) * 0.05
    speed = rng.uniform(1.0, 3.0)
    e_lo, e_hi = -rng.uniform(0, 0.5 * speed), rng.uniform(0, 0.5 * speed)
    lo = np.full(3, np.iinfo(np.int64).max, np.int64)
    hi = np.full(3, np.iinfo(np.int64).min, np.int64)
    arcs = Arcs(rho, phi, z, t, r, o_W, e_lo, e_hi, speed)
    ends = arc_kernels.arc_ends(arcs)
    arc_kernels.arc_index_bounds(arcs, ends, s, lo, hi)
    lo, hi = lo - 1, hi + 1
    shape = tuple(hi - lo + 1)
    diff = np.zeros((len(levels), *shape[:2], shape[2] + 1), np.int32)
    arc_kernels.accumulate_arcs(diff, lo, s, arcs, ends, levels)
    grid = np.full(shape, np.inf)
    kernels.resolve_levels(grid, diff, levels)
    truth, depth = _brute_force(
        rho, phi, z, r, t, o_W, e_lo, e_hi, speed, s, lo, shape, levels
    )
    # Conservative: every cell a swept ball meets is marked, no later.
    met = np.isfinite(truth)
    assert np.all(grid[met] <= truth[met] + 1e-12)
    # Tight: the marked cells beyond the reference are few, and near: only
    # the radial-gap bound at an arc's ends admits them (where the arc only
    # partly covers the column's angular span), within 3 cm of the tube
    # (the polar collapse it replaces adds 3-5 cm everywhere).
    extra = np.isfinite(grid) & ~met
    assert np.all(depth[extra] > -0.03)
    assert extra.sum() <= 0.05 * met.sum()


def test_single_member_direction_and_time():
    # One ball at (0.5, 0, 0), turning about +z by theta in [0, 1] rad at
    # 2 rad/s: it sweeps towards +y only, and the cell at 0.8 rad is first
    # met at (0.8 - asin(r / rho) - cell half-angle) / 2 s at the earliest.
    rho = np.array([0.5])
    phi = np.array([0.0])
    z = np.array([0.0])
    r = np.array([0.05])
    t = np.array([0.0])
    o_W = np.zeros(3)
    s = 0.05
    levels = 0.05 * np.arange(11)
    lo = np.full(3, np.iinfo(np.int64).max, np.int64)
    hi = np.full(3, np.iinfo(np.int64).min, np.int64)
    # Only positive rotations about +z: the member goes to +y, never -y.
    arcs = Arcs(rho, phi, z, t, r, o_W, 0.0, 1.0, 2.0)
    ends = arc_kernels.arc_ends(arcs)
    arc_kernels.arc_index_bounds(arcs, ends, s, lo, hi)
    assert lo[1] * s >= -0.05 - s and hi[1] * s >= 0.4
    lo, hi = lo - 1, hi + 1
    shape = tuple(hi - lo + 1)
    diff = np.zeros((len(levels), *shape[:2], shape[2] + 1), np.int32)
    arc_kernels.accumulate_arcs(diff, lo, s, arcs, ends, levels)
    grid = np.full(shape, np.inf)
    kernels.resolve_levels(grid, diff, levels)
    cells = np.argwhere(np.isfinite(grid)) + lo
    centres = (cells + 0.5) * s
    assert centres[:, 1].min() > -0.1
    # The cell at angle 0.8 rad is reached at 0.4 s at the earliest (0.05 s
    # levels, rounded down), not before 0.35 s.
    p = np.array([0.5 * np.cos(0.8), 0.5 * np.sin(0.8), 0.0])
    index = np.floor(p / s).astype(int) - lo
    assert 0.3 <= grid[tuple(index)] <= 0.4


@pytest.mark.parametrize("robot_name", ["lwr", "youbot"])
def test_boolean_mode_with_arcs_marks_the_min_time_grids_cells(robot_name):
    """Boolean mode on the arc-marked path (the fixed LWR's first joint, the
    youBot's yaw) marks exactly the cells the min-time grid reaches (whose
    Monte Carlo test is tests/test_reachability_montecarlo.py), at 0 s."""
    from closerange.systems.reachability.reachability_grid import (
        ReachabilityGridConfig,
        RobotSweepModel,
    )
    from tests.fixtures.reachability_robots import make_robot

    robot = make_robot(robot_name)
    timed_model, boolean_model = (
        RobotSweepModel(
            robot.plant,
            robot.scene_graph,
            [robot.instance],
            ReachabilityGridConfig(boolean_mode=boolean_mode),
        )
        for boolean_mode in (False, True)
    )
    context = robot.plant.CreateDefaultContext()
    rng = np.random.default_rng(3)
    for _ in range(2):
        robot.plant.SetPositions(context, robot.random_state(rng))
        timed = timed_model.compute(context)
        boolean = boolean_model.compute(context)
        np.testing.assert_array_equal(boolean.lower_index, timed.lower_index)
        reached = np.isfinite(timed.min_time)
        assert reached.sum() > 1000
        np.testing.assert_array_equal(np.isfinite(boolean.min_time), reached)
        assert np.all(boolean.min_time[reached] == 0.0)
