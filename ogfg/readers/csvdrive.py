"""Your own CSV logs -> :class:`ogfg.Drive`, through one YAML column map (``ogfg_columns.yaml``).

``open_drive`` reads a folder holding ``ogfg_columns.yaml``, the map file itself (any ``.yaml`` /
``.yml`` that is not a ROS2 ``metadata.yaml``), or a ``.csv`` file with ``columns=MAP`` (CLI
``--columns MAP``; the map's ``file`` then defaults to that CSV). The map::

    file: log.csv               # default CSV of every stream (relative to the map); streams may name their own
    time: t                     # default time column of every stream ...
    time_unit: s                # ... and its unit: s | ms | us | ns | auto (default auto, see csvtable)
    wheels:                     # one entry per wheel (all in one file: common stamps); one wheel is fine
      - name: left
        ticks: enc_l            # cumulative ticks, or
      # speed: v_l              # wheel speed [m/s]; [rad/s] when radius is given; integrated
        m_per_count: 0.0005     # ticks: metres per tick (or radius + ticks_per_rev, or a --calib file)
        bits: 16                # optional: the counter rolls over at 2^bits (unwrapped, a counted repair)
        sign: 1                 # -1 for a wheel counting backwards when driving forward
        pose: [0.0, 0.28, 0.0]  # optional: [x, y, yaw] of the wheel in the GT frame [m, m, rad]
      - {name: right, ticks: enc_r, m_per_count: 0.0005, pose: [0.0, -0.28, 0.0]}
    og_wheel: mean              # several wheels: OG's wheel (ogfg.readers.wheels; default the mean of all)
    speed_integration: trapezoid  # speeds: trapezoid | interval (as the bag reader)
    sequence: my_drive          # optional: the drive's name (default: the folder / file name)
    imu:
      gyro: [gx, gy, gz]        # columns of the x, y, z rate; or gyro_z: gz for a yaw gyro only
      gyro_unit: rad/s          # rad/s | deg/s
      accel: [ax, ay, az]       # optional, m/s^2 | g (accel_unit)
      accel_gravity: removed    # removed | included (the specific force's gravity)
    gt:                         # optional ground truth of the GT frame (local metric plane)
      x: gt_x
      y: gt_y
      yaw: gt_yaw               # optional (rad | deg: yaw_unit); without it: positions only (heading from motion)
      vx: gt_vx                 # optional body velocity [m/s] and yaw rate [rad/s] (all three or none)
      vy: gt_vy
      yaw_rate: gt_w

Every stream may override ``file`` and ``time``. Frames and units as everywhere (``ogfg.drive``):
the IMU z-up and aligned with the GT frame, counter-clockwise yaw. Per-wheel scale and pose come
from the map, else the calibration (``calib``: its ``wheels:`` entries, then its top-level values);
OG's wheel pose is the mean of the wheels' (else the calibration's ``wheel``, else zero). Ticks are
counts of one tick; speeds become counts of 1e-6 m (1e-6 rad with ``radius``), as in the bag reader.

Errors are :class:`InputError` naming the map (and key) or the CSV file, its row and column.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..drive import Calibration, Drive, EncoderData, GroundTruth, ImuData, WheelCalibration
from ..errors import InputError
from ..trajectory import Trajectory
from .csvtable import check_gaps, read_table, read_yaml
from .rosbag import heading_from_motion, integrate_speed
from .wheels import og_wheel as make_og_wheel

MAP_NAME = "ogfg_columns.yaml"
COUNT_RESOLUTION = 1e-6           # speeds: counts of 1e-6 m (or rad), as ogfg.readers.rosbag
KEYS = {"top": ("file", "time", "time_unit", "wheels", "og_wheel", "speed_integration", "imu", "gt", "sequence"),
        "wheel": ("name", "file", "time", "ticks", "speed", "m_per_count", "radius", "ticks_per_rev", "bits", "sign",
                  "pose"),
        "imu": ("file", "time", "gyro", "gyro_z", "gyro_unit", "accel", "accel_unit", "accel_gravity"),
        "gt": ("file", "time", "x", "y", "yaw", "yaw_unit", "vx", "vy", "yaw_rate")}


def map_path(path, columns=None) -> Path:
    """The column map for ``path`` (a folder with ogfg_columns.yaml, a map file, or a CSV + ``columns``)."""
    p = Path(path)
    if columns is not None:
        return Path(columns)
    if p.is_dir():
        return p / MAP_NAME
    return p


def load_map(path, default_file=None) -> dict:
    """The checked column map (see the module docstring)."""
    path = Path(path)
    m = read_yaml(path, "column map")
    if not isinstance(m, dict):
        raise InputError(f"{path}: expected a mapping (file, time, wheels, imu, gt), got {type(m).__name__}")
    _keys(path, "", m, "top")
    if default_file is not None and "file" not in m:
        m["file"] = str(Path(default_file).resolve())
    for need in ("wheels", "imu"):
        if need not in m:
            raise InputError(f"{path}: missing '{need}' (see ogfg.readers.csvdrive for the column map)")
    if not isinstance(m["wheels"], list) or not m["wheels"]:
        raise InputError(f"{path}: 'wheels' must be a list of wheel entries (name, ticks or speed, ...)")
    for k, w in enumerate(m["wheels"]):
        if not isinstance(w, dict) or "name" not in w:
            raise InputError(f"{path}: wheels[{k}]: expected a mapping with 'name', got {w!r}")
        _keys(path, f"wheels[{k}] ({w['name']})", w, "wheel")
        if ("ticks" in w) == ("speed" in w):
            raise InputError(f"{path}: wheels[{k}] ({w['name']}): give exactly one of 'ticks' and 'speed' (a column)")
    names = [str(w["name"]) for w in m["wheels"]]
    if len(set(names)) != len(names):
        raise InputError(f"{path}: wheels: duplicate names {names}")
    for sec in ("imu", "gt"):
        if sec in m:
            if not isinstance(m[sec], dict):
                raise InputError(f"{path}: '{sec}' must be a mapping of columns")
            _keys(path, sec, m[sec], sec)
    if "gyro" not in m["imu"] and "gyro_z" not in m["imu"]:
        raise InputError(f"{path}: imu: give 'gyro' ([x, y, z] columns) or 'gyro_z' (a yaw-rate column)")
    return m


def _keys(path, where, d, kind):
    unknown = sorted(set(d) - set(KEYS[kind]))
    if unknown:
        raise InputError(f"{path}: {where + ': ' if where else ''}unknown key(s) {unknown}; valid: {list(KEYS[kind])}")


def _num(path, where, v, what, positive=True):
    if v is None:
        return None
    if not (isinstance(v, (int, float)) and math.isfinite(v) and (v > 0 or not positive)):
        raise InputError(f"{path}: {where}: {what} must be a {'positive ' if positive else ''}number, got {v!r}")
    return float(v)


class _Files:
    """read_table once per (file, time column, required columns)."""

    def __init__(self, mp: Path, m: dict, max_gap_s: float):
        self.mp, self.m, self.max_gap_s, self.cache = mp, m, max_gap_s, {}

    def table(self, sec: dict, columns: list, what: str):
        f = sec.get("file", self.m.get("file"))
        if f is None:
            raise InputError(f"{self.mp}: {what}: no 'file' (give it at the top of the map or in the stream)")
        f = (self.mp.parent / f) if not Path(f).is_absolute() else Path(f)
        tcol = sec.get("time", self.m.get("time"))
        if tcol is None:
            raise InputError(f"{self.mp}: {what}: no 'time' column (give it at the top of the map or in the stream)")
        key = (str(f), tcol, tuple(columns))
        if key not in self.cache:
            t = read_table(f, list(columns), stamp_column=tcol, stamp_unit=str(self.m.get("time_unit", "auto")))
            check_gaps(t, self.max_gap_s, what)
            self.cache[key] = t
        return self.cache[key]


def _wheel_counts(mp, t, w, where, calib_w, calib_top, how, repairs):
    """One wheel -> (counts int64, m_per_count, unit, m_per_count source)."""
    sign = w.get("sign", 1)
    if sign not in (1, -1):
        raise InputError(f"{mp}: {where}: sign must be +1 or -1, got {sign!r}")
    r = _num(mp, where, w.get("radius"), "radius")
    tpr = _num(mp, where, w.get("ticks_per_rev"), "ticks_per_rev")
    mpc = _num(mp, where, w.get("m_per_count"), "m_per_count")
    fallback = calib_w.m_per_count if calib_w is not None else calib_top
    if "ticks" in w:
        col = w["ticks"]
        raw = t[col]
        bad = (raw != np.round(raw)) | (np.abs(raw) > 2.0 ** 53)
        if bad.any():
            i = int(np.argmax(bad))
            raise InputError(f"{t.path}: row {t.rows[i]}: column '{col}' ({w['name']}): {float(raw[i])!r} is not an "
                             "integer tick count (for a speed use 'speed')")
        c = raw.astype(np.int64)
        if w.get("bits") is not None:
            from .boreas import unwrap_counter
            bits = w["bits"]
            if not isinstance(bits, int) or not 2 <= bits <= 62:
                raise InputError(f"{mp}: {where}: bits must be an integer 2..62, got {bits!r}")
            c, n = unwrap_counter(c, bits)
            if n:
                repairs.append(f"{t.path.name}: column '{col}': unwrapped {n} roll-over(s) of the {bits}-bit counter")
        if mpc is not None:
            m, src = mpc, "the column map's m_per_count"
        elif r is not None and tpr is not None:
            m, src = 2 * np.pi * r / tpr, f"2 pi x {r:g} m / {tpr:g} ticks per rev"
        elif fallback is not None:
            m, src = fallback, "the calibration"
        else:
            raise InputError(f"{mp}: {where}: ticks need m_per_count (or radius and ticks_per_rev, or --calib)")
        return sign * c, m, "tick", src
    col = w["speed"]
    q = sign * integrate_speed(t.stamps, t[col], how)
    counts = np.rint(q / COUNT_RESOLUTION).astype(np.int64)
    if r is not None:
        return counts, COUNT_RESOLUTION * r, f"{COUNT_RESOLUTION:g} rad", f"{COUNT_RESOLUTION:g} rad x radius {r:g} m"
    return counts, COUNT_RESOLUTION, f"{COUNT_RESOLUTION:g} m", f"{COUNT_RESOLUTION:g} m per count (speed in m/s)"


def read_csv_drive(path, columns=None, calib=None, og_wheel=None, max_gap_s: float = 1.0,
                   max_speed_mps: float = 70.0) -> Drive:
    """Read CSV logs through a column map (module docstring) into a :class:`Drive`. ``columns``: the
    map (default: ``path``'s ogfg_columns.yaml / ``path`` itself); ``calib``: a Calibration or file;
    ``og_wheel`` overrides the map's."""
    p = Path(path)
    mp = map_path(p, columns)
    m = load_map(mp, default_file=p if p.suffix.lower() == ".csv" else None)
    cal_in = calib if isinstance(calib, Calibration) or calib is None else _load_calib(calib)
    files = _Files(mp, m, max_gap_s)
    how = m.get("speed_integration", "trapezoid")
    if how not in ("trapezoid", "interval"):
        raise InputError(f"{mp}: speed_integration must be 'trapezoid' or 'interval', got {how!r}")
    repairs, notes, sources = [], [], {"column_map": str(mp)}

    # ---- wheels (one file: common stamps)
    ws = m["wheels"]
    wf = {(w.get("file", m.get("file")), w.get("time", m.get("time"))) for w in ws}
    if len(wf) > 1:
        raise InputError(f"{mp}: wheels: all wheels must be in one file with one time column (common stamps), got {sorted(map(str, wf))}")
    t = files.table(ws[0], [w.get("ticks", w.get("speed")) for w in ws], "wheel")
    repairs += t.repairs
    encs, wcal = [], {}
    for k, w in enumerate(ws):                  # loop over wheels (1-4)
        name, where = str(w["name"]), f"wheels[{k}] ({w['name']})"
        cw = cal_in.wheels.get(name) if cal_in is not None else None
        c, mpc, unit, src = _wheel_counts(mp, t, w, where, cw, cal_in.m_per_count if cal_in else None, how, repairs)
        col = w.get("ticks", w.get("speed"))
        step = np.abs(np.diff(c)) * mpc / (np.diff(t.stamps) * 1e-9)
        if len(step) and step.max() > max_speed_mps:
            i = int(np.argmax(step > max_speed_mps)) + 1
            raise InputError(f"{t.path}: row {t.rows[i]}: column '{col}' ({name}): the wheel moves "
                             f"{step[i - 1]:.1f} m/s since row {t.rows[i - 1]} (limit {max_speed_mps:g}); wrong "
                             "scale or a glitch?")
        net = float((c[-1] - c[0]) * mpc)
        if net < -10.0:
            raise InputError(f"{t.path}: rows {t.rows[0]}-{t.rows[-1]}: column '{col}' ({name}): the wheel travels "
                             f"{net:+.1f} m (backwards); if it counts backwards when driving forward, flip its "
                             f"sign (sign: -1 or 1) in {mp.name} {where}")
        pose = w.get("pose")
        if pose is not None:
            try:
                pose = tuple(float(v) for v in pose)
                assert len(pose) == 3 and all(math.isfinite(v) for v in pose)
            except (TypeError, ValueError, AssertionError):
                raise InputError(f"{mp}: {where}: pose must be [x, y, yaw] (m, m, rad), got {w.get('pose')!r}") from None
        elif cw is not None:
            pose = cw.T_gt_wheel
        encs.append(EncoderData(t.stamps, c, source=f"{t.path}:{col}", unit=unit, name=name))
        wcal[name] = WheelCalibration(mpc, pose)
        sources[f"wheel {name}"] = f"{t.path.name} column {col} (1 count = {unit}; m_per_count: {src})"
    fallback = cal_in.T_gt_wheel if cal_in is not None else (0.0, 0.0, 0.0)
    spec = og_wheel if og_wheel is not None else m.get("og_wheel")
    if len(encs) == 1:
        if spec not in (None, "mean", encs[0].name, [encs[0].name]):
            raise InputError(f"{mp}: og_wheel {spec!r}: the map has one wheel, {encs[0].name}")
        enc, mpc, pose = encs[0], wcal[encs[0].name].m_per_count, wcal[encs[0].name].T_gt_wheel or tuple(fallback)
        encoders, og_sel, pose_src = (), (), "the wheel's" if wcal[enc.name].T_gt_wheel else "calibration / zero"
    else:
        enc, mpc, pose, og_sel, pose_src = make_og_wheel(encs, wcal, spec, str(mp), fallback)
        encoders = tuple(encs)
    sources["encoder"] = f"{enc.name} ({'one wheel' if not encoders else 'of ' + ', '.join(e.name for e in encs)})"

    # ---- IMU
    im = m["imu"]
    gcols = [im["gyro_z"]] if "gyro_z" in im else list(im["gyro"])
    acols = list(im.get("accel", []))
    if len(gcols) not in (1, 3) or (acols and len(acols) != 3):
        raise InputError(f"{mp}: imu: gyro needs 3 columns [x, y, z] (or gyro_z one), accel 3, got {gcols}, {acols}")
    ti = files.table(im, gcols + acols, "IMU")
    repairs += [r for r in ti.repairs if r not in repairs]
    gs = {"rad/s": 1.0, "deg/s": np.pi / 180}.get(im.get("gyro_unit", "rad/s"))
    a_s = {"m/s^2": 1.0, "g": 9.80665}.get(im.get("accel_unit", "m/s^2"))
    if gs is None or a_s is None:
        raise InputError(f"{mp}: imu: gyro_unit must be rad/s or deg/s, accel_unit m/s^2 or g; got "
                         f"{im.get('gyro_unit')!r}, {im.get('accel_unit')!r}")
    grav = im.get("accel_gravity", "removed")
    if grav not in ("removed", "included"):
        raise InputError(f"{mp}: imu: accel_gravity must be 'removed' or 'included', got {grav!r}")
    g = np.column_stack([ti[c] for c in gcols]) * gs
    if g.shape[1] == 1:
        g = np.column_stack([np.zeros(len(g)), np.zeros(len(g)), g[:, 0]])
    acc = np.column_stack([ti[c] for c in acols]) * a_s if acols else None
    imu = ImuData(ti.stamps, g, acc, source=f"{ti.path}:{','.join(gcols)}")
    sources["gyro"] = f"{ti.path.name} columns {gcols} ({im.get('gyro_unit', 'rad/s')})"

    # ---- ground truth
    gt, meta = None, {"column_map": str(mp), "accel_gravity_removed": grav == "removed", "gt_position_only": None}
    if "gt" in m:
        gm = m["gt"]
        for k in ("x", "y"):
            if k not in gm:
                raise InputError(f"{mp}: gt: missing '{k}' (a column)")
        vel = [gm.get(k) for k in ("vx", "vy", "yaw_rate")]
        if any(vel) and not all(vel):
            raise InputError(f"{mp}: gt: give all of vx, vy, yaw_rate or none")
        cols = [gm["x"], gm["y"]] + ([gm["yaw"]] if "yaw" in gm else []) + ([c for c in vel] if all(vel) else [])
        tg = files.table(gm, cols, "ground truth")
        xy = np.column_stack([tg[gm["x"]], tg[gm["y"]]])
        if "yaw" in gm:
            ys = {"rad": 1.0, "deg": np.pi / 180}.get(gm.get("yaw_unit", "rad"))
            if ys is None:
                raise InputError(f"{mp}: gt: yaw_unit must be rad or deg, got {gm.get('yaw_unit')!r}")
            yaw, meta["gt_position_only"] = tg[gm["yaw"]] * ys, False
        else:
            yaw, _ = heading_from_motion(xy, 3.0)
            meta["gt_position_only"] = True
        traj = Trajectory(tg.stamps, np.column_stack([xy, yaw]), frame="gt", world="gt_world",
                          meta={"source": str(tg.path)})
        bv, w = (np.column_stack([tg[vel[0]], tg[vel[1]]]), tg[vel[2]].copy()) if all(vel) else (None, None)
        gt = GroundTruth(traj, bv, w, source=f"{tg.path.name} columns {cols}")
        sources["gt"] = gt.source
    cal = Calibration(mpc, pose, cal_in.T_gt_radar if cal_in is not None else None,
                      notes=f"column map {mp.name}: OG's wheel {enc.name}, pose: {pose_src}",
                      wheels=dict(wcal) if encoders else {},
                      rear_compliance=cal_in.rear_compliance if cal_in is not None else 0.0,
                      gyro_scale=cal_in.gyro_scale if cal_in is not None else 1.0)
    sources["calibration"] = f"column map {mp.name}" + (f" + {calib}" if calib is not None else "")
    meta.update({"repairs": repairs, "warnings": notes})
    drive = Drive(enc, imu, cal, gt, sequence=str(m.get("sequence") or (p.stem if p.is_file() else p.name)),
                  output_stamps=gt.stamps.copy() if gt is not None else None, sources=sources, meta=meta,
                  encoders=encoders, og_wheels=og_sel)
    from ..og import check_coverage
    try:
        check_coverage(drive)
    except (InputError, ValueError) as e:
        raise InputError(f"{ti.path}: rows {ti.rows[0]}-{ti.rows[-1]}: the IMU does not cover the wheel span of "
                         f"{t.path.name} rows {t.rows[0]}-{t.rows[-1]} ({e})") from None
    return drive


def _load_calib(calib):
    try:
        return Calibration.load(calib)
    except (OSError, ValueError) as e:
        raise InputError(f"{calib}: {e}" if str(calib) not in str(e) else str(e)) from None
