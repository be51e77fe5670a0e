"""Safety levels from the proximity/contact skin, their Gray code on three
digital lines, line skew, and the robot-side decoder (seed §4.3, Table 1).

Seven ranges of the proximity signal give levels 0–6, contact gives level 7.
The HostPC's interfacing microcontroller puts the level on three digital
lines in the Gray code of Table 1; the robot's digital input unit decodes it.

Lines and bits: ``lines = [d0, d1, d2]`` where Table 1 writes the code as the
string ``d2 d1 d0`` (level 1 = "001" has d0 = 1).

Why Gray code (and what it covers)
----------------------------------
The three lines never switch at exactly the same instant (each has its own
delay). While they settle, the decoder sees a mix of old and new bits. With
Gray code, consecutive levels differ in exactly one line, so a change of one
level can only be read as the old or the new level. Precisely: a change
a → b is glitch-free under every skew iff the code words of a and b differ in
one line (Hamming distance 1). For Table 1's Gray code these are all adjacent
steps |a − b| = 1 (the seed's case: a proximity signal moving continuously
crosses one threshold per update) and five further pairs 0↔3, 0↔7, 1↔6, 2↔5,
4↔7 (so free space straight to contact, 0 → 7, is glitch-free as well). The
guarantee also needs each level to be held longer than the spread of the
line delays: two changes in flight at once can mix again (2 → 3 → 4 within
the skew can read 111 = level 5). Other jumps change two or three lines and
*can* show a third level, sometimes a less cautious one than both ends
(5 → 7 = 111 → 100 can read 110 = level 4; 6 → 3 can read level 0) for up to
the delay spread. Natural binary shows wrong levels even on adjacent steps
(3 → 4 = 011 → 100 can read any level). :func:`transient_levels` computes the
transients; ``tests/test_safety_levels.py`` checks the statements above
exhaustively and by property testing.
"""

import dataclasses
from dataclasses import field

import numpy as np
from pydrake.systems.framework import LeafSystem

from closerange.systems.common.config import (
    ConfigError,
    choice,
    require,
    require_positive,
    validate_config,
)

#: Table 1: code word of each safety level, as the integer d2 d1 d0.
GRAY_CODE = (0b000, 0b001, 0b011, 0b010, 0b110, 0b111, 0b101, 0b100)
#: Natural binary, the alternative the seed rejects.
NATURAL_BINARY = tuple(range(8))
CODES = {"gray": GRAY_CODE, "binary": NATURAL_BINARY}
NUM_LINES = 3
CONTACT_LEVEL = 7
#: Table 1's TCP linear speed per level [m/s] (400 ... 0 mm/s).
TABLE1_TCP_SPEED = (0.400, 0.320, 0.260, 0.200, 0.140, 0.080, 0.010, 0.0)


def code_table(code):
    """The level → code-word table for ``code`` ("gray" or "binary")."""
    if code not in CODES:
        raise ConfigError(f"code = {code!r}: must be one of {sorted(CODES)}")
    return CODES[code]


def encode_levels(levels, code="gray"):
    """Levels (any shape, ints 0–7) → lines, shape ``levels.shape + (3,)``,
    ``lines[..., i]`` = bit d_i."""
    table = np.asarray(code_table(code))
    levels = np.asarray(levels)
    if np.any((levels < 0) | (levels > 7)):
        raise ValueError(f"levels must be in 0..7, got {levels!r}")
    words = table[levels.astype(int)]
    return (words[..., None] >> np.arange(NUM_LINES)) & 1


def decode_lines(lines, code="gray"):
    """Lines (``(..., 3)``, values 0/1) → levels (``(...)``)."""
    table = np.asarray(code_table(code))
    inverse = np.empty(8, dtype=int)
    inverse[table] = np.arange(8)
    lines = np.asarray(lines).astype(int)
    words = np.sum(lines << np.arange(NUM_LINES), axis=-1)
    return inverse[words]


def transient_levels(old_level, new_level, line_delays, code="gray"):
    """Every level the decoder reads while the lines switch from
    ``old_level`` to ``new_level``, line i switching ``line_delays[i]``
    seconds after the command (ties switch together). Returned in time order,
    first the old level, last the new one."""
    old_bits = encode_levels(old_level, code)
    new_bits = encode_levels(new_level, code)
    delays = np.asarray(line_delays, dtype=float)
    bits = old_bits.copy()
    seen = [int(decode_lines(bits, code))]
    for delay in np.unique(delays):
        switching = delays == delay
        bits[switching] = new_bits[switching]
        seen.append(int(decode_lines(bits, code)))
    return seen


# --------------------------------------------------------------------------
# Classifier: skin voltages -> level 0..7.


@dataclasses.dataclass
class SafetyLevelConfig:
    """Safety level from the skin signals (seed §4.3).

    The proximity signal is the largest proximity-detector voltage [V].
    Level k (1..6) starts where the signal reaches ``level_thresholds[k-1]``;
    with the skin's default model (0.10 V at 5 cm, ∝ 1/d²) the defaults are
    about 5.0, 4.0, 3.0, 2.2, 1.5 and 0.8 cm from a hand.
    """

    #: Six increasing proximity-signal thresholds [V] starting levels 1..6.
    level_thresholds: list[float] = field(
        default_factory=lambda: [0.10, 0.156, 0.278, 0.517, 1.11, 3.9]
    )
    #: A level is left downwards only when the signal falls below
    #: threshold·(1 − hysteresis) (relative, 0 ≤ h < 1), so noise at a
    #: threshold does not make the level chatter.
    threshold_hysteresis: float = 0.05
    #: Contact when any force element reads at least this much above its
    #: rest voltage [V].
    contact_threshold: float = 0.15
    #: Level output while the skin data are faulty (bus fault, NaN): 7 stops
    #: the robot (fail towards caution).
    fault_level: int = 7
    #: Update period of the HostPC classifier [s].
    period: float = 0.001

    def validate(self):
        thresholds = np.asarray(self.level_thresholds, dtype=float)
        require(
            thresholds.shape == (6,),
            self,
            "level_thresholds",
            "must hold 6 values (levels 1..6)",
        )
        require(
            np.all(np.isfinite(thresholds)) and np.all(thresholds > 0),
            self,
            "level_thresholds",
            "must be finite and > 0",
        )
        require(
            np.all(np.diff(thresholds) > 0),
            self,
            "level_thresholds",
            "must be strictly increasing",
        )
        require(
            0 <= self.threshold_hysteresis < 1,
            self,
            "threshold_hysteresis",
            "must be in [0, 1)",
        )
        require_positive(self, "contact_threshold", "period")
        require(
            self.fault_level in range(8),
            self,
            "fault_level",
            "must be an integer level 0..7",
        )


def classify_levels(proximity_signal, previous_level, thresholds, hysteresis):
    """Levels 0..6 from the proximity signal with downward hysteresis.
    Vectorised over signals; NaN is not handled here (see the system)."""
    thresholds = np.asarray(thresholds)
    signal = np.asarray(proximity_signal)[..., None]
    raw = np.sum(signal >= thresholds, axis=-1)
    lowered = np.sum(signal >= thresholds * (1 - hysteresis), axis=-1)
    return np.maximum(raw, np.minimum(previous_level, lowered))


class SafetyLevelClassifier(LeafSystem):
    """Skin voltages → safety level 0–7 (seed §4.3, Table 1).

    .. pydrake_system::

        name: SafetyLevelClassifier
        input_ports:
        - skin_voltages
        - skin_fault
        output_ports:
        - safety_level
        - proximity_signal
        - contact
        - fault

    - ``skin_voltages`` (n,) [V]: every element's reading (the skin bus
      decoder's output; NaN marks an element without valid data).
    - ``skin_fault`` (1,): nonzero when the skin data cannot be trusted.
    - ``safety_level`` (1,): 0..6 from the proximity signal, 7 on contact,
      ``fault_level`` on a fault. Held between updates (period ``period``).
    - ``proximity_signal`` (1,) [V]: max over the proximity detectors.
    - ``contact`` (1,): 1 when a force element is above ``contact_threshold``.
    - ``fault`` (1,): 1 when the level is ``fault_level`` because of a
      fault or NaN reading.

    Args:
      config: SafetyLevelConfig.
      proximity_indices: indices into ``skin_voltages`` of the proximity
        detector elements.
      force_indices: indices of the contact-force elements.
      force_rest_voltages: each force element's rest voltage [V] (scalar or
        one per force element).
    """

    def __init__(
        self,
        config,
        proximity_indices,
        force_indices,
        force_rest_voltages=0.0,
        num_elements=None,
    ):
        super().__init__()
        self._config = validate_config(config)
        self._proximity_indices = np.asarray(proximity_indices, dtype=int)
        self._force_indices = np.asarray(force_indices, dtype=int)
        if num_elements is None:
            num_elements = int(
                max(
                    self._proximity_indices.max(initial=-1),
                    self._force_indices.max(initial=-1),
                )
                + 1
            )
        self._num_elements = num_elements
        self._force_rest = np.broadcast_to(
            np.asarray(force_rest_voltages, dtype=float),
            self._force_indices.shape,
        ).copy()
        self._thresholds = np.asarray(config.level_thresholds, dtype=float)
        self._voltages_port = self.DeclareVectorInputPort(
            "skin_voltages", num_elements
        )
        self._fault_port = self.DeclareVectorInputPort("skin_fault", 1)
        # State: [level, proximity_signal, contact, fault].
        self._state_index = self.DeclareDiscreteState(
            np.array([config.fault_level, np.nan, 0.0, 1.0])
        )
        self.DeclarePeriodicDiscreteUpdateEvent(
            config.period, 0.0, self._UpdateLevel
        )
        self.DeclareInitializationDiscreteUpdateEvent(self._UpdateLevel)
        self.DeclareForcedDiscreteUpdateEvent(self._UpdateLevel)
        for name, index in (
            ("safety_level", 0),
            ("proximity_signal", 1),
            ("contact", 2),
            ("fault", 3),
        ):
            self.DeclareVectorOutputPort(
                name,
                1,
                self._make_output(index),
                prerequisites_of_calc={
                    self.discrete_state_ticket(self._state_index)
                },
            )

    def _make_output(self, index):
        def calc(context, output):
            output.SetAtIndex(
                0, context.get_discrete_state(self._state_index).value()[index]
            )

        return calc

    def compute_state(self, voltages, fault, previous_level):
        """[level, proximity_signal, contact, fault] from one reading."""
        config = self._config
        prox = voltages[self._proximity_indices]
        force = voltages[self._force_indices] - self._force_rest
        bad = (
            bool(fault)
            or not np.all(np.isfinite(prox))
            or not np.all(np.isfinite(force))
        )
        signal = float(np.max(prox)) if prox.size else 0.0
        finite_force = force[np.isfinite(force)]
        contact = bool(finite_force.size) and bool(
            np.max(finite_force) >= config.contact_threshold
        )
        if bad:
            return np.array([config.fault_level, signal, float(contact), 1.0])
        if contact:
            return np.array([CONTACT_LEVEL, signal, 1.0, 0.0])
        previous = min(int(previous_level), 6)
        level = int(
            classify_levels(
                signal, previous, self._thresholds, config.threshold_hysteresis
            )
        )
        return np.array([level, signal, 0.0, 0.0])

    def _UpdateLevel(self, context, discrete_state):
        voltages = np.asarray(self._voltages_port.Eval(context), dtype=float)
        fault = self._fault_port.Eval(context)[0]
        previous = context.get_discrete_state(self._state_index).value()[0]
        discrete_state.set_value(
            self._state_index, self.compute_state(voltages, fault, previous)
        )


# --------------------------------------------------------------------------
# Lines with skew, and the decoder.


@dataclasses.dataclass
class SafetyLinesConfig:
    """The three digital lines between the interfacing module and the robot."""

    #: "gray" (Table 1) or "binary" (natural binary, for comparison).
    code: str = choice("gray", "binary")
    #: Delay of each line d0, d1, d2 [s]: from the level command to the line
    #: switching at the robot's input (microcontroller, level converter, PLC
    #: input filter). Rounded to multiples of ``period``.
    line_delays: list[float] = field(
        default_factory=lambda: [0.0, 0.002, 0.004]
    )
    #: Sampling period of the line model [s].
    period: float = 0.0005

    def validate(self):
        require(
            len(self.line_delays) == NUM_LINES,
            self,
            "line_delays",
            "must hold 3 delays (lines d0, d1, d2)",
        )
        require(
            all(np.isfinite(d) and d >= 0 for d in self.line_delays),
            self,
            "line_delays",
            "must be finite and >= 0 [s]",
        )
        require_positive(self, "period")


class SafetyLineEncoder(LeafSystem):
    """Level → three digital lines with per-line switching delays.

    .. pydrake_system::

        name: SafetyLineEncoder
        input_ports:
        - safety_level
        output_ports:
        - lines

    - ``safety_level`` (1,): level 0..7 (sampled every ``period``; a value
      outside 0..7 or NaN is sent as level 7, stop).
    - ``lines`` (3,): [d0, d1, d2] in {0, 1}; line i shows the code word of
      the level sampled ``round(line_delays[i]/period)`` periods earlier.
    """

    def __init__(self, config, initial_level=CONTACT_LEVEL):
        super().__init__()
        self._config = validate_config(config)
        if initial_level not in range(8):
            raise ConfigError(
                f"SafetyLineEncoder initial_level = {initial_level!r}: must "
                "be a level 0..7"
            )
        self._table = np.asarray(code_table(config.code))
        self._delay_steps = np.array(
            [int(round(d / config.period)) for d in config.line_delays]
        )
        history = int(self._delay_steps.max()) + 1
        self._level_port = self.DeclareVectorInputPort("safety_level", 1)
        # State: code words of the last `history` samples, newest first.
        self._state_index = self.DeclareDiscreteState(
            np.full(history, float(self._table[initial_level]))
        )
        self.DeclarePeriodicDiscreteUpdateEvent(
            config.period, 0.0, self._Shift
        )
        self.DeclareForcedDiscreteUpdateEvent(self._Shift)
        self.DeclareVectorOutputPort(
            "lines",
            NUM_LINES,
            self.CalcLines,
            prerequisites_of_calc={
                self.discrete_state_ticket(self._state_index)
            },
        )

    def _Shift(self, context, discrete_state):
        level = self._level_port.Eval(context)[0]
        if not (np.isfinite(level) and 0 <= level <= 7):
            level = CONTACT_LEVEL
        words = context.get_discrete_state(self._state_index).value()
        shifted = np.empty_like(words)
        shifted[1:] = words[:-1]
        shifted[0] = self._table[int(round(level))]
        discrete_state.set_value(self._state_index, shifted)

    def CalcLines(self, context, output):
        words = context.get_discrete_state(self._state_index).value()
        delayed = words[self._delay_steps].astype(int)
        output.SetFromVector(
            ((delayed >> np.arange(NUM_LINES)) & 1).astype(float)
        )


class SafetyLineDecoder(LeafSystem):
    """Three digital lines → level (robot side).

    .. pydrake_system::

        name: SafetyLineDecoder
        input_ports:
        - lines
        output_ports:
        - safety_level

    - ``lines`` (3,): [d0, d1, d2], a line is high at ≥ 0.5.
    - ``safety_level`` (1,): the decoded level; a NaN line decodes to 7
      (stop), never to a free level.

    Args:
      config: SafetyLinesConfig of the lines it reads (``code`` is used;
        the delays are the lines' own).
    """

    def __init__(self, config):
        super().__init__()
        self._code = validate_config(config).code
        self._lines_port = self.DeclareVectorInputPort("lines", NUM_LINES)
        self.DeclareVectorOutputPort("safety_level", 1, self.CalcLevel)

    def CalcLevel(self, context, output):
        lines = np.asarray(self._lines_port.Eval(context))
        if not np.all(np.isfinite(lines)):
            output.SetAtIndex(0, CONTACT_LEVEL)
            return
        output.SetAtIndex(0, float(decode_lines(lines >= 0.5, self._code)))
