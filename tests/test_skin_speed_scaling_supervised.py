"""The IRB 140 skin experiment with the safety supervisor as its speed
policy (skin_speed_scaling_supervised: the seed's Table 1 through the
supervisor; skin_speed_scaling_ssm: ISO/TS 15066 SSM/PFL), shortened to
the hand keyframes of test_skin_speed_scaling: free, held at a level-3
distance, a touch, a withdrawal. Checked against the SceneGraph-measured
TCP speed and the independent robot-hand distance of the scene."""

import numpy as np
import pytest
from pydrake.common.yaml import yaml_dump, yaml_load

from closerange.diagrams.runner import run_scenario
from closerange.diagrams.scenario import resolve_scenario_path

#: The seed's Table 1, level 3 [m/s] (200 mm/s).
LEVEL_3_SPEED = 0.200

HAND_KEYFRAMES = [
    {"time": 0.0, "distance": 0.30},
    {"time": 0.9, "distance": 0.30},
    {"time": 1.2, "distance": 0.026},  # level 3
    {"time": 2.0, "distance": 0.026},
    {"time": 2.2, "distance": -0.004},  # touch
    {"time": 2.8, "distance": -0.004},
    {"time": 3.1, "distance": 0.30},  # withdraw
    {"time": 4.0, "distance": 0.30},
]


def short_run(tmp_path_factory, name):
    raw = yaml_load(filename=str(resolve_scenario_path(name)))
    raw["duration"] = 4.0
    raw["log_period"] = 0.002
    raw["hand"] = {"keyframes": HAND_KEYFRAMES}
    directory = tmp_path_factory.mktemp(name)
    path = directory / "short.yaml"
    path.write_text(yaml_dump(raw))
    result = run_scenario(str(path), directory / "out", progress=False)
    return result.log, result.scenario


@pytest.fixture(scope="module")
def table_run(tmp_path_factory):
    return short_run(tmp_path_factory, "skin_speed_scaling_supervised")


@pytest.fixture(scope="module")
def ssm_run(tmp_path_factory):
    return short_run(tmp_path_factory, "skin_speed_scaling_ssm")


def mean_speed(log, t0, t1):
    """[m/s] the TCP's arc length over [t0, t1] / (t1 - t0), from the
    SceneGraph TCP position (the path moves once per supervisor period, so
    the 1 ms speed meter reads steps)."""
    t = log["t"]
    p = log["p_WTcp"][(t >= t0) & (t <= t1)]
    return np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)) / (t1 - t0)


def mode_index(log, name):
    return [str(n) for n in log["mode_names"]].index(name)


def touch_index(log):
    touching = np.nonzero(log["contact_force"].max(axis=1) > 0)[0]
    assert touching.size, "the hand never pressed a force element"
    return touching[0]


def test_table_policy_runs_level_3_at_table_1_speed(table_run):
    log, _ = table_run
    t = log["t"]
    mask = (t > 1.5) & (t < 1.9)
    assert np.all(log["safety_level"][mask, 0] == 3)
    # The path is the same closed TCP path at level 0's speed, time-scaled:
    # its arc-length spline (401 knots) keeps the TCP speed within 1 % of
    # scale x 400 mm/s.
    assert mean_speed(log, 1.5, 1.9) == pytest.approx(LEVEL_3_SPEED, 0.01)


@pytest.mark.parametrize("run", ["table_run", "ssm_run"])
def test_touch_stops_and_withdrawal_resumes(run, request):
    log, scenario = request.getfixturevalue(run)
    t = log["t"]
    k0 = touch_index(log)
    measured = log["tcp_speed_measured"][:, 0]
    contact = mode_index(log, "contact_reaction")
    # contact_reaction within the skin's latency (8.5 ms) + one supervisor
    # period + two log periods.
    reacted = np.nonzero(log["mode"][k0:, 0] == contact)[0]
    assert reacted.size
    assert t[k0 + reacted[0]] - t[k0] <= 0.0085 + 0.005 + 0.004
    # Stopped (the TimeScaledPath stops at once) while the hand presses.
    pressing = (t > t[k0] + 0.03) & (t < 2.8)
    assert np.all(measured[pressing] < 1e-6)
    # Moving again at the end, the hand 0.30 m away for ~0.9 s (more than
    # the restart delay and the path's ramp up).
    assert scenario.supervisor.restart_delay < 0.9
    assert mean_speed(log, 3.9, 4.0) > 0.1


def test_ssm_never_approaches_faster_than_pfl_inside_s_p(ssm_run):
    log, _ = ssm_run
    # The supervisor's own speed towards the hand above the PFL limit is
    # allowed only where the scene's robot-hand distance (its own
    # GroundTruthDistance, not the supervisor's input) is >= S_p.
    fast = log["v_toward_human"][:, 0] > log["v_pfl_limit"][:, 0] + 1e-9
    distance = log["hand_skin_distance"][:, 0]
    assert np.any(np.isfinite(log["s_p"][:, 0]))
    assert np.all(distance[fast] >= log["s_p"][fast, 0] - 1e-9)
    # With the hand 26 mm from the skin (inside S_p) the robot goes on in
    # PFL: at 0.4 m/s it approaches slower than the hand's v_max (> 1 m/s
    # for the hand on an IRB 140 whose joints are free, Table A.2/A.3).
    t = log["t"]
    held = (t > 1.5) & (t < 1.9)
    assert np.all(log["hand_skin_distance"][held, 0] < log["s_p"][held, 0])
    assert np.all(log["mode"][held, 0] == mode_index(log, "pfl"))
    assert np.all(log["v_toward_human"][held, 0] <= 0.4 + 1e-6)
