"""CT's compiled kernels as plain Python: ``tracker.ct`` compiles them, ahead of time or with numba's JIT.

Ahead of time (``scripts/build_kernels.py``, run by ``scripts/setup.sh``): numba's ``pycc`` builds
them into an extension module ``tracker/_ct_aot_<digest>``, named by a digest of these functions'
code (``tracker.ct._kernel_digest``), so a process that tracks never imports numba (its import and
first-call set-up were 2–3 s of a 4-s start-up, most of it scipy.linalg, which numba's BLAS check
imports). Where that module is missing — a fresh clone, no compiler, a kernel changed since the
build — ``tracker.ct`` JIT-compiles the same functions (``numba.njit(cache=True)``). Both compile
the same code without fast-math, so they give the same bits (``tests/test_ct_kernels.py``).

The argument types are fixed (:data:`SIGNATURES`, what the build exports): ``tracker.ct`` passes
exactly these, C-contiguous.
"""

from __future__ import annotations

import numpy as np

# log(exp(l) + ε) = max(l, log ε) + log1p(exp(−|l − log ε|)); where |l − log ε| > SOFT_GAP the
# second term is below double precision, and that is most (feature, candidate) pairs.
SOFT_GAP = 40.0

# numba type strings of each kernel, for the ahead-of-time build (pycc exports one signature each).
SIGNATURES = {
    "features": "f8[:, ::1](i4[::1], i8, i8[::1], i8[::1], i8[::1], f8[::1], i8[::1])",
    "features_grid": "f8[:, ::1](i4[::1], i8, i8, i8, i8, i8, i8[::1], i8[::1], f8[::1], i8[::1])",
    "log_likelihoods": ("void(f8[:, ::1], f8[::1], f8[::1], f8[::1], f8[::1], f8[::1], f8[::1], f8, "
                        "f8[:, :, ::1], b1[:, :, ::1])"),
    "neg_gaps": "f8[::1](f8[::1], i8[::1], f8)",
    "add_soft": "void(f8[::1], i8[::1], f8[::1], f8)",
    "sum_ratios": "f8[::1](f8[:, :, ::1], f8)",
}


def features(
    ii: np.ndarray, stride: int, px: np.ndarray, py: np.ndarray,
    corner_off: np.ndarray, corner_w: np.ndarray, ptr: np.ndarray,
) -> np.ndarray:
    """F[m, k] = Σ_j w_j · ii[base_k + off_j] over feature m's rectangle corners j (CSR layout).

    Candidates are the inner loop: neighbouring candidates read neighbouring integral-image cells
    for the same corner, which keeps the gather in cache. Unsigned indices spare numba's
    negative-index check in the inner loop (15 % of this kernel's time).
    """
    k_count = px.shape[0]
    m_count = ptr.shape[0] - 1
    base = (py * stride + px).astype(np.uint64)
    out = np.zeros((m_count, k_count), dtype=np.float64)
    for m in range(m_count):
        row = out[m]
        for j in range(ptr[m], ptr[m + 1]):
            src = ii[corner_off[j] :]
            w = corner_w[j]
            for k in range(k_count):
                row[k] += w * src[base[k]]
    return out


def features_grid(
    ii: np.ndarray, stride: int, gx0: int, gy0: int, gw: int, gh: int, cell: np.ndarray,
    corner_off: np.ndarray, corner_w: np.ndarray, ptr: np.ndarray,
) -> np.ndarray:
    """:func:`features` of candidates that fill much of their gw×gh bounding grid (top-left gx0, gy0
    in the region): every grid position is computed with contiguous, vectorised loads, then the
    candidates' cells (``cell`` = row · gw + column) are picked. Each value is the same sum, in the
    same order, as :func:`features` computes it, so the two give identical results."""
    m_count = ptr.shape[0] - 1
    k_count = cell.shape[0]
    out = np.empty((m_count, k_count), dtype=np.float64)
    acc = np.empty((gh, gw), dtype=np.float64)
    flat = acc.reshape(-1)
    for m in range(m_count):
        acc[:] = 0.0
        for j in range(ptr[m], ptr[m + 1]):
            start = corner_off[j] + gy0 * stride + gx0
            w = corner_w[j]
            for gy in range(gh):
                src = ii[start + gy * stride : start + gy * stride + gw]
                dst = acc[gy]
                for gx in range(gw):
                    dst[gx] += w * src[gx]
        for k in range(k_count):
            out[m, k] = flat[cell[k]]
    return out


def log_likelihoods(
    F: np.ndarray, mu1: np.ndarray, a1: np.ndarray, b1: np.ndarray, mu0: np.ndarray, a0: np.ndarray, b0: np.ndarray,
    log_eps: float, L: np.ndarray, near: np.ndarray,
) -> None:
    """L[c, m, k] = feature m's Gaussian log-likelihood of candidate k for class c (1 = target, 0 =
    background) without ε; ``near`` marks where ε still changes log(exp(L) + ε). Branch-free, so it vectorises."""
    m_count, k_count = F.shape
    for m in range(m_count):
        u1, s1, c1 = mu1[m], a1[m], b1[m]
        u0, s0, c0 = mu0[m], a0[m], b0[m]
        for k in range(k_count):
            v = F[m, k]
            l1 = -(v - u1) * (v - u1) * s1 - c1
            l0 = -(v - u0) * (v - u0) * s0 - c0
            L[0, m, k] = l1
            L[1, m, k] = l0
            near[0, m, k] = abs(l1 - log_eps) <= SOFT_GAP
            near[1, m, k] = abs(l0 - log_eps) <= SOFT_GAP


def neg_gaps(flat: np.ndarray, idx: np.ndarray, log_eps: float) -> np.ndarray:
    out = np.empty(idx.shape[0])
    for i in range(idx.shape[0]):
        out[i] = -abs(flat[idx[i]] - log_eps)
    return out


def add_soft(
    flat: np.ndarray, idx: np.ndarray, soft: np.ndarray, log_eps: float,
) -> None:
    for i in range(idx.shape[0]):
        j = idx[i]
        flat[j] = max(flat[j], log_eps) + soft[i]


def sum_ratios(L: np.ndarray, log_eps: float) -> np.ndarray:
    # max(L, log ε) is L + ε's term already where _add_soft wrote it (that value is ≥ log ε), and
    # log(exp(L) + ε) to double precision elsewhere. Summed over m in order, as one loop would.
    _, m_count, k_count = L.shape
    out = np.zeros(k_count, dtype=np.float64)
    for m in range(m_count):
        for k in range(k_count):
            out[k] += max(L[0, m, k], log_eps) - max(L[1, m, k], log_eps)
    return out
