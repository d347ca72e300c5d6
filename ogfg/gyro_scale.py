"""The gyro's yaw-rate scale against a GT yaw rate (``ogfg calibrate`` with GT velocities).

What is measured is the yaw rate OG integrates (:func:`ogfg.checks.og_yaw_rate`: times the drive's
own ``gyro_scale``, levelled on a tilted IMU), the IMU clock first aligned with the GT, against the
GT yaw rate on the samples where the GT turns (:func:`ogfg.checks.synced_turning_rates`, as the run
check measures it). Every fit
is a regression with one offset (the gyro bias, slowly drifting) per ``BLOCK_S`` block of each
drive; its std comes from the blocks' spread (a cluster-robust sandwich over blocks): GT yaw-rate
errors are time-correlated, so a formal std would be 10-100x too small.

* the **scale** (slope) is what a calibration writes, as ``gyro_scale = current / scale``, when it
  differs from 1 by at least ``SIGNIFICANCE`` std (:func:`written_gyro_scale`);
* ``Calibration.gyro_scale`` is one constant. Two ways a real gyro breaks that are measured and
  named (:meth:`GyroScaleFit.warnings`), not corrected: a **left / right asymmetry** (slopes of
  positive and negative rates; a constant corrects their mean, the rest costs half their
  difference of every turn's angle, which adds up over all turns, not only the net heading change)
  and a **trend** over the recording (a MEMS part warming up: the written constant is the mean).
  The road makes an apparent asymmetry too: the levelling takes the drive's mean tilt for the
  mounting, so on roads with camber (always the same side) it rotates the gyro by the camber, and
  the body's roll in turns (opposite for left and right) then changes the levelled rate against the
  GT's body z rate by ~2 camber x roll: up to 0.17 % on the simulator's consumer preset (2 % camber,
  0.4 deg roll per m/s^2), +-0.02 % with a level, gravity-free IMU. Hence ``ASYMMETRY_WARN``.

Conventions: rates in rad/s, yaw positive counter-clockwise (left turns positive); scales relative
(1 = as logged); trend per hour of drive time (counted from each drive's first turning sample).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .drive import Drive

SIGNIFICANCE = 2.0          # |scale - 1| / std from which a calibration writes the scale (as the compliance)
BLOCK_S = 20.0              # blocks of the fit (one bias offset each; their spread gives the std) [s]
MIN_BLOCKS = 3
MIN_BLOCK_SAMPLES = 50
MIN_BLOCK_SXX = 1e-3        # (rad/s)^2 x samples: enough turning in a block
WARN_SIGMA = 3.0            # a non-constant scale is named when significant at this many std ...
ASYMMETRY_WARN = 3e-3       # ... and left / right differ by more than this (relative: above the road's own
                            # share, see the module docstring) ...
TREND_WARN = 1e-3           # ... or the trend moves the scale by more than this over the recording


@dataclass(frozen=True)
class GyroScaleFit:
    """Result of :func:`fit_gyro_scale` (module docstring)."""
    scale: float                        # slope of the yaw rate OG integrates on the GT yaw rate
    std: float
    blocks: int
    asymmetry: tuple | None = None      # (left - right slope, std), None: too few turns of one side
    left_right: tuple | None = None     # (left slope, right slope)
    trend_per_hour: tuple | None = None  # (d scale / dt per hour, std), None: too short
    span_h: float = 0.0                 # longest drive's turning span [h]
    turning_rad: float = 0.0            # GT turning angle summed over all turns (|rate| dt) [rad]

    def as_dict(self) -> dict:
        """What a calibration writes under ``fit: gyro_yaw_rate_scale``."""
        out = {"scale": self.scale, "std": self.std, "blocks": self.blocks}
        if self.asymmetry is not None:
            out.update({"left": self.left_right[0], "right": self.left_right[1],
                        "asymmetry": self.asymmetry[0], "asymmetry_std": self.asymmetry[1]})
        if self.trend_per_hour is not None:
            out.update({"trend_per_hour": self.trend_per_hour[0], "trend_std": self.trend_per_hour[1]})
        return out

    def warnings(self) -> list[str]:
        """The ways the measured scale is not one constant (module docstring), as report lines."""
        out = []
        if self.asymmetry is not None:
            a, sd = self.asymmetry
            if abs(a) > max(WARN_SIGMA * sd, ASYMMETRY_WARN):
                left, right = self.left_right
                out.append(f"the gyro's yaw-rate scale differs between left and right turns: left {left:.5f}, right "
                           f"{right:.5f} ({100 * a:+.3f} +- {100 * sd:.3f} %): gyro_scale corrects their mean only; "
                           f"the rest costs ~{np.degrees(0.5 * abs(a) * self.turning_rad):.2f} deg of heading over "
                           f"these recordings' {np.degrees(self.turning_rad):.0f} deg of turns")
        if self.trend_per_hour is not None:
            t, sd = self.trend_per_hour
            if abs(t) > WARN_SIGMA * sd and abs(t) * self.span_h > TREND_WARN:
                out.append(f"the gyro's yaw-rate scale drifts by {100 * t:+.3f} +- {100 * sd:.3f} % per hour over the "
                           f"recording (a MEMS gyro warming up?): gyro_scale is its mean; start recording warm, or "
                           f"calibrate on drives of the same temperature history")
        return out


def block_regression(block, X, y):
    """Least squares ``y = X beta + offset[block]`` (one offset per block) and the cluster-robust
    covariance of beta over blocks (sandwich, k / (k - 1)); X (n, p), blocks dense ints. Returns
    (beta, cov) or None when X has no within-block spread."""
    n_b = int(block.max()) + 1
    cnt = np.bincount(block, minlength=n_b)

    def centred(v):
        return v - (np.bincount(block, v, minlength=n_b) / np.maximum(cnt, 1))[block]
    Xc = np.column_stack([centred(X[:, j]) for j in range(X.shape[1])])
    yc = centred(y)
    A = Xc.T @ Xc
    if np.linalg.cond(A) > 1e10:
        return None
    beta = np.linalg.solve(A, Xc.T @ yc)
    e = yc - Xc @ beta
    S = np.stack([np.bincount(block, Xc[:, j] * e, minlength=n_b) for j in range(X.shape[1])], axis=1)
    k = int(np.sum(cnt > 0))
    Ai = np.linalg.inv(A)
    cov = Ai @ (S.T @ S) @ Ai * (k / max(k - 1, 1))
    return beta, cov


def _turning_samples(drives: list[Drive]):
    """(block ids, GT rate, OG's rate, hours since the drive's first turning sample, grid step [s])
    over all drives' usable blocks, or None."""
    from . import checks
    parts, nb = [], 0
    for d in drives:                                      # a loop per drive
        if d.gt is None or d.gt.yaw_rate is None:         # nothing to measure against
            continue
        tr = checks.synced_turning_rates(d)[1]            # IMU clock aligned (20 ms late: +0.26 %, std x6)
        if tr is None:
            continue
        g, x, y = tr
        b = ((g - g[0]) // int(BLOCK_S * 1e9)).astype(np.int64)
        n, sx = np.bincount(b), np.bincount(b, x)
        sxx = np.bincount(b, x * x) - sx * sx / np.maximum(n, 1)
        ok = ((n >= MIN_BLOCK_SAMPLES) & (sxx > MIN_BLOCK_SXX))[b]
        if not ok.any():
            continue
        _, dense = np.unique(b[ok], return_inverse=True)
        dt = float(np.median(np.diff(g))) * 1e-9
        parts.append((dense + nb, x[ok], y[ok], (g[ok] - g[0]) * 1e-9 / 3600.0, np.full(ok.sum(), dt)))
        nb += int(dense.max()) + 1
    if nb < MIN_BLOCKS:
        return None
    return tuple(np.concatenate(v) for v in zip(*parts))


def fit_gyro_scale(drives: list[Drive]) -> GyroScaleFit | None:
    """The scale of the yaw rate OG integrates against the GT yaw rate, with its left / right
    asymmetry and its trend (module docstring). None: no GT yaw rate, or fewer than ``MIN_BLOCKS``
    blocks with turns."""
    s = _turning_samples(drives)
    if s is None:
        return None
    block, x, y, hours, dt = s
    beta, cov = block_regression(block, x[:, None], y)
    scale, std = float(beta[0]), float(np.sqrt(cov[0, 0]))
    asym = lr = trend = None
    sides = block_regression(block, np.column_stack([np.maximum(x, 0.0), np.minimum(x, 0.0)]), y)
    if sides is not None and min(np.sum(x > 0), np.sum(x < 0)) >= MIN_BLOCK_SAMPLES:
        (bl, br), c = sides
        lr = (float(bl), float(br))
        asym = (float(bl - br), float(np.sqrt(max(c[0, 0] + c[1, 1] - 2 * c[0, 1], 0.0))))
    span = float(np.ptp(hours))
    if span * 3600.0 >= 3 * BLOCK_S:
        drift = block_regression(block, np.column_stack([x, x * (hours - hours.mean())]), y)
        if drift is not None:
            trend = (float(drift[0][1]), float(np.sqrt(drift[1][1, 1])))
    return GyroScaleFit(scale, std, int(block.max()) + 1, asym, lr, trend, span, float(np.sum(np.abs(x) * dt)))


def written_gyro_scale(current: float, scale: float | None, std: float = 0.0) -> float:
    """The gyro_scale a calibration writes: ``current / scale`` when the measured ``scale`` differs from
    1 by at least ``SIGNIFICANCE`` std, else ``current`` (``scale`` None: nothing measured)."""
    if scale is None:
        return float(current)
    return float(current / scale) if abs(scale - 1.0) >= SIGNIFICANCE * std else float(current)


def gyro_scale_line(fit: GyroScaleFit | None, current: float, written: float) -> list:
    """The summary lines of the measurement (none without GT yaw rates)."""
    if fit is None:
        return []
    out = [f"  gyro yaw-rate scale {fit.scale:.5f} +- {fit.std:.5f} against the GT yaw rate ({fit.blocks} blocks of "
           f"{BLOCK_S:g} s; {gyro_scale_verdict(current, written)})"]
    if fit.asymmetry is not None:
        out.append(f"    left turns {fit.left_right[0]:.5f}, right turns {fit.left_right[1]:.5f} "
                   f"(difference {100 * fit.asymmetry[0]:+.3f} +- {100 * fit.asymmetry[1]:.3f} %)"
                   + ("" if fit.trend_per_hour is None else
                      f"; trend {100 * fit.trend_per_hour[0]:+.3f} +- {100 * fit.trend_per_hour[1]:.3f} % per hour"))
    return out


def gyro_scale_verdict(current: float, written: float) -> str:
    """What a calibration did with its gyro-scale measurement (both methods' summaries)."""
    return (f"written as gyro_scale {written:.6f}: OG and the smoother use it" if written != current else
            f"not significant (< {SIGNIFICANCE:g} std): gyro_scale {current:g} kept")
