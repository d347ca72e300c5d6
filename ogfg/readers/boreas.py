"""Boreas sequence folder -> :class:`ogfg.Drive` (wheel encoder, gyro, ground truth, radar reference).

Layout read (paths relative to the sequence folder; formats in ``../shared/README.md``):

* several wheels (ogfg's extension; the simulator writes it): ``applanix/wheels.csv``
  ``GPSTime,<wheel name>,...`` instead of dmi.csv, one counter column per wheel with dmi.csv's
  stamps, repairs and checks; their scales and poses from the calibration's ``wheels:`` entries
  (a wheel without one: the top-level m_per_count, pose unknown; noted). ``Drive.encoders`` = the
  wheels, ``Drive.encoder`` = OG's wheel (``og_wheel``: :mod:`ogfg.readers.wheels`; default the
  mean of all), ``calib.m_per_count`` / ``T_gt_wheel`` its scale and pose (unknown wheel poses: the
  calibration's ``wheel``). Both dmi.csv and wheels.csv in one folder is an InputError.
* ``applanix/dmi.csv`` ``GPSTime,pulse_count``: decimal-seconds stamps (parsed as strings to int64
  ns), cumulative rear-left wheel counts rolling over at 2^24. **Repair**: every step is taken
  modulo 2^24 into [-2^23, 2^23) (roll-over unwrap, counted in ``meta['repairs']``); small
  negative steps are real (roll-back after stops) and kept. A step faster than ``max_speed_mps``
  or a gap longer than ``max_gap_s`` is an ``InputError``.
* gyro, ``gyro='auto'`` picks the first present of ``applanix/imu.csv`` (Applanix frame, bias
  corrected), ``applanix/imu_raw.csv`` (same columns, raw), ``imu/dmu_imu.csv`` (Boreas-RT,
  ``time,wx,wy,wz,ax,ay,az``, ns, rotated into the Applanix frame by ``calib/T_applanix_dmu.txt``).
  The Applanix files list ``GPSTime,angvel_z,angvel_y,angvel_x,accelz,accely,accelx``; ImuData
  columns are always [x, y, z] (Applanix x right, y forward, z up; yaw rate = +z).
  With ground truth, the gyro z axis must correlate with the GT yaw rate (``meta['gyro_gt_yaw_corr']``);
  a correlation below -0.5 raises (flipped axis; override with ``gyro_yaw_sign=-1``, which negates
  the gyro z column and nothing else).
* ground truth (the Applanix frame, planar, ENU with one origin for every file of the sequence,
  ``meta['enu_origin']``): ``applanix/gps_post_process.csv`` if present, else
  ``applanix/lidar_poses.csv`` through ``calib/T_applanix_lidar.txt``, else ``radar_poses.csv``
  through T_applanix_radar (lever-arm term included, see ``boreas_poses.PoseFile.transformed``).
  Its ``body_rates`` are the Applanix frame's ``angvel_x, angvel_y, angvel_z`` (rad/s about its own
  axes: x right, y forward, z up) and ``wheel_z`` the encoder wheel's height in it
  (:func:`boreas_wheel_z`: Boreas-RT ``calib/T_applanix_wheel.txt`` > a simulated folder's
  ``truth/meta.yaml`` (``-vehicle.gt_height_m``) > the original Boreas rig, -1.61 m), for the
  velocity calibration's 3-D lever arm (``ogfg.calibration``). Measured on the real lidar poses
  (10 Hz): ``angvel_x/y`` carry ~0.04 rad/s of sample-to-sample noise (aliased vibration?) that
  the velocities do not show, i.e. ~0.05 m/s on the wheel-height velocity of a 0.2 s window.
* leaderboard reference: ``Drive.gt_radar`` = the radar frame's z-up twin from ``radar_poses.csv``;
  ``Drive.output_stamps`` = the radar stamps.
* calibration precedence: ``calib`` argument > ``calib/ogfg_calib.yaml|.yml|.json`` >
  Boreas-RT ``calib/T_applanix_wheel.txt`` with ``m_per_count = 2 pi wheel_radius / 4096``
  (``calib/misc_calibrations.yaml``, default 0.34 m) > the Boreas defaults of ``ogfg.drive``.
  ``T_gt_radar``: the calibration's > ``T_applanix_lidar . inv(T_radar_lidar)`` > estimated from
  the pose files (median relative pose, spread in ``meta['T_gt_radar_spread']``).

``Drive.sources`` says which file fed what; ``Drive.meta`` holds ``repairs`` (duplicate rows,
roll-overs), ``warnings``, ``enu_origin``, ``encoder`` (roll-overs, negative steps) and, with
ground truth, the consistency checks: ``gyro_gt_yaw_corr``, ``encoder_gt_scale`` (GT wheel travel
/ encoder travel; negative raises), ``encoder_gt_lag_s`` (how late the dmi.csv stamps are against
the GT, from the wheel-speed cross-correlation; None when the speed profile has no clear peak).
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from factors import se2

from ..checks import lag_s
from ..drive import Calibration, Drive, EncoderData, GroundTruth, ImuData
from ..og import check_coverage
from .boreas_poses import (PoseFile, inverse_se3, matrix_from_planar, planar_extrinsic,
                           read_calib_matrix)
from .truth import load_truth
from .wheels import og_wheel as make_og_wheel, wheel_calibrations
from .csvtable import InputError, Table, check_gaps, read_table

COUNTER_BITS = 24                  # dmi.csv pulse_count rolls over at 2^24
WHEEL_COUNTS_PER_REV = 4096        # 1024 PPR x4 quadrature (Boreas-RT convention)
DEFAULT_WHEEL_RADIUS = 0.34        # m, pyboreas' default when misc_calibrations.yaml lacks it

WHEELS_FILE = "applanix/wheels.csv"  # several wheels (instead of dmi.csv): GPSTime,<name>,... (ogfg.sim writes it)
GYRO_FILES = {"imu": "applanix/imu.csv", "imu_raw": "applanix/imu_raw.csv", "dmu": "imu/dmu_imu.csv"}
GT_FILES = {"gps": "applanix/gps_post_process.csv", "lidar": "applanix/lidar_poses.csv",
            "radar": "applanix/radar_poses.csv"}
APPLANIX_IMU_COLUMNS = ["angvel_z", "angvel_y", "angvel_x", "accelz", "accely", "accelx"]
DMU_COLUMNS = ["wx", "wy", "wz", "ax", "ay", "az"]

BOREAS_WHEEL_Z = -1.61             # m: the rear-left wheel's height in the Applanix frame (original Boreas rig)
MOVING_SPEED_MPS = 1.0             # "moving" for the GT consistency checks
YAW_FLIP_CORR = -0.5               # gyro vs GT yaw-rate correlation below this raises


# --------------------------------------------------------------------------------------------
# encoder
def unwrap_counter(counts, bits: int = COUNTER_BITS) -> tuple[np.ndarray, int]:
    """Cumulative counter with roll-over at 2^bits -> int64 counts without roll-over.

    Every step is taken modulo 2^bits into [-2^(bits-1), 2^(bits-1)), so small negative steps
    survive. Returns (counts starting at ``counts[0]``, number of steps that wrapped)."""
    c = np.asarray(counts, dtype=np.int64)
    if len(c) < 2:
        return c.copy(), 0
    m, h = np.int64(1) << bits, np.int64(1) << (bits - 1)
    steps = np.diff(c)
    wrapped = (steps + h) % m - h
    return np.concatenate([[c[0]], c[0] + np.cumsum(wrapped)]), int(np.count_nonzero(wrapped != steps))


def _counter_column(path: Path, t: Table, column: str, m_per_count: float, max_speed_mps: float, repairs: list
                    ) -> tuple[np.ndarray, dict]:
    """One cumulative 2^24 counter column of ``t`` -> (unwrapped int64 counts, stats); the checks of
    the module docstring (integer counts, speed limit), errors naming the file, row and column."""
    raw = t[column]
    bad = (raw != np.round(raw)) | (np.abs(raw) > 2.0 ** 53)
    if bad.any():
        i = int(np.argmax(bad))
        raise InputError(f"{path}: row {t.rows[i]}: {column} {float(raw[i])!r} is not an integer count")
    counts, n_wraps = unwrap_counter(raw.astype(np.int64))
    what = "" if column == "pulse_count" else f"{column}: "        # dmi.csv's messages as they always were
    if n_wraps:
        repairs.append(f"{path.name}: {what}unwrapped {n_wraps} roll-over(s) of the 2^{COUNTER_BITS} pulse counter")
    steps = np.diff(counts)
    dt = np.diff(t.stamps) * 1e-9
    speed = np.abs(steps) * m_per_count / dt if len(dt) else np.zeros(0)
    if len(speed) and speed.max() > max_speed_mps:
        i = int(np.argmax(speed > max_speed_mps))
        raise InputError(f"{path}: row {t.rows[i + 1]}: {what}counter jumps by {int(steps[i])} counts in "
                         f"{dt[i]:.4f} s = {speed[i]:.1f} m/s after row {t.rows[i]} (limit {max_speed_mps:g} m/s at "
                         f"{m_per_count:.4e} m/count); a glitch in the encoder log?")
    neg = steps < 0
    return counts, {"roll_overs": n_wraps, "negative_steps": int(neg.sum()),
                    "negative_travel_m": float(-steps[neg].sum() * m_per_count)}


def read_dmi(path, m_per_count: float, max_gap_s: float = 0.5, max_speed_mps: float = 70.0
             ) -> tuple[EncoderData, Table, list, dict]:
    """``applanix/dmi.csv`` -> (EncoderData, the table, repairs, stats). See the module docstring."""
    path = Path(path)
    t = read_table(path, ["pulse_count"], stamp_column="GPSTime", stamp_unit="s")
    check_gaps(t, max_gap_s, "wheel encoder")
    repairs = list(t.repairs)
    counts, stats = _counter_column(path, t, "pulse_count", m_per_count, max_speed_mps, repairs)
    return EncoderData(t.stamps, counts, source=str(path)), t, repairs, stats


def read_wheels(path, cal: Calibration, max_gap_s: float = 0.5, max_speed_mps: float = 70.0, notes=None
                ) -> tuple[list, dict, Table, list, dict]:
    """``applanix/wheels.csv`` (``GPSTime,<name>,...``: one 2^24 counter per wheel, as dmi.csv) ->
    (EncoderData per wheel, name -> WheelCalibration, table, repairs, stats per wheel)."""
    path = Path(path)
    head = path.read_text(errors="replace").split("\n", 1)[0].lstrip("\ufeff")
    names = [h.strip() for h in head.split(",")[1:] if h.strip()]
    if len(names) < 1:
        raise InputError(f"{path}: row 1: expected GPSTime and one counter column per wheel, got {head!r}")
    t = read_table(path, names, stamp_column="GPSTime", stamp_unit="s")
    check_gaps(t, max_gap_s, "wheel encoder")
    calibs = wheel_calibrations(names, cal.wheels, cal.m_per_count, str(path), notes if notes is not None else [])
    repairs, encs, stats = list(t.repairs), [], {}
    for n in names:                      # loop over wheels (2-4)
        c, stats[n] = _counter_column(path, t, n, calibs[n].m_per_count, max_speed_mps, repairs)
        encs.append(EncoderData(t.stamps, c, source=f"{path}:{n}", name=n))
    return encs, calibs, t, repairs, stats


# --------------------------------------------------------------------------------------------
# gyro
def read_applanix_imu(path, max_gap_s: float = 0.5) -> tuple[ImuData, Table]:
    """``applanix/imu.csv`` or ``imu_raw.csv`` -> ImuData (columns [x, y, z], Applanix frame)."""
    path = Path(path)
    t = read_table(path, APPLANIX_IMU_COLUMNS, stamp_column="GPSTime", stamp_unit="s")
    check_gaps(t, max_gap_s, "gyro")
    gyro = np.column_stack([t["angvel_x"], t["angvel_y"], t["angvel_z"]])
    accel = np.column_stack([t["accelx"], t["accely"], t["accelz"]])
    return ImuData(t.stamps, gyro, accel, source=str(path)), t


def read_dmu_imu(path, T_applanix_dmu: np.ndarray | None = None, max_gap_s: float = 0.5
                 ) -> tuple[ImuData, Table]:
    """Boreas-RT ``imu/dmu_imu.csv`` (ns stamps) -> ImuData rotated into the Applanix frame by the
    rotation block of ``T_applanix_dmu`` (identity if None). Its accelerometer keeps gravity."""
    path = Path(path)
    t = read_table(path, DMU_COLUMNS, stamp_column="time", stamp_unit="auto")
    check_gaps(t, max_gap_s, "gyro")
    R = np.eye(3) if T_applanix_dmu is None else np.asarray(T_applanix_dmu, float)[:3, :3]
    gyro = np.column_stack([t["wx"], t["wy"], t["wz"]]) @ R.T
    accel = np.column_stack([t["ax"], t["ay"], t["az"]]) @ R.T
    return ImuData(t.stamps, gyro, accel, source=str(path)), t


def _read_gyro(seq: Path, gyro: str, max_gap_s: float, notes: list):
    if gyro == "auto":
        kind = next((k for k, rel in GYRO_FILES.items() if (seq / rel).is_file()), None)
        if kind is None:
            raise InputError(f"{seq}: no gyro file; looked for " + ", ".join(GYRO_FILES.values()))
    elif gyro in GYRO_FILES:
        kind = gyro
    else:
        raise ValueError(f"gyro must be 'auto' or one of {list(GYRO_FILES)}, got {gyro!r}")
    path = seq / GYRO_FILES[kind]
    if kind == "dmu":
        T_file = seq / "calib" / "T_applanix_dmu.txt"
        T = read_calib_matrix(T_file) if T_file.is_file() else None
        if T is None:
            notes.append(f"{T_file} not found: DMU axes assumed equal to the Applanix axes")
        imu, table = read_dmu_imu(path, T, max_gap_s)
        src = f"{GYRO_FILES[kind]}" + (" rotated by calib/T_applanix_dmu.txt" if T is not None else "")
    else:
        if not path.is_file():
            raise InputError(f"{path}: file not found (gyro={gyro!r})")
        imu, table = read_applanix_imu(path, max_gap_s)
        src = GYRO_FILES[kind]
    return imu, table, kind, src


def yaw_rate_correlation(imu: ImuData, gt: GroundTruth, min_speed_mps: float = MOVING_SPEED_MPS,
                         min_samples: int = 100) -> tuple[float | None, int]:
    """Correlation of the gyro z rate with the GT yaw rate (interpolated at the gyro stamps) over
    the samples where the GT moves faster than ``min_speed_mps``. (None, n) if not enough data."""
    if gt is None or gt.yaw_rate is None or len(gt.stamps) < 2:
        return None, 0
    ts = gt.stamps
    m = (imu.stamps >= ts[0]) & (imu.stamps <= ts[-1])
    if m.sum() < min_samples:
        return None, int(m.sum())
    ref = ts[0]
    q = (imu.stamps[m] - ref).astype(float)
    tg = (ts - ref).astype(float)
    w_gt = np.interp(q, tg, gt.yaw_rate)
    if gt.body_velocity is not None:
        speed = np.interp(q, tg, np.linalg.norm(gt.body_velocity, axis=1))
        moving = speed > min_speed_mps
    else:
        moving = np.ones(len(q), bool)
    w = imu.yaw_rate[m][moving]
    w_gt = w_gt[moving]
    if len(w) < min_samples or np.std(w_gt) < 1e-3 or np.std(w) == 0:
        return None, len(w)
    return float(np.corrcoef(w, w_gt)[0, 1]), len(w)


# --------------------------------------------------------------------------------------------
# calibration
def _wheel_radius(calib_dir: Path) -> tuple[float, str]:
    f = calib_dir / "misc_calibrations.yaml"
    if not f.is_file():
        return DEFAULT_WHEEL_RADIUS, f"default wheel radius {DEFAULT_WHEEL_RADIUS} m"
    import yaml
    try:
        d = yaml.safe_load(f.read_text()) or {}
        r = float(d.get("wheel_radius", DEFAULT_WHEEL_RADIUS)) if isinstance(d, dict) else None
    except (yaml.YAMLError, TypeError, ValueError) as e:
        raise InputError(f"{f}: cannot read wheel_radius ({e})") from None
    if r is None or not 0.05 < r < 2.0:
        raise InputError(f"{f}: wheel_radius must be a number of metres in (0.05, 2), got {d!r}")
    return r, f"wheel_radius {r} m from calib/misc_calibrations.yaml"


def boreas_calibration(seq_dir, calib=None) -> tuple[Calibration, str]:
    """Resolve the calibration (precedence in the module docstring). Returns (Calibration, source)."""
    seq = Path(seq_dir)
    if isinstance(calib, Calibration):
        return calib, "calibration argument"
    cands = [Path(calib)] if calib is not None else \
        [seq / "calib" / n for n in ("ogfg_calib.yaml", "ogfg_calib.yml", "ogfg_calib.json")]
    for f in cands:
        if calib is not None or f.is_file():
            try:
                return Calibration.load(f), str(f)
            except (OSError, ValueError) as e:
                raise InputError(f"{f}: {e}" if str(f) not in str(e) else str(e)) from None
    wf = seq / "calib" / "T_applanix_wheel.txt"
    if wf.is_file():
        r, rsrc = _wheel_radius(seq / "calib")
        pose = planar_extrinsic(read_calib_matrix(wf))
        c = Calibration(2 * np.pi * r / WHEEL_COUNTS_PER_REV, pose,
                        notes=f"Boreas-RT: wheel pose from calib/T_applanix_wheel.txt, m_per_count = "
                              f"2 pi r / {WHEEL_COUNTS_PER_REV} with {rsrc}")
        return c, f"calib/T_applanix_wheel.txt + {rsrc}"
    return Calibration(notes="Boreas defaults (ogfg.drive)"), "Boreas defaults (ogfg.drive)"


# --------------------------------------------------------------------------------------------
# ground truth
def estimate_T_gt_radar(gt_traj, radar_traj) -> tuple[tuple, dict]:
    """Planar pose of the radar twin in the GT frame: per-stamp ``T_enu_gt^-1 T_enu_radar`` with
    the GT interpolated at the radar stamps; returns (median pose, spread) where the spread is
    the robust sigma (1.4826 MAD) and the maximum deviation of x, y [m] and yaw [deg]."""
    m = (radar_traj.stamps >= gt_traj.stamps[0]) & (radar_traj.stamps <= gt_traj.stamps[-1])
    if m.sum() < 10:
        raise InputError(f"{radar_traj.meta.get('source', 'radar poses')}: fewer than 10 radar stamps inside "
                         "the ground-truth span; cannot estimate T_gt_radar")
    rel = se2.between(gt_traj.interpolate(radar_traj.stamps[m]).poses, radar_traj.poses[m])
    yaw0 = rel[0, 2]
    rel[:, 2] = yaw0 + se2.wrap(rel[:, 2] - yaw0)
    med = np.median(rel, axis=0)
    dev = np.abs(rel - med)
    sig = 1.4826 * np.median(dev, axis=0)
    mx = dev.max(axis=0)
    spread = {"n": int(m.sum()), "sigma_x_m": float(sig[0]), "sigma_y_m": float(sig[1]),
              "sigma_yaw_deg": float(np.degrees(sig[2])), "max_x_m": float(mx[0]), "max_y_m": float(mx[1]),
              "max_yaw_deg": float(np.degrees(mx[2]))}
    return (float(med[0]), float(med[1]), float(se2.wrap(med[2]))), spread


def _T_applanix_radar_from_files(calib_dir: Path):
    fa, fr = calib_dir / "T_applanix_lidar.txt", calib_dir / "T_radar_lidar.txt"
    if fa.is_file() and fr.is_file():
        return read_calib_matrix(fa) @ inverse_se3(read_calib_matrix(fr))
    return None


def boreas_wheel_z(seq_dir) -> tuple[float, str]:
    """Height [m] of the encoder wheel in the Applanix frame (z up, negative below its origin) and
    where it came from: the z of Boreas-RT's ``calib/T_applanix_wheel.txt``, else the simulator's
    ``truth/meta.yaml`` (``-parameters.vehicle.gt_height_m``: the GT origin's height above the rear
    axle), else :data:`BOREAS_WHEEL_Z` (the original Boreas rig: ~1.61 m below)."""
    seq = Path(seq_dir)
    wf = seq / "calib" / "T_applanix_wheel.txt"
    if wf.is_file():
        return float(read_calib_matrix(wf)[2, 3]), "calib/T_applanix_wheel.txt"
    mf = seq / "truth" / "meta.yaml"
    if mf.is_file():
        import yaml
        try:
            meta = yaml.safe_load(mf.read_text()) or {}
            h = float(((meta.get("parameters") or {}).get("vehicle") or {}).get("gt_height_m", 0.0))
        except (yaml.YAMLError, AttributeError, TypeError, ValueError) as e:
            raise InputError(f"{mf}: cannot read parameters.vehicle.gt_height_m ({e})") from None
        if not np.isfinite(h):
            raise InputError(f"{mf}: parameters.vehicle.gt_height_m is not finite: {h}")
        return -h, "truth/meta.yaml (simulator: -vehicle.gt_height_m)"
    return BOREAS_WHEEL_Z, f"the Boreas rig ({BOREAS_WHEEL_Z} m)"


def read_boreas_gt(seq_dir, which: str = "auto", origin=None, T_gt_radar=None):
    """Applanix-frame planar ground truth of a sequence.

    ``which``: 'auto' | 'gps' | 'lidar' | 'radar'. ``T_gt_radar``: planar radar-twin pose in the
    Applanix frame, used for 'radar' when the calib files cannot give T_applanix_radar.
    Returns (GroundTruth, applanix PoseFile, kind, source text); (None, None, None, reason) when
    'auto' finds nothing usable.
    """
    seq = Path(seq_dir)
    cal = seq / "calib"
    if which not in ("auto", "gps", "lidar", "radar"):
        raise ValueError(f"gt must be 'auto', 'none', 'gps', 'lidar' or 'radar', got {which!r}")
    order = ["gps", "lidar", "radar"] if which == "auto" else [which]
    reasons = []
    for kind in order:
        f = seq / GT_FILES[kind]
        if not f.is_file():
            reasons.append(f"{GT_FILES[kind]} not found")
            continue
        if kind == "gps":
            pf, src = PoseFile(f), GT_FILES[kind]
        elif kind == "lidar":
            fa = cal / "T_applanix_lidar.txt"
            if not fa.is_file():
                reasons.append(f"{GT_FILES[kind]} without calib/T_applanix_lidar.txt")
                continue
            pf = PoseFile(f).transformed(inverse_se3(read_calib_matrix(fa)), f"{f} -> applanix")
            src = f"{GT_FILES[kind]} through inv(calib/T_applanix_lidar.txt)"
        else:
            T = _T_applanix_radar_from_files(cal)
            src = f"{GT_FILES[kind]} through inv(T_applanix_lidar . inv(T_radar_lidar))"
            if T is None and T_gt_radar is not None:
                T = matrix_from_planar(T_gt_radar, z_down=True)
                src = f"{GT_FILES[kind]} through the planar T_gt_radar of the calibration"
            if T is None:
                reasons.append(f"{GT_FILES[kind]} without T_applanix_radar (calib/T_applanix_lidar.txt + "
                               "calib/T_radar_lidar.txt, or T_gt_radar in the calibration)")
                continue
            pf = PoseFile(f).transformed(inverse_se3(T), f"{f} -> applanix")
        if origin is None:
            origin = np.round(pf.position[0, :2])
        traj, v, w = pf.planar(origin, frame="applanix")
        z, _ = boreas_wheel_z(seq)
        return GroundTruth(traj, v, w, source=src, body_rates=pf.twin_body_rates(), wheel_z=z), pf, kind, src
    if which != "auto":
        raise InputError(f"{seq}: cannot build ground truth from '{which}': " + "; ".join(reasons))
    return None, None, None, "; ".join(reasons)


# --------------------------------------------------------------------------------------------
# consistency checks against ground truth
def _gt_wheel_velocity(gt: GroundTruth, calib: Calibration, stamps: np.ndarray | None = None,
                       wheel_z: float | None = None):
    """GT velocity of the wheel point in the wheel frame at ``stamps`` (inside the GT span; None: the
    GT's own stamps): R v_wheel = v_GT + w x p, planar, or with the 3-D lever-arm term of a wheel
    ``wheel_z`` below the GT origin (:func:`ogfg.calibration.gt_velocity_at_wheel_height`)."""
    v, w = gt.body_velocity, gt.yaw_rate
    if wheel_z:
        from ..calibration import gt_velocity_at_wheel_height
        v = gt_velocity_at_wheel_height(gt, wheel_z)
    if stamps is not None:
        ref = gt.stamps[0]
        q = (stamps - ref).astype(float)
        tg = (gt.stamps - ref).astype(float)
        v = np.column_stack([np.interp(q, tg, v[:, 0]), np.interp(q, tg, v[:, 1])])
        w = np.interp(q, tg, w)
    px, py, yaw = calib.T_gt_wheel
    vw = v + w[:, None] * np.array([-py, px])
    return se2.rotate(-yaw, vw)


def _check_encoder_against_gt(enc: EncoderData, enc_table: Table, gt: GroundTruth, calib: Calibration,
                              meta: dict, notes: list):
    m = (enc.stamps >= gt.stamps[0]) & (enc.stamps <= gt.stamps[-1])
    if m.sum() < 10 or gt.body_velocity is None or gt.yaw_rate is None:
        return
    st, c = enc.stamps[m], enc.counts[m].astype(float)
    vwh = _gt_wheel_velocity(gt, calib, st)
    t = (st - st[0]) * 1e-9
    gt_travel = float(np.trapezoid(vwh[:, 0], t)) if hasattr(np, "trapezoid") else float(np.trapz(vwh[:, 0], t))
    enc_travel = float((c[-1] - c[0]) * calib.m_per_count)
    if abs(gt_travel) < 20.0 or abs(enc_travel) < 20.0:
        return
    scale = gt_travel / enc_travel
    meta["encoder_gt_scale"] = scale
    rows = f"rows {enc_table.rows[np.flatnonzero(m)[0]]}-{enc_table.rows[np.flatnonzero(m)[-1]]}"
    if scale < 0:
        raise InputError(f"{enc.source}: {rows}: the encoder counts {enc_travel:+.1f} m while the ground truth "
                         f"moves the wheel {gt_travel:+.1f} m forward: the counter runs backwards (or the wheel "
                         "extrinsic yaw is off by 180 deg)")
    if abs(scale - 1) > 0.05:
        notes.append(f"encoder distance differs from GT wheel travel by {100 * (scale - 1):+.1f} % "
                     f"(m_per_count {calib.m_per_count:.4e}; calibrate it)")
    moving = np.linalg.norm(vwh, axis=1) > MOVING_SPEED_MPS
    if moving.sum() > 10:
        lat = float(np.median(np.abs(vwh[moving, 1])))
        fwd = float(np.median(np.abs(vwh[moving, 0])))
        meta["gt_wheel_lateral_speed_median"] = lat
        if lat > 0.3 * fwd:
            notes.append(f"GT velocity at the wheel is mostly sideways in the wheel frame (median |v_y| {lat:.2f} "
                         f"vs |v_x| {fwd:.2f} m/s): check the wheel extrinsic yaw {calib.T_gt_wheel[2]:.3f} rad")
    # time alignment: wheel speed vs GT wheel speed on a 20 Hz grid
    dt = 0.05
    g = np.arange(0.0, t[-1], dt)
    if len(g) > 200:
        d = np.interp(g, t, c) * calib.m_per_count
        tau = lag_s(np.gradient(d, dt), np.interp(g, t, vwh[:, 0]), dt)    # GT(t) ~ wheel(t - tau)
        lag = None if tau is None else -tau + 0.0
        meta["encoder_gt_lag_s"] = lag
        if lag is not None and abs(lag) > 2 * dt:
            notes.append(f"dmi.csv stamps look {lag:+.2f} s late relative to the GT (cross-correlation of wheel "
                         "speed with GT speed): a clock offset (GPS-UTC leap seconds are 18 s)?")


# --------------------------------------------------------------------------------------------
def _rel(seq: Path, p) -> str:
    try:
        return str(Path(p).relative_to(seq))
    except ValueError:
        return str(p)


def read_boreas(seq_dir, gyro: str = "auto", calib=None, gt: str = "auto", max_gap_s: float = 0.5,
                max_speed_mps: float = 70.0, gyro_yaw_sign: int = +1, og_wheel=None) -> Drive:
    """Read a Boreas sequence folder into a :class:`Drive` (see the module docstring).

    ``gyro``: 'auto' | 'imu' | 'imu_raw' | 'dmu'. ``calib``: Calibration, a path to a calibration
    file, or None. ``gt``: 'auto' | 'gps' | 'lidar' | 'radar' | 'none'. ``gyro_yaw_sign``: +1, or
    -1 to negate the gyro z column (for a gyro whose yaw axis points down). ``og_wheel`` (folders
    with ``applanix/wheels.csv``): OG's wheel, :mod:`ogfg.readers.wheels` (default: the mean of all).
    """
    seq = Path(seq_dir)
    if not seq.is_dir():
        raise InputError(f"{seq}: not a directory (expected a Boreas sequence folder)")
    if gyro_yaw_sign not in (1, -1):
        raise ValueError(f"gyro_yaw_sign must be +1 or -1, got {gyro_yaw_sign!r}")
    sources, notes, meta = {}, [], {"seq_dir": str(seq)}

    cal, cal_src = boreas_calibration(seq, calib)
    sources["calibration"] = cal_src

    dmi = seq / "applanix" / "dmi.csv"
    wfile = seq / WHEELS_FILE
    encoders, og_names = (), ()
    if wfile.is_file():                  # several wheels
        if dmi.is_file():
            raise InputError(f"{seq}: both applanix/dmi.csv and {WHEELS_FILE}: one wheel input per folder (dmi.csv: "
                             f"one wheel; {WHEELS_FILE}: a counter column per wheel)")
        encoders, wcal, enc_table, repairs, enc_stats = read_wheels(wfile, cal, max_gap_s, max_speed_mps, notes)
        enc, mpc, pose, og_names, pose_src = make_og_wheel(encoders, wcal, og_wheel, str(wfile), cal.T_gt_wheel)
        cal = dataclasses.replace(cal, m_per_count=mpc, T_gt_wheel=pose, wheels=wcal)
        sources["encoder"] = f"{WHEELS_FILE}: {enc.name}"
        sources["calibration"] += f"; OG's wheel: {pose_src}"
        dmi = wfile
    elif og_wheel is not None:
        raise InputError(f"{seq}: og_wheel {og_wheel!r} needs several wheels ({WHEELS_FILE}); this folder has "
                         "applanix/dmi.csv (one wheel)")
    elif not dmi.is_file():
        raise InputError(f"{dmi}: file not found (the wheel-encoder log of a Boreas sequence; several wheels: "
                         f"{WHEELS_FILE})")
    else:
        enc, enc_table, repairs, enc_stats = read_dmi(dmi, cal.m_per_count, max_gap_s, max_speed_mps)
        sources["encoder"] = _rel(seq, dmi)
    meta["encoder"] = enc_stats

    imu, imu_table, gyro_kind, gyro_src = _read_gyro(seq, gyro, max_gap_s, notes)
    repairs += imu_table.repairs
    if gyro_yaw_sign == -1:
        imu.gyro[:, 2] *= -1.0
        gyro_src += " (z negated: gyro_yaw_sign=-1)"
    sources["gyro"] = gyro_src
    meta["gyro_kind"] = gyro_kind
    meta["accel_gravity_removed"] = gyro_kind != "dmu"     # the DMU accelerometer keeps gravity

    # T_gt_radar from the calibration or the calib matrices
    T_gt_radar = cal.T_gt_radar
    if T_gt_radar is not None:
        sources["T_gt_radar"] = f"calibration ({cal_src})"
    else:
        T = _T_applanix_radar_from_files(seq / "calib")
        if T is not None:
            T_gt_radar = planar_extrinsic(T)
            sources["T_gt_radar"] = "calib/T_applanix_lidar.txt . inv(calib/T_radar_lidar.txt)"

    # ground truth and the radar reference, one ENU origin
    radar_file = seq / GT_FILES["radar"]
    radar_pf = PoseFile(radar_file) if radar_file.is_file() else None
    gt_obj, gt_kind = None, None
    if gt != "none":
        gt_obj, _, gt_kind, gt_src = read_boreas_gt(seq, gt, None, T_gt_radar)
        if gt_obj is None:
            notes.append(f"no ground truth: {gt_src}")
        else:
            sources["gt"] = gt_src
            sources["wheel_z"] = f"{gt_obj.wheel_z:+.2f} m: {boreas_wheel_z(seq)[1]}"
    if gt_obj is not None:
        origin = gt_obj.trajectory.meta["enu_origin"]
    elif radar_pf is not None:
        origin = tuple(float(v) for v in np.round(radar_pf.position[0, :2]))
    else:
        origin = None
    meta["enu_origin"] = origin
    gt_radar, output_stamps = None, None
    if radar_pf is not None:
        gt_radar, _, _ = radar_pf.planar(origin, frame="radar", devkit=True)   # the leaderboard's GT
        output_stamps = gt_radar.stamps.copy()
        sources["gt_radar"] = GT_FILES["radar"]
        sources["output_stamps"] = GT_FILES["radar"]
        e0, e1 = enc.stamps[0], enc.stamps[-1]
        meta["output_stamps_outside_encoder_span"] = int(np.sum((output_stamps < e0) | (output_stamps > e1)))
    elif gt_obj is not None:
        output_stamps = gt_obj.stamps.copy()
        sources["output_stamps"] = sources["gt"]
    if T_gt_radar is None and gt_radar is not None and gt_obj is not None and gt_kind != "radar":
        try:
            T_gt_radar, spread = estimate_T_gt_radar(gt_obj.trajectory, gt_radar)
        except InputError as e:
            notes.append(f"T_gt_radar not estimated: {e}")
        else:
            meta["T_gt_radar_spread"] = spread
            sources["T_gt_radar"] = (f"estimated: median of {GT_FILES['radar']} vs the GT ({spread['n']} stamps; "
                                     f"sigma {100 * spread['sigma_x_m']:.1f}/{100 * spread['sigma_y_m']:.1f} cm, "
                                     f"{spread['sigma_yaw_deg']:.3f} deg)")
            if max(spread["sigma_x_m"], spread["sigma_y_m"]) > 0.05 or spread["sigma_yaw_deg"] > 0.2:
                notes.append(f"T_gt_radar estimated from the pose files varies: {spread}")
    if T_gt_radar is not None and cal.T_gt_radar is None:
        cal = dataclasses.replace(cal, T_gt_radar=T_gt_radar)
    elif T_gt_radar is None:
        sources["T_gt_radar"] = "unknown (no calibration, calib matrices or radar + GT poses)"

    truth = load_truth(seq)          # simulated sequences carry their labels in truth/
    if truth is not None:
        sources["truth"] = "truth/truth.csv"
    drive = Drive(encoder=enc, imu=imu, calib=cal, gt=gt_obj, sequence=seq.name, output_stamps=output_stamps,
                  gt_radar=gt_radar, truth=truth, sources=sources, meta=meta, encoders=encoders, og_wheels=og_names)

    # the gyro must cover the encoder span (same rule as OG uses)
    try:
        check_coverage(drive)
    except ValueError as e:
        lo, hi = imu.stamps[0], imu.stamps[-1]
        out = np.flatnonzero((enc.stamps < lo - int(1e9)) | (enc.stamps > hi + int(1e9)))
        where = (f"row {enc_table.rows[out[0]]} of {dmi.name} is the first encoder sample outside it; "
                 if len(out) else "")
        raise InputError(f"{imu.source}: rows {imu_table.rows[0]}-{imu_table.rows[-1]}: the gyro does not cover "
                         f"the wheel-encoder span ({where}{e})") from None

    # consistency with ground truth
    if gt_obj is not None:
        corr, n = yaw_rate_correlation(imu, gt_obj)
        meta["gyro_gt_yaw_corr"] = corr
        if corr is not None and corr < YAW_FLIP_CORR:
            raise InputError(
                f"{imu.source}: rows {imu_table.rows[0]}-{imu_table.rows[-1]}: the gyro yaw axis appears flipped: "
                f"gyro z correlates {corr:+.3f} with the ground-truth yaw rate over {n} moving samples "
                f"(expected ~ +1). Pass gyro_yaw_sign=-1 to negate the gyro z axis, or choose another "
                f"gyro source (gyro='imu' | 'imu_raw' | 'dmu').")
        if corr is not None and corr < 0.5:
            notes.append(f"gyro z correlates only {corr:+.3f} with the GT yaw rate (clock offset? wrong axis?)")
        _check_encoder_against_gt(enc, enc_table, gt_obj, cal, meta, notes)
    else:
        meta["gyro_gt_yaw_corr"] = None
    meta["repairs"] = repairs
    meta["warnings"] = notes
    return drive
