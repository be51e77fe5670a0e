"""supervised_cell's validation metrics (``metrics()``, issue #19 item 2)
against an independent reading of the log, on supervised_cell_random
with a constructed scene: the shipped task 2.9 times as fast (keyframe
times × 0.35), a person standing in the arm's sweep with a hand reaching
into it (static after 0.2 s), cheaper sensors
(analysis/supervised_cell_study.cheap), 1 s.

* ``supervise: false`` (the task at speed scale 1 while the supervisor
  only watches): the arm sweeps through the person faster than the PFL
  limit inside S_p and presses beyond the region's force limit, so both
  events must be 1;
* the same scene supervised: both must be 0.

The independent reading takes the robot's speed towards the person from
finite differences of the true separation (the person static, so its
rate is the robot's approach speed along the closest pair, no robot
kinematics involved), v_max of the true region from the region table
with a rigid robot (every joint locked: μ = m_H), and the forces as
logged. The shadow scene is also run through ``closerange validate``
(two samples: the noise seeds differ), whose sample 0 must give the
in-process sample 0's metrics.
"""

import dataclasses
import math

import numpy as np
import pytest
from pydrake.common.yaml import yaml_dump_typed
from pydrake.systems.analysis import Simulator

from closerange.analysis.supervised_cell_study import cheap
from closerange.diagrams import supervised_cell
from closerange.diagrams.runner import build_scenario, collect_log
from closerange.diagrams.scenario import load_scenario
from closerange.diagrams.validate import run_validation

DURATION = 1.0
#: The task's keyframe times scaled by this (faster than PFL allows).
PACE = 0.35
#: Timing keys: the only ones two runs of one sample may differ in.
TIMING_KEYS = {"cycle_wall_ms", "cycle_cpu_ms"}


def constructed_scene(tmp_path, supervise):
    """The YAML of the module docstring's scene (randomize: only the
    sensors' noise seeds left)."""
    _, scenario = load_scenario("supervised_cell_random")
    scenario = cheap(scenario)
    scenario.randomize.fields = {
        key: value
        for key, value in scenario.randomize.fields.items()
        if key.startswith(("cameras", "lasers"))
    }
    scenario.robot_motion.keyframes = [
        dataclasses.replace(k, time=k.time * PACE)
        for k in scenario.robot_motion.keyframes
    ]
    stand = [1.05, 0.25]
    scenario.person = supervised_cell.PersonVisit(
        start_xy=stand,
        stand_xy=stand,
        leave_xy=stand,
        yaw=math.pi,
        enter_time=0.0,
        reach_target_W=[0.9, 0.25, 1.0],
        reach_speed=5.0,
        hold_time=30.0,
    )
    scenario.supervise = supervise
    scenario.duration = DURATION
    path = tmp_path / f"cell_supervise_{supervise}.yaml".lower()
    path.write_text(yaml_dump_typed(scenario))
    return path


def run_in_process(path, seed=0):
    """(sampled scenario, log, metrics) of sample ``seed`` (as
    closerange.diagrams.validate.simulate_sample runs it)."""
    module, scenario = load_scenario(path, seed=seed)
    built = build_scenario(module, scenario, None)
    simulator = Simulator(built.diagram)
    simulator.Initialize()
    simulator.AdvanceTo(scenario.duration)
    context = simulator.get_context()
    log = collect_log(built, context)
    log.update(built.finish(simulator, context, None))
    timing = {"sim_time_s": DURATION, "wall_time_s": 1.0, "cpu_time_s": 1.0}
    return scenario, log, module.metrics(log, scenario, timing)


def independent_reading(scenario, log):
    """(SSM violation instants, force violation instants, largest force
    ratio) from the log alone (module docstring)."""
    config = scenario.supervisor
    robot_joints = [f"omnirob_{a}" for a in ("x", "y", "yaw")] + [
        f"lwr_joint_{i}" for i in range(1, 8)
    ]
    # The rigid robot this reading assumes (m_R = inf).
    assert set(robot_joints) <= set(config.locked_joints)
    regions = config.body_regions
    t = log["t"]
    separation = log["true_separation"][:, 0]
    q_human = log["q_human"]
    # Backward differences where the person did not move in the step.
    static = np.all(q_human[1:] == q_human[:-1], axis=1)
    speed = np.full(len(t), np.nan)
    speed[1:] = np.where(static, -np.diff(separation) / np.diff(t), np.nan)
    v_max = np.full(len(t), np.inf)
    for k, region in enumerate(log["true_region"][:, 0]):
        if np.isfinite(region):
            r = regions[int(region)]
            # ISO/TS 15066 A.3: v = F / sqrt(mu k), mu = m_H for m_R = inf.
            v_max[k] = r.transient_force / math.sqrt(
                r.effective_mass * r.spring_constant
            )
    leaf_diagonal = math.sqrt(3.0) * scenario.octree.leaf_size
    s_p = log["s_p"][:, 0]
    with np.errstate(invalid="ignore"):
        ssm = (speed > v_max) & (separation < s_p - leaf_diagonal)
        # Generous slack on the supervised side: an instant counts as safe
        # only with 0.05 m/s and 0.05 m to spare.
        near = (speed > v_max - 0.05) & (
            separation < s_p - leaf_diagonal + 0.05
        )
    force = log["contact_force_true"][:, 0]
    limit = log["contact_force_limit"][:, 0]
    pressing = force > 0
    force_over = pressing & (force > limit)
    ratio = np.where(pressing, force / np.where(pressing, limit, 1.0), 0.0)
    return ssm, near, force_over, float(ratio.max(initial=0.0))


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    """{supervise: (YAML path, sampled scenario, log, metrics)}."""
    tmp = tmp_path_factory.mktemp("cells")
    scenes = {}
    for supervise in (False, True):
        path = constructed_scene(tmp, supervise)
        scenes[supervise] = (path, *run_in_process(path))
    return scenes


def test_unsupervised_scene_violates_both_limits(scenes):
    _, scenario, log, metrics = scenes[False]
    ssm, _, force_over, ratio = independent_reading(scenario, log)
    assert ssm.any() and force_over.any()
    assert metrics["event_ssm_violation"] == 1.0
    assert metrics["event_force_violation"] == 1.0
    # The shortfall is at least the reading's at its violating instants
    # (the judge sees every instant, the reading only the static ones).
    s_p_minus_d = log["s_p"][:, 0] - log["true_separation"][:, 0]
    assert metrics["separation_shortfall_m"] >= s_p_minus_d[ssm].max() - 1e-9
    assert metrics["min_separation_margin_m"] == pytest.approx(
        -metrics["separation_shortfall_m"]
    )
    assert metrics["max_force_ratio"] == pytest.approx(ratio, rel=1e-9)
    assert metrics["max_force_ratio"] > 1.0
    assert metrics["visited_close_range"] == 1.0


def test_supervised_scene_keeps_both_limits(scenes):
    _, scenario, log, metrics = scenes[True]
    _, near, force_over, ratio = independent_reading(scenario, log)
    assert not near.any()
    assert not force_over.any()
    assert metrics["event_ssm_violation"] == 0.0
    assert metrics["event_force_violation"] == 0.0
    assert metrics["max_force_ratio"] == pytest.approx(ratio, rel=1e-9)
    assert metrics["max_force_ratio"] < 1.0
    # The supervisor slowed the task (time lost), the shadow run did not.
    assert metrics["cycle_time_lost_s"] > 0.1
    assert scenes[False][3]["cycle_time_lost_s"] == pytest.approx(0, abs=0.02)


def test_validate_runs_the_scene_and_reproduces_sample_zero(scenes, tmp_path):
    path, _, _, metrics = scenes[False]
    result = run_validation(
        str(path),
        samples=2,
        out_dir=tmp_path / "validation",
        duration=DURATION,
        workers=2,
        progress=False,
    )
    records = sorted(result.records, key=lambda r: r["seed"])
    assert [r["status"] for r in records] == ["ok", "ok"], records
    assert set(records[0]["metrics"]) == set(supervised_cell.METRIC_NOTES)
    # Same (scenario, seed), same numbers (to rounding: a worker may run
    # the numba kernels with other thread counts than this process).
    for key, value in metrics.items():
        if key not in TIMING_KEYS:
            np.testing.assert_allclose(
                records[0]["metrics"][key], value, rtol=1e-9, err_msg=key
            )
    assert records[1]["metrics"]["event_ssm_violation"] == 1.0
    assert result.report is not None and result.report.exists()
