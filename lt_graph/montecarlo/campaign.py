"""A Monte Carlo campaign: N seeds of a built-in scenario, in parallel, then aggregated.

:func:`run_campaign` sends :func:`lt_graph.montecarlo.runs.run_one` for seeds
``first_seed .. first_seed + runs - 1``

* to ``jobs`` local worker processes (:class:`concurrent.futures.ProcessPoolExecutor` with
  the ``spawn`` start method: no forked copies of GTSAM's or numba's threads), or to the
  calling process when ``jobs`` is 1;
* with ``scheduler`` (an address such as ``tcp://host:8786``, or a
  ``distributed.Client``), to a Dask distributed cluster: the same function, one task per
  seed (``pip install 'lt-graph[dask]'``; the workers need lt-graph importable, the same
  version).

The runs are independent and each is deterministic in its seed, so the result does not
depend on where or in which order they ran (they are sorted by seed).  Progress on stderr:
runs done, elapsed time, ETA.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import time
import uuid
from collections.abc import Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field

from ..progress import Progress
from .runs import CampaignOptions, RunResult, campaign_options, methods_of, run_one
from .stats import MethodSummary, summarise_method

__all__ = ["CampaignResult", "run_campaign", "aggregate", "default_jobs", "DEFAULT_FIRST_SEED"]

DEFAULT_FIRST_SEED = 1000  # away from the shipped datasets' seed (1)


def default_jobs() -> int:
    """The local worker processes a campaign uses by default: the CPUs this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not on Linux
        return max(1, os.cpu_count() or 1)


@dataclass(eq=False)
class CampaignResult:
    scenario: str
    options: CampaignOptions
    seeds: list[int]
    runs: list[RunResult]  # sorted by seed
    methods: dict[str, MethodSummary]  # aggregated, in report order
    wall_seconds: float
    workers: int  # processes, or the Dask cluster's threads
    backend: str  # "serial" | "processes" | "dask <address>"
    extra: dict = field(default_factory=dict)

    @property
    def title(self) -> str:
        """The scenario and, for the kinematic ones, how much of the path at which rate (two campaigns of one
        scenario differ there)."""
        o = self.options
        if o.duration_scale is None:
            return self.scenario
        share = "the whole path" if o.duration_scale >= 1.0 else f"{o.duration_scale:g} of the path"
        rate = "" if o.rate_scale == 1.0 else f", trackers at {o.rate_scale:g}x their rate"
        noise = ", noise estimated from each log" if o.noise == "estimate" else ""
        return f"{self.scenario} ({share}{rate}{noise})"

    @property
    def run_seconds(self) -> float:
        """Sum of the runs' own times (CPU-ish work; wall time times workers when they were busy)."""
        return float(sum(r.seconds for r in self.runs))


def aggregate(scenario: str, options: CampaignOptions, runs: list[RunResult]) -> dict[str, MethodSummary]:
    """Per method: ANEES, bands, coverage, RMSE and verdicts (:mod:`lt_graph.montecarlo.stats`)."""
    return {m: summarise_method(m, runs) for m in methods_of(scenario, options)}


def run_campaign(scenario: str, runs: int, jobs: int = 1, scheduler=None, options: dict | CampaignOptions | None = None,
                 progress: bool = True, first_seed: int = DEFAULT_FIRST_SEED) -> CampaignResult:
    """Run ``runs`` seeds of ``scenario`` and aggregate them (module docstring).

    ``options``: fields of :class:`~lt_graph.montecarlo.runs.CampaignOptions` (e.g.
    ``{"duration_scale": 0.2}``, ``{"points_per_plane": 10}``, ``{"procedures":
    ["one-shot", "two-stage"]}``).  Raises ValueError for an unknown scenario or option,
    ``runs < 1`` or ``jobs < 1``; ImportError when ``scheduler`` is given without dask.
    """
    options = campaign_options(scenario, options)
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise ValueError(f"runs must be a positive integer, got {runs!r}")
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs must be a positive integer, got {jobs!r}")
    seeds = list(range(int(first_seed), int(first_seed) + runs))
    start = time.perf_counter()
    results: list[RunResult] = []
    if scheduler is not None:
        stream, workers, backend = _dask(scheduler, scenario, seeds, options)
    elif jobs == 1 or len(seeds) == 1:
        stream, workers, backend = (run_one(scenario, s, options) for s in seeds), 1, "serial"
    else:
        stream, workers, backend = _processes(jobs, scenario, seeds, options), min(jobs, len(seeds)), "processes"
    with (Progress(len(seeds), f"montecarlo {scenario} ({backend}, {workers} workers)") if progress
          else contextlib.nullcontext()) as bar:
        for result in stream:
            results.append(result)
            if bar is not None:
                elapsed = time.perf_counter() - start
                eta = elapsed / len(results) * (len(seeds) - len(results))
                bar.update(len(results), f"runs, elapsed {elapsed:.0f} s, ETA {eta:.0f} s")
    results.sort(key=lambda r: r.seed)
    wall = time.perf_counter() - start
    return CampaignResult(scenario, options, seeds, results, aggregate(scenario, options, results), wall,
                          workers, backend)


def _processes(jobs: int, scenario: str, seeds: list[int], options: CampaignOptions) -> Iterable[RunResult]:
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=min(jobs, len(seeds)), mp_context=context) as pool:
        futures = [pool.submit(run_one, scenario, seed, options) for seed in seeds]
        try:
            for future in as_completed(futures):
                yield future.result()
        except BaseException:
            for future in futures:
                future.cancel()
            raise


def _dask(scheduler, scenario: str, seeds: list[int], options: CampaignOptions):
    try:
        from distributed import Client
        from distributed import as_completed as dask_completed
    except ImportError as err:  # pragma: no cover - depends on the environment
        raise ImportError("a Dask scheduler needs dask.distributed: pip install 'lt-graph[dask]'") from err
    own = not isinstance(scheduler, Client)
    client = Client(scheduler) if own else scheduler
    address = getattr(client.scheduler, "address", None) or str(scheduler)
    tag = uuid.uuid4().hex[:8]

    try:
        count = int(sum(client.nthreads().values()))
    except Exception:  # noqa: BLE001 - only informative
        count = 0

    def stream() -> Iterable[RunResult]:
        futures = [client.submit(run_one, scenario, seed, options, pure=False,
                                 key=f"lt-graph-mc-{scenario}-{seed}-{tag}") for seed in seeds]
        try:
            for future in dask_completed(futures):
                yield future.result()
        finally:
            client.cancel([f for f in futures if not f.done()])
            if own:
                client.close()

    return stream(), count, f"dask {address}"
