"""Run -> evaluate -> write: what ``ogfg og`` (and later ``ogfg smooth``) do with a Drive.

Outputs in ``out_dir`` for an estimate of sequence ``<seq>``:

* ``<seq>.txt``       Boreas leaderboard file (T_k_0 in the radar frame at the radar stamps), when
                      the calibration knows the radar extrinsic;
* ``<seq>_tum.txt``   the estimate in TUM format (GT frame, ENU, aligned to GT at the first stamp
                      when GT exists), and ``<seq>_gt_tum.txt`` the matching ground truth, ready for
                      ``evo_ape tum <seq>_gt_tum.txt <seq>_tum.txt``;
* ``metrics.json``    Boreas SE(2) KITTI metric (``t_err_percent``, ``r_err_deg_per_100m``, per
                      segment length) and ATE, when ground truth exists;
* ``trajectory.png``, ``segment_errors.png``.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import frames, progress
from .drive import Drive
from .trajectory import Trajectory


@dataclass
class Outputs:
    out_dir: Path
    files: dict = field(default_factory=dict)
    metrics: dict | None = None
    warnings: list = field(default_factory=list)


def reference_and_estimate(drive: Drive, est_wheel: Trajectory) -> tuple[Trajectory | None, Trajectory, str]:
    """The evaluation pair for a wheel-frame estimate.

    Boreas-like drives (radar reference + radar extrinsic): both in the radar twin frame at the
    radar stamps. Otherwise: the GT frame at the GT stamps inside the estimate's span (or the
    estimate's own stamps when there is no GT). The estimate is moved rigidly so that its first
    pose equals the reference's (odometry has no absolute frame).
    """
    est_gt = frames.wheel_to_gt(est_wheel, drive.calib)
    if drive.gt_radar is not None and drive.calib.T_gt_radar is not None:
        ref = drive.gt_radar
        est, _ = frames.sample(frames.gt_to_radar(est_gt, drive.calib), ref.stamps)
        frame = "radar"
    elif drive.gt is not None:
        g = drive.gt.trajectory
        ref = g.crop(est_gt.stamps[0], est_gt.stamps[-1])
        est = est_gt.interpolate(ref.stamps)
        frame = "gt"
    else:
        stamps = drive.output_stamps if drive.output_stamps is not None else est_gt.stamps
        est, _ = frames.sample(est_gt, stamps)
        return None, est, "gt"
    if drive.meta.get("gt_position_only"):
        # GT without an independent heading (GNSS fixes): fit all positions, not the first pose
        from .metrics import rigid_fit_2d
        R, t = rigid_fit_2d(ref.xy, est.xy)
        yaw = float(np.arctan2(R[1, 0], R[0, 0]))
        est = est.compose_left((float(t[0]), float(t[1]), yaw), new_world=ref.world)
    else:
        est = est.align_to(ref)
    return ref, est, frame


METRIC_KEYS = ("t_err_percent", "r_err_deg_per_100m", "ate_rmse_m", "t_err_per_length", "r_err_per_length",
               "position_only", "evaluated_frame", "n_poses", "path_length_m")


def evaluate(drive: Drive, est_wheel: Trajectory) -> tuple[Trajectory | None, Trajectory, str, dict | None]:
    """The one way every estimate of a drive is scored (OG and smoothed alike): the Boreas SE(2)
    KITTI metric and ATE on :func:`reference_and_estimate`'s pair, or, when the GT has positions
    only, translation error and ATE after a least-squares fit of all positions. Returns
    (reference, aligned estimate, frame, metrics dict or None without GT)."""
    from . import metrics as M
    ref, est, frame = reference_and_estimate(drive, est_wheel)
    if ref is None:
        return ref, est, frame, None
    if drive.meta.get("gt_position_only"):
        md = M.position_metrics(ref, est).to_dict()
        md.update({"position_only": True, "alignment": "least-squares SE(2) fit of all positions",
                   "note": "GT has positions only: translation error and ATE; no rotation error"})
    else:
        md = M.odometry_metrics(ref, est).to_dict()
    md.update({"evaluated_frame": frame, "n_poses": len(ref)})
    return ref, est, frame, md


def read_checked(path, gyro_scale=None, imu_time_offset_s=None, encoder_time_offset_s=None, rigid_tyres=False,
                 bias_params=None, **reader_options):
    """Read a recording (:func:`ogfg.readers.open_drive`), apply the user's corrections and check the
    gyro scale and the sensor clocks against GT (:mod:`ogfg.checks`: refuses what would give garbage;
    the gyro scale of the yaw rate OG will integrate with ``bias_params``, e.g. the user's IMU tilt).
    Returns (drive, measured values, warnings)."""
    from . import checks
    from .readers import open_drive
    drive = open_drive(path, **reader_options)
    drive = checks.apply_corrections(drive, gyro_scale, imu_time_offset_s, encoder_time_offset_s, rigid_tyres)
    values, warnings = checks.check_drive(drive, bias_params)
    return drive, values, warnings


def drive_warnings(drive: Drive) -> list[str]:
    """What the reader noticed or repaired (``meta['warnings']``, ``meta['repairs']``), as report lines."""
    return [str(w) for w in drive.meta.get("warnings") or []] + \
        [f"repaired: {r}" for r in drive.meta.get("repairs") or []]


def write_outputs(drive: Drive, est_wheel: Trajectory, out_dir, label: str = "og",
                  extra_metrics: dict | None = None, plots: bool = True, warnings=(), evaluated=None) -> Outputs:
    """Write leaderboard/TUM files, metrics.json and plots for one estimate. ``warnings`` (checks,
    estimator) join the reader's in ``Outputs.warnings`` and ``metrics.json``; ``evaluated``: the
    result of :func:`evaluate` for this estimate when the caller already has it."""
    from . import writers as W

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    res = Outputs(out)
    res.warnings += drive_warnings(drive) + list(warnings)
    seq = drive.sequence
    if evaluated is None:
        with progress.stage("metrics"):
            evaluated = evaluate(drive, est_wheel)
    ref, est, frame, md = evaluated

    # Leaderboard file: one row per radar stamp, radar frame, T_k_0.
    if drive.calib.T_gt_radar is not None and (drive.gt_radar is not None or drive.output_stamps is not None):
        stamps = drive.gt_radar.stamps if drive.gt_radar is not None else drive.output_stamps
        radar, held = frames.sample(frames.gt_to_radar(frames.wheel_to_gt(est_wheel, drive.calib), drive.calib),
                                    stamps)
        if held:
            res.warnings.append(f"{held} radar stamp(s) lie outside the encoder/gyro span; their poses are held "
                                "at the first/last estimate")
        res.files["leaderboard"] = W.write_boreas_odometry(out / f"{seq}.txt", radar)

    est_tum = frames.wheel_to_gt(est_wheel, drive.calib)
    if drive.gt is not None:
        g = drive.gt.trajectory
        est_tum = est_tum.crop(g.stamps[0], g.stamps[-1]).align_to(g)
        res.files["gt_tum"] = W.write_tum(out / f"{seq}_gt_tum.txt", drive.gt.trajectory)
    res.files["tum"] = W.write_tum(out / f"{seq}_tum.txt", est_tum)

    if ref is not None:
        md.update({"sequence": seq, "estimator": label})
        if extra_metrics:
            md.update(extra_metrics)
        md["warnings"] = list(res.warnings)
        res.metrics = md
        (out / "metrics.json").write_text(json.dumps(md, indent=2, default=_json_default) + "\n")
        res.files["metrics"] = out / "metrics.json"
        if plots:
            from . import plots as P
            with progress.stage("plots"):
                res.files["trajectory_png"] = P.plot_trajectories(
                    out / "trajectory.png", ref, {label: est}, title=f"{seq}: {label} vs ground truth ({frame} frame)")
                res.files["segments_png"] = P.plot_segment_errors(out / "segment_errors.png", {label: md},
                                                                  title=f"{seq}: KITTI-style segment errors")
    return res


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(type(o))
