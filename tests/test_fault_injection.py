"""SensorFaultInjector and SignalFaultInjector against what each fault
means (closerange.systems.perception.fault_injection), on a fake periodic
scanner whose frame k is known exactly: ranges = 1 + k / 100 + offset."""

import math

import numpy as np
import pytest
from pydrake.common.schema import Transform
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem

from closerange.systems.common.config import ConfigError, load_config
from closerange.systems.perception.fault_injection import (
    FaultConfig,
    SensorFaultInjector,
    SignalFaultInjector,
    check_fault_targets,
)
from closerange.systems.perception.laser_scanner import LaserScannerConfig
from tests.fixtures.side_by_side import run_side_by_side

RATE = 10.0  # [Hz] the fake scanner
P = 1.0 / RATE
LASER = LaserScannerConfig(
    name="scan",
    fov_deg=10.0,
    resolution_deg=2.5,
    rate_hz=RATE,
    X_PS=Transform(RigidTransform([0.1, 0.2, 0.3])),
)
N = LASER.num_beams()


class FakeScanner(LeafSystem):
    """Frame k (captured at k P, held like a discrete sensor) has ranges
    1 + k / 100 + offset (offset: a numeric parameter, so that contexts
    differ); X_WS is a fixed pose."""

    def __init__(self):
        super().__init__()
        self._offset = self.DeclareNumericParameter(BasicVector([0.0]))
        self._state = self.DeclareDiscreteState(N + 1)
        self.DeclarePeriodicDiscreteUpdateEvent(P, 0.0, self._Update)
        self.DeclareInitializationDiscreteUpdateEvent(self._Update)
        self.DeclareVectorOutputPort(
            "ranges",
            N,
            lambda c, o: o.SetFromVector(
                c.get_discrete_state(self._state).value()[:N]
            ),
            prerequisites_of_calc={self.xd_ticket()},
        )
        self.DeclareVectorOutputPort(
            "capture_time",
            1,
            lambda c, o: o.SetAtIndex(
                0, c.get_discrete_state(self._state).value()[N]
            ),
            prerequisites_of_calc={self.xd_ticket()},
        )
        self.DeclareAbstractOutputPort(
            "X_WS",
            lambda: AbstractValue.Make(RigidTransform()),
            lambda c, o: o.set_value(RigidTransform([1.0, 2.0, 3.0])),
        )

    def SetOffset(self, context, offset):
        context.get_mutable_numeric_parameter(0).SetAtIndex(0, offset)

    def _Update(self, context, state):
        t = context.get_time()
        k = round(t / P)
        offset = context.get_numeric_parameter(0).GetAtIndex(0)
        state.set_value(
            self._state, np.r_[np.full(N, 1 + k / 100 + offset), t]
        )


def rig(faults):
    builder = DiagramBuilder()
    scanner = builder.AddSystem(FakeScanner())
    injector = builder.AddSystem(SensorFaultInjector(LASER, faults, seed=3))
    for src, dst in (
        ("ranges", "measurement"),
        ("capture_time", "capture_time"),
        ("X_WS", "X_WS"),
    ):
        builder.Connect(scanner.GetOutputPort(src), injector.GetInputPort(dst))
    for port in ("measurement", "capture_time", "sequence", "X_WS", "X_PS"):
        builder.ExportOutput(injector.GetOutputPort(port), port)
    return builder.Build(), scanner


def trace(faults, times):
    """(time, ranges, capture time, sequence, X_WS, X_PS) just before each
    of ``times`` (what a system updating then sees)."""
    diagram, _ = rig(faults)
    sim = Simulator(diagram)
    out = []
    for t in times:
        sim.AdvanceTo(t)
        c = sim.get_context()
        out.append(
            (
                t,
                diagram.GetOutputPort("measurement").Eval(c).copy(),
                diagram.GetOutputPort("capture_time").Eval(c)[0],
                diagram.GetOutputPort("sequence").Eval(c)[0],
                # Copies: Eval returns the context's cached value.
                RigidTransform(diagram.GetOutputPort("X_WS").Eval(c)),
                RigidTransform(diagram.GetOutputPort("X_PS").Eval(c)),
            )
        )
    return out


def frame(k):
    return np.full(N, 1 + k / 100)


# Between frames (k + 0.5) P: the frame captured at k P is held.
TIMES = [(k + 0.5) * P for k in range(12)]


def test_without_faults_every_frame_passes_through_unchanged():
    for t, ranges, capture, sequence, X_WS, X_PS in trace([], TIMES):
        k = math.floor(t / P)
        np.testing.assert_array_equal(ranges, frame(k))
        assert capture == pytest.approx(k * P) and sequence == k
        np.testing.assert_array_equal(X_WS.translation(), [1, 2, 3])
        np.testing.assert_array_equal(X_PS.translation(), [0.1, 0.2, 0.3])


def test_freeze_repeats_the_last_frame_with_fresh_stamps():
    fault = FaultConfig(target="scan", kind="freeze", start=0.3, duration=0.4)
    for t, ranges, capture, sequence, *_ in trace([fault], TIMES):
        k = math.floor(t / P)
        # Frames 3..6 (captured at or after the start, before its end) are
        # frame 2's data; their stamps advance as if nothing were wrong.
        expected = frame(2) if 3 <= k <= 6 else frame(k)
        np.testing.assert_array_equal(ranges, expected)
        assert capture == pytest.approx(k * P) and sequence == k


def test_drop_delivers_nothing_new():
    fault = FaultConfig(target="scan", kind="drop", start=0.3, duration=0.4)
    for t, ranges, capture, sequence, *_ in trace([fault], TIMES):
        k = math.floor(t / P)
        held = 2 if 3 <= k <= 6 else k
        np.testing.assert_array_equal(ranges, frame(held))
        assert capture == pytest.approx(held * P) and sequence == held


def test_delay_delivers_the_newest_frame_at_least_latency_old():
    fault = FaultConfig(
        target="scan", kind="delay", start=0.3, duration=0.5, latency=0.25
    )
    for t, ranges, capture, sequence, *_ in trace([fault], TIMES):
        k = math.floor(t / P)
        update = k * P  # the injector decided at this frame's update
        if fault.active(update):
            # newest capture time <= update - 0.25
            held = math.floor((update - 0.25) / P + 1e-9)
        else:
            held = k
        np.testing.assert_array_equal(ranges, frame(held))
        assert capture == pytest.approx(held * P) and sequence == held


def test_blind_and_noise_burst_change_only_the_data():
    faults = [
        FaultConfig(target="scan", kind="blind", start=0.2, duration=0.2),
        FaultConfig(
            target="scan",
            kind="noise_burst",
            start=0.6,
            duration=0.4,
            noise_sigma=0.05,
        ),
    ]
    noisy = []
    for t, ranges, capture, sequence, *_ in trace(faults, TIMES):
        k = math.floor(t / P)
        assert capture == pytest.approx(k * P) and sequence == k
        if 2 <= k <= 3:
            assert np.all(np.isnan(ranges))
        elif 6 <= k <= 9:
            noisy.append(ranges - frame(k))
        else:
            np.testing.assert_array_equal(ranges, frame(k))
    noise = np.concatenate(noisy)
    assert np.all(noise != 0)
    # 4 frames x N beams of N(0, 0.05): the sample std within 30 %.
    assert 0.035 < np.std(noise) < 0.065
    again = [r for _, r, *_ in trace(faults, TIMES)]
    np.testing.assert_array_equal(
        np.concatenate([r - frame(6 + j) for j, r in enumerate(again[6:10])]),
        noise,
    )  # reproducible


def test_pose_error_and_nan_change_the_believed_pose():
    X_error = RigidTransform(RollPitchYaw(0.0, 0.05, 0.0), [0.0, 0.0, -0.03])
    faults = [
        FaultConfig(
            target="scan",
            kind="pose_error",
            start=0.2,
            duration=0.3,
            X_error=Transform(X_error),
        ),
        FaultConfig(target="scan", kind="nan", start=0.7, duration=0.2),
    ]
    X_WS_true = RigidTransform([1.0, 2.0, 3.0])
    X_PS_true = RigidTransform([0.1, 0.2, 0.3])
    for t, ranges, _, _, X_WS, X_PS in trace(faults, TIMES):
        k = math.floor(t / P)
        np.testing.assert_array_equal(ranges, frame(k))
        if 0.2 <= t < 0.5:
            # The mount moved by X_error: the monitor believes the pose the
            # image came from, moved back by X_error.
            expected_WS = X_WS_true @ X_error.inverse()
            expected_PS = X_PS_true @ X_error.inverse()
        elif 0.7 <= t < 0.9:
            assert np.all(np.isnan(X_WS.translation()))
            assert np.all(np.isnan(X_PS.translation()))
            continue
        else:
            expected_WS, expected_PS = X_WS_true, X_PS_true
        np.testing.assert_allclose(
            X_WS.GetAsMatrix4(), expected_WS.GetAsMatrix4(), atol=1e-12
        )
        np.testing.assert_allclose(
            X_PS.GetAsMatrix4(), expected_PS.GetAsMatrix4(), atol=1e-12
        )


def test_injector_state_lives_in_the_context():
    fault = FaultConfig(
        target="scan", kind="delay", start=0.2, duration=0.6, latency=0.2
    )
    diagram, scanner = rig([fault])

    def setup(offset):
        def f(root):
            scanner.SetOffset(scanner.GetMyContextFromRoot(root), offset)

        return f

    def read(root):
        return (
            diagram.GetOutputPort("measurement").Eval(root).copy(),
            diagram.GetOutputPort("capture_time").Eval(root)[0],
        )

    traces = run_side_by_side(
        diagram, [setup(0.0), setup(5.0)], TIMES[:9], read, clone_after=3
    )
    assert traces[0][5][0][0] + 5.0 == traces[1][5][0][0]


class Ramp(LeafSystem):
    """u(t) = (t, 2 t)."""

    def __init__(self):
        super().__init__()
        self.DeclareVectorOutputPort(
            "u",
            2,
            lambda c, o: o.SetFromVector([c.get_time(), 2 * c.get_time()]),
        )


def ramp_rig(faults):
    """The ramp through a SignalFaultInjector sampled every 0.01 s."""
    builder = DiagramBuilder()
    ramp = builder.AddSystem(Ramp())
    injector = builder.AddSystem(SignalFaultInjector(2, faults, 0.01))
    builder.Connect(ramp.get_output_port(), injector.get_input_port())
    builder.ExportOutput(injector.get_output_port(), "signal")
    return builder.Build()


def signal_at(faults, times):
    diagram = ramp_rig(faults)
    sim = Simulator(diagram)
    out = []
    for t in times:
        sim.AdvanceTo(t)
        out.append(diagram.GetOutputPort("signal").Eval(sim.get_context()))
    return np.array(out)


def test_signal_faults_nan_freeze_delay():
    times = np.arange(0.005, 1.0, 0.05)
    faults = [
        FaultConfig(
            target="robot_positions", kind="nan", start=0.1, duration=0.1
        ),
        FaultConfig(
            target="robot_positions", kind="freeze", start=0.4, duration=0.2
        ),
        FaultConfig(
            target="robot_positions",
            kind="delay",
            start=0.7,
            duration=0.2,
            latency=0.1,
        ),
    ]
    got = signal_at(faults, times)[:, 0]
    for t, u in zip(times, got):
        if 0.1 <= t < 0.2:
            assert np.isnan(u)
        elif 0.4 <= t < 0.6:
            # The latest 0.01 s sample at or before the start.
            assert u == pytest.approx(0.4, abs=1e-6)
        elif 0.7 <= t < 0.9:
            sample = math.floor((t - 0.1) / 0.01 + 1e-9) * 0.01
            assert u == pytest.approx(sample, abs=1e-6)
        else:
            assert u == pytest.approx(t, abs=1e-6)


def test_bad_fault_configs_name_the_field():
    for text, field in (
        ("{target: scan, kind: melt}", "kind = 'melt'"),
        ("{target: scan, kind: delay}", "latency = 0.0"),
        ("{target: scan, kind: freeze, start: -1}", "start = -1"),
        ("{target: scan, kind: freeze, duration: 0}", "duration = 0"),
        ("{target: robot_positions, kind: blind}", "kind = 'blind'"),
        ("{target: '', kind: freeze}", "target = ''"),
        ("{target: scan, kind: noise_burst, noise_sigma: -2}", "noise_sigma"),
    ):
        with pytest.raises(ConfigError, match=field):
            load_config(FaultConfig, data=text)
    with pytest.raises(ConfigError, match="faults\\[1\\].target = 'scna'"):
        check_fault_targets(
            [FaultConfig(target="scan"), FaultConfig(target="scna")],
            ["scan"],
        )
    with pytest.raises(ConfigError, match="for 'other'"):
        SensorFaultInjector(LASER, [FaultConfig(target="other")])
    with pytest.raises(ConfigError, match="takes one of"):
        SignalFaultInjector(
            3, [FaultConfig(target="robot_torques", kind="blind")]
        )
