"""Reference model of three skewed digital lines, for the tests of
``SafetyLineEncoder`` / ``SafetyLineDecoder``: the commanded level as a
step function of time, each line delayed by its own delay, decoded."""

import numpy as np

from closerange.systems.skin.safety_levels import (
    NUM_LINES,
    decode_lines,
    encode_levels,
)


def observed_levels_under_skew(
    change_times, levels, line_delays, sample_times, code="gray"
):
    """The reference model of skewed lines: the level ``levels[k]`` is
    commanded from ``change_times[k]`` on (``change_times`` increasing,
    ``levels[0]`` also holds before ``change_times[0]``); line i shows the bit
    commanded ``line_delays[i]`` seconds earlier; returns the decoded level at
    each of ``sample_times``. Vectorised over samples."""
    change_times = np.asarray(change_times, dtype=float)
    levels = np.asarray(levels, dtype=int)
    sample_times = np.asarray(sample_times, dtype=float)
    bits = encode_levels(levels, code)  # (K, 3)
    lines = np.empty(sample_times.shape + (NUM_LINES,), dtype=int)
    for i, delay in enumerate(line_delays):  # 3 lines, not hot
        k = np.searchsorted(change_times, sample_times - delay, side="right")
        lines[..., i] = bits[np.maximum(k - 1, 0), i]
    return decode_lines(lines, code)
