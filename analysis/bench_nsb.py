"""Cost of one step of the distributed proximity pipeline (seed §5.3).

One step = the 10 IR sensors (poses from SceneGraph, analytic ray fan,
Sharp curve, ADC) + the protective buffer (sigma, J_o) + the NSB controller
(J_g, weighted pseudo-inverse, lambda, joint-limit check) for the 8-DoF
youBot in the nsb_case4 scene (the most cluttered). The sensors publish at
about 300 Hz; the target is <= 200 us per step.

Baselines measured in this process (interleaved with the production
path, the numba kinematics kernel):
  - ``nsb_step_reference_us`` (and ``_sensors_`` / ``_buffer_controller_``):
    the same step on Drake's own kinematics, same inputs: every frame posed
    by a QueryObject call (the sensors' positions input unconnected), and
    the buffer's and the controller's points and Jacobians from Drake's
    CalcPointsPositions / CalcJacobianTranslationalVelocity through the
    bindings (their generic fallback for chains the kernel does not model;
    pydrake's release build, one plant context per system context);
  - ``truth_distance_us``: the exact robot-obstacle distance from SceneGraph
    (``GroundTruthDistance``, all geometry pairs), the obvious Drake-native
    alternative to the sensor model (and what the controller may not see);
  - ``python_leafsystem_eval_us``: one output evaluation of a trivial
    Python LeafSystem after an input change, i.e. the fixed cost each of our
    three Python systems pays per step.

Run: ``python -m closerange.analysis.bench_nsb``.
"""

import numpy as np
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from closerange.analysis.benchutil import print_table
from tests.fixtures.nsb_pipeline import drive_configurations, nsb_pipeline

STEPS = 300  # one second of sensor samples


class _Echo(LeafSystem):
    """y = u, in Python: the framework cost of one Python evaluation."""

    def __init__(self, size):
        super().__init__()
        self._u = self.DeclareVectorInputPort("u", size)
        self.DeclareVectorOutputPort("y", size, self._calc)

    def _calc(self, context, output):
        output.SetFromVector(self._u.Eval(context))


def _step_functions(drake_kinematics):
    """Timed loops over STEPS configurations of the pipeline on the
    kinematics kernel or on Drake's kinematics: the whole step, the sensors
    alone, buffer + controller alone, and the SceneGraph truth distance."""
    diagram, plant, robot, sensors, buffer, controller, truth = nsb_pipeline(
        drake_kinematics=drake_kinematics
    )
    context = diagram.CreateDefaultContext()
    q_port = diagram.GetInputPort("q")
    diagram.GetInputPort("x_d").FixValue(context, [1.0, 0.0, 0.3])
    diagram.GetInputPort("xdot_d").FixValue(context, [0.1, 0.0, 0.0])
    sensors_context = sensors.GetMyMutableContextFromRoot(context)
    controller_context = controller.GetMyContextFromRoot(context)
    qdot_port = controller.GetOutputPort("qdot")
    qs = drive_configurations(plant, robot, STEPS)

    def step(q):
        # Sensor sample (discrete update), then buffer + controller on it.
        q_port.FixValue(context, q)
        readings = sensors.EvalUniquePeriodicDiscreteUpdate(sensors_context)
        sensors_context.SetDiscreteState(readings)
        return qdot_port.Eval(controller_context)

    def all_steps():
        for q in qs:
            step(q)

    def sensors_only():
        for q in qs:
            q_port.FixValue(context, q)
            sensors.EvalUniquePeriodicDiscreteUpdate(sensors_context)

    def truth_only():
        truth_context = truth.GetMyContextFromRoot(context)
        port = truth.GetOutputPort("min_distance")
        for q in qs:
            q_port.FixValue(context, q)
            port.Eval(truth_context)

    def buffer_controller_only():
        for q in qs:
            q_port.FixValue(context, q)
            qdot_port.Eval(controller_context)

    return dict(
        nsb_step=all_steps,
        nsb_sensors=sensors_only,
        nsb_buffer_controller=buffer_controller_only,
        truth_distance=truth_only,
    ), sensors


def _interleaved_medians(fns, repeats):
    """{key: (median wall [s], median process CPU [s])} of each fn, the
    keys interleaved round by round so that a change of machine load hits
    all of them alike (wall = perf_counter, as in benchutil.median_time)."""
    import statistics
    import time

    for fn in fns.values():
        fn()  # warm-up (JIT, caches)
    samples = {key: [] for key in fns}
    for _ in range(repeats):
        for key, fn in fns.items():
            wall, cpu = time.perf_counter(), time.process_time()
            fn()
            samples[key].append(
                (time.perf_counter() - wall, time.process_time() - cpu)
            )
    return {
        key: (
            statistics.median(w for w, _ in v),
            statistics.median(c for _, c in v),
        )
        for key, v in samples.items()
    }


def run():
    kernel, sensors = _step_functions(False)
    reference, _ = _step_functions(True)
    echo_builder = DiagramBuilder()
    echo = echo_builder.AddSystem(_Echo(8))
    echo_context = echo.CreateDefaultContext()
    qs = np.zeros((STEPS, 8))

    def echo_steps():
        for q in qs:
            echo.get_input_port().FixValue(echo_context, q)
            echo.get_output_port().Eval(echo_context)

    fns = dict(kernel)
    for key in ("nsb_step", "nsb_sensors", "nsb_buffer_controller"):
        fns[f"{key}_reference"] = reference[key]
    fns["python_leafsystem_eval"] = echo_steps
    repeats = 7
    timed = {
        key: (wall / STEPS * 1e6, cpu / STEPS * 1e6)
        for key, (wall, cpu) in _interleaved_medians(fns, repeats).items()
    }
    results = {}
    for key, (wall, cpu) in timed.items():
        results[f"{key}_us"] = wall
        results[f"{key}_cpu_us"] = cpu
    n_geometry = len(sensors._kinds)
    rows = []
    for key in ("nsb_step", "nsb_sensors", "nsb_buffer_controller"):
        wall, cpu = timed[key]
        ref_wall, ref_cpu = timed[f"{key}_reference"]
        rows.append(
            (
                f"{key}_us",
                wall,
                cpu,
                f"{ref_wall:.4g} / {ref_cpu:.4g} (Drake kinematics)",
                f"{wall / ref_wall:.3g} / {cpu / ref_cpu:.3g}",
            )
        )
    step_wall, step_cpu = timed["nsb_step"]
    truth_wall, truth_cpu = timed["truth_distance"]
    rows.append(
        (
            "nsb_step_us",
            step_wall,
            step_cpu,
            f"{truth_wall:.4g} / {truth_cpu:.4g} (SceneGraph truth)",
            f"{step_wall / truth_wall:.3g} / {step_cpu / truth_cpu:.3g}",
        )
    )
    rows.append(
        ("python_leafsystem_eval_us", *timed["python_leafsystem_eval"], "", "")
    )
    rows.append(
        (
            "budget: 200 us (300 Hz sensors)",
            200.0,
            200.0,
            "",
            f"{step_wall / 200:.3g} / {step_cpu / 200:.3g}",
        )
    )
    print_table(
        f"NSB pipeline step (10 IR sensors x {len(sensors._ray_dirs_S)} "
        f"rays, {n_geometry} primitives, 8 DoF; median of {repeats} x "
        f"{STEPS} steps, interleaved; wall = perf_counter, cpu = process "
        "time; ratio = ours / baseline, wall / cpu)",
        rows,
        columns=(
            "metric",
            "wall_us",
            "cpu_us",
            "baseline wall / cpu",
            "ratio",
        ),
    )
    return results


if __name__ == "__main__":
    run()
