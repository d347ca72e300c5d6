"""Write a simulated drive as a Boreas-layout sequence folder (what ``ogfg.readers.boreas`` reads).

::

    applanix/dmi.csv               GPSTime,pulse_count        ~100 Hz, GPSTime "s.nnnnnnnnn", count mod 2^24
    applanix/wheels.csv            (several wheels, instead of dmi.csv) GPSTime,<wheel name>,... one
                                   column of cumulative counts per wheel (mod 2^24, as dmi.csv), the
                                   wheels' calibration in calib/ogfg_calib.yaml (``wheels:``)
    applanix/imu.csv               GPSTime,angvel_z,angvel_y,angvel_x,accelz,accely,accelx
                                   200 Hz, seconds ("s.uuuuuu"), rad/s, m/s^2, with noise and bias
                                   (or, ``imu_file=``, the same columns as applanix/imu_raw.csv, or
                                   Boreas-RT imu/dmu_imu.csv ``time,wx,wy,wz,ax,ay,az``, time in ns)
    applanix/gps_post_process.csv  200 Hz, the 18 columns of the README (true Applanix-frame motion;
                                   accel* = kinematic acceleration in the Applanix axes, gravity
                                   removed; latitude/longitude in degrees from the UTM zone 17N inverse)
    applanix/radar_poses.csv       4 Hz, integer-us GPSTime + the 13 pose columns, radar frame
                                   (x forward, y right, z down: roll ~ pi)
    applanix/lidar_poses.csv       10 Hz, same columns, lidar frame (z up)
    calib/T_applanix_lidar.txt     4x4 pose of the lidar in the Applanix frame
    calib/T_radar_lidar.txt        4x4 pose of the lidar in the radar frame
    calib/ogfg_calib.yaml          the TRUE calibration (ogfg.drive.Calibration.save)
    truth/truth.csv                200 Hz labels (columns in TRUTH_COLUMNS; slip_kind indexes SLIP_KINDS;
                                   several wheels: the wheel_* / slip_* columns are OG's wheel's, slip_kind
                                   the most severe over the wheels, then WHEEL_TRUTH_COLUMNS per wheel as
                                   <name>_<column>)
    truth/meta.yaml                scenario, seed, route, preset, episodes, parameters, true constants,
                                   what the IMU file holds (``imu``: file, gravity_included, mount_rpy_rad,
                                   time_offset_s, frame)

The IMU file holds the simulated IMU as it is, whatever its name: the default configuration is the
Boreas ``imu.csv`` convention (Applanix frame, gravity removed); ``ImuParams.gravity``,
``mount_rpy`` and ``time_offset_s`` change the content, never the file name, so a reader has to
decide from the data.

Pose rows follow the devkit exactly (``pyboreas.utils.utils.yawPitchRollToRot``, implemented in
``ogfg.readers.boreas_poses.rot_enu_sensor``): ``C_enu_sensor = roll(r) pitch(p) yaw(heading)``,
inverted by :func:`rpy_from_rotation` (pyboreas' ``rotToYawPitchRoll``). For the z-up Applanix
frame this gives heading = -(CCW yaw of its x axis); for the z-down radar, roll = pi and heading =
the yaw of its z-up twin. With terrain or suspension on, the poses are 3-D (altitude, vel_up, roll,
pitch of the tilted frames; a sensor's position includes its lever arm turned by the tilt).
Velocities are ENU, of the sensor's own origin (lever arm included); ``angvel_*`` are about the
sensor's own axes (radar: angvel_z = -yaw rate). Floats are written with 12 significant digits
(easting/northing/latitude/longitude: 15; truth.csv: 10); the folder is byte-identical for equal seeds.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from .scenarios import SLIP_KINDS
from .simulate import SimResult, _plain, rpy_from_rotation, sensor_poses  # noqa: F401 (rpy_from_rotation: public here)

TRUTH_COLUMNS = ["stamp_ns", "slip_kind", "x", "y", "theta", "vx", "vy", "yaw_rate", "gyro_bias_z", "slip_flag",
                 "slip_long", "slip_lat", "side_slip", "wheel_ground_speed", "wheel_rolling_speed",
                 "wheel_distance", "gt_distance", "altitude", "roll", "pitch", "grade"]
WHEEL_TRUTH_COLUMNS = ["slip_kind", "slip_long", "slip_lat", "rolling_speed", "ground_speed", "distance"]
WHEELS_FILE = "applanix/wheels.csv"
POSE_HEADER = ("GPSTime,easting,northing,altitude,vel_east,vel_north,vel_up,roll,pitch,heading,"
               "angvel_z,angvel_y,angvel_x")
GPS_HEADER = POSE_HEADER + ",accelz,accely,accelx,latitude,longitude"
IMU_HEADER = "GPSTime,angvel_z,angvel_y,angvel_x,accelz,accely,accelx"
DMU_HEADER = "time,wx,wy,wz,ax,ay,az"
DMI_HEADER = "GPSTime,pulse_count"
UTM_ZONE = 17          # Toronto; used only for latitude/longitude
FLOAT_FMT = "%.12g"    # sensor and pose files: 12 significant digits (1e-12 relative) ...
POS_FMT = "%.15g"      # ... except easting / northing (1e-8 m at UTM magnitudes)
TRUTH_FMT = "%.10g"    # truth/truth.csv


def utm_to_latlon(easting, northing, zone=UTM_ZONE, north=True):
    """WGS84 UTM -> (latitude, longitude) in degrees (Snyder's series; ~mm accuracy)."""
    a, f, k0 = 6378137.0, 1 / 298.257223563, 0.9996
    e2 = f * (2 - f)
    ep2 = e2 / (1 - e2)
    x = np.asarray(easting, float) - 500000.0
    y = np.asarray(northing, float) - (0.0 if north else 10000000.0)
    m = y / k0
    mu = m / (a * (1 - e2 / 4 - 3 * e2 ** 2 / 64 - 5 * e2 ** 3 / 256))
    e1 = (1 - np.sqrt(1 - e2)) / (1 + np.sqrt(1 - e2))
    p1 = (mu + (3 * e1 / 2 - 27 * e1 ** 3 / 32) * np.sin(2 * mu)
          + (21 * e1 ** 2 / 16 - 55 * e1 ** 4 / 32) * np.sin(4 * mu)
          + (151 * e1 ** 3 / 96) * np.sin(6 * mu) + (1097 * e1 ** 4 / 512) * np.sin(8 * mu))
    s, c, t = np.sin(p1), np.cos(p1), np.tan(p1)
    C1, T1 = ep2 * c ** 2, t ** 2
    N1 = a / np.sqrt(1 - e2 * s ** 2)
    R1 = a * (1 - e2) / (1 - e2 * s ** 2) ** 1.5
    D = x / (N1 * k0)
    lat = p1 - (N1 * t / R1) * (D ** 2 / 2 - (5 + 3 * T1 + 10 * C1 - 4 * C1 ** 2 - 9 * ep2) * D ** 4 / 24
                                + (61 + 90 * T1 + 298 * C1 + 45 * T1 ** 2 - 252 * ep2 - 3 * C1 ** 2) * D ** 6 / 720)
    lon = (D - (1 + 2 * T1 + C1) * D ** 3 / 6
           + (5 - 2 * C1 + 28 * T1 - 3 * C1 ** 2 + 8 * ep2 + 24 * T1 ** 2) * D ** 5 / 120) / c
    lon0 = np.radians((zone - 1) * 6 - 180 + 3)
    return np.degrees(lat), np.degrees(lon0 + lon)


def _seconds(stamps_ns, decimals):
    st = np.asarray(stamps_ns, np.int64)
    div = 10 ** (9 - decimals)
    if np.any(st % div):
        raise ValueError(f"stamps are not multiples of {div} ns; cannot write them with {decimals} decimals")
    return st // 1_000_000_000, (st % 1_000_000_000) // div


def _write(path: Path, header: str, first_fmt: str, first_cols: list, values: np.ndarray, fmt=FLOAT_FMT):
    """CSV with integer leading columns (``first_fmt``) and float columns (``fmt``)."""
    values = np.asarray(values, float) + 0.0          # no "-0" in the files
    k = values.shape[1] if values.ndim == 2 else 0
    fmts = [fmt] * k if isinstance(fmt, str) else list(fmt)
    row = first_fmt + ("," + ",".join(fmts) if k else "")
    lead = list(zip(*[np.asarray(c).tolist() for c in first_cols]))
    vals = values.tolist() if k else [[]] * len(lead)
    body = "\n".join([row % (l + tuple(v)) for l, v in zip(lead, vals)])
    path.write_text(header + "\n" + body + "\n")
    return path


IMU_FILES = {"applanix/imu.csv": "applanix", "applanix/imu_raw.csv": "applanix", "imu/dmu_imu.csv": "dmu"}


def _write_imu(out: Path, imu_file: str, stamps, gyro, accel):
    """The IMU in one of :data:`IMU_FILES` (the values as they are: gravity and axes as simulated)."""
    if imu_file not in IMU_FILES:
        raise ValueError(f"imu_file must be one of {sorted(IMU_FILES)}, got {imu_file!r}")
    path = out / imu_file
    path.parent.mkdir(parents=True, exist_ok=True)
    g, a = gyro, accel
    if IMU_FILES[imu_file] == "dmu":                 # Boreas-RT: time [ns], wx, wy, wz, ax, ay, az
        return _write(path, DMU_HEADER, "%d", [np.asarray(stamps, np.int64)], np.column_stack([g, a]))
    dec = 6 if np.all(np.asarray(stamps) % 1000 == 0) else 9
    sec, frac = _seconds(stamps, dec)
    return _write(path, IMU_HEADER, f"%d.%0{dec}d", [sec, frac],
                  np.column_stack([g[:, 2], g[:, 1], g[:, 0], a[:, 2], a[:, 1], a[:, 0]]))


def write_boreas(result: SimResult, out_dir, imu_file: str = "applanix/imu.csv") -> Path:
    """Write ``result`` into the sequence folder ``out_dir`` (created); returns its path.

    ``imu_file``: 'applanix/imu.csv' (default), 'applanix/imu_raw.csv' or Boreas-RT
    'imu/dmu_imu.csv'. The content is the simulated IMU whatever the name: gravity included or not
    as ``ImuParams.gravity`` says, in the IMU frame (``ImuParams.mount_rpy``), stamps late by
    ``ImuParams.time_offset_s``; ``truth/meta.yaml`` records it (``imu``), and no calib file tells
    the reader (a mounted DMU without ``calib/T_applanix_dmu.txt`` is read as unrotated)."""
    out = Path(out_dir)
    for sub in ("applanix", "calib", "truth"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    st = result.streams
    cfg = result.config

    sec, ns = _seconds(st["enc_stamps"], 9)
    wheels = st.get("wheel_counts_raw")
    if wheels is None:
        _write(out / "applanix" / "dmi.csv", DMI_HEADER, "%d.%09d,%d", [sec, ns, st["counts_raw"]],
               np.zeros((len(sec), 0)))
    else:
        _write(out / WHEELS_FILE, ",".join(["GPSTime", *wheels]), "%d.%09d" + ",%d" * len(wheels),
               [sec, ns, *wheels.values()], np.zeros((len(sec), 0)))
    _write_imu(out, imu_file, st["imu_stamps"], st["gyro"], st["accel"])

    gt = st["gt"]
    dec = 6 if np.all(gt.stamps % 1000 == 0) else 9
    sec, frac = _seconds(gt.stamps, dec)
    P = sensor_poses(gt, np.eye(4))
    lat, lon = utm_to_latlon(P[:, 0], P[:, 1])
    acc = gt.a_body[:, ::-1]                             # accelz, accely, accelx (kinematic, gravity removed)
    _write(out / "applanix" / "gps_post_process.csv", GPS_HEADER, f"%d.%0{dec}d", [sec, frac],
           np.column_stack([P, acc, lat, lon]), [POS_FMT] * 2 + [FLOAT_FMT] * 13 + [POS_FMT] * 2)

    T_A_L = np.asarray(cfg.T_applanix_lidar, float)
    T_A_R = cfg.T_applanix_radar
    for name, samples, T in (("radar_poses.csv", st["radar"], T_A_R), ("lidar_poses.csv", st["lidar"], T_A_L)):
        _write(out / "applanix" / name, POSE_HEADER, "%d", [samples.stamps // 1000], sensor_poses(samples, T),
               [POS_FMT] * 2 + [FLOAT_FMT] * 10)

    np.savetxt(out / "calib" / "T_applanix_lidar.txt", T_A_L, fmt="%.18e")
    np.savetxt(out / "calib" / "T_radar_lidar.txt", np.asarray(cfg.T_radar_lidar, float), fmt="%.18e")
    result.calib.save(out / "calib" / "ogfg_calib.yaml")

    tr = result.truth
    cols = np.column_stack([tr.pose, tr.body_velocity, tr.yaw_rate, tr.gyro_bias[:, 2], tr.slip_flag.astype(float),
                            tr.slip_long, tr.slip_lat, tr.side_slip, tr.wheel_ground_speed,
                            tr.wheel_rolling_speed, tr.wheel_distance, tr.gt_distance, tr.altitude, tr.roll,
                            tr.pitch, tr.grade])
    header = list(TRUTH_COLUMNS)
    if tr.wheels:                       # per-wheel labels: <name>_<column>
        header += [f"{w}_{c}" for w in tr.wheels for c in WHEEL_TRUTH_COLUMNS]
        cols = np.column_stack([cols] + [tr.wheels[w][c] for w in tr.wheels for c in WHEEL_TRUTH_COLUMNS])
    _write(out / "truth" / "truth.csv", ",".join(header), "%d,%d", [tr.stamps, tr.slip_kind], cols, TRUTH_FMT)
    meta = dict(result.meta)
    meta["imu"] = dict(meta.get("imu", {}), file=imu_file)
    meta.update({
        "description": "ogfg simulator output; the TRUE calibration is calib/ogfg_calib.yaml",
        "frames": {"gt": "Applanix (x right, y forward, z up); truth.csv poses in the local ENU plane "
                         "with origin enu_origin (UTM zone 17N easting, northing)",
                   "wheel": ("rear-left encoder wheel, x along its rolling direction" if wheels is None else
                             f"wheels {', '.join(wheels)} (x along their rolling direction; poses in "
                             "calib/ogfg_calib.yaml wheels:); OG's wheel (wheel:): " + str(result.drive.encoder.name)),
                   "radar": "x forward, y right, z down (radar_poses.csv); ogfg uses its z-up twin",
                   "imu": meta["imu"]["frame"]},
        "truth_columns": header,
        "slip_kinds": list(SLIP_KINDS),
        "episodes": result.episodes,
        "parameters": cfg.to_dict(),
        "files": ["applanix/dmi.csv" if wheels is None else WHEELS_FILE, imu_file, "applanix/gps_post_process.csv",
                  "applanix/radar_poses.csv", "applanix/lidar_poses.csv", "calib/T_applanix_lidar.txt",
                  "calib/T_radar_lidar.txt", "calib/ogfg_calib.yaml", "truth/truth.csv"],
    })
    (out / "truth" / "meta.yaml").write_text(yaml.safe_dump(_plain(meta), sort_keys=False))
    return out
