"""Sensor checks against ground truth, before anything is estimated: the gyro's scale and the encoder
and IMU clocks. A gyro logged in deg/s gave 84 % with no warning; an IMU clock 0.5 s late gave 2.37 %
instead of 0.86 % and thousands of slip flags. When GT is present these are measured, and the run
is refused (``InputError`` with the measured value and the option that corrects it) or warned about:

* **gyro scale** ``s``: least-squares slope (with intercept: the bias) of the yaw rate OG integrates
  (:func:`og_yaw_rate`: times the calibration's ``gyro_scale``, levelled on a tilted IMU -- the raw z
  axis of a 15 deg mount reads cos(15 deg) = 3.4 % low, which the alignment already undoes) on the GT
  yaw rate over the samples where the vehicle turns (``|w_GT| > 0.05 rad/s``), the IMU clock first
  aligned by the measured lag (20 ms tilts the slope by ~0.3 %). Warn beyond ``GYRO_SCALE_WARN``
  (0.3 %: a MEMS gyro's scale error costs ~0.4 % per 1 %, and ``ogfg calibrate`` corrects it), refuse beyond ``GYRO_SCALE_REFUSE`` (20 %: wrong units, e.g. deg/s gives
  57.3, or a wrong axis);
* **clocks**: the lag maximising the correlation of the gyro yaw rate with the GT yaw rate (IMU), and
  of the wheel speed with the GT speed of the wheel point (encoder), on a 100 Hz grid (10 ms
  resolution); positive = the sensor's stamps are late. Warn beyond ``CLOCK_WARN_S`` (20 ms), refuse
  beyond ``CLOCK_REFUSE_S`` (0.1 s);
* **wheel yaw**: the direction of the wheel point's GT velocity (``v_GT + w x p`` in the wheel
  frame) on straight, moving samples (``|w_GT| < 0.02 rad/s``, > 3 m/s: no compliance, no lever arm)
  is the wheel's rolling axis: its median angle to the calibration's axis is the yaw error. On the
  leaderboard a yaw error conjugates every relative pose: ~1.5 % translation error per degree
  (0.55 deg: 0.03 -> 0.83 % on the simulated replay). Warn beyond ``WHEEL_YAW_WARN_DEG`` (0.2 deg).
  Measured on the real Boreas GT with the Boreas default wheel pose (yaw 90 deg): -0.42 deg (this
  median; -0.55 +- 0.03 deg by the regression of ``experiments/compliance_real.py``).

:func:`apply_corrections` applies a gyro scale and clock offsets (the ``--gyro-scale``,
``--imu-time-offset`` and ``--encoder-time-offset`` options); corrected inputs pass the checks. GT
with positions only (GNSS fixes) has no yaw rate: then nothing is checked, and the report says so.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .drive import Drive
from .errors import InputError

GYRO_SCALE_WARN = 0.003
GYRO_SCALE_REFUSE = 0.2
CLOCK_WARN_S = 0.02
CLOCK_REFUSE_S = 0.1
TURNING = 0.05          # rad/s: samples used for the gyro scale
WHEEL_YAW_WARN_DEG = 0.2
STRAIGHT = 0.02         # rad/s: |GT yaw rate| below which a sample counts as straight (wheel yaw check)
STRAIGHT_MIN_SPEED = 3.0  # m/s
GRID_S = 0.01           # s: grid of the clock cross-correlation
MAX_LAG_S = 5.0


def lag_s(a, b, dt, max_lag_s=30.0, min_corr=0.8) -> float | None:
    """Lag tau (s) maximising the Pearson correlation of b(t) with a(t - tau) over the overlap, both
    sampled every ``dt`` s (sums by FFT and cumulative sums, vectorised over lags); None unless the
    peak correlation exceeds ``min_corr`` (flat or unrelated signals)."""
    a = np.asarray(a, float) - np.mean(a)
    b = np.asarray(b, float) - np.mean(b)
    n = len(a)
    k = int(min(max_lag_s, 0.25 * n * dt) / dt)
    if n < 10 or np.std(a) == 0 or np.std(b) == 0:
        return None
    nfft = 1 << int(np.ceil(np.log2(2 * n)))
    xc = np.fft.irfft(np.fft.rfft(b, nfft) * np.conj(np.fft.rfft(a, nfft)), nfft)
    m = np.arange(-k, k + 1)
    s_ab = xc[m % nfft]                          # sum_i a[i] b[i + m] over the overlap
    L = n - np.abs(m)
    ca, cb = np.concatenate([[0], np.cumsum(a)]), np.concatenate([[0], np.cumsum(b)])
    ca2, cb2 = np.concatenate([[0], np.cumsum(a * a)]), np.concatenate([[0], np.cumsum(b * b)])
    a0, a1 = np.maximum(-m, 0), n - np.maximum(m, 0)       # a[i] with i in [a0, a1), b[i + m]
    b0, b1 = a0 + m, a1 + m
    sa, sb = ca[a1] - ca[a0], cb[b1] - cb[b0]
    va = (ca2[a1] - ca2[a0]) - sa * sa / L
    vb = (cb2[b1] - cb2[b0]) - sb * sb / L
    with np.errstate(invalid="ignore", divide="ignore"):
        r = (s_ab - sa * sb / L) / np.sqrt(va * vb)
    r = np.where(np.isfinite(r), r, -np.inf)
    i = int(np.argmax(r))
    return float(m[i] * dt) if r[i] > min_corr else None


def _gt_usable(drive: Drive) -> bool:
    gt = drive.gt
    return gt is not None and gt.yaw_rate is not None and gt.body_velocity is not None and len(gt.stamps) > 100


def _grid(drive: Drive, *stamp_sets):
    lo = max(int(s[0]) for s in stamp_sets)
    hi = min(int(s[-1]) for s in stamp_sets)
    return np.arange(lo, hi, int(GRID_S * 1e9), dtype=np.int64)


def _at(stamps, values, q):
    t0 = int(q[0])
    return np.interp((q - t0).astype(float), (np.asarray(stamps, np.int64) - t0).astype(float), values)


def og_yaw_rate(drive: Drive, bias_params=None) -> np.ndarray:
    """The yaw rate OG integrates with ``bias_params`` (``ogfg.og.BiasParams``, default the defaults:
    the user's IMU options, e.g. ``--imu-tilt``, decide what OG integrates), at the IMU stamps [rad/s,
    bias included]: the gyro times the calibration's ``gyro_scale``, levelled by the IMU alignment on
    a tilted IMU (its z axis alone would see cos(tilt) of the yaw rate, 3.4 % low at 15 deg)."""
    from .og import BiasParams, bias_and_standstill
    return bias_and_standstill(drive, bias_params or BiasParams())[2].yaw_rate


def turning_rates(drive: Drive, yaw_rate=None):
    """(grid stamps, GT yaw rate, gyro yaw rate) on a common grid where the GT turns (|rate| > TURNING),
    ``yaw_rate`` at the IMU stamps (default the gyro z axis as logged); None: no usable GT or fewer
    than 100 turning samples."""
    if not _gt_usable(drive):
        return None
    g = _grid(drive, drive.imu.stamps, drive.gt.stamps)
    if len(g) < 100:
        return None
    w_gt = _at(drive.gt.stamps, drive.gt.yaw_rate, g)
    w = _at(drive.imu.stamps, drive.imu.yaw_rate if yaw_rate is None else yaw_rate, g)
    turn = np.abs(w_gt) > TURNING
    if turn.sum() < 100:
        return None
    return g[turn], w_gt[turn], w[turn]


def synced_turning_rates(drive: Drive, bias_params=None):
    """(IMU lag [s] or None, :func:`turning_rates` of the yaw rate OG integrates with ``bias_params``)
    with the IMU clock first aligned by that lag (:func:`imu_lag`): a late IMU tilts the slope (20 ms:
    +0.26 %). What the run check and ``ogfg calibrate``'s gyro-scale fit measure."""
    lag = imu_lag(drive)
    synced = apply_corrections(drive, imu_time_offset_s=lag) if lag else drive
    return lag, turning_rates(synced, og_yaw_rate(synced, bias_params))


def gyro_scale(drive: Drive, yaw_rate=None, turning=None) -> float | None:
    """Slope of the gyro yaw rate (``yaw_rate`` at the IMU stamps, default the z axis as logged) on the
    GT yaw rate while turning, with an offset (the bias) (None: too little turning); ``turning``: the
    samples of :func:`turning_rates` when already at hand."""
    tr = turning_rates(drive, yaw_rate) if turning is None else turning
    if tr is None:
        return None
    _, w_gt, w = tr
    A = np.column_stack([w_gt, np.ones(len(w_gt))])
    return float(np.linalg.lstsq(A, w, rcond=None)[0][0])


def imu_lag(drive: Drive) -> float | None:
    """How late the IMU stamps are against the GT [s] (gyro yaw rate vs GT yaw rate)."""
    if not _gt_usable(drive):
        return None
    g = _grid(drive, drive.imu.stamps, drive.gt.stamps)
    if len(g) < 1000:
        return None
    return lag_s(_at(drive.gt.stamps, drive.gt.yaw_rate, g), _at(drive.imu.stamps, drive.imu.yaw_rate, g),
                 GRID_S, MAX_LAG_S)


def encoder_lag(drive: Drive) -> float | None:
    """How late the encoder stamps are against the GT [s] (wheel speed vs GT speed of the wheel point)."""
    if not _gt_usable(drive):
        return None
    from .readers.boreas import _gt_wheel_velocity
    enc = drive.encoder
    g = _grid(drive, enc.stamps, drive.gt.stamps)
    if len(g) < 1000:
        return None
    dist = _at(enc.stamps, enc.counts.astype(float), g) * drive.calib.m_per_count
    v = np.gradient(dist, GRID_S)
    v_gt = _gt_wheel_velocity(drive.gt, drive.calib, g)[:, 0]
    return lag_s(v_gt, v, GRID_S, MAX_LAG_S)


def wheel_yaw_error(gt, calib) -> float | None:
    """Yaw error [rad] of ``calib``'s wheel axis against GT (module docstring): median angle of the
    wheel point's GT velocity in the wheel frame on straight moving samples (None: fewer than 100)."""
    from .readers.boreas import _gt_wheel_velocity
    if gt is None or gt.yaw_rate is None or gt.body_velocity is None:
        return None
    v = _gt_wheel_velocity(gt, calib)
    ok = (np.abs(gt.yaw_rate) < STRAIGHT) & (v[:, 0] > STRAIGHT_MIN_SPEED)
    if ok.sum() < 100:
        return None
    return float(np.median(np.arctan2(v[ok, 1], v[ok, 0])))


def check_drive(drive: Drive, bias_params=None) -> tuple[dict, list[str]]:
    """Measure the gyro scale (of the yaw rate OG integrates with ``bias_params``: :func:`og_yaw_rate`)
    and the clocks against GT (module docstring). Returns (measured values, warnings); raises
    InputError when a value is beyond its refusal limit."""
    name = drive.sequence
    if drive.gt is None:
        return {}, []
    if not _gt_usable(drive):
        return {}, ["ground truth without yaw rate / velocities (positions only): gyro scale and sensor clocks "
                    "not checked against it"]
    lag, turning = synced_turning_rates(drive, bias_params)
    vals = {"gyro_scale": gyro_scale(drive, turning=turning), "imu_lag_s": lag,
            "encoder_lag_s": encoder_lag(drive)}
    dy = wheel_yaw_error(drive.gt, drive.calib)
    vals["wheel_yaw_error_deg"] = None if dy is None else float(np.degrees(dy))
    warns = []
    if dy is not None and abs(np.degrees(dy)) > WHEEL_YAW_WARN_DEG:
        warns.append(f"the wheel point's GT velocity runs {np.degrees(dy):+.2f} deg off the calibration's rolling axis "
                     f"(wheel yaw {np.degrees(drive.calib.T_gt_wheel[2]):.2f} deg; the GT says "
                     f"{np.degrees(drive.calib.T_gt_wheel[2] + dy):.2f}): on the leaderboard that costs ~"
                     f"{1.5 * abs(np.degrees(dy)):.1f} % translation error; ogfg calibrate fits the yaw")
    s = vals["gyro_scale"]
    if s is not None and abs(s - 1) > GYRO_SCALE_REFUSE:
        hint = " (logged in deg/s?)" if abs(s - np.degrees(1.0)) < 0.05 * np.degrees(1.0) else \
            " (logged in rad/s but read as deg/s?)" if abs(s - np.radians(1.0)) < 0.05 * np.radians(1.0) else ""
        raise InputError(f"{name}: {drive.imu.source or 'gyro'}: the gyro yaw rate is {s:.4g} x the ground truth's"
                         f"{hint}; pass --gyro-scale {1 / s:.6g} to correct it")
    if s is not None and abs(s - 1) > GYRO_SCALE_WARN:
        warns.append(f"gyro scale {s:.4f} against the GT yaw rate ({100 * (s - 1):+.2f} %): a scale-factor error "
                     f"(~0.4 % translation error per 1 % on simulated drives with turns); ogfg calibrate writes "
                     f"the correction (gyro_scale), --gyro-scale {1 / s:.6g} applies it to one run")
    for key, what, opt, src in (("imu_lag_s", "IMU", "--imu-time-offset", drive.imu.source),
                                ("encoder_lag_s", "encoder", "--encoder-time-offset", drive.encoder.source)):
        lag = vals[key]
        if lag is None:
            continue
        msg = (f"{src or what}: the {what} stamps are {abs(lag):.3f} s {'late' if lag > 0 else 'early'} against the "
               f"ground truth (cross-correlation); pass {opt} {lag:g} to correct them")
        if abs(lag) > CLOCK_REFUSE_S:
            raise InputError(f"{name}: {msg}")
        if abs(lag) > CLOCK_WARN_S:
            warns.append(msg)
    return vals, warns


def apply_corrections(drive: Drive, gyro_scale: float | None = None, imu_time_offset_s: float | None = None,
                      encoder_time_offset_s: float | None = None, rigid_tyres: bool = False) -> Drive:
    """A copy of ``drive`` with the gyro scaled by ``gyro_scale`` and the IMU / encoder stamps moved
    earlier by their offsets [s] (the values :func:`check_drive` measures); ``rigid_tyres``: the
    calibration's cornering compliance set to 0 (the paper's OG on a calibrated car, ``--rigid-tyres``)."""
    imu, enc = drive.imu, drive.encoder
    if gyro_scale is not None:
        if not (np.isfinite(gyro_scale) and gyro_scale > 0):
            raise InputError(f"--gyro-scale must be a positive number, got {gyro_scale!r}")
        imu = dataclasses.replace(imu, gyro=imu.gyro * gyro_scale, source=f"{imu.source} x {gyro_scale:g}")
    if imu_time_offset_s:
        imu = dataclasses.replace(imu, stamps=imu.stamps - int(round(imu_time_offset_s * 1e9)),
                                  source=f"{imu.source} shifted {-imu_time_offset_s:+g} s")
    encs = drive.encoders
    if encoder_time_offset_s:        # OG's wheel and every individual wheel (one wheel clock)
        def shift(e):
            return dataclasses.replace(e, stamps=e.stamps - int(round(encoder_time_offset_s * 1e9)),
                                       source=f"{e.source} shifted {-encoder_time_offset_s:+g} s")
        enc, encs = shift(enc), tuple(shift(e) for e in encs)
    calib = drive.calib
    if rigid_tyres and calib.rear_compliance:
        calib = dataclasses.replace(calib, rear_compliance=0.0,
                                    notes=f"{calib.notes}; rigid tyres (--rigid-tyres)".lstrip("; "))
    return dataclasses.replace(drive, imu=imu, encoder=enc, encoders=encs, calib=calib)
