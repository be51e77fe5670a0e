"""Pose selection: the visibility model against the renderer, and the greedy
D-optimal choice against brute force over all subsets."""

import itertools

import numpy as np
import pytest

from closerange.systems.calibration.arm_calibration import (
    ArmCalibrationConfig,
    resolve_base_frame,
    sample_arm_surface,
)
from closerange.systems.calibration.calibration_poses import (
    PoseSelectionConfig,
    _information,
    select_calibration_poses,
    visible_points,
)
from closerange.systems.common.config import ConfigError, load_config
from tests.calibration_fixture import ARM_POSES, RenderedArmScene


@pytest.fixture(scope="module")
def setup():
    scene = RenderedArmScene(with_clutter=False)
    config = ArmCalibrationConfig(
        arm_model_instances=["test_arm"], base_frame="base"
    )
    surface = sample_arm_surface(
        scene.plant, scene.scene_graph.model_inspector(), config
    )
    frame_B = resolve_base_frame(scene.plant, config)
    # The renderer's back-projection convention (pixel centres at +0.5):
    from tests.calibration_fixture import half_pixel_camera_info

    return scene, surface, frame_B, half_pixel_camera_info(scene.camera_info)


def test_visible_points_agree_with_the_rendered_depth(setup):
    scene, surface, frame_B, info = setup
    context = scene.plant.CreateDefaultContext()
    for q in ARM_POSES[:3]:
        scene.plant.SetPositions(context, q)
        p_B, n_B = surface.posed_in(scene.plant, context, frame_B)
        visible, pixel = visible_points(
            p_B,
            n_B,
            scene.X_BS,
            info,
            0.2,
            6.0,
            downsample=1,
            zbuffer_tolerance=0.02,
        )
        depth = scene.depth_image(q)
        X_SB = scene.X_BS.inverse()
        z = (p_B @ X_SB.rotation().matrix().T + X_SB.translation())[:, 2]
        rendered = depth[pixel[visible, 1], pixel[visible, 0]]
        # Points we call visible lie on the rendered surface of their pixel
        # (2 cm z-buffer tolerance + the 13 mm pixel footprint on slanted
        # faces): at least 90 % within 3 cm; silhouette pixels may differ.
        agree = np.abs(rendered - z[visible]) < 0.03
        assert agree.mean() > 0.9, agree.mean()
        # And they are not a handful: the arm covers ~800 pixels here.
        assert visible.sum() > 300


def test_greedy_choice_is_near_the_best_subset(setup):
    scene, surface, frame_B, info = setup
    config = PoseSelectionConfig(
        num_poses=3,
        num_candidates=10,
        min_visible_points=50,
        image_downsample=2,
        coverage_weight=0.0,
        seed=3,
    )
    selection = select_calibration_poses(
        scene.plant,
        surface,
        frame_B,
        ["j1", "j2", "j3"],
        np.zeros(3),
        scene.X_BS,
        info,
        0.2,
        6.0,
        config,
    )
    # Brute force: log det of the mean information over every 3-subset of
    # the same candidates (recomputed here from the chosen positions and the
    # candidates regenerated with the same seed).
    rng = np.random.default_rng(config.seed)
    context = scene.plant.CreateDefaultContext()
    joints = [scene.plant.GetJointByName(n) for n in ("j1", "j2", "j3")]
    lo = np.array([j.position_lower_limits()[0] for j in joints])
    hi = np.array([j.position_upper_limits()[0] for j in joints])
    mid, half = (lo + hi) / 2, (hi - lo) / 2 * config.joint_range_fraction
    data = []
    for _ in range(config.num_candidates):
        q = mid + half * rng.uniform(-1, 1, 3)
        scene.plant.SetPositions(context, q)
        p, n = surface.posed_in(scene.plant, context, frame_B)
        vis, _ = visible_points(p, n, scene.X_BS, info, 0.2, 6.0, 2, 0.02)
        if vis.sum() >= config.min_visible_points:
            data.append((q, p[vis], n[vis]))
    stacked = np.vstack([d[1] for d in data])
    center = stacked.mean(axis=0)
    length = np.sqrt(np.mean(np.sum((stacked - center) ** 2, axis=1)))
    infos = [_information(p, n, center, length) / len(p) for _, p, n in data]

    def logdet(subset):
        return np.linalg.slogdet(
            sum(infos[k] for k in subset) / 3 + 1e-12 * np.eye(6)
        )[1]

    scores = sorted(
        logdet(s) for s in itertools.combinations(range(len(data)), 3)
    )
    chosen = [
        next(k for k, d in enumerate(data) if np.allclose(d[0], q))
        for q in selection.positions
    ]
    # Greedy on a (near-)submodular log det: at least the 90th percentile of
    # all subsets, and within log(2) of the best (half its determinant).
    assert logdet(chosen) >= np.percentile(scores, 90)
    assert logdet(chosen) >= scores[-1] - np.log(2)
    # The information's smallest eigenvalue grows as poses are added
    # (each pose breaks more of the symmetries).
    first = selection.information_eigenvalues[:, 0]
    assert first[-1] > first[0]


def test_no_usable_candidate_is_an_error(setup):
    scene, surface, frame_B, info = setup
    config = PoseSelectionConfig(
        num_poses=2, num_candidates=5, min_visible_points=10**6
    )
    with pytest.raises(ValueError, match="only 0 of 5 candidate"):
        select_calibration_poses(
            scene.plant,
            surface,
            frame_B,
            ["j1", "j2", "j3"],
            np.zeros(3),
            scene.X_BS,
            info,
            0.2,
            6.0,
            config,
        )


def test_config_names_field():
    with pytest.raises(ConfigError, match="num_candidates"):
        load_config(
            PoseSelectionConfig, data="num_poses: 6\nnum_candidates: 3"
        )


def test_selection_validates_its_config_naming_field_and_value():
    # Validated before the plant is read: a bad config never selects.
    bad = PoseSelectionConfig(num_poses=0)
    with pytest.raises(
        ConfigError, match=r"PoseSelectionConfig.num_poses = 0"
    ):
        select_calibration_poses(
            None, None, None, [], None, None, None, 0.5, 4.0, bad
        )
