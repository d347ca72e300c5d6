"""Slip scenarios: when, where and how the encoder wheel slips.

A scenario yields, on the route's time grid,

* ``beta_dot``: the rate of the rear-axle side-slip angle (drift); the vehicle module integrates it
  into the heading so gyro, GT and wheel all see the same motion;
* ``long_ratio`` and ``long_add``: the wheel's rolling speed is
  ``(1 + long_ratio) * v_ground_long + long_add`` (``v_ground_long`` = ground speed of the wheel
  contact point along its rolling axis);
* ``flag``: True while a slip episode is active (its envelope is non-zero);
* ``kind``: int8 code per sample, an index into :data:`SLIP_KINDS` (``flag == (kind != 0)``); where
  episodes overlap the more severe wins: lock > spin > lateral > longitudinal;
* ``episodes``: a list of dicts (kind, start/end times [s from the route start], parameters).

Scenarios:

* ``nominal``: no slip.
* ``snow``: patches of longitudinal slip, ratio 0.5-3 % (sign random per patch), 50-300 m long,
  covering ~35 % of the route, with 5 m ramps; plus short wheel spins when pulling away from stops
  (30 % of departures, +0.5..3 m/s for 0.3-1.5 s).
* ``drift``: handbrake-style episodes of 2-8 s centred on the apex of sharp turns
  (|yaw rate| >= 0.15 rad/s at >= 3 m/s, the whole window above 3 m/s): the side-slip angle rises
  to 20-30 deg (oversteer: the nose points into the turn) and back, ``beta = beta_max sin^2``;
  the locked rear wheel rolls at only 5-40 % of its ground speed at the peak
  (``long_ratio = -lambda_max sin^2``, lambda_max 0.6-0.95). The lateral ground velocity of the wheel
  is ``-u sin beta`` (several m/s). About 1.5 episodes per km (at least 2), at least 10 s apart.
* ``locked_drift``: what a real handbrake does (:class:`LockParams`). (a) ``lock_drift``: drift
  episodes placed as in ``drift`` (2-6 s on the apex of a turn), side slip 10-25 deg with the total
  yaw rate capped at ``max_yaw_rate`` (0.6 rad/s: beta is shrunk where the turn alone is close to
  it), in which the rear encoder wheel **locks completely** for 0.5-2 s while the car slides at
  >= 5 m/s: rolling speed exactly 0, the count frozen, with an abrupt onset and release of
  0.05-0.2 s (smoothstep edges: the wheel decelerates at 50-300 m/s^2, far beyond the car body's
  < 10 m/s^2); outside the lock the wheel rolls freely. (b) ``lock_brake``: ~0.5 per km (at least
  one), straight hard braking on ice: inside a braking phase of the route (deceleration >= 1 m/s^2,
  |yaw rate| <= 0.03 rad/s; the planner brakes at up to 2.2 m/s^2) the wheel locks for 0.5-2 s; the
  lock either ends while the car still moves (``ends='rolling'``) or lasts until the car stands
  (``ends='rest'``). A small side slip (0.5-2 deg) gives the slide a little yaw.
* ``wheel_spin``: (a) ``spin_still``: at stops (runs where the route speed is exactly 0, except
  the final one) with probability 0.6, the wheel spins at 0.5-3 m/s for 0.5-2 s (0.1-0.3 s edges)
  while the car stands still (stuck on ice, the driver trying to pull away), ending 0.05 s before
  the car moves; (b) ``spin_pullaway``: the snow pull-away spin (probability 0.5 per departure).
  Suburbs drives stop about every 40 s (half the intersections), so a few minutes of driving
  hold a few episodes of each.

Slip kinds per sample (:data:`SLIP_KINDS`): snow patches -> ``longitudinal``, drift -> ``lateral``,
``lock_*`` -> ``lock``, the spins (snow's ``wheel_spin``, ``spin_*``) -> ``spin``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..drive import SLIP_KINDS
from .vehicle import PathState


@dataclass
class DriftParams:
    episodes_per_km: float = 1.5
    min_episodes: int = 2
    max_episodes: int | None = None
    duration_s: tuple = (2.0, 8.0)
    beta_deg: tuple = (20.0, 30.0)
    wheel_lock: tuple = (0.6, 0.95)      # lambda_max: rolling speed drops to (1 - lambda) x ground
    min_speed: float = 3.0                # m/s over the whole episode
    min_turn_rate: float = 0.15           # rad/s at the apex
    min_gap_s: float = 10.0


@dataclass
class LockParams:
    """``locked_drift`` (see the module docstring): durations in s, speeds in m/s, angles in deg."""
    drift_per_km: float = 1.5
    min_drift_episodes: int = 2
    drift_duration_s: tuple = (2.0, 6.0)
    beta_deg: tuple = (10.0, 25.0)
    max_yaw_rate: float = 0.6             # rad/s: |omega| during a drift (beta shrunk to keep it)
    min_turn_rate: float = 0.1            # rad/s at the apex
    lock_s: tuple = (0.5, 2.0)            # the lock, edges included
    edge_s: tuple = (0.05, 0.2)           # onset / release time of the lock
    min_lock_speed: float = 5.0           # the car's speed over a drift's whole lock
    min_gap_s: float = 10.0
    brake_per_km: float = 0.5
    min_brake_episodes: int = 1
    brake_min_decel: float = 1.0          # m/s^2 over the lock (or until the car stands)
    brake_max_yaw_rate: float = 0.03      # rad/s: straight
    brake_beta_deg: tuple = (0.5, 2.0)
    rest_probability: float = 0.5         # a brake lock lasting until the car stands


@dataclass
class SpinParams:
    """``wheel_spin`` (see the module docstring)."""
    still_probability: float = 0.6        # per stop
    still_duration_s: tuple = (0.5, 2.0)
    still_speed: tuple = (0.5, 3.0)       # m/s rolling speed on the plateau
    still_edge_s: tuple = (0.1, 0.3)
    pullaway_probability: float = 0.5     # per departure
    pullaway_speed: tuple = (0.5, 3.0)
    pullaway_duration_s: tuple = (0.3, 1.5)


@dataclass
class SnowParams:
    coverage: float = 0.35                # fraction of the route length inside slip patches
    patch_m: tuple = (50.0, 300.0)
    ratio: tuple = (0.005, 0.03)          # |longitudinal slip ratio| inside a patch
    ramp_m: float = 5.0
    spin_probability: float = 0.3         # per departure from a stop
    spin_speed: tuple = (0.5, 3.0)        # m/s extra rolling speed at the peak
    spin_duration_s: tuple = (0.3, 1.5)


@dataclass
class Slip:
    beta_dot: np.ndarray
    long_ratio: np.ndarray
    long_add: np.ndarray
    flag: np.ndarray
    episodes: list = field(default_factory=list)
    beta_target: np.ndarray | None = None     # the requested beta(t) (the integral of beta_dot)
    kind: np.ndarray | None = None            # int8 index into SLIP_KINDS per sample

    @classmethod
    def none(cls, n):
        z = np.zeros(n)
        return cls(z.copy(), z.copy(), z.copy(), np.zeros(n, bool), [], z.copy(), np.zeros(n, np.int8))

    def mark(self, mask, kind: str):
        """Label ``mask`` as slip of ``kind`` (where a more severe kind is not already there)."""
        code = SLIP_KINDS.index(kind)
        up = mask & (_SEVERITY[code] > _SEVERITY[self.kind])
        self.kind[up] = code
        self.flag |= mask


SCENARIOS = ("nominal", "snow", "drift", "locked_drift", "wheel_spin")
_SEVERITY = np.array([0, 1, 2, 4, 3])          # per code: lock > spin > lateral > longitudinal


def _runs(mask):
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1)


def _sin2_window(t, t0, dur):
    """sin^2 bump on [t0, t0 + dur] and its time derivative (0 outside)."""
    x = (t - t0) / dur
    inside = (x > 0) & (x < 1)
    f = np.where(inside, np.sin(np.pi * x) ** 2, 0.0)
    df = np.where(inside, np.pi / dur * np.sin(2 * np.pi * x), 0.0)
    return f, df


def _smooth01(z):
    z = np.clip(z, 0.0, 1.0)
    return z * z * (3 - 2 * z)


def _plateau(t, t_on, t_off, edge_on, edge_off):
    """Envelope: smoothstep from 0 to 1 over [t_on, t_on + edge_on], exactly 1 up to
    t_off - edge_off, back to 0 at t_off (``edge_off = 0``: 1 up to and including t_off, then 0)."""
    rise = _smooth01((t - t_on) / edge_on)
    fall = _smooth01((t_off - t) / edge_off) if edge_off > 0 else (t <= t_off).astype(float)
    return np.minimum(rise, fall)


def _turn_apexes(ps: PathState, min_speed, min_turn_rate, min_half_s, dt):
    """(apex index, half-width [s] above ``min_speed`` around it) of every turn of forward driving."""
    s0, s1 = _runs(ps.u > min_speed)
    cands = []
    for a, b in zip(s0, s1):                 # loop over forward driving stretches
        w = np.abs(ps.omega_path[a:b])
        ta, tb = _runs(w >= min_turn_rate)
        for c, d in zip(ta, tb):             # loop over turns in the stretch
            apex = a + c + int(np.argmax(w[c:d]))
            room = min(apex - a, b - 1 - apex) * dt       # half-width available above min_speed
            if room >= min_half_s:
                cands.append((apex, room))
    return cands


def _want(ps, per_km, at_least, at_most=None):
    want = max(at_least, int(round(per_km * ps.sigma[-1] / 1000.0)))
    return want if at_most is None else min(want, at_most)


def drift(ps: PathState, rng: np.random.Generator, p: DriftParams | None = None) -> Slip:
    p = p or DriftParams()
    t, n = ps.t, len(ps.t)
    dt = float(t[1] - t[0])
    out = Slip.none(n)
    cands = _turn_apexes(ps, p.min_speed, p.min_turn_rate, p.duration_s[0] / 2, dt)
    want = _want(ps, p.episodes_per_km, p.min_episodes, p.max_episodes)
    order = rng.permutation(len(cands))
    chosen = []
    for i in order:                           # loop over candidate turns (a few dozen)
        apex, room = cands[i]
        if len(chosen) >= want:
            break
        if any(abs(apex - c[0]) * dt < p.min_gap_s + p.duration_s[1] for c in chosen):
            continue
        chosen.append((apex, room))
    beta = np.zeros(n)
    for apex, room in sorted(chosen):
        dur = float(min(rng.uniform(*p.duration_s), 2 * room))
        t0 = t[apex] - dur / 2
        sgn = float(np.sign(ps.omega_path[apex]))
        bmax = np.radians(rng.uniform(*p.beta_deg)) * sgn
        lam = float(rng.uniform(*p.wheel_lock))
        f, df = _sin2_window(t, t0, dur)
        out.beta_dot += bmax * df
        beta += bmax * f
        out.long_ratio -= lam * f
        out.mark(f > 0, "lateral")
        out.episodes.append({"kind": "drift", "t_start": float(t0), "t_end": float(t0 + dur),
                             "beta_max_deg": float(np.degrees(bmax)), "wheel_lock": lam,
                             "apex_speed_mps": float(ps.u[apex]), "apex_yaw_rate": float(ps.omega_path[apex]),
                             "sigma_start_m": float(np.interp(t0, t, ps.sigma))})
    out.beta_target = beta
    return out


def _lock(out: Slip, t, t_on, t_off, edge_on, edge_off):
    env = _plateau(t, t_on, t_off, edge_on, edge_off)
    out.long_ratio -= env                      # exactly -1 on the plateau: rolling speed exactly 0
    out.mark(env > 0, "lock")
    return env


def locked_drift(ps: PathState, rng: np.random.Generator, p: LockParams | None = None) -> Slip:
    """Handbrake drifts with a fully locked wheel and straight locked-wheel braking (module docstring)."""
    p = p or LockParams()
    t, n = ps.t, len(ps.t)
    dt = float(t[1] - t[0])
    out = Slip.none(n)
    beta = np.zeros(n)
    busy = []                                  # (t_start, t_end) of placed episodes
    cands = _turn_apexes(ps, 3.0, p.min_turn_rate, p.drift_duration_s[0] / 2, dt)
    want = _want(ps, p.drift_per_km, p.min_drift_episodes)
    for i in rng.permutation(len(cands)):      # loop over candidate turns (a few dozen)
        if len([e for e in out.episodes if e["kind"] == "lock_drift"]) >= want:
            break
        apex, room = cands[i]
        dur = float(min(rng.uniform(*p.drift_duration_s), 2 * room))
        t0, t1 = t[apex] - dur / 2, t[apex] + dur / 2
        if any(t0 < b + p.min_gap_s and t1 > a - p.min_gap_s for a, b in busy):
            continue
        i0, i1 = int(np.searchsorted(t, t0)), int(np.searchsorted(t, t1))
        w_path = ps.omega_path[i0:i1]
        if np.abs(w_path).max() > p.max_yaw_rate - 0.05:
            continue
        ra, rb = _runs(ps.u[i0:i1] >= p.min_lock_speed)
        if not len(ra):
            continue
        k = int(np.argmax(rb - ra))
        avail = (rb[k] - ra[k] - 1) * dt
        if avail < p.lock_s[0]:
            continue
        lock_len = float(min(rng.uniform(*p.lock_s), avail))
        t_on = float(t[i0 + ra[k]]) + float(rng.uniform(0.0, avail - lock_len))
        e_on, e_off = (float(min(rng.uniform(*p.edge_s), lock_len / 3)) for _ in range(2))
        sgn = float(np.sign(ps.omega_path[apex]))
        bmax = np.radians(rng.uniform(*p.beta_deg)) * sgn
        f, df = _sin2_window(t, t0, dur)
        g = bmax * df[i0:i1]                   # yaw-rate cap: |w_path + k g| <= max_yaw_rate
        nz = np.abs(g) > 1e-12
        kmax = np.min((np.sign(g[nz]) * p.max_yaw_rate - w_path[nz]) / g[nz]) if nz.any() else 1.0
        bmax *= float(np.clip(kmax, 0.0, 1.0))
        out.beta_dot += bmax * df
        beta += bmax * f
        out.mark(f > 0, "lateral")
        _lock(out, t, t_on, t_on + lock_len, e_on, e_off)
        busy.append((t0, t1))
        lk = (t >= t_on) & (t <= t_on + lock_len)
        out.episodes.append({"kind": "lock_drift", "t_start": float(t0), "t_end": float(t1),
                             "lock_start": t_on, "lock_end": t_on + lock_len, "edge_on_s": e_on, "edge_off_s": e_off,
                             "beta_max_deg": float(np.degrees(bmax)), "min_lock_speed_mps": float(ps.u[lk].min()),
                             "apex_speed_mps": float(ps.u[apex]), "apex_yaw_rate": float(ps.omega_path[apex]),
                             "sigma_start_m": float(np.interp(t0, t, ps.sigma))})
    # straight braking with the wheel locked
    du = np.gradient(ps.u, dt)
    braking = (du <= -p.brake_min_decel) & (np.abs(ps.omega_path) <= p.brake_max_yaw_rate) & (ps.u > 0)
    s0, s1 = _runs(braking)
    want = _want(ps, p.brake_per_km, p.min_brake_episodes)
    placed = 0
    for i in rng.permutation(len(s0)):         # loop over braking phases
        if placed >= want:
            break
        a, b = int(s0[i]), int(s1[i])
        if (b - a) * dt < p.lock_s[0] or any(t[a] < y + p.min_gap_s and t[b - 1] > x - p.min_gap_s for x, y in busy):
            continue
        stop = a + int(np.argmax(ps.u[a:] == 0)) if np.any(ps.u[a:] == 0) else n
        rest = (stop < n and (stop - b) * dt <= 1.5 and np.abs(ps.omega_path[a:stop]).max() <= p.brake_max_yaw_rate
                and rng.random() < p.rest_probability)
        if rest:
            lock_len = float(min(rng.uniform(*p.lock_s), (stop - a) * dt))
            t_off = float(t[stop])
            t_on = t_off - lock_len
            e_on, e_off = float(min(rng.uniform(*p.edge_s), lock_len / 3)), 0.0
        else:
            avail = (b - a - 1) * dt - 0.1
            if avail < p.lock_s[0]:
                continue
            lock_len = float(min(rng.uniform(*p.lock_s), avail))
            t_on = float(t[a] + rng.uniform(0.0, avail - lock_len))
            t_off = t_on + lock_len
            e_on, e_off = (float(min(rng.uniform(*p.edge_s), lock_len / 3)) for _ in range(2))
        bmax = np.radians(rng.uniform(*p.brake_beta_deg)) * float(rng.choice([-1.0, 1.0]))
        f, df = _sin2_window(t, t_on, lock_len)
        out.beta_dot += bmax * df
        beta += bmax * f
        _lock(out, t, t_on, t_off, e_on, e_off)
        busy.append((t_on, t_off))
        placed += 1
        lk = (t >= t_on) & (t <= t_off)
        out.episodes.append({"kind": "lock_brake", "t_start": t_on, "t_end": t_off, "lock_start": t_on,
                             "lock_end": t_off, "edge_on_s": e_on, "edge_off_s": e_off,
                             "ends": "rest" if rest else "rolling", "speed_start_mps": float(ps.u[lk][0]),
                             "speed_end_mps": float(ps.u[lk][-1]), "mean_decel_mps2": float(-du[lk].mean()),
                             "beta_max_deg": float(np.degrees(bmax)),
                             "sigma_start_m": float(np.interp(t_on, t, ps.sigma))})
    out.episodes.sort(key=lambda e: e["t_start"])
    out.beta_target = beta
    return out


def _pullaway_spins(ps: PathState, rng, out: Slip, probability, speed, duration, kind):
    """Wheel spins when pulling away from a stop (forward departures, ``probability`` each)."""
    t, n = ps.t, len(ps.t)
    s0, _ = _runs(ps.u != 0)
    for a in s0:                                   # loop over departures
        if a == 0 or rng.random() >= probability:
            continue
        if ps.u[min(a + 5, n - 1)] < 0:
            continue                               # no spins when reversing
        dur = float(rng.uniform(*duration))
        amp = float(rng.uniform(*speed))
        t0 = t[a] + 0.2
        f, _ = _sin2_window(t, t0, dur)
        out.long_add += amp * f
        out.mark(f > 0, "spin")
        out.episodes.append({"kind": kind, "t_start": t0, "t_end": t0 + dur, "peak_mps": amp})


def wheel_spin(ps: PathState, rng: np.random.Generator, p: SpinParams | None = None) -> Slip:
    """The wheel spins while the car stands still, and on pull-away (module docstring)."""
    p = p or SpinParams()
    t, n = ps.t, len(ps.t)
    dt = float(t[1] - t[0])
    out = Slip.none(n)
    s0, s1 = _runs(ps.u == 0)
    for a, b in zip(s0, s1):                       # loop over stops
        if b >= n or rng.random() >= p.still_probability:
            continue                               # (the final stop: the car never leaves it)
        avail = (b - a - 1) * dt - 0.1
        if avail < p.still_duration_s[0]:
            continue
        dur = float(min(rng.uniform(*p.still_duration_s), avail))
        amp = float(rng.uniform(*p.still_speed))
        e_on, e_off = (float(min(rng.uniform(*p.still_edge_s), dur / 3)) for _ in range(2))
        t_off = float(t[b - 1]) - 0.05
        env = _plateau(t, t_off - dur, t_off, e_on, e_off)
        out.long_add += amp * env
        out.mark(env > 0, "spin")
        out.episodes.append({"kind": "spin_still", "t_start": t_off - dur, "t_end": t_off, "peak_mps": amp,
                             "edge_on_s": e_on, "edge_off_s": e_off})
    _pullaway_spins(ps, rng, out, p.pullaway_probability, p.pullaway_speed, p.pullaway_duration_s, "spin_pullaway")
    out.episodes.sort(key=lambda e: e["t_start"])
    return out


def snow(ps: PathState, rng: np.random.Generator, p: SnowParams | None = None) -> Slip:
    p = p or SnowParams()
    t, n = ps.t, len(ps.t)
    out = Slip.none(n)
    L = ps.sigma[-1]
    target = p.coverage * L
    patches, covered, tries = [], 0.0, 0
    while covered < target and tries < 1000:      # loop over patches (a few dozen)
        tries += 1
        ln = float(rng.uniform(*p.patch_m))
        if ln > L:
            break
        s0 = float(rng.uniform(0.0, L - ln))
        if any(s0 < b + 20.0 and s0 + ln > a - 20.0 for a, b, _ in patches):
            continue
        ratio = float(rng.uniform(*p.ratio)) * float(rng.choice([-1.0, 1.0]))
        patches.append((s0, s0 + ln, ratio))
        covered += ln
    for a, b, ratio in sorted(patches):
        ramp = min(p.ramp_m, 0.25 * (b - a))
        env = np.clip(np.minimum(ps.sigma - a, b - ps.sigma) / ramp, 0.0, 1.0)
        env = env * env * (3 - 2 * env)
        m = env > 0
        out.long_ratio[m] += ratio * env[m]
        out.mark(m, "longitudinal")
        ts = t[m]
        out.episodes.append({"kind": "snow_patch", "t_start": float(ts[0]) if len(ts) else None,
                             "t_end": float(ts[-1]) if len(ts) else None, "sigma_start_m": a,
                             "sigma_end_m": b, "ratio": ratio})
    _pullaway_spins(ps, rng, out, p.spin_probability, p.spin_speed, p.spin_duration_s, "wheel_spin")
    out.episodes.sort(key=lambda e: (e["t_start"] is None, e["t_start"] or 0.0))
    return out


def make_slip(name: str, ps: PathState, rng: np.random.Generator, drift_params=None, snow_params=None,
              lock_params=None, spin_params=None) -> Slip:
    if name == "nominal":
        return Slip.none(len(ps.t))
    if name == "drift":
        return drift(ps, rng, drift_params)
    if name == "snow":
        return snow(ps, rng, snow_params)
    if name == "locked_drift":
        return locked_drift(ps, rng, lock_params)
    if name == "wheel_spin":
        return wheel_spin(ps, rng, spin_params)
    raise ValueError(f"unknown scenario {name!r}: expected one of {', '.join(SCENARIOS)}")


# --------------------------------------------------------------------------------------------
# single-wheel slip (several encoder wheels: ogfg.sim.vehicle.WheelSetParams.slip)
@dataclass
class WheelSlipParams:
    """Single-wheel slip episodes (``WheelSetParams.slip``). ``ice``: one wheel (drawn per episode)
    loses grip while the vehicle moves faster than ``ice_min_speed``: its rolling speed is
    ``(1 + r) x`` its nominal one, ``|r|`` in ``ice_ratio`` (sign drawn: spinning on ice, or braking
    on it), sin^2 envelope over ``ice_s``; ``inner_spin``: at the apex of a turn (|yaw rate| >=
    ``spin_min_turn_rate`` above 2 m/s) the inner rear wheel (unloaded in the turn) spins,
    ``+spin_speed`` m/s on top of its rolling speed (sin^2 over ``spin_s``). Episodes per km (at least
    the minimum), ``min_gap_s`` apart."""
    ice_per_km: float = 1.0
    min_ice: int = 2
    ice_ratio: tuple = (0.05, 0.3)
    ice_s: tuple = (1.0, 5.0)
    ice_min_speed: float = 2.0
    spin_per_km: float = 1.0
    min_spin: int = 2
    spin_speed: tuple = (0.5, 3.0)
    spin_s: tuple = (0.5, 2.0)
    spin_min_turn_rate: float = 0.15
    min_gap_s: float = 5.0


@dataclass
class WheelSlip:
    """Per-wheel slip on the time grid: ``long_ratio`` / ``long_add`` (N,) as in :class:`Slip` and
    ``kind`` (N,) int8 into SLIP_KINDS, per wheel name; ``episodes`` (kind, wheel, t_start, t_end, ...)."""
    long_ratio: dict
    long_add: dict
    kind: dict
    episodes: list = field(default_factory=list)

    def mark(self, wheel: str, mask, kind: str):
        code = SLIP_KINDS.index(kind)
        up = mask & (_SEVERITY[code] > _SEVERITY[self.kind[wheel]])
        self.kind[wheel][up] = code


def most_severe(kinds) -> np.ndarray:
    """Element-wise most severe of several int8 SLIP_KINDS arrays (lock > spin > lateral > longitudinal)."""
    kinds = np.stack([np.asarray(k, np.int8) for k in kinds])
    return np.take_along_axis(kinds, np.argmax(_SEVERITY[kinds], axis=0)[None], axis=0)[0]


def wheel_slip(ps: PathState, rng: np.random.Generator, names, inner_rear: dict, kinds=(),
               p: WheelSlipParams | None = None) -> WheelSlip:
    """Single-wheel slip of ``kinds`` ('ice', 'inner_spin') for the wheels ``names``; ``inner_rear``
    maps +1 (a left turn) / -1 (a right turn) to the wheel that is the inner rear one."""
    p = p or WheelSlipParams()
    t, n = ps.t, len(ps.t)
    dt = float(t[1] - t[0])
    out = WheelSlip({k: np.zeros(n) for k in names}, {k: np.zeros(n) for k in names},
                    {k: np.zeros(n, np.int8) for k in names})
    busy = []
    if "ice" in kinds:
        s0, s1 = _runs(ps.u > p.ice_min_speed)
        want = _want(ps, p.ice_per_km, p.min_ice)
        runs = [(a, b) for a, b in zip(s0, s1) if (b - a) * dt > p.ice_s[0] + 0.2]
        for _ in range(20 * want):                 # loop over tries (a few dozen)
            if len([e for e in out.episodes if e["kind"] == "ice"]) >= want or not runs:
                break
            a, b = runs[int(rng.integers(len(runs)))]
            dur = float(min(rng.uniform(*p.ice_s), (b - a) * dt - 0.2))
            t0 = float(t[a] + 0.1 + rng.uniform(0.0, (b - a) * dt - 0.2 - dur))
            wheel = names[int(rng.integers(len(names)))]
            ratio = float(rng.uniform(*p.ice_ratio)) * float(rng.choice([-1.0, 1.0]))
            if any(t0 < y + p.min_gap_s and t0 + dur > x - p.min_gap_s for x, y in busy):
                continue
            f, _ = _sin2_window(t, t0, dur)
            out.long_ratio[wheel] += ratio * f
            out.mark(wheel, f > 0, "longitudinal")
            busy.append((t0, t0 + dur))
            out.episodes.append({"kind": "ice", "wheel": wheel, "t_start": t0, "t_end": t0 + dur, "ratio": ratio})
    if "inner_spin" in kinds:
        cands = _turn_apexes(ps, 2.0, p.spin_min_turn_rate, p.spin_s[0] / 2, dt)
        want = _want(ps, p.spin_per_km, p.min_spin)
        placed = 0
        for i in rng.permutation(len(cands)):      # loop over candidate turns (a few dozen)
            if placed >= want:
                break
            apex, room = cands[i]
            dur = float(min(rng.uniform(*p.spin_s), 2 * room))
            t0 = float(t[apex] - dur / 2)
            amp = float(rng.uniform(*p.spin_speed))
            if any(t0 < y + p.min_gap_s and t0 + dur > x - p.min_gap_s for x, y in busy):
                continue
            wheel = inner_rear[1 if ps.omega_path[apex] > 0 else -1]
            f, _ = _sin2_window(t, t0, dur)
            out.long_add[wheel] += amp * f
            out.mark(wheel, f > 0, "spin")
            busy.append((t0, t0 + dur))
            placed += 1
            out.episodes.append({"kind": "inner_spin", "wheel": wheel, "t_start": t0, "t_end": t0 + dur,
                                 "peak_mps": amp, "apex_yaw_rate": float(ps.omega_path[apex])})
    out.episodes.sort(key=lambda e: e["t_start"])
    return out
