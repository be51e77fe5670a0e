"""CoverageEvaluator against a brute-force ray cast of every leaf.

The reference is written here from the definition, with none of the
evaluator's code: first hits by slab tests against the scene's axis-aligned
boxes (not VTK), leaf–ray overlaps by slab tests (not a DDA walk). A leaf is
observed by a sensor when some ray crosses it within the valid range and
no ray hides it (the leaf of a hit and everything behind it inside the
box, or a ray without a valid return), the floor's hits excepted; a laser
hit hides its vertical column (the octree's column rule).
"""

import math

import numpy as np
import pytest
from pydrake.common.schema import Transform
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder

from closerange.systems.common.config import ConfigError
from closerange.systems.mapping.obstacle_octree import ObstacleOctreeConfig
from closerange.systems.perception.depth_camera import (
    DepthCameraConfig,
    ensure_renderer,
)
from closerange.systems.perception.laser_scanner import LaserScannerConfig
from closerange.systems.placement.coverage import (
    CoverageConfig,
    CoverageEvaluator,
    coverage_shares,
)

# (centre, size, is_robot) of axis-aligned boxes, faces off the leaf planes.
BOXES = [
    ((0.137, 0.071, 0.233), (0.254, 0.318, 0.426), True),  # robot body
    ((0.351, -0.297, 0.203), (0.132, 0.171, 0.406), False),  # prop
    ((-0.283, 0.322, 0.131), (0.164, 0.118, 0.262), False),  # prop
    ((0.0, 0.0, -0.05), (6.0, 6.0, 0.1), False),  # floor, top at z = 0
    ((1.23, 0.0, 1.0), (0.1, 6.0, 2.0), False),  # walls, outside the box
    ((-1.37, 0.0, 1.0), (0.1, 6.0, 2.0), False),
    ((0.0, 1.31, 1.0), (6.0, 0.1, 2.0), False),
    ((0.0, -1.44, 1.0), (6.0, 0.1, 2.0), False),
]
FLOOR_CLEARANCE = 0.01
BOX_MIN, BOX_MAX, LEAF = [-0.6, -0.6, 0.0], [0.6, 0.6, 0.8], 0.1


def _sdf():
    links = {True: [], False: []}
    for n, (c, s, robot) in enumerate(BOXES):
        links[robot].append(
            f"""<visual name="v{n}"><pose>{c[0]} {c[1]} {c[2]} 0 0 0</pose>
            <geometry><box><size>{s[0]} {s[1]} {s[2]}</size></box>
            </geometry></visual>"""
        )

    def model(name, visuals):
        return f"""<?xml version="1.0"?><sdf version="1.9">
        <model name="{name}"><link name="base">{"".join(visuals)}</link>
        <joint name="weld" type="fixed"><parent>world</parent>
        <child>base</child></joint></model></sdf>"""

    return model("robot", links[True]), model("scene", links[False])


def _look_at(p_WS, target):
    z = np.subtract(target, p_WS)
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return RigidTransform(RotationMatrix(np.stack([x, y, z], 1)), p_WS)


CAMERAS = [
    DepthCameraConfig(
        name="cam_high",
        width=16,
        height=12,
        min_range=0.3,
        max_range=3.0,
        clipping_near=0.05,
        parent_frame="robot::base",
        X_PS=Transform(_look_at([-0.52, -0.47, 1.13], [0.2, 0.15, 0.1])),
    ),
    DepthCameraConfig(
        name="cam_side",
        width=12,
        height=9,
        fov_x_deg=70.0,
        fov_y_deg=55.0,
        min_range=0.2,
        max_range=1.4,  # short: the far leaves are out of range
        clipping_near=0.05,
        parent_frame="world",
        X_PS=Transform(_look_at([0.93, 0.61, 0.57], [-0.1, -0.2, 0.2])),
    ),
]
LASER = LaserScannerConfig(
    name="laser",
    fov_deg=270.0,
    resolution_deg=7.0,
    min_range=0.05,
    max_range=5.0,
    parent_frame="robot::base",
    # Facing -x: the robot body and both props are in its fan.
    X_PS=Transform(
        RigidTransform(RotationMatrix.MakeZRotation(3.0), [0.33, 0.27, 0.153])
    ),
)


def _scene(obstacle_shadow, camera_model="ideal"):
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    robot_sdf, scene_sdf = _sdf()
    (robot,) = Parser(plant).AddModelsFromString(robot_sdf, "sdf")
    Parser(plant).AddModelsFromString(scene_sdf, "sdf")
    plant.Finalize()
    ensure_renderer(scene_graph)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    octree = ObstacleOctreeConfig(
        box_min_B=BOX_MIN,
        box_max_B=BOX_MAX,
        leaf_size=LEAF,
        floor_clearance=FLOOR_CLEARANCE,
        ray_tile_px=1,
    )
    evaluator = CoverageEvaluator(
        plant,
        scene_graph,
        [robot],
        "robot::base",
        CoverageConfig(
            obstacle_shadow=obstacle_shadow,
            camera_model=camera_model,
            octree=octree,
        ),
    )
    query = scene_graph.get_query_output_port().Eval(
        scene_graph.GetMyContextFromRoot(context)
    )
    return evaluator, query, plant.GetMyContextFromRoot(context)


def _slab(o, d, lo, hi):
    """(t_in, t_out) of rays o + t d (d: (N, 3)) through boxes [lo, hi]
    ((M, 3)), broadcast to (N, M); t_in > t_out where they miss."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d[:, None, :]
        a = (lo[None] - o) * inv
        b = (hi[None] - o) * inv
    t_in = np.nanmax(np.minimum(a, b), axis=2)
    t_out = np.nanmin(np.maximum(a, b), axis=2)
    return t_in, t_out


def _reference(o_W, d_W, valid_range, z_scale, laser, robot_hides_only):
    """(n_leaves,) bool observed leaves of one sensor (B = W here)."""
    centres = np.array([c for c, _, _ in BOXES])
    sizes = np.array([s for _, s, _ in BOXES])
    is_robot = np.array([r for _, _, r in BOXES])
    t_in, t_out = _slab(o_W, d_W, centres - sizes / 2, centres + sizes / 2)
    t_in = np.where((t_out >= t_in) & (t_out > 0), np.maximum(t_in, 0), np.inf)
    first = np.argmin(t_in, axis=1)
    t_hit = t_in[np.arange(len(d_W)), first]
    hit_robot = is_robot[first]
    lo_r, hi_r = valid_range
    measured = t_hit * z_scale  # the sensor's range convention
    valid = np.isfinite(t_hit) & (measured >= lo_r) & (measured <= hi_r)
    z_hit = o_W[2] + d_W[:, 2] * np.where(valid, t_hit, 0.0)
    floor = valid & (z_hit < FLOOR_CLEARANCE)

    # The in-box window of each ray within [min_range, max_range] (the
    # fuser clips by Euclidean distance with the sensor's range values).
    b_in, b_out = _slab(o_W, d_W, np.array([BOX_MIN]), np.array([BOX_MAX]))
    w0 = np.maximum(b_in[:, 0], lo_r)
    w1 = np.minimum(b_out[:, 0], hi_r)

    shape = np.round((np.array(BOX_MAX) - BOX_MIN) / LEAF).astype(int)
    ijk = np.stack(np.unravel_index(np.arange(shape.prod()), shape), 1)
    leaf_lo = np.array(BOX_MIN) + ijk * LEAF
    l_in, l_out = _slab(o_W, d_W, leaf_lo, leaf_lo + LEAF)  # (rays, leaves)
    lo_t = np.maximum(l_in, w0[:, None])
    hi_t = np.minimum(l_out, w1[:, None])
    view = (hi_t > lo_t).any(axis=0)

    hides = ~valid | (~floor & (hit_robot | (not robot_hides_only)))
    start = np.where(valid, np.maximum(t_hit, w0), w0)
    start = np.where(valid & (t_hit > w1), np.inf, start)  # beyond the box
    blocked_lo = np.maximum(l_in, start[:, None])
    blocked = ((hi_t > blocked_lo) & hides[:, None]).any(axis=0)
    # Laser column rule: an obstacle hit marks its column (a robot hit too
    # where every valid beam is classed obstacle, i.e. shadows hide).
    columns = valid & (~hit_robot if robot_hides_only else True)
    if laser and not robot_hides_only:
        p = o_W + d_W * np.where(valid, t_hit, 0.0)[:, None]
        cell = np.floor((p - BOX_MIN) / LEAF).astype(int)
        inside = columns & np.all(cell >= 0, 1) & np.all(cell < shape, 1)
        cols = np.zeros(shape[:2], bool)
        cols[cell[inside, 0], cell[inside, 1]] = True
        blocked |= np.repeat(cols.reshape(-1), shape[2])
    return view & ~blocked


def _camera_rays_W(camera):
    X_WS = camera.X_PS.GetDeterministicValue()
    fx = 0.5 * camera.width / math.tan(math.radians(camera.fov_x_deg) / 2)
    fy = 0.5 * camera.height / math.tan(math.radians(camera.fov_y_deg) / 2)
    u, v = np.meshgrid(np.arange(camera.width), np.arange(camera.height))
    d_S = np.stack(
        [
            (u - (camera.width - 1) / 2) / fx,
            (v - (camera.height - 1) / 2) / fy,
            np.ones_like(u, float),
        ],
        -1,
    ).reshape(-1, 3)
    d_S /= np.linalg.norm(d_S, axis=1)[:, None]
    d_W = d_S @ X_WS.rotation().matrix().T
    return X_WS.translation(), d_W, d_S[:, 2]


def _laser_rays_W(laser):
    X_WS = laser.X_PS.GetDeterministicValue()
    a = np.radians(
        -laser.fov_deg / 2 + laser.resolution_deg * np.arange(39)
    )  # 270 / 7 -> 39 beams
    d_S = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], 1)
    return X_WS.translation(), d_S @ X_WS.rotation().matrix().T


@pytest.mark.parametrize("obstacle_shadow", ["unobserved", "observed"])
def test_coverage_equals_brute_force_ray_cast(obstacle_shadow):
    evaluator, query, plant_context = _scene(obstacle_shadow)
    sensors = [*CAMERAS, LASER]
    observed = evaluator.observed_sets(query, plant_context, sensors)
    robot_only = obstacle_shadow == "observed"
    expected = []
    for camera in CAMERAS:
        o, d, z_scale = _camera_rays_W(camera)
        expected.append(
            _reference(
                o,
                d,
                (camera.min_range, camera.max_range),
                z_scale,
                False,
                robot_only,
            )
        )
    o, d = _laser_rays_W(LASER)
    expected.append(
        _reference(
            o, d, (LASER.min_range, LASER.max_range), 1.0, True, robot_only
        )
    )
    expected = np.array(expected)
    for i, sensor in enumerate(sensors):
        assert 5 < expected[i].sum() < expected.shape[1] - 5, sensor.name
        np.testing.assert_array_equal(observed[i], expected[i], sensor.name)
    # The shares over a close range C: a random half of the leaves.
    C = np.random.default_rng(3).random(expected.shape[1]) < 0.5
    n_c = C.sum()
    count = expected[:, C].sum(0)
    assert coverage_shares(observed, C) == (
        (count >= 1).sum() / n_c,
        (count >= 2).sum() / n_c,
    )
    assert 0 < (count >= 2).sum() < (count >= 1).sum() < n_c


def test_robot_hides_what_is_behind_it():
    """Self-occlusion: the leaves right behind the robot body, seen from
    the high camera, are observed once the robot is not in the way."""
    evaluator, query, plant_context = _scene("observed")
    seen = evaluator.observed_sets(query, plant_context, CAMERAS[:1])[0]
    o, d, z_scale = _camera_rays_W(CAMERAS[0])
    no_robot = BOXES.pop(0)
    try:
        free = _reference(o, d, (0.3, 3.0), z_scale, False, True)
    finally:
        BOXES.insert(0, no_robot)
    assert np.count_nonzero(free & ~seen) > 5


def test_kinect_model_only_removes_observed_leaves():
    """The Kinect model's grazing-angle rule invalidates pixels: it can
    only take leaves away (an invalid ray hides its whole window)."""
    ideal, query, plant_context = _scene("observed", "ideal")
    kinect, query_k, plant_context_k = _scene("observed", "kinect")
    a = ideal.observed_sets(query, plant_context, CAMERAS)
    b = kinect.observed_sets(query_k, plant_context_k, CAMERAS)
    assert not np.any(b & ~a)


def test_bad_config_names_field():
    with pytest.raises(ConfigError, match="obstacle_shadow"):
        _scene("sometimes")
