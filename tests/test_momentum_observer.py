"""Momentum observer: exact Cᵀq̇ against finite differences, the discrete
first-order response (analytic, and to a known push in simulation wired by
connect_momentum_observer), config and input errors, two simulators side by
side."""

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    ExternallyAppliedSpatialForce,
    MultibodyPlantConfig,
)
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import LogVectorOutput, MatrixGain

from closerange.systems.common.config import ConfigError, load_config
from closerange.systems.common.kinematics import UnsupportedJointError
from closerange.systems.contact.momentum_observer import (
    MomentumObserver,
    MomentumObserverConfig,
    connect_momentum_observer,
)
from tests.serial_arm_sdf import make_arm_plant, random_state, serial_arm_sdf

Q_HOLD = np.array([0.3, 0.6, -0.2, -0.9, 0.4, 0.7, 0.1])


def _mass_matrix(plant, context, q):
    plant.SetPositions(context, q)
    return plant.CalcMassMatrix(context)


def test_coriolis_transpose_is_kinetic_energy_gradient():
    """Independent reference: Cᵀq̇ = ∂T/∂q with T = ½ q̇ᵀ M(q) q̇ (from the
    Lagrange equations and Ṁ = C + Cᵀ), by central differences of M."""
    plant = make_arm_plant()
    observer = MomentumObserver(plant)
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(2)
    for _ in range(5):
        q, v = random_state(plant, rng)
        eps = 1e-6
        grad = np.zeros(len(q))
        for i in range(len(q)):
            dq = np.zeros(len(q))
            dq[i] = eps
            M_plus = _mass_matrix(plant, context, q + dq)
            M_minus = _mass_matrix(plant, context, q - dq)
            grad[i] = 0.5 * v @ (M_plus - M_minus) @ v / (2 * eps)
        # Central differences: truncation O(eps²·M''') ~ 1e-12, rounding
        # ~1e-16·|M|/eps ~ 1e-10; 1e-7 is a wide margin over both.
        np.testing.assert_allclose(
            observer._model_terms(None, q, v)[2], grad, atol=1e-7
        )


def test_static_step_response_is_exact_discrete_first_order():
    """Robot at rest (v = 0) balancing gravity and an external torque step:
    τ = g(q) − τ_ext from the update at t_on. Then r after the k-th update
    from t_on is (1 − (1 − hK)^k) τ_ext exactly (the discrete filter's
    analytic solution), and within 1 % after 5/K."""
    plant = make_arm_plant()
    period, gain, t_on = 0.005, 50.0, 0.05
    observer = MomentumObserver(
        plant, MomentumObserverConfig(period=period, gain=gain)
    )
    context = observer.CreateDefaultContext()
    pc = plant.CreateDefaultContext()
    plant.SetPositions(pc, Q_HOLD)
    g = -plant.CalcGravityGeneralizedForces(pc)
    tau_ext = np.array([3.0, -8.0, 2.0, 5.0, -1.0, 0.5, 0.2])
    observer.GetInputPort("position").FixValue(context, Q_HOLD)
    observer.GetInputPort("velocity").FixValue(context, np.zeros(7))
    observer.GetInputPort("torque").FixValue(context, g)
    simulator = Simulator(observer, context)
    simulator.AdvanceTo(t_on - period / 2)
    np.testing.assert_allclose(
        observer.GetOutputPort("residual").Eval(context), 0, atol=1e-10
    )
    observer.GetInputPort("torque").FixValue(context, g - tau_ext)
    hk = period * gain
    for k in [1, 2, 10, int(round(5 / hk))]:
        simulator.AdvanceTo(t_on + (k - 1) * period + period / 2)
        r = observer.GetOutputPort("residual").Eval(context)
        # Round-off only: the model terms are exactly g at rest.
        np.testing.assert_allclose(r, (1 - (1 - hk) ** k) * tau_ext, atol=1e-9)
    r = observer.GetOutputPort("residual").Eval(context)
    assert np.all(np.abs(r - tau_ext) <= 0.01 * np.abs(tau_ext))
    assert observer.GetOutputPort("contact_detected").Eval(context)[0] == 1


class _Push(LeafSystem):
    """A spatial force F at a point of a body from t_on on."""

    def __init__(self, body, p_BoBq_B, force_W, t_on):
        super().__init__()
        self._body, self._p, self._F, self._t_on = (
            body,
            p_BoBq_B,
            force_W,
            t_on,
        )
        self.DeclareAbstractOutputPort(
            "force",
            lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
            self.calc,
        )

    def calc(self, context, out):
        f = ExternallyAppliedSpatialForce()
        f.body_index = self._body.index()
        f.p_BoBq_B = self._p
        on = context.get_time() >= self._t_on - 1e-9
        f.F_Bq_W = SpatialForce(np.zeros(3), self._F * on)
        out.set_value([f])


class _ComputedTorqueHold(LeafSystem):
    """τ = M (K_p (q_hold − q) − K_d q̇) + C q̇ − τ_g, feedthrough."""

    def __init__(self, model, kp, kd):
        super().__init__()
        nv = model.num_velocities()
        self._model, self._kp, self._kd = model, kp, kd
        self._state = self.DeclareVectorInputPort("state", 2 * nv)
        self.DeclareVectorOutputPort("tau", nv, self.calc)
        self._ctx = model.CreateDefaultContext()

    def calc(self, context, out):
        x = self._state.Eval(context)
        nv = self._model.num_velocities()
        self._model.SetPositionsAndVelocities(self._ctx, x)
        M = self._model.CalcMassMatrix(self._ctx)
        bias = self._model.CalcBiasTerm(
            self._ctx
        ) - self._model.CalcGravityGeneralizedForces(self._ctx)
        out.SetFromVector(
            bias + M @ (self._kp * (Q_HOLD - x[:nv]) - self._kd * x[nv:])
        )


def _arm_with_reversed_actuators(plant):
    """The serial arm whose actuators are added in reverse joint order (so
    the actuation matrix B is a permutation, not I)."""
    # Effort 0: the parser adds no actuator of its own.
    sdf = serial_arm_sdf().replace(
        "<effort>200</effort>", "<effort>0</effort>"
    )
    Parser(plant).AddModelsFromString(sdf, "sdf")
    for i in range(7, 0, -1):
        plant.AddJointActuator(
            f"motor_{i}", plant.GetJointByName(f"arm_joint_{i}")
        )


@pytest.mark.parametrize(
    "time_step, sampled, reversed_actuators",
    [
        (0.005, True, False),
        (0.001, True, False),
        (0.001, False, False),
        (0.001, True, True),
    ],
)
def test_residual_is_first_order_filter_of_external_torque(
    time_step, sampled, reversed_actuators
):
    """Step of a known force at a point of link 5 on a discrete plant at
    ``time_step`` (with or without sampled output ports; actuators in joint
    order or reversed), wired by connect_momentum_observer: r equals the
    discrete first-order filter r_k = (1−hK) r_{k−1} + hK τ_ext,k of the
    true τ_ext = J_cᵀ(q) F and is within 1 % of the step after 5/K_I."""
    gain, t_on = 40.0, 0.1
    force_W = np.array([10.0, -20.0, 15.0])
    p_BoBq_B = np.array([0.06, 0.0, 0.1])
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(
        MultibodyPlantConfig(
            time_step=time_step, use_sampled_output_ports=sampled
        ),
        builder,
    )
    if reversed_actuators:
        _arm_with_reversed_actuators(plant)
    else:
        Parser(plant).AddModelsFromString(serial_arm_sdf(), "sdf")
    plant.Finalize()
    model = make_arm_plant()
    body = plant.GetBodyByName("arm_link_5")
    # A stiff computed-torque hold (ω = 50 rad/s, critically damped), so the
    # arm barely moves and τ_ext stays nearly constant after the step.
    controller = builder.AddSystem(_ComputedTorqueHold(model, 2500.0, 100.0))
    push = builder.AddSystem(_Push(body, p_BoBq_B, force_W, t_on))
    observer = builder.AddSystem(
        MomentumObserver(
            model, MomentumObserverConfig(period=time_step, gain=gain)
        )
    )
    builder.Connect(plant.get_state_output_port(), controller.get_input_port())
    # Generalized torque τ to actuation u: u = Bᵀ τ (B a permutation).
    to_actuation = builder.AddSystem(MatrixGain(plant.MakeActuationMatrix().T))
    builder.Connect(
        controller.get_output_port(), to_actuation.get_input_port()
    )
    builder.Connect(
        to_actuation.get_output_port(), plant.get_actuation_input_port()
    )
    builder.Connect(
        push.get_output_port(), plant.get_applied_spatial_force_input_port()
    )
    connect_momentum_observer(
        builder, plant, observer, plant.GetModelInstanceByName("arm")
    )
    r_log = LogVectorOutput(
        observer.GetOutputPort("residual"), builder, time_step
    )
    x_log = LogVectorOutput(plant.get_state_output_port(), builder, time_step)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant.SetPositions(plant.GetMyContextFromRoot(context), Q_HOLD)
    simulator = Simulator(diagram, context)
    simulator.AdvanceTo(t_on + 5.0 / gain + 0.05)
    r = r_log.FindLog(context).data().T
    t = r_log.FindLog(context).sample_times()
    x = x_log.FindLog(context).data().T
    pc = plant.CreateDefaultContext()
    tau_ext = np.zeros_like(r)
    for k, xk in enumerate(x):
        plant.SetPositionsAndVelocities(pc, xk)
        J = plant.CalcJacobianTranslationalVelocity(
            pc,
            JacobianWrtVariable.kV,
            body.body_frame(),
            p_BoBq_B,
            plant.world_frame(),
            plant.world_frame(),
        )
        # A sample at t_k is published before the events at t_k: it holds
        # the state after the step at t_(k-1), in which the force of
        # t_(k-1) acted, and the residual of the update that saw it.
        on = t[k] - time_step >= t_on - 1e-9
        tau_ext[k] = J.T @ force_W if on else 0.0
    before = t < t_on + time_step - 1e-9
    assert np.max(np.abs(r[before])) < 1e-6
    step = np.abs(tau_ext[-1]).max()
    hk = time_step * gain
    ref = np.zeros_like(r)
    for k in range(1, len(t)):
        ref[k] = (1 - hk) * ref[k - 1] + hk * tau_ext[k]
    if not sampled:
        # The plant's step is then a discrete update beside the
        # observer's: a sample holds the observer's residual of the
        # state one sample older than the state it holds.
        ref = np.vstack([np.zeros((1, 7)), ref[:-1]])
    # The plant's first-order scheme (implicit in v) and the observer's
    # trapezoid differ by O(h² |d γ/dt|) per step; the motion here is small:
    # 0.5 % of the step bounds it (measured ~0.1 %).
    np.testing.assert_allclose(r, ref, atol=0.005 * step)
    settled = t >= t_on + time_step + 5.0 / gain
    err = np.abs(r[settled] - tau_ext[settled]).max()
    assert err < 0.01 * step, (err, step)


def test_config_rejects_bad_values():
    with pytest.raises(ConfigError, match="gain"):
        load_config(MomentumObserverConfig, data="{period: 0.005, gain: 300}")
    with pytest.raises(ConfigError, match="nonsense"):
        load_config(MomentumObserverConfig, data="{nonsense: 1}")
    with pytest.raises(ConfigError, match="integration = 'rk4'"):
        load_config(MomentumObserverConfig, data="{integration: rk4}")


def test_constructor_validates_the_config():
    plant = make_arm_plant()
    with pytest.raises(ConfigError, match="integration = 'rk4'"):
        MomentumObserver(plant, MomentumObserverConfig(integration="rk4"))
    with pytest.raises(ConfigError, match="gains"):
        MomentumObserver(plant, MomentumObserverConfig(gains=[10.0, 20.0]))
    with pytest.raises(ConfigError, match="period = -0.001"):
        MomentumObserver(plant, MomentumObserverConfig(period=-0.001))


def test_unsupported_joint_is_named():
    sdf = serial_arm_sdf().replace(
        '<joint name="arm_joint_3" type="revolute">',
        '<joint name="arm_joint_3" type="ball">',
    )
    from pydrake.multibody.plant import MultibodyPlant

    plant = MultibodyPlant(0.0)
    Parser(plant).AddModelsFromString(sdf, "sdf")
    plant.Finalize()
    with pytest.raises(UnsupportedJointError, match="arm_joint_3"):
        MomentumObserver(plant)


def test_period_must_be_the_plant_step():
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(), builder)
    Parser(plant).AddModelsFromString(serial_arm_sdf(), "sdf")
    plant.Finalize()
    observer = builder.AddSystem(
        MomentumObserver(
            make_arm_plant(), MomentumObserverConfig(period=0.005)
        )
    )
    with pytest.raises(ConfigError, match="period = 0.005.*0.001"):
        connect_momentum_observer(
            builder, plant, observer, plant.GetModelInstanceByName("arm")
        )


def test_nan_input_holds_state_and_flags_contact():
    plant = make_arm_plant()
    observer = MomentumObserver(plant)
    context = observer.CreateDefaultContext()
    nv = plant.num_velocities()
    observer.GetInputPort("position").FixValue(context, np.zeros(nv))
    observer.GetInputPort("velocity").FixValue(context, np.zeros(nv))
    observer.GetInputPort("torque").FixValue(context, np.zeros(nv))
    simulator = Simulator(observer, context)
    simulator.AdvanceTo(0.02)
    assert observer.GetOutputPort("valid").Eval(context)[0] == 1.0
    before = context.get_discrete_state_vector().CopyToVector()
    q = np.zeros(nv)
    q[2] = np.nan
    observer.GetInputPort("position").FixValue(context, q)
    simulator.AdvanceTo(0.04)
    assert observer.GetOutputPort("valid").Eval(context)[0] == 0.0
    assert observer.GetOutputPort("contact_detected").Eval(context)[0] == 1.0
    after = context.get_discrete_state_vector().CopyToVector()
    np.testing.assert_array_equal(after[:-1], before[:-1])


def test_model_context_parameters_are_used():
    """Masses set in model_context (not the defaults) enter M and g: the
    observer's terms equal those of a plant built with those masses."""
    plant = make_arm_plant()
    scale = [1.05, 0.95, 1.05, 0.95, 1.05, 0.95, 1.05]
    scaled = MomentumObserver(make_arm_plant(mass_scale=scale))
    model_context = plant.CreateDefaultContext()
    for i, s in enumerate(scale, start=1):
        body = plant.GetBodyByName(f"arm_link_{i}")
        body.SetMass(model_context, body.default_mass() * s)
    observer = MomentumObserver(plant, model_context=model_context)
    q, v = random_state(plant, np.random.default_rng(5))
    for a, b in zip(
        observer._model_terms(None, q, v), scaled._model_terms(None, q, v)
    ):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


def _observer_simulator(observer, seed):
    """The observer driven by seeded random inputs (fixed between the
    AdvanceTo calls)."""
    context = observer.CreateDefaultContext()
    simulator = Simulator(observer, context)
    return simulator, np.random.default_rng(seed)


def _advance(observer, simulator, rng, t):
    context = simulator.get_mutable_context()
    for name in ("position", "velocity", "torque"):
        observer.GetInputPort(name).FixValue(context, rng.uniform(-1, 1, 7))
    simulator.AdvanceTo(t)
    return observer.GetOutputPort("residual").Eval(context).copy()


def test_two_simulators_side_by_side_equal_one_alone():
    """State lives in the context: interleaving two simulators of one
    system gives each the residuals it gets alone."""
    observer = MomentumObserver(make_arm_plant())
    times = np.arange(1, 11) * 0.0105
    alone = []
    simulator, rng = _observer_simulator(observer, 1)
    for t in times:
        alone.append(_advance(observer, simulator, rng, t))
    a, rng_a = _observer_simulator(observer, 1)
    b, rng_b = _observer_simulator(observer, 2)
    together = []
    for t in times:
        together.append(_advance(observer, a, rng_a, t))
        _advance(observer, b, rng_b, t)
    np.testing.assert_array_equal(np.array(together), np.array(alone))
    assert np.abs(np.array(alone)).max() > 0.1  # it did compute something
