import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from closerange.systems.common.config import ConfigError, load_config
from closerange.systems.skin.safety_levels import (
    GRAY_CODE,
    SafetyLevelClassifier,
    SafetyLevelConfig,
    SafetyLineDecoder,
    SafetyLineEncoder,
    SafetyLinesConfig,
    classify_levels,
    decode_lines,
    encode_levels,
    transient_levels,
)
from tests.reference.safety_lines import observed_levels_under_skew

# Table 1 of the seed, as printed (d2 d1 d0).
TABLE1 = ["000", "001", "011", "010", "110", "111", "101", "100"]


def brute_force_transients(old_word, new_word):
    """All words readable while switching old → new in any line order:
    every word that takes each line from either old or new (independent of
    transient_levels: subsets instead of delay orderings)."""
    changed = old_word ^ new_word
    words = set()
    for subset in range(8):
        if subset & ~changed:
            continue
        words.add(old_word ^ subset)
    return words


def test_codes_are_table_1():
    for level, text in enumerate(TABLE1):
        bits = encode_levels(level, "gray")
        assert "".join(str(b) for b in bits[::-1]) == text
        assert decode_lines(bits, "gray") == level
    assert np.array_equal(
        decode_lines(encode_levels(np.arange(8), "binary"), "binary"),
        np.arange(8),
    )


@pytest.mark.parametrize("code", ["gray", "binary"])
def test_transients_match_brute_force(code):
    table = np.array(GRAY_CODE if code == "gray" else range(8))
    inverse = np.argsort(table)
    for a, b in itertools.product(range(8), repeat=2):
        seen = set()
        for order in itertools.permutations(range(3)):
            delays = np.empty(3)
            delays[list(order)] = [0.0, 1e-3, 2e-3]
            seen |= set(transient_levels(a, b, delays, code))
        reference = {
            int(inverse[w])
            for w in brute_force_transients(int(table[a]), int(table[b]))
        }
        # Orderings with ties add nothing: their words are a subset.
        assert seen == reference, (a, b)


def test_gray_is_glitch_free_exactly_for_hamming_one_pairs():
    glitch_free = set()
    for a, b in itertools.permutations(range(8), 2):
        words = brute_force_transients(GRAY_CODE[a], GRAY_CODE[b])
        if words == {GRAY_CODE[a], GRAY_CODE[b]}:
            glitch_free.add(frozenset((a, b)))
    adjacent = {frozenset((a, a + 1)) for a in range(7)}
    assert adjacent <= glitch_free
    extra = {tuple(sorted(p)) for p in glitch_free - adjacent}
    assert extra == {(0, 3), (0, 7), (1, 6), (2, 5), (4, 7)}


def test_binary_glitches_on_adjacent_steps_and_gray_on_jumps():
    # 3 -> 4 in binary (011 -> 100): d2 first reads 111 = 7, d0 first 010 = 2.
    assert 7 in transient_levels(3, 4, [2e-3, 1e-3, 0.0], "binary")
    assert 2 in transient_levels(3, 4, [0.0, 1e-3, 2e-3], "binary")
    # Gray, jump 5 -> 7 (111 -> 100): d0 before d1 reads 110 = level 4, a
    # less cautious level than both ends.
    assert transient_levels(5, 7, [0.0, 1e-3, 0.0], "gray") == [5, 4, 7]


@st.composite
def adjacent_level_sequences(draw):
    delays = draw(st.lists(st.floats(0.0, 5e-3), min_size=3, max_size=3))
    spread = max(delays) - min(delays)
    steps = draw(st.lists(st.sampled_from([-1, 1]), min_size=1, max_size=30))
    start = draw(st.integers(0, 7))
    levels = [start]
    for step in steps:
        nxt = levels[-1] + step
        levels.append(nxt if 0 <= nxt <= 7 else levels[-1] - step)
    # Each level held longer than the delay spread (strictly).
    holds = draw(
        st.lists(
            st.floats(1e-4, 20e-3), min_size=len(steps), max_size=len(steps)
        )
    )
    change_times = np.concatenate(
        [[0.0], np.cumsum([spread + h for h in holds])]
    )
    return np.array(levels), change_times, np.array(delays)


@settings(max_examples=300, deadline=None)
@given(adjacent_level_sequences())
def test_gray_transients_are_old_or_new_level(sequence):
    levels, change_times, delays = sequence
    # Dense samples plus the exact switching instants of every line.
    samples = np.unique(
        np.concatenate(
            [
                np.linspace(-1e-3, change_times[-1] + 10e-3, 4000),
                (change_times[:, None] + delays[None, :]).ravel(),
                (change_times[:, None] + delays[None, :]).ravel() - 1e-9,
            ]
        )
    )
    observed = observed_levels_under_skew(
        change_times, levels, delays, samples, "gray"
    )

    # The lines carry commands between t - max(delay) and t - min(delay);
    # holds longer than the spread mean that is at most one change: the
    # "old" level (commanded at t - max delay) and the "new" one.
    def commanded(times):
        k = np.searchsorted(change_times, times, side="right") - 1
        return levels[np.maximum(k, 0)]

    old = commanded(samples - delays.max())
    new = commanded(samples - delays.min())
    assert np.all(np.abs(old - new) <= 1)
    assert np.all((observed == old) | (observed == new))


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 6), st.permutations([0.0, 1e-3, 2e-3]))
def test_binary_some_adjacent_step_glitches_for_any_skew(level, delays):
    """Natural binary under any ordering of distinct line delays: some
    adjacent step shows a third level (the problem the seed avoids), and
    3 -> 4, which changes all three lines, always shows two of them."""
    glitches = [
        set(transient_levels(a, a + 1, delays, "binary")) - {a, a + 1}
        for a in range(7)
    ]
    assert any(glitches)
    # 3 -> 4 changes all three lines; with distinct delays it always shows
    # two intermediate words, neither 3 nor 4.
    assert len(set(transient_levels(3, 4, delays, "binary")) - {3, 4}) == 2


def test_rapid_adjacent_changes_within_the_skew_can_glitch_in_gray():
    # 2 -> 3 at t=0 (d0 switches after 4 ms), 3 -> 4 at t=1 ms (d2 after 0).
    observed = observed_levels_under_skew(
        [0.0, 1e-3, 2e-3],
        [2, 3, 4],
        [4e-3, 0.0, 0.0],
        np.array([2.5e-3]),
        "gray",
    )
    assert observed[0] == 5


def test_encoder_system_matches_reference_model():
    config = SafetyLinesConfig(
        code="gray", line_delays=[0.0015, 0.0, 0.003], period=0.0005
    )
    rng = np.random.default_rng(3)
    steps = rng.choice([-1, 1], size=40)
    levels = np.clip(3 + np.cumsum(steps), 0, 7)
    change_steps = np.cumsum(rng.integers(1, 12, size=levels.size))
    change_times = change_steps * config.period

    # Step the encoder by hand: sample k at t_k = k·period (a forced update
    # runs the same handler as the periodic event), then read the decoded
    # lines, which hold until t_{k+1}.
    encoder = SafetyLineEncoder(config, initial_level=3)
    decoder = SafetyLineDecoder(SafetyLinesConfig())
    enc_context = encoder.CreateDefaultContext()
    dec_context = decoder.CreateDefaultContext()
    num_steps = int(change_steps[-1]) + 20
    t = np.arange(num_steps) * config.period
    command_index = (
        np.searchsorted(change_steps, np.arange(num_steps), side="right") - 1
    )
    commanded = np.where(
        command_index >= 0, levels[np.maximum(command_index, 0)], 3
    )
    logged = np.empty(num_steps, dtype=int)
    for k in range(num_steps):
        encoder.GetInputPort("safety_level").FixValue(
            enc_context, [commanded[k]]
        )
        state = enc_context.get_mutable_discrete_state()
        encoder.CalcForcedDiscreteVariableUpdate(enc_context, state)
        enc_context.SetDiscreteState(state.get_vector().value().copy())
        decoder.GetInputPort("lines").FixValue(
            dec_context, encoder.GetOutputPort("lines").Eval(enc_context)
        )
        logged[k] = decoder.GetOutputPort("safety_level").Eval(dec_context)[0]
    # The reference model of the same command sequence (initial level 3
    # before the first change), sampled just after each t_k.
    reference = observed_levels_under_skew(
        np.concatenate([[-1.0], change_times]),
        np.concatenate([[3], levels]),
        config.line_delays,
        t + 1e-6,
        "gray",
    )
    assert np.array_equal(logged, reference)
    # And the decoded sequence did show the skew (lagging levels).
    assert not np.array_equal(logged, commanded)


def test_decoder_nan_line_is_stop():
    decoder = SafetyLineDecoder(SafetyLinesConfig())
    context = decoder.CreateDefaultContext()
    decoder.GetInputPort("lines").FixValue(context, [0.0, np.nan, 0.0])
    assert decoder.GetOutputPort("safety_level").Eval(context)[0] == 7
    decoder.GetInputPort("lines").FixValue(context, [1.0, 0.0, 1.0])  # 101
    assert decoder.GetOutputPort("safety_level").Eval(context)[0] == 6


def _classify(classifier, context, voltages, fault=0.0):
    classifier.get_input_port(0).FixValue(context, voltages)
    classifier.get_input_port(1).FixValue(context, [fault])
    state = context.get_mutable_discrete_state()
    classifier.CalcForcedDiscreteVariableUpdate(context, state)
    context.SetDiscreteState(state.get_vector().value().copy())
    return [
        classifier.GetOutputPort(name).Eval(context)[0]
        for name in ("safety_level", "proximity_signal", "contact", "fault")
    ]


def test_classifier_levels_hysteresis_contact_and_fault():
    config = SafetyLevelConfig()
    thresholds = np.array(config.level_thresholds)
    prox, force = [0, 1], [2, 3, 4]
    classifier = SafetyLevelClassifier(
        config, prox, force, force_rest_voltages=0.5
    )
    context = classifier.CreateDefaultContext()
    rest = np.array([0.0, 0.0, 0.5, 0.5, 0.5])
    # Rising signal: the level is the number of thresholds reached (brute
    # force: count by hand per threshold).
    for signal in np.linspace(0.0, 5.0, 200):
        v = rest.copy()
        v[1] = signal
        level = _classify(classifier, context, v)[0]
        assert level == sum(1 for th in thresholds if signal >= th)
    # Falling just below threshold 3 (within the hysteresis) keeps level 3.
    v = rest.copy()
    v[0] = thresholds[2] * 1.001
    assert _classify(classifier, context, v)[0] == 3
    v[0] = thresholds[2] * (1 - config.threshold_hysteresis / 2)
    assert _classify(classifier, context, v)[0] == 3
    v[0] = thresholds[2] * (1 - config.threshold_hysteresis * 1.5)
    assert _classify(classifier, context, v)[0] == 2
    # Contact on one force element -> 7, whatever the proximity signal.
    v = rest.copy()
    v[3] += config.contact_threshold * 1.01
    assert _classify(classifier, context, v)[:3] == [7, 0.0, 1.0]
    # Bus fault or NaN reading -> fault level with the flag.
    assert _classify(classifier, context, rest, fault=1.0)[0] == 7
    assert _classify(classifier, context, rest, fault=1.0)[3] == 1.0
    v = rest.copy()
    v[0] = np.nan
    assert _classify(classifier, context, v)[0] == 7
    assert _classify(classifier, context, rest) == [0, 0.0, 0.0, 0.0]


def test_config_errors_name_the_field():
    with pytest.raises(ConfigError, match="level_thresholds"):
        load_config(
            SafetyLevelConfig,
            data="level_thresholds: [0.1, 0.2, 0.15, 0.3, 0.4, 0.5]",
        )
    with pytest.raises(ConfigError, match="line_delays"):
        load_config(SafetyLinesConfig, data="line_delays: [0.0, -0.001, 0.0]")
    with pytest.raises(ConfigError, match="code"):
        load_config(SafetyLinesConfig, data="code: hamming")
    with pytest.raises(ConfigError, match="bogus"):
        load_config(SafetyLevelConfig, data="bogus: 1")


def test_hysteresis_stops_chatter_from_noise_at_a_threshold():
    config = SafetyLevelConfig()
    threshold = config.level_thresholds[1]
    rng = np.random.default_rng(4)
    # 2 mV noise (the skin's default) on a signal sitting on threshold 2.
    signal = threshold + 0.002 * rng.standard_normal(5000)
    level, levels = 0, []
    for s in signal:
        level = int(
            classify_levels(
                s, level, config.level_thresholds, config.threshold_hysteresis
            )
        )
        levels.append(level)
    with_hysteresis = np.count_nonzero(np.diff(levels))
    # Reference: the same signal without hysteresis chatters.
    raw = np.sum(signal[:, None] >= np.array(config.level_thresholds), axis=1)
    without = np.count_nonzero(np.diff(raw))
    assert without > 1000
    # With hysteresis a level is left downwards only on a sample below
    # threshold·(1 − h) (5 % of 0.156 V = 7.8 mV ≈ 3.9σ: rare), so the
    # chatter drops by more than two orders of magnitude.
    levels = np.array(levels)
    drops = np.nonzero(np.diff(levels) < 0)[0] + 1
    lowered = threshold * (1 - config.threshold_hysteresis)
    assert np.all(signal[drops] < lowered)
    assert with_hysteresis * 100 < without


def test_default_thresholds_match_the_documented_distances():
    # With the skin's default model (0.10 V at 5 cm, ∝ 1/d²) the thresholds
    # sit at 5.0, 4.0, 3.0, 2.2, 1.5, 0.8 cm (within 1 %).
    from closerange.systems.skin.proximity_skin import (
        ProximitySkinConfig,
        proximity_voltage,
    )

    skin = ProximitySkinConfig()
    distances = np.array([5.0, 4.0, 3.0, 2.2, 1.5, 0.8]) * 1e-2
    voltages = proximity_voltage(distances, np.ones(6), np.ones(6), skin)
    assert np.allclose(
        voltages, SafetyLevelConfig().level_thresholds, rtol=0.01
    )
