"""Depth sensing and self-filter timings.

Scene: OmniRob + LWR, floor, table and the human; the left mast Kinect at
640 × 480. Each frame moves the robot (new joint positions), so nothing is
served from a cache. Medians of 20 frames:

* ``camera_render_ms``: SceneGraph pose update + VTK depth render of the
  whole scene (what RgbdSensor does per frame);
* ``camera_render_gl_ms``: the same frames rendered by RenderEngineGl, in a
  child process (GL and VTK cannot share a process:
  systems/perception/render_engine.py; GL on Xvfb where DISPLAY is unset;
  absent where GL cannot start);
* ``kinect_noise_ms``: the structured-light model on that image (normals,
  noise, quantisation, validity);
* ``selffilter_ms``: the whole DepthSelfFilter per frame (2 cm padding,
  default config): the padded robot-only depth from the measured positions
  (the geometry rigid with the camera rendered once and cached, the arm's
  padded primitives ray-cast into it), the unpadded robot ray-cast on the
  pixels seen through the padded shell, classification, obstacle and robot
  clouds, counts and the ClassifiedRays;
* ``selffilter_unpadded_ms``: padding 0 (one VTK render of the exact robot
  every frame);
* ``laser_scan_ms``: one 541-beam 270° scan (3 stitched renders);
* ``scan_selffilter_ms``: the beam-wise filter of that scan.

Baseline, measured in the same process: Drake's C++
``DepthImageToPointCloud`` on the same 640 × 480 image (one compiled pass
over the pixels). The seed's URDF filter took 40 ms on a GPU; target here
≤ 10 ms.
"""

import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from pydrake.perception import BaseField, DepthImageToPointCloud
from pydrake.systems.sensors import ImageDepth32F, PixelType

from closerange.analysis.benchutil import median_time, print_table
from closerange.systems.perception.laser_scanner import (
    LaserScanner,
    LaserScannerConfig,
)
from closerange.systems.perception.self_filter import (
    ScanSelfFilter,
    SelfFilterConfig,
)
from tests.fixtures.self_filter_scenes import (
    ROBOT_DIRECTIVES,
    SCENE_DIRECTIVES,
    FilterHarness,
    directives_from_yaml,
    omnirob_cameras,
)

ROBOT = "omnirob_lwr"
FRAMES = 20


def median_cpu_time(fn, repeats=FRAMES, warmup=2):
    """Median process CPU time of ``fn()`` [s] (all threads, including the
    renderer's): what a frame costs independent of how loaded the machine
    is; wall time (``median_time``) adds the wait for a free core."""
    for _ in range(warmup):
        fn()
    samples = []
    for _ in range(repeats):
        start = time.process_time()
        fn()
        samples.append(time.process_time() - start)
    return statistics.median(samples)


def timed(fn):
    """(wall median, CPU median) [s] of ``fn``."""
    return median_time(fn, repeats=FRAMES), median_cpu_time(fn)


def render_harness():
    """The scene, one Kinect and its self-filter (padding 2 cm), rendered
    by the process's render engine."""
    directives = directives_from_yaml(
        ROBOT_DIRECTIVES[ROBOT]
    ) + directives_from_yaml(SCENE_DIRECTIVES)
    cam = omnirob_cameras()[0]
    h = FilterHarness(
        directives,
        [ROBOT],
        [cam],
        SelfFilterConfig(robot_model_instances=[ROBOT], padding=0.02),
    )
    return directives, cam, h


def frame_positions():
    """Joint positions of the next frame (a fresh pose every call)."""
    frame = [0]

    def next_q():
        frame[0] += 1
        q = np.zeros(10)
        q[3:] = 0.4 * np.sin(0.1 * frame[0] + np.arange(7))
        return q

    return next_q


HUMAN = {"human": np.r_[1.2, 0.9, -2.0, np.zeros(9)]}


def depth_render_fn(h, cam, next_q):
    """Pose update + depth-only render of camera 0 (what RgbdSensor does
    per frame; render_truth also renders the label image)."""
    sg = h.scene.scene_graph
    depth_camera = cam.depth_render_camera()
    frame_id, X_BS = h._mounts[0]

    def render_depth():
        h.set_positions(dict(HUMAN, **{ROBOT: next_q()}))
        query = sg.get_query_output_port().Eval(
            sg.GetMyContextFromRoot(h.context)
        )
        return query.RenderDepthImage(depth_camera, frame_id, X_BS)

    return render_depth


def gl_render_times():
    """(wall, CPU) median [s] of the same renders with RenderEngineGl, from
    a child process; None where GL cannot start there."""
    done = subprocess.run(
        [sys.executable, "-m", "closerange.analysis.bench_perception", "gl"],
        capture_output=True,
        text=True,
        cwd=Path(__file__).resolve().parents[1],  # tests.fixtures
        env=dict(os.environ),
    )
    if done.returncode != 0:
        raise RuntimeError(
            "bench_perception GL child failed: "
            + (done.stderr.strip().splitlines() or ["no output"])[-1]
        )
    figures = json.loads(done.stdout.strip().splitlines()[-1])
    return figures["times"] if figures["renderer"] == "gl" else None


def gl_child():
    from closerange.systems.perception.render_engine import (
        use_render_engine,
    )

    used = use_render_engine("gl")
    _, cam, h = render_harness()
    times = timed(depth_render_fn(h, cam, frame_positions()))
    print(json.dumps({"renderer": used, "times": times}))


def run():
    directives, cam, h = render_harness()
    rng = np.random.default_rng(0)
    human = HUMAN
    next_q = frame_positions()

    def render():
        h.set_positions(dict(human, **{ROBOT: next_q()}))
        return h.render_truth(0)[0]

    render_depth = depth_render_fn(h, cam, next_q)
    sg = h.scene.scene_graph
    camera_render = timed(render_depth)
    z = render()
    noise = h._noise[0]
    kinect_noise = timed(
        lambda: noise.noisy_depth(z, 0.0, int(rng.integers(1000)))
    )
    depth = noise.noisy_depth(z, 0.0, 0)
    image = ImageDepth32F(cam.width, cam.height)
    image.mutable_data[:, :, 0] = depth
    f = h.filters[0]
    fc = f.GetMyContextFromRoot(h.context)
    f.GetInputPort("depth_image").FixValue(fc, image)
    outputs = [
        f.GetOutputPort(n)
        for n in (
            "classified_rays",
            "obstacle_cloud_S",
            "robot_cloud_S",
            "counts",
        )
    ]

    def self_filter():
        f.GetInputPort("robot_positions").FixValue(fc, next_q())
        for port in outputs:
            port.Eval(fc)

    selffilter = timed(self_filter)

    # Padding 0: one VTK render of the exact robot every frame.
    h0 = FilterHarness(
        directives,
        [ROBOT],
        [cam],
        SelfFilterConfig(robot_model_instances=[ROBOT], padding=0.0),
    )
    f0 = h0.filters[0]
    fc0 = f0.GetMyContextFromRoot(h0.context)
    f0.GetInputPort("depth_image").FixValue(fc0, image)
    outputs0 = [
        f0.GetOutputPort(n)
        for n in (
            "classified_rays",
            "obstacle_cloud_S",
            "robot_cloud_S",
            "counts",
        )
    ]

    def self_filter_unpadded():
        f0.GetInputPort("robot_positions").FixValue(fc0, next_q())
        for port in outputs0:
            port.Eval(fc0)

    selffilter_unpadded = timed(self_filter_unpadded)

    to_cloud = DepthImageToPointCloud(
        cam.camera_info(), PixelType.kDepth32F, 1.0, BaseField.kXYZs
    )
    cloud_context = to_cloud.CreateDefaultContext()
    to_cloud.depth_image_input_port().FixValue(cloud_context, image)

    def baseline_pass():
        # FixValue invalidates the output cache: a fresh C++ pass.
        to_cloud.depth_image_input_port().FixValue(cloud_context, image)
        to_cloud.point_cloud_output_port().Eval(cloud_context)

    baseline = timed(baseline_pass)

    # Laser: front mount, 541 beams, and its beam-wise filter.
    laser_cfg = LaserScannerConfig(
        name="front",
        parent_frame=f"{ROBOT}::laser_front_mount",
        noise_enabled=True,
    )
    scanner = LaserScanner(h.plant, laser_cfg)
    query_port = sg.get_query_output_port()

    def scan():
        h.set_positions(dict(human, **{ROBOT: next_q()}))
        return scanner.measure(
            query_port.Eval(sg.GetMyContextFromRoot(h.context)), 0.0
        )

    laser_scan = timed(scan)
    scan_filter = ScanSelfFilter(
        h.plant,
        sg,
        laser_cfg,
        SelfFilterConfig(robot_model_instances=[ROBOT], padding=0.02),
    )
    sfc = scan_filter.CreateDefaultContext()
    scan_filter.GetInputPort("ranges").FixValue(sfc, scan())
    scan_out = scan_filter.GetOutputPort("classified_rays")

    def scan_self_filter():
        scan_filter.GetInputPort("robot_positions").FixValue(sfc, next_q())
        scan_out.Eval(sfc)

    scan_selffilter = timed(scan_self_filter)

    gl_render = gl_render_times()
    measured = {
        "camera_render": camera_render,
        **({"camera_render_gl": gl_render} if gl_render else {}),
        "kinect_noise": kinect_noise,
        "selffilter": selffilter,
        "selffilter_unpadded": selffilter_unpadded,
        "laser_scan": laser_scan,
        "scan_selffilter": scan_selffilter,
        "depth_to_cloud_baseline": baseline,
    }
    results = {}
    for name, (wall, cpu) in measured.items():
        results[f"{name}_ms"] = 1e3 * wall
        results[f"{name}_cpu_ms"] = 1e3 * cpu
    base = results["depth_to_cloud_baseline_ms"]
    rows = [
        (
            f"{name}_ms",
            results[f"{name}_ms"],
            results[f"{name}_cpu_ms"],
            base,
            results[f"{name}_ms"] / base,
        )
        for name in measured
        if name != "depth_to_cloud_baseline"
    ]
    print_table(
        f"perception, 640x480, median of {FRAMES} frames [ms]; "
        f"baseline: C++ DepthImageToPointCloud of the same image "
        f"(wall)",
        rows,
        columns=("metric", "wall median", "CPU median", "baseline", "ratio"),
    )
    print(
        f"selffilter_ms vs the seed's 40 ms (GPU): "
        f"{results['selffilter_ms'] / 40.0:.2f}x; target <= 10 ms"
    )
    return results


if __name__ == "__main__":
    if sys.argv[1:] == ["gl"]:
        gl_child()
    else:
        run()
