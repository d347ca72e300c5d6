"""Routes for the simulator: where and how fast the vehicle drives.

A :class:`Route` describes the motion of the vehicle's **reference point** (the centre of the rear
axle) without slip, as two things:

* the path geometry: curvature ``kappa(sigma)`` [1/m] (counter-clockwise positive, heading change
  per metre of *unsigned* travelled distance ``sigma``) on a uniform grid ``sigma_grid``;
* the timing: signed forward speed ``u(t)`` [m/s] on a uniform time grid (200 Hz by default),
  negative while reversing; ``sigma(t) = int |u| dt``.

So the heading only changes while the vehicle moves (``omega = kappa(sigma) |u|``) and the rear
axle never moves sideways: the non-holonomic constraint holds by construction. The vehicle module
adds slip (side-slip angle, wheel slip) on top.

Route builders (all deterministic given the numpy Generator):

* :func:`suburbs`: blocks of 80-250 m at 40-54 km/h with stops at intersections (stop signs,
  traffic lights), 90 deg turns on clothoid-smoothed arcs of 7-15 m radius, gentle bends;
  speed profile from lateral (2.5 m/s^2), acceleration (1.5) and braking (2.2 m/s^2) limits,
  then jerk-limited by a 1 s Hann window.
* :func:`campus`: a closed loop between two parking lots, driven twice; the car backs out of / into
  its parking spot (reverse segments) at both lots.
* :func:`boreas_replay`: the real path and timing of a Boreas ``applanix/*_poses.csv`` (real
  speeds, turns and stops), smoothed (see its docstring).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.ndimage import convolve1d, gaussian_filter1d

DT = 0.005                      # s, the simulator's base time step (200 Hz, = GT / IMU rate)
DSIGMA = 0.1                    # m, curvature grid spacing
SMOOTH_WINDOW_S = 1.0           # s, Hann window that makes the planned speed jerk-limited
MIN_DWELL_S = 1.5               # s, every stop lasts at least this (> SMOOTH_WINDOW_S: a true stop)

# Default start: ~ the Boreas sample sequence (2021-09-02, Toronto), UTM zone 17N.
DEFAULT_T0_NS = 1_630_597_331_000_000_000
DEFAULT_ORIGIN_EN = (623_400.0, 4_848_800.0)
DEFAULT_ALTITUDE = 153.5


@dataclass
class Route:
    """Slip-free motion of the rear-axle centre (see module docstring).

    ``t`` (N,) s from 0 with step ``dt``; ``u`` (N,) signed speed m/s; ``sigma_grid`` (M,) m and
    ``kappa`` (M,) 1/m; ``heading0`` rad (CCW yaw of the vehicle's forward axis in ENU at t=0);
    ``origin_en`` ENU/UTM (easting, northing) of the reference point at t=0; ``t0_ns`` absolute
    start stamp (UNIX ns, multiple of 1 us); ``altitude`` m (at the start); ``z_profile``: None, or
    (sigma grid [m], absolute altitude [m]) of a real road along the path (Boreas replays; used by
    :mod:`.terrain` when terrain is on).
    """
    name: str
    t: np.ndarray
    u: np.ndarray
    sigma_grid: np.ndarray
    kappa: np.ndarray
    heading0: float = 0.0
    origin_en: tuple = DEFAULT_ORIGIN_EN
    t0_ns: int = DEFAULT_T0_NS
    altitude: float = DEFAULT_ALTITUDE
    dt: float = DT
    meta: dict = field(default_factory=dict)
    z_profile: tuple | None = None

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0])

    def sigma(self) -> np.ndarray:
        """Unsigned travelled distance at ``t`` (trapezoid of |u|), m."""
        a = np.abs(self.u)
        return np.concatenate([[0.0], np.cumsum(0.5 * (a[1:] + a[:-1]) * self.dt)])

    @property
    def length_m(self) -> float:
        return float(self.sigma()[-1])

    def crop(self, duration_s: float | None = None, length_m: float | None = None) -> "Route":
        """The first ``duration_s`` seconds and/or the first ``length_m`` metres of the route."""
        n = len(self.t)
        if duration_s is not None:
            n = min(n, int(round(duration_s / self.dt)) + 1)
        if length_m is not None:
            s = self.sigma()
            n = min(n, int(np.searchsorted(s, length_m)) + 1)
        if n < 2:
            raise ValueError(f"route {self.name}: cropping to duration {duration_s} s / length {length_m} m "
                             "leaves no motion")
        r = Route(self.name, self.t[:n].copy(), self.u[:n].copy(), self.sigma_grid, self.kappa,
                  self.heading0, self.origin_en, self.t0_ns, self.altitude, self.dt, dict(self.meta), self.z_profile)
        r.meta.update(cropped_duration_s=duration_s, cropped_length_m=length_m)
        return r


# --------------------------------------------------------------------------------------------
# procedural routes: a path builder + a speed planner

class PathBuilder:
    """Pieces of path (curvature knots, speed limits, stops, driving direction) along ``sigma``."""

    def __init__(self):
        self.s_knots = [0.0]
        self.k_knots = [0.0]
        self.vlim = []        # (s0, s1, v)
        self.stops = []       # (s, dwell_s)
        self.dirs = []        # (s0, s1, +1 | -1)
        self.direction = 1
        self.labels = []      # (s0, s1, label) for meta / debugging

    @property
    def s(self) -> float:
        return self.s_knots[-1]

    def _k(self, length, k_end, v):
        s0 = self.s
        self.s_knots.append(s0 + length)
        self.k_knots.append(k_end)
        self.vlim.append((s0, s0 + length, v))
        self.dirs.append((s0, s0 + length, self.direction))

    def straight(self, length, v, label="straight"):
        s0 = self.s
        self._k(length, 0.0, v)
        self.labels.append((s0, self.s, label))

    def turn(self, angle, radius, v, transition=6.0, label="turn"):
        """Heading change ``angle`` [rad] (+ = left for forward driving) on an arc of ``radius``
        with clothoid entry/exit of length ``transition`` (curvature ramps linearly)."""
        k = np.sign(angle) / radius
        total = abs(angle) * radius            # heading change = k * (transition + arc)
        transition = min(transition, total)
        arc = total - transition
        s0 = self.s
        self._k(transition, k, v)
        if arc > 0:
            self._k(arc, k, v)
        self._k(transition, 0.0, v)
        self.labels.append((s0, self.s, label))

    def stop(self, dwell_s):
        self.stops.append((self.s, max(float(dwell_s), MIN_DWELL_S)))

    def reverse(self, on: bool, dwell_s=2.0):
        """Change the driving direction (a stop is inserted: the vehicle must stand still)."""
        d = -1 if on else 1
        if d != self.direction:
            if not self.stops or abs(self.stops[-1][0] - self.s) > 1e-9:
                self.stop(dwell_s)
            self.direction = d


def plan_speed(b: PathBuilder, a_lat=2.5, a_acc=1.5, a_dec=2.2, dt=DT):
    """Time-parametrise a built path: returns (t, u, sigma_grid, kappa) (see :class:`Route`).

    Speed limit along the path = min(piece limit, sqrt(a_lat/|kappa|)), zero at stops; forward and
    backward passes with the acceleration / braking limits (closed form with cumulative minima,
    no per-sample loop); time from the trapezoid in sigma; dwell times inserted at stops; then a
    Hann window of ``SMOOTH_WINDOW_S`` (keeps exact zeros inside each stop)."""
    L = b.s
    n = int(np.ceil(L / DSIGMA)) + 1
    sg = np.linspace(0.0, L, n)
    kap = np.interp(sg, b.s_knots, b.k_knots)
    vmax = np.full(n, np.inf)
    for s0, s1, v in b.vlim:
        m = (sg >= s0 - 1e-9) & (sg <= s1 + 1e-9)
        vmax[m] = np.minimum(vmax[m], v)
    with np.errstate(divide="ignore"):
        vmax = np.minimum(vmax, np.sqrt(a_lat / np.maximum(np.abs(kap), 1e-12)))
    dsig = L / (n - 1)
    idx_of = lambda s_: min(max(int(round(s_ / dsig)), 0), n - 1)
    stop_idx = sorted({0, n - 1} | {idx_of(s_) for s_, _ in b.stops})
    vmax[stop_idx] = 0.0
    v2 = vmax ** 2
    fwd = 2 * a_acc * sg + np.minimum.accumulate(v2 - 2 * a_acc * sg)
    v2 = np.minimum(v2, fwd)
    bwd = -2 * a_dec * sg + np.minimum.accumulate((v2 + 2 * a_dec * sg)[::-1])[::-1]
    v = np.sqrt(np.maximum(np.minimum(v2, bwd), 0.0))
    # consecutive zero-speed grid points (e.g. stops closer than one grid step) would take forever
    vm = 0.5 * (v[1:] + v[:-1])
    dts = np.where(vm > 1e-9, dsig / np.maximum(vm, 1e-9), 0.0)
    tk = np.concatenate([[0.0], np.cumsum(dts)])
    # dwell: duplicate the stop knot, shifted by the dwell time
    dwell = {}
    for s, d in b.stops:
        i = idx_of(s)
        dwell[i] = dwell.get(i, 0.0) + d
    shift = np.zeros(n)
    for i, d in sorted(dwell.items()):
        shift[i + 1:] += d
    ins = np.array(sorted(dwell))
    t_knots = np.concatenate([tk + shift, tk[ins] + shift[ins] + np.array([dwell[i] for i in ins])]) \
        if len(ins) else tk + shift
    v_knots = np.concatenate([v, np.zeros(len(ins))]) if len(ins) else v
    order = np.argsort(t_knots, kind="stable")
    t_knots, v_knots = t_knots[order], v_knots[order]
    T = t_knots[-1]
    t = np.arange(0.0, T + 0.5 * dt, dt)
    speed = np.interp(t, t_knots, v_knots)
    # direction of each time sample from its sigma
    s_t = np.interp(t, t_knots, np.concatenate([sg, sg[ins]])[order] if len(ins) else sg)
    sign = np.ones(len(t))
    for s0, s1, d in b.dirs:
        if d < 0:
            sign[(s_t > s0 + 1e-9) & (s_t < s1 - 1e-9)] = -1.0
    u = _hann_smooth(sign * speed, SMOOTH_WINDOW_S, dt)
    return t, u, sg, kap


def _hann_smooth(x, window_s, dt):
    w = max(3, int(round(window_s / dt)) | 1)
    k = np.hanning(w + 2)[1:-1]
    k /= k.sum()
    y = convolve1d(x, k, mode="nearest")
    y[np.abs(y) < 1e-12] = 0.0
    return y


def _finish(name, b, rng, duration_s, length_m, meta, a_lat=2.5, heading0=None, dt=DT):
    t, u, sg, kap = plan_speed(b, a_lat=a_lat, dt=dt)
    e0, n0 = DEFAULT_ORIGIN_EN
    origin = (e0 + float(rng.uniform(-2000, 2000)), n0 + float(rng.uniform(-2000, 2000)))
    h0 = float(rng.uniform(-np.pi, np.pi)) if heading0 is None else heading0
    meta = dict(meta, pieces=len(b.labels), stops=len(b.stops),
                reverse_m=float(sum(s1 - s0 for s0, s1, d in b.dirs if d < 0)))
    r = Route(name, t, u, sg, kap, h0, origin, DEFAULT_T0_NS, DEFAULT_ALTITUDE, dt, meta)
    if duration_s is not None or length_m is not None:
        r = r.crop(duration_s, length_m)
    return r


def suburbs(rng: np.random.Generator, duration_s: float | None = None, length_m: float | None = None,
            dt: float = DT) -> Route:
    """Procedural suburban drive (see module docstring). Default: 600 s."""
    if duration_s is None and length_m is None:
        duration_s = 600.0
    budget = length_m if length_m is not None else duration_s * 15.0 + 500.0
    b = PathBuilder()
    b.stop(float(rng.uniform(5.0, 8.0)))           # start parked: OG initialises its gyro bias
    while b.s < budget:
        v = float(rng.choice([11.1, 12.5, 13.9, 15.0]))
        block = float(rng.uniform(80.0, 250.0))
        if rng.random() < 0.3:                        # a gentle bend inside the block
            a = np.radians(rng.uniform(8.0, 25.0)) * rng.choice([-1, 1])
            r = float(rng.uniform(80.0, 250.0))
            part = max(block - abs(a) * r, 20.0)
            b.straight(0.5 * part, v)
            b.turn(a, r, v, transition=15.0, label="bend")
            b.straight(0.5 * part, v)
        else:
            b.straight(block, v)
        # intersection
        if rng.random() < 0.5:
            kind = rng.random()
            b.stop(float(rng.uniform(1.5, 4.0)) if kind < 0.6 else float(rng.uniform(10.0, 35.0)))
        if rng.random() < 0.65:
            ang = np.pi / 2 * rng.choice([-1, 1])
            b.turn(ang, float(rng.uniform(7.0, 15.0)), v, transition=float(rng.uniform(4.0, 8.0)))
        else:
            b.straight(15.0, v, label="through")
    b.straight(30.0, 8.0)
    b.stop(5.0)
    return _finish("suburbs", b, rng, duration_s, length_m, {"kind": "procedural suburbs"}, dt=dt)


def campus(rng: np.random.Generator, duration_s: float | None = None, length_m: float | None = None,
           laps: int = 2, dt: float = DT) -> Route:
    """A closed loop between parking lot A (start) and parking lot B, driven ``laps`` times.

    Rectangle with rounded corners (four identical left turns, so it closes exactly): out of lot A
    (20 m) and east along the south side, north, west past lot B (40 m) along the north side, south,
    east into lot A (20 m). At lot A the car backs out of its spot at the start of each lap; at lot
    B it backs into a spot, waits and drives out (straight reverse segments: net zero travel).
    Campus roads at 30-40 km/h with stop signs; 3-4 m/s inside the lots."""
    W = float(rng.uniform(300.0, 500.0))       # straight part of the east-west sides
    H = float(rng.uniform(200.0, 350.0))       # straight part of the north-south sides
    R = float(rng.uniform(8.0, 14.0))
    tr = 5.0
    road = float(rng.uniform(8.3, 11.1))
    lot = float(rng.uniform(3.0, 4.0))
    back = float(rng.uniform(6.0, 9.0))       # length of the parking manoeuvres
    b = PathBuilder()

    def side(length, n_stop_max=2):
        cuts = np.sort(rng.uniform(0.2, 0.8, int(rng.integers(0, n_stop_max + 1)))) * length
        last = 0.0
        for c in cuts:
            b.straight(c - last, road)
            b.stop(float(rng.uniform(1.5, 4.0)))
            last = c
        b.straight(length - last, road)

    b.stop(float(rng.uniform(6.0, 10.0)))
    for lap in range(laps):
        b.reverse(True)                                  # lot A: back out of the spot ...
        b.straight(back, 1.5, label="reverse out")
        b.reverse(False)
        b.straight(back, 1.5, label="lot A")             # ... and pull forward again
        b.straight(20.0, lot, label="lot A exit")
        side(W)
        b.turn(np.pi / 2, R, road, tr)
        side(H)
        b.turn(np.pi / 2, R, road, tr)
        b.straight(20.0, lot, label="lot B")
        b.stop(float(rng.uniform(2.0, 4.0)))
        b.reverse(True)                                  # lot B: back into a spot, wait, leave
        b.straight(back, 1.5, label="reverse in")
        b.stop(float(rng.uniform(20.0, 45.0)))
        b.reverse(False)
        b.straight(back, 1.5, label="leave spot")
        b.straight(20.0, lot, label="lot B exit")
        side(W)
        b.turn(np.pi / 2, R, road, tr)
        side(H)
        b.turn(np.pi / 2, R, road, tr)
        b.straight(20.0, lot, label="lot A entry")       # east total = west total: closed
        b.stop(float(rng.uniform(10.0, 30.0)))
    return _finish("campus", b, rng, duration_s, length_m,
                   {"kind": "campus loop", "laps": laps, "W": W, "H": H, "R": R}, dt=dt)


# --------------------------------------------------------------------------------------------
# replay of a real Boreas route

POSE_FILE_PREFERENCE = ("gps_post_process.csv", "lidar_poses.csv", "camera_poses.csv", "radar_poses.csv")


def find_pose_file(spec) -> Path:
    """A sequence folder (``applanix/*_poses.csv`` inside) or a pose file itself."""
    p = Path(spec)
    if p.is_file():
        return p
    for name in POSE_FILE_PREFERENCE:
        for f in (p / "applanix" / name, p / name):
            if f.is_file():
                return f
    raise FileNotFoundError(f"{p}: no Boreas pose file (looked for applanix/{{{','.join(POSE_FILE_PREFERENCE)}}})")


def _smoothstep(x, a, b):
    z = np.clip((x - a) / (b - a), 0.0, 1.0)
    return z * z * (3 - 2 * z)


def boreas_replay(spec, duration_s: float | None = None, length_m: float | None = None,
                  dt: float = DT, speed_window_s: float = 0.6, heading_sigma_m: float = 1.0,
                  kappa_max: float = 0.3) -> Route:
    """The real route of a Boreas pose file (any frame; ``spec`` = sequence folder or file).

    * forward axis of the sensor = median direction of its body velocity while moving (> 2 m/s);
      vehicle heading = sensor yaw + that offset; signed speed = body velocity along it;
    * speed: linear interpolation onto the 200 Hz grid, a dead band (exactly 0 below 2 cm/s,
      unchanged above 10 cm/s, smoothstep between) so that stops are true stops, a Hann window of
      ``speed_window_s``;
    * geometry: the real heading as a function of the travelled distance sigma on a 0.1 m grid,
      Gaussian-smoothed (``heading_sigma_m``); curvature = its derivative, clipped to
      ``kappa_max``. The sensor's path is taken as the rear-axle path (a realistic path, not a
      reconstruction of the real rear axle);
    * altitude: the real altitude as a function of sigma on the same grid (``z_profile``, raw;
      :mod:`.terrain` smooths it when terrain is on).
    The integrated route stays within a few metres of the real path (see ``meta['max_dev_m']``).
    """
    from ..readers.boreas_poses import PoseFile
    f = find_pose_file(spec)
    pf = PoseFile(f)
    traj, v_body, _ = pf.planar(origin=(0.0, 0.0))
    sp = np.linalg.norm(v_body, axis=1)
    mv = sp > 2.0
    if mv.sum() < 10:
        raise ValueError(f"{f}: the vehicle hardly moves; nothing to replay")
    dirs = v_body[mv] / sp[mv, None]
    alpha = float(np.arctan2(np.median(dirs[:, 1]), np.median(dirs[:, 0])))
    psi = np.unwrap(traj.theta + alpha)
    u_file = v_body @ np.array([np.cos(alpha), np.sin(alpha)])
    tf = (pf.stamps - pf.stamps[0]) * 1e-9
    t = np.arange(0.0, tf[-1] + 1e-12, dt)
    u = np.interp(t, tf, u_file)
    u = np.sign(u) * np.abs(u) * _smoothstep(np.abs(u), 0.02, 0.10)
    u = _hann_smooth(u, speed_window_s, dt)
    a = np.abs(u)
    sig_t = np.concatenate([[0.0], np.cumsum(0.5 * (a[1:] + a[:-1]) * dt)])
    sig_f = np.interp(tf, t, sig_t)
    L = sig_t[-1]
    sg = np.arange(0.0, L + DSIGMA, DSIGMA)
    uniq, idx = np.unique(sig_f, return_index=True)
    psi_s = np.interp(sg, uniq, psi[idx])
    psi_s = gaussian_filter1d(psi_s, heading_sigma_m / DSIGMA, mode="nearest")
    kap = np.clip(np.gradient(psi_s, DSIGMA), -kappa_max, kappa_max)
    z_s = np.interp(sg, uniq, pf.position[idx, 2])
    e0, n0 = pf.position[0, :2]
    t0_ns = int(pf.stamps[0] // 1000 * 1000)
    r = Route(f"boreas:{f.parent.parent.name if f.parent.name == 'applanix' else f.stem}", t, u, sg, kap,
              float(psi_s[0]), (float(e0), float(n0)), t0_ns, float(pf.position[0, 2]), dt,
              {"kind": "boreas replay", "source": str(f), "forward_axis_deg": float(np.degrees(alpha)),
               "real_length_m": float(traj.path_length()), "real_duration_s": float(tf[-1])}, (sg, z_s))
    # how far the integrated (non-holonomic) route strays from the real sensor path
    from .vehicle import path_state
    ps = path_state(r)
    real_xy = pf.position[:, :2] - pf.position[0, :2]
    sim_xy = np.column_stack([np.interp(tf, t, ps.xy[:, 0]), np.interp(tf, t, ps.xy[:, 1])])
    r.meta["max_dev_m"] = float(np.max(np.linalg.norm(sim_xy - real_xy, axis=1)))
    if duration_s is not None or length_m is not None:
        r = r.crop(duration_s, length_m)
    return r


def make_route(spec: str, rng: np.random.Generator, duration_s=None, length_m=None, dt=DT, **options) -> Route:
    """``spec``: 'suburbs' | 'campus' | 'boreas:SEQ_DIR_OR_POSE_FILE'."""
    spec = str(spec)
    if spec == "suburbs":
        return suburbs(rng, duration_s, length_m, dt=dt, **options)
    if spec == "campus":
        return campus(rng, duration_s, length_m, dt=dt, **options)
    if spec.startswith("boreas:"):
        return boreas_replay(spec[len("boreas:"):], duration_s, length_m, dt=dt, **options)
    raise ValueError(f"unknown route {spec!r}: expected 'suburbs', 'campus' or 'boreas:SEQ_DIR'")
