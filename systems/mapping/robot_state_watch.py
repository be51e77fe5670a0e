"""Are the measured robot positions alive? A frozen-signal check.

The self-filters and C(t) read the robot's *measured* joint positions. A
measurement stream that stops updating (a dead encoder bus, a driver that
repeats its last message) carries no stamp the fuser could check, and the
monitor would filter the camera frames against a robot that is no longer
where it is (its real body becomes "obstacle" where it moved to, and the
space it left is filtered as "robot").

The rule: at every check (period ``period``), the measured positions are
*frozen* when they equal the previous check's bit for bit while the
commanded positions moved by more than ``motion_tolerance`` (any joint,
in the joint's unit) since that check. A robot that tracks a moving command
cannot report the same floating-point positions twice; a robot that is
blocked or braked while its command moves is a fault as well (its
positions no longer follow the command). A frozen signal is latched until
``clear_samples`` consecutive checks in which the measured positions
changed.

What it cannot see: a signal that freezes while the command stands still
(the robot is then where the frozen value says, as long as it tracks its
command), and a robot moved by something else than its command (pushed)
while the signal is frozen.
"""

import dataclasses

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from closerange.systems.common.config import (
    require,
    require_positive,
    validate_config,
)

ROBOT_STATE_OK = 0
ROBOT_STATE_FROZEN = 1


@dataclasses.dataclass
class RobotStateWatchConfig:
    """Configuration of :class:`RobotStateWatch`.

    period: [s] check period: no shorter than the measured stream's own
      sample period (a faster check sees a held sample twice), and short
      enough that the second check after a freeze comes before the
      fusion that should see it.
    motion_tolerance: [rad or m] the command moved when some joint changed
      by more than this between two checks (>= 0).
    clear_samples: consecutive checks with changed measured positions that
      clear a frozen fault (>= 1).
    """

    period: float = 1.0 / 30.0
    motion_tolerance: float = 1e-9
    clear_samples: int = 2

    def validate(self):
        require_positive(self, "period")
        require(
            np.isfinite(self.motion_tolerance) and self.motion_tolerance >= 0,
            self,
            "motion_tolerance",
            "must be a finite number >= 0 [rad or m]",
        )
        require(
            isinstance(self.clear_samples, int)
            and not isinstance(self.clear_samples, bool)
            and self.clear_samples >= 1,
            self,
            "clear_samples",
            "must be an integer >= 1",
        )


class _Memory:
    """The previous check (immutable: read-only arrays)."""

    __slots__ = ("measured", "commanded", "code", "good")

    def __init__(self, measured=None, commanded=None, code=0, good=0):
        self.measured = measured
        self.commanded = commanded
        self.code = int(code)
        self.good = int(good)

    def __deepcopy__(self, memo):
        return self  # immutable: share, don't copy


class RobotStateWatch(LeafSystem):
    """Flags frozen measured robot positions (see the module doc).

    .. pydrake_system::

        name: RobotStateWatch
        input_ports:
        - measured_positions
        - commanded_positions
        output_ports:
        - robot_state_fault

    Inputs:
      measured_positions: [n] the positions the monitor reads (rad, m).
      commanded_positions: [n] the positions the robot is commanded to
        (the scripted path in the kinematic demos).

    Output ``robot_state_fault``: [1] ROBOT_STATE_FROZEN (1) while the
    measured positions are frozen (latched), else 0. It is the verdict of
    the check at the current time, from the inputs now and the previous
    check (kept in discrete state), so a system updating at the same
    instant (the fuser) sees it without a period's delay.

    Args:
      size: n.
      config: a :class:`RobotStateWatchConfig`.
    """

    def __init__(self, size, config=None):
        super().__init__()
        config = config or RobotStateWatchConfig()
        validate_config(config)
        self._config = config
        self._measured = self.DeclareVectorInputPort(
            "measured_positions", int(size)
        )
        self._commanded = self.DeclareVectorInputPort(
            "commanded_positions", int(size)
        )
        self._memory = self.DeclareAbstractState(AbstractValue.Make(_Memory()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(
            config.period, 0.0, self._Update
        )
        self.DeclareVectorOutputPort(
            "robot_state_fault",
            1,
            lambda c, o: o.SetAtIndex(0, float(self._check(c).code)),
            prerequisites_of_calc={
                self.all_input_ports_ticket(),
                self.abstract_state_ticket(self._memory),
            },
        )

    def _check(self, context):
        previous = context.get_abstract_state(int(self._memory)).get_value()
        measured = np.array(self._measured.Eval(context))
        commanded = np.array(self._commanded.Eval(context))
        measured.setflags(write=False)
        commanded.setflags(write=False)
        return verdict(previous, measured, commanded, self._config)

    def _Update(self, context, state):
        state.get_mutable_abstract_state(int(self._memory)).set_value(
            self._check(context)
        )


def verdict(previous, measured, commanded, config):
    """The check after ``previous`` (a _Memory): a new _Memory."""
    if previous.measured is None:  # the first check: nothing to compare
        return _Memory(measured, commanded, ROBOT_STATE_OK, 0)
    repeated = np.array_equal(measured, previous.measured)
    moved = bool(
        np.any(
            ~(
                np.abs(commanded - previous.commanded)
                <= config.motion_tolerance
            )
        )
    )
    if repeated and moved:
        return _Memory(measured, commanded, ROBOT_STATE_FROZEN, 0)
    if previous.code == ROBOT_STATE_OK:
        return _Memory(measured, commanded, ROBOT_STATE_OK, 0)
    good = previous.good + (0 if repeated else 1)
    if good >= config.clear_samples:
        return _Memory(measured, commanded, ROBOT_STATE_OK, 0)
    return _Memory(measured, commanded, previous.code, good)
