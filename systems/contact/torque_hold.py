"""A digital joint controller's zero-order hold of its torque command."""

import numpy as np
from pydrake.systems.framework import LeafSystem


class TorqueHold(LeafSystem):
    """Zero-order hold of the commanded torque at ``period`` [s], starting
    from ``initial_value`` [N m] (e.g. the torque that holds the robot at
    rest; Drake's ZeroOrderHold starts at zero).

    .. pydrake_system::

        name: TorqueHold
        input_ports:
        - commanded_torque
        output_ports:
        - held_torque

    Ports:
      commanded_torque: τ [N m] (n), sampled at k·period.
      held_torque: the last sample [N m] (n).
    """

    def __init__(self, period, initial_value):
        super().__init__()
        initial_value = np.asarray(initial_value, float).reshape(-1)
        if not period > 0 or not np.isfinite(initial_value).all():
            raise ValueError(
                f"TorqueHold: period = {period!r} must be > 0 s and "
                f"initial_value = {initial_value.tolist()!r} finite"
            )
        self._input = self.DeclareVectorInputPort(
            "commanded_torque", len(initial_value)
        )
        state = self.DeclareDiscreteState(initial_value)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._Update)
        self.DeclareStateOutputPort("held_torque", state)

    def _Update(self, context, discrete_state):
        discrete_state.get_mutable_vector().SetFromVector(
            self._input.Eval(context)
        )
