# Seed §5.3, first case study: the place task with only the box in the
# workspace. The box is itself an obstacle: the flexible planner keeps the
# base away from it and the arm stretches (Figure 14).
diagram: nsb_place_task
description: "youBot place task, only the box (seed §5.3 case 1)"
duration: 36.0
log_period: 0.0033333333333333335
random_seed: 1
robot_instance: youbot
human_instance: human
initial_positions:
  arm_joint_2: -0.5
  arm_joint_3: -1.0
  arm_joint_4: -1.0
# The off-line planned end-effector path [m, s]: wait for the hand-over,
# lift, carry above the box, lower into it.
ee_waypoints:
- {time: 0.0, position: [0.0, 0.0, 0.0]}   # replaced by the start pose
- {time: 8.0, position: [0.515, 0.0, 0.253]}
- {time: 14.0, position: [0.8, 0.0, 0.40]}
- {time: 26.0, position: [1.74, 0.0, 0.36]}
- {time: 32.0, position: [1.74, 0.0, 0.23]}
- {time: 36.0, position: [1.74, 0.0, 0.23]}
# Open the gripper (0-2 s), close it on the object (6-8 s).
gripper_motion:
  interpolation: linear
  keyframes:
  - {time: 0.0, positions: {gripper_finger_left_joint: 0.0, gripper_finger_right_joint: 0.0}}
  - {time: 2.0, positions: {gripper_finger_left_joint: 0.0115, gripper_finger_right_joint: 0.0115}}
  - {time: 6.0, positions: {gripper_finger_left_joint: 0.0115, gripper_finger_right_joint: 0.0115}}
  - {time: 8.0, positions: {gripper_finger_left_joint: 0.004, gripper_finger_right_joint: 0.004}}
# The person stands at the robot's front left and hands the object over.
human_motion:
  interpolation: cubic
  keyframes:
  - {time: 0.0, positions: {human_x: 0.75, human_y: 0.75, human_yaw: -2.2}}
  - {time: 2.0, positions: {human_x: 0.75, human_y: 0.75, human_yaw: -2.2}}
  - {time: 4.5, positions: {human_x: 0.75, human_y: 0.75, human_yaw: -2.2, shoulder_r_pitch: -1.2}}
  - {time: 7.0, positions: {human_x: 0.75, human_y: 0.75, human_yaw: -2.2, shoulder_r_pitch: -1.2}}
  - {time: 9.5, positions: {human_x: 0.75, human_y: 0.75, human_yaw: -2.2}}
controller:
  joints: [base_x, base_y, base_yaw, arm_joint_1, arm_joint_2, arm_joint_3, arm_joint_4, arm_joint_5]
  model_instance: youbot
  task_frame: arm_link_5
  joint_weights: [0.2, 0.2, 0.2, 1.0, 1.0, 1.0, 1.0, 1.0]
  gamma_g: 2.0
  gamma_o: 2.0
  lambda_type: sigmoid
  activation_distance: 0.3
  sigmoid_slope: 40.0
  ramp_width: 0.1
  avoidance_enabled: true
# Springs: 28 cm on the base's 80 cm sensors, 12 cm on the arm's 30 cm ones.
buffer:
  rest_lengths: [0.28, 0.28, 0.28, 0.28, 0.12, 0.12, 0.12, 0.28, 0.28, 0.12]
ir:
  cone_half_angle_deg: 5.0
  adc_noise_std_counts: 1.0
  ignore_model_instances: [floor]
directives:
- add_model: {name: youbot, file: package://closerange_models/youbot/youbot.sdf}
- add_weld: {parent: world, child: youbot::youbot_origin}
- add_model: {name: human, file: package://closerange_models/human/human.sdf}
- add_weld: {parent: world, child: human::human_origin}
- add_model: {name: floor, file: package://closerange_models/props/floor.sdf}
- add_weld: {parent: world, child: floor::floor}
- add_model: {name: box, file: package://closerange_models/props/box.sdf}
- add_weld:
    parent: world
    child: box::box
    X_PC: {translation: [1.8, 0.0, 0.0]}
