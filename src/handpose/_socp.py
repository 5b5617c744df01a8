"""A small dense second-order-cone solver for the friction problems.

Solves ``minimize 1/2 x.P x + c.x  subject to  h - G x in K`` where K is a product of
second-order cones ``{(t, v) : t >= |v|}`` (a cone of dimension 1 is the half-line t >= 0),
with the homogeneous self-dual embedding for quadratic objectives of Clarabel (Goulart and
Chen, 2024): Nesterov-Todd scaling, Mehrotra predictor-corrector, infeasibility
certificates (the scaling and step computations follow Vandenberghe's notes on CVXOPT).
The problems handpose builds have a handful of variables and cones, so each KKT solve is a
d x d Cholesky solve of P + G^T W^-2 G with one step of iterative refinement.

The kernel is compiled with numba when it is installed (``cache=True``: once per machine);
without numba the same code runs as plain Python, correct but about 100 times slower.
"""

from __future__ import annotations

import math

import numpy as np

try:  # numba is a dependency; the fallback keeps the package importable without it
    from numba import njit, prange
except ImportError:  # pragma: no cover - exercised only without numba
    prange = range

    def njit(*args, **kwargs):  # type: ignore[no-redef]
        """Identity decorator standing in for numba.njit."""
        if args and callable(args[0]):
            return args[0]
        return lambda f: f


OPTIMAL, INFEASIBLE, MAX_ITERATIONS, NUMERICAL = 0, 1, 2, 3
STATUS = {
    OPTIMAL: "optimal",
    INFEASIBLE: "infeasible",
    MAX_ITERATIONS: "max_iterations",
    NUMERICAL: "numerical",
}

TOL = 1e-9  # default relative tolerance of the residuals and the duality gap
INF_TOL = 1e-9  # infeasibility certificate
ITER_MAX = 60
REFINE_BELOW = 1e-5  # KKT solves are refined once mu has fallen below this share of its start
SAFE_TOL = 1e-6  # a stalled run's best iterate is accepted when this accurate


@njit(cache=True, error_model="numpy", inline="always")
def _jdot(x, y, o, q):
    r = x[o] * y[o]
    for j in range(o + 1, o + q):
        r -= x[j] * y[j]
    return r


@njit(cache=True, error_model="numpy")
def _shift_interior(v, dims):
    """Move v into the interior of K by adding a multiple of the identity (in place)."""
    worst = -1e300
    o = 0
    for q in dims:
        n1 = 0.0
        for j in range(o + 1, o + q):
            n1 += v[j] * v[j]
        worst = max(worst, math.sqrt(n1) - v[o])
        o += q
    if worst >= -1e-8:
        o = 0
        for q in dims:
            v[o] += 1.0 + worst
            o += q


@njit(cache=True, error_model="numpy")
def _nt_scaling(s, z, dims, wbar, eta):
    """Nesterov-Todd scaling of each cone: W = eta (2 v v^T - J) with W z = W^-1 s.

    (Vandenberghe, "The CVXOPT linear and quadratic cone program solvers", sec. 4.3):
    wbar = (s/|s|_J + J z/|z|_J) / (2 gamma) is the scaled point lambda / |lambda|_J, and
    v = (wbar + e) / sqrt(2 (wbar_0 + 1)) is halfway from e to it. ``wbar`` receives v.
    """
    o = 0
    for k in range(len(dims)):
        q = dims[k]
        sn = math.sqrt(max(_jdot(s, s, o, q), 1e-300))
        zn = math.sqrt(max(_jdot(z, z, o, q), 1e-300))
        dot = 0.0
        for j in range(o, o + q):
            dot += s[j] * z[j]
        gamma = math.sqrt(max((1.0 + dot / (sn * zn)) / 2.0, 1e-300))
        w0 = (s[o] / sn + z[o] / zn) / (2.0 * gamma)
        norm = math.sqrt(2.0 * (w0 + 1.0))
        wbar[o] = (w0 + 1.0) / norm
        for j in range(o + 1, o + q):
            wbar[j] = (s[j] / sn - z[j] / zn) / (2.0 * gamma) / norm
        eta[k] = math.sqrt(sn / zn)
        o += q


@njit(cache=True, error_model="numpy", inline="always")
def _apply_w(v, dims, wbar, eta, out, inverse):
    """Out = W v (or W^-1 v) cone by cone."""
    o = 0
    for k in range(len(dims)):
        q = dims[k]
        if inverse:
            # W^-1 = (2 J wbar wbar^T J - J) / eta
            d = wbar[o] * v[o]
            for j in range(o + 1, o + q):
                d -= wbar[j] * v[j]
            out[o] = (2.0 * wbar[o] * d - v[o]) / eta[k]
            for j in range(o + 1, o + q):
                out[j] = (-2.0 * wbar[j] * d + v[j]) / eta[k]
        else:
            d = 0.0
            for j in range(o, o + q):
                d += wbar[j] * v[j]
            out[o] = eta[k] * (2.0 * wbar[o] * d - v[o])
            for j in range(o + 1, o + q):
                out[j] = eta[k] * (2.0 * wbar[j] * d + v[j])
        o += q


@njit(cache=True, error_model="numpy", inline="always")
def _jordan(x, y, dims, out):
    """Out = x o y (Jordan product, cone by cone)."""
    o = 0
    for q in dims:
        d = 0.0
        for j in range(o, o + q):
            d += x[j] * y[j]
        for j in range(o + 1, o + q):
            out[j] = x[o] * y[j] + y[o] * x[j]
        out[o] = d
        o += q


@njit(cache=True, error_model="numpy", inline="always")
def _jordan_div(lam, v, dims, out):
    """Out = u solving lam o u = v (lam in the interior)."""
    o = 0
    for q in dims:
        det = _jdot(lam, lam, o, q)
        d = 0.0
        for j in range(o + 1, o + q):
            d += lam[j] * v[j]
        u0 = (lam[o] * v[o] - d) / det
        out[o] = u0
        for j in range(o + 1, o + q):
            out[j] = (v[j] - u0 * lam[j]) / lam[o]
        o += q


@njit(cache=True, error_model="numpy", inline="always")
def _max_step(x, dx, dims):
    """Largest alpha with x + alpha dx in K (x in the interior), capped at 1e300."""
    best = 1e300
    o = 0
    for q in dims:
        if q == 1:
            if dx[o] < 0:
                best = min(best, -x[o] / dx[o])
        else:
            a = _jdot(dx, dx, o, q)
            b = _jdot(x, dx, o, q)
            c = _jdot(x, x, o, q)
            # smallest positive root of a t^2 + 2 b t + c = 0 (c > 0)
            if abs(a) < 1e-300:
                if b < 0:
                    best = min(best, -c / (2.0 * b))
            else:
                disc = b * b - a * c
                if disc >= 0:
                    r = math.sqrt(disc)
                    t1 = (-b - r) / a
                    t2 = (-b + r) / a
                    lo, hi = min(t1, t2), max(t1, t2)
                    if lo > 0:
                        best = min(best, lo)
                    elif hi > 0:
                        best = min(best, hi)
            if dx[o] < 0:  # the t component must stay positive too
                best = min(best, -x[o] / dx[o])
        o += q
    return best


@njit(cache=True, error_model="numpy")
def _factor(P, G, dims, wbar, eta, L, WG, col, out):
    """WG = W^-1 G and the Cholesky factor L of P + (W^-1 G)^T (W^-1 G) (lower triangular).

    The Gram form keeps the factorization accurate when W is badly scaled late in a run.
    """
    m, d = G.shape
    for c in range(d):
        for r in range(m):
            col[r] = G[r, c]
        _apply_w(col, dims, wbar, eta, out, True)
        for r in range(m):
            WG[r, c] = out[r]
    trace = 0.0
    for i in range(d):
        for j in range(i + 1):
            acc = P[i, j]
            for r in range(m):
                acc += WG[r, i] * WG[r, j]
            L[i, j] = acc
        trace += L[i, i]
    reg = 1e-13 * trace / d + 1e-300
    for j in range(d):
        acc = L[j, j] + reg
        for k in range(j):
            acc -= L[j, k] * L[j, k]
        if not acc > 0.0:
            return False
        L[j, j] = math.sqrt(acc)
        for i in range(j + 1, d):
            acc = L[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            L[i, j] = acc / L[j, j]
    return True


@njit(cache=True, error_model="numpy")
def _kkt_reduced(dims, wbar, eta, L, WG, r1, r2, dx, dz, t1, t2):
    """Dx from (P + G^T W^-2 G) dx = r1 + (W^-1 G)^T W^-1 r2; dz = W^-1 (W^-1 G dx - W^-1 r2)."""
    m, d = WG.shape
    _apply_w(r2, dims, wbar, eta, t1, True)  # W^-1 r2
    for i in range(d):
        acc = r1[i]
        for r in range(m):
            acc += WG[r, i] * t1[r]
        dx[i] = acc
    for i in range(d):  # forward substitution
        acc = dx[i]
        for k in range(i):
            acc -= L[i, k] * dx[k]
        dx[i] = acc / L[i, i]
    for i in range(d - 1, -1, -1):  # backward substitution
        acc = dx[i]
        for k in range(i + 1, d):
            acc -= L[k, i] * dx[k]
        dx[i] = acc / L[i, i]
    for r in range(m):
        acc = -t1[r]
        for i in range(d):
            acc += WG[r, i] * dx[i]
        t2[r] = acc
    _apply_w(t2, dims, wbar, eta, dz, True)


@njit(cache=True, error_model="numpy")
def _kkt(P, G, dims, wbar, eta, L, WG, refine, r1, r2, dx, dz, t1, t2, e1, e2, cx, cz):
    """Solve [P G^T; G -W^2] [dx; dz] = [r1; r2], refined once against the full system if asked.

    The reduced system squares the conditioning of the scaled constraints; late in a run a
    refinement step keeps the residuals near machine precision.
    """
    m, d = G.shape
    _kkt_reduced(dims, wbar, eta, L, WG, r1, r2, dx, dz, t1, t2)
    if not refine:
        return
    for i in range(d):
        acc = r1[i]
        for k in range(d):
            acc -= P[i, k] * dx[k]
        for r in range(m):
            acc -= G[r, i] * dz[r]
        e1[i] = acc
    _apply_w(dz, dims, wbar, eta, t1, False)
    _apply_w(t1, dims, wbar, eta, t2, False)  # W^2 dz
    for r in range(m):
        acc = r2[r] + t2[r]
        for i in range(d):
            acc -= G[r, i] * dx[i]
        e2[r] = acc
    _kkt_reduced(dims, wbar, eta, L, WG, e1, e2, cx, cz, t1, t2)
    for i in range(d):
        dx[i] += cx[i]
    for r in range(m):
        dz[r] += cz[r]


@njit(cache=True, error_model="numpy")
def solve(P, c, G, h, dims, x, s, z, tol):
    """Solve min 1/2 x.P x + c.x s.t. h - G x in K; write x, s, z; return (status, iterations).

    Args:
        P: (d, d) symmetric positive semidefinite, with P + G^T G positive definite.
        c: (d,) linear objective.
        G: (m, d) constraint matrix.
        h: (m,) constraint offset.
        dims: (k,) int64 cone dimensions summing to m.
        x: (d,) output, the primal solution.
        s: (m,) output, the slack h - G x.
        z: (m,) output, the dual (for INFEASIBLE a certificate: z in K, G^T z = 0, h.z = -1).
        tol: relative tolerance of the residuals and the gap (1e-9 for exact answers).
    """
    m, d = G.shape
    ncones = len(dims)
    wbar = np.empty(m)
    eta = np.empty(ncones)
    L = np.zeros((d, d))
    WG = np.empty((m, d))
    t1 = np.empty(m)
    t2 = np.empty(m)
    lam = np.empty(m)
    ds_rhs = np.empty(m)
    r1 = np.empty(d)
    r2 = np.empty(m)
    x1 = np.empty(d)
    z1 = np.empty(m)
    x2 = np.empty(d)
    z2 = np.empty(m)
    dx = np.empty(d)
    dz = np.empty(m)
    dsv = np.empty(m)
    dsa_s = np.empty(m)
    dza_s = np.empty(m)
    rx = np.empty(d)
    rz = np.empty(m)
    Px = np.empty(d)
    k1 = np.empty(d)  # work space of the KKT refinement
    k2 = np.empty(m)
    k3 = np.empty(d)
    k4 = np.empty(m)
    best = np.empty(d)
    best_res = 1e300

    # start (Clarabel): one KKT solve with W = I, both slacks shifted into the cone
    ones = np.ones(ncones)
    for j in range(m):
        wbar[j] = 0.0
    o = 0
    for k in range(ncones):
        wbar[o] = 1.0  # v = e: W = 2 e e^T - J = I
        o += dims[k]
    if not _factor(P, G, dims, wbar, ones, L, WG, t1, t2):
        return NUMERICAL, 0
    for i in range(d):
        r1[i] = -c[i]
    for j in range(m):
        r2[j] = h[j]
    _kkt(P, G, dims, wbar, ones, L, WG, True, r1, r2, x, z, t1, t2, k1, k2, k3, k4)
    for j in range(m):
        s[j] = -z[j]
    _shift_interior(s, dims)
    _shift_interior(z, dims)
    tau, kappa = 1.0, 1.0
    hnorm = max(1.0, math.sqrt(np.sum(h * h)))
    cnorm = max(1.0, math.sqrt(np.sum(c * c)))

    for it in range(ITER_MAX):
        for i in range(d):
            acc = 0.0
            for k in range(d):
                acc += P[i, k] * x[k]
            Px[i] = acc
        xPx = 0.0
        cx = 0.0
        for i in range(d):
            xPx += x[i] * Px[i]
            cx += c[i] * x[i]
        for i in range(d):
            acc = Px[i] + c[i] * tau
            for r in range(m):
                acc += G[r, i] * z[r]
            rx[i] = acc
        hz = 0.0
        sz = 0.0
        for r in range(m):
            acc = s[r] - h[r] * tau
            for i in range(d):
                acc += G[r, i] * x[i]
            rz[r] = acc
            hz += h[r] * z[r]
            sz += s[r] * z[r]
        rt = kappa + cx + hz + xPx / tau
        mu = (sz + tau * kappa) / (ncones + 1)
        if it == 0:
            mu0 = mu
        pres = math.sqrt(np.sum(rz * rz)) / tau / hnorm
        dres = math.sqrt(np.sum(rx * rx)) / tau / cnorm
        pcost = 0.5 * xPx / (tau * tau) + cx / tau
        dcost = -0.5 * xPx / (tau * tau) - hz / tau
        gap = abs(pcost - dcost)
        relgap = gap / max(1e-300, min(abs(pcost), abs(dcost)))
        if not (math.isfinite(pres) and math.isfinite(dres) and math.isfinite(gap)):
            break
        worst = max(pres, dres, min(gap, relgap))
        if worst < best_res:
            best_res = worst
            for i in range(d):
                best[i] = x[i] / tau
        if pres < tol and dres < tol and (gap < tol or relgap < tol):
            for i in range(d):
                x[i] /= tau
            for r in range(m):
                s[r] /= tau
                z[r] /= tau
            return OPTIMAL, it
        if hz < 0:
            gz = 0.0
            for i in range(d):
                acc = 0.0
                for r in range(m):
                    acc += G[r, i] * z[r]
                gz += acc * acc
            if math.sqrt(gz) / (-hz) < INF_TOL * cnorm:
                for r in range(m):
                    z[r] /= -hz
                return INFEASIBLE, it

        _nt_scaling(s, z, dims, wbar, eta)
        _apply_w(z, dims, wbar, eta, lam, False)
        if not _factor(P, G, dims, wbar, eta, L, WG, t1, t2):
            break
        refine = mu < REFINE_BELOW * mu0
        # the tau direction: [P G^T; G -W^2] [x1; z1] = [-c; h]
        for i in range(d):
            r1[i] = -c[i]
        for r in range(m):
            r2[r] = h[r]
        _kkt(P, G, dims, wbar, eta, L, WG, refine, r1, r2, x1, z1, t1, t2, k1, k2, k3, k4)
        # c + 2 P xi, with xi = x / tau
        denom = -kappa / tau - xPx / (tau * tau)
        for i in range(d):
            denom += (c[i] + 2.0 * Px[i] / tau) * x1[i]
        for r in range(m):
            denom += h[r] * z1[r]

        dtau_a, dkap_a, sigma = 0.0, 0.0, 0.0
        for phase in range(2):
            _jordan(lam, lam, dims, t1)
            if phase == 0:
                for r in range(m):
                    ds_rhs[r] = -t1[r]
                dk = -kappa * tau
                scale = 1.0
            else:
                _jordan(dsa_s, dza_s, dims, t2)
                for r in range(m):
                    ds_rhs[r] = -t1[r] - t2[r]
                o = 0
                for k in range(ncones):
                    ds_rhs[o] += sigma * mu
                    o += dims[k]
                dk = -kappa * tau - dtau_a * dkap_a + sigma * mu
                scale = 1.0 - sigma
            _jordan_div(lam, ds_rhs, dims, t1)
            _apply_w(t1, dims, wbar, eta, dsv, False)  # W (lam \ ds_rhs)
            for i in range(d):
                r1[i] = -scale * rx[i]
            for r in range(m):
                r2[r] = -scale * rz[r] - dsv[r]
            _kkt(P, G, dims, wbar, eta, L, WG, refine, r1, r2, x2, z2, t1, t2, k1, k2, k3, k4)
            num = -scale * rt - dk / tau
            for i in range(d):
                num -= (c[i] + 2.0 * Px[i] / tau) * x2[i]
            for r in range(m):
                num -= h[r] * z2[r]
            dtau = num / denom
            for i in range(d):
                dx[i] = x2[i] + dtau * x1[i]
            for r in range(m):
                dz[r] = z2[r] + dtau * z1[r]
            _apply_w(dz, dims, wbar, eta, t1, False)
            _apply_w(t1, dims, wbar, eta, t2, False)
            for r in range(m):
                t1[r] = dsv[r] - t2[r]  # ds = W (lam \ ds_rhs) - W^2 dz
            dkap = (dk - kappa * dtau) / tau
            step = min(_max_step(s, t1, dims), _max_step(z, dz, dims))
            if dtau < 0:
                step = min(step, -tau / dtau)
            if dkap < 0:
                step = min(step, -kappa / dkap)
            if phase == 0:
                sigma = (1.0 - min(1.0, step)) ** 3
                _apply_w(t1, dims, wbar, eta, dsa_s, True)
                _apply_w(dz, dims, wbar, eta, dza_s, False)
                dtau_a, dkap_a = dtau, dkap
            else:
                alpha = min(1.0, 0.99 * step)
                for i in range(d):
                    x[i] += alpha * dx[i]
                for r in range(m):
                    s[r] += alpha * t1[r]
                    z[r] += alpha * dz[r]
                tau += alpha * dtau
                kappa += alpha * dkap
        if not (tau > 0 and kappa > 0 and math.isfinite(tau)):
            break
    # stalled: the best iterate, if it is accurate enough to trust
    for i in range(d):
        x[i] = best[i]
    if best_res < max(SAFE_TOL, tol):
        return OPTIMAL, it
    return NUMERICAL, it


@njit(cache=True, error_model="numpy", parallel=True)
def solve_many(P, c, G, H, dims, X, status, tol):
    """Solve min 1/2 x.P x + c.x s.t. H[b] - G x in K for every row b of H (same P, c, G).

    The problems are independent and split over the machine's cores.
    """
    B = H.shape[0]
    m, d = G.shape
    for b in prange(B):
        x = np.empty(d)
        s = np.empty(m)
        z = np.empty(m)
        st, _ = solve(P, c, G, H[b], dims, x, s, z, tol)
        status[b] = st
        for i in range(d):
            X[b, i] = x[i]


@njit(cache=True, error_model="numpy")
def in_cones(S, dims, out):
    """out[b] = whether row b of S lies in every cone of K."""
    for b in range(S.shape[0]):
        ok = True
        o = 0
        for q in dims:
            n1 = 0.0
            for j in range(o + 1, o + q):
                n1 += S[b, j] * S[b, j]
            if S[b, o] < 0.0 or n1 > S[b, o] * S[b, o]:
                ok = False
                break
            o += q
        out[b] = ok


def _f64(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def solve_one(
    P: np.ndarray, c: np.ndarray, G: np.ndarray, h: np.ndarray, dims: np.ndarray, tol: float = TOL
) -> tuple[int, np.ndarray, np.ndarray, int]:
    """Solve one problem; return (status, x, z, iterations)."""
    m, d = G.shape
    x, s, z = np.empty(d), np.empty(m), np.empty(m)
    st, it = solve(
        _f64(P), _f64(c), _f64(G), _f64(h), np.ascontiguousarray(dims, dtype=np.int64), x, s, z, tol
    )
    return int(st), x, z, int(it)


def solve_batch(
    P: np.ndarray, c: np.ndarray, G: np.ndarray, H: np.ndarray, dims: np.ndarray, tol: float = TOL
) -> tuple[np.ndarray, np.ndarray]:
    """Solve a batch sharing P, c, G, with one h per row of H; return (status, X)."""
    B = H.shape[0]
    X = np.empty((B, G.shape[1]))
    status = np.empty(B, dtype=np.int64)
    solve_many(_f64(P), _f64(c), _f64(G), _f64(H), np.ascontiguousarray(dims, dtype=np.int64), X, status, tol)
    return status, X
