"""supervised_cell against the ground truth of the simulation
(closerange.analysis.supervision_judge): the shipped visit and 20 seeded
random visits (the person's path, walking speed up to 1.6 m/s, reach
target, arm, timing).

The variants run the shipped scene, task, monitor chain and supervisor with
cheaper sensors (cameras at 160 x 120 and 15 Hz, the octree and C(t) at
15 Hz, lasers at 1 degree), so that the 20 runs take a few minutes of CPU:
the supervisor then sees a slower monitor (its measured latency) through
the same code. One diagram is built and each variant swaps the person's
trajectory (TrajectorySource.UpdateTrajectory) and starts from a fresh
context.
"""

import dataclasses
import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from closerange.analysis.supervision_judge import cycle_time_lost, judge
from closerange.diagrams import supervised_cell
from closerange.diagrams.keyframes import keyframe_trajectory
from closerange.diagrams.runner import collect_log, make_meshcat
from closerange.diagrams.scenario import load_scenario

VARIANTS = 20
SEED = 18


def cheap(scenario):
    """The shipped scenario with cheaper sensors (module docstring)."""
    rate = 15.0
    cameras = [
        dataclasses.replace(c, width=160, height=120, rate_hz=rate)
        for c in scenario.cameras
    ]
    lasers = [
        dataclasses.replace(s, resolution_deg=1.0, oversampling=2)
        for s in scenario.lasers
    ]
    octree = dataclasses.replace(scenario.octree, update_period=1.0 / rate)
    return dataclasses.replace(
        scenario,
        cameras=cameras,
        lasers=lasers,
        octree=octree,
        reachability_period=1.0 / rate,
        draw_period=1000.0,
    )


def visit_duration(visit, reach_time=1.5):
    """An upper bound [s] on the visit's end (walks, reach, hold, back)."""
    walk = math.dist(visit.start_xy, visit.stand_xy) + math.dist(
        visit.stand_xy, visit.leave_xy
    )
    return (
        visit.enter_time
        + walk / visit.walk_speed
        + 2 * reach_time
        + visit.hold_time
    )


def random_visit(rng, plant, robot, task):
    """A visit whose palm reaches near the wrist's position at a random
    instant of the task, from a random side of it."""
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, robot, task.value(rng.uniform(0, 5.6))[:, 0])
    wrist = plant.EvalBodyPoseInWorld(
        context, plant.GetBodyByName("lwr_link_5", robot)
    ).translation()
    target = wrist + rng.uniform(-0.05, 0.05, 3)
    base_xy = np.array([0.35, 0.0])
    outward = target[:2] - base_xy
    angle = math.atan2(outward[1], outward[0]) + rng.uniform(-0.5, 0.5)
    direction = np.array([math.cos(angle), math.sin(angle)])
    stand = target[:2] + direction * rng.uniform(0.45, 0.6)
    # Keep the person's feet out of the platform (1.2 x 0.6 m).
    while abs(stand[0]) < 0.85 and abs(stand[1]) < 0.55:
        stand = stand + 0.05 * direction
    start = stand + direction * rng.uniform(0.6, 1.2)
    return supervised_cell.PersonVisit(
        start_xy=start.tolist(),
        stand_xy=stand.tolist(),
        leave_xy=start.tolist(),
        yaw=angle + math.pi,
        enter_time=float(rng.uniform(0.3, 0.8)),
        walk_speed=float(rng.uniform(0.4, 1.6)),
        arm=str(rng.choice(["right", "left"])),
        reach_target_W=target.tolist(),
        reach_speed=float(rng.uniform(0.4, 1.0)),
        hold_time=float(rng.uniform(0.2, 1.0)),
    )


@pytest.fixture(scope="module")
def cell():
    """(base scenario, built diagram of the cheap variant, plant)."""
    _, scenario = load_scenario("supervised_cell")
    scenario = cheap(scenario)
    built = supervised_cell.build(scenario, make_meshcat())
    return scenario, built, built.keep_alive[0]


def run_visit(cell, visit, duration):
    scenario, built, plant = cell
    scenario = dataclasses.replace(scenario, person=visit)
    human = plant.GetModelInstanceByName(scenario.human_instance)
    motion = dataclasses.replace(
        scenario.human_motion,
        interpolation="linear",
        keyframes=supervised_cell.visit_keyframes(plant, human, visit),
    )
    built.diagram.GetSubsystemByName("person_motion").UpdateTrajectory(
        keyframe_trajectory(plant, human, motion)
    )
    simulator = Simulator(built.diagram)
    simulator.AdvanceTo(duration)
    root = simulator.get_context()
    log = collect_log(built, root)
    log.update(built.finish(simulator, root, None))
    return scenario, log


def test_random_visits_keep_separation_force_and_restart(cell):
    scenario, _, plant = cell
    robot = plant.GetModelInstanceByName(scenario.robot_instance)
    task = keyframe_trajectory(plant, robot, scenario.robot_motion)
    rng = np.random.default_rng(SEED)
    results = []
    for _ in range(VARIANTS):
        visit = random_visit(rng, plant, robot, task)
        duration = (
            visit_duration(visit) + scenario.supervisor.restart_delay + 1.0
        )
        variant, log = run_visit(cell, visit, duration)
        result = judge(log, variant)
        result["visited_close_range"] = bool(
            np.any(log["person_in_close_range"][:, 0] > 0.5)
        )
        result["cycle_time_lost_s"] = cycle_time_lost(log)
        results.append(result)
    summary = {
        key: [r[key] for r in results]
        for key in (
            "separation_violations",
            "force_violations",
            "stuck_stops",
            "samples_faster_than_pfl",
            "contact_samples",
            "visited_close_range",
        )
    }
    print(summary)
    # Every variant brings the person into the close range (else it would
    # test nothing).
    assert all(summary["visited_close_range"])
    assert sum(summary["separation_violations"]) == 0, summary
    assert sum(summary["force_violations"]) == 0, summary
    assert sum(summary["stuck_stops"]) == 0, summary
