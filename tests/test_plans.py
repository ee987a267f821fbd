"""Cut plans: plane families moved by sweepable numbers, named plans, segment plans on the built-in liver."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from liverstudy import config as lsconfig
from liverstudy.resect.cut import ResectionError
from liverstudy.resect.plans import LIVER_PLANS, moved_plane, resection_of_run, resolve_cut


def test_a_tilted_plane_turns_its_normal_about_the_pivot_and_keeps_the_pivot_s_distance():
    """Normal (2, -1, 0.5): the axis least aligned with it is z, so e1 = n x z / |n x z|, e2 = n x e1; the tilt
    is the rotation of n by tilt_deg about n x (cos az e1 + sin az e2) (scipy's Rodrigues, not the code's
    formula)."""
    n = np.array([2.0, -1.0, 0.5]) / np.linalg.norm([2.0, -1.0, 0.5])
    e1 = np.cross(n, [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    d = np.cos(np.radians(57.0)) * e1 + np.sin(np.radians(57.0)) * np.cross(n, e1)
    axis = np.cross(n, d) / np.linalg.norm(np.cross(n, d))
    expected = Rotation.from_rotvec(np.radians(23.0) * axis).apply(n)
    point, pivot = np.array([11.0, 3.0, -2.0]), np.array([-4.0, 1.0, 6.0])
    p, normal = moved_plane(point, [2.0, -1.0, 0.5], offset=0.0, tilt_deg=23.0, azimuth_deg=57.0, pivot=pivot)
    assert np.allclose(normal, expected, atol=1e-12) and abs(np.linalg.norm(normal) - 1) < 1e-12
    assert (pivot - p) @ normal == pytest.approx((pivot - point) @ n, abs=1e-12)     # pivot's distance kept
    p3, n3 = moved_plane(point, [2.0, -1.0, 0.5], offset=3.5, tilt_deg=23.0, azimuth_deg=57.0, pivot=pivot)
    assert np.allclose(n3, normal) and (p3 - p) @ normal == pytest.approx(3.5, abs=1e-12)
    p0, n0 = moved_plane(point, [2.0, -1.0, 0.5], tilt_deg=-31.0)                # pivot: the plane's point
    assert np.allclose(p0, point) and np.degrees(np.arccos(n0 @ n)) == pytest.approx(31.0, abs=1e-9)


def test_the_sections_numbers_move_a_named_plane_plan():
    cfg = lsconfig.load(None, ["resection.plans={shifted: {plane: {point: [1, 2, 3], normal: [0, 0, 2]}, "
                               "offset: 1.5}}", "resection.plan=shifted", "resection.offset=0.25"])
    cut = resolve_cut(cfg["resection"], cfg["domain"])
    assert cut.name == "shifted" and np.allclose(cut.normal, [0, 0, 1]) and np.allclose(cut.point, [1, 2, 4.75])
    removed = cut.indicator(cfg["domain"])
    assert list(removed(np.array([[0.0, 0.0, 4.7], [9.0, -9.0, 4.8]]))) == [False, True]
    assert resolve_cut(lsconfig.load(None)["resection"], cfg["domain"]) is None          # no plane, no plan


def test_a_run_depends_on_its_own_plan_only():
    base = ["resection.plans={a: {plane: {point: [0, 0, 0], normal: [1, 0, 0]}}, "
            "b: {plane: {point: [1, 0, 0], normal: [0, 1, 0]}}}", "resection.plan=a"]
    more = [base[0].replace("}}}", "}}, c: {plane: {point: [2, 0, 0], normal: [0, 0, 1]}}}"), base[1]]
    one, two = (lsconfig.load(None, s) for s in (base, more))
    assert resection_of_run(one["resection"], one["domain"]) == resection_of_run(two["resection"], two["domain"])
    assert list(resection_of_run(one["resection"], one["domain"])["plans"]) == ["a"]


def test_segment_plans_exist_on_the_built_in_liver_only_and_unknown_plans_are_named():
    liver = lsconfig.load(None, ["domain.kind=liver", "resection.plan=left-hepatectomy"])
    cut = resolve_cut(liver["resection"], liver["domain"])
    assert cut.segments == (2, 3, 4) and not cut.is_plane
    disk = lsconfig.load(None, ["resection.plans={lobe: {segments: [2, 3]}}", "resection.plan=lobe"])
    with pytest.raises(ResectionError, match="built-in liver only"):
        resolve_cut(disk["resection"], disk["domain"]).indicator(disk["domain"])
    with pytest.raises(ResectionError, match="'resection.plan' = 'left-hepatectomy' is not a known plan"):
        resolve_cut(dict(disk["resection"], plan="left-hepatectomy"), disk["domain"])
    with pytest.raises(ResectionError, match="move planes only"):
        resolve_cut(dict(liver["resection"], offset=2.0), liver["domain"])
    assert set(LIVER_PLANS) == {"left-lateral-sectionectomy", "left-hepatectomy", "right-hepatectomy",
                                "extended-right-hepatectomy"}


@pytest.mark.parametrize("sets, message", [
    (["resection.plans={p: {offset: 2}}"], "'resection.plans.p' needs one of plane, segments, territories, tumo"),
    (["resection.plans={p: {territories: [2, 9]}}"], "numbered 1 to 'resection.territory_count' = 8"),
    (["resection.plans={p: {segments: [2], plane: {point: [0, 0, 0], normal: [1, 0, 0]}}}"], "needs one of"),
    (["resection.plans={p: {plane: {point: [0, 0, 0], normal: [0, 0, 0]}}}"], "plans.p.plane.normal' must not"),
    (["resection.plan=x", "resection.plane={point: [0, 0, 0], normal: [1, 0, 0]}"], "both name a cut"),
    (["resection.plans={p: {segments: [9]}}"], "resection.plans.p.segments[0]"),
])
def test_bad_plans_name_the_key(sets, message):
    with pytest.raises(lsconfig.ConfigError) as exc:
        lsconfig.load(None, sets)
    assert message in str(exc.value)


def test_a_segment_plan_removes_exactly_the_cells_of_its_segments_and_their_vessels(cli, tmp_path):
    """Built-in liver, mesh_size 14: left lateral sectionectomy keeps exactly the cells not labelled II or III in
    the mesh file; every terminal outside them stays active, and the vessel nodes kept inside them lead to one."""
    import json

    from liverstudy.io.forest_files import read_forest
    from liverstudy.io.mesh_files import read_cell_labels, read_mesh
    from liverstudy.mesh.liver import couinaud_segments
    sets = ["--set", "domain.kind=liver", "--set", "domain.mesh_size=14"]
    for name in ("supply", "drain"):
        sets += ["--set", f"trees.networks.{name}.terminals=400"]
    mesh, trees, cut = tmp_path / "mesh.msh", tmp_path / "trees.nc", tmp_path / "r" / "trees.nc"
    cli("mesh", *sets, "--out", mesh, check=True)
    cli("trees", *sets, "--mesh", mesh, "--out", trees, check=True)
    cli("resect", *sets, "--set", "resection.plan=left-lateral-sectionectomy", "--set", "resection.remesh=false",
        "--mesh", mesh, "--trees", trees, "--out", cut, check=True)
    healthy, remnant = read_mesh(mesh), read_mesh(cut.parent / "mesh.msh")
    label = read_cell_labels(mesh)["couinaud_segment"]
    summary = json.loads((cut.parent / "mesh.json").read_text())
    assert summary["source_cells"] == np.flatnonzero(~np.isin(label, [2, 3])).tolist()
    assert summary["cut"] == {"plan": "left-lateral-sectionectomy", "segments": [2, 3]}
    kept = healthy.cell_volumes()[~np.isin(label, [2, 3])].sum() / healthy.volume()
    assert summary["remnant_fraction"] == pytest.approx(kept, rel=1e-12) and 0.75 < kept < 0.9
    assert len(remnant.cells) == len(summary["source_cells"])
    remnant_label = read_cell_labels(cut.parent / "mesh.msh")["couinaud_segment"]
    assert np.array_equal(remnant_label, label[~np.isin(label, [2, 3])])
    # anatomical: every terminal of the kept segments still drains or is fed, none of II + III is; the nodes
    # kept in II + III are the vessels that lead to a kept terminal (a vein draining IV through III)
    f, before = read_forest(cut), read_forest(trees)
    ends = before.terminals()
    kept_ends = ends[~np.isin(couinaud_segments(before.position[ends]), [2, 3])]
    flowing = np.flatnonzero(f.active & (np.nan_to_num(f.flow) > 0))            # not the sealed stumps
    active_ends = {tuple(x) for x in f.position[np.intersect1d(f.terminals(), flowing)]}
    assert active_ends == {tuple(x) for x in before.position[kept_ends]}
    children = {}
    for node, up in enumerate(f.parent):
        children.setdefault(up, []).append(node)

    def reaches_a_kept_end(node):
        todo = [node]
        while todo:
            n = todo.pop()
            if n not in children and tuple(f.position[n]) in active_ends:
                return True
            todo += children.get(n, [])
        return False

    inside = np.flatnonzero((f.parent >= 0) & np.isin(couinaud_segments(f.position), [2, 3]))
    assert 0 < len(inside) < 0.05 * f.n_nodes and all(reaches_a_kept_end(n) for n in inside)
    # remeshed along the smoothed boundary of those cells (the default): about their volume, little of II + III
    smooth = tmp_path / "s" / "trees.nc"
    cli("resect", *sets, "--set", "resection.plan=left-lateral-sectionectomy", "--mesh", mesh, "--trees", trees,
        "--out", smooth, check=True)
    remeshed = json.loads((smooth.parent / "mesh.json").read_text())
    assert remeshed["remeshed"] and remeshed["remnant_fraction"] == pytest.approx(kept, rel=0.05)
    after = read_mesh(smooth.parent / "mesh.msh")
    in_cut = np.isin(couinaud_segments(after.centroids()), [2, 3])
    assert after.cell_volumes()[in_cut].sum() < 0.05 * after.volume()


def test_a_plans_volume_at_the_papers_times_and_its_time_to_90_percent():
    from liverstudy.analysis.study import percent_at, time_to_percent
    t = np.array([0.0, 15.0, 30.0, 45.0, 60.0])
    percent = np.array([61.0, 73.0, 84.0, 93.0, 97.0])          # % of the healthy organ
    assert time_to_percent(t, percent, 90.0) == pytest.approx(30.0 + 15.0 * (90.0 - 84.0) / (93.0 - 84.0))
    assert time_to_percent(t, percent, 55.0) == 0.0                          # reached at the start
    assert np.isnan(time_to_percent(t, percent, 98.0))                       # never reached
    assert percent_at(t, percent, 45.0) == 93.0
    assert percent_at(t, percent, 50.0) == pytest.approx(93.0 + 4.0 / 3.0)
    assert np.isnan(percent_at(t, percent, 150.0))                           # after the run's end


def test_the_report_ranks_plans_and_flags_small_remnants():
    from liverstudy.analysis.study import plan_rows
    keys = ("remnant_percent", "volume_percent_end", "orphaned_percent_0", "theta_max_end")
    rows = [{"resection.plan": "a", **dict(zip(keys, (83.5, 104.0, 6.1, 1.9)))},
            {"resection.plan": "b", **dict(zip(keys, (17.9, 61.0, 2.2, 2.0)))},
            {"resection.plan": "c", **dict(zip(keys, (33.2, 92.5, 9.4, 1.7)))},
            {"growth.k_plus": 0.01}]                                    # a run without a cut: not a plan row
    by_volume = plan_rows(rows, "volume_percent_end", 0.25)
    assert [(r["rank"], r["resection.plan"], r["remnant_below_min"]) for r in by_volume] == [
        (1, "a", False), (2, "c", False), (3, "b", True)]
    assert [r["resection.plan"] for r in plan_rows(rows, "orphaned_percent_0", 0.25)] == ["b", "a", "c"]
    assert [r["resection.plan"] for r in plan_rows(rows, "theta_max_end", 0.4)] == ["c", "a", "b"]
    assert [r["remnant_below_min"] for r in plan_rows(rows, "remnant_percent", 0.4)] == [False, True, True]
    assert "rank" not in rows[0]                                        # the caller's rows are not changed
