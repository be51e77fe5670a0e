# Seed §6.3, Experiment 2: the human pushes down (along -z) on link 3 for
# 4.65 s, sliding 9 cm along it; the stiff admittance balances the push
# (Figures 25-28). Joints 1-3 meet at the shoulder, so the force component
# along shoulder -> contact is unobservable; only joint 2 feels the push.
# The scene, observer and locator are Experiment 1's (contact_soft).
base: contact_soft
description: LWR IV, a hand pushes link 3 down for 4.65 s while sliding; stiff admittance
duration: 6.0
q0: [1.0, -1.2, 0.0, 1.2, 0.0, -0.6, 0.0]
push:
  body: lwr_link_3
  geometry: ""             # the link's capsule, not contact_soft's wrist
  axial: -0.05             # along the capsule axis from its centre [m]
  azimuth_deg: 180.0       # the top of the link
  slide_speed: 0.02        # [m/s]: 9.3 cm over the push
  force_W: [0.0, 0.0, -30.0]
  t_start: 0.5
  t_end: 5.15
  ramp_time: 0.1
admittance: {mass: 2.0, damping: 200.0, stiffness: 3000.0}
