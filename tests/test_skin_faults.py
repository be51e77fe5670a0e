"""A NaN pose in the skin's scene is a flagged fault with a conservative
output, never an exception (issue 15): the skin marks the sample as
without valid data (``fault``, NaN counts, an obstacle at every element),
and through the SPI bus the host's classifier goes to its fault level (7,
the highest danger level: stop), then everything clears when the poses
are good again. Ground truth: the same scene's readings before the fault
(noise off, same sample index)."""

import numpy as np

from closerange.systems.skin.proximity_skin import ProximitySkinConfig
from closerange.systems.skin.safety_levels import (
    SafetyLevelClassifier,
    SafetyLevelConfig,
)
from closerange.systems.skin.skin_bus import (
    SkinBusConfig,
    SkinBusDecoder,
    SkinBusEncoder,
)
from closerange.systems.skin.speed_scaler import SpeedScaler, SpeedScalerConfig
from tests.test_proximity_skin import make_scene, place_hand, sample

NEAR_HAND_W = [0.3 + 0.06 + 0.04 + 0.02, -0.2, 0.8 - 0.1]  # 2 cm off
NAN_HAND_W = [np.nan, -0.2, 0.7]


def _skin_sample(skin, context, step=0):
    out = sample(skin, context, step)
    skin_context = skin.GetMyContextFromRoot(context)
    out["fault"] = skin.GetOutputPort("fault").Eval(skin_context).copy()
    return out


def test_skin_flags_a_nan_pose_and_reads_an_obstacle_at_every_element():
    diagram, plant, skin, context = make_scene(
        ProximitySkinConfig(noise_std=0.0)
    )
    place_hand(plant, context, NEAR_HAND_W)
    good = _skin_sample(skin, context)
    assert good["fault"][0] == 0.0
    assert good["adc_counts"].max() > 50  # the hand is seen
    place_hand(plant, context, NAN_HAND_W)
    bad = _skin_sample(skin, context)
    assert bad["fault"][0] == 1.0
    assert np.isnan(bad["adc_counts"]).all()
    assert np.isnan(bad["element_voltages"]).all()
    emitters = np.zeros(49, dtype=bool)
    emitters[skin._pairs[:, 0]] = True
    np.testing.assert_array_equal(bad["element_distance"][~emitters], 0.0)
    assert np.isnan(bad["element_distance"][emitters]).all()
    place_hand(plant, context, NEAR_HAND_W)
    again = _skin_sample(skin, context)
    for key, value in good.items():
        np.testing.assert_array_equal(again[key], value, key)


def _forced_update(system, root_context):
    context = system.GetMyMutableContextFromRoot(root_context)
    state = system.AllocateDiscreteVariables()
    system.CalcForcedDiscreteVariableUpdate(context, state)
    context.SetDiscreteState(state.get_vector().value().copy())
    return context


def test_a_nan_pose_drives_the_host_to_the_highest_danger_level():
    """skin -> bus encoder -> bus decoder -> classifier -> speed scaler,
    sampled in order each period: far hand, then a NaN hand pose for a few
    samples, then the far hand again."""
    from pydrake.systems.framework import DiagramBuilder

    diagram, plant, skin, context = make_scene(
        ProximitySkinConfig(noise_std=0.0)
    )
    bus = SkinBusConfig()
    levels = SafetyLevelConfig()
    builder = DiagramBuilder()
    encoder = builder.AddSystem(SkinBusEncoder(bus))
    decoder = builder.AddSystem(SkinBusDecoder(bus))
    classifier = builder.AddSystem(
        SafetyLevelClassifier(
            levels,
            skin.detector_indices,
            skin.force_indices,
            force_rest_voltages=skin._config.force_rest_voltage,
            num_elements=49,
        )
    )
    scaler = builder.AddSystem(SpeedScaler(SpeedScalerConfig()))
    builder.ExportInput(encoder.GetInputPort("adc_counts"), "adc_counts")
    builder.Connect(
        encoder.GetOutputPort("bus_bytes"), decoder.GetInputPort("bus_bytes")
    )
    for name in ("skin_voltages", "skin_fault"):
        builder.Connect(
            decoder.GetOutputPort(name), classifier.GetInputPort(name)
        )
    builder.Connect(
        classifier.GetOutputPort("safety_level"),
        scaler.GetInputPort("safety_level"),
    )
    host = builder.Build()
    host_context = host.CreateDefaultContext()
    far_hand_W = [1.5, -0.2, 0.8]
    log = []
    for step in range(30):
        hand = NAN_HAND_W if 10 <= step < 15 else far_hand_W
        place_hand(plant, context, hand)
        readings = _skin_sample(skin, context, step)
        host_context.SetTime(step * bus.period)
        host.GetInputPort("adc_counts").FixValue(
            host_context, readings["adc_counts"]
        )
        for system in (encoder, decoder, classifier, scaler):
            _forced_update(system, host_context)
        sub = classifier.GetMyContextFromRoot(host_context)
        scaler_context = scaler.GetMyContextFromRoot(host_context)
        log.append(
            (
                readings["fault"][0],
                classifier.GetOutputPort("safety_level").Eval(sub)[0],
                classifier.GetOutputPort("fault").Eval(sub)[0],
                scaler.GetOutputPort("stopped").Eval(scaler_context)[0],
            )
        )
    log = np.array(log)
    skin_fault, level, level_fault, stopped = log.T
    np.testing.assert_array_equal(
        skin_fault, [1.0 if 10 <= k < 15 else 0.0 for k in range(30)]
    )
    # Healthy and far: level 0 and moving before the fault.
    assert (level[2:10] == 0).all() and (stopped[2:10] == 0).all()
    # The bad samples reach the host in the same ordered pass: level 7
    # (highest danger) with the fault flag, and the scaler stops.
    assert levels.fault_level == 7
    assert (level[10:15] == 7).all()
    assert (level_fault[10:15] == 1).all()
    assert (stopped[10:15] == 1).all()
    # Good poses again: the classifier clears at once (level 0, no fault);
    # the scaler holds its contact stop for its resume time, as designed.
    assert (level[16:] == 0).all() and (level_fault[16:] == 0).all()


def test_tcp_speed_meter_reads_no_measurement_for_a_nan_pose():
    """A NaN pose of the TCP body: p_WTcp is NaN for that sample (no
    exception) and the speed is back after two good samples."""
    from pydrake.math import RigidTransform
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    from closerange.systems.skin.tcp_path import (
        TcpSpeedMeter,
        TcpSpeedMeterConfig,
    )

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    (tool,) = Parser(plant).AddModelsFromString(
        """<?xml version="1.0"?><sdf version="1.9"><model name="tool">
        <link name="b"><inertial><mass>1</mass></inertial></link>
        <frame name="tcp" attached_to="b"/></model></sdf>""",
        "sdf",
    )
    plant.Finalize()
    period = 0.01
    meter = builder.AddSystem(
        TcpSpeedMeter(
            plant,
            tool,
            TcpSpeedMeterConfig(tcp_frame="tcp", period=period),
        )
    )
    builder.Connect(
        scene_graph.get_query_output_port(), meter.GetInputPort("query_object")
    )
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    meter_context = meter.GetMyMutableContextFromRoot(context)
    body = plant.GetBodyByName("b")
    speed = 0.3  # [m/s] along x
    log = []
    for step in range(12):
        x = speed * period * step
        p = [np.nan, 0.0, 0.0] if step == 5 else [x, 0.0, 0.0]
        plant.SetFreeBodyPose(plant_context, body, RigidTransform(p))
        meter_context.SetDiscreteState(
            meter.EvalUniquePeriodicDiscreteUpdate(meter_context)
        )
        log.append(
            (
                meter.GetOutputPort("p_WTcp").Eval(meter_context)[0],
                meter.GetOutputPort("tcp_speed").Eval(meter_context)[0],
            )
        )
    x_log, v_log = np.array(log).T
    assert np.isnan(x_log[5]) and np.isnan(v_log[5:7]).all()
    np.testing.assert_allclose(v_log[1:5], speed, rtol=1e-9)
    np.testing.assert_allclose(v_log[7:], speed, rtol=1e-9)
