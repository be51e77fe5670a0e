"""Our per-camera set update against its peers, on the same frame, in one
process.

Frames: the demo (``close_range_monitor``) from ``START_TIME``, the first
camera's classified rays and noisy depth image as the fuser receives them.
Per frame, interleaved (each peer right after ours, on the same data),
medians over the frames, wall and process CPU time:

* ``kinect_sets_ms``: the fuser's whole per-camera update
  (``sensor_flags``: occupied + occluded + free sets, robot-hidden and
  invalid rays, within the field of view, which is kept from frame to
  frame and recomputed when it no longer matches, as the running fuser
  does) at the leaf size h = 0.09 m;
* ``octomap_same_points_ms``: OctoMap's ``insertPointCloud`` (octomap-python
  1.10) of the same frame's *obstacle* points only (the rays our sets
  mark occupied; robot and invalid rays dropped), world frame, sensor
  origin, ``maxrange`` = the camera's, resolution h, into an empty OcTree;
  default insert mode (``discretize=False``: one ray per point), and
  ``octomap_same_points_discretize_ms`` with ``discretize=True`` (one ray
  per distinct end voxel, OctoMap's fast mode);
* ``open3d_tsdf_ms``: Open3D's ``ScalableTSDFVolume.integrate`` of the
  same depth image (NaN → 0, depth_trunc = max range, voxel_length = h,
  sdf_trunc = 3 h, no colour) into an empty volume, with Open3D's OpenMP
  limited to one thread (``OMP_NUM_THREADS=1`` before import); only the
  integration is timed (its RGBD image and intrinsics are built before).
  Open3D is optional (``pip install open3d-cpu``, or ``.[bench]``, which
  ``make bench`` installs); where it is absent the key is left out and
  ``open3d_missing`` = 1 is reported instead.

Ratios ``*_ratio`` = ours / peer (< 1: we are faster). TSDF computes no
occlusion and no per-sensor free space; OctoMap marks free and occupied
but not occluded: both do less than our update.

  python -m closerange.analysis.bench_peers [--frames 10]
"""

import argparse
import os
import statistics
import time

import numpy as np
from pydrake.systems.analysis import Simulator

from closerange.analysis.benchutil import print_table
from closerange.systems.perception.classified_rays import OBSTACLE

START_TIME = 2.8  # [s] the person beside the robot, reaching
N_FRAMES = 10


def _wall_cpu(fn):
    w0, c0 = time.perf_counter(), time.process_time()
    fn()
    return (time.perf_counter() - w0) * 1e3, (time.process_time() - c0) * 1e3


def _open3d():
    # Open3D's OpenMP pool reads the variable when it loads; the benchmarks
    # after this one (same process, subprocess workers) keep the caller's.
    before = os.environ.get("OMP_NUM_THREADS")
    os.environ["OMP_NUM_THREADS"] = "1"
    try:
        import open3d
    except ImportError:
        return None
    finally:
        if before is None:
            del os.environ["OMP_NUM_THREADS"]
        else:
            os.environ["OMP_NUM_THREADS"] = before
    return open3d


def _tsdf_inputs(o3d, depth, camera_info, max_range):
    """Open3D's inputs for ``depth`` [m] (NaN invalid), built outside the
    timed integration: the peer is timed on its integration alone."""
    z = np.nan_to_num(depth, nan=0.0).astype(np.float32)
    height, width = z.shape
    color = o3d.geometry.Image(np.zeros((height, width, 3), np.uint8))
    rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(
        color,
        o3d.geometry.Image(z),
        depth_scale=1.0,
        depth_trunc=max_range,
        convert_rgb_to_intensity=False,
    )
    intrinsic = o3d.camera.PinholeCameraIntrinsic(
        width,
        height,
        camera_info.focal_x(),
        camera_info.focal_y(),
        camera_info.center_x(),
        camera_info.center_y(),
    )
    return rgbd, intrinsic


def _tsdf_integrate(o3d, rgbd, intrinsic, X_WS, h):
    """One Open3D TSDF integration into an empty volume."""
    volume = o3d.pipelines.integration.ScalableTSDFVolume(
        voxel_length=h,
        sdf_trunc=3 * h,
        color_type=o3d.pipelines.integration.TSDFVolumeColorType.NoColor,
    )
    volume.integrate(rgbd, intrinsic, X_WS.inverse().GetAsMatrix4())


def run(n_frames=N_FRAMES):
    import octomap

    from closerange.diagrams.scenario import load_scenario

    o3d = _open3d()
    module, scenario = load_scenario("close_range_monitor")
    scenario.export_bt = "none"
    built = module.build(scenario, None)
    diagram = built.diagram
    fuser = diagram.GetSubsystemByName("octree_fuser")
    camera_config = scenario.cameras[0]
    name = camera_config.name
    camera = diagram.GetSubsystemByName(f"depth_camera_{name}")
    index = [s.name for s in scenario.octree.sensors].index(name)
    h = scenario.octree.leaf_size
    simulator = Simulator(diagram)
    root = simulator.get_mutable_context()
    root.SetTime(START_TIME)
    simulator.Initialize()
    period = 1.0 / camera_config.rate_hz
    samples = {}
    view = None

    def add(key, wall_cpu):
        samples.setdefault(f"{key}_ms", []).append(wall_cpu[0])
        samples.setdefault(f"{key}_cpu_ms", []).append(wall_cpu[1])

    for k in range(n_frames + 1):  # frame 0 warms caches and JIT
        simulator.AdvanceTo(START_TIME + (k + 0.5) * period)
        f_ctx = fuser.GetMyContextFromRoot(root)
        X_WB = fuser.GetInputPort("X_WB").Eval(f_ctx)
        rays = fuser.GetInputPort(f"rays_{name}").Eval(f_ctx)
        X_WS = fuser.GetInputPort(f"X_WS_{name}").Eval(f_ctx)
        X_BS = X_WB.inverse().multiply(X_WS)
        c_ctx = camera.GetMyContextFromRoot(root)
        depth = camera.GetOutputPort("depth_image").Eval(c_ctx).data[:, :, 0]
        obstacle = rays.classes == OBSTACLE
        p_W = np.ascontiguousarray(
            X_WS.multiply(
                (rays.directions_S[obstacle] * rays.ranges[obstacle, None]).T
            ).T
        )
        origin = X_WS.translation()

        # As in the running fuser: the sensor's view (its field of view
        # in the grid) is kept from the previous frame and reused while
        # it matches; sensor_flags recomputes it when not.
        view_box = []

        def sets():
            view_box.append(fuser.sensor_flags(index, rays, X_BS, view)[1])

        add("kinect_sets", _wall_cpu(sets))
        view = view_box[-1]
        for key, discretize in (
            ("octomap_same_points", False),
            ("octomap_same_points_discretize", True),
        ):
            add(
                key,
                _wall_cpu(
                    lambda: octomap.OcTree(h).insertPointCloud(
                        p_W,
                        origin,
                        maxrange=rays.max_range,
                        discretize=discretize,
                    )
                ),
            )
        if o3d is not None:
            rgbd, intrinsic = _tsdf_inputs(
                o3d, depth, camera_config.camera_info(), rays.max_range
            )
            add(
                "open3d_tsdf",
                _wall_cpu(
                    lambda: _tsdf_integrate(o3d, rgbd, intrinsic, X_WS, h)
                ),
            )
        add_points = samples.setdefault("obstacle_points", [])
        add_points.append(float(len(p_W)))
        if k == 0:
            samples = {}
    result = {key: statistics.median(v) for key, v in samples.items()}
    result["frames"] = float(n_frames)
    if o3d is None:
        result["open3d_missing"] = 1.0
    for peer in (
        "octomap_same_points",
        "octomap_same_points_discretize",
        "open3d_tsdf",
    ):
        if f"{peer}_ms" in result:
            for unit in ("_ms", "_cpu_ms"):
                result[f"{peer}{unit[:-3]}_ratio"] = (
                    result[f"kinect_sets{unit}"] / result[f"{peer}{unit}"]
                )
    print_table(
        f"per-camera update vs peers, same frame, one process, median of "
        f"{n_frames} frames (h = {h} m; ratio = ours / peer)",
        list(result.items()),
        columns=("key", "value"),
    )
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=N_FRAMES)
    run(parser.parse_args().frames)
