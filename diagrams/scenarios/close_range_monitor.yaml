# The close-range monitor (seed §3.2–3.3, Figures 5–7). The OmniRob + LWR
# works in a room with static obstacles; a person walks up on its left and
# reaches towards the arm. Two self-filtered Kinect-like cameras on the masts
# and two laser scanners near the floor feed the obstacle octree inside the
# reachable close range; the monitor reports the minimum robot–obstacle
# distance. Add your own obstacles with add_model/add_weld directives.
diagram: close_range_monitor
description: Close-range monitor - 2 Kinects + 2 lasers, octree of the reachable close range, min robot-obstacle distance
duration: 6.0
# RenderEngineGl where an X display or Xvfb exists (VTK otherwise, with a
# note): less CPU per frame than VTK (analysis/bench_realtime.py).
renderer: gl
log_period: 0.05
camera_position: [-2.6, 2.8, 3.2]
camera_target: [0.6, 0.0, 0.6]
directives:
- add_model: {name: floor, file: package://closerange_models/props/floor.sdf}
- add_weld: {parent: world, child: floor::floor}
- add_model: {name: omnirob_lwr, file: package://closerange_models/omnirob_lwr/omnirob_lwr.sdf}
- add_weld: {parent: world, child: omnirob_lwr::omnirob_origin}
- add_model: {name: human, file: package://closerange_models/human/human.sdf}
- add_weld: {parent: world, child: human::human_origin}
# Static obstacles around the robot (Figure 5).
- add_model: {name: table, file: package://closerange_models/props/table.sdf}
- add_weld: {parent: world, child: table::table, X_PC: {translation: [1.55, -1.05, 0.0]}}
- add_model: {name: box, file: package://closerange_models/props/box.sdf}
- add_weld: {parent: world, child: box::box, X_PC: {translation: [1.35, -0.85, 0.75]}}
- add_model: {name: crate, file: package://closerange_models/props/crate.sdf}
- add_weld: {parent: world, child: crate::crate, X_PC: {translation: [1.45, 1.35, 0.0]}}
- add_model: {name: column, file: package://closerange_models/props/column.sdf}
- add_weld: {parent: world, child: column::column, X_PC: {translation: [-0.7, -1.25, 0.0]}}
# The room: walls close enough that the cameras' rays return within 4 m.
- add_model: {name: wall_front_a, file: package://closerange_models/props/wall.sdf}
- add_weld: {parent: world, child: wall_front_a::wall, X_PC: {translation: [2.75, 1.5, 0.0], rotation: !Rpy {deg: [0, 0, 90]}}}
- add_model: {name: wall_front_b, file: package://closerange_models/props/wall.sdf}
- add_weld: {parent: world, child: wall_front_b::wall, X_PC: {translation: [2.75, -1.5, 0.0], rotation: !Rpy {deg: [0, 0, 90]}}}
- add_model: {name: wall_left_a, file: package://closerange_models/props/wall.sdf}
- add_weld: {parent: world, child: wall_left_a::wall, X_PC: {translation: [1.2, 2.45, 0.0]}}
- add_model: {name: wall_left_b, file: package://closerange_models/props/wall.sdf}
- add_weld: {parent: world, child: wall_left_b::wall, X_PC: {translation: [-1.8, 2.45, 0.0]}}
- add_model: {name: wall_right_a, file: package://closerange_models/props/wall.sdf}
- add_weld: {parent: world, child: wall_right_a::wall, X_PC: {translation: [1.2, -2.45, 0.0]}}
- add_model: {name: wall_right_b, file: package://closerange_models/props/wall.sdf}
- add_weld: {parent: world, child: wall_right_b::wall, X_PC: {translation: [-1.8, -2.45, 0.0]}}
- add_model: {name: wall_back_a, file: package://closerange_models/props/wall.sdf}
- add_weld: {parent: world, child: wall_back_a::wall, X_PC: {translation: [-2.6, 1.5, 0.0], rotation: !Rpy {deg: [0, 0, 90]}}}
- add_model: {name: wall_back_b, file: package://closerange_models/props/wall.sdf}
- add_weld: {parent: world, child: wall_back_b::wall, X_PC: {translation: [-2.6, -1.5, 0.0], rotation: !Rpy {deg: [0, 0, 90]}}}
robot_instance: omnirob_lwr
robot_base_frame: omnirob_lwr::omnirob_base
human_instance: human
ground_truth_obstacles: [human, table, box, crate, column]
robot_motion:
  keyframes:
  - {time: 0.0, positions: {lwr_joint_2: 0.6, lwr_joint_4: -1.2, lwr_joint_6: 0.6}}
  - {time: 2.0, positions: {omnirob_x: 0.15, lwr_joint_1: 0.6, lwr_joint_2: 0.8, lwr_joint_4: -1.0}}
  - {time: 4.0, positions: {omnirob_x: 0.25, lwr_joint_1: 0.9, lwr_joint_2: 0.7, lwr_joint_4: -1.3, lwr_joint_6: 0.9}}
  - {time: 6.0, positions: {omnirob_x: 0.25, lwr_joint_1: 0.2, lwr_joint_2: 0.6, lwr_joint_4: -1.1}}
human_motion:
  keyframes:
  - {time: 0.0, positions: {human_x: -1.6, human_y: 1.9, human_yaw: -0.3}}
  - {time: 2.5, positions: {human_x: 0.45, human_y: 1.15, human_yaw: -1.57}}
  - {time: 3.5, positions: {human_x: 0.5, human_y: 1.05, human_yaw: -1.57, shoulder_r_pitch: 1.3, elbow_r: 0.2}}
  - {time: 4.5, positions: {human_x: 0.5, human_y: 1.05, human_yaw: -1.57, shoulder_r_pitch: 1.4, elbow_r: 0.1}}
  - {time: 6.0, positions: {human_x: 0.3, human_y: 1.5, human_yaw: -1.57, shoulder_r_pitch: 0.2, elbow_r: 0.0}}
cameras:
# The lens sits 3 cm in front of the mount frame: the self-filter inflates
# every robot primitive by its padding, and the housing behind the mount
# frame would otherwise cover the lens in the robot-only render.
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
# The grid is computed at every third fusion (10 Hz; the seed's ran at
# 12 Hz) and held in between: it is computed with the horizon 0.5 s + this
# period, so the held grid still covers 0.5 s ahead of every fusion that
# reads it (see the Scenario docstring).
reachability_period: 0.1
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
draw_period: 0.2
export_bt: last
