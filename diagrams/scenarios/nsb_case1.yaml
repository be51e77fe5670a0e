# Seed §5.3, first case study: the place task with only the box in the
# workspace. The box is itself an obstacle: the flexible planner keeps the
# base away from it and the arm stretches (Figure 14). Case 3 without its
# unexpected obstacle (the directives list replaces case 3's whole).
base: nsb_case3
description: "youBot place task, only the box (seed §5.3 case 1)"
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
