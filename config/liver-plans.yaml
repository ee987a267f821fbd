# A planning study on the built-in liver (issue: cut plans): the four built-in anatomical plans,
# a family of five left-lateral planes 10 mm apart, a territory plan of the portal vein and a
# tumour in segment III resected anatomically or by a plane, each regrown for 300 h. One mesh, one
# forest and one healthy perfusion serve all twelve plans. report.md ranks them by the volume at
# 300 h (report.rank_by) and names the plans that leave less than 25 % of the organ.
# config/liver.yaml's setup on a coarser organ with smaller trees (README, "A planning study", for the
# time and the ranking). At 12,000 terminals per tree the left hepatectomy's remnant held cells
# without a draining vessel in their AV and stopped at impossible pressures; at 24,000 it perfuses.
# With --keep-going a plan that fails does not stop the others; report_partial ranks those that finished
# and names the missing ones:
#   .venv/bin/snakemake --profile workflow/profiles/default --configfile config/liver-plans.yaml --keep-going
#   .venv/bin/snakemake report_partial --profile workflow/profiles/default --configfile config/liver-plans.yaml
study:
  name: liver-plans
  sweep:
    resection.plan:
      - left-lateral-sectionectomy     # Couinaud II + III (built-in)
      - left-hepatectomy               # II-IV
      - right-hepatectomy              # V-VIII
      - extended-right-hepatectomy     # IV-VIII
      - left-lateral-plane-20
      - left-lateral-plane-10
      - left-lateral-plane+0
      - left-lateral-plane+10
      - left-lateral-plane+20
      - portal-territories-2-3         # the portal vein's territories numbered II and III
      - tumour-iii-anatomical          # a 10 mm tumour in segment III, 10 mm margin: its territories
      - tumour-iii-plane               # ... or the least-tissue plane

domain:
  kind: liver
  liver_scale: 1.0
  mesh_size: 8.5      # mm

trees:
  seed: 1
  eta: 3.6e-6         # kg mm^-1 s^-1
  m_b: 0.6            # kg mm^-1 s^-3
  networks:           # config/liver.yaml's flows and pressures, 24,000 terminals per tree
    hepatic_artery: {kind: supply, terminals: 24000, flow: 4000.0,  root_pressure: 1.276, pressure_drop: 1.176}
    portal_vein:    {kind: supply, terminals: 24000, flow: 16000.0, root_pressure: 0.317, pressure_drop: 0.217}
    hepatic_vein:   {kind: drain,  terminals: 24000, flow: 20000.0, root_pressure: 0.0,   pressure_drop: 0.045}

resection:
  # the umbilical-fissure plane of config/liver.yaml (x = 11.1 mm, the left lateral section on +x),
  # moved along its normal: offset < 0 removes more of the left lobe, > 0 less
  plans:
    left-lateral-plane-20: {plane: {point: [11.099, 0.0, 0.0], normal: [1.0, 0.0, 0.0]}, offset: -20.0}
    left-lateral-plane-10: {plane: {point: [11.099, 0.0, 0.0], normal: [1.0, 0.0, 0.0]}, offset: -10.0}
    left-lateral-plane+0:  {plane: {point: [11.099, 0.0, 0.0], normal: [1.0, 0.0, 0.0]}, offset: 0.0}
    left-lateral-plane+10: {plane: {point: [11.099, 0.0, 0.0], normal: [1.0, 0.0, 0.0]}, offset: 10.0}
    left-lateral-plane+20: {plane: {point: [11.099, 0.0, 0.0], normal: [1.0, 0.0, 0.0]}, offset: 20.0}
    portal-territories-2-3: {territories: [2, 3]}
    tumour-iii-anatomical: {tumour: {center: [49.4, 37.8, 31.0], radius: 10.0, margin: 10.0, method: anatomical}}
    tumour-iii-plane:      {tumour: {center: [49.4, 37.8, 31.0], radius: 10.0, margin: 10.0, method: plane}}
  remesh: false       # staircase cuts: segment plans are cell sets, and the coarse cells are as large as the AV
  inflow_factor: 1.0
  vessel_response: vasodilation
  min_remnant_fraction: 0.25

homogenization:
  av_radius: 7.0      # mm
  r_thresh: 0.6670    # mm: 0.2 (890782 / 24000)^(1/3) = 0.667, as in config/liver.yaml

perfusion:
  degree: 2

growth:
  E: 5.0              # kg mm^-1 s^-2
  nu: 0.35
  alpha: 5.0e-3       # kg mm^-1 s^-2
  # the rigid modes' restraint: at 0.01 the mechanics Newton of left-lateral-plane+0 stalled at t = 30 h
  # (README); 0.1 changed left-lateral-plane+10's volume by at most 0.015 % over the 300 h
  tangential_stiffness: 0.1
  k_plus: 0.01        # 1/h
  m_plus: 1.0
  theta_plus: 2.0
  dt_h: 15.0          # h
  t_end_h: 300.0      # h
  output_times_h: [0.0, 45.0, 150.0, 300.0]

report:
  rank_by: volume_percent_end
