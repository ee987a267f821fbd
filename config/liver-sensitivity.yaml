# The sensitivity study the paper proposes (outlook: "size of representative averaging volume ..., number of
# compartments, separation criterion for macroscopic and microscopic vasculature") on config/liver.yaml's organ,
# cut and growth law, with the spread over tree realisations: homogenization.av_radius x homogenization.r_thresh
# x homogenization.compartments x trees.seed, 54 runs. r_thresh is the paper's 0.1 / 0.2 / 0.4 mm scaled to
# these trees like config/liver.yaml's 0.606 mm: x (890782 / 32000)^(1/3) = 3.03. lumped = the paper's supply /
# micro / drain, per_tree = hepatic artery, portal vein, micro, hepatic vein. Trees are built once per seed, the
# healthy branch and the cut once per seed, homogenization once per (seed, AV, r_thresh, compartments). Growth
# in steps of 30 h (20 steps of 15 h in config/liver.yaml) to keep the 54 growth jobs inside the time budget.
# Runs whose coefficients cannot carry the flow (too few vessels in an AV) stop with a clear error; run with
# --keep-going and report the finished runs with the missing ones named:
#   .venv/bin/snakemake --profile workflow/profiles/default --configfile config/liver-sensitivity.yaml --keep-going
#   .venv/bin/snakemake report_partial --profile workflow/profiles/default --configfile config/liver-sensitivity.yaml
#   .venv/bin/snakemake report_partial_html --profile workflow/profiles/default --configfile config/liver-sensitivity.yaml \
#       --report results/liver-sensitivity/report-partial.html
study:
  name: liver-sensitivity
  sweep:
    homogenization.av_radius: [2.5, 5.0, 10.0]      # mm
    homogenization.r_thresh: [0.303, 0.606, 1.212]   # mm
    homogenization.compartments: [lumped, per_tree]
    trees.seed: [1, 2, 3]

domain:
  kind: liver
  liver_scale: 1.0
  mesh_size: 7.0      # mm

trees:
  seed: 1
  eta: 3.6e-6         # kg mm^-1 s^-1
  m_b: 0.6            # kg mm^-1 s^-3
  networks:           # roots: null = the organ's hilum and hepatic-vein outlet
    # artery and portal terminals meet the microcirculation at one pressure, 0.1 kPa
    # (p_root - dp equal), so both supply the one lumped supply compartment with one p_micro
    hepatic_artery: {kind: supply, terminals: 32000, flow: 4000.0,  root_pressure: 1.276, pressure_drop: 1.176}
    portal_vein:    {kind: supply, terminals: 32000, flow: 16000.0, root_pressure: 0.317, pressure_drop: 0.217}
    hepatic_vein:   {kind: drain,  terminals: 32000, flow: 20000.0, root_pressure: 0.0,   pressure_drop: 0.045}

resection:            # segments II + III: the left lateral section beyond the umbilical fissure
  plane: {point: [11.099, 0.0, 0.0], normal: [1.0, 0.0, 0.0]}   # x = UMBILICAL_X * SIZE (mesh/liver.py)
  # keep the healthy cells (a staircase cut, 7 mm steps): at this mesh size a cell is as large as
  # the AV, so the coefficients vary from cell to cell and a remeshed remnant's cells, whose AVs sit
  # a few mm from the healthy ones, see q_equi of other AVs (22 % of the volume far from the cut would
  # start below q_equi). The remeshed cut (resection.remesh: true) needs cells well inside the AV.
  remesh: false
  inflow_factor: 1.0  # a liver cut leaves the total inflow unchanged
  vessel_response: vasodilation

homogenization:
  av_radius: 5.0      # mm
  # the paper's 0.2 mm at its 890,782 terminals per tree, scaled like the vessel radii at a given
  # flow (Murray: r ~ N^(-1/3) for N terminals): 0.2 (890782 / 32000)^(1/3). The same lowest
  # generations are homogenized (those carrying at most the same number of terminals); at 0.2 mm
  # with 32,000 terminals most hepatic-vein terminals would stay resolved (docs/design.md)
  r_thresh: 0.606     # mm

perfusion:
  degree: 2
  min_cells_per_rank: 25000   # every job serial: two jobs at a time use the 2 cores better than one on 2 ranks

growth:
  E: 5.0              # kg mm^-1 s^-2
  nu: 0.35
  alpha: 5.0e-3       # kg mm^-1 s^-2
  k_plus: 0.01        # 1/h
  m_plus: 1.0
  theta_plus: 2.0
  dt_h: 30.0          # h
  t_end_h: 300.0      # h
  output_times_h: [0.0, 150.0, 300.0]
