"""Sweep folders are canonical, value-local and carry exactly their stage's parameters."""
import pytest

from liverstudy import config as lsconfig
from liverstudy.study import sweep as S


@pytest.mark.parametrize("value, text", [
    (1e-05, "0.00001"), (0.00001, "0.00001"), ("1e-5", "0.00001"), (1, "1"), (1.0, "1"),
    (2.5, "2.5"), (0.1, "0.1"), (1 / 3, "0.3333333333333333"), (1e-30, "1e-30"), (300.0, "300"),
])
def test_number_folders_are_canonical(value, text):
    assert S.segment("homogenize", {"homogenization.av_radius": value}) == f"homogenize-av_radius~{text}"


def test_segment_roundtrip_is_exact():
    for v in (1e-5, 0.1, 1 / 3, 2.0e-3, 123456.789, 7e-12):
        seg = S.segment("grow", {"growth.k_plus": v})
        assert S.parse_segment("grow", seg) == {"growth.k_plus": v}
    assert S.parse_segment("trees", "trees-networks.supply.terminals~100,seed~3") == \
        {"trees.networks.supply.terminals": 100, "trees.seed": 3}


def _folders(sweep):
    cfg = lsconfig.resolve({"study": {"sweep": sweep}})
    return [r.folder("grow") for r in S.grid(cfg)]


def test_adding_a_value_renames_nothing():
    before = _folders({"homogenization.av_radius": [1.0, 5.0], "growth.k_plus": [0.01]})
    after = _folders({"homogenization.av_radius": [0.5, 1.0, 5.0], "growth.k_plus": [0.01, 0.02]})
    assert set(before) < set(after)
    assert len(after) == 6


def test_each_stage_folder_holds_only_its_own_keys():
    cfg = lsconfig.resolve({"study": {"sweep": {"homogenization.av_radius": [1.0, 2.0],
                                                "growth.k_plus": [0.01, 0.02]}}})
    runs = S.grid(cfg)
    assert len(runs) == 4
    assert {r.folder("trees") for r in runs} == {"mesh-base/trees-base"}
    assert len({r.folder("homogenize") for r in runs}) == 2
    assert len({r.folder("grow") for r in runs}) == 4
    assert runs[0].folder("perfuse", resect=S.HEALTHY).split("/")[2] == "healthy"


def test_duplicate_values_are_one_run():
    assert len(_folders({"homogenization.av_radius": [1, 1.0, "1e0"]})) == 1


def test_unsafe_string_value_refused():
    with pytest.raises(lsconfig.ConfigError, match="to name a folder"):
        S.format_value("a/b")


def test_sets_from_folders():
    folders = {"mesh": "mesh-mesh_size~0.25", "trees": "trees-base", "resect": "healthy",
               "homogenize": "homogenize-av_radius~5", "perfuse": "perfuse-base"}
    assert S.sets_for("homogenize", folders) == {"domain.mesh_size": 0.25,
                                                 "homogenization.av_radius": 5.0}
    assert S.sets_for("mesh", folders) == {"domain.mesh_size": 0.25}
    assert S.cli_sets({"domain.mesh_size": 0.25}) == "--set domain.mesh_size=0.25"


def test_code_version_covers_what_each_step_imports():
    """The hash of a step covers every module its front door reaches, and nothing it cannot reach."""
    from liverstudy.study.code import PACKAGE_DIR, module_closure
    from liverstudy.study.workflow import code_version

    def files(step_module):
        return {p.relative_to(PACKAGE_DIR).as_posix() for p in module_closure(step_module)}

    grow = files("liverstudy.grow.step")
    assert {"grow/loop.py", "grow/history.py", "perfuse/problem.py", "perfuse/forms.py", "fem/compat.py",
            "homogenize/coefficients.py", "io/coefficients_files.py", "trees/remodel.py", "logs.py"} <= grow
    assert "trees/annealing.py" not in grow and "homogenize/averaging.py" not in grow
    trees = files("liverstudy.trees.step")
    assert {"trees/repair.py", "trees/annealing.py", "mesh/locate.py", "seeding.py"} <= trees
    assert not any(f.startswith(("fem/", "perfuse/", "grow/")) for f in trees)     # no DOLFINx for trees
    mesh = files("liverstudy.mesh.step")
    assert "mesh/surface_files.py" in mesh and not any(f.startswith("trees/") for f in mesh)
    assert code_version("grow") != code_version("perfuse") and code_version("grow").startswith("0.")


def test_a_run_s_swept_values_are_read_from_its_folders():
    path = ("results/s/mesh-mesh_size~0.5/trees-seed~2/resect-base/homogenize-av_radius~1,r_thresh~0.05/"
            "perfuse-base/grow-k_plus~0.00001/growth.nc")
    assert S.values_of_path(path) == {"domain.mesh_size": 0.5, "trees.seed": 2, "homogenization.av_radius": 1.0,
                                      "homogenization.r_thresh": 0.05, "growth.k_plus": 1e-5}
    assert isinstance(S.values_of_path(path)["trees.seed"], int)
    assert S.values_of_path("elsewhere/growth.nc") == {}


def test_a_key_that_changes_no_result_reruns_no_job(tmp_path):
    """perfusion.min_cells_per_rank (schema: x-changes-results false) is not in what a perfuse or grow job depends
    on; perfusion.degree is."""
    from liverstudy import config as lsconfig
    from liverstudy.study.workflow import Study
    folders = {"mesh": "mesh-base", "trees": "trees-base", "resect": "healthy", "homog": "homogenize-base",
               "perf": "perfuse-base", "grow": "grow-base"}

    def params(step, *sets):
        cfg = lsconfig.load(None, [f"study.results_dir={tmp_path}", *sets])
        return Study(cfg).params(step, folders)

    for step in ("perfuse", "grow"):
        base = params(step)
        assert params(step, "perfusion.min_cells_per_rank=7") == base
        assert params(step, "perfusion.degree=1") != base


def test_a_job_asks_for_the_threads_of_the_ranks_it_will_run(tmp_path):
    """perfuse and grow ask for as many threads as MPI ranks: 2 where the estimated cells allow two ranks of
    perfusion.min_cells_per_rank, else 1 (the other core stays free for another job)."""
    from liverstudy import config as lsconfig
    from liverstudy.study import resources as job_resources
    from liverstudy.study.workflow import Study
    folders = {"mesh": "mesh-base", "trees": "trees-base", "resect": "healthy", "homog": "homogenize-base",
               "perf": "perfuse-base", "grow": "grow-base"}
    cfg = lsconfig.load(None, [f"study.results_dir={tmp_path}"])
    cells = job_resources.size_of(cfg).cells
    for per_rank, ranks in ((int(cells) + 1, 1), (int(cells) // 2, 2), (int(cells) // 3, 2)):
        study = Study(lsconfig.apply_sets(cfg, {"perfusion.min_cells_per_rank": per_rank}))
        assert study.threads("perfuse", most=2)(folders) == ranks
        assert study.threads("grow", most=2)(folders) == ranks
