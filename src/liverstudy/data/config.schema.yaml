# The one definition of every liverstudy configuration key: type, range, default, units.
# Read by the Snakefile (snakemake.utils.validate) and by the `liverstudy` CLI
# (liverstudy.config). Units: mm, s, kg (pressure kg mm^-1 s^-2 = kPa); growth times in h.
$schema: "http://json-schema.org/draft-07/schema#"
title: liverstudy configuration
type: object
additionalProperties: false
default: {}
properties:

  study:
    type: object
    additionalProperties: false
    default: {}
    description: Which study this is and what it sweeps.
    properties:
      name:
        type: string
        pattern: "^[A-Za-z0-9][A-Za-z0-9_.-]*$"
        default: default
        description: Study name; everything lands in <results_dir>/<name>/.
      results_dir:
        type: string
        minLength: 1
        default: results
        description: Folder for all outputs, relative to the working directory.
      sweep:
        type: object
        default: {}
        description: >-
          Mapping from a dotted config key (e.g. homogenization.av_radius) to the list of
          values to run; the study is the full grid over all swept keys. Each value is
          validated like the key itself.
        propertyNames:
          pattern: "^(domain|trees|resection|homogenization|perfusion|growth)\\.[A-Za-z0-9_.]+$"
        additionalProperties:
          type: array
          minItems: 1
          items:
            type: [number, integer, string, boolean]

  domain:
    type: object
    additionalProperties: false
    default: {}
    description: The perfusion domain and its finite-element mesh.
    properties:
      kind:
        enum: [disk, ellipsoid, liver, surface]
        default: disk
        description: >-
          disk (2D, radius), ellipsoid (3D, semi_axes), liver (3D anatomical organ with
          Couinaud segments, scaled by liver_scale), surface (3D, a closed user surface
          file, e.g. a segmented liver).
      radius:
        type: number
        exclusiveMinimum: 0
        default: 10.0
        units: mm
        description: Disk radius.
      semi_axes:
        type: array
        items: {type: number, exclusiveMinimum: 0}
        minItems: 3
        maxItems: 3
        default: [10.0, 10.0, 10.0]
        units: mm
        description: Ellipsoid semi-axes (a, b, c) along x, y, z.
      liver_scale:
        type: number
        exclusiveMinimum: 0
        default: 1.0
        description: >-
          Uniform scale of the built-in liver; 1 gives the paper's 2.40 L in a
          218 x 167 x 157 mm box (lengths scale linearly, the volume with its cube).
      surface:
        type: [string, "null"]
        default: null
        description: >-
          Closed surface file for kind = surface: VTK PolyData (.vtk legacy, .vtp), STL, OBJ, PLY,
          OFF or VTU, lengths in domain.surface_units. Collapsed triangles are dropped, normals
          oriented outward, and a self-intersecting surface is refused.
      surface_units:
        enum: [mm, cm, m]
        default: mm
        description: >-
          Length unit of the surface file's coordinates (the mesh is always in mm). A surface
          enclosing less than 0.5 L or more than 4 L (outside the range of human livers) is
          meshed with a warning that names this key.
      keep_components:
        enum: [largest, one]
        default: largest
        description: >-
          A surface of several separate closed bodies: largest meshes the largest and logs the
          volumes of the others; one refuses such a surface.
      mesh_size:
        type: number
        exclusiveMinimum: 0
        default: 0.5
        units: mm
        description: >-
          Target element edge length. The paper's disk (about 46,000 triangles on
          r = 10 mm) is mesh_size 0.125.
      optimize:
        type: boolean
        default: true
        description: Run gmsh's tetrahedral quality optimiser (3D only).
      max_cells:
        type: integer
        minimum: 1
        default: 5000000
        description: >-
          The mesh step estimates the cell count from the domain's volume and mesh_size before
          meshing (about 5 V / h^3 tetrahedra, 2.3 A / h^2 triangles) and refuses above this.

  trees:
    type: object
    additionalProperties: false
    default: {}
    description: Synthetic vascular trees (paper, section Discrete non-intersecting vascular trees).
    properties:
      seed:
        type: integer
        minimum: 0
        default: 1
        description: Seed of every random choice in tree generation.
      eta:
        type: number
        exclusiveMinimum: 0
        default: 3.6e-6
        units: kg mm^-1 s^-1
        description: Dynamic blood viscosity (3.6 cP).
      m_b:
        type: number
        exclusiveMinimum: 0
        default: 0.6
        units: kg mm^-1 s^-3
        description: Metabolic demand of blood (0.6 uW/mm^3).
      clearance:
        type: number
        minimum: 0
        default: 0.01
        units: mm
        description: >-
          epsilon: segments a, b of different trees must be more than r_a + r_b + epsilon
          apart (paper, coupled NLP).
      min_length:
        type: number
        exclusiveMinimum: 0
        default: 0.01
        units: mm
        description: >-
          Lower length bound l- of segments; also the smoothing length of the geometry
          optimisation.
      initial_topology:
        type: string
        enum: [auto, euclidean, geodesic]
        default: auto
        description: >-
          How terminals are grouped into the initial topology: by straight distances
          (euclidean), or by distances through the organ (geodesic: landmark MDS of shortest
          paths along the mesh edges), so that no subtree spans a gap between lobes. auto takes
          geodesic for a 3D domain whose convex hull exceeds its volume by more than 1 %.
      annealing:
        type: object
        additionalProperties: false
        default: {}
        description: Topology search by segment swaps and simulated annealing.
        properties:
          rounds:
            type: integer
            minimum: 0
            default: 6
            description: Annealing rounds; the global geometry is optimised after each.
          swaps_per_node:
            type: number
            minimum: 0
            default: 20
            description: Swap proposals per node and round.
          t_start:
            type: number
            exclusiveMinimum: 0
            default: 0.01
            description: Start temperature of the first round, relative to the mean segment power.
          t_end:
            type: number
            exclusiveMinimum: 0
            default: 1.0e-5
            description: End temperature of the first round, relative to the mean segment power.
          cooling:
            type: number
            exclusiveMinimum: 0
            maximum: 1
            default: 0.3
            description: Factor on both temperatures from one round to the next.
          neighbours:
            type: integer
            minimum: 1
            default: 12
            description: A swap partner is drawn among this many nearest nodes (KD-tree).
          relocate:
            type: integer
            minimum: 0
            default: 2
            description: Weiszfeld steps for the two affected branch nodes before a swap is judged.
      geometry:
        type: object
        additionalProperties: false
        default: {}
        description: Global branch-node geometry optimisation for a fixed topology.
        properties:
          tol:
            type: number
            exclusiveMinimum: 0
            default: 1.0e-6
            description: Stop when one iteration lowers f by less than this fraction.
          max_iter:
            type: integer
            minimum: 1
            default: 400
            description: Iteration limit.
      repair_rounds:
        type: integer
        minimum: 1
        default: 150
        description: Limit on check-and-repair rounds for intersections and domain containment.
      networks:
        type: object
        minProperties: 1
        propertyNames:
          pattern: "^[A-Za-z][A-Za-z0-9_]*$"
        description: >-
          One entry per tree, keyed by its name (e.g. supply, drain or hepatic_artery,
          portal_vein, hepatic_vein).
        default:
          supply: {kind: supply, root: null, terminals: 2000, root_pressure: 0.4, pressure_drop: 0.2, flow: 80.0}
          drain: {kind: drain, root: null, terminals: 2000, root_pressure: 0.0, pressure_drop: 0.2, flow: 80.0}
        additionalProperties:
          type: object
          additionalProperties: false
          required: [kind, terminals, flow]
          properties:
            kind:
              enum: [supply, drain]
              description: supply trees feed the supply compartment, drain trees empty the drain compartment.
            root:
              type: [array, "null"]
              items: {type: number}
              minItems: 3
              maxItems: 3
              default: null
              units: mm
              description: >-
                Root position; null takes the domain's default (disk: (0, r, 0) for
                supply, (0, -r, 0) for drain; liver: hilum and hepatic-vein positions).
            terminals:
              type: integer
              minimum: 1
              description: Number of terminal segments N.
            root_pressure:
              type: number
              default: 0.0
              units: kg mm^-1 s^-2
              description: Pressure at the root node.
            pressure_drop:
              type: number
              exclusiveMinimum: 0
              default: 0.2
              units: kg mm^-1 s^-2
              description: >-
                |Delta p| between the root and every terminal (terminals at
                root_pressure - Delta p for supply, root_pressure + Delta p for drain).
            flow:
              type: number
              exclusiveMinimum: 0
              units: mm^3 s^-1
              description: Perfusion flow Q_perf through the root.

  resection:
    type: object
    additionalProperties: false
    default: {}
    description: >-
      The perturbation of the healthy state: an optional planar cut (the part with
      (x - point) . normal > 0 is removed) and a factor on the supplying inflow.
    properties:
      plane:
        type: [object, "null"]
        default: null
        additionalProperties: false
        required: [point, normal]
        properties:
          point:
            type: array
            items: {type: number}
            minItems: 3
            maxItems: 3
            units: mm
            description: A point on the cut plane.
          normal:
            type: array
            items: {type: number}
            minItems: 3
            maxItems: 3
            description: Normal of the cut plane, pointing into the removed part (need not be unit).
        description: Cut plane; null means no cut.
      offset:
        type: number
        default: 0.0
        units: mm
        description: >-
          Shift of the cut plane along its (tilted) normal, added to the plan's own
          offset (a number to sweep cut positions).
      tilt_deg:
        type: number
        default: 0.0
        minimum: -90
        maximum: 90
        units: deg
        description: >-
          Turn of the cut plane's normal about the pivot, added to the plan's own
          (resect/plans.py: towards cos(azimuth) e1 + sin(azimuth) e2, e1 = n x a / |n x a|,
          a the coordinate axis least aligned with n, e2 = n x e1).
      azimuth_deg:
        type: number
        default: 0.0
        units: deg
        description: Direction of the tilt about the normal, added to the plan's own.
      pivot:
        type: [array, "null"]
        items: {type: number}
        minItems: 3
        maxItems: 3
        default: null
        units: mm
        description: Point the plane is tilted about; null means resection.plane.point.
      plan:
        type: [string, "null"]
        default: null
        description: >-
          Name of the cut plan to apply (sweepable): one of resection.plans or, on the
          built-in liver, left-lateral-sectionectomy (segments II + III),
          left-hepatectomy (II-IV), right-hepatectomy (V-VIII),
          extended-right-hepatectomy (IV-VIII). null means resection.plane.
      plans:
        type: object
        default: {}
        description: >-
          Named cut plans. Each is a plane (plane, optional offset, tilt_deg,
          azimuth_deg, pivot), a set of Couinaud segments (segments; built-in liver
          only), a set of perfusion territories (territories; any organ) or a tumour
          (tumour: center, radius, margin, method); a name here replaces a built-in plan
          of that name.
        additionalProperties:
          type: object
          additionalProperties: false
          minProperties: 1
          properties:
            plane:
              type: object
              additionalProperties: false
              required: [point, normal]
              properties:
                point: {type: array, items: {type: number}, minItems: 3, maxItems: 3, units: mm}
                normal: {type: array, items: {type: number}, minItems: 3, maxItems: 3}
            segments:
              type: array
              items: {type: integer, minimum: 1, maximum: 8}
              minItems: 1
              description: Couinaud segments removed.
            territories:
              type: array
              items: {type: integer, minimum: 1}
              minItems: 1
              description: >-
                Perfusion territories of resection.territory_tree removed (numbers 1 to
                resection.territory_count).
            tumour:
              type: object
              additionalProperties: false
              required: [center, radius]
              description: >-
                A tumour removed with its margin: anatomically (the territories of
                resection.territory_tree holding any point of tumour + margin) or by the plane
                tangent to tumour + margin that removes the least tissue and no tree root.
              properties:
                center: {type: array, items: {type: number}, minItems: 3, maxItems: 3, units: mm}
                radius: {type: number, exclusiveMinimum: 0, units: mm}
                margin:
                  type: number
                  minimum: 0
                  default: 10.0
                  units: mm
                  description: Resection margin around the tumour (surgeons aim at 1 cm).
                method:
                  type: string
                  enum: [anatomical, plane]
                  default: anatomical
            offset: {type: number, units: mm}
            tilt_deg: {type: number, minimum: -90, maximum: 90, units: deg}
            azimuth_deg: {type: number, units: deg}
            pivot: {type: array, items: {type: number}, minItems: 3, maxItems: 3, units: mm}
      territory_tree:
        type: string
        default: portal_vein
        description: >-
          The tree whose subtrees define perfusion territories (trees/territories.py): the
          territory_count disjoint subtrees of most flow below its root, each with the tissue
          nearest to its terminals. Written as the remnant mesh's cell label "territory"
          wherever the forest has this tree; territory plans remove them.
      territory_count:
        type: integer
        minimum: 2
        default: 8
        description: >-
          Number of perfusion territories. With 8 on a mesh with Couinaud labels (the built-in
          liver), territories take the numbers of the segments they overlap most; otherwise
          1, 2, ... by decreasing volume.
      remesh:
        type: boolean
        default: true
        description: >-
          3D: mesh the remnant anew (gmsh) inside the organ surface clipped by the plane
          and capped at domain.mesh_size, so the cut is a flat face; for a segment,
          territory or anatomical tumour plan, inside the kept cells' surface made
          regular and its cut faces smoothed (Taubin), so the cut follows the boundary
          without steps (resect/smooth_cut.py). Remnant cells map to the healthy cells
          that hold their centroids. false, and always in 2D: keep the healthy cells
          whose centroid is not removed (a staircase cut).
      min_remnant_fraction:
        type: number
        minimum: 0
        maximum: 1
        default: 0.25
        description: >-
          The report flags cuts whose remnant is below this fraction of the healthy
          organ's volume (surgeons keep at least 20-30 % of a healthy liver).
      inflow_factor:
        type: number
        exclusiveMinimum: 0
        default: 1.0
        description: >-
          Factor on the flow through every supplying tree after the cut. 1 for a liver
          resection (the total inflow is unchanged); the disk benchmark doubles it.
      vessel_response:
        type: string
        enum: [vasodilation, fixed_radius, source_only]
        default: vasodilation
        description: >-
          How the kept vessels take the redistributed flow: vasodilation recomputes the
          radii of the flowing vessels so that every active terminal is back at the
          tree's pressure drop (the paper's resection); fixed_radius keeps the radii
          (pressures from Poiseuille); source_only (no cut) keeps the trees and every
          homogenized coefficient healthy and scales the supply source by
          inflow_factor (the paper's disk perturbation).

  homogenization:
    type: object
    additionalProperties: false
    default: {}
    description: Compartments and averaged coefficients (paper, section Homogenization).
    properties:
      av_radius:
        type: number
        exclusiveMinimum: 0
        default: 1.0
        units: mm
        description: Radius of the averaging volume (a ball in 3D, a disk times 1 mm in 2D).
      r_thresh:
        type: number
        exclusiveMinimum: 0
        default: 0.1
        units: mm
        description: Vessels with radius <= r_thresh are homogenized, larger ones stay resolved.
      source_sigma:
        type: [number, "null"]
        exclusiveMinimum: 0
        default: null
        units: mm
        description: >-
          Standard deviation of the Gaussian that spreads each resolved outlet's flow; null
          means av_radius / 3 (3 sigma = the AV radius, so the inflow stays within the AV).
      compartments:
        type: string
        enum: [lumped, per_tree]
        default: lumped
        description: >-
          lumped = the paper's three compartments (all supplying trees feed one supply
          compartment, all draining trees empty one drain compartment, plus the
          microcirculation); per_tree = every tree its own compartment (the liver's artery,
          portal vein, micro and hepatic vein: four coupled Darcy fields). The growth stimulus
          q_supply is the total supply inflow into the microcirculation in both.
      compartments:
        type: string
        enum: [lumped, per_tree]
        default: lumped
        description: >-
          lumped = the paper's three compartments (all supplying trees feed one supply
          compartment, all draining trees empty one drain compartment, plus the
          microcirculation); per_tree = every tree its own compartment (the liver's artery,
          portal vein, micro and hepatic vein: four coupled Darcy fields). The growth stimulus
          q_supply is the total supply inflow into the microcirculation in both.

  perfusion:
    type: object
    additionalProperties: false
    default: {}
    description: Multi-compartment Darcy finite elements (three compartments, or one per tree and micro).
    properties:
      K_micro:
        type: number
        exclusiveMinimum: 0
        default: 0.005555555555555556
        units: mm^3 s kg^-1
        description: Isotropic permeability of the microcirculation (1/180); pulled back by F during growth.
      degree:
        enum: [1, 2]
        default: 2
        description: Lagrange degree of the pressures.
      solver:
        enum: [auto, direct, iterative]
        default: auto
        description: direct (MUMPS), iterative (Krylov with block AMG), auto picks by size.
      direct_max_dofs:
        type: integer
        minimum: 1
        default: 100000
        description: auto uses the direct solver up to this many degrees of freedom in 2D.
      min_cells_per_rank:
        type: integer
        minimum: 1
        default: 20000
        x-changes-results: false
        description: >-
          perfuse and grow given --ranks N (the rules pass their threads) run on at most
          cells / min_cells_per_rank MPI ranks, and serially below twice this many cells,
          where MPI only adds start-up and exchange time. The results agree to solver
          tolerance on any number of ranks, so changing it reruns no job.
      direct_max_dofs_3d:
        type: integer
        minimum: 1
        default: 10000
        description: >-
          auto uses the direct solver up to this many degrees of freedom in 3D, where
          LU fills in far more (liver, 67k P2 dofs: MUMPS 141 s, CG + GAMG 3.7 s).
      beta_floor:
        type: number
        minimum: 0
        maximum: 1
        default: 1.0e-6
        description: >-
          Where an averaging volume holds no lower-hierarchy vessel, beta_supply and beta_drain are
          raised to beta_floor x their median so that p_supply / p_drain follow p_micro there
          (symmetric exchange: mass stays exact); 0 disables and such cells make the solve fail.
      pressure_tolerance:
        type: number
        minimum: 0
        default: 1.0
        description: >-
          Every perfusion solve checks that all pressures lie within the trees' node pressures
          [p_min, p_max] widened by this fraction of p_max - p_min on both sides; a solution outside
          is an error (the coefficients cannot carry the flow somewhere), never an output.
      preconditioner:
        enum: [auto, gamg, fieldsplit, hypre]
        default: auto
        x-changes-results: false
        description: >-
          Preconditioner of the iterative solver (CG): gamg = aggregation AMG on the
          whole blocked system (near-null space one constant per compartment); fieldsplit =
          symmetric block Gauss-Seidel over the compartments, one GAMG per compartment;
          hypre = BoomerAMG (classical AMG, HMIS, ext+i) on the whole blocked system, with
          nearly flat iterations under refinement at about twice GAMG's cost per iteration
          (README, "Perfusion"); auto = gamg up to hypre_min_dofs, hypre above (gamg where
          PETSc has no hypre). The pressures agree to perfusion.rtol with any of them, so
          changing it reruns no job.
      hypre_min_dofs:
        type: integer
        minimum: 1
        default: 2000000
        x-changes-results: false
        description: >-
          preconditioner auto uses hypre from this many degrees of freedom on (liver, P2,
          lumped: GAMG 1.4x faster at 0.93 M dofs, as fast at 1.72 M, hypre 1.5x faster at 5.31 M).
      rtol:
        type: number
        exclusiveMinimum: 0
        maximum: 0.1
        default: 1.0e-10
        description: Relative residual tolerance of the iterative solver.
      mass_lumping:
        type: boolean
        default: false
        description: >-
          Integrate the terms without derivatives (the exchanges beta_supply, beta_drain, the
          outflow beta_out and the sources) with the row-scaled (HRZ) lumped rule: the coupling
          blocks of the matrix become diagonal (35 % of the non-zeros) and the coupled solve
          1.4-1.8x faster on the liver (README, "Perfusion"). Mass balance and the exact uniform
          state are kept, P1 keeps its convergence rates; P2 drops to P1's (L2 h^2, H1 h).
      reuse_preconditioner:
        type: number
        minimum: 0
        default: 1.5
        x-changes-results: false
        description: >-
          The growth loop solves the perfusion problem at every step with K_micro pulled back by
          the current F, starting from the last step's pressures, and keeps the AMG hierarchy of
          an earlier step until a solve needs more than this factor x the CG iterations of the solve
          right after its setup (or fails, which sets it up and solves again); 0 sets it up at every
          step. The pressures agree to perfusion.rtol either way, so changing it reruns no job.
      max_it:
        type: integer
        minimum: 1
        default: 1000
        description: Iteration limit of the iterative solver.
      petsc_options:
        type: object
        default: {}
        additionalProperties:
          type: [string, number, boolean, "null"]
        description: Extra PETSc options (without the leading dash), applied last.

  growth:
    type: object
    additionalProperties: false
    default: {}
    description: Hyperperfusion-driven poroelastic growth (paper, section growth model).
    properties:
      E:
        type: number
        exclusiveMinimum: 0
        default: 5.0
        units: kg mm^-1 s^-2
        description: Young's modulus of the skeleton.
      nu:
        type: number
        minimum: 0
        exclusiveMaximum: 0.5
        default: 0.35
        description: Poisson's ratio.
      alpha:
        type: number
        minimum: 0
        default: 5.0e-3
        units: kg mm^-1 s^-2
        description: >-
          Saturation value of the boundary spring law zeta(u_N) = alpha tanh(u_N/u0); the interaction
          energy per area is zeta(u_N) u_N (stiffness 2 alpha/u0 at u_N = 0).
      u0:
        type: number
        exclusiveMinimum: 0
        default: 1.0
        units: mm
        description: Reference displacement of the spring law.
      tangential_stiffness:
        type: number
        minimum: 0
        default: 0.01
        description: >-
          Weak tangential boundary springs, as a fraction of the normal stiffness 2 alpha/u0; they fix the
          rigid rotation that normal springs leave free on a round body, and hold the rigid modes where the
          normal springs soften (the interaction energy is concave for u_N beyond about 1.2 u0; where much of
          the surface has grown out that far, raise this to 0.1, README "A planning study") (0 disables).
      k_plus:
        type: number
        exclusiveMinimum: 0
        default: 0.01
        units: h^-1
        description: Growth speed k+.
      m_plus:
        type: number
        minimum: 0
        default: 1.0
        description: Growth nonlinearity exponent m+.
      theta_plus:
        type: number
        exclusiveMinimum: 1
        default: 2.0
        description: Limit theta+ of the growth factor.
      dt_h:
        type: number
        exclusiveMinimum: 0
        default: 2.0
        units: h
        description: Time step.
      t_end_h:
        type: number
        exclusiveMinimum: 0
        default: 300.0
        units: h
        description: End time.
      output_times_h:
        type: array
        items: {type: number, minimum: 0}
        default: [0.0, 45.0, 150.0, 300.0]
        units: h
        description: Times at which fields, histograms and remodelled trees are written (each moved to the nearest time step).
      remodelled_trees_h:
        type: [array, "null"]
        items: {type: number, minimum: 0}
        default: null
        units: h
        description: >-
          Which of output_times_h also write the remodelled trees (trees-t<t>h.nc + .vtp, about 350 MB per time
          at 256,000 terminals per tree; each time moved to the nearest time step); null means all of them,
          [] none.
      degree:
        enum: [1, 2]
        default: 1
        description: Lagrange degree of the displacement.
      quadrature_degree:
        type: integer
        minimum: 1
        maximum: 10
        default: 4
        description: >-
          Quadrature degree of the growth forms (theta^(1/d), ln and exp need an explicit one). With P1
          displacements on simplices F is constant per cell, and the mechanics volume terms use the degree
          that integrates them exactly (1 point, the pressure's degree) instead.
      pressure_reference:
        enum: [healthy, zero]
        default: healthy
        description: >-
          Pressure that deforms the skeleton: p_micro minus the healthy p_micro at the same material
          point (healthy; the meshed organ is the perfused, stress-free reference) or p_micro itself (zero).
      histogram_bins:
        type: integer
        minimum: 2
        default: 150
        description: Bins of the q_supply histograms (paper, 150).
      histogram_max_factor:
        type: number
        exclusiveMinimum: 0
        default: 4.0
        description: Histogram range [0, factor x volume-weighted mean of the homeostatic q_supply].

  report:
    type: object
    additionalProperties: false
    default: {}
    description: What the report step ranks.
    properties:
      rank_by:
        type: string
        enum: [volume_percent_end, remnant_percent, orphaned_percent_0, theta_max_end]
        default: volume_percent_end
        description: >-
          Order of the report's cut-plan table when resection.plan is swept: volume
          (% of the healthy organ) at the last output time, remnant (% at t = 0)
          largest first; orphaned share at t = 0 or theta max smallest first.

  resources:
    type: object
    additionalProperties: false
    default: {}
    description: >-
      What each job asks the scheduler for (Snakemake resources mem_mb and runtime):
      liverstudy.study.resources evaluates a model fitted to measured peaks and wall
      times (benchmarks/resources.py) on the run's resolved config, times these factors.
      No result depends on this section.
    properties:
      mem_factor:
        type: number
        minimum: 1
        default: 1.5
        description: Safety factor on the fitted peak memory (memory varies little from run to run).
      runtime_factor:
        type: number
        minimum: 1
        default: 4.0
        description: >-
          Safety factor on the fitted wall time (cluster cores are often slower than the
          benchmark machine's, and shared nodes slower still).
      min_runtime_min:
        type: integer
        minimum: 1
        default: 10
        units: min
        description: Shortest runtime a job asks for.
      min_mem_mb:
        type: integer
        minimum: 1
        default: 1000
        units: MB
        description: >-
          Least memory a job asks for (small jobs' peaks are sampled coarsely and vary by
          a factor of two between runs; clusters grant about this much per core anyway).
      node_mem_mb:
        type: [integer, "null"]
        minimum: 1
        default: null
        units: MB
        description: >-
          Memory of one compute node. A job whose estimate exceeds it stops the workflow
          before any job is submitted, naming the rule and the estimate. null: no check
          (set by workflow/profiles/slurm; a local run is bounded by --resources mem_mb).
