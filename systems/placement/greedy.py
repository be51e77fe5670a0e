"""The placement objective over frames, and greedy sensor selection over
precomputed observed-leaf sets.

A *frame* is one instant of one scene (the scenario as given, or one of its
randomized samples). Each frame's close range C(t) comes as leaf weights
W (0 outside C(t); 1 inside, or the reach-time weight): the share of a
frame observed is the weighted share of its leaves observed by at least
``redundancy`` sensors, and the objective is the mean or the minimum of
that share over the frames.

The share observed by at least one sensor is a coverage function of the
chosen set, hence monotone submodular: adding sensors one at a time by the
largest gain is within 1 − 1/e of the best set of that size (Nemhauser,
Wolsey and Fisher 1978) for the mean over frames, at least half of it
under per-kind counts. The worst-frame and the at-least-two objectives are
not submodular; greedy is then a heuristic (for at-least-two, ties, such
as every first pick, go to the larger at-least-one value).
"""

import dataclasses

import numpy as np

from closerange.systems.common.config import ConfigError


def shares(covered, W):
    """(..., T) weighted share of each frame's C(t) covered: ``covered``
    (..., T, L) bool, W (T, L) bool or weights >= 0 (0 outside C(t)); a
    frame with an empty C(t) counts as covered."""
    W = np.asarray(W)
    covered = np.asarray(covered, bool)
    if W.dtype == bool:
        total = W.sum(axis=-1, dtype=float)
        hit = (covered & W).sum(axis=-1, dtype=float)
    else:
        W = np.asarray(W, float)
        total = W.sum(axis=-1)
        # A matrix product per frame: no (..., T, L) float copy.
        flat = covered.reshape(-1, *W.shape)
        hit = np.stack(
            [flat[:, t] @ W[t] for t in range(W.shape[0])], axis=-1
        ).reshape(covered.shape[:-1])
    return np.where(total > 0, hit / np.where(total > 0, total, 1.0), 1.0)


def objective_value(per_frame, objective):
    """Mean or minimum over the last axis (frames)."""
    if objective == "mean":
        return per_frame.mean(axis=-1)
    if objective == "worst":
        return per_frame.min(axis=-1)
    raise ConfigError(f"objective {objective!r}: expected 'mean' or 'worst'")


@dataclasses.dataclass(frozen=True)
class Objective:
    """What the search maximises.

    aggregate: ``mean`` or ``worst`` over the frames.
    redundancy: 1 (observed by at least one sensor) or 2 (at least two:
      one faulty sensor does not blind it).
    """

    aggregate: str = "mean"
    redundancy: int = 1

    def __post_init__(self):
        objective_value(np.zeros(1), self.aggregate)  # names a bad value
        if self.redundancy not in (1, 2):
            raise ConfigError(
                f"redundancy {self.redundancy!r}: expected 1 or 2"
            )

    def value(self, once, twice, W):
        """The objective of covered sets ``once`` / ``twice`` ((..., T, L)
        bool: observed by >= 1 / >= 2 sensors)."""
        covered = once if self.redundancy == 1 else twice
        return objective_value(shares(covered, W), self.aggregate)


_CHUNK = 32  # candidates evaluated at once in greedy_select


def _as_objective(objective):
    return (
        objective if isinstance(objective, Objective) else Objective(objective)
    )


def greedy_select(observed, W, kinds, counts, objective="mean"):
    """Picks candidates one at a time by the largest objective gain.

    observed: (M, T, L) bool, leaf l observed by candidate m in frame t;
    W: (T, L) C(t) as bool or weights; kinds: (M,) kind of each candidate;
    counts: {kind: number to place}; objective: an :class:`Objective` or
    its aggregate (``mean``/``worst``). Returns the picks in order, each
    (candidate index, per-frame shares >= 1 sensor (T,), per-frame shares
    >= 2 sensors (T,)) after adding it. Ties go to the larger >= 1 value,
    then to the lowest index (deterministic)."""
    objective = _as_objective(objective)
    observed = np.asarray(observed, bool)
    kinds = np.asarray(kinds)
    M, T, L = observed.shape
    if np.shape(W) != (T, L) or kinds.shape != (M,):
        raise ValueError(
            f"greedy_select: observed {observed.shape}, W {np.shape(W)}, "
            f"kinds {kinds.shape} disagree"
        )
    once_only = dataclasses.replace(objective, redundancy=1)
    left = dict(counts)
    once = np.zeros((T, L), bool)
    twice = np.zeros((T, L), bool)
    used = np.zeros(M, bool)
    picks = []
    for _ in range(sum(left.values())):
        eligible = ~used & np.isin(kinds, [k for k, n in left.items() if n])
        if not eligible.any():
            break
        value = np.full(M, -np.inf)
        tie = np.full(M, -np.inf)
        for lo in range(0, M, _CHUNK):  # bounded memory
            part = observed[lo : lo + _CHUNK]
            new_once = once[None] | part
            value[lo : lo + _CHUNK] = objective.value(
                new_once, twice[None] | (once[None] & part), W
            )
            tie[lo : lo + _CHUNK] = once_only.value(new_once, None, W)
        value = np.where(eligible, value, -np.inf)
        tie = np.where(value == value.max(), tie, -np.inf)
        m = int(np.argmax(tie))
        twice |= once & observed[m]
        once |= observed[m]
        used[m] = True
        left[str(kinds[m])] -= 1
        picks.append((m, shares(once, W), shares(twice, W)))
    return picks
