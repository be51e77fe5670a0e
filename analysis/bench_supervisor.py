"""The SafetySupervisor's step as it runs in a diagram.

The OmniRob + LWR (10 DoF) with a person 0.6 m beside its forearm, which
moves towards them: every input of the ssm_pfl policy connected (constant
sources), so each step reads them, evaluates J and M at the closest point,
S_p, the SSM scale and the PFL limit. Timed through ``Simulator.AdvanceTo``
over 1000 periodic updates, against the peer of ``bench_framework`` in the
same process: a minimal Python LeafSystem discrete step (0.5 u + 0.5 x on 7
numbers).
"""

import numpy as np
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from closerange.analysis.bench_framework import PythonDiscreteGain
from closerange.analysis.benchutil import median_wall_cpu, print_table
from closerange.systems.common.model_paths import (
    add_closerange_models,
    model_url,
)
from closerange.systems.supervisor.safety_supervisor import (
    SafetySupervisor,
    SafetySupervisorConfig,
)

STEPS = 1000


def _omnirob_plant():
    plant = MultibodyPlant(0.0)
    parser = Parser(plant)
    add_closerange_models(parser)
    (robot,) = parser.AddModels(url=model_url("omnirob_lwr/omnirob_lwr.sdf"))
    plant.WeldFrames(
        plant.world_frame(), plant.GetFrameByName("omnirob_origin")
    )
    plant.Finalize()
    return plant, robot


def supervisor_simulator(config=None):
    """A diagram: constant inputs → SafetySupervisor (returned with it)."""
    config = config or SafetySupervisorConfig(
        sensor_frames=[
            "omnirob_lwr::camera_left_mount",
            "omnirob_lwr::camera_right_mount",
        ]
    )
    plant, robot = _omnirob_plant()
    q = np.zeros(plant.num_positions())
    q[plant.GetJointByName("lwr_joint_2").position_start()] = 0.6
    q[plant.GetJointByName("lwr_joint_4").position_start()] = -1.2
    v = np.zeros(plant.num_velocities())
    v[plant.GetJointByName("lwr_joint_1").velocity_start()] = 0.8
    v[plant.GetJointByName("lwr_joint_2").velocity_start()] = -0.4
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    forearm = plant.GetBodyByName("lwr_link_4")
    p_WR = plant.EvalBodyPoseInWorld(context, forearm).translation()
    p_WO = p_WR + [0.0, -0.6, 0.0]
    builder = DiagramBuilder()
    supervisor = builder.AddSystem(
        SafetySupervisor(plant, [robot], config, num_sensors=4)
    )
    inputs = {
        "min_distance": [0.6],
        "closest_points_W": np.r_[p_WR, p_WO],
        "closest_body": [float(forearm.index())],
        "monitor_latency": [0.12],
        "sensor_fault": np.zeros(4),
        "unobserved_distance": [np.inf],
        "robot_state": np.r_[q, v],
        "nominal_velocity": v,
        "contact_detected": [0.0],
        "contact_force_W": np.zeros(3),
        "body_region": [8.0],
    }
    for name, value in inputs.items():
        source = builder.AddSystem(ConstantVectorSource(np.asarray(value)))
        builder.Connect(
            source.get_output_port(), supervisor.GetInputPort(name)
        )
    simulator = Simulator(builder.Build())
    simulator.Initialize()
    return simulator, supervisor


def _peer_simulator():
    builder = DiagramBuilder()
    source = builder.AddSystem(ConstantVectorSource(np.ones(7)))
    gain = builder.AddSystem(PythonDiscreteGain(7))
    builder.Connect(source.get_output_port(), gain.get_input_port())
    simulator = Simulator(builder.Build())
    simulator.Initialize()
    return simulator


def _step_time(simulator, period):
    """(wall, CPU) [s] of one update, medians over blocks of STEPS."""

    def advance():
        context = simulator.get_mutable_context()
        simulator.AdvanceTo(context.get_time() + STEPS * period)

    wall, cpu = median_wall_cpu(advance, repeats=9, warmup=1)
    return wall / STEPS, cpu / STEPS


def run():
    simulator, supervisor = supervisor_simulator()
    step, step_cpu = _step_time(simulator, supervisor.config.period)
    # The peer's period is bench_framework's 1 kHz; the cost of one event
    # does not depend on it.
    peer, peer_cpu = _step_time(_peer_simulator(), 0.001)
    mode = supervisor.GetOutputPort("mode").Eval(
        supervisor.GetMyContextFromRoot(simulator.get_context())
    )[0]
    results = {
        "supervisor_step_us": step * 1e6,
        "supervisor_step_cpu_us": step_cpu * 1e6,
        "supervisor_peer_python_step_us": peer * 1e6,
        "supervisor_peer_python_step_cpu_us": peer_cpu * 1e6,
    }
    print_table(
        "SafetySupervisor step in a diagram (OmniRob + LWR, "
        f"mode {SafetySupervisor.mode_names[int(mode)]}); the peer: a "
        "minimal Python LeafSystem step, same process",
        [
            ("supervisor_step_us (wall)", step * 1e6, peer * 1e6, step / peer),
            (
                "supervisor_step_cpu_us (CPU)",
                step_cpu * 1e6,
                peer_cpu * 1e6,
                step_cpu / peer_cpu,
            ),
        ],
    )
    return results


if __name__ == "__main__":
    run()
