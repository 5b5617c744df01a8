"""Second-order cone programs of the friction model: Clarabel for one, numpy for a batch.

Every problem reads ``minimize 1/2 x.P x + c.x  subject to  h - G x in K``, K a product of
cones given by ``dims``: a dimension 1 is the half-line t >= 0, a dimension q >= 2 the
second-order cone {(t, v) : t >= |v|}. That is Clarabel's ``A x + s = b, s in K`` with A = G
and b = h, so single problems go to Clarabel (Goulart and Chen, 2024) directly.

Batches (one P, c, G and many h, as in the posture sweep) go to a vectorized port of the
same kind of solver: homogeneous self-dual embedding, Nesterov-Todd scaling, Mehrotra
predictor-corrector (Vandenberghe, "The CVXOPT linear and quadratic cone program solvers"),
every operation applied to the whole batch at once with the batch on the last axis.
"""

from __future__ import annotations

import math
from typing import Any

import clarabel
import numpy as np

from handpose.exceptions import InputError
from handpose.tolerances import tol as _tol

OPTIMAL, INFEASIBLE, MAX_ITERATIONS, NUMERICAL, UNBOUNDED = 0, 1, 2, 3, 4
STATUS = {
    OPTIMAL: "optimal",
    INFEASIBLE: "infeasible",
    MAX_ITERATIONS: "max_iterations",
    NUMERICAL: "numerical",
    UNBOUNDED: "unbounded",
}

# The accuracies (tolerances.py): tol.cone_solve by default (of the residuals, the duality gap
# and the certificates); tol.cone_safe for an almost-solved (Clarabel) or stalled (batch)
# answer; tol.cone_retry for a Clarabel solve that stalled short of a tighter one.
ITER_MAX = 60  # interior-point iterations before giving up (both solvers)

# Clarabel's answer to ours. "Almost" means its reduced tolerances, which are set to tol.cone_safe.
_FROM_CLARABEL = {
    clarabel.SolverStatus.Solved: OPTIMAL,
    clarabel.SolverStatus.AlmostSolved: OPTIMAL,
    clarabel.SolverStatus.PrimalInfeasible: INFEASIBLE,
    clarabel.SolverStatus.AlmostPrimalInfeasible: INFEASIBLE,
    clarabel.SolverStatus.DualInfeasible: UNBOUNDED,
    clarabel.SolverStatus.AlmostDualInfeasible: UNBOUNDED,
    clarabel.SolverStatus.MaxIterations: MAX_ITERATIONS,
}


def _check(P: Any, c: Any, G: Any, dims: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The problem data as float arrays (and int cone dimensions), shapes checked.

    Raises:
        InputError: shapes that do not fit together, or cone dimensions not summing to m.
    """
    P = np.asarray(P, dtype=float)
    c = np.asarray(c, dtype=float)
    G = np.atleast_2d(np.asarray(G, dtype=float))
    dims = np.asarray(dims, dtype=np.int64).ravel()
    m, d = G.shape
    if d == 0 or P.shape != (d, d) or c.shape != (d,):
        raise InputError(f"cone program: P {P.shape}, c {c.shape} and G {G.shape} do not fit (d >= 1)")
    if (dims < 1).any() or int(dims.sum()) != m:
        raise InputError(f"cone program: cone dimensions {dims.tolist()} must be >= 1 and sum to {m}")
    return P, c, G, dims


def in_cones(S: np.ndarray, dims: np.ndarray) -> np.ndarray:
    """(B,) whether each row of S (B, m) lies in every cone of K (t >= 0 and |v| <= t)."""
    S = np.atleast_2d(np.asarray(S, dtype=float))
    dims = np.asarray(dims, dtype=np.int64)
    ok = np.ones(len(S), dtype=bool)
    o = 0
    for q, run in _runs(dims):  # runs of cones of one dimension, viewed as (B, n, q)
        C = S[:, o : o + q * run].reshape(len(S), run, q)
        t = C[:, :, 0]
        inside = t >= 0.0
        if q > 1:
            inside &= np.einsum("bkj,bkj->bk", C[:, :, 1:], C[:, :, 1:]) <= t * t
        ok &= inside.all(axis=1)
        o += q * run
    return ok


def _runs(dims: np.ndarray) -> list[tuple[int, int]]:
    """(dimension, count) of each run of equal consecutive cone dimensions."""
    runs: list[tuple[int, int]] = []
    for q in dims.tolist():
        if runs and runs[-1][0] == q:
            runs[-1] = (q, runs[-1][1] + 1)
        else:
            runs.append((q, 1))
    return runs


def _dense_csc(A: np.ndarray, upper: bool = False) -> Any:
    """A (or its upper triangle, for Clarabel's P) in CSC form, zeros kept as entries.

    Built from its index arrays. ``scipy.sparse.csc_matrix(A)`` drops the zeros, which
    :meth:`ConeProgram.solve` needs as entries to update the values in place, and is 1.3-2x
    slower on these small matrices (``bench/bench_socp.py``, kernels).
    """
    m, d = A.shape
    if upper:
        cols, rows = np.nonzero(np.tri(d, dtype=bool))  # column by column, rows 0..j
        counts = np.arange(1, d + 1)
    else:
        cols, rows = np.repeat(np.arange(d), m), np.tile(np.arange(m), d)
        counts = np.full(d, m)
    indptr = np.zeros(d + 1, dtype=np.int32)
    np.cumsum(counts, out=indptr[1:])
    import scipy.sparse as sp  # loaded on first use: `import handpose` stays light

    return sp.csc_matrix((A[rows, cols], rows.astype(np.int32), indptr), shape=(m, d))


# ---- single problems: Clarabel ----


def _clarabel_settings(tol: float) -> clarabel.DefaultSettings:
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.max_iter = ITER_MAX
    # presolve only drops rows with infinite bounds (ours have none) and forbids updating b
    settings.presolve_enable = False
    settings.tol_gap_abs = settings.tol_gap_rel = tol
    settings.tol_feas = tol
    settings.tol_infeas_abs = settings.tol_infeas_rel = tol
    loose = max(_tol.cone_safe, tol)
    settings.reduced_tol_gap_abs = settings.reduced_tol_gap_rel = loose
    settings.reduced_tol_feas = loose
    settings.reduced_tol_infeas_abs = settings.reduced_tol_infeas_rel = loose
    return settings


def _clarabel_cones(dims: np.ndarray) -> list[Any]:
    """Clarabel's cones for ours: runs of half-lines become one nonnegative cone."""
    cones: list[Any] = []
    run = 0
    for q in dims:
        if q == 1:
            run += 1
            continue
        if run:
            cones.append(clarabel.NonnegativeConeT(run))
            run = 0
        cones.append(clarabel.SecondOrderConeT(int(q)))
    if run:
        cones.append(clarabel.NonnegativeConeT(run))
    return cones


class ConeProgram:
    """Clarabel, set up once for fixed P, c, G and cones, then solved for one h at a time.

    Set-up (equilibration, the KKT matrix's symbolic factorization) happens once; each
    :meth:`solve` only replaces b = h, which Clarabel allows since version 0.10.

    Args:
        P: (d, d) symmetric positive semidefinite quadratic cost.
        c: (d,) linear cost.
        G: (m, d) constraint matrix.
        dims: (k,) cone dimensions summing to m.
        tol: relative tolerance of the residuals, the gap and the certificates.

    Raises:
        InputError: shapes that do not fit together.
    """

    def __init__(self, P: Any, c: Any, G: Any, dims: Any, tol: float = _tol.cone_solve):
        P, c, G, dims = _check(P, c, G, dims)
        self.m, self.d = G.shape
        self._p_cols, self._p_rows = np.nonzero(np.tri(self.d, dtype=bool))  # as _dense_csc(upper)
        self._settings = _clarabel_settings(tol)
        self._retry = _clarabel_settings(_tol.cone_retry) if tol < _tol.cone_retry else None
        self._solver = clarabel.DefaultSolver(
            _dense_csc(P, upper=True),
            c,
            _dense_csc(G),
            np.zeros(self.m),
            _clarabel_cones(dims),
            self._settings,
        )

    def solve(
        self,
        h: np.ndarray,
        P: np.ndarray | None = None,
        c: np.ndarray | None = None,
        G: np.ndarray | None = None,
    ) -> tuple[int, np.ndarray, np.ndarray, int]:
        """Solve for one constraint offset (and, if given, new values of P, c, G of the same shapes).

        Args:
            h: (m,) constraint offset.
            P: (d, d) a new quadratic cost, or None to keep it.
            c: (d,) a new linear cost, or None.
            G: (m, d) a new constraint matrix, or None.

        Returns:
            (status, x (d,), z (m,), iterations). x is NaN unless OPTIMAL; z is the dual, and
            when INFEASIBLE the certificate z in K, G^T z = 0, h.z = -1.
        """
        h = np.ascontiguousarray(h, dtype=float)
        changes: dict[str, Any] = {"b": h}
        if P is not None:
            changes["P"] = np.asarray(P, dtype=float)[self._p_rows, self._p_cols]
        if c is not None:
            changes["q"] = np.ascontiguousarray(c, dtype=float)
        if G is not None:
            changes["A"] = np.asarray(G, dtype=float).T.ravel()  # column by column, as _dense_csc
        self._solver.update(**changes)
        sol = self._solver.solve()
        status = _FROM_CLARABEL.get(sol.status, NUMERICAL)
        if status in (NUMERICAL, MAX_ITERATIONS) and self._retry is not None:
            # its last iterations lost accuracy before reaching tol: settle for tol.cone_retry
            self._solver.update(settings=self._retry)
            sol = self._solver.solve()
            status = _FROM_CLARABEL.get(sol.status, NUMERICAL)
            self._solver.update(settings=self._settings)
        x = np.array(sol.x)
        z = np.array(sol.z)
        if status == INFEASIBLE:
            z /= -(h @ z)
        if status != OPTIMAL:
            x[:] = math.nan
        return status, x, z, int(sol.iterations)


def solve_one(
    P: np.ndarray,
    c: np.ndarray,
    G: np.ndarray,
    h: np.ndarray,
    dims: np.ndarray,
    tol: float = _tol.cone_solve,
) -> tuple[int, np.ndarray, np.ndarray, int]:
    """Solve one problem with Clarabel; return (status, x, z, iterations) as ConeProgram.solve."""
    return ConeProgram(P, c, G, dims, tol).solve(h)


# ---- batches: the vectorized interior-point method ----
#
# Arrays carry the batch on their last axis: x (d, B), the slack and dual stacked as
# sz (2, m, B). The rows of G and h are permuted so that the cones of one dimension q form
# a block, viewed as (n, q, B): a few numpy calls then treat every cone of every problem.
# Small per-problem products are einsum calls (about twice as fast as broadcasting).

_TINY = _tol.ipm_floor  # floor under square roots and divisions of quantities that are >= 0
_INTERIOR = _tol.ipm_interior  # the start is shifted into K unless this far inside
_REG = _tol.ipm_regularization  # diagonal regularization of the reduced KKT matrix, relative to its trace
_REFINE_BELOW = _tol.ipm_refine_below  # KKT solves are refined once mu fell below this share of its start
_REFINE_STEPS = 2  # refinement steps: with one the last iterations may stall
_STEP_FRACTION = 0.99  # of the step to the cone boundary
_STALL = 5  # iterations without a better iterate that count as a stall
_CHUNK = 8192  # problems per pass: larger batches fall out of the cache


class _Layout:
    """The cones grouped by dimension: ``groups`` holds (q, first row, count) per block."""

    def __init__(self, dims: np.ndarray):
        starts = np.concatenate([[0], np.cumsum(dims)[:-1]])
        perm, groups, o = [], [], 0
        for q in np.unique(dims):
            heads = starts[dims == q]
            perm.append((heads[:, None] + np.arange(q)).ravel())
            groups.append((int(q), o, len(heads)))
            o += int(q) * len(heads)
        self.perm = np.concatenate(perm)
        self.groups = groups
        self.count = len(dims)

    def blocks(self, v: np.ndarray) -> list[np.ndarray]:
        """Views (..., n, q, B) of v (..., m, B), one per block."""
        shape = v.shape
        if len(self.groups) == 1:  # the usual case: one dimension for all cones
            q, _, n = self.groups[0]
            return [v.reshape(shape[:-2] + (n, q, shape[-1]))]
        return [v[..., o : o + n * q, :].reshape(shape[:-2] + (n, q, shape[-1])) for q, o, n in self.groups]


class _Scaling:
    """The Nesterov-Todd scaling W of every cone and problem, and lambda = W z = W^-1 s.

    Per cone W = eta (2 v v^T - J) with v the point halfway from e to the scaling point
    (Vandenberghe, sec. 4.3), so W^-1 u = (2 Jv (Jv.u) - J u) / eta. With s = sn s', z = zn z'
    (unit J-norm) and gamma^2 = (1 + s'.z') / 2: lambda = sqrt(sn zn) (gamma, ((gamma + z'_0) s'_1
    + (gamma + s'_0) z'_1) / (s'_0 + z'_0 + 2 gamma)) and det lambda = sn zn.
    """

    def __init__(self, layout: _Layout, sz: np.ndarray):
        self.layout = layout
        self.B = sz.shape[-1]
        self.inverse, self.scaled = [], []
        self.lam = np.empty(sz.shape[1:])
        for V, lam in zip(layout.blocks(sz), layout.blocks(self.lam)):
            V1 = V[:, :, 1:]
            norm = np.sqrt(np.maximum(V[:, :, 0] ** 2 - np.einsum("knqb,knqb->knb", V1, V1), _TINY))
            sn, zn = norm
            sb, zb = V / norm[:, :, None]
            gamma = np.sqrt(np.maximum(0.5 + 0.5 * np.einsum("nqb,nqb->nb", sb, zb), _TINY))
            sum0 = sb[:, 0] + zb[:, 0]
            v0 = np.sqrt(0.25 * sum0 / gamma + 0.5)
            Jv = np.empty_like(sb)
            Jv[:, 0] = v0
            np.multiply(zb[:, 1:] - sb[:, 1:], (0.25 / (gamma * v0))[:, None], out=Jv[:, 1:])
            ieta = np.sqrt(zn / sn)
            eJ = np.empty_like(Jv)  # J / eta spelled out, so that no operand broadcasts along B
            eJ[:, 0] = ieta
            eJ[:, 1:] = -ieta[:, None]
            self.inverse.append((Jv, (2.0 * ieta)[:, None] * Jv, eJ))
            root = np.sqrt(sn * zn)
            k = root / (sum0 + 2.0 * gamma)
            lam[:, 0] = root * gamma
            np.multiply(sb[:, 1:], ((gamma + zb[:, 0]) * k)[:, None], out=lam[:, 1:])
            lam[:, 1:] += zb[:, 1:] * ((gamma + sb[:, 0]) * k)[:, None]
            # p = lambda^(-1/2) = J lambda^(1/2) / sqrt(det lambda), lambda^(1/2) = (a, lambda_1 / 2a)
            a = np.sqrt(0.5 * (lam[:, 0] + root))
            iroot = 1.0 / root
            p = np.empty_like(Jv)
            p[:, 0] = a * iroot
            np.multiply(lam[:, 1:], (-0.5 * iroot / a)[:, None], out=p[:, 1:])
            self.scaled.append((p, 2.0 * p[:, 0], iroot, iroot * iroot, 1.0 / lam[:, 0]))

    def inv(self, V: np.ndarray) -> np.ndarray:
        """W^-1 V for V (..., m, B)."""
        out = np.empty_like(V)
        for Vg, Og, (Jv, a, eJ) in zip(self.layout.blocks(V), self.layout.blocks(out), self.inverse):
            np.multiply(a, np.einsum("nqb,...nqb->...nb", Jv, Vg)[..., None, :], out=Og)
            Og -= eJ * Vg
        return out

    def inv_columns(self, Gt: np.ndarray) -> np.ndarray:
        """W^-1 G as (d, m, B), from Gt = G^T: (d, m) shared, or (d, m, B) one per problem."""
        d, m = Gt.shape[:2]
        out = np.empty((d, m, self.B))
        shared = Gt.ndim == 2
        for (q, o, n), Og, (Jv, a, eJ) in zip(self.layout.groups, self.layout.blocks(out), self.inverse):
            if shared:
                Gg = Gt[:, o : o + n * q].reshape(d, n, q)
                np.multiply(a, np.einsum("nqb,inq->inb", Jv, Gg)[:, :, None], out=Og)
                Og -= np.einsum("nqb,inq->inqb", eJ, Gg)
            else:
                Gb = Gt[:, o : o + n * q].reshape(d, n, q, self.B)
                np.multiply(a, np.einsum("nqb,inqb->inb", Jv, Gb)[:, :, None], out=Og)
                Og -= eJ * Gb
        return out

    def rate(self, D: np.ndarray) -> np.ndarray:
        """(B,) the inverse of the longest step keeping lambda + alpha D[i] in K (i = 0, 1).

        In the scaled space the slack's and the dual's steps both start from lambda; lambda +
        a D is in K while e + a y is, y = P_p D (P_p = 2 p p^T - det(p) J, det p = 1 / sqrt(det
        lambda)), whose smallest eigenvalue is 1 + a (y_0 - |y_1|), |y_1|^2 = y_0^2 - det y.
        """
        worst = np.zeros(self.B)
        for Dg, (p, p0x2, iroot, idet, _) in zip(self.layout.blocks(D), self.scaled):
            D0, D1 = Dg[:, :, 0], Dg[:, :, 1:]
            y0 = p0x2 * np.einsum("knqb,nqb->knb", Dg, p) - iroot * D0
            det = D0 * D0 - np.einsum("knqb,knqb->knb", D1, D1)
            r = np.sqrt(np.maximum(y0 * y0 - idet * det, 0.0)) - y0
            np.maximum(worst, r.reshape(-1, self.B).max(axis=0), out=worst)
        return worst

    def centered(self, D: np.ndarray, smu: np.ndarray) -> np.ndarray:
        """The u (m, B) with lambda o u = sigma mu e - lambda o lambda - Ds o Dz, D = (Ds, Dz).

        o is the Jordan product; u is the scaled slack step of the combined direction before
        its dual part is taken off. D is (2, m, B), smu (B,).
        """
        out = np.empty_like(self.lam)
        blocks = self.layout.blocks
        parts = zip(blocks(self.lam), blocks(D), blocks(out), self.scaled)
        for L, (Ds, Dz), U, (_, _, _, idet, il0) in parts:
            L0, L1 = L[:, 0], L[:, 1:]
            r0 = smu - np.einsum("nqb,nqb->nb", L, L) - np.einsum("nqb,nqb->nb", Ds, Dz)
            r1 = (-2.0 * L0)[:, None] * L1
            r1 -= Ds[:, :1] * Dz[:, 1:]
            r1 -= Dz[:, :1] * Ds[:, 1:]
            u0 = (L0 * r0 - np.einsum("nqb,nqb->nb", L1, r1)) * idet
            U[:, 0] = u0
            r1 -= u0[:, None] * L1
            np.multiply(r1, il0[:, None], out=U[:, 1:])
        return out


def _shift_interior(sz: np.ndarray, layout: _Layout) -> None:
    """Move each problem's slack and dual (2, m, B) into the interior of K, adding a multiple of e."""
    worst = np.full(sz.shape[::2], -np.inf)
    for g in layout.blocks(sz):
        far = np.sqrt(np.einsum("knqb,knqb->knb", g[:, :, 1:], g[:, :, 1:])) - g[:, :, 0]
        np.maximum(worst, far.max(axis=1), out=worst)
    shift = (1.0 + worst) * (worst >= -_INTERIOR)
    for g in layout.blocks(sz):
        g[:, :, 0] += shift[:, None]


def _spd_inverse(K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverses of the symmetric positive definite K (d, d, B), and which were (B,).

    Gauss-Jordan elimination without pivoting, which is stable for such matrices, on the
    whole batch at once. Kept over numpy's batched ``cholesky`` (to tell the non-definite
    ones) + ``inv``: 1.4-12x faster for d = 3-9 and B = 800-8192, and no exception for a batch
    holding one non-definite matrix; scipy's ``cho_solve`` per matrix is 15-150x slower
    (``bench/bench_socp.py``, kernels).
    """
    d, _, B = K.shape
    A = np.zeros((d, 2 * d, B))
    A[:, :d] = K
    for i in range(d):
        A[i, d + i] = 1.0
    ok = np.ones(B, dtype=bool)
    for k in range(d):
        # columns left of k are unit vectors already, right of d + k still zero
        cols = slice(k, d + k + 1)
        pivot = A[k, k].copy()
        positive = pivot > 0.0
        ok &= positive
        pivot[~positive] = 1.0
        A[k, cols] /= pivot
        f = A[:, k].copy()
        f[k] = 0.0
        A[:, cols] -= f[:, None] * A[k, cols][None]
    return A[:, d:], ok


class _KKT:
    """[P G^T; G -W^2] [dx; dz] = [r1; r2] for every problem, in scaled form.

    With WG = W^-1 G, Dz = W dz and r2s = W^-1 r2: (P + WG^T WG) dx = r1 + WG^T r2s and
    Dz = WG dx - r2s. The d x d matrix is inverted once per iteration.
    """

    def __init__(self, P: np.ndarray, WG: np.ndarray):
        d = P.shape[0]
        self.P, self.WG = P, WG
        K = np.einsum("imb,jmb->ijb", WG, WG)
        K += P[:, :, None]
        reg = np.einsum("iib->b", K)
        reg *= _REG / d
        reg += _TINY
        for i in range(d):
            K[i, i] += reg
        self.Kinv, self.ok = _spd_inverse(K)

    def solve(self, r1: np.ndarray, r2s: np.ndarray, refine: int) -> tuple[np.ndarray, np.ndarray]:
        """(dx (d, B), Dz (m, B)) for r1 (d, B) and r2s (m, B).

        Refinement corrects the first block row, the only one the inverse leaves inexact.
        """
        WG, Kinv = self.WG, self.Kinv
        dx = np.einsum("ijb,jb->ib", Kinv, r1 + np.einsum("imb,mb->ib", WG, r2s))
        Dz = np.einsum("imb,ib->mb", WG, dx)
        Dz -= r2s
        for _ in range(refine):
            e1 = r1 - self.P @ dx - np.einsum("imb,mb->ib", WG, Dz)
            cx = np.einsum("ijb,jb->ib", Kinv, e1)
            dx += cx
            Dz += np.einsum("imb,ib->mb", WG, cx)
        return dx, Dz


def solve_batch(
    P: np.ndarray,
    c: np.ndarray,
    G: np.ndarray,
    H: np.ndarray,
    dims: np.ndarray,
    tol: float = _tol.cone_solve,
) -> tuple[np.ndarray, np.ndarray]:
    """Solve the problems sharing P, c and the cones, one per row h of H.

    Args:
        P: (d, d) symmetric positive semidefinite, with P + G^T G positive definite.
        c: (d,) linear cost.
        G: (m, d) constraint matrix shared by all problems, or (B, m, d), one per problem
            (many grasps' programs in one batch).
        H: (B, m) constraint offsets.
        dims: (k,) cone dimensions summing to m.
        tol: relative tolerance of the residuals and the gap.

    Returns:
        (status (B,), X (B, d)); rows of X that are not OPTIMAL are NaN. Unbounded problems
        end as MAX_ITERATIONS or NUMERICAL: only Clarabel tells them apart.

    Raises:
        InputError: shapes that do not fit together.
    """
    G = np.asarray(G, dtype=float)
    per_problem = G.ndim == 3
    P, c, G0, dims = _check(P, c, G[0] if per_problem else G, dims)
    H = np.atleast_2d(np.asarray(H, dtype=float))
    if H.ndim != 2 or H.shape[1] != G0.shape[0]:
        raise InputError(f"cone program: H {H.shape} needs {G0.shape[0]} columns")
    if per_problem and G.shape != (len(H), *G0.shape):
        raise InputError(f"cone program: G {G.shape} needs one {G0.shape} matrix per row of H ({len(H)})")
    layout = _Layout(dims)
    B = len(H)
    status = np.full(B, NUMERICAL, dtype=np.int64)
    X = np.full((B, G0.shape[1]), math.nan)
    size = -(-B // -(-B // _CHUNK)) if B else 1  # equal chunks of at most _CHUNK problems
    with np.errstate(all="ignore"):  # diverging problems run into inf and nan, then drop out
        for start in range(0, B, size):
            rows = slice(start, min(B, start + size))
            Ht = np.ascontiguousarray(H[rows][:, layout.perm].T)
            if per_problem:
                Gp = _Rows(np.ascontiguousarray(G[rows][:, layout.perm, :].transpose(1, 2, 0)))
            else:
                Gp = _Rows(np.ascontiguousarray(G0[layout.perm]))
            status[rows], X[rows] = _ipm(P, c, Gp, Ht, layout, tol)
    return status, X


class _Rows:
    """The constraint matrix of a batch: shared (m, d), or one per problem (m, d, B)."""

    def __init__(self, G: np.ndarray):
        self.G = G
        self.shared = G.ndim == 2
        self.m, self.d = G.shape[:2]
        self.Gt = np.ascontiguousarray(G.T) if self.shared else np.ascontiguousarray(G.transpose(1, 0, 2))

    def times(self, x: np.ndarray) -> np.ndarray:
        """G x for x (d, B): (m, B)."""
        return self.G @ x if self.shared else np.einsum("mdb,db->mb", self.G, x)

    def transposed_times(self, z: np.ndarray) -> np.ndarray:
        """G^T z for z (m, B): (d, B)."""
        return self.Gt @ z if self.shared else np.einsum("dmb,mb->db", self.Gt, z)

    def norm2(self) -> np.ndarray | float:
        """|G|_F^2 of each problem (a float when shared)."""
        return float((self.G * self.G).sum()) if self.shared else np.einsum("mdb,mdb->b", self.G, self.G)

    def start(self, P: np.ndarray, H: np.ndarray, c: np.ndarray) -> np.ndarray:
        """X (d, B) solving (P + G^T G) x = G^T h - c for each problem (the start)."""
        d = self.d
        if self.shared:
            K0 = P + self.Gt @ self.G
            K0[np.diag_indices(d)] += _REG * np.trace(K0) / d + _TINY
            return np.linalg.solve(K0, self.Gt @ H - c[:, None])
        K0 = np.einsum("mib,mjb->bij", self.G, self.G) + P
        K0[:, np.arange(d), np.arange(d)] += (_REG * np.einsum("bii->b", K0) / d + _TINY)[:, None]
        rhs = (self.transposed_times(H) - c[:, None]).T[:, :, None]
        return np.linalg.solve(K0, rhs)[:, :, 0].T

    def keep(self, keep: np.ndarray) -> _Rows:
        """The rows of the problems still running."""
        return self if self.shared else _Rows(self.G[:, :, keep])


def _ipm(
    P: np.ndarray, c: np.ndarray, G: _Rows, H: np.ndarray, layout: _Layout, tol: float
) -> tuple[np.ndarray, np.ndarray]:
    """The interior-point iterations for the problems of H (m, B) (rows in layout order)."""
    m, d = G.m, G.d
    B = H.shape[1]
    status = np.full(B, NUMERICAL, dtype=np.int64)
    X = np.full((B, d), math.nan)
    idx = np.arange(B)  # which problem each column still holds
    # start (Clarabel's): the KKT solution with W = I, both slacks shifted into K
    x = G.start(P, H, c)
    sz = np.empty((2, m, B))  # slack s and dual z
    np.subtract(H, G.times(x), out=sz[0])
    np.negative(sz[0], out=sz[1])
    _shift_interior(sz, layout)
    tau, kappa = np.ones(B), np.ones(B)
    hnorm = np.maximum(1.0, np.sqrt(np.einsum("mb,mb->b", H, H)))
    cnorm = max(1.0, float(np.linalg.norm(c)))
    cc = np.broadcast_to(c[:, None], (d, B))
    best = np.zeros((d, B))  # the most accurate iterate so far, and its accuracy
    best_res = np.full(B, np.inf)
    since = np.zeros(B, dtype=np.int64)  # iterations since best improved
    mu0 = None
    broken = np.zeros(B, dtype=bool)
    safe = max(_tol.cone_safe, tol)
    gnorm2 = G.norm2()
    for _ in range(ITER_MAX):
        s, z = sz
        Px = P @ x
        Gtz = G.transposed_times(z)
        xPx = np.einsum("ib,ib->b", x, Px)
        hz = np.einsum("mb,mb->b", H, z)
        cx = c @ x
        rx = Px + Gtz
        rx += c[:, None] * tau
        rz = s - H * tau
        rz += G.times(x)
        rt = kappa + cx + hz + xPx / tau
        mu = (np.einsum("mb,mb->b", s, z) + tau * kappa) / (layout.count + 1)
        if mu0 is None:
            mu0 = mu
        itau = 1.0 / tau
        pres = np.sqrt(np.einsum("mb,mb->b", rz, rz)) * itau / hnorm
        dres = np.sqrt(np.einsum("ib,ib->b", rx, rx)) * (itau / cnorm)
        pcost = (0.5 * xPx * itau + cx) * itau
        dcost = (-0.5 * xPx * itau - hz) * itau
        gap = np.abs(pcost - dcost)
        relgap = gap / np.maximum(_TINY, np.minimum(np.abs(pcost), np.abs(dcost)))
        worst = np.maximum(np.maximum(pres, dres), np.minimum(gap, relgap))
        ok = ~broken
        better = ok & (worst < best_res)  # nan compares False
        since += 1
        since *= ~better
        np.copyto(best_res, worst, where=better)
        np.copyto(best, x * itau, where=better)
        conv = ok & (worst < tol)
        # z certifies infeasibility with |G^T z| <= tol |G| |z|: it is exact for a G changed by tol
        certified = np.einsum("ib,ib->b", Gtz, Gtz) <= tol**2 * gnorm2 * np.einsum("mb,mb->b", z, z)
        infeas = ok & ~conv & (hz < 0) & certified
        # at the accuracy floor: the best iterate is good enough and no longer improves
        stuck = (since >= _STALL) & (best_res < safe)
        stall = ~conv & ~infeas & (broken | ~np.isfinite(worst) | stuck)
        done = conv | infeas | stall
        if done.any():
            status[idx[conv]] = OPTIMAL
            X[idx[conv]] = (x[:, conv] * itau[conv]).T
            status[idx[infeas]] = INFEASIBLE
            good = stall & (best_res < safe)
            status[idx[good]] = OPTIMAL
            X[idx[good]] = best[:, good].T
            keep = ~done
            if not keep.any():
                return status, X
            x, H, best, rx, rz, Px = (a[:, keep] for a in (x, H, best, rx, rz, Px))
            sz = sz[:, :, keep]
            tau, kappa, hnorm, best_res, since, idx, mu0, rt, mu, xPx, itau = (
                a[keep] for a in (tau, kappa, hnorm, best_res, since, idx, mu0, rt, mu, xPx, itau)
            )
            cc = cc[:, keep]
            G = G.keep(keep)
            if not G.shared:
                gnorm2 = np.asarray(gnorm2)[keep]
        n = x.shape[1]
        W = _Scaling(layout, sz)
        lam = W.lam
        kkt = _KKT(P, W.inv_columns(G.Gt))
        refine = _REFINE_STEPS if (mu < _REFINE_BELOW * mu0).any() else 0
        hr = np.empty((2, m, n))
        hr[0] = H
        hr[1] = rz
        hs, rzs = W.inv(hr)  # W^-1 h, W^-1 rz
        # the tau direction: rhs (-c, h)
        x1, Dz1 = kkt.solve(-cc, hs, refine)
        cP = Px * (2.0 * itau)
        cP += cc
        denom = np.einsum("ib,ib->b", cP, x1) + np.einsum("mb,mb->b", hs, Dz1) - (kappa + xPx * itau) * itau
        # affine direction: rhs (-rx, s - rz); sigma from how far it gets
        dxa, Dza = kkt.solve(-rx, lam - rzs, refine)
        dtau = (kappa - rt - np.einsum("ib,ib->b", cP, dxa) - np.einsum("mb,mb->b", hs, Dza)) / denom
        dkap_a = -kappa * (1.0 + dtau * itau)
        D = np.empty((2, m, n))  # scaled slack and dual steps
        np.multiply(dtau, Dz1, out=D[1])
        D[1] += Dza
        np.subtract(-lam, D[1], out=D[0])
        rate = np.maximum(W.rate(D), np.maximum(-dtau * itau, -dkap_a / kappa))
        sigma = (1.0 - 1.0 / np.maximum(rate, 1.0)) ** 3  # (1 - min(1, step))^3
        # combined step: centering plus Mehrotra's second-order correction
        t1 = W.centered(D, sigma * mu)
        dk = -kappa * tau - dtau * dkap_a + sigma * mu
        scale = 1.0 - sigma
        r2s = rzs * -scale
        r2s -= t1
        dx2, Dz2 = kkt.solve(rx * -scale, r2s, refine)
        dtau = -scale * rt - dk * itau - np.einsum("ib,ib->b", cP, dx2) - np.einsum("mb,mb->b", hs, Dz2)
        dtau /= denom
        dx2 += dtau * x1
        dkap = (dk - kappa * dtau) * itau
        np.multiply(dtau, Dz1, out=D[1])
        D[1] += Dz2
        np.subtract(t1, D[1], out=D[0])
        rate = np.maximum(np.maximum(W.rate(D), 0.0), np.maximum(-dtau * itau, -dkap / kappa))
        alpha = np.minimum(1.0, _STEP_FRACTION / rate)
        x += alpha * dx2
        step = np.empty((2, m, n))
        step[0] = H * dtau  # the slack from the primal row, whose residual then stays exact
        step[0] -= rz * scale
        step[0] -= G.times(dx2)
        step[1] = W.inv(D[1])
        step *= alpha
        sz += step
        tau += alpha * dtau
        kappa += alpha * dkap
        broken = ~kkt.ok | ~((tau > 0) & (kappa > 0) & np.isfinite(tau))
    good = best_res < safe
    status[idx] = np.where(good, OPTIMAL, MAX_ITERATIONS)
    X[idx[good]] = best[:, good].T
    return status, X
