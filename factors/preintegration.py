"""Wheel-encoder + yaw-gyro preintegration on SE(2), vectorised over all steps of all keyframes.

Raw step k (on OG's merged time line) with per-step bias linearisation point ``b_lin_k``::

    xi_k(b) = [d_k, l_k, dtheta_raw_k - b_k dt_k]      (d [m], dtheta_raw [rad], dt [s], b [rad/s])
    E_k     = se2.exp(xi_k)                             (the paper's arc model, == gtsam.Pose2.Expmap)

``l_k`` [m] is an optional known sideways displacement of the wheel (0 by default: the paper's
model; the cornering compliance's ``C u omega d``, ``ogfg.og.OdometrySteps.lateral``). It is an
input evaluated at the linearisation bias: its own dependence on the bias and the slip
(``C u`` per rad/s: ~5e-2 m/s per rad/s at 10 m/s) is left out of ``J_b`` / ``J_slip``.

Keyframe interval i holds the steps ``kf_index[i] <= k < kf_index[i+1]``; its preintegrated
measurement is the product ``dT_i = E_s * ... * E_{e-1}``, computed with the same cumulative sums as
:func:`factors.se2.accumulate` restarted at every interval (padded per-interval cumulative sums, not
differences of one global sum, so long drives lose no precision; equal to ``se2.accumulate_exp`` of
the interval's steps to ~1e-15).

Right perturbations (``X <- X Exp(delta)``, gtsam convention). Perturbing step k,
``Exp(xi_k + n_k) = E_k Exp(Jr(xi_k) n_k)``, moves the interval end by
``dT <- dT Exp(Ad(R_k^-1) Jr_k n_k)`` with ``R_k = E_{k+1} ... E_{e-1}`` the steps *after* k, i.e.
``R_k^-1 = dT^-1 C_k`` with the cumulative product ``C_k = E_s ... E_k`` **including** E_k. So

    A_k   = Ad(dT^-1 C_k) Jr(xi_k)
    Sigma = sum_k A_k Q_k A_k^T,    Q_k = diag(var_d_k, var_lat_k, sigma_gyro^2 dt_k)
    J_b   = sum_k A_k [0, 0, -dt_k]^T       so that  dT(b_lin + db) ~= dT(b_lin) Exp(J_b db)
    J_slip = sum_k A_k [[-dt_k, 0], [0, dt_k], [0, 0]]   for a constant wheel slip velocity
            u = (u_long, u_lat) [m/s] over the interval: the wheel's true step is
            [d_k - u_long dt_k, u_lat dt_k, dtheta_k], so dT(u) ~= dT Exp(J_slip u)

(``db`` is a constant offset added to every step's ``b_lin`` of the interval; checked against finite
differences and Monte Carlo in ``tests/test_preintegration.py``).

Noise model — **independent of the sample rate** (the merged time line has one step per encoder
*and* per gyro sample; steps interpolated between encoder samples are not independent measurements,
so no term may grow with the number of steps)::

    var_d_k   = sigma_dist^2 |d_k|          forward: a random walk in distance, density [m^2 / m]
    var_lat_k = sigma_lat^2  |d_k|          lateral (non-holonomic violation), density [m^2 / m]
    var_th_k  = sigma_gyro^2 dt_k           gyro white noise, density [rad^2/s^2/Hz]
    + sigma_quant^2 (forward and lateral) on the first and the last step of every interval

The last term is the encoder quantisation: the count error at a stamp telescopes through all the
steps between two stamps, so only the interval's two ends carry it (uniform over one count:
``sigma_quant = m_per_count / sqrt(12)``; applied isotropically, which also gives a standstill
interval a small lateral variance). Neighbouring intervals share an end, so their quantisation errors
are correlated (ignored: factors are independent), and the trapezoid correlates neighbouring gyro
steps (ignored); both are small at 0.1 s keyframes.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from . import se2

_CHUNK_STEPS = 1 << 18   # steps per vectorised batch (bounds the memory of the (n, 3, 3) temporaries)


@dataclass(frozen=True)
class StepNoise:
    """Wheel + gyro noise of the preintegration (see module docstring for the model and units)."""
    sigma_dist: float = 1e-3       # m/sqrt(m): forward distance noise density (slip-free tyre jitter)
    sigma_lat: float = 3e-4        # m/sqrt(m): lateral noise density
    sigma_quant: float = 1.5e-4    # m: encoder quantisation at each interval end (m_per_count / sqrt(12))
    sigma_gyro: float = 1e-4       # rad/s/sqrt(Hz): gyro white-noise density

    def variances(self, d, dt, kf_index=None):
        """Per-step diagonal of Q, shape (N, 3): [var_d m^2, var_lat m^2, var_theta rad^2]; with
        ``kf_index`` (K+1,) the quantisation terms on each interval's first and last step included."""
        d = np.abs(np.asarray(d, dtype=float))
        q = np.column_stack([self.sigma_dist ** 2 * d, self.sigma_lat ** 2 * d,
                             self.sigma_gyro ** 2 * np.asarray(dt, dtype=float)])
        if kf_index is not None:
            kf = np.asarray(kf_index, np.int64)
            for ends in (kf[:-1], kf[1:] - 1):         # first and last step (both for a one-step interval)
                np.add.at(q, (ends, slice(0, 2)), self.sigma_quant ** 2)
        return q


@dataclass
class Preintegrated:
    """K preintegrated keyframe intervals (arrays indexed by interval i = 0..K-1).

    ``dT`` (K, 3) relative pose [x m, y m, theta rad] of keyframe i+1 in keyframe i at ``b_lin``;
    ``cov`` (K, 3, 3) its covariance in the tangent space at ``dT`` (right perturbation);
    ``J_b`` (K, 3) d(dT)/d(bias offset) [m s, m s, s] (right perturbation);
    ``J_slip`` (K, 3, 2) d(dT)/d(slip velocity [u_long, u_lat]) [s] (see module docstring);
    ``b_ref`` (K,) [rad/s] the bias the interval was linearised at (dt-weighted mean of ``b_lin``):
    the factor applies ``dT Exp(J_b (B_i - b_ref_i))``;
    ``duration`` (K,) [s]; ``distance`` (K,) [m] sum of |d|; ``kf_index`` (K+1,) step indices;
    ``b_lin`` (N,) the per-step bias linearisation point; ``noise`` the model used.
    """
    kf_index: np.ndarray
    dT: np.ndarray
    cov: np.ndarray
    J_b: np.ndarray
    J_slip: np.ndarray
    b_ref: np.ndarray
    duration: np.ndarray
    distance: np.ndarray
    b_lin: np.ndarray
    noise: StepNoise

    def __len__(self):
        return len(self.dT)

    @property
    def n_steps(self) -> np.ndarray:
        return np.diff(self.kf_index)

    def predict(self, b=None) -> np.ndarray:
        """(K, 3) relative poses with the first-order bias correction to ``b`` (scalar or (K,)) [rad/s]."""
        if b is None:
            return self.dT.copy()
        db = np.broadcast_to(np.asarray(b, dtype=float), self.b_ref.shape) - self.b_ref
        return se2.compose(self.dT, se2.exp(self.J_b * db[:, None]))

    def chain(self, start=(0.0, 0.0, 0.0), b=None) -> np.ndarray:
        """(K+1, 3) keyframe poses ``start * dT_0 * dT_1 ...`` (the dead-reckoning prediction)."""
        return se2.accumulate(self.predict(b), start)


# ----------------------------------------------------------------------------- keyframe helpers

def _finish(idx, n_steps):
    idx = np.unique(np.concatenate([[0], np.asarray(idx, dtype=np.int64), [n_steps]]))
    return idx[(idx >= 0) & (idx <= n_steps)]


def keyframes_every_n(n_steps: int, n: int) -> np.ndarray:
    """Keyframe step indices 0, n, 2n, ..., n_steps (the last interval may be shorter)."""
    if n < 1:
        raise ValueError(f"keyframes_every_n: n must be >= 1, got {n}")
    if n_steps < 1:
        raise ValueError("keyframes_every_n: need at least one step")
    return _finish(np.arange(0, n_steps, n), n_steps)


def keyframes_by_time(stamps, period_s: float) -> np.ndarray:
    """Keyframes at the first stamp at or after ``t0 + m * period_s`` (m = 0, 1, ...), plus the last.

    ``stamps`` (N+1,) int64 ns: the step boundaries (``OdometrySteps.stamps``). Returns indices into
    ``stamps``, i.e. keyframe *step* indices (step k spans stamps[k]..stamps[k+1]).
    """
    stamps = np.asarray(stamps, dtype=np.int64)
    if period_s <= 0:
        raise ValueError(f"keyframes_by_time: period_s must be > 0, got {period_s}")
    if len(stamps) < 2:
        raise ValueError("keyframes_by_time: need at least two stamps")
    t0, t1 = int(stamps[0]), int(stamps[-1])
    period = int(round(period_s * 1e9))
    targets = t0 + period * np.arange(0, (t1 - t0) // period + 1, dtype=np.int64)
    return _finish(np.searchsorted(stamps, targets, side="left"), len(stamps) - 1)


def keyframes_at_stamps(stamps, query_stamps) -> np.ndarray:
    """Keyframes at the stamps nearest to ``query_stamps`` (e.g. radar frames), plus first and last.

    The keyframe pose then refers to the nearest merged-time-line stamp, up to half a sample away.
    """
    stamps = np.asarray(stamps, dtype=np.int64)
    q = np.asarray(query_stamps, dtype=np.int64)
    q = q[(q >= stamps[0]) & (q <= stamps[-1])]
    j = np.clip(np.searchsorted(stamps, q), 1, len(stamps) - 1)
    nearest = np.where(q - stamps[j - 1] <= stamps[j] - q, j - 1, j)
    return _finish(nearest, len(stamps) - 1)


def keyframes_by_distance(d, spacing_m: float, max_steps: int | None = None) -> np.ndarray:
    """Keyframes every ``spacing_m`` of travelled wheel distance (sum of |d|), plus the last step.

    While standing still no distance accrues; ``max_steps`` (optional) inserts extra keyframes so that
    no interval is longer than that many steps (useful for zero-velocity / zero-rate factors).
    """
    d = np.abs(np.asarray(d, dtype=float))
    if spacing_m <= 0:
        raise ValueError(f"keyframes_by_distance: spacing_m must be > 0, got {spacing_m}")
    if len(d) < 1:
        raise ValueError("keyframes_by_distance: need at least one step")
    cum = np.concatenate([[0.0], np.cumsum(d)])
    cell = np.floor(cum / spacing_m)
    idx = _finish(np.flatnonzero(np.diff(cell) > 0) + 1, len(d))
    if max_steps is not None:
        if max_steps < 1:
            raise ValueError("keyframes_by_distance: max_steps must be >= 1")
        gaps = np.diff(idx)
        extra = np.maximum(-(-gaps // max_steps) - 1, 0)      # ceil(g / max) - 1 fill-ins per gap
        if extra.sum():
            owner = np.repeat(np.arange(len(gaps)), extra)
            rank = np.arange(extra.sum()) - np.repeat(np.cumsum(extra) - extra, extra) + 1
            idx = _finish(np.concatenate([idx, idx[owner] + rank * max_steps]), len(d))
    return idx


# ----------------------------------------------------------------------------- core

def _as_step_bias(b_lin, n):
    b = np.asarray(b_lin, dtype=float)
    if b.ndim == 0:
        return np.full(n, float(b))
    if b.shape == (n,):
        return b.copy()
    if b.shape == (n + 1,):   # bias at the stamps (OdometrySteps.bias): trapezoid -> step mean
        return 0.5 * (b[:-1] + b[1:])
    raise ValueError(f"b_lin must be a scalar, ({n},) per step or ({n + 1},) per stamp; got shape {b.shape}")


def _interval_products(E, starts, lengths):
    """Cumulative products C_k (inclusive) restarted at every interval, written into a flat (N, 3).

    Intervals are bucketed by length (powers of two) and padded with identity steps, so each row's
    cumulative sums are exactly those of se2.accumulate on the interval alone (no global-sum
    cancellation on long drives). Returns C (N, 3) with unwrapped headings.
    """
    C = np.empty_like(E)
    bucket = np.ceil(np.log2(np.maximum(lengths, 1))).astype(int)
    for bk in np.unique(bucket):
        rows_all = np.flatnonzero(bucket == bk)
        lmax = int(lengths[rows_all].max())
        per = max(1, _CHUNK_STEPS // lmax)
        ar = np.arange(lmax)
        for c0 in range(0, len(rows_all), per):
            rows = rows_all[c0:c0 + per]
            L = lengths[rows]
            valid = ar[None, :] < L[:, None]
            idx = starts[rows, None] + ar[None, :]
            Eb = np.where(valid[..., None], E[np.where(valid, idx, 0)], 0.0)
            th = np.cumsum(Eb[..., 2], axis=1)
            th_ex = np.zeros_like(th)
            th_ex[:, 1:] = th[:, :-1]
            dp = se2.rotate(th_ex, Eb[..., :2])
            C[idx[valid]] = np.stack([np.cumsum(dp[..., 0], axis=1), np.cumsum(dp[..., 1], axis=1), th],
                                     axis=-1)[valid]
    return C


def _preintegrate_core(d, dtheta_raw, dt, b_step, kf_index, noise: StepNoise, lateral=None):
    """Vectorised preintegration; returns (dT, cov, J_b, J_slip, b_ref, duration, distance)."""
    s0, s1 = int(kf_index[0]), int(kf_index[-1])
    sl = slice(s0, s1)
    d_, dt_, b_ = d[sl], dt[sl], b_step[sl]
    xi = np.column_stack([d_, np.zeros(len(d_)) if lateral is None else lateral[sl], dtheta_raw[sl] - b_ * dt_])
    E = se2.exp(xi)
    starts = (kf_index[:-1] - s0).astype(np.int64)
    lengths = np.diff(kf_index).astype(np.int64)
    C = _interval_products(E, starts, lengths)
    last = starts + lengths - 1
    dT = np.column_stack([C[last, :2], se2.wrap(C[last, 2])])
    q = noise.variances(d_, dt_, kf_index - s0)
    K = len(starts)
    cov = np.empty((K, 3, 3))
    J_b = np.empty((K, 3))
    J_slip = np.zeros((K, 3, 2))
    # chunks of whole intervals, each reduced with np.add.reduceat
    cl = np.cumsum(lengths)
    cut = np.searchsorted(cl, np.arange(_CHUNK_STEPS, cl[-1], _CHUNK_STEPS), side="left")
    bounds = np.unique(np.concatenate([[0], cut, [K]]))
    owner_all = np.repeat(np.arange(K), lengths)
    for i0, i1 in zip(bounds[:-1], bounds[1:]):
        k0, k1 = starts[i0], starts[i1 - 1] + lengths[i1 - 1]
        owner = owner_all[k0:k1]
        G = se2.compose(se2.inverse(dT[owner]), C[k0:k1])          # = R_k^-1 = dT^-1 C_k
        # A = Ad(G) Jr(xi) = [[M, m], [0, 0, 1]], written out (3x3 matmuls on stacks are slow)
        Jr = se2.right_jacobian(xi[k0:k1])
        a, b, j02, j12 = Jr[:, 0, 0], Jr[:, 0, 1], Jr[:, 0, 2], Jr[:, 1, 2]
        c, s = np.cos(G[:, 2]), np.sin(G[:, 2])
        M00, M01, M10, M11 = c * a + s * b, c * b - s * a, s * a - c * b, s * b + c * a
        m0 = c * j02 - s * j12 + G[:, 1]
        m1 = s * j02 + c * j12 - G[:, 0]
        q0, q1, q2 = q[k0:k1, 0], q[k0:k1, 1], q[k0:k1, 2]
        terms = np.column_stack([M00 * M00 * q0 + M01 * M01 * q1 + m0 * m0 * q2,
                                 M00 * M10 * q0 + M01 * M11 * q1 + m0 * m1 * q2,
                                 M10 * M10 * q0 + M11 * M11 * q1 + m1 * m1 * q2,
                                 m0 * q2, m1 * q2, q2,
                                 -dt_[k0:k1] * m0, -dt_[k0:k1] * m1, -dt_[k0:k1],
                                 -dt_[k0:k1] * M00, -dt_[k0:k1] * M10, dt_[k0:k1] * M01, dt_[k0:k1] * M11])
        red = np.add.reduceat(terms, starts[i0:i1] - k0, axis=0)
        cov[i0:i1] = red[:, [[0, 1, 3], [1, 2, 4], [3, 4, 5]]]
        J_b[i0:i1] = red[:, 6:9]
        J_slip[i0:i1, :2, 0] = red[:, 9:11]
        J_slip[i0:i1, :2, 1] = red[:, 11:13]
    duration = np.add.reduceat(dt_, starts)
    distance = np.add.reduceat(np.abs(d_), starts)
    bsum = np.add.reduceat(b_ * dt_, starts)
    bmean = np.add.reduceat(b_, starts) / lengths
    with np.errstate(invalid="ignore", divide="ignore"):
        b_ref = np.where(duration > 0, bsum / np.where(duration > 0, duration, 1.0), bmean)
    return dT, cov, J_b, J_slip, b_ref, duration, distance


def preintegrate(d, dtheta_raw, dt, b_lin, kf_index, noise: StepNoise | None = None, lateral=None) -> Preintegrated:
    """Preintegrate raw OG steps over keyframe intervals (see module docstring).

    ``d`` (N,) m, ``dtheta_raw`` (N,) rad (gyro trapezoid without bias), ``dt`` (N,) s;
    ``b_lin`` bias linearisation point [rad/s]: scalar, (N,) per step, or (N+1,) per stamp (OG's
    ``OdometrySteps.bias``; then step k uses the trapezoid mean ``(b_k + b_{k+1}) / 2``, exactly as OG).
    ``kf_index`` (K+1,) strictly increasing step indices in [0, N]; ``noise`` a :class:`StepNoise`;
    ``lateral`` (N,) m or None: the known sideways step ``l_k`` (module docstring).
    """
    d = np.asarray(d, dtype=float)
    dtheta_raw = np.asarray(dtheta_raw, dtype=float)
    dt = np.asarray(dt, dtype=float)
    n = len(d)
    if dtheta_raw.shape != (n,) or dt.shape != (n,) or d.ndim != 1:
        raise ValueError(f"preintegrate: d, dtheta_raw and dt must be 1-D of equal length; got "
                         f"{d.shape}, {dtheta_raw.shape}, {dt.shape}")
    if not (np.all(np.isfinite(d)) and np.all(np.isfinite(dtheta_raw)) and np.all(np.isfinite(dt))):
        raise ValueError("preintegrate: non-finite values in d, dtheta_raw or dt")
    if lateral is not None:
        lateral = np.asarray(lateral, dtype=float)
        if lateral.shape != (n,) or not np.all(np.isfinite(lateral)):
            raise ValueError(f"preintegrate: lateral must be finite, of shape ({n},); got {lateral.shape}")
    if np.any(dt < 0):
        raise ValueError(f"preintegrate: negative dt at step {int(np.flatnonzero(dt < 0)[0])}")
    kf = np.asarray(kf_index, dtype=np.int64)
    if kf.ndim != 1 or len(kf) < 2:
        raise ValueError("preintegrate: kf_index needs at least two entries (one interval)")
    if np.any(np.diff(kf) <= 0):
        i = int(np.flatnonzero(np.diff(kf) <= 0)[0])
        raise ValueError(f"preintegrate: kf_index must be strictly increasing (entries {i}, {i + 1}: "
                         f"{kf[i]}, {kf[i + 1]})")
    if kf[0] < 0 or kf[-1] > n:
        raise ValueError(f"preintegrate: kf_index must lie in [0, {n}], got [{kf[0]}, {kf[-1]}]")
    noise = noise or StepNoise()
    b_step = _as_step_bias(b_lin, n)
    if not np.all(np.isfinite(b_step)):
        raise ValueError("preintegrate: non-finite bias linearisation point")
    dT, cov, J_b, J_slip, b_ref, duration, distance = _preintegrate_core(d, dtheta_raw, dt, b_step, kf, noise, lateral)
    return Preintegrated(kf, dT, cov, J_b, J_slip, b_ref, duration, distance, b_step, noise)
