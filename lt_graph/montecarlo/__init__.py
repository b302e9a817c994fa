"""Monte Carlo campaigns (``lt-graph montecarlo``): is the stated uncertainty honest?

N seeds of a built-in scenario (:mod:`lt_graph.sim`) are simulated and
estimated (``filter``, ``smooth``, ``calibrate`` as the scenario allows), and the errors
against the truth are scored with the covariances the methods state: NEES / ANEES of the
path and of the parameters against the chi-square 95 % bands (Bar-Shalom, Li &
Kirubarajan 2001, sec. 5.4), coverage of the 95 % ellipsoids, RMSE, and a verdict per
method (consistent, or optimistic / conservative by a factor on the sigmas).

* :func:`run_campaign` (:mod:`.campaign`): the runs over local processes or a Dask cluster;
* :func:`run_one` (:mod:`.runs`): one seed, a picklable function returning numbers;
* :mod:`.stats`: the aggregation (reusing :mod:`lt_graph.imm.metrics`);
* :func:`write_campaign` / :func:`montecarlo_report` (:mod:`.report`): ``report.html``
  and ``results.json``;
* :func:`run_and_write`: both, for ``lt-graph montecarlo SCENARIO --runs N --out DIR
  [--jobs K] [--scheduler ADDRESS]`` (``jobs`` None: :func:`default_jobs`, every CPU).

    from lt_graph.montecarlo import run_campaign, write_campaign
    result = run_campaign("multibeam", runs=100, jobs=2)
    write_campaign(result, "out/montecarlo")
"""

from __future__ import annotations

import os
from pathlib import Path

from .campaign import DEFAULT_FIRST_SEED, CampaignResult, aggregate, default_jobs, run_campaign
from .report import montecarlo_report, results_json, write_campaign
from .runs import CampaignOptions, RunResult, campaign_options, methods_of, run_one
from .stats import MethodSummary, Verdict, anees_band, parameter_nees, verdict

__all__ = ["run_and_write", "default_jobs", "run_campaign", "write_campaign", "montecarlo_report", "results_json",
           "CampaignResult", "CampaignOptions", "RunResult", "MethodSummary", "Verdict", "run_one", "aggregate",
           "campaign_options", "methods_of",
           "anees_band", "parameter_nees", "verdict", "DEFAULT_FIRST_SEED"]


def run_and_write(scenario: str, runs: int, out_dir: str | os.PathLike, jobs: int | None = None, scheduler=None,
                  options: dict | None = None, progress: bool = True,
                  first_seed: int = DEFAULT_FIRST_SEED) -> tuple[CampaignResult, list[Path]]:
    """The ``lt-graph montecarlo`` command: run the campaign, write ``report.html`` and ``results.json``.

    ``jobs`` None: every CPU (:func:`default_jobs`); ignored with ``scheduler``.  Raises
    ValueError for a wrong request (unknown scenario or option, ``runs < 1``, ``jobs < 1``).
    """
    result = run_campaign(scenario, runs, jobs=default_jobs() if jobs is None else jobs, scheduler=scheduler,
                          options=options, progress=progress, first_seed=first_seed)
    return result, write_campaign(result, out_dir)
