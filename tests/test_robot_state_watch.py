"""RobotStateWatch against hand-made signals: the rule is exact (bitwise
repetition of the measured positions while the command moves), so the
expected codes are known sample by sample."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import TrajectorySource, VectorLogSink
from pydrake.trajectories import PiecewisePolynomial

from closerange.systems.common.config import ConfigError
from closerange.systems.mapping.robot_state_watch import (
    ROBOT_STATE_FROZEN,
    ROBOT_STATE_OK,
    RobotStateWatch,
    RobotStateWatchConfig,
    _Memory,
    verdict,
)
from closerange.systems.mapping.sensor_health import (
    SENSOR_OK,
    SENSOR_ROBOT_STATE,
)

PERIOD = 0.1
CONFIG = RobotStateWatchConfig(period=PERIOD, clear_samples=2)


def _run(measured, commanded):
    """The codes of the rule over sample sequences (one row per check)."""
    memory, codes = _Memory(), []
    for m, c in zip(measured, commanded):
        memory = verdict(memory, np.asarray(m), np.asarray(c), CONFIG)
        codes.append(memory.code)
    return codes


def test_a_frozen_signal_under_a_moving_command_is_flagged_at_once():
    ramp = [[0.1 * k, -0.2 * k] for k in range(8)]
    measured = ramp[:3] + [ramp[2]] * 3 + ramp[6:]  # frozen at k = 3..5
    codes = _run(measured, ramp)
    # Flagged at the first repeated sample; k = 6 and 7 are the two
    # changed samples that clear it.
    assert codes == [0, 0, 0, 1, 1, 1, 1, 0]


def test_a_robot_that_stands_still_or_tracks_its_command_is_ok():
    still = [[0.5, 0.5]] * 5
    assert _run(still, still) == [0] * 5
    ramp = [[0.1 * k, 0.0] for k in range(5)]
    assert _run(ramp, ramp) == [0] * 5
    # One joint moving is enough for "the command moved"; the other
    # joint's measurement repeating is not a freeze.
    measured = [[0.1 * k, 0.0] for k in range(5)]
    assert _run(measured, ramp) == [0] * 5


def test_a_freeze_stays_latched_when_the_command_stops():
    ramp = [[0.1 * k, 0.0] for k in range(4)]
    commanded = ramp + [ramp[-1]] * 3  # the command stops at k = 3
    measured = ramp[:2] + [ramp[1]] * 5  # frozen from k = 2
    assert _run(measured, commanded) == [0, 0, 1, 1, 1, 1, 1]


def test_nan_measurements_are_no_freeze_and_a_nan_command_moves():
    m = [[0.0, 0.0], [np.nan, 0.0], [np.nan, 0.0]]
    assert _run(m, [[0.0, 0.0], [0.1, 0.0], [0.2, 0.0]]) == [0, 0, 0]
    # The NaN path is the self-filter's (robot_state there); a NaN command
    # counts as moving, so a repeated measurement is flagged.
    c = [[0.0, 0.0], [np.nan, 0.0], [np.nan, 0.0]]
    assert _run([[0.0, 0.0]] * 3, c) == [0, 1, 1]


def test_the_system_in_a_simulator_and_two_contexts_side_by_side():
    """The system's output, logged every period, equals the rule on the
    inputs sampled at the checks; a second simulator with a moving
    measurement runs beside the first without touching it."""

    def build(freeze):
        builder = DiagramBuilder()
        t = np.array([0.0, 2.0])
        commanded = builder.AddSystem(
            TrajectorySource(
                PiecewisePolynomial.FirstOrderHold(t, np.array([[0.0, 2.0]]))
            )
        )
        breaks = np.array([0.0, 0.55, 1.25, 2.0])
        values = np.array([[0.0, 0.55, 0.55, 2.0]]) if freeze else None
        measured = (
            builder.AddSystem(
                TrajectorySource(
                    PiecewisePolynomial.FirstOrderHold(breaks, values)
                )
            )
            if freeze
            else commanded
        )
        watch = builder.AddSystem(RobotStateWatch(1, CONFIG))
        builder.Connect(
            measured.get_output_port(),
            watch.GetInputPort("measured_positions"),
        )
        builder.Connect(
            commanded.get_output_port(),
            watch.GetInputPort("commanded_positions"),
        )
        log = builder.AddSystem(VectorLogSink(1, PERIOD))
        builder.Connect(
            watch.GetOutputPort("robot_state_fault"), log.get_input_port()
        )
        diagram = builder.Build()
        simulator = Simulator(diagram)
        simulator.Initialize()
        return simulator, log

    (sim_a, log_a), (sim_b, log_b) = build(True), build(False)
    for t in np.arange(0.05, 2.0, 0.2):  # interleaved
        sim_a.AdvanceTo(t)
        sim_b.AdvanceTo(t)
    codes_a = log_a.FindLog(sim_a.get_context()).data()[0]
    codes_b = log_b.FindLog(sim_b.get_context()).data()[0]
    times = log_a.FindLog(sim_a.get_context()).sample_times()
    assert not np.any(codes_b)
    # The measured ramp is constant on [0.55, 1.25]: the checks at 0.6 ..
    # 1.2 see a repeat (flagged from the second one in that interval, 0.7:
    # the check at 0.6 still compares with 0.5's value); 1.3 and 1.4 are
    # the two changed samples that clear it.
    flagged = times[codes_a == ROBOT_STATE_FROZEN]
    assert np.allclose(flagged, np.arange(0.7, 1.35, 0.1)), flagged
    assert codes_a[times > 1.45].max() == ROBOT_STATE_OK


@pytest.mark.parametrize(
    "field,value",
    [("period", 0.0), ("motion_tolerance", -1.0), ("clear_samples", 0)],
)
def test_bad_config_names_the_field_and_value(field, value):
    config = RobotStateWatchConfig(**{field: value})
    with pytest.raises(ConfigError, match=field):
        RobotStateWatch(1, config)


def test_the_fusers_robot_state_input_faults_every_sensor_and_c_of_t():
    """On the analytic two-camera scene of tests/test_sensor_health.py:
    while robot_state_fault is set, every sensor is robot_state and C(t)
    is the whole box (flagged); after it clears, fault_clear_frames good
    frames clear the sensors."""
    from tests.test_obstacle_octree import fixed_context
    from tests.test_sensor_health import POSES, _fuser
    from tests.test_sensor_health import _frame as frame

    rng = np.random.default_rng(5)
    fuser, memory, out = _fuser(), None, []
    # C(t): the lower half of the box.
    n = fuser.grid.n_leaves
    half = np.zeros(fuser.grid.shape, bool)
    half[:, :, : fuser.grid.shape[2] // 2] = True
    for k, bad in enumerate([0, 0, 1, 1, 0, 0, 0]):
        a, b = frame(rng, k)
        context = fixed_context(
            fuser,
            {"cam_a": a, "cam_b": b},
            POSES,
            close_range=half.reshape(n),
            t=k / 30.0 + 1e-3,
        )
        fuser.GetInputPort("robot_state_fault").FixValue(context, [bad])
        tree, memory = fuser.compute(context, memory)
        out.append(([int(c) for c in tree.sensor_fault], tree))
    codes = [c for c, _ in out]
    state = SENSOR_ROBOT_STATE
    ok = [SENSOR_OK, SENSOR_OK]
    assert codes == [ok, ok, [state] * 2, [state] * 2, [state] * 2, ok, ok]
    assert [t.close_range_missing for _, t in out][1:4] == [False, True, True]
    assert np.all(out[2][1].in_close_range)
    assert np.count_nonzero(out[1][1].in_close_range) < n
