# The OmniRob + LWR follows a scripted joint path while a person walks past
# it, stops beside it and reaches towards the arm, then walks on.
diagram: walkby_demo
description: OmniRob + LWR on a scripted joint path, a person walks past and reaches towards it
duration: 8.0
log_period: 0.02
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
    X_PC: {translation: [1.6, -0.9, 0.0]}
robot_instance: omnirob_lwr
human_instance: human
robot_motion:
  keyframes:
  - {time: 0.0, positions: {lwr_joint_2: 0.3, lwr_joint_4: -1.2, lwr_joint_6: 0.8}}
  - {time: 3.0, positions: {omnirob_x: 0.3, lwr_joint_1: 0.9, lwr_joint_2: 0.6, lwr_joint_4: -1.0}}
  - {time: 6.0, positions: {omnirob_x: 0.5, omnirob_yaw: 0.3, lwr_joint_1: -0.6, lwr_joint_2: 0.4, lwr_joint_4: -1.4}}
  - {time: 8.0, positions: {omnirob_x: 0.5, omnirob_yaw: 0.3, lwr_joint_1: 0.0}}
human_motion:
  keyframes:
  - {time: 0.0, positions: {human_x: -2.5, human_y: 1.3, human_yaw: 0.0}}
  - {time: 3.5, positions: {human_x: 0.6, human_y: 1.0, human_yaw: -0.6}}
  - {time: 4.5, positions: {human_x: 0.7, human_y: 1.0, human_yaw: -1.2, shoulder_r_pitch: -1.3, elbow_r: -0.3}}
  - {time: 5.5, positions: {human_x: 0.7, human_y: 1.0, human_yaw: -1.2, shoulder_r_pitch: -1.3, elbow_r: -0.3}}
  - {time: 6.5, positions: {human_x: 1.2, human_y: 1.1, human_yaw: 0.0, shoulder_r_pitch: 0.0, elbow_r: 0.0}}
  - {time: 8.0, positions: {human_x: 3.0, human_y: 1.3, human_yaw: 0.0}}
