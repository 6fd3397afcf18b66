"""Allocation-free building blocks of the compiled kernels (structure-exploiting algebra).

The propagation Jacobian has a fixed sparsity pattern (69 of 225 entries), so ``F P F^T`` is
computed block-wise in about a third of the dense operations; the Joseph-form update
``(I - K H) P (I - K H)^T + K R K^T`` is evaluated in its expanded form
``P - K (P H^T)^T - (P H^T) K^T + K S K^T`` (algebraically identical for any K, O(n^2 m)
instead of O(n^3)); the RTS gain uses a 15x15 Cholesky solve. Each is checked against the
plain dense formula in ``tests/test_estimation_kernels.py``.
"""

from __future__ import annotations

import math

import numpy as np
from taqs.estimation._rotation import jitable

__all__ = [
    "cholesky_solve_inplace",
    "joseph_update",
    "lu_solve_inplace",
    "predict_covariance",
    "small_inverse",
    "small_inverse_into",
    "sym_sandwich",
]


@jitable
def predict_covariance(P: np.ndarray, FP: np.ndarray, dt: float, A: np.ndarray, R: np.ndarray,
                       E: np.ndarray, J: np.ndarray, Qd: np.ndarray) -> None:
    """``P <- F P F^T + Qd`` in place for the propagation Jacobian built from its blocks.

    ``F`` (see :func:`estimation._models.propagation_jacobian`) has block rows
    ``[I, dt I, dt^2/2 A, 0, -dt^2/2 R]``, ``[0, I, dt A, 0, -dt R]``, ``[0, 0, E, J, 0]``,
    ``[0, 0, 0, I, 0]``, ``[0, 0, 0, 0, I]`` with ``A = -R [f]x``. ``FP`` (15, 15) is workspace
    and holds ``F P`` on return.
    """
    h = 0.5 * dt * dt
    for j in range(15):
        for i in range(3):
            s0 = P[i, j] + dt * P[3 + i, j]
            s1 = P[3 + i, j]
            s2 = 0.0
            for k in range(3):
                pa = P[6 + k, j]
                pb = P[12 + k, j]
                s0 += h * (A[i, k] * pa - R[i, k] * pb)
                s1 += dt * (A[i, k] * pa - R[i, k] * pb)
                s2 += E[i, k] * pa + J[i, k] * P[9 + k, j]
            FP[i, j] = s0
            FP[3 + i, j] = s1
            FP[6 + i, j] = s2
        for i in range(9, 15):
            FP[i, j] = P[i, j]
    for i in range(15):
        for jb in range(3):
            s0 = FP[i, jb] + dt * FP[i, 3 + jb]
            s1 = FP[i, 3 + jb]
            s2 = 0.0
            for k in range(3):
                fa = FP[i, 6 + k]
                fb = FP[i, 12 + k]
                s0 += h * (fa * A[jb, k] - fb * R[jb, k])
                s1 += dt * (fa * A[jb, k] - fb * R[jb, k])
                s2 += fa * E[jb, k] + FP[i, 9 + k] * J[jb, k]
            P[i, jb] = s0 + Qd[i, jb]
            P[i, 3 + jb] = s1 + Qd[i, 3 + jb]
            P[i, 6 + jb] = s2 + Qd[i, 6 + jb]
        for j in range(9, 15):
            P[i, j] = FP[i, j] + Qd[i, j]


def small_inverse(S: np.ndarray) -> np.ndarray:
    """Inverse of a 1x1, 2x2 or 3x3 matrix (:func:`small_inverse_into` into a new array)."""
    out = np.empty(S.shape)
    small_inverse_into(S, S.shape[0], out)
    return out


@jitable
def small_inverse_into(S: np.ndarray, m: int, out: np.ndarray) -> None:
    """``out[:m, :m] = S[:m, :m]^-1`` for m = 1, 2 or 3 (closed form); NaN for a larger one (no
    sensor measures more than 3 components: no general inverse to compile)."""
    if m == 1:
        out[0, 0] = 1.0 / S[0, 0]
    elif m == 2:
        d = S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0]
        out[0, 0] = S[1, 1] / d
        out[0, 1] = -S[0, 1] / d
        out[1, 0] = -S[1, 0] / d
        out[1, 1] = S[0, 0] / d
    elif m == 3:
        a, b, c = S[0, 0], S[0, 1], S[0, 2]
        d, e, f = S[1, 0], S[1, 1], S[1, 2]
        g, h, i = S[2, 0], S[2, 1], S[2, 2]
        A = e * i - f * h
        B = -(d * i - f * g)
        C = d * h - e * g
        det = a * A + b * B + c * C
        out[0, 0] = A / det
        out[1, 0] = B / det
        out[2, 0] = C / det
        out[0, 1] = -(b * i - c * h) / det
        out[1, 1] = (a * i - c * g) / det
        out[2, 1] = -(a * h - b * g) / det
        out[0, 2] = (b * f - c * e) / det
        out[1, 2] = -(a * f - c * d) / det
        out[2, 2] = (a * e - b * d) / det
    else:  # the kernels' measurements have at most 3 dimensions
        for i in range(m):
            for j in range(m):
                out[i, j] = np.nan


@jitable
def lu_solve_inplace(A: np.ndarray, B: np.ndarray) -> bool:
    """Solve ``A X = B`` (A (n, n), B (n, r)) by Gaussian elimination with partial pivoting,
    LAPACK's ``getrf``/``getrs`` algorithm (what ``np.linalg.solve`` calls) written out: no
    LAPACK binding, nor its error-message code, to compile. ``A`` is overwritten (its LU
    factors), ``B`` becomes X. Returns False for a singular ``A`` (B is then all NaN)."""
    n = A.shape[0]
    r = B.shape[1]
    for j in range(n):
        p = j
        big = abs(A[j, j])
        for i in range(j + 1, n):
            if abs(A[i, j]) > big:
                big = abs(A[i, j])
                p = i
        if big == 0.0:
            for i in range(n):
                for c in range(r):
                    B[i, c] = np.nan
            return False
        if p != j:
            for c in range(n):
                A[j, c], A[p, c] = A[p, c], A[j, c]
            for c in range(r):
                B[j, c], B[p, c] = B[p, c], B[j, c]
        inv = 1.0 / A[j, j]
        for i in range(j + 1, n):
            lij = A[i, j] * inv
            A[i, j] = lij
            for c in range(j + 1, n):
                A[i, c] -= lij * A[j, c]
            for c in range(r):
                B[i, c] -= lij * B[j, c]
    for i in range(n - 1, -1, -1):
        for k in range(i + 1, n):
            aik = A[i, k]
            for c in range(r):
                B[i, c] -= aik * B[k, c]
        for c in range(r):
            B[i, c] /= A[i, i]
    return True


@jitable
def joseph_update(P: np.ndarray, PHT: np.ndarray, K: np.ndarray, S: np.ndarray, m: int,
                  KS: np.ndarray) -> None:
    """``P <- (I - K H) P (I - K H)^T + K R K^T`` in place, expanded with ``S = H P H^T + R``.

    ``PHT`` (15, >= m) is ``P H^T`` of the prior ``P``; ``K`` (15, >= m) any gain; the first
    ``m`` columns (rows and columns of ``S``) count. ``KS`` (15, >= m) is workspace.
    """
    n = P.shape[0]
    for i in range(n):
        for a in range(m):
            KS[i, a] = 0.0
            for b in range(m):
                KS[i, a] += K[i, b] * S[b, a]
    for i in range(n):
        for j in range(i, n):
            v = P[i, j]
            for a in range(m):
                v += -K[i, a] * PHT[j, a] - PHT[i, a] * K[j, a] + KS[i, a] * K[j, a]
            P[i, j] = v
            if j != i:
                P[j, i] = v


@jitable
def cholesky_solve_inplace(A: np.ndarray, B: np.ndarray, L: np.ndarray) -> bool:
    """Solve ``A X = B`` for symmetric positive definite ``A`` (n, n); ``B`` (n, r) becomes X.

    ``L`` (n, n) is workspace (the Cholesky factor). Returns False if ``A`` is not positive
    definite (B is then left partly overwritten).
    """
    n = A.shape[0]
    r = B.shape[1]
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if s <= 0.0:
            return False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / d
    for i in range(n):  # L Y = B, row by row (contiguous rows of B)
        for k in range(i):
            lik = L[i, k]
            for c in range(r):
                B[i, c] -= lik * B[k, c]
        d = 1.0 / L[i, i]
        for c in range(r):
            B[i, c] *= d
    for i in range(n - 1, -1, -1):  # L^T X = Y
        for k in range(i + 1, n):
            lki = L[k, i]
            for c in range(r):
                B[i, c] -= lki * B[k, c]
        d = 1.0 / L[i, i]
        for c in range(r):
            B[i, c] *= d
    return True


@jitable
def sym_sandwich(Pf: np.ndarray, C: np.ndarray, D: np.ndarray, CD: np.ndarray,
                 out: np.ndarray) -> None:
    """``out = Pf + C D C^T`` (symmetric result, upper triangle computed and mirrored)."""
    n = C.shape[0]
    for i in range(n):  # CD = C D, row-oriented (contiguous rows of D)
        for j in range(n):
            CD[i, j] = 0.0
        for k in range(n):
            cik = C[i, k]
            for j in range(n):
                CD[i, j] += cik * D[k, j]
    for i in range(n):
        for j in range(i, n):
            s = 0.0
            for k in range(n):
                s += CD[i, k] * C[j, k]
            v = 0.5 * (Pf[i, j] + Pf[j, i]) + s
            out[i, j] = v
            out[j, i] = v
