"""The calibrate command: regeneration data -> calibration.json (k+, m+, f0 and the residual) and a PNG."""
from __future__ import annotations

import json
from pathlib import Path

from ..analysis.figures import calibration_plot
from ..io.atomic import atomic_outputs
from ..io.layout import CalibrateOutputs
from ..io.provenance import attributes
from ..logs import get_logger
from .calibrate import fit, read_data

log = get_logger("calibrate")


def run(growth: dict, out: Path, data: Path | None = None, group: str | None = None,
        f0: float | None = None) -> CalibrateOutputs:
    """Least-squares fit of k_plus and m_plus (theta_plus = growth.theta_plus, gamma = 1, forward Euler with
    growth.dt_h) and, unless f0 is given, the remnant fraction f0 to (time, relative mass) data:
    calibration.json with the fit and its residual, calibration.png with model vs data."""
    outs = CalibrateOutputs.at(out)
    d = read_data(data, group)
    res = fit(d, growth["theta_plus"], growth["dt_h"], f0=f0)
    with atomic_outputs(*outs.paths()) as (js, png):
        js.write_text(json.dumps({**res.as_dict(), "provenance": attributes("calibrate", {"growth": growth})},
                                 indent=2))
        calibration_plot(res, png)
    log.info("fit to %s (%s, %d points): k+ = %.5g /h, m+ = %.4g, f0 = %.4g%s; rms residual %.4g, max %.4g "
             "(relative mass)", d.source, d.group, len(d.time_h), res.k_plus, res.m_plus, res.f0,
             " (fitted)" if res.f0_fitted else "", res.rms_residual, res.max_residual)
    return outs
