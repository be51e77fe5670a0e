"""Local refinement on a synthetic coverage: a 'sensor' at x observes the
leaves within 0.3 m of x; the best x covers the uncovered stretch."""

import dataclasses

import numpy as np

from closerange.systems.perception.laser_scanner import LaserScannerConfig
from closerange.systems.placement.greedy import shares
from closerange.systems.placement.mounts import MountRegion, pose_transform
from closerange.systems.placement.refine import refine_sensor

LEAVES_X = np.linspace(0.0, 2.0, 81)


def _observed(sensor):
    x = sensor.X_PS.GetDeterministicValue().translation()[0]
    return (np.abs(LEAVES_X - x) <= 0.3)[None, :]  # one instant


def test_refinement_improves_and_stays_in_the_region():
    region = MountRegion(
        name="rail",
        position_min=[0.0, 0.0, 0.5],
        position_max=[2.0, 0.0, 0.5],
        kinds=["laser"],
    )
    C = np.ones((1, len(LEAVES_X)), bool)
    others = (LEAVES_X < 1.2)[None, :]  # leaves right of 1.2 m uncovered
    # A start that covers part of the gap (on a plateau, where no move of
    # a tenth of the box changes the value, the simplex stalls).
    start = [1.1, 0.0, 0.5, 0.0, 0.0, 0.0]
    sensor = dataclasses.replace(
        LaserScannerConfig(), X_PS=pose_transform(start[:3], start[3:])
    )
    before = shares(others | _observed(sensor), C).mean()
    refined, value = refine_sensor(
        sensor, start, region, others, C, _observed, "mean", 60
    )
    x = refined.X_PS.GetDeterministicValue().translation()
    assert 0.0 <= x[0] <= 2.0 and x[1] == 0.0 and x[2] == 0.5
    assert value == shares(others | _observed(refined), C).mean()
    assert value > before
    # Against the optimum by brute force over a fine grid of x: within two
    # leaves of it.
    best = max(
        shares(
            others
            | _observed(
                dataclasses.replace(
                    sensor, X_PS=pose_transform([xb, 0, 0.5], [0, 0, 0])
                )
            ),
            C,
        ).mean()
        for xb in np.linspace(0.0, 2.0, 401)
    )
    assert value >= best - 2 / len(LEAVES_X), (x, value, best)
