"""Boreas ``applanix/*_poses.csv`` and ``gps_post_process.csv`` -> planar ground truth.

Conventions (pyboreas ``yawPitchRollToRot``; verified on boreas-2021-09-02-11-42 in the tests):

* ``C_enu_sensor = roll(r) @ pitch(p) @ yaw(heading)`` with the devkit's *passive* elementary
  matrices, e.g. ``yaw(h) = [[cos h, sin h, 0], [-sin h, cos h, 0], [0, 0, 1]]``; the sensor's
  position in ENU is ``(easting, northing, altitude)``.
* Planar pose of a frame: if its z axis points up, ``(x, y, yaw of its x axis)``; if it points down
  (the radar frame, roll ~ pi) we use its **z-up twin** (same origin, x kept, y and z flipped),
  whose yaw equals ``heading``. For the z-up Applanix frame the yaw of its x axis is ``-heading``.
* Body velocity ``v_sensor = C_enu_sensor^T [vel_east, vel_north, vel_up]``; the planar part is
  rotated into the z-up twin the same way. ``angvel_z`` is about the sensor's own z axis, so the
  counter-clockwise planar yaw rate is ``+angvel_z`` for a z-up sensor and ``-angvel_z`` for a
  z-down one. All three ``angvel_x, angvel_y, angvel_z`` are body rates about the sensor's own
  axes (checked on boreas-2021-09-02-11-42: they correlate +0.6 at 10 Hz (+1.000 for z) with the
  rates of consecutive rotations ``log(C_k^T C_k+1) / dt``, and ~0 with those of other Euler
  conventions); :meth:`PoseFile.twin_body_rates` gives them about the z-up twin's axes.
* Stamps: integer microseconds in most sequences, nanoseconds in some (detected from the
  magnitude), decimal seconds in ``gps_post_process.csv``.
* Another frame rigidly attached to a pose file's sensor (e.g. the Applanix frame from
  ``lidar_poses.csv``): :meth:`PoseFile.transformed` with ``T_sensor_new``:
  ``C_enu_new = C_enu_sensor C_sensor_new``, ``p_new = p_sensor + C_enu_sensor t_sensor_new``,
  ``v_new = v_sensor + w_enu x (C_enu_sensor t_sensor_new)`` (ENU), body rates
  ``w_new = C_sensor_new^T w_sensor``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..trajectory import Trajectory
from .csvtable import InputError, read_table

POSE_COLUMNS = ["easting", "northing", "altitude", "vel_east", "vel_north", "vel_up",
                "roll", "pitch", "heading", "angvel_z", "angvel_y", "angvel_x"]

# applanix/gps_post_process.csv (200 Hz, the Applanix frame itself): the pose columns plus these
GPS_EXTRA_COLUMNS = ["accelz", "accely", "accelx", "latitude", "longitude"]

F_FLIP = np.diag([1.0, -1.0, -1.0])   # z-down frame <-> its z-up twin (rotation by pi about x)


def _passive(axis: int, a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R[..., axis, axis] = 1.0
    R[..., i, i] = c
    R[..., j, j] = c
    R[..., i, j] = s
    R[..., j, i] = -s
    return R


def rot_enu_sensor(roll, pitch, heading) -> np.ndarray:
    """``(N, 3, 3)`` rotations C_enu_sensor exactly as pyboreas builds them."""
    roll, pitch, heading = (np.asarray(v, float) for v in (roll, pitch, heading))
    return _passive(0, roll) @ _passive(1, pitch) @ _passive(2, heading)


def planar_from_rotations(C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Yaw of the z-up twin of each frame, and a bool array telling which frames were z-down."""
    down = C[:, 2, 2] < 0
    Cu = np.where(down[:, None, None], C @ F_FLIP, C)
    return np.arctan2(Cu[:, 1, 0], Cu[:, 0, 0]), down


class PoseFile:
    """A parsed pose table: stamps, full 3-D rotations and ENU positions (absolute).

    ``C`` (N, 3, 3) C_enu_sensor; ``position`` (N, 3) ENU m; ``velocity_enu`` (N, 3) m/s;
    ``angvel`` (N, 3) body rates [x, y, z] rad/s about the sensor's own axes; ``rows`` the file
    line of each pose (for error messages). ``table`` is the parsed CSV (None for derived frames).
    """

    def __init__(self, path, stamp_unit="auto"):
        self.path = Path(path)
        t = read_table(self.path, POSE_COLUMNS, stamp_unit=stamp_unit)
        self.table = t
        self.stamps = t.stamps
        self.rows = t.rows
        self.position = np.column_stack([t["easting"], t["northing"], t["altitude"]])
        self.velocity_enu = np.column_stack([t["vel_east"], t["vel_north"], t["vel_up"]])
        self.C = rot_enu_sensor(t["roll"], t["pitch"], t["heading"])
        self.angvel = np.column_stack([t["angvel_x"], t["angvel_y"], t["angvel_z"]])
        self.derived_from = None

    @property
    def angvel_z(self) -> np.ndarray:
        return self.angvel[:, 2]

    @classmethod
    def from_arrays(cls, path, stamps, rows, C, position, velocity_enu, angvel, derived_from=None):
        """A pose set built in memory (``path`` is only a label for messages)."""
        self = cls.__new__(cls)
        self.path = Path(path)
        self.table = None
        self.stamps = np.asarray(stamps, np.int64)
        self.rows = np.asarray(rows)
        self.C, self.position = np.asarray(C, float), np.asarray(position, float)
        self.velocity_enu, self.angvel = np.asarray(velocity_enu, float), np.asarray(angvel, float)
        self.derived_from = derived_from
        return self

    def transformed(self, T_sensor_new: np.ndarray, label: str = "") -> "PoseFile":
        """Poses of a frame rigidly attached to this sensor, ``T_sensor_new`` 4x4 (pose of the new
        frame in the sensor frame). Velocities include the lever-arm term (module docstring)."""
        T = np.asarray(T_sensor_new, float)
        C_sn, t_sn = T[:3, :3], T[:3, 3]
        lever_enu = self.C @ t_sn                                   # (N, 3): C_enu_sensor t
        w_enu = np.einsum("nij,nj->ni", self.C, self.angvel)
        return PoseFile.from_arrays(
            label or f"{self.path} (derived)", self.stamps, self.rows, self.C @ C_sn,
            self.position + lever_enu, self.velocity_enu + np.cross(w_enu, lever_enu),
            self.angvel @ C_sn, derived_from=str(self.path))

    def __len__(self):
        return len(self.stamps)

    def twin_body_rates(self) -> np.ndarray:
        """(N, 3) body rates [rad/s] about the axes of the frame's z-up twin: ``angvel`` for a z-up
        frame, ``F angvel`` (x kept, y and z negated) for a z-down one (z is ``planar``'s yaw rate)."""
        down = self.C[:, 2, 2] < 0
        return self.angvel * np.where(down[:, None], [1.0, -1.0, -1.0], 1.0)

    def planar(self, origin=None, frame="sensor", devkit: bool = False) -> tuple[Trajectory, np.ndarray, np.ndarray]:
        """(trajectory in a local ENU plane, planar body velocity (N, 2), CCW yaw rate (N,)).

        ``origin``: ENU (easting, northing) subtracted from the positions (default: first row,
        rounded to the metre); recorded in ``trajectory.meta['enu_origin']``.
        ``devkit``: take the yaw from the rotation with roll and pitch snapped to multiples of pi,
        as the leaderboard's ground truth does (the yaw is then exactly +-heading); by default it
        is the yaw of the frame's projected x axis from the full 3-D rotation (differs by up to
        ~3 mrad on hills).
        """
        if origin is None:
            origin = np.round(self.position[0, :2])
        C = self.C
        if devkit:
            if self.table is None:
                raise ValueError(f"{self.path}: devkit yaw needs a pose file read from disk")
            t = self.table
            C = rot_enu_sensor(np.round(t["roll"] / np.pi) * np.pi, np.round(t["pitch"] / np.pi) * np.pi,
                               t["heading"])
        yaw, down = planar_from_rotations(C)
        if down.any() and not down.all():
            i = int(np.argmax(down != down[0]))
            raise InputError(f"{self.path}: row {self.rows[i]}: the sensor's z axis flips between up "
                             "and down within the file (roll/pitch near +-90 deg?)")
        xy = self.position[:, :2] - np.asarray(origin, float)
        v_s = np.einsum("nji,nj->ni", self.C, self.velocity_enu)       # C^T v
        sgn = np.where(down, -1.0, 1.0)
        v_twin = v_s * np.column_stack([np.ones(len(sgn)), sgn, sgn])     # F v for z-down frames
        yaw_rate = np.where(down, -self.angvel[:, 2], self.angvel[:, 2])
        traj = Trajectory(self.stamps, np.column_stack([xy, yaw]), frame=frame, world="enu",
                          meta={"enu_origin": tuple(float(v) for v in origin), "source": str(self.path),
                                "z_down": bool(down.all())})
        return traj, v_twin[:, :2], yaw_rate

    def matrices_devkit(self, dim=2) -> np.ndarray:
        """``(N, 4, 4)`` T_sensor_enu as pyboreas' ``read_traj_file_gt`` builds them for ``dim``
        (dim 2: z = 0, roll and pitch snapped to multiples of pi)."""
        t = self.table
        if t is None:
            raise ValueError(f"{self.path}: matrices_devkit needs a pose file read from disk")
        if dim == 2:
            C = rot_enu_sensor(np.round(t["roll"] / np.pi) * np.pi, np.round(t["pitch"] / np.pi) * np.pi,
                               t["heading"])
            p = np.column_stack([t["easting"], t["northing"], np.zeros(len(self))])
        else:
            C, p = self.C, self.position
        T = np.zeros((len(self), 4, 4))
        T[:, :3, :3] = np.swapaxes(C, 1, 2)
        T[:, :3, 3] = -np.einsum("nji,nj->ni", C, p)
        T[:, 3, 3] = 1.0
        return T


def read_calib_matrix(path) -> np.ndarray:
    """A 4x4 ``calib/T_a_b.txt`` (pose of frame b in frame a: maps points from b to a)."""
    path = Path(path)
    try:
        M = np.loadtxt(path)
    except (OSError, ValueError) as e:
        raise InputError(f"{path}: cannot read a 4x4 matrix ({e})") from None
    if M.shape != (4, 4):
        raise InputError(f"{path}: expected a 4x4 matrix, got shape {M.shape}")
    if not np.all(np.isfinite(M)):
        raise InputError(f"{path}: matrix has NaN/inf entries")
    R = M[:3, :3]
    if np.abs(R @ R.T - np.eye(3)).max() > 1e-3 or abs(np.linalg.det(R) - 1) > 1e-3:
        raise InputError(f"{path}: rotation block is not orthonormal (|R R^T - I| = "
                         f"{np.abs(R @ R.T - np.eye(3)).max():.2e})")
    return M


def planar_extrinsic(T_a_b: np.ndarray) -> tuple[float, float, float]:
    """Planar pose [x, y, yaw] of frame b's z-up twin in the z-up frame a, from a 4x4 T_a_b."""
    C = T_a_b[:3, :3]
    if C[2, 2] < 0:
        C = C @ F_FLIP
    return float(T_a_b[0, 3]), float(T_a_b[1, 3]), float(np.arctan2(C[1, 0], C[0, 0]))


def inverse_se3(T: np.ndarray) -> np.ndarray:
    """Inverse of a 4x4 rigid transform."""
    T = np.asarray(T, float)
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def matrix_from_planar(pose, z_down: bool = False) -> np.ndarray:
    """4x4 T_a_b from the planar pose [x, y, yaw] of frame b's z-up twin in the z-up frame a
    (z offset 0, no tilt); ``z_down`` rebuilds a z-down frame b (like the radar) from its twin.
    The inverse of :func:`planar_extrinsic` up to z, roll and pitch."""
    x, y, yaw = (float(v) for v in pose)
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    if z_down:
        T[:3, :3] = T[:3, :3] @ F_FLIP
    T[0, 3], T[1, 3] = x, y
    return T
