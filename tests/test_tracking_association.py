"""Gating and association on hand-made cases, and the constant-velocity model matrices."""

from __future__ import annotations

import numpy as np
from filterpy.common import Q_continuous_white_noise

from pdnav_core.geometry.boxes import box_iou
from pdnav_core.tracking.association import jpda_probabilities, mahalanobis, nearest_neighbour, nn_jpda
from pdnav_core.tracking.kalman import cv_process_noise, cv_transition, inv2, max_eig2


def test_mahalanobis_matches_the_definition():
    rng = np.random.default_rng(0)
    for dim in (2, 3):
        zp, z = rng.normal(size=(4, dim)), rng.normal(size=(5, dim))
        a = rng.normal(size=(4, dim, dim))
        b = rng.normal(size=(5, dim, dim))
        sp, r = a @ a.transpose(0, 2, 1) + np.eye(dim), b @ b.transpose(0, 2, 1) + np.eye(dim)
        d2, logdet = mahalanobis(zp, sp, z, r)
        for i in range(4):
            for j in range(5):
                s = sp[i] + r[j]
                y = z[j] - zp[i]
                assert np.isclose(d2[i, j], y @ np.linalg.solve(s, y))
                assert np.isclose(logdet[i, j], np.log(np.linalg.det(s)))


def test_nearest_neighbour_is_optimal_and_gated():
    d2 = np.array([[1.0, 2.0, 50.0], [1.5, 30.0, 40.0]])
    # greedy would give track 0 -> det 0 and leave track 1 alone; the optimum is 0->1, 1->0
    assert sorted(nearest_neighbour(d2, gate=9.21)) == [(0, 1), (1, 0)]
    assert nearest_neighbour(np.full((2, 2), 20.0), gate=9.21) == []


def test_jpda_probabilities_and_nn_jpda():
    d2 = np.array([[0.5, 4.0], [20.0, 1.0]])
    logdet = np.zeros((2, 2))
    beta = jpda_probabilities(d2, logdet, gate=9.21, p_detect=0.9, clutter_density=0.01, dim=2)
    g = np.where(d2 <= 9.21, 0.9 * np.exp(-0.5 * d2) / (2 * np.pi), 0.0)
    b = 0.01 * 0.1
    expect = g / (g.sum(1, keepdims=True) + g.sum(0, keepdims=True) - g + b)
    np.testing.assert_allclose(beta, expect)
    assert beta[1, 0] == 0.0
    assert sorted(nn_jpda(d2, logdet, 9.21, 0.9, 0.01, 2)) == [(0, 0), (1, 1)]


def test_model_matrices_and_helpers():
    f = cv_transition(2, 0.1)
    np.testing.assert_allclose(f @ np.array([1.0, 2.0, 3.0, -4.0]), [1.3, 1.6, 3.0, -4.0])
    q = cv_process_noise(1, 0.2, 2.5)
    np.testing.assert_allclose(q, Q_continuous_white_noise(dim=2, dt=0.2, spectral_density=2.5))
    m = np.array([[2.0, 0.5], [0.5, 1.0]])
    np.testing.assert_allclose(inv2(m), np.linalg.inv(m))
    assert np.isclose(max_eig2(m), np.linalg.eigvalsh(m)[-1])
    iou = box_iou(np.array([[0.0, 0.0, 10.0, 10.0]]), np.array([[5.0, 0.0, 10.0, 10.0], [20.0, 20.0, 5.0, 5.0]]))
    np.testing.assert_allclose(iou, [[50 / 150, 0.0]])
