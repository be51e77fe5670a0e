import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from closerange.systems.common.config import ConfigError, load_config
from closerange.systems.skin.speed_scaler import (
    SpeedScaler,
    SpeedScalerConfig,
    jerk_limited_stopping_distance,
)

TABLE1_MM_S = [400, 320, 260, 200, 140, 80, 10, 0]


def run(scaler, levels, state=None):
    """Steps the scaler through one level per period (the same handler as
    its periodic event, via a forced update). Returns the (N+1, 6) states."""
    context = scaler.CreateDefaultContext()
    if state is not None:
        context.SetDiscreteState(np.asarray(state, dtype=float))
    states = [context.get_discrete_state_vector().value().copy()]
    for level in levels:
        scaler.GetInputPort("safety_level").FixValue(context, [level])
        update = scaler.AllocateDiscreteVariables()
        scaler.CalcForcedDiscreteVariableUpdate(context, update)
        context.SetDiscreteState(update.get_vector().value().copy())
        states.append(context.get_discrete_state_vector().value().copy())
    return np.array(states)


@pytest.mark.parametrize("level", range(8))
def test_steady_state_speed_is_table_1(level):
    config = SpeedScalerConfig(resume_hold_time=0.0)
    scaler = SpeedScaler(config)
    states = run(scaler, [level] * 2000)
    # Ruckig reaches the target exactly (it is the end of the planned
    # profile); 1e-9 m/s is floating-point slack.
    assert abs(states[-1, 1] - TABLE1_MM_S[level] * 1e-3) < 1e-9
    assert abs(states[-1, 2]) < 1e-9
    # Position is the integral of speed (trapezoid with the exact jerk
    # profile is not needed at steady state: the last 100 steps are
    # constant speed).
    ds = np.diff(states[-100:, 0])
    assert np.allclose(
        ds, TABLE1_MM_S[level] * 1e-3 * config.period, atol=1e-12
    )


@settings(max_examples=40, deadline=None)
@given(
    st.lists(
        st.tuples(st.integers(0, 7), st.integers(1, 400)),
        min_size=1,
        max_size=12,
    )
)
def test_acceleration_and_jerk_limits_hold(segments):
    config = SpeedScalerConfig()
    scaler = SpeedScaler(config)
    levels = np.concatenate([[lv] * n for lv, n in segments])
    states = run(scaler, levels)
    dt = config.period
    v, a, stopped = states[:, 1], states[:, 2], states[:, 3]
    # Limits of the step k -> k+1 are the stop limits if the latch was set
    # in that step.
    a_max = np.where(
        stopped[1:] > 0, config.stop_max_acceleration, config.max_acceleration
    )
    j_max = np.where(stopped[1:] > 0, config.stop_max_jerk, config.max_jerk)
    # Independent check by finite differences of the state: the mean jerk
    # over a step is Δa/dt, bounded by the limit; the acceleration samples
    # are bounded. A nominal step right after a stop may still be braking
    # from the stop acceleration: ruckig then brakes with the limits it
    # has; we allow the larger of both limits on such a step.
    after_stop = np.concatenate(
        [[False], (stopped[1:-1] > 0) & (stopped[2:] == 0)]
    )
    a_bound = np.where(after_stop, config.stop_max_acceleration, a_max)
    j_bound = np.where(after_stop, config.stop_max_jerk, j_max)
    assert np.all(np.abs(a[1:]) <= a_bound * (1 + 1e-9) + 1e-12)
    assert np.all(np.abs(np.diff(a)) / dt <= j_bound * (1 + 1e-6) + 1e-9)
    # Speed changes are consistent with the acceleration (trapezoid rule is
    # exact for piecewise-linear a; within a step ruckig's jerk is at most
    # two pieces, so allow j·dt²/4).
    dv = np.diff(v)
    trapezoid = 0.5 * (a[1:] + a[:-1]) * dt
    assert np.all(np.abs(dv - trapezoid) <= j_bound * dt * dt / 4 + 1e-12)
    assert np.all(v >= -1e-12)


@pytest.mark.parametrize("level_before", [0, 3, 6])
def test_contact_stop_distance_matches_analytic_profile(level_before):
    config = SpeedScalerConfig()
    scaler = SpeedScaler(config)
    states = run(scaler, [level_before] * 3000 + [7] * 3000)
    v0 = TABLE1_MM_S[level_before] * 1e-3
    k_contact = 3000  # state index at which level 7 is first read
    assert abs(states[k_contact, 1] - v0) < 1e-9
    travelled = states[-1, 0] - states[k_contact, 0]
    expected = jerk_limited_stopping_distance(
        v0, config.stop_max_acceleration, config.stop_max_jerk
    )
    # Ruckig follows the time-optimal profile exactly at the samples; 1e-9 m
    # is rounding.
    assert abs(travelled - expected) < 1e-9
    assert states[-1, 1] == pytest.approx(0.0, abs=1e-12)
    # The analytic formula itself, checked by integrating the profile.
    a, j = config.stop_max_acceleration, config.stop_max_jerk
    t = np.linspace(0, 2, 400001)
    if v0 >= a * a / j:
        t2 = v0 / a
        acc = -np.minimum.reduce(
            [j * t, np.full_like(t, a), np.maximum(j * (t2 + a / j - t), 0)]
        )
    else:
        tp = np.sqrt(v0 / j)
        acc = -np.maximum(np.minimum(j * t, j * (2 * tp - t)), 0)
    vel = v0 + np.concatenate(
        [[0], np.cumsum(0.5 * (acc[1:] + acc[:-1]) * np.diff(t))]
    )
    vel = np.maximum(vel, 0)
    dist = np.sum(0.5 * (vel[1:] + vel[:-1]) * np.diff(t))
    assert dist == pytest.approx(expected, rel=1e-4, abs=1e-9)


def test_resume_needs_safety_distance_held_without_chatter():
    config = SpeedScalerConfig(resume_level=5, resume_hold_time=0.3)
    scaler = SpeedScaler(config)
    hold = int(round(config.resume_hold_time / config.period))
    # Contact, then the hand hovers: level alternates 5 / 6 every 100 ms.
    hovering = ([5] * 100 + [6] * 100) * 5
    states = run(scaler, [6] * 500 + [7] * 200 + hovering)
    assert np.all(states[501:, 3] == 1.0)  # never released
    assert np.all(states[-100:, 1] < 1e-12)  # still at rest
    # Level 5 held for just less than the hold time: still stopped; then
    # held long enough: released exactly after `hold` samples.
    states = run(scaler, [7] * 100 + [5] * (hold - 1) + [6] + [5] * 1000)
    released = np.nonzero(states[:, 3] == 0)[0]
    first_release = released[released > 100][0]
    assert first_release == 100 + (hold - 1) + 1 + hold
    assert states[-1, 1] == pytest.approx(0.080, abs=1e-9)


def test_start_stopped_waits_for_the_safety_distance():
    config = SpeedScalerConfig(resume_level=5, resume_hold_time=0.05)
    scaler = SpeedScaler(config, start_stopped=True)
    hold = int(round(config.resume_hold_time / config.period))
    states = run(scaler, [6] * 100 + [0] * 1000)
    assert np.all(states[:101, 1] == 0.0) and np.all(states[:101, 3] == 1)
    released = np.nonzero(states[:, 3] == 0)[0][0]
    assert released == 100 + hold
    assert states[-1, 1] == pytest.approx(0.4, abs=1e-9)


def test_bad_level_is_stop():
    scaler = SpeedScaler(SpeedScalerConfig())
    states = run(scaler, [np.nan] + [0] * 10)
    assert states[1, 3] == 1.0 and states[-1, 3] == 1.0
    states = run(scaler, [9.0])
    assert states[1, 3] == 1.0


def test_config_boundary():
    config = load_config(SpeedScalerConfig, data="max_jerk: 5.0")
    assert np.allclose(config.level_speeds, np.array(TABLE1_MM_S) * 1e-3)
    with pytest.raises(ConfigError, match="level_speeds_mm_s"):
        load_config(
            SpeedScalerConfig,
            data="level_speeds_mm_s: [400, 320, 260, 200, 140, 80, 10, 5]",
        )
    with pytest.raises(ConfigError, match="resume_level"):
        load_config(SpeedScalerConfig, data="resume_level: 7")
    with pytest.raises(ConfigError, match="max_jerk"):
        load_config(SpeedScalerConfig, data="max_jerk: -1")
