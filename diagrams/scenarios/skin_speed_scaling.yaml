# Seed §4.3 / Figure 11: the IRB 140 follows a closed TCP path at Table 1's
# speeds. A hand approaches the proximity/contact skin on its forearm and
# holds at one distance per safety level (the robot slows level by level),
# touches (stop), withdraws (resume once the minimum safety distance is
# measured), and later slaps onto the skin from afar at full speed.
diagram: skin_speed_scaling
description: IRB 140 with the proximity/contact skin; Gray-coded safety levels slow, stop and resume it (seed §4, Table 1)
duration: 18.0
log_period: 0.001
random_seed: 7
camera_position: [1.25, 0.85, 1.75]
camera_target: [0.25, -0.15, 1.2]
directives:
- add_model: {name: floor, file: package://closerange_models/props/floor.sdf}
- add_weld: {parent: world, child: floor::floor}
- add_model: {name: crate, file: package://closerange_models/props/crate.sdf}
- add_weld: {parent: world, child: crate::crate}
- add_model: {name: abb_irb140, file: package://closerange_models/abb_irb140/abb_irb140.sdf}
- add_weld:
    parent: world
    child: abb_irb140::irb_link_0
    X_PC: {translation: [0.0, 0.0, 0.5]}
- add_model: {name: human, file: package://closerange_models/human/human.sdf}
- add_weld: {parent: world, child: human::human_origin}
robot_instance: abb_irb140
human_instance: human
# The TCP (10 cm beyond the flange) circles about the wrist: joints 4 and 5
# move, joints 1-3 stay at 0, so the forearm (and the skin) stays put.
path:
  tcp_frame: irb_link_6
  p_FoTcp_F: [0.0, 0.0, 0.10]
  waypoints:
  - [0, 0, 0, 0.0000, 0.8500, 0]
  - [0, 0, 0, 0.4243, 0.7475, 0]
  - [0, 0, 0, 0.6000, 0.5000, 0]
  - [0, 0, 0, 0.4243, 0.2525, 0]
  - [0, 0, 0, 0.0000, 0.1500, 0]
  - [0, 0, 0, -0.4243, 0.2525, 0]
  - [0, 0, 0, -0.6000, 0.5000, 0]
  - [0, 0, 0, -0.4243, 0.7475, 0]
skin:
  # 5 proximity points (10 elements): elements 2 and 3 of modules 0, 1, 2,
  # 5, 6 (module 0 faces up); the other 39 elements measure force.
  proximity_pairs: [[2, 3], [9, 10], [16, 17], [37, 38], [44, 45]]
  noise_std: 0.002
bus:
  num_modules: 7
levels:
  level_thresholds: [0.10, 0.156, 0.278, 0.517, 1.11, 3.9]
  threshold_hysteresis: 0.05
lines:
  code: gray
  line_delays: [0.0, 0.002, 0.004]
scaler:
  level_speeds_mm_s: [400, 320, 260, 200, 140, 80, 10, 0]
  max_acceleration: 1.0
  max_jerk: 10.0
  stop_max_acceleration: 2.5
  stop_max_jerk: 50.0
  resume_level: 5
  resume_hold_time: 0.3
# The human stands on the robot's right (-y), facing -x, the right arm
# abducted so that the hand is above the forearm, palm down. The shoulder
# roll is solved for each keyframe's hand–skin distance [m] (negative:
# pressing in): lowering the arm brings the palm down onto the skin.
hand:
  pose: {human_x: 0.29, human_y: -0.84, human_yaw: 3.14159265}
  approach_joint: shoulder_r_roll
  approach_range: [1.95, 1.30]
  hand_body: hand_r
  skin_geometry: skin_support
  keyframes:
  - {time: 0.0, distance: 0.30}
  - {time: 1.5, distance: 0.30}
  - {time: 2.3, distance: 0.045}   # level 1
  - {time: 3.3, distance: 0.045}
  - {time: 3.5, distance: 0.035}   # level 2
  - {time: 4.5, distance: 0.035}
  - {time: 4.7, distance: 0.026}   # level 3
  - {time: 5.7, distance: 0.026}
  - {time: 5.9, distance: 0.0185}  # level 4
  - {time: 6.9, distance: 0.0185}
  - {time: 7.1, distance: 0.0115}  # level 5
  - {time: 8.1, distance: 0.0115}
  - {time: 8.3, distance: 0.005}   # level 6
  - {time: 9.3, distance: 0.005}
  - {time: 9.6, distance: -0.004}  # touch: stop
  - {time: 10.6, distance: -0.004}
  - {time: 10.9, distance: 0.020}  # withdraw: resume after 0.3 s at level <= 5
  - {time: 12.0, distance: 0.30}
  - {time: 14.0, distance: 0.30}
  - {time: 14.25, distance: -0.004} # a quick slap onto the skin at full speed
  - {time: 15.0, distance: -0.004}
  - {time: 15.5, distance: 0.30}
  - {time: 18.0, distance: 0.30}
