"""ROS1 ``.bag`` files and ROS2 bag folders (``.db3`` / ``.mcap``) -> :class:`ogfg.Drive`, with the
pure-Python ``rosbags`` library (no ROS install).

Streams (topics and axes from :class:`BagOptions`: keyword arguments, a YAML config file, or the CLI):

* **wheel** (``wheel_topic``, ``wheel_mode``) -- every mode becomes cumulative int64 counts of a
  fixed unit (``EncoderData.unit``) and ``Calibration.m_per_count`` = metres per count, so OG and
  the smoothers consume them unchanged:

  ============  ==============================================  ==========  =======================
  wheel_mode    input                                           one count   m_per_count
  ============  ==============================================  ==========  =======================
  ``ticks``     JointState ``position`` or a counter topic      1 tick      ``m_per_count`` or
                (std_msgs Int8..UInt64, Float32/64), integer-               2 pi r / ``ticks_per_rev``
                valued cumulative ticks; 8/16/32-bit integer
                counters are unwrapped (roll-over)
  ``angle``     JointState ``position`` [rad] or a Float        1e-6 rad    1e-6 * ``wheel_radius``
                topic [rad] (cumulative wheel angle)
  ``speed``     JointState ``velocity`` [rad/s], or a Float     1e-6 rad    1e-6 * ``wheel_radius``
                topic: [rad/s] with ``wheel_radius``, else      (1e-6 m)    (1e-6)
                [m/s]; integrated to a cumulative angle /
                distance
  ``twist``     nav_msgs/Odometry ``twist.twist.linear.x``,     1e-6 m      1e-6
                geometry_msgs TwistStamped /
                TwistWithCovarianceStamped ``linear.x`` [m/s]
                (wheel odometry of the child frame), integrated
  ============  ==============================================  ==========  =======================

  All of it times ``wheel_scale`` (default 1) and ``wheel_sign`` (+1, or -1 for a mirrored wheel
  axis).

  **Several wheels** (``ogfg.drive``, "Several wheels"): a JointState with several joints
  (``wheel_joint: [left, right]`` or ``--wheel-joint left,right``) or a CAN-style
  std_msgs/Float64MultiArray / Float32MultiArray topic (one message = every wheel, element k =
  wheel k; ``wheel_mode`` speed [m/s, or rad/s with a radius], angle or ticks; no header: receive
  stamps; ``wheel_joint`` names the elements in order). Each wheel is converted and checked on its
  own (errors name ``topic (wheel NAME)``) into ``Drive.encoders``; a ``wheels:`` list in the config
  gives per-wheel entries ``{name, index (array element), radius, m_per_count, ticks_per_rev, sign,
  scale, pose: [x, y, yaw]}`` over the global options (pose: the wheel in the GT frame; else the
  calibration file's ``wheels:`` entry; else unknown). ``og_wheel`` picks OG's wheel
  (:mod:`ogfg.readers.wheels`; default the mean of all), whose pose is ``T_gt_wheel`` if given, else
  the mean of the wheels' poses, else the calibration's. Integration of speeds (``speed_integration``): ``'trapezoid'`` (default: samples of a
  continuous speed) or ``'interval'`` (the speed stamped ``t_k`` is the mean over ``(t_{k-1}, t_k]``,
  as ``delta position / delta t`` publishers give it; exact for them). The float cumulative value is
  rounded to the count unit once per sample (never per increment), so the loss is at most half a
  count (0.5 um or 0.5 urad x r) and does not accumulate; ``meta['encoder']['quantisation_max_m']``
  records it. Float32 topics warn with their effective resolution.
* **gyro / accelerometer** from sensor_msgs/Imu (``imu_topic``; auto-picked when the bag has exactly
  one Imu topic), rotated into a z-up frame by ``imu_up`` (``x|y|z|-x|-y|-z``: the IMU axis that
  points up; the yaw rate is the angular velocity about it) and optionally ``imu_forward`` (the IMU
  axis pointing forward; else x/y complete a right-handed frame cyclically, see
  :func:`imu_rotation` -- the yaw rate does not depend on that choice). The accelerometer keeps
  gravity (ROS convention; ``meta['accel_gravity_removed'] = False``). Checks in ``meta``:
  ``imu_accel_mean`` (mean specific force per IMU axis: the up axis shows ~ +9.8 m/s^2 when gravity
  is included; another axis doing so raises), ``gyro_ref_yaw_corr`` (correlation of the chosen yaw
  rate with the wheel odometry's own ``angular.z`` (twist mode) or the GT yaw rate; below -0.5, or
  another axis correlating clearly better, raises -- the Boreas reader's gyro/GT check) and
  ``gyro_axis_corr`` (the same for every IMU axis). ``check_imu_axes=False`` only records them.
* **ground truth** (``gt_topic``, optional): nav_msgs/Odometry (pose; body velocity and yaw rate
  from its twist, or from the poses when the twist is all zero), geometry_msgs/PoseStamped or
  PoseWithCovarianceStamped (velocities from the poses), or sensor_msgs/NavSatFix: geodetic -> a
  local ENU tangent plane at the first valid fix (WGS84 through ECEF; ``meta['enu_origin']`` =
  (lat, lon, alt)); fixes with status < 0 (no fix) or non-finite values are dropped (a counted
  repair). A fix has **no heading**: the GT heading is the direction of motion (chord over
  ``gt_heading_baseline_m`` of path, held through stops), ``body_velocity`` / ``yaw_rate`` are
  None, and ``meta['gt_position_only'] = True``: evaluate with :func:`ogfg.metrics.position_metrics`.
  Planar projection: x, y and the yaw of the projected x axis.

Stamps: the message header (int ns, exact). Messages without a header (std_msgs counters,
geometry_msgs/Twist) and topics whose header stamps are all zero use the bag receive time
(``meta['stamps'][topic]`` says which); ``stamps='receive'`` forces it. Bad input raises
:class:`ogfg.errors.InputError` naming the bag, the topic, the (0-based) message index and the
problem: missing topic (the available ones are listed), unsupported message type, empty topic,
non-monotonic or partly-zero stamps, gaps longer than ``max_gap_s`` in the wheel or IMU stream,
non-integer ticks, implausible speeds, a gyro that does not cover the wheel span. Exact duplicate
messages (same stamp and values) are dropped and counted in ``meta['repairs']``.

Deserialisation is one ``rosbags`` call per message (the library has no batch API); everything
after it is vectorised. ``Drive.calib.T_gt_wheel`` (the wheel frame in the GT frame) comes from
``T_gt_wheel`` or the calibration file (default: the same frame).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np


from ..drive import Calibration, Drive, EncoderData, GroundTruth, ImuData, WheelCalibration
from ..errors import InputError
from ..trajectory import Trajectory
from .csvtable import read_yaml
from .wheels import og_wheel as make_og_wheel

WHEEL_MODES = ("ticks", "angle", "speed", "twist")
COUNT_RESOLUTION = 1e-6            # the fine count unit of angle / speed / twist modes (rad or m)
G0 = 9.80665

JOINT_STATE = "sensor_msgs/msg/JointState"
IMU = "sensor_msgs/msg/Imu"
ODOMETRY = "nav_msgs/msg/Odometry"
NAVSATFIX = "sensor_msgs/msg/NavSatFix"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POSE_COV_STAMPED = "geometry_msgs/msg/PoseWithCovarianceStamped"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
TWIST_COV_STAMPED = "geometry_msgs/msg/TwistWithCovarianceStamped"
TWIST = "geometry_msgs/msg/Twist"
# counter topics: message type -> bits of the integer counter (None: no roll-over handling)
COUNTER_TYPES = {f"std_msgs/msg/{k}": v for k, v in {
    "Int8": 8, "UInt8": 8, "Int16": 16, "UInt16": 16, "Int32": 32, "UInt32": 32,
    "Int64": None, "UInt64": None, "Float32": None, "Float64": None}.items()}
FLOAT_COUNTERS = ("std_msgs/msg/Float32", "std_msgs/msg/Float64")
# CAN-style per-wheel topics: one message carries every wheel (speeds, angles or ticks), element k = wheel k
ARRAY_TYPES = ("std_msgs/msg/Float64MultiArray", "std_msgs/msg/Float32MultiArray")
TWIST_TYPES = (ODOMETRY, TWIST_STAMPED, TWIST_COV_STAMPED, TWIST)
WHEEL_TYPES = (JOINT_STATE, *ARRAY_TYPES, *COUNTER_TYPES, *TWIST_TYPES)
GT_TYPES = (ODOMETRY, POSE_STAMPED, POSE_COV_STAMPED, NAVSATFIX)
MODES_BY_TYPE = {JOINT_STATE: ("ticks", "angle", "speed"), **{t: ("speed", "angle", "ticks") for t in ARRAY_TYPES},
                 **{t: ("ticks",) for t in COUNTER_TYPES},
                 **{t: ("ticks", "angle", "speed") for t in FLOAT_COUNTERS}, **{t: ("twist",) for t in TWIST_TYPES}}

YAW_FLIP_CORR = -0.5               # chosen yaw axis vs reference yaw rate below this raises
AXIS_CLEAR_CORR = 0.5              # another axis at least this well correlated ...
AXIS_POOR_CORR = 0.3               # ... while the chosen one is below this: raises
GRAVITY_SEEN = 7.0                 # |mean specific force| above this on an axis: gravity is included


@dataclass
class BagOptions:
    """What to read from a bag and how (field names are also the YAML config keys)."""
    wheel_topic: str | None = None
    wheel_mode: str | None = None          # ticks | angle | speed | twist (inferred when the type allows one)
    wheel_joint: str | list | None = None  # JointState joint name(s) / array element names; several: N wheels
    wheels: list | None = None             # per-wheel entries {name, index, radius, m_per_count, ticks_per_rev,
    #                                        sign, scale, pose: [x, y, yaw]} (YAML config; see the module docstring)
    og_wheel: str | list | None = None     # several wheels: OG's wheel (a name, a list: their mean; default all)
    wheel_sign: int = 1                    # -1 for a wheel whose joint / counter runs backwards
    m_per_count: float | None = None       # ticks: metres per tick
    ticks_per_rev: float | None = None     # ticks: with wheel_radius, m_per_count = 2 pi r / ticks_per_rev
    wheel_radius: float | None = None      # angle / speed in rad(/s): metres per radian
    wheel_scale: float = 1.0               # extra factor on m_per_count (a calibrated wheel scale)
    speed_integration: str = "trapezoid"   # trapezoid | interval
    imu_topic: str | None = None
    imu_up: str = "z"
    imu_forward: str | None = None
    gt_topic: str | None = None
    gt_heading_baseline_m: float = 3.0     # NavSatFix: chord length for the heading from motion
    T_gt_wheel: tuple | list | None = None  # wheel frame in the GT frame [x, y, yaw]; default: calib file or 0
    stamps: str = "header"                 # header | receive
    max_gap_s: float = 1.0                 # wheel / IMU gaps longer than this raise
    max_speed_mps: float = 70.0
    check_imu_axes: bool = True
    sequence: str | None = None

    @classmethod
    def fields(cls) -> list[str]:
        return [f.name for f in dataclasses.fields(cls)]


def load_config(path) -> dict:
    """A YAML (or JSON) config file -> option dict (keys: :class:`BagOptions` fields)."""
    path = Path(path)
    d = read_yaml(path, "config file")
    if d is None:
        return {}
    if not isinstance(d, dict):
        raise InputError(f"{path}: expected a mapping of options, got {type(d).__name__}")
    unknown = sorted(set(d) - set(BagOptions.fields()))
    if unknown:
        raise InputError(f"{path}: unknown option(s) {unknown}; valid: {BagOptions.fields()}")
    return d


def make_options(config=None, **options) -> BagOptions:
    """Options from a config file / dict, overridden by keyword arguments that are not None."""
    base = {}
    if isinstance(config, BagOptions):
        base = dataclasses.asdict(config)
    elif isinstance(config, dict):
        base = dict(config)
    elif config is not None:
        base = load_config(config)
    unknown = sorted(set(options) - set(BagOptions.fields()))
    if unknown:
        raise InputError(f"unknown bag option(s) {unknown}; valid: {BagOptions.fields()}")
    base.update({k: v for k, v in options.items() if v is not None})
    o = BagOptions(**base)
    if o.wheel_mode is not None and o.wheel_mode not in WHEEL_MODES:
        raise InputError(f"wheel_mode must be one of {WHEEL_MODES}, got {o.wheel_mode!r}")
    if o.speed_integration not in ("trapezoid", "interval"):
        raise InputError(f"speed_integration must be 'trapezoid' or 'interval', got {o.speed_integration!r}")
    if o.stamps not in ("header", "receive"):
        raise InputError(f"stamps must be 'header' or 'receive', got {o.stamps!r}")
    if o.wheel_sign not in (1, -1):
        raise InputError(f"wheel_sign must be +1 or -1, got {o.wheel_sign!r}")
    for k in ("m_per_count", "ticks_per_rev", "wheel_radius", "wheel_scale", "max_gap_s", "gt_heading_baseline_m"):
        v = getattr(o, k)
        if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise InputError(f"{k} must be a positive number, got {v!r}")
    if isinstance(o.wheel_joint, str) and "," in o.wheel_joint:
        o.wheel_joint = [j.strip() for j in o.wheel_joint.split(",") if j.strip()]
    if o.wheels is not None:
        o.wheels = [_wheel_entry(w, k) for k, w in enumerate(o.wheels if isinstance(o.wheels, list) else [o.wheels])]
        names = [w["name"] for w in o.wheels]
        if len(set(names)) != len(names):
            raise InputError(f"wheels: duplicate wheel names {names}")
        if o.wheel_joint is not None and list(_as_list(o.wheel_joint)) != names:
            raise InputError(f"wheel_joint {o.wheel_joint!r} and wheels {names} name different wheels; give one of them")
    if o.T_gt_wheel is not None:
        try:
            o.T_gt_wheel = tuple(float(v) for v in o.T_gt_wheel)
            assert len(o.T_gt_wheel) == 3
        except (TypeError, ValueError, AssertionError):
            raise InputError(f"T_gt_wheel must be [x, y, yaw] (m, m, rad), got {o.T_gt_wheel!r}") from None
    imu_rotation(o.imu_up, o.imu_forward)          # validates the axes
    return o


WHEEL_ENTRY_KEYS = ("name", "index", "radius", "m_per_count", "ticks_per_rev", "sign", "scale", "pose")


def _as_list(x) -> list:
    return [x] if isinstance(x, str) else list(x)


def _wheel_entry(w, k: int) -> dict:
    """One ``wheels:`` config entry, checked: name (str), index (array element, default k), radius /
    m_per_count / ticks_per_rev / scale (positive), sign (+-1), pose [x, y, yaw]."""
    where = f"wheels[{k}]"
    if isinstance(w, str):
        w = {"name": w}
    if not isinstance(w, dict) or "name" not in w:
        raise InputError(f"{where}: expected a mapping with at least 'name' (keys {WHEEL_ENTRY_KEYS}), got {w!r}")
    unknown = sorted(set(w) - set(WHEEL_ENTRY_KEYS))
    if unknown:
        raise InputError(f"{where} ({w['name']}): unknown key(s) {unknown}; valid: {WHEEL_ENTRY_KEYS}")
    e = {"name": str(w["name"]), "index": w.get("index", k)}
    if not isinstance(e["index"], int) or e["index"] < 0:
        raise InputError(f"{where} ({e['name']}): index must be a non-negative integer, got {e['index']!r}")
    for key in ("radius", "m_per_count", "ticks_per_rev", "scale"):
        v = w.get(key)
        if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise InputError(f"{where} ({e['name']}): {key} must be a positive number, got {v!r}")
        e[key] = v
    e["sign"] = w.get("sign")
    if e["sign"] not in (None, 1, -1):
        raise InputError(f"{where} ({e['name']}): sign must be +1 or -1, got {e['sign']!r}")
    e["pose"] = w.get("pose")
    if e["pose"] is not None:
        try:
            e["pose"] = tuple(float(v) for v in e["pose"])
            assert len(e["pose"]) == 3 and all(math.isfinite(v) for v in e["pose"])
        except (TypeError, ValueError, AssertionError):
            raise InputError(f"{where} ({e['name']}): pose must be [x, y, yaw] (m, m, rad) in the GT frame, "
                             f"got {w.get('pose')!r}") from None
    return e


# --------------------------------------------------------------------------------------------
# axes
_AXES = {"x": 0, "y": 1, "z": 2}


def _axis(spec: str, what: str) -> np.ndarray:
    s = str(spec).strip().lower()
    sign = -1.0 if s.startswith("-") else 1.0
    s = s.lstrip("+-")
    if s not in _AXES:
        raise InputError(f"{what} must be one of x, y, z, -x, -y, -z; got {spec!r}")
    e = np.zeros(3)
    e[_AXES[s]] = sign
    return e


def imu_rotation(up: str = "z", forward: str | None = None) -> np.ndarray:
    """Rotation ``R`` (rows: the z-up frame's x, y, z axes in IMU coordinates), ``v_zup = R v_imu``.

    z = the ``up`` axis; x = the ``forward`` axis if given, else the next IMU axis cyclically
    (up y -> x = IMU z; up x -> x = IMU y; up z -> identity); y = z x x."""
    z = _axis(up, "imu_up")
    if forward is None:
        x = np.roll(np.abs(z), 1)            # e_{k+1} for up axis k (sign-free)
    else:
        x = _axis(forward, "imu_forward")
        if abs(x @ z) > 0:
            raise InputError(f"imu_forward {forward!r} must be perpendicular to imu_up {up!r}")
    return np.vstack([x, np.cross(z, x), z])


# --------------------------------------------------------------------------------------------
# geodesy
WGS84_A = 6378137.0
WGS84_F = 1 / 298.257223563


def geodetic_to_ecef(lat_deg, lon_deg, alt_m) -> np.ndarray:
    e2 = WGS84_F * (2 - WGS84_F)
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    n = WGS84_A / np.sqrt(1 - e2 * np.sin(lat) ** 2)
    return np.column_stack([(n + alt_m) * np.cos(lat) * np.cos(lon), (n + alt_m) * np.cos(lat) * np.sin(lon),
                            (n * (1 - e2) + alt_m) * np.sin(lat)])


def geodetic_to_enu(lat_deg, lon_deg, alt_m, origin) -> np.ndarray:
    """WGS84 (deg, deg, m) -> local ENU (m) of the tangent plane at ``origin`` = (lat, lon, alt)."""
    lat0, lon0, alt0 = origin
    d = geodetic_to_ecef(lat_deg, lon_deg, alt_m) - geodetic_to_ecef([lat0], [lon0], [alt0])
    la, lo = np.radians(lat0), np.radians(lon0)
    R = np.array([[-np.sin(lo), np.cos(lo), 0.0],
                  [-np.sin(la) * np.cos(lo), -np.sin(la) * np.sin(lo), np.cos(la)],
                  [np.cos(la) * np.cos(lo), np.cos(la) * np.sin(lo), np.sin(la)]])
    return d @ R.T


def heading_from_motion(xy: np.ndarray, baseline_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Heading [rad] of the direction of motion at each position: the chord between the points
    ``baseline_m / 2`` of path before and after (fewer at the ends); where that chord is shorter
    than ``baseline_m / 2`` (stops, GPS jitter) the nearest valid heading is held.
    Returns (heading, valid mask)."""
    xy = np.asarray(xy, float)
    n = len(xy)
    if n < 2:
        return np.zeros(n), np.zeros(n, bool)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    j = np.clip(np.searchsorted(s, s - 0.5 * baseline_m, side="left"), 0, n - 1)
    l = np.clip(np.searchsorted(s, s + 0.5 * baseline_m, side="right") - 1, 0, n - 1)
    chord = xy[l] - xy[j]
    valid = np.linalg.norm(chord, axis=1) >= 0.5 * baseline_m
    h = np.arctan2(chord[:, 1], chord[:, 0])
    if not valid.any():
        return np.zeros(n), valid
    idx = np.where(valid, np.arange(n), -1)
    fwd = np.maximum.accumulate(idx)                              # last valid at or before k
    bwd = np.where(valid, np.arange(n), n)[::-1]
    bwd = np.minimum.accumulate(bwd)[::-1]                        # first valid at or after k
    pick = np.where(fwd >= 0, fwd, bwd)
    return h[pick], valid


def yaw_from_quaternion(x, y, z, w) -> np.ndarray:
    """Yaw of the projected x axis of the rotation (atan2(R10, R00))."""
    return np.arctan2(2.0 * (x * y + w * z), 1.0 - 2.0 * (y * y + z * z))


# --------------------------------------------------------------------------------------------
# opening bags
def bag_kind(path) -> tuple[str, Path]:
    """('ros1' | 'ros2', the path to open) for a .bag file, a ROS2 bag folder (metadata.yaml) or a
    .db3 / .mcap storage file (its folder when it holds metadata.yaml). InputError otherwise."""
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: not found")
    if p.is_file():
        if p.suffix == ".bag":
            return "ros1", p
        if p.name == "metadata.yaml":
            return "ros2", p.parent
        if p.suffix in (".db3", ".mcap"):
            return "ros2", (p.parent if (p.parent / "metadata.yaml").is_file() else p)
        raise InputError(f"{p}: not a ROS bag (expected a .bag file, a ROS2 bag folder, or a .db3 / .mcap file)")
    if (p / "metadata.yaml").is_file():
        return "ros2", p
    stores = sorted(list(p.glob("*.db3")) + list(p.glob("*.mcap")))
    if len(stores) == 1:
        return "ros2", stores[0]
    raise InputError(f"{p}: not a ROS2 bag folder (no metadata.yaml"
                     + (f"; {len(stores)} storage files" if stores else "") + ")")


def is_bag(path) -> bool:
    try:
        bag_kind(path)
        return True
    except InputError:
        return False


class _Bag:
    """An open AnyReader (context manager) with bag-level errors turned into InputError."""

    def __init__(self, path):
        self.kind, self.path = bag_kind(path)
        self.name = str(path)

    def __enter__(self):
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
        store = get_typestore(Stores.ROS1_NOETIC if self.kind == "ros1" else Stores.ROS2_HUMBLE)
        try:
            self.reader = AnyReader([self.path], default_typestore=store)
            self.reader.open()
        except Exception as e:        # rosbags raises its own error types (and struct / OS errors) on bad files
            raise InputError(f"{self.name}: cannot open as a {self.kind.upper()} bag ({type(e).__name__}: {e})") from None
        return self

    def __exit__(self, *exc):
        self.reader.close()
        return False

    def topics(self) -> dict:
        """topic -> (msgtype or None if mixed, message count, connections)."""
        return {k: (v.msgtype, v.msgcount, v.connections) for k, v in self.reader.topics.items()}

    def available(self) -> str:
        return ", ".join(f"{k} [{t}, {n} msgs]" for k, (t, n, _) in sorted(self.topics().items())) or "none"

    def require(self, topic: str, role: str, allowed: tuple) -> str:
        tops = self.topics()
        if topic not in tops:
            raise InputError(f"{self.name}: topic {topic!r} ({role}) not found; available topics: {self.available()}")
        typ, count, _ = tops[topic]
        if typ is None:
            raise InputError(f"{self.name}: topic {topic}: several message types on one topic")
        if typ not in allowed:
            raise InputError(f"{self.name}: topic {topic}: message type {typ} cannot be the {role}; "
                             f"supported: {', '.join(allowed)}")
        if count == 0:
            raise InputError(f"{self.name}: topic {topic} ({role}) is empty (0 messages)")
        return typ

    def first_message(self, topic: str):
        conns = self.topics()[topic][2]
        for conn, _, raw in self.messages(conns):
            try:
                return self.reader.deserialize(raw, conn.msgtype)
            except Exception as e:   # rosbags' deserialiser errors
                raise InputError(f"{self.name}: topic {topic}: message index 0: cannot deserialise "
                                 f"({type(e).__name__}: {e})") from None
        return None

    def messages(self, conns=()):
        """The raw (connection, receive stamp, bytes) of ``conns`` (all if empty); storage errors
        while reading (corrupt chunks, truncated files) become InputErrors."""
        it = self.reader.messages(connections=conns)
        n = 0
        while True:
            try:
                item = next(it)
            except StopIteration:
                return
            except Exception as e:   # rosbags raises its own (and zlib / lz4 / struct) errors on corrupt data
                raise InputError(f"{self.name}: cannot read the bag after {n} message(s) "
                                 f"({type(e).__name__}: {e})") from None
            n += 1
            yield item

    def read(self, extractors: dict) -> dict:
        """One pass over the topics in ``extractors`` (topic -> fn(msg) -> tuple). Returns topic ->
        (receive stamps int64 (N,), list of tuples)."""
        conns = [c for t in extractors for c in self.topics()[t][2]]
        out = {t: ([], []) for t in extractors}
        for conn, t, raw in self.messages(conns):
            rx, rows = out[conn.topic]
            k = len(rows)
            try:
                msg = self.reader.deserialize(raw, conn.msgtype)
            except Exception as e:   # rosbags' deserialiser errors (truncated / corrupt data)
                raise InputError(f"{self.name}: topic {conn.topic}: message index {k}: cannot deserialise "
                                 f"({type(e).__name__}: {e})") from None
            try:
                rows.append(extractors[conn.topic](msg))
            except _MsgError as e:
                raise InputError(f"{self.name}: topic {conn.topic}: message index {k}: {e}") from None
            rx.append(t)
        return {t: (np.asarray(rx, dtype=np.int64), rows) for t, (rx, rows) in out.items()}


class _MsgError(Exception):
    """A problem with one message (the reader adds bag, topic and index)."""


def _hstamp(m) -> int:
    s = m.header.stamp
    return int(s.sec) * 1_000_000_000 + int(s.nanosec)


# --------------------------------------------------------------------------------------------
# info
def bag_info(path) -> dict:
    """Topics of a bag: type, message count, receive-time span and rate, largest gap. One pass over
    the raw messages (no deserialisation)."""
    with _Bag(path) as b:
        tops = b.topics()
        rx = {t: [] for t in tops}
        for conn, t, _ in b.messages():
            rx[conn.topic].append(t)
        start, end = b.reader.start_time, b.reader.end_time
        total = b.reader.message_count
    rows = []
    for name, (typ, count, conns) in sorted(tops.items()):
        t = np.asarray(rx[name], dtype=np.int64)
        r = {"topic": name, "type": typ or "(mixed)", "count": int(len(t)), "connections": len(conns)}
        if len(t):
            span = (t[-1] - t[0]) * 1e-9
            r.update({"start_s": (t[0] - start) * 1e-9, "end_s": (t[-1] - start) * 1e-9, "span_s": span,
                      "rate_hz": (len(t) - 1) / span if span > 0 else None,
                      "max_gap_s": float(np.diff(t).max()) * 1e-9 if len(t) > 1 else None})
        rows.append(r)
    kind, opened = bag_kind(path)
    return {"path": str(path), "format": "ROS1 bag" if kind == "ros1" else f"ROS2 bag ({opened.suffix or 'folder'})",
            "start_ns": int(start) if total else None, "end_ns": int(end) if total else None,
            "duration_s": (end - start) * 1e-9 if total else 0.0, "message_count": int(total), "topics": rows}


def format_info(info: dict) -> str:
    """``ogfg info`` text: one line per topic."""
    import datetime
    head = [f"{info['path']}: {info['format']}, {info['message_count']} messages, {info['duration_s']:.1f} s"]
    if info["start_ns"] is not None:
        t0 = datetime.datetime.fromtimestamp(info["start_ns"] * 1e-9, datetime.timezone.utc)
        head.append(f"start {t0.isoformat(timespec='milliseconds')} ({info['start_ns']} ns); times below are "
                    "bag receive times in s from the start")
    w = max([len(r["topic"]) for r in info["topics"]] + [5])
    tw = max([len(r["type"]) for r in info["topics"]] + [4])
    lines = [f"{'topic':{w}s}  {'type':{tw}s}  {'count':>7s}  {'rate Hz':>8s}  {'start':>8s}  {'end':>8s}  {'max gap':>8s}"]
    for r in info["topics"]:
        def f(k, fmt="8.2f"):
            return format(r[k], fmt) if r.get(k) is not None else f"{'-':>8s}"
        lines.append(f"{r['topic']:{w}s}  {r['type']:{tw}s}  {r['count']:7d}  {f('rate_hz')}  {f('start_s')}  "
                     f"{f('end_s')}  {f('max_gap_s', '8.3f')}")
    return "\n".join(head + lines)


# --------------------------------------------------------------------------------------------
# extractors: msg -> tuple (first element: header stamp or None)
def _imu_row(m):
    if m.angular_velocity_covariance[0] == -1:
        raise _MsgError("angular_velocity_covariance[0] == -1: the IMU says it provides no angular velocity")
    w, a = m.angular_velocity, m.linear_acceleration
    return (_hstamp(m), w.x, w.y, w.z, a.x, a.y, a.z)


def _odom_row(m):
    p, q = m.pose.pose.position, m.pose.pose.orientation
    v, w = m.twist.twist.linear, m.twist.twist.angular
    return (_hstamp(m), p.x, p.y, q.x, q.y, q.z, q.w, v.x, v.y, w.z)


def _pose_row(m):
    pose = m.pose.pose if hasattr(m.pose, "pose") else m.pose
    p, q = pose.position, pose.orientation
    return (_hstamp(m), p.x, p.y, q.x, q.y, q.z, q.w)


def _fix_row(m):
    return (_hstamp(m), m.latitude, m.longitude, m.altitude, m.status.status)


def _twist_row(msgtype):
    def row(m):
        if msgtype == ODOMETRY:
            t, st = m.twist.twist, _hstamp(m)
        elif msgtype == TWIST_COV_STAMPED:
            t, st = m.twist.twist, _hstamp(m)
        elif msgtype == TWIST_STAMPED:
            t, st = m.twist, _hstamp(m)
        else:
            t, st = m, None
        return (st, t.linear.x, t.linear.y, t.angular.z)
    return row


def _counter_row(m):
    return (None, m.data)


def _joint_row(joints, field_name):
    def row(m):
        names = list(m.name)
        vals = np.asarray(getattr(m, field_name), float)
        try:
            idx = [names.index(j) for j in joints]
        except ValueError:
            missing = [j for j in joints if j not in names]
            raise _MsgError(f"joint(s) {missing} not in this JointState (names {names})") from None
        if max(idx) >= len(vals):
            raise _MsgError(f"JointState has {len(vals)} {field_name} value(s) for {len(names)} names "
                            f"(needed index {max(idx)} for {joints})")
        return (_hstamp(m), *vals[idx].tolist())
    return row


def _array_row(index):
    def row(m):
        vals = np.asarray(m.data, float)
        if max(index) >= len(vals):
            raise _MsgError(f"array has {len(vals)} element(s); the wheels need element(s) {index}")
        return (None, *vals[index].tolist())
    return row


# --------------------------------------------------------------------------------------------
# stamps
def _choose_stamps(name, topic, header, rx, mode, notes, stamp_meta) -> np.ndarray:
    if header is None or mode == "receive":
        stamp_meta[topic] = "receive time" + (" (no header)" if header is None else " (stamps='receive')")
        return rx
    h = np.asarray(header, dtype=np.int64)
    zero = h == 0
    if zero.all():
        notes.append(f"{topic}: all header stamps are zero; using the bag receive times")
        stamp_meta[topic] = "receive time (header stamps all zero)"
        return rx
    if zero.any():
        i = int(np.argmax(zero))
        raise InputError(f"{name}: topic {topic}: message index {i}: header stamp is zero while other messages "
                         "have stamps (pass stamps='receive' to use the bag receive times)")
    stamp_meta[topic] = "header"
    return h


def _monotonic(name, topic, stamps, values, repairs) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Drop exact duplicates (same stamp and values; counted); anything else not strictly increasing
    raises. Returns (stamps, values, kept original indices)."""
    values = np.asarray(values)
    idx = np.arange(len(stamps))
    if len(stamps) < 2:
        return stamps, values, idx
    d = np.diff(stamps)
    if (d > 0).all():
        return stamps, values, idx
    same = np.concatenate([[False], (d == 0) & np.all(values[1:].reshape(len(d), -1) == values[:-1].reshape(len(d), -1), axis=1)])
    if same.any():
        repairs.append(f"{topic}: dropped {int(same.sum())} exact duplicate message(s)")
        stamps, values, idx = stamps[~same], values[~same], idx[~same]
        d = np.diff(stamps)
    bad = d <= 0
    if bad.any():
        i = int(np.argmax(bad))
        raise InputError(f"{name}: topic {topic}: message index {idx[i + 1]}: stamp {stamps[i + 1]} ns is "
                         f"{'equal to' if d[i] == 0 else 'earlier than'} the previous one ({stamps[i]} ns, message "
                         f"index {idx[i]}): stamps are not monotonic")
    return stamps, values, idx


def _check_gaps(name, topic, stamps, idx, max_gap_s):
    if len(stamps) < 2:
        raise InputError(f"{name}: topic {topic}: only {len(stamps)} message(s); need at least 2")
    d = np.diff(stamps) * 1e-9
    if d.max() > max_gap_s:
        i = int(np.argmax(d))
        raise InputError(f"{name}: topic {topic}: message index {idx[i + 1]}: {d[i]:.3f} s gap after message index "
                         f"{idx[i]} (limit max_gap_s = {max_gap_s:g} s; raise it with --max-gap-s)")


# --------------------------------------------------------------------------------------------
# wheel
def integrate_speed(stamps, v, how: str = "trapezoid") -> np.ndarray:
    """Cumulative integral of the speed samples ``v`` at int64-ns ``stamps`` (0 at the first).
    'trapezoid': piecewise-linear speed; 'interval': ``v[k]`` is the mean over (t_{k-1}, t_k]."""
    dt = np.diff(stamps) * 1e-9
    v = np.asarray(v, float)
    inc = 0.5 * (v[1:] + v[:-1]) * dt if how == "trapezoid" else v[1:] * dt
    return np.concatenate([[0.0], np.cumsum(inc)])


def _wheel_options(o: BagOptions, e: dict | None) -> BagOptions:
    """The options of one wheel: its ``wheels:`` entry's radius / m_per_count / ticks_per_rev / sign
    over the global ones; its ``scale`` times ``wheel_scale``."""
    if not e:
        return o
    return dataclasses.replace(o, **{k: e[v] for k, v in (("wheel_radius", "radius"), ("m_per_count", "m_per_count"),
                                                          ("ticks_per_rev", "ticks_per_rev"), ("wheel_sign", "sign"))
                                     if e.get(v) is not None},
                               wheel_scale=o.wheel_scale * (e.get("scale") or 1.0))


def _checked_wheel(name, topic, msgtype, mode, stamps, values, idx, o: BagOptions, calib_mpc, notes, repairs):
    """:func:`_wheel` plus the speed and net-travel checks; stats gain net_travel_m, negative_steps,
    mode, unit, message_type. ``topic``: the topic (and wheel) the errors name."""
    counts, mpc, unit, mpc_src, wstats = _wheel(name, topic, msgtype, mode, stamps, values, idx, o, calib_mpc,
                                                notes, repairs)
    travel = np.diff(counts) * mpc
    speed = np.abs(travel) / (np.diff(stamps) * 1e-9)
    if speed.max() > o.max_speed_mps:
        i = int(np.argmax(speed > o.max_speed_mps))
        raise InputError(f"{name}: topic {topic}: message index {idx[i + 1]}: the wheel moves "
                         f"{travel[i]:+.3f} m in {np.diff(stamps)[i] * 1e-9:.4f} s = {speed[i]:.1f} m/s after message "
                         f"index {idx[i]} (limit {o.max_speed_mps:g} m/s at {mpc:.4e} m/count); wrong "
                         "m_per_count / wheel_radius, or a glitch?")
    net = float((counts[-1] - counts[0]) * mpc)
    if net < -10.0:
        raise InputError(f"{name}: topic {topic}: the wheel travels {net:+.1f} m (backwards) over the bag; "
                         "if its joint / counter runs backwards when driving forward, set wheel_sign: -1 (one wheel "
                         "of several: sign: -1 in its wheels: entry)")
    wstats.update({"net_travel_m": net, "negative_steps": int(np.sum(travel < 0)),
                   "mode": mode, "unit": unit, "message_type": msgtype})
    return counts, mpc, unit, mpc_src, wstats


def _wheel(name, topic, msgtype, mode, stamps, values, idx, o: BagOptions, calib_mpc, notes, repairs):
    """Wheel values -> (counts int64, m_per_count, unit, m_per_count source, stats). ``values``:
    int64 for integer counter types, float64 otherwise."""
    stats = {}
    r = o.wheel_radius
    is_int = values.dtype.kind in "iu"
    if not is_int:
        bad = ~np.isfinite(values)
        if bad.any():
            i = int(np.argmax(bad))
            raise InputError(f"{name}: topic {topic}: message index {idx[i]}: value {float(values[i])!r} is not finite")
    if msgtype == "std_msgs/msg/Float32":
        big = float(np.max(np.abs(values)))
        if mode == "ticks" and big > 2 ** 24:
            raise InputError(f"{name}: topic {topic}: Float32 tick counts above 2^24 ({big:.0f}) are not exact")
        notes.append(f"{topic}: Float32 values carry 24 significant bits (resolution {big * 2.0 ** -23:.3g} at the "
                     f"largest value {big:.6g})")

    if mode == "ticks":
        if is_int:
            c = values.astype(np.int64)
        else:
            nonint = values != np.round(values)
            if nonint.any():
                i = int(np.argmax(nonint))
                raise InputError(f"{name}: topic {topic}: message index {idx[i]}: value {float(values[i])!r} is not an "
                                 "integer tick count (for a wheel angle in radians use wheel_mode 'angle')")
            if np.abs(values).max() > 2.0 ** 53:
                raise InputError(f"{name}: topic {topic}: tick counts beyond 2^53 are not exact in float64")
            c = values.astype(np.int64)
        bits = COUNTER_TYPES.get(msgtype)
        if bits:
            from .boreas import unwrap_counter
            c, wraps = unwrap_counter(c, bits)
            stats["roll_overs"] = wraps
            if wraps:
                repairs.append(f"{topic}: unwrapped {wraps} roll-over(s) of the {bits}-bit counter")
        counts = o.wheel_sign * c
        if o.m_per_count is not None:
            base, src = o.m_per_count, f"m_per_count {o.m_per_count:g} m/tick"
        elif o.ticks_per_rev is not None and r is not None:
            base, src = 2 * np.pi * r / o.ticks_per_rev, f"2 pi x {r:g} m / {o.ticks_per_rev:g} ticks per rev"
        elif calib_mpc is not None:
            base, src = calib_mpc, "calibration file"
        else:
            raise InputError(f"{name}: topic {topic}: wheel_mode 'ticks' needs m_per_count (--m-per-count), or "
                             "ticks_per_rev with wheel_radius, or a calibration file")
        unit, quant = "tick", 0.0
    else:
        # the raw quantity: radians (wheel angle / JointState velocity / a Float topic with a radius) or metres
        in_rad = mode == "angle" or (mode == "speed" and (r is not None or msgtype == JOINT_STATE))
        if in_rad and r is None and calib_mpc is None:
            what = "JointState velocity is rad/s: " if mode == "speed" else ""
            raise InputError(f"{name}: topic {topic}: {what}wheel_mode {mode!r} (radians) needs wheel_radius "
                             "(--wheel-radius) or a calibration file")
        unit_raw = "rad" if in_rad else "m"
        q = o.wheel_sign * values.astype(float)
        if mode in ("speed", "twist"):
            q = integrate_speed(stamps, q, o.speed_integration)
            stats["speed_integration"] = o.speed_integration
        if np.abs(q).max() / COUNT_RESOLUTION > 2.0 ** 62:
            raise InputError(f"{name}: topic {topic}: cumulative value {np.abs(q).max():.3g} {unit_raw} is too large "
                             f"for int64 counts of {COUNT_RESOLUTION:g} {unit_raw}")
        counts = np.rint(q / COUNT_RESOLUTION).astype(np.int64)
        quant = float(np.abs(counts * COUNT_RESOLUTION - q).max())
        unit = f"{COUNT_RESOLUTION:g} {unit_raw}"
        if in_rad and r is not None:
            base, src = COUNT_RESOLUTION * r, f"{COUNT_RESOLUTION:g} rad x wheel_radius {r:g} m"
        elif calib_mpc is not None:
            base, src = calib_mpc, "calibration file"
        else:
            base, src = COUNT_RESOLUTION, f"{COUNT_RESOLUTION:g} m per count"
    mpc = base * o.wheel_scale
    if o.wheel_scale != 1.0:
        src += f" x wheel_scale {o.wheel_scale:g}"
    stats["quantisation_max_m"] = quant * mpc / COUNT_RESOLUTION
    return counts, mpc, unit, src, stats


# --------------------------------------------------------------------------------------------
# IMU checks
def _corr(a, b):
    if len(a) < 100 or np.std(a) == 0 or np.std(b) < 1e-3:
        return None
    return float(np.corrcoef(a, b)[0, 1])


def _check_imu(name, topic, o, raw_gyro, raw_accel, imu_stamps, ref, meta, notes):
    """Gravity and yaw-rate checks of the chosen up axis (see module docstring)."""
    up = _axis(o.imu_up, "imu_up")
    mean = raw_accel.mean(axis=0)
    meta["imu_accel_mean"] = dict(zip("xyz", (float(v) for v in mean)))
    k = int(np.argmax(np.abs(mean)))
    if abs(mean[k]) > GRAVITY_SEEN:
        seen = ("-" if mean[k] < 0 else "") + "xyz"[k]
        meta["imu_gravity_axis"] = seen
        if float(mean @ up) < GRAVITY_SEEN and o.check_imu_axes:
            raise InputError(
                f"{name}: topic {topic}: messages 0-{len(raw_accel) - 1}: the accelerometer sees gravity as "
                f"{mean[k]:+.2f} m/s^2 of specific force along IMU {'xyz'[k]}, so IMU {seen} points up, but imu_up is "
                f"{o.imu_up!r} (mean {float(mean @ up):+.2f} m/s^2 along it); pass --imu-up {seen} "
                "(or --no-check-imu-axes, check_imu_axes: false in --config)")
    else:
        meta["imu_gravity_axis"] = None
    meta["gyro_ref_yaw_corr"] = None
    meta["gyro_axis_corr"] = None
    if ref is None:
        notes.append(f"{topic}: no reference yaw rate (wheel odometry twist or GT with heading): yaw axis sign "
                     "not checked")
        return
    rs, rw, rsrc = ref
    m = (imu_stamps >= rs[0]) & (imu_stamps <= rs[-1])
    t0 = rs[0]
    w_ref = np.interp((imu_stamps[m] - t0).astype(float), (rs - t0).astype(float), rw)
    corr = {ax: _corr(raw_gyro[m, i], w_ref) for i, ax in enumerate("xyz")}
    meta["gyro_axis_corr"] = corr
    meta["gyro_ref_yaw_source"] = rsrc
    chosen = int(np.flatnonzero(up)[0])
    c = corr["xyz"[chosen]]
    if c is None:
        notes.append(f"{topic}: too little turning to check the yaw axis against {rsrc}")
        return
    c *= float(up[chosen])
    meta["gyro_ref_yaw_corr"] = c
    best = max((ax for ax in "xyz" if corr[ax] is not None), key=lambda ax: abs(corr[ax]))
    sug = ("-" if corr[best] < 0 else "") + best
    if not o.check_imu_axes:
        return
    if c < YAW_FLIP_CORR:
        raise InputError(f"{name}: topic {topic}: the yaw axis appears flipped: the angular velocity about imu_up "
                         f"{o.imu_up!r} correlates {c:+.3f} with {rsrc} (expected ~ +1); pass --imu-up {sug}")
    if abs(corr[best]) > AXIS_CLEAR_CORR and abs(c) < AXIS_POOR_CORR and best != "xyz"[chosen]:
        raise InputError(f"{name}: topic {topic}: the yaw rate is about IMU {sug} (correlation {abs(corr[best]):+.3f} "
                         f"with {rsrc}), not about imu_up {o.imu_up!r} ({c:+.3f}); pass --imu-up {sug}")
    if c < 0.5:
        notes.append(f"{topic}: yaw rate correlates only {c:+.3f} with {rsrc}")


# --------------------------------------------------------------------------------------------
def _infer_mode(name, topic, msgtype, mode):
    allowed = MODES_BY_TYPE[msgtype]
    if mode is None:
        if len(allowed) == 1:
            return allowed[0]
        raise InputError(f"{name}: topic {topic} ({msgtype}): choose wheel_mode (--wheel-mode) from {allowed}")
    if mode not in allowed:
        raise InputError(f"{name}: topic {topic}: wheel_mode {mode!r} does not fit message type {msgtype} "
                         f"(possible: {allowed})")
    return mode


def _resolve_calibration(calib, name):
    if calib is None:
        return None, None
    if isinstance(calib, Calibration):
        return calib, "calibration argument"
    try:
        return Calibration.load(calib), str(calib)
    except (OSError, ValueError) as e:
        raise InputError(f"{calib}: {e}" if str(calib) not in str(e) else str(e)) from None


def read_rosbag(path, config=None, calib=None, **options) -> Drive:
    """Read a ROS1 / ROS2 bag into a :class:`Drive` (see the module docstring).

    ``config``: a YAML file path, dict or :class:`BagOptions`; keyword ``options`` (the BagOptions
    fields, None = not given) override it. ``calib``: a Calibration or a calibration file (its
    m_per_count must be in the mode's count unit; explicit m_per_count / wheel_radius win, its
    wheel pose is used unless T_gt_wheel is given)."""
    o = make_options(config, **options)
    cal_in, cal_src = _resolve_calibration(calib, path)
    name = str(path)
    notes, repairs, meta, sources, stamp_meta = [], [], {}, {}, {}
    with _Bag(path) as b:
        meta["bag"] = name
        meta["bag_format"] = b.kind
        tops = b.topics()
        if o.wheel_topic is None:
            cands = [t for t, (ty, _, _) in sorted(tops.items()) if ty in WHEEL_TYPES]
            raise InputError(f"{name}: give the wheel topic (--wheel-topic); candidates: "
                             + (", ".join(f"{t} [{tops[t][0]}]" for t in cands) or "none") + f"; all topics: {b.available()}")
        wtype = b.require(o.wheel_topic, "wheel input", WHEEL_TYPES)
        mode = _infer_mode(name, o.wheel_topic, wtype, o.wheel_mode)
        if o.imu_topic is None:
            imus = [t for t, (ty, _, _) in sorted(tops.items()) if ty == IMU]
            if len(imus) != 1:
                raise InputError(f"{name}: give the IMU topic (--imu-topic); sensor_msgs/Imu topics: "
                                 f"{imus or 'none'}; all topics: {b.available()}")
            o.imu_topic = imus[0]
        b.require(o.imu_topic, "IMU", (IMU,))
        gtype = b.require(o.gt_topic, "ground truth", GT_TYPES) if o.gt_topic else None

        ex = {o.imu_topic: _imu_row}
        entries = o.wheels
        joints = [e["name"] for e in entries] if entries else None
        if wtype == JOINT_STATE:
            joints = joints or o.wheel_joint
            if joints is None:
                first = b.first_message(o.wheel_topic)
                names = list(first.name) if first is not None else []
                if len(names) != 1:
                    raise InputError(f"{name}: topic {o.wheel_topic}: JointState with joints {names}: choose one "
                                     "with wheel_joint (--wheel-joint NAME), or several (a comma-separated list: one "
                                     "wheel each, OG integrating their mean unless og_wheel says otherwise)")
                joints = names
            joints = _as_list(joints)
            ex[o.wheel_topic] = _joint_row(joints, "velocity" if mode == "speed" else "position")
            sources["wheel_joint"] = joints
        elif wtype in ARRAY_TYPES:
            joints = joints or (_as_list(o.wheel_joint) if o.wheel_joint is not None else None)
            if joints is None:
                first = b.first_message(o.wheel_topic)
                n = len(first.data) if first is not None else 0
                raise InputError(f"{name}: topic {o.wheel_topic} ({wtype}, {n} elements): name the wheels in element "
                                 "order with wheel_joint (--wheel-joint fl,fr,rl,rr) or a wheels: list in --config")
            index = [e["index"] for e in entries] if entries else list(range(len(joints)))
            ex[o.wheel_topic] = _array_row(index)
            sources["wheel_joint"] = joints
        elif wtype in COUNTER_TYPES:
            ex[o.wheel_topic] = _counter_row
        else:
            ex[o.wheel_topic] = _twist_row(wtype)
        if o.gt_topic:
            if o.gt_topic in ex:
                raise InputError(f"{name}: topic {o.gt_topic} cannot be both the ground truth and another input")
            ex[o.gt_topic] = {ODOMETRY: _odom_row, NAVSATFIX: _fix_row}.get(gtype, _pose_row)
        data = b.read(ex)

    # ---- wheel
    rx, rows = data[o.wheel_topic]
    header = None if rows[0][0] is None else [r[0] for r in rows]
    wst = _choose_stamps(name, o.wheel_topic, header, rx, o.stamps, notes, stamp_meta)
    if wtype in COUNTER_TYPES and wtype not in FLOAT_COUNTERS:
        ints = [int(r[1]) for r in rows]
        big = max(abs(x) for x in ints)
        if big >= 2 ** 62:
            raise InputError(f"{name}: topic {o.wheel_topic}: message index {[abs(x) for x in ints].index(big)}: "
                             f"counter value {big} is too large for int64 ticks")
        wval = np.array(ints, dtype=np.int64)
    else:
        wval = np.array([r[1:] if wtype in (JOINT_STATE, *ARRAY_TYPES, *TWIST_TYPES) else r[1] for r in rows],
                        dtype=float)
    wst, wval, widx = _monotonic(name, o.wheel_topic, wst, wval, repairs)
    _check_gaps(name, o.wheel_topic, wst, widx, o.max_gap_s)
    twist_ref = None
    if wtype in TWIST_TYPES:
        lat = np.abs(wval[:, 1])
        if lat.max() > 0.05:
            notes.append(f"{o.wheel_topic}: twist has lateral speed up to {lat.max():.2f} m/s; OG uses linear.x only")
        if np.any(wval[:, 2] != 0):
            twist_ref = (wst, wval[:, 2], f"{o.wheel_topic} twist angular.z")
        wval = wval[:, 0]
    cal_mpc = cal_in.m_per_count if cal_in is not None else None
    encoders, wcal, og_sel = (), {}, ()
    if wval.ndim == 2 and wtype in (JOINT_STATE, *ARRAY_TYPES) and wval.shape[1] > 1:     # several wheels
        encoders, wstats_all = [], {}
        for k, jn in enumerate(joints):          # loop over wheels (2-4)
            ok, e = _wheel_options(o, entries[k] if entries else None), (entries[k] if entries else {})
            cw = cal_in.wheels.get(jn) if cal_in is not None else None
            c_k, m_k, unit, src_k, st_k = _checked_wheel(name, f"{o.wheel_topic} (wheel {jn})", wtype, mode, wst,
                                                         wval[:, k], widx, ok, cw.m_per_count if cw else cal_mpc,
                                                         notes, repairs)
            pose_k = e.get("pose") or (cw.T_gt_wheel if cw else None)
            encoders.append(EncoderData(wst, c_k, source=f"{name}:{o.wheel_topic} wheel {jn} (1 count = {unit})",
                                        unit=unit, name=jn))
            wcal[jn] = WheelCalibration(m_k, pose_k)
            wstats_all[jn] = {**st_k, "m_per_count": m_k, "m_per_count_source": src_k}
        fallback = o.T_gt_wheel or (cal_in.T_gt_wheel if cal_in is not None else (0.0, 0.0, 0.0))
        enc, mpc, og_pose, og_sel, og_pose_src = make_og_wheel(encoders, wcal, o.og_wheel,
                                                               f"{name}: topic {o.wheel_topic}", fallback)
        counts, unit = enc.counts, enc.unit
        mpc_src = f"{enc.name}: per-wheel m_per_count (meta['wheels'])"
        wstats = {"net_travel_m": float((counts[-1] - counts[0]) * mpc), "mode": mode, "unit": unit,
                  "message_type": wtype, "wheels": list(joints), "og_wheels": list(og_sel)}
        meta["wheels"] = wstats_all
        encoders = tuple(encoders)
    else:
        if o.og_wheel is not None:
            raise InputError(f"{name}: topic {o.wheel_topic}: og_wheel {o.og_wheel!r} needs several wheels "
                             "(wheel_joint a,b or a wheels: list)")
        if wval.ndim == 2 and wtype in (JOINT_STATE, *ARRAY_TYPES):
            wval = wval[:, 0]
        counts, mpc, unit, mpc_src, wstats = _checked_wheel(name, o.wheel_topic, wtype, mode, wst, wval, widx, o,
                                                            cal_mpc, notes, repairs)
    net = wstats["net_travel_m"]
    meta["encoder"] = wstats
    meta["wheel_mode"] = mode
    what = {"ticks": "ticks", "angle": "wheel angle", "speed": "wheel speed, integrated",
            "twist": "twist linear.x, integrated"}[mode]
    if encoders:
        enc = dataclasses.replace(enc, source=f"{name}:{o.wheel_topic} ({wtype}, {what}; OG's wheel {enc.name}; "
                                              f"1 count = {unit})")
        sources["encoder"] = (f"{o.wheel_topic} ({wtype}, wheel_mode {mode}; wheels {', '.join(joints)}; OG's wheel "
                              f"{enc.name}; 1 count = {unit})")
    else:
        enc = EncoderData(wst, counts, source=f"{name}:{o.wheel_topic} ({wtype}, {what}; 1 count = {unit})", unit=unit)
        sources["encoder"] = f"{o.wheel_topic} ({wtype}, wheel_mode {mode}; 1 count = {unit})"

    # ---- IMU
    rx, rows = data[o.imu_topic]
    a = np.array([r[1:] for r in rows], dtype=float)
    ist = _choose_stamps(name, o.imu_topic, [r[0] for r in rows], rx, o.stamps, notes, stamp_meta)
    bad = ~np.isfinite(a).all(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        raise InputError(f"{name}: topic {o.imu_topic}: message index {i}: non-finite angular velocity / acceleration")
    ist, a, iidx = _monotonic(name, o.imu_topic, ist, a, repairs)
    _check_gaps(name, o.imu_topic, ist, iidx, o.max_gap_s)
    R = imu_rotation(o.imu_up, o.imu_forward)
    imu = ImuData(ist, a[:, :3] @ R.T, a[:, 3:] @ R.T,
                  source=f"{name}:{o.imu_topic} (imu_up {o.imu_up}" + (f", forward {o.imu_forward}" if o.imu_forward else "")
                  + ")")
    sources["gyro"] = f"{o.imu_topic} rotated to z-up (imu_up {o.imu_up}" + \
        (f", imu_forward {o.imu_forward})" if o.imu_forward else "; x/y completed cyclically)")
    meta["imu_up"], meta["imu_forward"] = o.imu_up, o.imu_forward
    meta["imu_rotation"] = R.tolist()
    meta["accel_gravity_removed"] = False

    # ---- ground truth
    gt, gt_ref = None, None
    meta["gt_position_only"] = None
    if o.gt_topic:
        gt, gt_ref = _ground_truth(name, o, gtype, data[o.gt_topic], notes, repairs, meta, stamp_meta)
        sources["gt"] = gt.source

    # ---- checks
    _check_imu(name, o.imu_topic, o, a[:, :3], a[:, 3:], ist, twist_ref or gt_ref, meta, notes)

    # ---- calibration
    if o.T_gt_wheel is not None:
        pose, pose_src = o.T_gt_wheel, "T_gt_wheel option"
        if encoders and og_pose_src.endswith("(per-wheel poses)") and np.hypot(*np.subtract(og_pose[:2], pose[:2])) > 0.01:
            notes.append(f"T_gt_wheel {pose} (OG's wheel) differs from {og_pose_src}: {og_pose}")
    elif encoders:
        pose, pose_src = og_pose, og_pose_src
    elif cal_in is not None:
        pose, pose_src = cal_in.T_gt_wheel, cal_src
    else:
        pose, pose_src = (0.0, 0.0, 0.0), "default: the wheel frame is the GT frame"
    calib_obj = Calibration(mpc, pose, cal_in.T_gt_radar if cal_in is not None else None,
                            std=dict(cal_in.std) if cal_in is not None else {},
                            notes=f"bag {mode}: m_per_count = {mpc_src}; wheel pose: {pose_src}", wheels=wcal,
                            rear_compliance=cal_in.rear_compliance if cal_in is not None else 0.0,
                            gyro_scale=cal_in.gyro_scale if cal_in is not None else 1.0)
    sources["calibration"] = f"m_per_count: {mpc_src}; wheel pose: {pose_src}"

    drive = Drive(encoder=enc, imu=imu, calib=calib_obj, gt=gt,
                  sequence=o.sequence or Path(name.rstrip("/")).stem,
                  output_stamps=gt.stamps.copy() if gt is not None else None,
                  sources=sources, meta=meta, encoders=encoders, og_wheels=og_sel)
    from ..og import check_coverage
    try:
        check_coverage(drive)
    except InputError as e:
        raise InputError(f"{name}: topics {o.imu_topic} and {o.wheel_topic}: the IMU does not cover the wheel span "
                         f"({e})") from None
    if gt is not None:
        e0, e1 = drive.span_ns
        g = gt.trajectory.crop(e0, e1)
        if len(g) >= 2 and abs(net) > 1.0:
            meta["encoder_gt_distance_ratio"] = g.path_length() / abs(net)
            if meta["gt_position_only"]:
                notes.append("encoder_gt_distance_ratio uses the GT path length, which position noise lengthens")
        elif len(g) < 2:
            notes.append(f"{o.gt_topic}: fewer than 2 GT poses inside the wheel span")
    meta["stamps"] = stamp_meta
    meta["options"] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(o).items()}
    meta["repairs"] = repairs
    meta["warnings"] = notes
    return drive


def _ground_truth(name, o, gtype, topic_data, notes, repairs, meta, stamp_meta):
    """-> (GroundTruth, reference yaw rate (stamps, rate, source) or None)."""
    topic = o.gt_topic
    rx, rows = topic_data
    st = _choose_stamps(name, topic, [r[0] for r in rows], rx, o.stamps, notes, stamp_meta)
    v = np.array([r[1:] for r in rows], dtype=float)
    if gtype == NAVSATFIX:
        ok = np.isfinite(v[:, :3]).all(axis=1) & (v[:, 3] >= 0)
        if not ok.any():
            raise InputError(f"{name}: topic {topic}: no valid fix (all status < 0 or non-finite)")
        if (~ok).any():
            repairs.append(f"{topic}: dropped {int((~ok).sum())} fix(es) with status < 0 (no fix) or non-finite values")
        st, v = st[ok], v[ok]
        st, v, idx = _monotonic(name, topic, st, v, repairs)
        if len(st) < 2:
            raise InputError(f"{name}: topic {topic}: fewer than 2 valid fixes")
        origin = tuple(float(x) for x in v[0, :3])
        enu = geodetic_to_enu(v[:, 0], v[:, 1], v[:, 2], origin)
        h, valid = heading_from_motion(enu[:, :2], o.gt_heading_baseline_m)
        traj = Trajectory(st, np.column_stack([enu[:, :2], h]), frame="gps", world="enu",
                          meta={"enu_origin": origin, "source": f"{name}:{topic}"})
        meta.update({"enu_origin": origin, "gt_position_only": True,
                     "gt_heading": f"direction of motion (chord over {o.gt_heading_baseline_m:g} m of path; "
                                   f"{int(valid.sum())}/{len(valid)} fixes valid, the rest held)"})
        src = (f"{topic} (NavSatFix -> local ENU at lat {origin[0]:.7f}, lon {origin[1]:.7f}, alt {origin[2]:.2f}; "
               "positions only, heading from the direction of motion)")
        return GroundTruth(traj, None, None, source=src), None
    st, v, idx = _monotonic(name, topic, st, v, repairs)
    if len(st) < 2:
        raise InputError(f"{name}: topic {topic}: only {len(st)} message(s); need at least 2")
    yaw = yaw_from_quaternion(v[:, 2], v[:, 3], v[:, 4], v[:, 5])
    traj = Trajectory(st, np.column_stack([v[:, 0], v[:, 1], yaw]), frame="gt", world="gt_world",
                      meta={"source": f"{name}:{topic}"})
    meta["gt_position_only"] = False
    meta["gt_heading"] = "from the pose orientation"
    if gtype == ODOMETRY and np.any(v[:, 6:9] != 0):
        bv, w, vsrc = v[:, 6:8].copy(), v[:, 8].copy(), "twist"
    else:
        bv, w = traj.velocities()
        vsrc = "differentiated poses"
    src = f"{topic} ({gtype}; pose, velocities from the {vsrc})"
    return GroundTruth(traj, bv, w, source=src), (st, w, f"GT {topic} yaw rate ({vsrc})")
