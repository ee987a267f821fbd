"""Configuration: load, default, validate and override against the one schema.

The schema (``workflow/schemas/config.schema.yaml``, shipped in the package as
``liverstudy/data/config.schema.yaml``) defines every key with its type, range,
default and units. Everything here derives from it.
"""
from __future__ import annotations

import copy
import functools
import hashlib
import json
from importlib import resources
from pathlib import Path
from typing import Any

import jsonschema
import yaml

__all__ = [
    "ConfigError", "schema", "load", "resolve", "apply_sets", "parse_set",
    "get", "set_value", "key_schema", "config_hash", "to_json", "check_semantics",
]


class ConfigError(ValueError):
    """A configuration problem a user can fix; the message names the key or file."""


#: keys that moved to another section (old dotted key -> new one), named in the error
MOVED = {"homogenization.K_micro": "perfusion.K_micro"}


def _moved(dotted: str) -> str:
    return f" (moved to '{MOVED[dotted]}')" if dotted in MOVED else ""


@functools.lru_cache(maxsize=1)
def schema() -> dict:
    """The configuration schema as a dict."""
    text = resources.files("liverstudy").joinpath("data/config.schema.yaml").read_text()
    return yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))     # libyaml: 8x faster


def _dotted(path) -> str:
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out or "<top level>"


def _allowed(s: dict) -> str:
    """Human description of what a schema node accepts."""
    if "enum" in s:
        return "one of " + ", ".join(json.dumps(v) for v in s["enum"])
    parts = []
    t = s.get("type")
    if t:
        parts.append(" or ".join(t) if isinstance(t, list) else t)
    lo = [(">=", s["minimum"])] if "minimum" in s else []
    lo += [(">", s["exclusiveMinimum"])] if "exclusiveMinimum" in s else []
    hi = [("<=", s["maximum"])] if "maximum" in s else []
    hi += [("<", s["exclusiveMaximum"])] if "exclusiveMaximum" in s else []
    if lo or hi:
        parts.append(" and ".join(f"{op} {v}" for op, v in lo + hi))
    if "minItems" in s and s.get("minItems") == s.get("maxItems"):
        parts.append(f"with {s['minItems']} items")
    if "items" in s:
        parts.append(f"items: {_allowed(s['items'])}")
    if "pattern" in s:
        parts.append(f"matching {s['pattern']}")
    if "units" in s:
        parts.append(f"[{s['units']}]")
    return " ".join(parts) if parts else "see the schema"


def _message(err: jsonschema.ValidationError) -> str:
    path = list(err.absolute_path)
    s = err.schema
    if err.validator == "additionalProperties" and isinstance(s.get("properties"), dict):
        known = sorted(s["properties"])
        extra = sorted(set(err.instance) - set(known))
        return "; ".join(
            f"unknown key '{_dotted(path + [k])}'{_moved(_dotted(path + [k]))}; allowed keys under "
            f"'{_dotted(path)}': {', '.join(known)}" for k in extra)
    if err.validator == "propertyNames":
        return (f"invalid key '{_dotted(path + [err.instance])}' "
                f"(must match {s['propertyNames'].get('pattern')})")
    if err.validator == "required":
        return f"missing key '{_dotted(path + [err.message.split(chr(39))[1]])}'"
    if err.validator in ("minProperties",):
        return f"'{_dotted(path)}' must not be empty"
    if err.validator == "minItems" and isinstance(err.instance, list) and not err.instance:
        what = "value" if path and path[0] == "study" else "item"
        return f"'{_dotted(path)}' is an empty list; give at least one {what}"
    where = _dotted(path)
    return f"'{where}' = {json.dumps(err.instance)} is invalid; allowed: {_allowed(s)}"


def _validate(cfg: dict, source: str) -> None:
    validator = jsonschema.Draft7Validator(schema())
    errors = sorted(validator.iter_errors(cfg), key=lambda e: list(map(str, e.absolute_path)))
    if errors:
        lines = sorted({_message(e) for e in errors})
        raise ConfigError(f"invalid configuration ({source}):\n  " + "\n  ".join(lines))


def _fill_defaults(cfg: Any, s: dict) -> Any:
    """Recursively insert schema defaults for missing keys (returns a new object)."""
    if isinstance(cfg, dict):
        out = dict(cfg)
        for key, sub in s.get("properties", {}).items():
            if key not in out and "default" in sub:
                out[key] = copy.deepcopy(sub["default"])
            if key in out:
                out[key] = _fill_defaults(out[key], sub)
        extra = s.get("additionalProperties")
        if isinstance(extra, dict):
            for key in out:
                if key not in s.get("properties", {}):
                    out[key] = _fill_defaults(out[key], extra)
        return out
    return cfg


def key_schema(dotted: str) -> dict:
    """The schema node of a dotted key; ConfigError if the key does not exist."""
    node = schema()
    for part in dotted.split("."):
        props = node.get("properties", {})
        if part in props:
            node = props[part]
        elif isinstance(node.get("additionalProperties"), dict) and node.get("type") == "object" \
                and "properties" not in node:
            node = node["additionalProperties"]
        else:
            allowed = ", ".join(sorted(props)) or "none"
            raise ConfigError(f"unknown key '{dotted}'{_moved(dotted)} (at '{part}'; allowed: {allowed})")
    return node


def without_execution_keys(section: str, values: dict) -> dict:
    """A config section without the keys that change how a step runs but not its results (schema
    ``x-changes-results: false``): what a step's outputs depend on."""
    props = schema()["properties"][section].get("properties", {})
    return {k: v for k, v in values.items() if props.get(k, {}).get("x-changes-results", True)}


def get(cfg: dict, dotted: str) -> Any:
    node = cfg
    for part in dotted.split("."):
        node = node[part]
    return node


def set_value(cfg: dict, dotted: str, value: Any) -> dict:
    """Return a copy of cfg with ``dotted`` set to value (intermediate dicts created)."""
    out = copy.deepcopy(cfg)
    node = out
    parts = dotted.split(".")
    for part in parts[:-1]:
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise ConfigError(f"cannot set '{dotted}': '{part}' is not a mapping")
    node[parts[-1]] = value
    return out


def _coerce(dotted: str, value: Any) -> Any:
    """YAML reads '1e-5' as a string; turn such strings into numbers where the key wants one."""
    s = key_schema(dotted)
    types = s.get("type", [])
    types = types if isinstance(types, list) else [types]
    if isinstance(value, str) and ("number" in types or "integer" in types or "enum" in s):
        try:
            num = float(value)
        except ValueError:
            return value
        return int(num) if num.is_integer() and ("integer" in types or "enum" in s) else num
    return value


def parse_set(item: str) -> tuple[str, Any]:
    """Parse one ``dotted.key=value`` override; the value is YAML."""
    if "=" not in item:
        raise ConfigError(f"--set '{item}': expected dotted.key=value")
    key, raw = item.split("=", 1)
    key = key.strip()
    key_schema(key)
    try:
        value = yaml.safe_load(raw) if raw.strip() else None
    except yaml.YAMLError as exc:
        raise ConfigError(f"--set {key}: value '{raw}' is not valid YAML ({exc})") from None
    return key, _coerce(key, value)


def apply_sets(cfg: dict, sets: dict[str, Any] | list[str]) -> dict:
    """Apply overrides, given as {dotted: value} or as ['dotted=value', ...]."""
    items = [parse_set(s) for s in sets] if isinstance(sets, list) else \
        [(k, _coerce(k, v)) for k, v in sets.items()]
    for key, value in items:
        cfg = set_value(cfg, key, value)
    return cfg


def _check_sweep(cfg: dict) -> None:
    problems = []
    for key, values in cfg["study"]["sweep"].items():
        try:
            s = key_schema(key)
        except ConfigError as exc:
            problems.append(f"study.sweep: {exc}")
            continue
        if s.get("type") == "object":
            problems.append(f"study.sweep: '{key}' is a section, sweep one of its keys")
            continue
        for i, v in enumerate(values):
            v = _coerce(key, v)
            errs = list(jsonschema.Draft7Validator(s).iter_errors(v))
            if errs:
                problems.append(f"'study.sweep.{key}[{i}]' = {json.dumps(v)} is invalid; "
                                f"allowed: {_allowed(s)}")
    if problems:
        raise ConfigError("invalid configuration (study.sweep):\n  " + "\n  ".join(problems))


def check_semantics(cfg: dict, where: str = "") -> None:
    """What the schema cannot say: keys that must agree with each other. ConfigError names them."""
    problems = []
    d = cfg["domain"]
    if d["kind"] == "surface" and not d["surface"]:
        problems.append("'domain.surface' must name a surface file when domain.kind = surface")
    res = cfg["resection"]
    plane = res["plane"]
    if plane is not None and not any(plane["normal"]):
        problems.append("'resection.plane.normal' must not be zero")
    for name, plan in res["plans"].items():
        if sum(k in plan for k in ("plane", "segments", "territories", "tumour")) != 1:
            problems.append(f"'resection.plans.{name}' needs one of plane, segments, territories, tumour")
        elif any(t > res["territory_count"] for t in plan.get("territories", ())):
            problems.append(f"'resection.plans.{name}.territories' = {plan['territories']}: territories are "
                            f"numbered 1 to 'resection.territory_count' = {res['territory_count']}")
        elif "plane" in plan and not any(plan["plane"]["normal"]):
            problems.append(f"'resection.plans.{name}.plane.normal' must not be zero")
    if plane is not None and res["plan"] is not None:
        problems.append(f"'resection.plan' = {res['plan']} and 'resection.plane' both name a cut: set one of them "
                        "(the other to null)")
    if (plane is not None or res["plan"] is not None) and res["vessel_response"] == "source_only":
        problems.append("'resection.vessel_response' = source_only scales the inflow of the uncut organ: "
                        "set 'resection.plane' and 'resection.plan' to null or choose vasodilation / fixed_radius")
    g = cfg["growth"]
    if g["dt_h"] > g["t_end_h"]:
        problems.append(f"'growth.dt_h' = {g['dt_h']:g} is longer than 'growth.t_end_h' = {g['t_end_h']:g}")
    elif abs(round(g["t_end_h"] / g["dt_h"]) * g["dt_h"] - g["t_end_h"]) > 1e-9 * g["t_end_h"]:
        problems.append(f"'growth.t_end_h' = {g['t_end_h']:g} is not a multiple of 'growth.dt_h' = {g['dt_h']:g}")
    nets = cfg["trees"]["networks"]
    ends = {name: n["root_pressure"] + (-1 if n["kind"] == "supply" else 1) * n["pressure_drop"]
            for name, n in nets.items()}
    for s in (n for n in nets if nets[n]["kind"] == "supply"):
        for r in (n for n in nets if nets[n]["kind"] == "drain"):
            if ends[s] < ends[r] - 1e-12:
                problems.append(
                    f"supplying tree '{s}' ends at {ends[s]:g} kPa (trees.networks.{s}.root_pressure - "
                    f"pressure_drop), below where draining tree '{r}' starts collecting, {ends[r]:g} kPa "
                    f"(trees.networks.{r}.root_pressure + pressure_drop): blood would have to flow uphill")
    if problems:
        raise ConfigError(f"invalid configuration{where}:\n  " + "\n  ".join(problems))


def _yaml_strings(cfg, s: dict):
    """Strings where the schema wants no string, parsed as YAML (``--config 'growth={t_end_h: 20}'``)."""
    if isinstance(cfg, dict):
        props = s.get("properties", {})
        extra = s.get("additionalProperties") if isinstance(s.get("additionalProperties"), dict) else {}
        return {k: _yaml_strings(v, props.get(k, extra)) for k, v in cfg.items()}
    if isinstance(cfg, list) and isinstance(s.get("items"), dict):
        return [_yaml_strings(v, s["items"]) for v in cfg]
    types = s.get("type", [])
    types = types if isinstance(types, list) else [types]
    if isinstance(cfg, str) and types and "string" not in types:
        try:
            value = yaml.safe_load(cfg)
        except yaml.YAMLError:
            return cfg
        if isinstance(value, str) and ("number" in types or "integer" in types):
            try:
                return float(value)          # YAML 1.1 reads 1e-3 as text
            except ValueError:
                return cfg
        return cfg if isinstance(value, str) else _yaml_strings(value, s)
    return cfg


def resolve(cfg: dict | None, source: str = "config", sets=None) -> dict:
    """Defaults filled in, overrides applied, validated.

    Raises ConfigError naming every bad key and what it allows.
    """
    cfg = {} if cfg is None else cfg
    if not isinstance(cfg, dict):
        raise ConfigError(f"invalid configuration ({source}): top level must be a mapping")
    full = _fill_defaults(_yaml_strings(cfg, schema()), schema())
    if sets:
        full = _fill_defaults(apply_sets(full, sets), schema())
        source += " with --set overrides"
    _validate(full, source)
    _check_sweep(full)
    check_semantics(full, f" ({source})")
    return full


def load(path: str | Path | None, sets: list[str] | dict | None = None) -> dict:
    """Read a YAML config file (or none: all defaults), apply overrides, resolve."""
    raw: dict = {}
    source = "defaults"
    if path is not None:
        path = Path(path)
        source = str(path)
        try:
            raw = yaml.safe_load(path.read_text()) or {}
        except FileNotFoundError:
            raise ConfigError(f"config file not found: {path}") from None
        except yaml.YAMLError as exc:
            raise ConfigError(f"config file {path} is not valid YAML: {exc}") from None
    return resolve(raw, source, sets)


def to_json(obj: Any) -> str:
    """Canonical JSON (sorted keys, no whitespace): the form that is hashed and stored."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"))


def config_hash(obj: Any) -> str:
    return hashlib.sha256(to_json(obj).encode()).hexdigest()[:16]
