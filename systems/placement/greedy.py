"""Greedy sensor selection over precomputed observed-leaf sets.

The share of C(t) observed by at least one sensor is a coverage function of
the chosen set, hence monotone submodular: adding sensors one at a time by
the largest gain is within 1 − 1/e of the best set of that size (Nemhauser,
Wolsey and Fisher 1978) for the mean over instants. The worst-instant
objective is not submodular; greedy is then a heuristic.
"""

import numpy as np

from closerange.systems.common.config import ConfigError


def shares(covered, C):
    """(T,) share of each instant's C observed: ``covered`` (..., T, L)
    bool, C (T, L) bool; an instant with an empty C counts as covered."""
    n_c = C.sum(axis=-1)
    hit = (covered & C).sum(axis=-1)
    return np.where(n_c > 0, hit / np.maximum(n_c, 1), 1.0)


def objective_value(per_instant, objective):
    """Mean or minimum over the last axis (instants)."""
    if objective == "mean":
        return per_instant.mean(axis=-1)
    if objective == "worst":
        return per_instant.min(axis=-1)
    raise ConfigError(f"objective {objective!r}: expected 'mean' or 'worst'")


def greedy_select(observed, C, kinds, counts, objective="mean"):
    """Picks candidates one at a time by the largest objective gain.

    observed: (M, T, L) bool, leaf l observed by candidate m at instant t;
    C: (T, L) bool close range; kinds: (M,) kind of each candidate;
    counts: {kind: number to place}. Returns the picks in order, each
    (candidate index, per-instant shares >= 1 sensor (T,), per-instant
    shares >= 2 sensors (T,)) after adding it. Ties go to the lowest index
    (deterministic)."""
    observed = np.asarray(observed, bool)
    kinds = np.asarray(kinds)
    M, T, L = observed.shape
    if C.shape != (T, L) or kinds.shape != (M,):
        raise ValueError(
            f"greedy_select: observed {observed.shape}, C {C.shape}, "
            f"kinds {kinds.shape} disagree"
        )
    left = dict(counts)
    once = np.zeros((T, L), bool)
    twice = np.zeros((T, L), bool)
    used = np.zeros(M, bool)
    picks = []
    for _ in range(sum(left.values())):
        eligible = ~used & np.isin(kinds, [k for k, n in left.items() if n])
        if not eligible.any():
            break
        value = objective_value(shares(once[None] | observed, C), objective)
        value = np.where(eligible, value, -np.inf)
        m = int(np.argmax(value))
        twice |= once & observed[m]
        once |= observed[m]
        used[m] = True
        left[str(kinds[m])] -= 1
        picks.append((m, shares(once, C), shares(twice, C)))
    return picks
