"""Local refinement of chosen sensor poses (derivative-free).

After greedy selection, each chosen sensor's pose is moved within its
mount region to raise the objective with the other sensors fixed
(coordinate descent over the sensors), by scipy's Nelder–Mead on the
region's box coordinates (clipped to the box). Coverage is piecewise
constant in the pose (leaves enter and leave a view in steps), so a
simplex search that starts from the greedy pose with steps of a tenth of
the box suits it better than gradients; the result is never worse than the
start (the best point evaluated is kept).
"""

import dataclasses

import numpy as np
from scipy.optimize import minimize

from closerange.systems.placement.greedy import _as_objective
from closerange.systems.placement.mounts import pose_transform


def _box(region):
    lo = np.array(region.position_min + region.rpy_min_deg, float)
    hi = np.array(region.position_max + region.rpy_max_deg, float)
    return lo, hi


def refine_sensor(
    sensor,
    params,
    region,
    others_once,
    W,
    observed_fn,
    objective,
    max_evals,
    others_twice=None,
):
    """(sensor, value): the best pose of ``sensor`` (drawn at ``params``,
    see Candidate) in ``region`` found by Nelder–Mead with ``others_once``
    / ``others_twice`` (T, L) bool observed by >= 1 / >= 2 of the others
    (``objective``: an Objective or ``mean``/``worst``; W: C(t) per frame,
    bool or weights). ``observed_fn(sensor) -> (T, L)`` bool evaluates a
    pose; the start is evaluated first, so the result is never worse than
    it."""
    objective = _as_objective(objective)
    if others_twice is None:
        others_twice = np.zeros_like(others_once)
    lo, hi = _box(region)
    free = hi > lo
    x0 = np.clip(np.asarray(params, float), lo, hi)
    best = {"value": -np.inf, "sensor": sensor}

    def make(u):
        x = x0.copy()
        x[free] = lo[free] + np.clip(u, 0.0, 1.0) * (hi - lo)[free]
        return dataclasses.replace(sensor, X_PS=pose_transform(x[:3], x[3:]))

    def cost(u):
        candidate = make(u)
        sets = observed_fn(candidate)
        value = float(
            objective.value(
                others_once | sets, others_twice | (others_once & sets), W
            )
        )
        if value > best["value"]:
            best.update(value=value, sensor=candidate)
        return -value

    u0 = (x0[free] - lo[free]) / (hi - lo)[free]
    cost(u0)
    if not free.any():
        return best["sensor"], best["value"]
    simplex = [u0]
    for k in range(len(u0)):
        step = np.zeros(len(u0))
        step[k] = 0.1 if u0[k] <= 0.9 else -0.1
        simplex.append(u0 + step)
    minimize(
        cost,
        u0,
        method="Nelder-Mead",
        options={
            "maxfev": max_evals,
            "initial_simplex": np.array(simplex),
            "xatol": 1e-3,
            "fatol": 1e-4,
        },
    )
    return best["sensor"], best["value"]


def refine(
    sensors, params, regions, sets, W, observed_fn, objective, max_evals
):
    """Coordinate descent: each sensor refined once in turn, the others'
    sets fixed. ``sets``: (n, T, L) bool of the sensors as given. Returns
    (sensors, sets) refined."""
    sensors = list(sensors)
    sets = np.array(sets, bool)
    for i in range(len(sensors)):
        others = np.delete(sets, i, axis=0)
        sensors[i], _ = refine_sensor(
            sensors[i],
            params[i],
            regions[i],
            others.any(axis=0),
            W,
            observed_fn,
            objective,
            max_evals,
            others_twice=others.sum(axis=0) >= 2,
        )
        sets[i] = observed_fn(sensors[i])
    return sensors, sets
