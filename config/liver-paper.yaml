# The paper's organ-scale case (section "Towards simulation based assessment of liver
# regrowth"): the built-in liver (2.40 L), three trees with the flows and pressure drops of
# the paper's Table "Parameters for synthetic tree generation of the full liver example",
# segments II + III resected, 300 h of regrowth; larger than config/liver.yaml (mesh_size 4,
# 128,000 terminals per tree; the paper: 870,626 tetrahedra, 890,782 terminals). Run with
#   .venv/bin/snakemake --profile workflow/profiles/default --configfile config/liver-paper.yaml
study:
  name: liver-paper
  sweep: {}

domain:
  kind: liver
  liver_scale: 1.0
  mesh_size: 4.0      # mm

trees:
  seed: 1
  eta: 3.6e-6         # kg mm^-1 s^-1
  m_b: 0.6            # kg mm^-1 s^-3
  networks:           # roots: null = the organ's hilum and hepatic-vein outlet
    # artery and portal terminals meet the microcirculation at one pressure, 0.1 kPa
    # (p_root - dp equal), so both supply the one lumped supply compartment with one p_micro
    hepatic_artery: {kind: supply, terminals: 128000, flow: 4000.0,  root_pressure: 1.276, pressure_drop: 1.176}
    portal_vein:    {kind: supply, terminals: 128000, flow: 16000.0, root_pressure: 0.317, pressure_drop: 0.217}
    hepatic_vein:   {kind: drain,  terminals: 128000, flow: 20000.0, root_pressure: 0.0,   pressure_drop: 0.045}

resection:            # segments II + III: the left lateral section beyond the umbilical fissure
  plane: {point: [11.099, 0.0, 0.0], normal: [1.0, 0.0, 0.0]}   # x = UMBILICAL_X * SIZE (mesh/liver.py)
  # keep the healthy cells (a staircase cut, 4 mm steps): a cell is still nearly as large as the
  # AV (see config/liver.yaml and docs/design.md)
  remesh: false
  inflow_factor: 1.0  # a liver cut leaves the total inflow unchanged
  vessel_response: vasodilation

homogenization:
  av_radius: 5.0      # mm
  # the paper's 0.2 mm at its 890,782 terminals per tree, scaled like the vessel radii at a given
  # flow (Murray: r ~ N^(-1/3) for N terminals): 0.2 (890782 / 128000)^(1/3). The same lowest
  # generations are homogenized (those carrying at most the same number of terminals)
  r_thresh: 0.382     # mm

perfusion:
  degree: 2

growth:
  E: 5.0              # kg mm^-1 s^-2
  nu: 0.35
  alpha: 5.0e-3       # kg mm^-1 s^-2
  k_plus: 0.01        # 1/h
  m_plus: 1.0
  theta_plus: 2.0
  dt_h: 15.0          # h
  t_end_h: 300.0      # h
  output_times_h: [0.0, 45.0, 150.0, 300.0]
