"""Floor points from a box's foot point *and* its height: a person-height prior fused by least squares.

Model (per box). The unknowns are the floor point, the person's height and a row offset common to the whole
image (the calibration's pitch error), ``θ = (x, y, H, δ)``; the person is the vertical segment from
``F = (x, y, 0)`` to ``T = (x, y, H)`` (world, m). With ``M = R^T`` (camera←world
rotation), ``C`` the camera centre and ``n(P) = (X/Z, Y/Z)`` of ``(X, Y, Z) = M (P - C)`` the undistorted
normalised image point, the cues are

    z = [a_b, b_b, b_t, H0, 0],    h(θ) = [n_a(F), n_b(F) + δ, n_b(T) + δ, H, δ]
    R = diag(σ_u²/fx², σ_vb²/fy², σ_vt²/fy², σ_H², σ_δ²)

``(a_b, b_b)`` the undistorted bottom-middle (foot) point, ``b_t`` the undistorted row of the top-middle point
(a box's top edge fixes only a row), ``H0 ± σ_H`` the height prior and ``0 ± σ_δ`` the prior of the row offset
(``pitch_std``; a tilt error moves both rows alike, so it spoils the foot row's range but not the box height). ``σ_u² = σ_p² + (w_f w)²``,
``σ_vb² = σ_vt² = σ_p² + (h_f h)²`` (``FloorNoise``). The estimate is the Gauss-Newton minimiser of
``(z - h(θ))^T R^-1 (z - h(θ))`` and its covariance the inverse information at the minimum,

    P_θ = (J^T R^-1 J)^-1,    J = ∂h/∂θ,    ∂n/∂P = [[1/Z, 0, -X/Z²], [0, 1/Z, -Y/Z²]] M,

whose top-left 2×2 block is the floor covariance. The geometry weighs the cues by itself. For a level camera
at height ``h_c``, ``b_b ≈ h_c / d`` and ``b_t ≈ (h_c - H) / d`` at range ``d``: the foot row alone gives range
with relative error ``σ_b d / h_c`` (plus ``σ_δ d / h_c`` from the tilt), the head row adds an independent cue
of relative error ``sqrt(σ_b² d² + σ_H²) / |h_c - H|`` (none when the camera is at head height), and with a tilt
error the box height ``b_b - b_t = H / d`` (relative error ``sqrt(2 σ_b² d² / H² + σ_H² / H²)``) is what
carries range. For a camera looking down, ``b_b`` changes fast with range and dominates.

Which cues hold is decided per box (``cue_mask``):

* bottom edge within ``border_px`` of the image's bottom: the box is cut, so the foot row is dropped;
* top edge within ``border_px`` of the image's top: the head row is dropped;
* left or right edge at the border: the box centre is biased by up to half the width, so ``σ_u`` becomes
  ``sqrt(σ_u² + (w/2)²)``;
* foot point inside another box whose bottom is at least ``occlusion_px`` lower (a nearer person: the feet
  are hidden behind them, the box bottom is a guess): the foot row is dropped. Likewise a head row inside a
  nearer box's upper half is dropped.

A person's height is the same in every frame, so its prior error is too: fused into each frame's fit and those
fits taken as independent, it would not average out and a track would be overconfident where range comes from
the box height. The world tracker therefore keeps ``H`` as a track state (a slow random walk, ``drift_std``) and
takes from each box only what the rows say, the likelihood information of ``(x, y, H)`` at the fit,

    I = [J^T R^-1 J - diag(0, 0, 1/σ_H², 0)] with δ marginalised (Schur complement),    i = I θ̂ (same rows),

(``FloorPoints.info``, ``info_vector``); the prior ``N(H0, σ_H²)`` enters once, when the track is born. The
prior-laden floor point and covariance still serve gating and association.

A box left without a range cue (both rows dropped), whose fit leaves the camera's front, or whose position
std exceeds ``max_position_std`` is invalid. Per box, in numba (the tracker's hot path): the start and weights
(``_start_and_weights``), the Gauss-Newton steps (``_gauss_newton``, 4x4 normal equations solved by Cholesky) and the
read-out of each fit (``_summarise``: covariance, validity, likelihood information).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from pdnav_core.geometry.camera import CameraModel
from pdnav_core.geometry.transforms import RigidTransform
from pdnav_core.geometry.floor import FloorNoise, FloorPoints


@dataclass(frozen=True)
class HeightPrior:
    """Person-height prior and the per-box cue rules of the foot + height measurement."""

    mean: float = 1.7
    """H0: prior mean of the height the box spans (m)."""
    std: float = 0.1
    """σ_H: prior standard deviation of that height (m)."""
    border_px: float = 2.0
    """A box edge within this of the image border is cut by it (px)."""
    occlusion_px: float = 10.0
    """A box whose bottom is this much lower (px) is a nearer person that can hide a foot or head point."""
    pitch_std: float = 0.0
    """σ_δ: std of the calibration's tilt error, as a common row offset of the whole image (rad); 0: exact."""
    max_position_std: float = 5.0
    """Boxes whose largest floor std exceeds this (m) are invalid."""
    iterations: int = 4
    """Gauss-Newton iterations."""
    drift_std: float = 0.02
    """A track's height is a random walk of this std per √s (m; posture, the detector's box convention): the
    tracker keeps each person's height as a state, so the prior counts once per person, not once per frame."""


@dataclass(frozen=True)
class Cues:
    """Which cues a box keeps: ``foot`` (foot row), ``top`` (head row) and the extra variance of its centre."""

    foot: np.ndarray
    top: np.ndarray
    extra_u_var: np.ndarray


def cue_mask(boxes_xywh: np.ndarray, width: int, height: int, prior: HeightPrior = HeightPrior()) -> Cues:
    """The per-box cue decisions of the module docstring for boxes ``(n, 4)`` in an image ``width × height``."""
    b = np.asarray(boxes_xywh, dtype=np.float64).reshape(-1, 4)
    x, y, w, h = b.T
    bottom = y + h
    foot = bottom < height - prior.border_px
    top = y > prior.border_px
    side = (x <= prior.border_px) | (x + w >= width - prior.border_px)
    extra = np.where(side, (0.5 * w) ** 2, 0.0)
    if len(b) > 1:
        fu = x + 0.5 * w
        nearer = bottom[None, :] >= bottom[:, None] + prior.occlusion_px  # [i, j]: j is nearer than i
        inside_u = (fu[:, None] > x[None, :]) & (fu[:, None] < (x + w)[None, :])
        foot_hidden = nearer & inside_u & (bottom[:, None] > y[None, :])
        head_hidden = nearer & inside_u & (y[:, None] > y[None, :]) & (y[:, None] < (y + 0.5 * h)[None, :])
        foot &= ~foot_hidden.any(axis=1)
        top &= ~head_hidden.any(axis=1)
    return Cues(foot=foot, top=top, extra_u_var=extra)


def fuse_foot_and_height(
    camera: CameraModel,
    world_from_cam: RigidTransform,
    boxes_xywh: np.ndarray,
    noise: FloorNoise = FloorNoise(),
    prior: HeightPrior = HeightPrior(),
    cues: Cues | None = None,
) -> FloorPoints:
    """Floor points, covariances and heights of boxes ``(x, y, w, h)`` (px) from the foot point, the box's
    height and the height prior (module docstring). ``cues`` defaults to ``cue_mask`` of the boxes alone.
    ``height`` is the fitted H (m)."""
    b = np.asarray(boxes_xywh, dtype=np.float64).reshape(-1, 4)
    n = len(b)
    if n == 0:
        return FloorPoints(np.zeros((0, 2)), np.zeros((0, 2, 2)), np.zeros(0, bool), np.zeros(0))
    if cues is None:
        cues = cue_mask(b, camera.width, camera.height, prior)
    fu = b[:, 0] + 0.5 * b[:, 2]
    obs = camera.rays(np.vstack([np.column_stack([fu, b[:, 1] + b[:, 3]]), np.column_stack([fu, b[:, 1]])]))
    nb, nt = obs[:n, :2], obs[n:, :2]
    c = np.asarray(world_from_cam.translation, dtype=np.float64)
    theta, wts = _start_and_weights(b, obs[:n], cues.foot, cues.top, cues.extra_u_var,
                                    np.ascontiguousarray(world_from_cam.rotation), c,
                                    np.array([camera.fx, camera.fy, noise.pixel_sigma, noise.width_frac, noise.height_frac,
                                              noise.max_range, prior.mean, prior.std, max(prior.pitch_std, 1e-9)]))
    theta, info, front = _gauss_newton(theta, nb, nt[:, 1].copy(), wts, np.ascontiguousarray(world_from_cam.rotation.T),
                                       c, float(prior.mean), int(prior.iterations))
    usable = front & (cues.foot | cues.top)
    valid, pos_cov, lik, lik_vec = _summarise(theta, info, usable, np.asarray(c[:2], dtype=np.float64),
                                              float(prior.max_position_std**2), float(noise.max_range),
                                              float(prior.mean), float(1 / prior.std**2))
    nan = np.nan
    return FloorPoints(xy=np.where(valid[:, None], theta[:, :2], nan), cov=np.where(valid[:, None, None], pos_cov, nan),
                       valid=valid, height=np.where(valid, theta[:, 2], nan), info=np.where(valid[:, None, None], lik, nan),
                       info_vector=np.where(valid[:, None], lik_vec, nan))


@numba.njit(cache=True)
def _start_and_weights(b: np.ndarray, rays: np.ndarray, foot: np.ndarray, top: np.ndarray, extra_u_var: np.ndarray,
                       rot: np.ndarray, c: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per box ``(x, y, w, h)``: the fit's start θ0 (n, 4) and the cue weights diag(R^-1) (n, 5). ``rays`` (n, 3)
    are the foot pixels' camera rays, ``rot``/``c`` the world←camera rotation and centre, ``k`` = fx, fy, pixel
    sigma, width and height fractions, max range, H0, σ_H, σ_δ. The start is the foot point's floor hit where the
    foot row holds (close for any tilt: the fit then converges in a few steps), else along the foot pixel's bearing
    at the range the box height implies for a level camera."""
    fx, fy, sig, wf, hf, max_range, h0, std_h, std_d = k
    n = b.shape[0]
    theta = np.zeros((n, 4))
    wts = np.zeros((n, 5))
    for i in range(n):
        var_u = (sig * sig + (wf * b[i, 2]) ** 2 + extra_u_var[i]) / (fx * fx)
        var_v = (sig * sig + (hf * b[i, 3]) ** 2) / (fy * fy)
        wts[i, 0] = 1.0 / var_u
        wts[i, 1] = 1.0 / var_v if foot[i] else 0.0
        wts[i, 2] = 1.0 / var_v if top[i] else 0.0
        wts[i, 3] = 1.0 / (std_h * std_h)
        wts[i, 4] = 1.0 / (std_d * std_d)
        d0 = rot[0, 0] * rays[i, 0] + rot[0, 1] * rays[i, 1] + rot[0, 2] * rays[i, 2]
        d1 = rot[1, 0] * rays[i, 0] + rot[1, 1] * rays[i, 1] + rot[1, 2] * rays[i, 2]
        d2 = rot[2, 0] * rays[i, 0] + rot[2, 1] * rays[i, 1] + rot[2, 2] * rays[i, 2]
        horiz = np.sqrt(d0 * d0 + d1 * d1)
        s_hit = -c[2] / d2 if (d2 < -1e-6 and c[2] > 0) else -1.0
        if s_hit > 0 and foot[i] and s_hit * horiz <= max_range:
            theta[i, 0], theta[i, 1] = c[0] + s_hit * d0, c[1] + s_hit * d1
        else:
            rng0 = fy * h0 / max(b[i, 3], 1.0) / max(horiz, 1e-12)
            theta[i, 0], theta[i, 1] = c[0] + rng0 * d0, c[1] + rng0 * d1
        theta[i, 2] = h0
    return theta, wts


@numba.njit(cache=True)
def _summarise(theta: np.ndarray, info: np.ndarray, usable: np.ndarray, c2: np.ndarray, max_var: float,
               max_range: float, h0: float, prior_info: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per box: valid (usable, information positive definite, finite, position variance <= ``max_var``, within
    ``max_range`` of the camera), the floor covariance (the top-left 2×2 of ``info^-1``), and what the box says about
    ``(x, y, H)`` without the height prior: the fit's information ``J^T R^-1 J`` at θ̂ less the prior's, its vector
    ``I θ̂`` less ``H0 / σ_H²``, with the row offset δ marginalised (Schur complement)."""
    n = theta.shape[0]
    valid = np.zeros(n, dtype=np.bool_)
    pos_cov = np.zeros((n, 2, 2))
    lik = np.zeros((n, 3, 3))
    lik_vec = np.zeros((n, 3))
    for i in range(n):
        a = info[i]
        th = theta[i]
        cov = _spd_inverse(a)
        p00, p01, p11 = cov[0, 0], cov[0, 1], cov[1, 1]
        big = 0.5 * (p00 + p11) + np.sqrt(0.25 * (p00 - p11) ** 2 + p01 * p01)
        dist = np.sqrt((th[0] - c2[0]) ** 2 + (th[1] - c2[1]) ** 2)
        finite = np.isfinite(th[0]) and np.isfinite(th[1]) and np.isfinite(th[2]) and np.isfinite(th[3])
        valid[i] = usable[i] and finite and big <= max_var and dist <= max_range
        pos_cov[i, 0, 0], pos_cov[i, 0, 1], pos_cov[i, 1, 0], pos_cov[i, 1, 1] = p00, p01, cov[1, 0], p11
        vec = a @ th
        vec[2] -= h0 * prior_info
        d = a[3, 3]
        for p in range(3):
            bp = a[p, 3]
            lik_vec[i, p] = vec[p] - bp * vec[3] / d
            for q in range(3):
                lik[i, p, q] = a[p, q] - (prior_info if p == q == 2 else 0.0) - bp * a[q, 3] / d
    return valid, pos_cov, lik, lik_vec


@numba.njit(cache=True)
def _spd_inverse(a: np.ndarray) -> np.ndarray:
    """The inverse of a symmetric positive definite (4, 4) matrix by Cholesky; all NaN when it is not one."""
    ll = np.zeros((4, 4))
    out = np.full((4, 4), np.nan)
    if not _cholesky(a, ll, 0.0):
        return out
    inv_l = np.zeros((4, 4))  # L^-1, lower triangular
    for j in range(4):
        inv_l[j, j] = 1.0 / ll[j, j]
        for i in range(j + 1, 4):
            v = 0.0
            for k in range(j, i):
                v -= ll[i, k] * inv_l[k, j]
            inv_l[i, j] = v / ll[i, i]
    for i in range(4):  # A^-1 = L^-T L^-1
        for j in range(4):
            v = 0.0
            for k in range(max(i, j), 4):
                v += inv_l[k, i] * inv_l[k, j]
            out[i, j] = v
    return out


@numba.njit(cache=True)
def _linearise(th: np.ndarray, nb: np.ndarray, nt: float, h0: float, m: np.ndarray, c: np.ndarray, jac: np.ndarray,
               res: np.ndarray) -> bool:
    """Fill the residuals z - h(θ) (5,) and Jacobian ∂h/∂θ (5, 4) of one box; whether foot and head lie in front."""
    jac[:] = 0.0
    in_front = True
    for k in range(2):  # k = 0: foot F = (x, y, 0), k = 1: head T = (x, y, H)
        p0, p1, p2 = th[0] - c[0], th[1] - c[1], (th[2] if k else 0.0) - c[2]
        x = m[0, 0] * p0 + m[0, 1] * p1 + m[0, 2] * p2
        y = m[1, 0] * p0 + m[1, 1] * p1 + m[1, 2] * p2
        z = m[2, 0] * p0 + m[2, 1] * p1 + m[2, 2] * p2
        in_front = in_front and z > 1e-6
        z = z if abs(z) > 1e-9 else 1e-9
        a, b = x / z, y / z
        if k == 0:
            res[0] = nb[0] - a
            res[1] = nb[1] - b - th[3]
            for q in range(2):  # ∂a/∂P, ∂b/∂P of the world point
                jac[0, q] = (m[0, q] - a * m[2, q]) / z
                jac[1, q] = (m[1, q] - b * m[2, q]) / z
        else:
            res[2] = nt - b - th[3]
            for q in range(3):
                jac[2, q] = (m[1, q] - b * m[2, q]) / z
    res[3] = h0 - th[2]
    res[4] = -th[3]
    jac[1, 3] = jac[2, 3] = 1.0
    jac[3, 2] = 1.0
    jac[4, 3] = 1.0
    return in_front


@numba.njit(cache=True)
def _normal_equations(jac: np.ndarray, res: np.ndarray, w: np.ndarray, a: np.ndarray, g: np.ndarray) -> None:
    """a = J^T W J (4, 4) and g = J^T W r (4,) for diagonal weights ``w`` (5,)."""
    for p in range(4):
        g[p] = 0.0
        for q in range(4):
            a[p, q] = 0.0
        for k in range(5):
            wk = w[k] * jac[k, p]
            g[p] += wk * res[k]
            for q in range(4):
                a[p, q] += wk * jac[k, q]


@numba.njit(cache=True)
def _cholesky(a: np.ndarray, ll: np.ndarray, rel_tol: float) -> bool:
    """Fill ``ll`` with the lower Cholesky factor of a symmetric (4, 4) ``a``; False (not positive definite) where a
    pivot is not above ``rel_tol`` times its diagonal entry (or is NaN)."""
    for i in range(4):
        for j in range(i + 1):
            v = a[i, j]
            for k in range(j):
                v -= ll[i, k] * ll[j, k]
            if i == j:
                if not v > rel_tol * abs(a[i, i]):
                    return False
                ll[i, i] = np.sqrt(v)
            else:
                ll[i, j] = v / ll[j, j]
    return True


@numba.njit(cache=True)
def _cholesky_step(a: np.ndarray, g: np.ndarray, th: np.ndarray) -> None:
    """th += a^-1 g for a symmetric positive definite a (4, 4), by Cholesky; left alone when a is singular."""
    ll = np.zeros((4, 4))
    if not _cholesky(a, ll, 1e-12):
        return
    y = np.zeros(4)
    for i in range(4):
        v = g[i]
        for k in range(i):
            v -= ll[i, k] * y[k]
        y[i] = v / ll[i, i]
    for i in range(3, -1, -1):
        v = y[i]
        for k in range(i + 1, 4):
            v -= ll[k, i] * y[k]
        y[i] = v / ll[i, i]
    for i in range(4):
        th[i] += y[i]


@numba.njit(cache=True)
def _gauss_newton(theta: np.ndarray, nb: np.ndarray, nt: np.ndarray, wts: np.ndarray, m: np.ndarray, c: np.ndarray,
                  h0: float, iterations: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``iterations`` Gauss-Newton steps per box from ``theta`` (n, 4); the information J^T R^-1 J (n, 4, 4) and the
    in-front test at the result. A box whose information is singular (no range cue) keeps its start."""
    n = theta.shape[0]
    out = theta.copy()
    info = np.zeros((n, 4, 4))
    front = np.zeros(n, dtype=np.bool_)
    jac = np.zeros((5, 4))
    res = np.zeros(5)
    g = np.zeros(4)
    for i in range(n):
        for it in range(iterations + 1):
            front[i] = _linearise(out[i], nb[i], nt[i], h0, m, c, jac, res)
            _normal_equations(jac, res, wts[i], info[i], g)
            if it < iterations:
                _cholesky_step(info[i], g, out[i])
    return out, info, front
