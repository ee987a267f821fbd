# config/liver-sensitivity.yaml at 256,000 terminals per tree, where an AV of 2.5 mm holds enough vessels
# (at 32,000 all 18 AV 2.5 mm runs stop on impossible pressures). r_thresh is the paper's 0.1 / 0.2 / 0.4 mm
# scaled to these trees by the same rule: x (890782 / 256000)^(1/3) = 1.515. Measured (2 cores, Debian 12):
# trees 10 min per seed (4.6 GB); seed 1's nine lumped runs (AV x r_thresh) all regrow to 300 h, 105.1-106.9 %;
# per_tree at AV 2.5 mm only r_thresh 0.1515 mm does (0.303 and 0.606 mm stop: p_hepatic_artery 6.8 and 31 kPa).
# Seed 1's 90 jobs after its trees and cut took 21 min (homogenize 14-54 s, perfuse 7-21 s, grow 44-93 s).
# The whole 54-run grid is estimated at about 1 h 35 min with the sparser AV-sum bins (homogenize at
# AV 2.5 mm 18 -> 7 s; not run in full; `--set-threads trees=1` lets two seeds' trees share the 2 cores,
# about 1 h 25 min). Seeds 2 and 3's trees build in 14 and 13 min side by side on one thread each (126 and
# 121 repair rounds of 150, f3149ac; seed 3's repair had diverged before; README). It writes no remodelled
# trees (seed 1's nine runs wrote 7.5 GB of them):
#   .venv/bin/snakemake --profile workflow/profiles/default --configfile config/liver-sensitivity-256k.yaml --keep-going
study:
  name: liver-sensitivity-256k
  sweep:
    homogenization.av_radius: [2.5, 5.0, 10.0]      # mm
    homogenization.r_thresh: [0.1515, 0.303, 0.606]  # mm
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
    hepatic_artery: {kind: supply, terminals: 256000, flow: 4000.0,  root_pressure: 1.276, pressure_drop: 1.176}
    portal_vein:    {kind: supply, terminals: 256000, flow: 16000.0, root_pressure: 0.317, pressure_drop: 0.217}
    hepatic_vein:   {kind: drain,  terminals: 256000, flow: 20000.0, root_pressure: 0.0,   pressure_drop: 0.045}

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
  r_thresh: 0.303     # mm: the paper's 0.2 mm x (890782 / 256000)^(1/3)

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
  remodelled_trees_h: []   # 350 MB per time and run at this size: 54 runs x 3 times would fill 57 GB
