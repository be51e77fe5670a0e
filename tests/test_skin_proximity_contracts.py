"""The skin (seed §4) and distributed-proximity (seed §5) systems keep the
package's contracts: each validates its whole config in its constructor
(a bad value is an error naming the field and the value, never a less
cautious behaviour), and each keeps its state in the context (two
simulators side by side, or a cloned context, give exactly what one gives
alone)."""

import numpy as np
import pytest
from pydrake.geometry import SceneGraph
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import (
    AddMultibodyPlantSceneGraph,
    MultibodyPlant,
)
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Integrator
from pydrake.systems.rendering import MultibodyPositionToGeometryPose

from closerange.systems.common.config import ConfigError
from closerange.systems.proximity.ir_proximity import (
    IrProximityConfig,
    IrProximitySensors,
    IrSensorSpec,
)
from closerange.systems.proximity.nsb_controller import (
    NsbController,
    NsbControllerConfig,
)
from closerange.systems.proximity.protective_buffer import (
    ProtectiveBuffer,
    ProtectiveBufferConfig,
)
from closerange.systems.skin.proximity_skin import (
    ProximitySkin,
    ProximitySkinConfig,
)
from closerange.systems.skin.safety_levels import (
    SafetyLevelClassifier,
    SafetyLevelConfig,
    SafetyLineDecoder,
    SafetyLineEncoder,
    SafetyLinesConfig,
)
from closerange.systems.skin.skin_bus import (
    SkinBusConfig,
    SkinBusDecoder,
    SkinBusEncoder,
)
from closerange.systems.skin.speed_scaler import (
    SpeedScaler,
    SpeedScalerConfig,
)
from closerange.systems.skin.tcp_path import (
    TcpPathConfig,
    TcpPathFollower,
    TcpSpeedMeter,
    TcpSpeedMeterConfig,
)
from tests.fixtures.side_by_side import (
    assert_evaluations_independent,
    assert_simulations_independent,
)
from tests.test_ir_proximity import _build as ir_scene
from tests.test_protective_buffer import SENSORS, small_mobile_manipulator
from tests.test_proximity_skin import make_scene as skin_scene
from tests.test_proximity_skin import place_hand
from tests.test_tcp_path import CONFIG as TCP_PATH
from tests.test_tcp_path import L2, two_link_sdf


def _arm():
    plant = MultibodyPlant(0.0)
    (arm,) = Parser(plant).AddModelsFromString(two_link_sdf(), "sdf")
    plant.Finalize()
    return plant, arm


def _skinbot():
    from tests.test_proximity_skin import skinbot_sdf

    plant = MultibodyPlant(0.0)
    (robot,) = Parser(plant).AddModelsFromString(skinbot_sdf(), "sdf")
    plant.Finalize()
    return plant, robot


def _nsb(**overrides):
    values = dict(joints=["jx", "jy", "jyaw", "j1", "j2"], task_frame="l2")
    values.update(overrides)
    return NsbControllerConfig(**values)


def _ir_config(**overrides):
    values = dict(
        sensors=[IrSensorSpec(name="s", body="robot", axis_B=[1, 0, 0])]
    )
    values.update(overrides)
    return IrProximityConfig(**values)


def _ir_system(config):
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    from pydrake.multibody.tree import SpatialInertia, UnitInertia

    plant.AddRigidBody(
        "robot", SpatialInertia(1.0, np.zeros(3), UnitInertia.SolidSphere(0.1))
    )
    plant.Finalize()
    return IrProximitySensors(plant, scene_graph, config)


# name: (constructor call with one bad value, strings the error must hold)
BAD_CONFIGS = {
    "speed_scaler": (
        lambda: SpeedScaler(SpeedScalerConfig(max_jerk=-1.0)),
        ["SpeedScalerConfig.max_jerk", "-1.0"],
    ),
    "speed_scaler_levels": (
        lambda: SpeedScaler(
            SpeedScalerConfig(level_speeds_mm_s=[400, 320, 260, 200])
        ),
        ["level_speeds_mm_s", "[400, 320, 260, 200]"],
    ),
    "proximity_skin": (
        lambda: ProximitySkin(
            *_skinbot()[:1], ProximitySkinConfig(noise_std=-0.1), _skinbot()[1]
        ),
        ["ProximitySkinConfig.noise_std", "-0.1"],
    ),
    "safety_level_classifier": (
        lambda: SafetyLevelClassifier(
            SafetyLevelConfig(fault_level=9), [0], [1]
        ),
        ["SafetyLevelConfig.fault_level", "9"],
    ),
    "safety_line_encoder": (
        lambda: SafetyLineEncoder(SafetyLinesConfig(code="grey")),
        ["SafetyLinesConfig.code", "'grey'", "'gray'"],
    ),
    "safety_line_decoder": (
        lambda: SafetyLineDecoder(SafetyLinesConfig(line_delays=[0, -1, 0])),
        ["SafetyLinesConfig.line_delays", "[0, -1, 0]"],
    ),
    "skin_bus_encoder": (
        lambda: SkinBusEncoder(SkinBusConfig(drop_probability=1.5)),
        ["SkinBusConfig.drop_probability", "1.5"],
    ),
    "skin_bus_decoder": (
        lambda: SkinBusDecoder(SkinBusConfig(num_modules=0)),
        ["SkinBusConfig.num_modules", "0"],
    ),
    "tcp_path_follower": (
        lambda: TcpPathFollower(
            *_arm(), TcpPathConfig(waypoints=[[0, 0], [1, 1]], tcp_frame="l2")
        ),
        ["TcpPathConfig.waypoints", "[[0, 0], [1, 1]]"],
    ),
    "tcp_path_frame": (
        lambda: TcpPathFollower(
            *_arm(),
            TcpPathConfig(
                waypoints=TCP_PATH.waypoints, tcp_frame="no_such_frame"
            ),
        ),
        ["TcpPathConfig.tcp_frame", "'no_such_frame'"],
    ),
    "tcp_speed_meter": (
        lambda: TcpSpeedMeter(
            *_arm(), TcpSpeedMeterConfig(tcp_frame="tool", period=0.0)
        ),
        ["TcpSpeedMeterConfig.period", "0.0"],
    ),
    "ir_sensors": (
        lambda: _ir_system(_ir_config(cone_half_angle_deg=75.0)),
        ["IrProximityConfig.cone_half_angle_deg", "75.0"],
    ),
    "ir_sensor_type": (
        lambda: _ir_system(
            _ir_config(sensors=[IrSensorSpec(body="robot", type="GP2Y0A21")])
        ),
        ["IrSensorSpec.type", "'GP2Y0A21'", "IrProximityConfig.sensors[0]"],
    ),
    "protective_buffer": (
        lambda: ProtectiveBuffer(
            small_mobile_manipulator(),
            SENSORS,
            ProtectiveBufferConfig(rest_lengths=[0.2, np.nan, 0.1, 0.1]),
        ),
        ["ProtectiveBufferConfig.rest_lengths", "nan"],
    ),
    "nsb_controller": (
        lambda: NsbController(
            small_mobile_manipulator(), _nsb(lambda_type="smooth"), 2
        ),
        ["NsbControllerConfig.lambda_type", "'smooth'", "'ramp'"],
    ),
    "nsb_controller_gain": (
        lambda: NsbController(small_mobile_manipulator(), _nsb(gamma_o=-2), 2),
        ["NsbControllerConfig.gamma_o", "-2"],
    ),
}


@pytest.mark.parametrize("name", sorted(BAD_CONFIGS))
def test_constructor_rejects_a_bad_config_naming_field_and_value(name):
    make, expected = BAD_CONFIGS[name]
    with pytest.raises(ConfigError) as error:
        make()
    message = str(error.value)
    for text in expected:
        assert text in message, (text, message)
    assert len(message) < 300, message


# --------------------------------------------------------------------------
# State in the context.

TIMES = np.linspace(0.01, 0.2, 12)


def _fix(system, port, value):
    def setup(context):
        system.GetInputPort(port).FixValue(context, value)

    return setup


def _output(system, port):
    return lambda context: system.GetOutputPort(port).Eval(context)


def _outputs(system, ports):
    return lambda context: np.concatenate(
        [system.GetOutputPort(p).Eval(context) for p in ports]
    )


def test_speed_scaler_state_is_in_the_context():
    scaler = SpeedScaler(SpeedScalerConfig(resume_hold_time=0.0))
    assert_simulations_independent(
        scaler,
        _fix(scaler, "safety_level", [2.0]),
        _fix(scaler, "safety_level", [7.0]),
        _outputs(scaler, ["path_position", "path_speed", "stopped"]),
        TIMES,
    )


def test_safety_level_classifier_state_is_in_the_context():
    classifier = SafetyLevelClassifier(SafetyLevelConfig(), [0, 1], [2])

    def setup(voltages):
        def fix(context):
            classifier.GetInputPort("skin_voltages").FixValue(
                context, voltages
            )
            classifier.GetInputPort("skin_fault").FixValue(context, [0.0])

        return fix

    # A: level 3, held by the hysteresis band; B: contact.
    assert_simulations_independent(
        classifier,
        setup([0.3, 0.1, 0.0]),
        setup([0.0, 0.0, 1.0]),
        _outputs(classifier, ["safety_level", "contact"]),
        TIMES,
    )


def test_safety_line_encoder_state_is_in_the_context():
    encoder = SafetyLineEncoder(SafetyLinesConfig())
    assert_simulations_independent(
        encoder,
        _fix(encoder, "safety_level", [3.0]),
        _fix(encoder, "safety_level", [5.0]),
        _output(encoder, "lines"),
        TIMES,
    )


def test_skin_bus_state_is_in_the_context():
    config = SkinBusConfig(num_modules=2, corrupt_probability=0.3)
    builder = DiagramBuilder()
    encoder = builder.AddSystem(SkinBusEncoder(config))
    decoder = builder.AddSystem(SkinBusDecoder(config))
    builder.Connect(
        encoder.GetOutputPort("bus_bytes"), decoder.GetInputPort("bus_bytes")
    )
    builder.ExportInput(encoder.GetInputPort("adc_counts"), "adc_counts")
    builder.ExportOutput(decoder.GetOutputPort("skin_voltages"), "volts")
    builder.ExportOutput(decoder.GetOutputPort("skin_fault"), "fault")
    diagram = builder.Build()
    assert_simulations_independent(
        diagram,
        _fix(diagram, "adc_counts", np.arange(14.0)),
        _fix(diagram, "adc_counts", np.full(14, 1000.0)),
        _outputs(diagram, ["volts", "fault"]),
        TIMES,
    )


def test_proximity_skin_state_is_in_the_context():
    from closerange.systems.skin.proximity_skin import (
        default_proximity_pairs,
    )
    from tests.test_proximity_skin import R_HAND, proximity_point_W

    config = ProximitySkinConfig(noise_std=0.002)
    diagram, plant, skin, _ = skin_scene(config)
    # A: the hand 2 cm off the first proximity point (it then falls past
    # the skin, a free body); B: far away.
    p_WP, n_W = proximity_point_W(*default_proximity_pairs()[0])

    def hand_at(p_W):
        return lambda context: place_hand(plant, context, p_W)

    def read(context):
        return skin.GetOutputPort("adc_counts").Eval(
            skin.GetMyContextFromRoot(context)
        )

    assert_simulations_independent(
        diagram,
        hand_at(p_WP + n_W * (0.02 + R_HAND)),
        hand_at([5.0, 5.0, 5.0]),
        read,
        TIMES,
    )


def test_tcp_speed_meter_state_is_in_the_context():
    builder = DiagramBuilder()
    scene_graph = builder.AddSystem(SceneGraph())
    plant = MultibodyPlant(0.0)
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    (arm,) = Parser(plant).AddModelsFromString(two_link_sdf(), "sdf")
    plant.Finalize()
    speed = builder.AddSystem(Integrator(1))  # s(t) = v t
    follower = builder.AddSystem(TcpPathFollower(plant, arm, TCP_PATH))
    to_pose = builder.AddSystem(MultibodyPositionToGeometryPose(plant))
    meter = builder.AddSystem(
        TcpSpeedMeter(
            plant,
            arm,
            TcpSpeedMeterConfig(tcp_frame="tool", p_FoTcp_F=[L2, 0, 0]),
        )
    )
    builder.Connect(
        speed.get_output_port(), follower.GetInputPort("path_position")
    )
    builder.Connect(
        follower.GetOutputPort("positions"), to_pose.get_input_port()
    )
    builder.Connect(
        to_pose.get_output_port(),
        scene_graph.get_source_pose_port(plant.get_source_id()),
    )
    builder.Connect(
        scene_graph.get_query_output_port(),
        meter.GetInputPort("query_object"),
    )
    builder.ExportInput(speed.get_input_port(), "speed")
    builder.ExportOutput(meter.GetOutputPort("tcp_speed"), "tcp_speed")
    builder.ExportOutput(meter.GetOutputPort("p_WTcp"), "p_WTcp")
    diagram = builder.Build()
    assert_simulations_independent(
        diagram,
        _fix(diagram, "speed", [0.2]),
        _fix(diagram, "speed", [0.5]),
        _outputs(diagram, ["tcp_speed", "p_WTcp"]),
        TIMES,
    )


def test_ir_sensors_state_is_in_the_context():
    from pydrake.geometry import Box

    diagram, _, plant, _, system = ir_scene(
        [("wall", Box(0.1, 2.0, 2.0), RigidTransform([0.5, 0, 0]))],
        noise=1.0,
    )

    def robot_at(x):
        def setup(context):
            plant.SetFreeBodyPose(
                plant.GetMyMutableContextFromRoot(context),
                plant.GetBodyByName("robot"),
                RigidTransform([x, 0.0, 0.0]),
            )

        return setup

    def read(context):
        sensors_context = system.GetMyContextFromRoot(context)
        return np.concatenate(
            [
                system.GetOutputPort(name).Eval(sensors_context)
                for name in ("distance", "adc_counts")
            ]
        )

    assert_simulations_independent(
        diagram, robot_at(0.1), robot_at(-0.3), read, TIMES
    )


def test_buffer_and_controller_caches_are_per_context():
    plant = small_mobile_manipulator()
    buffer = ProtectiveBuffer(plant, SENSORS, ProtectiveBufferConfig())
    r = buffer.rest_lengths()
    directions = np.tile([1.0, 0.0, 0.0], 4)
    assert_evaluations_independent(
        buffer,
        dict(distance=0.5 * r, direction_W=directions, positions=np.zeros(5)),
        dict(
            distance=0.7 * r,
            direction_W=directions,
            positions=np.full(5, 0.3),
        ),
        ["sigma", "J_o", "energies"],
    )
    controller = NsbController(plant, _nsb(p_EQ=[0.3, 0, 0]), 2)
    common = dict(xdot_d=np.zeros(3), sigma=[0.01], J_o=np.ones(5))
    assert_evaluations_independent(
        controller,
        dict(
            common,
            positions=np.zeros(5),
            x_d=[1.0, 0.0, 0.3],
            distance=[0.2, 0.5],
        ),
        dict(
            common,
            positions=np.full(5, 0.4),
            x_d=[0.0, 1.0, 0.3],
            distance=[0.6, 0.5],
        ),
        ["qdot", "x", "lambda"],
    )


def test_the_side_by_side_check_catches_state_kept_on_self():
    """The check is not vacuous: a system that keeps a running sum on
    ``self`` (shared by every context) fails it."""
    from pydrake.systems.framework import LeafSystem

    class SumOnSelf(LeafSystem):
        def __init__(self):
            super().__init__()
            self._u = self.DeclareVectorInputPort("u", 1)
            self._x = self.DeclareDiscreteState(1)
            self._sum = 0.0
            self.DeclarePeriodicDiscreteUpdateEvent(0.01, 0.0, self._update)
            self.DeclareStateOutputPort("y", self._x)

        def _update(self, context, state):
            self._sum += self._u.Eval(context)[0]
            state.set_value([self._sum])

    system = SumOnSelf()
    with pytest.raises(AssertionError):
        assert_simulations_independent(
            system,
            _fix(system, "u", [1.0]),
            _fix(system, "u", [2.0]),
            _output(system, "y"),
            TIMES,
        )
