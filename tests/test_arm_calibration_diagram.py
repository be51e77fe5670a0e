"""The calibration procedure on the OmniRob + LWR (small images): the
estimate against the simulated mount, the self-filter before/after, the
calibration.yaml output and the bad-input error."""

import numpy as np
import pytest

from closerange.diagrams.runner import run_scenario
from closerange.systems.calibration.arm_calibration import CalibrationError

SCENARIO = """
diagram: arm_calibration
duration: {duration}
log_period: 0.5
dwell: 0.5
directives:
- add_model: {{name: floor, file: package://closerange_models/props/floor.sdf}}
- add_weld: {{parent: world, child: floor::floor}}
- add_model: {{name: omnirob_lwr, file:
package://closerange_models/omnirob_lwr/omnirob_lwr.sdf}}
- add_weld: {{parent: world, child: omnirob_lwr::omnirob_origin}}
arm_poses: {poses}
validation_poses: 1
registration:
  arm_model_instances: [omnirob_lwr]
  arm_body_names: [lwr_link_0, lwr_link_1, lwr_link_2, lwr_link_3, lwr_link_4,
  lwr_link_5, lwr_link_6, lwr_link_7]
  base_frame: omnirob_base
  min_points_per_pose: 100
  min_poses: 3
cameras:
- camera:
    name: kinect_left
    width: 200
    height: 150
    parent_frame: omnirob_lwr::camera_left_mount
  mounting_error_xyz: [0.03, -0.02, 0.015]
  mounting_error_rpy_deg: [2.0, -1.5, 1.0]
  plate_position_B: [1.9, 0.8, 0.55]
"""

POSES = [
    [0.3, 0.9, 0.0, -1.0, 0.0, 0.6, 0.0],
    [-0.5, 0.5, 0.8, -1.4, 0.5, -0.5, 0.3],
    [0.9, 1.1, -0.6, -0.6, -0.8, 0.9, 0.0],
    [0.0, 0.3, 0.3, -1.8, 0.2, 0.2, 0.0],
]


def _write(tmp_path, poses, duration):
    path = tmp_path / "calib.yaml"
    path.write_text(SCENARIO.format(poses=poses, duration=duration))
    return path


def test_procedure_finds_the_mount_and_improves_the_self_filter(tmp_path):
    path = _write(tmp_path, POSES, duration=3.5)
    result = run_scenario(path, tmp_path / "out", progress=False, plots=False)
    log = result.log
    nominal, arm, plate = log["errors_kinect_left"]
    # The simulated mount error is ~4 cm / 2.7 deg; 4 poses at 200x150 with
    # Kinect noise: the arm-based estimate is within the spec (5 mm,
    # 0.5 deg) with margin.
    assert nominal[0] > 0.03 and nominal[1] > 2.0
    assert arm[0] < 3e-3 and arm[1] < 0.3, arm
    # Independent of our own error metric: the logged estimate vs the truth.
    X_est, X_true = (
        log["X_BS_estimate_kinect_left"],
        log["X_BS_true_kinect_left"],
    )
    assert np.linalg.norm(X_est[:3, 3] - X_true[:3, 3]) < 3e-3
    # Self-filter on the validation frame: the calibrated mount leaves far
    # fewer robot pixels as obstacles than the nominal one.
    after = log["t"] > log["validation_start"][0]
    before_left = log["selffilter_nominal_kinect_left"][after, 1].sum()
    after_left = log["selffilter_calibrated_kinect_left"][after, 1].sum()
    robot = log["selffilter_nominal_kinect_left"][after, 0].sum()
    assert robot > 500
    assert after_left < 0.5 * before_left, (before_left, after_left)
    text = (tmp_path / "out" / "calibration.yaml").read_text()
    assert "kinect_left:" in text and "camera_left_mount" in text


def test_too_few_poses_names_the_problem(tmp_path):
    path = _write(tmp_path, POSES[:2], duration=2.5)
    with pytest.raises(CalibrationError, match="only 2 calibration pose"):
        run_scenario(path, tmp_path / "out", progress=False, plots=False)
