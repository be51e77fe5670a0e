# The supervised cell: the close-range monitor (seed §3.2-3.3) feeds the
# ISO/TS 15066 safety supervisor (speed and separation monitoring, power and
# force limiting), whose speed scale is the rate of the robot's task. The
# OmniRob + LWR repeats a pick-and-place cycle; a person walks up in front
# of it, reaches across the arm's path, touches the arm, steps back. The
# contact force is simulated on the person's body regions (ISO/TS 15066
# Tables A.2/A.3).
diagram: supervised_cell
description: Supervised cell - monitor -> SSM/PFL supervisor -> time-scaled pick-and-place; a person reaches in and touches the arm
duration: 14.0
log_period: 0.01
camera_position: [2.6, 2.4, 2.2]
camera_target: [0.5, 0.2, 0.8]
directives:
- add_model: {name: floor, file: package://closerange_models/props/floor.sdf}
- add_weld: {parent: world, child: floor::floor}
- add_model: {name: omnirob_lwr, file: package://closerange_models/omnirob_lwr/omnirob_lwr.sdf}
- add_weld: {parent: world, child: omnirob_lwr::omnirob_origin}
- add_model: {name: human, file: package://closerange_models/human/human.sdf}
- add_weld: {parent: world, child: human::human_origin}
# Nothing else within the close range: SSM treats every obstacle in it as
# a person (a fixture there, e.g. the monitor scenario's column, holds the
# task at reduced speed).
- add_model: {name: wall_front_a, file: package://closerange_models/props/wall.sdf}
- add_weld: {parent: world, child: wall_front_a::wall, X_PC: {translation: [2.75, 1.5, 0.0], rotation: !Rpy {deg: [0, 0, 90]}}}
- add_model: {name: wall_front_b, file: package://closerange_models/props/wall.sdf}
- add_weld: {parent: world, child: wall_front_b::wall, X_PC: {translation: [2.75, -1.5, 0.0], rotation: !Rpy {deg: [0, 0, 90]}}}
- add_model: {name: wall_left_a, file: package://closerange_models/props/wall.sdf}
- add_weld: {parent: world, child: wall_left_a::wall, X_PC: {translation: [1.2, 2.95, 0.0]}}
- add_model: {name: wall_right_a, file: package://closerange_models/props/wall.sdf}
- add_weld: {parent: world, child: wall_right_a::wall, X_PC: {translation: [1.2, -2.45, 0.0]}}
- add_model: {name: wall_back_a, file: package://closerange_models/props/wall.sdf}
- add_weld: {parent: world, child: wall_back_a::wall, X_PC: {translation: [-2.6, 1.5, 0.0], rotation: !Rpy {deg: [0, 0, 90]}}}
- add_model: {name: wall_back_b, file: package://closerange_models/props/wall.sdf}
- add_weld: {parent: world, child: wall_back_b::wall, X_PC: {translation: [-2.6, -1.5, 0.0], rotation: !Rpy {deg: [0, 0, 90]}}}
robot_instance: omnirob_lwr
robot_base_frame: omnirob_lwr::omnirob_base
human_instance: human
ground_truth_obstacles: [human]
# One cycle (5.6 s at scale 1): pick on the left, over the middle, place on
# the right, back. The last keyframe is the first: the path loops.
robot_motion:
  keyframes:
  - {time: 0.0, positions: {lwr_joint_1: 0.8, lwr_joint_2: -1.0, lwr_joint_4: 1.2, lwr_joint_6: -0.8}}
  - {time: 0.4, positions: {lwr_joint_1: 0.8, lwr_joint_2: -1.0, lwr_joint_4: 1.2, lwr_joint_6: -0.8}}
  - {time: 1.6, positions: {lwr_joint_1: 0.0, lwr_joint_2: -0.6, lwr_joint_4: 1.5, lwr_joint_6: -0.9}}
  - {time: 2.8, positions: {lwr_joint_1: -0.8, lwr_joint_2: -1.0, lwr_joint_4: 1.2, lwr_joint_6: -0.8}}
  - {time: 3.2, positions: {lwr_joint_1: -0.8, lwr_joint_2: -1.0, lwr_joint_4: 1.2, lwr_joint_6: -0.8}}
  - {time: 4.4, positions: {lwr_joint_1: 0.0, lwr_joint_2: -0.6, lwr_joint_4: 1.5, lwr_joint_6: -0.9}}
  - {time: 5.6, positions: {lwr_joint_1: 0.8, lwr_joint_2: -1.0, lwr_joint_4: 1.2, lwr_joint_6: -0.8}}
path:
  period: 0.005
  max_scale_rate: 2.0
  loop: true
# The person comes from the front right, stops in front of the robot facing
# it (-x) and reaches with the right hand across the arm's path, where the
# wrist passes over the middle of the cycle.
person:
  start_xy: [2.4, -0.6]
  stand_xy: [1.35, 0.0]
  leave_xy: [2.4, -0.6]
  yaw: 3.14159265
  enter_time: 3.0
  walk_speed: 1.2
  arm: right
  reach_target_W: [0.95, 0.05, 1.05]
  reach_speed: 0.6
  hold_time: 2.0
supervisor:
  period: 0.005
  human_speed: 1.6
  sensor_frames: ["omnirob_lwr::camera_left_mount", "omnirob_lwr::camera_right_mount"]
  # An assumed braking of 5 rad/s^2 per LWR joint (no measured stopping
  # table of the arm is at hand; the simulated path stops at once).
  joint_decelerations: {lwr_joint_1: 5.0, lwr_joint_2: 5.0, lwr_joint_3: 5.0, lwr_joint_4: 5.0, lwr_joint_5: 5.0, lwr_joint_6: 5.0, lwr_joint_7: 5.0}
  # The simulated robot is rigid (its path does not yield to a contact,
  # as the true contact model assumes): its effective mass is infinite.
  locked_joints: [omnirob_x, omnirob_y, omnirob_yaw, lwr_joint_1, lwr_joint_2, lwr_joint_3, lwr_joint_4, lwr_joint_5, lwr_joint_6, lwr_joint_7]
  blind_spot_rule: accept
  blind_spot_reason: "the seed's assumption (section 3.2): the Kinects watch the arm's space, the lasers the platform's sides in one plane, and nothing overhangs beside the platform"
  restart_delay: 0.5
observer:
  period: 0.005
  gain: 50.0
  residual_threshold: 5.0
cameras:
- {name: kinect_left, parent_frame: "omnirob_lwr::camera_left_mount", X_PS: {translation: [0, 0, 0.03]}}
- {name: kinect_right, parent_frame: "omnirob_lwr::camera_right_mount", X_PS: {translation: [0, 0, 0.03]}}
lasers:
- {name: laser_front, parent_frame: "omnirob_lwr::laser_front_mount", max_range: 10.0}
- {name: laser_rear, parent_frame: "omnirob_lwr::laser_rear_mount", max_range: 10.0}
self_filter:
  robot_model_instances: [omnirob_lwr]
  padding: 0.02
reachability:
  time_horizon: 0.5
  resolution: 0.09
reachability_period: 0.0333333333
octree:
  box_min_B: [-1.4, -1.8, 0.0]
  box_max_B: [2.1, 1.8, 2.3]
  leaf_size: 0.09
  update_period: 0.0333333333
  invalid_rays: unobserved
  floor_clearance: 0.06
  laser_column_height: 2.0
  sensors:
  - {name: kinect_left, kind: camera}
  - {name: kinect_right, kind: camera}
  - {name: laser_front, kind: laser}
  - {name: laser_rear, kind: laser}
draw_period: 0.1
export_bt: none
