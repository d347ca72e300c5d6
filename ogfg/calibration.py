"""Wheel calibration (paper §III-C): metres per count and the wheel's planar pose in the GT frame.

Model, for every window of ``window_s`` seconds while the vehicle moves (GT speed > ``min_speed``):

    R(yaw) [s * c_dot, C |v| omega]^T = v_GT + (w x p_3D)[:2]          (both components)

* ``c_dot``: encoder counts per second over the window (a window, not one sample, so the count
  quantisation is ~1 count per window: 2.6 mm/s for Boreas at 0.2 s); ``s``: metres per count;
* ``v_GT`` (2,), ``omega``: GT body velocity [m/s] and yaw rate [rad/s] in the GT frame, averaged
  over the same window (exact means of the piecewise-linear signals); ``yaw``: the wheel's rolling
  direction in the GT frame; R(yaw) its rotation. Residuals in m/s.
* **Lever arm.** ``p_3D = (x, y, z)`` is the wheel (axle) position in the GT frame, ``w`` the GT
  frame's 3-D body rate: ``(w x p_3D)[:2] = omega [-y, x] + z [w_y, -w_x]``. ``x, y`` are fitted;
  ``z`` (``wheel_z``, e.g. -1.61 m for the Boreas Applanix above the rear axle) is given and the
  roll / pitch rates ``w_x, w_y`` come with the GT (``GroundTruth.body_rates``); the second term
  is taken out of ``v_GT`` before the fit (:func:`gt_velocity_at_wheel_height`). Without it (GT
  without body rates, or ``wheel_z=0``) the model is the planar one, ``omega x p``. Why it
  matters: a GT origin h above the axle moves with the body's pitch and roll (h w_pitch forward,
  h w_roll sideways), and on a rolled body (camber, lean in turns) the yaw rate has roll / pitch
  axis components (w_x ~ omega sin(roll)), so the GT origin also runs on a different radius than
  the wheel. Planar, that biased the scale by +0.02 % (the lean in turns grows with u omega, so
  h omega sin(roll) ~ u omega^2 looks like distance) and moved the lateral lever arm by
  h sin(roll) (3-6 cm at 2 % camber) on the simulator's realistic preset
  (``experiments/results/calibration_coverage.md``).
* **Sign**: ``p`` is the wheel's position in the GT frame, so the wheel point moves with
  ``v_GT + omega x p`` (rigid-body kinematics). The paper prints ``v_GT - omega x p``, which holds
  for ``p`` pointing from the wheel to the GT origin. The fit alone cannot tell the two apart (the
  flipped model is the same model with ``p -> -p``, equally good residuals), so the sign is fixed by
  the meaning of ``p``: ``tests/test_calibration.py`` shows, on a simulated vehicle with a known
  lever arm, that the flipped sign gives a clearly worse fit at the true lever arm and a lever arm
  on the wrong side of the car when fitted (``lever_sign=-1`` reproduces the paper's equation;
  it flips the planar term only).

The lateral component is the non-holonomic assumption for a rear wheel, corrected for the rear
axle's **cornering compliance** C (``fit_compliance``, default on): in a turn a real tyre runs at a
side-slip angle C a_lat, so the rear axle (every point of it: the wheel too) moves sideways at
``C u^2 omega``: the wheel velocity is ``[d, C u^2 omega]`` in the wheel frame (d = m c_dot).
``u`` is the speed of the rear-axle centre, whose lateral acceleration u omega sets the slip; we
take the GT speed ``|v_GT|`` (the window mean), exact for a GT origin on the car's centre line
(Boreas: 1 cm off it). The wheel's own speed ``d = u - omega h`` (h: its distance from the
centre line) would leave a lateral term ``2 C h d omega^2``, always of one sign, which biased the
yaw by -0.003 deg (half its std) and the forward lever arm by +0.5 cm on the realistic preset.
Without C that side slip looks exactly like a forward lever arm ``C E[v^2]`` (24 cm on a
simulated car with 0.45 deg per m/s^2, 8 std off, ``tests/test_calibration_coverage.py``); C is
reported (``compliance``, rad per m/s^2), written to the calibration (``Calibration.rear_compliance``: OG and
the smoother add the side slip) and separates from the lever arm through
turns at different speeds. Two guards keep it physical: a drift's sideways slide also looks like a
(huge) compliance, which no robust loss then rejects (campus drifts: -1.9 deg per m/s^2, forward
lever arm 87 cm off), so the compliance is fitted without the windows within 1 s of wheel slip
seen by the rigid fit (forward speed off by > 3 f_scale: :func:`slip_windows`, reported as a
warning); and C <= 0 (the axle slides out of the turn), since on routes whose turns all run at
similar speeds C and the forward lever arm correlate at 0.99 and an inward C is a trade-off
(campus: +0.17 deg per m/s^2, 9 cm).

Windows with wheel slip violate both components, so robust losses are available. Default
``loss="cauchy"`` with ``f_scale = 0.05`` m/s (≈ 5x the residual of a good GNSS/INS at 0.2 s
windows): on simulated handbrake drifts plain least squares puts the lever arm 1-2 m off,
soft_l1/huber 0.1-0.8 m, cauchy within ~3 cm (``tests/test_calibration.py``,
``experiments/calibration_age.py``). Snow (longitudinal slip of 0.5-3 % over a third of the
route) is more a scale change than an outlier: cauchy reduces the bias of plain least squares ~5x
but leaves up to ~0.06 % / 4 cm on 600 s simulated snow drives, more than its std says. Cauchy is
not convex, so a cauchy fit first runs ``soft_l1`` from the initial values and then cauchy from there.
Solved by ``scipy.optimize.least_squares`` (analytic Jacobian) over one or many drives sharing the
parameters. The initial values default to the **Boreas defaults** (``ogfg.drive``), never to a
drive's own calibration file (which for simulated folders is the truth).

**Which scale.** GT body velocities are 3-D (Boreas: ``C_enu_sensor^T v_enu``, forward along the
pitched body axis), so ``m_per_count`` is **3-D rolling distance per count**, as the encoder counts
it (OG's planar integration then overstates horizontal distance by 1/cos(grade) on hills; the
position method, ``ogfg.calibration_positions``, gives the horizontal scale). With a speed-
dependent rolling radius (centrifugal tyre growth) there is no single scale: the fit returns the
drive's **effective** one, the least-squares weighting putting it at the speed-squared-weighted
mean of the windows; the distance-weighted mean that OG needs differs by ~0.003 % on suburbs
drives (tyre growth 2e-3 at 30 m/s), below the std. Radius growth therefore makes the scale
differ from the radius at standstill (+0.03 % on those drives): compare calibrations at similar
speed profiles.

**Standard deviations.** Windows do not overlap, but the errors are correlated in time (GNSS/INS
velocity errors over seconds, slip episodes over seconds to minutes), so the formal
``sqrt(diag((J^T W J)^-1) sigma^2)`` (W: the robust loss' IRLS weights) is optimistic (≈ 4x on the
simulator with realistic GT noise, see ``experiments/results/calibration_age.md``).
The reported ``std`` is a **non-overlapping block bootstrap** (Carlstein): the moving windows are
grouped into blocks (never spanning two drives), the blocks are resampled with replacement
``n_boot`` times (default 100, fixed seed) and the fit is repeated from the solution (all
replicates at once, re-weighted Gauss-Newton). Two things keep it honest:

* the block length (``block_s="auto"``, :func:`block_length`) comes from the autocorrelation of
  the windows' gradient contributions: long enough that the covariances the blocks cut lose at
  most 10 % of the variance, at least 20 s, and at most a tenth of the data (10 blocks; a warning
  when that loses more than 25 %);
* the replicates' std is multiplied by :func:`honest_std`'s small-sample factor (Student t with
  blocks - 1 degrees of freedom, 1.06 for 30 blocks, 1.22 for 10), and, with ``block_s="auto"``,
  by ``1 / sqrt(1 - corr / block)`` per parameter (:func:`correlation_lengths`: the covariance the
  blocks cut, to first order; ~1.05 for Applanix-like GT errors in 20 s blocks).

Over 50 drives per route kind of the simulator's ``realistic`` preset (procedural suburbs and the
replayed real Boreas route, 600 s) the errors lie within 2 std in 94 % of the drives for the
scale, 95 % / 98 % for the lateral / forward lever arm and 91 % for the yaw (the planar model:
63 % for the scale, biased +0.02 %; ``experiments/results/calibration_coverage.md``). The formal values are
kept as ``std_formal``; their ratio shows how correlated the residuals are. With fewer than 5
blocks the bootstrap is not attempted and ``std`` = formal (with a warning).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from factors import se2

from .drive import Calibration, Drive
from .errors import InputError
from .gyro_scale import SIGNIFICANCE, GyroScaleFit, fit_gyro_scale, gyro_scale_line, written_gyro_scale

PARAM_NAMES = ("m_per_count", "x", "y", "yaw", "compliance")
COMPLIANCE_SIGNIFICANCE = SIGNIFICANCE   # |C| / std below which a calibration writes rigid tyres (the gyro scale's rule)
X_SCALE = (0.01, 0.1, 0.1, 0.01, 0.001)   # typical changes: relative scale, m, m, rad, rad per m/s^2
MIN_WINDOWS = 20           # fewer moving windows than this in all drives together: InputError
MIN_BOOT_BLOCKS = 10         # fewer: a warning
MIN_BOOT_BLOCKS_ANY = 5      # fewer: formal std (with a warning)
MAX_LAG_WINDOWS = 3000       # autocorrelation lags looked at by block_length (600 s of 0.2 s windows)
TIME_OFFSET_WARN_S = 0.020


@dataclass
class CalibrationSamples:
    stamps: np.ndarray        # window centres, int64 ns
    count_rate: np.ndarray    # counts/s
    v_gt: np.ndarray          # (N, 2) m/s, GT frame: GT velocity of the point at the wheel's height
    omega: np.ndarray         # (N,) rad/s
    sequence: np.ndarray      # (N,) index of the drive each window comes from
    lo: np.ndarray = None     # window starts / ends, int64 ns (the GT clock)
    hi: np.ndarray = None
    speed: np.ndarray = None  # (N,) m/s: |v_gt|, the speed in the compliance term

    def __post_init__(self):
        if self.speed is None:
            self.speed = np.linalg.norm(np.asarray(self.v_gt, float).reshape(-1, 2), axis=1)

    def __len__(self):
        return len(self.stamps)

    def subset(self, keep: np.ndarray) -> "CalibrationSamples":
        return CalibrationSamples(*(getattr(self, f)[keep] for f in _SAMPLE_FIELDS))

    @classmethod
    def concatenate(cls, parts: list["CalibrationSamples"]) -> "CalibrationSamples":
        return cls(*(np.concatenate([getattr(p, f) for p in parts]) for f in _SAMPLE_FIELDS))


_SAMPLE_FIELDS = ("stamps", "count_rate", "v_gt", "omega", "sequence", "lo", "hi", "speed")
SLIP_PAD_S = 1.0             # windows this close to a slipping one are left out of the compliance fit


LEVER_STD_MAX = 0.2           # [m] formal std of the lever arm above which it counts as not observable


def _lever_std(s: CalibrationSamples, params, loss: str, f_scale: float, lever_sign: float = 1.0) -> float:
    """Largest formal std [m] of the lever arm (x, y) of the rigid model on these windows, at
    ``params`` (inf when the turns do not determine it at all)."""
    p = np.asarray(params[:4], float)
    r = residuals(p, s, lever_sign)
    J = jacobian(p, s, lever_sign)
    w = _robust_weights(r, loss, f_scale)
    sigma2 = max(float(np.sum(w * r * r) / max(r.size - 4, 1)), (0.1 * f_scale) ** 2)
    try:
        cov = np.linalg.inv(J.T @ (w[:, None] * J)) * sigma2
    except np.linalg.LinAlgError:
        return float("inf")
    return float(np.sqrt(max(cov[1, 1], cov[2, 2], 0.0)))


def slip_windows(s: CalibrationSamples, params, f_scale: float, lever_sign: float = 1.0) -> np.ndarray:
    """(N,) bool: windows within ``SLIP_PAD_S`` of one whose wheel speed is off the rigid model's by
    more than 3 ``f_scale`` along the wheel (forward: cornering compliance moves the wheel sideways
    only, so this is wheel slip -- a drift's locked or braked wheel, a spin, snow)."""
    r = residuals(params[:4], s, lever_sign).reshape(-1, 2)
    bad = np.abs(se2.rotate(np.full(len(r), -params[3]), r)[:, 0]) > 3.0 * f_scale
    return near_flagged(s, bad, SLIP_PAD_S)


def near_flagged(s, bad: np.ndarray, pad_s: float) -> np.ndarray:
    """(N,) bool: windows of ``s`` (``stamps`` int64 ns, ``sequence``) within ``pad_s`` seconds of a
    ``bad`` one of the same drive (the flagged ones included)."""
    out = np.zeros(len(s), bool)
    for q in np.unique(s.sequence):               # a loop per drive
        i = np.flatnonzero(s.sequence == q)
        tb = np.sort(s.stamps[i][bad[i]])
        if len(tb):
            k = np.searchsorted(tb, s.stamps[i])
            gap = np.minimum(np.abs(s.stamps[i] - tb[np.maximum(k - 1, 0)]), np.abs(tb[np.minimum(k, len(tb) - 1)] - s.stamps[i]))
            out[i] = gap <= pad_s * 1e9
    return out


def window_mean(stamps, values, lo, hi):
    """Mean of a piecewise-linear signal (samples ``values`` at int64 ns ``stamps``) over each
    window [lo, hi] (exact, vectorised over windows). ``values`` (N,) or (N, k)."""
    t = (stamps - stamps[0]).astype(float) * 1e-9
    v = np.asarray(values, float)
    v2 = v.reshape(len(t), -1)
    cum = np.vstack([np.zeros((1, v2.shape[1])),
                     np.cumsum(0.5 * (v2[1:] + v2[:-1]) * np.diff(t)[:, None], axis=0)])
    a = (lo - stamps[0]).astype(float) * 1e-9
    b = (hi - stamps[0]).astype(float) * 1e-9
    out = np.column_stack([np.interp(b, t, cum[:, j]) - np.interp(a, t, cum[:, j]) for j in range(v2.shape[1])])
    out /= (b - a)[:, None]
    return out.reshape((len(lo),) + v.shape[1:])


def _check_gt(drive: Drive, what: str):
    gt = drive.gt
    if gt is None or gt.body_velocity is None or gt.yaw_rate is None:
        raise InputError(f"{drive.sequence}: {what} needs ground truth with body velocity and yaw rate "
                         "(Boreas: applanix/gps_post_process.csv or applanix/*_poses.csv)")
    return gt


def drive_wheel_z(drive: Drive, wheel_z: float | None = None) -> float | None:
    """The wheel height [m] the 3-D lever-arm term uses for ``drive``: ``wheel_z`` if given, else the
    GT's own (``GroundTruth.wheel_z``); None (planar model) when the GT has no body rates or no
    height is known."""
    gt = drive.gt
    if gt is None or gt.body_rates is None:
        return None
    z = gt.wheel_z if wheel_z is None else wheel_z
    return None if z is None else float(z)


def gt_velocity_at_wheel_height(gt, wheel_z: float | None) -> np.ndarray:
    """GT body velocity (N, 2) [m/s, GT frame] of the point ``(0, 0, wheel_z)`` of the GT frame:
    ``v_GT + (w x [0, 0, z])[:2] = v_GT + z [w_y, -w_x]`` with ``w = GroundTruth.body_rates``
    (rad/s about the GT frame's own axes). Adding the planar ``omega x (x, y)`` then gives the
    velocity of the wheel point ``(x, y, z)``. ``wheel_z`` None or 0: ``v_GT`` itself."""
    v = np.asarray(gt.body_velocity, float)
    if not wheel_z or gt.body_rates is None:
        return v
    w = np.asarray(gt.body_rates, float)
    if w.shape != (len(v), 3) or not np.all(np.isfinite(w)):
        raise InputError(f"{gt.source or 'ground truth'}: body_rates must be a finite (N, 3) array matching "
                         f"the {len(v)} GT samples, got shape {w.shape}")
    return v + float(wheel_z) * np.column_stack([w[:, 1], -w[:, 0]])


def calibration_samples(drive: Drive, window_s: float = 0.2, min_speed: float = 1.0,
                        time_offset_s: float = 0.0, index: int = 0, wheel_z: float | None = None) -> CalibrationSamples:
    """Non-overlapping windows (on the GT clock) with encoder count rate and window-mean GT
    velocity (of the GT frame's point at the wheel's height, :func:`gt_velocity_at_wheel_height`
    with :func:`drive_wheel_z`) and yaw rate; only windows whose mean GT speed exceeds
    ``min_speed`` m/s are kept (stationary-free). ``time_offset_s`` is added to the encoder stamps
    (to test or apply a clock offset)."""
    gt = _check_gt(drive, "calibration")
    if not window_s > 0 or window_s > 60:
        raise InputError(f"window must be in (0, 60] s, got {window_s}")
    if len(drive.encoder) < 2:
        raise InputError(f"{drive.sequence}: fewer than 2 encoder samples")
    enc_t = drive.encoder.stamps + int(round(time_offset_s * 1e9))
    g_t = gt.trajectory.stamps
    lo, hi = window_grid(enc_t, g_t, window_s, f"{drive.sequence}: encoder and ground truth")
    w = int(hi[0] - lo[0])
    ef = (enc_t - enc_t[0]).astype(float)
    c = drive.encoder.counts.astype(float)
    rate = (np.interp((hi - enc_t[0]).astype(float), ef, c) - np.interp((lo - enc_t[0]).astype(float), ef, c)) / (w * 1e-9)
    v = window_mean(g_t, gt_velocity_at_wheel_height(gt, drive_wheel_z(drive, wheel_z)), lo, hi)
    om = window_mean(g_t, gt.yaw_rate, lo, hi)
    speed = np.linalg.norm(v, axis=1)
    keep = speed > min_speed
    return CalibrationSamples(((lo + hi) // 2)[keep], rate[keep], v[keep], om[keep],
                              np.full(int(keep.sum()), index), lo[keep], hi[keep], speed[keep])


def window_grid(a_stamps, b_stamps, window_s: float, what: str) -> tuple[np.ndarray, np.ndarray]:
    """Non-overlapping windows ``[lo, hi)`` (int64 ns) of ``window_s`` over the span two streams share;
    InputError (``what``: e.g. "DRIVE: encoder and ground truth") for fewer than 10 windows."""
    t0, t1 = max(a_stamps[0], b_stamps[0]), min(a_stamps[-1], b_stamps[-1])
    w = int(round(window_s * 1e9))
    lo = np.arange(t0, t1 - w, w, dtype=np.int64)
    if len(lo) < 10:
        raise InputError(f"{what} overlap for only {max(t1 - t0, 0) * 1e-9:.1f} s (fewer than 10 windows of {window_s} s)")
    return lo, lo + w


def residuals(params, s: CalibrationSamples, lever_sign: float = 1.0) -> np.ndarray:
    """Stacked 2-D residuals ``R(yaw)[d, C u^2 omega] - (v_GT + lever_sign omega x p)`` [m/s] with
    ``d = m c_dot``, ``u = |v_GT|`` (``s.speed``) and ``v_GT`` at the wheel's height. ``params`` =
    (m, x, y, yaw) or (m, x, y, yaw, C): C [rad per m/s^2] is the rear axle's cornering compliance
    (side-slip angle per lateral acceleration u omega; 0 with four params). ``lever_sign=-1`` is the
    paper's printed equation (see the module docstring)."""
    m, px, py, yaw = params[:4]
    C = params[4] if len(params) > 4 else 0.0
    c, sn = np.cos(yaw), np.sin(yaw)
    d = m * s.count_rate
    vl = C * s.speed ** 2 * s.omega
    r = np.empty((len(d), 2))
    r[:, 0] = c * d - sn * vl - s.v_gt[:, 0] + lever_sign * s.omega * py
    r[:, 1] = sn * d + c * vl - s.v_gt[:, 1] - lever_sign * s.omega * px
    return r.ravel()


def jacobian(params, s: CalibrationSamples, lever_sign: float = 1.0) -> np.ndarray:
    """d residuals / d (m, x, y, yaw[, C]), shape (2N, len(params))."""
    m, px, py, yaw = params[:4]
    C = params[4] if len(params) > 4 else 0.0
    c, sn = np.cos(yaw), np.sin(yaw)
    n = len(s.count_rate)
    cr, om = s.count_rate, s.omega
    d = m * cr
    u2 = s.speed ** 2
    vl = C * u2 * om
    J = np.zeros((n, 2, len(params)))
    J[:, 0, 0] = c * cr
    J[:, 1, 0] = sn * cr
    J[:, 1, 1] = -lever_sign * om
    J[:, 0, 2] = lever_sign * om
    J[:, 0, 3] = -sn * d - c * vl
    J[:, 1, 3] = c * d - sn * vl
    if len(params) > 4:
        J[:, 0, 4] = -sn * u2 * om
        J[:, 1, 4] = c * u2 * om
    return J.reshape(2 * n, len(params))


def _x_scale(x):
    return np.array([X_SCALE[0] * abs(x[0]), *X_SCALE[1:len(x)]])


def _solve(s, x0, loss, f_scale, lever_sign, held=()):
    """The robust fit from ``x0`` (parameters ``held``: indices kept at their ``x0`` values). A compliance (5th parameter) is bounded to C <= 0: a rear axle that
    carries the centripetal force slides out of the turn (``residuals``' lateral term ``C u^2
    omega`` is left-positive, so outward is C < 0); an inward fit is a lever-arm trade-off on drives
    whose turns do not separate the two (measured: corr(y, C) 0.99 on the campus route, +0.17 deg
    per m/s^2 and the forward lever arm 9 cm off; bounded: 0 and 2 cm)."""
    x0 = np.asarray(x0, float)
    bounds = (-np.inf, np.r_[np.full(4, np.inf), 0.0]) if len(x0) > 4 else (-np.inf, np.inf)
    if len(x0) > 4:
        x0 = np.r_[x0[:4], min(x0[4], 0.0)]
    if not held:
        return _solve_free(residuals, jacobian, s, x0, loss, f_scale, lever_sign, bounds, _x_scale(x0))
    free = np.setdiff1d(np.arange(len(x0)), held)
    full = x0.copy()

    def expand(xf):
        full[free] = xf
        return full
    sol = _solve_free(lambda xf, *a: residuals(expand(xf), *a), lambda xf, *a: jacobian(expand(xf), *a)[:, free],
                      s, x0[free], loss, f_scale, lever_sign,
                      (bounds[0], np.broadcast_to(bounds[1], x0.shape)[free]), _x_scale(x0)[free])
    sol.x = expand(sol.x).copy()
    return sol


def _solve_free(fun, jac, s, x0, loss, f_scale, lever_sign, bounds, x_scale):
    kw = dict(args=(s, lever_sign), jac=jac, x_scale=x_scale, method="trf", f_scale=f_scale, bounds=bounds)
    if loss == "cauchy":           # non-convex: start it from the convex-ish soft_l1 solution
        x0 = least_squares(fun, x0, loss="soft_l1", **kw).x
    return least_squares(fun, x0, loss=loss, **kw)


def _robust_weights(r, loss, f_scale):
    """IRLS weights rho'(z) (z = (r / f_scale)^2) of scipy's losses."""
    z = (r / f_scale) ** 2
    if loss == "linear":
        return np.ones_like(z)
    if loss == "soft_l1":
        return 1.0 / np.sqrt(1.0 + z)
    if loss == "huber":
        return np.where(z <= 1.0, 1.0, 1.0 / np.sqrt(np.maximum(z, 1.0)))
    if loss == "cauchy":
        return 1.0 / (1.0 + z)
    raise ValueError(loss)


@dataclass
class CalibrationResult:
    calibration: Calibration
    std: dict                    # reported std (block bootstrap, see the module docstring)
    residual_rms: float          # m/s, all residual components
    residual_rms_lateral: float  # m/s, the wheel-lateral component alone
    n_windows: int
    cost: float
    std_formal: dict = field(default_factory=dict)
    std_method: str = "formal"
    loss: str = "linear"
    f_scale: float = 0.05
    window_s: float = 0.2
    min_speed: float = 1.0
    sequences: list = field(default_factory=list)
    n_windows_per_drive: dict = field(default_factory=dict)
    time_offsets: dict = field(default_factory=dict)   # sequence -> {"offset_s", "corr"}
    inlier_fraction: float = 1.0   # windows whose |residual| < 3 f_scale (both components)
    initial: Calibration | None = None
    warnings: list = field(default_factory=list)
    lever_sign: float = 1.0
    std_inflation: dict | float = 1.0   # per parameter: honest_std's small-sample factor times the cut-covariance
                                        # factor 1 / sqrt(1 - corr / block) (block_s='auto'); 1: formal std
    block_s: float | None = None   # bootstrap block length used [s]
    correlation_s: float | None = None   # residual correlation length block_length found [s]
    compliance: float | None = None      # fitted rear cornering compliance [rad per m/s^2] (nuisance)
    wheel_z: dict = field(default_factory=dict)   # sequence -> wheel height used [m] (None: planar lever arm)
    gyro_scale_fit: GyroScaleFit | None = None  # ogfg.gyro_scale.fit_gyro_scale, or None (no GT yaw rate)
    initial_gyro_scale: float = 1.0      # the drives' gyro_scale the fit measured against

    def fit_dict(self) -> dict:
        """What ``save_result`` writes under ``fit:`` besides the calibration itself."""
        return {"residual_rms_mps": self.residual_rms, "residual_rms_lateral_mps": self.residual_rms_lateral,
                "n_windows": self.n_windows, "window_s": self.window_s, "min_speed_mps": self.min_speed,
                "loss": self.loss, "f_scale_mps": self.f_scale, "inlier_fraction": self.inlier_fraction,
                "std_method": self.std_method, "std_formal": self.std_formal, "std_inflation": self.std_inflation,
                "bootstrap_block_s": self.block_s, "residual_correlation_s": self.correlation_s,
                "rear_compliance_rad_per_mps2": self.compliance, "wheel_z_m": dict(self.wheel_z),
                "gyro_yaw_rate_scale": None if self.gyro_scale_fit is None else self.gyro_scale_fit.as_dict(),
                "sequences": list(self.sequences), "n_windows_per_sequence": dict(self.n_windows_per_drive),
                "time_offsets_s": {k: v["offset_s"] for k, v in self.time_offsets.items()},
                "initial": self.initial.to_dict() if self.initial is not None else None,
                "warnings": list(self.warnings)}

    def summary(self, truth: Calibration | None = None) -> str:
        """Human-readable summary (units: %, cm, deg); with ``truth``, the errors against it."""
        c = self.calibration
        sd, sf = self.std, self.std_formal
        m = c.m_per_count
        x, y, yaw = c.T_gt_wheel
        lines = [f"calibration from {len(self.sequences)} sequence(s), {self.n_windows} moving windows of "
                 f"{self.window_s} s (GT speed > {self.min_speed} m/s), loss {self.loss}"
                 + (f" (f_scale {self.f_scale} m/s, {100 * self.inlier_fraction:.1f} % inliers)" if self.loss != "linear" else ""),
                 f"  m_per_count {m:.9f} m  ({1 / m:.2f} counts/m)  std {sd['m_per_count']:.2e} "
                 f"({100 * sd['m_per_count'] / m:.4f} %; formal {100 * sf['m_per_count'] / m:.4f} %)",
                 f"  wheel x {x:+.4f} m  y {y:+.4f} m  std {100 * sd['x']:.2f} / {100 * sd['y']:.2f} cm "
                 f"(formal {100 * sf['x']:.2f} / {100 * sf['y']:.2f} cm)",
                 f"  wheel yaw {np.degrees(yaw):.4f} deg  std {np.degrees(sd['yaw']):.4f} deg "
                 f"(formal {np.degrees(sf['yaw']):.4f} deg)   [std: {self.std_method}]",
                 *compliance_line(self.compliance, sd.get("compliance", 0.0), self.calibration.rear_compliance),
                 *gyro_scale_line(self.gyro_scale_fit, self.initial_gyro_scale, self.calibration.gyro_scale),
                 f"  residual rms {self.residual_rms:.4f} m/s (wheel-lateral {self.residual_rms_lateral:.4f} m/s)"]
        zs = sorted({z for z in self.wheel_z.values() if z})
        if zs:
            lines.append(f"  lever arm 3-D: GT roll / pitch rates with the wheel at z {', '.join(f'{z:+.2f}' for z in zs)} m "
                         "in the GT frame")
        if self.initial is not None:
            i = self.initial
            lines.append(f"  change from the initial values: scale {100 * (m / i.m_per_count - 1):+.3f} %, "
                         f"x {100 * (x - i.T_gt_wheel[0]):+.1f} cm, y {100 * (y - i.T_gt_wheel[1]):+.1f} cm, "
                         f"yaw {np.degrees(yaw - i.T_gt_wheel[2]):+.3f} deg")
        for seq, o in self.time_offsets.items():
            lines.append(f"  {seq}: {self.n_windows_per_drive.get(seq, 0)} windows, encoder clock offset "
                         f"{1000 * o['offset_s']:+.1f} ms (speed correlation {o['corr']:.4f})")
        if truth is not None:
            e = calibration_errors(c, truth)
            lines.append(f"  vs truth (simulator): scale {e['scale_percent']:+.4f} %, lever arm {e['lever_cm']:.2f} cm "
                         f"(x {e['x_cm']:+.2f}, y {e['y_cm']:+.2f}), yaw {e['yaw_deg']:+.4f} deg")
        for w in self.warnings:
            lines.append(f"  warning: {w}")
        return "\n".join(lines)


def calibration_errors(est: Calibration, truth: Calibration) -> dict:
    """Estimated minus true: scale [%], wheel position [cm], yaw [deg]."""
    dx, dy = 100 * (np.asarray(est.T_gt_wheel[:2]) - np.asarray(truth.T_gt_wheel[:2]))
    return {"scale_percent": float(100 * (est.m_per_count / truth.m_per_count - 1)), "x_cm": float(dx),
            "y_cm": float(dy), "lever_cm": float(np.hypot(dx, dy)),
            "yaw_deg": float(np.degrees(se2.wrap(est.T_gt_wheel[2] - truth.T_gt_wheel[2])))}


def block_ids(s: CalibrationSamples, block_s: float) -> np.ndarray:
    """Block index of every window: blocks of ``block_s`` seconds, never spanning two drives."""
    out = np.empty(len(s), np.int64)
    base = 0
    for q in np.unique(s.sequence):
        m = s.sequence == q
        k = (s.stamps[m] - s.stamps[m].min()) // int(block_s * 1e9)
        _, inv = np.unique(k, return_inverse=True)
        out[m] = base + inv
        base += int(inv.max()) + 1
    return out


def window_scores(params, s: CalibrationSamples, loss: str, f_scale: float, lever_sign: float = 1.0) -> np.ndarray:
    """Per-window contributions ``J_i^T W_i r_i`` (N, 4) to the gradient of the robust cost (they
    sum to zero at the solution); their time correlation is what the block bootstrap must keep."""
    r = residuals(params, s, lever_sign)
    J = jacobian(params, s, lever_sign)
    g = J * (_robust_weights(r, loss, f_scale) * r)[:, None]
    return g.reshape(-1, 2, g.shape[1]).sum(axis=1)


def block_length(s: CalibrationSamples, scores: np.ndarray, window_s: float, min_s: float = 20.0,
                 max_variance_bias: float = 0.1) -> tuple[float, float]:
    """Bootstrap block length [s] from the autocorrelation of the window ``scores`` (N, P).

    Non-overlapping blocks of b windows drop the covariances between blocks: the bootstrap
    variance of a sum is low by ``2 sum_k k rho_k / (b (1 + 2 sum_k rho_k))`` (rho_k: the
    autocorrelation at lag k windows, summed over its initial positive run, at most up to Sokal's
    window M >= 5 (1 + 2 sum rho): on non-stationary drives the demeaned scores' noisy negative
    tail, weighted by k, used to cancel a 2 s correlation to 0). b is
    chosen so that this is at most ``max_variance_bias`` (10 %: ~5 % on the std) for every score
    component, and at least ``min_s``. The autocorrelation is computed per drive on the regular
    window grid (stationary windows are gaps: only pairs of moving windows count), by FFT.
    Returns (block length [s], the worst component's correlation length in s,
    :func:`correlation_lengths`)."""
    corr_s = float(np.max(correlation_lengths(s, scores, window_s)))
    return max(min_s, corr_s / max_variance_bias), corr_s


def correlation_lengths(s: CalibrationSamples, scores: np.ndarray, window_s: float) -> np.ndarray:
    """Correlation length ``2 sum k rho_k / (1 + 2 sum rho_k)`` [s] of every score component (P,)
    (:func:`block_length`): blocks of b seconds lose about this / b of the variance."""
    w = int(round(window_s * 1e9))
    cxx = np.zeros((MAX_LAG_WINDOWS, scores.shape[1]))
    cvv = np.zeros(MAX_LAG_WINDOWS)
    for q in np.unique(s.sequence):                       # a loop per drive
        m = s.sequence == q
        idx = (s.lo[m] - s.lo[m].min()) // w
        M = int(idx.max()) + 1
        x = np.zeros((M, scores.shape[1]))
        x[idx] = scores[m] - scores[m].mean(axis=0)
        v = np.zeros(M)
        v[idx] = 1.0
        n = 1 << int(np.ceil(np.log2(2 * M)))
        X, V = np.fft.rfft(x, n, axis=0), np.fft.rfft(v, n)
        L = min(M, MAX_LAG_WINDOWS)
        cxx[:L] += np.fft.irfft(X * X.conj(), n, axis=0)[:L]
        cvv[:L] += np.fft.irfft(V * V.conj(), n)[:L]
    ok = np.rint(cvv) >= 50                                # lags with enough pairs
    lags = int(np.argmin(ok)) if not ok.all() else len(ok)
    rho = cxx[:lags] / np.maximum(np.rint(cvv[:lags]), 1)[:, None]
    rho = rho / rho[0]
    out = np.zeros(rho.shape[1])
    for j in range(rho.shape[1]):                          # a loop per parameter
        tau = 1 + 2 * np.cumsum(rho[1:, j])
        k = np.arange(1, len(tau) + 1)
        stop = np.flatnonzero(k >= 5 * tau)
        Mj = int(stop[0]) + 1 if len(stop) else len(tau)
        neg = np.flatnonzero(rho[1:Mj + 1, j] <= 0)        # the initial positive run only: the noisy
        Mj = int(neg[0]) if len(neg) else Mj                # negative tail, weighted by k, cancelled it
        long_run = max(1 + 2 * rho[1:Mj + 1, j].sum(), 1e-3)
        out[j] = max(2 * float(np.sum(k[:Mj] * rho[1:Mj + 1, j])), 0.0) / long_run * window_s
    return out


def bootstrap_replicates(s: CalibrationSamples, x: np.ndarray, blocks: np.ndarray, loss: str, f_scale: float,
                         n_boot: int = 100, seed: int = 0, lever_sign: float = 1.0, iterations: int = 8) -> np.ndarray:
    """Block-bootstrap replicates ``(n_boot, 4)`` of the fit: each replicate draws as many blocks as
    there are, with replacement; a window then counts as often as its block was drawn (weights).
    All replicates are re-solved at once by iteratively re-weighted Gauss-Newton (the stationary
    points of scipy's robust losses) from the full-data solution ``x``. A replicate still moving after
    ``iterations`` (its blocks barely see a parameter) is NaN: the caller drops it."""
    rng = np.random.default_rng(seed)
    nb = int(blocks.max()) + 1
    draws = rng.integers(0, nb, (n_boot, nb))
    mult = np.zeros((n_boot, nb))
    np.add.at(mult, (np.repeat(np.arange(n_boot), nb), draws.ravel()), 1.0)
    w_win = mult[:, blocks]                                   # (B, N) window multiplicities
    w_res = np.repeat(w_win, 2, axis=1)                       # (B, 2N), residuals are [fwd, lat] pairs
    X = np.tile(np.asarray(x, float), (n_boot, 1))
    # a compliance at the fit's bound C <= 0 (_solve) is held there: the replicates of the rigid model
    free = np.arange(4) if len(x) > 4 and x[4] > -1e-6 else np.arange(len(x))
    for _ in range(iterations):                               # a loop per Gauss-Newton iteration
        R = np.stack([residuals(xb, s, lever_sign) for xb in X])          # (B, 2N)
        J = np.stack([jacobian(xb, s, lever_sign) for xb in X])[:, :, free]   # (B, 2N, free)
        W = w_res * _robust_weights(R, loss, f_scale)
        H = np.einsum("bni,bn,bnj->bij", J, W, J)
        g = np.einsum("bni,bn,bn->bi", J, W, R)
        step = np.zeros_like(X)
        step[:, free] = np.linalg.solve(H, g[..., None])[..., 0]
        # a trust region of 10 typical changes per iteration: a replicate whose blocks barely see a
        # parameter (few turns) otherwise leaps off the ridge of its non-convex robust cost
        step /= np.maximum(1.0, np.abs(step / (10.0 * _x_scale(x))).max(axis=1))[:, None]
        X = X - step
        if np.all(np.abs(step) < 1e-6 * _x_scale(x)):
            break
    else:                                                     # still walking after the iterations: NaN
        X[np.abs(step / _x_scale(x)).max(axis=1) > 1e-3] = np.nan
    return X


def honest_std(replicates: np.ndarray, n_blocks: int, shares: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Std of block-bootstrap ``replicates`` (B, P) made honest for few independent blocks.

    The bootstrap variance of a mean of n blocks is (n - 1) / n of the unbiased one, and the
    estimate's error divided by it follows Student's t, not a normal law. The std is therefore
    multiplied by ``k = sqrt(n / (n - 1)) t_nu(0.975) / 1.96`` so that +-1.96 std is the 95 % t
    interval. With equal blocks nu = n - 1 (k = 1.06 for 30 blocks, 1.22 for 10, 1.44 for 6). When
    a parameter's information sits in a few blocks (the lever arm in the turns, a scale in the fast
    stretches) fewer blocks carry its variance: with ``shares`` (n, P), each block's expected share
    of the parameters' variance (:func:`block_variance_shares`), nu is Welch-Satterthwaite's
    ``(sum v)^2 / sum v^2 - 1`` per parameter. Returns (std (P,), k (P,)).
    """
    from scipy.stats import norm, t
    n = int(n_blocks)
    P = replicates.shape[1]
    if n < 2:
        return np.full(P, np.inf), np.full(P, np.inf)
    if shares is None:
        nu = np.full(P, n - 1.0)
    else:
        v = np.asarray(shares, float)
        nu = np.clip(v.sum(axis=0) ** 2 / np.maximum((v ** 2).sum(axis=0), 1e-300) - 1.0, 1.0, n - 1.0)
    k = np.sqrt(n / (n - 1)) * t.ppf(0.975, nu) / norm.ppf(0.975)
    return np.std(replicates, axis=0, ddof=1) * k, k


def block_variance_shares(H_blocks: np.ndarray, G: np.ndarray | None = None) -> np.ndarray:
    """Expected share of every block in each parameter's variance (n_blocks, P): the diagonal of
    ``H^-1 H_b H^-1`` with H_b the block's information matrix and H their sum (for errors of one
    level; the realised squared influences would understate the spread by the noise's kurtosis).
    With ``G`` (P, M): the shares of the M linear functions ``G^T params`` instead (n_blocks, M)."""
    Hi = np.linalg.inv(H_blocks.sum(axis=0))
    if G is not None:
        Hi = Hi @ np.asarray(G, float)
        return np.einsum("im,bij,jm->bm", Hi, H_blocks, Hi)
    return np.einsum("ij,bjk,ki->bi", Hi, H_blocks, Hi)


def _window_information(s: CalibrationSamples, params, blocks, loss, f_scale, lever_sign=1.0) -> np.ndarray:
    """IRLS information matrices ``sum J^T W J`` of every block (n_blocks, P, P)."""
    J = jacobian(params, s, lever_sign).reshape(len(s), 2, -1)
    w = _robust_weights(residuals(params, s, lever_sign), loss, f_scale).reshape(len(s), 2)
    Hi = np.einsum("nai,na,naj->nij", J, w, J)
    H = np.zeros((int(blocks.max()) + 1,) + Hi.shape[1:])
    np.add.at(H, blocks, Hi)
    return H


def check_fit_options(what: str, loss: str, f_scale: float, std_method: str):
    """InputError (prefixed ``what``) for a robust loss, loss scale or std method the fits do not know."""
    if loss not in ("linear", "soft_l1", "huber", "cauchy"):
        raise InputError(f"{what}: loss must be linear, soft_l1, huber or cauchy, got {loss!r}")
    if not f_scale > 0:
        raise InputError(f"{what}: f_scale must be positive, got {f_scale}")
    if std_method not in ("bootstrap", "formal"):
        raise InputError(f"{what}: std_method must be 'bootstrap' or 'formal', got {std_method!r}")


def calibrate(drives: list[Drive], initial: Calibration | None = None, window_s: float = 0.2,
              min_speed: float = 1.0, loss: str = "cauchy", f_scale: float = 0.05,
              std_method: str = "bootstrap", n_boot: int = 100, block_s: float | str = "auto", seed: int = 0,
              time_offsets: bool = True, lever_sign: float = 1.0, fit_compliance: bool = True,
              wheel_z: float | None = None) -> CalibrationResult:
    """Least-squares wheel calibration over one or many drives (see the module docstring).

    ``initial``: starting values (default: the Boreas defaults of ``ogfg.drive``; the radar
    extrinsic of the result is taken from it, else from the first drive). ``loss``: 'linear',
    'soft_l1', 'huber' or 'cauchy' (scale ``f_scale`` m/s). ``std_method``: 'bootstrap' (block
    bootstrap, ``n_boot`` replicates of ``block_s`` s blocks) or 'formal'. ``time_offsets``:
    estimate the encoder-vs-GT clock offset of every drive (:func:`time_offset`, warns above 20 ms;
    not applied). ``lever_sign=-1`` fits the paper's printed equation (for the sign check only).
    ``fit_compliance``: also fit the rear axle's cornering compliance C (a nuisance; without it a
    real car's side slip in turns, C v^2 omega, biases the forward lever arm by C E[v^2]).
    ``wheel_z``: the wheel axle's height in the GT frame [m] for the 3-D lever-arm term (module
    docstring); default None = each drive's ``GroundTruth.wheel_z``; 0 = the planar model. Drives
    whose GT has no body rates use the planar model (``fit_dict()['wheel_z_m']`` says which)."""
    if not drives:
        raise InputError("calibrate: no drives given")
    check_fit_options("calibrate", loss, f_scale, std_method)
    if not min_speed >= 0:
        raise InputError(f"calibrate: min_speed must be >= 0, got {min_speed}")
    if wheel_z is not None and not np.isfinite(wheel_z):
        raise InputError(f"calibrate: wheel_z must be a finite height in metres, got {wheel_z}")
    parts = [calibration_samples(d, window_s, min_speed, index=i, wheel_z=wheel_z) for i, d in enumerate(drives)]
    s = CalibrationSamples.concatenate(parts)
    names = [d.sequence for d in drives]
    heights = {d.sequence: drive_wheel_z(d, wheel_z) for d in drives}
    per_drive = {}
    for n, p in zip(names, parts):
        per_drive[n] = per_drive.get(n, 0) + len(p)
    warnings = [f"{n}: no moving windows (GT speed > {min_speed} m/s); it does not contribute"
                for n, p in zip(names, parts) if len(p) == 0]
    if wheel_z:
        warnings += [f"{d.sequence}: the GT has no roll / pitch rates: planar lever arm (wheel_z={wheel_z:g} m unused)"
                     for d in drives if d.gt is not None and d.gt.body_rates is None]
    if len(s) < MIN_WINDOWS:
        raise InputError(f"calibrate: only {len(s)} moving windows of {window_s} s (GT speed > {min_speed} m/s) in "
                         f"{', '.join(names)}; need at least {MIN_WINDOWS} (drive more, or lower --min-speed)")
    init = initial or Calibration(notes="Boreas defaults (ogfg.drive)")
    x0 = np.array([init.m_per_count, *init.T_gt_wheel])
    held = ()
    if fit_compliance:
        # a drift's sideways slide looks like a huge compliance, which no robust loss then rejects:
        # the compliance is fitted on the windows away from wheel slip seen by the rigid fit
        rigid = _solve(s, x0, loss, f_scale, lever_sign)
        slip = slip_windows(s, rigid.x, f_scale, lever_sign) if rigid.success else np.zeros(len(s), bool)
        if slip.any() and len(s) - slip.sum() >= MIN_WINDOWS:
            warnings.append(f"{int(slip.sum())} of {len(s)} windows ({100 * slip.mean():.1f} %) left out: within "
                            f"{SLIP_PAD_S:g} s of wheel slip (wheel speed off the GT's by > {3 * f_scale:g} m/s)")
            s = s.subset(~slip)
        lever_std = _lever_std(s, x0, loss, f_scale, lever_sign)
        if lever_std > LEVER_STD_MAX:
            # no slip-free turns (every turn of a short drift drive can be a drift): the lever arm is not
            # observable; held at the initial values rather than fitted to the slides
            held = (1, 2)
            warnings.append(f"the lever arm is not observable from the slip-free windows (formal std "
                            f"{100 * min(lever_std, 1e4):.0f} cm: too few turns without slip): held at the initial "
                            f"values ({x0[1]:+.3f}, {x0[2]:+.3f}) m, no compliance; calibrate on a drive with "
                            "slip-free turns")
            fit_compliance = False
        else:
            x0 = np.append(rigid.x if rigid.success else x0, 0.0)
    sol = _solve(s, x0, loss, f_scale, lever_sign, held)
    if not sol.success or not np.all(np.isfinite(sol.x)) or sol.x[0] <= 0:
        raise InputError(f"calibrate: the fit did not converge ({sol.message}); check the data or --init")
    r = residuals(sol.x, s, lever_sign).reshape(-1, 2)
    rms = float(np.sqrt(np.mean(r ** 2)))
    m, px, py, yaw = sol.x[:4]
    lat = se2.rotate(np.full(len(r), -yaw), r)[:, 1]

    # formal std: (J^T W J)^-1 sigma^2 with the IRLS weights of the loss (held parameters: 0)
    free = np.setdiff1d(np.arange(len(sol.x)), held)
    J = jacobian(sol.x, s, lever_sign)[:, free]
    wts = _robust_weights(r.ravel(), loss, f_scale)
    dof = max(r.size - len(free), 1)
    sigma2 = float(np.sum(wts * r.ravel() ** 2) / dof)
    std_f = np.zeros(len(sol.x))
    try:
        std_f[free] = np.sqrt(np.diag(np.linalg.inv(J.T @ (wts[:, None] * J)) * sigma2))
    except np.linalg.LinAlgError:
        std_f[free] = np.nan
        warnings.append("the normal equations are singular (no turns?): the lever arm is not observable")
    std_formal = {k: float(v) for k, v in zip(PARAM_NAMES, std_f)}
    if held:
        std_method = "formal"          # the block bootstrap's machinery assumes every parameter is free

    method = "formal"
    std = dict(std_formal)
    inflation, corr_s, used_block = 1.0, None, None
    if std_method == "bootstrap":
        used_block, corr_p = block_s, None
        if block_s == "auto":
            scores = window_scores(sol.x, s, loss, f_scale, lever_sign)
            used_block, corr_s = block_length(s, scores, window_s)
            corr_p = correlation_lengths(s, scores, window_s)
            span = max(float(np.ptp(s.stamps[s.sequence == q])) * 1e-9 for q in np.unique(s.sequence))
            total = sum(float(np.ptp(s.stamps[s.sequence == q])) * 1e-9 for q in np.unique(s.sequence))
            cap = max(total / MIN_BOOT_BLOCKS, 20.0)
            if used_block > cap:
                used_block = min(cap, span)
                if corr_s / used_block > 0.25:
                    warnings.append(f"the residuals are correlated over ~{corr_s:.0f} s: blocks of {used_block:.0f} s "
                                    f"(for {MIN_BOOT_BLOCKS} blocks) miss ~{100 * corr_s / used_block:.0f} % of the "
                                    "variance, the std may be optimistic (calibrate on longer or more drives)")
        blocks = block_ids(s, used_block)
        nb = int(blocks.max()) + 1
        if nb < MIN_BOOT_BLOCKS_ANY:
            warnings.append(f"only {nb} blocks of {used_block:.0f} s: no block bootstrap, the std are the formal "
                            "ones (optimistic for time-correlated errors)")
        else:
            reps = bootstrap_replicates(s, sol.x, blocks, loss, f_scale, n_boot, seed, lever_sign)
            lost = np.isnan(reps).any(axis=1)
            if lost.any():
                warnings.append(f"{int(lost.sum())} of {n_boot} bootstrap replicates did not converge (their blocks "
                                "barely see the lever arm): left out of the std")
                reps = reps[~lost]
            shares = block_variance_shares(_window_information(s, sol.x, blocks, loss, f_scale, lever_sign))
            sd, kk = honest_std(reps, nb, shares)
            if corr_p is not None:       # the covariance the blocks cut, to first order (at most half)
                kk = kk / np.sqrt(1.0 - np.minimum(corr_p / used_block, 0.5))
                sd = np.std(reps, axis=0, ddof=1) * kk
            std = {k: float(v) for k, v in zip(PARAM_NAMES, sd)}
            inflation = {k: float(v) for k, v in zip(PARAM_NAMES, kk)}
            method = (f"block bootstrap ({n_boot} replicates, {nb} blocks of {used_block:.0f} s"
                      + (f" from the residual correlation of {corr_s:.1f} s" if corr_s is not None else "")
                      + f"; small-sample and cut-covariance factors {min(kk):.2f}-{max(kk):.2f})")
            if nb < MIN_BOOT_BLOCKS:
                warnings.append(f"only {nb} blocks of {used_block:.0f} s: the std rests on few independent blocks "
                                f"(inflated x{min(kk):.2f}-{max(kk):.2f})")

    inlier = np.all(np.abs(r) < 3 * f_scale, axis=1)
    offsets = {}
    if time_offsets:
        cal_fit = Calibration(m, (px, py, yaw))
        for i, d in enumerate(drives):            # a loop per drive
            sel = (s.sequence == i) & inlier
            if sel.sum() < 20:
                continue
            off, rho = time_offset(d, calib=cal_fit, centres=s.stamps[sel], wheel_z=heights[d.sequence])
            offsets[d.sequence] = {"offset_s": off, "corr": rho}
            if abs(off) > TIME_OFFSET_WARN_S:
                warnings.append(f"{d.sequence}: encoder clock offset {1000 * off:+.0f} ms against the GT "
                                f"(> {1000 * TIME_OFFSET_WARN_S:.0f} ms): the calibration absorbs part of it; "
                                "check the stamps")
    inl = float(np.mean(inlier))
    radar = init.T_gt_radar if init.T_gt_radar is not None else drives[0].calib.T_gt_radar
    zs = sorted({z for z in heights.values() if z})
    lever = (f"3-D lever arm (wheel z {', '.join(f'{z:+.2f}' for z in zs)} m)" if zs else "planar lever arm")
    gs0 = drives[0].calib.gyro_scale
    gfit = fit_gyro_scale(drives)
    cal = Calibration(m, (px, py, yaw), radar, std={k: std[k] for k in PARAM_NAMES[:4]},
                      notes=f"ogfg calibrate: {len(drives)} drive(s) ({', '.join(names)}), {len(s)} windows of "
                            f"{window_s} s, loss {loss}, {lever}, residual rms {rms:.4f} m/s, std: {method}",
                      rear_compliance=written_compliance(float(sol.x[4]) if fit_compliance else None,
                                                         std.get("compliance", 0.0)),
                      gyro_scale=written_gyro_scale(gs0, gfit.scale if gfit else None, gfit.std if gfit else 0.0))
    if gfit is not None:
        warnings.extend(gfit.warnings())
    return CalibrationResult(cal, std, rms, float(np.sqrt(np.mean(lat ** 2))), len(s), float(sol.cost),
                             std_formal, method, loss, f_scale, window_s, min_speed, names, per_drive, offsets,
                             inl, init, warnings, lever_sign, inflation,
                             None if used_block is None else float(used_block), corr_s,
                             float(sol.x[4]) if fit_compliance else None, heights, gfit, gs0)


def written_compliance(C: float | None, std: float) -> float:
    """The rear cornering compliance a calibration writes (``Calibration.rear_compliance``): the fit
    when it is significant (``|C| >= COMPLIANCE_SIGNIFICANCE std``), else 0 -- rigid tyres (an
    insignificant C would only add its noise to OG; the summary says which). ``C`` None: not fitted."""
    if not C:
        return 0.0
    return float(C) if not std > 0 or abs(C) >= COMPLIANCE_SIGNIFICANCE * std else 0.0


def compliance_line(C: float | None, std: float, written: float) -> list:
    """The summary line of a fitted compliance (none when it was not fitted)."""
    if C is None:
        return []
    what = ("written as rear_compliance: OG and the smoother use it" if written else
            f"not significant (< {COMPLIANCE_SIGNIFICANCE:g} std): rigid tyres written")
    return [f"  rear cornering compliance {np.degrees(C):+.3f} deg per m/s^2 (std {np.degrees(std):.3f}; side slip "
            f"in turns, {what})"]


def save_result(result: CalibrationResult, path) -> Path:
    """Write the calibration (``Calibration.to_dict``: m_per_count, wheel, radar, std, notes) plus a
    ``fit:`` block (residual RMS, windows, loss, formal std, clock offsets). YAML, or JSON for
    ``*.json``; ``Calibration.load`` reads it back (it ignores ``fit``)."""
    path = Path(path)
    d = result.calibration.to_dict()
    d["fit"] = _plain(result.fit_dict())
    if path.parent and not path.parent.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".json":
        path.write_text(json.dumps(d, indent=2) + "\n")
    else:
        import yaml
        path.write_text(yaml.safe_dump(d, sort_keys=False))
    return path


def _plain(x):
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    return x


def time_offset(drive: Drive, calib: Calibration | None = None, max_offset_s: float = 1.0,
                step_s: float = 0.005, centres: np.ndarray | None = None,
                wheel_z: float | None = None) -> tuple[float, float]:
    """Clock offset [s] to add to the encoder stamps that best aligns the encoder speed with the GT
    (cross-correlation; a loop over the ``step_s`` candidate offsets, parabolic refinement of the
    peak), and the peak correlation coefficient.

    Both speeds are 0.2 s means (encoder: count difference; GT: the exact mean of the piecewise-
    linear signal), at ``centres`` (int64 ns, e.g. the slip-free calibration windows; default: a
    20 Hz grid over the overlap). With ``calib``, the encoder speed is compared with the signed GT
    velocity of the wheel point along the wheel axis (lever arm included, 3-D with ``wheel_z`` as
    in :func:`calibrate`); without, with the GT speed. Slip (a locked or spinning wheel) biases the
    estimate: pass slip-free ``centres``."""
    gt = drive.gt
    if gt is None:
        raise InputError(f"{drive.sequence}: time offset needs ground truth")
    ref = gt.trajectory.stamps
    tg = (ref - ref[0]) * 1e-9
    if calib is not None and gt.body_velocity is not None and gt.yaw_rate is not None:
        px, py, yaw = calib.T_gt_wheel
        vp = gt_velocity_at_wheel_height(gt, drive_wheel_z(drive, wheel_z)) + gt.yaw_rate[:, None] * np.array([-py, px])
        v_ref = se2.rotate(np.full(len(vp), -yaw), vp)[:, 0]
    elif gt.body_velocity is not None:
        v_ref = np.linalg.norm(gt.body_velocity, axis=1)
    else:
        v_ref = np.linalg.norm(np.gradient(gt.trajectory.xy, tg, axis=0), axis=1)
    te = (drive.encoder.stamps - ref[0]) * 1e-9
    lo_t, hi_t = max(te[0], tg[0]) + max_offset_s + 0.2, min(te[-1], tg[-1]) - max_offset_s - 0.2
    if centres is None:
        grid = np.arange(lo_t, hi_t, 0.05)
    else:
        grid = (np.asarray(centres, np.int64) - ref[0]) * 1e-9
        grid = grid[(grid > lo_t) & (grid < hi_t)]
    if len(grid) < 20:
        raise InputError(f"{drive.sequence}: encoder and GT overlap too briefly for a clock-offset estimate")
    c = drive.encoder.counts.astype(float)
    v_enc = (np.interp(grid + 0.1, te, c) - np.interp(grid - 0.1, te, c)) / 0.2
    v_enc = v_enc - v_enc.mean()
    # v_ref averaged over the same 0.2 s as the encoder difference: differences of its integral
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (v_ref[1:] + v_ref[:-1]) * np.diff(tg))])
    offs = np.arange(-max_offset_s, max_offset_s + 1e-12, step_s)
    rho = np.full(len(offs), -2.0)
    for i, off in enumerate(offs):         # a loop per candidate offset
        v = (np.interp(grid + off + 0.1, tg, cum) - np.interp(grid + off - 0.1, tg, cum)) / 0.2
        v = v - v.mean()
        rho[i] = float(np.dot(v_enc, v) / (np.linalg.norm(v_enc) * np.linalg.norm(v) + 1e-12))
    k = int(np.argmax(rho))
    off = float(offs[k])
    if 0 < k < len(offs) - 1:
        a, b, cc = rho[k - 1], rho[k], rho[k + 1]
        den = a - 2 * b + cc
        if den < 0:
            off += float(0.5 * (a - cc) / den * step_s)
    return off, float(rho[k])


def simulated_truth(seq_dir) -> Calibration | None:
    """The true calibration of a folder written by the simulator (``truth/meta.yaml`` +
    ``calib/ogfg_calib.yaml``), else None. For printing calibration errors only."""
    seq = Path(seq_dir)
    f = seq / "calib" / "ogfg_calib.yaml"
    if not ((seq / "truth" / "meta.yaml").is_file() and f.is_file()):
        return None
    try:
        c = Calibration.load(f)
    except (OSError, ValueError):
        return None
    return c if "TRUE calibration" in c.notes else None
