"""Vectorised nonlinear least squares over a keyframe chain: assembly, banded solve, IRLS, GNC.

Every factor of the smoother connects keyframes ``i`` and ``i + 1`` at most, so with the variables
ordered keyframe by keyframe the information matrix is banded (bandwidth = the widest column
span of a factor: 14 with every block). A Gauss–Newton step assembles all factors of a type at once from numpy residuals and
Jacobians, scatters their ``J^T J`` blocks into LAPACK's banded storage and solves with
``scipy.linalg.solveh_banded`` (banded Cholesky): no Python loop per factor, no GTSAM callbacks.
The GTSAM factors (:mod:`factors.wheel_gyro`, gtsam native factors) express the same math and are
tested against this path (``tests/test_smoother.py``).

Variables per keyframe (blocks; a block absent from the layout is held fixed):

=====  ====  ===========================================================================
block  dim   meaning
=====  ====  ===========================================================================
X      3     pose of the state (GT/IMU) frame in the world [m, m, rad]; right perturbation
V      2     body velocity of the state frame, in that frame [m/s]
B      1     gyro bias [rad/s]
A      2     accelerometer bias [m/s^2]
U      2     wheel slip velocity over the interval starting here [m/s]: (forward, lateral)
W      N     each individual wheel's forward slip velocity over the interval [m/s] (several
             wheels only; N = the number of wheels, ``Layout(dims={"W": N})``)
=====  ====  ===========================================================================

Robust losses act on the whitened residual norm ``e`` of each factor instance, with gtsam's own
mEstimator ``weight``/``loss`` functions (one source of truth). GNC (graduated non-convexity with
the Geman–McClure surrogate, Yang et al. 2020) is the outer loop of :meth:`Problem.solve_gnc`.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.linalg import LinAlgError, lapack

from factors import se2
from factors.noise import kernel_losses, kernel_weights

BLOCK_DIMS = {"X": 3, "V": 2, "B": 1, "A": 2, "U": 2, "W": 0}     # W: per layout (the number of wheels)
BLOCK_ORDER = ("X", "V", "B", "A", "U", "W")
SEPARATOR_MAX_COLS = 200       # extra factors on at most this many stacked columns: Problem.separator_step


@dataclass
class State:
    """Values of all blocks at the K+1 keyframes (rows); blocks not in use stay at their values."""
    X: np.ndarray
    V: np.ndarray
    B: np.ndarray
    A: np.ndarray
    U: np.ndarray
    W: np.ndarray = None          # (n, N) per-wheel slip velocities (N = 0 without several wheels)
    extra: object = None          # gtsam.Values of a user's own variables (extra factors), or None

    def __post_init__(self):
        if self.W is None:
            self.W = np.zeros((len(self.X), 0))

    @classmethod
    def zeros(cls, n, n_wheels: int = 0):
        return cls(np.zeros((n, 3)), np.zeros((n, 2)), np.zeros(n), np.zeros((n, 2)), np.zeros((n, 2)),
                   np.zeros((n, n_wheels)))

    def rows(self, idx) -> "State":
        """The keyframes ``idx`` as a State of their own (no user variables)."""
        return State(self.X[idx].copy(), self.V[idx].copy(), self.B[idx].copy(), self.A[idx].copy(),
                     self.U[idx].copy(), self.W[idx].copy())

    def copy(self) -> "State":
        import gtsam
        return State(self.X.copy(), self.V.copy(), self.B.copy(), self.A.copy(), self.U.copy(), self.W.copy(),
                     None if self.extra is None else gtsam.Values(self.extra))

    def __len__(self):
        return len(self.X)


class Layout:
    """Column indices of the free blocks, keyframe-major."""

    def __init__(self, n_kf: int, free: list[str], dims: dict | None = None):
        self.dims = {**BLOCK_DIMS, **(dims or {})}
        self.blocks = [b for b in BLOCK_ORDER if b in free]
        self.offset, o = {}, 0
        for b in self.blocks:
            if self.dims[b] <= 0:
                raise ValueError(f"block {b} needs a dimension (Layout(dims={{{b!r}: n}}))")
            self.offset[b] = o
            o += self.dims[b]
        self.nb = o
        self.n_kf = n_kf
        self.n = n_kf * o

    def cols(self, block: str, kf: np.ndarray) -> np.ndarray:
        d = self.dims[block]
        return (np.asarray(kf)[:, None] * self.nb + self.offset[block] + np.arange(d)[None, :])

    def retract(self, state: State, delta: np.ndarray) -> State:
        D = delta.reshape(self.n_kf, self.nb)
        s = state.copy()
        for b in self.blocks:
            o, d = self.offset[b], self.dims[b]
            if b == "X":
                s.X = se2.compose(s.X, se2.exp(D[:, o:o + 3]))
            elif b == "B":
                s.B = s.B + D[:, o]
            else:
                setattr(s, b, getattr(s, b) + D[:, o:o + d])
        return s


@dataclass
class FactorGroup:
    """N instances of one factor type.

    ``fn(state, kf, data, jacobians) -> r (N, dim)`` or ``(r, {(block, offset): H (N, dim, n_block)})``
    with offset 0 for keyframe ``kf`` and 1 for ``kf + 1``; ``data`` holds the per-instance
    measurement arrays (first axis N), so a group can be cut into any subset of its instances
    (:meth:`subset`, used by the incremental smoother). ``sqrt_info`` (N, dim, dim) whitens
    (``e = ||W r||``). ``robust``: a gtsam mEstimator (or None); ``gnc``: the group takes part in
    GNC (its weights then replace the M-estimator). ``chi2``: the 99 % chi-square gate of the
    whitened squared norm for this dimension, used by GNC and for flags.
    """
    name: str
    dim: int
    kf: np.ndarray
    fn: Callable
    sqrt_info: np.ndarray
    robust: object = None
    gnc: bool = False
    weights: np.ndarray | None = None      # current GNC weights (None: 1)
    chi2: float = 0.0
    data: dict = field(default_factory=dict)

    def __post_init__(self):
        self.kf = np.asarray(self.kf, dtype=np.int64)
        k = self.kf
        if len(k) > 1 and not np.all(k[1:] > k[:-1]) and np.any(np.diff(np.sort(k)) == 0):
            raise ValueError(f"factor group {self.name}: one instance per keyframe at most")
        if self.chi2 == 0.0:
            from scipy.stats import chi2
            self.chi2 = float(chi2.ppf(0.99, self.dim))

    def __len__(self):
        return len(self.kf)

    def evaluate(self, state: State, jacobians: bool):
        return self.fn(state, self.kf, self.data, jacobians)

    def subset(self, sel) -> "FactorGroup":
        """The instances ``sel`` (positions) as a group of their own (same kernel and gate)."""
        sel = np.asarray(sel, dtype=np.int64)
        return FactorGroup(self.name, self.dim, self.kf[sel], self.fn, self.sqrt_info[sel], self.robust, self.gnc,
                           None if self.weights is None else self.weights[sel], self.chi2,
                           {k: v[sel] for k, v in self.data.items()})

    def whitened(self, state: State, jacobians: bool):
        out = self.evaluate(state, jacobians)
        r, H = (out, None) if not jacobians else out
        rw = np.einsum("nij,nj->ni", self.sqrt_info, r)
        if H is None:
            return rw, None
        return rw, {k: self.sqrt_info @ v for k, v in H.items()}

    def robust_weights(self, e: np.ndarray, use_kernel: bool = True) -> np.ndarray:
        w = np.ones(len(e)) if self.weights is None else self.weights.copy()
        if use_kernel and self.robust is not None and not (self.gnc and self.weights is not None):
            w *= kernel_weights(self.robust, e)
        return w

    def cost(self, e: np.ndarray) -> float:
        if self.gnc and self.weights is not None:
            return float(0.5 * np.sum(self.weights * e * e))
        if self.robust is not None:
            return float(np.sum(kernel_losses(self.robust, e)))
        return float(0.5 * np.sum(e * e))


def _diagonal(grp) -> np.ndarray | None:
    """(N, d) diagonal of the group's whitening matrices when they are all diagonal, else None."""
    cache = getattr(grp, "_wdiag", False)
    if cache is not False:
        return cache
    W = grp.sqrt_info
    d = np.diagonal(W, axis1=1, axis2=2)
    off = W - d[:, :, None] * np.eye(W.shape[1])[None]
    grp._wdiag = d.copy() if not np.any(off) else None
    return grp._wdiag


@dataclass
class SolveInfo:
    iterations: int = 0
    costs: list = field(default_factory=list)
    gnc_steps: int = 0
    time_s: float = 0.0
    converged: bool = False
    halvings: int = 0
    line_search_failed: bool = False      # a Gauss-Newton step no halving made descend (not converged)
    norms: dict | None = field(default=None, repr=False)    # residual norms at the returned state


def _band_cholesky(ab: np.ndarray) -> np.ndarray:
    """Cholesky factor (LAPACK dpbtrf, upper band storage) of the banded information matrix ``ab``,
    with a tiny diagonal jitter (1e-10, then 1e-7 of its largest diagonal) where it is numerically
    singular; ``ab`` is not modified."""
    info = 0
    for jitter in (0.0, 1e-10, 1e-7):
        a = np.array(ab, order="F")
        if jitter:
            a[-1] += jitter * max(float(ab[-1].max()), 1.0)
        c, info = lapack.dpbtrf(a, lower=0, overwrite_ab=1)
        if info == 0:
            return c
    raise LinAlgError(f"smoother: information matrix not positive definite (dpbtrf info {info}); "
                      "a variable is unconstrained")


def _scaled(delta, alpha: float):
    """``alpha`` times a step (a vector, or (vector, VectorValues))."""
    if alpha == 1.0:
        return delta
    if isinstance(delta, tuple):
        vec, user = delta
        return alpha * vec, {k: alpha * v for k, v in user.items()}
    return alpha * delta


def _add_jacobian(gfg, keys: list, blocks: list, b):
    """``||sum_t A_t x_t - b||^2`` into a GaussianFactorGraph (gtsam's Python JacobianFactor takes <= 3
    keys: more are split exactly through auxiliary variables, :func:`multi_key_factor`)."""
    import gtsam
    unit = gtsam.noiseModel.Unit.Create(len(b))
    n = len(keys)
    if n == 1:
        gfg.add(keys[0], blocks[0], b, unit)
    elif n == 2:
        gfg.add(keys[0], blocks[0], keys[1], blocks[1], b, unit)
    elif n == 3:
        gfg.add(keys[0], blocks[0], keys[1], blocks[1], keys[2], blocks[2], b, unit)
    else:
        gfg.push_back(multi_key_factor(keys, blocks, b))


def multi_key_factor(keys: list, blocks: list, b):
    """One JacobianFactor ``||sum_t A_t x_t - b||^2`` on n > 3 keys, from n - 2 three-key pieces through
    n - 3 free auxiliary variables z (unit noise, scaled by sqrt(n - 2)): r_0 = A_0 x_0 + A_1 x_1 - b +
    z_1, r_t = A_{t+1} x_{t+1} - z_t + z_{t+1}, r_last = A_{n-2} x_{n-2} + A_{n-1} x_{n-1} - z_{n-3}.
    Minimising over z spreads the residual evenly, so the pieces sum to exactly the full factor; a QR
    elimination of the z leaves it."""
    import gtsam
    n, m = len(keys), len(b)
    s = np.sqrt(n - 2)
    unit = gtsam.noiseModel.Unit.Create(m)
    sI, Zm = s * np.eye(m), np.zeros(m)
    A = [s * np.asarray(x, float) for x in blocks]
    z = [gtsam.Symbol("\x7f", t).key() for t in range(n - 3)]
    g = gtsam.GaussianFactorGraph()
    g.add(keys[0], A[0], keys[1], A[1], z[0], sI, s * np.asarray(b, float), unit)
    for t in range(n - 4):
        g.add(z[t], -sI, keys[2 + t], A[2 + t], z[t + 1], sI, Zm, unit)
    g.add(z[-1], -sI, keys[n - 2], A[n - 2], keys[n - 1], A[n - 1], Zm, unit)
    order = gtsam.Ordering()
    for k in z:
        order.push_back(k)
    _, rem = g.eliminatePartialSequential(order, gtsam.EliminateQR)
    return rem.at(0)


class Problem:
    """ogfg's factor groups on a keyframe chain, plus optional :class:`~ogfg.smoother.extra.ExtraFactors`
    (any gtsam factors of a user). Gauss-Newton steps: the banded LAPACK solve when the graph is a pure
    chain (:meth:`normal_equations`); with user factors on a few keyframes the chain's interior
    eliminated by banded Cholesky and GTSAM on the rest (:meth:`separator_step`); else GTSAM's sparse
    elimination of the whole linear system (:meth:`general_step`, :meth:`_eliminate`: chain, COLAMD or
    METIS ordering, multifrontal Cholesky or QR). ``general=True`` forces the last (tested equal to
    both others)."""

    def __init__(self, layout: Layout, groups: list[FactorGroup], extra=None, general: bool = False,
                 ordering: str = "chain"):
        self.layout = layout
        self.groups = [g for g in groups if len(g)]
        self.extra = extra if extra is not None and len(extra) else None
        self.forced_general = bool(general)
        self.general = self.forced_general or self.extra is not None
        if ordering not in ("chain", "colamd", "metis"):
            raise ValueError(f"ordering must be 'chain', 'colamd' or 'metis', got {ordering!r}")
        self.ordering = ordering

    # -- evaluation ---------------------------------------------------------------------------
    def residual_norms(self, state: State) -> dict:
        return {g.name: np.linalg.norm(g.whitened(state, False)[0], axis=1) for g in self.groups}

    def cost(self, state: State, norms: dict | None = None) -> float:
        """Total cost at ``state``; ``norms``: its :meth:`residual_norms`, when already known."""
        norms = self.residual_norms(state) if norms is None else norms
        own = sum(g.cost(norms[g.name]) for g in self.groups)
        return own + (self.extra.cost(state) if self.extra is not None else 0.0)

    def retract(self, state: State, delta) -> State:
        """``state`` moved by a step: ``delta`` is the stacked keyframe vector, or (vector, {key: step})
        when the step also moves a user's own variables."""
        if isinstance(delta, tuple):
            vec, user = delta
            s = self.layout.retract(state, vec)
            if self.extra is not None:
                self.extra.retract(s, user)
            return s
        return self.layout.retract(state, delta)

    # -- the general linear system (GTSAM) ------------------------------------------------------
    def pair_blocks(self, state: State, robust: bool = True):
        """Every own factor's whitened, robust-weighted rows gathered per keyframe pair (k, k+1):
        ``P (K, R, 2 nb)`` (columns: keyframe k's stacked variable, then k+1's) and ``b (K, R)``, K =
        n_kf - 1 pairs (an instance on the last keyframe alone goes to the last pair's right half;
        unused rows are 0), plus ``singles``: groups on < 5 % of the pairs (priors), as
        (pair (n,), rows (n, d, 2 nb), b (n, d)) of their own."""
        L = self.layout
        K, nb = L.n_kf - 1, L.nb
        parts = []
        for grp in self.groups:
            r, H = grp.evaluate(state, True)
            keys = [k for k in H if k[0] in L.offset]
            if not keys:
                continue
            wd = _diagonal(grp)
            if wd is not None:
                rw = r * wd
                Hw = {k: H[k] * wd[:, :, None] for k in keys}
            else:
                rw = (grp.sqrt_info @ r[:, :, None])[:, :, 0]
                Hw = {k: grp.sqrt_info @ H[k] for k in keys}
            sw = np.sqrt(grp.robust_weights(np.linalg.norm(rw, axis=1), robust))
            parts.append((grp, keys, Hw, rw * sw[:, None], sw))
        dense = [p for p in parts if len(p[0]) >= 0.05 * K]
        R = sum(g.dim for g, *_ in dense)
        P = np.zeros((K, R, 2 * nb))
        bb = np.zeros((K, R))
        singles = []
        row = 0
        for grp, keys, Hw, rw, sw in parts:
            last = grp.kf >= K                          # on keyframe K alone: the last pair's right half
            is_dense = len(grp) >= 0.05 * K
            for h in Hw.values():
                h *= sw[:, None, None]
            if is_dense:
                # the instances on pairs 0..K-1 fill the shared rows; one on keyframe K would collide
                # with the instance on keyframe K-1 in the same rows, so it becomes a single of its own
                inner = np.flatnonzero(~last)
                idx = grp.kf[inner]
                n = len(idx)
                # a run of consecutive pairs (most groups: one instance per keyframe): basic slicing
                run = slice(int(idx[0]), int(idx[0]) + n) if n and idx[-1] - idx[0] == n - 1 else idx
                rows = slice(row, row + grp.dim)
                distinct = len(keys) == len(set(keys))
                for blk, off in keys:
                    c = off * nb + L.offset[blk]
                    h = Hw[(blk, off)] if n == len(grp) else Hw[(blk, off)][inner]
                    P[run if distinct else idx, rows, c:c + L.dims[blk]] += h
                bb[idx, rows] = -rw[inner]
                row += grp.dim
                sel = np.flatnonzero(last)
            else:
                sel = np.arange(len(grp))
            if len(sel):
                pair = np.where(last[sel], K - 1, grp.kf[sel])
                tgt = np.zeros((len(sel), grp.dim, 2 * nb))
                end = last[sel]                         # on keyframe K: the right half (offset 0)
                for blk, off in keys:
                    c, d = off * nb + L.offset[blk], L.dims[blk]
                    h = Hw[(blk, off)][sel]
                    tgt[~end, :, c:c + d] += h[~end]
                    tgt[end, :, nb + L.offset[blk]:nb + L.offset[blk] + d] += h[end]
                singles.append((pair, tgt, -rw[sel]))
        return P, bb, singles

    def _eliminate(self, gfg, keys):
        """Multifrontal elimination of ``gfg``. Ordering ``'chain'`` (default): the user's own variables
        first, then the keyframes from the last to the first, so the root is the anchored first
        keyframe -- with it gtsam's Cholesky accepts a long odometry chain, which it rejects as
        indeterminate when the weakly determined far end becomes the root (COLAMD's choice; its rcond
        check, notes P6): 2x faster than QR on 10k keyframes. ``'colamd'`` / ``'metis'``: gtsam's
        orderings. Cholesky first, QR where gtsam declares the system indeterminate."""
        import gtsam
        if self.ordering == "chain":
            order = gtsam.Ordering()
            user = sorted(self.extra.user_dims) if self.extra is not None else []
            for k in user + keys[::-1]:
                order.push_back(k)
        elif self.ordering == "metis":
            order = gtsam.Ordering.MetisGaussianFactorGraph(gfg)
        else:
            order = gtsam.Ordering.ColamdGaussianFactorGraph(gfg)
        try:
            return gfg.eliminateMultifrontal(order)
        except RuntimeError as e:
            if "ndeterminate" not in str(e):
                raise
            return gfg.eliminateMultifrontal(order, gtsam.EliminateQR)

    def linear_graph(self, state: State, robust: bool = True):
        """The whitened linear system at ``state`` as a ``gtsam.GaussianFactorGraph``: one
        JacobianFactor per keyframe pair on the stacked keys ``stack_key(k)`` (:meth:`pair_blocks`),
        one per single, and the extra factors from gtsam's own linearisation with their smoother keys
        mapped to their columns. Returns (graph, stacked keys)."""
        import gtsam

        from .keys import stack_key
        nb = self.layout.nb
        P, bb, singles = self.pair_blocks(state, robust)
        K, R = bb.shape
        keys = (stack_key(0) + np.arange(self.layout.n_kf)).tolist()   # Symbol(c, k) = c << 56 | k
        gfg = gtsam.GaussianFactorGraph()
        unit = gtsam.noiseModel.Unit.Create(R)
        Pl, Pr = np.ascontiguousarray(P[:, :, :nb]), np.ascontiguousarray(P[:, :, nb:])
        for k in range(K):
            gfg.add(keys[k], Pl[k], keys[k + 1], Pr[k], bb[k], unit)
        for pair, rows, b in singles:
            u = gtsam.noiseModel.Unit.Create(b.shape[1])
            for i, p in enumerate(pair.tolist()):
                gfg.add(keys[p], rows[i, :, :nb], keys[p + 1], rows[i, :, nb:], b[i], u)
        if self.extra is not None:
            for ks, blocks, b in self.extra.linear_factors(state, lambda k: (keys[k], 0, nb)):
                _add_jacobian(gfg, ks, blocks, b)          # gtsam's b is already -r_w
        return gfg, keys

    def general_step(self, state: State, robust: bool = True):
        """One Gauss-Newton step by GTSAM: :meth:`linear_graph` eliminated by :meth:`_eliminate`. (Larger variables of several keyframes were measured
        slower: the flops grow with the clique width.) Returns (delta vector, {user key: its step})."""
        gfg, keys = self.linear_graph(state, robust)
        vv = self._eliminate(gfg, keys).optimize()
        delta = np.asarray(vv.vector(keys)).reshape(-1)
        user = {k: vv.at(k) for k in self.extra.user_dims} if self.extra is not None else {}
        return delta, user

    def _structure(self, grp: FactorGroup, keys):
        """Per-group constant scatter pattern: local column offsets relative to ``kf * nb``, and for
        the upper-triangle pairs their band rows. Every instance of a group has the same pattern and
        its own keyframe, so all target cells of one group are distinct (plain fancy-index adds)."""
        cache = getattr(grp, "_struct", None)
        if cache is not None and cache[0] == keys:
            return cache[1]
        L = self.layout
        offs = np.concatenate([off * L.nb + L.offset[b] + np.arange(L.dims[b]) for b, off in keys])
        I, J = np.meshgrid(np.arange(len(offs)), np.arange(len(offs)), indexing="ij")
        up = offs[I] <= offs[J]
        I, J = I[up], J[up]
        struct = (offs, I, J, offs[I] - offs[J], offs[J])      # band row = u + offs_i - offs_j
        grp._struct = (keys, struct)
        return struct

    def _scatter(self, grp, u, offs, I, Jc, drow, coloffs):
        """Cached flat target cells (band storage / gradient) and source columns of each pass."""
        key = (u, len(offs))
        cache = getattr(grp, "_cells", None)
        if cache is not None and cache[0] == key:
            return cache[1]
        L = self.layout
        nb, m = L.nb, len(offs)
        base = grp.kf[:, None] * nb
        out = []
        for hs, gs in ((coloffs < nb, offs < nb), (coloffs >= nb, offs >= nb)):
            hs, gs = np.flatnonzero(hs), np.flatnonzero(gs)
            out.append(((((u + drow[hs]) * L.n + coloffs[hs])[None, :] + base, I[hs] * m + Jc[hs]),
                        (base + offs[None, gs], gs)))
        grp._cells = (key, out)
        return out

    def normal_equations(self, state: State, robust: bool = True):
        """Banded upper storage ``ab`` ((u+1, n)) of J^T W J and the gradient J^T W r; the band
        width u is the widest column span of any factor (14 with all blocks)."""
        L = self.layout
        evaluated = []
        for grp in self.groups:
            r, H = grp.evaluate(state, True)
            keys = tuple(k for k in H if k[0] in L.offset)
            if keys:
                evaluated.append((grp, r, H, keys, self._structure(grp, keys)))
        u = max(int(st[0].max() - st[0].min()) for *_, st in evaluated)
        ab = np.zeros((u + 1, L.n))
        abf = ab.reshape(-1)
        g = np.zeros(L.n)
        for grp, r, H, keys, (offs, I, Jc, drow, coloffs) in evaluated:
            W = grp.sqrt_info
            Hc = np.concatenate([H[k] for k in keys], axis=2)
            wd = _diagonal(grp)
            if wd is not None:                       # diagonal whitening: scale rows
                rw = r * wd
                J = Hc * wd[:, :, None]
            else:
                rw = (W @ r[:, :, None])[:, :, 0]
                J = W @ Hc
            sw = np.sqrt(grp.robust_weights(np.linalg.norm(rw, axis=1), robust))
            J *= sw[:, None, None]
            m = len(offs)
            Jt = np.ascontiguousarray(J.transpose(0, 2, 1))   # contiguous: batched matmul ~5x faster
            Hl = (Jt @ J).reshape(len(J), m * m)
            gl = (Jt @ (rw * sw[:, None])[:, :, None])[:, :, 0]
            # two passes (columns in keyframe kf, then kf + 1): instance n's kf+1 cells coincide
            # with instance n+1's kf cells, but within one pass all cells are distinct
            for (hcells, hsel), (gcells, gsel) in self._scatter(grp, u, offs, I, Jc, drow, coloffs):
                abf[hcells] += Hl[:, hsel]
                g[gcells] += gl[:, gsel]
        return ab, g

    def separator(self) -> np.ndarray | None:
        """Keyframes the extra factors touch, when few enough for :meth:`separator_step` (their stacked
        columns <= ``SEPARATOR_MAX_COLS``), else None (then :meth:`general_step`)."""
        if self.extra is None or self.forced_general:
            return None
        kfs = np.unique([k for _, k in self.extra.own]).astype(np.int64)
        return kfs if len(kfs) * self.layout.nb <= SEPARATOR_MAX_COLS else None

    def separator_step(self, state: State, robust: bool, kfs: np.ndarray):
        """One Gauss-Newton step of the chain + the extra factors, with the chain's interior eliminated
        first: the keyframes ``kfs`` the extra factors touch form the separator S; the other keyframes
        I are a banded system (LAPACK dpbtrf on the band with S's rows and columns replaced by the
        identity, which decouples them exactly). Their elimination leaves the Schur complement
        H_S = M_SS - M_SI M_II^-1 M_IS on S, which enters a GaussianFactorGraph as one JacobianFactor
        (its Cholesky factor) on a separator variable holding S's columns, beside the extra factors
        (gtsam's linearisation, mapped onto it) and the user's variables; gtsam eliminates that graph
        (COLAMD), and the interior follows by back-substitution z_I = M_II^-1 (-g_I - M_IS z_S). The
        same step as :meth:`general_step` (tested to 1e-9 m), in ~|S| nb banded solves instead of a
        gtsam variable per keyframe. Returns (delta vector, {user key: step})."""
        import gtsam
        from scipy.linalg import cholesky, solve_triangular
        L = self.layout
        nb, n = L.nb, L.n
        ab, g = self.normal_equations(state, robust)
        u = ab.shape[0] - 1
        cS = (kfs[:, None] * nb + np.arange(nb)[None, :]).reshape(-1)
        m = len(cS)
        # right-hand sides (Fortran order for LAPACK): -g_I and M_IS (the band columns of S, S rows zeroed)
        rhs = np.zeros((n, m + 1), order="F")
        rhs[:, 0] = -g
        for j, c in enumerate(cS):
            rows = np.arange(max(0, c - u), min(n, c + u + 1))
            up = rows <= c                                   # upper storage: ab[u + r - c, c] for r <= c
            rhs[rows[up], j + 1] = ab[u + rows[up] - c, c]
            low = rows[~up]                                  # r > c: entry (c, r) in column r
            rhs[low, j + 1] = ab[u + c - low, low]
        MSS = rhs[cS, 1:].copy()
        rhs[cS] = 0.0
        MIS = rhs[:, 1:]
        # the band with S decoupled: zero S's rows and columns, unit diagonal
        a = np.array(ab, order="F")
        a[:, cS] = 0.0
        for d in range(1, u + 1):                            # entries (c, c + d) of row c live in column c + d
            cols = cS + d
            a[u - d, cols[cols < n]] = 0.0
        a[u, cS] = 1.0
        sol, _ = lapack.dpbtrs(_band_cholesky(a), rhs, lower=0)
        z0, Z = sol[:, 0], sol[:, 1:]
        HS = MSS - MIS.T @ Z
        rS = -g[cS] - MIS.T @ z0
        HS = 0.5 * (HS + HS.T)
        try:
            R = cholesky(HS, lower=False)
        except LinAlgError:                                  # S not determined by the chain alone
            return self.general_step(state, robust)
        sep = gtsam.Symbol("\x7e", 0).key()
        where = {int(k): i for i, k in enumerate(kfs.tolist())}
        gfg = gtsam.GaussianFactorGraph()
        gfg.add(sep, R, solve_triangular(R, rS, trans="T"), gtsam.noiseModel.Unit.Create(m))
        for ks, blocks, b in self.extra.linear_factors(state, lambda k: (sep, where[int(k)] * nb, m)):
            _add_jacobian(gfg, ks, blocks, b)
        vv = gfg.optimize(gtsam.Ordering.ColamdGaussianFactorGraph(gfg))
        zS = np.asarray(vv.at(sep))
        delta = z0 - Z @ zS
        delta[cS] = zS
        user = {k: vv.at(k) for k in self.extra.user_dims}
        return delta, user

    def step(self, state: State, robust: bool = True):
        """Gauss–Newton step: banded Cholesky (:func:`_band_cholesky`) on a pure chain; with extra factors on a
        few keyframes :meth:`separator_step`, else :meth:`general_step` (then (vector, {user key: step}))."""
        if self.general:
            kfs = self.separator()
            if kfs is not None:
                return self.separator_step(state, robust, kfs)
            return self.general_step(state, robust)
        ab, g = self.normal_equations(state, robust)
        x, _ = lapack.dpbtrs(_band_cholesky(ab), -g, lower=0)
        return x

    # -- solvers ------------------------------------------------------------------------------
    def solve(self, state: State, max_iters: int = 30, step_tol: float = 1e-9, cost_tol: float = 1e-14,
              robust: bool = True, info: SolveInfo | None = None, norms: dict | None = None) -> tuple[State, SolveInfo]:
        """Gauss–Newton (IRLS when robust kernels are present) with step halving. Converged when the
        largest update is below ``step_tol`` or the cost drops by less than ``cost_tol`` (relative);
        a step that no halving makes descend ends the loop **not** converged (``line_search_failed``).
        ``norms``: the residual norms at ``state`` when known; ``info.norms`` holds those of the result."""
        info = info or SolveInfo()
        t0 = time.perf_counter()
        norms = self.residual_norms(state) if norms is None else norms
        cost = self.cost(state, norms)
        info.costs.append(cost)
        info.converged = False
        for _ in range(max_iters):
            delta = self.step(state, robust)
            vec = delta[0] if isinstance(delta, tuple) else delta
            if not np.all(np.isfinite(vec)):
                raise FloatingPointError("smoother: non-finite Gauss-Newton step")
            info.iterations += 1
            user = delta[1].values() if isinstance(delta, tuple) else ()
            if max([np.abs(vec).max(initial=0.0)] + [np.abs(u).max(initial=0.0) for u in user]) < step_tol:
                info.converged = True                  # at the optimum to the step tolerance
                break
            alpha, accepted = 1.0, False
            for _h in range(8):
                cand = self.retract(state, _scaled(delta, alpha))
                cand_norms = self.residual_norms(cand)
                c = self.cost(cand, cand_norms)
                if c <= cost * (1 + 1e-12) + 1e-15:
                    accepted = True
                    break
                alpha *= 0.5
                info.halvings += 1
            if not accepted:
                info.line_search_failed = True
                break
            small_gain = cost - c <= cost_tol * cost
            state, cost, norms = cand, c, cand_norms
            info.costs.append(cost)
            if np.abs(alpha * vec).max(initial=0.0) < step_tol or small_gain:
                info.converged = True
                break
        info.time_s += time.perf_counter() - t0
        info.norms = norms
        return state, info

    def solve_gnc(self, state: State, factor: float = 2.0, inner_iters: int = 1,
                  max_outer: int = 60) -> tuple[State, SolveInfo]:
        """GNC with the Geman–McClure surrogate on the groups with ``gnc=True`` and on the extra factors
        with a robust noise model.

        c^2 is each factor's chi2 gate; mu starts at 2 max(e^2) / c^2 and shrinks by ``factor`` to 1
        (2: same accuracy as the customary 1.4 on the simulated drift drives, 2/3 of the iterations).
        Weights w = (mu c^2 / (e^2 + mu c^2))^2; the final weights are returned in the groups (and in
        ``extra.gnc_weights``)."""
        info = SolveInfo()
        t0 = time.perf_counter()
        gnc = [g for g in self.groups if g.gnc]
        ex = self.extra if self.extra is not None and self.extra.robust.any() else None
        for g in gnc:
            g.weights = np.ones(len(g))
        if ex is not None:
            ex.gnc_weights = np.ones(len(ex))
        state, info = self.solve(state, max_iters=2, info=info)

        def norms():                 # at the state the last solve returned (its own norms reused)
            return info.norms, (ex.whitened_norms(state) if ex is not None else None)
        nrm, enrm = norms()
        e2max = [2 * float(np.max(nrm[g.name] ** 2)) / g.chi2 for g in gnc]
        if ex is not None:
            e2max.append(float(np.max(2 * enrm[ex.robust] ** 2 / ex.chi2[ex.robust])))
        mu = max(max(e2max, default=1.0), 1.0)
        while True:
            for g in gnc:
                e2 = nrm[g.name] ** 2
                g.weights = (mu * g.chi2 / (e2 + mu * g.chi2)) ** 2
            if ex is not None:
                ex.gnc_weights = (mu * ex.chi2 / (enrm ** 2 + mu * ex.chi2)) ** 2
            state, info = self.solve(state, max_iters=inner_iters if mu > 1 else 20, info=info, norms=nrm)
            info.gnc_steps += 1
            nrm, enrm = norms()
            if mu <= 1.0 or info.gnc_steps >= max_outer:
                break
            mu = max(1.0, mu / factor)
        for g in gnc:  # weights at the solution
            e2 = nrm[g.name] ** 2
            g.weights = (g.chi2 / (e2 + g.chi2)) ** 2
        if ex is not None:
            ex.gnc_weights = (ex.chi2 / (enrm ** 2 + ex.chi2)) ** 2
        info.time_s = time.perf_counter() - t0
        return state, info

    # -- covariances --------------------------------------------------------------------------
    def marginal_blocks(self, state: State) -> np.ndarray:
        """(K+1, nb, nb) marginal covariances of each keyframe's free variables (layout order, the
        body-tangent space of the right perturbation), at ``state`` (robust weights included): from the
        block-tridiagonal information matrix of a pure chain, or with extra factors from GTSAM's
        ``Marginals`` of the whole linear system."""
        if self.general and self.extra is not None:
            return self._gtsam_marginals(state)
        L = self.layout
        ab, _ = self.normal_equations(state)
        u, nb, K1 = ab.shape[0] - 1, L.nb, L.n_kf
        # dense block-tridiagonal pieces from the banded storage

        def entry(i, j):  # i <= j (upper); zero outside the band
            inside = (j - i) <= u
            return np.where(inside, ab[np.where(inside, u + i - j, u), j], 0.0)

        D = np.empty((K1, nb, nb))
        Uo = np.empty((max(K1 - 1, 0), nb, nb))
        ii, jj = np.meshgrid(np.arange(nb), np.arange(nb), indexing="ij")
        for blk in range(K1):
            base = blk * nb
            a, b = np.minimum(ii, jj) + base, np.maximum(ii, jj) + base
            D[blk] = entry(a, b)
            if blk + 1 < K1:
                Uo[blk] = entry(ii + base, jj + base + nb)    # rows of block k, cols of k+1: i < j always
        # forward (T) and backward (S) Schur complements: Sigma_kk = (T_k + S_k - D_k)^-1
        T = np.empty_like(D)
        S = np.empty_like(D)
        T[0] = D[0]
        for k in range(1, K1):
            T[k] = D[k] - Uo[k - 1].T @ np.linalg.solve(T[k - 1], Uo[k - 1])
        S[-1] = D[-1]
        for k in range(K1 - 2, -1, -1):
            S[k] = D[k] - Uo[k] @ np.linalg.solve(S[k + 1], Uo[k].T)
        return np.linalg.inv(T + S - D)

    def _gtsam_marginals(self, state: State) -> np.ndarray:
        """Marginal covariances of the stacked keyframe variables by ``gtsam.Marginals`` (any structure)."""
        import gtsam
        gfg, keys = self.linear_graph(state)
        nb = self.layout.nb
        zero = gtsam.VectorValues()
        for k in keys:
            zero.insert(k, np.zeros(nb))
        for k, d in self.extra.user_dims.items():
            zero.insert(k, np.zeros(d))
        m = gtsam.Marginals(gfg, zero)
        return np.array([m.marginalCovariance(k) for k in keys])

