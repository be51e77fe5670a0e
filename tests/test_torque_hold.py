"""TorqueHold: the initial value until the first sample, then the input
sampled at k·period; two simulators side by side equal one alone."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from closerange.systems.contact.torque_hold import TorqueHold


def _run(hold, inputs, period):
    context = hold.CreateDefaultContext()
    simulator = Simulator(hold, context)
    held = [hold.GetOutputPort("held_torque").Eval(context).copy()]
    for k, u in enumerate(inputs):
        hold.GetInputPort("commanded_torque").FixValue(context, u)
        simulator.AdvanceTo((k + 0.5) * period)
        held.append(hold.GetOutputPort("held_torque").Eval(context).copy())
    return np.array(held)


def test_holds_the_initial_value_then_the_samples():
    period = 0.005
    hold = TorqueHold(period, [1.0, -2.0])
    inputs = np.arange(10.0).reshape(5, 2)
    held = _run(hold, inputs, period)
    np.testing.assert_array_equal(held[0], [1.0, -2.0])
    np.testing.assert_array_equal(held[1:], inputs)


def test_two_simulators_side_by_side_equal_one_alone():
    period = 0.005
    hold = TorqueHold(period, [0.0, 0.0])
    rng = np.random.default_rng(0)
    a_inputs, b_inputs = rng.normal(size=(2, 8, 2))
    alone_a = _run(hold, a_inputs, period)
    alone_b = _run(hold, b_inputs, period)
    contexts = [hold.CreateDefaultContext() for _ in range(2)]
    simulators = [Simulator(hold, c) for c in contexts]
    together = [[], []]
    for k in range(8):
        for i, inputs in enumerate((a_inputs, b_inputs)):
            hold.GetInputPort("commanded_torque").FixValue(
                contexts[i], inputs[k]
            )
            simulators[i].AdvanceTo((k + 0.5) * period)
            together[i].append(
                hold.GetOutputPort("held_torque").Eval(contexts[i]).copy()
            )
    np.testing.assert_array_equal(together[0], alone_a[1:])
    np.testing.assert_array_equal(together[1], alone_b[1:])


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="period = 0"):
        TorqueHold(0, [1.0])
    with pytest.raises(ValueError, match="initial_value"):
        TorqueHold(0.005, [np.nan])
