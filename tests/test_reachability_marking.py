"""The reachability grid's world-grid kernels against brute force: the ball
marking (per-level z runs, ``accumulate_balls`` + ``resolve_levels``)
against a per-cell box-ball distance test, and the mobile base's x / y cell
translations (``dilate_along_axis``) against densely sampled
displacements."""

import numpy as np
import pytest

from closerange.systems.reachability import _sweep_kernels as kernels
from closerange.systems.reachability._sweep_kernels import (
    Cloud,
    GridTranslation,
)


def _brute_force_marking(lo, shape, s, p, t, r):
    """Per cell of the block: the smallest t_i of the balls B(p_i, r_i)
    that meet the cell's closed box (inf: none)."""
    index = np.stack(
        np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), -1
    ).reshape(-1, 3)
    box_lo = (index + lo) * s
    best = np.full(len(index), np.inf)
    for i in range(len(p)):
        gap = np.maximum(0.0, np.maximum(box_lo - p[i], p[i] - box_lo - s))
        met = np.sum(gap * gap, axis=1) <= r[i] * r[i]
        best[met] = np.minimum(best[met], t[i])
    return best.reshape(shape)


@pytest.mark.parametrize("seed", range(4))
def test_ball_marking_equals_the_per_cell_test(seed):
    rng = np.random.default_rng(seed)
    s, quantum = 0.09, 0.05
    levels = quantum * np.arange(11)
    n = 300
    p = rng.uniform(-0.6, 0.6, (n, 3))
    r = rng.uniform(0.0, 0.3, n)
    r[:10] = 0.0  # degenerate balls: the centre's own cell only
    level_of = rng.integers(0, len(levels), n)
    t = levels[level_of]
    lo, hi = kernels.grid_index_bounds(p, r, s)
    lo, hi = lo - 1, hi + 1
    shape = tuple(hi - lo + 1)
    # Partly pre-filled grids keep the smaller value.
    start = np.where(rng.random(shape) < 0.1, 0.12, np.inf)
    grid = start.copy()
    diff = np.zeros((len(levels), *shape[:2], shape[2] + 1), np.int32)
    kernels.accumulate_balls(diff, lo, s, Cloud(p, t, r), level_of)
    kernels.resolve_levels(grid, diff, levels)
    expected = np.minimum(start, _brute_force_marking(lo, shape, s, p, t, r))
    assert np.array_equal(grid, expected)
    assert np.count_nonzero(np.isfinite(grid)) > 100  # not vacuous


def test_time_level_indices_round_down_and_clip():
    t = np.array([0.0, 0.049, 0.05, 0.1 - 1e-12, 0.5, 0.7])
    levels = kernels.time_level_indices(t, 0.05, 11)
    np.testing.assert_array_equal(levels, [0, 0, 1, 2, 10, 10])


def _brute_force_translation(grid, axis, D_lo, D_hi, speed, s, quantum):
    """A point anywhere in cell i moved by D lands in cell floor((x + D) /
    s) for x in [i s, (i+1) s): cells i + floor(D / s) and (unless D / s
    is an integer) i + floor(D / s) + 1, reached at max(t_i, |D| / speed)
    rounded down to the quantum; D sampled densely (and at 0 and the ends)
    over [D_lo, D_hi]."""
    out = grid.copy()
    samples = np.unique(np.r_[np.linspace(D_lo, D_hi, 4001), 0.0])
    n = grid.shape[axis]
    for D in samples:
        shift_time = np.floor(abs(D) / speed / quantum + 1e-9) * quantum
        k0 = int(np.floor(D / s))
        for k in (k0,) if D / s == k0 else (k0, k0 + 1):
            moved = np.full_like(grid, np.inf)
            src = [slice(None)] * 3
            dst = [slice(None)] * 3
            if k >= 0:
                src[axis], dst[axis] = slice(0, n - k), slice(k, n)
            else:
                src[axis], dst[axis] = slice(-k, n), slice(0, n + k)
            moved[tuple(dst)] = np.maximum(grid[tuple(src)], shift_time)
            out = np.minimum(out, moved)
    return out


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_grid_translation_equals_sampled_displacements(axis):
    rng = np.random.default_rng(20 + axis)
    s, quantum, speed = 0.09, 0.05, 0.8
    # One-sided ranges: a base at a position limit.
    for D_lo, D_hi in [(-0.2, 0.31), (0.0, 0.5), (-0.44, 0.0)]:
        grid = np.where(
            rng.random((13, 11, 9)) < 0.3,
            quantum * rng.integers(0, 10, (13, 11, 9)),
            np.inf,
        )
        fast = kernels.dilate_along_axis(
            grid, GridTranslation(axis, D_lo, D_hi, speed), s, quantum
        )
        sampled = _brute_force_translation(
            grid, axis, D_lo, D_hi, speed, s, quantum
        )
        # Conservative: every cell the sampled displacements reach is
        # marked, no later; and no other cell (the same support).
        assert np.all(fast <= sampled)
        reached = np.isfinite(sampled)
        assert np.array_equal(np.isfinite(fast), reached)
        # Tight: earlier by at most the sampling's step over the speed,
        # rounded down to one quantum.
        assert np.all(sampled[reached] - fast[reached] <= quantum + 1e-12)
