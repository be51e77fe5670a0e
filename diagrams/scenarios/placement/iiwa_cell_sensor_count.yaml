# How many cameras the iiwa cell (iiwa_close_range.yaml: a fixed iiwa 14,
# walls at x = -1.9 m and y = -2.0 m, corner posts at x = 1.9 m) needs for
# a given mean coverage of C(t): Kinect-like cameras on the two walls, on
# posts along the open side x = 1.9 m, and on the ceiling (2.6 m), up to 8,
# greedy only.
#   closerange place iiwa_close_range \
#     --mounts diagrams/scenarios/placement/iiwa_cell_sensor_count.yaml
# A camera looks along +z_S (R = Rz(yaw) Ry(pitch) Rx(roll)): roll in
# [-170, -100] deg looks 80-10 deg down; yaw 0 looks along +y, -90 along
# +x, 90 along -x. Roll 180 looks straight down.
mounts:
- name: wall_front  # the wall at x = -1.9 m, looking +x
  parent_frame: world
  position_min: [-1.85, -1.8, 1.4]
  position_max: [-1.85, 1.8, 2.5]
  rpy_min_deg: [-170, 0, -135]
  rpy_max_deg: [-100, 0, -45]
  kinds: [camera]
- name: wall_side  # the wall at y = -2.0 m, looking +y
  parent_frame: world
  position_min: [-1.8, -1.95, 1.4]
  position_max: [1.8, -1.95, 2.5]
  rpy_min_deg: [-170, 0, -45]
  rpy_max_deg: [-100, 0, 45]
  kinds: [camera]
- name: posts_open_side  # posts along x = 1.9 m, looking -x
  parent_frame: world
  position_min: [1.9, -1.8, 1.4]
  position_max: [1.9, 1.8, 2.5]
  rpy_min_deg: [-170, 0, 45]
  rpy_max_deg: [-100, 0, 135]
  kinds: [camera]
- name: ceiling  # 2.6 m up, looking down (roll 180 +- 40 deg)
  parent_frame: world
  position_min: [-1.5, -1.5, 2.6]
  position_max: [1.5, 1.5, 2.6]
  rpy_min_deg: [140, -40, -180]
  rpy_max_deg: [220, 40, 180]
  kinds: [camera]
sensors:
- {kind: camera, count: 8}
samples_per_mount: 30
instants: 5
objective: mean
obstacle_shadow: observed
refine_evals: 0
