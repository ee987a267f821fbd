"""The schema is the single source of truth: defaults, types, ranges, unknown keys, overrides."""
import pytest
import yaml

from liverstudy import config as lsconfig
from liverstudy.config import ConfigError


def test_defaults_fill_every_section():
    cfg = lsconfig.load(None)
    assert set(cfg) == {"study", "domain", "trees", "resection", "homogenization", "perfusion", "growth", "report",
                        "resources"}
    assert cfg["report"]["rank_by"] == "volume_percent_end" and cfg["resection"]["min_remnant_fraction"] == 0.25
    assert cfg["resources"] == {"mem_factor": 1.5, "runtime_factor": 4.0, "min_runtime_min": 10,
                                "min_mem_mb": 1000, "node_mem_mb": None}
    assert cfg["perfusion"]["K_micro"] == pytest.approx(1 / 180)
    assert cfg["trees"]["eta"] == 3.6e-6 and cfg["trees"]["m_b"] == 0.6
    assert cfg["growth"]["theta_plus"] == 2.0 and cfg["growth"]["dt_h"] == 2.0
    assert cfg["trees"]["networks"]["supply"]["root_pressure"] == 0.4


def test_every_leaf_key_has_a_default_or_is_required():
    def walk(node, path):
        for key, sub in node.get("properties", {}).items():
            assert "default" in sub or key in node.get("required", []), f"{path}{key} has no default"
            assert "description" in sub or sub.get("type") == "object", f"{path}{key} undocumented"
            walk(sub, f"{path}{key}.")
    walk(lsconfig.schema(), "")


def test_default_study_config_is_valid(root):
    cfg = lsconfig.load(root / "config" / "config.yaml")
    assert cfg["study"]["sweep"]["homogenization.av_radius"] == [1.0, 2.0]


@pytest.mark.parametrize("bad, key, allowed", [
    ({"domain": {"kind": "cube"}}, "domain.kind", '"disk", "ellipsoid", "liver", "surface"'),
    ({"domain": {"radius": -1}}, "domain.radius", "> 0"),
    ({"domain": {"radius": "ten"}}, "domain.radius", "number"),
    ({"growth": {"nu": 0.5}}, "growth.nu", ">= 0 and < 0.5"),
    ({"growth": {"theta_plus": 1.0}}, "growth.theta_plus", "> 1"),
    ({"perfusion": {"degree": 3}}, "perfusion.degree", "one of 1, 2"),
    ({"domain": {"semi_axes": [1, 2]}}, "domain.semi_axes", "with 3 items"),
    ({"trees": {"networks": {"a": {"kind": "vein", "terminals": 10, "flow": 1.0}}}},
     "trees.networks.a.kind", '"supply", "drain"'),
    ({"trees": {"networks": {"a": {"kind": "supply", "terminals": 0, "flow": 1.0}}}},
     "trees.networks.a.terminals", ">= 1"),
])
def test_bad_value_names_key_and_allowed_values(bad, key, allowed):
    with pytest.raises(ConfigError) as err:
        lsconfig.resolve(bad)
    msg = str(err.value)
    assert f"'{key}'" in msg and allowed in msg


def test_unknown_key_lists_allowed_keys():
    with pytest.raises(ConfigError) as err:
        lsconfig.resolve({"homogenization": {"av_radius": 1.0, "avradius": 2.0}})
    msg = str(err.value)
    assert "unknown key 'homogenization.avradius'" in msg
    assert "allowed keys under 'homogenization': av_radius, compartments, r_thresh, source_sigma" in msg


def test_unknown_section():
    with pytest.raises(ConfigError, match="unknown key 'meshing'"):
        lsconfig.resolve({"meshing": {}})


def test_missing_required_network_key():
    with pytest.raises(ConfigError, match="missing key 'trees.networks.a.flow'"):
        lsconfig.resolve({"trees": {"networks": {"a": {"kind": "supply", "terminals": 5}}}})


def test_all_errors_in_one_message():
    with pytest.raises(ConfigError) as err:
        lsconfig.resolve({"domain": {"radius": 0}, "growth": {"k_plus": -1}})
    assert "'domain.radius'" in str(err.value) and "'growth.k_plus'" in str(err.value)


def test_surface_kind_needs_a_file():
    with pytest.raises(ConfigError, match="domain.surface"):
        lsconfig.resolve({"domain": {"kind": "surface"}})


def test_set_values_are_yaml_and_validated():
    cfg = lsconfig.load(None, ["homogenization.av_radius=1e-5", "trees.networks.supply.terminals=7",
                               "resection.plane={point: [0, 0, 0], normal: [1, 0, 0]}"])
    assert cfg["homogenization"]["av_radius"] == 1e-5          # YAML reads 1e-5 as a string
    assert cfg["trees"]["networks"]["supply"]["terminals"] == 7
    assert cfg["trees"]["networks"]["supply"]["flow"] == 80.0  # rest of the default network kept
    assert cfg["resection"]["plane"]["normal"] == [1, 0, 0]
    with pytest.raises(ConfigError, match="'growth.E'"):
        lsconfig.load(None, ["growth.E=-3"])
    with pytest.raises(ConfigError, match="unknown key 'growth.Young'"):
        lsconfig.load(None, ["growth.Young=3"])
    with pytest.raises(ConfigError, match="expected dotted.key=value"):
        lsconfig.load(None, ["growth.E"])


def test_sweep_values_validated_like_the_key():
    with pytest.raises(ConfigError) as err:
        lsconfig.resolve({"study": {"sweep": {"homogenization.av_radius": [1.0, -2.0]}}})
    assert "'study.sweep.homogenization.av_radius[1]' = -2.0" in str(err.value)
    with pytest.raises(ConfigError, match="unknown key 'growth.kplus'"):
        lsconfig.resolve({"study": {"sweep": {"growth.kplus": [1.0]}}})
    with pytest.raises(ConfigError, match="is a section"):
        lsconfig.resolve({"study": {"sweep": {"trees.networks": [1]}}})
    with pytest.raises(ConfigError, match="study.sweep"):
        lsconfig.resolve({"study": {"sweep": {"homogenization.av_radius": []}}})


def test_config_file_errors(tmp_path):
    with pytest.raises(ConfigError, match="config file not found"):
        lsconfig.load(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("domain: [unclosed")
    with pytest.raises(ConfigError, match="not valid YAML"):
        lsconfig.load(bad)


def test_resolved_config_roundtrips_through_yaml():
    cfg = lsconfig.load(None)
    assert lsconfig.resolve(yaml.safe_load(yaml.safe_dump(cfg))) == cfg
    assert lsconfig.config_hash(cfg) == lsconfig.config_hash(lsconfig.load(None))


@pytest.mark.parametrize("cfg, message", [
    ({"growth": {"dt_h": 15.0, "t_end_h": 100.0}},
     "'growth.t_end_h' = 100 is not a multiple of 'growth.dt_h' = 15"),
    ({"growth": {"dt_h": 20.0, "t_end_h": 10.0}}, "'growth.dt_h' = 20 is longer than 'growth.t_end_h' = 10"),
    ({"trees": {"networks": {"a": {"kind": "supply", "terminals": 5, "flow": 1.0, "root_pressure": 0.3,
                                   "pressure_drop": 0.25},
                             "v": {"kind": "drain", "terminals": 5, "flow": 1.0, "root_pressure": 0.0,
                                   "pressure_drop": 0.1}}}},
     "supplying tree 'a' ends at 0.05 kPa (trees.networks.a.root_pressure - pressure_drop), below where "
     "draining tree 'v' starts collecting, 0.1 kPa"),
    ({"study": {"sweep": {"growth.k_plus": []}}},
     "'study.sweep.growth.k_plus' is an empty list; give at least one"),
    ({"homogenization": {"K_micro": 0.01}}, "unknown key 'homogenization.K_micro' (moved to 'perfusion.K_micro')"),
])
def test_keys_that_must_agree_are_checked_at_config_time(cfg, message):
    with pytest.raises(ConfigError) as err:
        lsconfig.resolve(cfg)
    assert message in str(err.value)


def test_strings_from_the_command_line_are_yaml_where_the_key_wants_no_string():
    """snakemake --config 'growth={t_end_h: 20, output_times_h: [0, 10]}' hands the nested values over as text."""
    cfg = lsconfig.resolve({"growth": {"t_end_h": "20", "output_times_h": "[0, 10]", "k_plus": "1e-3"},
                            "domain": {"optimize": "false"}, "study": {"name": "123"}})
    assert cfg["growth"]["t_end_h"] == 20 and cfg["growth"]["output_times_h"] == [0, 10]
    assert cfg["growth"]["k_plus"] == pytest.approx(1e-3) and cfg["domain"]["optimize"] is False
    assert cfg["study"]["name"] == "123"           # a string key keeps its text


def test_the_liver_config_holds_the_papers_parameters():
    """config/liver.yaml against the paper's tables (full-liver trees, growth) and its own r_thresh rule; every
    shipped config resolves against the schema."""
    from pathlib import Path
    root = Path(__file__).resolve().parents[1] / "config"
    for f in sorted(root.glob("*.yaml")):
        lsconfig.load(str(f))
    cfg = lsconfig.load(str(root / "liver.yaml"))
    nets = cfg["trees"]["networks"]
    got = {k: (v["kind"], v["flow"], v["pressure_drop"], v["root_pressure"] - v["pressure_drop"])
           for k, v in nets.items()}
    assert got == {"hepatic_artery": ("supply", 4000.0, 1.176, pytest.approx(0.1)),
                   "portal_vein": ("supply", 16000.0, 0.217, pytest.approx(0.1)),
                   "hepatic_vein": ("drain", 20000.0, 0.045, -0.045)}
    n = {v["terminals"] for v in nets.values()}.pop()
    assert cfg["homogenization"]["r_thresh"] == pytest.approx(0.2 * (890782 / n) ** (1 / 3), rel=1e-3)
    g = cfg["growth"]
    keys = ("E", "nu", "alpha", "k_plus", "m_plus", "theta_plus", "dt_h", "t_end_h")
    assert tuple(g[k] for k in keys) == (5.0, 0.35, 5e-3, 0.01, 1.0, 2.0, 15.0, 300.0)
    assert g["output_times_h"] == [0.0, 45.0, 150.0, 300.0] and cfg["homogenization"]["av_radius"] == 5.0
    from liverstudy.mesh.liver import SIZE, UMBILICAL_X
    assert cfg["resection"]["plane"]["point"][0] == pytest.approx(UMBILICAL_X * SIZE)
    assert cfg["resection"]["inflow_factor"] == 1.0 and cfg["resection"]["vessel_response"] == "vasodilation"


def test_the_sensitivity_configs_sweep_the_papers_r_thresh_scaled_to_their_trees():
    """config/liver-sensitivity*.yaml: AV 2.5 / 5 / 10 mm and the paper's r_thresh 0.1 / 0.2 / 0.4 mm x
    (890,782 / N)^(1/3) for their N terminals per tree."""
    from pathlib import Path
    files = sorted((Path(__file__).resolve().parents[1] / "config").glob("liver-sensitivity*.yaml"))
    assert len(files) == 2
    for f in files:
        cfg = lsconfig.load(str(f))
        n = {v["terminals"] for v in cfg["trees"]["networks"].values()}.pop()
        sweep = cfg["study"]["sweep"]
        assert sweep["homogenization.av_radius"] == [2.5, 5.0, 10.0]
        scaled = [r * (890782 / n) ** (1 / 3) for r in (0.1, 0.2, 0.4)]
        assert sweep["homogenization.r_thresh"] == pytest.approx(scaled, rel=2e-3)
