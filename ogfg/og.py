"""OG ("Odometer-Gyroscope") dead reckoning, exactly as the paper integrates it, vectorised.

Time line: the **union** of encoder and gyro stamps inside the span both streams cover. On it the
cumulative encoder count and the gyro rate are linearly interpolated, so

* ``d_k  = m_per_count * (c(t_{k+1}) - c(t_k))`` (the wheel's travelled distance, metres);
* ``dtheta_k = 1/2 (w_k - b_k + w_{k+1} - b_{k+1}) (t_{k+1} - t_k)``: the trapezoid of the gyro,
  which on this time line is the exact integral of the piecewise-linear gyro signal;
* ``X_{k+1} = X_k * Exp([d_k, l_k, dtheta_k])``: the paper's arc model
  ``p_{k+1} = p_k + R(theta_k) d_k/dtheta_k [sin dtheta_k, 1 - cos dtheta_k]`` for ``l_k = 0``;
  with a calibrated rear cornering compliance C (``Calibration.rear_compliance``, rad per m/s^2;
  default 0) the wheel also slides sideways by ``l_k = C u_k omega_k d_k`` (``u_k = d_k / dt_k``,
  ``omega_k = dtheta_k / dt_k``; :attr:`OdometrySteps.lateral`): non-rigid tyres in turns.
The gyro is first multiplied by ``Calibration.gyro_scale`` (default 1: as logged, the paper's).

The pose is the **wheel frame** (x along the rolling direction) in an odometry frame equal to the
wheel frame at the first stamp. Gyro bias ``b``: initialised from the mean gyro over the first
``init_s`` seconds of standstill, then updated while the vehicle stands still by the first-order
low-pass filter ``b <- b + (dt / tau) (w - b)`` (per gyro sample) and held while it moves.

**Standstill** is judged by :mod:`ogfg.standstill` from every sensor, not from the encoder alone (a
locked wheel in a slide and a robot turning in place show no wheel motion): pass 1 with the
encoder and the raw gyro, then the IMU alignment (:mod:`ogfg.imu_alignment`: gravity, mounting
tilt, forward axis, grade; the yaw rate is taken about the vehicle's vertical), then pass 2 with
the bias of pass 1 and the accelerometer, which gives the final bias. On clean data (a Boreas-like
gravity-free IMU aligned with the vehicle, genuine stops) this is the paper's estimator.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from scipy.signal import lfilter

from factors import se2

from . import standstill as SS
from .arrays import sorted_unique
from .drive import Drive
from .errors import InputError
from .imu_alignment import AlignmentOptions, ImuAlignment, align_imu
from .standstill import Standstill, StandstillParams
from .trajectory import Trajectory


@dataclass
class BiasParams:
    """OG settings: the gyro-bias estimator (defaults follow the paper: 2 s initial stationary
    window), the standstill detector and the IMU alignment."""
    init_s: float = 2.0            # length of the stationary window for the initial estimate [s]
    tau_s: float = 10.0            # time constant of the low-pass update during stops [s]
    update_during_stops: bool = True
    fixed: float | None = None     # use this bias [rad/s] instead of estimating it
    standstill: StandstillParams = field(default_factory=StandstillParams)
    imu: AlignmentOptions = field(default_factory=AlignmentOptions)


@dataclass
class OdometrySteps:
    """OG increments on the merged time line (inputs to OG and to preintegration).

    ``stamps`` (K+1,) int64 ns; ``d`` (K,) m; ``dtheta_raw`` (K,) rad, gyro trapezoid *without*
    bias correction (the rate about the vehicle's vertical, ``alignment.yaw_rate``); ``dt`` (K,) s;
    ``bias`` (K+1,) rad/s, OG's bias estimate at each stamp; ``still`` (K+1,) bool, the standstill
    flag; ``standstill`` the detector's output at the IMU stamps; ``alignment`` the IMU alignment.
    """
    stamps: np.ndarray
    d: np.ndarray
    dtheta_raw: np.ndarray
    dt: np.ndarray
    bias: np.ndarray
    still: np.ndarray
    warnings: list = field(default_factory=list)
    standstill: Standstill | None = None
    alignment: ImuAlignment | None = None
    compliance: float = 0.0        # rear cornering compliance C [rad per m/s^2] (Calibration.rear_compliance)

    @property
    def dtheta(self) -> np.ndarray:
        """Bias-corrected yaw increments (trapezoid of w - b)."""
        return self.dtheta_raw - 0.5 * (self.bias[:-1] + self.bias[1:]) * self.dt

    @property
    def lateral(self) -> np.ndarray | None:
        """(K,) m: the wheel's sideways displacement per step from the cornering compliance,
        ``C u omega d = C d^2 dtheta / dt^2`` (at OG's bias); None for rigid tyres (C = 0)."""
        if not self.compliance:
            return None
        dt = np.where(self.dt > 0, self.dt, 1.0)
        return np.where(self.dt > 0, self.compliance * self.d * self.d * self.dtheta / (dt * dt), 0.0)

    def __len__(self):
        return len(self.d)


@dataclass
class OGResult:
    trajectory: Trajectory          # wheel frame in the odometry frame, on the merged time line
    steps: OdometrySteps            # increments; steps.bias is the bias at trajectory.stamps
    warnings: list = field(default_factory=list)

    def at(self, stamps) -> Trajectory:
        """Wheel-frame poses at arbitrary stamps (linear interpolation on the merged time line)."""
        return self.trajectory.interpolate(stamps)


def estimate_bias(gyro_stamps, yaw_rate, still, params: BiasParams):
    """Bias at every gyro sample (see module docstring). Returns (bias, warnings)."""
    n = len(yaw_rate)
    warnings = []
    if params.fixed is not None:
        return np.full(n, float(params.fixed)), warnings
    starts, ends = SS.runs(still)
    dur = (gyro_stamps[np.maximum(ends - 1, 0)] - gyro_stamps[starts]) * 1e-9 if len(starts) else np.array([])
    long_runs = np.flatnonzero(dur >= params.init_s - 1e-9) if len(starts) else np.array([], int)
    if len(long_runs):
        s = starts[long_runs[0]]
        e = np.searchsorted(gyro_stamps, gyro_stamps[s] + int(params.init_s * 1e9), side="right")
        b0 = float(np.mean(yaw_rate[s:e]))
        init_end = e
    elif still.sum() > 0:
        b0 = float(np.mean(yaw_rate[still]))
        init_end = 0
        warnings.append(f"no stationary window of {params.init_s:g} s: initial gyro bias is the mean "
                        f"over {still.sum()} stationary samples ({b0:.2e} rad/s)")
    else:
        b0 = 0.0
        init_end = 0
        warnings.append("the vehicle never stands still: gyro bias fixed at 0 (no estimate possible)")
    bias = np.full(n, b0)
    if not params.update_during_stops or len(starts) == 0:
        return bias, warnings
    dt = np.median(np.diff(gyro_stamps)) * 1e-9 if n > 1 else 0.0
    alpha = min(1.0, dt / params.tau_s) if params.tau_s > 0 else 1.0
    b = b0
    # Loop over stops (a handful), never over samples: each stop is one IIR filter call.
    prev_end = 0
    for s, e in zip(starts, ends):
        s = max(s, init_end)  # the initial window already fed b0
        if e <= s:
            continue
        bias[prev_end:s] = b
        seg = yaw_rate[s:e]
        out, _ = lfilter([alpha], [1.0, -(1.0 - alpha)], seg, zi=[(1.0 - alpha) * b])
        bias[s:e] = out
        b = out[-1]
        prev_end = e
    bias[prev_end:] = b
    return bias, warnings


def check_coverage(drive: Drive, max_gap_s: float = 1.0):
    """Raise an InputError if the gyro does not cover the encoder span (or vice versa)."""
    e0, e1 = drive.encoder.stamps[0], drive.encoder.stamps[-1]
    g0, g1 = drive.imu.stamps[0], drive.imu.stamps[-1]
    tol = int(max_gap_s * 1e9)
    if g0 > e0 + tol or g1 < e1 - tol:
        raise InputError(
            f"{drive.imu.source or 'gyro'}: gyro stamps [{g0 * 1e-9:.3f}, {g1 * 1e-9:.3f}] s do not cover "
            f"the encoder span [{e0 * 1e-9:.3f}, {e1 * 1e-9:.3f}] s of {drive.encoder.source or 'encoder'} "
            f"(allowed slack {max_gap_s} s); check clocks or crop the encoder data")
    if min(e1, g1) <= max(e0, g0):
        raise InputError(f"{drive.encoder.source or 'encoder'} and {drive.imu.source or 'gyro'}: "
                         "time spans do not overlap")



def bias_and_standstill(drive: Drive, params: BiasParams) -> tuple[np.ndarray, Standstill, ImuAlignment, list]:
    """Gyro bias at the IMU stamps, the standstill detector's output and the IMU alignment, in the
    order the module docstring gives (pass 1, alignment, pass 2). Returns (bias, standstill,
    alignment, warnings)."""
    enc, imu, p = drive.encoder, drive.imu, params.standstill
    if drive.calib.gyro_scale != 1.0:                 # the calibration's scale-factor correction, first
        imu = dataclasses.replace(imu, gyro=imu.gyro * drive.calib.gyro_scale)
    mpc = drive.calib.m_per_count
    first = SS.detect(enc.stamps, enc.counts, mpc, imu.stamps, imu.yaw_rate, p)
    al = align_imu(imu, enc.stamps, enc.counts, mpc, drive.calib.T_gt_wheel, first.mask, params.imu,
                   drive.meta.get("accel_gravity_removed"), source=imu.source or "imu")
    acc = al.accel_gt if al.usable else None
    w = al.yaw_rate
    if acc is not None or al.gyro_levelled:          # pass 1 again with what the alignment added
        first = SS.detect(enc.stamps, enc.counts, mpc, imu.stamps, w, p, None, acc, first)
    b1, _ = estimate_bias(imu.stamps, w, first.mask, params)
    still = SS.detect(enc.stamps, enc.counts, mpc, imu.stamps, w, p, b1, acc, first)
    bias, warnings = estimate_bias(imu.stamps, w, still.mask, params)
    return bias, still, al, warnings


def merged_steps(drive: Drive, params: BiasParams | None = None) -> OdometrySteps:
    """Build the merged time line and OG increments (vectorised)."""
    params = params or BiasParams()
    check_coverage(drive)
    enc, imu = drive.encoder, drive.imu
    t0 = max(enc.stamps[0], imu.stamps[0])
    t1 = min(enc.stamps[-1], imu.stamps[-1])
    st = sorted_unique(np.concatenate([enc.stamps[(enc.stamps >= t0) & (enc.stamps <= t1)],
                                       imu.stamps[(imu.stamps >= t0) & (imu.stamps <= t1)]]))
    tf = (st - t0).astype(float)
    c = np.interp(tf, (enc.stamps - t0).astype(float), enc.counts.astype(float))
    bias_g, still_g, al, warnings = bias_and_standstill(drive, params)
    tg = (imu.stamps - t0).astype(float)
    w, bias, still = (np.interp(tf, tg, f) for f in (al.yaw_rate, bias_g, still_g.mask.astype(float)))
    dt = np.diff(st) * 1e-9
    return OdometrySteps(st, drive.calib.m_per_count * np.diff(c), 0.5 * (w[:-1] + w[1:]) * dt,
                         dt, bias, still > 0.5, warnings, still_g, al, drive.calib.rear_compliance)


def run_og(drive: Drive, params: BiasParams | None = None) -> OGResult:
    """OG dead reckoning of the wheel frame (see module docstring)."""
    params = params or BiasParams()
    steps = merged_steps(drive, params)
    poses = se2.accumulate_arc(steps.d, steps.dtheta, lateral=steps.lateral)
    traj = Trajectory(steps.stamps, poses, frame="wheel", world="odom",
                      meta={"sequence": drive.sequence, "estimator": "og"})
    return OGResult(traj, steps, list(steps.warnings))


def integrate_increments(stamps, d, dtheta, start=(0.0, 0.0, 0.0), frame="body", world="odom") -> Trajectory:
    """OG from precomputed increments (distance d_k [m] and heading change dtheta_k [rad] between
    ``stamps[k]`` and ``stamps[k+1]``), e.g. the CMU Plaza ``DR`` stream."""
    return Trajectory(stamps, se2.accumulate_arc(d, dtheta, start), frame=frame, world=world)
