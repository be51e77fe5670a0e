# A real Kinect frame in front of the close-range monitor: the shipped
# monitor with one Kinect on a tripod 2.6 m ahead of the robot, looking
# back at it, with the intrinsics of PCL's OpenNI frames (fx = fy = 525 px,
# principal point at the image centre). Import a frame and replay it:
#   closerange import ../shared/data/real/pcl_kinect/person.pcd --out out/person.mcap
#   closerange replay out/person --scenario real_kinect_replay \
#     --playback diagrams/scenarios/playback/pcl_kinect.yaml
# The bag has no joint states: the robot stands at its first keyframe.
# Run live, the same camera renders the simulated room instead; the
# log's true_distance is always the simulated scene's, not the real one's.
base: close_range_monitor
description: A real Kinect frame (closerange import) replayed in front of the monitor's robot
duration: 0.2  # [s] a single frame plays for this long
cameras:
# fov = 2 atan(320 / 525) x 2 atan(240 / 525): fx = fy = 525 px at 640x480.
- name: kinect
  fov_x_deg: 62.72660442790012
  fov_y_deg: 49.13434264120263
  min_range: 0.5
  parent_frame: world
  X_PS: {translation: [2.6, 0.0, 1.0], rotation: !Rpy {deg: [-90, 0, 90]}}
lasers: []
octree:
  # The frame's pose is assumed, not calibrated: no floor checks; the one
  # frame stands for the scene for the whole run, so it is not stale.
  floor_checks: false
  stale_margin: 0.25
  sensors:
  - {name: kinect, kind: camera}
