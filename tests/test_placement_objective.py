"""The objective's variants on cases small enough to solve by hand or by
exhaustive search: weighted shares, the worst frame, at-least-two-sensor
coverage, and the reach-time weights of the leaves."""

import itertools

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw

from closerange.systems.common.config import ConfigError
from closerange.systems.mapping import _voxel_raycast as vr
from closerange.systems.mapping.obstacle_octree import LeafGrid
from closerange.systems.placement._leaf_times import min_time_in_leaves
from closerange.systems.placement.greedy import (
    Objective,
    greedy_select,
    shares,
)


def test_weighted_shares_against_a_loop():
    rng = np.random.default_rng(3)
    covered = rng.random((4, 3, 50)) < 0.4
    W = rng.random((3, 50)) * (rng.random((3, 50)) < 0.6)
    W[2] = 0.0  # an empty close range counts as covered
    got = shares(covered, W)
    for m in range(4):
        for t in range(2):
            want = W[t][covered[m, t]].sum() / W[t].sum()
            assert got[m, t] == pytest.approx(want, rel=1e-12)
        assert got[m, 2] == 1.0
    # Bool weights are the unweighted share.
    C = W > 0
    np.testing.assert_allclose(
        shares(covered, C), shares(covered, C.astype(float))
    )


def _interval(lo, hi, L=10):
    return (np.arange(L) >= lo) & (np.arange(L) <= hi)


def test_at_least_two_picks_the_overlapping_pair():
    # A and C cover leaves 0-5, B covers 5-9. At least one: A then B
    # (everything, overlap leaf 5 only); at least two: A then C (0-5
    # twice), the exhaustive optimum.
    observed = np.stack([_interval(0, 5), _interval(5, 9), _interval(0, 5)])[
        :, None, :
    ]
    C = np.ones((1, 10), bool)
    kinds = np.array(["camera"] * 3)
    one = greedy_select(observed, C, kinds, {"camera": 2}, Objective())
    assert [m for m, _, _ in one] == [0, 1]
    assert one[-1][1][0] == 1.0 and one[-1][2][0] == pytest.approx(0.1)
    two = greedy_select(
        observed, C, kinds, {"camera": 2}, Objective(redundancy=2)
    )
    assert [m for m, _, _ in two] == [0, 2]
    best = max(
        shares(observed[list(p)].sum(0) >= 2, C)[0]
        for p in itertools.combinations(range(3), 2)
    )
    assert two[-1][2][0] == pytest.approx(best) == pytest.approx(0.6)


def test_worst_frame_objective_prefers_the_balanced_sensor():
    # Frame 0: A sees all, B half; frame 1: A a tenth, B half. A has the
    # larger mean (0.55 against 0.5), B the larger worst frame (0.5).
    L = 20
    A = np.stack([np.ones(L, bool), _interval(0, 1, L)])
    B = np.stack([_interval(0, 9, L), _interval(0, 9, L)])
    observed = np.stack([A, B])
    C = np.ones((2, L), bool)
    kinds = np.array(["camera", "camera"])
    mean = greedy_select(observed, C, kinds, {"camera": 1}, "mean")
    worst = greedy_select(observed, C, kinds, {"camera": 1}, "worst")
    assert mean[0][0] == 0 and worst[0][0] == 1
    assert worst[0][1].min() == 0.5


def test_objective_rejects_bad_values():
    with pytest.raises(ConfigError, match="redundancy"):
        Objective(redundancy=3)
    with pytest.raises(ConfigError, match="median"):
        Objective("median")


def test_leaf_times_against_brute_force():
    rng = np.random.default_rng(7)
    grid = LeafGrid([-0.5, -0.4, 0.0], [0.5, 0.5, 0.8], 0.1)
    res = 0.09
    centres_W = (rng.integers(-8, 8, (300, 3)) + 0.5) * res
    times = rng.random(300)
    X_WB = RigidTransform(RollPitchYaw(0.0, 0.0, 0.4), [0.05, -0.02, 0.1])
    X_BW = X_WB.inverse()
    out = np.full(grid.n_leaves, np.inf)
    min_time_in_leaves(
        centres_W,
        times,
        0.5 * res,
        X_BW.rotation().matrix(),
        X_BW.translation(),
        grid.lattice,
        out,
    )
    # Reference: the B-aligned bounding box of each rotated cube against
    # each leaf's open interior, by interval overlap.
    R = np.abs(X_BW.rotation().matrix())
    ext = 0.5 * res * R.sum(axis=1)
    c_B = X_BW.multiply(centres_W.T).T
    lo = grid.centres_B() - 0.5 * grid.leaf_size
    hi = lo + grid.leaf_size
    meets = np.all(
        (c_B[:, None] - ext < hi[None] - 1e-7)
        & (c_B[:, None] + ext > lo[None] + 1e-7),
        axis=2,
    )  # (cells, leaves)
    want = np.where(meets, times[:, None], np.inf).min(axis=0)
    np.testing.assert_array_equal(out, want)
    # Its leaves are the ones the fuser marks as C(t).
    mask = np.zeros(grid.n_leaves, bool)
    vr.mark_cells_in_leaves(
        centres_W,
        0.5 * res,
        X_BW.rotation().matrix(),
        X_BW.translation(),
        grid.lattice,
        mask,
    )
    np.testing.assert_array_equal(np.isfinite(out), mask)
