# The close-range monitor (seed §3.2–3.3) on a robot no one here wrote:
# Drake's KUKA iiwa 14 (package://drake_models; its primitive-collision
# description, whose links 6 and 7 collide as OBJ meshes and whose visuals
# are glTF), fixed on the floor of a cell. Two Kinect-like cameras on
# the cell's corners, self-filtered against the iiwa's geometry, feed the
# obstacle octree inside the iiwa's reachable close range; a person walks up
# to the table beside the arm and reaches towards it. Offline, point
# drake_models at a local copy: CLOSERANGE_DRAKE_MODELS=../shared/data/
# drake_models (make demo and make test set it when that folder exists).
base: close_range_monitor
description: KUKA iiwa 14 (drake_models) in a cell, 2 corner Kinects, octree of the reachable close range, min robot-obstacle distance
duration: 5.0
camera_position: [3.2, -0.4, 2.3]
camera_target: [0.2, 0.0, 0.6]
directives:
- add_model: {name: floor, file: package://closerange_models/props/floor.sdf}
- add_weld: {parent: world, child: floor::floor}
- add_model:
    name: iiwa
    file: package://drake_models/iiwa_description/urdf/iiwa14_primitive_collision.urdf
- add_weld: {parent: world, child: iiwa::base}
- add_model: {name: human, file: package://closerange_models/human/human.sdf}
- add_weld: {parent: world, child: human::human_origin}
- add_model: {name: table, file: package://closerange_models/props/table.sdf}
- add_weld: {parent: world, child: table::table, X_PC: {translation: [-0.85, -0.8, 0.0]}}
- add_model: {name: box, file: package://closerange_models/props/box.sdf}
- add_weld: {parent: world, child: box::box, X_PC: {translation: [-0.7, -0.6, 0.75]}}
# The cell's walls, within the cameras' 4 m range.
- add_model: {name: wall_front, file: package://closerange_models/props/wall.sdf}
- add_weld: {parent: world, child: wall_front::wall, X_PC: {translation: [-1.9, 0.0, 0.0], rotation: !Rpy {deg: [0, 0, 90]}}}
- add_model: {name: wall_side, file: package://closerange_models/props/wall.sdf}
- add_weld: {parent: world, child: wall_side::wall, X_PC: {translation: [0.0, -2.0, 0.0]}}
robot_instance: iiwa
robot_base_frame: iiwa::base
human_instance: human
ground_truth_obstacles: [human, table, box]
robot_motion:
  keyframes:
  - {time: 0.0, positions: {iiwa_joint_2: 0.5, iiwa_joint_4: -1.2, iiwa_joint_6: 0.8}}
  - {time: 2.0, positions: {iiwa_joint_1: 0.7, iiwa_joint_2: 0.7, iiwa_joint_4: -1.0, iiwa_joint_6: 0.6}}
  - {time: 3.5, positions: {iiwa_joint_1: 1.1, iiwa_joint_2: 0.6, iiwa_joint_4: -1.4, iiwa_joint_6: 0.9}}
  - {time: 5.0, positions: {iiwa_joint_1: 0.3, iiwa_joint_2: 0.5, iiwa_joint_4: -1.1, iiwa_joint_6: 0.7}}
human_motion:
  keyframes:
  - {time: 0.0, positions: {human_x: -1.3, human_y: 1.7, human_yaw: -0.3}}
  - {time: 2.0, positions: {human_x: 0.35, human_y: 1.0, human_yaw: -1.57}}
  - {time: 3.0, positions: {human_x: 0.4, human_y: 0.9, human_yaw: -1.57, shoulder_r_pitch: 1.3, elbow_r: 0.2}}
  - {time: 4.0, positions: {human_x: 0.4, human_y: 0.9, human_yaw: -1.57, shoulder_r_pitch: 1.4, elbow_r: 0.1}}
  - {time: 5.0, positions: {human_x: 0.2, human_y: 1.4, human_yaw: -1.57, shoulder_r_pitch: 0.2, elbow_r: 0.0}}
# Each camera on a corner post, 2 m up, looking at (0.1, 0, 0.6): the Rpy
# puts the optical axis (+z of S) there with the image's y axis downwards.
cameras:
- {name: kinect_left, parent_frame: world, X_PS: {translation: [1.9, 1.4, 2.0], rotation: !Rpy {deg: [-121.55, 0.0, 127.87]}}}
- {name: kinect_right, parent_frame: world, X_PS: {translation: [1.9, -1.4, 2.0], rotation: !Rpy {deg: [-121.55, 0.0, 52.13]}}}
lasers: []
self_filter:
  robot_model_instances: [iiwa]
  padding: 0.02
octree:
  box_min_B: [-1.3, -1.3, 0.0]
  box_max_B: [1.3, 1.3, 1.9]
  leaf_size: 0.09
  update_period: 0.0333333333
  invalid_rays: unobserved
  floor_clearance: 0.06
  sensors:
  - {name: kinect_left, kind: camera}
  - {name: kinect_right, kind: camera}
