"""``report.html`` and ``results.json`` of Monte Carlo campaigns: is the stated uncertainty honest?

:func:`montecarlo_report` takes one campaign or several (the three built-in scenarios) and
writes, whole or not at all (:func:`lt_graph.io.atomic.write_text`; both documents are
rendered before either is written):

* ``report.html``: the verdict table (ANEES against the chi-square 95 % band, Bar-Shalom,
  Li & Kirubarajan 2001 sec. 5.4; coverage of the 95 % ellipsoid; RMSE), a sentence for
  every method that is not consistent saying by how much, and per scenario the
  per-epoch ANEES over time with its band, the NEES histograms against the chi-square
  densities, the coverage bars and the per-parameter table;
* ``results.json``: the same numbers (``format = "lt-graph montecarlo v1"``), the
  per-epoch ANEES, and per run the seed, mean path NEES, RMSE, parameter NEES and times.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from scipy import stats

from ..io.atomic import write_text
from ..report.html import Report, plt
from .campaign import CampaignResult
from .stats import LEVEL, MethodSummary, coverage_limit, parameter_nees

__all__ = ["montecarlo_report", "write_campaign", "summary_rows", "results_json", "FORMAT", "LABELS"]

FORMAT = "lt-graph montecarlo v1"
LABELS = {"filter:imm": "IMM filter", "filter:rmimm": "RMIMM filter", "filter:kf": "KF (ref. [5])",
          "filter:approx": "manufacturer's approximation", "smooth": "joint batch smoother",
          "calibrate:one-shot": "calibration, one-shot", "calibrate:two-stage": "calibration, two-stage"}
SHORT = {"filter:imm": "IMM", "filter:rmimm": "RMIMM", "filter:kf": "KF", "filter:approx": "approx.",
         "smooth": "smoother", "calibrate:one-shot": "one-shot", "calibrate:two-stage": "two-stage"}
HEADER = ["scenario", "method", "quantity", "d", "runs", "ANEES", "95 % band", "verdict", "sigma factor",
          "coverage of 95 % ellipsoid", "epochs in band", "runs' interval (path)", "RMSE", "mean sigma", "s / run"]


def label(method: str) -> str:
    return LABELS.get(method, method)


def _as_list(results) -> list[CampaignResult]:
    return [results] if isinstance(results, CampaignResult) else list(results)


def _number(x, digits: int = 4) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.{digits}g}"


def _percent(x) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{100 * x:.1f} %"


def _um(x) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x * 1e6:.3g} um"


def _factor(v) -> str:
    if v.label == "consistent" or not math.isfinite(v.factor):
        return f"({v.factor:.3g})" if math.isfinite(v.factor) else "-"
    return f"x {v.factor:.3g}" if v.label == "optimistic" else f"/ {1 / v.factor:.3g}"


def summary_rows(results) -> list[list]:
    """One row per scenario, method and quantity (path, parameters) with the verdict."""
    rows = []
    for c in _as_list(results):
        for method, s in c.methods.items():
            if s.path is not None:
                p = s.path
                rows.append([c.title, label(method), "path", p.dof, p.runs, _number(p.consistency.anees),
                             f"[{p.consistency.lower:.3g}, {p.consistency.upper:.3g}]", p.verdict.label,
                             _factor(p.verdict), _percent(p.coverage), _percent(p.epochs_inside),
                             f"[{p.run_interval[0]:.3g}, {p.run_interval[1]:.3g}]: {p.spread_verdict.label}",
                             _um(p.rmse_m),
                             _um(p.mean_sigma_m), _number(s.seconds_mean, 3)])
            if s.parameters is not None:
                q = s.parameters
                dof = int(np.median(q.dof))
                rows.append([c.title, label(method), f"parameters ({len(q.blocks)})", dof, q.runs,
                             _number(q.consistency.anees), f"[{q.consistency.lower:.3g}, {q.consistency.upper:.3g}]",
                             q.verdict.label, _factor(q.verdict), _percent(q.coverage), "-", "-",
                             _um(s.point_rmse_m) + " (points)" if s.point_rmse_m is not None else "-", "-",
                             _number(s.seconds_mean, 3)])
            if s.path is None and s.parameters is None:
                rows.append([c.title, label(method), "-", "-", 0, "-", "-", "failed"] + ["-"] * 7)
    return rows


def findings(results) -> list[str]:
    """A sentence for each method and quantity: consistent or by how much not."""
    out = []
    for c in _as_list(results):
        for method, s in c.methods.items():
            name = f"{c.title}, {label(method)}"
            if s.failed:
                out.append(f"{name}: {s.failed} of {s.failed + s.runs} runs failed ({'; '.join(s.failures[:2])}).")
            if s.path is not None:
                p = s.path
                tail = (f"; {_percent(p.epochs_inside)} of the epochs inside the per-epoch band (95 % expected), "
                        f"{_percent(p.epochs_above)} above, {_percent(p.epochs_below)} below" if p.anees_per_epoch
                        is not None else "")
                if p.anees_per_epoch is not None and len(p.anees_per_epoch):
                    k = int(np.argmax(p.anees_per_epoch))
                    tail += (f"; highest per-epoch ANEES {p.anees_per_epoch[k]:.3g} at t = {p.time_s[k]:.3f} s "
                             f"(sigmas too small there by a factor {math.sqrt(p.anees_per_epoch[k] / p.dof):.3g})")
                sharp = p.spread_verdict
                if sharp.label in ("optimistic", "conservative"):
                    tail += (f"; the runs' spread gives the average the 95 % interval [{p.run_interval[0]:.3g}, "
                             f"{p.run_interval[1]:.3g}], which excludes {p.dof}: significantly {sharp.label}, the "
                             f"sigmas too {'small' if sharp.label == 'optimistic' else 'large'} by a factor "
                             f"{max(sharp.factor, 1 / sharp.factor):.3g}")
                elif sharp.label == "consistent":
                    tail += (f"; the runs' 95 % interval [{p.run_interval[0]:.3g}, {p.run_interval[1]:.3g}] holds "
                             f"{p.dof}")
                out.append(f"{name}, path: {p.verdict.text}; coverage of the 95 % ellipsoid {_percent(p.coverage)}"
                           f"{tail}; RMSE {_um(p.rmse_m)} against a mean sigma of {_um(p.mean_sigma_m)}.")
            if s.parameters is not None:
                q = s.parameters
                bad = [b for b in q.blocks.values() if b.verdict.label not in ("consistent", "no data")]
                worst = "; ".join(f"{b.name} {b.verdict.label} ({_factor(b.verdict)}, ANEES {b.consistency.anees:.3g}"
                                  f" for d = {int(np.median(b.dof))})" for b in
                                  sorted(bad, key=lambda b: -abs(math.log(max(b.verdict.factor, 1e-300))))[:4])
                out.append(f"{name}, parameters: {q.verdict.text}; coverage of the 95 % ellipsoid "
                           f"{_percent(q.coverage)} of {q.runs} runs" + (f"; not consistent alone: {worst}" if bad else
                                                                         "; every parameter consistent alone") + ".")
    return out


# ------------------------------------------------------------------------------------------------ figures
def _anees_figure(c: CampaignResult):
    paths = {m: s.path for m, s in c.methods.items() if s.path is not None and s.path.anees_per_epoch is not None}
    if not paths:
        return None
    fig, ax = plt.subplots(figsize=(10, 4))
    band = next(iter(paths.values())).consistency
    for method, p in paths.items():
        ax.plot(p.time_s, np.clip(p.anees_per_epoch, 1e-3, None), lw=0.6, label=label(method))
    ax.axhspan(band.lower, band.upper, color="k", alpha=0.15, lw=0, label=f"95 % band, {band.count} runs")
    ax.axhline(3.0, color="k", lw=0.6)
    ax.set_yscale("log")
    ax.set_xlabel("time [s]"), ax.set_ylabel("ANEES over the runs")
    ax.legend(fontsize=8, ncol=3)
    ax.set_title(f"{c.title}: per-epoch ANEES of the path over {band.count} runs (3 = consistent)")
    return fig


def _path_histograms(c: CampaignResult):
    paths = {m: s.path for m, s in c.methods.items() if s.path is not None and s.path.pooled_nees.size}
    if not paths:
        return None
    fig, axes = plt.subplots(1, len(paths), figsize=(3.2 * len(paths) + 1, 3), squeeze=False)
    top = 25.0
    grid = np.linspace(0.01, top, 300)
    for ax, (method, p) in zip(axes[0], paths.items()):
        ax.hist(np.clip(p.pooled_nees, 0, top), bins=50, range=(0, top), density=True, alpha=0.7)
        ax.plot(grid, stats.chi2.pdf(grid, p.dof), color="k", lw=0.8)
        ax.set_title(f"{label(method)}\nmean {p.consistency.anees:.3g}", fontsize=9)
        ax.set_xlabel("NEES (last bin: all above)", fontsize=8)
    return fig


def _parameter_histograms(c: CampaignResult):
    params = {m: s.parameters for m, s in c.methods.items() if s.parameters is not None}
    if not params:
        return None
    fig, axes = plt.subplots(1, len(params), figsize=(4.5 * len(params) + 1, 3.2), squeeze=False)
    for ax, (method, q) in zip(axes[0], params.items()):
        dof = int(np.median(q.dof))
        top = max(float(stats.chi2.ppf(0.999, dof)), float(np.percentile(q.nees, 98)))
        ax.hist(np.clip(q.nees, 0, top), bins=min(40, max(10, q.runs // 4)), range=(0, top), density=True, alpha=0.7)
        grid = np.linspace(top * 1e-3, top, 300)
        ax.plot(grid, stats.chi2.pdf(grid, dof), color="k", lw=0.8, label=f"chi2, {dof} dof")
        ax.axvline(coverage_limit(dof), color="tab:red", lw=0.8, label="95 % ellipsoid")
        ax.set_title(f"{label(method)}: per-run parameter NEES\nANEES {q.consistency.anees:.3g} (d = {dof})",
                     fontsize=9)
        ax.legend(fontsize=7)
    return fig


def _coverage_figure(c: CampaignResult):
    bars = []
    for method, s in c.methods.items():
        if s.path is not None:
            bars.append((f"{SHORT.get(method, method)}\npath", s.path.coverage))
        if s.parameters is not None:
            bars.append((f"{SHORT.get(method, method)}\nparameters", s.parameters.coverage))
    if not bars:
        return None
    fig, ax = plt.subplots(figsize=(max(5, 1.4 * len(bars)), 3.2))
    ax.bar(range(len(bars)), [b[1] for b in bars], color="tab:blue", alpha=0.8)
    ax.axhline(LEVEL, color="tab:red", lw=0.8, label="95 % (consistent)")
    n = len(c.runs)
    low, high = stats.binom.ppf([0.025, 0.975], n, LEVEL) / n
    ax.axhspan(low, high, color="tab:red", alpha=0.12, lw=0, label=f"binomial 95 % band for {n} independent runs")
    ax.set_xticks(range(len(bars)), [b[0] for b in bars], fontsize=8)
    ax.set_ylim(0, 1.02)
    ax.set_ylabel("share inside the 95 % ellipsoid")
    ax.legend(fontsize=7, loc="lower left")
    ax.set_title(f"{c.title}: coverage of the stated 95 % ellipsoids")
    return fig


def _z_figure(method: str, s: MethodSummary):
    q = s.parameters
    labels, values = [], []
    for b in q.blocks.values():
        for component, z in zip(b.components, b.z_rms):
            labels.append(component)
            values.append(z)
    fig, ax = plt.subplots(figsize=(min(16, max(6, 0.22 * len(labels) + 2)), 3.4))
    ax.bar(range(len(values)), values, color="tab:blue", alpha=0.8)
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xticks(range(len(labels)), labels, rotation=90, fontsize=6 if len(labels) > 30 else 8)
    ax.set_ylabel("rms of error / sigma")
    ax.set_title(f"{label(method)}: per component, rms over the runs of error / stated sigma (1 = honest)")
    return fig


def _parameter_table(section, method: str, s: MethodSummary) -> None:
    rows = []
    for b in s.parameters.blocks.values():
        rows.append([b.name, int(np.median(b.dof)), b.runs, _number(b.consistency.anees),
                     f"[{b.consistency.lower:.3g}, {b.consistency.upper:.3g}]", b.verdict.label, _factor(b.verdict),
                     _percent(b.coverage), ", ".join(f"{z:.2f}" for z in b.z_rms),
                     ", ".join(f"{e:.3g}" for e in b.error_rms), ", ".join(f"{e:.3g}" for e in b.sigma_rms)])
    section.table(["parameter", "d", "runs", "ANEES", "95 % band", "verdict", "sigma factor", "coverage",
                   "rms error / sigma", "RMSE (units of the name)", "rms stated sigma"], rows,
                  f"{label(method)}: each named parameter alone (its NEES with its own block of the stated "
                  "covariance). A plane normal has d = 2: its covariance is that of the tangent plane.")


# ------------------------------------------------------------------------------------------------ documents
def build_report(results) -> Report:
    campaigns = _as_list(results)
    report = Report("lt-graph Monte Carlo: is the uncertainty honest?",
                    "Each run simulates a built-in scenario with a new seed (noise, latencies and the scene's "
                    "initial guesses drawn anew), runs the estimators and compares their estimates with the truth. "
                    "NEES = e^T P^-1 e of the error e with the covariance P the method states; for an honest P it is "
                    "chi-square with d degrees of freedom, and the average over N runs (ANEES) lies in the band "
                    "chi2_dN(0.025, 0.975) / N with 95 % probability (Bar-Shalom, Li & Kirubarajan 2001, sec. 5.4).")
    s = report.section("Verdicts")
    s.table(HEADER, summary_rows(campaigns),
            "Path: the per-epoch ANEES over the runs averaged over the epochs, against the band of one epoch "
            "chi2_3N / N; 'epochs in band': share of the epochs whose ANEES lies in it (95 % expected). Parameters: "
            "the per-run NEES of all named components with a stated sigma together (d their number; plane normals "
            "count 2), against chi2_dN / N. Sigma factor: sqrt(ANEES / d), what the stated sigmas would need to be "
            "multiplied by (x: too small, optimistic; /: too large, conservative; in brackets when consistent). "
            "Runs' interval: the 95 % t interval of the path's average NEES from the spread of the per-run means "
            "(independent runs, whatever the correlation over the epochs), and whether it holds 3: the sharper "
            "test. "
            "Coverage: share of runs (path: run-epochs) whose truth lies in the stated 95 % ellipsoid. "
            "RMSE: path 3-D; calibration: the estimated target points.")
    for line in findings(campaigns):
        s.text(line)
    s.note("The per-epoch band is exact for independent runs. The average over the epochs of a 1 kHz path is not "
           "much steadier than one epoch (the errors are correlated over many epochs), so one epoch's band is the "
           "yardstick for it; the interval from the runs' spread is in the scenario sections. The filters' first "
           "0.5 s are left out (they start from one reading with unknown velocity). The manufacturer's "
           "approximation is a specification, not a covariance of these errors: it is expected to be conservative.")
    for c in campaigns:
        section = report.section(f"{c.title}: {len(c.runs)} runs")
        opts = ", ".join(f"{k} = {v}" for k, v in c.options.to_json().items()
                         if v not in (None, [], ()) and k not in ("smoother",))
        section.text(f"Seeds {c.seeds[0]} to {c.seeds[-1]}; options: {opts}. Wall time {c.wall_seconds:.0f} s on "
                     f"{c.workers} workers ({c.backend}); the runs' own times sum to {c.run_seconds:.0f} s.")
        if c.scenario == "twotrackers" and any(m.startswith("filter:") for m in c.methods):
            section.note("The filters take the scene's tracker poses as exact; T2's pose is the scene's guess "
                         "(millimetres off), so the filters read T1's rows only, as the smoother's front end does "
                         "(T1's readings are those of the cube scenario with the same seed and duration, so are the "
                         "filters' numbers). The smoother reads both trackers and estimates T2's pose and both "
                         "latencies.")
        intervals = [[label(m), f"{s.path.consistency.anees:.3g}",
                      f"[{s.path.run_interval[0]:.3g}, {s.path.run_interval[1]:.3g}]",
                      f"[{s.path.consistency.lower:.3g}, {s.path.consistency.upper:.3g}]"]
                     for m, s in c.methods.items() if s.path is not None]
        if intervals:
            section.table(["method", "path ANEES", "95 % interval from the runs' spread", "per-epoch chi-square band"],
                          intervals, "The average path NEES with the interval its run-to-run spread gives (a t "
                          "interval over the per-run means), beside the chi-square band of one epoch.")
        for make, caption in (
                (_anees_figure, "ANEES of the path at each epoch over the runs (log scale) with the chi-square 95 % "
                                "band (grey); 3 is the value of an honest covariance."),
                (_path_histograms, "NEES of the path at every run-epoch against the chi-square density with 3 dof "
                                   "(black)."),
                (_parameter_histograms, "Per-run NEES of the parameters against the chi-square density of their "
                                        "dimension; red: the 95 % ellipsoid's limit."),
                (_coverage_figure, "Share of the truths inside the stated 95 % ellipsoids (path: of all run-epochs; "
                                   "parameters: of the runs); red band: where a consistent estimator's parameter "
                                   "coverage falls with 95 % probability (a path's epochs are correlated, so its "
                                   "coverage scatters more).")):
            fig = make(c)
            if fig is not None:
                section.figure(fig, caption)
        for method, s in c.methods.items():
            if s.parameters is not None:
                _parameter_table(section, method, s)
                section.figure(_z_figure(method, s), f"{label(method)}: rms of error / sigma per component.")
            if s.failed:
                section.table(["failed runs of " + label(method)], [[f] for f in s.failures])
    return report


def _round(values, digits: int = 6) -> list:
    return [None if not math.isfinite(v) else float(f"{v:.{digits}g}") for v in np.asarray(values, float).tolist()]


def _finite(x):
    return None if x is None or not math.isfinite(x) else float(x)


def _consistency_json(c, v) -> dict:
    return {"anees": _finite(c.anees), "band": [c.lower, c.upper], "runs": c.count, "verdict": v.label,
            "sigma_factor": _finite(v.factor), "text": v.text}


def results_json(results) -> dict:
    """The numbers of the report (module docstring)."""
    out = []
    for c in _as_list(results):
        methods = {}
        for method, s in c.methods.items():
            entry = {"label": label(method), "runs": s.runs, "failed": s.failed, "failures": s.failures,
                     "seconds_mean": _finite(s.seconds_mean), "rms_whitened_mean": _finite(s.rms_whitened_mean),
                     "point_rmse_m": _finite(s.point_rmse_m)}
            if s.path is not None:
                p = s.path
                entry["path"] = {**_consistency_json(p.consistency, p.verdict), "dof": p.dof,
                                 "epochs_inside": _finite(p.epochs_inside), "epochs_above": _finite(p.epochs_above),
                                 "epochs_below": _finite(p.epochs_below), "coverage": _finite(p.coverage),
                                 "run_interval": [_finite(v) for v in p.run_interval],
                                 "spread_verdict": p.spread_verdict.label,
                                 "anees_max": None if p.anees_per_epoch is None else
                                 _finite(float(np.max(p.anees_per_epoch))),
                                 "anees_max_time_s": None if p.anees_per_epoch is None else
                                 float(p.time_s[int(np.argmax(p.anees_per_epoch))]),
                                 "spread_sigma_factor": _finite(p.spread_verdict.factor), "rmse_m": _finite(p.rmse_m),
                                 "mean_sigma_m": _finite(p.mean_sigma_m),
                                 "time_s": None if p.time_s is None else _round(p.time_s, 9),
                                 "anees_per_epoch": None if p.anees_per_epoch is None else _round(p.anees_per_epoch, 5)}
            if s.parameters is not None:
                q = s.parameters
                entry["parameters"] = {
                    **_consistency_json(q.consistency, q.verdict), "dof": q.dof.tolist(),
                    "coverage": _finite(q.coverage),
                    "blocks": {b.name: {**_consistency_json(b.consistency, b.verdict), "components": list(b.components),
                                        "dof": int(np.median(b.dof)), "coverage": _finite(b.coverage),
                                        "z_rms": _round(b.z_rms), "error_rms": _round(b.error_rms),
                                        "sigma_rms": _round(b.sigma_rms)} for b in q.blocks.values()}}
            methods[method] = entry
        per_run = []
        for r in c.runs:
            row = {"seed": r.seed, "seconds": round(r.seconds, 3), "methods": {}}
            for method, m in r.methods.items():
                item = {"seconds": round(m.seconds, 3)}
                if m.error is not None:
                    item["error"] = m.error
                if m.path is not None:
                    item.update(mean_nees=_finite(float(np.mean(m.path.nees))), rmse_m=_finite(m.path.rmse_m),
                                mean_sigma_m=_finite(m.path.mean_sigma_m))
                if m.parameters is not None:
                    value, dof = parameter_nees(m.parameters.error, m.parameters.covariance)
                    item.update(parameter_nees=_finite(value), parameter_dof=dof)
                if m.rms_whitened is not None:
                    item["rms_whitened"] = _finite(m.rms_whitened)
                row["methods"][method] = item
            per_run.append(row)
        out.append({"scenario": c.scenario, "title": c.title, "runs": len(c.runs), "seeds": [c.seeds[0], c.seeds[-1]],
                    "options": c.options.to_json(), "wall_seconds": c.wall_seconds, "workers": c.workers,
                    "backend": c.backend, "methods": methods, "per_run": per_run})
    return {"format": FORMAT, "campaigns": out}


def summary_json(results, note: str = "") -> dict:
    """:func:`results_json` without the per-run rows and the per-epoch arrays (what ``docs/montecarlo`` keeps for
    the demo report), with ``note`` saying how the campaigns were run."""
    document = results_json(results)
    for campaign in document["campaigns"]:
        campaign.pop("per_run", None)
        for method in campaign["methods"].values():
            path, parameters = method.get("path"), method.get("parameters")
            if isinstance(path, dict):
                path.pop("time_s", None)
                path.pop("anees_per_epoch", None)
            if isinstance(parameters, dict) and isinstance(parameters.get("dof"), list):
                parameters["dof"] = None  # per run
    document["note"] = note
    return document


def montecarlo_report(results: CampaignResult | Sequence[CampaignResult], out_dir: str | os.PathLike) -> list[Path]:
    """Write ``report.html`` and ``results.json`` into ``out_dir``; their paths."""
    out = Path(out_dir)
    html_text = build_report(results).render()
    json_text = json.dumps(results_json(results), indent=1, allow_nan=False) + "\n"
    paths = [out / "report.html", out / "results.json"]
    write_text(paths[1], json_text)
    write_text(paths[0], html_text)
    return paths


write_campaign = montecarlo_report
