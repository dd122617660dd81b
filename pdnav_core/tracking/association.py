"""Gating and data association between predicted tracks and detections.

All functions take the squared Mahalanobis distances ``d2`` (tracks × detections) and the
log-determinants of the innovation covariances; pairs outside the gate are never associated.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

_FORBIDDEN = 1e9


def mahalanobis(
    z_pred: np.ndarray, s_pred: np.ndarray, z: np.ndarray, r: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Squared Mahalanobis distances (T, D) and log det S (T, D), with ``S = H P H^T + R`` per pair.

    ``z_pred`` (T, d) and ``s_pred`` (T, d, d) are the predicted measurements and their covariance H P H^T,
    ``z`` (D, d) and ``r`` (D, d, d) the detections and their noise.
    """
    s = s_pred[:, None] + r[None]
    y = z[None] - z_pred[:, None]
    if z.shape[1] == 2:  # closed-form 2x2 inverse: the world tracker's hot path
        a, b, c, d = s[..., 0, 0], s[..., 0, 1], s[..., 1, 0], s[..., 1, 1]
        det = a * d - b * c
        y0, y1 = y[..., 0], y[..., 1]
        d2 = (d * y0 * y0 - (b + c) * y0 * y1 + a * y1 * y1) / det
        return d2, np.log(det)
    sol = np.linalg.solve(s, y[..., None])[..., 0]
    return np.einsum("tdi,tdi->td", y, sol), np.linalg.slogdet(s)[1]


def _assign(cost: np.ndarray, allowed: np.ndarray) -> list[tuple[int, int]]:
    if cost.size == 0 or not allowed.any():
        return []
    rows, cols = linear_sum_assignment(np.where(allowed, cost, _FORBIDDEN))
    return [(int(i), int(j)) for i, j in zip(rows, cols) if allowed[i, j]]


def nearest_neighbour(d2: np.ndarray, gate: float) -> list[tuple[int, int]]:
    """Global nearest neighbour: the (track, detection) pairs of the optimal assignment of gated pairs."""
    return _assign(d2, d2 <= gate)


def jpda_probabilities(
    d2: np.ndarray, logdet: np.ndarray, gate: float, p_detect: float, clutter_density: float, dim: int
) -> np.ndarray:
    """Approximate JPDA association probabilities beta (T, D) by Fitzgerald's cheap JPDA.

    ``beta_ij = G_ij / (sum_j G_ij + sum_i G_ij - G_ij + B)`` with ``G_ij`` the gated Gaussian likelihood of
    detection j under track i times P_D, and ``B = clutter_density * (1 - P_D)`` absorbing clutter and misses.
    """
    g = np.where(d2 <= gate, p_detect * np.exp(-0.5 * d2 - 0.5 * logdet - 0.5 * dim * np.log(2 * np.pi)), 0.0)
    b = clutter_density * (1.0 - p_detect) + 1e-300
    return g / (g.sum(axis=1, keepdims=True) + g.sum(axis=0, keepdims=True) - g + b)


def nn_jpda(
    d2: np.ndarray, logdet: np.ndarray, gate: float, p_detect: float, clutter_density: float, dim: int
) -> list[tuple[int, int]]:
    """NN-JPDA: the optimal assignment maximising the summed JPDA probabilities of gated pairs."""
    beta = jpda_probabilities(d2, logdet, gate, p_detect, clutter_density, dim)
    return _assign(-beta, (d2 <= gate) & (beta > 0))
