# The supervised cell over randomized visits, for
# `closerange validate supervised_cell_random --samples N --out DIR`
# (docs/validation.md, docs/supervisor.md). Each sample (seed) draws: where
# the person stands in front of the arm (all around its front half, 1.0-1.3
# m from the arm's base), where they come from and how fast (up to 1.6 m/s,
# ISO 13855's walking speed; the visit's keyframes are linear, so the speed
# is exact), when they enter, which arm reaches, the reach target (a point
# of the wrist's sweep, so the hand meets the arm's path), how fast the
# hand moves and how long it holds; the arm's pick and place poses and the
# cycle's pace; the sensors' noise seeds. Every sample is judged against
# the simulation's ground truth (closerange.analysis.supervision_judge):
# separation below S_p while faster than the PFL limit, true contact force
# over the region's limit, a stop held after the person left.
# `closerange run supervised_cell_random --seed N` replays sample N.
base: supervised_cell
description: Supervised cell over randomized visits (person's path, speed, reach; the arm's task; noise) for closerange validate
duration: 8.0
randomize:
  variables:
    # Where the person stands: 1.0-1.3 m from the arm's base (x 0.35 m on
    # the platform's axis), within 50 deg of straight ahead (+x): clear of
    # the platform (half sizes 0.6 x 0.3 m) at any such angle.
    stand_angle: {uniform: [-0.87, 0.87]}             # [rad]
    stand_radius: {uniform: [1.0, 1.3]}               # [m]
    stand_x: {expr: "0.35 + stand_radius * cos(stand_angle)"}
    stand_y: {expr: "stand_radius * sin(stand_angle)"}
    # Where they come from (and go back to): 0.4-1.0 m farther out, within
    # 30 deg of the radial direction, inside the room (walls at x 2.75,
    # y -2.45 / 2.95). With enter_time and walk_speed below the person
    # stands by 3.5 s and has reached by about 4.5 s: a validation of a
    # few seconds per sample sees the approach and the reach.
    walk_length: {uniform: [0.4, 1.0]}                # [m]
    walk_angle: {expr: "stand_angle + radians(uniform(-30, 30))"}
    start_x: {expr: "clip(stand_x + walk_length * cos(walk_angle), -2.3, 2.45)"}
    start_y: {expr: "clip(stand_y + walk_length * sin(walk_angle), -2.15, 2.65)"}
    # The reach target: a point of the wrist's sweep (0.5-0.7 m from the
    # arm's axis, 0.85-1.1 m high: supervised_cell's task), 0-0.3 rad to
    # either side of the person's bearing. Out of the arm's reach, the hand
    # goes to the nearest point it can (visit_keyframes' inverse kinematics).
    target_angle: {expr: "stand_angle + uniform(-0.3, 0.3)"}
    target_radius: {uniform: [0.5, 0.7]}              # [m]
    # The task's pace: every keyframe time scaled (1: the shipped 5.6 s
    # cycle; 0.8 is faster).
    pace: {uniform: [0.8, 1.2]}
    # The pick (left) and place (right) poses.
    pick_j1: {uniform: [0.6, 1.0]}                    # [rad]
    place_j1: {uniform: [-1.0, -0.6]}                 # [rad]
    end_j2: {uniform: [-1.1, -0.85]}                  # [rad]
    end_j4: {uniform: [1.05, 1.35]}                   # [rad]
    mid_j2: {uniform: [-0.7, -0.5]}                   # [rad]
    mid_j4: {uniform: [1.4, 1.6]}                     # [rad]
  fields:
    person.start_xy[0]: {expr: start_x}
    person.start_xy[1]: {expr: start_y}
    person.stand_xy[0]: {expr: stand_x}
    person.stand_xy[1]: {expr: stand_y}
    person.leave_xy[0]: {expr: start_x}
    person.leave_xy[1]: {expr: start_y}
    # Facing the arm's base, +-0.2 rad.
    person.yaw: {expr: "stand_angle + pi + uniform(-0.2, 0.2)"}
    person.enter_time: {uniform: [0.2, 1.0]}          # [s]
    person.walk_speed: {uniform: [0.4, 1.6]}          # [m/s]
    person.arm: {choice: [right, left]}
    person.reach_target_W[0]: {expr: "0.35 + target_radius * cos(target_angle)"}
    person.reach_target_W[1]: {expr: "target_radius * sin(target_angle)"}
    person.reach_target_W[2]: {uniform: [0.85, 1.1]}  # [m]
    person.reach_speed: {uniform: [0.4, 1.0]}         # [m/s] the palm's
    person.hold_time: {uniform: [0.3, 2.0]}           # [s]
    robot_motion.keyframes[0].positions.lwr_joint_1: {expr: pick_j1}
    robot_motion.keyframes[0].positions.lwr_joint_2: {expr: end_j2}
    robot_motion.keyframes[0].positions.lwr_joint_4: {expr: end_j4}
    robot_motion.keyframes[1].time: {expr: "0.4 * pace"}
    robot_motion.keyframes[1].positions.lwr_joint_1: {expr: pick_j1}
    robot_motion.keyframes[1].positions.lwr_joint_2: {expr: end_j2}
    robot_motion.keyframes[1].positions.lwr_joint_4: {expr: end_j4}
    robot_motion.keyframes[2].time: {expr: "1.6 * pace"}
    robot_motion.keyframes[2].positions.lwr_joint_2: {expr: mid_j2}
    robot_motion.keyframes[2].positions.lwr_joint_4: {expr: mid_j4}
    robot_motion.keyframes[3].time: {expr: "2.8 * pace"}
    robot_motion.keyframes[3].positions.lwr_joint_1: {expr: place_j1}
    robot_motion.keyframes[3].positions.lwr_joint_2: {expr: end_j2}
    robot_motion.keyframes[3].positions.lwr_joint_4: {expr: end_j4}
    robot_motion.keyframes[4].time: {expr: "3.2 * pace"}
    robot_motion.keyframes[4].positions.lwr_joint_1: {expr: place_j1}
    robot_motion.keyframes[4].positions.lwr_joint_2: {expr: end_j2}
    robot_motion.keyframes[4].positions.lwr_joint_4: {expr: end_j4}
    robot_motion.keyframes[5].time: {expr: "4.4 * pace"}
    robot_motion.keyframes[5].positions.lwr_joint_2: {expr: mid_j2}
    robot_motion.keyframes[5].positions.lwr_joint_4: {expr: mid_j4}
    # The last keyframe is the first (the path loops).
    robot_motion.keyframes[6].time: {expr: "5.6 * pace"}
    robot_motion.keyframes[6].positions.lwr_joint_1: {expr: pick_j1}
    robot_motion.keyframes[6].positions.lwr_joint_2: {expr: end_j2}
    robot_motion.keyframes[6].positions.lwr_joint_4: {expr: end_j4}
    cameras[*].noise.seed: {integers: [0, 2147483646]}
    lasers[*].seed: {integers: [0, 2147483646]}
