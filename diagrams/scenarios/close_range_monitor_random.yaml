# The close-range monitor over randomized scenes, for
# `closerange validate close_range_monitor_random --samples N --out DIR`
# (docs/validation.md). Each sample (seed) draws: where the person stops
# beside the robot, where they come from and how fast (up to 1.6 m/s, ISO
# 13855's walking speed; linear keyframes: the speed is exact), their
# heading, reach and posture; the arm's start state and task motion; the
# poses of the room's props; objects added in the robot's shadow (beside
# the platform, above the laser plane at 0.15 m), hanging above the laser
# plane, and on the floor; the sensors' noise seeds; in 40 % of the samples
# one sensor fault (issue #15: freeze, blind, nan pose, drop or delay of one
# camera or laser from 0.6-1.4 s on). The ground-truth audit compares O(t)
# with the rendered label images every 0.25 s.
# `closerange run close_range_monitor_random --seed N` replays sample N.
base: close_range_monitor
description: Close-range monitor over randomized scenes (person, arm motion, props, shadow objects, noise) for closerange validate
export_bt: none
audit: {period: 0.25, resolution_scale: 0.5}
# Rows at the fusion period: the fault detection delays are exact.
log_period: 0.03333333333333333
human_motion:
  interpolation: linear
  keyframes:  # placeholders: every value below is drawn by randomize
  - {time: 0.0, positions: {human_x: -1.6, human_y: 1.9, human_yaw: 0.0}}
  - {time: 0.2, positions: {human_x: -1.6, human_y: 1.9, human_yaw: 0.0}}
  - {time: 1.5, positions: {human_x: 0.5, human_y: 1.0, human_yaw: 0.0, shoulder_r_pitch: 0.0, elbow_r: 0.0, shoulder_l_pitch: 0.0, waist_pitch: 0.0}}
  - {time: 2.5, positions: {shoulder_r_pitch: 1.3, elbow_r: 0.2, shoulder_l_pitch: 0.3, waist_pitch: 0.2}}
  - {time: 8.0, positions: {shoulder_r_pitch: 1.3}}
faults:  # a placeholder: drawn by randomize (start 1000 s: no fault)
- {target: kinect_left, kind: freeze, start: 1000.0, latency: 0.2}
robot_motion:
  keyframes:  # placeholders: drawn by randomize
  - {time: 0.0, positions: {omnirob_x: 0.0, lwr_joint_1: 0.0, lwr_joint_2: 0.6, lwr_joint_4: -1.2, lwr_joint_6: 0.6}}
  - {time: 2.0, positions: {omnirob_x: 0.15, lwr_joint_1: 0.6, lwr_joint_2: 0.8, lwr_joint_4: -1.0, lwr_joint_6: 0.6}}
  - {time: 4.0, positions: {omnirob_x: 0.25, lwr_joint_1: 0.9, lwr_joint_2: 0.7, lwr_joint_4: -1.3, lwr_joint_6: 0.9}}
randomize:
  variables:
    # Where the person stops: around the platform (centre x 0.15 m, half
    # sizes 0.6 x 0.3 m), 0.25-0.65 m beyond its sides.
    stop_angle: {uniform: [-3.14159, 3.14159]}        # [rad]
    stop_gap: {uniform: [0.25, 0.65]}                 # [m]
    stop_x: {expr: "0.15 + (0.6 + stop_gap) * cos(stop_angle)"}
    stop_y: {expr: "(0.3 + stop_gap) * sin(stop_angle)"}
    # Where they come from: 0.3-1.5 m away, within 50 deg of straight out,
    # inside the room (walls at x -2.6 / 2.75, y +-2.45).
    walk_length: {uniform: [0.3, 1.5]}                # [m]
    walk_angle: {expr: "stop_angle + radians(uniform(-50, 50))"}
    start_x: {expr: "clip(stop_x + walk_length * cos(walk_angle), -2.3, 2.45)"}
    start_y: {expr: "clip(stop_y + walk_length * sin(walk_angle), -2.15, 2.15)"}
    speed: {uniform: [0.3, 1.6]}                      # [m/s]
    t_start: {uniform: [0.05, 0.4]}                   # [s] starts walking
    t_stop: {expr: "t_start + max(hypot(stop_x - start_x, stop_y - start_y) / speed, 0.05)"}
    t_reached: {expr: "t_stop + uniform(0.3, 1.0)"}   # [s] the reach takes
    # Heading: towards the platform centre, +-0.35 rad.
    facing: {expr: "atan2(-stop_y, 0.15 - stop_x) + uniform(-0.35, 0.35)"}
    heading_walk: {expr: "atan2(stop_y - start_y, stop_x - start_x)"}
    # Props: the table with its box, the crate and the column move together
    # by a few cm (the room stays the same).
    table_dx: {normal: [0.0, 0.08], bounds: [-0.2, 0.2]}
    table_dy: {normal: [0.0, 0.08], bounds: [-0.2, 0.2]}
    # The arm's start state and task motion.
    omnirob_end: {uniform: [0.0, 0.3]}                # [m] platform travel
  fields:
    human_motion.keyframes[0].positions.human_x: {expr: start_x}
    human_motion.keyframes[0].positions.human_y: {expr: start_y}
    human_motion.keyframes[0].positions.human_yaw: {expr: heading_walk}
    human_motion.keyframes[1].time: {expr: t_start}
    human_motion.keyframes[1].positions.human_x: {expr: start_x}
    human_motion.keyframes[1].positions.human_y: {expr: start_y}
    human_motion.keyframes[1].positions.human_yaw: {expr: heading_walk}
    human_motion.keyframes[2].time: {expr: t_stop}
    human_motion.keyframes[2].positions.human_x: {expr: stop_x}
    human_motion.keyframes[2].positions.human_y: {expr: stop_y}
    human_motion.keyframes[2].positions.human_yaw: {expr: facing}
    human_motion.keyframes[3].time: {expr: t_reached}
    human_motion.keyframes[3].positions.shoulder_r_pitch: {uniform: [0.2, 1.6]}
    human_motion.keyframes[3].positions.elbow_r: {uniform: [0.0, 1.2]}
    human_motion.keyframes[3].positions.shoulder_l_pitch: {uniform: [0.0, 1.0]}
    human_motion.keyframes[3].positions.waist_pitch: {uniform: [0.0, 0.4]}
    human_motion.keyframes[4].time: {expr: "t_reached + 5.0"}
    human_motion.keyframes[4].positions.shoulder_r_pitch: {uniform: [0.2, 1.6]}
    robot_motion.keyframes[0].positions.lwr_joint_1: {uniform: [-0.6, 0.9]}
    robot_motion.keyframes[0].positions.lwr_joint_2: {uniform: [0.3, 0.9]}
    robot_motion.keyframes[0].positions.lwr_joint_4: {uniform: [-1.5, -0.8]}
    robot_motion.keyframes[0].positions.lwr_joint_6: {uniform: [0.2, 1.0]}
    robot_motion.keyframes[1].time: {uniform: [1.5, 2.5]}
    robot_motion.keyframes[1].positions.omnirob_x: {expr: "omnirob_end / 2"}
    robot_motion.keyframes[1].positions.lwr_joint_1: {uniform: [-0.6, 0.9]}
    robot_motion.keyframes[1].positions.lwr_joint_2: {uniform: [0.3, 0.9]}
    robot_motion.keyframes[1].positions.lwr_joint_4: {uniform: [-1.5, -0.8]}
    robot_motion.keyframes[1].positions.lwr_joint_6: {uniform: [0.2, 1.0]}
    robot_motion.keyframes[2].positions.omnirob_x: {expr: omnirob_end}
    robot_motion.keyframes[2].positions.lwr_joint_1: {uniform: [-0.6, 0.9]}
    robot_motion.keyframes[2].positions.lwr_joint_2: {uniform: [0.3, 0.9]}
    robot_motion.keyframes[2].positions.lwr_joint_4: {uniform: [-1.5, -0.8]}
    robot_motion.keyframes[2].positions.lwr_joint_6: {uniform: [0.2, 1.0]}
    directives[add_weld.child=table::table].add_weld.X_PC.translation[0]: {expr: "1.55 + table_dx"}
    directives[add_weld.child=table::table].add_weld.X_PC.translation[1]: {expr: "-1.05 + table_dy"}
    directives[add_weld.child=box::box].add_weld.X_PC.translation[0]: {expr: "1.35 + table_dx"}
    directives[add_weld.child=box::box].add_weld.X_PC.translation[1]: {expr: "-0.85 + table_dy"}
    directives[add_weld.child=crate::crate].add_weld.X_PC.translation[0]: {normal: [1.45, 0.08], bounds: [1.25, 1.65]}
    directives[add_weld.child=column::column].add_weld.X_PC.translation[1]: {normal: [-1.25, 0.08], bounds: [-1.45, -1.05]}
    cameras[*].noise.seed: {integers: [0, 2147483646]}
    lasers[*].seed: {integers: [0, 2147483646]}
    # One sensor fault in 40 % of the samples, to the end of the run (a
    # delay delivers frames 0.2 s old: several periods of either sensor).
    faults[0].target: {choice: [kinect_left, kinect_right, laser_front, laser_rear]}
    faults[0].kind: {choice: [freeze, blind, nan, drop, delay]}
    faults[0].start: {expr: "uniform(0.6, 1.4) if uniform(0, 1) < 0.4 else 1000.0"}
  objects:
  # Beside the platform, above the laser plane, below the masts' view
  # (issue #15's box in the robot's shadow), in a third of the samples.
  # Sizes up to 0.16 m and y beyond 0.42 m keep it clear of the platform
  # (half width 0.3 m) at any yaw.
  - name: shadow_object
    count: {choice: [0, 0, 1]}
    shapes: [box, cylinder]
    size: [{uniform: [0.06, 0.16]}, {uniform: [0.06, 0.16]}, {uniform: [0.06, 0.15]}]
    position: [{uniform: [-0.5, 0.7]}, {expr: "choice(-1, 1) * uniform(0.42, 0.55)"}, {uniform: [0.2, 0.32]}]
    yaw_deg: {uniform: [0, 90]}
    add_to: [ground_truth_obstacles]
  # Hanging above the laser plane (a shelf board, a lamp) 1.2-1.6 m from
  # the arm's base (beyond its 1.18 m reach: the arm never passes through
  # it).
  - name: hanging_object
    count: {choice: [0, 1]}
    variables:
      r: {uniform: [1.2, 1.6]}
      a: {uniform: [-3.14159, 3.14159]}
    shapes: [box, sphere]
    size: [{uniform: [0.08, 0.3]}, {uniform: [0.08, 0.3]}, {uniform: [0.04, 0.12]}]
    position: [{expr: "0.35 + r * cos(a)"}, {expr: "r * sin(a)"}, {uniform: [0.3, 1.3]}]
    yaw_deg: {uniform: [0, 90]}
    add_to: [ground_truth_obstacles]
  # On the floor, where the lasers see them, 1.15-1.7 m from the middle of
  # the platform's travel (its corners come 0.81 m out; the objects reach
  # up to 0.3 m from their centres).
  - name: floor_object
    count: {integers: [0, 2]}
    variables:
      r: {uniform: [1.15, 1.7]}
      a: {uniform: [-3.14159, 3.14159]}
    shapes: [box, cylinder]
    size: [{uniform: [0.1, 0.3]}, {uniform: [0.1, 0.3]}, {uniform: [0.2, 0.8]}]
    position: [{expr: "0.15 + r * cos(a)"}, {expr: "r * sin(a)"}, {value: 0.0}]
    yaw_deg: {uniform: [0, 90]}
    add_to: [ground_truth_obstacles]
