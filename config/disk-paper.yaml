# The paper's 2D benchmark (section "Prototypical model problem in 2D" and the growth example):
# disk r = 10 mm, ~46,000 quadratic triangles, full-size trees (21,991 supplying / 21,929 draining
# terminals), AV 1 mm, r_thresh 0.1 mm, K_micro = 1/180, E = 5, nu = 0.35, alpha = 5e-3, u0 = 1 mm,
# k+ = 0.01 /h, m+ = 1, theta+ = 2; the flow through the supplying tree doubled, 300 h.
#   .venv/bin/snakemake --cores 2 --configfile config/disk-paper.yaml     (or benchmarks/disk.py)
study:
  name: disk-paper
  sweep:              # one value each (benchmarks/disk.py reads the grow-k_plus~0.01 run)
    homogenization.av_radius: [1.0]
    growth.k_plus: [0.01]

domain:
  kind: disk
  radius: 10.0
  mesh_size: 0.125

trees:
  seed: 1
  eta: 3.6e-6
  m_b: 0.6
  networks:
    supply: {kind: supply, terminals: 21991, root_pressure: 0.4, pressure_drop: 0.2, flow: 80.0}
    drain:  {kind: drain,  terminals: 21929, root_pressure: 0.0, pressure_drop: 0.2, flow: 80.0}

resection:
  plane: null
  inflow_factor: 2.0
  vessel_response: source_only     # healthy coefficients, doubled source (the paper's perturbation)

homogenization:
  av_radius: 1.0
  r_thresh: 0.1

perfusion:
  K_micro: 0.005555555555555556
  degree: 2
  solver: auto

growth:
  E: 5.0
  nu: 0.35
  alpha: 5.0e-3
  u0: 1.0
  k_plus: 0.01
  m_plus: 1.0
  theta_plus: 2.0
  dt_h: 2.0
  t_end_h: 300.0
  output_times_h: [0.0, 45.0, 150.0, 300.0]
