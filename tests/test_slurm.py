"""A study on a real (one-node) SLURM cluster through workflow/profiles/slurm and Snakemake's SLURM executor.

Run by ``make test-slurm`` (``pytest --slurm tests/test_slurm.py``); skipped elsewhere. The executor
checks job states every 40 s after a job ends, so each level of the DAG costs at least that long.
"""
import os
import re
import signal
import subprocess
import time
from collections import Counter

import numpy as np
import pytest
import xarray as xr

from conftest import clean_mpi_env
from slurm_cluster import ClusterUnavailable, SlurmCluster
from test_workflow import BASE, SNAKEMAKE, _job_counts, _nc_data, _snakemake, _workdir

pytestmark = [pytest.mark.slurm, pytest.mark.workflow]

# grow on its rule's 2 threads as 2 MPI ranks (mpirun inside the SLURM allocation): 761 cells, 100 per rank
CFG = dict(BASE, study={"sweep": {"homogenization.av_radius": [4.0, 6.0], "growth.k_plus": [0.01, 0.02]}},
           perfusion={"degree": 1, "min_cells_per_rank": 100})
JOBS = {"mesh": 1, "trees": 1, "resect": 1, "homogenize": 4, "perfuse": 4, "grow": 4, "collect": 1, "report": 1}
# one 2-core node: perfuse on one thread, so that two run at once
SLURM_ARGS = ["--profile", "workflow/profiles/slurm", "--set-threads", "perfuse=1",
              "--slurm-init-seconds-before-status-checks", "5"]


@pytest.fixture(scope="module")
def cluster():
    try:
        c = SlurmCluster().start()
    except ClusterUnavailable as exc:
        pytest.skip(f"SLURM cannot start here: {exc}")
    yield c
    c.stop()


def _slurm_snakemake(cluster, wd, *args, **popen):
    cmd = [str(SNAKEMAKE), *SLURM_ARGS, *args]
    return subprocess.Popen(cmd, cwd=wd, env={**clean_mpi_env(), **cluster.env}, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True, **popen)


def _study(folder, cfg):
    folder.mkdir()
    return _workdir(folder, cfg)


def _rule(job: dict) -> str:
    return job["comment"].removeprefix("rule_").split("_wildcards_")[0]


def _jobs_since(cluster, first_id: int) -> list[dict]:
    return [j for j in cluster.jobs() if j["id"] >= first_id]


def test_a_study_runs_as_slurm_jobs_resumes_after_an_interrupt_and_equals_the_local_run(cluster, tmp_path):
    local = _study(tmp_path / "local", CFG)
    _snakemake(local, "--set-threads", "perfuse=1")          # the same ranks per job as on the cluster

    wd = _study(tmp_path / "slurm", CFG)
    first = max([j["id"] for j in cluster.jobs()], default=0) + 1
    # run 1: interrupted (Ctrl-C) once the trees job has finished; Snakemake cancels what runs
    proc = _slurm_snakemake(cluster, wd, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 600
    while time.time() < deadline and proc.poll() is None:
        if any(_rule(j) == "trees" and j["state"] == "COMPLETED" for j in _jobs_since(cluster, first)):
            break
        time.sleep(1.0)
    assert proc.poll() is None, "Snakemake ended before it could be interrupted:\n" + proc.stdout.read()
    time.sleep(2.0)
    os.killpg(proc.pid, signal.SIGINT)
    out1, _ = proc.communicate(timeout=300)
    assert not (wd / "results/default/study/report.md").exists(), "interrupted too late"
    while cluster.run("squeue", "-h").strip():            # cancelled jobs leave the queue
        time.sleep(0.5)
    run1 = _jobs_since(cluster, first)
    done1 = Counter(_rule(j) for j in run1 if j["state"] == "COMPLETED")
    assert done1["mesh"] == 1 and done1["trees"] == 1 and not done1["grow"], run1

    # run 2: the same command resumes with only the jobs that did not finish
    second = max(j["id"] for j in run1) + 1
    proc = _slurm_snakemake(cluster, wd)
    out2, _ = proc.communicate(timeout=1200)
    assert proc.returncode == 0, out2[-5000:]
    missing = {rule: n - done1[rule] for rule, n in JOBS.items() if n - done1[rule]}
    assert {k: v for k, v in _job_counts(out2).items() if k != "all"} == missing

    # every rule instance ran as a SLURM job, once
    run2 = _jobs_since(cluster, second)
    assert all(j["state"] == "COMPLETED" for j in run2), run2
    assert Counter(_rule(j) for j in run2) == Counter(missing)
    assert done1 + Counter(_rule(j) for j in run2) == Counter(JOBS)
    submitted = re.findall(r"submitted with SLURM jobid \d+ \(log: \S+/\.snakemake/slurm_logs/rule_", out2)
    assert len(submitted) == sum(missing.values())
    print("\nSLURM jobs (rule, id, state, elapsed s, MaxRSS MB):")
    for j in run1 + run2:
        print(f"  {_rule(j):<11} {j['id']:>4} {j['state']:<10} {j['elapsed_s']:>4} {j['max_rss_mb']:8.1f}")

    grown = sorted((wd / "results").glob("**/growth.nc"))
    assert len(grown) == 4
    for path in grown:
        with xr.open_dataset(path) as g:
            assert g.attrs["mpi_ranks"] == 2, path

    # the same numbers as on the local executor, file by file
    remote, reference = _nc_data(wd / "results"), _nc_data(local / "results")
    assert sorted(remote) == sorted(reference) and len(reference) >= 15
    for name, ds in reference.items():
        for var in ds.data_vars:
            a, b = ds[var].values, remote[name][var].values
            # solver iterations: both runs partition alike (compat pins PT-Scotch to one thread) and agree to
            # 1e-14, not bitwise (MPI under SLURM), which may move a GMRES count by one here and there
            if var.endswith("_iterations"):
                assert np.all(np.abs(a - b) <= 2), f"{name}:{var}: {a} vs {b}"
            elif np.issubdtype(a.dtype, np.number):
                np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-12, err_msg=f"{name}:{var}")
            else:
                assert (a == b).all(), f"{name}:{var}"


def test_a_failing_slurm_job_names_its_log_and_error(cluster, tmp_path):
    bad = tmp_path / "organ.stl"      # a box without its lid: reads as a surface, but encloses nothing
    corners = 60.0 * np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                               [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]])
    faces = [[0, 2, 1], [0, 3, 2], [0, 1, 5], [0, 5, 4], [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4],
             [3, 4, 7]]
    bad.write_text("solid organ\n" + "".join(
        "facet normal 0 0 0\nouter loop\n" + "".join(f"vertex {x} {y} {z}\n" for x, y, z in corners[f])
        + "endloop\nendfacet\n" for f in faces) + "endsolid organ\n")
    cfg = dict(BASE, domain={"kind": "surface", "surface": str(bad), "mesh_size": 2.0})
    wd = _study(tmp_path / "wd", cfg)
    proc = _slurm_snakemake(cluster, wd, "--retries", "0", "stage_mesh")
    out, _ = proc.communicate(timeout=600)
    assert proc.returncode != 0
    assert "Error in rule mesh" in out
    assert "results/default/logs/mesh-base/mesh.log" in out                 # the step's own log ...
    assert re.search(r"\.snakemake/slurm_logs/rule_mesh/\S*\d+\.log", out)   # ... and SLURM's
    assert "organ.stl" in out and "mesh failed" in out                      # the error itself (show-failed-logs)
    assert [j["state"] for j in cluster.jobs() if j["comment"].startswith("rule_mesh")][-1] == "FAILED"


def test_a_job_larger_than_the_node_stops_the_study_before_submission(cluster, tmp_path):
    cfg = dict(BASE, domain={"kind": "disk", "radius": 10.0, "mesh_size": 0.05})     # about 290k triangles
    wd = _study(tmp_path / "wd", cfg)
    before = len(cluster.jobs())
    proc = _slurm_snakemake(cluster, wd, "--config", "resources={node_mem_mb: 400}")
    out, _ = proc.communicate(timeout=300)
    assert proc.returncode != 0
    assert re.search(r"rule \w+: estimated peak memory [\d,]+ MB exceeds resources.node_mem_mb = 400 MB", out)
    assert len(cluster.jobs()) == before
