# The robot self-filter ("Realtime URDF Filter", seed §3.2): the OmniRob +
# LWR's two mast Kinects and two corner laser scanners, each split into robot
# (blue) and obstacle (red) points by a filter driven by the measured joint
# positions, while a person walks up and rests a hand on the arm.
diagram: self_filter_demo
description: OmniRob + LWR, two Kinects + two lasers, robot/obstacle points split by the self-filter while a person reaches for the arm
duration: 6.0
log_period: 0.1
camera_position: [-2.4, 2.6, 2.4]
camera_target: [0.5, 0.3, 0.8]
directives:
- add_model: {name: floor, file: package://closerange_models/props/floor.sdf}
- add_weld: {parent: world, child: floor::floor}
- add_model: {name: omnirob_lwr, file: package://closerange_models/omnirob_lwr/omnirob_lwr.sdf}
- add_weld: {parent: world, child: omnirob_lwr::omnirob_origin}
- add_model: {name: human, file: package://closerange_models/human/human.sdf}
- add_weld: {parent: world, child: human::human_origin}
- add_model: {name: table, file: package://closerange_models/props/table.sdf}
- add_weld:
    parent: world
    child: table::table
    X_PC: {translation: [1.7, -0.9, 0.0]}
- add_model: {name: crate, file: package://closerange_models/props/crate.sdf}
- add_weld:
    parent: world
    child: crate::crate
    X_PC: {translation: [-1.6, -1.2, 0.0]}
robot_instance: omnirob_lwr
human_instance: human
cameras:
- {name: kinect_left, parent_frame: "omnirob_lwr::camera_left_mount", rate_hz: 10.0}
- {name: kinect_right, parent_frame: "omnirob_lwr::camera_right_mount", rate_hz: 10.0}
lasers:
- {name: laser_front, parent_frame: "omnirob_lwr::laser_front_mount"}
- {name: laser_rear, parent_frame: "omnirob_lwr::laser_rear_mount"}
self_filter:
  robot_model_instances: [omnirob_lwr]
  padding: 0.02
measurement_latency: 0.0
draw_period: 0.25
draw_stride: 16
robot_motion:
  keyframes:
  - {time: 0.0, positions: {lwr_joint_2: 0.5, lwr_joint_4: -1.2, lwr_joint_6: 0.8}}
  - {time: 3.0, positions: {lwr_joint_1: 0.6, lwr_joint_2: 0.7, lwr_joint_4: -1.0, lwr_joint_6: 0.6}}
  - {time: 4.6, positions: {lwr_joint_1: 0.6, lwr_joint_2: 0.7, lwr_joint_4: -1.0, lwr_joint_6: 0.6}}
  - {time: 6.0, positions: {lwr_joint_1: 0.2, lwr_joint_2: 0.5, lwr_joint_4: -1.3, lwr_joint_6: 0.8}}
# The person walks up in front of the robot; from 3.6 s to 4.4 s the right
# palm rests on lwr_link_2 (1 mm gap; the pose is an IK solution of
# analysis/hand_contact.py for the arm held at its 3.0 s configuration).
human_motion:
  keyframes:
  - {time: 0.0, positions: {human_x: 2.6, human_y: 0.2, human_yaw: -2.9}}
  - {time: 2.2, positions: {human_x: 1.05, human_y: -0.15, human_yaw: -2.9}}
  - {time: 3.0, positions: {human_x: 0.8013, human_y: -0.5097, human_yaw: -2.9031}}
  - {time: 3.3, positions: {human_x: 0.8013, human_y: -0.5097, human_yaw: -2.9031, shoulder_r_pitch: 0.8, shoulder_r_roll: 1.5, elbow_r: 0.4, wrist_r: -0.3813}}
  - {time: 3.6, positions: {human_x: 0.8013, human_y: -0.5097, human_yaw: -2.9031, shoulder_r_pitch: 0.6963, shoulder_r_roll: 0.6279, elbow_r: 0.1361, wrist_r: -0.3813}}
  - {time: 4.4, positions: {human_x: 0.8013, human_y: -0.5097, human_yaw: -2.9031, shoulder_r_pitch: 0.6963, shoulder_r_roll: 0.6279, elbow_r: 0.1361, wrist_r: -0.3813}}
  - {time: 4.7, positions: {human_x: 0.8013, human_y: -0.5097, human_yaw: -2.9031, shoulder_r_pitch: 0.8, shoulder_r_roll: 1.5, elbow_r: 0.4, wrist_r: -0.3813}}
  - {time: 5.0, positions: {human_x: 0.8013, human_y: -0.5097, human_yaw: -2.9031, shoulder_r_pitch: 0.0, shoulder_r_roll: 0.0, elbow_r: 0.0, wrist_r: 0.0}}
  - {time: 5.4, positions: {human_x: 1.05, human_y: -0.15, human_yaw: -2.9}}
  - {time: 6.0, positions: {human_x: 2.2, human_y: 0.2, human_yaw: -2.9}}
