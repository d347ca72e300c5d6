"""ogfg's factors as real GTSAM factors: every instance of every factor group as a ``gtsam.CustomFactor``.

The residual and its Jacobians are **the same numpy code** the fast path evaluates for all instances
at once (the group's function, called for one instance): one implementation of the math, usable in
any gtsam graph and with gtsam's own optimizers (``LevenbergMarquardtOptimizer`` & co.) on small
problems. Keys: :mod:`ogfg.smoother.keys`. Noise: ``noiseModel.Gaussian.SqrtInformation(W, False)``
with the group's whitening ``W`` (``smart=False``: a near-diagonal covariance is not silently
diagonalised), wrapped in ``noiseModel.Robust`` with the group's M-estimator when it has one. GNC is
ogfg's own outer loop over the weights (gtsam's ``GncLMOptimizer`` cannot clone a CustomFactor), so
GNC groups enter a gtsam graph without a kernel.

Speed: a CustomFactor call costs ~10 us from a Python-owned ``Values``, but gtsam's C++ optimizers copy
the whole ``Values`` into every call (110 ns per variable; ``../shared/notes/gtsam-python.md``): fine
for a few hundred keyframes, quadratic beyond. :func:`ogfg.smoother.solve` evaluates the same factors
vectorised instead.
"""
from __future__ import annotations

import gtsam
import numpy as np

from .keys import KEY
from .problem import FactorGroup, Layout, State


def key_pattern(group: FactorGroup, layout: Layout, state: State) -> list[tuple[str, int]]:
    """The (block, keyframe offset) pairs an instance of ``group`` depends on, free blocks only, in
    a fixed order (the order of its CustomFactor's keys)."""
    _, H = group.subset([0]).evaluate(state, True)
    return [k for k in H if k[0] in layout.offset]


def _error_function(group: FactorGroup, i: int, pattern, const: State):
    """CustomFactor callback of instance ``i``: fills a two-row State from the factor's values (the
    blocks that are no variables from ``const``) and calls the group's own function."""
    one = group.subset([i])
    k0 = int(one.kf[0])
    rows = np.array([k0, min(k0 + 1, len(const) - 1)])
    base = const.rows(rows)
    kf0 = np.zeros(1, np.int64)

    def f(this, values, H):
        s = base.copy()
        for j, (b, off) in enumerate(pattern):
            key = this.keys()[j]
            if b == "X":
                p = values.atPose2(key)
                s.X[off] = (p.x(), p.y(), p.theta())
            elif b == "B":
                s.B[off] = values.atVector(key)[0]
            else:
                getattr(s, b)[off] = values.atVector(key)
        if H is None:
            return one.fn(s, kf0, one.data, False)[0]
        r, J = one.fn(s, kf0, one.data, True)
        for j, k in enumerate(pattern):
            H[j] = np.asfortranarray(J[k][0])
        return r[0]
    return f


def custom_factors(group: FactorGroup, layout: Layout, state: State) -> list:
    """One ``gtsam.CustomFactor`` per instance of ``group`` (see the module docstring); ``state``
    provides the values of blocks that are not variables (e.g. the bias with ``fix_bias``)."""
    pattern = key_pattern(group, layout, state)
    if not pattern:
        return []
    out = []
    for i in range(len(group)):
        k = int(group.kf[i])
        keys = [KEY[b](k + off) for b, off in pattern]
        nm = gtsam.noiseModel.Gaussian.SqrtInformation(np.asarray(group.sqrt_info[i], float), False)
        if group.robust is not None and not group.gnc:
            nm = gtsam.noiseModel.Robust.Create(group.robust, nm)
        out.append(gtsam.CustomFactor(nm, keys, _error_function(group, i, pattern, state)))
    return out
