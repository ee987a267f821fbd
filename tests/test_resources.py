"""What jobs ask the scheduler for: the fitted model, its evaluation on a config, the node check."""
import math
from dataclasses import asdict

import numpy as np
import pytest

from liverstudy import config as lsconfig
from liverstudy.study import resources
from liverstudy.study.resources import ResourceError, Size


def _point(step, dim, cells, terminals, mem_mb, seconds, steps=7.0, dofs_per_cell=1.38):
    size = Size(dim, cells, terminals, cells * dofs_per_cell * 3, steps, 1.0)
    return {"step": step, "size": asdict(size), "mem_mb": mem_mb, "seconds": seconds}


def test_the_fit_recovers_a_linear_law_in_cells_and_terminals():
    law = lambda c, t: 173.0 + 0.0031 * c + 0.0117 * t          # noqa: E731  [MB]
    sizes = [(9_000, 6_000), (41_000, 21_000), (67_000, 96_000), (216_000, 384_000), (120_000, 30_000)]
    points = [_point("homogenize", 3, c, t, law(c, t), 1.0 + c * 2.3e-4) for c, t in sizes]
    fit = resources.fit(points, "homogenize", 3, "mem")
    assert fit["intercept"] == pytest.approx(173.0, rel=1e-9)
    assert fit["coefficients"] == pytest.approx({"cells": 0.0031, "terminals": 0.0117}, rel=1e-9)
    assert fit["max_rel_error"] < 1e-12 and fit["n_points"] == 5


def test_the_fit_keeps_coefficients_non_negative():
    """Noise that would make a term negative in plain least squares drops that term instead."""
    points = [_point("perfuse", 2, c, 0, 250.0 + 0.002 * c * 2.0 * 3, s, dofs_per_cell=2.0)
              for c, s in ((2_000, 3.1), (8_000, 2.9), (30_000, 2.95))]
    fit = resources.fit(points, "perfuse", 2, "time")
    assert fit["coefficients"]["dofs"] >= 0.0
    assert fit["intercept"] == pytest.approx(2.98, abs=0.1)


def test_the_estimate_is_the_fit_on_the_configs_size_times_the_safety_factors():
    cfg = lsconfig.resolve({"domain": {"kind": "disk", "radius": 7.0, "mesh_size": 0.3},
                            "trees": {"networks": {
                                "a": {"kind": "supply", "terminals": 1300, "flow": 80.0, "root_pressure": 0.4},
                                "b": {"kind": "drain", "terminals": 700, "flow": 80.0}}},
                            "growth": {"dt_h": 2.5, "t_end_h": 30.0, "output_times_h": [0.0, 30.0]},
                            "resources": {"mem_factor": 1.3, "runtime_factor": 2.5, "min_runtime_min": 3,
                                          "min_mem_mb": 400}})
    cells = int(2.3 * math.pi * 7.0**2 / 0.3**2)                  # gmsh triangles at mesh_size h: 2.3 A / h^2
    dofs = cells * 2.0 * 3                                         # P2 (default degree): V + E = 2 per triangle
    fitted = {"grow": {"2d": {"mem": {"intercept": 210.0, "coefficients": {"dofs": 0.004, "terminals": 0.02}},
                              "time": {"intercept": 4.0, "coefficients": {"dof_steps": 1.1e-4}}}}}
    est = resources.estimate("grow", cfg, fitted=fitted)
    assert est.mem_mb == math.ceil((210.0 + 0.004 * dofs + 0.02 * 2000) * 1.3)
    assert est.runtime_min == max(3, math.ceil((4.0 + 1.1e-4 * dofs * 12) * 2.5 / 60))
    on_3 = resources.estimate("grow", cfg, fitted=fitted, ranks=3)   # each further rank: the per-process part
    assert on_3.mem_mb == math.ceil((210.0 * 3 + 0.004 * dofs + 0.02 * 2000) * 1.3)
    small = dict(cfg, domain=dict(cfg["domain"], radius=1.0), trees={"networks": {}})
    assert resources.estimate("grow", small, fitted=fitted).mem_mb == 400          # resources.min_mem_mb


def test_a_surface_is_sized_by_the_volume_it_encloses(tmp_path):
    import meshio
    from liverstudy.mesh.build import CELLS_PER_H3
    a, b, c = 31.0, 47.0, 23.0                                        # a box [mm]
    corners = np.array([[x, y, z] for z in (0, c) for y in (0, b) for x in (0, a)])
    quads = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]]
    tris = np.array([[q[0], q[1], q[2]] for q in quads] + [[q[0], q[2], q[3]] for q in quads])
    meshio.write(tmp_path / "box.stl", meshio.Mesh(corners.astype(float), [("triangle", tris)]))
    cfg = lsconfig.resolve({"domain": {"kind": "surface", "surface": str(tmp_path / "box.stl"), "mesh_size": 2.5}})
    assert resources.size_of(cfg).cells == int(CELLS_PER_H3 * a * b * c / 2.5**3)


def test_an_unreadable_surface_is_named_before_any_job(tmp_path):
    (tmp_path / "organ.stl").write_text("not a surface\n")
    cfg = lsconfig.resolve({"domain": {"kind": "surface", "surface": str(tmp_path / "organ.stl")}})
    with pytest.raises(ResourceError, match="domain.surface = .*organ.stl: cannot read"):
        resources.size_of(cfg)


def test_a_job_above_the_node_memory_is_refused_naming_rule_and_estimate():
    cfg = lsconfig.resolve({"resources": {"node_mem_mb": 3000}})
    resources.check_node("perfuse", resources.Estimate(mem_mb=2999, runtime_min=10), cfg)
    with pytest.raises(ResourceError, match=r"rule perfuse: estimated peak memory 3,001 MB exceeds "
                                            r"resources.node_mem_mb = 3,000 MB"):
        resources.check_node("perfuse", resources.Estimate(mem_mb=3001, runtime_min=10), cfg)


@pytest.mark.parametrize("dim,degree", [(2, 1), (2, 2), (3, 1), (3, 2)])
def test_dofs_per_cell_match_dolfinx_on_gmsh_meshes(dim, degree, tmp_path):
    from liverstudy.fem import compat
    from liverstudy.io.mesh_files import write_mesh
    from liverstudy.mesh import generate
    mesh = generate.disk(10.0, 0.3) if dim == 2 else generate.liver(1.0, 7.0, False)    # 7k, 38k cells
    write_mesh(mesh, tmp_path / "m.msh", {})
    dmesh = compat.read_mesh(tmp_path / "m.xdmf")
    dofs = compat.function_space(dmesh, degree=degree).dofmap.index_map.size_global
    assert dofs / len(mesh.cells) == pytest.approx(resources.DOFS_PER_CELL[dim, degree], rel=0.05)


def test_the_shipped_model_covers_every_step_in_2d_and_3d():
    model = resources.model()
    assert set(model) == set(resources.FEATURES)
    for step, fits in model.items():
        assert set(fits) == {"2d", "3d"}, step
        for q in ("mem", "time"):
            assert set(fits["3d"][q]["coefficients"]) == set(resources.FEATURES[step][q])
