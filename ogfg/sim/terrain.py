"""Terrain and body tilt: road altitude along the path, cross slope, suspension pitch and roll.

Off by default (``SimConfig.terrain = None`` and ``SimConfig.suspension = None``: a flat world and
the planar formulas of :mod:`.vehicle`, bit for bit). Either one on makes the drive 3-D
(:func:`ogfg.sim.vehicle.tilted_motion`): GT attitude, 3-axis gyro, 3-D specific force, the wheel
rolling the 3-D path.

**Road** (:class:`TerrainParams`): the altitude ``z(sigma)`` of the rear-axle centre along its path
(``sigma`` = the route's horizontal travelled distance), so the route's horizontal path and timing
are unchanged and the car climbs ``grade = dz/dsigma`` (rise per horizontal metre):

* procedural routes (suburbs, campus): a random grade profile (white noise on a 1 m grid,
  Gaussian-smoothed with sigma = ``hill_length_m / 4``, scaled so that the steepest grade of the
  driven part is exactly ``max_grade``), integrated to altitude; from its own RNG stream;
* ``boreas:`` routes (``source='auto'``): the real altitude of the pose file along the replayed
  path (``Route.z_profile``), Gaussian-smoothed over ``replay_smooth_m`` (GNSS/INS altitude noise
  removed, the grades kept). On boreas-2021-09-02-11-42 (lidar poses, 10 m smoothing): altitude
  148-159 m, grades up to 3.9 % (99th percentile 3.6 %, RMS 1.5 %), and the 3-D path is 0.013 %
  longer than the horizontal one (1.0 m in 7.96 km);
* cross slope ``camber`` (rise per metre to the left of the car: + = the road falls to the right,
  as on the right lane of a crowned road; road design uses 1.5-2.5 % for drainage).

**Body attitude** of the vehicle frame V (x forward, y left, z up), ZYX Euler angles:
``C_enu_V = Rz(psi) Ry(-pitch) Rx(roll)``, ``pitch`` nose-up positive, ``roll`` left-side-up
positive. ``pitch = road pitch + suspension pitch``, ``roll = road roll + suspension roll``:

* road: with ``g`` the horizontal gradient of the road surface at V (world, 2-vector: grade along
  the direction of travel, camber across) and ``s_x = g . e_x``, ``s_y = g . e_y`` its components
  along the body's horizontal axes: road pitch ``atan(s_x)``, road roll
  ``atan(s_y / sqrt(1 + s_x^2))`` (exact: the body x and y axes then lie in the road plane);
* suspension (:class:`SuspensionParams`): a second-order low-pass ``w^2 / (s^2 + 2 zeta w s + w^2)``
  (bilinear discretisation, started in steady state) of the specific force along the road-level
  body axes times a gain: ``f_x = a_x + g0 sin(road pitch)`` (braking dives the nose, accelerating
  or standing uphill squats it), ``f_y = a_y + g0 cos(road pitch) sin(road roll)`` (a left turn
  leans the body right = left side up; on a cross slope it leans downhill); ``a`` the horizontal
  kinematic acceleration of V in its own axes.

Suspension defaults: textbook passenger-car ranges (e.g. T. Gillespie, *Fundamentals of Vehicle
Dynamics*, SAE 1992: roll gradient 3-7 deg/g, body ride / pitch frequencies 1-1.5 Hz, damping ratio
0.2-0.4): roll 0.4 deg per m/s^2 (~4 deg/g) at 1.5 Hz, pitch 0.3 deg per m/s^2 (~3 deg/g of dive
under braking) at 1.2 Hz, damping 0.4. (The real Boreas pose files' roll / pitch could not serve as
a source: with the pyboreas rotation they do not follow the road grade, see the simulator notes in
DEVELOPERS.md.)
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.signal import bilinear, lfilter, lfilter_zi

from factors import se2

from .sensors import G0

PROFILE_STEP_M = 1.0         # procedural grade profile grid


@dataclass
class TerrainParams:
    """Road altitude profile and cross slope (module docstring). Grades and camber are fractions
    (rise per metre); lengths in m."""
    max_grade: float = 0.08            # procedural: the steepest grade of the drive
    hill_length_m: float = 300.0       # procedural: typical length of a climb or descent
    camber: float = 0.0                # cross slope, + = the road falls to the right of the car
    replay_smooth_m: float = 10.0      # boreas routes: Gaussian smoothing of the real altitude
    source: str = "auto"               # 'auto' (real altitude on boreas routes) | 'procedural'


@dataclass
class SuspensionParams:
    """Body pitch / roll on the suspension (module docstring): gains in deg per m/s^2 of specific
    force, natural frequencies in Hz, damping ratios."""
    pitch_gain_deg: float = 0.3
    pitch_hz: float = 1.2
    pitch_damping: float = 0.4
    roll_gain_deg: float = 0.4
    roll_hz: float = 1.5
    roll_damping: float = 0.4


@dataclass
class Tilt:
    """Road and body attitude on the route's time grid (3-D drives)."""
    altitude: np.ndarray       # (N,) m, absolute altitude of V (the rear-axle centre)
    grade: np.ndarray          # (N,) dz/dsigma along the direction of travel at V
    gradient: np.ndarray       # (N, 2) horizontal gradient of the road surface at V (world ENU)
    pitch: np.ndarray          # (N,) rad, nose up
    roll: np.ndarray           # (N,) rad, left side up
    pitch_rate: np.ndarray     # (N,) rad/s
    roll_rate: np.ndarray      # (N,) rad/s


def road_profile(route, p: TerrainParams | None, rng: np.random.Generator):
    """(sigma grid [m], absolute altitude [m]) of the road along the route's path, or None (flat)."""
    if p is None:
        return None
    if p.source not in ("auto", "procedural"):
        raise ValueError(f"TerrainParams.source must be 'auto' or 'procedural', got {p.source!r}")
    if p.source == "auto" and route.z_profile is not None:
        sg, z = route.z_profile
        step = float(sg[1] - sg[0])
        return sg, gaussian_filter1d(z, p.replay_smooth_m / step, mode="nearest")
    L = route.length_m                         # the driven part (a cropped route keeps its whole path)
    sg = np.arange(0.0, L + PROFILE_STEP_M, PROFILE_STEP_M)
    x = gaussian_filter1d(rng.standard_normal(len(sg)), p.hill_length_m / 4 / PROFILE_STEP_M, mode="wrap")
    grade = p.max_grade * x / np.abs(x).max()
    z = route.altitude + np.concatenate([[0.0], np.cumsum(0.5 * (grade[1:] + grade[:-1]) * PROFILE_STEP_M)])
    return sg, z


def _second_order(x, gain, hz, damping, dt):
    """``gain * w^2 / (s^2 + 2 zeta w s + w^2)`` applied to ``x``, started in steady state."""
    w = 2 * np.pi * hz
    b, a = bilinear([w * w], [1.0, 2 * damping * w, w * w], fs=1.0 / dt)
    y, _ = lfilter(b, a, x, zi=lfilter_zi(b, a) * x[0])
    return gain * y


def _held_direction(u):
    """+1 / -1 driving direction per sample, held through stops (+1 before the first motion)."""
    s = np.sign(u)
    idx = np.maximum.accumulate(np.where(s != 0, np.arange(len(s)), 0))
    d = s[idx]
    return np.where(d == 0, 1.0, d)


def body_tilt(ps, psi, profile, terrain: TerrainParams | None, suspension: SuspensionParams | None,
              altitude0: float) -> Tilt:
    """Road and body attitude (module docstring) for the path state ``ps`` and body heading ``psi``."""
    dt = float(ps.t[1] - ps.t[0])
    n = len(ps.t)
    if profile is None:
        alt, grade = np.full(n, float(altitude0)), np.zeros(n)
    else:
        sg, z = profile
        alt = np.interp(ps.sigma, sg, z)
        grade = np.interp(ps.sigma, sg, np.gradient(z, sg))
    camber = terrain.camber if terrain is not None else 0.0
    ex = np.column_stack([np.cos(psi), np.sin(psi)])
    ey = np.column_stack([-np.sin(psi), np.cos(psi)])
    travel = _held_direction(ps.u)[:, None] * np.column_stack([np.cos(ps.chi), np.sin(ps.chi)])
    g = grade[:, None] * travel + camber * ey
    sx, sy = np.sum(g * ex, axis=1), np.sum(g * ey, axis=1)
    road_pitch = np.arctan(sx)
    road_roll = np.arctan(sy / np.sqrt(1 + sx * sx))
    pitch, roll = road_pitch.copy(), road_roll.copy()
    if suspension is not None:
        v_world = ps.u[:, None] * np.column_stack([np.cos(ps.chi), np.sin(ps.chi)])
        a_V = se2.rotate(-psi, np.gradient(v_world, dt, axis=0))
        fx = a_V[:, 0] + G0 * np.sin(road_pitch)
        fy = a_V[:, 1] + G0 * np.cos(road_pitch) * np.sin(road_roll)
        s = suspension
        pitch += _second_order(fx, np.radians(s.pitch_gain_deg), s.pitch_hz, s.pitch_damping, dt)
        roll += _second_order(fy, np.radians(s.roll_gain_deg), s.roll_hz, s.roll_damping, dt)
    return Tilt(alt, grade, g, pitch, roll, np.gradient(pitch, dt), np.gradient(roll, dt))
