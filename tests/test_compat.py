"""The DOLFINx compat layer behaves the same on 0.5.2 and 0.9 (this suite runs on both)."""
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import ufl

import dolfinx
import dolfinx.fem
from conftest import clean_mpi_env
from liverstudy.fem import compat
from liverstudy.io.mesh_files import write_mesh
from liverstudy.mesh import generate


@pytest.fixture(scope="module")
def disk_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("disk")
    mesh = generate.disk(5.0, 0.6)
    write_mesh(mesh, d / "mesh.msh", {})
    return mesh, d / "mesh.xdmf"


@pytest.fixture(scope="module")
def ball_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("ball")
    mesh = generate.ellipsoid((3.0, 2.0, 1.5), 0.6)
    write_mesh(mesh, d / "mesh.msh", {})
    return mesh, d / "mesh.xdmf"


def _dolfinx_cell_volumes(mesh):
    V0 = compat.function_space(mesh, "DG", 0)
    vec = dolfinx.fem.assemble_vector(dolfinx.fem.form(ufl.TestFunction(V0) * ufl.dx))
    f = dolfinx.fem.Function(V0)
    f.x.array[:] = vec.array if hasattr(vec, "array") else vec
    return compat.function_to_cell_values(f)


@pytest.mark.parametrize("which", ["disk_files", "ball_files"])
def test_cell_order_follows_the_mesh_file(which, request):
    mesh_np, xdmf = request.getfixturevalue(which)
    mesh = compat.read_mesh(xdmf)
    assert mesh.geometry.dim == mesh_np.dim
    vols = _dolfinx_cell_volumes(mesh)
    assert np.allclose(vols, mesh_np.cell_volumes(), rtol=1e-12, atol=0)
    assert sorted(compat.original_cell_index(mesh)) == list(range(len(mesh_np.cells)))


def test_dg0_scalar_and_tensor_roundtrip(disk_files):
    mesh_np, xdmf = disk_files
    mesh = compat.read_mesh(xdmf)
    n = len(mesh_np.cells)
    values = np.arange(n, dtype=float) * 0.5
    f = compat.cell_values_to_function(compat.function_space(mesh, "DG", 0), values, "v")
    assert np.array_equal(compat.function_to_cell_values(f), values)
    K = np.random.default_rng(1).normal(size=(n, 2, 2))
    T = compat.cell_values_to_function(compat.dg0_tensor_space(mesh), K.reshape(n, 4), "K")
    assert np.array_equal(compat.function_to_cell_values(T).reshape(n, 2, 2), K)
    with pytest.raises(ValueError, match="components"):
        compat.cell_values_to_function(compat.dg0_tensor_space(mesh), values)


def test_spaces_have_the_expected_sizes(ball_files):
    mesh_np, xdmf = ball_files
    mesh = compat.read_mesh(xdmf)
    nv = len(mesh_np.points)
    assert compat.function_space(mesh).dofmap.index_map.size_global == nv
    V = compat.function_space(mesh, "Lagrange", 1, (3,))
    assert V.dofmap.index_map_bs == 3 and V.dofmap.index_map.size_global == nv
    P = compat.pressure_space(mesh, 2)
    assert P.dofmap.index_map_bs == 3
    edges = {tuple(sorted(e)) for c in mesh_np.cells for e in
             [(c[i], c[j]) for i in range(4) for j in range(i + 1, 4)]}
    assert P.dofmap.index_map.size_global == nv + len(edges)       # P2: vertices + edges


def test_expression_interpolation_and_point_evaluation(disk_files):
    _, xdmf = disk_files
    mesh = compat.read_mesh(xdmf)
    P = compat.pressure_space(mesh, 2)
    u = dolfinx.fem.Function(P)
    x = ufl.SpatialCoordinate(mesh)
    compat.interpolate_expression(u, ufl.as_vector([x[0] + 2 * x[1], x[0] * x[1], x[1] ** 2]))
    pts = np.array([[0.3, -1.2, 0.0], [2.0, 2.0, 0.0], [40.0, 0.0, 0.0]])
    vals = compat.eval_at_points(u, pts)
    exact = np.stack([pts[:, 0] + 2 * pts[:, 1], pts[:, 0] * pts[:, 1], pts[:, 1] ** 2], 1)
    assert np.allclose(vals[:2], exact[:2], atol=1e-12)     # quadratics are exact in P2
    assert np.all(np.isnan(vals[2]))                        # outside the mesh
    vec = compat.petsc_vec(u)
    assert vec.norm() == pytest.approx(np.linalg.norm(u.x.array[: vec.getLocalSize()]))


def test_xdmf_writer_accepts_p2_dg0_and_tensors(disk_files, tmp_path):
    mesh_np, xdmf = disk_files
    mesh = compat.read_mesh(xdmf)
    p = dolfinx.fem.Function(compat.function_space(mesh, "Lagrange", 2), name="p")
    p.interpolate(lambda x: x[0] ** 2)
    q = compat.cell_values_to_function(compat.function_space(mesh, "DG", 0),
                                       mesh_np.cell_volumes(), "q")
    K = compat.cell_values_to_function(compat.dg0_tensor_space(mesh),
                                       np.tile([1.0, 0, 0, 2.0], (len(mesh_np.cells), 1)), "K")
    with compat.XDMFWriter(mesh, tmp_path / "fields.xdmf") as w:
        w.write([p, q, K], 0.0)
        w.write([p, q, K], 1.0)
    text = (tmp_path / "fields.xdmf").read_text()
    assert text.count('Attribute Name="p"') == 2 and 'Center="Cell"' in text
    assert (tmp_path / "fields.h5").stat().st_size > 0


MPI_SCRIPT = textwrap.dedent("""
    import sys
    import numpy as np
    from mpi4py import MPI
    from liverstudy.fem import compat
    mesh = compat.read_mesh(sys.argv[1])
    n_global = mesh.topology.index_map(mesh.topology.dim).size_global
    values = np.sin(np.arange(n_global, dtype=float))
    f = compat.cell_values_to_function(compat.function_space(mesh, "DG", 0), values, "v")
    back = compat.function_to_cell_values(f)
    if MPI.COMM_WORLD.rank == 0:
        print("SIZE", MPI.COMM_WORLD.size, "OK", bool(np.array_equal(back, values)))
""")


def _on_two_ranks(script, *args) -> subprocess.CompletedProcess:
    proc = subprocess.run(["mpirun", "-n", "2", "--oversubscribe", sys.executable, str(script), *map(str, args)],
                          capture_output=True, text=True, timeout=300, env=clean_mpi_env())
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc


def test_cell_values_gather_under_mpi(disk_files, tmp_path):
    _, xdmf = disk_files
    script = tmp_path / "gather.py"
    script.write_text(MPI_SCRIPT)
    proc = _on_two_ranks(script, xdmf)
    assert "SIZE 2 OK True" in proc.stdout, proc.stdout + proc.stderr


PARTITION_SCRIPT = textwrap.dedent("""
    import sys
    import hashlib
    from mpi4py import MPI
    from liverstudy.fem import compat
    mesh = compat.read_mesh(sys.argv[1])
    mine = hashlib.sha1(compat.original_cell_index(mesh).tobytes()).hexdigest()
    every = MPI.COMM_WORLD.gather(mine)
    if MPI.COMM_WORLD.rank == 0:
        print("PARTITION", *every)
""")


def test_a_mesh_read_on_two_ranks_is_partitioned_the_same_way_every_time(disk_files, tmp_path):
    """Same input, same ranks, same cells per rank: else MPI results differ from run to run in the last bits."""
    _, xdmf = disk_files
    script = tmp_path / "partition.py"
    script.write_text(PARTITION_SCRIPT)
    seen = set()
    for _ in range(5):
        seen |= {line for line in _on_two_ranks(script, xdmf).stdout.splitlines() if line.startswith("PARTITION")}
    assert len(seen) == 1 and len(seen.pop().split()) == 3, seen      # one partition, one hash per rank
