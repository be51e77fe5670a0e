"""Benchmark: momentum observer + contact force estimate per control step
(issue 9: ``observer_step_us``, 7-DoF KUKA LWR IV, target ≤ 50 µs).

Three numbers, all medians per step:

* ``observer_step_us``: the two Drake systems (MomentumObserver's discrete
  update + ContactForceEstimator's output) stepped by the Simulator at the
  5 ms period with fixed inputs — what a control loop pays.
* ``observer_compute_us``: the same arithmetic called directly (exact Cᵀq̇
  by the subtree-momentum formula, M, gravity, contact Jacobian, SVD
  pseudo-inverse), without the systems framework;
  ``observer_compute_autodiff_us`` with Cᵀq̇ from one AutoDiff mass matrix.
* baselines measured in the same process: ``drake_dynamics_terms_us``
  (M, C q̇ and g evaluated in double through pydrake: the least any
  Python observer must call) and ``python_leafsystem_step_us`` (a trivial
  Python LeafSystem's discrete step, from analysis/bench_framework.py).
"""

import numpy as np
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource
from pydrake.common.value import AbstractValue

from analysis.bench_framework import _PythonDiscreteGain, _simulator, \
    _step_time
from analysis.benchutil import median_time, print_table
from systems.contact_force_estimator import (ContactForceEstimator,
                                             ContactLocation,
                                             estimate_contact_forces,
                                             stacked_contact_jacobian)
from systems.model_paths import add_closerange_models, model_url
from systems.momentum_observer import (DynamicsWorkspace, MomentumObserver,
                                       MomentumObserverConfig,
                                       joint_damping_vector, observer_step)

PERIOD = 0.005
STEPS = 400


def lwr_plant():
    plant = MultibodyPlant(0.0)
    parser = Parser(plant)
    add_closerange_models(parser)
    parser.AddModels(url=model_url("kuka_lwr4/kuka_lwr4.sdf"))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("lwr_link_0"))
    plant.Finalize()
    return plant


def run():
    plant = lwr_plant()
    rng = np.random.default_rng(0)
    q = rng.uniform(-1, 1, 7)
    v = rng.uniform(-1, 1, 7)
    tau = rng.uniform(-5, 5, 7)
    body = plant.GetBodyByName("lwr_link_6")
    contacts = [ContactLocation(body.index(), np.array([0.0, 0.058, 0.0]))]

    # Pure computation, with each exact Cᵀq̇ method.
    plant_ad = plant.ToAutoDiffXd()
    damping = joint_damping_vector(plant)
    gains = np.full(7, 50.0)

    def compute_time(method):
        workspace = DynamicsWorkspace(plant, plant_ad, method=method)
        state = observer_step(np.zeros(30), q, v, tau, workspace, damping,
                              gains, PERIOD)

        def compute():
            new_state = observer_step(state, q, v, tau, workspace, damping,
                                      gains, PERIOD)
            plant.SetPositions(workspace.context, q)
            J = stacked_contact_jacobian(plant, workspace.context, contacts)
            estimate_contact_forces(J, new_state[7:14])

        return median_time(lambda: [compute() for _ in range(100)],
                           repeats=9, warmup=1) / 100, workspace

    compute_s, workspace = compute_time("spatial")
    compute_autodiff_s, _ = compute_time("autodiff")

    def dynamics_terms():
        plant.SetPositionsAndVelocities(workspace.context,
                                        np.concatenate([q, v]))
        plant.CalcMassMatrix(workspace.context)
        plant.CalcBiasTerm(workspace.context)
        plant.CalcGravityGeneralizedForces(workspace.context)

    terms_s = median_time(lambda: [dynamics_terms() for _ in range(100)],
                          repeats=9, warmup=1) / 100

    # The systems, stepped by the Simulator.
    builder = DiagramBuilder()
    observer = builder.AddSystem(MomentumObserver(
        plant, MomentumObserverConfig(period=PERIOD)))
    estimator = builder.AddSystem(ContactForceEstimator(plant))
    for name, value in (("position", q), ("velocity", v), ("torque", tau)):
        source = builder.AddSystem(ConstantVectorSource(value))
        builder.Connect(source.get_output_port(),
                        observer.GetInputPort(name))
    q_source = builder.AddSystem(ConstantVectorSource(q))
    builder.Connect(q_source.get_output_port(),
                    estimator.GetInputPort("position"))
    builder.Connect(observer.GetOutputPort("residual"),
                    estimator.GetInputPort("residual"))
    contact_source = builder.AddSystem(ConstantValueSource(
        AbstractValue.Make(contacts)))
    builder.Connect(contact_source.get_output_port(),
                    estimator.GetInputPort("contact_locations"))
    # The force estimate is pulled every step, as the admittance does.
    from pydrake.systems.primitives import VectorLogSink
    sink = builder.AddSystem(VectorLogSink(3, PERIOD))
    builder.Connect(estimator.GetOutputPort("force_estimate_W"),
                    sink.get_input_port())
    simulator = Simulator(builder.Build())
    simulator.Initialize()

    def advance():
        context = simulator.get_mutable_context()
        simulator.AdvanceTo(context.get_time() + STEPS * PERIOD)
        sink.GetMutableLog(sink.GetMyContextFromRoot(context)).Clear()

    step_s = median_time(advance, repeats=7, warmup=1) / STEPS
    python_s = _step_time(_simulator(_PythonDiscreteGain))

    results = {
        "observer_step_us": step_s * 1e6,
        "observer_compute_us": compute_s * 1e6,
        "observer_compute_autodiff_us": compute_autodiff_s * 1e6,
        "drake_dynamics_terms_us": terms_s * 1e6,
        "python_leafsystem_step_us": python_s * 1e6,
    }
    print_table("Momentum observer + force estimate, 7-DoF LWR (target "
                "≤ 50 µs)", [
                    ("observer_step_us", step_s * 1e6,
                     f"{terms_s * 1e6:.3g} (M, Cq̇, g in pydrake)",
                     step_s / terms_s),
                    ("observer_compute_us", compute_s * 1e6,
                     f"{terms_s * 1e6:.3g} (M, Cq̇, g in pydrake)",
                     compute_s / terms_s),
                    ("observer_compute_autodiff_us",
                     compute_autodiff_s * 1e6,
                     f"{compute_s * 1e6:.3g} (spatial Cᵀq̇)",
                     compute_autodiff_s / compute_s),
                    ("python_leafsystem_step_us", python_s * 1e6, "-", "-"),
                ])
    return results


if __name__ == "__main__":
    run()
