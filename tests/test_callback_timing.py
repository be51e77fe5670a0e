"""The benchmark's callback timers: exclusive times, counts, restoration."""

import time

from pydrake.systems.framework import DiagramBuilder, LeafSystem

from closerange.analysis.callback_timing import (
    CallbackTimers,
    closerange_leaf_system_classes,
)
from closerange.systems.mapping.obstacle_octree import ObstacleOctreeFuser

SLOW_S, FAST_S = 0.03, 0.01


class _Slow(LeafSystem):
    def __init__(self):
        super().__init__()
        self.DeclareVectorOutputPort("y", 1, self.CalcY)

    def CalcY(self, context, output):
        time.sleep(SLOW_S)
        output.SetAtIndex(0, 1.0)


class _Pulls(LeafSystem):
    """Pulls _Slow's output inside its own callback, then works itself."""

    def __init__(self):
        super().__init__()
        self._u = self.DeclareVectorInputPort("u", 1)
        self.DeclareVectorOutputPort("y", 1, self.CalcY)

    def CalcY(self, context, output):
        value = self._u.Eval(context)[0]
        time.sleep(FAST_S)
        output.SetAtIndex(0, 2 * value)


def test_nested_callbacks_are_charged_exclusively_and_restored():
    original = _Pulls.CalcY
    with CallbackTimers([_Slow, _Pulls]) as timers:
        builder = DiagramBuilder()
        slow = builder.AddNamedSystem("slow", _Slow())
        pulls = builder.AddNamedSystem("pulls", _Pulls())
        builder.Connect(slow.get_output_port(), pulls.get_input_port())
        diagram = builder.Build()
        context = diagram.CreateDefaultContext()
        port = pulls.get_output_port()
        assert port.Eval(pulls.GetMyContextFromRoot(context))[0] == 2.0
        totals = timers.take()
        assert timers.take() == {}  # take resets
    assert _Pulls.CalcY is original
    slow_wall, _, slow_calls = totals[("_Slow", "CalcY", "slow")]
    pulls_wall, _, pulls_calls = totals[("_Pulls", "CalcY", "pulls")]
    assert slow_calls == pulls_calls == 1
    assert slow_wall >= SLOW_S
    # Inclusive would be >= SLOW_S + FAST_S.
    assert FAST_S <= pulls_wall < SLOW_S


def test_the_monitor_classes_are_found():
    names = {c.__name__ for c in closerange_leaf_system_classes()}
    assert ObstacleOctreeFuser.__name__ in names
    assert "_Slow" not in names  # only closerange's own
