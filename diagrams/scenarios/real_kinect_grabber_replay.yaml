# PCL's three grabber frames (a laptop and a box on the floor, 16-bit TIFF)
# in front of the close-range monitor: real_kinect_replay's tripod Kinect
# with the principal point their OpenNI .xml gives (cx = 320, cy = 240 px,
# half a pixel from the image centre), so the replay casts their own rays.
#   closerange import ../shared/data/real/pcl_kinect/grabber_sequences/*.tiff --out out/grabber.mcap
#   closerange replay out/grabber --scenario real_kinect_grabber_replay \
#     --playback diagrams/scenarios/playback/pcl_kinect.yaml
base: real_kinect_replay
description: PCL's three real Kinect grabber frames (closerange import) replayed in front of the monitor's robot
duration: 0.8  # [s] the frames are about 0.25 s apart
cameras:
# fov = 2 atan(320 / 525) x 2 atan(240 / 525): fx = fy = 525 px at 640x480.
- name: kinect
  fov_x_deg: 62.72660442790012
  fov_y_deg: 49.13434264120263
  principal_point_px: [320.0, 240.0]
  min_range: 0.5
  parent_frame: world
  X_PS: {translation: [2.6, 0.0, 1.0], rotation: !Rpy {deg: [-90, 0, 90]}}
