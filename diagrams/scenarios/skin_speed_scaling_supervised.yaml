# The IRB 140 skin experiment (skin_speed_scaling) with the safety
# supervisor as its speed policy: the same path, hand and skin; the
# supervisor's speed scale is the rate of the path's time (at level 0's
# speed). supervisor.policy: skin_table reads the decoded skin level (the
# seed's Table 1 through the supervisor's interface); ssm_pfl
# (skin_speed_scaling_ssm) runs speed and separation monitoring on the true
# robot-hand distance instead.
base: skin_speed_scaling
description: IRB 140 skin experiment under the safety supervisor, seed Table 1 policy (skin_table)
speed_policy: supervisor
supervisor:
  policy: skin_table
