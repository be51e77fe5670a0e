"""Non-finite inputs of the IR sensors, the protective buffer and the NSB
controller are flagged faults with a conservative output, never an
exception or a process abort (issue 15): for each system, good inputs,
then NaN (or inf), then good again; the fault rises at the bad sample,
the outputs are the documented conservative ones, and the good readings
come back unchanged. The simulator test feeds the three systems a NaN
robot position after good frames, while the scene keeps its own good q
(a NaN q that poses a SceneGraph aborts in Drake's SetPositions)."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import LeafSystem
from pydrake.systems.primitives import PassThrough

from closerange.systems.common.model_paths import MODELS_DIR
from closerange.systems.proximity.nsb_controller import (
    NsbController,
    NsbControllerConfig,
)
from closerange.systems.proximity.protective_buffer import (
    ProtectiveBuffer,
    ProtectiveBufferConfig,
)
from tests.fixtures.nsb_pipeline import drive_configurations, nsb_pipeline
from tests.test_protective_buffer import SENSORS, small_mobile_manipulator

needs_youbot = pytest.mark.skipif(
    not (MODELS_DIR / "youbot" / "youbot.sdf").exists(),
    reason="youBot model not on this branch",
)
SENSOR_KEYS = (
    "distance",
    "direction_W",
    "beam_distance",
    "detected",
    "voltage",
    "adc_counts",
    "normalized_output",
    "fault",
)


def _exported_measured_positions(builder, positions):
    """The systems read an exported ``q_measured`` (the plant's full q)."""
    hold = builder.AddSystem(PassThrough(positions.size()))
    builder.ExportInput(hold.get_input_port(), "q_measured")
    return hold.get_output_port()


@needs_youbot
def test_ir_sensors_flag_nan_positions_and_read_an_obstacle_at_each():
    diagram, plant, robot, sensors, _, _, _ = nsb_pipeline(
        measured_positions=_exported_measured_positions
    )
    context = diagram.CreateDefaultContext()
    q_robot = drive_configurations(plant, robot, 30)[20]
    diagram.GetInputPort("q").FixValue(context, q_robot)
    plant_context = plant.CreateDefaultContext()
    plant.SetPositions(plant_context, robot, q_robot)
    q_good = plant.GetPositions(plant_context)
    s_context = sensors.GetMyMutableContextFromRoot(context)

    def sample(q):
        diagram.GetInputPort("q_measured").FixValue(context, q)
        s_context.SetDiscreteState(
            sensors.EvalUniquePeriodicDiscreteUpdate(s_context)
        )
        return {
            k: sensors.GetOutputPort(k).Eval(s_context).copy()
            for k in SENSOR_KEYS
        }

    good = sample(q_good)
    assert good["fault"][0] == 0.0
    assert good["detected"].sum() < len(good["detected"])  # not all near
    for bad_value in (np.nan, np.inf):
        q_bad = q_good.copy()
        q_bad[plant.GetJointByName("arm_joint_2").position_start()] = bad_value
        bad = sample(q_bad)
        assert bad["fault"][0] == 1.0
        min_range = sensors._min_range
        np.testing.assert_array_equal(bad["distance"], min_range)
        np.testing.assert_array_equal(bad["beam_distance"], 0.0)
        np.testing.assert_array_equal(bad["detected"], 1.0)
        np.testing.assert_array_equal(bad["normalized_output"], 1.0)
        np.testing.assert_array_equal(bad["adc_counts"], sensors._adc_at_min)
        # The last good directions are kept (finite, unit).
        np.testing.assert_array_equal(bad["direction_W"], good["direction_W"])
        again = sample(q_good)
        for key in SENSOR_KEYS:
            np.testing.assert_array_equal(again[key], good[key], key)


def _buffer_inputs(buffer, plant):
    r = buffer.rest_lengths()
    distance = 0.5 * r  # every spring compressed
    direction = np.tile([1.0, 0.0, 0.0], len(r))
    q = np.linspace(-0.5, 0.5, plant.num_positions())
    return dict(distance=distance, direction_W=direction, positions=q)


@pytest.mark.parametrize(
    "port", ["distance", "direction_W", "positions", "sensor_fault"]
)
def test_buffer_flags_nan_input_and_reports_every_spring_compressed(port):
    """A NaN input, or the sensors' fault flag (1.0 or NaN)."""
    plant = small_mobile_manipulator()
    buffer = ProtectiveBuffer(plant, SENSORS, ProtectiveBufferConfig())
    context = buffer.CreateDefaultContext()
    inputs = _buffer_inputs(buffer, plant)
    inputs["sensor_fault"] = np.array([0.0])
    keys = ("sigma", "J_o", "energies", "fault")

    def evaluate(values):
        for name, value in values.items():
            buffer.GetInputPort(name).FixValue(context, value)
        return {k: buffer.GetOutputPort(k).Eval(context).copy() for k in keys}

    good = evaluate(inputs)
    assert good["fault"][0] == 0.0
    assert np.abs(good["J_o"]).max() > 1e-3
    bad_inputs = dict(inputs)
    bad_inputs[port] = inputs[port].copy()
    bad_inputs[port][-1] = np.nan
    bad = evaluate(bad_inputs)
    r = buffer.rest_lengths()
    assert bad["fault"][0] == 1.0
    # Most restrictive: d_k = 0 for every spring, eps_k = r_k^2 / 2.
    np.testing.assert_allclose(bad["energies"], 0.5 * r**2, rtol=1e-15)
    np.testing.assert_allclose(bad["sigma"], [0.5 * np.sum(r**2)], rtol=1e-15)
    assert bad["sigma"][0] > good["sigma"][0]
    np.testing.assert_array_equal(bad["J_o"], 0.0)
    again = evaluate(inputs)
    for key in keys:
        np.testing.assert_array_equal(again[key], good[key], key)
    if port == "sensor_fault":
        raised = evaluate(dict(inputs, sensor_fault=np.array([1.0])))
        assert raised["fault"][0] == 1.0
        np.testing.assert_array_equal(raised["energies"], bad["energies"])


@pytest.mark.parametrize(
    "port",
    ["positions", "x_d", "xdot_d", "sigma", "J_o", "distance", "upstream"],
)
def test_controller_flags_nan_input_and_stops(port):
    """A NaN input, or the upstream fault flag (1.0 or NaN)."""
    plant = small_mobile_manipulator()
    config = NsbControllerConfig(
        joints=["jx", "jy", "jyaw", "j1", "j2"],
        task_frame="l2",
        p_EQ=[0.3, 0.05, -0.1],
    )
    controller = NsbController(plant, config, 2)
    context = controller.CreateDefaultContext()
    inputs = dict(
        positions=np.array([0.1, -0.2, 0.3, 0.4, -0.5]),
        x_d=np.array([1.0, 0.2, 0.3]),
        xdot_d=np.array([0.1, 0.0, 0.0]),
        sigma=np.array([0.01]),
        J_o=np.array([0.1, 0.2, 0.0, -0.1, 0.05]),
        distance=np.array([0.2, 0.1]),
        upstream_fault=np.array([0.0]),
    )
    keys = ("qdot", "lambda", "d_min", "x", "saturated", "fault")

    def evaluate(values):
        for name, value in values.items():
            controller.GetInputPort(name).FixValue(context, value)
        return {
            k: controller.GetOutputPort(k).Eval(context).copy() for k in keys
        }

    good = evaluate(inputs)
    assert good["fault"][0] == 0.0
    assert np.abs(good["qdot"]).max() > 1e-2  # it moves when healthy
    port = "upstream_fault" if port == "upstream" else port
    bad_inputs = dict(inputs)
    bad_inputs[port] = inputs[port].copy()
    bad_inputs[port][0] = np.nan
    bad = evaluate(bad_inputs)
    assert bad["fault"][0] == 1.0
    np.testing.assert_array_equal(bad["qdot"], 0.0)
    assert bad["d_min"][0] == 0.0 and bad["lambda"][0] == 1.0
    if port == "positions":
        assert np.isnan(bad["x"]).all()  # unknown, not made up
    else:
        np.testing.assert_array_equal(bad["x"], good["x"])
    again = evaluate(inputs)
    for key in keys:
        np.testing.assert_array_equal(again[key], good[key], key)
    if port == "upstream_fault":
        # A raised flag (1.0) stops it as NaN does.
        raised = dict(inputs, upstream_fault=np.array([1.0]))
        np.testing.assert_array_equal(evaluate(raised)["qdot"], 0.0)


class _NanWindow(LeafSystem):
    """y = u, except NaN in the joint ``index`` for t in [start, stop)."""

    def __init__(self, size, index, start, stop):
        super().__init__()
        self._u = self.DeclareVectorInputPort("u", size)
        self.DeclareVectorOutputPort("y", size, self._calc)
        self._index, self._start, self._stop = index, start, stop

    def _calc(self, context, output):
        y = self._u.Eval(context).copy()
        if self._start <= context.get_time() < self._stop:
            y[self._index] = np.nan
        output.SetFromVector(y)


@needs_youbot
def test_simulated_nan_robot_position_after_good_frames_is_a_fault():
    """A Simulator run: good q, then NaN in one joint of the systems'
    measured q for 50 ms, then good again. No exception, no abort; every
    system flags the fault from the first NaN sample and clears after."""
    start, stop = 0.05, 0.10
    holder = {}

    def injector(builder, positions):
        plant_q = positions.size()
        window = builder.AddSystem(_NanWindow(plant_q, 4, start, stop))
        builder.Connect(positions, window.get_input_port())
        holder["window"] = window
        return window.get_output_port()

    diagram, plant, robot, sensors, buffer, controller, truth = nsb_pipeline(
        measured_positions=injector
    )
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    q_robot = drive_configurations(plant, robot, 30)[20]
    diagram.GetInputPort("q").FixValue(context, q_robot)
    diagram.GetInputPort("x_d").FixValue(context, [1.0, 0.0, 0.3])
    diagram.GetInputPort("xdot_d").FixValue(context, [0.1, 0.0, 0.0])
    simulator.Initialize()
    period = sensors._publish_period

    def read(t):
        simulator.AdvanceTo(t)
        out = {}
        for name, system in (
            ("sensors", sensors),
            ("buffer", buffer),
            ("controller", controller),
        ):
            sub = system.GetMyContextFromRoot(context)
            out[name] = system.GetOutputPort("fault").Eval(sub)[0]
        sub = controller.GetMyContextFromRoot(context)
        out["qdot"] = controller.GetOutputPort("qdot").Eval(sub).copy()
        sub = sensors.GetMyContextFromRoot(context)
        out["distance"] = sensors.GetOutputPort("distance").Eval(sub).copy()
        # The scene itself stays healthy: the truth distance is finite.
        sub = truth.GetMyContextFromRoot(context)
        out["truth"] = truth.GetOutputPort("min_distance").Eval(sub)[0]
        return out

    before = read(start - 0.5 * period)
    assert (before["sensors"], before["buffer"], before["controller"]) == (
        0.0,
        0.0,
        0.0,
    )
    assert np.abs(before["qdot"]).max() > 1e-3
    first = read(start + 0.5 * period)  # the first NaN sample is at start
    during = read(0.5 * (start + stop) + 0.5 * period)
    for out in (first, during):
        assert (out["sensors"], out["buffer"], out["controller"]) == (
            1.0,
            1.0,
            1.0,
        )
        np.testing.assert_array_equal(out["qdot"], 0.0)
        np.testing.assert_array_equal(out["distance"], sensors._min_range)
        assert np.isfinite(out["truth"])
    after = read(stop + 1.5 * period)
    assert (after["sensors"], after["buffer"], after["controller"]) == (
        0.0,
        0.0,
        0.0,
    )
    # Moving again (not equal to before: the ADC noise differs per sample).
    assert np.abs(after["qdot"]).max() > 1e-3
    assert (after["distance"] > sensors._min_range).any()
