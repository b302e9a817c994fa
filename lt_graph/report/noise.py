"""The report section of a noise estimate (:mod:`lt_graph.graph.noise_estimation`): every estimate with its
sigma, in the units a metrologist reads them (um, urad, us), the resolution floors and the iterations."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .html import Report  # noqa: E402

__all__ = ["noise_section", "display_unit"]


def display_unit(name: str) -> tuple[str, float]:
    """``(unit, factor)`` for a noise parameter's name (SI value times factor)."""
    if name.endswith("_time_s"):
        return "us", 1e6
    if name.endswith("_per_m"):
        return "um/m" if ("range" in name or name.split(".sigma_")[-1][:1] in "xyz") else "urad/m", 1e6
    if name.endswith("_rad"):
        return "urad", 1e6
    if name.endswith("_m"):
        return "um", 1e6
    return "", 1.0


def noise_section(report: Report, estimate, title: str) -> None:
    """Add the estimate's table, notes and convergence figure to ``report``."""
    s = report.section(f"{title}: the noise estimated from the log")
    s.text("Each tracker's reading noise per component (a + b d), its time-stamp uncertainty (Ulrich eq. 20-21), "
           "the Student-t shape where the Gaussian fails, and the motion densities, by iterated variance-component "
           f"estimation (lt_graph.graph.noise_estimation); {len(estimate.history)} iterations, "
           f"{estimate.seconds:.1f} s. Every estimate with its sigma (the sandwich covariance of the fit, honest "
           "under heavier tails than the model).")
    rows = []
    for p in estimate.parameters:
        unit, factor = display_unit(p.name)
        if p.name.startswith("motion.psd."):
            unit, factor = "m^2/s^5 (ca, ct) or m^2/s^3 (cv)", 1.0
        elif p.name.startswith("motion.speed_scale."):
            unit, factor = "x each mode's density", 1.0
        sigma = "null" if p.sigma is None else f"{p.sigma * factor:.4g}"
        rows.append([p.name, f"{p.value * factor:.5g}", sigma, unit, p.reason or ""])
    s.table(["name", "estimate", "sigma", "unit", "note"], rows, "The noise estimates (parameters.json).")
    floors = [(t, f) for t, f in estimate.floors.items() if np.isfinite(f).any()]
    if floors:
        s.table(["tracker", "step (SI)", "floor step/sqrt(12) (SI)"],
                [[t, ", ".join("-" if not np.isfinite(v) else f"{v:.3g}" for v in f),
                  ", ".join("-" if not np.isfinite(v) else f"{v / np.sqrt(12):.3g}" for v in f)] for t, f in floors],
                "The log's resolution per reading component: a floor of its noise.")
    for note in estimate.notes:
        s.note(note)
    _speed_figure(s, estimate)
    moves = [h["largest_move_sigma"] for h in estimate.history]
    if len(moves) > 1:
        fig, ax = plt.subplots(figsize=(6, 2.6))
        ax.semilogy(np.arange(1, len(moves) + 1), np.maximum(moves, 1e-6), "o-")
        ax.set_xlabel("iteration"), ax.set_ylabel("largest change [sigma]")
        ax.set_title("Convergence of the noise estimate")
        s.figure(fig, "The largest change of any noise unknown per iteration, in units of its sigma.")


def _speed_figure(s, estimate) -> None:
    """The speed schedule's density scale per class (:mod:`lt_graph.models.speed_densities`), with its sigma."""
    from ..models.speed_densities import CLASS_LABELS, CLASS_NAMES

    scales = {p.name.rsplit(".", 1)[1]: p for p in estimate.parameters if p.name.startswith("motion.speed_scale.")}
    if not scales:
        return
    fig, ax = plt.subplots(figsize=(6, 2.6))
    for c, name in enumerate(CLASS_NAMES):
        p = scales.get(name)
        if p is None:
            continue
        error = None if p.sigma is None else [[p.value - p.value * np.exp(-p.sigma / p.value)],
                                              [p.value * np.exp(p.sigma / p.value) - p.value]]
        ax.bar(c, p.value, color="C0", alpha=0.7)
        if error is not None:
            ax.errorbar(c, p.value, yerr=error, color="k", capsize=3)
    ax.set_yscale("log"), ax.axhline(1.0, color="0.5", lw=0.8)
    ax.set_xticks(range(len(CLASS_LABELS)), CLASS_LABELS), ax.set_xlabel("smoothed speed")
    ax.set_ylabel("density scale")
    ax.set_title("Motion densities scheduled by speed")
    s.figure(fig, "Each speed class's density scale (times each mode's density), matched to its own held-out "
                  "readings, with its 1-sigma interval; a class not shown holds no readings.")
