"""The momentum observer and force estimator on a robot no one here wrote
(Drake's KUKA iiwa 14, rotor inertia and joint damping included), simulated
with Drake's default MultibodyPlantConfig (discrete, 1 ms, sampled output
ports), under a time-varying controller (PD + gravity compensation tracking
a sinusoid), pushed on link 4 by a force of known profile: the ground truth
is τ_ext = J_cᵀ(q) F from the simulated state.

* The residual is within 1 % (of the peak |τ_ext|) of the observer's own
  discrete first-order response to the true τ_ext, and the force estimate
  within 5 % of F where J_c is well conditioned.
* The old wiring (the controller's command read one sample late, which is
  what the observer did before it read the applied actuation) is off by
  h·∂τ/∂t = h·(K_p q̇_d + K_d q̈_d), as predicted, and fails the 1 % bound.
"""

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    ExternallyAppliedSpatialForce,
    MultibodyPlant,
    MultibodyPlantConfig,
)
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import (
    ConstantValueSource,
    Demultiplexer,
    LogVectorOutput,
    ZeroOrderHold,
)

from closerange.systems.common.sinusoid_reference import SinusoidReference
from closerange.systems.contact.contact_force_estimator import (
    ContactForceEstimator,
    ContactLocation,
)
from closerange.systems.contact.momentum_observer import (
    MomentumObserver,
    MomentumObserverConfig,
    connect_momentum_observer,
)
from tests.fixtures.third_party_robots import (
    IIWA_PRIMITIVE_URDF,
    drake_models_parser,
)

GAIN = 50.0  # K_I [1/s]
KP, KD = 800.0, 100.0  # [N m/rad], [N m s/rad]
Q0 = np.array([0.2, 0.5, -0.3, -1.2, 0.4, 0.9, 0.0])
AMPLITUDES = np.array([0.35, 0.25, 0.3, 0.3, 0.35, 0.3, 0.4])  # [rad]
FREQUENCIES = np.array([0.35, 0.3, 0.4, 0.33, 0.45, 0.38, 0.5])  # [Hz]
PHASES = np.array([0, 50, 100, 150, 200, 250, 300])  # [°]
FORCE_W = np.array([25.0, -25.0, 20.0])  # [N]
P_BC = np.array([0.092, 0.12, 0.025])  # on link 4's cylinder (r 9.2 cm)
T_ON, T_OFF, RAMP = 1.5, 3.0, 0.1  # push profile [s]
DURATION = 3.4


def push_scale(t):
    """Raised-cosine ramps up from T_ON and down to T_OFF."""
    if t <= T_ON or t >= T_OFF:
        return 0.0
    rise = min(t - T_ON, T_OFF - t) / RAMP
    return 1.0 if rise >= 1 else 0.5 - 0.5 * np.cos(np.pi * rise)


def iiwa(plant):
    (instance,) = drake_models_parser(plant).AddModels(url=IIWA_PRIMITIVE_URDF)
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base"))
    return instance


class PdTracking(LeafSystem):
    """τ = K_p (q_d − q) + K_d (q̇_d − q̇) − τ_g(q) (feedthrough)."""

    def __init__(self, model):
        super().__init__()
        nv = model.num_velocities()
        self._model = model
        self._context = model.CreateDefaultContext()
        self._state = self.DeclareVectorInputPort("state", 2 * nv)
        self._desired = self.DeclareVectorInputPort("desired_state", 2 * nv)
        self.DeclareVectorOutputPort("torque", nv, self.CalcTorque)

    def CalcTorque(self, context, output):
        x = self._state.Eval(context)
        x_d = self._desired.Eval(context)
        nv = self._model.num_velocities()
        self._model.SetPositions(self._context, x[:nv])
        g = -self._model.CalcGravityGeneralizedForces(self._context)
        output.SetFromVector(
            KP * (x_d[:nv] - x[:nv]) + KD * (x_d[nv:] - x[nv:]) + g
        )


class Push(LeafSystem):
    """F(t) = push_scale(t) FORCE_W at P_BC on the body."""

    def __init__(self, body_index):
        super().__init__()
        self._body_index = body_index
        self.DeclareAbstractOutputPort(
            "force",
            lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
            self.CalcForce,
            prerequisites_of_calc={self.time_ticket()},
        )

    def CalcForce(self, context, output):
        force = ExternallyAppliedSpatialForce()
        force.body_index = self._body_index
        force.p_BoBq_B = P_BC
        force.F_Bq_W = SpatialForce(
            np.zeros(3), push_scale(context.get_time()) * FORCE_W
        )
        output.set_value([force])


def simulate(old_wiring=False, push=True):
    """Runs the scene; returns the log dict (t, r, x, F̂) sampled at 1 ms
    and the observer's model plant."""
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(), builder)
    robot = iiwa(plant)
    plant.Finalize()
    model = MultibodyPlant(0.0)
    iiwa(model)
    model.Finalize()
    h = plant.time_step()
    reference = builder.AddSystem(
        SinusoidReference(Q0, AMPLITUDES, FREQUENCIES, PHASES, ramp_time=0.5)
    )
    controller = builder.AddSystem(PdTracking(model))
    builder.Connect(
        plant.get_state_output_port(robot), controller.GetInputPort("state")
    )
    builder.Connect(
        reference.GetOutputPort("desired_state"),
        controller.GetInputPort("desired_state"),
    )
    builder.Connect(
        controller.GetOutputPort("torque"),
        plant.get_actuation_input_port(robot),
    )
    link = plant.GetBodyByName("iiwa_link_4")
    if push:
        pusher = builder.AddSystem(Push(link.index()))
        builder.Connect(
            pusher.get_output_port(),
            plant.get_applied_spatial_force_input_port(),
        )
    observer = builder.AddSystem(
        MomentumObserver(model, MomentumObserverConfig(period=h, gain=GAIN))
    )
    if old_wiring:
        # The observer as it was: the controller's command read at each
        # update and integrated over the next period, i.e. read one sample
        # late (a zero-order hold read at its own sample time).
        state = builder.AddSystem(Demultiplexer([7, 7]))
        builder.Connect(
            plant.get_state_output_port(robot), state.get_input_port()
        )
        builder.Connect(
            state.get_output_port(0), observer.GetInputPort("position")
        )
        builder.Connect(
            state.get_output_port(1), observer.GetInputPort("velocity")
        )
        delay = builder.AddSystem(ZeroOrderHold(h, 7))
        builder.Connect(
            controller.GetOutputPort("torque"), delay.get_input_port()
        )
        builder.Connect(
            delay.get_output_port(), observer.GetInputPort("torque")
        )
    else:
        state = connect_momentum_observer(builder, plant, observer, robot)
    estimator = builder.AddSystem(ContactForceEstimator(model))
    contacts = builder.AddSystem(
        ConstantValueSource(
            AbstractValue.Make([ContactLocation(int(link.index()), P_BC)])
        )
    )
    builder.Connect(
        contacts.get_output_port(),
        estimator.GetInputPort("contact_locations"),
    )
    builder.Connect(
        observer.GetOutputPort("residual"), estimator.GetInputPort("residual")
    )
    builder.Connect(
        state.get_output_port(0), estimator.GetInputPort("position")
    )
    logs = {
        "r": LogVectorOutput(observer.GetOutputPort("residual"), builder, h),
        "x": LogVectorOutput(plant.get_state_output_port(robot), builder, h),
        "F_hat": LogVectorOutput(
            estimator.GetOutputPort("force_estimate_W"), builder, h
        ),
        "x_d": LogVectorOutput(
            reference.GetOutputPort("desired_state"), builder, h
        ),
    }
    diagram = builder.Build()
    simulator = Simulator(diagram)
    plant.SetPositions(
        plant.GetMyMutableContextFromRoot(simulator.get_mutable_context()),
        Q0,
    )
    simulator.AdvanceTo(DURATION)
    context = simulator.get_context()
    out = {k: v.FindLog(context).data().T for k, v in logs.items()}
    out["t"] = logs["r"].FindLog(context).sample_times()
    return out, model, h


def ground_truth(log, model, h):
    """τ_ext of the step behind every sample, and J_c there. A sample at
    t_k is published before the events at t_k: it holds the state after the
    step at t_(k−1), in which F(t_(k−1)) acted through J_c(q(t_(k−1))),
    and the residual of the update that saw that state."""
    context = model.CreateDefaultContext()
    frame = model.GetBodyByName("iiwa_link_4").body_frame()
    world = model.world_frame()
    n = len(log["t"])
    J = np.zeros((n, 3, 7))
    for k, x in enumerate(log["x"]):
        model.SetPositionsAndVelocities(context, x)
        J[k] = model.CalcJacobianTranslationalVelocity(
            context, JacobianWrtVariable.kV, frame, P_BC, world, world
        )
    F = np.array([push_scale(t - h) * FORCE_W for t in log["t"]])
    tau_ext = np.zeros((n, 7))
    tau_ext[1:] = np.einsum("kij,ki->kj", J[:-1], F[1:])
    return tau_ext, J, F


def first_order_response(tau_ext, h):
    """The observer's own dynamics: r_k = (1 − hK) r_(k−1) + hK τ_ext,k."""
    response = np.zeros_like(tau_ext)
    for k in range(1, len(tau_ext)):
        response[k] = (1 - h * GAIN) * response[k - 1] + h * GAIN * tau_ext[k]
    return response


@pytest.fixture(scope="module")
def pushed():
    log, model, h = simulate()
    tau_ext, J, F = ground_truth(log, model, h)
    return log, model, h, tau_ext, J, F


def test_residual_follows_first_order_response_within_1_percent(pushed):
    log, _, h, tau_ext, _, _ = pushed
    response = first_order_response(tau_ext, h)
    error = np.abs(log["r"] - response).max()
    peak = np.abs(tau_ext).max()
    print(
        f"residual error {error:.4f} N m = {100 * error / peak:.3f} % "
        f"of the peak |τ_ext| {peak:.2f} N m"
    )
    assert peak > 5.0  # the push is felt
    # The robot moves: the joints' speeds reach ~0.5–1.4 rad/s.
    assert np.abs(log["x"][:, 7:]).max() > 0.5
    assert error < 0.01 * peak


def test_force_estimate_within_5_percent_where_well_conditioned(pushed):
    log, _, h, _, J, F = pushed
    t = log["t"]
    s = np.linalg.svd(J, compute_uv=False)
    conditioned = s[:, -1] / s[:, 0] > 0.1  # cond(J_c) < 10
    steady = (t - h > T_ON + RAMP + 5 / GAIN) & (t - h < T_OFF - RAMP)
    rows = steady & conditioned
    assert rows.sum() > 0.8 * steady.sum()
    error = np.linalg.norm(log["F_hat"][rows] - F[rows], axis=1)
    relative = error / np.linalg.norm(FORCE_W)
    print(
        f"force error median {100 * np.median(relative):.2f} %, "
        f"max {100 * relative.max():.2f} %"
    )
    assert relative.max() < 0.05


def test_free_motion_residual_is_small(pushed):
    """Before the push: the residual of the tracking motion alone."""
    log, _, h, tau_ext, _, _ = pushed
    before = log["t"] < T_ON
    free = np.abs(log["r"][before]).max()
    print(f"free-motion residual {free:.4f} N m")
    assert free < 0.01 * np.abs(tau_ext).max()


def test_old_wiring_is_off_by_h_dtau_dt():
    """The controller's command read one sample late (what the observer
    did before) on the same run: r − response ≈ −h K_I-filtered
    h ∂τ/∂t = h (K_p q̇_d + K_d q̈_d), and the 1 % bound fails."""
    log, model, h = simulate(old_wiring=True)
    tau_ext, _, _ = ground_truth(log, model, h)
    error = log["r"] - first_order_response(tau_ext, h)
    peak = np.abs(tau_ext).max()
    # Predicted: the observer integrates τ(t_(k−1)) for τ(t_k), so its
    # residual carries the (filtered) difference h ∂τ/∂t.
    q_d_dot = log["x_d"][:, 7:]
    q_d_ddot = np.gradient(q_d_dot, h, axis=0)
    predicted = first_order_response(h * (KP * q_d_dot + KD * q_d_ddot), h)
    settled = log["t"] > 1.0
    print(
        f"old wiring: residual error {np.abs(error).max():.3f} N m = "
        f"{100 * np.abs(error).max() / peak:.1f} % of the peak"
    )
    assert np.abs(error).max() > 0.05 * peak
    np.testing.assert_allclose(
        error[settled],
        predicted[settled],
        rtol=0,
        atol=0.1 * np.abs(predicted).max(),
    )
