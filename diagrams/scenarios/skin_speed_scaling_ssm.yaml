# The IRB 140 skin experiment under the safety supervisor's ISO/TS 15066
# policy (speed and separation monitoring, power and force limiting) on the
# true robot-hand distance (an ideal separation monitor: the cell has no
# 3-D sensing); the skin's contact flag is the contact detector.
base: skin_speed_scaling_supervised
description: IRB 140 skin experiment under the safety supervisor, ISO/TS 15066 SSM/PFL policy (ideal separation monitor)
supervisor:
  policy: ssm_pfl
