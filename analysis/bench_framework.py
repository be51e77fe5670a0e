"""What a Python LeafSystem costs per step, against Drake's C++ systems.

Every closerange controller runs at 200 Hz – 1 kHz, so the fixed cost of a
Python system evaluation bounds what the algorithms inside may take. This
times one periodic discrete update through the Simulator for a C++ system
(``DiscreteDerivative``, the baseline) and for a minimal
Python ``LeafSystem`` doing the same arithmetic. The other benchmarks use
``PythonDiscreteGain``, ``discrete_step_simulator`` and ``step_time`` for
their "trivial Python LeafSystem step" baseline.
"""

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, DiscreteDerivative

from closerange.analysis.benchutil import median_time, print_table

PERIOD = 0.001
STEPS = 1000


class PythonDiscreteGain(LeafSystem):
    """x[n+1] = 0.5 u[n] + 0.5 x[n], in Python."""

    def __init__(self, size):
        super().__init__()
        self._u = self.DeclareVectorInputPort("u", size)
        state = self.DeclareDiscreteState(size)
        self.DeclarePeriodicDiscreteUpdateEvent(PERIOD, 0.0, self._update)
        self.DeclareStateOutputPort("y", state)

    def _update(self, context, discrete_state):
        x = context.get_discrete_state_vector().value()
        discrete_state.set_value(0.5 * self._u.Eval(context) + 0.5 * x)


def discrete_step_simulator(system_factory, size=7):
    """An initialized Simulator of ``system_factory(size)`` fed a constant
    input."""
    builder = DiagramBuilder()
    source = builder.AddSystem(ConstantVectorSource(np.ones(size)))
    system = builder.AddSystem(system_factory(size))
    builder.Connect(source.get_output_port(), system.get_input_port())
    simulator = Simulator(builder.Build())
    simulator.Initialize()
    return simulator


def step_time(simulator):
    """Median wall time of one ``PERIOD`` step [s], over runs of ``STEPS``
    steps."""

    def advance():
        context = simulator.get_mutable_context()
        simulator.AdvanceTo(context.get_time() + STEPS * PERIOD)

    return median_time(advance, repeats=7, warmup=1) / STEPS


def run():
    cpp = step_time(
        discrete_step_simulator(lambda n: DiscreteDerivative(n, PERIOD))
    )
    python = step_time(discrete_step_simulator(PythonDiscreteGain))
    results = {
        "cpp_discrete_step_us": cpp * 1e6,
        "python_leafsystem_step_us": python * 1e6,
    }
    print_table(
        "Framework overhead per 1 kHz discrete step",
        [
            (
                "python_leafsystem_step_us",
                python * 1e6,
                f"{cpp * 1e6:.3g} (C++ DiscreteDerivative)",
                python / cpp,
            )
        ],
    )
    return results


if __name__ == "__main__":
    run()
