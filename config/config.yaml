# The default study (`make study`): the 2D disk of the paper with small trees
# (2,000 terminals each), sweeping the averaging-volume radius and the growth speed.
# Every key, its default and its units: workflow/schemas/config.schema.yaml
# (`liverstudy config` prints the resolved configuration).
study:
  name: default
  sweep:
    homogenization.av_radius: [1.0, 2.0]   # mm
    growth.k_plus: [0.01, 0.02]            # 1/h

domain:
  kind: disk
  radius: 10.0        # mm
  mesh_size: 0.4      # mm

trees:
  seed: 1
  eta: 3.6e-6         # kg mm^-1 s^-1
  m_b: 0.6            # kg mm^-1 s^-3
  networks:
    supply: {kind: supply, terminals: 2000, root_pressure: 0.4, pressure_drop: 0.2, flow: 80.0}
    drain:  {kind: drain,  terminals: 2000, root_pressure: 0.0, pressure_drop: 0.2, flow: 80.0}

resection:
  plane: null         # no cut: the disk is perturbed by doubling the supplying inflow,
  inflow_factor: 2.0  # with trees and coefficients as they are (the paper: "the rest of the
  vessel_response: source_only   # setup remains identical"): only the source doubles

homogenization:
  av_radius: 1.0      # mm
  r_thresh: 0.1       # mm

perfusion:
  K_micro: 0.005555555555555556   # mm^3 s kg^-1 (1/180)
  degree: 2
  solver: auto

growth:
  E: 5.0              # kg mm^-1 s^-2
  nu: 0.35
  alpha: 5.0e-3       # kg mm^-1 s^-2
  u0: 1.0             # mm
  k_plus: 0.01        # 1/h
  m_plus: 1.0
  theta_plus: 2.0
  dt_h: 2.0           # h
  t_end_h: 300.0      # h
