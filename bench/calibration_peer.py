"""scipy's least_squares (TRF, sparse Jacobian) against our graph on Zhuang's multibeam calibration.

The problem: :mod:`lt_graph.sim.multibeam` (Zhuang et al. section 4.1; seed 1, 30 points per
plane is ``datasets/multibeam``): three gimbal-mirror trackers read every point on three planes;
unknowns are the points, the T2 and T3 poses (eq. 1), three beam-length offsets (eq. 10), 27
mirror parameters and the three planes.  Both start from the scene's values and
:func:`lt_graph.graph.smoother.initial_points`.

* **scipy**: :func:`lt_graph.graph.reference_least_squares.solve`: ``least_squares(method="trf",
  x_scale="jac")`` with the analytic sparse Jacobian, ftol = xtol = gtol = 1e-15, LSMR subproblems
  at 1e-15, then up to 4 Gauss-Newton steps (TRF stops where its cost ratios are rounding);
  "iterations" is nfev / njev + Gauss-Newton steps.
* **ours LM** (the GTSAM engine): :func:`lt_graph.graph.build.build` + :func:`lt_graph.graph.solver.optimize`
  (relative_error_tol 1e-14, absolute_error_tol 1e-20); "iterations" is outer / inner.  At these
  tolerances the last inner iterations raise lambda to its bound (no decrease is measurable below
  the cost's rounding); the row "default tol" is GTSAM's defaults (1e-5).
* **ours batched**: the same problem and Levenberg-Marquardt rules on the batched engine
  (:class:`lt_graph.graph.batched_calibration.CalibrationProblem`: each tracker's gimbal-mirror readings
  evaluated by one vectorised call of the model, solved through the points-and-border elimination;
  :func:`~lt_graph.graph.batched_calibration.optimize_calibration`); setup includes the initial points as
  the others' do; the covariance is the points' and the border's from the same elimination
  (:meth:`~lt_graph.graph.batched_calibration.CalibrationProblem.marginals`), its "cov diff" over the
  instrument unknowns and planes (the border block: no point-point cross-covariances are formed).
* **calibrate()**: the whole :func:`lt_graph.graph.calibration.calibrate` (default options, batched engine:
  initial points, the solve, the re-solve with the readings' noise at the solution, marginals, named
  parameters, observability, residuals) in the "solve s" column, its iterations and final cost those of the
  re-solve: that is another cost (the readings' noise ``J S J^T`` at the solution, not at the scene's
  guesses), so its "param diff" against scipy is that of a different estimate, not a disagreement.

Setup is ``ReferenceProblem`` / ``build`` (including the initial points); the covariance is
``(J^T J)^-1`` by QR of scipy's Jacobian / ``Marginals(...).joint`` of every unknown.  Times are
the best of 3; the last two columns compare each size's two solutions (max |a - b| / max(|b|, 1)
over every quantity in SI, and the correlation-scaled relative Frobenius difference of the
covariances, the graph's mapped from its tangent spaces).

Where the time goes: the GTSAM engine's iterations are dominated by the gimbal-mirror model, called once
per reading factor from Python (``_geometry``, scalar numpy), where the reference and the batched engine
evaluate it vectorised per tracker; at the tight tolerances the lambda-bound tail described above adds
inner iterations that change nothing (the batched engine keeps the linearisation of a rejected step's
values, so its tail costs one factorisation per inner iteration).  The dense QR of the covariance depends strongly on the number
of OpenBLAS threads on a loaded machine: ``OPENBLAS_NUM_THREADS=1`` keeps it steady.  Figures from
earlier development: ``docs/history.md``; current ones: ``docs/benchmarks.md``.
"""

from __future__ import annotations

import time

import numpy as np

from lt_graph.graph import keys as K
from lt_graph.graph.batched_calibration import CalibrationProblem, optimize_calibration
from lt_graph.graph.build import build
from lt_graph.graph.calibration import CalibrationOptions, calibrate
from lt_graph.graph.marginals import Marginals
from lt_graph.graph.reference_least_squares import Calibration, ReferenceProblem, covariance, solve
from lt_graph.graph.initial_points import initial_points
from lt_graph.graph.solver import SolverParams, optimize
from lt_graph.sim import multibeam

from .harness import note, print_table

BASELINE = "``scipy.optimize.least_squares`` (TRF, analytic sparse Jacobian) on the same problem from the same start"

SEED = 1
REPEAT = 3
PARAMS = SolverParams(max_iterations=100, relative_error_tol=1e-14, absolute_error_tol=1e-20,
                      elimination="qr")  # as calibrate's GTSAM engine (lt_graph.graph.calibration._solver_params)
KEY_OF = {"point": K.point, "pose": K.pose, "offset": K.offset, "mirror": K.mirror, "plane": K.plane}


def _best(function, repeat: int = REPEAT):
    """(fastest wall-clock seconds, the last run's return value)."""
    best, out = float("inf"), None
    for _ in range(repeat):
        start = time.perf_counter()
        out = function()
        best = min(best, time.perf_counter() - start)
    return best, out


def _graph_chart(problem: ReferenceProblem, scene, values) -> np.ndarray:
    """The graph's solution as the reference's vector x (held quantities from the scene)."""
    held = problem.unpack(problem.x0)
    rotations, positions, offsets, mirrors = (dict(d) for d in (held.rotations, held.positions, held.offsets,
                                                                 held.mirrors))
    normals, plane_offsets = dict(held.normals), dict(held.plane_offsets)
    points = []
    for block in problem.blocks:
        key = KEY_OF[block.kind](block.index)
        owner = scene.planes[block.index].id if block.kind == "plane" else (
            scene.trackers[block.index].id if block.kind != "point" else None)
        if block.kind == "point":
            points.append(values.atPoint3(key))
        elif block.kind == "pose":
            pose = values.atPose3(key)
            rotations[owner], positions[owner] = pose.rotation().matrix(), pose.translation()
        elif block.kind == "offset":
            offsets[owner] = values.atDouble(key)
        elif block.kind == "mirror":
            mirrors[owner] = values.atVector(key)
        else:
            plane = values.atOrientedPlane3(key)
            normals[owner], plane_offsets[owner] = plane.normal().point3(), -plane.distance()
    return problem.pack(Calibration(np.array(points), rotations, positions, offsets, mirrors, normals, plane_offsets))


def _named_difference(problem: ReferenceProblem, x_ours: np.ndarray, x_theirs: np.ndarray) -> float:
    a, b = problem.unpack(x_ours), problem.unpack(x_theirs)
    pairs = [(a.points, b.points)]
    for tid in b.rotations:
        pairs += [(a.rpy(tid), b.rpy(tid)), (a.positions[tid], b.positions[tid]),
                  (np.array([a.offsets[tid]]), np.array([b.offsets[tid]])), (a.mirrors[tid], b.mirrors[tid])]
    for pid in b.normals:
        pairs += [(a.normals[pid], b.normals[pid]),
                  (np.array([a.plane_offsets[pid]]), np.array([b.plane_offsets[pid]]))]
    return max(float((np.abs(u - v) / np.maximum(np.abs(v), 1.0)).max()) for u, v in pairs)


def run(quick: bool = False) -> None:
    sizes = [10] if quick else [30, 60]
    rows = []
    for per_plane in sizes:
        sim = multibeam.simulate(SEED, per_plane)
        log, scene = sim.log, sim.scene

        t_ref_setup, problem = _best(lambda: ReferenceProblem(log, scene, initial_points(log, scene)))
        t_ref, reference = _best(lambda: solve(problem))
        t_ref_cov, theirs = _best(lambda: covariance(reference.jac))

        t_build, model = _best(lambda: build(log, scene, initial_points=initial_points(log, scene)))
        t_ours, result = _best(lambda: optimize(model.graph, model.initial, PARAMS))
        keys = [KEY_OF[b.kind](b.index) for b in problem.blocks]
        t_ours_cov, joint = _best(lambda: Marginals(model.graph, result.values).joint(keys).matrix)

        x_ours = _graph_chart(problem, scene, result.values)
        bases = {b.index: result.values.atOrientedPlane3(K.plane(b.index)).normal().basis()
                 for b in problem.blocks if b.kind == "plane"}
        chart = problem.chart_from_tangent(x_ours, bases)
        ours = chart @ joint @ chart.T
        d = np.sqrt(np.diag(theirs))
        cov_diff = np.linalg.norm((ours - theirs) / np.outer(d, d)) / np.linalg.norm(theirs / np.outer(d, d))
        par_diff = _named_difference(problem, x_ours, reference.x)

        size = [per_plane, problem.width, problem.n_residuals]
        rows.append(size + ["scipy TRF", t_ref_setup, t_ref,
                            f"{reference.nfev}/{reference.njev}+{len(reference.gauss_newton_steps)}",
                            f"{reference.cost:.10f}", t_ref_cov, "", ""])
        rows.append(size + ["ours LM", t_build, t_ours, f"{result.iterations}/{result.inner_iterations}",
                            f"{result.error:.10f}", t_ours_cov, f"{par_diff:.1e}", f"{cov_diff:.1e}"])
        t_default, default = _best(lambda: optimize(model.graph, model.initial, SolverParams()))
        default_diff = _named_difference(problem, _graph_chart(problem, scene, default.values), reference.x)
        rows.append(size + ["ours LM, default tol", "", t_default,
                            f"{default.iterations}/{default.inner_iterations}", f"{default.error:.10f}", "",
                            f"{default_diff:.1e}", ""])

        t_batch_setup, batch = _best(lambda: CalibrationProblem(log, scene, initial_points(log, scene)))
        t_batch, batched = _best(lambda: optimize_calibration(batch, batch.initial, PARAMS))
        t_batch_cov, marginals = _best(lambda: batch.marginals(batched.values))
        batch_values = batch.gtsam_values(batched.values)
        x_batch = _graph_chart(problem, scene, batch_values)
        bases = {b.index: batch_values.atOrientedPlane3(K.plane(b.index)).normal().basis()
                 for b in problem.blocks if b.kind == "plane"}
        border = [b for b in problem.blocks if b.kind != "point"]
        columns = np.concatenate([np.arange(b.columns.start, b.columns.stop) for b in border])
        chart = problem.chart_from_tangent(x_batch, bases)[np.ix_(columns, columns)]
        ours_border = chart @ marginals.joint([KEY_OF[b.kind](b.index) for b in border]).matrix @ chart.T
        theirs_border = theirs[np.ix_(columns, columns)] / np.outer(d[columns], d[columns])
        batch_cov_diff = np.linalg.norm(ours_border / np.outer(d[columns], d[columns]) - theirs_border) / \
            np.linalg.norm(theirs_border)
        rows.append(size + ["ours batched", t_batch_setup, t_batch, f"{batched.iterations}/{batched.inner_iterations}",
                            f"{batched.error:.10f}", t_batch_cov,
                            f"{_named_difference(problem, x_batch, reference.x):.1e}", f"{batch_cov_diff:.1e}"])
        options = CalibrationOptions(progress=False)
        t_calibrate, calibrated = _best(lambda: calibrate(log, scene, options))
        x_calibrated = _graph_chart(problem, scene, calibrated.values)
        rows.append(size + ["calibrate(), batched", "", t_calibrate, "+".join(str(s.iterations)
                                                                      for s in calibrated.stages[:-1]),
                            f"{calibrated.stages[-2].error:.10f}", "",
                            f"{_named_difference(problem, x_calibrated, reference.x):.1e}", ""])
        print(f"  {per_plane} points per plane: scipy {t_ref:.2f} s, ours (GTSAM) {t_ours:.2f} s, ours batched "
              f"{t_batch:.3f} s, calibrate() {t_calibrate:.3f} s", flush=True)
    note(f"multibeam calibration (seed {SEED}), 3 gimbal-mirror trackers, 3 free planes; best of {REPEAT}")
    print_table(["pts/plane", "unknowns", "residuals", "solver", "setup s", "solve s", "iterations", "final cost",
                 "cov s", "param diff", "cov diff"], rows)


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true")
    run(parser.parse_args().quick)
