"""Benchmark the cone-program solvers of the friction model, measured in the same process.

Run: ``.venv/bin/python bench/bench_socp.py`` (``--quick`` for a short run). Printed:

- the posture sweep's problems (five shipped objects, mu 0.2 / 0.5 / 1.0, 800 and 5000
  directions, the sweep's tolerance): per-solve time of a loop over the warm Clarabel
  solver (``ConeProgram``: update b, solve) and of the vectorized solver (``solve_batch``),
  the throughput ratio, the largest relative difference of the fixed-posture cost and the
  feasibility verdicts that differ;
- one fixed-posture solve: ``ConeProgram.solve`` against ``clarabel.DefaultSolver`` called
  directly (the wrapper's overhead), warm and built afresh;
- the two home-made kernels against the library calls they stand for: ``_spd_inverse``
  (batched Gauss-Jordan of the KKT matrices, (d, d, B)) against numpy's batched
  ``np.linalg.cholesky`` + ``np.linalg.inv`` and scipy's ``cholesky`` + ``cho_solve`` per
  problem; ``_dense_csc`` against ``scipy.sparse.csc_matrix(A)`` (which drops the zeros
  that ``ConeProgram.solve``'s in-place updates need as entries).

The two are run alternately and each figure is the best of a few repeats, so that other
load on the machine skews both alike. numpy's BLAS threads barely matter here (the
matrices are 9 x 3); compare with ``OPENBLAS_NUM_THREADS=1``.
"""

from __future__ import annotations

import math
import os
import statistics
import sys
import time

import clarabel
import numpy as np
import scipy.sparse as sp

from handpose.core.contacts import project_contacts
from handpose.core.grasp import build_grasp
from handpose.friction import socp as _socp
from handpose.friction.directions import fibonacci_sphere
from handpose.friction.model import FrictionModel
from handpose.geometry.objects import load_object
from handpose.tolerances import tol

SWEEP_TOL = tol.cone_sweep

OBJECTS = ["box", "sphere", "cylinder", "egg", "bottle"]
MUS = [0.2, 0.5, 1.0]
SIZES = [800, 5000]


def best_of(repeat: int, fn) -> float:
    """The shortest of ``repeat`` runs of fn() [s]."""
    best = math.inf
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def clarabel_loop(program: _socp.ConeProgram, H: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Solve each row of H with the warm Clarabel solver: (status, X)."""
    status = np.empty(len(H), dtype=np.int64)
    X = np.empty((len(H), program.d))
    for b, h in enumerate(H):
        status[b], X[b], _, _ = program.solve(h)
    return status, X


def sweep_problem(name: str, mu: float, n: int) -> tuple[FrictionModel, np.ndarray, np.ndarray]:
    """The fixed-posture problems of a sweep over n directions: (model, U, H)."""
    obj = load_object(name)
    grasp = build_grasp(obj, project_contacts(obj, obj.default_contacts))
    model = FrictionModel(grasp, mu, margin=1.0, min_normal=0.0)
    U = fibonacci_sphere(n)
    return model, U, model.program.rows.h(U)


def compare_batches(repeat: int, sizes: list[int]) -> None:
    """The sweep table: Clarabel loop against the vectorized solver."""
    print(f"posture-sweep problems, tol = {SWEEP_TOL:g} (d = 3 variables, three 3-D cones)")
    print(
        f"{'object':<9} {'mu':>4} {'B':>5}  {'Clarabel loop':>13}  {'vectorized':>10}  {'ratio':>6}"
        f"  {'max rel dV':>10}  {'verdicts':>8}"
    )
    ratios = {n: [] for n in sizes}
    for n in sizes:
        for name in OBJECTS:
            for mu in MUS:
                model, U, H = sweep_problem(name, mu, n)
                p = model.program
                args = (p.P, p.c, p.G)
                program = _socp.ConeProgram(*args, p.rows.dims, SWEEP_TOL)

                def loop(program=program, H=H):
                    return clarabel_loop(program, H)

                def vectorized(args=args, H=H, dims=p.rows.dims):
                    return _socp.solve_batch(*args, H, dims, SWEEP_TOL)

                t_loop = t_vec = math.inf
                for _ in range(repeat):  # alternate, so that load on the machine hits both
                    t_loop = min(t_loop, best_of(1, loop))
                    t_vec = min(t_vec, best_of(1, vectorized))
                st_c, X_c = loop()
                st_v, X_v = vectorized()
                ok_c, ok_v = st_c == _socp.OPTIMAL, st_v == _socp.OPTIMAL
                both = ok_c & ok_v
                base = p.base_cost(U)  # V / (Mg)^2 = |Phi_e u|^2 + |y|^2
                V_c = base[both] + (X_c[both] ** 2).sum(axis=1)
                V_v = base[both] + (X_v[both] ** 2).sum(axis=1)
                worst = float(np.max(np.abs(V_v - V_c) / V_c)) if both.any() else 0.0
                ratio = t_loop / t_vec
                ratios[n].append(ratio)
                print(
                    f"{name:<9} {mu:>4} {n:>5}  {t_loop / n * 1e6:>10.1f} us  {t_vec / n * 1e6:>7.1f} us"
                    f"  {ratio:>5.2f}x  {worst:>10.1e}  {int((ok_c != ok_v).sum()):>8}"
                )
    for n in sizes:
        geo = math.exp(statistics.mean(math.log(r) for r in ratios[n]))
        print(
            f"B = {n}: throughput vectorized / Clarabel loop, geometric mean {geo:.2f}x "
            f"(range {min(ratios[n]):.2f}-{max(ratios[n]):.2f})"
        )


def compare_single(repeat: int) -> None:
    """One fixed-posture solve: our Clarabel class against Clarabel called directly."""
    model, U, H = sweep_problem("box", 0.5, 200)
    p = model.program
    P, c, G, dims = p.P, p.c, p.G, p.rows.dims
    settings = _socp._clarabel_settings(tol.cone_solve)
    cones = _socp._clarabel_cones(dims)
    Pc, Gc = sp.csc_matrix(np.triu(P)), sp.csc_matrix(G)
    direct = clarabel.DefaultSolver(Pc, c, Gc, np.zeros(len(G)), cones, settings)
    program = _socp.ConeProgram(P, c, G, dims)

    def raw_warm():
        for h in H:
            direct.update(b=h)
            np.array(direct.solve().x)

    def ours_warm():
        for h in H:
            program.solve(h)

    def raw_fresh():  # Clarabel on dense arrays: scipy's conversions and the settings each time
        for h in H:
            fresh = _socp._clarabel_settings(tol.cone_solve)
            solver = clarabel.DefaultSolver(sp.csc_matrix(np.triu(P)), c, sp.csc_matrix(G), h, cones, fresh)
            np.array(solver.solve().x)

    def raw_prebuilt():  # the floor: matrices and settings built beforehand
        for h in H:
            np.array(clarabel.DefaultSolver(Pc, c, Gc, h, cones, settings).solve().x)

    def ours_fresh():
        for h in H:
            _socp.solve_one(P, c, G, h, dims)

    def model_solve():
        for u in U:
            model.solve(u)

    # the same fixed-posture problem as a user writes it for Clarabel: the 9 forces as
    # variables, force and torque balance as equalities, one cone per contact, warm
    grasp = model.grasp
    normals, frames = np.asarray(grasp.contacts.normals), np.asarray(grasp.contacts.frames)
    blocks = []
    for i in range(grasp.n):
        block = np.zeros((3, 3 * grasp.n))
        block[0, 3 * i : 3 * i + 3] = model.mu[i] * normals[i]  # -(mu f_n) with f_n = -n.f
        block[1:, 3 * i : 3 * i + 3] = -frames[i][:, :2].T
        blocks.append(block)
    A = sp.csc_matrix(np.vstack([np.asarray(grasp.L), *blocks]))
    natural_cones = [clarabel.ZeroConeT(6)] + [clarabel.SecondOrderConeT(3)] * grasp.n
    wrenches = [np.concatenate([grasp.wrench(u, model.g), np.zeros(3 * grasp.n)]) for u in U]
    natural = clarabel.DefaultSolver(
        sp.csc_matrix(2 * np.eye(3 * grasp.n)), np.zeros(3 * grasp.n), A, wrenches[0], natural_cones, settings
    )

    def raw_natural():
        for b in wrenches:
            natural.update(b=b)
            np.array(natural.solve().x)

    runs = {
        "raw_warm": raw_warm,
        "ours_warm": ours_warm,
        "raw_fresh": raw_fresh,
        "raw_prebuilt": raw_prebuilt,
        "ours_fresh": ours_fresh,
        "model": model_solve,
        "natural": raw_natural,
    }
    t = dict.fromkeys(runs, math.inf)
    for _ in range(repeat):  # alternate, as above
        for key, fn in runs.items():
            t[key] = min(t[key], best_of(1, fn))
    us = {k: v / len(H) * 1e6 for k, v in t.items()}
    print(f"one fixed-posture solve (box, mu = 0.5, tol = {tol.cone_solve:g}), {len(H)} postures:")
    print(
        f"  warm: clarabel.DefaultSolver update + solve {us['raw_warm']:6.1f} us, "
        f"ConeProgram.solve {us['ours_warm']:6.1f} us ({us['ours_warm'] / us['raw_warm']:.2f}x)"
    )
    print(
        f"  built each time: clarabel.DefaultSolver from dense arrays {us['raw_fresh']:6.1f} us, "
        f"solve_one {us['ours_fresh']:6.1f} us ({us['ours_fresh'] / us['raw_fresh']:.2f}x); "
        f"with CSC matrices and settings made beforehand {us['raw_prebuilt']:6.1f} us"
    )
    print(
        f"  FrictionModel.solve (checks, cones test, forces; warm program) {us['model']:6.1f} us; "
        f"Clarabel warm on the problem written on the forces (9 variables, 6 equalities) "
        f"{us['natural']:6.1f} us -> {us['natural'] / us['model']:.2f}x"
    )


def _kkt_matrices(d: int, B: int, rng: np.random.Generator) -> np.ndarray:
    """(d, d, B) symmetric positive definite matrices like the batch solver's, W^-1 G of m = 3 d rows."""
    WG = rng.normal(size=(d, 3 * d, B))
    return np.einsum("imb,jmb->ijb", WG, WG) + 1e-13 * np.eye(d)[:, :, None]


def compare_kernels(repeat: int) -> None:
    """``_spd_inverse`` and ``_dense_csc`` against numpy / scipy, in the same process."""
    import scipy.linalg as la

    rng = np.random.default_rng(0)
    print("batched SPD inverse of the KKT matrices (d, d, B), per matrix:")
    for d in (3, 6, 9):  # free variables of 3, 4 and 5 contacts
        for B in (800, 8192):
            K = _kkt_matrices(d, B, rng)
            Kb = np.ascontiguousarray(K.transpose(2, 0, 1))

            def ours(K=K):
                return _socp._spd_inverse(K)

            def numpy_batched(Kb=Kb):  # cholesky to tell the non-definite ones, then the inverse
                np.linalg.cholesky(Kb)
                return np.linalg.inv(Kb)

            def scipy_loop(Kb=Kb, d=d):
                eye = np.eye(d)
                return [la.cho_solve(la.cho_factor(k), eye) for k in Kb]

            t = dict.fromkeys(("ours", "numpy", "scipy"), math.inf)
            for _ in range(repeat):
                t["ours"] = min(t["ours"], best_of(1, ours))
                t["numpy"] = min(t["numpy"], best_of(1, numpy_batched))
                if B <= 800:
                    t["scipy"] = min(t["scipy"], best_of(1, scipy_loop))
            err = float(np.abs(ours()[0].transpose(2, 0, 1) - numpy_batched()).max())
            scipy_text = f"{t['scipy'] / B * 1e6:6.2f} us" if B <= 800 else "   (not run)"
            print(
                f"  d = {d}, B = {B:>4}: _spd_inverse {t['ours'] / B * 1e6:6.2f} us, "
                f"np.linalg.cholesky + inv {t['numpy'] / B * 1e6:6.2f} us "
                f"({t['numpy'] / t['ours']:.2f}x), scipy cho_factor + cho_solve loop {scipy_text}; "
                f"max |difference| {err:.1e}"
            )
    print("dense matrix to CSC (Clarabel's input), per matrix:")
    n = 2000
    for m, d in ((9, 3), (63, 3), (64, 4)):  # the sweep's G, with pushes, a margin program's
        A = rng.normal(size=(m, d))
        A[::4] = 0.0  # zeros, which scipy drops and Clarabel's updates need
        t_ours = t_sp = math.inf
        for _ in range(repeat):
            t_ours = min(t_ours, best_of(1, lambda A=A: [_socp._dense_csc(A) for _ in range(n)]))
            t_sp = min(t_sp, best_of(1, lambda A=A: [sp.csc_matrix(A) for _ in range(n)]))
        print(
            f"  {m} x {d}: _dense_csc {t_ours / n * 1e6:6.1f} us ({_socp._dense_csc(A).nnz} entries), "
            f"scipy.sparse.csc_matrix {t_sp / n * 1e6:6.1f} us ({sp.csc_matrix(A).nnz} entries) "
            f"-> {t_sp / t_ours:.2f}x"
        )


def main() -> None:
    """Run the benchmark and print the figures."""
    quick = "--quick" in sys.argv
    threads = os.environ.get("OPENBLAS_NUM_THREADS", "unset")
    print(
        f"numpy {np.__version__}, clarabel {clarabel.__version__}, {os.cpu_count()} cores, "
        f"OPENBLAS_NUM_THREADS={threads}"
    )
    compare_batches(2 if quick else 3, [800] if quick else SIZES)
    compare_single(3 if quick else 5)
    compare_kernels(3 if quick else 5)


if __name__ == "__main__":
    main()
