"""Standstill: when is the vehicle parked? One detector for OG's gyro-bias filter, the smoother's
zero-velocity / zero-rate factors and calibration.

"The wheel did not turn" is **not** "the vehicle stands still": a rear wheel locked by the handbrake
stops counting while the car slides at 10 m/s and yaws at 0.5 rad/s, and a skid-steer robot turning
in place has a mean wheel speed of zero. A sample counts as standstill only when every available
sensor agrees with a parked vehicle, judged over a window of ``window_s`` centred on it:

1. **encoder**: the wheel moved at most ``max_wheel_travel_m`` in either half window (a roll-back
   of a few mm after a stop still counts);
2. **physically reachable**: the wheel speed entering the encoder-still run (over ``entry_window_s``
   before it) is one a car can brake from in that time, ``<= max_decel * entry_window_s / 2``
   (tyre-road friction caps the deceleration near 1 g); an abrupt stop from speed is a locked
   wheel. Likewise a run the wheel leaves at more than ``max_exit_speed_mps`` (a lock released
   while sliding; a wheel spinning on pull-away stays below it);
3. **gyro**: ``|mean(w - b)| <= max_rate`` over the window (``b`` the current bias estimate; before
   one exists, ``|mean(w)| <= max_rate_raw``, above any usable gyro's turn-on offset), and the
   window's standard deviation ``<= max_rate_std`` (a robot turning in place, a sliding car yaw);
4. **accelerometer** (when the drive has one): the horizontal kinematic acceleration (gravity and
   tilt removed, :mod:`ogfg.imu_alignment`) has ``|window mean| <= max_accel`` and window standard
   deviation ``<= max_accel_std`` (a car sliding with a locked wheel decelerates).

Levels (defaults below): engine idle vibration of a body-mounted MEMS IMU is ~0.05-0.3 m/s^2 RMS at
the 20-30 Hz firing frequency and a few mrad/s on the gyro; the real Husky bag in ``../shared``
standing still for 10 s shows a gyro std of 2.8e-3 rad/s per 30 Hz sample (window means within
3e-4 rad/s of the bias) and a horizontal accelerometer std of 0.065 / 0.034 m/s^2
(``tests/test_standstill.py`` checks the detector there). The thresholds sit well above those
levels and well below what a moving vehicle shows (a locked-wheel slide: yaw 0.1-0.5 rad/s,
deceleration 1-7 m/s^2; turning in place: 0.3-1 rad/s).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class StandstillParams:
    """Thresholds of the standstill detector (see the module docstring; units in brackets)."""
    window_s: float = 0.5               # [s] window every test is judged over (centred)
    max_wheel_travel_m: float = 0.005   # [m] wheel travel allowed in either half window
    max_decel_mps2: float = 10.0        # [m/s^2] the fastest a car can brake (~1 g on dry asphalt)
    entry_window_s: float = 0.3         # [s] window before an encoder-still run for the entry speed
    max_exit_speed_mps: float = 3.5     # [m/s] mean wheel speed over entry_window_s after a run
    max_rate_raw: float = 0.035         # [rad/s] |mean gyro| before a bias estimate exists (~2 deg/s)
    max_rate: float = 0.01              # [rad/s] |mean(w - b)| once the bias is known (~0.6 deg/s)
    max_rate_std: float = 0.05          # [rad/s] std of the gyro within the window
    max_accel: float = 0.5              # [m/s^2] |mean horizontal kinematic acceleration|
    max_accel_std: float = 1.0          # [m/s^2] std of the horizontal acceleration within the window

    def __post_init__(self):
        for k, v in self.__dict__.items():
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f"StandstillParams.{k} must be a positive number, got {v!r}")

    @property
    def max_entry_speed_mps(self) -> float:
        """Mean wheel speed over ``entry_window_s`` before a stop braked at ``max_decel_mps2``."""
        return 0.5 * self.max_decel_mps2 * self.entry_window_s


@dataclass
class Standstill:
    """Detector output at the IMU stamps: ``mask`` (N,) bool, and per-test masks of what each test
    rejected (encoder-still samples only), for reports."""
    stamps: np.ndarray
    mask: np.ndarray
    encoder_still: np.ndarray                        # test 1 alone
    plausible: np.ndarray                            # test 2 alone
    rejected: dict = field(default_factory=dict)     # test name -> (N,) bool

    def summary(self) -> list[str]:
        """Human-readable lines: how many encoder stops the other sensors overruled, and why."""
        lines = []
        n_enc = int(self.encoder_still.sum())
        if not n_enc:
            return lines
        for name, m in self.rejected.items():
            n_runs = len(runs(m)[0])
            if n_runs:
                lines.append(f"{n_runs} encoder-still stretch(es) ({int(m.sum())} IMU samples) are not standstill: "
                             f"{REASONS[name]}")
        return lines


REASONS = {
    "entry": "the wheel stopped (or restarted) faster than a car can brake: a locked wheel",
    "gyro": "the gyro shows the vehicle turning (turning in place, or sliding with a locked wheel)",
    "accel": "the accelerometer shows the vehicle accelerating (sliding with a locked wheel)",
}


def runs(mask):
    """Start / end (exclusive) indices of the True runs of a boolean array."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]]).astype(np.int8)
    d = np.diff(m)
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1)


def _rel(stamps, t0):
    return (np.asarray(stamps, np.int64) - t0).astype(float)


def encoder_still(enc_stamps, counts, query_stamps, m_per_count, p: StandstillParams) -> np.ndarray:
    """Test 1 at ``query_stamps``: the wheel moved at most ``max_wheel_travel_m`` in each half window
    (counts linearly interpolated)."""
    half = p.window_s * 0.5e9
    t0 = int(enc_stamps[0])
    q, te, c = _rel(query_stamps, t0), _rel(enc_stamps, t0), counts.astype(float)
    mid = np.interp(q, te, c)
    lim = p.max_wheel_travel_m / m_per_count
    still = np.abs(np.interp(q + half, te, c) - mid) <= lim
    idx = np.flatnonzero(still)         # the half window before only matters where the one after was still
    still[idx] = np.abs(mid[idx] - np.interp(q[idx] - half, te, c)) <= lim
    return still


def entry_exit_plausible(enc_stamps, counts, query_stamps, still, m_per_count, p: StandstillParams) -> np.ndarray:
    """Test 2: (N,) False on encoder-still runs entered faster than a car can brake, or left faster
    than ``max_exit_speed_mps`` (True elsewhere)."""
    ok = np.ones(len(still), bool)
    s, e = runs(still)
    if not len(s):
        return ok
    t0 = int(enc_stamps[0])
    te, c = _rel(enc_stamps, t0), counts.astype(float) * m_per_count
    q = _rel(query_stamps, t0)
    half, win = p.window_s * 0.5e9, p.entry_window_s * 1e9
    a = q[s] - half                          # where the wheel (nearly) stopped
    v_in = np.abs(np.interp(a, te, c) - np.interp(a - win, te, c)) / p.entry_window_s
    b = q[e - 1] + half                      # where it starts rolling again
    v_out = np.abs(np.interp(b + win, te, c) - np.interp(b, te, c)) / p.entry_window_s
    # a run at the very start / end of the recording has no entry / exit to judge
    v_in[a - win < 0] = 0.0
    v_out[b + win > te[-1]] = 0.0
    bad = (v_in > p.max_entry_speed_mps) | (v_out > p.max_exit_speed_mps)
    for i in np.flatnonzero(bad):            # loop over rejected runs (a handful)
        ok[s[i]:e[i]] = False
    return ok


def window_stats(stamps, values, window_s, idx=None, with_std: bool = True):
    """Mean and standard deviation of ``values`` (N,) or (N, k) over a centred time window around
    the samples ``idx`` (default: all), sample-based, from prefix sums (O(N) + O(len(idx) log N));
    ``with_std=False``: (mean, None)."""
    v = np.asarray(values, float)
    v2 = v.reshape(len(v), -1)
    t = np.asarray(stamps, np.int64)
    q = t if idx is None else t[idx]
    half = int(window_s * 0.5e9)
    lo = np.searchsorted(t, q - half, side="left")
    hi = np.searchsorted(t, q + half, side="right")
    n = (hi - lo)[:, None].astype(float)
    c1 = np.vstack([np.zeros((1, v2.shape[1])), np.cumsum(v2, axis=0)])
    mean = (c1[hi] - c1[lo]) / n
    shape = (len(q),) + v.shape[1:]
    if not with_std:
        return mean.reshape(shape), None
    # centre the squares on the global mean: prefix sums of squares lose no precision that way
    mu = v2.mean(axis=0)
    c2 = np.vstack([np.zeros((1, v2.shape[1])), np.cumsum((v2 - mu) ** 2, axis=0)])
    var = np.maximum((c2[hi] - c2[lo]) / n - (mean - mu) ** 2, 0.0)
    return mean.reshape(shape), np.sqrt(var).reshape(shape)


def gyro_still(stamps, yaw_rate, bias, p: StandstillParams, idx=None) -> np.ndarray:
    """Test 3 at the samples ``idx`` (default all): window mean of ``w - bias`` within ``max_rate``
    (``bias`` None: ``|mean w| <= max_rate_raw``) and window std within ``max_rate_std``."""
    w = np.asarray(yaw_rate, float)
    if bias is not None:
        w = w - np.broadcast_to(np.asarray(bias, float), w.shape)
    mean, std = window_stats(stamps, w, p.window_s, idx)
    return (np.abs(mean) <= (p.max_rate_raw if bias is None else p.max_rate)) & (std <= p.max_rate_std)


def accel_still(stamps, accel_h, p: StandstillParams, idx=None) -> np.ndarray:
    """Test 4 at the samples ``idx``: ``accel_h`` (N, 2) horizontal kinematic acceleration [m/s^2]
    (gravity and tilt removed): |window mean| within ``max_accel``, RMS window std within
    ``max_accel_std``."""
    mean, std = window_stats(stamps, accel_h, p.window_s, idx)
    return (np.linalg.norm(mean, axis=1) <= p.max_accel) & (np.linalg.norm(std, axis=1) <= p.max_accel_std)


def detect(enc_stamps, counts, m_per_count, imu_stamps, yaw_rate, p: StandstillParams, bias=None,
           accel_h=None, previous: Standstill | None = None) -> Standstill:
    """Every test at the IMU stamps; ``bias`` (N,) or scalar rad/s or None (first pass),
    ``accel_h`` (N, 2) or None (no usable accelerometer). ``previous`` (an earlier pass on the same
    stamps) lends its tests 1-2, which do not depend on the bias."""
    if previous is None:
        enc = encoder_still(enc_stamps, counts, imu_stamps, m_per_count, p)
        plausible = entry_exit_plausible(enc_stamps, counts, imu_stamps, enc, m_per_count, p)
    else:
        enc, plausible = previous.encoder_still, previous.plausible
    rejected = {"entry": enc & ~plausible}
    mask = enc & plausible
    tests = [("gyro", lambda i: gyro_still(imu_stamps, yaw_rate, bias, p, i))]
    if accel_h is not None:
        tests.append(("accel", lambda i: accel_still(imu_stamps, accel_h, p, i)))
    for name, test in tests:                 # each test only where the earlier ones passed
        idx = np.flatnonzero(mask)
        bad = idx[~test(idx)]
        rejected[name] = np.zeros(len(mask), bool)
        rejected[name][bad] = True
        mask = mask.copy()
        mask[bad] = False
    return Standstill(np.asarray(imu_stamps, np.int64), mask, enc, plausible, rejected)


def noise_density(stamps, values, mask, min_run_s: float = 0.5) -> float | None:
    """White-noise density [unit/sqrt(Hz)] of ``values`` (N,) or (N, k) measured on the standstill
    samples ``mask``: the robust (MAD) spread of first differences inside runs of at least
    ``min_run_s`` (differences cancel a slowly varying bias), per axis, RMS over axes, times
    sqrt(median dt). Engine vibration counts as noise here, as it does for the estimator. None
    without such runs."""
    t = np.asarray(stamps, np.int64)
    v = np.asarray(values, float).reshape(len(t), -1)
    s, e = runs(mask)
    if len(t) < 3:
        return None
    dt = float(np.median(np.diff(t))) * 1e-9
    keep = (e - s) * dt >= min_run_s
    if not keep.any():
        return None
    d = np.diff(v, axis=0)
    same = np.zeros(len(t) - 1, bool)          # differences with both samples inside one long run
    for a, b in zip(s[keep], e[keep]):         # loop over stops (a handful)
        same[a:b - 1] = True
    if same.sum() < 20:
        return None
    dd = d[same]
    sig = 1.4826 * np.median(np.abs(dd - np.median(dd, axis=0)), axis=0) / np.sqrt(2.0)
    return float(np.sqrt(np.mean(sig ** 2)) * np.sqrt(dt))

