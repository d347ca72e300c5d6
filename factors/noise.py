"""Robust noise models by name, and reading robust weights back.

Default tuning constants give 95 % asymptotic efficiency under Gaussian residuals for gtsam's own
parametrisation of each estimator (``eff = E[psi']^2 / E[psi^2]``, ``psi(r) = w(r) r``; recomputed
in ``tests/test_factors.py``). Residuals are whitened (unit-variance) Mahalanobis distances r.

=============  ====================================  =========
name           gtsam weight w(r)                     k (95 %)
=============  ====================================  =========
huber          1 if |r| <= k else k/|r|              1.345
cauchy         1 / (1 + (r/k)^2)                     2.3849
tukey          (1 - (r/k)^2)^2 if |r| <= k else 0    4.6851
gemanmcclure   k^4 / (k^2 + r^2)^2                   3.7874
dcs            1 if r^2 <= k else 4k^2 / (k + r^2)^2 3.6035  (k is in r^2 units)
welsch         exp(-(r/k)^2)                         2.9846
fair           1 / (1 + |r|/k)                       1.3998
l2, none       no robust wrapper                     -
=============  ====================================  =========

Other gtsam estimators (``l2withdeadzone``, ``tls``/``truncatedleastsquares``, ``null``) are accepted
with an explicit ``k``. Redescending kernels (tukey, welsch, tls) can give weight 0 and disconnect an
odometry chain (notes P13); prefer cauchy or huber for slip.
"""
from __future__ import annotations

import gtsam
import numpy as np

_M = gtsam.noiseModel.mEstimator

DEFAULT_K = {
    "huber": 1.345,
    "cauchy": 2.3849,
    "tukey": 4.6851,
    "gemanmcclure": 3.7874,
    "dcs": 3.6035,
    "welsch": 2.9846,
    "fair": 1.3998,
}

_CLASSES = {
    "huber": _M.Huber, "cauchy": _M.Cauchy, "tukey": _M.Tukey, "gemanmcclure": _M.GemanMcClure,
    "dcs": _M.DCS, "welsch": _M.Welsch, "fair": _M.Fair, "l2withdeadzone": _M.L2WithDeadZone,
    "tls": _M.TruncatedLeastSquares, "truncatedleastsquares": _M.TruncatedLeastSquares,
}

_ALIASES = {"geman-mcclure": "gemanmcclure", "geman_mcclure": "gemanmcclure", "gm": "gemanmcclure",
            "gaussian": "l2", "": "none"}


def _norm_name(name):
    n = str(name).strip().lower()
    return _ALIASES.get(n, n)


def mestimator(name: str, k: float | None = None):
    """The gtsam mEstimator for ``name`` (see table) with tuning constant ``k``; None for l2/none."""
    n = _norm_name(name)
    if n in ("l2", "none"):
        return None
    if n == "null":
        return _M.Null.Create()
    if n not in _CLASSES:
        raise ValueError(f"unknown robust loss {name!r}; choose one of "
                         f"{sorted(set(_CLASSES) | {'l2', 'none', 'null'})}")
    if k is None:
        if n not in DEFAULT_K:
            raise ValueError(f"robust loss {name!r} has no default tuning constant; pass k")
        k = DEFAULT_K[n]
    if not k > 0:
        raise ValueError(f"robust loss {name!r}: k must be > 0, got {k}")
    return _CLASSES[n].Create(float(k))


def _cauchy_k(m) -> float:
    w = m.weight(1.0)
    return 1.0 / np.sqrt(1.0 / w - 1.0)


def _huber_k(m) -> float:
    return m.weight(1e9) * 1e9            # w = k / |r| beyond k


#: vectorised weight formulas of the kernels the smoother uses by default, their constant read back
#: from the gtsam object itself (gtsam stays the definition: tests/test_factors.py compares on a grid)
_VECTOR = {        # gtsam class -> (its k, weight w(e, k), loss rho(e, k))
    "Cauchy": (_cauchy_k, lambda e, k: 1.0 / (1.0 + (e / k) ** 2),
               lambda e, k: 0.5 * k * k * np.log1p((e / k) ** 2)),
    "Huber": (_huber_k, lambda e, k: np.where(np.abs(e) <= k, 1.0, k / np.maximum(np.abs(e), 1e-300)),
              lambda e, k: np.where(np.abs(e) <= k, 0.5 * e * e, k * np.abs(e) - 0.5 * k * k)),
}


def kernel_weights(m, e) -> np.ndarray:
    """gtsam mEstimator ``m``'s weights at the whitened norms ``e`` (array): vectorised for Cauchy and
    Huber, gtsam's own scalar ``weight`` for the others."""
    e = np.asarray(e, float)
    f = _VECTOR.get(type(m).__name__)
    if f is not None:
        return f[1](e, f[0](m))
    return np.fromiter((m.weight(float(x)) for x in e.ravel()), float, e.size).reshape(e.shape)


def kernel_losses(m, e) -> np.ndarray:
    """gtsam mEstimator ``m``'s losses rho(e) (``m.loss``), vectorised like :func:`kernel_weights`."""
    e = np.asarray(e, float)
    f = _VECTOR.get(type(m).__name__)
    if f is not None:
        return f[2](e, f[0](m))
    return np.fromiter((m.loss(float(x)) for x in e.ravel()), float, e.size).reshape(e.shape)


def robust(noise, name: str, k: float | None = None):
    """Wrap a gtsam noise model in ``Robust.Create(mEstimator(name, k), noise)`` (l2/none: unchanged)."""
    m = mestimator(name, k)
    return noise if m is None else gtsam.noiseModel.Robust.Create(m, noise)


def weight_of(factor, values) -> float:
    """Robust weight of a ``NoiseModelFactor`` at ``values`` (1.0 without a robust model).

    ``w = robust.weight(|| whiten(unwhitenedError) ||)``; keep ``values`` Python-owned (notes S3).
    """
    nm = factor.noiseModel()
    if not isinstance(nm, gtsam.noiseModel.Robust):
        return 1.0
    r = np.linalg.norm(nm.noise().whiten(factor.unwhitenedError(values)))
    return float(nm.robust().weight(r))


def weights(graph, values, indices=None) -> np.ndarray:
    """Robust weights of the factors ``indices`` (default all) of a NonlinearFactorGraph."""
    idx = range(graph.size()) if indices is None else indices
    return np.array([weight_of(graph.at(int(i)), values) for i in idx])
