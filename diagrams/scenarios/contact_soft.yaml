# Seed §6.3, Experiment 1: the human pushes on link 6 (the wrist) for
# 0.74 s; the soft admittance moves the contact point along the estimated
# force, and it returns after the release (Figures 23-24). Plot times are
# relative to the contact start (push.t_start = 0.5 s).
diagram: contact_estimation
description: LWR IV, a hand pushes link 6 for 0.74 s; residual, force estimate, contact point, soft admittance
duration: 2.5
log_period: 0.005
directives:
- add_model: {name: lwr, file: package://closerange_models/kuka_lwr4/kuka_lwr4.sdf}
- add_weld: {parent: world, child: lwr::lwr_link_0}
- add_model: {name: floor, file: package://closerange_models/props/floor.sdf}
- add_weld: {parent: world, child: floor::floor}
robot_instance: lwr
time_step: 0.005
plant: {time_step: 0.001}   # Drake's MultibodyPlantConfig otherwise
q0: [1.0, -0.6, 0.0, 1.3, 0.0, -0.8, 0.0]
push:
  body: lwr_link_6
  geometry: wrist          # the wrist sphere (r = 5.8 cm)
  azimuth_deg: 90.0        # the hand on the camera side of the wrist
  force_W: [12.6, -8.1, 0.0]   # 15 N horizontal, away from the camera
  t_start: 0.5
  t_end: 1.24
observer: {period: 0.001, gain: 50.0, residual_threshold: 5.0}
admittance: {mass: 2.0, damping: 40.0, stiffness: 100.0}
locator:
  # p_h is the hand's centre, a hand radius (4.5 cm) off the surface, biased
  # towards the camera by the self-filter's margin (it removes the hand's back).
  max_contact_distance: 0.10
  # Hands are searched above the floor.
  search_region_min_W: [-1.5, -1.5, 0.05]
  search_region_max_W: [1.5, 1.5, 2.0]
