"""Monte Carlo conservativeness of the reachability grid: several start
states per robot, 2000 random motions each (each joint moving at most
v_max t within its limits, posed by Drake's forward kinematics), random
points on every link's collision shapes. Every point reached at time t must
lie in a cell whose min_time_at <= t: zero misses.

The robots: ours (the LWR, the OmniRob + LWR, the youBot) and robots no one
here tuned for (Drake's iiwa 14 with mesh collision everywhere, the UR3e
with cylinder and with sphere collision; skipped where ../shared is absent).
The comparison is exact up to 1e-12 s (float rounding of times): the grid's
covering radii are proven bounds (systems/reachability/reachability_grid.py),
not tolerances tuned to this sample.
"""

import numpy as np
import pytest

from closerange.systems.reachability.reachability_grid import (
    ReachabilityGridConfig,
    ReachabilityGridSystem,
)
from tests.fixtures.reachability_robots import (
    OUR_ROBOTS,
    THIRD_PARTY_ROBOTS,
    make_robot,
)
from tests.reference.reachability_montecarlo import (
    monte_carlo_reached_points,
)

MOTIONS_PER_START = 2000
STARTS = 2


@pytest.mark.parametrize(
    "robot_name,boolean_mode",
    [(name, False) for name in (*OUR_ROBOTS, *THIRD_PARTY_ROBOTS)]
    + [("omnirob_lwr", True)],
)
def test_monte_carlo_zero_misses(robot_name, boolean_mode):
    robot = make_robot(robot_name)
    config = ReachabilityGridConfig(boolean_mode=boolean_mode)
    system = ReachabilityGridSystem(
        robot.plant, robot.scene_graph, [robot.instance], config
    )
    context = system.CreateDefaultContext()
    rng = np.random.default_rng(11)
    starts = STARTS if not boolean_mode else 1
    for _ in range(starts):
        q0 = robot.random_state(rng)
        system.GetInputPort("positions").FixValue(context, q0)
        grid = system.GetOutputPort("reachability_grid").Eval(context)
        p_W, t = monte_carlo_reached_points(
            robot.plant,
            robot.scene_graph,
            [robot.instance],
            q0,
            config.time_horizon,
            MOTIONS_PER_START,
            3,
            rng,
        )
        min_time = grid.min_time_at(p_W)
        misses = min_time > t + 1e-12
        assert not np.any(misses), (
            f"{robot_name}: {np.count_nonzero(misses)} of {len(t)} reached "
            f"points missed, e.g. {p_W[misses][:3]} at t={t[misses][:3]}, "
            f"grid {min_time[misses][:3]}"
        )
        # Not vacuous: the reached points span the horizon and most of them
        # are reached after t = 0.
        assert t.max() > 0.45 and np.mean(t > 0.1) > 0.5
