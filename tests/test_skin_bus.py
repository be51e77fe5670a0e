import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, VectorLogSink

from closerange.systems.common.config import ConfigError, load_config
from closerange.systems.skin.skin_bus import (
    FRAME_BYTES,
    SkinBusConfig,
    SkinBusDecoder,
    SkinBusEncoder,
    crc8,
    decode_frames,
    encode_frames,
    inject_faults,
)


def crc8_bitwise(message):
    """Reference CRC: polynomial division bit by bit, MSB first, on the
    message with the 0xFF initial value XORed into its first byte."""
    register = 0xFF
    for byte in message:
        for bit in range(7, -1, -1):
            feedback = ((register >> 7) & 1) ^ ((byte >> bit) & 1)
            register = (register << 1) & 0xFF
            if feedback:
                register ^= 0x07
    return register


def test_crc_matches_bitwise_reference():
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, size=(50, 17), dtype=np.uint8)
    assert np.array_equal(
        crc8(frames), [crc8_bitwise(list(f)) for f in frames]
    )


def test_round_trip():
    rng = np.random.default_rng(1)
    counts = rng.integers(0, 1024, size=49)
    data = encode_frames(counts, sequence=17)
    assert data.shape == (7 * FRAME_BYTES,)
    decoded, valid, sequence = decode_frames(data, 7)
    assert valid.all() and np.all(sequence == 17)
    assert np.array_equal(decoded, counts)


def test_every_single_bit_flip_and_short_burst_is_detected():
    # CRC-8 with x^8+x^2+x+1 detects all single-bit errors and all bursts
    # up to 8 bits; check every one in a frame (exhaustive, 144 positions).
    rng = np.random.default_rng(2)
    frame = encode_frames(rng.integers(0, 1024, size=7), sequence=3)
    for start in range(FRAME_BYTES * 8):
        for length in range(1, 9):
            if start + length > FRAME_BYTES * 8:
                continue
            for pattern in (1, (1 << length) - 1, 1 | (1 << (length - 1))):
                corrupted = frame.copy()
                for b in range(length):
                    if pattern >> b & 1:
                        bit = start + b
                        corrupted[bit // 8] ^= 1 << (7 - bit % 8)
                counts, valid, _ = decode_frames(corrupted, 1)
                assert not valid[0], (start, length, pattern)
                assert np.all(np.isnan(counts))


def test_missing_zero_and_stale_frames_are_rejected():
    counts = np.zeros(14, dtype=int)  # "nothing near" readings
    data = encode_frames(counts, sequence=5)
    ok, valid, seq = decode_frames(data, 2)
    assert valid.all()
    for blank in (0x00, 0xFF):
        bad = data.copy()
        bad[FRAME_BYTES:] = blank  # module 1 silent
        c, valid, _ = decode_frames(bad, 2)
        assert list(valid) == [True, False]
        assert np.all(np.isnan(c[7:])) and np.all(c[:7] == 0)
    # Same counter as last time: stale.
    _, valid, _ = decode_frames(data, 2, last_sequence=[5, 4])
    assert list(valid) == [False, True]
    # Swapped modules: wrong address.
    swapped = np.concatenate([data[FRAME_BYTES:], data[:FRAME_BYTES]])
    assert not decode_frames(swapped, 2)[1].any()
    # NaN or non-byte values on the port.
    weird = data.astype(float)
    weird[3] = np.nan
    weird[FRAME_BYTES + 4] = 300.0
    assert not decode_frames(weird, 2)[1].any()


def test_chain_in_simulation_flags_exactly_the_injected_faults():
    config = SkinBusConfig(
        num_modules=7,
        period=0.001,
        corrupt_probability=0.05,
        drop_probability=0.05,
        random_seed=11,
    )
    counts = np.arange(49) * 20 % 1024
    builder = DiagramBuilder()
    source = builder.AddSystem(ConstantVectorSource(counts.astype(float)))
    encoder = builder.AddSystem(SkinBusEncoder(config))
    decoder = builder.AddSystem(SkinBusDecoder(config))
    builder.Connect(
        source.get_output_port(), encoder.GetInputPort("adc_counts")
    )
    builder.Connect(
        encoder.GetOutputPort("bus_bytes"), decoder.GetInputPort("bus_bytes")
    )
    valid_log = builder.AddSystem(VectorLogSink(7, publish_period=0.001))
    volts_log = builder.AddSystem(VectorLogSink(49, publish_period=0.001))
    builder.Connect(
        decoder.GetOutputPort("module_valid"), valid_log.get_input_port()
    )
    builder.Connect(
        decoder.GetOutputPort("skin_voltages"), volts_log.get_input_port()
    )
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.3)
    root = simulator.get_context()
    valid = valid_log.GetLog(valid_log.GetMyContextFromRoot(root)).data()
    volts = volts_log.GetLog(volts_log.GetMyContextFromRoot(root)).data()
    # Ground truth of the injection: encoder sample k (time k·period) is
    # decoded at k+1 and logged (state before the update) at k+2.
    clean = encode_frames(counts, 0).reshape(7, FRAME_BYTES)
    expected = np.zeros((7, valid.shape[1]), dtype=bool)
    for column in range(2, valid.shape[1]):
        k = column - 2
        frame = clean.copy()
        frame[:, 2] = k & 0xFF
        frame[:, 17] = crc8(frame[:, :17])
        sent = inject_faults(frame.ravel(), config, k).reshape(7, FRAME_BYTES)
        expected[:, column] = np.all(sent == frame, axis=1)
    assert np.array_equal(valid[:, 2:] > 0.5, expected[:, 2:])
    assert (~expected[:, 2:]).sum() > 20  # faults did happen
    # Accepted modules carry the true voltages; rejected ones NaN, never 0.
    truth = counts * 5.0 / 1023
    good = np.repeat(valid > 0.5, 7, axis=0)
    assert np.allclose(
        volts[good], np.broadcast_to(truth[:, None], volts.shape)[good]
    )
    assert np.all(np.isnan(volts[~good]))


def test_decoder_starts_faulted():
    config = SkinBusConfig(num_modules=2)
    decoder = SkinBusDecoder(config)
    context = decoder.CreateDefaultContext()
    assert decoder.GetOutputPort("skin_fault").Eval(context)[0] == 1.0


def test_config_errors():
    with pytest.raises(ConfigError, match="drop_probability"):
        load_config(SkinBusConfig, data="drop_probability: 1.5")
    with pytest.raises(ConfigError, match="num_modules"):
        load_config(SkinBusConfig, data="num_modules: 0")
