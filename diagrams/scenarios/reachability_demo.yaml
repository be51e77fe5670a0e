# The OmniRob + LWR follows a scripted joint path; its close range (the
# reachability grid over 0.5 s at 0.09 m, seed §3.2) is drawn coloured by the
# minimum time to reach each cell.
diagram: reachability_demo
description: OmniRob + LWR close range (reachability grid, 0.5 s horizon, 0.09 m) along a scripted path
duration: 6.0
log_period: 0.1
directives:
- add_model: {name: floor, file: package://closerange_models/props/floor.sdf}
- add_weld: {parent: world, child: floor::floor}
- add_model: {name: omnirob_lwr, file: package://closerange_models/omnirob_lwr/omnirob_lwr.sdf}
- add_weld: {parent: world, child: omnirob_lwr::omnirob_origin}
robot_instance: omnirob_lwr
robot_motion:
  keyframes:
  - {time: 0.0, positions: {lwr_joint_2: 0.3, lwr_joint_4: -1.2, lwr_joint_6: 0.8}}
  - {time: 2.0, positions: {omnirob_x: 0.3, lwr_joint_1: 0.9, lwr_joint_2: 0.6, lwr_joint_4: -1.0}}
  - {time: 4.0, positions: {omnirob_x: 0.5, omnirob_yaw: 0.3, lwr_joint_1: -0.6, lwr_joint_2: 0.4, lwr_joint_4: -1.4}}
  - {time: 6.0, positions: {omnirob_x: 0.5, omnirob_yaw: 0.3, lwr_joint_1: 0.0}}
reachability:
  time_horizon: 0.5
  resolution: 0.09
visualizer:
  period: 0.2
  style: cells
camera_position: [-2.5, -3.0, 2.5]
camera_target: [0.5, 0.0, 0.6]
