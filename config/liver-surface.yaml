# A study on a user's segmented liver: the keys to set (everything else has the
# defaults of workflow/schemas/config.schema.yaml). Run with
#   .venv/bin/snakemake --profile workflow/profiles/default --configfile config/liver-surface.yaml
# after putting your surface at the path below. README, "Your own segmented liver",
# says how to export the surface and find the roots.

domain:
  kind: surface
  surface: data/liver.stl          # closed surface: .stl, .vtk (legacy PolyData), .vtp, .obj, .ply, .off
  surface_units: mm                # mm | cm | m: the unit of the file's coordinates
  keep_components: largest         # largest (drop detached pieces, logged) | one (refuse them)
  mesh_size: 6.0                   # mm; about 6 V / mesh_size^3 tetrahedra (2.4 L: 67,000)

trees:
  seed: 1
  networks:                        # the paper's full-liver trees; roots in the surface's frame, in mm
    hepatic_artery:
      kind: supply
      root: [0.0, 0.0, 0.0]        # SET ME: the hilum, ~10 mm beside the portal vein (root radii ~4.5 + 2.7 mm)
      terminals: 2000
      flow: 4000.0                 # mm^3/s
      root_pressure: 1.276         # kPa: artery and portal terminals meet at 0.1 kPa
      pressure_drop: 1.176
    portal_vein:
      kind: supply
      root: [0.0, 0.0, 0.0]        # SET ME: where the portal vein enters at the hilum
      terminals: 2000
      flow: 16000.0
      root_pressure: 0.317
      pressure_drop: 0.217
    hepatic_vein:
      kind: drain
      root: [0.0, 0.0, 0.0]        # SET ME: where the hepatic veins join the inferior vena cava
      terminals: 2000
      flow: 20000.0
      root_pressure: 0.0
      pressure_drop: 0.045

homogenization:
  # the paper's 0.2 mm at 890,782 terminals per tree, scaled like the vessel radii (r ~ N^(-1/3)) to
  # 2,000 terminals: 0.2 (890782 / 2000)^(1/3); at 0.2 mm (or with AV 5 mm) most averaging volumes hold
  # no lower-hierarchy vessel and the perfusion step refuses the impossible pressures. Scale both again
  # when you change the terminal counts (config/liver.yaml: 32,000 terminals, 0.606 mm).
  r_thresh: 1.5                    # mm
  av_radius: 8.0                   # mm

resection:
  plane: null                      # or {point: [x, y, z], normal: [nx, ny, nz]} in mm; the side the normal points to is removed
