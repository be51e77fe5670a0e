"""The momentum observer's response to a known external torque, for scenes
without dynamics (seed §6.1).

A kinematic scene has no joint torques to run
:class:`closerange.systems.contact.momentum_observer.MomentumObserver` on,
but it can know the true external torque τ_ext = J_cᵀ F_c of a simulated
contact (e.g. :class:`closerange.systems.contact.body_region_contact.
BodyRegionContact`). The observer's residual obeys ṙ = K_I (τ_ext − r): a
first-order, unit-gain low-pass of τ_ext per joint. This system is that
filter, discretised as the observer is (r_k = r_{k−1} + h K_I (τ_k −
r_{k−1}) at its period h), with the observer's threshold ‖r‖ > r_th: the
detection delay and threshold of an exact-model observer. The force
estimate is the true contact force through the same filter (the
pseudo-inverse estimate of seed §6.1 when J_c is constant and of full rank
over the filter's time constant).
"""

import math

import numpy as np
from pydrake.systems.framework import LeafSystem

from closerange.systems.common.config import validate_config
from closerange.systems.contact.momentum_observer import (
    MomentumObserverConfig,
)


class IdealResidual(LeafSystem):
    """An exact-model momentum observer's residual, from the true τ_ext.

    .. pydrake_system::

        name: IdealResidual
        input_ports:
        - tau_ext
        - force_W
        output_ports:
        - residual
        - contact_detected
        - force_estimate_W

    Inputs:
      tau_ext: [nv] N m, the true external joint torque.
      force_W: [3] N, the true contact force in W (unconnected: the force
        estimate stays 0).
    Outputs (from the last update):
      residual: [nv] N m, r.
      contact_detected: [1] 1 if ‖r‖ > ``residual_threshold``, or if an
        input was NaN/inf (the state is then held, as the observer does).
      force_estimate_W: [3] N, F_c through the same filter.

    Args:
      nv: the robot's number of velocities.
      config: MomentumObserverConfig (period, gain or gains,
        residual_threshold); the force filter uses ``gain``.
    """

    def __init__(self, nv, config=None):
        super().__init__()
        config = validate_config(config or MomentumObserverConfig())
        self._config = config
        self._nv = nv
        self._gains = config.gain_vector(nv)
        self._tau = self.DeclareVectorInputPort("tau_ext", nv)
        self._force = self.DeclareVectorInputPort("force_W", 3)
        # r (nv), F̂ (3), input valid.
        initial = np.zeros(nv + 4)
        initial[-1] = 1.0
        self._state = self.DeclareDiscreteState(initial)
        self.DeclarePeriodicDiscreteUpdateEvent(
            config.period, 0.0, self._Update
        )
        ticket = {self.discrete_state_ticket(self._state)}
        self.DeclareVectorOutputPort(
            "residual",
            nv,
            lambda c, o: o.SetFromVector(self._value(c)[:nv]),
            ticket,
        )
        self.DeclareVectorOutputPort(
            "contact_detected", 1, self._CalcContactDetected, ticket
        )
        self.DeclareVectorOutputPort(
            "force_estimate_W",
            3,
            lambda c, o: o.SetFromVector(self._value(c)[nv : nv + 3]),
            ticket,
        )

    def _value(self, context):
        return context.get_discrete_state(self._state).value()

    def _Update(self, context, discrete_state):
        old = self._value(context)
        nv, h = self._nv, self._config.period
        tau = self._tau.Eval(context)
        force = (
            self._force.Eval(context)
            if self._force.HasValue(context)
            else np.zeros(3)
        )
        new = old.copy()
        if not (np.all(np.isfinite(tau)) and np.all(np.isfinite(force))):
            new[-1] = 0.0
        else:
            new[:nv] += h * self._gains * (tau - old[:nv])
            new[nv : nv + 3] += (
                h * self._config.gain * (force - old[nv : nv + 3])
            )
            new[-1] = 1.0
        discrete_state.set_value(self._state, new)

    def _CalcContactDetected(self, context, output):
        state = self._value(context)
        norm = math.sqrt(float(state[: self._nv] @ state[: self._nv]))
        output.SetAtIndex(
            0,
            float(state[-1] < 0.5 or norm > self._config.residual_threshold),
        )
