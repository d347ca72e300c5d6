"""The data model every reader produces and every estimator consumes.

Frames and units (see also the README's "Conventions" section):

* Stamps are int64 nanoseconds (UTC / UNIX epoch for Boreas).
* The **GT frame** is the frame the ground truth describes (Boreas: the Applanix frame, x right,
  y forward, z up; the simulator: x forward, y left, z up). The **wheel frame** sits at the
  encoder wheel's contact point with x along its rolling direction and z up. Both are z-up, so one
  yaw rate (rad/s, counter-clockwise positive) describes them all.
* ``Calibration.T_gt_wheel`` is the planar pose ``[x, y, yaw]`` of the wheel frame in the GT frame
  (metres, radians). ``Calibration.T_gt_radar`` is the planar pose of the radar frame's z-up twin
  (x forward, y left, z up; the real Boreas radar frame is x forward, y right, z down).
* ``Calibration.rear_compliance`` C [rad per m/s^2] (default 0: rigid tyres, the paper's model): the
  side-slip angle of OG's (rear) wheel per m/s^2 of lateral acceleration. In a turn the wheel then
  moves sideways at ``C u^2 omega`` (u its speed, omega the yaw rate; C < 0: out of the turn), which
  OG and the preintegration add to every step as the lateral displacement ``C u omega d``
  (``OdometrySteps.lateral``). ``ogfg calibrate`` fits it (both methods); with C = 0 OG is the paper's.
* ``Calibration.gyro_scale`` (default 1): the gyro's scale-factor correction. OG (and so the smoother and
  every calibration run through OG) integrates ``gyro_scale`` x the logged gyro (all axes, before the
  bias, standstill and the IMU alignment), so the yaw rate it integrates about the vehicle's vertical
  matches the true one (a MEMS gyro is 0.1-0.5 % off). ``ogfg calibrate`` measures it against the GT
  yaw rate and writes it when it is significant; with 1 OG is the paper's.
* Encoder counts are cumulative and already unwrapped (no roll-over), int64;
  ``m_per_count`` converts them to metres travelled by the wheel (forward positive). Readers of
  other wheel measurements (wheel angle, wheel speed, odometry twist) express them as counts of a
  fine fixed-point unit (``EncoderData.unit``, e.g. 1e-6 rad) with ``m_per_count`` to match.
* Gyro: rad/s, accelerometer: m/s^2 specific force with gravity removed (as Boreas ``imu.csv``),
  both in the IMU frame, which is z-up and aligned with the GT frame (Boreas: the Applanix frame).

**Several wheels** (differential-drive / skid-steer robots, a car's rear axle, CAN wheel speeds):

* ``Drive.encoder`` with ``Calibration.m_per_count`` / ``T_gt_wheel`` is always **OG's wheel**, the
  one wheel OG, preintegration, standstill detection and the one-wheel calibration integrate.
* ``Drive.encoders`` holds the **individual wheels** of a multi-wheel recording (two or more
  :class:`EncoderData`, each with its ``name``; all on the same stamps), ``Calibration.wheels`` their
  calibration (name -> :class:`WheelCalibration`: metres per count of that wheel's counts, its pose in
  the GT frame or None when unknown). Each wheel is stored once: counts in ``Drive.encoders``, scale and
  pose in ``Calibration.wheels``. ``Drive.wheels`` is the view a multi-wheel estimator uses: one
  :class:`Wheel` (name, encoder, m_per_count, T_gt_wheel) per individual wheel, or the one OG wheel of
  a one-wheel drive (``Drive.encoders`` empty).
* ``Drive.og_wheels`` names the wheels OG's wheel is made of. One name: ``Drive.encoder`` *is* that
  wheel's EncoderData and the top-level calibration equals its entry. Several names (the default for
  multi-wheel inputs: all of them): OG's wheel is their **mean** (:func:`mean_wheel`), a virtual wheel
  at the mean position of theirs (the axle centre of a left/right pair) whose rolling distance is the
  mean of their rolling distances -- exact for parallel wheels (v_i = v + w x p_i is linear in p_i), so
  the mean pair is what OG with one wheel at the axle centre would measure. Measured on a real car with
  four wheel-speed sensors (issue 10): rear-left alone OG 1.02 %, the mean of both rear wheels 0.77 %.
  A car's steered front wheels do not roll along a fixed axis: give OG the rear pair (``og_wheel``).
  A multi-wheel estimator uses ``Drive.wheels`` and never ``Drive.encoder`` besides (that would count
  the same rotations twice).
* Wheel ground truth of simulated drives: ``Drive.truth['wheels'][name]`` (per-wheel ``slip_kind``,
  ``slip_long``, ``slip_lat``, ``rolling_speed``, ``ground_speed``); ``truth['slip_kind']`` is then the
  most severe kind over all wheels.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .trajectory import Trajectory

# Boreas defaults (documented in the README): ~1916 counts per metre on the rear-left wheel,
# which sits ~0.81 m left of and ~0.46 m behind the Applanix origin (Applanix x right, y forward),
# rolling along the Applanix +y axis.
#: kinds of wheel slip, as the smoother reports them (``slip.csv``) and the simulator labels them
#: (``Drive.truth['slip_kind']`` holds indices into this tuple): ``longitudinal`` (the wheel rolls
#: somewhat faster or slower than the ground: snow, ice), ``lateral`` (the wheel moves sideways:
#: drift), ``lock`` (the wheel stands while the vehicle moves), ``spin`` (the wheel turns at least
#: twice as fast as the ground under it, e.g. while the vehicle stands)
SLIP_KINDS = ("none", "longitudinal", "lateral", "lock", "spin")

BOREAS_M_PER_COUNT = 0.00052209
BOREAS_T_APPLANIX_WHEEL = (-0.81, -0.46, np.pi / 2)


@dataclass
class EncoderData:
    """Cumulative wheel-encoder counts: ``stamps`` int64 ns, ``counts`` int64 (unwrapped).

    ``unit`` says what one count is: ``"tick"`` (a real encoder: Boreas dmi.csv, the simulator),
    or a fine fixed-point unit of another wheel measurement, e.g. ``"1e-06 rad"`` (wheel angle) or
    ``"1e-06 m"`` (integrated wheel speed / odometry twist) from the ROS-bag reader. Estimators only
    use ``counts * Calibration.m_per_count`` (metres), so every unit feeds them the same way.
    ``name``: the wheel (e.g. ``"rear_left"``; ``""`` for the one wheel of a one-wheel drive).
    """
    stamps: np.ndarray
    counts: np.ndarray
    source: str = ""
    unit: str = "tick"
    name: str = ""                 # the wheel's name (multi-wheel drives: its key in Calibration.wheels)

    def __post_init__(self):
        self.stamps = np.asarray(self.stamps, dtype=np.int64).reshape(-1)
        self.counts = np.asarray(self.counts, dtype=np.int64).reshape(-1)
        if len(self.stamps) != len(self.counts):
            raise ValueError(f"{self.source or 'encoder'}: {len(self.stamps)} stamps, {len(self.counts)} counts")

    def __len__(self):
        return len(self.stamps)


@dataclass
class ImuData:
    """Gyro ``(N, 3)`` rad/s and optional accelerometer ``(N, 3)`` m/s^2, IMU frame (z up)."""
    stamps: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray | None = None
    source: str = ""

    def __post_init__(self):
        self.stamps = np.asarray(self.stamps, dtype=np.int64).reshape(-1)
        self.gyro = np.asarray(self.gyro, dtype=float).reshape(len(self.stamps), -1)
        if self.accel is not None:
            self.accel = np.asarray(self.accel, dtype=float).reshape(len(self.stamps), -1)

    def __len__(self):
        return len(self.stamps)

    @property
    def yaw_rate(self) -> np.ndarray:
        """Counter-clockwise yaw rate about the z-up axis, rad/s."""
        return self.gyro[:, 2] if self.gyro.shape[1] == 3 else self.gyro[:, 0]


@dataclass
class GroundTruth:
    """Ground-truth planar trajectory of the GT frame in a local ENU plane.

    ``body_velocity`` ``(N, 2)`` m/s and ``yaw_rate`` ``(N,)`` rad/s are expressed in the GT frame
    when the source provides them (Boreas does), else None.

    3-D extras, when the source has them (Boreas pose files and the simulator do; None otherwise):
    ``body_rates`` ``(N, 3)`` rad/s, the angular rate of the GT frame about its own x, y, z axes
    (Boreas ``angvel_x, angvel_y, angvel_z``; column z is ``yaw_rate``'s axis), and ``wheel_z`` [m],
    the encoder wheel's axle height in the GT frame (z up: negative below the GT origin; Boreas
    about -1.61 m, the simulator ``-VehicleParams.gt_height_m``). With both, the velocity
    calibration takes the 3-D lever-arm velocity ``w x (x, y, wheel_z)`` of the wheel instead of
    the planar ``yaw_rate x (x, y)`` (``ogfg.calibration``).
    """
    trajectory: Trajectory
    body_velocity: np.ndarray | None = None
    yaw_rate: np.ndarray | None = None
    source: str = ""
    body_rates: np.ndarray | None = None
    wheel_z: float | None = None

    @property
    def stamps(self):
        return self.trajectory.stamps


@dataclass(frozen=True)
class WheelCalibration:
    """One individual wheel's calibration: ``m_per_count`` metres per count of its counts (its
    EncoderData.unit), ``T_gt_wheel`` its planar pose ``[x, y, yaw]`` in the GT frame [m, m, rad]
    (x along its rolling direction), or None when not known."""
    m_per_count: float
    T_gt_wheel: tuple | None = None

    def __post_init__(self):
        m = float(self.m_per_count)
        if not np.isfinite(m) or m <= 0:
            raise ValueError(f"WheelCalibration: m_per_count must be positive, got {self.m_per_count}")
        object.__setattr__(self, "m_per_count", m)
        if self.T_gt_wheel is not None:
            p = tuple(float(v) for v in self.T_gt_wheel)
            if len(p) != 3 or not np.all(np.isfinite(p)):
                raise ValueError(f"WheelCalibration: T_gt_wheel must be [x, y, yaw], got {self.T_gt_wheel!r}")
            object.__setattr__(self, "T_gt_wheel", p)

    def to_dict(self) -> dict:
        d = {"m_per_count": self.m_per_count}
        if self.T_gt_wheel is not None:
            d.update(zip(("x", "y", "yaw"), self.T_gt_wheel))
        return d


@dataclass(frozen=True)
class Wheel:
    """One wheel as a multi-wheel estimator needs it (:attr:`Drive.wheels`): ``name``, its cumulative
    counts ``encoder``, ``m_per_count`` [m per count], ``T_gt_wheel`` its pose in the GT frame
    ``[x, y, yaw]`` (None: unknown). Distance rolled: ``m_per_count * (counts - counts[0])``."""
    name: str
    encoder: EncoderData
    m_per_count: float
    T_gt_wheel: tuple | None


@dataclass
class Calibration:
    """Wheel scale and extrinsics (see the module docstring for frames). ``m_per_count`` /
    ``T_gt_wheel``: OG's wheel; ``wheels``: the individual wheels of a multi-wheel drive (name ->
    :class:`WheelCalibration`; empty for a one-wheel drive)."""
    m_per_count: float = BOREAS_M_PER_COUNT
    T_gt_wheel: tuple = BOREAS_T_APPLANIX_WHEEL
    T_gt_radar: tuple | None = None
    std: dict = field(default_factory=dict)
    notes: str = ""
    wheels: dict = field(default_factory=dict)
    rear_compliance: float = 0.0      # rad per m/s^2 (module docstring); 0: rigid tyres
    gyro_scale: float = 1.0           # gyro scale-factor correction (module docstring); 1: as logged

    def __post_init__(self):
        self.gyro_scale = float(self.gyro_scale)
        if not (np.isfinite(self.gyro_scale) and 0.8 < self.gyro_scale < 1.25):
            raise ValueError(f"Calibration: gyro_scale = {self.gyro_scale} is not a scale-factor correction "
                             "(expected 0.8 .. 1.25; MEMS gyros are within 1 %; a unit error such as deg/s is "
                             "corrected with --gyro-scale, not here)")
        self.rear_compliance = float(self.rear_compliance)
        if not (np.isfinite(self.rear_compliance) and abs(self.rear_compliance) < np.radians(5.0)):
            raise ValueError(f"Calibration: rear_compliance = {self.rear_compliance} rad per m/s^2 is not a "
                             "tyre's side-slip gradient (expected |C| < 0.087, i.e. 5 deg per m/s^2; cars: "
                             "0.002-0.009)")
        self.m_per_count = float(self.m_per_count)
        if not np.isfinite(self.m_per_count) or self.m_per_count <= 0:
            raise ValueError(f"Calibration: m_per_count must be positive, got {self.m_per_count}")
        self.T_gt_wheel = tuple(float(v) for v in self.T_gt_wheel)
        if self.T_gt_radar is not None:
            self.T_gt_radar = tuple(float(v) for v in self.T_gt_radar)
        self.wheels = {str(k): v if isinstance(v, WheelCalibration) else WheelCalibration(**v)
                       for k, v in dict(self.wheels).items()}

    # -- files ------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        d = {"m_per_count": self.m_per_count,
             "wheel": dict(zip(("x", "y", "yaw"), self.T_gt_wheel))}
        if self.T_gt_radar is not None:
            d["radar"] = dict(zip(("x", "y", "yaw"), self.T_gt_radar))
        if self.wheels:
            d["wheels"] = {k: w.to_dict() for k, w in self.wheels.items()}
        if self.rear_compliance:
            d["rear_compliance"] = self.rear_compliance
        if self.gyro_scale != 1.0:
            d["gyro_scale"] = self.gyro_scale
        if self.std:
            d["std"] = self.std
        if self.notes:
            d["notes"] = self.notes
        return d

    @classmethod
    def from_dict(cls, d: dict, source: str = "calibration") -> "Calibration":
        if not isinstance(d, dict):
            raise ValueError(f"{source}: expected a mapping, got {type(d).__name__}")
        missing = [k for k in ("m_per_count", "wheel") if k not in d]
        if missing:
            raise ValueError(f"{source}: missing key(s) {missing}; expected m_per_count and "
                             "wheel: {x, y, yaw} (metres, radians, in the GT frame)")

        def pose(key):
            p = d[key]
            try:
                return tuple(float(p[k]) for k in ("x", "y", "yaw"))
            except (KeyError, TypeError, ValueError) as e:
                raise ValueError(f"{source}: '{key}' must have numeric x, y, yaw ({e})") from None

        try:
            mpc = float(d["m_per_count"])
        except (TypeError, ValueError):
            raise ValueError(f"{source}: m_per_count is not a number: {d['m_per_count']!r}") from None
        wheels = wheels_from_dict(d.get("wheels"), source)
        # with several wheels the top level is OG's wheel, possibly their mean, counting m_0 / (256 N)
        low = 1e-9 / (MEAN_SUBCOUNTS * len(wheels)) if wheels else 1e-9
        if not low < mpc < 1.0:
            raise ValueError(f"{source}: m_per_count = {mpc} is not in metres per count "
                             f"(expected {low:.3g} .. 1; Boreas is ~5.2e-4; ROS-bag wheel angle / speed "
                             "counts are 1e-6 rad or m, so ~1e-7 .. 1e-6 there"
                             + ("; the mean of several wheels 1/(256 N) of that" if wheels else "") + ")")
        try:
            comp = float(d.get("rear_compliance", 0.0))
        except (TypeError, ValueError):
            raise ValueError(f"{source}: rear_compliance is not a number (rad per m/s^2): "
                             f"{d['rear_compliance']!r}") from None
        try:
            gs = float(d.get("gyro_scale", 1.0))
        except (TypeError, ValueError):
            raise ValueError(f"{source}: gyro_scale is not a number: {d['gyro_scale']!r}") from None
        try:
            return cls(mpc, pose("wheel"), pose("radar") if "radar" in d else None,
                       dict(d.get("std", {})), str(d.get("notes", "")), wheels, comp, gs)
        except ValueError as e:
            raise ValueError(f"{source}: {e}") from None

    def save(self, path) -> Path:
        path = Path(path)
        d = self.to_dict()
        if path.suffix.lower() == ".json":
            path.write_text(json.dumps(d, indent=2) + "\n")
        else:
            import yaml
            path.write_text(yaml.safe_dump(d, sort_keys=False))
        return path

    @classmethod
    def load(cls, path) -> "Calibration":
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"calibration file not found: {path}")
        text = path.read_text()
        try:
            if path.suffix.lower() == ".json":
                d = json.loads(text)
            else:
                import yaml
                d = yaml.safe_load(text)
        except Exception as e:  # parse errors of either format
            raise ValueError(f"{path}: cannot parse calibration ({e})") from None
        return cls.from_dict(d, source=str(path))


def wheels_from_dict(d, source: str = "calibration") -> dict:
    """The ``wheels:`` mapping of a calibration file (``name: {m_per_count, x, y, yaw}``; the pose
    keys all or none) -> name -> :class:`WheelCalibration`. ValueError naming the wheel and key."""
    if d is None:
        return {}
    if not isinstance(d, dict):
        raise ValueError(f"{source}: 'wheels' must map wheel names to {{m_per_count, x, y, yaw}}, "
                         f"got {type(d).__name__}")
    out = {}
    for name, w in d.items():
        where = f"{source}: wheels.{name}"
        if not isinstance(w, dict):
            raise ValueError(f"{where}: expected a mapping {{m_per_count, x, y, yaw}}, got {w!r}")
        unknown = sorted(set(w) - {"m_per_count", "x", "y", "yaw"})
        if unknown:
            raise ValueError(f"{where}: unknown key(s) {unknown}; expected m_per_count, x, y, yaw")
        if "m_per_count" not in w:
            raise ValueError(f"{where}: missing m_per_count (metres per count of this wheel)")
        given = [k for k in ("x", "y", "yaw") if k in w]
        if given and len(given) != 3:
            raise ValueError(f"{where}: give all of x, y, yaw (the wheel pose in the GT frame) or none, got {given}")
        try:
            pose = tuple(float(w[k]) for k in ("x", "y", "yaw")) if given else None
            out[str(name)] = WheelCalibration(float(w["m_per_count"]), pose)
        except (TypeError, ValueError) as e:
            raise ValueError(f"{where}: {e}") from None
        if not 1e-9 < out[str(name)].m_per_count < 1.0:
            raise ValueError(f"{where}: m_per_count = {w['m_per_count']} is not in metres per count (expected 1e-9 .. 1)")
    return out


MAX_MEAN_YAW_SPREAD = np.radians(5.0)
MEAN_SUBCOUNTS = 256                    # the mean of N wheels counts in units of m_0 / (256 N)   # wheels averaged into one must roll (nearly) in parallel


def mean_scaled(values: np.ndarray, m_per_count) -> np.ndarray:
    """Mean rolling quantity of several wheels in the unit of the first: ``values`` (n, N) per-wheel
    cumulative counts / angles / speeds, ``m_per_count`` (N,) metres per unit of each; returns (n,)
    ``mean_i(values_i * m_i / m_0)`` (times ``m_0`` = the mean distance). With equal scales the
    factor is exactly 1 and this is the plain mean of the values."""
    k = np.asarray(m_per_count, float)
    return np.mean(np.asarray(values, float) * (k / k[0]), axis=1)


def mean_pose(poses) -> tuple | None:
    """Pose of the mean wheel of wheels at ``poses`` (N, 3) [x, y, yaw] in the GT frame: the mean
    position and the mean yaw (about the first; the wheels must be parallel within
    :data:`MAX_MEAN_YAW_SPREAD`, else ValueError). None if any pose is None."""
    if any(p is None for p in poses):
        return None
    P = np.asarray(poses, float).reshape(-1, 3)
    dyaw = np.angle(np.exp(1j * (P[:, 2] - P[0, 2])))
    if np.abs(dyaw).max() > MAX_MEAN_YAW_SPREAD:
        raise ValueError(f"wheels with yaws {np.degrees(P[:, 2]).round(2).tolist()} deg do not roll in parallel: "
                         "their mean is not a wheel (give OG one of them, or parallel ones)")
    return (float(P[:, 0].mean()), float(P[:, 1].mean()), float(P[0, 2] + dyaw.mean()))


def mean_wheel(encoders, calibs, name: str | None = None) -> tuple[EncoderData, WheelCalibration]:
    """The mean of integer-count wheels on common stamps (OG's wheel of several, see the module
    docstring): counts ``rint(K * mean_scaled(c, m))`` in units of ``m_0 / K``, K = N x
    :data:`MEAN_SUBCOUNTS` whatever the scales (so a calibration of OG's wheel keeps its unit): exact
    for equal scales (MEAN_SUBCOUNTS x the sum of the counts), else rounded by <= m_0 / 2K (not
    accumulating); pose :func:`mean_pose`. Returns
    (EncoderData named ``name`` or ``mean(a,b)``, WheelCalibration)."""
    encoders, calibs = list(encoders), list(calibs)
    n = len(encoders)
    if n == 1:                       # one wheel: OG's wheel is that wheel
        return encoders[0], calibs[0]
    st = encoders[0].stamps
    for e in encoders[1:]:
        if len(e.stamps) != len(st) or not np.array_equal(e.stamps, st):
            raise ValueError(f"wheels {encoders[0].name} and {e.name} have different stamps; the mean wheel needs "
                             "common stamps")
    m = [c.m_per_count for c in calibs]
    q = mean_scaled(np.column_stack([e.counts for e in encoders]), m)
    k = n * MEAN_SUBCOUNTS
    counts = np.rint(q * k).astype(np.int64)
    label = name or "mean(" + ",".join(e.name for e in encoders) + ")"
    enc = EncoderData(st, counts, source=f"mean of wheels {', '.join(e.name for e in encoders)}",
                      unit=f"1/{k} x {encoders[0].unit}", name=label)
    return enc, WheelCalibration(m[0] / k, mean_pose([c.T_gt_wheel for c in calibs]))


@dataclass
class Drive:
    """One recording: sensor streams, optional ground truth, calibration and metadata.

    ``output_stamps`` are the stamps estimators report poses at (Boreas: radar stamps; else GT or
    encoder stamps). ``gt_radar`` is the leaderboard reference when the source has one (Boreas:
    the radar frame's z-up twin in ENU at the radar stamps, from ``radar_poses.csv``).
    ``truth`` holds simulator labels (slip flags, true bias, ...) when known. ``encoders`` /
    ``og_wheels``: the individual wheels of a multi-wheel drive and the ones OG's ``encoder`` is made
    of (module docstring); :attr:`wheels` is the per-wheel view.
    """
    encoder: EncoderData
    imu: ImuData
    calib: Calibration = field(default_factory=Calibration)
    gt: GroundTruth | None = None
    sequence: str = "drive"
    output_stamps: np.ndarray | None = None
    gt_radar: Trajectory | None = None
    truth: dict | None = None
    sources: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)
    encoders: tuple = ()
    og_wheels: tuple = ()

    def __post_init__(self):
        self.encoders = tuple(self.encoders)
        self.og_wheels = tuple([self.og_wheels] if isinstance(self.og_wheels, str) else self.og_wheels)
        names = [e.name for e in self.encoders]
        if not self.encoders:
            if self.og_wheels:
                raise ValueError(f"Drive: og_wheels {self.og_wheels} without individual wheels (encoders)")
            return
        if "" in names or len(set(names)) != len(names):
            raise ValueError(f"Drive: the individual wheels need distinct non-empty names, got {names}")
        missing = [k for k in names if k not in self.calib.wheels]
        if missing:
            raise ValueError(f"Drive: wheel(s) {missing} have no entry in calib.wheels "
                             f"(has {sorted(self.calib.wheels)})")
        bad = [k for k in self.og_wheels if k not in names] or ([] if self.og_wheels else ["(none given)"])
        if bad:
            raise ValueError(f"Drive: og_wheels {bad} are not among the wheels {names}")

    @property
    def wheels(self) -> tuple:
        """Every wheel as a :class:`Wheel`: the individual wheels of a multi-wheel drive, else the one
        OG wheel (named ``encoder.name`` or ``"wheel"``)."""
        if not self.encoders:
            return (Wheel(self.encoder.name or "wheel", self.encoder, self.calib.m_per_count, self.calib.T_gt_wheel),)
        return tuple(Wheel(e.name, e, self.calib.wheels[e.name].m_per_count, self.calib.wheels[e.name].T_gt_wheel)
                     for e in self.encoders)

    @property
    def span_ns(self) -> tuple[int, int]:
        return int(self.encoder.stamps[0]), int(self.encoder.stamps[-1])

    @property
    def duration_s(self) -> float:
        a, b = self.span_ns
        return (b - a) * 1e-9

    def summary(self) -> str:
        lines = [f"sequence {self.sequence}: {self.duration_s:.1f} s",
                 f"  encoder: {len(self.encoder)} samples ({self.encoder.source})",
                 f"  imu:     {len(self.imu)} samples ({self.imu.source})"
                 + (", with accelerometer" if self.imu.accel is not None else "")]
        if self.gt is not None:
            lines.append(f"  ground truth: {len(self.gt.trajectory)} poses, "
                         f"{self.gt.trajectory.path_length():.0f} m ({self.gt.source})")
        c = self.calib
        lines.append(f"  calibration: {c.m_per_count:.8f} m/count, wheel at "
                     f"({c.T_gt_wheel[0]:+.3f}, {c.T_gt_wheel[1]:+.3f}) m, "
                     f"yaw {np.degrees(c.T_gt_wheel[2]):.2f} deg in the GT frame")
        if self.encoders:
            lines.append(f"  wheels: {', '.join(e.name for e in self.encoders)}; OG uses "
                         + (self.og_wheels[0] if len(self.og_wheels) == 1 else f"the mean of {', '.join(self.og_wheels)}"))
        return "\n".join(lines)
