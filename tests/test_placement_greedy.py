"""Greedy selection against exhaustive search on random coverage sets."""

import itertools

import numpy as np

from closerange.systems.placement.greedy import greedy_select, shares


def _best(observed, C, kinds, counts):
    best = -1.0
    by_kind = {k: np.nonzero(kinds == k)[0] for k in counts}
    for combo in itertools.product(
        *(itertools.combinations(by_kind[k], n) for k, n in counts.items())
    ):
        idx = [i for part in combo for i in part]
        best = max(best, shares(observed[idx].any(0), C).mean())
    return best


def test_greedy_is_within_the_submodular_bound_and_counts_kinds():
    rng = np.random.default_rng(1)
    for trial in range(20):
        M, T, L = 9, 3, 60
        observed = rng.random((M, T, L)) < rng.uniform(0.05, 0.4, (M, 1, 1))
        C = rng.random((T, L)) < 0.7
        kinds = np.array(["camera"] * 5 + ["laser"] * 4)
        counts = {"camera": 2, "laser": 1}
        picks = greedy_select(observed, C, kinds, counts)
        chosen = [m for m, _, _ in picks]
        assert sorted(kinds[chosen].tolist()) == ["camera", "camera", "laser"]
        once, twice = picks[-1][1], picks[-1][2]
        union = observed[chosen]
        np.testing.assert_allclose(once, shares(union.any(0), C))
        np.testing.assert_allclose(twice, shares(union.sum(0) >= 2, C))
        best = _best(observed, C, kinds, counts)
        # Greedy over a partition matroid: at least half the optimum (Fisher
        # et al. 1978), and never above it.
        assert 0.5 * best - 1e-12 <= once.mean() <= best + 1e-12
        # The first pick is the best single candidate.
        singles = shares(observed, C).mean(-1)
        assert singles[chosen[0]] == singles.max()
