"""Vehicle kinematics: route + side slip -> the motion of every frame on the car.

Planar on flat ground by default; with terrain or suspension (:mod:`.terrain`) the same planar
motion gets an altitude and a body tilt and :func:`tilted_motion` gives the 3-D motion of the GT
frame and the wheel (see "3-D" below).

Frames (all z-up except the radar, see ``boreas_writer``):

* **V** (vehicle): origin at the rear-axle centre, x forward along the car's axis, y left. The
  route moves V's origin along its path with signed speed ``u``; the side-slip angle ``beta`` turns
  the body off the path tangent (heading ``psi = chi + beta``, ``chi`` = course of the rear axle),
  so the body velocity of V is ``u [cos beta, -sin beta]`` and the yaw rate is
  ``omega = kappa(sigma) |u| + d beta/dt``. With ``beta = 0`` the rear axle never moves sideways.
* **W** (encoder wheel, rear left): at ``(0, half_track)`` in V, x along V's x (rolling direction).
* **A** (the GT frame = the Applanix frame, x right, y forward, z up): ``T_V_A = T_V_W T_A_W^-1``
  from the configured wheel pose in the Applanix frame ``T_A_W`` (Boreas-like default
  ``(-0.81, -0.46, pi/2 + 1.7 deg)``: the Applanix axes are mounted 1.7 deg off the car's axis).

For a point ``r`` of V: ``v = v_V + omega x r``; accelerations are the time derivatives of the
world-frame velocities (second-order central differences on the 200 Hz grid), rotated into the
body. Integrals (distance, heading, position) are trapezoids on the same grid.

**3-D** (:func:`tilted_motion`). The horizontal motion stays the planar one above (the route's
``sigma`` is the horizontal distance); V's origin climbs the road, ``z = z(sigma)``, ``dz/dt =
grade |u|``, and the body carries the tilt of :func:`ogfg.sim.terrain.body_tilt`:
``C_enu_V = Rz(psi) Ry(-pitch) Rx(roll)``. Body rates of V (ZYX Euler kinematics):
``w_V = [roll' + psi' sin p, -p' cos r + psi' sin r cos p, p' sin r + psi' cos r cos p]`` with
``psi' = omega`` (so the body-z rate is not the heading rate on slopes or with roll). The GT frame
sits at ``r_A = (x, y, gt_height_m)`` in V with its planar yaw offset: ``C_enu_A = C_enu_V Rz(yaw_VA)``,
``p_A = p_V + C_enu_V r_A``, ``v_A = v_V + w x (C_enu_V r_A)``, ``a_A = dv_A/dt``; its gyro truth is
``Rz(yaw_VA)^T w_V``. The encoder wheel (unsprung) moves on the road surface: its horizontal velocity
is the planar one, its vertical velocity ``g . v_h`` (``g`` the surface gradient), and it rolls at
the component along the road-plane forward axis ``x_road ~ [e_x, s_x]`` -- on a grade ``u sqrt(1 +
grade^2)``, the 3-D path length. Its lateral ground velocity is the component along
``y_road = n x x_road`` (``n`` the road normal).

Rotations: :func:`rot_x`, :func:`rot_y`, :func:`rot_z` are active (N, 3, 3) rotations (they rotate
vectors counter-clockwise about the axis); ``C_a_b`` maps coordinates in frame b to frame a.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from factors import se2

from ..drive import BOREAS_T_APPLANIX_WHEEL

DEFAULT_WHEEL_YAW_OFFSET_DEG = 1.7
DEFAULT_T_APPLANIX_WHEEL = (BOREAS_T_APPLANIX_WHEEL[0], BOREAS_T_APPLANIX_WHEEL[1],
                            BOREAS_T_APPLANIX_WHEEL[2] + np.radians(DEFAULT_WHEEL_YAW_OFFSET_DEG))


def cumtrapz(y, dt):
    """Cumulative trapezoid of samples ``y`` (first axis) with step ``dt``; starts at 0."""
    y = np.asarray(y, float)
    inc = 0.5 * (y[1:] + y[:-1]) * dt
    return np.concatenate([np.zeros((1,) + y.shape[1:]), np.cumsum(inc, axis=0)])


@dataclass
class VehicleParams:
    """Geometry of the simulated car. ``T_gt_wheel``: planar pose of the encoder wheel frame in the
    Applanix (GT) frame [m, m, rad]; ``half_track_m``: lateral distance of the wheel from the
    rear-axle centre (the point that follows the route); ``gt_height_m``: height of the GT origin
    above the rear-axle centre (matters only with tilt; the Boreas Applanix sits ~1.6 m above the
    wheel); ``rear_compliance``: rear-axle slip angle per m/s^2 of lateral acceleration [rad per
    m/s^2] (tyre cornering compliance: the rear axle drifts outward in every turn, beta = compliance
    * u * kappa |u|; 0 = rigid tyres). In the estimators' convention (``Calibration.rear_compliance``,
    lateral wheel velocity ``C u^2 omega``, left positive) this is ``C = -rear_compliance``, which the
    simulator's true calibration carries (``SimResult.truth.calib``, the written ``ogfg_calib.yaml``).

    Rear-axle cornering compliance of a passenger car is ~ W_r / C_alpha_r = 3-6 deg per g (tyre
    cornering coefficient 0.15-0.3 per deg of slip angle: 0.3-0.6 deg per m/s^2)."""
    T_gt_wheel: tuple = DEFAULT_T_APPLANIX_WHEEL
    half_track_m: float = 0.80
    gt_height_m: float = 0.0
    rear_compliance: float = 0.0

    @property
    def T_V_W(self):
        return np.array([0.0, self.half_track_m, 0.0])

    @property
    def T_V_A(self):
        return se2.compose(self.T_V_W, se2.inverse(np.asarray(self.T_gt_wheel, float)))


def rot_z(a):
    a = np.asarray(a, float)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1], R[..., 2, 2] = c, -s, s, c, 1.0
    return R


def rot_y(a):
    a = np.asarray(a, float)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 2], R[..., 2, 0], R[..., 2, 2], R[..., 1, 1] = c, s, -s, c, 1.0
    return R


def rot_x(a):
    a = np.asarray(a, float)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    R[..., 1, 1], R[..., 1, 2], R[..., 2, 1], R[..., 2, 2], R[..., 0, 0] = c, -s, s, c, 1.0
    return R


def rpy_matrix(rpy):
    """3x3 ``Rz(yaw) Ry(pitch) Rx(roll)`` of a (roll, pitch, yaw) triple [rad] (a mounting rotation)."""
    r, p, y = (float(v) for v in rpy)
    return rot_z(y) @ rot_y(p) @ rot_x(r)


def gt_rotation(yaw, pitch=None, roll=None, yaw_off: float = 0.0):
    """``C_enu_A`` (N, 3, 3) of the GT frame from its yaw (the planar yaw, = psi + yaw_off) and the
    vehicle's tilt: ``Rz(yaw)`` on flat ground, else ``Rz(psi) Ry(-pitch) Rx(roll) Rz(yaw_off)``."""
    if pitch is None:
        return rot_z(yaw)
    C_VA = rot_z(yaw_off)
    tilt_A = np.swapaxes(C_VA, -1, -2) @ rot_y(-np.asarray(pitch)) @ rot_x(roll) @ C_VA
    return rot_z(yaw) @ tilt_A


@dataclass
class PathState:
    """Slip-free state of the rear-axle centre on the route's time grid (local frame: origin at
    the start point, ENU axes). ``chi`` is the course / slip-free heading (unwrapped)."""
    t: np.ndarray
    u: np.ndarray
    sigma: np.ndarray
    kappa: np.ndarray
    omega_path: np.ndarray
    chi: np.ndarray
    xy: np.ndarray


def path_state(route) -> PathState:
    dt = route.dt
    a = np.abs(route.u)
    sigma = cumtrapz(a, dt)
    kappa = np.interp(sigma, route.sigma_grid, route.kappa)
    w = kappa * a
    chi = route.heading0 + cumtrapz(w, dt)
    vw = route.u[:, None] * np.column_stack([np.cos(chi), np.sin(chi)])
    return PathState(route.t, route.u, sigma, kappa, w, chi, cumtrapz(vw, dt))


@dataclass
class RigidPoint:
    """A frame rigidly attached to V: world pose (local ENU), world and body velocity, body accel."""
    xy: np.ndarray          # (N, 2) m
    yaw: np.ndarray         # (N,) rad, unwrapped
    v_world: np.ndarray     # (N, 2) m/s
    v_body: np.ndarray      # (N, 2) m/s, in the frame itself
    a_body: np.ndarray      # (N, 2) m/s^2, kinematic acceleration in the frame itself


@dataclass
class Motion:
    """The true motion: V's heading / rates, the GT frame, the wheel's ground velocity."""
    t: np.ndarray
    psi: np.ndarray          # V heading (unwrapped)
    omega: np.ndarray        # yaw rate, rad/s (the same for every frame on the car)
    beta: np.ndarray         # side-slip angle of the rear axle actually realised (psi - chi)
    v_V: np.ndarray          # (N, 2) body velocity of V
    gt: RigidPoint           # the Applanix / GT frame
    wheel_ground: np.ndarray  # (N, 2) ground velocity of the wheel contact point in the wheel frame
    xy_V: np.ndarray


@dataclass
class Frame3D:
    """The GT frame's full motion on the time grid (flat drives: the planar motion embedded).
    ``xyz``: local ENU x, y (route start = 0) and absolute altitude [m]; ``yaw``: planar yaw
    (unwrapped, = psi + yaw_off); ``pitch`` / ``roll``: the vehicle's tilt (None: flat) and their
    rates; ``C``: C_enu_A (:func:`gt_rotation`); ``v_world`` ENU m/s; ``w_body`` body rates about
    the frame's own axes rad/s; ``a_body`` kinematic acceleration in the frame's axes m/s^2
    (gravity not included)."""
    xyz: np.ndarray
    yaw: np.ndarray
    pitch: np.ndarray | None
    roll: np.ndarray | None
    pitch_rate: np.ndarray | None
    roll_rate: np.ndarray | None
    yaw_off: float
    C: np.ndarray
    v_world: np.ndarray
    w_body: np.ndarray
    a_body: np.ndarray

    @property
    def flat(self) -> bool:
        return self.pitch is None


def flat_frame(motion: Motion, altitude: float, yaw_off: float) -> Frame3D:
    """The planar GT motion as a :class:`Frame3D` (z = altitude, no tilt; the planar arrays exactly)."""
    g = motion.gt
    n = len(g.yaw)
    z = np.zeros(n)
    return Frame3D(np.column_stack([g.xy, np.full(n, float(altitude))]), g.yaw, None, None, None, None,
                   float(yaw_off), gt_rotation(g.yaw), np.column_stack([g.v_world, z]),
                   np.column_stack([z, z, motion.omega]), np.column_stack([g.a_body, z]))


def tilted_motion(ps: PathState, mo: Motion, vehicle: VehicleParams, tilt) -> tuple[Frame3D, np.ndarray]:
    """3-D motion of the GT frame and the wheel's ground velocity (module docstring, "3-D").
    ``tilt``: :class:`ogfg.sim.terrain.Tilt`. Returns (GT frame, wheel ground velocity (N, 2)
    along the wheel's rolling axis and across it, m/s)."""
    dt = float(ps.t[1] - ps.t[0])
    psi, w = mo.psi, mo.omega
    p, r, dp, dr = tilt.pitch, tilt.roll, tilt.pitch_rate, tilt.roll_rate
    sp, cp, sr, cr = np.sin(p), np.cos(p), np.sin(r), np.cos(r)
    w_V = np.column_stack([dr + w * sp, -dp * cr + w * sr * cp, dp * sr + w * cr * cp])
    C_V = rot_z(psi) @ rot_y(-p) @ rot_x(r)
    T_V_A = vehicle.T_V_A
    r_A = np.array([T_V_A[0], T_V_A[1], vehicle.gt_height_m])
    lever = C_V @ r_A
    w_world = np.einsum("nij,nj->ni", C_V, w_V)
    v_V = np.column_stack([ps.u * np.cos(ps.chi), ps.u * np.sin(ps.chi), tilt.grade * np.abs(ps.u)])
    v_A = v_V + np.cross(w_world, lever)
    xyz = np.column_stack([ps.xy, tilt.altitude]) + lever
    yaw_A = psi + float(T_V_A[2])
    C_A = gt_rotation(yaw_A, p, r, float(T_V_A[2]))
    a_body = np.einsum("nji,nj->ni", C_A, np.gradient(v_A, dt, axis=0))
    w_A = w_V @ rot_z(float(T_V_A[2]))                 # Rz(yaw_VA)^T w_V, row-wise
    gt = Frame3D(xyz, yaw_A, p, r, dp, dr, float(T_V_A[2]), C_A, v_A, w_A, a_body)
    return gt, road_wheel_velocity(psi, mo.wheel_ground, tilt)


def road_wheel_velocity(psi, wheel_ground, tilt) -> np.ndarray:
    """A wheel (aligned with V) on the road surface: its planar ground velocity ``wheel_ground``
    (N, 2) in its frame -> (N, 2) along its road-plane rolling axis and across it (module
    docstring, "3-D"; the gradient of :class:`ogfg.sim.terrain.Tilt` at V's path)."""
    v_h = se2.rotate(psi, wheel_ground)
    g = tilt.gradient
    ex = np.column_stack([np.cos(psi), np.sin(psi)])
    sx = np.sum(g * ex, axis=1)
    v3 = np.column_stack([v_h, np.sum(g * v_h, axis=1)])
    x_road = np.column_stack([ex, sx]) / np.sqrt(1 + sx * sx)[:, None]
    nrm = np.column_stack([-g, np.ones(len(g))]) / np.sqrt(1 + np.sum(g * g, axis=1))[:, None]
    y_road = np.cross(nrm, x_road)
    return np.column_stack([np.sum(v3 * x_road, axis=1), np.sum(v3 * y_road, axis=1)])


# --------------------------------------------------------------------------------------------
# several encoder wheels
WHEEL_LAYOUTS = ("rear_axle", "diff_drive", "skid_steer")
SKID_TRACK_SCALE = 1.5     # effective / geometric track of a skid-steer on hard ground (Mandow et al. 2007: 1.5-2)


@dataclass
class WheelSetParams:
    """Several encoder wheels (``SimConfig.wheels``; None = the one rear-left encoder of a car).

    Layouts (wheel positions in V, all aligned with V's x axis; V's origin is the point the route
    moves, so the route is the path of the axle centre / the robot's centre):

    * ``rear_axle``: a car's ``rear_left`` (0, +B/2) and ``rear_right`` (0, -B/2) -- the rear-left is
      the one-wheel car's encoder wheel when B = 2 ``half_track_m``;
    * ``diff_drive``: ``left`` (0, +B/2), ``right`` (0, -B/2) of a differential-drive robot;
    * ``skid_steer``: ``front_left`` (+L/2, +B/2), ``rear_left`` (-L/2, +B/2), ``front_right``,
      ``rear_right`` of a four-wheel skid-steer robot (the wheels of a side are geared together).

    Kinematics (``B`` = ``track_m``, ``L`` = ``wheelbase_m``, ``chi`` = ``track_scale``): body
    velocity ``v`` of V and yaw rate ``w`` from the route; a wheel at ``(x_i, y_i)`` moves over the
    ground at ``(v_x - w y_i, v_y + w x_i)`` in its frame and rolls at ``v_x - w chi y_i``. For a
    differential drive or a car's rear axle ``chi = 1`` (rolling = ground speed, no sliding); a
    skid-steer turns about instantaneous centres of rotation at ``y = +-chi B / 2`` (the ICR model of
    Martinez et al. 2005 / Mandow et al. 2007: the effective track ``chi B`` is larger than the
    geometric one, ``w = (v_R - v_L) / (chi B)``), so in a turn its wheels slip longitudinally by
    ``-w (chi - 1) y_i`` and slide sideways at ``w x_i``.

    ``og_wheel``: what ``Drive.encoder`` is: ``"mean"`` (all wheels' mean, the axle / robot centre),
    a wheel name, or a list of names (their mean). ``slip``: single-wheel slip added to the
    scenario's (:func:`ogfg.sim.scenarios.wheel_slip`): ``"ice"`` (one wheel loses grip: longitudinal
    slip of that wheel only) and / or ``"inner_spin"`` (the inner rear wheel spins in a turn).
    Wheel 0 of the layout takes the one-wheel encoder's random draws (scale, start count, phase):
    the rear-left of a ``rear_axle`` drive counts exactly what the one-wheel drive's encoder counts
    unless single-wheel slip touches it.
    """
    layout: str = "rear_axle"
    track_m: float | None = None          # B; None: 2 x VehicleParams.half_track_m
    wheelbase_m: float | None = None      # L (skid_steer); None: = the track
    track_scale: float | None = None      # chi; None: 1 (rear_axle, diff_drive), SKID_TRACK_SCALE (skid_steer)
    og_wheel: str | tuple = "mean"
    slip: tuple = ()                      # ("ice", "inner_spin")

    def __post_init__(self):
        if self.layout not in WHEEL_LAYOUTS:
            raise ValueError(f"wheel layout must be one of {WHEEL_LAYOUTS}, got {self.layout!r}")
        if isinstance(self.slip, str):
            self.slip = (self.slip,) if self.slip else ()
        bad = [k for k in self.slip if k not in ("ice", "inner_spin")]
        if bad:
            raise ValueError(f"single-wheel slip must be among ('ice', 'inner_spin'), got {bad}")

    def chi(self) -> float:
        if self.track_scale is not None:
            return float(self.track_scale)
        return SKID_TRACK_SCALE if self.layout == "skid_steer" else 1.0

    def geometry(self, vehicle: VehicleParams) -> list[tuple[str, float, float]]:
        """[(name, x, y)] of the wheels in V [m]."""
        b = 0.5 * (2 * vehicle.half_track_m if self.track_m is None else float(self.track_m))
        if self.layout == "rear_axle":
            return [("rear_left", 0.0, b), ("rear_right", 0.0, -b)]
        if self.layout == "diff_drive":
            return [("left", 0.0, b), ("right", 0.0, -b)]
        h = 0.5 * (2 * b if self.wheelbase_m is None else float(self.wheelbase_m))
        return [("front_left", h, b), ("rear_left", -h, b), ("front_right", h, -b), ("rear_right", -h, -b)]

    def og_names(self, names) -> tuple:
        og = self.og_wheel
        sel = tuple(names) if og == "mean" else (og,) if isinstance(og, str) else tuple(og)
        bad = [k for k in sel if k not in names]
        if bad or not sel:
            raise ValueError(f"og_wheel {og!r}: not among the wheels {list(names)}")
        return sel

    def poses_in_gt(self, vehicle: VehicleParams) -> dict:
        """name -> planar pose [x, y, yaw] of each wheel in the GT (Applanix) frame."""
        T_A_V = se2.inverse(vehicle.T_V_A)
        return {n: tuple(float(v) for v in se2.compose(T_A_V, np.array([x, y, 0.0])))
                for n, x, y in self.geometry(vehicle)}


def wheel_motion(mo: Motion, geometry, chi: float, ps: PathState | None = None, tilt=None):
    """Per wheel of ``geometry`` [(name, x, y)]: (ground velocity (N, 2) along / across its rolling
    axis, nominal rolling speed (N,)) with the ICR model of :class:`WheelSetParams`; with ``tilt``
    the ground velocity is on the road surface (:func:`road_wheel_velocity`) and the rolling speed
    is scaled like it."""
    out = {}
    v, w = mo.v_V, mo.omega
    for name, x, y in geometry:                 # loop over wheels (2 or 4)
        ground = np.column_stack([v[:, 0] - w * y, v[:, 1] + w * x])
        roll = v[:, 0] - w * chi * y
        if tilt is not None:
            g3 = road_wheel_velocity(mo.psi, ground, tilt)
            scale = np.divide(g3[:, 0], ground[:, 0], out=np.ones(len(w)), where=np.abs(ground[:, 0]) > 1e-9)
            ground, roll = g3, roll * scale
        out[name] = (ground, roll)
    return out


def rigid_point(ps: PathState, psi, omega, v_V, T_V_P, dt) -> RigidPoint:
    r = np.asarray(T_V_P[:2], float)
    yaw_off = float(T_V_P[2])
    vP_V = np.column_stack([v_V[:, 0] - omega * r[1], v_V[:, 1] + omega * r[0]])
    v_world = se2.rotate(psi, vP_V)
    xy = ps.xy + se2.rotate(psi, np.broadcast_to(r, (len(psi), 2)))
    yaw = psi + yaw_off
    a_world = np.gradient(v_world, dt, axis=0)
    return RigidPoint(xy, yaw, v_world, se2.rotate(-yaw, v_world), se2.rotate(-yaw, a_world))


def kinematics(ps: PathState, vehicle: VehicleParams, beta_dot) -> Motion:
    """Motion with side-slip rate ``beta_dot`` (rad/s, on the time grid; zero = no side slip)."""
    dt = float(ps.t[1] - ps.t[0])
    omega = ps.omega_path + beta_dot
    psi = ps.chi[0] + cumtrapz(omega, dt)
    beta = psi - ps.chi
    v_V = ps.u[:, None] * np.column_stack([np.cos(beta), -np.sin(beta)])
    gt = rigid_point(ps, psi, omega, v_V, vehicle.T_V_A, dt)
    h = vehicle.half_track_m
    wheel = np.column_stack([v_V[:, 0] - omega * h, v_V[:, 1]])   # W is aligned with V
    return Motion(ps.t, psi, omega, beta, v_V, gt, wheel, ps.xy)
