# How many sensors the OmniRob + LWR needs for a given mean coverage of
# C(t): the mount regions of omnirob_lwr_mounts.yaml, with places for up to
# 16 cameras on the masts and along the deck's sides and a laser at each of
# the 4 platform corners, greedy only (the curve after each pick is the
# coverage with that many).
#   closerange place close_range_monitor \
#     --mounts diagrams/scenarios/placement/omnirob_lwr_sensor_count.yaml
mounts:
- name: mast_rear
  parent_frame: omnirob_lwr::omnirob_base
  position_min: [-0.58, -0.32, 1.1]
  position_max: [-0.46, 0.32, 2.2]
  rpy_min_deg: [-170, 0, -180]
  rpy_max_deg: [-100, 0, 180]
  kinds: [camera]
- name: mast_front
  parent_frame: omnirob_lwr::omnirob_base
  position_min: [0.46, -0.32, 1.1]
  position_max: [0.58, 0.32, 2.2]
  rpy_min_deg: [-170, 0, -180]
  rpy_max_deg: [-100, 0, 180]
  kinds: [camera]
# Cameras on the deck's long sides (0.65 m up, the deck is 0.6 m high),
# looking out from 80 deg down to 30 deg up, +-45 deg about the side's
# normal.
- name: deck_left
  parent_frame: omnirob_lwr::omnirob_base
  position_min: [-0.55, 0.33, 0.65]
  position_max: [0.55, 0.33, 0.65]
  rpy_min_deg: [-170, 0, -45]
  rpy_max_deg: [-60, 0, 45]
  kinds: [camera]
- name: deck_right
  parent_frame: omnirob_lwr::omnirob_base
  position_min: [-0.55, -0.33, 0.65]
  position_max: [0.55, -0.33, 0.65]
  rpy_min_deg: [-170, 0, 135]
  rpy_max_deg: [-60, 0, 225]
  kinds: [camera]
- name: corner_front_right
  parent_frame: omnirob_lwr::omnirob_base
  position_min: [0.614, -0.314, 0.15]
  position_max: [0.614, -0.314, 0.15]
  rpy_min_deg: [0, 0, -90]
  rpy_max_deg: [0, 0, 0]
  kinds: [laser]
- name: corner_front_left
  parent_frame: omnirob_lwr::omnirob_base
  position_min: [0.614, 0.314, 0.15]
  position_max: [0.614, 0.314, 0.15]
  rpy_min_deg: [0, 0, 0]
  rpy_max_deg: [0, 0, 90]
  kinds: [laser]
- name: corner_rear_left
  parent_frame: omnirob_lwr::omnirob_base
  position_min: [-0.614, 0.314, 0.15]
  position_max: [-0.614, 0.314, 0.15]
  rpy_min_deg: [0, 0, 90]
  rpy_max_deg: [0, 0, 180]
  kinds: [laser]
- name: corner_rear_right
  parent_frame: omnirob_lwr::omnirob_base
  position_min: [-0.614, -0.314, 0.15]
  position_max: [-0.614, -0.314, 0.15]
  rpy_min_deg: [0, 0, -180]
  rpy_max_deg: [0, 0, -90]
  kinds: [laser]
sensors:
- {kind: camera, count: 16}
- {kind: laser, count: 4, laser: {max_range: 10.0}}
samples_per_mount: 40
instants: 5
objective: mean
obstacle_shadow: observed
refine_evals: 0
