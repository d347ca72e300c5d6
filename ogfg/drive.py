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
* Encoder counts are cumulative and already unwrapped (no roll-over), int64;
  ``m_per_count`` converts them to metres travelled by the wheel (forward positive). Readers of
  other wheel measurements (wheel angle, wheel speed, odometry twist) express them as counts of a
  fine fixed-point unit (``EncoderData.unit``, e.g. 1e-6 rad) with ``m_per_count`` to match.
* Gyro: rad/s, accelerometer: m/s^2 specific force with gravity removed (as Boreas ``imu.csv``),
  both in the IMU frame, which is z-up and aligned with the GT frame (Boreas: the Applanix frame).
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
    """
    stamps: np.ndarray
    counts: np.ndarray
    source: str = ""
    unit: str = "tick"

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


@dataclass
class Calibration:
    """Wheel scale and extrinsics (see the module docstring for frames)."""
    m_per_count: float = BOREAS_M_PER_COUNT
    T_gt_wheel: tuple = BOREAS_T_APPLANIX_WHEEL
    T_gt_radar: tuple | None = None
    std: dict = field(default_factory=dict)
    notes: str = ""

    def __post_init__(self):
        self.m_per_count = float(self.m_per_count)
        if not np.isfinite(self.m_per_count) or self.m_per_count <= 0:
            raise ValueError(f"Calibration: m_per_count must be positive, got {self.m_per_count}")
        self.T_gt_wheel = tuple(float(v) for v in self.T_gt_wheel)
        if self.T_gt_radar is not None:
            self.T_gt_radar = tuple(float(v) for v in self.T_gt_radar)

    # -- files ------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        d = {"m_per_count": self.m_per_count,
             "wheel": dict(zip(("x", "y", "yaw"), self.T_gt_wheel))}
        if self.T_gt_radar is not None:
            d["radar"] = dict(zip(("x", "y", "yaw"), self.T_gt_radar))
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
        if not 1e-9 < mpc < 1.0:
            raise ValueError(f"{source}: m_per_count = {mpc} is not in metres per count "
                             "(expected 1e-9 .. 1; Boreas is ~5.2e-4; ROS-bag wheel angle / speed "
                             "counts are 1e-6 rad or m, so ~1e-7 .. 1e-6 there)")
        return cls(mpc, pose("wheel"), pose("radar") if "radar" in d else None,
                   dict(d.get("std", {})), str(d.get("notes", "")))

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


@dataclass
class Drive:
    """One recording: sensor streams, optional ground truth, calibration and metadata.

    ``output_stamps`` are the stamps estimators report poses at (Boreas: radar stamps; else GT or
    encoder stamps). ``gt_radar`` is the leaderboard reference when the source has one (Boreas:
    the radar frame's z-up twin in ENU at the radar stamps, from ``radar_poses.csv``).
    ``truth`` holds simulator labels (slip flags, true bias, ...) when known.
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
        return "\n".join(lines)
