"""JointMeasurementNoise: exact pass-through without noise, the configured
standard deviations, reproducible per sample, a bad config named."""

import numpy as np
import pytest

from closerange.systems.common.config import ConfigError
from closerange.systems.common.joint_measurement_noise import (
    JointMeasurementNoise,
    JointMeasurementNoiseConfig,
)

X = np.array([0.1, 0.2, -0.3, 1.0, -2.0, 0.5])
TAU = np.array([3.0, -4.0, 5.0])


def _outputs(system, t):
    context = system.CreateDefaultContext()
    context.SetTime(t)
    system.GetInputPort("state").FixValue(context, X)
    system.GetInputPort("torque").FixValue(context, TAU)
    return np.concatenate(
        [
            system.GetOutputPort(name).Eval(context)
            for name in ("position", "velocity", "torque")
        ]
    )


def test_no_noise_passes_through():
    system = JointMeasurementNoise(
        3, 3, JointMeasurementNoiseConfig(), 0.001, 0
    )
    np.testing.assert_array_equal(
        _outputs(system, 0.123), np.concatenate([X, TAU])
    )


def test_noise_statistics_and_reproducibility():
    config = JointMeasurementNoiseConfig(0.01, 0.2, 3.0)
    system = JointMeasurementNoise(3, 3, config, 0.001, 7)
    samples = np.array([_outputs(system, k * 0.001) for k in range(3000)])
    error = samples - np.concatenate([X, TAU])
    expected = np.repeat([0.01, 0.2, 3.0], 3)
    # 3000 samples: the sample standard deviation is within ~4 % (3σ of
    # its 1.3 % spread) of the true one.
    np.testing.assert_allclose(error.std(axis=0), expected, rtol=0.04)
    assert np.abs(error.mean(axis=0)).max() < 0.1 * expected.max()
    # The same sample time gives the same noise; another seed another one.
    np.testing.assert_array_equal(_outputs(system, 0.005), samples[5])
    other = JointMeasurementNoise(3, 3, config, 0.001, 8)
    assert not np.allclose(_outputs(other, 0.005), samples[5])


def test_bad_config_is_named():
    with pytest.raises(ConfigError, match="velocity_std = -0.1"):
        JointMeasurementNoise(
            3, 3, JointMeasurementNoiseConfig(velocity_std=-0.1), 0.001, 0
        )
    with pytest.raises(ValueError, match="period = 0"):
        JointMeasurementNoise(3, 3, JointMeasurementNoiseConfig(), 0, 0)
