# Seed §5.3, second case study: an unexpected obstacle (a second box) between
# the robot and the target box, the flexible planner disabled (lambda = 0):
# the base runs into it (sigma rises sharply, Figure 16). The scene and the
# task are case 3's.
base: nsb_case3
description: "youBot place task, unexpected obstacle, planner disabled: contact (seed §5.3 case 2)"
controller:
  avoidance_enabled: false
