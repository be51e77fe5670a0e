"""Safety level → jerk-limited TCP path speed (seed §4.3, Table 1).

"The robot is programmed to follow a path at constant speed, the speed is
reduced as soon as the proximity sensor detects an obstacle, the robot is
stopped when a contact occurs, the robot motion is resumed as soon as no
contact occurs and the minimum safety distance is measured."

The scaler drives the path parameter s (arc length of the TCP path [m])
with ruckig's velocity interface: each update plans a jerk-limited
transition from the current (s, ṡ, s̈) to the speed of the current level and
takes one step of it. Contact (level 7) latches a stop (with the
``stop_*`` limits); the latch releases only when the level has been at most
``resume_level`` (the minimum safety distance) without interruption for
``resume_hold_time``: the hysteresis that keeps the robot from chattering
between stop and go while a hand hovers at the skin.
"""

import dataclasses
from dataclasses import field

import numpy as np
from pydrake.systems.framework import LeafSystem
from ruckig import (
    ControlInterface,
    InputParameter,
    OutputParameter,
    Result,
    Ruckig,
)

from closerange.systems.common.config import (
    require,
    require_non_negative,
    require_positive,
    validate_config,
)

CONTACT_LEVEL = 7


@dataclasses.dataclass
class SpeedScalerConfig:
    """Level → TCP speed table and the motion limits on the path."""

    #: TCP linear speed per level 0..7 [mm/s] (Table 1); converted to m/s.
    level_speeds_mm_s: list[float] = field(
        default_factory=lambda: [
            400.0,
            320.0,
            260.0,
            200.0,
            140.0,
            80.0,
            10.0,
            0.0,
        ]
    )
    #: Path acceleration limit for level changes [m/s²].
    max_acceleration: float = 1.0
    #: Path jerk limit for level changes [m/s³].
    max_jerk: float = 10.0
    #: Acceleration limit of the contact stop [m/s²].
    stop_max_acceleration: float = 2.5
    #: Jerk limit of the contact stop [m/s³].
    stop_max_jerk: float = 50.0
    #: After a contact stop, resume only when the level is ≤ this (the
    #: minimum safety distance is measured again) ...
    resume_level: int = 5
    #: ... without interruption for this long [s].
    resume_hold_time: float = 0.3
    #: Update period [s] (the robot controller's interpolation step).
    period: float = 0.001

    def validate(self):
        speeds = np.asarray(self.level_speeds_mm_s, dtype=float)
        require(
            speeds.shape == (8,),
            self,
            "level_speeds_mm_s",
            "must hold 8 speeds (levels 0..7) [mm/s]",
        )
        require(
            np.all(np.isfinite(speeds)) and np.all(speeds >= 0),
            self,
            "level_speeds_mm_s",
            "must be finite and >= 0",
        )
        require(
            speeds[CONTACT_LEVEL] == 0,
            self,
            "level_speeds_mm_s",
            "level 7 (contact) must be 0 mm/s",
        )
        require(
            np.all(np.diff(speeds) <= 0),
            self,
            "level_speeds_mm_s",
            "must not increase with the level (closer = slower)",
        )
        require_positive(
            self,
            "max_acceleration",
            "max_jerk",
            "stop_max_acceleration",
            "stop_max_jerk",
            "period",
        )
        require_non_negative(self, "resume_hold_time")
        require(
            self.resume_level in range(7),
            self,
            "resume_level",
            "must be a level 0..6",
        )

    @property
    def level_speeds(self):
        """Speeds per level [m/s]."""
        return np.asarray(self.level_speeds_mm_s, dtype=float) * 1e-3


def jerk_limited_stopping_distance(v0, max_acceleration, max_jerk):
    """Distance [m] a jerk-limited stop from speed ``v0`` (zero initial
    acceleration) travels: the time-optimal profile is point-symmetric about
    its middle, so the distance is v0·T/2 with T = v0/a + a/j (or
    2·sqrt(v0/j) when the acceleration limit is not reached)."""
    a, j = max_acceleration, max_jerk
    if v0 >= a * a / j:
        duration = v0 / a + a / j
    else:
        duration = 2.0 * np.sqrt(v0 / j)
    return 0.5 * v0 * duration


class SpeedScaler(LeafSystem):
    """Decoded safety level → jerk-limited path speed command.

    .. pydrake_system::

        name: SpeedScaler
        input_ports:
        - safety_level
        output_ports:
        - path_position
        - path_speed
        - path_acceleration
        - target_speed
        - stopped

    - ``safety_level`` (1,): decoded level 0..7 (sampled every ``period``);
      NaN or a value outside 0..7 is treated as 7 (contact: stop).
    - ``path_position`` (1,) [m]: s, the TCP arc length travelled.
    - ``path_speed`` (1,) [m/s]: ṡ, the commanded TCP linear speed.
    - ``path_acceleration`` (1,) [m/s²]: s̈.
    - ``target_speed`` (1,) [m/s]: the speed the scaler is heading for
      (Table 1's speed of the level, 0 while the contact stop is latched).
    - ``stopped`` (1,): 1 while the contact stop is latched.

    Outputs come from the discrete state (no direct feedthrough). Each
    update builds its own ruckig calculator (about 9 µs): ruckig keeps the
    last input and result, so a calculator kept on the system would be
    shared by every context.

    Args:
      config: SpeedScalerConfig.
      initial_speed: ṡ at t = 0 [m/s] (default: level 0's speed, or 0 when
        ``start_stopped``).
      start_stopped: start with the stop latched, so the robot only moves
        once the skin has reported the safety distance for
        ``resume_hold_time`` (a robot should not start on stale data).
    """

    def __init__(self, config, initial_speed=None, start_stopped=False):
        super().__init__()
        self._config = validate_config(config)
        self._speeds = config.level_speeds
        self._speeds.setflags(write=False)
        self._max_speed = max(float(self._speeds.max()), 1e-3)
        if initial_speed is None:
            initial_speed = 0.0 if start_stopped else self._speeds[0]
        self._level_port = self.DeclareVectorInputPort("safety_level", 1)
        # State: [s, ṡ, s̈, stopped, clear_time, target_speed].
        self._state_index = self.DeclareDiscreteState(
            np.array(
                [
                    0.0,
                    initial_speed,
                    0.0,
                    float(start_stopped),
                    0.0,
                    0.0 if start_stopped else initial_speed,
                ]
            )
        )
        self.DeclarePeriodicDiscreteUpdateEvent(config.period, 0.0, self._Step)
        self.DeclareForcedDiscreteUpdateEvent(self._Step)
        ticket = {self.discrete_state_ticket(self._state_index)}
        for name, index in (
            ("path_position", 0),
            ("path_speed", 1),
            ("path_acceleration", 2),
            ("stopped", 3),
            ("target_speed", 5),
        ):
            self.DeclareVectorOutputPort(
                name, 1, self._make_output(index), prerequisites_of_calc=ticket
            )

    def _make_output(self, index):
        def calc(context, output):
            output.SetAtIndex(
                0, context.get_discrete_state(self._state_index).value()[index]
            )

        return calc

    def _next_state(self, state, level):
        """One update: ``state`` [s, ṡ, s̈, stopped, clear_time, target] →
        the new state, for level ``level``."""
        config = self._config
        if not (np.isfinite(level) and 0 <= level <= 7):
            level = CONTACT_LEVEL
        level = int(round(level))
        s, v, a, stopped, clear_time = state[:5]
        if level == CONTACT_LEVEL:
            stopped, clear_time = 1.0, 0.0
        elif stopped:
            if level <= config.resume_level:
                clear_time += config.period
                if clear_time >= config.resume_hold_time - 1e-12:
                    stopped, clear_time = 0.0, 0.0
            else:
                clear_time = 0.0
        target = 0.0 if stopped else float(self._speeds[level])
        inp = InputParameter(1)
        inp.control_interface = ControlInterface.Velocity
        inp.max_velocity = [self._max_speed]
        inp.target_acceleration = [0.0]
        inp.current_position = [s]
        inp.current_velocity = [v]
        inp.current_acceleration = [a]
        inp.target_velocity = [target]
        if stopped:
            inp.max_acceleration = [config.stop_max_acceleration]
            inp.max_jerk = [config.stop_max_jerk]
        else:
            inp.max_acceleration = [config.max_acceleration]
            inp.max_jerk = [config.max_jerk]
        out = OutputParameter(1)
        result = Ruckig(1, config.period).update(inp, out)
        if result not in (Result.Working, Result.Finished):
            raise RuntimeError(
                f"SpeedScaler: ruckig failed ({result}) from "
                f"s={s}, v={v}, a={a} to {target} m/s"
            )
        v_new, a_new = out.new_velocity[0], out.new_acceleration[0]
        if target == 0.0 and abs(v_new) < 1e-12 and abs(a_new) < 1e-9:
            v_new = a_new = 0.0  # at rest means at rest (no 1e-17 creep)
        new = np.array(
            [out.new_position[0], v_new, a_new, stopped, clear_time, target]
        )
        return new

    def _Step(self, context, discrete_state):
        state = context.get_discrete_state(self._state_index).value().copy()
        level = self._level_port.Eval(context)[0]
        discrete_state.set_value(
            self._state_index, self._next_state(state, level)
        )
