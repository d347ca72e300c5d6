"""Sensor models: 200 Hz IMU (3-axis gyro + accelerometer, Applanix frame) and the wheel encoder.

IMU (by default in the GT / Applanix frame, z up; specific force with gravity removed, as Boreas
``imu.csv``): ``gyro = omega_true + b_g(t) + n_g``, ``accel = a_true + b_a(t) + n_a`` with
``b(t) = b_0 + random walk`` and white noise of density N: per-sample sigma ``N / sqrt(dt)``.
``omega_true`` is the GT frame's 3-axis body rate, ``a_true`` its 3-D kinematic acceleration in
its own axes (both planar on flat ground).

Options (all off by default; :class:`ImuParams`):

* ``gravity=True``: the specific force includes gravity, ``f = C_enu_imu^T (a_world + [0, 0, g])``
  (at rest on level ground +9.81 m/s^2 on z), as raw IMUs, ROS ``sensor_msgs/Imu`` and DMUs give it;
* gyro scale-factor errors (``gyro_scale`` fixed or ``gyro_scale_sigma`` drawn, per axis) and axis
  non-orthogonality (``gyro_misalignment_sigma``: the six off-diagonal terms of the sensitivity
  matrix ``M = I + diag(scale) + offdiag``): ``gyro = M omega_true + b + n``. Realistic: 0.1-0.5 %
  and ~0.1 deg (1.7e-3 rad) for consumer MEMS (datasheets: BMI088 +-0.5 % scale, ICM-42688-P
  +-0.5 %, cross-axis ~1 %), ~100-300 ppm for tactical FOG units;
* a scale that is not one constant (what ``Calibration.gyro_scale`` assumes): ``gyro_scale_asymmetry``
  (positive rates scaled by 1 + a/2, negative by 1 - a/2) and ``gyro_scale_warmup`` (the scale
  changes by this after power-on, ``1 - exp(-t / gyro_warmup_tau_s)``: a temperature-sensitive MEMS
  part warming up); the simulator's true calibration keeps 1 / M[2, 2], the power-on mean;
* vibration (:class:`VibrationParams`): engine idle at standstill and road vibration growing with
  speed, added to the true signals;
* ``mount_rpy`` (roll, pitch, yaw) [rad]: the IMU's axes in the GT frame, ``C_gt_imu = Rz(yaw)
  Ry(pitch) Rx(roll)`` (rotations about the GT frame's own axes, active); the whole measurement is
  rotated, ``v_imu = C_gt_imu^T v_level`` (biases, noise and scale errors are drawn in the level
  frame: equivalent in distribution, and a mounted drive is an exact rotation of the level one
  with the same seed);
* ``time_offset_s``: the IMU stamps are late by this against the true time (``stamp = t + offset``,
  rounded to 1 ns).

The encoder (:class:`EncoderParams`) adds a speed-dependent rolling radius (centrifugal tyre growth,
``r(v) = r0 (1 + k (v / 30 m/s)^2)``, ``tyre_growth`` = k, 1-3e-3 for passenger tyres: at speed fewer
counts per metre) and a ``time_offset_s`` of its stamps.

Default noise levels: automotive-grade 6-axis MEMS IMU (datasheet-class numbers, typical values):

=========================  ================================  ==========================================
quantity                   default                           sources (typical datasheet values)
=========================  ================================  ==========================================
gyro white noise (ARW)     0.004 deg/s/sqrt(Hz)              TDK ICM-42688-P 0.0028, ST LSM6DSV 0.0028,
                           = 7.0e-5 rad/s/sqrt(Hz)           ADI ADIS16470 0.008 (rms rate noise
                           = 0.24 deg/sqrt(h)                density), Bosch BMI088 0.014
                                                             deg/s/sqrt(Hz); automotive yaw-rate
                                                             sensors ~0.004-0.02 deg/s/sqrt(Hz)
gyro turn-on bias          sigma 0.1 deg/s per axis          residual zero-rate offset after board
                           (1.7e-3 rad/s)                    calibration (raw ZRO is +-0.5..1 deg/s:
                                                             ICM-42688-P, BMI088)
gyro in-run bias           random walk 6e-7 rad/s/sqrt(s):   in-run bias stability 2-8 deg/h
                           ~4 deg/h (1.9e-5 rad/s) 1-sigma   (ADIS16470: 8 deg/h)
                           drift over 1000 s
accel white noise (VRW)    70 ug/sqrt(Hz)                    ICM-42688-P 70, LSM6DSV 60, BMI088 ~160
                           = 6.9e-4 m/s^2/sqrt(Hz)           ug/sqrt(Hz)
                           = 0.041 m/s/sqrt(h)
accel turn-on bias         sigma 0.05 m/s^2 (~5 mg)          zero-g offset after calibration (raw
                                                             +-20..40 mg)
accel in-run bias          random walk 1e-5 m/s^2/sqrt(s)    in-run stability ~13-50 ug (ADIS16470:
                                                             13 ug)
=========================  ================================  ==========================================

The Boreas car itself carries a tactical-grade Applanix POS LV IMU (far better); the paper's 0.2 %
OG result is with that one. With the defaults above OG on an 8 km nominal drive stays well
below 0.3 % (the gyro bias is re-estimated at every stop), see ``tests/test_sim.py``.

Wheel encoder: cumulative counts of the rear-left wheel, ``floor(D(t) / m_per_count + phase)``
plus a random start count, ``D`` = distance rolled (slip included), sampled at ~100 Hz with
jittered stamps (``rate_hz``, ``jitter_s`` std, clipped to 0.3 periods); the Boreas file rolls
over at 2^24. True ``m_per_count`` = 0.00052209 (~1916 counts/m, Boreas) x (1 + N(0, 0.2 %)) per
vehicle (tyre pressure / wear change the rolling radius by a few 0.1 %).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..drive import BOREAS_M_PER_COUNT

DEG = np.pi / 180.0
G0 = 9.80665
COUNTER_MODULUS = 1 << 24


@dataclass
class VibrationParams:
    """Vibration of a body-mounted IMU (zero mean, in the level GT frame, added to the true signals).

    * engine idle: a tone at the firing frequency (4-cylinder four-stroke: 2 x rpm / 60 = 25-30 Hz
      at 750-900 rpm), drawn per drive in ``idle_hz`` and wandering +-0.5 Hz over 20 s, plus
      broadband noise; full at standstill, fading out linearly up to ``idle_speed_mps`` (driving,
      the engine turns faster and the road dominates). Default levels: 0.08 / 0.05 / 0.12 m/s^2 RMS
      (x, y, z: ~0.15 m/s^2 in all) and 1e-3 rad/s (0.06 deg/s) per gyro axis, inside the
      0.05-0.3 m/s^2 commonly quoted for an idling car's body; for comparison the real Husky bag in
      ``../shared`` (an electric robot) standing still shows 0.065 / 0.034 m/s^2 horizontal accel and
      2.8e-3 rad/s gyro std per 30 Hz sample, sensor noise included;
    * road: noise band-limited to ``road_band_hz`` (2nd-order Butterworth band-pass), RMS growing
      linearly with speed, 0.1 / 0.1 / 0.3 m/s^2 and 2e-3 rad/s at 10 m/s (order of the 0.2-0.6
      m/s^2 floor vibration of passenger cars on paved roads reported in ride-comfort studies;
      a chassis-mounted IMU sees the unfiltered body motion).
    """
    idle_hz: tuple = (25.0, 30.0)
    idle_accel_rms: tuple = (0.08, 0.05, 0.12)       # m/s^2 per axis
    idle_gyro_rms: float = 1e-3                      # rad/s per axis
    broadband_accel_rms: float = 0.02                # m/s^2 per axis and sample, at standstill
    broadband_gyro_rms: float = 3e-4                 # rad/s
    idle_speed_mps: float = 0.5
    road_accel_rms_10mps: tuple = (0.1, 0.1, 0.3)    # m/s^2 per axis at 10 m/s
    road_gyro_rms_10mps: float = 2e-3                # rad/s per axis at 10 m/s
    road_band_hz: tuple = (5.0, 40.0)


@dataclass
class ImuParams:
    rate_hz: float = 200.0                       # = the simulator's base rate (must match route.dt)
    gyro_noise_density: float = 0.004 * DEG      # rad/s/sqrt(Hz)
    gyro_bias_sigma: float = 0.1 * DEG           # rad/s, turn-on offset per axis
    gyro_bias_rw: float = 6e-7                   # rad/s/sqrt(s)
    gyro_bias: tuple | None = None               # fixed turn-on offsets [x, y, z] rad/s (else drawn)
    accel_noise_density: float = 70e-6 * G0      # m/s^2/sqrt(Hz)
    accel_bias_sigma: float = 0.05               # m/s^2
    accel_bias_rw: float = 1e-5                  # m/s^2/sqrt(s)
    gravity: bool = False                        # True: the specific force includes gravity
    gyro_scale: tuple | None = None              # fixed scale-factor errors [x, y, z] (relative)
    gyro_scale_sigma: float = 0.0                # else drawn N(0, sigma) per axis
    gyro_misalignment_sigma: float = 0.0         # rad, off-diagonal sensitivity terms N(0, sigma)
    gyro_scale_asymmetry: float = 0.0            # scale for positive minus negative rates (relative), per axis:
                                                 # w (1 + a/2 sign w) (datasheets: "scale-factor asymmetry")
    gyro_scale_warmup: float = 0.0               # the scale changes by this (relative) after power-on ...
    gyro_warmup_tau_s: float = 600.0             # ... with this time constant (1 - exp(-t / tau)), t from the start
    hardware_seed: int | None = None             # draw the scale / misalignment from this seed (one physical
                                                 # IMU over several drives); None: from the drive's seed
    mount_rpy: tuple = (0.0, 0.0, 0.0)           # rad: the IMU's axes in the GT frame
    vibration: VibrationParams | None = None
    time_offset_s: float = 0.0                   # the IMU stamps are late by this

    @property
    def mounted(self) -> bool:
        return any(float(v) != 0.0 for v in self.mount_rpy)


@dataclass
class EncoderParams:
    rate_hz: float = 100.0
    jitter_s: float = 0.0003                     # std of the stamp jitter
    m_per_count_nominal: float = BOREAS_M_PER_COUNT
    m_per_count_rel_std: float = 0.002           # per-vehicle (or per-day) spread of the true scale
    m_per_count: float | None = None             # the true scale (else drawn)
    start_count: int | None = None               # first raw count (else uniform in [0, 2^24))
    tyre_growth: float = 0.0                     # k of r(v) = r0 (1 + k (v / 30 m/s)^2)
    time_offset_s: float = 0.0                   # the encoder stamps are late by this


@dataclass
class GtNoiseParams:
    """Errors of the ground truth's **velocity and yaw rate** (the ``vel_*`` / ``angvel_*`` columns of
    ``gps_post_process.csv`` and ``Drive.gt.body_velocity`` / ``yaw_rate``); GT positions and headings
    stay exact, and ``truth/truth.csv`` keeps the true values. Each error = white noise per 200 Hz
    sample + a first-order Gauss-Markov process (stationary sigma, correlation time tau), drawn
    independently per body axis. Default: zero (perfect GT). :data:`APPLANIX_GT_NOISE` is a
    post-processed GNSS/INS (Applanix POS LV class, velocity ~0.015 m/s RMS) level."""
    velocity_white_mps: float = 0.0
    velocity_gm_mps: float = 0.0
    velocity_gm_tau_s: float = 2.0
    yaw_rate_white: float = 0.0          # rad/s
    yaw_rate_gm: float = 0.0             # rad/s
    yaw_rate_gm_tau_s: float = 100.0

    @property
    def enabled(self) -> bool:
        return any(v > 0 for v in (self.velocity_white_mps, self.velocity_gm_mps, self.yaw_rate_white,
                                   self.yaw_rate_gm))


# Post-processed GNSS/INS: 0.01 m/s white + 0.01 m/s correlated over 2 s (~0.014 m/s RMS per axis, the
# 0.01-0.02 m/s of POS LV class datasheets). The correlated part must stay short: a velocity error
# correlated over tau integrates to ~sigma sqrt(2 tau T) of position error, and the post-processed
# positions are cm-level. Yaw rate: 3e-4 rad/s (0.017 deg/s) white + 5e-5 rad/s slowly varying.
APPLANIX_GT_NOISE = GtNoiseParams(0.01, 0.01, 2.0, 3e-4, 5e-5, 100.0)


def gauss_markov(rng, n, dt, sigma, tau, dims=1):
    """First-order Gauss-Markov sequences ``(n, dims)``, stationary std ``sigma``, correlation time ``tau``."""
    from scipy.signal import lfilter
    if sigma <= 0:
        return np.zeros((n, dims))
    a = np.exp(-dt / tau)
    w = rng.standard_normal((n, dims)) * sigma * np.sqrt(1 - a * a)
    w[0] = rng.standard_normal(dims) * sigma
    return lfilter([1.0], [1.0, -a], w, axis=0)


def gt_noise(rng, n, dt, p: GtNoiseParams):
    """(velocity error (n, 2) m/s in the GT body frame, yaw-rate error (n,) rad/s)."""
    if not p.enabled:
        return np.zeros((n, 2)), np.zeros(n)
    dv = rng.normal(0.0, p.velocity_white_mps, (n, 2)) + gauss_markov(rng, n, dt, p.velocity_gm_mps,
                                                                       p.velocity_gm_tau_s, 2)
    dw = rng.normal(0.0, p.yaw_rate_white, n) + gauss_markov(rng, n, dt, p.yaw_rate_gm, p.yaw_rate_gm_tau_s)[:, 0]
    return dv, dw


def bias_process(rng, n, dt, sigma0, rw, fixed=None, dims=3):
    """Turn-on offset + random walk, ``(n, dims)``."""
    b0 = np.asarray(fixed, float) if fixed is not None else rng.normal(0.0, sigma0, dims)
    steps = rng.normal(0.0, rw * np.sqrt(dt), (n - 1, dims))
    return b0 + np.concatenate([np.zeros((1, dims)), np.cumsum(steps, axis=0)])


def gyro_sensitivity(rng, p: ImuParams) -> np.ndarray | None:
    """``M = I + diag(scale) + off-diagonal misalignment`` (3x3), or None when both are off."""
    if p.gyro_scale is None and p.gyro_scale_sigma == 0 and p.gyro_misalignment_sigma == 0:
        return None
    scale = np.asarray(p.gyro_scale, float) if p.gyro_scale is not None else rng.normal(0.0, p.gyro_scale_sigma, 3)
    off = rng.normal(0.0, p.gyro_misalignment_sigma, (3, 3)) if p.gyro_misalignment_sigma > 0 else np.zeros((3, 3))
    np.fill_diagonal(off, 0.0)
    return np.eye(3) + np.diag(scale) + off


def _band_noise(rng, n, dt, band_hz, dims):
    """Unit-RMS noise band-limited to ``band_hz`` (2nd-order Butterworth band-pass), (n, dims)."""
    from scipy.signal import butter, lfilter
    nyq = 0.5 / dt
    lo, hi = band_hz[0] / nyq, min(band_hz[1] / nyq, 0.99)
    b, a = butter(2, [lo, hi], btype="band")
    x = lfilter(b, a, rng.standard_normal((n, dims)), axis=0)
    return x / x.std(axis=0)


def vibration(rng, speed, dt, p: VibrationParams):
    """(gyro (n, 3) rad/s, accel (n, 3) m/s^2) of :class:`VibrationParams`; ``speed`` (n,) m/s."""
    n = len(speed)
    t = np.arange(n) * dt
    f0 = float(rng.uniform(*p.idle_hz))
    f = f0 + 0.5 * np.sin(2 * np.pi * t / 20.0 + rng.uniform(0, 2 * np.pi))
    phase = 2 * np.pi * np.cumsum(f) * dt
    ph = rng.uniform(0, 2 * np.pi, (2, 3))
    idle_w = np.clip(1.0 - np.abs(speed) / p.idle_speed_mps, 0.0, 1.0)[:, None]
    tone = np.sqrt(2) * np.sin(phase[None, :, None] + ph[:, None, :])      # (2, n, 3), unit RMS
    acc = idle_w * (tone[0] * np.asarray(p.idle_accel_rms, float) + p.broadband_accel_rms * rng.standard_normal((n, 3)))
    gyr = idle_w * (tone[1] * p.idle_gyro_rms + p.broadband_gyro_rms * rng.standard_normal((n, 3)))
    road = (np.abs(speed) / 10.0)[:, None]
    acc += road * _band_noise(rng, n, dt, p.road_band_hz, 3) * np.asarray(p.road_accel_rms_10mps, float)
    gyr += road * _band_noise(rng, n, dt, p.road_band_hz, 3) * p.road_gyro_rms_10mps
    return gyr, acc


def imu_measurements(rng, w_true, f_true, dt, p: ImuParams, rng_err=None, rng_vib=None, speed=None):
    """(gyro (N,3), accel (N,3), gyro_bias (N,3), accel_bias (N,3), M) in the IMU frame, M the gyro's
    sensitivity matrix in the level frame (None: ideal; ``M[2, 2]`` scales the yaw rate); inputs: the
    true body rate (N, 3) and specific force (N, 3) of the GT frame (gravity included or not: the
    caller decides, see ``ImuParams.gravity``), the vehicle speed (N,) for vibration. The options'
    random numbers come from ``rng_err`` (scale, misalignment) and ``rng_vib`` (vibration), so the
    defaults draw exactly what they always drew from ``rng``."""
    n = len(w_true)
    bg = bias_process(rng, n, dt, p.gyro_bias_sigma, p.gyro_bias_rw, p.gyro_bias)
    ba = bias_process(rng, n, dt, p.accel_bias_sigma, p.accel_bias_rw)
    ng = rng.normal(0.0, p.gyro_noise_density / np.sqrt(dt), (n, 3))
    na = rng.normal(0.0, p.accel_noise_density / np.sqrt(dt), (n, 3))
    if p.vibration is not None:
        vg, va = vibration(rng_vib, speed, dt, p.vibration)
        w_true, f_true = w_true + vg, f_true + va
    if p.gyro_scale_asymmetry:                       # not constant: a breaking case for Calibration.gyro_scale
        w_true = w_true * (1.0 + 0.5 * p.gyro_scale_asymmetry * np.sign(w_true))
    if p.gyro_scale_warmup:
        w_true = w_true * (1.0 + p.gyro_scale_warmup * -np.expm1(-np.arange(n) * dt / p.gyro_warmup_tau_s))[:, None]
    M = gyro_sensitivity(rng_err, p)
    if M is not None:
        w_true = w_true @ M.T
    gyro, accel = w_true + bg + ng, f_true + ba + na
    if p.mounted:
        from .vehicle import rpy_matrix
        C = rpy_matrix(p.mount_rpy)                  # C_gt_imu; v_imu = C^T v_level (row-wise v @ C)
        gyro, accel, bg, ba = gyro @ C, accel @ C, bg @ C, ba @ C
    return gyro, accel, bg, ba, M


def jittered_stamps(rng, t_start_ns, t_end_ns, rate_hz, jitter_s, offset_s=0.0, unit_ns=1):
    """Regular stamps at ``rate_hz`` from ``t_start_ns + offset_s`` with Gaussian jitter (clipped
    to 0.3 periods), rounded to ``unit_ns``, strictly increasing, inside [t_start, t_end]."""
    period = 1.0 / rate_hz
    n = int(np.floor(((t_end_ns - t_start_ns) * 1e-9 - offset_s) / period)) + 1
    k = np.arange(n)
    j = np.clip(rng.normal(0.0, jitter_s, n), -0.3 * period, 0.3 * period) if jitter_s > 0 else np.zeros(n)
    s = t_start_ns + np.round((offset_s + k * period + j) * 1e9 / unit_ns).astype(np.int64) * unit_ns
    s = s[(s >= t_start_ns) & (s <= t_end_ns)]
    keep = np.concatenate([[True], np.diff(s) > 0])
    return s[keep]


def true_m_per_count(rng, p: EncoderParams) -> float:
    if p.m_per_count is not None:
        return float(p.m_per_count)
    return float(p.m_per_count_nominal * (1.0 + p.m_per_count_rel_std * rng.standard_normal()))


def encoder_counts(rng, distance_at_stamps, m_per_count, p: EncoderParams):
    """Unwrapped cumulative counts (int64, first = the start count in [0, 2^24))."""
    c0 = int(p.start_count) if p.start_count is not None else int(rng.integers(0, COUNTER_MODULUS))
    phase = float(rng.uniform(0.0, 1.0))
    return c0 + np.floor(distance_at_stamps / m_per_count + phase).astype(np.int64)
