"""Timing of the arm-as-target registration (seed §3.3).

The test arm of tests/calibration_fixture (6 poses, 160 x 120 rendered depth,
Kinect-like noise, 10 % outliers, a clutter box), registered from a 5 cm / 5
deg initial error. Baseline measured in the same process: the same ICP from
the initial pose only (``num_starts = 0``), i.e. the cost of the multi-start
that makes the 5 deg basin reliable.

  python -m closerange.analysis.bench_calibration
"""

import numpy as np

from closerange.analysis.benchutil import median_time, print_table
from closerange.systems.calibration.arm_calibration import (
    ArmCalibrationConfig,
    register_camera_to_arm,
    resolve_base_frame,
    sample_arm_surface,
)


def _problem():
    from tests.calibration_fixture import ARM_POSES, RenderedArmScene, perturb

    scene = RenderedArmScene()
    config = ArmCalibrationConfig(
        arm_model_instances=["test_arm"], base_frame="base"
    )
    surface = sample_arm_surface(
        scene.plant, scene.scene_graph.model_inspector(), config
    )
    frame_B = resolve_base_frame(scene.plant, config)
    context = scene.plant.CreateDefaultContext()
    rng = np.random.default_rng(0)
    model_p, model_n, clouds = [], [], []
    for q in ARM_POSES:
        scene.plant.SetPositions(context, q)
        p, n = surface.posed_in(scene.plant, context, frame_B)
        model_p.append(p)
        model_n.append(n)
        clouds.append(scene.cloud_S(q, rng, 0.0015, 0.1))
    X0 = perturb(scene.X_BS, 0.05, np.radians(5.0), rng)
    return model_p, model_n, clouds, X0, config


def run():
    model_p, model_n, clouds, X0, config = _problem()
    single = ArmCalibrationConfig(
        **{
            **config.__dict__,
            "num_starts": 0,
            "min_information": 0.0,
            "min_points_per_pose": 6,
        }
    )
    multi_s = median_time(
        lambda: register_camera_to_arm(model_p, model_n, clouds, X0, config),
        repeats=3,
        warmup=1,
    )
    single_s = median_time(
        lambda: register_camera_to_arm(model_p, model_n, clouds, X0, single),
        repeats=3,
        warmup=1,
    )
    result = {
        "calibration_registration_ms": multi_s * 1e3,
        "calibration_single_start_ms": single_s * 1e3,
    }
    print_table(
        "arm-as-target registration (6 poses, 160x120)",
        [
            (
                "calibration_registration_ms",
                result["calibration_registration_ms"],
                result["calibration_single_start_ms"],
                multi_s / single_s,
            )
        ],
    )
    return result


if __name__ == "__main__":
    run()
