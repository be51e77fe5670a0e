# Seed §5.3, fourth case study: a cluttered scene, obstacles at the sides of
# the path (a crate, a column) and a horizontal beam above it: the planner
# corrects the motion in every direction and the arm ducks under the beam
# (Figures 19, 20). Case 3's task with the carry 10 cm lower, under the beam
# (lists replace case 3's whole).
base: nsb_case3
description: "youBot place task in a cluttered scene with a beam above the path (seed §5.3 case 4)"
# The off-line planned end-effector path [m, s].
ee_waypoints:
- {time: 0.0, position: [0.0, 0.0, 0.0]}   # replaced by the start pose
- {time: 8.0, position: [0.515, 0.0, 0.253]}
- {time: 14.0, position: [0.8, 0.0, 0.30]}
- {time: 26.0, position: [1.74, 0.0, 0.30]}
- {time: 32.0, position: [1.74, 0.0, 0.23]}
- {time: 36.0, position: [1.74, 0.0, 0.23]}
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
- add_model: {name: crate, file: package://closerange_models/props/crate.sdf}
- add_weld:
    parent: world
    child: crate::crate
    X_PC: {translation: [0.75, -0.62, 0.0]}
- add_model: {name: column, file: package://closerange_models/props/column.sdf}
- add_weld:
    parent: world
    child: column::column
    X_PC: {translation: [1.45, 0.5, 0.0]}
- add_model: {name: beam, file: package://closerange_models/props/beam.sdf}
- add_weld:
    parent: world
    child: beam::beam
    X_PC:
      translation: [1.15, 0.0, 0.0]
      rotation: !Rpy {deg: [0.0, 0.0, 90.0]}
