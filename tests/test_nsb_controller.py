"""NSB controller: weighted pseudo-inverse vs a KKT solve, the weighting
functions (5.10)-(5.12), the task algebra of (5.8) and closed-loop
convergence of the path task against the analytic exponential."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, Integrator

from closerange.systems.common.config import ConfigError, load_config
from closerange.systems.proximity.nsb_controller import (
    NsbController,
    NsbControllerConfig,
    closest_obstacle_distance,
    weighting,
)
from tests.reference.nsb_reference import (
    nsb_velocity,
    weighted_pseudo_inverse,
)
from tests.test_protective_buffer import small_mobile_manipulator

JOINTS = ["jx", "jy", "jyaw", "j1", "j2"]


def _config(**overrides):
    values = dict(
        joints=JOINTS, task_frame="l2", p_EQ=[0.3, 0, 0], damping=0.0
    )
    values.update(overrides)
    return NsbControllerConfig(**values)


@pytest.mark.parametrize("seed", range(5))
def test_weighted_pseudo_inverse_solves_the_weighted_least_norm_problem(seed):
    # Reference: min 1/2 qd^T W^-1 qd s.t. J qd = b, by its KKT system.
    rng = np.random.default_rng(seed)
    J = rng.normal(size=(3, 8))
    w = rng.uniform(0.1, 10, 8)
    b = rng.normal(size=3)
    kkt = np.block([[np.diag(1 / w), J.T], [J, np.zeros((3, 3))]])
    reference = np.linalg.solve(kkt, np.concatenate([np.zeros(8), b]))[:8]
    qd = weighted_pseudo_inverse(J, w) @ b
    np.testing.assert_allclose(qd, reference, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(J @ qd, b, atol=1e-12)


def test_arm_is_favoured_over_the_base_by_its_weight():
    # Two identical columns (a base joint and an arm joint that move the task
    # point the same way): the split of the motion follows the weights.
    J = np.array([[1.0, 1.0]])
    qd = weighted_pseudo_inverse(J, np.array([0.1, 1.0])) @ np.array([1.0])
    assert qd[1] == pytest.approx(10 * qd[0])


def _weights(d, config):
    return np.array([weighting(x, config) for x in d])


def test_weighting_functions():
    f, K, delta = 0.2, 50.0, 0.1
    d = np.linspace(0, 0.5, 501)
    switch = _weights(d, _config(lambda_type="switch", activation_distance=f))
    np.testing.assert_array_equal(switch, (d <= f).astype(float))
    sig = _weights(
        d,
        _config(lambda_type="sigmoid", activation_distance=f, sigmoid_slope=K),
    )
    np.testing.assert_allclose(
        sig, np.arctan(-K * (d - f)) / np.pi + 0.5, rtol=0, atol=1e-15
    )  # (5.11)
    ramp = _weights(
        d, _config(lambda_type="ramp", activation_distance=f, ramp_width=delta)
    )
    grey = np.abs(d - f) < delta / 2
    np.testing.assert_allclose(
        ramp[grey], 0.5 - (d[grey] - f) / delta, atol=1e-15
    )  # (5.12)
    for lam in (sig, ramp):
        assert np.all(np.diff(lam) <= 0) and np.all((0 <= lam) & (lam <= 1))
    assert weighting(f, _config(activation_distance=f)) == pytest.approx(0.5)
    # Sigmoid slope at f: -K/pi (derivative of arctan(-K(d-f))/pi).
    h = 1e-7
    c = _config(activation_distance=f, sigmoid_slope=K)
    slope = (weighting(f + h, c) - weighting(f - h, c)) / (2 * h)
    assert slope == pytest.approx(-K / np.pi, rel=1e-6)
    # Ramp: 1 below f - delta/2, 0 above f + delta/2, continuous, slope
    # -1/delta in the grey zone.
    assert np.all(ramp[d <= f - delta / 2] == 1)
    assert np.all(ramp[d >= f + delta / 2] == 0)
    assert np.max(np.abs(np.diff(ramp))) <= (d[1] - d[0]) / delta + 1e-12


@pytest.mark.parametrize("seed", range(4))
def test_combination_realises_the_energy_task_and_protects_it(seed):
    rng = np.random.default_rng(seed)
    J_g = rng.normal(size=(3, 8))
    J_o = rng.normal(size=8)
    w = rng.uniform(0.2, 2, 8)
    e, xdot_d = rng.normal(size=3), rng.normal(size=3)
    sigma, gamma_o = 0.01, 3.0
    # lam = 1: sigma-dot = J_o qd equals the CLIK target gamma_o (0 - sigma)
    # exactly (the path task only acts in J_o's null space).
    qd, qd_g, qd_o = nsb_velocity(
        J_g, e, xdot_d, w, J_o, sigma, 1.0, 2.0, gamma_o, 0.0
    )
    assert J_o @ qd == pytest.approx(-gamma_o * sigma, rel=1e-10)
    # lam = 0: pure path task, J_g qd = xdot_d + gamma_g e.
    qd0, _, _ = nsb_velocity(
        J_g, e, xdot_d, w, J_o, sigma, 0.0, 2.0, gamma_o, 0.0
    )
    np.testing.assert_allclose(J_g @ qd0, xdot_d + 2.0 * e, atol=1e-10)
    # Intermediate lam: the convex combination of the two, linearly.
    qd_half, _, _ = nsb_velocity(
        J_g, e, xdot_d, w, J_o, sigma, 0.3, 2.0, gamma_o, 0.0
    )
    np.testing.assert_allclose(qd_half, 0.7 * qd0 + 0.3 * qd, atol=1e-12)
    # No spring touched: J_o = 0 -> the path task alone, whatever lam.
    qd_free, _, _ = nsb_velocity(
        J_g, e, xdot_d, w, np.zeros(8), 0.0, 1.0, 2.0, gamma_o, 0.0
    )
    np.testing.assert_allclose(qd_free, qd0, atol=1e-12)


def _closed_loop(config, x_d, q0, duration):
    plant = small_mobile_manipulator()
    builder = DiagramBuilder()
    controller = builder.AddSystem(NsbController(plant, config, 2))
    integrator = builder.AddSystem(Integrator(plant.num_positions()))
    integrator.set_name("q")
    builder.Connect(
        controller.GetOutputPort("qdot"), integrator.get_input_port()
    )
    builder.Connect(
        integrator.get_output_port(), controller.GetInputPort("positions")
    )
    for name, value in [
        ("x_d", x_d),
        ("xdot_d", np.zeros(3)),
        ("sigma", [0.0]),
        ("J_o", np.zeros(5)),
        ("distance", [1.0, 1.0]),
    ]:
        source = builder.AddSystem(
            ConstantVectorSource(np.asarray(value, float))
        )
        builder.Connect(
            source.get_output_port(), controller.GetInputPort(name)
        )
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    integrator.set_integral_value(
        integrator.GetMyMutableContextFromRoot(context), q0
    )
    simulator.get_mutable_integrator().set_target_accuracy(1e-8)
    simulator.AdvanceTo(duration)
    controller_context = controller.GetMyContextFromRoot(context)
    return (
        controller.GetOutputPort("ee_error").Eval(controller_context),
        controller,
        controller_context,
    )


def test_path_task_converges_exponentially_with_rate_gamma_g():
    # With xdot_d = 0, no damping and no saturation, (5.4) gives
    # e-dot = -gamma_g e exactly: |e(t)| = |e(0)| exp(-gamma_g t).
    # The velocity limits of these test joints are infinite.
    q0 = np.array([0.0, 0.0, 0.2, 0.4, -0.8])
    gamma = 1.5
    config = _config(gamma_g=gamma)
    e0, _, _ = _closed_loop(config, [0.0, 0.0, 0.0], q0, 1e-9)
    x0 = -e0  # the start position (x_d = 0)
    x_d = x0 + np.array([0.05, -0.04, 0.03])
    e_t, controller, cc = _closed_loop(config, x_d, q0, 1.0)
    # Integrator accuracy 1e-8 -> 1e-6 relative on the norm is generous.
    assert np.linalg.norm(e_t) == pytest.approx(
        np.linalg.norm([0.05, -0.04, 0.03]) * np.exp(-gamma), rel=1e-4
    )
    assert controller.GetOutputPort("lambda").Eval(cc)[0] == pytest.approx(
        np.arctan(-40 * (1.0 - 0.25)) / np.pi + 0.5
    )


def test_avoidance_disabled_means_lambda_zero():
    _, controller, cc = _closed_loop(
        _config(avoidance_enabled=False, activation_distance=2.0),
        [0.5, 0, 0.3],
        np.zeros(5),
        1e-3,
    )
    assert controller.GetOutputPort("lambda").Eval(cc)[0] == 0.0
    assert controller.GetOutputPort("d_min").Eval(cc)[0] == 1.0


def test_config_errors_name_the_field():
    plant = small_mobile_manipulator()
    with pytest.raises(ConfigError, match="nope"):
        NsbController(plant, _config(joints=["jx", "nope"]), 2)
    with pytest.raises(ConfigError, match="task_frame"):
        NsbController(plant, _config(task_frame="missing"), 2)
    with pytest.raises(ConfigError, match="lambda_type"):
        load_config(
            NsbControllerConfig,
            data="""
joints: [jx]
task_frame: l2
lambda_type: smooth
""",
        )
    with pytest.raises(ConfigError, match="joint_weights"):
        load_config(
            NsbControllerConfig,
            data="""
joints: [jx, jy]
task_frame: l2
joint_weights: [1.0]
""",
        )


def test_idle_sensors_are_left_out_of_the_closest_distance():
    # Sensors 0, 1: 0.8 m range; 2: 0.3 m. Sensor 2 idles at ~0.3 m (max
    # range, ADC noise) and must not be "the closest obstacle" (0.95:
    # the default no_obstacle_fraction).
    threshold = 0.95 * np.array([0.8, 0.8, 0.3])
    assert (
        closest_obstacle_distance([0.45, 0.79, 0.299], threshold, 0.8) == 0.45
    )
    assert (
        closest_obstacle_distance([0.78, 0.79, 0.28], threshold, 0.8) == 0.28
    )  # sees something at 0.28
    assert closest_obstacle_distance([0.79, 0.8, 0.3], threshold, 0.8) == 0.8
    assert closest_obstacle_distance([0.79, 0.8, 0.3]) == 0.3  # plain (5.9)


@pytest.mark.parametrize("seed", range(4))
def test_numba_command_equals_the_reference_composition(seed):
    from closerange.systems.proximity.nsb_controller import nsb_command

    rng = np.random.default_rng(seed)
    J_g, J_o = rng.normal(size=(3, 8)), rng.normal(size=8)
    w = rng.uniform(0.2, 2, 8)
    e, xdot_d = rng.normal(size=3), rng.normal(size=3)
    inf = np.full(8, np.inf)
    for lam in (0.0, 0.4, 1.0):
        reference, _, _ = nsb_velocity(
            J_g, e, xdot_d, w, J_o, 0.02, lam, 2.0, 3.0, 1e-3
        )
        qdot, saturated, frozen = nsb_command(
            J_g,
            e,
            xdot_d,
            w,
            J_o,
            0.02,
            lam,
            2.0,
            3.0,
            1e-3,
            np.zeros(8),
            -inf,
            inf,
            inf,
        )
        np.testing.assert_allclose(qdot, reference, rtol=1e-10, atol=1e-12)
        assert saturated == 0.0 and frozen == 0.0


def test_joint_at_its_limit_is_frozen_and_the_others_take_over():
    from closerange.systems.proximity.nsb_controller import nsb_command

    rng = np.random.default_rng(7)
    J_g = rng.normal(size=(3, 8))
    w, e, xdot_d = np.ones(8), rng.normal(size=3), np.zeros(3)
    inf = np.full(8, np.inf)
    free, _, _ = nsb_command(
        J_g,
        e,
        xdot_d,
        w,
        np.zeros(8),
        0.0,
        0.0,
        1.0,
        1.0,
        0.0,
        np.zeros(8),
        -inf,
        inf,
        inf,
    )
    # Put joint 2 at the limit it is driven towards.
    upper, lower = inf.copy(), -inf.copy()
    if free[2] > 0:
        upper[2] = 0.0
    else:
        lower[2] = 0.0
    qdot, _, frozen = nsb_command(
        J_g,
        e,
        xdot_d,
        w,
        np.zeros(8),
        0.0,
        0.0,
        1.0,
        1.0,
        0.0,
        np.zeros(8),
        lower,
        upper,
        inf,
    )
    assert frozen == 1.0 and qdot[2] == 0.0
    # The task is still realised exactly by the 7 remaining joints.
    np.testing.assert_allclose(J_g @ qdot, e, atol=1e-10)
    # Equals the least-weighted-norm solution without that joint.
    w_without = w.copy()
    w_without[2] = 0.0
    np.testing.assert_allclose(
        qdot, weighted_pseudo_inverse(J_g, w_without) @ e, atol=1e-10
    )


def test_velocity_limits_scale_the_whole_command():
    from closerange.systems.proximity.nsb_controller import nsb_command

    rng = np.random.default_rng(3)
    J_g, e = rng.normal(size=(3, 8)), 10 * rng.normal(size=3)
    inf = np.full(8, np.inf)
    limits = np.full(8, 0.1)
    free, _, _ = nsb_command(
        J_g,
        e,
        np.zeros(3),
        np.ones(8),
        np.zeros(8),
        0.0,
        0.0,
        1.0,
        1.0,
        0.0,
        np.zeros(8),
        -inf,
        inf,
        inf,
    )
    qdot, saturated, _ = nsb_command(
        J_g,
        e,
        np.zeros(3),
        np.ones(8),
        np.zeros(8),
        0.0,
        0.0,
        1.0,
        1.0,
        0.0,
        np.zeros(8),
        -inf,
        inf,
        limits,
    )
    assert saturated == 1.0
    assert np.max(np.abs(qdot)) == pytest.approx(0.1)
    np.testing.assert_allclose(
        qdot / np.linalg.norm(qdot), free / np.linalg.norm(free), atol=1e-12
    )
