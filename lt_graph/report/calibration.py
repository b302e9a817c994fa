"""Report sections of a self-calibration (Zhuang et al. section 3).

Plane residuals, fig. 11/12's curve, parameters, observability.
"""

from __future__ import annotations

import numpy as np

from ..graph.calibration import CalibrationResult, plane_residuals
from ..io.log import Log
from ..io.parameters import ParameterSet
from .html import Report, plt
from .smoothing import observability_section, parameter_section, residual_section


def calibration_sections(report: Report, result: CalibrationResult, log: Log, title: str,
                         curve: list[tuple] | None = None, truth_parameters: ParameterSet | None = None) -> dict:
    """Add the calibration's sections to ``report``; returns the figures' numbers."""
    out: dict = {}
    s = report.section(f"{title}: self-calibration")
    stages = "; ".join(f"{st.name}: {st.iterations} iterations, {st.seconds:.2f} s" for st in result.stages)
    s.text(f"{len(result.model.reading_factors)} readings of {len(result.points)} points, "
           f"{len(result.model.unknowns)} instrument unknowns. {stages}. Whitened residual RMS "
           f"{result.parameters.rms_whitened:.4f} over {result.parameters.residual_count} components.")
    residuals = plane_residuals(result, log)
    if residuals:
        fig, ax = plt.subplots(figsize=(9, 3.2))
        rows = []
        for k, (plane_id, values) in enumerate(residuals.items()):
            ax.plot(np.full(len(values), k) + np.linspace(-0.25, 0.25, len(values)), values * 1e6, ".", ms=4)
            if len(values):
                rows.append([plane_id, len(values), float(np.abs(values).max() * 1e6),
                             float(np.abs(values).mean() * 1e6), float(np.sqrt(np.mean(values ** 2)) * 1e6)])
        ax.set_xticks(range(len(residuals)), list(residuals))
        ax.axhline(0, color="k", lw=0.6)
        ax.set_ylabel("distance from plane [um]")
        ax.set_title("Plane residuals per plane (estimated points against the calibrated planes)")
        s.figure(fig, "Each point's signed distance from its calibrated plane: the planes' roughness and the noise.")
        s.table(["plane", "points", "max [um]", "mean |r| [um]", "rms [um]"], rows, "Plane residuals.")
        out["plane_residual_rms_m"] = {r[0]: r[4] * 1e-6 for r in rows}
    if curve:
        n, high, mean, low = (np.array(c) for c in zip(*curve))
        fig, ax = plt.subplots(figsize=(7, 3.4))
        ax.plot(n, high * 1e6, "o-", label="max")
        ax.plot(n, mean * 1e6, "s-", label="mean")
        ax.plot(n, low * 1e6, "^-", label="min")
        ax.set_xlabel("number of measured points used in the calibration")
        ax.set_ylabel("|plane residual| [um]"), ax.set_yscale("log"), ax.legend()
        ax.set_title("Plane residual against the number of measurements (cf. Zhuang fig. 11/12)")
        s.figure(fig, "Calibrations on growing subsets of the points: the residuals of the points used.")
        out["curve"] = [list(map(float, c)) for c in curve]
    parameter_section(report, f"{title}: calibrated parameters", result.parameters, result.covariance_names,
                      result.covariance, truth_parameters)
    observability_section(report, f"{title}: what the data determine", result.observability, result.warnings)
    residual_section(report, f"{title}: residuals", result.whitened)
    return out
