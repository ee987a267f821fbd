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
