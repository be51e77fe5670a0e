"""The reachability grid's revolute sweep (``polar_sweep_collapse``) against
brute force: the covering invariant checked on densely sampled true arcs
(tests/reference/reachability_arc_coverage.py) over random clouds, axes,
angle ranges and cell budgets, finer cells for larger budgets, the analytic
radius of a fitted ring, and the error for a polar grid that would not fit
in memory."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from closerange.systems.reachability import _sweep_kernels as kernels
from closerange.systems.reachability._sweep_kernels import (
    Cloud,
    JointSweep,
    PolarSizing,
)
from tests.reference.reachability_arc_coverage import count_uncovered

CASES = ["generic", "one_sided", "full_turn", "on_axis", "zero_span", "rings"]


def _case(case, n=150):
    rng = np.random.default_rng(CASES.index(case))
    p = rng.uniform(-0.6, 0.6, (n, 3))
    r = rng.uniform(0.0, 0.05, n)
    t = rng.choice([0.0, 0.05, 0.1, 0.2], n)
    a = rng.normal(size=3)
    a /= np.linalg.norm(a)
    o = rng.uniform(-0.3, 0.3, 3)
    if case == "on_axis":  # points on and next to the axis: ring 0
        p[:50] = (
            o
            + np.outer(rng.uniform(-0.5, 0.5, 50), a)
            + rng.normal(scale=1e-3, size=(50, 3))
            * (rng.random((50, 1)) < 0.5)
        )
    R = Rotation.random(random_state=rng.integers(1 << 30)).as_matrix()
    x = rng.uniform(-1.0, 1.0, 3)
    d_lo, d_hi = -rng.uniform(0.2, 1.5), rng.uniform(0.2, 1.5)
    if case == "one_sided":
        d_lo = 0.0
    elif case in ("full_turn", "rings"):
        d_lo, d_hi = -np.pi, np.pi
    elif case == "zero_span":
        d_lo = d_hi = 0.0
    if case == "rings":  # a surface-like cloud: a few heights
        p[:, 2] = np.round(p[:, 2], 1)
    speed = rng.uniform(0.5, 3.0)
    return Cloud(p, t, r), JointSweep(
        kernels.REVOLUTE, o, a, d_lo, d_hi, speed, R, x
    )


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("cell_budget", [300, 10**6])
def test_polar_sweep_covers_every_swept_position(case, cell_budget):
    cloud, sweep = _case(case)
    sizing = PolarSizing(0.01, 0.05, cell_budget, 10**9)
    collapsed, visits = kernels.polar_sweep_collapse(cloud, sweep, sizing)
    assert len(collapsed.p) > 0 and visits > 0
    # The output fits the cell budget (its estimate is within 10 % of the
    # count here) unless even the largest cells do not.
    coarsest, _ = kernels.polar_sweep_collapse(
        cloud, sweep, PolarSizing(0.05, 0.05, 1.0, 1.0)
    )
    assert len(collapsed.p) <= max(1.1 * cell_budget, len(coarsest.p))
    # Each cell's radius exceeds its members' by at most the largest polar
    # cell's half diagonal (rho, along and arc of about s): no sample
    # chord.
    assert collapsed.r.max() <= cloud.r.max() + 0.5 * np.sqrt(3.0) * 0.05 * 1.2
    assert count_uncovered(cloud, sweep, collapsed) == 0


def test_a_larger_cell_budget_gives_finer_cells():
    # Monotone: more output cells allowed, finer cells, smaller radii.
    cloud, sweep = _case("generic")
    counts, radii = [], []
    for cell_budget in (100, 1000, 10000, 100000):
        collapsed, _ = kernels.polar_sweep_collapse(
            cloud, sweep, PolarSizing(0.01, 0.1, cell_budget, 10**9)
        )
        counts.append(len(collapsed.p))
        radii.append(np.mean(collapsed.r))
    assert counts == sorted(counts) and counts[0] < counts[-1]
    assert radii == sorted(radii, reverse=True) and radii[-1] < radii[0]


def test_fitted_ring_gets_the_arc_term_only():
    # All points on one ring and slab (rho 0.333 m, height 0.117 m): a
    # fitted cell's representative sits at the members' rho and height, so
    # its radius is the arc term 2 rho sin(dphi / 4) only (about s / 2), not
    # the cell's half diagonal.
    n = 200
    theta = np.linspace(0, 2 * np.pi, n, endpoint=False)
    p = np.column_stack(
        [0.333 * np.cos(theta), 0.333 * np.sin(theta), np.full(n, 0.117)]
    )
    cloud = Cloud(p, np.zeros(n), np.zeros(n))
    sweep = JointSweep(
        kernels.REVOLUTE,
        np.zeros(3),
        np.array([0, 0, 1.0]),
        -0.5,
        0.5,
        1.0,
        np.eye(3),
        np.zeros(3),
    )
    # Cells of 0.05 m exactly (s_min = s_max).
    collapsed, _ = kernels.polar_sweep_collapse(
        cloud, sweep, PolarSizing(0.05, 0.05, 1.0, 1.0)
    )
    # Ring 6 (rho_m 0.325 m): ceil(2 pi 0.325 / 0.05) = 41 bins.
    dphi = 2 * np.pi / np.ceil(2 * np.pi * 0.325 / 0.05)
    np.testing.assert_allclose(
        collapsed.r, 2 * 0.333 * np.sin(dphi / 4), rtol=1e-9
    )
    np.testing.assert_allclose(
        np.linalg.norm(collapsed.p[:, :2], axis=1), 0.333, rtol=1e-12
    )
    np.testing.assert_allclose(collapsed.p[:, 2], 0.117, rtol=1e-12)


def test_polar_grid_too_large_raises():
    # A 10 m arm, 10 m along the axis, at 0.5 mm cells: about 4e8 (ring,
    # slab) pairs, more than the kernel's limit.
    p = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 10.0]])
    cloud = Cloud(p, np.zeros(2), np.zeros(2))
    sweep = JointSweep(
        kernels.REVOLUTE,
        np.zeros(3),
        np.array([0, 0, 1.0]),
        -1.0,
        1.0,
        1.0,
        np.eye(3),
        np.zeros(3),
    )
    with pytest.raises(ValueError, match="too large"):
        kernels.polar_sweep_collapse(
            cloud, sweep, PolarSizing(0.0005, 0.0005, 1e9, 1e9)
        )
    # Coarser cells fit.
    collapsed, _ = kernels.polar_sweep_collapse(
        cloud, sweep, PolarSizing(0.1, 0.1, 1e9, 1e9)
    )
    assert len(collapsed.p) > 0
