"""Plate-target baseline against an analytic ray-cast of a rectangle."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.sensors import CameraInfo

from closerange.systems.calibration.arm_calibration import pose_errors
from closerange.systems.calibration.plate_calibration import (
    PlateTargetConfig,
    calibrate_with_plate,
    estimate_X_CT,
)
from closerange.systems.common.config import ConfigError, load_config

INFO = CameraInfo(320, 240, 260.0, 260.0, 159.5, 119.5)


def ray_cast_plate(X_ST, config, background=4.0):
    """z depth of the plate's front face (rectangle at z_T = 0) per pixel,
    a fronto-parallel wall at ``background`` m elsewhere."""
    v, u = np.mgrid[0 : INFO.height(), 0 : INFO.width()]
    d = np.dstack(
        [
            (u - INFO.center_x()) / INFO.focal_x(),
            (v - INFO.center_y()) / INFO.focal_y(),
            np.ones(u.shape),
        ]
    )
    n = X_ST.rotation().matrix()[:, 2]
    p0 = X_ST.translation()
    s = (p0 @ n) / (d @ n)  # d scaled to z = 1, so s is the z depth
    hit = d * s[:, :, None]
    local = (hit - p0) @ X_ST.rotation().matrix()
    inside = (
        (np.abs(local[:, :, 0]) <= config.width / 2)
        & (np.abs(local[:, :, 1]) <= config.height / 2)
        & (s > 0)
    )
    return np.where(inside, s, background)


def X_ST_example():
    # 1.6 m away, tilted 20 deg and 15 deg, front face towards the camera
    # (its +z points back at the camera: roll 180 deg).
    return RigidTransform(
        RollPitchYaw(np.radians([180 + 20, 15, 5])), [0.1, -0.05, 1.6]
    )


def test_plate_pose_from_noise_free_image():
    config = PlateTargetConfig()
    X_ST = X_ST_example()
    depth = ray_cast_plate(X_ST, config)
    guess = X_ST @ RigidTransform(
        RollPitchYaw(np.radians([2, -2, 3])), [0.03, -0.02, 0.02]
    )
    X_ST_est = estimate_X_CT(depth, INFO, guess, config)
    e = pose_errors(X_ST_est, X_ST)
    # Noise-free: the plane is exact; the edges are pixel-quantised (6 mm
    # footprint at 1.6 m) and fitted over ~800 edge pixels: about a mm.
    assert e["translation_m"] < 2e-3, e
    assert np.degrees(e["rotation_rad"]) < 0.2, e


def test_plate_with_noise_is_less_accurate_but_close():
    config = PlateTargetConfig()
    X_ST = X_ST_example()
    rng = np.random.default_rng(0)
    depth = ray_cast_plate(X_ST, config)
    depth = depth + rng.normal(size=depth.shape) * 0.004 * depth**2
    X_ST_est = estimate_X_CT(depth, INFO, X_ST, config)
    e = pose_errors(X_ST_est, X_ST)
    # 1 cm depth noise per pixel at 1.6 m: plane angle from ~15k pixels is
    # good to ~0.1 deg; the edge fit dominates translation (few mm).
    assert e["translation_m"] < 8e-3, e
    assert np.degrees(e["rotation_rad"]) < 0.6, e


def test_calibrate_with_plate_composes_the_known_target_pose():
    config = PlateTargetConfig()
    X_ST = X_ST_example()
    X_BS = RigidTransform(
        RollPitchYaw(np.radians([-100, 3, -80])), [-0.5, 0.2, 1.4]
    )
    X_BT = X_BS @ X_ST
    X_BS_est = calibrate_with_plate(
        ray_cast_plate(X_ST, config), INFO, X_BT, X_BS, config
    )
    assert pose_errors(X_BS_est, X_BS)["translation_m"] < 4e-3


def test_occluded_plate_is_an_error():
    config = PlateTargetConfig()
    X_ST = X_ST_example()
    depth = ray_cast_plate(X_ST, config)
    depth[:, :175] = 0.9  # something in front of the left half of the plate
    with pytest.raises(ValueError, match="plate target"):
        estimate_X_CT(depth, INFO, X_ST, config)


def test_config_names_field():
    with pytest.raises(ConfigError, match="width"):
        load_config(PlateTargetConfig, data="width: -1")


def test_the_fit_validates_its_config_naming_field_and_value():
    # Validated before the image is read: a bad config never fits.
    with pytest.raises(
        ConfigError, match=r"PlateTargetConfig.thickness = -0.01"
    ):
        estimate_X_CT(None, None, None, PlateTargetConfig(thickness=-0.01))
