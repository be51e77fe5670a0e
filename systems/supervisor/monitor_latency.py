"""The monitor's latency, measured: sensor capture → fused obstacle tree.

The supervisor's reaction time T_r starts from the monitor's latency. The
obstacle octree at time t holds the rays the fuser read at its last update;
each sensor's rays carry their capture time. This system samples the same
rays at the fuser's update times and reports the age t − t_c of the oldest
capture among them: how old the oldest data behind the distance is when
the supervisor reads it.
"""

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem


class MonitorLatency(LeafSystem):
    """Age of the oldest sensor frame in the current obstacle tree.

    .. pydrake_system::

        name: MonitorLatency
        input_ports:
        - rays_<sensor> (one per sensor)
        output_ports:
        - latency

    Inputs:
      rays_<sensor>: abstract ClassifiedRays (their ``time`` is the capture
        time [s]); unconnected: the sensor gives the tree nothing.
    Outputs:
      latency: [1] s, t − (oldest capture time read at the last update);
        NaN before any update found rays (the supervisor faults on it).

    Args:
      sensor_names: the fuser's sensor names (its ``rays_<name>`` inputs).
      period: the fuser's update period [s] (offset 0, as the fuser's).
    """

    def __init__(self, sensor_names, period):
        super().__init__()
        if not (period > 0 and math.isfinite(period)):
            raise ValueError(
                f"MonitorLatency: period = {period!r} must be > 0 s"
            )
        if not sensor_names:
            raise ValueError("MonitorLatency: sensor_names is empty")
        self._rays = [
            self.DeclareAbstractInputPort(
                f"rays_{name}", AbstractValue.Make(object())
            )
            for name in sensor_names
        ]
        # The oldest capture time [s] at the last update (NaN: none).
        self._oldest = self.DeclareDiscreteState(np.array([np.nan]))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._Update)
        self.DeclareVectorOutputPort(
            "latency",
            1,
            self._CalcLatency,
            {
                self.time_ticket(),
                self.discrete_state_ticket(self._oldest),
            },
        )

    def _Update(self, context, discrete_state):
        times = [
            port.Eval(context).time
            for port in self._rays
            if port.HasValue(context)
        ]
        discrete_state.set_value(
            self._oldest, [min(times) if times else np.nan]
        )

    def _CalcLatency(self, context, output):
        oldest = context.get_discrete_state(self._oldest).value()[0]
        output.SetAtIndex(0, context.get_time() - oldest)
