"""A small builder for Clarabel conic programs: minimize 1/2 x'Px + c'x s.t. A x + s = b,
s in a product of cones. Blocks are added as vectorized COO triplets, so building a problem
with N = 6000 slots costs a few milliseconds (cvxpy's compilation of the same problem grows
much faster with N; see bench/).
"""
from __future__ import annotations

from dataclasses import dataclass

import clarabel
import numpy as np

from .errors import ConicError

OK_STATUSES = {"Solved"}
#: Stops worth a second look: accepted only if the caller's true-objective check passes.
SOFT_STATUSES = {"AlmostSolved", "InsufficientProgress", "MaxIterations", "MaxTime"}


class CscMatrix:
    """The compressed-column arrays Clarabel reads from a matrix (any object with these
    attributes will do): built here, since importing scipy.sparse for them costs more than
    all the solves of a small plan."""

    has_canonical_format = True  # sorted rows in each column, no duplicates

    def __init__(self, shape: tuple[int, int], indptr, indices, data) -> None:
        self.shape, self.indptr, self.indices, self.data = shape, indptr, indices, data

    @property
    def nnz(self) -> int:
        return len(self.data)

    @classmethod
    def from_coo(cls, rows, cols, vals, shape: tuple[int, int]) -> CscMatrix:
        """scipy's csc_matrix((vals, (rows, cols))): duplicates summed, explicit zeros kept."""
        order = np.lexsort((rows, cols))  # by column, then row
        r, c, v = rows[order], cols[order], vals[order]
        first = np.flatnonzero(np.r_[True, (r[1:] != r[:-1]) | (c[1:] != c[:-1])])
        if len(first) < len(r):
            r, c, v = r[first], c[first], np.add.reduceat(v, first)
        indptr = np.r_[0, np.cumsum(np.bincount(c, minlength=shape[1]))]
        return cls(shape, indptr, r, v)

    @classmethod
    def diagonal(cls, diag: np.ndarray) -> CscMatrix:
        """scipy's diags(diag, format="csc"): the zeros are not stored."""
        nz = np.flatnonzero(diag)
        return cls((len(diag), len(diag)), np.r_[0, np.cumsum(diag != 0)], nz, diag[nz])


def _listed(m: CscMatrix) -> CscMatrix:
    """`m` with its arrays as Python lists (for Clarabel's conversion)."""
    return CscMatrix(m.shape, m.indptr.tolist(), m.indices.tolist(), m.data.tolist())


@dataclass
class ConicSolution:
    x: np.ndarray
    status: str
    iterations: int
    solve_s: float


class ConicProblem:
    def __init__(self, n_vars: int) -> None:
        self.n = n_vars
        self.c = np.zeros(n_vars)
        self.p_diag = np.zeros(n_vars)
        self._rows: list[np.ndarray] = []
        self._cols: list[np.ndarray] = []
        self._vals: list[np.ndarray] = []
        self._b: list[np.ndarray] = []
        self._cones: list = []
        self._m = 0

    def _block(self, rows, cols, vals, b) -> None:
        """Append rows (local row ids 0..len(b)-1) to the constraint matrix."""
        rows = np.asarray(rows, np.int64) + self._m
        self._rows.append(rows)
        self._cols.append(np.asarray(cols, np.int64))
        self._vals.append(np.asarray(vals, float))
        b = np.asarray(b, float).ravel()
        self._b.append(b)
        self._m += len(b)

    def zero(self, rows, cols, vals, b) -> None:
        """A x = b on a block (Ax + s = b, s = 0)."""
        self._block(rows, cols, vals, b)
        self._cones.append(clarabel.ZeroConeT(len(np.ravel(b))))

    def nonneg(self, rows, cols, vals, b) -> None:
        """A x <= b on a block."""
        self._block(rows, cols, vals, b)
        self._cones.append(clarabel.NonnegativeConeT(len(np.ravel(b))))

    def soc(self, count: int, dim: int, rows, cols, vals, b) -> None:
        """`count` second-order cones of dimension `dim` each, rows laid out cone by cone."""
        self._block(rows, cols, vals, b)
        # one cone object, listed `count` times: Clarabel copies each entry's value
        self._cones.extend([clarabel.SecondOrderConeT(dim)] * count)

    def exp(self, count: int, rows, cols, vals, b) -> None:
        """`count` exponential cones (3 rows each: s0 <= s1 log(s2/s1))."""
        self._block(rows, cols, vals, b)
        self._cones.extend([clarabel.ExponentialConeT()] * count)

    def solve(self, *, tol: float = 1e-8, max_iter: int = 200, regularization: float = 1e-8
              ) -> ConicSolution:
        a = CscMatrix.from_coo(np.concatenate(self._rows), np.concatenate(self._cols),
                               np.concatenate(self._vals), (self._m, self.n))
        p = CscMatrix.diagonal(self.p_diag)
        st = clarabel.DefaultSettings()
        st.verbose = False
        st.max_iter = max_iter
        st.tol_gap_abs = tol
        st.tol_gap_rel = tol
        st.tol_feas = tol
        st.static_regularization_constant = regularization
        st.max_threads = 1
        # Python lists: Clarabel reads its arrays element by element, and a list's elements
        # convert faster than an array's (~0.3 ms of a Q step's ~1.6 ms set-up); the same values
        solver = clarabel.DefaultSolver(_listed(p), self.c.tolist(), _listed(a),
                                        np.concatenate(self._b).tolist(), self._cones, st)
        sol = solver.solve()
        status = str(sol.status).split(".")[-1]
        x = np.array(sol.x, float)
        if (status not in OK_STATUSES | SOFT_STATUSES or not np.all(np.isfinite(x))
                or x.size != self.n):
            raise ConicError(f"Clarabel stopped with {status}")
        return ConicSolution(x, status, int(sol.iterations), float(sol.solve_time))


def solve_with_retries(build, accept, attempts=((1e-8, 1e-8), (1e-7, 1e-6), (1e-6, 1e-4))):
    """Solve, and on a soft stop or an unacceptable point retry with looser tolerance and
    more regularization. `build()` makes a fresh ConicProblem, `accept(x)` says whether the
    point may replace the current iterate. Returns (x or None, list of statuses)."""
    statuses = []
    for tol, reg in attempts:
        try:
            sol = build().solve(tol=tol, regularization=reg)
        except ConicError as e:
            statuses.append(str(e))
            continue
        statuses.append(sol.status)
        if accept(sol.x):
            return sol.x, statuses
    return None, statuses
