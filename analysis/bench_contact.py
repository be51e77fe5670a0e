"""Benchmark: momentum observer + contact force estimate per control step
(``observer_step_us``, 7-DoF KUKA LWR IV, target ≤ 50 µs).

All numbers are medians per step, wall time (``_us``) and CPU time of this
process (``_cpu_us``: the 2-core machine is shared, so wall time is noisy):

* ``observer_step_us``: the two Drake systems (MomentumObserver's discrete
  update + ContactForceEstimator's output) stepped by the Simulator at the
  5 ms period with fixed inputs — what a control loop pays.
  ``observer_step_reference_us``: the peer, measured in the same process,
  interleaved: the same two systems on the tests' Drake references
  (tests/reference: M, g, C v through pydrake and Ṁ from one AutoDiff
  mass matrix; Drake's Jacobian and numpy's SVD).
* ``observer_compute_us``: the same arithmetic called directly, without
  the systems framework; ``observer_compute_reference_us`` on the
  references.
* ``observer_framework_cpu_us``: step minus compute CPU time, what the two
  Python LeafSystems (ports, state copy, cache, output) add.
* baselines: ``drake_dynamics_terms_us`` (M, C q̇ and g evaluated in double
  through pydrake) and ``python_leafsystem_step_us`` (a trivial Python
  LeafSystem's discrete step, from closerange.analysis.bench_framework): the
  framework's floor for each of our two Python systems.
"""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import (
    ConstantValueSource,
    ConstantVectorSource,
    VectorLogSink,
)

from closerange.analysis.bench_framework import PERIOD as FRAMEWORK_PERIOD
from closerange.analysis.bench_framework import STEPS as FRAMEWORK_STEPS
from closerange.analysis.bench_framework import (
    PythonDiscreteGain,
    discrete_step_simulator,
)
from closerange.analysis.benchutil import median_wall_cpu, print_table
from closerange.systems.contact.contact_force_estimator import (
    ContactForceEstimator,
    ContactLocation,
)
from closerange.systems.contact.momentum_observer import (
    MomentumObserver,
    MomentumObserverConfig,
)
from tests.fixtures.lwr import lwr_plant
from tests.reference.contact_force_reference import (
    ReferenceContactForceEstimator,
)
from tests.reference.momentum_reference import ReferenceMomentumObserver

PERIOD = 0.005
STEPS = 400


def _systems_simulator(plant, q, v, tau, contacts, fast):
    """The observer and the estimator (``fast``: production, else the
    tests' references) stepped at PERIOD with constant inputs."""
    builder = DiagramBuilder()
    config = MomentumObserverConfig(period=PERIOD)
    observer_class = MomentumObserver if fast else ReferenceMomentumObserver
    estimator_class = (
        ContactForceEstimator if fast else ReferenceContactForceEstimator
    )
    observer = builder.AddSystem(observer_class(plant, config))
    estimator = builder.AddSystem(estimator_class(plant))
    for name, value in (("position", q), ("velocity", v), ("torque", tau)):
        source = builder.AddSystem(ConstantVectorSource(value))
        builder.Connect(source.get_output_port(), observer.GetInputPort(name))
    q_source = builder.AddSystem(ConstantVectorSource(q))
    builder.Connect(
        q_source.get_output_port(), estimator.GetInputPort("position")
    )
    builder.Connect(
        observer.GetOutputPort("residual"), estimator.GetInputPort("residual")
    )
    contact_source = builder.AddSystem(
        ConstantValueSource(AbstractValue.Make(contacts))
    )
    builder.Connect(
        contact_source.get_output_port(),
        estimator.GetInputPort("contact_locations"),
    )
    # The force estimate is pulled every step, as the admittance does.
    sink = builder.AddSystem(VectorLogSink(3, PERIOD))
    builder.Connect(
        estimator.GetOutputPort("force_estimate_W"), sink.get_input_port()
    )
    simulator = Simulator(builder.Build())
    simulator.Initialize()

    def advance():
        context = simulator.get_mutable_context()
        simulator.AdvanceTo(context.get_time() + STEPS * PERIOD)
        sink.GetMutableLog(sink.GetMyContextFromRoot(context)).Clear()

    return advance


def run():
    plant = lwr_plant()
    rng = np.random.default_rng(0)
    q = rng.uniform(-1, 1, 7)
    v = rng.uniform(-1, 1, 7)
    tau = rng.uniform(-5, 5, 7)
    body = plant.GetBodyByName("lwr_link_6")
    contacts = [ContactLocation(body.index(), np.array([0.0, 0.058, 0.0]))]

    # Pure computation: the update and the estimate without the framework.
    observer = MomentumObserver(plant, MomentumObserverConfig(period=PERIOD))
    estimator = ContactForceEstimator(plant)
    references = (
        ReferenceMomentumObserver(plant, MomentumObserverConfig(PERIOD)),
        ReferenceContactForceEstimator(plant),
    )

    def compute_time(observer, estimator):
        observer_context = observer.CreateDefaultContext()
        estimator_context = estimator.CreateDefaultContext()
        for name, value in (("position", q), ("velocity", v), ("torque", tau)):
            observer.GetInputPort(name).FixValue(observer_context, value)
        state = observer_context.get_mutable_discrete_state()
        update = observer._UpdateResidual

        def compute():
            update(observer_context, state)
            residual = state.get_vector().get_value()[7:14]
            estimator._estimate_forces(
                estimator_context, q, residual, contacts
            )

        wall, cpu = median_wall_cpu(lambda: [compute() for _ in range(100)])
        return wall / 100, cpu / 100

    compute_s, compute_cpu_s = compute_time(observer, estimator)
    ref_compute_s, ref_compute_cpu_s = compute_time(*references)
    drake_context = plant.CreateDefaultContext()

    def dynamics_terms():
        plant.SetPositionsAndVelocities(drake_context, np.concatenate([q, v]))
        plant.CalcMassMatrix(drake_context)
        plant.CalcBiasTerm(drake_context)
        plant.CalcGravityGeneralizedForces(drake_context)

    terms_s, _ = median_wall_cpu(
        lambda: [dynamics_terms() for _ in range(100)]
    )
    terms_s /= 100

    # The systems, stepped by the Simulator, compiled and reference paths
    # interleaved so that both see the same machine load.
    fast = _systems_simulator(plant, q, v, tau, contacts, fast=True)
    reference = _systems_simulator(plant, q, v, tau, contacts, fast=False)
    samples = {"fast": [], "reference": []}
    for _ in range(2):
        for name, advance in (("fast", fast), ("reference", reference)):
            samples[name].append(median_wall_cpu(advance, repeats=4))
    step_s, step_cpu_s = (
        min(s[i] for s in samples["fast"]) / STEPS for i in (0, 1)
    )
    ref_step_s, ref_step_cpu_s = (
        min(s[i] for s in samples["reference"]) / STEPS for i in (0, 1)
    )

    framework = discrete_step_simulator(PythonDiscreteGain)

    def advance_framework():
        context = framework.get_mutable_context()
        framework.AdvanceTo(
            context.get_time() + FRAMEWORK_STEPS * FRAMEWORK_PERIOD
        )

    python_s, python_cpu_s = (
        x / FRAMEWORK_STEPS
        for x in median_wall_cpu(advance_framework, repeats=7)
    )

    results = {
        "observer_step_us": step_s * 1e6,
        "observer_step_cpu_us": step_cpu_s * 1e6,
        "observer_step_reference_us": ref_step_s * 1e6,
        "observer_step_reference_cpu_us": ref_step_cpu_s * 1e6,
        "observer_compute_us": compute_s * 1e6,
        "observer_compute_cpu_us": compute_cpu_s * 1e6,
        "observer_compute_reference_us": ref_compute_s * 1e6,
        "observer_compute_reference_cpu_us": ref_compute_cpu_s * 1e6,
        # What the two Python systems cost around the compiled arithmetic.
        "observer_framework_cpu_us": (step_cpu_s - compute_cpu_s) * 1e6,
        "drake_dynamics_terms_us": terms_s * 1e6,
        "python_leafsystem_step_us": python_s * 1e6,
        "python_leafsystem_step_cpu_us": python_cpu_s * 1e6,
    }
    print_table(
        "Momentum observer + force estimate, 7-DoF LWR (target ≤ 50 µs)",
        [
            (
                "observer_step_us",
                step_s * 1e6,
                f"{ref_step_s * 1e6:.3g} (tests/reference)",
                step_s / ref_step_s,
            ),
            (
                "observer_step_cpu_us",
                step_cpu_s * 1e6,
                f"{ref_step_cpu_s * 1e6:.3g} (tests/reference)",
                step_cpu_s / ref_step_cpu_s,
            ),
            (
                "observer_compute_us",
                compute_s * 1e6,
                f"{ref_compute_s * 1e6:.3g} (tests/reference)",
                compute_s / ref_compute_s,
            ),
            (
                "observer_compute_cpu_us",
                compute_cpu_s * 1e6,
                f"{ref_compute_cpu_s * 1e6:.3g} (tests/reference)",
                compute_cpu_s / ref_compute_cpu_s,
            ),
            (
                "observer_framework_cpu_us",
                (step_cpu_s - compute_cpu_s) * 1e6,
                f"{python_cpu_s * 1e6:.3g} (trivial Python step)",
                (step_cpu_s - compute_cpu_s) / python_cpu_s,
            ),
            ("drake_dynamics_terms_us", terms_s * 1e6, "-", "-"),
            ("python_leafsystem_step_us", python_s * 1e6, "-", "-"),
            ("python_leafsystem_step_cpu_us", python_cpu_s * 1e6, "-", "-"),
        ],
    )
    return results


if __name__ == "__main__":
    run()
