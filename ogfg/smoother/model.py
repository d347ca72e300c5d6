"""The smoother's factor graph for one drive: keyframes, preintegrations, factor groups, start values.

The state frame is the **GT/IMU frame** (Boreas: Applanix), so the accelerometer, GNSS and the
outputs need no lever arms; the wheel factor carries the calibrated wheel pose ``T_gt_wheel``.
World frame = OG's odometry frame (the wheel frame at the first sample), so with only wheel+gyro
factors the solution *is* OG (tests/test_smoother.py checks <= 1e-9 m).

Factors (``SmootherOptions`` switches them):

* wheel+gyro (X_i, X_j, B_i, U_i): preintegrated OG motion, first-order bias and slip corrections;
* bias random walk (B_i, B_i+1); prior on B_0 at OG's initial estimate; zero-rate priors on B at
  standstill (the gyro then measures the bias), robust: a standstill can be wrong;
* accelerometer (X_i, V_i, X_j, V_j, B_i, A_i) with an accel-bias random walk, on the horizontal
  kinematic acceleration of the IMU alignment (gravity, tilt, axes and grade from the data), or,
  without a usable accelerometer, the motion prior (white-noise acceleration) on (X_i, V_i, X_j, V_j);
* non-holonomic: the lateral velocity of the wheel point equals the slip state U_lat (or 0);
* zero velocity: V = 0 at standstill (:mod:`ogfg.standstill`: every sensor agrees), robust;
* slip prior U_i ~ 0: **the robust factor** (Cauchy/Huber/... or GNC): an interval whose wheel
  disagrees with the redundant information gets a non-zero slip and a low weight (the slip flag);
* GNSS position fixes (optional), robust;
* several wheels (``Drive.wheels`` with known poses; ``SmootherOptions.wheels``): each wheel's rolling
  distance minus the wheels' mean against the same contrast predicted from (X_i, X_j) and the wheel
  poses (:mod:`factors.wheels`) -- the yaw from the wheel difference competes with the gyro, the
  distances with each other. OG's wheel (their mean) stays in the wheel+gyro factor, so no rotation
  is counted twice. Each wheel has its own forward slip state W_i (robust zero prior per wheel, group
  ``wheels:<name>``: the wheel's slip flag); the contrasts see W_i - mean(W), OG's mean wheel
  mean(W) (which replaces U's forward component), so a flagged wheel drops out of the distance and
  the others carry it -- where which wheel slips is observable (three or more wheels, or an
  accelerometer / GNSS); else (a pair without a distance reference, or no slip states) the contrasts
  are robust themselves and flag the pair.
Without redundancy (no accelerometer/motion prior/GNSS) the graph is a tree with zero residual:
the observability report says so and no slip state is created.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial

import numpy as np

from factors import imu2d, se2
from factors import preintegration as P
from factors import wheel_gyro
from factors import wheels as W

from ..drive import Drive
from ..og import OdometrySteps
from .problem import FactorGroup, Layout, Problem, State


@dataclass
class SmootherOptions:
    """Switches and noise parameters (units in brackets; defaults in the README's smoother section)."""
    keyframe_period_s: float = 0.1
    accel: bool | None = None          # None: use the accelerometer when the drive has one
    motion_prior: bool | None = None   # None: when there is no accelerometer
    nhc: bool = True
    zupt: bool = True
    slip_state: bool = True
    robust: str = "gnc"                # gnc | cauchy | huber | ... | none (applies to slip prior, GNSS, NHC w/o slip)
    robust_k: float | None = None      # M-estimator tuning constant on the whitened norm (None: chi2 gate)
    fix_bias: bool = False             # hold the gyro bias at OG's estimate (OG special case)
    gnss: object = None                # None, or (stamps ns (M,), xy (M, 2) in the world, sigma_m) position fixes
    gnss_velocity: object = None       # None, or (stamps ns (M,), v (M, 2) in the world, sigma_mps) velocity fixes
    # wheel / gyro noise (factors.preintegration.StepNoise: densities, independent of the sample rate)
    sigma_gyro: float | None = None    # gyro white noise [rad/s/sqrt(Hz)]; None: measured at standstill
                                       # (ogfg.standstill.noise_density), else StepNoise's default
    sigma_bias_rw: float = 2e-6        # gyro bias random walk [rad/s/sqrt(s)] (MEMS in-run drift ~1e-6)
    sigma_bias0: float = 3e-4          # prior on the first bias around OG's estimate [rad/s]
    sigma_dist: float = P.StepNoise.sigma_dist    # slip-free wheel distance noise density [m/sqrt(m)]
    sigma_lat: float = P.StepNoise.sigma_lat      # lateral wheel noise density [m/sqrt(m)]
    sigma_quant: float | None = None   # encoder quantisation [m] (None: m_per_count / sqrt(12))
    # accelerometer / motion
    sigma_accel: float | None = None   # accel white noise incl. vibration and model error [m/s^2/sqrt(Hz)];
                                       # None: the larger of the floor (accel_floor) and the standstill measurement
    sigma_accel_bias_rw: float = 5e-3  # [m/s^2/sqrt(s)]: also absorbs slowly varying tilt-compensation errors of
                                       # gravity-included MEMS IMUs (which would otherwise pull the gyro bias;
                                       # experiments/table_robustness.py: 1e-3 .. 2e-2 compared)
    sigma_accel_bias0: float = 0.1     # [m/s^2]
    motion_q: float = 2.0              # motion-prior acceleration PSD [m^2/s^3]
    sigma_nhc: float = 0.05            # lateral velocity at the wheel [m/s]
    sigma_zupt: float = 0.01           # velocity at standstill [m/s]
    sigma_slip: float = 0.03           # slip velocity prior [m/s] (slip-free jitter; gate 3.03 sigma = 0.09 m/s)
    wheels: bool = True                # several wheels with known poses: a robust contrast factor per wheel
    gnss_lever: tuple = (0.0, 0.0)     # antenna in the GT frame [m]
    gnss_robust: str = "huber"         # GNSS kernel: convex by default, so fixes are never dropped from a poor
                                       # start (a redescending kernel or GNC rejects them when the wheel is stiff)
    gnss_velocity_robust: str = "none"  # Doppler velocities are precise and rarely outliers; a robust kernel on
                                        # them lets them lose against a sliding wheel (measured: no drift found)
    zero_rate_robust: str = "huber"    # zero-rate kernel (k: the chi2 gate): convex and weight 1 inside the gate
                                       # -- GNC's Geman-McClure weights inliers at 1-2 sigma 0.75-0.56, which
                                       # starved the gyro bias of its standstill information (consumer IMU,
                                       # hills: smoothed 1.28x OG -> 1.09x); a wrong stop (a slide) pulls the bias
                                       # only boundedly (measured: every lock of a drift called a stop, 0.085 %).
                                       # Zero velocity keeps ``robust``: under Huber the same wrong stops gave
                                       # 2.09 %. "none" (or robust="none") disables


@dataclass
class Model:
    drive: Drive
    steps: OdometrySteps
    options: SmootherOptions
    kf: np.ndarray                  # keyframe step indices (K+1,)
    stamps: np.ndarray              # keyframe stamps (K+1,) int64 ns
    pre: P.Preintegrated
    accel: imu2d.AccelPreintegrated | None
    problem: Problem
    init: State
    redundancy: list = field(default_factory=list)
    still: np.ndarray | None = None  # (K,) interval at standstill
    notes: list = field(default_factory=list)   # decisions taken while building (report lines)
    og: object = None                # the OGResult the model was built from (ogfg.smoother.build)
    timings: dict = field(default_factory=dict)

    def graph(self):
        """ogfg's factors as a ``gtsam.NonlinearFactorGraph`` of CustomFactors (one per instance, the
        same numpy math as the fast path; :mod:`ogfg.smoother.gtsam_factors`), for gtsam's own
        optimizers on small drives or to combine with other gtsam code."""
        import gtsam

        from .gtsam_factors import custom_factors
        g = gtsam.NonlinearFactorGraph()
        for grp in self.problem.groups:
            for f in custom_factors(grp, self.problem.layout, self.init):
                g.add(f)
        return g

    def values(self):
        """The initial values (OG) as a ``gtsam.Values`` on the smoother's keys."""
        from .keys import state_values
        return state_values(self.init, self.problem.layout)

    @property
    def T_gw(self) -> np.ndarray:
        return np.asarray(self.drive.calib.T_gt_wheel, float)


def _sqrt_info(cov) -> np.ndarray:
    """W with W^T W = cov^-1 (inverse of the Cholesky factor), for stacks (N, d, d)."""
    L = np.linalg.cholesky(cov)
    return np.linalg.inv(L)


def _diag_sqrt_info(n, sigmas) -> np.ndarray:
    s = np.broadcast_to(np.asarray(sigmas, float), (n, np.size(sigmas)) if np.ndim(sigmas) else (n, 1))
    W = np.zeros((n, s.shape[1], s.shape[1]))
    idx = np.arange(s.shape[1])
    W[:, idx, idx] = 1.0 / s
    return W


def redundancy_sources(opt: SmootherOptions, drive: Drive) -> list[str]:
    out = []
    if opt.accel:
        out.append("accelerometer")
    if opt.motion_prior:
        out.append("motion prior")
    if opt.nhc and (opt.accel or opt.motion_prior):
        out.append("non-holonomic constraint")
    if opt.gnss is not None:
        out.append("GNSS")
    if opt.gnss_velocity is not None and (opt.accel or opt.motion_prior):
        out.append("GNSS velocity")
    if opt.wheels and contrast_wheels(drive):
        out.append(f"{len(drive.wheels)} wheels")
    return out


def _wheel_slip_states(opt: SmootherOptions, drive: Drive, use_U: bool) -> int:
    """Number of per-wheel slip states: one per wheel when *which* wheel slips is observable -- three
    or more wheels (the others outvote one), or a distance reference beside the wheels (accelerometer,
    GNSS); else 0 and the contrasts are robust themselves (two wheels and a gyro only say *that* the
    pair disagrees: a slip state per wheel then puts the whole slip on one of them, at random, and
    was measured worse than OG's mean wheel: 0.28 % vs 0.18 % with the motion prior)."""
    n = len(contrast_wheels(drive)) if (opt.wheels and use_U) else 0
    reference = bool(opt.accel) or opt.gnss is not None or opt.gnss_velocity is not None
    return n if n >= 3 or (n >= 2 and reference) else 0


def contrast_wheels(drive: Drive) -> tuple:
    """The individual wheels the contrast factors use: two or more, every pose known."""
    w = drive.wheels
    return w if len(w) >= 2 and all(x.T_gt_wheel is not None for x in w) else ()


def resolve_options(opt: SmootherOptions, steps: OdometrySteps) -> tuple[SmootherOptions, list[str]]:
    """Options with ``accel`` / ``motion_prior`` decided: the accelerometer only when the IMU
    alignment (:mod:`ogfg.imu_alignment`) found it usable (gravity, tilt and axes known, fit to the
    wheel good); else the motion prior, and a report line saying why."""
    from dataclasses import replace
    al = steps.alignment
    usable = al is not None and al.usable
    notes = []
    if opt.accel is not False and al is not None and al.gravity_included is not None and not usable:
        notes.append("accelerometer not used (see above): motion prior instead")
    elif opt.accel and al is not None and al.gravity_included is None and al.accel_gt is None:
        notes.append("accelerometer requested but the IMU has none usable: motion prior instead")
    accel = usable if opt.accel is None else bool(opt.accel and usable)
    mp = (not accel) if opt.motion_prior is None else bool(opt.motion_prior)
    return replace(opt, accel=accel, motion_prior=mp and not accel), notes


#: the accelerometer factor's noise floor [m/s^2/sqrt(Hz)]: besides white noise it absorbs what the
#: planar model leaves out (lever arms, tilt-filter and grade errors, road vibration while driving), none
#: of which a standstill shows. A stream with gravity removed upstream (an INS's own attitude: Boreas
#: imu.csv) has no tilt-filter or grade errors, so its floor is half (experiments/table_robustness.py,
#: realistic preset, session 7: locked drifts smoothed 0.090 / 0.067 -> 0.063 / 0.057 %, drifts 0.072 /
#: 0.091 -> 0.066 / 0.061 %; the gravity-including consumer preset got worse with a lower floor)
SIGMA_ACCEL_MIN = 0.02
SIGMA_ACCEL_MIN_GRAVITY_FREE = 0.01


def accel_floor(alignment) -> float:
    """The accelerometer noise floor for this stream: ``SIGMA_ACCEL_MIN_GRAVITY_FREE`` when the data say
    gravity was removed upstream (``ImuAlignment.gravity_included`` False), else ``SIGMA_ACCEL_MIN``."""
    gravity_free = alignment is not None and alignment.gravity_included is False
    return SIGMA_ACCEL_MIN_GRAVITY_FREE if gravity_free else SIGMA_ACCEL_MIN


def measured_noise(opt: SmootherOptions, drive: Drive, steps: OdometrySteps) -> tuple[SmootherOptions, list[str]]:
    """``sigma_gyro`` / ``sigma_accel`` left at None are measured on the drive's standstill samples
    (:func:`ogfg.standstill.noise_density`: a real robot's gyro is 4x noisier than a car IMU's datasheet
    value, and trusting the datasheet made the covariances 100x overconfident)."""
    from dataclasses import replace

    from ..standstill import noise_density
    notes = []
    st = steps.standstill
    mask = st.mask if st is not None else np.zeros(len(drive.imu), bool)
    yaw = steps.alignment.yaw_rate if steps.alignment is not None else drive.imu.yaw_rate
    if opt.sigma_gyro is None:
        g = noise_density(drive.imu.stamps, yaw, mask)
        if g is None:
            g = P.StepNoise.sigma_gyro
            notes.append(f"no standstill of >= 0.5 s: gyro noise density assumed {g:.1e} rad/s/sqrt(Hz)")
        else:
            g = max(g, 1e-6)
            notes.append(f"gyro noise density measured at standstill: {g:.2e} rad/s/sqrt(Hz)")
        opt = replace(opt, sigma_gyro=g)
    if opt.sigma_accel is None:
        a = None
        if opt.accel and steps.alignment is not None and steps.alignment.accel_gt is not None:
            a = noise_density(drive.imu.stamps, steps.alignment.accel_gt, mask)
        floor = accel_floor(steps.alignment)
        opt = replace(opt, sigma_accel=max(floor, a or 0.0))
        if a is not None:
            notes.append(f"accelerometer noise density measured at standstill: {a:.2e} m/s^2/sqrt(Hz) "
                         f"(factor uses {opt.sigma_accel:.2e}, floor {floor:g}"
                         f"{' for a stream with gravity removed' if floor == SIGMA_ACCEL_MIN_GRAVITY_FREE else ''})")
    return opt, notes


@dataclass
class _Ctx:
    """What every sensor's factor groups need: the drive, its steps, options, keyframes, preintegration."""
    drive: Drive
    steps: OdometrySteps
    opt: SmootherOptions
    kf: np.ndarray
    stamps: np.ndarray
    pre: P.Preintegrated
    init: State
    still: np.ndarray
    use_V: bool
    use_U: bool
    redundant: bool
    use_W: bool = False            # per-wheel slip states (several wheels with slip states)

    @property
    def K(self) -> int:
        return len(self.pre)

    @property
    def idx(self) -> np.ndarray:
        return np.arange(self.K)

    @property
    def robust(self):
        return self.opt.robust if self.opt.robust != "none" else None

    @property
    def zero_rate_robust(self):
        """Kernel of the zero-rate factors: none when the whole model is Gaussian."""
        k = self.opt.zero_rate_robust
        return None if self.opt.robust == "none" or k == "none" else k

    @property
    def T_gw(self) -> np.ndarray:
        return np.asarray(self.drive.calib.T_gt_wheel, float).copy()


def build_model(drive: Drive, steps: OdometrySteps, options: SmootherOptions | None = None) -> Model:
    """The drive's keyframes, preintegration, start values and factor groups (one function per sensor
    below: wheel+gyro, gyro bias, accelerometer or motion prior, slip, GNSS, gauge)."""
    opt, notes = resolve_options(options or SmootherOptions(), steps)
    opt, noise_notes = measured_noise(opt, drive, steps)
    notes = noise_notes + notes
    red = redundancy_sources(opt, drive)
    extra = []
    if opt.gnss is not None:
        extra.append(np.asarray(opt.gnss[0], np.int64))
    if opt.gnss_velocity is not None:
        extra.append(np.asarray(opt.gnss_velocity[0], np.int64))
    kf = P.keyframes_by_time(steps.stamps, opt.keyframe_period_s)
    if extra:
        kf = np.unique(np.concatenate([kf, P.keyframes_at_stamps(steps.stamps, np.concatenate(extra))]))
    quant = opt.sigma_quant if opt.sigma_quant is not None else drive.calib.m_per_count / np.sqrt(12.0)
    noise = P.StepNoise(sigma_dist=opt.sigma_dist, sigma_lat=opt.sigma_lat, sigma_quant=quant,
                        sigma_gyro=opt.sigma_gyro)
    pre = P.preintegrate(steps.d, steps.dtheta_raw, steps.dt, steps.bias, kf, noise=noise, lateral=steps.lateral)
    K = len(pre)
    stamps = steps.stamps[kf]
    T_wg = se2.inverse(np.asarray(drive.calib.T_gt_wheel, float))

    use_V = bool(opt.accel or opt.motion_prior)
    use_U = bool(opt.slip_state and red)
    n_w = _wheel_slip_states(opt, drive, use_U)
    free = ["X"] + (["V"] if use_V else []) + ([] if opt.fix_bias else ["B"]) + \
        (["A"] if opt.accel else []) + (["U"] if use_U else []) + (["W"] if n_w else [])
    layout = Layout(K + 1, free, {"W": n_w})

    # start values: OG (the preintegrated chain) in the GT frame
    init = State.zeros(K + 1, n_w)
    init.X = se2.compose(pre.chain(), T_wg)              # wheel frame chain, odom world = first wheel pose
    init.B = np.concatenate([pre.b_ref, pre.b_ref[-1:]])
    if use_V:
        tk = (stamps - stamps[0]) * 1e-9
        vw = np.gradient(init.X[:, :2], tk, axis=0) if K > 1 else np.zeros((K + 1, 2))
        init.V = se2.rotate(-init.X[:, 2], vw)

    c = _Ctx(drive, steps, opt, kf, stamps, pre, init, _still_intervals(steps.still, kf), use_V, use_U, bool(red),
             n_w > 0)
    groups = _wheel_groups(c) + _multiwheel_groups(c) + _bias_groups(c)
    acc = None
    if use_V:
        acc, g = _accel_groups(c)
        groups += g
    groups += _slip_groups(c) + _gnss_groups(c) + _gauge_groups(c)
    return Model(drive, steps, opt, kf, stamps, pre, acc, Problem(layout, groups), init, red, c.still, notes)


def _wheel_groups(c: _Ctx) -> list[FactorGroup]:
    """Preintegrated wheel + gyro motion (X_i, X_j, B_i, U_i); robust itself only without a slip state."""
    opt, pre = c.opt, c.pre
    wheel_robust = opt.robust if (not c.use_U and c.redundant and opt.robust != "none") else None
    return [_group("wheel", 3, c.idx, partial(_wheel_fn, T_gw=c.T_gw, use_U=c.use_U, use_W=c.use_W), _sqrt_info(pre.cov),
                   wheel_robust, opt, dT=pre.dT, J_b=pre.J_b, J_slip=pre.J_slip, b_ref=pre.b_ref)]


def _multiwheel_groups(c: _Ctx) -> list[FactorGroup]:
    """Every individual wheel's contrast (its distance minus the wheels' mean) per interval. With
    per-wheel slip states: one Gaussian N-dim contrast factor (X_i, X_j, W_i) per interval plus a
    robust zero prior on each wheel's slip (``wheels:<name>``: its weight is that wheel's slip flag);
    without: one robust 1-D contrast group per wheel (``wheels:<name>``). Noise: the wheel distance
    density ``sigma_dist`` over the mean distance plus the quantisation of both ends, the same for
    every wheel (which makes the N contrast rows exact, :func:`factors.wheels.contrasts`)."""
    wheels = contrast_wheels(c.drive) if c.opt.wheels else ()
    if not wheels:
        return []
    t0 = int(c.stamps[0])
    q = (c.stamps - t0).astype(float)
    d = np.column_stack([w.m_per_count * np.diff(np.interp(q, (w.encoder.stamps - t0).astype(float),
                                                           w.encoder.counts.astype(float))) for w in wheels])
    quant = np.mean([w.m_per_count for w in wheels]) / np.sqrt(12.0) if c.opt.sigma_quant is None else c.opt.sigma_quant
    sig = np.sqrt(c.opt.sigma_dist ** 2 * np.abs(d).mean(axis=1) + 2.0 * quant ** 2)
    G = np.array([w.T_gt_wheel for w in wheels], float)
    meas = W.contrasts(d)
    if not c.use_W:
        return [_group(f"wheels:{w.name}", 1, c.idx, partial(_contrast_fn, G=G, wheel=i), (1.0 / sig)[:, None, None],
                       c.robust, c.opt, contrast=meas[:, i:i + 1]) for i, w in enumerate(wheels)]
    n, opt = len(wheels), c.opt
    out = [_group("wheel_contrast", n, c.idx, partial(_contrast_fn, G=G, wheel=None),
                  np.eye(n)[None] / sig[:, None, None], None, opt, contrast=meas, duration=c.pre.duration)]
    out += [_group(f"wheels:{w.name}", 1, c.idx, partial(_wheel_slip_prior_fn, wheel=i),
                   np.full((c.K, 1, 1), 1.0 / opt.sigma_slip), c.robust, opt) for i, w in enumerate(wheels)]
    out.append(_group("wheels_last", n, [c.K], partial(_prior_fn, block="W"), _diag_sqrt_info(1, [opt.sigma_slip] * n),
                      None, opt, target=np.zeros((1, n))))
    return out


def _contrast_fn(s: State, kf, D, jac, G, wheel):
    """Predicted minus measured contrast of one wheel (``wheel`` index), or of all wheels (None, with
    their slip states: a wheel slipping by W_i counts W_i T more than it rolls)."""
    out = W.rolling_distances(s.X[kf], s.X[kf + 1], G, jac)
    d = out[0] if jac else out
    sel = slice(None) if wheel is None else slice(wheel, wheel + 1)
    r = (d - d.mean(axis=1, keepdims=True))[:, sel] - D["contrast"]
    if wheel is None:
        w = s.W[kf]
        r = r + (w - w.mean(axis=1, keepdims=True)) * D["duration"][:, None]
    if not jac:
        return r
    J0, J1 = out[1], out[2]
    H = {("X", 0): (J0 - J0.mean(axis=1, keepdims=True))[:, sel],
         ("X", 1): (J1 - J1.mean(axis=1, keepdims=True))[:, sel]}
    if wheel is None:
        n = G.shape[0]
        H[("W", 0)] = (np.eye(n) - 1.0 / n)[None] * D["duration"][:, None, None]
    return r, H


def _wheel_slip_prior_fn(s: State, kf, D, jac, wheel):
    r = s.W[kf, wheel:wheel + 1]
    if not jac:
        return r
    H = np.zeros((len(kf), 1, s.W.shape[1]))
    H[:, 0, wheel] = 1.0
    return r, {("W", 0): H}


def _bias_groups(c: _Ctx) -> list[FactorGroup]:
    """Gyro bias: random walk, a prior at OG's initial estimate, zero-rate at standstill (robust)."""
    opt, pre = c.opt, c.pre
    if opt.fix_bias:
        return []
    sig_rw = opt.sigma_bias_rw * np.sqrt(np.maximum(pre.duration, 1e-6))
    out = [_group("bias_rw", 1, c.idx, partial(_between_fn, block="B"), (1.0 / sig_rw)[:, None, None], None, opt),
           _group("bias_prior", 1, [0], partial(_prior_fn, block="B"), np.full((1, 1, 1), 1.0 / opt.sigma_bias0),
                  None, opt, target=c.init.B[:1, None])]
    if opt.zupt and c.still.any():
        si = np.flatnonzero(c.still)
        T = pre.duration[si]
        rate = np.add.reduceat(c.steps.dtheta_raw, c.kf[:-1])[si] / np.maximum(T, 1e-9)  # gyro = bias at rest
        # a standstill is a measurement that can be wrong (a missed slide): robust, like the slip prior
        out.append(_group("zero_rate", 1, si, partial(_prior_fn, block="B"),
                          (np.sqrt(np.maximum(T, 1e-9)) / opt.sigma_gyro)[:, None, None], c.zero_rate_robust, opt,
                          target=rate[:, None]))
    return out


def _accel_groups(c: _Ctx):
    """Accelerometer preintegration (or the motion prior) with its bias, the non-holonomic constraint and
    zero velocity at standstill. Returns (the accelerometer preintegration, groups)."""
    opt, pre, drive, steps = c.opt, c.pre, c.drive, c.steps
    if opt.accel:
        a = steps.alignment.accel_gt            # gravity, tilt and axes removed, GT frame
        tg = (drive.imu.stamps - steps.stamps[0]).astype(float)
        ts = (steps.stamps - steps.stamps[0]).astype(float)
        f = np.column_stack([np.interp(ts, tg, a[:, 0]), np.interp(ts, tg, a[:, 1])])
        acc = imu2d.preintegrate_accel(steps.dtheta_raw, steps.dt, f, c.kf, b_lin=pre.b_lin, sigma_a=opt.sigma_accel)
    else:
        acc = imu2d.motion_prior(pre.duration, opt.motion_q)
    out = [_group("accel" if opt.accel else "motion_prior", 4, c.idx, partial(_accel_fn, with_bias=bool(opt.accel)),
                  _sqrt_info(acc.cov), None, opt,
                  **{f: getattr(acc, f) for f in ("dv", "dp", "Jv_a", "Jp_a", "Jv_b", "Jp_b", "b_ref", "a_ref",
                                                 "duration")}),
           _group("velocity_prior", 2, [0], partial(_prior_fn, block="V"), _diag_sqrt_info(1, [10.0, 10.0]), None,
                  opt, target=c.init.V[:1])]
    if opt.accel:
        sig = opt.sigma_accel_bias_rw * np.sqrt(np.maximum(pre.duration, 1e-6))
        out.append(_group("accel_bias_rw", 2, c.idx, partial(_between_fn, block="A"), np.eye(2)[None] / sig[:, None, None],
                          None, opt))
        out.append(_group("accel_bias_prior", 2, [0], partial(_prior_fn, block="A"),
                          _diag_sqrt_info(1, [opt.sigma_accel_bias0] * 2), None, opt, target=np.zeros((1, 2))))
    # non-holonomic: lateral velocity of the wheel point (= the slip state U_lat when there is one),
    # beyond the cornering compliance's C u^2 omega (the interval's mean of OdometrySteps.lateral)
    if opt.nhc:
        yaw_rate = steps.alignment.yaw_rate if steps.alignment is not None else drive.imu.yaw_rate
        w_kf = np.interp((c.stamps - drive.imu.stamps[0]).astype(float),
                         (drive.imu.stamps - drive.imu.stamps[0]).astype(float), yaw_rate)
        lat = steps.lateral
        comp = (np.zeros(c.K) if lat is None else
                np.add.reduceat(lat[c.kf[0]:c.kf[-1]], c.kf[:-1] - c.kf[0]) / np.maximum(pre.duration, 1e-9))
        out.append(_group("nhc", 1, c.idx, partial(_nhc_fn, T_gw=c.T_gw, use_U=c.use_U),
                          np.full((c.K, 1, 1), 1.0 / opt.sigma_nhc), None if c.use_U else c.robust, opt,
                          omega=w_kf[:-1], compliance_mps=comp))
    if opt.zupt and c.still.any():
        si = np.flatnonzero(c.still)
        zk = np.unique(np.concatenate([si, si + 1]))
        out.append(_group("zero_velocity", 2, zk, partial(_prior_fn, block="V"),
                          _diag_sqrt_info(len(zk), [opt.sigma_zupt] * 2), c.robust, opt, target=np.zeros((len(zk), 2))))
    return acc, out


def _slip_groups(c: _Ctx) -> list[FactorGroup]:
    """The robust zero prior on the slip velocity: an interval whose wheel disagrees gets a low weight."""
    if not c.use_U:
        return []
    K, opt = c.K, c.opt
    return [_group("slip", 2, c.idx, partial(_prior_fn, block="U"), _diag_sqrt_info(K, [opt.sigma_slip] * 2),
                   c.robust, opt, target=np.zeros((K, 2))),
            _group("slip_last", 2, [K], partial(_prior_fn, block="U"), _diag_sqrt_info(1, [opt.sigma_slip] * 2),
                   None, opt, target=np.zeros((1, 2)))]


def _gnss_groups(c: _Ctx) -> list[FactorGroup]:
    """GNSS position fixes (Huber by default) and velocity fixes (with a velocity state)."""
    opt, out = c.opt, []
    if opt.gnss is not None:
        g_st, g_xy, g_sig = opt.gnss
        gk, first = _nearest_keyframes(np.asarray(g_st, np.int64), c.stamps)
        out.append(_group("gnss", 2, gk, partial(_gnss_fn, lever=np.asarray(opt.gnss_lever, float)),
                          _diag_sqrt_info(len(gk), [float(g_sig)] * 2),
                          opt.gnss_robust if opt.gnss_robust != "none" else None, opt,
                          z=np.asarray(g_xy, float)[first]))
    if opt.gnss_velocity is not None and c.use_V:
        v_st, v_w, v_sig = opt.gnss_velocity
        vk, first = _nearest_keyframes(np.asarray(v_st, np.int64), c.stamps)
        out.append(_group("gnss_velocity", 2, vk, _gnss_velocity_fn, _diag_sqrt_info(len(vk), [float(v_sig)] * 2),
                          opt.gnss_velocity_robust if opt.gnss_velocity_robust != "none" else None, opt,
                          z=np.asarray(v_w, float)[first]))
    return out


def _gauge_groups(c: _Ctx) -> list[FactorGroup]:
    """The gauge: a tight prior on the first pose (odometry has no absolute frame)."""
    return [_group("pose_prior", 3, [0], _pose_prior_fn, _diag_sqrt_info(1, [1e-6, 1e-6, 1e-7]), None, c.opt,
                   target=c.init.X[:1])]


# ----------------------------------------------------------------------------- factor functions
# Each takes (state, kf (N,), data dict of (N, ...) arrays, jacobians) -> r or (r, {(block, off): H}).

def _wheel_fn(s: State, kf, D, jac, T_gw, use_U, use_W=False):
    """OG's (mean) wheel + gyro; its slip velocity is U, or (mean(W), U_lat) with per-wheel slips."""
    phi = D["J_b"] * (s.B[kf] - D["b_ref"])[:, None]
    if use_U:
        u = slip_velocity(s, use_W)[kf]
        phi = phi + np.einsum("kij,kj->ki", D["J_slip"], u)
    out = wheel_gyro.residuals(s.X[kf], s.X[kf + 1], phi, D["dT"], T_gw, jacobians=jac)
    if not jac:
        return out
    e, Hi, Hj, Hphi = out
    H = {("X", 0): Hi, ("X", 1): Hj, ("B", 0): Hphi @ D["J_b"][:, :, None]}
    if use_U:
        Hu = Hphi @ D["J_slip"]
        if use_W:
            n = s.W.shape[1]
            H[("W", 0)] = np.repeat(Hu[:, :, :1] / n, n, axis=2)
            Hu[:, :, 0] = 0.0                      # U's forward part: replaced by mean(W)
        H[("U", 0)] = Hu
    return e, H


def slip_velocity(s: State, use_W: bool) -> np.ndarray:
    """(K+1, 2) slip velocity of OG's wheel (forward, lateral) [m/s]: U, with the forward component
    the wheels' mean slip when there are per-wheel slip states."""
    if not use_W:
        return s.U
    return np.column_stack([s.W.mean(axis=1), s.U[:, 1]])


def _accel_fn(s: State, kf, D, jac, with_bias):
    pre = imu2d.AccelPreintegrated(D["dv"], D["dp"], D["Jv_a"], D["Jp_a"], D["Jv_b"], D["Jp_b"], D["b_ref"],
                                   D["a_ref"], D["duration"], None)
    out = imu2d.residual(s.X[kf], s.V[kf], s.X[kf + 1], s.V[kf + 1], s.B[kf], s.A[kf], pre, jac)
    if not jac:
        return out
    r, H = out
    Hd = {("X", 0): H["Xi"], ("V", 0): H["Vi"], ("X", 1): H["Xj"], ("V", 1): H["Vj"]}
    if with_bias:
        Hd[("B", 0)] = H["b"]
        Hd[("A", 0)] = H["a"]
    return r, Hd


def _nhc_fn(s: State, kf, D, jac, T_gw, use_U):
    px, py, yw = T_gw
    lat = np.array([-np.sin(yw), np.cos(yw)])         # the wheel's lateral axis in the GT frame
    lev = np.array([-py, px]) @ lat                   # (omega x p) . lat = omega * lev
    r = (s.V[kf] @ lat + (D["omega"] - s.B[kf]) * lev - D["compliance_mps"])[:, None]
    if use_U:
        r = r - s.U[kf, 1:2]
    if not jac:
        return r
    n = len(kf)
    H = {("V", 0): np.tile(lat[None, None, :], (n, 1, 1)), ("B", 0): np.full((n, 1, 1), -lev)}
    if use_U:
        H[("U", 0)] = np.tile(np.array([[[0.0, -1.0]]]), (n, 1, 1))
    return r, H


def _gnss_fn(s: State, kf, D, jac, lever):
    X = s.X[kf]
    Rl = se2.rotate(X[:, 2], lever)
    r = X[:, :2] + Rl - D["z"]
    if not jac:
        return r
    c, sn = np.cos(X[:, 2]), np.sin(X[:, 2])
    H = np.zeros((len(kf), 2, 3))
    H[:, 0, 0], H[:, 0, 1], H[:, 1, 0], H[:, 1, 1] = c, -sn, sn, c
    H[:, 0, 2], H[:, 1, 2] = -Rl[:, 1], Rl[:, 0]
    return r, {("X", 0): H}


def _gnss_velocity_fn(s: State, kf, D, jac):
    """World-frame velocity fix: R(theta) V - z."""
    X, V = s.X[kf], s.V[kf]
    RV = se2.rotate(X[:, 2], V)
    r = RV - D["z"]
    if not jac:
        return r
    c, sn = np.cos(X[:, 2]), np.sin(X[:, 2])
    HX = np.zeros((len(kf), 2, 3))
    HX[:, 0, 2], HX[:, 1, 2] = -RV[:, 1], RV[:, 0]
    HV = np.stack([np.stack([c, -sn], -1), np.stack([sn, c], -1)], -2)
    return r, {("X", 0): HX, ("V", 0): HV}


def _nearest_keyframes(q, stamps):
    """(keyframe index, index into q) of the fixes inside the keyframe span, one fix per keyframe
    (keyframes were placed at the nearest merged stamps of the fixes)."""
    inside = np.flatnonzero((q >= stamps[0]) & (q <= stamps[-1]))
    qq = q[inside]
    j = np.clip(np.searchsorted(stamps, qq), 1, len(stamps) - 1)
    k = np.where(qq - stamps[j - 1] <= stamps[j] - qq, j - 1, j)
    k, first = np.unique(k, return_index=True)
    return k, inside[first]


def _between_fn(s: State, kf, D, jac, block):
    a, b = getattr(s, block)[kf], getattr(s, block)[kf + 1]
    r = (b - a).reshape(len(kf), -1)
    if not jac:
        return r
    d = r.shape[1]
    eye = np.tile(np.eye(d), (len(kf), 1, 1))
    return r, {(block, 0): -eye, (block, 1): eye}


def _prior_fn(s: State, kf, D, jac, block):
    v = getattr(s, block)[kf].reshape(len(kf), -1)
    r = v - D["target"]
    if not jac:
        return r
    return r, {(block, 0): np.tile(np.eye(r.shape[1]), (len(kf), 1, 1))}


def _pose_prior_fn(s: State, kf, D, jac):
    r = se2.log(se2.between(D["target"], s.X[kf]))
    if not jac:
        return r
    return r, {("X", 0): se2.right_jacobian_inv(r)}


def _still_intervals(still_stamps, kf):
    """(K,) True where every stamp of the interval is stationary."""
    c = np.concatenate([[0], np.cumsum(~still_stamps)])
    moving = c[kf[1:] + 1] - c[kf[:-1]]
    return moving == 0


def _group(name, dim, kf, fn, W, robust, opt: SmootherOptions, **data) -> FactorGroup:
    """A FactorGroup; ``robust`` names an M-estimator (or 'gnc'); k defaults to the chi2 gate."""
    from scipy.stats import chi2
    W = np.asarray(W, float)
    n = len(np.atleast_1d(kf))
    if W.ndim == 2:
        W = np.broadcast_to(W, (n,) + W.shape).copy()
    gate = float(chi2.ppf(0.99, dim))
    m, gnc = None, False
    if robust == "gnc":
        gnc = True
    elif robust:
        from factors.noise import mestimator
        k = opt.robust_k if opt.robust_k is not None else np.sqrt(gate)
        m = mestimator(robust, k)
    return FactorGroup(name, dim, np.atleast_1d(kf), fn, W, m, gnc, None, gate,
                       {k: np.asarray(v) for k, v in data.items()})
