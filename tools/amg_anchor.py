#!/usr/bin/env python3
"""Solves the damping systems the crate writes (`perf_implicit -- export DIR ...`) with
pyamg's smoothed aggregation, for an outside anchor of the iteration counts.

    python3 -m venv target/anchor-venv
    target/anchor-venv/bin/pip install pyamg scipy numpy
    target/anchor-venv/bin/python tools/amg_anchor.py target/anchor/*
    target/anchor-venv/bin/python tools/amg_anchor.py --hold-platens target/anchor/*

For each folder (system.mtx, rhs.mtx, modes.mtx: crate::damping::market) it prints the
unknowns and, to the relative residual 1e-8 from a zero start, the iterations and times
(set-up, solve) of: conjugate gradients preconditioned by point Jacobi and by the crate's
block Jacobi (a particle's translations, its spins, each shared unknown alone:
blocks.mtx), and pyamg's smoothed
aggregation as a CG preconditioner with the rigid modes as B (Jacobi-smoothed
prolongator, energy-minimising prolongator, unsmoothed), with the constant vector
only, and two tuned variants (two symmetric block Gauss-Seidel sweeps, and with them a
strength threshold of 0.02). `--hold-platens` first prescribes the unknowns shared by a group (the rigid
platens' axial velocities, moving apart at unit speed) instead of solving for them, the
easier system of the issue's first table. Outside the crate's build: nothing here is compiled or run by cargo.
"""
import sys
import time

import numpy as np
import scipy.io
import scipy.sparse as sp
import scipy.sparse.linalg as spla

TOL = 1e-8


def cg(A, b, M=None, maxiter=20000):
    """Preconditioned CG from zero; returns (iterations, relative residual)."""
    count = [0]

    def cb(_):
        count[0] += 1
    x, info = spla.cg(A, b, rtol=TOL, atol=0.0, M=M, maxiter=maxiter, callback=cb)
    res = np.linalg.norm(b - A @ x) / np.linalg.norm(b)
    return count[0], res


def block_jacobi(A, blocks):
    """Inverse of the diagonal blocks the crate's block Jacobi uses (blocks.mtx)."""
    A = A.tocsr()
    order = np.argsort(blocks, kind="stable")
    ids = blocks[order]
    cuts = np.flatnonzero(np.diff(ids)) + 1
    rows, cols, vals = [], [], []
    for idx in np.split(order, cuts):
        B = A[idx][:, idx].toarray()
        r, c = np.meshgrid(idx, idx, indexing="ij")
        rows.append(r.ravel())
        cols.append(c.ravel())
        vals.append(np.linalg.inv(B).ravel())
    P = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=A.shape)
    return spla.aslinearoperator(P)


def particles(path):
    """The particle count N that blocks.mtx's comment names."""
    for line in open(path):
        if line.startswith("%") and "particles" in line:
            return int(line.split()[-1])
    raise ValueError(f"{path}: no particle count")


def without_shared(A, b, B, blocks, n):
    """The system with the unknowns shared by a group (the rigid platens' axial
    velocities: blocks >= 2 N) prescribed instead of solved for, the platens moving apart
    at unit speed (their velocities +-1 moved to the right-hand side: the load reaches the
    particles through them), and the rigid modes restricted to the rest."""
    keep = np.flatnonzero(blocks < 2 * n)
    shared = np.flatnonzero(blocks >= 2 * n)
    A = A.tocsr()
    s = np.array([(-1.0) ** k for k in range(len(shared))])
    rhs = b[keep] - A[keep][:, shared] @ s
    return A[keep][:, keep], rhs, B[keep], blocks[keep]


def main(folders):
    import pyamg
    drop = "--hold-platens" in folders
    folders = [f for f in folders if f != "--hold-platens"]
    print(f"pyamg {pyamg.__version__}, scipy {scipy.__version__}, tolerance {TOL:g}")
    print(f"{'system':>16} {'unknowns':>9} {'method':>34} {'iters':>6} {'setup s':>8} {'solve s':>8} {'op cx':>6}")
    for d in folders:
        A = scipy.io.mmread(f"{d}/system.mtx").tocsr()
        b = np.asarray(scipy.io.mmread(f"{d}/rhs.mtx")).ravel()
        B = np.asarray(scipy.io.mmread(f"{d}/modes.mtx"))
        name = d.rstrip("/").split("/")[-1]
        blocks = np.asarray(scipy.io.mmread(f"{d}/blocks.mtx")).ravel()
        if drop:
            A, b, B, blocks = without_shared(A, b, B, blocks, particles(f"{d}/blocks.mtx"))
            name += " held"
        n = A.shape[0]

        def row(method, iters, setup, solve, cx=""):
            print(f"{name:>16} {n:>9} {method:>34} {iters:>6} {setup:>8.2f} {solve:>8.2f} {cx:>6}")
        t = time.perf_counter()
        M = spla.aslinearoperator(sp.diags(1.0 / A.diagonal()))
        s = time.perf_counter() - t
        t = time.perf_counter()
        it, _ = cg(A, b, M)
        row("CG, point Jacobi", it, s, time.perf_counter() - t)
        t = time.perf_counter()
        M = block_jacobi(A, blocks)
        s = time.perf_counter() - t
        t = time.perf_counter()
        it, _ = cg(A, b, M)
        row("CG, block Jacobi", it, s, time.perf_counter() - t)
        gs2 = ("block_gauss_seidel", {"sweep": "symmetric", "iterations": 2})
        variants = [
            ("SA rigid modes, Jacobi-smoothed P", dict(B=B, smooth="jacobi")),
            ("SA rigid modes, energy-min P", dict(B=B, smooth="energy")),
            ("SA rigid modes, unsmoothed P", dict(B=B, smooth=None)),
            ("SA constants only", dict(B=None, smooth="jacobi")),
            ("SA energy-min P, 2 GS sweeps", dict(B=B, smooth="energy", presmoother=gs2, postsmoother=gs2)),
            ("SA energy-min P, theta .02, 2 sweeps", dict(B=B, smooth="energy", presmoother=gs2, postsmoother=gs2,
                                                          strength=("symmetric", {"theta": 0.02}))),
        ]
        for label, kw in variants:
            kw = dict(kw, B=None if kw["B"] is None else kw["B"].copy())  # pyamg may change B
            t = time.perf_counter()
            ml = pyamg.smoothed_aggregation_solver(A, max_coarse=500, **kw)
            s = time.perf_counter() - t
            res = []
            t = time.perf_counter()
            ml.solve(b, tol=TOL, accel="cg", maxiter=5000, residuals=res)
            row(label, len(res) - 1, s, time.perf_counter() - t, f"{ml.operator_complexity():.2f}")


if __name__ == "__main__":
    main(sys.argv[1:])
