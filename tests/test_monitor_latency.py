"""MonitorLatency: the age of the oldest capture the fuser read, against
capture times set by hand."""

import math
from types import SimpleNamespace

import pytest
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator

from closerange.systems.supervisor.monitor_latency import MonitorLatency
from tests.fixtures.side_by_side import run_side_by_side


def test_latency_is_the_age_of_the_oldest_frame_read():
    system = MonitorLatency(["cam", "laser", "spare"], period=0.05)
    context = system.CreateDefaultContext()
    latency = system.GetOutputPort("latency")
    # Before the first update: unknown.
    assert math.isnan(latency.Eval(context)[0])
    system.GetInputPort("rays_cam").FixValue(
        context, AbstractValue.Make(SimpleNamespace(time=0.08))
    )
    system.GetInputPort("rays_laser").FixValue(
        context, AbstractValue.Make(SimpleNamespace(time=0.07))
    )
    # "spare" is unconnected: it contributes nothing.
    simulator = Simulator(system, context)
    simulator.AdvanceTo(0.12)  # updates at 0, 0.05, 0.10
    # Read at 0.12 s, the oldest frame of the last update (0.07 s) is
    # 0.05 s old.
    assert latency.Eval(context)[0] == pytest.approx(0.05, abs=1e-12)
    # A newer frame counts from the next update (0.15 s) on.
    system.GetInputPort("rays_laser").FixValue(
        context, AbstractValue.Make(SimpleNamespace(time=0.11))
    )
    simulator.AdvanceTo(0.14)
    assert latency.Eval(context)[0] == pytest.approx(0.07, abs=1e-12)
    simulator.AdvanceTo(0.16)
    assert latency.Eval(context)[0] == pytest.approx(0.08, abs=1e-12)


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="period = 0"):
        MonitorLatency(["cam"], period=0)
    with pytest.raises(ValueError, match="sensor_names"):
        MonitorLatency([], period=0.1)


def test_two_simulators_side_by_side_match_each_alone():
    system = MonitorLatency(["cam"], period=0.05)

    def setup(time):
        def fix(context):
            system.GetInputPort("rays_cam").FixValue(
                context, AbstractValue.Make(SimpleNamespace(time=time))
            )

        return fix

    run_side_by_side(
        system,
        [setup(0.0), setup(0.04)],
        [0.06, 0.11, 0.2],
        lambda c: system.GetOutputPort("latency").Eval(c).copy(),
    )
