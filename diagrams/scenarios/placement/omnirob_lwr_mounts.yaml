# Candidate sensor mounts on the OmniRob + LWR (frames of
# models/omnirob_lwr/omnirob_lwr.sdf, in omnirob_base: x forward, z up; the
# deck is 0.6 m high). The seed's set to place: 2 Kinect-like cameras and
# 2 laser scanners, all on the robot.
#   closerange place close_range_monitor \
#     --mounts diagrams/scenarios/placement/omnirob_lwr_mounts.yaml
# A camera looks along +z_S (Drake's RollPitchYaw, R = Rz(yaw) Ry(pitch)
# Rx(roll)): with roll in [-170, -100] deg and yaw -90 deg it looks
# forward (+x) and 80-10 deg down; other yaws turn it about z.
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
# Lasers at the platform's corners, 0.15 m above the floor, scanning the
# horizontal plane (the seed's laser plane); yaw about the corner diagonal.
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
- {kind: camera, count: 2}
- {kind: laser, count: 2, laser: {max_range: 10.0}}
samples_per_mount: 40
instants: 5
objective: mean
obstacle_shadow: observed
refine_evals: 40
