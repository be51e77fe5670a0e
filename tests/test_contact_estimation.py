"""The contact_estimation diagram end to end, shortened: the residual
follows the observer's first-order response to the true external torque,
the force estimate converges to the observable part of the true force, the
contact point found through the camera is within 2 cm of the true one, and
the admittance moves the contact point along the force and brings it back;
on our LWR IV and on Drake's iiwa 14."""

import dataclasses

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from closerange.diagrams import contact_estimation
from closerange.diagrams.runner import collect_log
from closerange.diagrams.scenario import load_scenario
from closerange.systems.common.config import ConfigError
from closerange.systems.common.model_paths import DRAKE_MODELS_ENV
from tests.fixtures.contact_metrics import contact_metrics
from tests.fixtures.third_party_robots import drake_models_dir


def _run(scenario):
    built = contact_estimation.build(scenario, None)
    simulator = Simulator(built.diagram)
    simulator.Initialize()
    simulator.AdvanceTo(scenario.duration)
    return collect_log(built, simulator.get_context())


def _metrics(log, scenario):
    push = scenario.push
    return contact_metrics(
        log,
        scenario.observer.gain,
        scenario.observer.period,
        push.t_start,
        push.t_end,
        push.ramp_time,
    )


def _oracle(name):
    """The shipped scenario with the true contact point, logged at the
    observer's period (the filter reference needs it)."""
    _, scenario = load_scenario(name)
    scenario.use_camera = False
    scenario.log_period = scenario.observer.period
    return scenario


def _check_admittance(log, scenario):
    """The contact point moved along the force (positive projection on F)
    and is coming back: 1 s after the release the soft admittance's slow
    pole (−2.7 1/s) leaves e^(−2.7) ≈ 7 % of the displacement; allow 15 %
    of the peak for the joint controller's lag."""
    push = scenario.push
    e = contact_estimation.contact_point_displacement(log, push.t_start)
    t = log["t"]
    F = np.asarray(push.force_W)
    during = (t > push.t_start + 0.3) & (t < push.t_end)
    assert np.all(e[during] @ F / np.linalg.norm(F) > 0.05)
    peak = np.max(np.linalg.norm(e, axis=1))
    assert peak > 0.1
    assert np.linalg.norm(e[-1]) < 0.15 * peak


def test_oracle_contact_soft_push_estimates_and_admits():
    """No camera (true contact point): observer, estimator and admittance
    on the LWR, a discrete 1 ms plant under the 5 ms loop."""
    scenario = _oracle("contact_soft")
    log = _run(scenario)
    m = _metrics(log, scenario)
    # Residual vs the observer's discrete first-order response to the true
    # τ_ext: what is left is the plant's first-order scheme against the
    # observer's trapezoid during the admittance motion (measured 0.03 %).
    assert m["residual_filter_error_rel"] < 0.005
    # Steady-state force within 5 % of the observable part (measured
    # 0.5 %).
    assert m["force_error_rel_max"] < 0.05
    assert m["false_detections_before_push"] == 0
    _check_admittance(log, scenario)


def test_oracle_contact_iiwa(monkeypatch):
    """The same on Drake's iiwa 14 (package://drake_models, the local copy):
    rotor inertia, joint damping, effort limits."""
    monkeypatch.setenv(DRAKE_MODELS_ENV, str(drake_models_dir()))
    scenario = _oracle("contact_iiwa")
    log = _run(scenario)
    m = _metrics(log, scenario)
    # Measured 0.5 % and 2.2 %.
    assert m["residual_filter_error_rel"] < 0.01
    assert m["force_error_rel_max"] < 0.05
    assert m["false_detections_before_push"] == 0
    assert np.all(
        log["observable_rank"][log["hand_in_contact"][:, 0] > 0] == 3
    )
    _check_admittance(log, scenario)


def test_camera_locates_contact_within_2cm():
    """With the Kinect-like camera and the self-filter (reduced to a short
    push to keep the test short): the located contact point is within 2 cm
    of the true one whenever the hand touches and a contact is located, and
    a contact is located most of the time (the first camera frame after
    the hand arrives may be missed: 30 Hz)."""
    _, scenario = load_scenario("contact_soft")
    scenario.duration = 0.9
    scenario.push = dataclasses.replace(scenario.push, t_end=0.8)
    log = _run(scenario)
    m = _metrics(log, scenario)
    assert m["contact_point_error_max_m"] < 0.02
    assert m["contact_located_fraction"] > 0.8


def test_observer_period_must_be_the_plant_step():
    _, scenario = load_scenario("contact_soft")
    scenario.observer = dataclasses.replace(scenario.observer, period=0.005)
    with pytest.raises(ConfigError, match="observer.period = 0.005"):
        scenario.validate()
