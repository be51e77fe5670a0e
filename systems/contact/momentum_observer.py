"""Generalized-momentum residual observer (seed §6.1, De Luca's residual).

The residual

    r(t) = K_I ( p(t) − ∫₀ᵗ (τ + Cᵀ(q, q̇) q̇ − g(q) + r) ds ),   p = M(q) q̇,

obeys ṙ = K_I (τ_ext − r): each component is a first-order, unit-gain
low-pass of the external joint torque τ_ext, so ‖r‖ > r_th detects a contact
and r ≈ J_cᵀ F_c lets the contact force be estimated
(:mod:`closerange.systems.contact.contact_force_estimator`).

The model terms p = M v, the gravity force and Cᵀq̇ (in general Ṁv − Cv)
come from one compiled pass over the robot's joint tree
(:func:`closerange.systems.common.kinematics.momentum_terms`), checked
against Drake's CalcMassMatrix and CalcGravityGeneralizedForces at
construction.

Discrete implementation at the period h. The torque τ_k read at update k
is the generalized actuation that acted over the period *ending* at the
state (q_k, v_k) read at the same update. With γ = Cᵀq̇ − g − D q̇ (D: the
model's viscous joint damping):

    e_k = e_{k−1} + h (τ_k + ½(γ_{k−1} + γ_k) + r_{k−1}),   e_0 = p_0,
    r_k = K_I (p_k − e_k)                              (trapezoidal in γ),

the discrete first-order filter r_k = (1 − hK) r_{k−1} + hK τ_ext up to the
integration error, so h K_I < 1 is required.

Which torque that is depends on where it is read, not on the controller:
:func:`applied_torque_output` gives it for a Drake MultibodyPlant (its
``net_actuation`` output, which a discrete plant with the default sampled
output ports reports for the step it has just taken), and
:func:`connect_momentum_observer` wires the observer to a plant with it.
Reading the controller's command instead pairs the post-step state with a
torque evaluated at the previous instant: an error of h·dτ/dt (h·K_p·q̇ for
a PD controller tracking a moving reference).
"""

import dataclasses

import numpy as np
from numba import njit
from pydrake.systems.framework import LeafSystem
from pydrake.systems.primitives import (
    Demultiplexer,
    MatrixGain,
    ZeroOrderHold,
)

from closerange.systems.common.config import (
    ConfigError,
    choice,
    require,
    require_non_negative,
    require_positive,
    validate_config,
)
from closerange.systems.common.kinematics import (
    momentum_terms,
    random_positions,
    tree_model,
)


@dataclasses.dataclass
class MomentumObserverConfig:
    """Momentum observer parameters.

    Attributes:
      period: update period h [s]: the plant's time step (Drake's default
        MultibodyPlantConfig: 1 ms), see :func:`connect_momentum_observer`.
      gain: K_I [1/s], the same for every joint, unless ``gains`` is given.
        Time constant of the residual's response is 1/K_I.
      gains: optional per-joint K_I [1/s] (length = the plant's nv).
      residual_threshold: r_th [N m]; ``contact_detected`` is ‖r‖₂ > r_th.
        Default 5 N m: above the largest ‖r‖ of the LWR IV in 60 s of free
        motion near its speed limits with every link mass off by ±5 % in
        the model (docs/contact.md, analysis/contact_false_detection.py).
      integration: "trapezoidal" (default) or "euler" (γ_{k−1} only)
        quadrature of the model terms γ = Cᵀq̇ − g − Dq̇ between samples.
    """

    period: float = 0.001
    gain: float = 50.0
    gains: list[float] = dataclasses.field(default_factory=list)
    residual_threshold: float = 5.0
    integration: str = choice("trapezoidal", "euler")

    def validate(self):
        require_positive(self, "period", "gain")
        require_non_negative(self, "residual_threshold")
        require(
            all(np.isfinite(g) and g > 0 for g in self.gains),
            self,
            "gains",
            "every gain must be a finite number > 0 [1/s]",
        )
        largest = max(self.gains) if self.gains else self.gain
        require(
            largest * self.period < 1.0,
            self,
            "gain" if not self.gains else "gains",
            f"period * gain must be < 1 for a monotone discrete filter "
            f"(period = {self.period} s)",
        )

    def gain_vector(self, nv):
        if self.gains:
            require(
                len(self.gains) == nv,
                self,
                "gains",
                f"must have one gain per velocity (nv = {nv})",
            )
            return np.asarray(self.gains, dtype=float)
        return np.full(nv, float(self.gain))


def observer_model(plant, context=None):
    """The observer's TreeModel of ``plant`` (parameters from ``context``),
    checked against Drake's M(q) v and gravity force at random states;
    raises ValueError if the kernel does not reproduce them (a modelling
    feature it does not cover) and UnsupportedJointError naming a joint
    kind it does not model."""
    if context is None:
        context = plant.CreateDefaultContext()
    model = tree_model(plant, context)
    check = context.Clone()
    rng = np.random.default_rng(1)
    for _ in range(2):
        q = random_positions(model, plant.GetPositions(check), rng)
        v = rng.uniform(-1, 1, plant.num_velocities())
        plant.SetPositions(check, q)
        plant.SetVelocities(check, v)
        p, tau_g, _ = momentum_terms(
            model.joints, model.columns, model.bodies, q, v
        )
        M = plant.CalcMassMatrix(check)
        g = plant.CalcGravityGeneralizedForces(check)
        error_p = np.abs(p - M @ v).max(initial=0.0)
        error_g = np.abs(tau_g - g).max(initial=0.0)
        scale_p = 1.0 + np.abs(M).max(initial=0.0) * np.abs(v).max()
        scale_g = 1.0 + np.abs(g).max(initial=0.0)
        if error_p > 1e-9 * scale_p or error_g > 1e-9 * scale_g:
            raise ValueError(
                f"MomentumObserver: the tree kernel's M(q) v and gravity "
                f"force differ from Drake's by {error_p:.3g} and "
                f"{error_g:.3g} on plant {plant.get_name()!r}: it has a "
                f"modelling feature the kernel does not cover"
            )
    return model


class MomentumObserver(LeafSystem):
    """Discrete momentum observer: residual r ≈ τ_ext and a contact flag.

    ``plant`` is the observer's *model* of the robot (any finalized
    MultibodyPlant of weld, revolute, prismatic, planar and floating joints;
    it may differ from the simulated one). Its whole state is the robot's:
    q (nq), v (nv). ``model_context`` (optional) is a context of ``plant``
    whose parameters the model uses instead of the defaults (e.g. link
    masses off by ±5 % with ``body.SetMass(model_context, m)``).

    .. pydrake_system::

        name: MomentumObserver
        input_ports:
        - position
        - velocity
        - torque
        output_ports:
        - residual
        - contact_detected
        - valid

    Ports:
      position: measured q [rad or m] (nq), the model plant's order.
      velocity: measured v [rad/s or m/s] (nv).
      torque: generalized actuation τ [N m or N] (nv) that acted over the
        period ending at the (q, v) read at the same update: for a Drake
        plant, :func:`applied_torque_output` (or wire everything with
        :func:`connect_momentum_observer`); for a robot, the previous
        cycle's command (or the measured joint torque).
      residual: r [N m] (nv), estimate of the external joint torque τ_ext.
      contact_detected: 1 if ‖r‖ > residual_threshold, or if the last input
        was invalid (fail towards caution), else 0.
      valid: 1 if the last update had finite inputs; 0 (state held) if not.

    The first update (at t = 0) initialises p(0) and outputs r = 0.
    """

    def __init__(self, plant, config=None, model_context=None):
        super().__init__()
        self._config = validate_config(config or MomentumObserverConfig())
        self._model = observer_model(plant, model_context)
        nq, nv = plant.num_positions(), plant.num_velocities()
        self._nv = nv
        self._gains = self._config.gain_vector(nv)
        self._damping = np.zeros(nv)
        self._damping[self._model.columns["v_index"]] = self._model.columns[
            "damping"
        ]
        self._trapezoidal = self._config.integration == "trapezoidal"
        self._position_port = self.DeclareVectorInputPort("position", nq)
        self._velocity_port = self.DeclareVectorInputPort("velocity", nv)
        self._torque_port = self.DeclareVectorInputPort("torque", nv)
        self._state_index = self.DeclareDiscreteState(_state_size(nv))
        self.DeclarePeriodicDiscreteUpdateEvent(
            self._config.period, 0.0, self._UpdateResidual
        )
        state_ticket = {self.discrete_state_ticket(self._state_index)}
        self.DeclareVectorOutputPort(
            "residual",
            nv,
            self.CalcResidual,
            prerequisites_of_calc=state_ticket,
        )
        self.DeclareVectorOutputPort(
            "contact_detected",
            1,
            self.CalcContactDetected,
            prerequisites_of_calc=state_ticket,
        )
        self.DeclareVectorOutputPort(
            "valid", 1, self.CalcValid, prerequisites_of_calc=state_ticket
        )

    @property
    def config(self):
        return self._config

    def _model_terms(self, context, q, v):
        """(p, τ_g, Ṁv − Cv) of the model at (q, v)."""
        model = self._model
        return momentum_terms(model.joints, model.columns, model.bodies, q, v)

    def _UpdateResidual(self, context, discrete_state):
        q = self._position_port.Eval(context)
        v = self._velocity_port.Eval(context)
        p, tau_g, mdot_minus_c = self._model_terms(context, q, v)
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(
            observer_update(
                context.get_discrete_state(self._state_index).get_value(),
                q,
                v,
                self._torque_port.Eval(context),
                p,
                tau_g,
                mdot_minus_c,
                self._damping,
                self._gains,
                self._config.period,
                self._trapezoidal,
            )
        )

    def _state(self, context):
        return context.get_discrete_state(self._state_index).get_value()

    def CalcResidual(self, context, output):
        nv = self._nv
        output.SetFromVector(self._state(context)[nv : 2 * nv])

    def CalcContactDetected(self, context, output):
        state = self._state(context)
        nv = self._nv
        invalid = state[3 * nv + 1] < 0.5 and state[3 * nv] > 0.5
        norm = np.linalg.norm(state[nv : 2 * nv])
        output.SetAtIndex(
            0, float(invalid or norm > self._config.residual_threshold)
        )

    def CalcValid(self, context, output):
        state = self._state(context)
        nv = self._nv
        output.SetAtIndex(
            0, float(state[3 * nv + 1] > 0.5 or state[3 * nv] < 0.5)
        )


def _state_size(nv):
    """The discrete state: e (nv), r (nv), γ_{k−1} (nv), initialized,
    valid."""
    return 3 * nv + 2


@njit(cache=True)
def observer_update(
    state,
    q,
    v,
    tau,
    p,
    tau_g,
    mdot_minus_c,
    damping,
    gains,
    period,
    trapezoidal,
):
    """One update of the residual recursion (module docstring) on the
    state layout of :func:`_state_size`, given the model terms at (q, v).
    Non-finite q, v or τ: the state is held and ``valid`` = 0."""
    nv = v.shape[0]
    out = state.copy()
    if not (_all_finite(q) and _all_finite(v) and _all_finite(tau)):
        out[3 * nv + 1] = 0.0
        return out
    for i in range(nv):
        gamma = mdot_minus_c[i] + tau_g[i] - damping[i] * v[i]
        if state[3 * nv] < 0.5:
            out[i] = p[i]
            out[nv + i] = 0.0
        else:
            gamma_prev = state[2 * nv + i]
            gamma_mean = (
                0.5 * (gamma_prev + gamma) if trapezoidal else gamma_prev
            )
            e = state[i] + period * (tau[i] + gamma_mean + state[nv + i])
            out[i] = e
            out[nv + i] = gains[i] * (p[i] - e)
        out[2 * nv + i] = gamma
    out[3 * nv] = 1.0
    out[3 * nv + 1] = 1.0
    return out


@njit(cache=True)
def _all_finite(x):
    for value in x:
        if not np.isfinite(value):
            return False
    return True


def applied_torque_output(builder, plant, model_instance, period):
    """An output port carrying the generalized actuation (nv of
    ``model_instance``) that ``plant`` applied over the period ending at the
    state its state output shows, sampled every ``period`` [s]: what the
    observer's ``torque`` input needs.

    A discrete plant must step at ``period``. With sampled output ports
    (Drake's default) its ``net_actuation`` output already reports the step
    just taken; without them it reports the step about to be taken, so a
    ZeroOrderHold at ``period`` delays it by one sample. Actuators that do
    not drive the instance's joints one-to-one in velocity order go through
    a MatrixGain of the actuation matrix B. For a continuous plant the port
    is the instantaneous actuation, exact when the actuation is zero-order
    held at ``period`` (the observer then reads the held value of the
    period just ended). Raises ConfigError naming the period if it is not
    the plant's step."""
    if plant.time_step() > 0 and abs(plant.time_step() - period) > 1e-12:
        raise ConfigError(
            f"MomentumObserverConfig.period = {period!r}: must equal the "
            f"plant's time step {plant.time_step()} s (each update must see "
            "one step)"
        )
    port = plant.get_net_actuation_output_port(model_instance)
    nv = plant.num_velocities(model_instance)
    B = _instance_actuation_matrix(plant, model_instance)
    if B.shape != (nv, nv) or not np.array_equal(B, np.eye(nv)):
        gain = builder.AddSystem(MatrixGain(B))
        gain.set_name(f"actuation_matrix_{model_instance}")
        builder.Connect(port, gain.get_input_port())
        port = gain.get_output_port()
    if plant.time_step() > 0 and not plant.has_sampled_output_ports():
        # A zero-order hold read at its own sample time still outputs the
        # previous sample: the actuation of the step just taken.
        hold = builder.AddSystem(ZeroOrderHold(period, nv))
        hold.set_name(f"applied_torque_hold_{model_instance}")
        builder.Connect(port, hold.get_input_port())
        port = hold.get_output_port()
    return port


def _instance_actuation_matrix(plant, model_instance):
    """B (nv of the instance, its actuators in JointActuatorIndex order)."""
    B = plant.MakeActuationMatrix()
    columns = [
        plant.get_joint_actuator(a).input_start()
        for a in plant.GetJointActuatorIndices(model_instance)
    ]
    rows = plant.GetVelocitiesFromArray(
        model_instance, np.arange(plant.num_velocities(), dtype=float)
    ).astype(int)
    return B[np.ix_(rows, columns)]


def connect_momentum_observer(builder, plant, observer, model_instance):
    """Connects ``observer`` (whose model is the robot ``model_instance`` of
    ``plant``, same joint order) to the simulated plant: positions and
    velocities from the plant's state output of the instance, torque from
    :func:`applied_torque_output`. Right for any controller. Returns the
    Demultiplexer of [q; v]."""
    nq = plant.num_positions(model_instance)
    nv = plant.num_velocities(model_instance)
    if (
        observer.GetInputPort("position").size() != nq
        or observer.GetInputPort("velocity").size() != nv
    ):
        raise ValueError(
            f"connect_momentum_observer: the observer's model has "
            f"{observer.GetInputPort('position').size()} positions and "
            f"{observer.GetInputPort('velocity').size()} velocities, model "
            f"instance {plant.GetModelInstanceName(model_instance)!r} has "
            f"{nq} and {nv}"
        )
    state = builder.AddSystem(Demultiplexer([nq, nv]))
    state.set_name(f"observer_state_{model_instance}")
    builder.Connect(
        plant.get_state_output_port(model_instance), state.get_input_port()
    )
    builder.Connect(
        state.get_output_port(0), observer.GetInputPort("position")
    )
    builder.Connect(
        state.get_output_port(1), observer.GetInputPort("velocity")
    )
    builder.Connect(
        applied_torque_output(
            builder, plant, model_instance, observer.config.period
        ),
        observer.GetInputPort("torque"),
    )
    return state
