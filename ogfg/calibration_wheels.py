"""Calibration of several wheels (issue 10, item 3): per-wheel metres per count and pose, and the
effective track width, with ground-truth velocities (:func:`calibrate_wheels`) or from the wheels and
the gyro alone (:func:`calibrate_wheels_gyro`).

Frames and units as in :mod:`ogfg.drive`: poses ``[x, y, yaw]`` of each wheel frame (x along its
rolling direction) in the GT frame [m, m, rad]; a wheel's **lateral offset** is
``b = p . n(yaw) = -x sin(yaw) + y cos(yaw)`` [m], its position to the left of the GT origin measured
across its rolling direction (:func:`lateral_offset`). Its rolling speed is the forward component of
the rigid-body velocity ``v + w x p``, i.e. ``e(yaw) . v - w b``: only ``b`` (not the position along
the wheel) enters it. The **effective track** is the lateral separation the rolling speeds imply:
``T = mean(b over the left wheels) - mean(b over the right wheels)`` (sides: above / below the mean
offset), so that ``d_right - d_left = T dtheta`` for parallel wheels (a left turn, dtheta > 0, takes
the outer right wheel further; a skid-steer: ``T = chi B``).

**With GT velocities** (:func:`calibrate_wheels`): every wheel of ``Drive.wheels`` is fitted on its
own with exactly the one-wheel model, machinery and std of :func:`ogfg.calibration.calibrate`
(``R(yaw)[s c_dot, C u^2 omega] = v_GT + w x p``, both components, Cauchy, slip-window exclusion,
compliance bound, block bootstrap made honest): a car's rear pair and a differential drive have
wheels that roll without sliding sideways, so both components hold as for one wheel. **A skid-steer**'s
wheels slide sideways in turns (``w x_i``), but both components are still right if the fitted pose is
read as the wheel's *effective* pose: under the ICR model every body point on the line ``x = x_ICR``
moves purely forward, and each tread's rolling speed ``v_x - w chi y_i`` is exactly the forward speed
of the body point ``(x_ICR, chi y_i)``. The one-wheel fit therefore returns, per wheel, the effective
wheel of Mandow et al.'s ICR kinematics: lateral offset ``chi y_i`` (the tread's ICR), forward position
the ICR line (front and rear wheels of a side coincide), yaw the chassis' no-slide direction. That
pose is what the rigid rolling model needs (OG's mean wheel, the multi-wheel factor
``factors.wheels.rolling_distances``: "G holds the effective positions"), so it is what
``Calibration.wheels`` stores; the forward component alone would leave the yaw degenerate with the
lateral offset (a yaw error delta adds delta * v_lat, and without body side slip v_lat = w x_GT is
a lever-arm term) and the forward position undetermined. Then the **differences between the wheels**
(scale ratios, lateral offsets, so the track) are refined by the wheels-vs-yaw contrast fit below with
the GT yaw rate, holding the per-wheel fits' absolute scale (the wheels' total distance) and mean
lateral offset: GT velocity errors are common to all wheels and cancel there (on two simulated campus
laps with Applanix-like GT noise each wheel's lateral offset is ~1 cm off, their difference ~0.1 mm).
Reported per wheel: the one-wheel fit's std (as for one wheel); for the track the contrasts' block
bootstrap and the absolute scale's share. The geometric poses (``geometric``, default: the first
drive's ``calib.wheels``) give the geometric track and ``chi = T / T_geo`` (1 for a car's rear pair
or a differential drive, > 1 for a skid-steer). Steered wheels (a car's front pair) have no fixed pose:
calibrate the rear pair.

**Without GT** (:func:`calibrate_wheels_gyro`: straight drives + gyro turns). Over a window k every
wheel rolls ``s_i dc_ik = U_k - b_i dtheta_k`` (``U_k`` the unknown distance of the GT origin's
line, ``dtheta_k`` the bias-corrected gyro yaw increment, gyro bias from standstill exactly as OG:
:func:`ogfg.og.bias_and_standstill`). ``U_k`` is eliminated by taking each window's contrasts (every
wheel minus the wheels' mean), a linear model in the scales and lateral offsets. What it determines:

* the scales' **ratios** (straight drives: the wheels must roll equal distances);
* the effective **track in units of the scale**: ``T / s`` counts per radian of gyro yaw (turns);
* **not** the absolute scale: ``s -> lam s, b -> lam b`` fits equally (no distance reference without
  GT): it is held at the initial calibration's (the wheels' total rolled distance is kept), so the
  track in metres is as good as that scale (1 % scale error: 1 % track error);
* **not** the wheels' mean lateral offset, nor any forward position or yaw (the gyro's yaw rate is
  the same everywhere on the body): held at the initial poses (the fitted ``b`` move each wheel
  across its rolling direction only);
* a gyro scale error ``eps`` is indistinguishable from a track error (``T / (1 + eps)``).

Robust: Cauchy IRLS on each window's contrast norm (``f_scale`` m/s, 0.05 as for one wheel; a wheel on
ice disagrees with the others by far more), after a soft_l1 start; then, as for one wheel, the windows
within 1 s of one beyond 3 f_scale are left out and the fit repeated (an episode's onset and end pass
the loss: on the test drives plain least squares puts the track 8-60 % off, Cauchy alone up to 0.7 %,
with the exclusion 0.01 %). Std: the block bootstrap of :mod:`ogfg.calibration` (block length from
the windows' score autocorrelation, honest_std's Student-t / Welch-Satterthwaite factor with each
block's variance share), replicates re-solved by the same IRLS all at once; a replicate whose blocks
carry < 1 % of the drives' information on the track or a ratio (no turn drawn) is left out, as the
one-wheel bootstrap leaves out those that barely see the lever arm.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .calibration import (MIN_BOOT_BLOCKS_ANY, MIN_WINDOWS, SLIP_PAD_S, _robust_weights, block_ids, block_length,
                          block_variance_shares, calibrate, calibration_samples, check_fit_options, honest_std,
                          near_flagged, window_grid, window_mean)
from .drive import Calibration, Drive, WheelCalibration, mean_wheel
from .errors import InputError


def lateral_offset(pose) -> float:
    """``b = -x sin(yaw) + y cos(yaw)`` [m]: the wheel's position left of the GT origin, across its
    rolling direction (the only part of the pose its rolling speed depends on)."""
    x, y, yaw = (float(v) for v in pose)
    return -x * np.sin(yaw) + y * np.cos(yaw)


def track_sides(b: dict) -> tuple[list, list]:
    """(left names, right names) of wheels with lateral offsets ``b`` (name -> m): above / below the
    mean offset. InputError if one side is empty (all wheels on one line: no track)."""
    m = np.mean(list(b.values()))
    left = [n for n, v in b.items() if v > m]
    right = [n for n, v in b.items() if v <= m]
    if not left or not right:
        raise InputError(f"wheels {list(b)}: all at the same lateral offset, no track width")
    return left, right


def effective_track(b: dict) -> float:
    """``mean(b_left) - mean(b_right)`` [m] (:func:`track_sides`)."""
    left, right = track_sides(b)
    return float(np.mean([b[n] for n in left]) - np.mean([b[n] for n in right]))


def geometric_track(poses: dict | None) -> float | None:
    """The track of ``poses`` (name -> pose or None), None when a pose is unknown."""
    if not poses or any(p is None for p in poses.values()):
        return None
    return effective_track({n: lateral_offset(p) for n, p in poses.items()})


def _check_wheels(drives: list[Drive], what: str) -> list[str]:
    if not drives:
        raise InputError(f"{what}: no drives given")
    names = [e.name for e in drives[0].encoders]
    if len(names) < 2:
        raise InputError(f"{what}: {drives[0].sequence} has {len(names)} individual wheel(s); several-wheel "
                         "calibration needs two or more (Drive.encoders; one wheel: ogfg.calibration.calibrate)")
    for d in drives[1:]:
        other = [e.name for e in d.encoders]
        if other != names:
            raise InputError(f"{what}: {d.sequence} has wheels {other}, {drives[0].sequence} has {names}: "
                             "drives calibrated together need the same wheels")
    return names


def _wheel_view(drive: Drive, name: str, calib: WheelCalibration, fallback_pose) -> Drive:
    """``drive`` as a one-wheel drive of its wheel ``name`` (the one-wheel calibration runs on it)."""
    enc = next(e for e in drive.encoders if e.name == name)
    pose = calib.T_gt_wheel if calib.T_gt_wheel is not None else fallback_pose
    return dataclasses.replace(drive, encoder=enc, calib=Calibration(calib.m_per_count, pose, drive.calib.T_gt_radar),
                               encoders=(), og_wheels=())


def linear_initial(views: list[Drive], window_s: float = 0.2, min_speed: float = 1.0) -> Calibration:
    """Starting values for one wheel from the one-wheel model without compliance, which is linear in
    ``(a, b) = s (cos yaw, sin yaw)`` and the position: ``a c_dot + w y = v_x``, ``b c_dot - w x = v_y``
    (plain least squares over the moving windows of ``views``): no initial pose needed (a robot's GT
    frame need not be Boreas').
    """
    s = [calibration_samples(v, window_s, min_speed, index=i) for i, v in enumerate(views)]
    c = np.concatenate([p.count_rate for p in s])
    w = np.concatenate([p.omega for p in s])
    v = np.concatenate([p.v_gt for p in s])
    if len(c) < MIN_WINDOWS:
        raise InputError(f"{views[0].sequence}: wheel {views[0].encoder.name}: only {len(c)} moving windows")
    (a, y), *_ = np.linalg.lstsq(np.column_stack([c, w]), v[:, 0], rcond=None)
    (b, mx), *_ = np.linalg.lstsq(np.column_stack([c, -w]), v[:, 1], rcond=None)
    return Calibration(float(np.hypot(a, b)), (float(mx), float(y), float(np.arctan2(b, a))),
                       notes="linear least squares (no compliance, not robust)")


def og_calibration(drive: Drive, wheels: dict) -> tuple[float, tuple | None]:
    """OG's wheel (``drive.og_wheels``) with the wheels' calibration ``wheels`` (name ->
    WheelCalibration): (m_per_count, pose) of that wheel or of their mean (:func:`ogfg.drive.mean_wheel`,
    the readers' own path: a calibration file with these ``wheels:`` reads back to this OG wheel)."""
    sel = list(drive.og_wheels) or [e.name for e in drive.encoders]
    encs = [next(e for e in drive.encoders if e.name == n) for n in sel]
    _, cal = mean_wheel(encs, [wheels[n] for n in sel])
    return cal.m_per_count, cal.T_gt_wheel


def wheels_following_og(drive: Drive, og: Calibration) -> dict:
    """The wheels' calibration (name -> WheelCalibration) after a calibration ``og`` of OG's wheel alone
    (e.g. the position method on a multi-wheel drive): every scale times ``og.m_per_count /
    drive.calib.m_per_count`` (their ratios, so OG's mean-wheel counts, unchanged) and every known pose
    moved rigidly with OG's wheel, ``T_new T_old^-1 T_i``; a file with only OG's wheel would give every
    wheel the mean wheel's m_per_count when read back."""
    from factors import se2
    lam = og.m_per_count / drive.calib.m_per_count
    move = se2.compose(np.asarray(og.T_gt_wheel, float), se2.inverse(np.asarray(drive.calib.T_gt_wheel, float)))
    return {n: WheelCalibration(w.m_per_count * lam, None if w.T_gt_wheel is None else
                                tuple(float(v) for v in se2.compose(move, np.asarray(w.T_gt_wheel, float))))
            for n, w in drive.calib.wheels.items()}


@dataclass
class WheelsCalibrationResult:
    """Outcome of :func:`calibrate_wheels` / :func:`calibrate_wheels_gyro`.

    ``calibration``: the per-wheel entries (``wheels``) and OG's wheel (top level) consistent with them;
    ``std``: name -> {m_per_count, x, y, yaw, b} [m, rad; None where not estimated];
    ``track`` / ``track_std``: the effective track [m]; ``geometric_track`` [m] and ``track_scale``
    (chi = track / geometric) when the geometric poses are known; ``ratios``: each wheel's scale over
    the wheels' mean scale (and ``ratio_std``); ``per_wheel``: the one-wheel results (GT method)."""
    calibration: Calibration
    method: str                          # "velocity" (GT) or "gyro" (no GT)
    wheel_names: list
    std: dict
    track: float
    track_std: float
    left: list
    right: list
    geometric_track: float | None
    ratios: dict
    ratio_std: dict
    sequences: list
    n_windows: int
    residual_rms: float                  # m/s
    inlier_fraction: float
    std_method: str
    initial: Calibration | None = None
    per_wheel: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    held: str = ""                       # what is not observable and held
    replicates: np.ndarray | None = None
    og_wheels: tuple = ()                # the wheels OG's wheel is made of (Drive.og_wheels)

    @property
    def track_scale(self) -> float | None:
        return None if not self.geometric_track else self.track / self.geometric_track

    def fit_dict(self) -> dict:
        """What :func:`ogfg.calibration.save_result` writes under ``fit:``."""
        d = {"method": f"several wheels, {self.method}", "wheels": list(self.wheel_names),
             "effective_track_m": self.track, "effective_track_std_m": self.track_std,
             "left_wheels": list(self.left), "right_wheels": list(self.right),
             "geometric_track_m": self.geometric_track, "track_scale": self.track_scale,
             "scale_ratios": dict(self.ratios), "scale_ratio_std": dict(self.ratio_std),
             "n_windows": self.n_windows, "residual_rms_mps": self.residual_rms,
             "inlier_fraction": self.inlier_fraction, "std_method": self.std_method,
             "not_observable": self.held, "sequences": list(self.sequences),
             "initial": self.initial.to_dict() if self.initial is not None else None,
             "warnings": list(self.warnings)}
        if self.per_wheel:
            d["per_wheel"] = {n: r.fit_dict() for n, r in self.per_wheel.items()}
        return d

    def summary(self, truth: Calibration | None = None, truth_track_scale: float | None = None) -> str:
        """Per-wheel lines (units %, cm, deg), the track, OG's wheel; with ``truth`` (the simulator's
        geometric calibration) and ``truth_track_scale`` (its chi) the errors against it."""
        c = self.calibration
        src = ("GT velocities (the one-wheel model on each wheel)" if self.method == "velocity"
               else "the wheels and the gyro (no GT)")
        lines = [f"calibration of {len(self.wheel_names)} wheels from {src}: {len(self.sequences)} recording(s), "
                 f"{self.n_windows} windows, residual rms {self.residual_rms:.4f} m/s, "
                 f"{100 * self.inlier_fraction:.1f} % inliers   [std: {self.std_method}]"]
        for n in self.wheel_names:
            w, sd = c.wheels[n], self.std[n]
            line = (f"  {n:12s} m_per_count {w.m_per_count:.9g} (std {100 * sd['m_per_count'] / w.m_per_count:.4f} %,"
                    f" ratio {self.ratios[n]:.5f} +- {self.ratio_std[n]:.5f})")
            if w.T_gt_wheel is not None:
                x, y, yaw = w.T_gt_wheel
                line += f"  x {x:+.4f} y {y:+.4f} m"
                line += (f" (std {100 * sd['x']:.2f} / {100 * sd['y']:.2f} cm)" if sd.get("x") is not None else "")
                line += f"  yaw {np.degrees(yaw):.3f} deg" + (f" (std {np.degrees(sd['yaw']):.4f})" if sd.get("yaw") is not None else "")
            line += f"  lateral offset {sd['b_value']:+.4f} m (std {100 * sd['b']:.2f} cm)"
            lines.append(line)
        lines.append(f"  effective track {self.track:.4f} m (std {100 * self.track_std:.2f} cm, "
                     f"{100 * self.track_std / self.track:.3f} %): left {', '.join(self.left)} / right {', '.join(self.right)}")
        if self.geometric_track:
            lines.append(f"  geometric track {self.geometric_track:.4f} m: track scale chi = {self.track_scale:.4f} "
                         f"(1: wheels roll without skidding; a skid-steer > 1)")
        og = (self.og_wheels[0] if len(self.og_wheels) == 1 else
              "the mean of " + (", ".join(self.og_wheels) if self.og_wheels else "all wheels"))
        lines.append(f"  OG's wheel ({og}, from the wheels): m_per_count {c.m_per_count:.9g}, "
                     f"pose x {c.T_gt_wheel[0]:+.4f} y {c.T_gt_wheel[1]:+.4f} m yaw {np.degrees(c.T_gt_wheel[2]):.3f} deg")
        if self.held:
            lines.append(f"  not observable, held at the initial values: {self.held}")
        if truth is not None and truth.wheels:
            errs = [f"{n} {100 * (c.wheels[n].m_per_count / truth.wheels[n].m_per_count - 1):+.4f} %"
                    for n in self.wheel_names if n in truth.wheels]
            lines.append("  vs truth (simulator): scale " + ", ".join(errs))
            tg = geometric_track({n: truth.wheels[n].T_gt_wheel for n in self.wheel_names if n in truth.wheels})
            if tg and truth_track_scale:
                tt = tg * truth_track_scale
                lines.append(f"  vs truth (simulator): effective track {100 * (self.track / tt - 1):+.3f} % "
                             f"(true {tt:.4f} m = {truth_track_scale:g} x {tg:.4f} m)")
        for w in self.warnings:
            lines.append(f"  warning: {w}")
        return "\n".join(lines)


def _initial_wheels(drives: list[Drive], initial: Calibration | None, names) -> dict:
    """name -> WheelCalibration to start from: ``initial.wheels`` where given, else the first drive's."""
    base = dict(drives[0].calib.wheels)
    if initial is not None:
        base.update(initial.wheels)
    return {n: base[n] for n in names}


# ---- with GT velocities --------------------------------------------------------------------------
def calibrate_wheels(drives: list[Drive], initial: Calibration | None = None, geometric: dict | None = None,
                     **kwargs) -> WheelsCalibrationResult:
    """Per-wheel calibration from GT velocities (module docstring): every wheel of the drives'
    ``encoders`` by :func:`ogfg.calibration.calibrate` (``kwargs``: its options, e.g. ``window_s``,
    ``loss``, ``n_boot``), starting from ``initial.wheels[name]`` when that has a pose, else from
    :func:`linear_initial` (never from the drive's own calibration, which is the truth for simulated
    folders). ``geometric``: name -> geometric pose for the track scale chi (default: the first
    drive's ``calib.wheels`` poses, when all are known)."""
    names = _check_wheels(drives, "calibrate_wheels")
    fallback = drives[0].calib.T_gt_wheel
    window_s, min_speed = kwargs.get("window_s", 0.2), kwargs.get("min_speed", 1.0)
    results, wheels, std, warnings = {}, {}, {}, []
    for n in names:                                  # a loop per wheel (2-4)
        w0 = (initial.wheels.get(n) if initial is not None else None)
        views = [_wheel_view(d, n, d.calib.wheels[n], fallback) for d in drives]
        try:
            if w0 is not None and w0.T_gt_wheel is not None:
                start = Calibration(w0.m_per_count, w0.T_gt_wheel, drives[0].calib.T_gt_radar)
            else:
                start = linear_initial(views, window_s, min_speed)
            r = calibrate(views, initial=start, **kwargs)
        except InputError as e:
            raise InputError(f"wheel {n}: {e}") from None
        results[n] = r
        wheels[n] = WheelCalibration(r.calibration.m_per_count, r.calibration.T_gt_wheel)
        x, y, yaw = r.calibration.T_gt_wheel
        # std of b = -x sin(yaw) + y cos(yaw): from those of x, y (yaw's share ~ the along-wheel position x its std)
        sb = float(np.hypot(np.sin(yaw) * r.std["x"], np.cos(yaw) * r.std["y"]))
        std[n] = {k: r.std[k] for k in ("m_per_count", "x", "y", "yaw")} | {"b": sb, "b_value": lateral_offset((x, y, yaw))}
        warnings += [f"wheel {n}: {w}" for w in r.warnings]
    # the differences between the wheels from the wheels-vs-yaw contrasts (GT yaw rate): GT velocity errors
    # common to all wheels cancel there (the per-wheel lateral offsets differ from the truth by ~1 cm each,
    # their differences by ~0.1 mm); absolute scale and mean lateral offset stay the per-wheel fits'
    s_gt = np.array([wheels[n].m_per_count for n in names])
    b_gt = np.array([std[n]["b_value"] for n in names])
    ckw = {k: kwargs[k] for k in ("window_s", "min_speed", "loss", "f_scale", "std_method", "n_boot", "block_s", "seed")
           if k in kwargs}
    cf = contrast_fit(drives, names, s_gt, b_gt, "gt", **ckw)
    warnings += cf.warnings
    # the absolute scale's relative std: the wheels' GT scale errors are common (GT speed errors; their
    # ratios are 100x better), so their std add up, not in quadrature
    rel_abs = float(np.sum([std[n]["m_per_count"] for n in names]) / s_gt.sum())
    for i, n in enumerate(names):                    # a loop per wheel
        wheels[n] = WheelCalibration(float(cf.s[i]), _shift_across(wheels[n].T_gt_wheel, cf.b[i] - b_gt[i]))
        std[n]["b_value"] = float(cf.b[i])
    left, right, track = cf.left, cf.right, cf.track
    track_std = float(np.hypot(cf.track_std, track * rel_abs))      # the contrasts' and the absolute scale's
    geo = geometric if geometric is not None else {n: drives[0].calib.wheels[n].T_gt_wheel for n in names}
    mean_s = float(np.mean(cf.s))
    ratios = {n: float(cf.s[i] / mean_s) for i, n in enumerate(names)}
    ratio_std = {n: float(cf.std_s[i] / mean_s) for i, n in enumerate(names)}
    m, pose = og_calibration(drives[0], wheels)
    res0 = next(iter(results.values()))
    cal = Calibration(m, pose if pose is not None else fallback, res0.calibration.T_gt_radar,
                      std={"wheels": {n: {k: std[n][k] for k in ("m_per_count", "x", "y", "yaw")} for n in names},
                           "effective_track_m": track_std},
                      notes=f"ogfg calibrate: {len(names)} wheels, each by the one-wheel GT-velocity fit "
                            f"({res0.std_method}); effective track {track:.4f} m; OG's wheel from the wheels",
                      wheels=wheels, gyro_scale=res0.calibration.gyro_scale)
    n_win = sum(r.n_windows for r in results.values())
    rms = float(np.sqrt(np.mean([r.residual_rms ** 2 for r in results.values()])))
    inl = float(np.mean([r.inlier_fraction for r in results.values()]))
    return WheelsCalibrationResult(cal, "velocity", names, std, track, track_std, left, right, geometric_track(geo),
                                   ratios, ratio_std, [d.sequence for d in drives], n_win, rms, inl,
                                   res0.std_method, initial, results, warnings, og_wheels=drives[0].og_wheels)


# ---- without GT: wheels + gyro --------------------------------------------------------------------
@dataclass
class WheelWindows:
    """Windows of ``window_s`` on the encoder stamps while some wheel moves: ``dc`` (n, N) counts
    rolled per wheel, ``dtheta`` (n,) gyro yaw increment minus OG's bias [rad], ``dt`` (n,) [s];
    ``stamps`` (window centres), ``lo`` / ``hi`` int64 ns and ``sequence`` as
    :class:`ogfg.calibration.CalibrationSamples` (the block bootstrap's functions take either)."""
    stamps: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    sequence: np.ndarray
    dc: np.ndarray
    dtheta: np.ndarray
    dt: np.ndarray

    def __len__(self):
        return len(self.stamps)

    def subset(self, keep: np.ndarray) -> "WheelWindows":
        return WheelWindows(*(getattr(self, f.name)[keep] for f in dataclasses.fields(self)))

    @classmethod
    def concatenate(cls, parts):
        return cls(*(np.concatenate([getattr(p, f.name) for p in parts]) for f in dataclasses.fields(cls)))


def wheel_windows(drive: Drive, scales, window_s: float = 0.2, min_speed: float = 0.5, index: int = 0,
                  bias_params=None, yaw: str = "gyro") -> WheelWindows:
    """:class:`WheelWindows` of one multi-wheel drive; ``scales`` (N,) m per count (for the speed
    threshold only: windows where no wheel rolls faster than ``min_speed`` m/s are left out). Gyro:
    the yaw rate about the vehicle's vertical and OG's bias from standstill
    (:func:`ogfg.og.bias_and_standstill`); ``yaw="gt"``: the GT yaw rate instead."""
    from .og import BiasParams, bias_and_standstill
    if not window_s > 0 or window_s > 60:
        raise InputError(f"window must be in (0, 60] s, got {window_s}")
    if yaw not in ("gyro", "gt"):
        raise InputError(f"wheel_windows: yaw must be 'gyro' or 'gt', got {yaw!r}")
    if yaw == "gt" and (drive.gt is None or drive.gt.yaw_rate is None):
        raise InputError(f"{drive.sequence}: no GT yaw rate (use the gyro)")
    enc = drive.encoders[0]
    yst = drive.imu.stamps if yaw == "gyro" else drive.gt.stamps
    lo, hi = window_grid(enc.stamps, yst, window_s, f"{drive.sequence}: the wheels and the "
                         + ("gyro" if yaw == "gyro" else "GT yaw rate"))
    t0 = lo[0]
    te = (enc.stamps - t0).astype(float)
    C = np.column_stack([e.counts for e in drive.encoders]).astype(float)
    a, b = (lo - t0).astype(float), (hi - t0).astype(float)
    dc = np.column_stack([np.interp(b, te, C[:, j]) - np.interp(a, te, C[:, j]) for j in range(C.shape[1])])
    dt = (hi - lo) * 1e-9
    if yaw == "gyro":
        bias, _, al, _ = bias_and_standstill(drive, bias_params or BiasParams())
        dth = window_mean(yst, al.yaw_rate - bias, lo, hi) * dt
    else:
        dth = window_mean(yst, drive.gt.yaw_rate, lo, hi) * dt
    keep = np.abs(dc * np.asarray(scales, float)).max(axis=1) / dt > min_speed
    return WheelWindows(((lo + hi) // 2)[keep], lo[keep], hi[keep], np.full(int(keep.sum()), index),
                        dc[keep], dth[keep], dt[keep])


def _contrast_design(win: WheelWindows, s0) -> np.ndarray:
    """(n, N, 2N) design of the window contrasts in the parameters ``q = (kappa, b)`` (``s_i = kappa_i
    s0_i``): ``z_ik = kappa_i s0_i dc_ik + b_i dtheta_k``, minus the wheels' mean, divided by dt [m/s]."""
    n, N = win.dc.shape
    D = np.zeros((n, N, 2 * N))
    i = np.arange(N)
    D[:, i, i] = win.dc * np.asarray(s0, float)
    D[:, i, N + i] = win.dtheta[:, None]
    D -= D.mean(axis=1, keepdims=True)
    return D / win.dt[:, None, None]


def _irls(PD, A, c, mult, loss, f_scale, q0=None, iterations=30, tol=1e-11):
    """Weighted constrained least squares ``min sum_k m_k rho(|PD_k q|) s.t. A q = c`` by IRLS, for
    every row of ``mult`` (B, n) window multiplicities at once; returns (B, P) and whether each
    converged. The loss' start: plain least squares, then soft_l1 (Cauchy is not convex), then ``loss``."""
    B, P = mult.shape[0], PD.shape[2]
    K = np.zeros((B, P + len(c), P + len(c)))
    K[:, P:, :P], K[:, :P, P:] = A, A.T
    rhs = np.zeros((B, P + len(c)))
    rhs[:, P:] = c
    q = None if q0 is None else np.tile(np.asarray(q0, float), (B, 1))
    stages = ["linear"] if q is None or loss == "linear" else []
    stages += ["soft_l1"] * 5 + [loss] * iterations if loss != "linear" else []
    ok = np.ones(B, bool)
    for k, stage in enumerate(stages):               # a loop per IRLS iteration
        if q is None:
            W = mult
        else:
            r = np.einsum("kip,bp->bki", PD, q)
            W = mult * _robust_weights(np.sqrt((r ** 2).sum(axis=2)), stage, f_scale)
        K[:, :P, :P] = np.einsum("bk,kip,kiq->bpq", W, PD, PD)
        with np.errstate(all="ignore"):
            q_new = np.linalg.solve(K, rhs[..., None])[..., 0][:, :P]
        step = np.zeros(B) if q is None else np.abs(q_new - q).max(axis=1)
        q = q_new
        if k == len(stages) - 1:
            ok = step < 1e-6 if stage != "linear" else np.ones(B, bool)
        elif stage == loss and np.all(step < tol):
            break
    return q, ok & np.all(np.isfinite(q), axis=1), K[:, :P, :P]


@dataclass
class ContrastFit:
    """:func:`contrast_fit`'s outcome: per-wheel scales ``s`` [m per count] and lateral offsets ``b``
    [m] (N,), the effective ``track`` [m], their std ``std_s``, ``std_b``, ``track_std`` (absolute scale
    and mean offset held), sides, windows used, residual rms [m/s], inlier fraction, std method,
    warnings and the bootstrap replicates (B, 2N + 1) of (s, b, track)."""
    s: np.ndarray
    b: np.ndarray
    track: float
    std_s: np.ndarray
    std_b: np.ndarray
    track_std: float
    left: list
    right: list
    n_windows: int
    rms: float
    inlier_fraction: float
    method: str
    warnings: list
    replicates: np.ndarray | None


def contrast_fit(drives: list[Drive], names: list, s0, b0, yaw: str = "gyro", window_s: float = 0.2,
                 min_speed: float = 0.5, loss: str = "cauchy", f_scale: float = 0.05, std_method: str = "bootstrap",
                 n_boot: int = 100, block_s: float | str = "auto", seed: int = 0) -> ContrastFit:
    """The wheels-vs-yaw fit of the module docstring ("Without GT") on every drive's windows:
    ``yaw="gyro"`` (OG's bias-corrected gyro) or ``"gt"`` (the GT yaw rate). ``s0`` (N,) holds the
    absolute scale (the wheels' total rolled distance ``sum_i s_i |dc_i|`` is kept at ``s0``'s), ``b0``
    (N,) the mean lateral offset."""
    check_fit_options("calibrate wheels", loss, f_scale, std_method)
    N = len(names)
    s0, b0 = np.asarray(s0, float), np.asarray(b0, float)
    win = WheelWindows.concatenate([wheel_windows(d, s0, window_s, min_speed, i, yaw=yaw) for i, d in enumerate(drives)])
    if len(win) < MIN_WINDOWS:
        raise InputError(f"calibrate wheels: only {len(win)} windows of {window_s} s with a wheel faster than "
                         f"{min_speed} m/s in {', '.join(d.sequence for d in drives)}; need at least {MIN_WINDOWS}")
    turned = float(np.abs(win.dtheta).sum())
    warnings = []
    if turned < np.pi / 2:
        warnings.append(f"the drives turn only {np.degrees(turned):.0f} deg in all: the track is poorly determined")
    A = np.zeros((2, 2 * N))
    A[1, N:] = 1.0

    def fit(win):
        PD = _contrast_design(win, s0)
        dist = np.abs(win.dc).sum(axis=0) * s0                  # the wheels' rolled distances [m]
        A[0, :N] = dist
        c = np.array([dist.sum(), b0.sum()])
        q, ok, _ = _irls(PD, A, c, np.ones((1, len(win))), loss, f_scale)
        if not ok[0] or not np.all(np.isfinite(q)):
            raise InputError("calibrate wheels: the fit did not converge; check the data (do the wheels turn "
                             "with the yaw rate? forward counts positive, yaw counter-clockwise)")
        r = np.einsum("kip,p->ki", PD, q[0])
        return PD, c, q[0], r, np.sqrt((r ** 2).sum(axis=1))

    PD, c, q, r, rn = fit(win)
    if loss != "linear":
        # as for one wheel (ogfg.calibration.slip_windows): a slipping wheel's windows and those within
        # SLIP_PAD_S of them are left out (the onset and end of an episode pass the robust loss)
        slip = near_flagged(win, rn > 3.0 * f_scale, SLIP_PAD_S)
        if slip.any() and len(win) - slip.sum() >= MIN_WINDOWS:
            warnings.append(f"{int(slip.sum())} of {len(win)} windows ({100 * slip.mean():.1f} %) left out: within "
                            f"{SLIP_PAD_S:g} s of a wheel disagreeing with the others by > {3 * f_scale:g} m/s")
            win = win.subset(~slip)
            PD, c, q, r, rn = fit(win)
    # derived quantities as linear functions G^T q: scales s_i (N), offsets b_i (N), track
    left, right = track_sides(dict(zip(names, q[N:])))
    G = np.zeros((2 * N, 2 * N + 1))
    G[np.arange(N), np.arange(N)] = s0
    G[N + np.arange(N), N + np.arange(N)] = 1.0
    G[[N + names.index(n) for n in left], 2 * N] = 1.0 / len(left)
    G[[N + names.index(n) for n in right], 2 * N] = -1.0 / len(right)
    f = q @ G
    wts = _robust_weights(rn, loss, f_scale)
    Z = np.linalg.svd(A)[2][A.shape[0]:].T            # the constraints' null space (2N, 2N - 2): H invertible there
    Hk = np.einsum("k,kip,kiq->kpq", wts, PD, PD)
    reps, method = None, "formal"
    if std_method == "bootstrap":
        used = block_s
        if block_s == "auto":
            used, _ = block_length(win, np.einsum("kip,ki->kp", PD, r) * wts[:, None], window_s)
            total = sum(float(np.ptp(win.stamps[win.sequence == k])) * 1e-9 for k in np.unique(win.sequence))
            used = min(used, max(total / 10, 20.0))
        blocks = block_ids(win, used)
        nb = int(blocks.max()) + 1
        if nb >= MIN_BOOT_BLOCKS_ANY:
            rng = np.random.default_rng(seed)
            mult = np.zeros((n_boot, nb))
            np.add.at(mult, (np.repeat(np.arange(n_boot), nb), rng.integers(0, nb, n_boot * nb)), 1.0)
            Q, okb, HB = _irls(PD, A, c, mult[:, blocks], loss, f_scale, q0=q)
            # a replicate whose blocks hardly see a quantity (no turn drawn: the track) is no sample of its
            # error: below 1 % of the full drives' information it is left out (as the one-wheel bootstrap
            # drops the replicates that barely see the lever arm)
            with np.errstate(all="ignore"):
                GZ = Z.T @ G
                var_full = np.einsum("am,ab,bm->m", GZ, np.linalg.inv(Z.T @ Hk.sum(axis=0) @ Z), GZ)
                var_rep = np.einsum("am,bac,cm->bm", GZ, np.linalg.pinv(np.einsum("pa,bpq,qc->bac", Z, HB, Z)), GZ)
            blind = ~np.all(var_rep < 100.0 * var_full, axis=1)
            if (blind & okb).any():
                warnings.append(f"{int((blind & okb).sum())} of {n_boot} bootstrap replicates drew blocks with < 1 % of "
                                "the information on the track or a ratio (few turns): left out of the std")
            if not okb.all():
                warnings.append(f"{int((~okb).sum())} of {n_boot} bootstrap replicates did not converge: left out")
            okb &= ~blind
            reps = Q[okb] @ G
            Hb = np.zeros((nb, 2 * N, 2 * N))
            np.add.at(Hb, blocks, Hk)
            shares = block_variance_shares(np.einsum("pa,bpq,qc->bac", Z, Hb, Z), Z.T @ G)
            std_f, kk = honest_std(reps, nb, shares)
            method = (f"block bootstrap ({n_boot} replicates, {nb} blocks of {used:.0f} s; small-sample factors "
                      f"{np.nanmin(kk):.2f}-{np.nanmax(kk):.2f})")
        else:
            warnings.append(f"only {nb} blocks of {used:.0f} s: no block bootstrap, the std are the formal ones")
    if reps is None:
        sigma2 = float(np.sum(wts * rn ** 2) / max(len(win) * (N - 1) - (2 * N - 2), 1))
        cov = Z @ np.linalg.inv(Z.T @ Hk.sum(axis=0) @ Z) @ Z.T * sigma2
        std_f = np.sqrt(np.diag(G.T @ cov @ G))
    return ContrastFit(f[:N], f[N:2 * N], float(f[2 * N]), std_f[:N], std_f[N:2 * N], float(std_f[2 * N]), left,
                       right, len(win), float(np.sqrt(np.mean(rn ** 2))), float(np.mean(rn < 3 * f_scale)), method,
                       warnings, reps)


def _shift_across(pose, db):
    """``pose`` moved by ``db`` [m] across its rolling direction (to the left), yaw unchanged."""
    return None if pose is None else (pose[0] - db * np.sin(pose[2]), pose[1] + db * np.cos(pose[2]), pose[2])


def calibrate_wheels_gyro(drives: list[Drive], initial: Calibration | None = None, geometric: dict | None = None,
                          window_s: float = 0.2, min_speed: float = 0.5, loss: str = "cauchy", f_scale: float = 0.05,
                          std_method: str = "bootstrap", n_boot: int = 100, block_s: float | str = "auto",
                          seed: int = 0) -> WheelsCalibrationResult:
    """Scale ratios and effective track of several wheels from the wheels and the gyro, no GT
    (module docstring; :func:`contrast_fit` with ``yaw="gyro"``). ``initial``: the calibration holding
    what is not observable -- the absolute scale (the wheels' total rolled distance is kept) and the
    poses but for each wheel's lateral offset (default: the first drive's own calibration;
    ``initial.wheels`` entries replace its). ``geometric``: name -> geometric pose for the track scale
    (default: the initial poses)."""
    names = _check_wheels(drives, "calibrate_wheels_gyro")
    init = _initial_wheels(drives, initial, names)
    N = len(names)
    s0 = np.array([init[n].m_per_count for n in names])
    poses0 = {n: init[n].T_gt_wheel for n in names}
    b0 = np.array([0.0 if p is None else lateral_offset(p) for p in poses0.values()])
    cf = contrast_fit(drives, names, s0, b0, "gyro", window_s, min_speed, loss, f_scale, std_method, n_boot, block_s, seed)
    wheels, std = {}, {}
    for i, n in enumerate(names):                   # a loop per wheel
        wheels[n] = WheelCalibration(float(cf.s[i]), _shift_across(poses0[n], cf.b[i] - b0[i]))
        std[n] = {"m_per_count": float(cf.std_s[i]), "x": None, "y": None, "yaw": None, "b": float(cf.std_b[i]),
                  "b_value": float(cf.b[i])}
    mean_s = float(np.mean(cf.s))
    m, pose = og_calibration(drives[0], wheels)
    base = initial if initial is not None else drives[0].calib
    held = ("the absolute scale (no distance reference: the wheels' total distance is the initial "
            "calibration's), the wheels' mean lateral offset, every forward position and yaw; a gyro scale "
            "error scales the track")
    cal = Calibration(m, pose if pose is not None else base.T_gt_wheel, base.T_gt_radar,
                      std={"wheels": {n: {"m_per_count": std[n]["m_per_count"], "lateral_offset": std[n]["b"]}
                                      for n in names}, "effective_track_m": cf.track_std},
                      notes=f"ogfg calibrate --method gyro: {N} wheels, scale ratios and effective track "
                            f"{cf.track:.4f} m from the wheels and the gyro (no GT; std: {cf.method}); absolute scale "
                            "and poses but the lateral offsets held at the initial calibration", wheels=wheels,
                      gyro_scale=base.gyro_scale)
    return WheelsCalibrationResult(cal, "gyro", names, std, cf.track, cf.track_std, cf.left, cf.right,
                                   geometric_track(geometric if geometric is not None else poses0),
                                   {n: float(cf.s[i] / mean_s) for i, n in enumerate(names)},
                                   {n: float(cf.std_s[i] / mean_s) for i, n in enumerate(names)},
                                   [d.sequence for d in drives], cf.n_windows, cf.rms, cf.inlier_fraction, cf.method,
                                   Calibration(float(np.mean(s0)), base.T_gt_wheel, wheels=init), {}, cf.warnings,
                                   held, cf.replicates, og_wheels=drives[0].og_wheels)


def simulated_track_scale(seq_dir) -> float | None:
    """chi of a simulated multi-wheel folder (``truth/meta.yaml`` wheels.track_scale), else None."""
    f = Path(seq_dir) / "truth" / "meta.yaml"
    if not f.is_file():
        return None
    import yaml
    try:
        w = (yaml.safe_load(f.read_text()) or {}).get("wheels") or {}
        return float(w["track_scale"]) if "track_scale" in w else None
    except (OSError, ValueError, TypeError, AttributeError):
        return None
