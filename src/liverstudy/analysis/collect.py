"""The collect step: the growth runs of a study -> study.nc (one dimension per swept key, time_h, step, bin)."""
from __future__ import annotations

from pathlib import Path

from ..io.atomic import atomic_path
from ..io.growth_files import read_growth
from ..io.inputs import InputError
from ..io.layout import CollectOutputs
from ..io.provenance import attributes
from ..logs import get_logger
from ..study.sweep import values_of_path
from .study import collect

log = get_logger("collect")


def run_values(path: Path, keys: list[str]) -> dict:
    """The swept values of the run a growth file belongs to, read from its stage folders."""
    values = values_of_path(path)
    missing = [k for k in keys if k not in values]
    if missing:
        raise InputError(f"--inputs {path}: its folders name no value of the swept key(s) {', '.join(missing)} "
                         "(not a growth file of this study?)")
    return {k: values[k] for k in keys}


def run(study: dict, inputs: list[Path], out: Path) -> CollectOutputs:
    """Gather the growth runs into study.nc (one dimension per swept key, time_h, step, bin)."""
    outs = CollectOutputs.at(out)
    keys = list(study["sweep"])
    if not inputs:
        raise InputError("--inputs: no growth file to collect (no run of the study has finished)")
    runs = [(run_values(Path(p), keys), read_growth(p)) for p in inputs]
    ds = collect(runs, keys)
    ds.attrs.update(attributes("collect", {"study": study}), n_runs=len(runs), swept_keys=",".join(keys))
    with atomic_path(outs.study) as tmp:
        ds.to_netcdf(tmp, engine="netcdf4")
    log.info("collected %d runs over %s into %s (dims %s)", len(runs), keys or "no sweep", outs.study,
             dict(ds.sizes))
    return outs
