"""Score fusion for the ``fused`` mode: every proposal rescored from its ACF score and the CNN's logit.

Rule: a two-feature logistic regression ``P(pedestrian) = sigmoid(a * acf + b * logit + c)``, fitted on
labelled proposals of frames the verifier was not evaluated on. Both inputs are already log-odds-like: the CNN
logit by construction (BCE), the ACF score because boosting's additive score approximates half the log-odds
(Friedman, Hastie & Tibshirani 2000). So their weighted sum is the natural naive-Bayes combination, and the two
weights say how much each source is trusted. The fused score is reported in ACF units,
``acf + (b / a) * clip(logit)``: the same ranking as the fitted posterior (it is ``(log-odds - c) / a``), a
proposal the CNN is unsure about (logit 0) keeps its ACF score, and a confident CNN can lift a low-scoring
pedestrian above false positives with higher ACF scores, or sink a false positive.

Fitting: the labelled proposals available off the test sequences are few (tens) and often separable by the ACF
score alone, where a maximum-likelihood fit diverges and its CNN weight is arbitrary (sign and size change from
one retrain to the next). So the fit uses the weakly informative prior of Gelman et al. (2008, "A weakly
informative default prior distribution for logistic and other regression models"), in its Gaussian form: each
coefficient of an input scaled to standard deviation 0.5 has prior N(0, 2.5^2), the intercept N(0, 10^2). And the
CNN term is kept only if it lowers the leave-one-out log-loss against the ACF-only model (``cnn_weight = 0``): with
no evidence that the CNN helps on held-out proposals, the fused score is the ACF score.

Two forms. *two-sided* (``acf + w * logit``) can lift a low-scoring pedestrian the CNN is sure of. *veto*
(``acf + w * min(logit, 0)``) is the paper's verifier made soft: the CNN can only sink proposals it rejects, and
the ACF ranking among the rest is kept. ``pdnav train verifier --fusion-form`` picks one; the shipped weights'
form was chosen by the leave-one-out log-loss on the fitting data (figures in the README, "CNN verifier").
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from pdnav_core.errors import InputError, ModelFormatError

LOGIT_CLIP = 15.0  # |CNN logit| beyond this adds no information (float32 sigmoid saturates)
PRIOR_SCALE = 2.5  # prior sd of a coefficient per 0.5 sd of its input (Gelman et al. 2008)
INTERCEPT_SCALE = 10.0


@dataclass(frozen=True)
class FusionRule:
    """``fused = acf + cnn_weight * clip(logit)``; ``a``, ``b``, ``c`` are the fitted logistic coefficients."""

    cnn_weight: float
    a: float
    b: float
    c: float
    n_pos: int
    n_neg: int
    source: str = ""
    loo_logloss: tuple[float, float] | None = None  # leave-one-out log-loss: (ACF only, ACF + CNN)
    veto: bool = False  # the CNN may only lower a score (its logit enters as min(logit, 0))

    def cnn_term(self, logits: np.ndarray) -> np.ndarray:
        z = np.clip(np.asarray(logits, np.float64), -LOGIT_CLIP, LOGIT_CLIP)
        return np.minimum(z, 0.0) if self.veto else z

    def score(self, acf: np.ndarray, logits: np.ndarray) -> np.ndarray:
        return np.asarray(acf, np.float64) + self.cnn_weight * self.cnn_term(logits)

    def even_odds_score(self) -> float:
        """The fused score at which P(pedestrian) = 0.5, ``-c / a`` (the fused score is ``(log-odds - c) / a``):
        the threshold that turns fused scores into decisions."""
        return -self.c / self.a

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "FusionRule":
        try:
            rule = cls(**{**d, "loo_logloss": tuple(d["loo_logloss"]) if d.get("loo_logloss") else None})
        except TypeError as exc:
            raise ModelFormatError(f"bad fusion rule in verifier checkpoint: {exc}") from exc
        if not np.isfinite(rule.cnn_weight):
            raise ModelFormatError("fusion rule has a non-finite CNN weight")
        return rule


def fit_logistic(x: np.ndarray, y: np.ndarray, iters: int = 100) -> np.ndarray:
    """Weights ``[w..., bias]`` of a logistic regression, MAP under the weakly informative Gaussian prior (Newton)."""
    x = np.asarray(x, np.float64).reshape(len(y), -1)
    y = np.asarray(y, np.float64)
    # Inputs scaled to sd 0.5, as the prior is stated; a constant input keeps scale 1.
    mu = x.mean(0)
    sd = 2.0 * x.std(0)
    sd[sd == 0] = 1.0
    z = np.hstack([(x - mu) / sd, np.ones((len(x), 1))])
    prec = np.r_[np.full(x.shape[1], PRIOR_SCALE**-2), INTERCEPT_SCALE**-2]
    w = np.zeros(z.shape[1])
    for _ in range(iters):
        p = 1.0 / (1.0 + np.exp(-(z @ w)))
        grad = z.T @ (p - y) + prec * w
        hess = (z * (p * (1 - p))[:, None]).T @ z + np.diag(prec)
        step = np.linalg.solve(hess, grad)
        w -= step
        if np.max(np.abs(step)) < 1e-10:
            break
    coef = w[:-1] / sd
    bias = w[-1] - np.sum(coef * mu)
    return np.r_[coef, bias]


def loo_logloss(x: np.ndarray, y: np.ndarray) -> float:
    """Mean leave-one-out log-loss of :func:`fit_logistic` (one refit per sample; the fitting sets are small)."""
    x = np.asarray(x, np.float64).reshape(len(y), -1)
    y = np.asarray(y, np.float64)
    losses = []
    for i in range(len(y)):
        keep = np.arange(len(y)) != i
        w = fit_logistic(x[keep], y[keep])
        p = 1.0 / (1.0 + np.exp(-(x[i] @ w[:-1] + w[-1])))
        losses.append(-np.log(np.clip(p if y[i] else 1.0 - p, 1e-12, 1.0)))
    return float(np.mean(losses))


def fit_fusion(acf: np.ndarray, logits: np.ndarray, labels: np.ndarray, source: str = "", veto: bool = False
               ) -> FusionRule:
    """Fit the rule on labelled proposals (label 1 = matches a person); the CNN term only if it earns its place.

    ``veto``: the CNN enters as ``min(logit, 0)``, so it can sink a proposal it rejects but never lift one.
    """
    acf = np.asarray(acf, np.float64).ravel()
    logits = np.clip(np.asarray(logits, np.float64).ravel(), -LOGIT_CLIP, LOGIT_CLIP)
    labels = np.asarray(labels).astype(bool).ravel()
    if not (len(acf) == len(logits) == len(labels)):
        raise InputError("fusion fit: acf, logits and labels differ in length")
    n_pos, n_neg = int(labels.sum()), int((~labels).sum())
    if n_pos < 5 or n_neg < 5:
        raise InputError(f"fusion fit needs at least 5 positive and 5 negative proposals, got {n_pos} / {n_neg}")
    y = labels.astype(float)
    both = np.stack([acf, np.minimum(logits, 0.0) if veto else logits], 1)
    loss_acf, loss_both = loo_logloss(acf[:, None], y), loo_logloss(both, y)
    if loss_both < loss_acf:
        a, b, c = fit_logistic(both, y)
    else:
        (a, c), b = fit_logistic(acf[:, None], y), 0.0
    if a <= 0:
        raise InputError(f"fusion fit: ACF score weight {a:.3g} <= 0 on the fitting data; the rule is undefined")
    return FusionRule(float(b / a), float(a), float(b), float(c), n_pos, n_neg, source,
                      (round(loss_acf, 5), round(loss_both, 5)), veto)
