# Seed §6.3's Experiment 1 on a robot no one here wrote: Drake's KUKA iiwa
# 14 (package://drake_models; rotor inertia and joint damping included). A
# hand pushes link 4 for 1 s; the residual detects it, the residual and the
# contact Jacobian give the force, and the soft admittance moves the
# contact point along it and back. Offline, point drake_models at
# a local copy: CLOSERANGE_DRAKE_MODELS=../shared/data/drake_models (make
# demo and make test set it when that folder exists).
diagram: contact_estimation
description: KUKA iiwa 14 (drake_models), a hand pushes link 4 for 1 s; residual, force, contact point, soft admittance
duration: 2.5
log_period: 0.005
directives:
- add_model:
    name: iiwa
    file: package://drake_models/iiwa_description/urdf/iiwa14_primitive_collision.urdf
- add_weld: {parent: world, child: iiwa::base}
- add_model: {name: floor, file: package://closerange_models/props/floor.sdf}
- add_weld: {parent: world, child: floor::floor}
robot_instance: iiwa
plant: {time_step: 0.001}   # Drake's MultibodyPlantConfig otherwise
time_step: 0.005
q0: [0.0, 0.7, 0.6, -1.3, 0.0, 0.9, 0.0]
push:
  body: iiwa_link_4
  axial: -0.05             # along the cylinder's axis from its centre [m]
  azimuth_deg: 270.0       # the side facing the camera
  force_W: [9.0, -16.0, -7.0]   # 20 N into the link (cond(J_c) ~ 5)
  t_start: 0.5
  t_end: 1.5
observer: {period: 0.001, gain: 50.0, residual_threshold: 5.0}
admittance: {mass: 2.0, damping: 40.0, stiffness: 100.0}
# The contact point is the true one (an oracle locator). With the camera
# (use_camera: true: the self-filter and the contact locator on the iiwa's
# glTF visuals and OBJ meshes) the run works, but the located point is
# 51 mm from the true one (median over the push; 62 mm at most) where the
# LWR scenarios give 4-7 mm: not yet good enough to be the default.
use_camera: false
self_filter: {robot_model_instances: [iiwa]}
locator:
  max_contact_distance: 0.10
  search_region_min_W: [-1.5, -1.5, 0.05]
  search_region_max_W: [1.5, 1.5, 2.0]
