"""Cost of the skin → level → speed chain per 1 kHz step (seed §4).

- ``speed_scaler_step_us``: one periodic update of :class:`SpeedScaler`
  through the Simulator, the level changing every 20 ms so ruckig replans
  often (median per step over 1000-step runs).
- ``speed_scaler_ruckig_us``: the bare ruckig velocity-interface update
  inside it.
- ``skin_sample_us``: one sample of :class:`ProximitySkin` (49 taxels:
  gating query + vectorised distances) with a hand 2 cm from the skin;
  ``skin_sample_far_us`` with the hand 1 m away (gating query only);
  ``skin_measure_point_queries_us``: the reference measurement with one
  Drake point query per measuring point (44), the baseline of the
  vectorised path.
- baseline: a minimal Python LeafSystem's discrete step in the same process
  (``closerange.analysis.bench_framework``), the floor of any Python system.

  python -m closerange.analysis.bench_skin
"""

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial
from ruckig import ControlInterface, InputParameter, OutputParameter, Ruckig

from closerange.analysis.bench_framework import (
    PythonDiscreteGain,
    discrete_step_simulator,
    step_time,
)
from closerange.analysis.benchutil import median_time, print_table
from closerange.systems.skin.proximity_skin import (
    ProximitySkin,
    ProximitySkinConfig,
)
from closerange.systems.skin.speed_scaler import SpeedScaler, SpeedScalerConfig
from tests.reference.skin_point_queries import SkinByPointQueries

STEPS = 1000


def _level_sequence():
    """Level = (t / 20 ms) mod 7 for 60 s (Drake's TrajectorySource, zero
    order hold), stepping through the levels 0..6."""
    times = np.arange(0.0, 60.0, 0.02)
    levels = (np.arange(len(times)) % 7).astype(float)
    return TrajectorySource(
        PiecewisePolynomial.ZeroOrderHold(times, levels[np.newaxis, :])
    )


def _scaler_simulator():
    builder = DiagramBuilder()
    source = builder.AddSystem(_level_sequence())
    scaler = builder.AddSystem(SpeedScaler(SpeedScalerConfig()))
    builder.Connect(
        source.get_output_port(), scaler.GetInputPort("safety_level")
    )
    simulator = Simulator(builder.Build())
    simulator.Initialize()
    return simulator


def _level_source_only():
    builder = DiagramBuilder()
    builder.AddSystem(_level_sequence())
    simulator = Simulator(builder.Build())
    simulator.Initialize()
    return simulator


def _scaler_step_time(simulator, period):
    def advance():
        context = simulator.get_mutable_context()
        simulator.AdvanceTo(context.get_time() + STEPS * period)

    return median_time(advance, repeats=7, warmup=1) / STEPS


def _ruckig_time():
    ruckig = Ruckig(1, 0.001)
    inp, out = InputParameter(1), OutputParameter(1)
    inp.control_interface = ControlInterface.Velocity
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [0.4], [1.0], [10.0]
    inp.target_acceleration = [0.0]
    targets = np.array([0.4, 0.32, 0.26, 0.2, 0.14, 0.08, 0.01, 0.0])
    state = {"k": 0}

    def one_update():
        k = state["k"] = state["k"] + 1
        inp.current_position = [0.0]
        inp.current_velocity = [0.2 + 1e-6 * (k % 97)]
        inp.current_acceleration = [0.0]
        inp.target_velocity = [targets[k % 8]]
        ruckig.update(inp, out)

    return median_time(one_update, repeats=2001, warmup=10)


SKIN_SCENE = """<?xml version="1.0"?>
<sdf version="1.9"><model name="skinbot">
  <link name="support"><collision name="c"><geometry><cylinder>
    <radius>0.06</radius><length>0.35</length></cylinder></geometry>
  </collision></link>
  {frames}
</model></sdf>"""

HAND = """<?xml version="1.0"?>
<sdf version="1.9"><model name="hand"><link name="palm">
  <collision name="c"><geometry><sphere><radius>0.04</radius></sphere>
  </geometry></collision></link></model></sdf>"""


def _skin_time(hand_distance):
    frames = "".join(
        f'<frame name="taxel_{m}_{e}" attached_to="support"><pose>'
        f"{0.06 * np.cos(2 * np.pi * e / 7)} "
        f"{0.06 * np.sin(2 * np.pi * e / 7)}"
        f" {-0.15 + 0.05 * m} 0 {np.pi / 2} {2 * np.pi * e / 7}</pose></frame>"
        for m in range(7)
        for e in range(7)
    )
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    parser = Parser(plant)
    (robot,) = parser.AddModelsFromString(
        SKIN_SCENE.format(frames=frames), "sdf"
    )
    parser.AddModelsFromString(HAND, "sdf")
    plant.WeldFrames(
        plant.world_frame(), plant.GetFrameByName("support", robot)
    )
    plant.Finalize()
    skin = builder.AddSystem(
        ProximitySkin(plant, ProximitySkinConfig(), robot)
    )
    builder.Connect(
        scene_graph.get_query_output_port(), skin.GetInputPort("query_object")
    )
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant.SetFreeBodyPose(
        plant.GetMyMutableContextFromRoot(context),
        plant.GetBodyByName("palm"),
        RigidTransform([0.06 + hand_distance + 0.04, 0.0, -0.05]),
    )
    skin_context = skin.GetMyMutableContextFromRoot(context)
    state = skin.AllocateDiscreteVariables()
    query = skin.GetInputPort("query_object").Eval(skin_context)
    by_point_queries = SkinByPointQueries(plant, ProximitySkinConfig(), robot)

    def one_sample():
        skin.CalcForcedDiscreteVariableUpdate(skin_context, state)

    def one_reference_measurement():
        by_point_queries.measure(query)

    return (
        median_time(one_sample, repeats=500, warmup=5),
        median_time(one_reference_measurement, repeats=200, warmup=5),
    )


def run():
    period = SpeedScalerConfig().period
    with_scaler = _scaler_step_time(_scaler_simulator(), period)
    source_only = _scaler_step_time(_level_source_only(), period)
    scaler = max(with_scaler - source_only, 0.0)
    baseline = step_time(discrete_step_simulator(PythonDiscreteGain))
    ruckig = _ruckig_time()
    skin, skin_point_queries = _skin_time(0.02)
    skin_far, _ = _skin_time(1.0)
    results = {
        "speed_scaler_step_us": scaler * 1e6,
        "speed_scaler_ruckig_us": ruckig * 1e6,
        "skin_sample_us": skin * 1e6,
        "skin_sample_far_us": skin_far * 1e6,
        "skin_measure_point_queries_us": skin_point_queries * 1e6,
        "python_leafsystem_step_us": baseline * 1e6,
    }
    base = f"{baseline * 1e6:.3g} (Python LeafSystem step)"
    print_table(
        "Skin chain, one 1 kHz step (medians)",
        [
            ("speed_scaler_step_us", scaler * 1e6, base, scaler / baseline),
            ("speed_scaler_ruckig_us", ruckig * 1e6, base, ruckig / baseline),
            ("skin_sample_us", skin * 1e6, base, skin / baseline),
            ("skin_sample_far_us", skin_far * 1e6, base, skin_far / baseline),
        ],
    )
    print_table(
        "Skin measurement: vectorised vs one Drake query per point",
        [
            (
                "skin_sample_us",
                skin * 1e6,
                f"{skin_point_queries * 1e6:.3g} (44 point queries)",
                skin / skin_point_queries,
            ),
        ],
    )
    return results


if __name__ == "__main__":
    run()
