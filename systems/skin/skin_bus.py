"""The skin's daisy-chained SPI bus: module frames, checksum, decoder
(seed §4.1: "taxels are organized in arrays of 7 elements for each module,
which is equipped with a MPU ... 10 bit ... SPI serial interface that supports
the daisy-chain configuration").

Frame of one module (``FRAME_BYTES`` = 18 bytes)::

    0      start of frame 0xA5
    1      module address (0 .. num_modules-1, position in the chain)
    2      sequence counter (increments every sample, mod 256)
    3..16  7 readings, 10-bit ADC counts, big-endian 2 bytes each
           (high byte ≤ 0x03)
    17     CRC-8 (polynomial 0x07, initial value 0xFF) of bytes 0..16

The master reads ``num_modules`` frames back to back. A module that does not
answer leaves the MISO line idle high (0xFF bytes). The decoder rejects a
frame with a wrong start byte, address, checksum, an out-of-range reading,
or a sequence counter that did not advance (a stale/frozen module); the
readings of a rejected frame are NaN and ``skin_fault`` is raised, so a
corrupted or missing frame is never read as "nothing near" (all-zero and
all-0xFF frames both fail the CRC, which starts at 0xFF).
"""

import dataclasses

import numpy as np
from pydrake.systems.framework import LeafSystem

from closerange.systems.common.config import (
    require,
    require_positive,
    validate_config,
)

START_OF_FRAME = 0xA5
READINGS_PER_MODULE = 7
FRAME_BYTES = 3 + 2 * READINGS_PER_MODULE + 1
ADC_MAX_COUNT = 1023


def _crc8_table(polynomial=0x07):
    table = np.zeros(256, dtype=np.uint8)
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ polynomial) if crc & 0x80 else (crc << 1)
            crc &= 0xFF
        table[byte] = crc
    return table


CRC8_TABLE = _crc8_table()


def crc8(frames):
    """CRC-8/0x07, init 0xFF, of each row of ``frames`` (uint8, (M, L))."""
    frames = np.asarray(frames, dtype=np.uint8)
    crc = np.full(frames.shape[0], 0xFF, dtype=np.uint8)
    for column in range(frames.shape[1]):  # bytes of a frame, not samples
        crc = CRC8_TABLE[crc ^ frames[:, column]]
    return crc


def encode_frames(counts, sequence):
    """ADC counts ((M·7,) ints 0..1023) → the chain's bytes ((M·18,)
    uint8), frame m from module m, all with sequence counter ``sequence``."""
    counts = np.asarray(counts)
    if counts.size % READINGS_PER_MODULE:
        raise ValueError(
            f"counts has {counts.size} readings: must be a "
            f"multiple of {READINGS_PER_MODULE}"
        )
    if np.any((counts < 0) | (counts > ADC_MAX_COUNT)):
        raise ValueError("counts must be 10-bit ADC counts 0..1023")
    counts = counts.astype(np.int64).reshape(-1, READINGS_PER_MODULE)
    num_modules = counts.shape[0]
    frames = np.empty((num_modules, FRAME_BYTES), dtype=np.uint8)
    frames[:, 0] = START_OF_FRAME
    frames[:, 1] = np.arange(num_modules)
    frames[:, 2] = int(sequence) & 0xFF
    frames[:, 3:17:2] = counts >> 8
    frames[:, 4:17:2] = counts & 0xFF
    frames[:, 17] = crc8(frames[:, :17])
    return frames.ravel()


def decode_frames(bus_bytes, num_modules, last_sequence=None):
    """The chain's bytes → (counts (M·7,) float with NaN for rejected
    frames, module_valid (M,) bool, sequence (M,) int).

    ``last_sequence`` (M,) (or None): a frame whose counter equals the
    module's last accepted counter is stale and rejected."""
    data = np.asarray(bus_bytes, dtype=float)
    if data.shape != (num_modules * FRAME_BYTES,):
        raise ValueError(
            f"bus_bytes has shape {data.shape}: expected "
            f"({num_modules * FRAME_BYTES},)"
        )
    finite = np.isfinite(data).reshape(num_modules, FRAME_BYTES).all(axis=1)
    in_range = (
        ((data >= 0) & (data <= 255) & (data == np.round(data)))
        .reshape(num_modules, FRAME_BYTES)
        .all(axis=1)
    )
    frames = (
        np.where(np.isfinite(data), data, 0)
        .clip(0, 255)
        .astype(np.uint8)
        .reshape(num_modules, FRAME_BYTES)
    )
    high = frames[:, 3:17:2].astype(np.int64)
    low = frames[:, 4:17:2].astype(np.int64)
    valid = (
        finite
        & in_range
        & (frames[:, 0] == START_OF_FRAME)
        & (frames[:, 1] == np.arange(num_modules))
        & (crc8(frames[:, :17]) == frames[:, 17])
        & np.all(high <= (ADC_MAX_COUNT >> 8), axis=1)
    )
    sequence = frames[:, 2].astype(np.int64)
    if last_sequence is not None:
        valid &= sequence != np.asarray(last_sequence)
    counts = ((high << 8) | low).astype(float)
    counts[~valid] = np.nan
    return counts.ravel(), valid, sequence


@dataclasses.dataclass
class SkinBusConfig:
    """The SPI chain and its (test/scenario) fault injection."""

    #: Modules in the chain (the seed's sensor: 7).
    num_modules: int = 7
    #: Sampling period of the chain [s] (one frame per module per period).
    period: float = 0.001
    #: ADC reference voltage [V]: count 1023 = ``adc_reference_voltage``.
    adc_reference_voltage: float = 5.0
    #: Probability per frame that one random bit flips in transit.
    corrupt_probability: float = 0.0
    #: Probability per frame that the module does not answer (0xFF bytes).
    drop_probability: float = 0.0
    #: Seed of the fault injection.
    random_seed: int = 0

    def validate(self):
        require(
            isinstance(self.num_modules, int) and self.num_modules >= 1,
            self,
            "num_modules",
            "must be an integer >= 1",
        )
        require_positive(self, "period", "adc_reference_voltage")
        for name in ("corrupt_probability", "drop_probability"):
            value = getattr(self, name)
            require(0.0 <= value <= 1.0, self, name, "must be in [0, 1]")


def inject_faults(bus_bytes, config, step):
    """Flips one bit / blanks frames at the configured rates,
    deterministically from (random_seed, step)."""
    if config.corrupt_probability == 0 and config.drop_probability == 0:
        return bus_bytes
    rng = np.random.default_rng([config.random_seed, int(step)])
    frames = bus_bytes.reshape(config.num_modules, FRAME_BYTES).copy()
    corrupt = rng.random(config.num_modules) < config.corrupt_probability
    bit = rng.integers(0, FRAME_BYTES * 8, size=config.num_modules)
    rows = np.nonzero(corrupt)[0]
    frames[rows, bit[rows] // 8] ^= (1 << (bit[rows] % 8)).astype(np.uint8)
    drop = rng.random(config.num_modules) < config.drop_probability
    frames[drop] = 0xFF
    return frames.ravel()


class SkinBusEncoder(LeafSystem):
    """The modules' microcontrollers: ADC counts → frames on the SPI chain.

    .. pydrake_system::

        name: SkinBusEncoder
        input_ports:
        - adc_counts
        output_ports:
        - bus_bytes

    - ``adc_counts`` (M·7,): 10-bit counts (0..1023), element 7m+e is
      element e of module m. Values are rounded and clipped to 0..1023;
      a NaN count makes that module send no frame (0xFF), so the decoder
      flags it.
    - ``bus_bytes`` (M·18,): byte values 0..255 as doubles, the frames of
      the last sample (updated every ``period``, sequence = sample index).
    """

    def __init__(self, config):
        super().__init__()
        self._config = validate_config(config)
        n = config.num_modules * READINGS_PER_MODULE
        self._counts_port = self.DeclareVectorInputPort("adc_counts", n)
        initial = np.full(config.num_modules * FRAME_BYTES, 0xFF, float)
        self._state_index = self.DeclareDiscreteState(initial)
        self.DeclarePeriodicDiscreteUpdateEvent(
            config.period, 0.0, self._SendFrames
        )
        self.DeclareForcedDiscreteUpdateEvent(self._SendFrames)
        self.DeclareVectorOutputPort(
            "bus_bytes",
            initial.size,
            self.CalcBusBytes,
            prerequisites_of_calc={
                self.discrete_state_ticket(self._state_index)
            },
        )

    def _SendFrames(self, context, discrete_state):
        step = int(round(context.get_time() / self._config.period))
        counts = np.asarray(self._counts_port.Eval(context), dtype=float)
        missing = ~np.isfinite(counts).reshape(-1, READINGS_PER_MODULE).all(
            axis=1
        )
        clean = np.clip(np.round(np.nan_to_num(counts)), 0, ADC_MAX_COUNT)
        data = encode_frames(clean.astype(np.int64), step)
        data = data.reshape(self._config.num_modules, FRAME_BYTES)
        data[missing] = 0xFF
        data = inject_faults(data.ravel(), self._config, step)
        discrete_state.set_value(self._state_index, data.astype(float))

    def CalcBusBytes(self, context, output):
        output.SetFromVector(
            context.get_discrete_state(self._state_index).value()
        )


class SkinBusDecoder(LeafSystem):
    """The master: frames on the SPI chain → element voltages + fault flag.

    .. pydrake_system::

        name: SkinBusDecoder
        input_ports:
        - bus_bytes
        output_ports:
        - skin_voltages
        - skin_fault
        - module_valid

    - ``bus_bytes`` (M·18,): the chain's bytes (see module docstring).
    - ``skin_voltages`` (M·7,) [V]: counts·V_ref/1023 of the last sample;
      NaN for every element of a rejected frame.
    - ``skin_fault`` (1,): 1 when any frame of the last sample was rejected
      (wrong start/address/CRC, out of range, stale counter, missing).
      Starts at 1 until the first good sample.
    - ``module_valid`` (M,): 1 per module whose last frame was accepted.

    Samples every ``period`` (one period behind the encoder when both update
    at the same instants: Drake updates see the state before the update).
    """

    def __init__(self, config):
        super().__init__()
        self._config = validate_config(config)
        m = config.num_modules
        n = m * READINGS_PER_MODULE
        self._bytes_port = self.DeclareVectorInputPort(
            "bus_bytes", m * FRAME_BYTES
        )
        # State: [last_sequence (M), voltages (n), fault, valid (M)].
        initial = np.concatenate(
            [np.full(m, -1.0), np.full(n, np.nan), [1.0], np.zeros(m)]
        )
        self._state_index = self.DeclareDiscreteState(initial)
        self.DeclarePeriodicDiscreteUpdateEvent(
            config.period, 0.0, self._ReadFrames
        )
        self.DeclareForcedDiscreteUpdateEvent(self._ReadFrames)
        ticket = {self.discrete_state_ticket(self._state_index)}
        self._slices = {
            "skin_voltages": slice(m, m + n),
            "skin_fault": slice(m + n, m + n + 1),
            "module_valid": slice(m + n + 1, 2 * m + n + 1),
        }
        for name, part in self._slices.items():
            self.DeclareVectorOutputPort(
                name,
                part.stop - part.start,
                self._make_output(part),
                prerequisites_of_calc=ticket,
            )

    def _make_output(self, part):
        def calc(context, output):
            output.SetFromVector(
                context.get_discrete_state(self._state_index).value()[part]
            )

        return calc

    def _ReadFrames(self, context, discrete_state):
        m = self._config.num_modules
        state = context.get_discrete_state(self._state_index).value()
        last = state[:m]
        counts, valid, sequence = decode_frames(
            self._bytes_port.Eval(context), m, last_sequence=last
        )
        volts = counts * (self._config.adc_reference_voltage / ADC_MAX_COUNT)
        new_last = np.where(valid, sequence, last)
        discrete_state.set_value(
            self._state_index,
            np.concatenate(
                [
                    new_last,
                    volts,
                    [float(not valid.all())],
                    valid.astype(float),
                ]
            ),
        )
