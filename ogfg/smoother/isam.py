"""Incremental smoothing of a drive with ``gtsam.ISAM2`` (QR), fed with factors linearised in numpy.

:func:`smooth_incremental` builds the batch smoother's model once (:func:`ogfg.smoother.model.
build_model`: every factor group of the whole drive) and feeds it to iSAM2, ``update_every``
keyframes per ``ISAM2.update``:

* **new variables**: the new keyframes, started at the preintegrated prediction from the current
  estimate (:func:`_predict`: OG motion with the current gyro bias, velocity from the accelerometer
  preintegration, biases held, slip 0);
* **new factors**: every instance of every group whose keyframes are now all present
  (:meth:`FactorGroup.subset`), linearised with the group's vectorised ``evaluate(state, True)`` at
  the current estimate, whitened with ``sqrt_info``, scaled by the square root of its robust weight
  (IRLS) and added as ``LinearContainerFactor(JacobianFactor, linearisation point)``. iSAM2 never
  calls Python (a ``CustomFactor`` inside iSAM2 gets a copy of the whole ``Values`` per call:
  ``../shared/notes/gtsam-python.md``). Groups without a pose block and without a robust kernel are
  linear in their variables: linearised once, stacked into one factor per keyframe, never touched
  again;
* **relinearisation of what moved**: a LinearContainerFactor keeps its Jacobian and robust weight,
  and iSAM2 cannot relinearise a factor linearised in Python (gtsam's Python API has no way to make
  its relinearisation call back into numpy without the ``Values`` copy), so ogfg does it: an instance
  whose stored linear model mispredicts its robust-weighted whitened residual at the current estimate
  by more than ``relin_tol`` standard deviations (its variables moved, or its robust weight changed)
  is replaced, ``update(new, Values(), removeFactorIndices)``. Online, every ``refresh_every``
  keyframes over the last ``refresh_window`` keyframes; at the end of the drive over the whole drive,
  pass after pass, until no instance is stale: neither its value (``final_tol`` sigma) nor its slope
  (its headings turned, or its sqrt robust weight changed, by more than ``final_theta_tol``
  since its linearisation: a stale Jacobian moves the fixed point even when the value still fits) -- only the stale ones are relinearised (no batch
  Gauss-Newton in disguise), and iSAM2's own incremental elimination does the rest. The fixed point is
  the batch optimum (``tests/test_isam.py``: <= 1e-6 m). Two things make the passes converge
  faster than plain IRLS (which moves by a constant ~0.3 of its previous move per pass): robust
  factors are linearised with their exact robust curvature where it is positive (:func:`_robustify`,
  Triggs et al.), and once two successive passes shrink by the same ratio the next pass starts from
  the Aitken extrapolation of the sequence (:func:`_extrapolated`); both leave the fixed point (zero
  robust gradient) unchanged. 1000 s drift drive, Cauchy: 20 passes / 11 s -> 13 passes / 5 s.

Variables: one gtsam vector per keyframe, ``x(k) = [x, y, theta, V, B, A, U, W]`` (the free blocks in
layout order, theta continuous): every factor has <= 2 keys and is *exactly* linear in its
variables, so factors linearised at different points (refreshed or not) combine consistently
whatever iSAM2's own linearisation point, and iSAM2's relinearisation is never needed (it is off).
Pose Jacobians are converted from the model's right perturbation, ``xi = [R(theta)^T dp, dtheta]``.
(These internal vector keys are not the public ``X/V/B/A/U(k)`` of :mod:`ogfg.smoother.keys`;
``result.values()`` gives the estimate on those.)

GNC is batch-only (it re-weights the whole graph per outer step): ``robust="gnc"`` runs Cauchy
here and ``result.report`` says so. ``fixed_lag_s`` switches to
``gtsam.IncrementalFixedLagSmoother`` on the same factors (see :func:`smooth_incremental`).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from functools import partial

import gtsam
import numpy as np

from factors import se2

from .. import progress
from ..arrays import run_starts, sorted_unique
from ..drive import Drive
from .bigstack import BIG_STACK_VARIABLES, run_with_big_stack
from ..og import BiasParams, OGResult, run_og
from .batch import SmootherResult, observability_report, result_outputs
from .model import Model, SmootherOptions, build_model
from .problem import FactorGroup, SolveInfo, State

CHARS = {"X": "x", "V": "v", "B": "b", "A": "a", "U": "u", "W": "w", "S": "s"}
_INDEX_BITS = 56                      # gtsam.Symbol: 8-bit character, 56-bit index
_INDEX_MASK = (1 << _INDEX_BITS) - 1
_AUX = ord("z") << _INDEX_BITS        # auxiliary keys of the >3-key construction; never enter iSAM2
_NO_RELIN_SKIP = 1 << 30              # relinearizeSkip that never triggers (only force_relinearize)


def key(char: str, k: int) -> int:
    """gtsam key ``Symbol(char, k)`` (``key('x', 5) == gtsam.symbol_shorthand.X(5)``)."""
    return (ord(char) << _INDEX_BITS) | int(k)


# ----------------------------------------------------------------------------- keys

class KeyMap:
    """One gtsam vector per keyframe k, key ``Symbol('x', k)``: [x, y, theta] (theta continuous, additive
    increments; Jacobians converted from the right perturbation, xi = [R(theta)^T dp, dtheta]) and the
    free vector blocks in layout order (V, B, A, U, W)."""

    def __init__(self, layout):
        vec = [b for b in layout.blocks if b != "X"]
        self.dims = layout.dims
        offs = np.cumsum([0, 3] + [layout.dims[b] for b in vec]).tolist()
        self.blocks, self.offs, self.dim = ["X"] + vec, offs[:-1], offs[-1]
        self.where = {b: o for b, o in zip(self.blocks, self.offs)}
        self.base = ord("x") << _INDEX_BITS
        self.n_kf = layout.n_kf

    def get(self, state: State, kf) -> np.ndarray:
        """(n, dim) values at keyframes ``kf``."""
        return np.concatenate([getattr(state, b)[kf].reshape(len(kf), self.dims[b]) for b in self.blocks], axis=1)

    def set(self, state: State, kf, vals: np.ndarray):
        for b, o in zip(self.blocks, self.offs):
            getattr(state, b)[kf] = vals[:, o] if b == "B" else vals[:, o:o + self.dims[b]]

    def values(self, state: State, kfs: np.ndarray) -> gtsam.Values:
        v = gtsam.Values()
        a = self.get(state, kfs)
        for i, k in enumerate(kfs.tolist()):
            v.insert(self.base | k, a[i])
        return v

    def fetch(self, est, state: State, k0: int, k1: int):
        """Keyframes [k0, k1) of ``state`` from ``est.calculateEstimateVector`` (one call per keyframe)."""
        if k1 > k0:
            self.set(state, np.arange(k0, k1),
                     np.array([est.calculateEstimateVector(self.base | k) for k in range(k0, k1)]))

    def from_values(self, values: gtsam.Values, base_state: State) -> State:
        """All keyframes from a full estimate (blocks that are not variables from ``base_state``)."""
        s = base_state.copy()
        n = len(s)
        self.set(s, np.arange(n), np.asarray(gtsam.utilities.extractVectors(values, "x"), float).reshape(n, -1))
        return s


# ----------------------------------------------------------------------------- factor bookkeeping

class _Group:
    """One factor group: the keyframe offsets it touches (<= 2: k and k+1), readiness, factor indices
    and the stored linear models of its instances."""

    def __init__(self, grp: FactorGroup, keymap: KeyMap, layout, state: State):
        self.g = grp
        _, H = grp.subset([0]).evaluate(state, True)
        hk = [k for k in H if k[0] in layout.offset]                # (block, offset), free blocks
        self.offsets = sorted({off for _, off in hk})               # keyframe offsets, in column order
        self.span = max(self.offsets, default=0)
        D = keymap.dim
        self.ncols = D * len(self.offsets)
        self.place = [(k, self.offsets.index(k[1]) * D + keymap.where[k[0]]) for k in hk]
        self.keymap = keymap
        self.ready = grp.kf + self.span                             # last keyframe it touches
        self.order = np.argsort(self.ready, kind="stable")
        self.ready_sorted = self.ready[self.order]
        self.refreshable = bool(hk) and (any(b == "X" for b, _ in hk) or grp.robust is not None)
        n = len(grp)
        # the keyframe pair (k, k+1) it is stacked into: the one that ends on its last keyframe, so that it
        # enters iSAM2 with that keyframe (an instance on keyframe 0 alone: pair 0)
        self.pair = np.clip(grp.kf + self.span - 1, 0, keymap.n_kf - 2)
        if self.refreshable:                                         # linear model per instance
            self.J = np.zeros((n, grp.dim, self.ncols))
            self.b = np.zeros((n, grp.dim))
            self.lin = np.zeros((n, self.ncols))                     # linearisation points
            self.sw = np.ones(n)                                     # sqrt robust weights there
        elif hk:                                                     # linear: one linearisation at ``state``
            self.J, self.b = self.linearise(np.arange(n), state)

    def __bool__(self):
        return bool(self.offsets)

    def ready_between(self, k0: int, k1: int) -> np.ndarray:
        """Instances whose last keyframe lies in [k0, k1)."""
        a, b = np.searchsorted(self.ready_sorted, [k0, k1])
        return self.order[a:b]

    def point(self, sel, state: State) -> np.ndarray:
        """(n, ncols) the instances' variables at ``state`` (keyframe vectors side by side)."""
        kf = self.g.kf[sel]
        return np.concatenate([self.keymap.get(state, kf + off) for off in self.offsets], axis=1)

    def linearise(self, sel, state: State):
        """Robust-weighted whitened Jacobian (n, m, ncols) on the keyframe vectors and b = -r_w (n, m)."""
        sub = self.g.subset(sel)
        r, H = sub.evaluate(state, True)
        W = sub.sqrt_info
        rw = (W @ r[:, :, None])[:, :, 0]
        J = np.zeros((len(sel), self.g.dim, self.ncols))
        kf = sub.kf
        for k, c in self.place:
            h = W @ H[k]
            if k[0] == "X":                  # right perturbation -> [x, y, theta] increments
                th = state.X[kf + k[1], 2]
                cth, sth = np.cos(th), np.sin(th)
                hx = h[:, :, 0] * cth[:, None] - h[:, :, 1] * sth[:, None]
                hy = h[:, :, 0] * sth[:, None] + h[:, :, 1] * cth[:, None]
                h = np.stack([hx, hy, h[:, :, 2]], axis=2)
            J[:, :, c:c + h.shape[2]] += h
        if sub.robust is not None:
            sw, alpha, scale = _robustify(sub, rw)
            rhat = rw / np.maximum(np.linalg.norm(rw, axis=1), 1e-300)[:, None]
            J = sw[:, None, None] * (J - alpha[:, None, None] * rhat[:, :, None] * np.einsum("ni,nij->nj", rhat, J)[:, None, :])
            rw = rw * scale[:, None]
            if self.refreshable:
                self.sw[sel] = sw
        return J, -rw

    def staleness(self, sel, state: State, slopes: bool):
        """(model error, slope change) of the instances ``sel`` at ``state``, each (n,).

        Model error: |r_w(state) - (J (x - x_lin) - b)| [sigma], how far the stored linear models
        mispredict the robustified whitened residual at ``state`` (a changed robust weight counts).
        Slope change (``slopes``, else zeros): the larger of the headings' turn |theta - theta_lin|
        [rad] (in this chart a factor's Jacobian depends on the headings: rotations; the heading
        column also on the keyframes' relative position, which moves far less) and the change of the sqrt robust weight (<= 1) since linearisation -- the slope of a robust
        factor (sqrt(w) J) goes stale with it even where its weighted residual saturates; absolute, not
        relative: an outlier's tiny weight creeps for many IRLS passes without moving anything (a
        wheel on ice: 50 passes of 1e-8 relative changes, positions still within 3e-7 m)."""
        if len(sel) == 0:
            return np.zeros(0), np.zeros(0)
        pt = self.point(sel, state)
        pred = np.einsum("nij,nj->ni", self.J[sel], pt - self.lin[sel]) - self.b[sel]
        sub = self.g.subset(sel)
        rw = np.einsum("nij,nj->ni", sub.sqrt_info, sub.evaluate(state, False))
        slope = np.zeros(len(sel))
        if sub.robust is not None:
            sw, _, scale = _robustify(sub, rw)
            rw = rw * scale[:, None]
            if slopes:
                slope = np.abs(sw - self.sw[sel])
        if slopes and "X" in self.keymap.where:
            D, o = self.keymap.dim, self.keymap.where["X"] + 2
            cols = [i * D + o for i in range(len(self.offsets))]
            slope = np.maximum(slope, np.abs(pt[:, cols] - self.lin[sel][:, cols]).max(axis=1))
        return np.linalg.norm(rw - pred, axis=1), slope


def _robustify(sub: FactorGroup, rw: np.ndarray):
    """Robustified residual of a robust group (Triggs et al., Bundle adjustment -- a modern synthesis,
    sec. 4.3): with w the kernel's weight at e = |r_w| and c = 1 + e w'(e) / w(e) the relative exact
    curvature of the robust cost along r_w (Cauchy: 2w - 1), the rows sqrt(w) (I - alpha r^ r^T) J and
    residual sqrt(w) / (1 - alpha) r_w with alpha = 1 - sqrt(c) have J^T r = the exact robust gradient
    and J^T J = its exact Gauss-Newton Hessian; where c < 1/4 (beyond ~0.9 k for Cauchy) alpha = 0,
    plain IRLS. The fixed point is the same as IRLS's (the gradient is exact either way); the passes
    to it converge faster (inliers at 1-3 sigma no longer drag the weights along linearly).
    Returns (sqrt(w), alpha, residual scale sqrt(w) / (1 - alpha)), each (n,)."""
    e = np.linalg.norm(rw, axis=1)
    w = sub.robust_weights(e)
    h = 1e-4
    dw = sub.robust_weights(e * (1 + h)) - sub.robust_weights(e * (1 - h))
    c = 1.0 + dw / (2 * h * np.maximum(w, 1e-300))
    alpha = np.where((c >= 0.25) & (e > 0), 1.0 - np.sqrt(np.clip(c, 0.25, 1.0)), 0.0)
    sw = np.sqrt(w)
    return sw, alpha, sw / (1.0 - alpha)


_UNIT = {}


def _unit(m):
    if m not in _UNIT:
        _UNIT[m] = gtsam.noiseModel.Unit.Create(m)
    return _UNIT[m]


def _pair_rows(gs, sel, J, b, keymap: KeyMap):
    """The instances' rows on their pair's two keyframe vectors: (pair (n,), JJ (n, m, 2D), b)."""
    D = keymap.dim
    n, m, _ = J.shape
    pair = gs.pair[sel]
    JJ = np.zeros((n, m, 2 * D))
    shift = gs.g.kf[sel] - pair                      # 1 for an instance on its pair's second keyframe alone
    for i, off in enumerate(gs.offsets):
        for sh in sorted_unique(shift):
            rows = shift == sh
            c = (off + sh) * D
            JJ[rows, :, c:c + D] = J[rows, :, i * D:(i + 1) * D]
    return pair, JJ, b


def _stack_by_pair(parts, keymap: KeyMap):
    """[(pair (n,), JJ (n, m, 2D), b (n, m))] -> (GaussianFactorGraph with one JacobianFactor per pair on
    (Z_k, Z_k+1), the pairs in graph order, keyframes touched)."""
    D = keymap.dim
    P = np.concatenate([np.repeat(p, JJ.shape[1]) for p, JJ, _ in parts])
    J = np.concatenate([JJ.reshape(-1, 2 * D) for _, JJ, _ in parts])
    b = np.concatenate([bb.reshape(-1) for *_, bb in parts])
    order = np.argsort(P, kind="stable")
    P, J, b = P[order], J[order], b[order]
    up, starts = run_starts(P)
    ends = np.append(starts[1:], len(P))
    base = keymap.base
    gfg = gtsam.GaussianFactorGraph()
    for k, a, e in zip(up.tolist(), starts.tolist(), ends.tolist()):
        gfg.add(base | k, J[a:e, :D], base | (k + 1), J[a:e, D:], b[a:e], _unit(e - a))
    return gfg, up, sorted_unique(np.concatenate([up, up + 1]))


def _build(pairs, linear_items, groups, state: State, keymap: KeyMap, init: State):
    """-> (NonlinearFactorGraph of LinearContainerFactors, the pairs of its first factors in order).
    Every refreshable instance of the keyframe ``pairs`` is linearised at ``state`` (and its linear
    model stored for the staleness checks) and stacked into one factor per pair; the linear
    ``linear_items`` [(group, instances)] come precomputed at ``init`` (their LinearContainerFactor
    is the same function whatever the linearisation point) and are never removed."""
    nl = gtsam.NonlinearFactorGraph()
    owners = np.zeros(0, np.int64)
    if len(pairs):
        parts = []
        wanted = np.zeros(keymap.n_kf, bool)
        wanted[pairs] = True
        for gs in groups:
            if not gs.refreshable:
                continue
            sel = np.flatnonzero(wanted[gs.pair])
            if len(sel) == 0:
                continue
            J, b = gs.linearise(sel, state)
            gs.J[sel], gs.b[sel] = J, b
            gs.lin[sel] = gs.point(sel, state)
            parts.append(_pair_rows(gs, sel, J, b, keymap))
        if parts:
            gfg, owners, kfs = _stack_by_pair(parts, keymap)
            nl.push_back(gtsam.LinearContainerFactor.ConvertLinearGraph(gfg, keymap.values(state, kfs)))
    at_init = [(gs, sel, gs.J[sel], gs.b[sel]) for gs, sel in linear_items if len(sel)]
    if at_init:
        gfg, kfs = _stacked_graph(at_init, keymap)
        nl.push_back(gtsam.LinearContainerFactor.ConvertLinearGraph(gfg, keymap.values(init, kfs)))
    return nl, owners


def _stacked_graph(entries, keymap: KeyMap):
    """Linear instances stacked into one JacobianFactor per keyframe (on Z_k, Z_k+1, or Z_k alone):
    fewer, larger factors make iSAM2's re-eliminations cheaper. They are never removed."""
    D = keymap.dim
    rows_J, rows_b, rows_k = [], [], []
    for gs, sel, J, b in entries:
        n, m, _ = J.shape
        JJ = np.zeros((n, m, 2 * D))
        for i, off in enumerate(gs.offsets):
            JJ[:, :, off * D:(off + 1) * D] = J[:, :, i * D:(i + 1) * D]
        rows_J.append(JJ.reshape(n * m, 2 * D))
        rows_b.append(b.reshape(n * m))
        rows_k.append(np.repeat(gs.g.kf[sel], m))
    J, b, k = np.concatenate(rows_J), np.concatenate(rows_b), np.concatenate(rows_k)
    order = np.argsort(k, kind="stable")
    J, b, k = J[order], b[order], k[order]
    uk, starts = run_starts(k)
    ends = np.append(starts[1:], len(k))
    two = np.logical_or.reduceat(np.any(J[:, D:] != 0.0, axis=1), starts)
    base = keymap.base
    gfg = gtsam.GaussianFactorGraph()
    for kk, a, e, t in zip(uk.tolist(), starts.tolist(), ends.tolist(), two.tolist()):
        if t:
            gfg.add(base | kk, J[a:e, :D], base | (kk + 1), J[a:e, D:], b[a:e], _unit(e - a))
        else:
            gfg.add(base | kk, J[a:e, :D], b[a:e], _unit(e - a))
    return gfg, sorted_unique(np.concatenate([uk, uk[two] + 1]))


def _predict(model: Model, s: State, i0: int, i1: int):
    """Fill keyframes i0+1..i1 of ``s`` from keyframe i0: the preintegrated wheel+gyro motion with
    keyframe i0's bias (slip 0), the velocity from the accelerometer preintegration (constant world
    velocity for the motion prior), biases held. With only wheel+gyro factors this is OG."""
    if i1 <= i0:
        return
    L = model.problem.layout
    pre = model.pre
    idx = np.arange(i0, i1)
    if "B" in L.offset:
        s.B[i0 + 1:i1 + 1] = s.B[i0]
    if "A" in L.offset:
        s.A[i0 + 1:i1 + 1] = s.A[i0]
    if "U" in L.offset:
        s.U[i0 + 1:i1 + 1] = 0.0
    if "W" in L.offset:
        s.W[i0 + 1:i1 + 1] = 0.0
    phi = pre.J_b[idx] * (s.B[idx] - pre.b_ref[idx])[:, None]
    C = se2.compose(pre.dT[idx], se2.exp(phi))
    T_gw = np.broadcast_to(model.T_gw, C.shape)
    rel = se2.compose(se2.compose(T_gw, C), se2.inverse(T_gw))     # state-frame motion, zero wheel residual
    X = se2.accumulate(rel, s.X[i0])
    X[:, 2] = s.X[i0, 2] + np.concatenate([[0.0], np.cumsum(rel[:, 2])])    # continuous heading
    s.X[i0:i1 + 1] = X
    if "V" in L.offset and model.accel is not None:
        acc = model.accel
        dv = acc.dv[idx] + acc.Jv_b[idx] * (s.B[idx] - acc.b_ref[idx])[:, None] \
            + np.einsum("kij,kj->ki", acc.Jv_a[idx], s.A[idx] - acc.a_ref[idx])
        th = s.X[i0:i1 + 1, 2]
        w = se2.rotate(th[0], s.V[i0]) + np.concatenate([np.zeros((1, 2)), np.cumsum(se2.rotate(th[:-1], dv), axis=0)])
        s.V[i0:i1 + 1] = se2.rotate(-th, w)                          # R_j V_j = R_i V_i + R_i dv


@dataclass
class IncrementalInfo(SolveInfo):
    """What :func:`smooth_incremental` did. ``iterations``: final passes run."""
    updates: int = 0
    update_times_s: np.ndarray = field(default_factory=lambda: np.zeros(0))      # wall time per update
    update_keyframes: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # keyframes after it
    factors_added: int = 0                                       # pair factors + stacked linear factors
    factors_refreshed: int = 0                                   # online pair relinearisations
    final_refreshed: list = field(default_factory=list)          # pairs relinearised per final pass
    final_change_m: list = field(default_factory=list)           # max position change per pass [m]
    extrapolations: int = 0                                      # final passes started from an Aitken step
    online_state: State | None = None                            # estimate after the last online update
    robust: str = ""                                             # kernel used ('gnc' -> 'cauchy')
    fixed_lag_s: float | None = None


def default_isam_params(wildfire: float = 1e-2) -> gtsam.ISAM2Params:
    """QR factorisation (Cholesky throws on long odometry chains, GTSAM notes P6); iSAM2's own
    relinearisation off (the factors are exactly linear in the keyframe vectors; ogfg relinearises
    what moved itself, module docstring)."""
    p = gtsam.ISAM2Params()
    p.setFactorization("QR")
    p.relinearizeSkip = _NO_RELIN_SKIP
    p.setOptimizationParams(gtsam.ISAM2GaussNewtonParams(wildfire))
    return p


# ----------------------------------------------------------------------------- the smoother

def _stale(groups, pair_fidx, est, lo: int, hi: int, tol: float, theta_tol: float = np.inf) -> np.ndarray:
    """Pairs in [lo, hi) with a factor in iSAM2 holding a refreshable instance whose linear model is off
    by more than ``tol`` sigma at ``est`` (value) or whose slope is stale: its headings turned by more
    than ``theta_tol`` rad, or its sqrt robust weight changed by more than that, since its
    linearisation."""
    out = []
    for gs in groups:
        if not gs.refreshable:
            continue
        a, b = np.searchsorted(gs.pair, [lo, hi])
        cand = np.arange(a, b)
        cand = cand[pair_fidx[gs.pair[cand]] >= 0]
        err, slope = gs.staleness(cand, est, np.isfinite(theta_tol))
        stale = (err > tol) | (slope > theta_tol)
        out.append(gs.pair[cand[stale]])
    return sorted_unique(np.concatenate(out)) if out else np.zeros(0, np.int64)


def _extrapolated(keymap: KeyMap, old: State, new: State, ratios: list) -> State:
    """Aitken extrapolation of the final passes: IRLS with a robust kernel converges linearly (each
    pass moves the estimate by a constant fraction r ~ 0.3 of the previous move, along one
    direction), so once two successive ratios agree the fixed point lies near
    new + r / (1 - r) (new - old). Returns ``new`` itself unless that holds; the passes then go on
    from the extrapolated point (its factors relinearised there) and end only where iSAM2's own
    solution has nothing stale."""
    if len(ratios) < 2:
        return new
    r0, r1 = ratios[-2], ratios[-1]
    if not (0.05 < r1 < 0.8 and abs(r1 - r0) <= 0.25 * r1):
        return new
    out = new.copy()
    n = np.arange(len(new))
    a, b = keymap.get(old, n), keymap.get(new, n)
    keymap.set(out, n, b + r1 / (1.0 - r1) * (b - a))
    return out


def _run(model: Model, keymap: KeyMap, params, robust: str, update_every: int, refresh_window: int,
         relin_tol: float, refresh_every: int, fixed_lag_s, final_passes: int, final_tol: float,
         final_theta_tol: float):
    """The iSAM2 part of :func:`smooth_incremental` -> (state, info, refresh window used, timings)."""
    timings = {}
    prob, L = model.problem, model.problem.layout
    n_kf = L.n_kf

    t_kf = (model.stamps - model.stamps[0]) * 1e-9
    if fixed_lag_s is not None:
        smoother = gtsam.IncrementalFixedLagSmoother(float(fixed_lag_s), params)
        period = float(np.median(np.diff(t_kf))) if n_kf > 1 else 1.0
        # relinearise only keyframes that are certainly still in the smoother
        refresh_window = min(refresh_window, max(int(fixed_lag_s / max(period, 1e-9)) - 2, 0))
    else:
        smoother = gtsam.ISAM2(params)

    est = model.init.copy()
    gnc = [g.name for g in prob.groups if g.gnc]
    if gnc:
        raise ValueError(f"smooth_incremental: factor groups {gnc} use GNC, which is batch-only")
    groups = [gs for gs in (_Group(g, keymap, L, est) for g in prob.groups) if gs]
    info = IncrementalInfo(robust=robust, fixed_lag_s=fixed_lag_s)
    base = keymap.base

    pair_fidx = np.full(max(n_kf - 1, 0), -1, np.int64)      # iSAM2 factor of each keyframe pair
    linear = [gs for gs in groups if not gs.refreshable]

    def run_update(pairs, linear_items, new_kf):
        pairs = np.asarray(pairs, np.int64)
        remove = pair_fidx[pairs][pair_fidx[pairs] >= 0].tolist()
        nl, owners = _build(pairs, linear_items, groups, est, keymap, model.init)
        theta = keymap.values(est, new_kf) if len(new_kf) else gtsam.Values()
        if fixed_lag_s is None:
            res = smoother.update(nl, theta, remove)
        else:
            stamps = {base | k: float(t_kf[k]) for k in new_kf.tolist()}
            smoother.update(nl, theta, stamps, remove)
            res = smoother.getISAM2Result()
        new_idx = np.asarray(res.getNewFactorsIndices(), np.int64)
        pair_fidx[owners] = new_idx[:len(owners)]
        return len(remove)

    # -- online: keyframes in batches of update_every ---------------------------------------------------
    lagged = model.init.copy() if fixed_lag_s is not None else None
    n_gone = 0                                     # fixed lag: keyframes [0, n_gone) marginalised
    times, kf_after = [], []
    t_online = time.perf_counter()
    n_in = last_check = 0
    bar = progress.Bar(n_kf, "iSAM2 keyframes")
    while n_in < n_kf:
        tu = time.perf_counter()
        n_new = min(n_in + update_every if n_in else 1 + update_every, n_kf)
        check = n_in > 0 and refresh_window > 0 and n_in - last_check >= refresh_every
        if n_in:
            lo = max(0, n_in - refresh_window - 1, n_gone) if check else n_in - 1
            keymap.fetch(smoother, est, lo, n_in)
            if lagged is not None:               # keyframes this update will marginalise: keep their estimate
                gone = min(int(np.searchsorted(t_kf, t_kf[n_new - 1] - fixed_lag_s, side="left")), n_in)
                if gone > n_gone:
                    keymap.fetch(smoother, lagged, n_gone, gone)
                    n_gone = gone
            _predict(model, est, n_in - 1, n_new - 1)
        new_pairs = np.arange(max(n_in - 1, 0), n_new - 1)        # pairs whose second keyframe is new
        lin_items = [(gs, gs.ready_between(n_in, n_new)) for gs in linear]
        info.factors_added += len(new_pairs) + sum(len(sel) for _, sel in lin_items)
        stale = np.zeros(0, np.int64)
        if check:
            last_check = n_in
            stale = _stale(groups, pair_fidx, est, max(0, n_in - refresh_window, n_gone), n_in, relin_tol)
        info.factors_refreshed += run_update(sorted_unique(np.concatenate([new_pairs, stale])), lin_items, np.arange(n_in, n_new))
        n_in = n_new
        times.append(time.perf_counter() - tu)
        bar.update(n_in)
        kf_after.append(n_in)
    timings["online_s"] = time.perf_counter() - t_online
    info.updates = len(times)
    info.update_times_s = np.asarray(times)
    info.update_keyframes = np.asarray(kf_after)

    # -- the end of the drive: relinearise what is still stale, over the whole drive -------------------
    t = time.perf_counter()
    if fixed_lag_s is None:
        est = keymap.from_values(smoother.calculateBestEstimate(), model.init)
        info.online_state = est.copy()
        info.converged = False
        solved = est            # iSAM2's own estimate (est differs from it after an extrapolation)
        ratios = []             # change of pass n / change of pass n-1, regular passes in a row
        for _ in range(final_passes):
            stale = _stale(groups, pair_fidx, est, 0, n_kf, final_tol, final_theta_tol)
            if not len(stale) and est is not solved:     # nothing stale at an extrapolated point: check the
                est = solved                             # solution of the linear system itself
                stale = _stale(groups, pair_fidx, est, 0, n_kf, final_tol, final_theta_tol)
            info.final_refreshed.append(len(stale))
            if not len(stale):
                info.converged = True
                break
            run_update(stale, [], np.zeros(0, np.int64))
            info.iterations += 1
            new = keymap.from_values(smoother.calculateBestEstimate(), model.init)
            change = float(np.abs(new.X[:, :2] - est.X[:, :2]).max(initial=0.0))
            regular = est is solved
            if regular and info.final_change_m and info.final_change_m[-1] > 0:
                ratios.append(change / info.final_change_m[-1])
            else:
                ratios = []
            info.final_change_m.append(change)
            solved = new
            est = _extrapolated(keymap, est, new, ratios) if regular else new
            info.extrapolations += est is not solved
    else:
        keymap.fetch(smoother, lagged, n_gone, n_kf)
        info.online_state = lagged.copy()
        est = lagged
        info.converged = True
    est.X[:, 2] = se2.wrap(est.X[:, 2])
    if info.online_state is not None:
        info.online_state.X[:, 2] = se2.wrap(info.online_state.X[:, 2])
    timings["final_s"] = time.perf_counter() - t
    info.time_s = timings["online_s"] + timings["final_s"]
    if times:
        q = max(len(times) // 10, 1)
        timings["per_update_ms_first10"] = 1e3 * float(np.mean(times[:q]))
        timings["per_update_ms_last10"] = 1e3 * float(np.mean(times[-q:]))
    return est, info, refresh_window, timings


def smooth_incremental(drive: Drive, options: SmootherOptions | None = None, og: OGResult | None = None,
                       update_every: int = 10, refresh_window: int = 500, relin_tol: float = 0.05,
                       refresh_every: int = 50, fixed_lag_s: float | None = None, final_passes: int = 50,
                       final_tol: float = 1e-4, final_theta_tol: float = 1e-9,
                       bias_params: BiasParams | None = None, covariances: bool = True,
                       isam_params: gtsam.ISAM2Params | None = None) -> SmootherResult:
    """Smooth a drive incrementally with iSAM2; returns a :class:`SmootherResult` like :func:`smooth`.

    ``update_every``: keyframes per iSAM2 update (10 at 10 Hz keyframes: one update per second of
    drive). Online relinearisation: every ``refresh_every`` keyframes, instances of the last
    ``refresh_window`` keyframes whose linear model is off by more than ``relin_tol`` [sigma] are
    relinearised (defaults at 10 Hz keyframes: the last 50 s, every 5 s; measured on the 1000 s drift
    drive with Cauchy, the online estimate then ends 0.02 m from the final one instead of 2.2 m with
    10 s every 3 s, the final passes take 3.2 s instead of 4.5 s, updates at most 16 ms instead of 11). At the end: at most ``final_passes`` passes relinearise the instances of the whole
    drive whose model is off by more than ``final_tol`` [sigma] or whose headings turned by more than
    ``final_theta_tol`` [rad] since their linearisation, until none is (``info.converged``; 0 passes:
    the online estimate). The heading tolerance sets how close the end gets to the batch optimum: a
    slope stale by 1e-8 rad moved the end 1.5e-6 m over a 1000 s drive, 1e-9 rad 3e-7 m
    (``experiments/bench_graph.py``). ``isam_params``: default :func:`default_isam_params` (QR).

    ``fixed_lag_s``: run ``gtsam.IncrementalFixedLagSmoother`` with this lag [s] instead (bounded
    cost per update, for online use). The returned state then holds, per keyframe, its **fixed-lag
    estimate**: the value it had just before it left the lag window, i.e. smoothed with
    ``fixed_lag_s`` seconds of later data (the keyframes of the last ``fixed_lag_s`` seconds: the
    final estimate). Neighbouring keyframes come from different updates, so the residuals at those
    seams are not a joint estimate's. No final passes (old keyframes are marginalised).

    ``result.info`` is an :class:`IncrementalInfo` (wall time of each update, relinearisation counts,
    the online estimate before the final passes); ``result.timings`` [s]: og_s, build_s, online_s,
    final_s, covariance_s, dense_s, total_s, and per_update_ms_first10 / per_update_ms_last10 (mean
    wall time of an update in the first / last 10 % of the drive, ms). Covariances are the batch
    marginals (:meth:`Problem.marginal_blocks`) at the returned state.
    """
    t_start = time.perf_counter()
    timings = {}
    opt = options or SmootherOptions()
    notes = []
    for name in ("robust", "gnss_robust"):          # every kernel option that may name GNC
        if getattr(opt, name, None) == "gnc":
            opt = replace(opt, **{name: "cauchy"})
            notes.append(f"incremental smoother: GNC is batch-only; {name}='gnc' was replaced by the Cauchy "
                         "kernel (IRLS through the relinearisations)")
    if update_every < 1:
        raise ValueError(f"smooth_incremental: update_every must be >= 1, got {update_every}")
    og = og or run_og(drive, bias_params)
    timings["og_s"] = time.perf_counter() - t_start
    t = time.perf_counter()
    model = build_model(drive, og.steps, opt)
    model.og = og
    timings["build_s"] = time.perf_counter() - t
    prob, L = model.problem, model.problem.layout
    n_kf = L.n_kf
    keymap = KeyMap(L)
    if fixed_lag_s is not None and fixed_lag_s <= 0:
        raise ValueError(f"smooth_incremental: fixed_lag_s must be > 0, got {fixed_lag_s}")
    if isam_params is None:        # a fixed lag bounds the back-substitution: afford the exact one
        isam_params = default_isam_params(wildfire=0.0 if fixed_lag_s is not None else 1e-2)
    run = partial(_run, model, keymap, isam_params, opt.robust, update_every, refresh_window,
                  relin_tol, refresh_every, fixed_lag_s, final_passes, final_tol, final_theta_tol)
    # some gtsam paths recurse per variable and overflow the default 8 MB stack near 1e5 variables
    big = n_kf > BIG_STACK_VARIABLES
    est, info, refresh_window, tm = run_with_big_stack(run) if big else run()
    timings.update(tm)

    # -- outputs like the batch smoother ------------------------------------------------------------
    info.costs.append(prob.cost(est))
    weights, cov, traj = result_outputs(model, est, covariances, timings)
    traj.meta["estimator"] = "smoother-isam2" if fixed_lag_s is None else "smoother-fixed-lag"
    timings["total_s"] = time.perf_counter() - t_start
    report = observability_report(model) + notes
    if fixed_lag_s is None:
        report.append(f"incremental: iSAM2 (QR), {info.updates} updates of {update_every} keyframes, "
                      f"{info.factors_refreshed} online relinearisations (window {refresh_window} keyframes, "
                      f"tol {relin_tol:g} sigma), {info.iterations} final passes ({sum(info.final_refreshed)} "
                      f"relinearisations, tol {final_tol:g} sigma)"
                      + ("" if info.converged else " (NOT converged: raise final_passes)"))
    else:
        report.append(f"fixed-lag: IncrementalFixedLagSmoother (QR, lag {fixed_lag_s:g} s), {info.updates} updates "
                      f"of {update_every} keyframes; each keyframe holds its estimate when it left the lag window")
    return SmootherResult(model, est, info, traj, og, weights, cov, report, timings)
