"""The self-filter on our four robot models (LWR, OmniRob + LWR, youBot,
IRB 140), against the scene's label image (ground truth)."""

import zlib

import numpy as np
import pytest
from pydrake.common.schema import Transform

from closerange.systems.perception.depth_camera import DepthCameraConfig
from closerange.systems.perception.self_filter import SelfFilterConfig
from tests.fixtures.self_filter_scenes import (
    ROBOT_DIRECTIVES,
    FilterHarness,
    directives_from_yaml,
    look_at,
    random_free_positions,
)

OBSTACLES = """
directives:
- add_model: {name: floor, file: package://closerange_models/props/floor.sdf}
- add_weld: {parent: world, child: floor::floor}
- add_model: {name: crate, file: package://closerange_models/props/crate.sdf}
- add_weld:
    parent: world
    child: crate::crate
    X_PC: {translation: [0.9, 0.6, 0.0]}
"""

# Where a world-fixed camera stands for each robot (eye, target) [m].
VIEWS = {
    "kuka_lwr4": ([2.2, -1.2, 1.6], [0.0, 0.0, 0.6]),
    "omnirob_lwr": ([2.6, -1.6, 2.0], [0.2, 0.0, 0.8]),
    "youbot": ([1.4, -0.9, 1.0], [0.0, 0.0, 0.25]),
    "abb_irb140": ([2.0, -1.3, 1.5], [0.2, 0.0, 0.6]),
}


PADDING = 0.02
# A swallowed point lies within the padded shell's depth band: at most
# padding + (2 padding + tolerance(z ≈ 3 m)) · |ray| ≈ 0.02 + 0.115·1.2 from
# the true robot surface. Looser than the shell, but it fails for any
# swallowed pixel that is not next to the robot.
BOUND = PADDING + (2 * PADDING + 0.01 + 0.0072 * 3.0**2) * 1.2


def max_distance_to_robot(h, robot, mask):
    """Largest distance [m] from the measured points of ``mask`` pixels to
    the robot's proximity geometry (independent of the renderer)."""
    from closerange.systems.perception.depth_camera import pixel_ray_directions

    if not mask.any():
        return 0.0
    cam = h.cameras[0]
    z, _ = h.render_truth(0)
    d = pixel_ray_directions(cam.camera_info())
    X_WS = cam.X_PS.GetDeterministicValue()
    p_W = X_WS @ (d[mask] * z[mask][:, None]).T
    sg = h.scene.scene_graph
    query = sg.get_query_output_port().Eval(sg.GetMyContextFromRoot(h.context))
    inspector = query.inspector()
    instance = h.plant.GetModelInstanceByName(robot)
    robot_frames = {
        h.plant.GetBodyFrameIdOrThrow(b)
        for b in h.plant.GetBodyIndices(instance)
    }
    worst = 0.0
    for p in p_W.T:
        hits = query.ComputeSignedDistanceToPoint(p, 1.0)
        dist = [
            hit.distance
            for hit in hits
            if inspector.GetFrameId(hit.id_G) in robot_frames
        ]
        worst = max(worst, min(dist) if dist else np.inf)
    return worst


def harness(robot, padding, width=160, height=120, noise=False):
    eye, target = VIEWS[robot]
    cam = DepthCameraConfig(
        name="cam",
        width=width,
        height=height,
        X_PS=Transform(look_at(eye, target)),
    )
    cam.noise.enabled = noise
    directives = directives_from_yaml(
        ROBOT_DIRECTIVES[robot]
    ) + directives_from_yaml(OBSTACLES)
    return FilterHarness(
        directives,
        [robot],
        [cam],
        SelfFilterConfig(robot_model_instances=[robot], padding=padding),
    )


@pytest.mark.parametrize("robot", sorted(VIEWS))
def test_filter_on_model(robot):
    # A stable seed: hash() of a str changes with PYTHONHASHSEED per run.
    rng = np.random.default_rng(zlib.crc32(robot.encode()))
    exact = harness(robot, padding=0.0)
    padded = harness(robot, padding=PADDING)
    correct = valid = robot_pixels = 0
    for _ in range(3):
        q = random_free_positions(exact, robot, rng)
        # Padding 0, noise off: every valid robot pixel is robot and every
        # other valid pixel obstacle (same geometry, same camera), up to a
        # pixel or two where VTK's depth and label passes disagree on a
        # silhouette edge (seen in rare random configurations).
        r = exact.evaluate({robot: q})[0]
        ra, ar, n = r.errors()
        assert ra + ar <= 2, (robot, ra, ar)
        robot_pixels += np.count_nonzero(r.truth_robot & r.valid)
        # 2 cm padding: no robot pixel is lost, and the only obstacle pixels
        # swallowed are near the robot (the floor where a base stands on
        # it): checked against SceneGraph's point-to-geometry distance.
        r = padded.evaluate({robot: q})[0]
        ra, ar, n = r.errors()
        assert ra == 0
        swallowed = r.valid & ~r.truth_robot & (r.classes == 1)
        assert max_distance_to_robot(padded, robot, swallowed) <= BOUND
        correct += n - ra - ar
        valid += n
    assert robot_pixels > 300  # the robot is really in view
    # At this low resolution the floor rim around a base is ~1 % of the
    # valid pixels; docs/perception.md reports the 640 x 480 numbers.
    assert correct / valid >= 0.98


def test_omnirob_mast_camera_sees_the_arm():
    cam = DepthCameraConfig(
        name="mast",
        width=160,
        height=120,
        parent_frame="omnirob_lwr::camera_left_mount",
    )
    cam.noise.enabled = False
    directives = directives_from_yaml(
        ROBOT_DIRECTIVES["omnirob_lwr"]
    ) + directives_from_yaml(OBSTACLES)
    h = FilterHarness(
        directives,
        ["omnirob_lwr"],
        [cam],
        SelfFilterConfig(robot_model_instances=["omnirob_lwr"], padding=0.02),
    )
    # The padded camera housing and mast enclose the lens: left out.
    assert len(h.filters[0].excluded_geometries) >= 1
    q = np.zeros(10)
    q[4] = 0.6  # lwr_joint_2: lean the arm forward (Drake's order:
    r = h.evaluate({"omnirob_lwr": q})[0]  # x, y, yaw, joints 1..7)
    ra, ar, n = r.errors()
    assert np.count_nonzero(r.truth_robot & r.valid) > 200
    assert (ra + ar) / n < 0.005
