# Seed §3.3: calibrate the OmniRob's two Kinects against the platform by
# registering their clouds of the LWR (several arm poses) to the arm's model.
# The simulated Kinects are mounted 3-4 cm / 2-3 deg off their nominal mounts;
# the calibration starts from the nominal mounts. A plate target away from the
# arm is the conventional baseline. Then both self-filters (nominal vs
# calibrated mount) classify the same validation frames.
diagram: arm_calibration
description: arm-as-target Kinect calibration (seed 3.3) vs a plate target; self-filter before/after
duration: 8.5
log_period: 0.5
random_seed: 0
camera_position: [-2.0, -2.4, 2.2]
camera_target: [0.4, 0.0, 0.8]
directives:
- add_model: {name: floor, file: package://closerange_models/props/floor.sdf}
- add_weld: {parent: world, child: floor::floor}
- add_model: {name: omnirob_lwr, file: package://closerange_models/omnirob_lwr/omnirob_lwr.sdf}
- add_weld: {parent: world, child: omnirob_lwr::omnirob_origin}
- add_model: {name: table, file: package://closerange_models/props/table.sdf}
- add_weld:
    parent: world
    child: table::table
    X_PC: {translation: [1.2, -1.2, 0.0]}
robot_instance: omnirob_lwr
dwell: 0.5
validation_poses: 4
pose_selection: {num_poses: 6, num_candidates: 120, min_height: 0.68}
cameras:
- camera:
    name: kinect_left
    parent_frame: omnirob_lwr::camera_left_mount
  mounting_error_xyz: [0.03, -0.02, 0.015]
  mounting_error_rpy_deg: [2.0, -1.5, 1.0]
  plate_position_B: [1.9, 0.8, 0.55]
- camera:
    name: kinect_right
    parent_frame: omnirob_lwr::camera_right_mount
  mounting_error_xyz: [-0.02, 0.03, -0.02]
  mounting_error_rpy_deg: [-1.5, 2.0, -2.0]
  plate_position_B: [1.9, -0.5, 0.55]
