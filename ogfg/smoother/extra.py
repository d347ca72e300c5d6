"""A user's own gtsam factors beside ogfg's: loop closures, landmarks, their own GNSS, any factor.

:class:`ExtraFactors` holds a ``gtsam.NonlinearFactorGraph`` on the smoother's keys (``X/V/B/A/U(k)``,
:mod:`ogfg.smoother.keys`) and on the user's own keys (whose values come in ``state.extra``). Each
Gauss-Newton iteration linearises it with gtsam itself (``graph.linearize`` on a small Python-owned
``Values`` holding only the variables these factors touch: no copy of the drive) and maps every
JacobianFactor onto the smoother's linear system, where a smoother key becomes its column block of
the keyframe's stacked variable (:func:`ogfg.smoother.keys.stack_key`).

Robust kernels: a factor with a ``noiseModel.Robust`` is re-weighted by gtsam's linearisation (IRLS);
under ogfg's GNC its kernel is replaced by GNC's Geman-McClure surrogate weight at the factor's chi2
gate, like ogfg's own robust groups. Factors without a robust noise model are plain least squares.
"""
from __future__ import annotations

import gtsam
import numpy as np
from scipy.stats import chi2

from .keys import KEY, block_of_key, subset
from .problem import Layout, State


class ExtraFactors:
    def __init__(self, graph: gtsam.NonlinearFactorGraph, layout: Layout, user_values: gtsam.Values | None):
        self.graph = graph
        self.layout = layout
        self.factors = [graph.at(i) for i in range(graph.size())]
        user = set() if user_values is None else {int(k) for k in user_values.keys()}
        self.own = set()                       # (block, k) the factors touch
        self.user_dims = {}
        zero = user_values.zeroVectors() if user_values is not None and user else None
        for i, f in enumerate(self.factors):
            for key in f.keys():
                bk = block_of_key(key, layout)
                if bk is not None:
                    self.own.add(bk)
                elif key in user:
                    self.user_dims[key] = int(zero.at(key).shape[0])
                else:
                    raise ValueError(f"extra factor {i}: key {gtsam.DefaultKeyFormatter(key)} is neither a smoother "
                                     f"variable of this drive (blocks {layout.blocks}, keyframes 0..{layout.n_kf - 1}) "
                                     "nor in the extra values")
        self.own = sorted(self.own)
        self.robust = np.array([isinstance(_noise(f), gtsam.noiseModel.Robust) for f in self.factors], bool)
        self.dim = np.array([f.dim() for f in self.factors], np.int64)
        self.chi2 = np.array([chi2.ppf(0.99, d) for d in self.dim])
        self.gnc_weights: np.ndarray | None = None     # set by the GNC loop for the robust factors

    def __len__(self):
        return len(self.factors)

    def values(self, state: State) -> gtsam.Values:
        """A Python-owned Values with the variables the factors touch."""
        from .keys import insert_state
        v = gtsam.Values(state.extra) if state.extra is not None else gtsam.Values()
        return insert_state(v, state, self.layout, self.own)

    def whitened_norms(self, state: State) -> np.ndarray:
        """(n,) ||whitened residual|| of every factor (before any robust kernel)."""
        v = self.values(state)
        return np.array([np.linalg.norm(_noise(f, base=True).whiten(f.unwhitenedError(v))) for f in self.factors])

    def weights(self, state: State) -> np.ndarray:
        """(n,) the robust weight each factor carries now (GNC weight, else its kernel's, else 1)."""
        e = self.whitened_norms(state)
        w = np.ones(len(self))
        for i, f in enumerate(self.factors):
            if self.robust[i]:
                w[i] = self.gnc_weights[i] if self.gnc_weights is not None else _noise(f).robust().weight(e[i])
        return w

    def cost(self, state: State) -> float:
        if self.gnc_weights is None:
            return float(self.graph.error(self.values(state)))
        e = self.whitened_norms(state)
        w = np.where(self.robust, self.gnc_weights, 1.0)
        plain = ~self.robust
        total = 0.5 * float(np.sum(w[self.robust] * e[self.robust] ** 2))
        if plain.any():
            v = self.values(state)
            total += sum(float(self.factors[i].error(v)) for i in np.flatnonzero(plain))
        return total

    def linear_factors(self, state: State, place) -> list[tuple[list[int], list[np.ndarray], np.ndarray]]:
        """[(keys, A blocks, b)] of every factor linearised at ``state``, whitened (robust / GNC
        weights applied), smoother keys replaced by the linear system's variable holding them:
        ``place(k) -> (gtsam key, first column of keyframe k, that variable's dimension)``."""
        v = self.values(state)
        gfg = self.graph.linearize(v)
        out = []
        e = self.whitened_norms(state) if self.gnc_weights is not None else None
        L = self.layout
        for i in range(gfg.size()):
            jf = gtsam.JacobianFactor(gfg.at(i))
            A, b = jf.jacobian()
            if e is not None and self.robust[i]:         # replace the kernel's weight by GNC's
                f = self.factors[i]
                w_k = _noise(f).robust().weight(e[i])
                s = np.sqrt(self.gnc_weights[i] / max(w_k, 1e-300))
                A, b = A * s, b * s
            blocks, c = {}, 0
            for key in jf.keys():
                bk = block_of_key(key, L)
                d = L.dims[bk[0]] if bk is not None else self.user_dims[key]
                cols = A[:, c:c + d]
                c += d
                if bk is None:
                    blocks[key] = cols
                else:
                    sk, c0, dim = place(bk[1])
                    M = blocks.get(sk)
                    if M is None:
                        M = np.zeros((A.shape[0], dim))
                    o = c0 + L.offset[bk[0]]
                    M[:, o:o + d] += cols
                    blocks[sk] = M
            out.append((list(blocks), list(blocks.values()), b))
        return out

    def retract(self, state: State, user: dict):
        """Move the user's own variables by their steps ``{key: vector}`` (``state.extra`` replaced)."""
        if state.extra is None or not user:
            return
        d = gtsam.VectorValues()
        for k, v in user.items():
            d.insert(k, np.asarray(v, float))
        state.extra = state.extra.retract(d)


def _noise(f, base: bool = False):
    nm = f.noiseModel()
    if base and isinstance(nm, gtsam.noiseModel.Robust):
        return nm.noise()
    return nm


def split_values(values: gtsam.Values | None, layout: Layout) -> gtsam.Values | None:
    """The entries of ``values`` that are not smoother variables (a user's own), or None."""
    if values is None:
        return None
    rest = [k for k in values.keys() if block_of_key(k, layout) is None]
    return subset(values, rest) if rest else None


__all__ = ["ExtraFactors", "split_values", "KEY"]
