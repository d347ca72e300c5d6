"""IMU alignment from the data: gravity or not, mounting tilt, forward axis, road grade and body tilt.

Nothing about an IMU stream is assumed from its file name or message type: Boreas ``imu.csv`` has
gravity removed, ROS ``sensor_msgs/Imu`` and most robot, phone and DMU-class IMUs include it, axes
and mounting vary, every real road has grades. :func:`align_imu` decides from the data:

1. **Gravity.** The mean specific force ``f`` over standstill samples (else over the whole drive,
   where the vehicle's own acceleration averages out) has norm ~g (9.8 m/s^2: gravity included) or
   ~0 (removed); anything else, or a 2-axis accelerometer claimed to include gravity, makes the
   accelerometer unusable. A reader's documented flag that disagrees with the data is overruled, with
   a note.
2. **Mounting tilt** (gravity included): the rotation ``R_level_imu`` taking the mean gravity
   direction over the drive, the wheel's own acceleration removed, to z-up with no yaw (the
   vehicle is level on average; stops alone would take the slope they are on for the mounting). The gyro is rotated by it too, so
   the yaw rate is the rate about the vehicle's vertical, not about a tilted sensor axis (6 deg of tilt
   scale the yaw rate by cos 6 deg = 0.9945 otherwise) — from a tilt of ``GYRO_TILT_MIN`` (2 deg) on:
   below it the effect (1 - cos, < 6e-4) is no larger than the tilt's own uncertainty from the
   accelerometer bias, and the gyro z axis is used as it is.
3. **Forward axis.** The yaw ``alpha`` of the level IMU frame in the GT frame, from the data: the
   horizontal specific force must follow the wheel's kinematic acceleration in the GT frame,
   ``a = dv/dt + omega J v`` with ``v = R(yaw_w) [v_wheel, 0] - omega x p_wheel`` (rigid body, no
   slip) — a robust 2-D Procrustes fit over the moving samples, after a 0.5 s smoothing and with
   20 s trends removed (grades). ``fit_r2`` and ``fit_scale`` (|f| over |a|) measure the fit; a poor
   fit (``r2 < min_fit_r2`` or a scale outside 0.8..1.25) makes the accelerometer unusable.
4. **Grade and body tilt** (gravity included): the horizontal part of the up vector in the level IMU
   frame, ``tau`` (rad), changes with the road grade and the suspension (braking dives the nose).
   ``f_xy = a_xy + g tau`` (first order), so ``tau`` is measured by ``(f_xy - a_wheel) / g`` and
   propagated by the roll / pitch gyro; in a frame that follows the heading ``psi`` the propagation
   is exactly ``d/dt [R(psi) tau] = R(psi) [-w_y, w_x]`` (first order in the tilt: the yaw terms
   cancel), so a complementary filter with time constant ``filter_tau_s`` is one linear IIR filter
   (``x' = (z - x) / tau_c + R(psi) [-w_y, w_x]``), vectorised; samples where the measurement
   disagrees with the filter by more than ``outlier_mps2`` (slip: the wheel's acceleration is wrong)
   are replaced by the filter's prediction in a second pass. The roll / pitch gyro bias is the mean at
   standstill. Output: the horizontal kinematic acceleration ``accel_gt = R(alpha) (f_xy - g tau)`` in
   the GT frame, at the IMU stamps — what the smoother's accelerometer factor consumes.

Frames: the IMU frame is that of ``ImuData`` (the reader's z-up rotation applied: Boreas Applanix
axes; bags ``imu_up`` / ``imu_forward``); the level frame shares its heading; the GT frame is the
state frame of the smoother. The IMU sits at the GT frame's origin (lever-arm accelerations of a
few 0.1 m are ignored: omega^2 r ~ 0.1 m/s^2 at 0.5 rad/s and 0.4 m).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.signal import lfilter

from factors import se2

G0 = 9.80665
GRAVITY_TOL = 1.5            # |mean f| within g +- this: included; below this: removed [m/s^2]
MIN_STILL_S = 1.0            # standstill needed for the gravity direction [s]; else the whole drive
SPEED_WINDOW_S = 0.1         # wheel speed: counts differenced over this window [s]
ACCEL_WINDOW_S = 0.2         # wheel acceleration: speeds differenced over this window [s]
SMOOTH_S = 0.5               # smoothing of both accelerations before the forward-axis fit [s]
TREND_S = 20.0               # trend removed before the forward-axis fit (grades, tilt) [s]
MOVING_MPS = 0.3             # "moving" for the fit [m/s]
MIN_SIGNAL_MPS2 = 0.1        # the wheel's acceleration must vary at least this much (std) to align against
GYRO_TILT_MIN = np.radians(2.0)   # mounting tilt from which the gyro is levelled too [rad]


@dataclass
class AlignmentOptions:
    """What to estimate and what is given. ``gravity``: 'auto' | 'included' | 'removed';
    ``tilt``: 'auto' | 'none' | (roll, pitch) [rad] of the IMU against the vehicle (static mounting);
    ``yaw``: 'auto' | yaw of the level IMU x axis in the GT frame [rad]."""
    gravity: str = "auto"
    tilt: object = "auto"
    yaw: object = "auto"
    filter_tau_s: float = 5.0        # complementary filter: accelerometer vs roll/pitch gyro [s] (a consumer
                                     # MEMS gyro drifts ~0.6 deg of tilt per minute; 5 s measured best)
    outlier_mps2: float = 1.0        # measurement rejected by the filter beyond this [m/s^2]
    min_fit_r2: float = 0.5          # forward-axis fit quality needed to use the accelerometer

    def __post_init__(self):
        if self.gravity not in ("auto", "included", "removed"):
            raise ValueError(f"imu gravity must be auto, included or removed, got {self.gravity!r}")
        if not (self.tilt in ("auto", "none") or (np.size(self.tilt) == 2 and np.all(np.isfinite(self.tilt)))):
            raise ValueError(f"imu tilt must be auto, none or (roll, pitch) in rad, got {self.tilt!r}")
        if not (self.yaw == "auto" or np.isfinite(float(self.yaw))):
            raise ValueError(f"imu yaw must be auto or an angle in rad, got {self.yaw!r}")


@dataclass
class ImuAlignment:
    """Result of :func:`align_imu`. Arrays are at the IMU stamps."""
    gravity_included: bool | None      # None: unknown (no accelerometer)
    gravity_mean: float | None         # |mean specific force| used for the decision [m/s^2]
    R_level_imu: np.ndarray            # (3, 3): v_level = R v_imu
    yaw: float                         # alpha [rad]: v_gt = R(alpha) v_level (horizontal)
    yaw_rate: np.ndarray               # (N,) rate about the vehicle vertical [rad/s] (gyro bias included)
    accel_gt: np.ndarray | None        # (N, 2) horizontal kinematic acceleration, GT frame [m/s^2]
    usable: bool = False               # may the smoother use accel_gt?
    fit_r2: float | None = None
    fit_scale: float | None = None
    tilt_source: str = ""
    yaw_source: str = ""
    grade_max: float | None = None     # largest |tilt| the filter tracked beyond the static one [rad]
    gyro_levelled: bool = False        # yaw_rate is the levelled gyro (tilt >= GYRO_TILT_MIN), not gyro z
    reason: str = ""                   # why the accelerometer is not usable (empty when it is)
    notes: list = field(default_factory=list)

    @property
    def tilt_rad(self) -> tuple[float, float]:
        """(roll, pitch) of the IMU against the level frame [rad]: R_level_imu = Ry(pitch) Rx(roll)."""
        R = self.R_level_imu
        return float(np.arctan2(R[2, 1], R[2, 2])), float(np.arcsin(np.clip(-R[2, 0], -1, 1)))

    def summary(self) -> list[str]:
        lines = []
        if self.gravity_included is None:
            return ["no accelerometer: yaw rate from the gyro z axis as given"]
        r, p = np.degrees(self.tilt_rad)
        lines.append(f"accelerometer: gravity {'included' if self.gravity_included else 'removed'} "
                     f"(mean |f| {self.gravity_mean:.2f} m/s^2); mounting tilt roll {r:+.2f} deg, pitch {p:+.2f} deg "
                     f"({self.tilt_source}); IMU x axis at {np.degrees(self.yaw):+.2f} deg in the GT frame "
                     f"({self.yaw_source})")
        if self.fit_r2 is not None:
            lines.append(f"accelerometer vs wheel acceleration: r2 {self.fit_r2:.3f}, scale {self.fit_scale:.3f}"
                         + ("" if self.usable else " -> NOT used (poor fit)"))
        if self.grade_max is not None:
            lines.append(f"road grade / body tilt tracked: up to {np.degrees(self.grade_max):.1f} deg")
        return lines + list(self.notes)


# per-sample products use np.dot: numpy 2.4's ``@`` of an (N, 3) by a 3x3 takes a slow path (10x here)
def _rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s], [s, c]])


def level_rotation(up) -> np.ndarray:
    """Smallest rotation taking the unit vector ``up`` (IMU coordinates) to +z."""
    u = np.asarray(up, float) / np.linalg.norm(up)
    ax = np.cross(u, [0.0, 0.0, 1.0])
    s, c = np.linalg.norm(ax), float(u[2])
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = ax / s
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * K + (1 - c) * K @ K


def tilt_rotation(roll, pitch) -> np.ndarray:
    """R_level_imu = Ry(pitch) Rx(roll) for a given mounting tilt [rad]."""
    cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    return Ry @ Rx


def moving_mean(stamps, x, window_s, idx=None):
    """Centred moving mean of ``x`` over ``window_s`` [s], at the samples ``idx`` (default: all)."""
    from .standstill import window_stats
    return window_stats(stamps, x, window_s, idx, with_std=False)[0]


def _decimated(stamps, keep=None) -> np.ndarray:
    """Indices of the samples (of ``keep``, default all) SMOOTH_S / 10 apart: enough for signals
    smoothed over SMOOTH_S, and 10x fewer operations at 200 Hz."""
    idx = np.arange(len(stamps)) if keep is None else np.flatnonzero(keep)
    if len(stamps) < 2:
        return idx
    dt = float(np.median(np.diff(stamps))) * 1e-9
    return idx[::max(1, int(SMOOTH_S / 10.0 / max(dt, 1e-6)))]


def wheel_speed(enc_stamps, counts, m_per_count, stamps, window_s=SPEED_WINDOW_S) -> np.ndarray:
    """Wheel rolling speed [m/s] at ``stamps``: counts (linearly interpolated) differenced over a
    centred window."""
    t0 = int(enc_stamps[0])
    te = (enc_stamps - t0).astype(float) * 1e-9
    q = (np.asarray(stamps, np.int64) - t0).astype(float) * 1e-9
    c = counts.astype(float) * m_per_count
    h = 0.5 * window_s
    return (np.interp(q + h, te, c) - np.interp(q - h, te, c)) / window_s


def _derivative(t, x, window_s):
    h = 0.5 * window_s
    x2 = np.asarray(x, float).reshape(len(t), -1)
    out = np.column_stack([(np.interp(t + h, t, x2[:, j]) - np.interp(t - h, t, x2[:, j])) / window_s
                           for j in range(x2.shape[1])])
    return out.reshape(np.shape(x))


def wheel_accel_gt(stamps, v_wheel, yaw_rate, T_gt_wheel) -> tuple[np.ndarray, np.ndarray]:
    """(velocity (N, 2), kinematic acceleration (N, 2)) of the GT frame origin in the GT frame, from the
    wheel rolling speed [m/s] and the yaw rate [rad/s] (rigid body, no slip)."""
    t = (np.asarray(stamps, np.int64) - stamps[0]).astype(float) * 1e-9
    px, py, yw = T_gt_wheel
    roll = np.array([np.cos(yw), np.sin(yw)])
    lever = np.array([-py, px])                       # omega x p = omega * lever
    v = v_wheel[:, None] * roll[None] - yaw_rate[:, None] * lever[None]
    vdot = _derivative(t, v, ACCEL_WINDOW_S)
    a = vdot + yaw_rate[:, None] * np.column_stack([-v[:, 1], v[:, 0]])
    return v, a


def forward_yaw(stamps, f_xy, a_gt, moving) -> tuple[float, float, float]:
    """Robust 2-D Procrustes: alpha with R(alpha) f ~ a over the moving samples, after smoothing
    (SMOOTH_S) and trend removal (TREND_S). Returns (alpha [rad], r2, scale)."""
    idx = _decimated(stamps)
    f = moving_mean(stamps, f_xy, SMOOTH_S, idx)
    a = moving_mean(stamps, a_gt, SMOOTH_S, idx)
    ts, mv = stamps[idx], moving[idx]
    f = (f - moving_mean(ts, f, TREND_S))[mv]
    a = (a - moving_mean(ts, a, TREND_S))[mv]
    if len(f) < 50 or np.sum(a * a) < 1e-6:
        return 0.0, float("nan"), float("nan")
    w = np.ones(len(f))
    for _ in range(4):                               # IRLS with Huber weights at 0.3 m/s^2
        cross = np.sum(w * (f[:, 0] * a[:, 1] - f[:, 1] * a[:, 0]))
        dot = np.sum(w * np.sum(f * a, axis=1))
        alpha = float(np.arctan2(cross, dot))
        r = np.linalg.norm(np.dot(f, _rot_z(alpha).T) - a, axis=1)
        w = np.minimum(1.0, 0.3 / np.maximum(r, 1e-12))
    return (alpha,) + fit_quality(np.dot(f, _rot_z(alpha).T), a)


def fit_quality(pred, a) -> tuple[float, float]:
    """(r2, scale) of ``pred`` against ``a`` (N, 2) over the 95 % of samples with the smallest
    residuals (slip episodes are outliers of this fit, not a sign of a bad IMU)."""
    r = np.linalg.norm(pred - a, axis=1)
    keep = r <= np.quantile(r, 0.95)
    p, q = pred[keep], a[keep]
    ss = np.sum((q - q.mean(axis=0)) ** 2)
    r2 = 1.0 - np.sum((p - q) ** 2) / max(ss, 1e-12)
    scale = float(np.sum(p * q) / max(np.sum(q * q), 1e-12))
    return float(r2), scale


def _iir(x, alpha, x0):
    """First-order low-pass y_k = (1 - alpha) y_{k-1} + alpha x_k along axis 0, y_{-1} = x0."""
    out, _ = lfilter([alpha], [1.0, -(1.0 - alpha)], x, axis=0, zi=((1.0 - alpha) * np.asarray(x0))[None, :])
    return out


def track_tilt(stamps, f_level, w_level, a_level, still, tau_s, outlier_mps2):
    """Complementary filter of the residual tilt ``tau`` (N, 2) [rad] (module docstring, item 4)."""
    t = (np.asarray(stamps, np.int64) - stamps[0]).astype(float) * 1e-9
    dt = np.diff(t, prepend=t[0])
    psi = np.concatenate([[0.0], np.cumsum(0.5 * (w_level[1:, 2] + w_level[:-1, 2]) * np.diff(t))])
    bxy = w_level[still, :2].mean(axis=0) if still.sum() > 10 else np.zeros(2)
    wx, wy = w_level[:, 0] - bxy[0], w_level[:, 1] - bxy[1]
    z = se2.rotate(psi, (f_level[:, :2] - a_level) / G0)              # measured tilt, heading frame
    y = se2.rotate(psi, np.column_stack([-wy, wx]))                    # its rate from the gyro
    dtm = float(np.median(dt[1:])) if len(dt) > 1 else 0.005
    alpha = min(1.0, dtm / tau_s)
    n0 = max(1, int(2.0 / dtm))
    x = _iir(z + tau_s * y, alpha, z[:n0].mean(axis=0))
    bad = np.linalg.norm(z - x, axis=1) * G0 > outlier_mps2
    if bad.any():                                                      # second pass without the outliers
        z2 = np.where(bad[:, None], x, z)
        x = _iir(z2 + tau_s * y, alpha, z2[:n0].mean(axis=0))
    return se2.rotate(-psi, x)


def align_imu(imu, enc_stamps, counts, m_per_count, T_gt_wheel, still, options: AlignmentOptions | None = None,
              gravity_removed_flag: bool | None = None, source: str = "imu") -> ImuAlignment:
    """Decide gravity, tilt and forward axis from the data (module docstring). ``imu``: ImuData;
    ``still`` (N,) first-pass standstill at the IMU stamps (encoder + raw gyro);
    ``gravity_removed_flag``: what the reader documents (None: nothing)."""
    o = options or AlignmentOptions()
    gyro = np.asarray(imu.gyro, float)
    if imu.accel is None:
        yaw_rate = gyro[:, 2] if gyro.shape[1] == 3 else gyro[:, 0]
        return ImuAlignment(None, None, np.eye(3), 0.0, yaw_rate, None, False, tilt_source="no accelerometer",
                            yaw_source="no accelerometer")
    acc = np.asarray(imu.accel, float)
    notes = []
    three = acc.shape[1] == 3 and gyro.shape[1] == 3
    n_still_s = still.sum() * (np.median(np.diff(imu.stamps)) * 1e-9 if len(imu.stamps) > 1 else 0.0)
    use = still if n_still_s >= MIN_STILL_S else np.ones(len(acc), bool)
    fbar = acc[use].mean(axis=0)
    gmean = float(np.linalg.norm(fbar))
    where = "standstill samples" if n_still_s >= MIN_STILL_S else "the whole drive (no standstill)"
    # 1. gravity
    if o.gravity != "auto":
        included = o.gravity == "included"
        gsrc = "given"
    elif not three:
        included = False if gravity_removed_flag else None
        gsrc = "documented by the reader (2-axis accelerometer: not checkable)"
        if included is None:
            notes.append(f"{source}: a 2-axis accelerometer not documented as gravity-free: accelerometer not used")
    elif abs(gmean - G0) <= GRAVITY_TOL:
        included, gsrc = True, f"mean specific force over {where}"
    elif gmean <= GRAVITY_TOL:
        included, gsrc = False, f"mean specific force over {where}"
    else:
        included, gsrc = None, ""
        notes.append(f"{source}: mean specific force {gmean:.2f} m/s^2 over {where} is neither ~{G0:.1f} (gravity "
                     "included) nor ~0 (removed): wrong units or axes? accelerometer not used")
    if included is not None and gravity_removed_flag is not None and o.gravity == "auto" and three \
            and included == bool(gravity_removed_flag):
        notes.append(f"{source}: documented as gravity {'removed' if gravity_removed_flag else 'included'}, but the "
                     f"data say {'included' if included else 'removed'} (mean |f| {gmean:.2f} m/s^2): the data win")
    # 2. forward axis (on a coarsely levelled accelerometer; trends removed, so the tilt barely matters)
    raw_rate = gyro[:, 2] if gyro.shape[1] == 3 else gyro[:, 0]
    v_w = wheel_speed(enc_stamps, counts, m_per_count, imu.stamps)
    # the centripetal term v (w - b) needs a bias-free rate: a MEMS turn-on offset of 0.5 deg/s is 0.09 m/s^2 of
    # lateral acceleration at 10 m/s, which the tilt filter would take for roll and the smoother for a rate
    b0 = float(np.median(raw_rate[still])) if still.sum() >= 10 else 0.0
    _, a_gt = wheel_accel_gt(imu.stamps, v_w, raw_rate - b0, T_gt_wheel)
    moving = np.abs(v_w) > MOVING_MPS
    auto_tilt = isinstance(o.tilt, str) and o.tilt == "auto"
    if isinstance(o.tilt, str) and o.tilt == "none":
        R, tsrc = np.eye(3), "given: none"
    elif not isinstance(o.tilt, str):
        R, tsrc = tilt_rotation(*o.tilt), "given"
    elif included and three:
        R = level_rotation(acc.mean(axis=0))
        tsrc = ("mean gravity direction over the drive, the wheel's own acceleration removed (the vehicle's "
                "average attitude; stops alone would take their slope for the mounting)")
    else:
        R, tsrc = np.eye(3), "not observable (gravity removed): assumed level"
    f_level = np.dot(acc, R.T) if three else np.column_stack([acc[:, :2], np.zeros(len(acc))])
    if isinstance(o.yaw, str):
        alpha, _, _ = forward_yaw(imu.stamps, f_level[:, :2], a_gt, moving)
        ysrc = "fit of the specific force to the wheel's acceleration"
    else:
        alpha, ysrc = float(o.yaw), "given"
    # 3. mounting tilt: the mean up direction once the wheel's acceleration is taken out
    if auto_tilt and included and three:
        a_level = np.dot(a_gt, _rot_z(alpha))          # R(-alpha) a, row-wise
        up = (f_level - np.column_stack([a_level, np.zeros(len(a_level))])).mean(axis=0)
        R = level_rotation(up) @ R
        f_level = np.dot(acc, R.T)
    w_level = np.dot(gyro, R.T) if three else gyro
    # the yaw rate about the vertical differs from the sensor z rate by 1 - cos(tilt) (1.5e-4 at 1 deg): below
    # GYRO_TILT_MIN the accelerometer bias (~0.05 m/s^2 = 0.3 deg of apparent tilt) and the route's mean grade
    # make the tilt as uncertain as its effect, so the gyro z axis is used as it is (OG stays the paper's on
    # level IMUs)
    tilt_angle = float(np.arccos(np.clip(R[2, 2], -1.0, 1.0)))
    levelled = three and tilt_angle >= GYRO_TILT_MIN
    yaw_rate = w_level[:, 2] if levelled else raw_rate
    out = ImuAlignment(included, gmean, R, alpha, yaw_rate, None, False, tilt_source=tsrc, yaw_source=ysrc,
                       notes=notes, gyro_levelled=levelled)
    if included is None:
        out.yaw_source = "not estimated"
        out.reason = notes[-1]
        return out
    # 4. grade / body tilt
    a_level = np.dot(a_gt, _rot_z(alpha))              # R(-alpha) a, row-wise
    if included and three:
        tau = track_tilt(imu.stamps, f_level, w_level, a_level, still, o.filter_tau_s, o.outlier_mps2)
        f_h = f_level[:, :2] - G0 * tau
        out.grade_max = float(np.max(np.linalg.norm(tau, axis=1)))
    else:
        f_h = f_level[:, :2]
    out.accel_gt = np.dot(f_h, _rot_z(alpha).T)
    if moving.sum() < 50:
        notes.append(f"{source}: too little driving to check the accelerometer against the wheel; not used")
        out.reason = notes[-1]
        return out
    idx = _decimated(imu.stamps, moving)
    fa = moving_mean(imu.stamps, out.accel_gt, SMOOTH_S, idx)
    aw = moving_mean(imu.stamps, a_gt, SMOOTH_S, idx)
    out.fit_r2, out.fit_scale = fit_quality(fa, aw)
    signal = float(np.linalg.norm(aw.std(axis=0)))
    if signal < MIN_SIGNAL_MPS2:
        notes.append(f"{source}: the vehicle barely accelerates (wheel acceleration std {signal:.3f} m/s^2 against "
                     f"{float(np.linalg.norm((fa - aw).std(axis=0))):.3f} m/s^2 of accelerometer noise and vibration, "
                     f"{MIN_SIGNAL_MPS2} needed): the accelerometer cannot be aligned or add information; not used")
        out.reason = notes[-1]
        return out
    out.usable = bool(out.fit_r2 >= o.min_fit_r2 and 0.8 <= out.fit_scale <= 1.25)
    if not out.usable:
        spread = float(np.linalg.norm(fa.std(axis=0)))
        notes.append(f"{source}: the accelerometer does not follow the wheel's acceleration (r2 {out.fit_r2:.2f}, "
                     f"scale {out.fit_scale:.2f}; the wheel's acceleration varies by {signal:.2f} m/s^2 (std), the "
                     f"accelerometer's by {spread:.2f}): too little acceleration against its noise and vibration, "
                     "or wrong axes / units; accelerometer not used")
        out.reason = notes[-1]
    return out
