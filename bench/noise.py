"""The noise estimated from the data, and validation without truth: the targets of the noise estimation.

* **Noise levels 0.3x to 3x** of what the scene states (one draw per component, log-uniform, seeded), the
  cube path at 1 kHz: the estimated sigmas against the truth, in % and in units of their own sigma;
  the smoothed path's ANEES (d = 3) with the estimated noise against its 95 % band.
* **Heavy tails and speed-dependent noise** (Student-t readings; time-stamp jitter, Ulrich eq. 20-21):
  held-out NIS with the noise estimated (``validate --noise estimate``), overall and per speed band.
* **Cost**: ``validate`` with 5 folds against one ``smooth`` of the same log, same run.

``python -m bench noise`` (``--quick``: 20k readings).
"""

from __future__ import annotations

import time

import numpy as np
from scipy import stats

from .harness import note, print_table


def _simulate(readings: int, seed: int, noise):
    from lt_graph.sim import cube

    return cube.simulate(seed, readings=readings, noise=noise)


def _truth_sigmas(sim) -> dict[str, float]:
    return {p.name: float(p.value) for p in sim.truth_parameters.parameters if ".sigma_" in p.name
            or p.name.endswith("noise_dof")}


def batch_means_band(nees: np.ndarray, batches: int = 20, d: int = 3) -> tuple[float, float, float]:
    """``(low, high, correlation_epochs)``: the 95 % band of a run's mean NEES about ``d`` from the run's own
    scatter, by non-overlapping batch means (Flegal & Jones 2010, "Batch means and spectral variance estimators
    in MCMC", Ann. Stat. 38): ``d -+ t(0.975, B - 1) sd(batch means) / sqrt(B)``.  The smoother's errors are
    correlated over as long as its motion density lets it average, which the density estimate sets: the
    band is measured, not assumed.  ``correlation_epochs`` is the implied ``n var(mean) / var(nees)``."""
    nees = np.asarray(nees, float)
    size = len(nees) // batches
    means = nees[:size * batches].reshape(batches, size).mean(axis=1)
    half = float(stats.t.ppf(0.975, batches - 1) * means.std(ddof=1) / np.sqrt(batches))
    correlation = float(size * means.var(ddof=1) / max(nees.var(), 1e-300))
    return d - half, d + half, correlation


def levels(readings: int, seeds=(11, 12, 13)) -> list[list]:
    import lt_graph as lt
    from lt_graph.graph.smoother import SmootherOptions, conditional_consistency, consistency
    from lt_graph.sim.noise import ReadingNoiseTruth

    rows = []
    for seed in seeds:
        truth = ReadingNoiseTruth.drawn(np.random.default_rng(seed), low=0.3, high=3.0)
        sim = _simulate(readings, seed, truth)
        start = time.perf_counter()
        result = lt.smooth(sim.log, sim.scene, noise="estimate",
                           options=SmootherOptions(progress=False, position_border_covariance=True))
        seconds = time.perf_counter() - start
        true = _truth_sigmas(sim)
        errors = []
        for name in ("T1.sigma_range_m", "T1.sigma_azimuth_rad", "T1.sigma_zenith_rad"):
            est = result.parameters[name]
            errors.append((name.split(".sigma_")[1], 100 * (est.value / true[name] - 1),
                           (est.value - true[name]) / est.sigma))
        truth_position = sim.truth.position_at(result.path.time_s)
        nees = consistency(result.path, truth_position)
        details = result.details
        values = {p.name: p.value for p in sim.truth_parameters.parameters}
        unknown_error = np.array([result.parameters[n].value - values[n] for n in details.covariance_names])
        given = conditional_consistency(result.path, truth_position, details.position_named_covariance,
                                        details.covariance, unknown_error)
        z = unknown_error / np.sqrt(np.diag(details.covariance))
        b_low, b_high, _ = batch_means_band(nees)
        c_low, c_high, correlation = batch_means_band(given)
        share = unknowns_share(result.path.covariance_m2, details.position_named_covariance, details.covariance)
        m_low, m_high = marginal_band(share, (c_high - c_low) / 2.0, len(unknown_error))
        scales = ", ".join(f"{s:.2f}" for s in truth.scale)
        rows.append([seed, scales] + [f"{e:+.2f} % ({z:+.1f} s)" for _, e, z in errors]
                    + [f"{given.mean():.3f}", f"[{c_low:.2f}, {c_high:.2f}] ({correlation:.0f} epochs)",
                       ", ".join(f"{v:+.2f}" for v in z), f"{nees.mean():.3f}", f"{100 * share:.1f} %",
                       f"[{m_low:.2f}, {m_high:.2f}]", f"[{b_low:.2f}, {b_high:.2f}]", f"{seconds:.0f}"])
    return rows


def unknowns_share(covariance: np.ndarray, position_named: np.ndarray, named_covariance: np.ndarray) -> float:
    """The mean share ``tr(P_k^-1 C_k S^+ C_k^T) / 3`` of the stated position covariance that the run's unknowns
    (its latency) carry: the part of every epoch's error that is one draw per run."""
    part = np.einsum("nim,mk,njk->nij", position_named, np.linalg.pinv(named_covariance), position_named)
    return float(np.mean(np.einsum("nij,nji->n", np.linalg.inv(covariance), part)) / 3.0)


def marginal_band(share: float, half_width: float, unknowns: int, d: int = 3) -> tuple[float, float]:
    """The 95 % band of one run's marginal mean NEES: ``d (1 - s) + d s chi2(m) / m`` (the unknowns' one draw,
    ``m`` of them, share ``s``, in the chi-square's 2.5 % and 97.5 % points) widened by the conditional part's
    batch-means half width.  An approximation: the unknowns' share differs from epoch to epoch."""
    if unknowns == 0:
        return d - half_width, d + half_width
    low, high = (float(stats.chi2.ppf(q, unknowns) / unknowns) for q in (0.025, 0.975))
    return d * (1 - share + share * low) - half_width, d * (1 - share + share * high) + half_width


def held_out(readings: int) -> list[list]:
    import lt_graph as lt
    from lt_graph.sim.noise import ReadingNoiseTruth

    cases = [("Student-t dof 4", ReadingNoiseTruth(dof=4.0)),
             ("time-stamp jitter 20 us", ReadingNoiseTruth(sigma_time_s=20e-6)),
             ("t dof 5 + jitter 20 us + 2x range", ReadingNoiseTruth(scale=(2.0, 1.0, 1.0), dof=5.0,
                                                                      sigma_time_s=20e-6))]
    rows = []
    for name, truth in cases:
        sim = _simulate(readings, 21, truth)
        for noise in ("scene", "estimate"):
            start = time.perf_counter()
            result = lt.validate(sim.log, sim.scene, folds=5, noise=noise)
            s = result.statistics
            bands = "; ".join(f"{b} n={v['n']} mean {v['nis_mean']:.2f} p95 {v['nis_p95']:.2f}"
                              for b, v in s["bands"].items() if v.get("n"))
            rows.append([name, noise, s["n"], f"{s['nis_mean']:.3f}", f"{s['nis_p95']:.2f}", f"{s['chi2_p95']:.2f}",
                         bands, result.verdict, f"{time.perf_counter() - start:.0f}"])
    return rows


def cost(readings: int) -> list[list]:
    import lt_graph as lt

    sim = _simulate(readings, 31, None)
    start = time.perf_counter()
    lt.smooth(sim.log, sim.scene)
    one = time.perf_counter() - start
    start = time.perf_counter()
    lt.validate(sim.log, sim.scene, folds=5)
    five = time.perf_counter() - start
    return [[readings, f"{one:.1f}", f"{five:.1f}", f"{five / one:.2f}"]]


def run(quick: bool = False) -> None:
    readings = 20_000 if quick else 100_000
    print_table(["seed", "true scale (r, az, zen)", "range", "azimuth", "zenith", "ANEES given the latency",
                 "95 % band (batch means)", "latency error / sigma", "ANEES", "latency's share", "95 % band",
                 "batch-means band alone", "s"],
                levels(readings, seeds=(11,) if quick else (11, 12, 13)))
    note(f"Noise 0.3x-3x of the scene's, {readings} readings of the cube at 1 kHz: estimated sigma against the "
         "truth (in % and in units of its own sigma), the path's ANEES with the estimated noise. The latency is "
         "one draw per run that shifts every moving epoch along its track: the run's mean NEES is tested given "
         "its latency error (conditional_consistency; band from the run's own scatter, 20 batch means) and the "
         "latency error on its own (normal); the marginal ANEES's band adds the latency's one chi-square(1) "
         "draw at its share of the stated covariance. The batch-means band alone leaves that draw out. Target: "
         "within 5 %, ANEES in the band.")
    print_table(["noise", "model", "n", "NIS mean", "NIS p95", "chi2 p95", "per band", "verdict", "s"],
                held_out(readings // 2))
    note("Held-out NIS (5 folds) with the scene's noise and with the noise estimated. Target with the "
         "estimate: mean in [2.7, 3.3], p95 within 25 % of chi-square's 7.81, in every speed band.")
    print_table(["readings", "smooth [s]", "validate 5 folds [s]", "ratio"], cost(readings))
    note("Cost of validate (5 folds) against one smooth of the same log, same run. Target: at most 6x.")
