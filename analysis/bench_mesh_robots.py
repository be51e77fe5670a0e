"""The depth self-filter on robots with mesh geometry: time and pixel
accuracy against the label image.

Robots: the KUKA iiwa 14 with mesh collision everywhere (each link its
``collision/link_N.obj``; its perception geometry is Drake's glTF visuals)
and the UR3e (``ur3e_cylinders_collision.urdf``: textured glTF visuals),
each welded to the floor beside a crate, seen by a world-fixed 640 × 480
Kinect (the Kinect noise model on) from about 2 m. Each frame moves the
robot to a new random collision-free configuration; the scene's depth and
label images of all frames are rendered first (not timed); then, timed per
frame, the filter's whole step as it runs in a diagram: the new depth
image and robot positions in, the padded robot's virtual depth (the base,
welded to the camera's parent, rendered once and cached; the moving
links' padded meshes drawn as polytopes), the true meshes ray-cast on the
pixels seen through the padded shell, the classification, the clouds, the
counts and the ClassifiedRays out.

* ``selffilter_mesh_ms`` (iiwa) and ``selffilter_ur3e_ms``: wall medians
  over the frames, default config (2 cm padding); ``*_cpu_ms`` the process
  CPU medians;
* ``selffilter_mesh_accuracy`` / ``selffilter_ur3e_accuracy``: the fraction
  of valid pixels whose class matches the label image (a pixel is truly
  robot iff its label is a robot body), over all frames;
* the peer, on the identical frames in the same process:
  ``selffilter_mesh_unpadded_ms`` / ``..._ur3e_unpadded_ms``, the filter
  at padding 0, which VTK renders the exact meshes for every frame, and its
  accuracy.

  python -m closerange.analysis.bench_mesh_robots [--frames 20]
"""

import argparse
import statistics
import tempfile
import time

import numpy as np
from pydrake.common.schema import Transform
from pydrake.systems.sensors import ImageDepth32F

from closerange.analysis.benchutil import print_table
from closerange.systems.perception.depth_camera import DepthCameraConfig
from closerange.systems.perception.self_filter import SelfFilterConfig

FRAMES = 20

SCENE = """
directives:
- add_model: {{name: {name}, file: "{url}"}}
- add_weld: {{parent: world, child: {name}::{base}}}
- add_model: {{name: floor, file: package://closerange_models/props/floor.sdf}}
- add_weld: {{parent: world, child: floor::floor}}
- add_model: {{name: crate, file: package://closerange_models/props/crate.sdf}}
- add_weld:
    parent: world
    child: crate::crate
    X_PC: {{translation: [0.55, 0.45, 0.0]}}
"""


def harnesses(robot, out_dir):
    """{padding: FilterHarness} for ``robot`` ("iiwa" or "ur3e")."""
    import os

    from closerange.systems.common.model_paths import DRAKE_MODELS_ENV
    from tests.fixtures.self_filter_scenes import (
        FilterHarness,
        directives_from_yaml,
        look_at,
    )
    from tests.fixtures.third_party_robots import (
        UR3E_CYLINDERS_URDF,
        drake_models_dir,
        iiwa14_mesh_collision_urdf,
    )

    os.environ[DRAKE_MODELS_ENV] = str(drake_models_dir())
    if robot == "iiwa":
        url = "file://" + str(iiwa14_mesh_collision_urdf(out_dir))
        scene = SCENE.format(name="iiwa", url=url, base="base")
        eye, target = [1.7, -1.2, 1.4], [0.0, 0.0, 0.55]
    else:
        scene = SCENE.format(
            name="ur3e", url=UR3E_CYLINDERS_URDF, base="ur_base_link"
        )
        eye, target = [1.1, -0.8, 0.9], [0.0, 0.0, 0.3]
    camera = DepthCameraConfig(
        name="kinect",
        width=640,
        height=480,
        X_PS=Transform(look_at(eye, target)),
    )
    camera.noise.enabled = True
    return {
        padding: FilterHarness(
            directives_from_yaml(scene),
            [robot],
            [camera],
            SelfFilterConfig(robot_model_instances=[robot], padding=padding),
        )
        for padding in (0.02, 0.0)
    }


def measure(robot, n_frames=FRAMES):
    """{padding: (wall median [s], CPU median [s], accuracy)} over
    ``n_frames`` frames. The frames (depth with the Kinect model, labels)
    are rendered first, so that no renderer thread runs while a filter is
    timed; then each frame goes through the filters in turn."""
    from tests.fixtures.self_filter_scenes import random_free_positions

    with tempfile.TemporaryDirectory() as tmp:
        hs = harnesses(robot, tmp)
    truth_h = hs[0.02]
    rng = np.random.default_rng(1)
    frames = []
    for k in range(n_frames + 2):  # 2 warm-up frames (JIT, caches)
        q = random_free_positions(truth_h, robot, rng)
        truth_h.set_positions({robot: q})
        depth, labels = truth_h.measure(0, 0.0, k)
        image = ImageDepth32F(depth.shape[1], depth.shape[0])
        image.mutable_data[:, :, 0] = depth
        frames.append(
            (
                q,
                image,
                np.isfinite(depth) & (depth > 0),
                np.isin(labels, truth_h.robot_labels),
            )
        )
    samples = {p: ([], [], 0, 0) for p in hs}
    for k, (q, image, valid, truth_robot) in enumerate(frames):
        for padding, h in hs.items():
            f = h.filters[0]
            fc = f.GetMyContextFromRoot(h.context)
            w0, c0 = time.perf_counter(), time.process_time()
            f.GetInputPort("depth_image").FixValue(fc, image)
            f.GetInputPort("robot_positions").FixValue(fc, q)
            rays = f.GetOutputPort("classified_rays").Eval(fc)
            for name in ("obstacle_cloud_S", "robot_cloud_S", "counts"):
                f.GetOutputPort(name).Eval(fc)
            cpu = time.process_time() - c0
            wall = time.perf_counter() - w0
            if k < 2:
                continue
            walls, cpus, right, total = samples[padding]
            classes = rays.classes.reshape(valid.shape)
            ok = np.where(truth_robot, classes == 1, classes == 2)
            walls.append(wall)
            cpus.append(cpu)
            samples[padding] = (
                walls,
                cpus,
                right + int(np.count_nonzero(ok & valid)),
                total + int(np.count_nonzero(valid)),
            )
    return {
        p: (statistics.median(w), statistics.median(c), r / t)
        for p, (w, c, r, t) in samples.items()
    }


def run(n_frames=FRAMES):
    results = {}
    rows = []
    for robot, key in (
        ("iiwa", "selffilter_mesh"),
        ("ur3e", "selffilter_ur3e"),
    ):
        m = measure(robot, n_frames)
        for padding, suffix in ((0.02, ""), (0.0, "_unpadded")):
            wall, cpu, accuracy = m[padding]
            results[f"{key}{suffix}_ms"] = 1e3 * wall
            results[f"{key}{suffix}_cpu_ms"] = 1e3 * cpu
            results[f"{key}{suffix}_accuracy"] = accuracy
        rows.append(
            (
                f"{key}_ms ({robot}, 2 cm)",
                results[f"{key}_ms"],
                results[f"{key}_cpu_ms"],
                results[f"{key}_accuracy"],
                results[f"{key}_unpadded_ms"],
                results[f"{key}_unpadded_accuracy"],
            )
        )
    print_table(
        f"DepthSelfFilter on mesh robots, 640 x 480, {n_frames} frames "
        "[ms]; peer: the same filter at padding 0 (VTK renders the exact "
        "meshes every frame)",
        rows,
        columns=(
            "metric",
            "wall median",
            "CPU median",
            "accuracy",
            "peer wall",
            "peer accuracy",
        ),
    )
    return results


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=FRAMES)
    run(parser.parse_args().frames)
