"""Constant-velocity Kalman filters (filterpy) in ``dim`` dimensions, state ``[position(dim), velocity(dim)]``."""

from __future__ import annotations

import numpy as np
from filterpy.kalman import KalmanFilter


def cv_transition(dim: int, dt: float) -> np.ndarray:
    """State transition F of a constant-velocity model over ``dt`` seconds."""
    f = np.eye(2 * dim)
    f[:dim, dim:] = dt * np.eye(dim)
    return f


def cv_process_noise(dim: int, dt: float, accel_var: float) -> np.ndarray:
    """Process noise Q of continuous white-noise acceleration of spectral density ``accel_var`` on every axis."""
    q = accel_var
    out = np.zeros((2 * dim, 2 * dim))
    idx = np.arange(dim)
    out[idx, idx] = q * dt**3 / 3.0
    out[idx, idx + dim] = out[idx + dim, idx] = q * dt**2 / 2.0
    out[idx + dim, idx + dim] = q * dt
    return out


def inv2(m: np.ndarray) -> np.ndarray:
    """Closed-form inverse of a 2x2 matrix (filterpy's ``inv`` hook; several times faster than np.linalg.inv)."""
    a, b, c, d = m[0, 0], m[0, 1], m[1, 0], m[1, 1]
    det = a * d - b * c
    return np.array([[d, -b], [-c, a]]) / det


def max_eig2(m: np.ndarray) -> float:
    """Largest eigenvalue of a symmetric 2x2 matrix."""
    a, b, d = m[0, 0], m[0, 1], m[1, 1]
    return float(0.5 * (a + d) + np.sqrt(0.25 * (a - d) ** 2 + b * b))


def new_cv_filter(position: np.ndarray, position_cov: np.ndarray, velocity_std: np.ndarray | float) -> KalmanFilter:
    """A filterpy KalmanFilter at ``position`` (dim,), at rest, with the given position covariance and velocity std."""
    dim = len(position)
    cov = np.zeros((2 * dim, 2 * dim))
    cov[:dim, :dim] = position_cov
    cov[dim:, dim:] = np.diag(np.broadcast_to(np.asarray(velocity_std, dtype=np.float64) ** 2, (dim,)))
    return new_filter(np.concatenate([position, np.zeros(dim)]), cov, dim)


def predict_many(x: np.ndarray, p: np.ndarray, f: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """filterpy's predict for a stack of filters sharing ``F`` and ``Q``: states (T, n), covariances (T, n, n)."""
    return x @ f.T, f @ p @ f.T + q


def update_many(x: np.ndarray, p: np.ndarray, z: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """filterpy's update (``H = [I 0]``, Joseph form) for a stack of filters: states (T, n), covariances (T, n, n),
    measurements (T, d), their noise (T, d, d). The world tracker's hot path: one batch instead of T updates."""
    d = z.shape[1]
    s = p[:, :d, :d] + r
    k = p[:, :, :d] @ np.linalg.inv(s)
    x = x + np.einsum("tij,tj->ti", k, z - x[:, :d])
    i_kh = np.broadcast_to(np.eye(p.shape[1]), p.shape).copy()
    i_kh[:, :, :d] -= k
    p = i_kh @ p @ i_kh.transpose(0, 2, 1) + k @ r @ k.transpose(0, 2, 1)
    return x, p


def update_information(x: np.ndarray, p: np.ndarray, info: np.ndarray, info_vector: np.ndarray,
                       slots: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Update stacked filters (states (T, n), covariances (T, n, n)) with what a measurement says about the state
    entries ``slots`` (k,), given in information form: ``info`` (T, k, k), possibly singular (a direction the
    measurement does not see), and ``info_vector`` (T, k), ``info @`` the measured entries. The information filter's
    update ``Y+ = P^-1 + S^T I S``, ``y+ = P^-1 x + S^T i``."""
    y = np.linalg.inv(p)
    eta = np.einsum("tij,tj->ti", y, x)
    rows, cols = np.ix_(slots, slots)
    y[:, rows, cols] += info
    eta[:, slots] += info_vector
    p = np.linalg.inv(y)
    p = 0.5 * (p + p.transpose(0, 2, 1))
    return np.einsum("tij,tj->ti", p, eta), p


def _bearing_terms(x: np.ndarray, z: np.ndarray, r: np.ndarray,
                   origin: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Bearing Jacobians (T, n) and bearings (T,) of states ``x`` (T, n), bearings (T,) and angular variances (T,)
    of floor points ``z`` (T, 2) with noise ``r`` (T, 2, 2), seen from ``origin`` (``bearing_update``)."""
    dx, dy = x[:, 0] - origin[0], x[:, 1] - origin[1]
    rho2 = dx * dx + dy * dy
    jac = np.zeros(x.shape)
    jac[:, 0], jac[:, 1] = -dy / rho2, dx / rho2
    rel = z - origin
    theta_z = np.arctan2(rel[:, 1], rel[:, 0])
    normal = np.stack([-np.sin(theta_z), np.cos(theta_z)], axis=1)
    var = np.einsum("ti,tij,tj->t", normal, r, normal) / np.einsum("ti,ti->t", rel, rel)
    return jac, np.arctan2(dy, dx), theta_z, var


def _wrap(angle: np.ndarray) -> np.ndarray:
    """Angles (rad) wrapped to (-π, π], so that a bearing innovation across ±π is the short way round."""
    return np.angle(np.exp(1j * angle))


def bearing_update(x: np.ndarray, p: np.ndarray, z: np.ndarray, r: np.ndarray,
                   origin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r"""Update stacked filters (states (T, n) whose first two entries are the floor position x, y; covariances
    (T, n, n)) with the bearing from ``origin`` (2,) of floor points ``z`` (T, 2) of noise ``r`` (T, 2, 2), one
    point per filter, and nothing of their range: the scalar EKF update, Joseph form, with

    .. math::
        h(\mathbf{x}) = \operatorname{atan2}(y - o_y, x - o_x), \qquad
        H = \frac{1}{\rho^2}\,[-(y - o_y),\; x - o_x,\; 0, \dots], \qquad
        \sigma_\theta^2 = \frac{\mathbf{n}^T R\, \mathbf{n}}{\rho_z^2},

    :math:`\nu = \theta_z - h(\mathbf{x})` wrapped to ±π, :math:`\rho` the filter's range, :math:`\rho_z` the
    point's and :math:`\mathbf{n}` the unit normal to the point's ray (its noise across the ray, as an angle)."""
    jac, theta, theta_z, var = _bearing_terms(x, z, r, origin)
    nu = _wrap(theta_z - theta)
    ph = np.einsum("tij,tj->ti", p, jac)
    k = ph / (np.einsum("ti,ti->t", jac, ph) + var)[:, None]
    x = x + k * nu[:, None]
    i_kh = np.eye(p.shape[1])[None] - k[:, :, None] * jac[:, None, :]
    p = i_kh @ p @ i_kh.transpose(0, 2, 1) + var[:, None, None] * k[:, :, None] * k[:, None, :]
    return x, p


def new_filter(mean: np.ndarray, cov: np.ndarray, dim_z: int) -> KalmanFilter:
    """A filterpy KalmanFilter holding state ``mean`` (n,) with covariance ``cov`` (n, n), measuring the first
    ``dim_z`` entries."""
    kf = KalmanFilter(dim_x=len(mean), dim_z=dim_z)
    kf.x = np.asarray(mean, dtype=np.float64).copy()
    kf.P = np.asarray(cov, dtype=np.float64).copy()
    kf.H = np.eye(dim_z, len(mean))
    if dim_z == 2:
        kf.inv = inv2
    return kf
