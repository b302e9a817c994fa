"""What the data can and cannot determine: rank, singular values and null space of the parameters.

Formats spec section 3 (``observability.json``); Zhuang et al. section 3
(Theorems 1-4 are statements about this Jacobian).  The input is the whitened
measurement Jacobian ``A`` (sparse, priors left out) with its columns split into
*parameters* (named components, e.g. ``T2.position_m[2]``) and *nuisance*
unknowns (path states, target points).  Then:

1. every column is scaled to unit norm (a zero column is a parameter no
   measurement touches);
2. the nuisance unknowns are eliminated: ``S = A_p^T A_p - A_p^T A_n (A_n^T A_n)^-1 A_n^T A_p``,
   the Schur complement, by a sparse LU of ``A_n^T A_n`` — never a dense SVD of
   the whole Jacobian;
3. the singular values are ``sqrt(eig(S))``, largest first, computed as those of the
   reduced Jacobian ``A_p - A_n (A_n^T A_n)^-1 A_n^T A_p`` (no squaring); one below 1e-9 of
   the largest (or of 1, the unit columns' scale) counts as zero; ``rank`` is the number of parameter components less
   the null space's dimension; the condition number is the ratio of the largest
   to the smallest non-zero singular value;
4. the null space is given as directions over named components, brought to a
   readable basis (each direction carries one pivot component that no other
   direction has: the reduced row-echelon form of the null space), components
   below 0.05 left out.

A nuisance block that is singular on its own (a point or state the data do not
fix even with every parameter known) is reported as a direction with no
parameter components and a note.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as spla

ZERO_RELATIVE = 1e-9
SHOWN_COMPONENT = 0.05


@dataclass(frozen=True, eq=False)
class Observability:
    names: tuple[str, ...]  # parameter components, one per column of the parameter block
    singular_values: np.ndarray  # largest first
    null_space: np.ndarray  # (n_parameters, k): orthonormal basis, in scaled coordinates
    directions: tuple[dict[str, float], ...]  # readable basis of the null space
    notes: tuple[str, ...] = ()
    column_norms: np.ndarray = field(default_factory=lambda: np.zeros(0))
    direction_notes: tuple[str | None, ...] = ()  # per direction: the gauge it is, if any

    @property
    def n_parameters(self) -> int:
        return len(self.names)

    @property
    def rank(self) -> int:
        return self.n_parameters - self.null_space.shape[1]

    @property
    def condition_number(self) -> float:
        nonzero = self.singular_values[self.singular_values > ZERO_RELATIVE * self.singular_values[0]] \
            if len(self.singular_values) and self.singular_values[0] > 0 else np.zeros(0)
        return float(nonzero[0] / nonzero[-1]) if len(nonzero) else float("inf")

    def undetermined(self, threshold: float = SHOWN_COMPONENT) -> dict[str, str]:
        """Parameter components the null space moves, each with a description of its direction."""
        out: dict[str, str] = {}
        for i, direction in enumerate(self.directions):
            note = self.direction_notes[i] if i < len(self.direction_notes) else None
            text = note or describe(direction)
            for name in direction:
                if abs(direction[name]) >= threshold:
                    out.setdefault(name, text)
        return out

    def to_json(self) -> dict:
        unobservable = []
        for i, d in enumerate(self.directions):
            entry = {"direction": {k: round(v, 6) for k, v in d.items()}}
            if i < len(self.direction_notes) and self.direction_notes[i]:
                entry["note"] = self.direction_notes[i]
            unobservable.append(entry)
        unobservable += [{"direction": {}, "note": note} for note in self.notes]
        return {
            "format": "lt-graph observability v1",
            "n_parameters": self.n_parameters,
            "rank": self.rank,
            "condition_number": self.condition_number if np.isfinite(self.condition_number) else None,
            "singular_values": [float(s) for s in self.singular_values],
            "unobservable": unobservable,
        }


def describe(direction: dict[str, float]) -> str:
    """``0.71 T2.position_m[2] + 0.70 T3.position_m[2]``: a null direction in words."""
    return " + ".join(f"{value:.2f} {name}" for name, value in direction.items()).replace("+ -", "- ")


def _readable_basis(null: np.ndarray) -> np.ndarray:
    """The null space in reduced row-echelon form over its pivot components, columns normalised."""
    if null.shape[1] == 0:
        return null
    _, _, pivots = scipy.linalg.qr(null.T, pivoting=True)
    pivots = pivots[: null.shape[1]]
    basis = null @ np.linalg.solve(null[pivots, :], np.eye(len(pivots)))  # 1 at its pivot, 0 at the others
    basis /= np.linalg.norm(basis, axis=0, keepdims=True)
    return basis


def analyse(jacobian: sp.spmatrix, parameter_columns: np.ndarray, names: tuple[str, ...],
            nuisance_columns: np.ndarray,
            gauges: Sequence[tuple[str, np.ndarray]] | Callable[[], Sequence] = ()) -> Observability:
    """Observability of the parameter columns of a whitened Jacobian, nuisance columns eliminated.

    ``gauges``: named candidate directions over the parameter components (unscaled), e.g. the
    set-up's rigid motions, or a callable giving them (called only when there is a null space);
    those in the null space are reported as such, first.
    """
    a = sp.csc_matrix(jacobian)
    parameter_columns = np.asarray(parameter_columns, int)
    nuisance_columns = np.asarray(nuisance_columns, int)
    if len(names) != len(parameter_columns):
        raise ValueError("one name per parameter column")
    norms = np.sqrt(np.asarray(a.multiply(a).sum(axis=0)).ravel())
    # a parameter column at rounding level (a pose's rotation that no range sees, 1e-10 against 1e6) is no
    # column: scaled to unit norm it would look like data.  A nuisance column is only scaled (the projection
    # does not depend on its scale): a weakly determined state component (a turn rate tied by its idle prior,
    # 1e-10 of a position column's norm) is information, and zeroing it would pin that component
    limit = ZERO_RELATIVE * (norms.max() if norms.size else 0.0)
    norms[parameter_columns] = np.where(norms[parameter_columns] > limit, norms[parameter_columns], 0.0)
    scale = np.where(norms > 0, 1.0 / np.where(norms > 0, norms, 1.0), 0.0)
    a = a @ sp.diags(scale)
    a_p = a[:, parameter_columns].toarray()
    notes: list[str] = []
    reduced = a_p
    if len(nuisance_columns):
        a_n = a[:, nuisance_columns]
        h_nn = (a_n.T @ a_n).tocsc()
        h_np = (a_n.T @ sp.csc_matrix(a_p)).toarray()
        zero_nuisance = norms[nuisance_columns] == 0
        if zero_nuisance.any():
            notes.append(f"{int(zero_nuisance.sum())} state or point components are touched by no measurement")
            h_nn = h_nn + sp.diags(zero_nuisance.astype(float))
        try:
            factor = spla.splu(h_nn)
            solved = factor.solve(h_np)
            if not np.all(np.isfinite(solved)):
                raise RuntimeError("singular")
        except RuntimeError:
            notes.append("the states or points are not all determined by the data even with every parameter known")
            ridge = 1e-12 * max(1.0, float(h_nn.diagonal().max()))
            factor = spla.splu((h_nn + ridge * sp.identity(h_nn.shape[0])).tocsc())
            solved = factor.solve(h_np)
        # one step of iterative refinement (semi-normal equations: the residual from the rows, not from h_nn):
        # the LU of h_nn = a_n^T a_n leaves `solved` wrong by eps cond(a_n)^2, and that error, inside the
        # nuisance's span, lifts the small singular values of the reduced matrix (s^2 + |a_n d|^2)
        solved = solved + factor.solve(np.asarray(a_n.T @ (a_p - a_n @ solved)))
        # the parameter columns with the nuisance's span projected out: its singular values are those of the
        # Schur complement's square root, without the squaring (eigenvalues of S carry ~1e-8 relative noise)
        reduced = a_p - a_n @ solved
    if reduced.shape[1] and reduced.shape[0] > reduced.shape[1]:  # a kinematic log: many rows, few parameters
        reduced = np.linalg.qr(reduced, mode="r")  # R has the same SVD
    return analyse_reduced(reduced, names, norms[parameter_columns], notes, gauges)


def analyse_reduced(reduced: np.ndarray, names: tuple[str, ...], column_norms: np.ndarray, notes=(),
                    gauges: Sequence[tuple[str, np.ndarray]] | Callable[[], Sequence] = ()) -> Observability:
    """The rest of :func:`analyse` from the *reduced* parameter columns (nuisance projected out, columns scaled
    to unit norm; or its square ``R`` factor, which has the same singular values): singular values, null
    space, gauges, readable directions.  ``column_norms``: the parameter columns' norms before scaling."""
    notes = list(notes)
    norms = np.asarray(column_norms, float)
    if reduced.shape[1]:
        _, singular, vt = np.linalg.svd(reduced, full_matrices=True)
        singular = np.concatenate([singular, np.zeros(reduced.shape[1] - len(singular))])
        vectors = vt.T
    else:
        singular, vectors = np.zeros(0), np.zeros((0, 0))
    zero = singular <= ZERO_RELATIVE * max(singular[0] if len(singular) else 0.0, 1.0)
    null = vectors[:, zero]
    if callable(gauges):
        gauges = gauges() if null.shape[1] else ()
    gauge_names, gauge_basis, rest = _split_gauges(null, gauges, norms)
    basis = np.hstack([gauge_basis, _readable_basis(rest)])
    directions, direction_notes = [], list(gauge_names) + [None] * rest.shape[1]
    for k in range(basis.shape[1]):
        column = basis[:, k]
        column = column * np.sign(column[np.argmax(np.abs(column))])
        shown = np.flatnonzero(np.abs(column) >= SHOWN_COMPONENT)
        shown = shown[np.argsort(-np.abs(column[shown]))]
        directions.append({names[i]: float(column[i]) for i in shown})
    return Observability(tuple(names), singular, null, tuple(directions), tuple(notes), norms,
                         tuple(direction_notes))


GAUGE_TOLERANCE = 1e-3  # the gauges are finite differences (step 1e-6), the null space an eigenbasis


def _split_gauges(null: np.ndarray, gauges, column_norms: np.ndarray) -> tuple[list[str], np.ndarray, np.ndarray]:
    """The gauges inside the null space (names, unit directions) and an orthonormal basis of the rest of it."""
    names, kept = [], []
    for name, direction in gauges:
        scaled = np.asarray(direction, float) * column_norms
        size = np.linalg.norm(scaled)
        if null.shape[1] == 0 or size == 0:
            continue
        scaled = scaled / size
        if np.linalg.norm(scaled - null @ (null.T @ scaled)) <= GAUGE_TOLERANCE:
            names.append(name)
            kept.append(scaled)
    if not kept:
        return [], np.zeros((null.shape[0], 0)), null
    gauge = np.column_stack(kept)
    q, r = np.linalg.qr(gauge)
    independent = np.abs(np.diag(r)) > 1e-6
    gauge, q = gauge[:, independent], q[:, independent]
    names = [n for n, keep in zip(names, independent) if keep]
    remainder = null - q @ (q.T @ null)
    u, s, _ = np.linalg.svd(remainder, full_matrices=False)
    rest = u[:, : null.shape[1] - q.shape[1]]
    return names, gauge, rest
