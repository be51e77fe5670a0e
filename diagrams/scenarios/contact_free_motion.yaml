# Free motion near the joint speed limits (each joint a sinusoid peaking at
# 90 % of its velocity limit) with every link's mass off by +-5 % in the
# observer's model and no contact: the residual must stay below the
# detection threshold (no false detection). No camera (nothing to locate).
# analysis/contact_false_detection.py runs it for several mass-error
# patterns and reports the smallest threshold that avoids false detection.
diagram: contact_estimation
description: LWR IV free motion near the speed limits, observer masses +-5 %, no contact; false-detection check
duration: 60.0
log_period: 0.005
directives:
- add_model: {name: lwr, file: package://closerange_models/kuka_lwr4/kuka_lwr4.sdf}
- add_weld: {parent: world, child: lwr::lwr_link_0}
robot_instance: lwr
time_step: 0.005
plant: {time_step: 0.001}   # Drake's MultibodyPlantConfig otherwise
q0: [0.0, -0.6, 0.0, 1.3, 0.0, -0.8, 0.0]
push:
  t_start: 1000.0   # never
  t_end: 1001.0
use_camera: false
free_motion:
  enabled: true
  speed_fraction: 0.9
  max_amplitude: 1.2   # [rad]
observer_mass_scale: [1.05, 0.95, 1.05, 0.95, 1.05, 0.95, 1.05]
observer: {period: 0.001, gain: 50.0, residual_threshold: 5.0}
