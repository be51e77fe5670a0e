"""Admittance controller: the contact point follows the analytic
mass-spring-damper response to a constant force, returns after release, and
joint speeds are limited."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from closerange.systems.common.config import ConfigError, load_config
from closerange.systems.contact.admittance_controller import (
    AdmittanceController,
    AdmittanceControllerConfig,
)
from closerange.systems.contact.contact_force_estimator import ContactLocation
from tests.serial_arm_sdf import make_arm_plant

Q = np.array([0.3, 0.6, -0.2, -0.9, 0.4, 0.7, 0.1])
P_BC = np.array([0.06, 0.0, 0.1])


def _setup(config, force):
    plant = make_arm_plant()
    controller = AdmittanceController(plant, config)
    context = controller.CreateDefaultContext()
    body = plant.GetBodyByName("arm_link_6")
    controller.GetInputPort("position").FixValue(context, Q)
    controller.GetInputPort("force_estimate_W").FixValue(context, force)
    controller.GetInputPort("contact_detected").FixValue(context, [1.0])
    controller.GetInputPort("contact_locations").FixValue(
        context, [ContactLocation(body.index(), P_BC)]
    )
    return plant, controller, context, body


def _p_WC(plant, body, q):
    c = plant.CreateDefaultContext()
    plant.SetPositions(c, q)
    return plant.CalcPointsPositions(
        c, body.body_frame(), P_BC, plant.world_frame()
    ).ravel()


def _spring_response(config, F, t):
    """Continuous step response of M ë + D ė + K e = F from rest (overdamped
    here): e(t) = F/K (1 − (λ2 e^{λ1 t} − λ1 e^{λ2 t})/(λ2 − λ1))."""
    M, D, K = config.mass, config.damping, config.stiffness
    l1, l2 = np.roots([M, D, K])
    shape = 1 - (l2 * np.exp(l1 * t) - l1 * np.exp(l2 * t)) / (l2 - l1)
    return np.outer(np.real(shape), F / K)


@pytest.mark.parametrize("preset", ["soft", "stiff"])
def test_contact_point_follows_admittance_and_returns(preset):
    config = getattr(AdmittanceControllerConfig, preset)()
    F = np.array([6.0, -3.0, 4.0])
    plant, controller, context, body = _setup(config, F)
    simulator = Simulator(controller, context)
    p0 = _p_WC(plant, body, Q)
    times = np.arange(1, 61) * 0.01
    errors, displacement = [], []
    for t in times:
        simulator.AdvanceTo(t + 1e-4)
        q_ref = controller.GetOutputPort("desired_state").Eval(context)[:7]
        errors.append(_p_WC(plant, body, q_ref) - p0)
        displacement.append(
            controller.GetOutputPort("contact_displacement_W").Eval(context)
        )
    errors, displacement = np.array(errors), np.array(displacement)
    scale = np.linalg.norm(F / config.stiffness)
    # (1) The admittance state is the semi-implicit Euler recursion of
    # M ë + D ė + K e = F, written here as a matrix power (independent code).
    h, M, D, K = config.period, config.mass, config.damping, config.stiffness
    A = np.array(
        [[1 - h * h * K / M, h * (1 - h * D / M)], [-h * K / M, 1 - h * D / M]]
    )
    b = np.array([h * h / M, h / M])
    for t, e in zip(times, displacement):
        # Updates at 0 (latch and first step), h, …, k h: k + 1 steps.
        k = int(round(t / h)) + 1
        x = np.zeros(2)
        for _ in range(k):
            x = A @ x + b
        np.testing.assert_allclose(e, x[0] * F, atol=1e-12)
    # (2) The continuous response (k + 1 steps ≈ time t + h), to the
    # discretisation error: ωh = 0.035
    # (soft) gives ~2 %, ωh = 0.19 (stiff) ~15 % of F/K.
    reference = _spring_response(config, F, times + config.period)
    tolerance = {"soft": 0.03, "stiff": 0.2}[preset]
    assert (
        np.max(np.linalg.norm(displacement - reference, axis=1))
        < tolerance * scale
    )
    # (3) The robot's contact point (kinematics of q_ref) follows e: the
    # CLIK feedforward J⁺ė is exact to first order; the second-order term
    # ½ h² q̇ᵀ∂J/∂q q̇ per step, removed by the feedback with lag 1/k_clik,
    # stays below 2 % (soft) and 6 % (stiff, 4x faster) of F/K.
    tolerance = {"soft": 0.02, "stiff": 0.06}[preset]
    assert (
        np.max(np.linalg.norm(errors - displacement, axis=1))
        < tolerance * scale
    )
    # Final value F/K within 1 % once settled (soft: 5 time constants of
    # the slow pole λ1 = −2.7 1/s are 1.9 s, so go on to 4 s).
    simulator.AdvanceTo(4.0)
    q_ref = controller.GetOutputPort("desired_state").Eval(context)[:7]
    np.testing.assert_allclose(
        _p_WC(plant, body, q_ref) - p0, F / config.stiffness, atol=0.01 * scale
    )
    # Release: the contact point returns to its start.
    controller.GetInputPort("contact_detected").FixValue(context, [0.0])
    simulator.AdvanceTo(10.0)
    q_ref = controller.GetOutputPort("desired_state").Eval(context)[:7]
    # The latch is released (and q_ref frozen) once ‖e‖ < release_distance;
    # the CLIK has then not quite caught up either: 2 × release_distance.
    assert (
        np.linalg.norm(_p_WC(plant, body, q_ref) - p0)
        < 0.01 * scale + 2 * config.release_distance
    )
    assert controller.GetOutputPort("saturated").Eval(context)[0] == 0


def test_joint_speed_limit():
    config = AdmittanceControllerConfig(max_joint_speed=0.2)
    plant, controller, context, body = _setup(config, np.array([0, 0, 80.0]))
    simulator = Simulator(controller, context)
    saturated = False
    for t in np.arange(1, 40) * 0.005:
        simulator.AdvanceTo(t + 1e-4)
        qdot = controller.GetOutputPort("desired_state").Eval(context)[7:]
        assert np.max(np.abs(qdot)) <= 0.2 + 1e-12
        saturated |= (
            controller.GetOutputPort("saturated").Eval(context)[0] == 1
        )
    assert saturated


def test_no_detection_no_motion():
    config = AdmittanceControllerConfig.soft()
    plant, controller, context, body = _setup(config, np.array([20.0, 0, 0]))
    controller.GetInputPort("contact_detected").FixValue(context, [0.0])
    Simulator(controller, context).AdvanceTo(1.0)
    np.testing.assert_array_equal(
        controller.GetOutputPort("desired_state").Eval(context),
        np.concatenate([Q, np.zeros(7)]),
    )


def test_config_validation():
    with pytest.raises(ConfigError, match="stiffness"):
        load_config(
            AdmittanceControllerConfig, data="{mass: 0.1, stiffness: 100000}"
        )
    with pytest.raises(ConfigError, match="mass"):
        load_config(AdmittanceControllerConfig, data="{mass: 0}")


def test_constructor_validates_the_config():
    plant = make_arm_plant()
    with pytest.raises(ConfigError, match="mass = 0"):
        AdmittanceController(plant, AdmittanceControllerConfig(mass=0.0))
    with pytest.raises(ConfigError, match="clik_gain = 500"):
        AdmittanceController(plant, AdmittanceControllerConfig(clik_gain=500))


def _run(controller, context, times):
    simulator = Simulator(controller, context)
    out = []
    for t in times:
        simulator.AdvanceTo(t)
        out.append(
            controller.GetOutputPort("desired_state").Eval(context).copy()
        )
    return simulator, out


def test_two_simulators_side_by_side_equal_one_alone():
    """State lives in the context: two pushes (different forces) stepped
    in turn each give the references they give alone."""
    config = AdmittanceControllerConfig.soft()
    plant, controller, context_a, body = _setup(config, np.array([6.0, 0, 0]))
    context_b = controller.CreateDefaultContext()
    context_b.SetTimeStateAndParametersFrom(context_a)
    for port in ("position", "contact_detected", "contact_locations"):
        controller.GetInputPort(port).FixValue(
            context_b,
            controller.GetInputPort(port).Eval(context_a),
        )
    controller.GetInputPort("force_estimate_W").FixValue(
        context_b, np.array([0.0, -4.0, 9.0])
    )
    times = np.arange(1, 21) * 0.0125
    alone_a = _run(controller, context_a.Clone(), times)[1]
    alone_b = _run(controller, context_b.Clone(), times)[1]
    sim_a = Simulator(controller, context_a)
    sim_b = Simulator(controller, context_b)
    for k, t in enumerate(times):
        sim_a.AdvanceTo(t)
        sim_b.AdvanceTo(t)
        for context, alone in ((context_a, alone_a), (context_b, alone_b)):
            np.testing.assert_array_equal(
                controller.GetOutputPort("desired_state").Eval(context),
                alone[k],
            )
    assert not np.allclose(alone_a[-1], alone_b[-1])
