"""The fast paths of the NSB pipeline (numba TreeKinematics in the
sensors, the buffer and the controller; cone culling in the ray caster)
against references (poses from the QueryObject, Drake's kinematics through
the bindings, every ray against every primitive), on the benchmark's own
inputs: the nsb_case4 scene (the most cluttered) along a drive past the
obstacles.

Tolerance 1e-12 (absolute, on outputs of O(1)): the two paths evaluate the
same kinematics in a different order of floating-point operations (we see
~1e-15); a wrong axis, sign or index would give errors O(0.1..1)."""

import numpy as np
import pytest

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

TOL = 1e-12


def _run(fast, steps=60, sensor_positions=None):
    diagram, plant, robot, sensors, buffer, controller, _ = nsb_pipeline(
        fast=fast, sensor_positions=sensor_positions
    )
    sensors_fast = fast if sensor_positions is None else sensor_positions
    assert buffer.uses_fast_kinematics() == fast
    assert controller.uses_fast_kinematics() == fast
    context = diagram.CreateDefaultContext()
    diagram.GetInputPort("x_d").FixValue(context, [1.0, 0.0, 0.3])
    diagram.GetInputPort("xdot_d").FixValue(context, [0.1, 0.0, 0.0])
    sensors_context = sensors.GetMyMutableContextFromRoot(context)
    buffer_context = buffer.GetMyContextFromRoot(context)
    controller_context = controller.GetMyContextFromRoot(context)
    sensor_keys = (
        "distance",
        "direction_W",
        "beam_distance",
        "detected",
        "voltage",
        "adc_counts",
        "normalized_output",
    )
    out = {
        key: []
        for key in sensor_keys + ("sigma", "J_o", "qdot", "x", "lambda")
    }
    for q in drive_configurations(plant, robot, steps):
        diagram.GetInputPort("q").FixValue(context, q)
        assert sensors.uses_fast_kinematics(sensors_context) == sensors_fast
        sensors_context.SetDiscreteState(
            sensors.EvalUniquePeriodicDiscreteUpdate(sensors_context)
        )
        for key in sensor_keys:
            out[key].append(sensors.GetOutputPort(key).Eval(sensors_context))
        for key in ("sigma", "J_o"):
            out[key].append(buffer.GetOutputPort(key).Eval(buffer_context))
        for key in ("qdot", "x", "lambda"):
            out[key].append(
                controller.GetOutputPort(key).Eval(controller_context)
            )
    return {key: np.array(v) for key, v in out.items()}


@pytest.mark.skipif(
    not (MODELS_DIR / "youbot" / "youbot.sdf").exists(),
    reason="youBot model not on this branch",
)
def test_sensors_refuse_non_finite_positions():
    """NaN poses would make every ray miss ("nothing seen"): raise."""
    diagram, plant, robot, sensors, _, _, _ = nsb_pipeline()
    context = diagram.CreateDefaultContext()
    q = drive_configurations(plant, robot, 1)[0]
    q[4] = np.nan
    diagram.GetInputPort("q").FixValue(context, q)
    with pytest.raises(ValueError, match="non-finite positions"):
        sensors.EvalUniquePeriodicDiscreteUpdate(
            sensors.GetMyContextFromRoot(context)
        )


@pytest.mark.skipif(
    not (MODELS_DIR / "youbot" / "youbot.sdf").exists(),
    reason="youBot model not on this branch",
)
def test_cone_culling_gives_the_same_hits_as_casting_every_ray():
    """cast_beams (cone and bounding-sphere culling) == every ray against
    every primitive, bit for bit: culling only skips primitives that cannot
    be hit, and the surviving ones are tested in the same order."""
    from closerange.systems.proximity.ir_proximity import (
        cast_beams,
        compose_poses,
    )
    from tests.reference.ir_beams import cast_beams_brute_force

    diagram, plant, robot, s, _, _, _ = nsb_pipeline(fast=False)
    context = diagram.CreateDefaultContext()
    s_context = s.GetMyContextFromRoot(context)
    hits = 0
    for q in drive_configurations(plant, robot, 100):
        diagram.GetInputPort("q").FixValue(context, q)
        R_WF, p_WF = s.frame_poses(
            s.GetInputPort("geometry_query").Eval(s_context)
        )
        R_WG, p_WG, R_WS, p_WS = compose_poses(
            R_WF,
            p_WF,
            s._frame_slot,
            s._R_FG,
            s._p_FG,
            s._sensor_slot,
            s._R_BS,
            s._p_BS,
        )
        args = (
            p_WS,
            R_WS,
            s._ray_dirs_S,
            s._max_range,
            s._kinds,
            s._params,
            R_WG,
            p_WG,
            s._geometry_body,
            s._sensor_body_ids,
            s._bounding_radius,
            s._cone_half_angle,
        )
        d, v = cast_beams(*args)
        d_ref, v_ref = cast_beams_brute_force(*args[:10])
        np.testing.assert_array_equal(d, d_ref)
        np.testing.assert_array_equal(v, v_ref)
        hits += np.isfinite(d_ref).sum()
    assert hits > 100  # the drive sees obstacles: not vacuous


@pytest.mark.skipif(
    not (MODELS_DIR / "youbot" / "youbot.sdf").exists(),
    reason="youBot model not on this branch",
)
def test_pipeline_fast_path_equals_reference_on_the_benchmark_drive():
    fast, reference = _run(True), _run(False)
    # The drive must exercise the buffer (some springs compressed) and the
    # avoidance (lambda > 0), else the comparison would be vacuous.
    assert reference["sigma"].max() > 0
    assert np.abs(reference["J_o"]).max() > 1e-4
    assert reference["lambda"].max() > 0.1
    # Fast systems with the sensors' positions input left unconnected: the
    # sensors fall back to the QueryObject poses.
    unconnected = _run(True, sensor_positions=False)
    for key in reference:
        np.testing.assert_allclose(
            fast[key], reference[key], rtol=0, atol=TOL, err_msg=key
        )
        np.testing.assert_allclose(
            unconnected[key], reference[key], rtol=0, atol=TOL, err_msg=key
        )


def test_buffer_fast_path_equals_reference_on_a_small_robot():
    rng = np.random.default_rng(3)
    plant = small_mobile_manipulator()
    systems = [
        ProtectiveBuffer(
            plant, SENSORS, ProtectiveBufferConfig(), fast_kinematics=f
        )
        for f in (True, False)
    ]
    assert [s.uses_fast_kinematics() for s in systems] == [True, False]
    contexts = [s.CreateDefaultContext() for s in systems]
    r = systems[0].rest_lengths()
    for _ in range(10):
        q = rng.uniform(-2, 2, plant.num_positions())
        d = r * rng.uniform(0.2, 1.5, len(r))
        v = rng.normal(size=(len(r), 3))
        v /= np.linalg.norm(v, axis=1, keepdims=True)
        results = []
        for s, c in zip(systems, contexts):
            s.GetInputPort("distance").FixValue(c, d)
            s.GetInputPort("direction_W").FixValue(c, v.ravel())
            s.GetInputPort("positions").FixValue(c, q)
            results.append(
                np.concatenate(
                    [
                        s.GetOutputPort(k).Eval(c)
                        for k in ("sigma", "J_o", "energies")
                    ]
                )
            )
        np.testing.assert_allclose(results[0], results[1], rtol=0, atol=TOL)


def test_controller_fast_path_equals_reference_on_a_small_robot():
    rng = np.random.default_rng(4)
    plant = small_mobile_manipulator()
    config = NsbControllerConfig(
        joints=["jx", "jy", "jyaw", "j1", "j2"],
        task_frame="l2",
        p_EQ=[0.3, 0.05, -0.1],
    )
    systems = [
        NsbController(plant, config, 2, fast_kinematics=f)
        for f in (True, False)
    ]
    assert [s.uses_fast_kinematics() for s in systems] == [True, False]
    contexts = [s.CreateDefaultContext() for s in systems]
    for _ in range(10):
        inputs = dict(
            positions=rng.uniform(-2, 2, 5),
            x_d=rng.normal(size=3),
            xdot_d=rng.normal(size=3),
            sigma=[0.01],
            J_o=rng.normal(size=5),
            distance=rng.uniform(0.05, 0.5, 2),
        )
        results = []
        for s, c in zip(systems, contexts):
            for name, value in inputs.items():
                s.GetInputPort(name).FixValue(c, value)
            results.append(
                np.concatenate(
                    [
                        s.GetOutputPort(k).Eval(c)
                        for k in ("qdot", "x", "ee_error", "lambda")
                    ]
                )
            )
        np.testing.assert_allclose(results[0], results[1], rtol=0, atol=TOL)
