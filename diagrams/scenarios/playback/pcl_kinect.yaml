# Playback of a bag written by `closerange import` (its default topic) into
# the camera `kinect` of real_kinect_replay; no joint states in the bag.
sensors:
- name: kinect
  kind: camera
  topic: /camera/depth/image
  camera_info_topic: /camera/depth/image/camera_info
joint_state_topic: ""
