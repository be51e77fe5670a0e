"""SinusoidReference: starts at q0 at rest, q̇_d is the derivative of q_d
(central differences), bad arguments are named."""

import numpy as np
import pytest

from closerange.systems.common.sinusoid_reference import SinusoidReference

Q0 = np.array([0.1, -0.4, 0.3])
ARGS = (Q0, [0.2, 0.5, 0.1], [0.3, 0.7, 1.1], [0, 90, 200])


def _desired(system, t):
    context = system.CreateDefaultContext()
    context.SetTime(t)
    return system.GetOutputPort("desired_state").Eval(context)


@pytest.mark.parametrize("ramp_time", [0.0, 1.5])
def test_velocity_is_the_derivative_and_the_start_is_at_rest(ramp_time):
    system = SinusoidReference(*ARGS, ramp_time=ramp_time)
    start = _desired(system, 0.0)
    np.testing.assert_allclose(start[:3], Q0, atol=1e-15)
    if ramp_time > 0:
        np.testing.assert_allclose(start[3:], 0.0, atol=1e-15)
    eps = 1e-6
    for t in [0.3, 1.0, 1.49, 2.0, 7.3]:
        fd = (_desired(system, t + eps) - _desired(system, t - eps))[:3]
        # Central differences: O(eps² q''') ~ 1e-12 plus rounding
        # 1e-16/eps ~ 1e-10.
        np.testing.assert_allclose(
            _desired(system, t)[3:], fd / (2 * eps), atol=1e-8
        )


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="amplitudes"):
        SinusoidReference(Q0, [0.1, 0.2], ARGS[2], ARGS[3])
    with pytest.raises(ValueError, match="phases_deg"):
        SinusoidReference(Q0, ARGS[1], ARGS[2], [0, np.nan, 1])
    with pytest.raises(ValueError, match="ramp_time = -1"):
        SinusoidReference(*ARGS, ramp_time=-1)
