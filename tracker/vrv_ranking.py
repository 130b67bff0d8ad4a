"""VR-V's feature ranking (Collins, Liu, Leordeanu, PAMI 2005): object and background histograms, smoothed
across bins, their log-likelihood ratio ``L = log(max(p, δ) / max(q, δ))`` and the variance ratio (Collins eq. 5)
``VR = var(L; (p + q)/2) / (var(L; p) + var(L; q) + ε)``; :class:`tracker.vrv.VRVTracker` keeps the top N."""

from __future__ import annotations

from typing import TYPE_CHECKING

import cv2
import numpy as np

if TYPE_CHECKING:
    from tracker.vrv import VRVParams


def histograms(bins_kp: np.ndarray, select: np.ndarray, bins: int) -> np.ndarray:
    """K×bins histograms (sum 1, or all zero if nothing is selected) of the selected pixel columns."""
    return class_histograms(bins_kp, select.astype(np.intp), 1, bins)[:, 0]


def class_histograms(bins_kp: np.ndarray, labels: np.ndarray, n_classes: int, bins: int) -> np.ndarray:
    """K×n_classes×bins histograms (each sums to 1, or is all zero if its class is empty) in one bincount.

    ``labels`` gives each pixel column a class 0..n_classes (0 = counted nowhere), so the object and
    the ring are histogrammed together without copying column subsets.
    """
    k = bins_kp.shape[0]
    stride = (n_classes + 1) * bins
    n = k * stride
    if n <= np.iinfo(np.uint16).max and bins_kp.size < 2**24:
        # The same integer counts from one cv2.calcHist over uint16 codes (each code its own unit-wide bin;
        # float32 counts are exact below 2²⁴): ~4× cheaper than np.bincount over intp codes.
        code16 = bins_kp.astype(np.uint16)
        code16 += (np.arange(k, dtype=np.uint16) * stride)[:, None] + (labels * bins).astype(np.uint16)[None, :]
        flat = cv2.calcHist([code16.reshape(1, -1)], [0], None, [n], [0, n]).ravel()
    else:
        code = bins_kp.astype(np.intp)
        code += (np.arange(k, dtype=np.intp) * stride)[:, None] + (labels * bins)[None, :]
        flat = np.bincount(code.ravel(), minlength=n)
    counts = flat.reshape(k, n_classes + 1, bins)[:, 1:].astype(np.float64)
    sizes = np.bincount(labels, minlength=n_classes + 1)[1:].astype(np.float64)
    return np.divide(counts, sizes[None, :, None], out=np.zeros_like(counts), where=sizes[None, :, None] > 0)


def smoothing_matrix(bins: int, sigma_bins: float) -> np.ndarray:
    """bins×bins matrix S with ``h @ S`` = h convolved with a Gaussian of σ bins, mass kept per source bin
    (each row of S sums to 1, so a normalised histogram stays normalised)."""
    if sigma_bins <= 0.0:
        return np.eye(bins)
    centres = np.arange(bins, dtype=np.float64)
    s = np.exp(-0.5 * ((centres[None, :] - centres[:, None]) / sigma_bins) ** 2)
    out: np.ndarray = s / s.sum(axis=1, keepdims=True)
    return out


def log_likelihood(p: np.ndarray, q: np.ndarray, delta: float) -> np.ndarray:
    """L(i) = log(max(p(i), δ) / max(q(i), δ)), per row."""
    out: np.ndarray = np.log(np.maximum(p, delta) / np.maximum(q, delta))
    return out


def variance_ratio(p: np.ndarray, q: np.ndarray, delta: float, variance_floor: float) -> np.ndarray:
    """Collins' VR per row: var(L;(p+q)/2) / (var(L;p) + var(L;q) + ε), var(L;a) = Σa L² − (Σa L)²."""
    ll = log_likelihood(p, q, delta)

    def var(a: np.ndarray) -> np.ndarray:
        out: np.ndarray = (a * ll * ll).sum(axis=1) - (a * ll).sum(axis=1) ** 2
        return out

    ratio: np.ndarray = var((p + q) / 2.0) / (var(p) + var(q) + variance_floor)
    return ratio


def rank_features(p: np.ndarray, q: np.ndarray, params: VRVParams) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the ``n_selected`` best rows by descending VR (stable: ties keep candidate order), and all VRs."""
    vr = variance_ratio(p, q, params.delta, params.variance_floor)
    order = np.argsort(-vr, kind="stable")[: params.n_selected]
    return order, vr
