"""The Snakemake DAG: job counts per rule on sweeps, rerun on config changes, real mesh runs."""
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
import yaml

from conftest import ROOT, clean_mpi_env
from liverstudy.io.layout import OUTPUTS

SNAKEMAKE = Path(sys.executable).parent / "snakemake"
pytestmark = pytest.mark.workflow


def _workdir(tmp_path, cfg: dict) -> Path:
    """A copy of the workflow (Snakefile, workflow/, config) with ``cfg`` as config/config.yaml."""
    shutil.copy(ROOT / "Snakefile", tmp_path / "Snakefile")
    shutil.copytree(ROOT / "workflow", tmp_path / "workflow")
    (tmp_path / "config").mkdir()
    (tmp_path / "config" / "config.yaml").write_text(yaml.safe_dump(cfg))
    return tmp_path


def _snakemake(wd, *args, check=True):
    proc = subprocess.run([str(SNAKEMAKE), "--cores", "2", *args], cwd=wd,
                          capture_output=True, text=True, env=clean_mpi_env())
    if check and proc.returncode != 0:
        raise AssertionError(proc.stdout + proc.stderr)
    return proc


def _job_counts(output: str) -> dict:
    table = output.split("Job stats:")[1].split("total")[0]
    return {m.group(1): int(m.group(2)) for m in re.finditer(r"^(\w+)\s+(\d+)$", table, re.M)}


BASE = {"domain": {"kind": "disk", "radius": 10.0, "mesh_size": 1.0},
        "trees": {"annealing": {"rounds": 1},
                  "networks": {"supply": {"kind": "supply", "terminals": 60, "flow": 80.0, "root_pressure": 0.4},
                               "drain": {"kind": "drain", "terminals": 60, "flow": 80.0}}},
        "homogenization": {"av_radius": 5.0, "r_thresh": 0.3},   # 60 terminals: coarse trees, wide AVs
        "resection": {"inflow_factor": 2.0, "vessel_response": "source_only"},
        "growth": {"t_end_h": 4.0, "output_times_h": [0.0, 4.0]},
        "perfusion": {"degree": 1}}


def test_two_by_two_sweep_builds_mesh_and_trees_once(tmp_path):
    cfg = dict(BASE, study={"sweep": {"homogenization.av_radius": [1.0, 5.0],
                                      "growth.k_plus": [0.01, 0.02]}})
    out = _snakemake(_workdir(tmp_path, cfg), "-n", "stage_grow").stdout
    assert _job_counts(out) == {"mesh": 1, "trees": 1, "resect": 1, "homogenize": 4,
                                "perfuse": 2, "grow": 4, "stage_grow": 1}
    out = _snakemake(tmp_path, "-n", "stage_perfuse").stdout
    assert _job_counts(out)["perfuse"] == 4     # healthy and perturbed per AV radius


def test_mesh_sweep_fans_out_from_the_mesh(tmp_path):
    cfg = dict(BASE, study={"sweep": {"domain.mesh_size": [1.0, 0.5],
                                      "trees.seed": [1, 2]}})
    out = _snakemake(_workdir(tmp_path, cfg), "-n", "stage_homogenize").stdout
    assert _job_counts(out) == {"mesh": 2, "trees": 4, "resect": 4, "homogenize": 8,
                                "stage_homogenize": 1}


def test_command_line_sweep(tmp_path):
    wd = _workdir(tmp_path, BASE)
    out = _snakemake(wd, "-n", "stage_grow", "--config",
                     "study={sweep: {growth.k_plus: [0.01, 0.02, 0.04]}}").stdout
    assert _job_counts(out)["grow"] == 3 and _job_counts(out)["homogenize"] == 2


def test_bad_config_stops_with_the_key(tmp_path):
    proc = _snakemake(_workdir(tmp_path, {"domain": {"kind": "cube"}}), "-n", check=False)
    assert proc.returncode != 0
    assert "'domain.kind' = \"cube\" is invalid" in proc.stderr + proc.stdout


def test_default_target_runs_the_whole_study_and_reruns_only_what_changed(tmp_path):
    """`all` builds the report; a config edit reruns exactly the affected jobs."""
    wd = _workdir(tmp_path, dict(BASE, study={"sweep": {"growth.k_plus": [0.01, 0.02]}},
                                 perfusion={"degree": 1, "min_cells_per_rank": 100}))     # 761 cells: 2 ranks
    _snakemake(wd)
    run = wd / "results/default/mesh-base"
    grow = "trees-base/resect-base/homogenize-base/perfuse-base/grow-k_plus~0.01"
    for name in ("mesh.msh", "mesh.xdmf", "mesh.h5", "mesh.json",
                 "trees-base/trees.nc", "trees-base/trees.vtp", "trees-base/trees-statistics.md",
                 "trees-base/resect-base/trees.nc", "trees-base/resect-base/mesh.xdmf",
                 "trees-base/healthy/homogenize-base/homogenized.nc",
                 "trees-base/healthy/homogenize-base/perfuse-base/perfusion.nc",
                 "trees-base/resect-base/homogenize-base/perfuse-base/perfusion.xdmf",
                 f"{grow}/growth.nc", f"{grow}/growth.xdmf", f"{grow}/growth-q_supply.md",
                 f"{grow}/remodelled-trees/trees-t4h.vtp"):
        assert (run / name).exists(), name
    # every file a job leaves in its folder is a declared output of its rule (subfolders: later stages)
    for step, main in (("mesh", "mesh.msh"), ("trees", "trees-base/trees.nc"),
                       ("resect", "trees-base/resect-base/trees.nc"),
                       ("homogenize", "trees-base/healthy/homogenize-base/homogenized.nc"),
                       ("perfuse", "trees-base/resect-base/homogenize-base/perfuse-base/perfusion.nc"),
                       ("grow", f"{grow}/growth.nc")):
        declared = {p.name for p in OUTPUTS[step].at(run / main).paths()}
        folder = (run / main).parent
        found = {p.name for p in folder.iterdir() if p.is_file() or p.name in declared}
        assert found == declared, (step, found ^ declared)
    # the DOLFINx steps ran on their rule's threads (2) as MPI ranks (above 2 x min_cells_per_rank cells)
    with xr.open_dataset(run / "trees-base/resect-base/homogenize-base/perfuse-base/perfusion.nc") as p, \
            xr.open_dataset(run / grow / "growth.nc") as g:
        assert p.attrs["mpi_ranks"] == 2 and g.attrs["mpi_ranks"] == 2
    assert sorted(p.name for p in (run / grow / "remodelled-trees").iterdir() if not p.name.startswith(".")) == [
        "trees-t0h.nc", "trees-t0h.vtp", "trees-t4h.nc", "trees-t4h.vtp"]
    study = wd / "results/default/study/study.nc"
    with xr.open_dataset(study) as ds:
        assert ds["volume"].dims == ("growth.k_plus", "time_h")
        assert list(ds["growth.k_plus"].values) == [0.01, 0.02]
        assert ds["q_supply_histogram"].sizes["bin"] == 150
        v = ds["volume"].values
        assert np.all(v[:, -1] > v[:, 0]) and v[1, -1] > v[0, -1]     # faster growth, more volume
    # collect and report against an independent reading of each run's growth file
    import csv
    rows = list(csv.DictReader(open(wd / "results/default/study/report.csv")))
    assert [float(r["growth.k_plus"]) for r in rows] == [0.01, 0.02]
    with xr.open_dataset(study) as ds:
        for k, row in zip((0.01, 0.02), rows):
            path = run / grow.replace("k_plus~0.01", f"k_plus~{k:g}") / "growth.nc"
            with xr.open_dataset(path) as g:
                V, theta = g["cell_volume"].values, g["theta"].values
                mean = (theta * V).sum(axis=1) / V.sum()
                sel = ds.sel({"growth.k_plus": k})
                assert np.allclose(sel["theta_mean"].values, mean, rtol=1e-12)
                assert np.allclose(sel["volume_ratio"].values, g["volume"].values / g.attrs["volume_initial"])
                hist = sel["q_supply_histogram"].values
                assert np.allclose(hist.sum(axis=1), 1.0, rtol=1e-12)
                interior = g["on_boundary"].values == 0
                q, w = g["q_supply"].values[-1][interior], V[interior]
                assert sel["q_supply_mean"].values[-1] == pytest.approx(np.average(q, weights=w), rel=1e-12)
                assert sel["q_supply_max"].values[-1] == pytest.approx(q.max(), rel=1e-12)
                ratio_end = float(g["volume"].values[-1]) / g.attrs["volume_initial"]
                assert float(row["volume_ratio_end"]) == pytest.approx(ratio_end, rel=1e-9)
                assert float(row["theta_mean_end"]) == pytest.approx(mean[-1], rel=1e-9)
    assert "| growth.k_plus |" in (wd / "results/default/study/report.md").read_text()
    assert (wd / "results/default/study/report-volume.png").exists()
    assert (wd / "results/default/logs/mesh-base/mesh.log").read_text().count("meshed disk") == 1
    assert (wd / "results/default/benchmarks/mesh-base/trees-base/trees.tsv").exists()
    _assert_every_job_stayed_within_its_memory_request(wd / "results/default")
    _assert_the_html_report_shows_the_figures(wd)
    assert "Nothing to be done" in _snakemake(wd, "-n").stdout
    assert "Nothing to be done" in _snakemake(wd, "-n", "--config", "resources={mem_factor: 3.0}").stdout

    def edit(section, values, run=True):
        """Change the config and list what would rerun; then bring the study up to date (``run``) or put the
        config back (so that every edit is counted against the same finished study)."""
        path = wd / "config/config.yaml"
        before = path.read_text()
        cfg = yaml.safe_load(before)
        cfg.setdefault(section, {}).update(values)
        path.write_text(yaml.safe_dump(cfg))
        dry = _snakemake(wd, "-n")
        if run:
            _snakemake(wd)
        else:
            path.write_text(before)
        return _job_counts(dry.stdout)

    tail = {"grow": 2, "collect": 1, "report": 1, "all": 1}
    assert edit("growth", {"E": 6.0}) == tail
    assert edit("growth", {"output_times_h": [0.0, 2.0]}) == tail      # no stale outputs of the old times
    assert sorted(p.name for p in (run / grow / "remodelled-trees").iterdir() if not p.name.startswith(".")) == [
        "trees-t0h.nc", "trees-t0h.vtp", "trees-t2h.nc", "trees-t2h.vtp"]
    assert edit("resection", {"inflow_factor": 3.0}, run=False) == {"resect": 1, "homogenize": 1, "perfuse": 1,
                                                                    **tail}
    assert edit("homogenization", {"av_radius": 4.0}, run=False) == {"homogenize": 2, "perfuse": 2, **tail}
    assert edit("perfusion", {"degree": 2}, run=False) == {"perfuse": 2, **tail}
    assert edit("trees", {"seed": 2}, run=False) == {"trees": 1, "resect": 1, "homogenize": 2, "perfuse": 2,
                                                     **tail}
    assert edit("domain", {"mesh_size": 0.8}, run=False) == {"mesh": 1, "trees": 1, "resect": 1, "homogenize": 2,
                                                             "perfuse": 2, **tail}
    assert "Nothing to be done" in _snakemake(wd, "-n").stdout         # a config put back reruns nothing


#: injected into a copy of the HTML report: console errors and uncaught exceptions are logged with a marker
#: (before the report's own scripts); after loading, Study > figures > the eye of report-volume.png is clicked
WATCH = """<script>
const _error = console.error;
console.error = (...a) => { console.log("REPORT-CONSOLE-ERROR " + a.join(" ")); _error(...a); };
window.addEventListener("error", e => console.log("REPORT-UNCAUGHT " + e.message));
</script>"""
CLICK = """<script>
const find = t => [...document.querySelectorAll("a,span,td,div,li")].reverse()
                      .find(e => e.textContent.trim() === t);
const hit = e => e.dispatchEvent(new MouseEvent("click", {bubbles: true}));
setTimeout(() => hit(find("Study")), 500);
setTimeout(() => hit(find("figures")), 1500);
setTimeout(() => { const td = find("results/default/study/report-volume.png");
                   hit(td.parentElement.querySelectorAll("a")[0]); console.log("REPORT-SHOWN volume"); }, 2500);
</script>"""


def _assert_the_html_report_shows_the_figures(wd: Path):
    """`snakemake --report` (the README's command) embeds the study's and every run's figures; headless Chromium
    loads it without a console error, and once the volume figure is opened the screenshot shows its curves
    (matplotlib's first two line colours) on the right of the page."""
    import matplotlib.image
    _snakemake(wd, "--report", "report.html")
    html = (wd / "report.html").read_text()
    for name in ("report-volume.png", "report-main-effects.png", "report-histograms.png", "report.csv", "cut.png",
                 "trees-resection.png", "perfusion.png", "growth-volume.png", "growth-sections.png",
                 "growth-orphaned.png", "growth-regrowth-histograms.png"):
        assert name in html, name
    head, tail = html.split("<head>", 1)
    body, end = tail.rsplit("</body>", 1)
    (wd / "watched.html").write_text(head + "<head>" + WATCH + body + CLICK + "</body>" + end)
    shot = wd / "report.png"
    proc = subprocess.run(["chromium", "--headless=new", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                           "--window-size=1400,1000", "--virtual-time-budget=8000", "--enable-logging=stderr",
                           "--v=0", f"--screenshot={shot}", (wd / "watched.html").as_uri()],
                          capture_output=True, text=True, timeout=180)
    console = [line for line in proc.stderr.splitlines() if ":CONSOLE" in line]
    assert not [c for c in console if "REPORT-CONSOLE-ERROR" in c or "REPORT-UNCAUGHT" in c], console
    assert any("REPORT-SHOWN volume" in c for c in console), proc.stderr[-2000:]
    rgb = (matplotlib.image.imread(shot)[:, 450:, :3] * 255).round().astype(int)     # right of the menu
    for colour in ((31, 119, 180), (255, 127, 14)):                  # the two runs' curves (C0, C1)
        assert (np.abs(rgb - colour).max(axis=-1) <= 12).sum() > 200, colour


def _assert_every_job_stayed_within_its_memory_request(study_dir: Path):
    """Each job's peak RSS (its Snakemake benchmark file) is below the mem_mb its rule requested."""
    import csv
    from liverstudy import config as lsconfig
    from liverstudy.study import resources
    from liverstudy.study.sweep import values_of_path
    base = lsconfig.load(next((study_dir / "config").glob("*.yaml")), ["resources.min_mem_mb=1"])  # the fit
    tsvs = sorted(study_dir.rglob("benchmarks/**/*.tsv"))
    assert {t.stem for t in tsvs} == set(resources.FEATURES)
    for tsv in tsvs:
        cfg = lsconfig.apply_sets(base, values_of_path(tsv.relative_to(study_dir)))
        ranks = resources.ranks_of(tsv.stem, cfg, threads=2)           # the rules' threads
        requested = resources.estimate(tsv.stem, cfg, n_runs=2, ranks=ranks).mem_mb
        used = float(next(csv.DictReader(tsv.open(), delimiter="\t"))["max_rss"])
        assert used < requested, (str(tsv), used, requested)


def test_a_job_larger_than_the_node_stops_the_study_before_any_job(tmp_path):
    proc = _snakemake(_workdir(tmp_path, dict(BASE, resources={"node_mem_mb": 150})), "-n", check=False)
    assert proc.returncode != 0
    assert re.search(r"rule \w+: estimated peak memory [\d,]+ MB exceeds resources.node_mem_mb = 150 MB",
                     proc.stdout + proc.stderr)


def test_an_interrupted_study_resumes_and_redoes_only_what_is_missing(tmp_path):
    import os
    import signal
    import time

    wd = _workdir(tmp_path, dict(BASE, study={"sweep": {"growth.k_plus": [0.01, 0.02]}},
                                 growth={"t_end_h": 100.0, "output_times_h": [0.0, 100.0]}))
    # Ctrl-C in a shell: Snakemake starts with the default SIGINT action, whatever this process inherited
    proc = subprocess.Popen([str(SNAKEMAKE), "--cores", "1"], cwd=wd, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 300
    # with one core the second growth job starts once the first is done and booked: interrupt it inside its growth
    # loop (its log says "growth: "), past the start-up (MPI and PETSc initialisation), where Ctrl-C stops it
    while time.time() < deadline and proc.poll() is None and _growing(wd / "results") < 2:
        time.sleep(0.05)
    assert proc.poll() is None, "Snakemake ended before the second growth job could be interrupted"
    os.killpg(proc.pid, signal.SIGINT)
    proc.wait(timeout=120)
    growth = sorted((wd / "results").glob("**/grow-*/growth.nc"))
    assert len(growth) == 1, "interrupted too late or too early"
    perfusion = list((wd / "results").glob("**/perfusion.nc"))
    dry = _job_counts(_snakemake(wd, "-n", "--rerun-incomplete").stdout)
    expected = {"perfuse": 2 - len(perfusion), "grow": 2 - len(growth), "collect": 1, "report": 1, "all": 1}
    assert dry == {k: v for k, v in expected.items() if v}      # nothing that finished is redone
    # the partial report: the finished run, the other named as missing
    _snakemake(wd, "report_partial")
    partial = (wd / "results/default/study/partial/report.md").read_text()
    done = "0.01" if "k_plus~0.01" in str(growth[0]) else "0.02"
    missing = "0.02" if done == "0.01" else "0.01"
    assert "1 runs; swept: growth.k_plus." in partial
    assert "## Missing runs\n\nA partial study: 1 of the 2 runs" in partial
    assert f"| growth.k_plus |\n|---:|\n| {missing} |" in partial
    # its HTML report: the partial tables and figures and the finished run's pictures, nothing of the other
    _snakemake(wd, "report_partial_html", "--report", "partial.html")
    html = (wd / "partial.html").read_text()
    for name in ("study/partial/report.md", "study/partial/report-volume.png", "perfusion.png",
                 "growth-volume.png"):
        assert name in html, name
    assert f"grow-k_plus~{done}" in html and f"grow-k_plus~{missing}" not in html
    assert _job_counts(_snakemake(wd, "-n", "--rerun-incomplete").stdout) == dry     # it changed nothing
    # it reports the files there and schedules nothing upstream, even where a parameter has changed since
    config = wd / "config" / "config.yaml"
    kept = config.read_text()
    config.write_text(yaml.safe_dump(dict(yaml.safe_load(kept), perfusion={"pressure_tolerance": 1.5})))
    assert _job_counts(_snakemake(wd, "report_partial", "-n", "--forcerun", "collect_partial").stdout) == {
        "collect_partial": 1, "report_partial": 1}
    config.write_text(kept)
    _snakemake(wd, "--rerun-incomplete")
    assert len(list((wd / "results").glob("**/grow-*/growth.nc"))) == 2
    assert (wd / "results/default/study/report.md").exists()
    assert (wd / "results/default/logs/mesh-base/mesh.log").read_text().count("meshed disk") == 1


def _files(root: Path, name: str) -> list[str]:
    """The files called ``name`` below ``root`` while a running study creates and removes folders there."""
    import os
    return [os.path.join(folder, name) for folder, _, files in os.walk(root) if name in files]


def _growing(root: Path) -> int:
    """How many growth jobs below ``root`` have begun their growth loop (their log has its first line)."""
    n = 0
    for log in _files(root, "grow.log"):
        try:
            n += "growth: " in Path(log).read_text()
        except FileNotFoundError:       # a folder removed while we look
            pass
    return n


def _new_log(root: Path, rule: str, since: float) -> bool:
    """A ``<rule>.log`` below ``root`` written after ``since`` (a job of ``rule`` has started), while a running
    study creates and removes folders there (os.walk skips a folder that vanishes; Path.glob raises)."""
    import os
    for folder, _, files in os.walk(root):
        try:
            if f"{rule}.log" in files and os.stat(os.path.join(folder, f"{rule}.log")).st_mtime >= since:
                return True
        except FileNotFoundError:
            pass
    return False


def _disk_permeability(forest, segs, centres, R, eta=3.6e-6):
    """K = pi / (8 eta pi R^2 x 1 mm) sum r^4 dx (x) dx / l over ``segs``: the trees fill the 1 mm slab, so
    l is the segment's 3D length and dx its in-plane part, both cut to t1 - t0 of the segment, where
    [t0, t1] are the roots of |p0 + t d - c|^2 = R^2 in the plane, clamped to [0, 1]."""
    s = np.flatnonzero(segs)
    p0, p1 = forest.position[forest.parent[s]], forest.position[s]
    d = p1[:, :2] - p0[:, :2]
    length = np.linalg.norm(p1 - p0, axis=1)
    w = (p0[None, :, :2] - centres[:, None, :])
    a, b, c = (d * d).sum(1)[None, :], 2 * (w * d[None]).sum(2), (w * w).sum(2) - R**2
    disc = np.maximum(b**2 - 4 * a * c, 0.0)
    t0, t1 = (-b - np.sqrt(disc)) / (2 * a), (-b + np.sqrt(disc)) / (2 * a)
    inside = np.clip(np.minimum(t1, 1.0) - np.maximum(t0, 0.0), 0.0, None)
    weight = forest.radius[s][None, :] ** 4 * inside / length[None, :]
    return np.pi / (8 * eta * np.pi * R**2) * np.einsum("cs,si,sj->cij", weight, d, d)


def test_a_cut_runs_through_the_whole_pipeline(tmp_path):
    """Disk cut at x > 3 mm, inflow x 1.5: every number the cut should leave, read back independently."""
    from scipy.spatial import cKDTree

    from liverstudy.io.forest_files import read_forest
    from liverstudy.io.mesh_files import read_mesh
    cfg = dict(BASE, resection={"plane": {"point": [3.0, 0.0, 0.0], "normal": [1.0, 0.0, 0.0]},
                                "inflow_factor": 1.5})
    wd = _workdir(tmp_path, cfg)
    _snakemake(wd)
    base = wd / "results/default/mesh-base"
    healthy, remnant = read_mesh(base / "mesh.msh"), read_mesh(base / "trees-base/resect-base/mesh.msh")
    # the remnant's cells are the healthy cells left of the plane, found by their centroids
    keep = np.flatnonzero(healthy.centroids()[:, 0] <= 3.0)
    dist, src = cKDTree(healthy.centroids()).query(remnant.centroids())
    assert dist.max() < 1e-9 and sorted(src.tolist()) == keep.tolist()
    assert remnant.volume() == pytest.approx(healthy.cell_volumes()[keep].sum(), rel=1e-12)
    # growth compares against the healthy q_supply at the same material points
    grow = base / "trees-base/resect-base/homogenize-base/perfuse-base/grow-base/growth.nc"
    ref = base / "trees-base/healthy/homogenize-base/perfuse-base/perfusion.nc"
    with xr.open_dataset(grow) as g, xr.open_dataset(ref) as h:
        assert np.array_equal(g["q_equi"].values, h["q_supply"].values[src])
        assert g["volume"].values[-1] > g["volume"].values[0]
    # the resected forest: flows, sealed ends, orphans
    before = read_forest(base / "trees-base/trees.nc")
    after = read_forest(base / "trees-base/resect-base/trees.nc")
    assert np.all(after.position[:, 0] <= 3.0)
    kids = np.bincount(after.parent[after.parent >= 0], minlength=after.n_nodes)
    for i, t in enumerate(after.trees):
        mine = (after.tree == i) & after.active & (after.parent >= 0)
        leaves = mine & (kids == 0)
        q = after.flow[leaves]
        terminal = q > 0
        want = before.trees[i].flow * (1.5 if t.kind == "supply" else 1.0)
        assert q[terminal].sum() == pytest.approx(want, rel=1e-12)          # all of it reaches the terminals
        assert np.allclose(q[terminal], want / terminal.sum(), rtol=1e-12)   # spread evenly
        assert np.all(q[~terminal] == 0.0)                                  # sealed ends carry nothing
        inner = np.flatnonzero(mine & (kids > 0))
        child_sum = np.bincount(after.parent[mine], weights=after.flow[mine], minlength=after.n_nodes)
        assert np.allclose(after.flow[inner], child_sum[inner], rtol=1e-12)   # Kirchhoff on the active part
        orphans = (after.tree == i) & ~after.active & (after.parent >= 0)
        assert np.all(after.flow[orphans] == 0.0)
        sign = -1.0 if t.kind == "supply" else 1.0            # vasodilation: back at the tree's pressure drop
        assert np.allclose(after.pressure[leaves][terminal], t.root_pressure + sign * t.pressure_drop, rtol=1e-10)
    assert (~after.active).any()                            # the cut left orphans to check
    assert np.sum(np.abs(after.position[:, 0] - 3.0) < 1e-12) >= 2     # cut vessels end on the plane
    # K of the remnant holds the active, flowing lower vessels only (clipped to each AV in closed form)
    cells = remnant.centroids()[:, :2]
    orphans_seen = False
    for kind in ("supply", "drain"):
        with xr.open_dataset(grow.parents[2] / "homogenized.nc") as h:
            K = h[f"K_{kind}"].values
        mine = np.isin(after.tree, [i for i, t in enumerate(after.trees) if t.kind == kind])
        lower = mine & (after.parent >= 0) & (after.radius <= 0.3)
        flowing = lower & after.active & (after.flow > 0)
        K_active = _disk_permeability(after, flowing, cells, 5.0)
        assert np.abs(K - K_active).max() < 1e-10 * np.abs(K_active).max()
        if (lower & ~after.active).any():                   # orphans would have shown
            K_all = _disk_permeability(after, lower, cells, 5.0)
            assert np.abs(K_all - K_active).max() > 1e-3 * np.abs(K_active).max()
            orphans_seen = True
    assert orphans_seen
    moved = read_forest(grow.parent / "remodelled-trees/trees-t4h.nc")
    assert np.array_equal(moved.active, after.active)
    assert np.all(moved.flow[~moved.active & (moved.parent >= 0)] == 0)


def test_a_configfile_stands_alone_and_command_line_values_are_typed(tmp_path):
    wd = _workdir(tmp_path, dict(BASE, study={"sweep": {"homogenization.av_radius": [1.0, 5.0],
                                                        "growth.k_plus": [0.01, 0.02]}}))
    assert _job_counts(_snakemake(wd, "-n", "stage_grow").stdout)["grow"] == 4
    (wd / "mine.yaml").write_text(yaml.safe_dump(dict(BASE, study={"name": "mine", "sweep": {}})))
    counts = _job_counts(_snakemake(wd, "-n", "stage_grow", "--configfile", "mine.yaml").stdout)
    assert counts["grow"] == 1 and counts["homogenize"] == 2     # one run (both branches), no inherited sweep
    out = _snakemake(wd, "-n", "stage_grow", "--config", "growth={t_end_h: 20, output_times_h: [0, 20]}").stdout
    assert _job_counts(out)["grow"] == 4


def test_every_swept_combination_is_checked_before_any_job(tmp_path):
    wd = _workdir(tmp_path, dict(BASE, study={"sweep": {"growth.dt_h": [2.0, 3.0]}}))   # t_end_h 4
    proc = _snakemake(wd, "-n", check=False)
    assert proc.returncode != 0
    assert "'growth.t_end_h' = 4 is not a multiple of 'growth.dt_h' = 3" in proc.stdout + proc.stderr
    assert "growth.dt_h': 3.0" in proc.stdout + proc.stderr          # names the run


def _nc_data(root: Path) -> dict:
    """Every netCDF file below root, as data without wall-time variables (path relative to root -> Dataset)."""
    out = {}
    for f in sorted(root.glob("**/*.nc")):
        with xr.open_dataset(f) as ds:
            wall = [v for v in ds.data_vars if v.endswith("seconds") or v == "total_time_s"]   # wall times
            out[str(f.relative_to(root))] = ds.drop_vars(wall).load()
    return out


KILL_CFG = dict(BASE, study={"sweep": {"growth.k_plus": [0.01, 0.02]}},
                growth={"t_end_h": 20.0, "output_times_h": [0.0, 20.0]})


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    wd = _workdir(tmp_path_factory.mktemp("whole"), KILL_CFG)
    _snakemake(wd)
    return _nc_data(wd / "results")


KILLED_RULES = ("mesh", "trees", "resect", "homogenize", "perfuse", "grow", "collect", "report")


def test_kill_9_during_each_rule_then_the_readme_resume_reproduces_the_study(tmp_path, uninterrupted):
    """Snakemake killed hard while a job of each rule runs in turn, each time followed by --unlock and the
    README's resume command: every .nc file holds the same data as an uninterrupted run, and no temporary
    folder is left."""
    import os
    import signal
    import time
    wd = _workdir(tmp_path, KILL_CFG)
    results = wd / "results/default"                 # logs/<run folders>/<rule>.log, study/logs/<rule>.log
    for rule in KILLED_RULES:
        started = time.time()
        proc = subprocess.Popen([str(SNAKEMAKE), "--cores", "2", "--rerun-incomplete"], cwd=wd,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        deadline = started + 300
        while time.time() < deadline and proc.poll() is None and not _new_log(results, rule, started):
            time.sleep(0.05)
        time.sleep(0.3)                            # inside the job
        assert proc.poll() is None, f"Snakemake ended before a {rule} job could be killed"
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=60)
        assert not (results / "study/report.md").exists(), f"killed too late for {rule}"
        locked = _snakemake(wd, "--rerun-incomplete", check=False)
        assert locked.returncode != 0 and "cannot be locked" in locked.stdout + locked.stderr
        _snakemake(wd, "--unlock")
    _snakemake(wd, "--rerun-incomplete")
    done = _nc_data(wd / "results")
    assert sorted(done) == sorted(uninterrupted) and len(done) >= 10
    for name, ds in uninterrupted.items():
        assert ds.equals(done[name]), name
    assert not list((wd / "results").glob("**/.*.partial-*"))


def test_the_liver_study_regrows_to_300_h_at_the_papers_time_step_on_two_tree_seeds(tmp_path):
    """config/liver.yaml (three trees, segments II + III cut, dt 15 h, 300 h) on a coarser organ and smaller
    trees, swept over two tree seeds: both regrow to 300 h without a mechanics failure, towards the healthy
    volume, and every step conserves mass."""
    cfg = yaml.safe_load((ROOT / "config/liver.yaml").read_text())
    terminals = 3000
    for net in cfg["trees"]["networks"].values():
        net["terminals"] = terminals
    cfg["domain"]["mesh_size"] = 10.0
    cfg["homogenization"].update(av_radius=10.0, r_thresh=round(0.2 * (890782 / terminals) ** (1 / 3), 3))
    cfg["study"] = {"name": "liver-seeds", "sweep": {"trees.seed": [1, 2]}}
    assert cfg["growth"]["dt_h"] == 15.0 and cfg["growth"]["t_end_h"] == 300.0
    wd = _workdir(tmp_path, cfg)
    _snakemake(wd, "stage_grow")
    runs = sorted((wd / "results/liver-seeds").glob("**/grow-*/growth.nc"))
    assert len(runs) == 2 and {p.parts[-6] for p in runs} == {"trees-seed~1", "trees-seed~2"}
    import csv
    for path in runs:
        with xr.open_dataset(path) as g:
            assert list(g["time_h"].values) == [0.0, 45.0, 150.0, 300.0]
            assert list(g["step_time_h"].values) == [15.0 * n for n in range(21)]
            assert np.all(np.diff(g["step_volume"].values) > 0)
            assert np.abs(g["step_mass_balance"].values).max() < 1e-8
            theta = g["theta"].values[-1]
            assert theta.min() >= 1.0 - 1e-12 and theta.max() <= cfg["growth"]["theta_plus"]
        rows = list(csv.DictReader(open(path.parent / "growth-summary.csv")))
        percent = [float(r["volume_percent"]) for r in rows[1:]]          # rows[0]: the full liver
        assert 70.0 < percent[0] < 90.0 and 95.0 < percent[-1] < 115.0, percent


def test_a_sweep_over_cut_plans_builds_the_healthy_branch_once_and_a_new_plan_reruns_nothing(tmp_path):
    """Three plane plans on the disk (one tilted about its point): one mesh, one forest, three resect jobs
    (resect-plan~<name>), one healthy homogenize/perfuse; a fourth plan added to resection.plans and the sweep
    adds exactly its own jobs."""
    plans = {"west": {"plane": {"point": [3.0, 0.0, 0.0], "normal": [1.0, 0.0, 0.0]}},
             "far-west": {"plane": {"point": [6.0, 0.0, 0.0], "normal": [1.0, 0.0, 0.0]}},
             "tilted": {"plane": {"point": [3.0, 0.0, 0.0], "normal": [1.0, 0.0, 0.0]}, "tilt_deg": 20.0,
                        "azimuth_deg": 90.0, "offset": 1.5}}
    cfg = dict(BASE, resection={"plans": plans, "inflow_factor": 1.5, "min_remnant_fraction": 0.7},
               study={"sweep": {"resection.plan": ["west", "far-west", "tilted"]}})
    wd = _workdir(tmp_path, cfg)
    assert _job_counts(_snakemake(wd, "-n", "stage_perfuse").stdout) == {
        "mesh": 1, "trees": 1, "resect": 3, "homogenize": 4, "perfuse": 4, "stage_perfuse": 1}
    _snakemake(wd, "stage_resect")
    folders = sorted(p.name for p in (wd / "results/default/mesh-base/trees-base").glob("resect-*"))
    assert folders == ["resect-plan~far-west", "resect-plan~tilted", "resect-plan~west"]
    import json
    tilted = json.loads((wd / "results/default/mesh-base/trees-base/resect-plan~tilted/mesh.json").read_text())
    assert tilted["cut"]["plan"] == "tilted"
    # n = x: e1 = x cross y = z, e2 = x cross z = -y; azimuth 90 tilts towards -y
    assert np.allclose(tilted["cut"]["normal"], [np.cos(np.radians(20)), -np.sin(np.radians(20)), 0.0])
    plans["east"] = {"plane": {"point": [-3.0, 0.0, 0.0], "normal": [-1.0, 0.0, 0.0]}}
    cfg = dict(cfg, resection={"plans": plans, "inflow_factor": 1.5, "min_remnant_fraction": 0.7},
               study={"sweep": {"resection.plan": ["west", "far-west", "tilted", "east"]}})
    (wd / "config/config.yaml").write_text(yaml.safe_dump(cfg))
    assert _job_counts(_snakemake(wd, "-n", "stage_resect").stdout) == {"resect": 1, "stage_resect": 1}
    _snakemake(wd)                          # the whole study: one report row per plan, legends by name
    import csv
    rows = {r["resection.plan"]: r for r in csv.DictReader(open(wd / "results/default/study/report.csv"))}
    assert set(rows) == {"west", "far-west", "tilted", "east"}
    # the disk minus the circular segment beyond x = 3 (r = 10): staircase cut of 1 mm cells, within 2 points
    segment = 100 * np.arccos(0.3) - 3 * np.sqrt(91)
    assert float(rows["west"]["remnant_percent"]) == pytest.approx(100 * (1 - segment / (100 * np.pi)), abs=2.0)
    assert float(rows["far-west"]["remnant_percent"]) > float(rows["west"]["remnant_percent"])
    for r in rows.values():
        assert float(r["volume_percent_end"]) > float(r["remnant_percent"])
        assert 0.0 <= float(r["orphaned_percent_0"]) < 100.0 and float(r["theta_max_end"]) >= 1.0
    # report.md ranks the plans by the volume at the last output time and names those below 70 %
    md = (wd / "results/default/study/report.md").read_text().split("## Cut plans")[1].split("\n## ")[0]
    table = [line.split("|")[1:-1] for line in md.splitlines() if line.startswith("| ") and "rank" not in line]
    ranked = sorted(rows, key=lambda k: -float(rows[k]["volume_percent_end"]))
    assert [c[1].strip() for c in table] == ranked and [c[0].strip() for c in table] == ["1", "2", "3", "4"]
    low = sorted(k for k in rows if float(rows[k]["remnant_percent"]) < 70.0)
    assert low and f"resection.min_remnant_fraction): {', '.join(k for k in ranked if k in low)}." in md
    # a 4 h run: no volume at 45 h, and 90 % of the disk reached only by plans that start above it
    for name, r in rows.items():
        assert r["volume_percent_45h"] == "nan"
        assert (r["time_to_90_percent_h"] == "0.0") == (float(r["remnant_percent"]) >= 90.0), name
    assert "not reached" in md and "| – |" in md
    # resected volume and hyperperfusion at t = 0 against each plan's growth file
    for name, r in rows.items():
        grown = next((wd / "results/default").glob(f"**/resect-plan~{name}/**/growth.nc"))
        with xr.open_dataset(grown) as g:
            V, fed = g["cell_volume"].values, g["q_equi"].values > 0
            q, q_equi = g["q_supply"].values[0][fed], g["q_equi"].values[fed]
            ratio = q / q_equi
            interior = g["on_boundary"].values[fed] == 0
            assert float(r["hyperperfusion_mean_0"]) == pytest.approx((q * V[fed]).sum() / (q_equi * V[fed]).sum(),
                                                                      rel=1e-9)
            assert float(r["hyperperfusion_max_0"]) == pytest.approx(ratio[interior].max(), rel=1e-9)
            # the 99th volume percentile: at least 99 % of the interior volume at or below it, less than 99 % below
            p99, vi, ri = float(r["hyperperfusion_p99_0"]), V[fed][interior], ratio[interior]
            assert vi[ri <= p99].sum() >= 0.99 * vi.sum() > vi[ri < p99].sum()
            full = g.attrs["full_volume"]
            assert float(r["resected_volume"]) == pytest.approx(full - float(g["volume"][0]), rel=1e-9)


def test_a_sweep_over_the_number_of_compartments_shares_the_trees_and_reports_both(tmp_path):
    """An artery, a portal vein and a hepatic vein in an ellipsoid cut at x > 4 mm, homogenization.compartments
    swept: one mesh, one forest, two homogenize/perfuse/grow branches; per_tree perfuses four compartments
    whose supply inflows add up to the q_supply that drives growth; the report compares both values."""
    import csv
    nets = {"artery": {"kind": "supply", "flow": 40.0, "root_pressure": 1.0, "pressure_drop": 0.9},
            "portal": {"kind": "supply", "flow": 160.0, "root_pressure": 0.3, "pressure_drop": 0.2},
            "vein": {"kind": "drain", "flow": 200.0, "root_pressure": 0.0, "pressure_drop": 0.05}}
    for net in nets.values():
        net["terminals"] = 150
    cfg = dict(BASE, domain={"kind": "ellipsoid", "semi_axes": [10.0, 8.0, 6.0], "mesh_size": 2.0},
               trees={"annealing": {"rounds": 1}, "networks": nets},
               resection={"plane": {"point": [4.0, 0.0, 0.0], "normal": [1.0, 0.0, 0.0]}},
               homogenization={"av_radius": 4.0, "r_thresh": 0.25},
               study={"sweep": {"homogenization.compartments": ["lumped", "per_tree"]}})
    wd = _workdir(tmp_path, cfg)
    counts = _job_counts(_snakemake(wd, "-n").stdout)
    assert {k: counts[k] for k in ("mesh", "trees", "homogenize", "perfuse", "grow")} == {
        "mesh": 1, "trees": 1, "homogenize": 4, "perfuse": 4, "grow": 2}
    _snakemake(wd)
    run = wd / "results/default/mesh-base/trees-base/resect-base"
    with xr.open_dataset(run / "homogenize-compartments~per_tree/perfuse-base/perfusion.nc") as p, \
            xr.open_dataset(run / "homogenize-compartments~lumped/perfuse-base/perfusion.nc") as q:
        assert p["compartment"].values.tolist() == ["artery", "portal", "micro", "vein"]
        assert q["compartment"].values.tolist() == ["supply", "micro", "drain"]
        scale = float(np.abs(p["q_supply"]).max())
        assert float(np.abs(p["q_artery"] + p["q_portal"] - p["q_supply"]).max()) < 1e-12 * scale
        assert abs(p.attrs["mass_balance_relative"]) < 1e-8
        # the artery's compartment sits at its own, higher pressure level than the portal vein's
        vol = p["cell_volume"].values
        assert np.average(p["p_artery"], weights=vol) > np.average(p["p_portal"], weights=vol) + 0.1
    with xr.open_dataset(run / "homogenize-compartments~per_tree/perfuse-base/grow-base/growth.nc") as g:
        assert g["volume"].values[-1] > g["volume"].values[0]
    rows = list(csv.DictReader(open(wd / "results/default/study/report.csv")))
    assert sorted(r["homogenization.compartments"] for r in rows) == ["lumped", "per_tree"]
