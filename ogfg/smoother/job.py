"""``ogfg smooth``: read -> OG -> smoother -> the OG-style files plus slip/bias/covariance tables."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .. import progress
from ..drive import Drive
from ..og import run_og
from .batch import SmootherResult, smooth
from .model import SmootherOptions


def gnss_from_ground_truth(drive: Drive, sigma_m: float, rate_hz: float = 1.0, seed: int = 0):
    """Noisy GNSS position fixes simulated from the drive's GT (for experiments): white Gaussian
    noise of ``sigma_m`` per axis at ``rate_hz``, in the GT's ENU plane. Returns (stamps, xy, sigma)."""
    if drive.gt is None:
        raise ValueError("GNSS from ground truth needs ground truth")
    g = drive.gt.trajectory
    st = np.arange(g.stamps[0], g.stamps[-1], int(1e9 / rate_hz), dtype=np.int64)
    xy = g.interpolate(st).xy + np.random.default_rng(seed).normal(0.0, sigma_m, (len(st), 2))
    return st, xy, float(sigma_m)


def gnss_velocity_from_ground_truth(drive: Drive, sigma_mps: float, rate_hz: float = 1.0, seed: int = 0):
    """Noisy GNSS (Doppler) velocity fixes in ENU from the GT body velocity. Returns (stamps, v, sigma)."""
    from factors import se2
    if drive.gt is None or drive.gt.body_velocity is None:
        raise ValueError("GNSS velocity from ground truth needs GT body velocities")
    g = drive.gt.trajectory
    st = np.arange(g.stamps[0], g.stamps[-1], int(1e9 / rate_hz), dtype=np.int64)
    tg = (g.stamps - g.stamps[0]).astype(float)
    tq = (st - g.stamps[0]).astype(float)
    vb = np.column_stack([np.interp(tq, tg, drive.gt.body_velocity[:, i]) for i in range(2)])
    v = se2.rotate(g.interpolate(st).theta, vb) + np.random.default_rng(seed + 1).normal(0.0, sigma_mps, (len(st), 2))
    return st, v, float(sigma_mps)


def odom_from_enu(drive: Drive, og, xy=None) -> np.ndarray:
    """Planar pose of the ENU plane in OG's odometry world (the smoother's world: the wheel frame at
    the first sample), from the GT/INS pose at the start when there is one (as a navigation system
    would initialise it), else from the course of the first fixes ``xy``."""
    from factors import se2
    from ..frames import wheel_to_gt
    start_gt = wheel_to_gt(og.trajectory, drive.calib).poses[0]          # GT frame at t0 in odom world
    if drive.gt is not None and drive.gt.trajectory.stamps[0] <= og.trajectory.stamps[0]:
        enu_gt0 = drive.gt.trajectory.interpolate(og.trajectory.stamps[:1]).poses[0]
    else:
        far = np.flatnonzero(np.linalg.norm(xy - xy[0], axis=1) > 20.0)
        j = far[0] if len(far) else len(xy) - 1
        d = xy[j] - xy[0]
        enu_gt0 = np.array([xy[0, 0], xy[0, 1], np.arctan2(d[1], d[0])])
    return se2.compose(start_gt, se2.inverse(enu_gt0))


def to_world_of_og(drive: Drive, og, gnss, velocity: bool = False):
    """Express ENU GNSS position fixes (or, with ``velocity``, velocity fixes: rotated only) in OG's
    odometry world (see :func:`odom_from_enu`). Returns (stamps, xy_or_v_world, sigma)."""
    from factors import se2
    st, xy, sig = gnss
    T = odom_from_enu(drive, og, None if velocity else xy)
    if velocity:
        return st, se2.rotate(np.full(len(xy), T[2]), xy), sig
    p = se2.compose(np.broadcast_to(T, (len(xy), 3)), np.column_stack([xy, np.zeros(len(xy))]))
    return st, p[:, :2], sig


def run_smooth_on_folder(seq_dir, out_dir, options: SmootherOptions | None = None, calib=None, gyro="auto",
                         bias_params=None, incremental=False, gnss_sigma=None, gnss_seed=0,
                         gnss_velocity_sigma=None, corrections=None, **reader_options
                         ) -> tuple[Drive, SmootherResult, object]:
    """The ``ogfg smooth`` job. OG and the smoothed estimate are scored by the same function on the
    same reference (:func:`ogfg.pipeline.evaluate`); consistency warnings (smoothed worse than OG,
    NEES far from its expectation) join the reader's and the checks' in the report.
    ``corrections``: gyro_scale / imu_time_offset_s / encoder_time_offset_s (:mod:`ogfg.checks`).
    Figures: :func:`ogfg.figures.run_figures` (the CLI calls it after the job).
    Returns (drive, result, outputs)."""
    from ..pipeline import METRIC_KEYS, evaluate, read_checked, write_outputs
    from . import outputs as O

    options = options or SmootherOptions()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with progress.stage(f"reading {seq_dir}"):
        drive, _, check_warnings = read_checked(seq_dir, **(corrections or {}), bias_params=bias_params, gyro=gyro,
                                                calib=calib, **reader_options)
    with progress.stage("OG (start values and increments)"):
        og = run_og(drive, bias_params)
    from dataclasses import replace
    if gnss_sigma:
        options = replace(options, gnss=to_world_of_og(drive, og, gnss_from_ground_truth(drive, gnss_sigma,
                                                                                         seed=gnss_seed)))
    if gnss_velocity_sigma:
        vel = gnss_velocity_from_ground_truth(drive, gnss_velocity_sigma, rate_hz=10.0, seed=gnss_seed)
        options = replace(options, gnss_velocity=to_world_of_og(drive, og, vel, velocity=True))
    if incremental:
        from .isam import smooth_incremental
        with progress.stage("iSAM2 smoothing"):
            res = smooth_incremental(drive, options, og=og)
    else:
        with progress.stage(f"batch smoothing ({options.robust})"):
            res = smooth(drive, options, og=og, covariances=True)
    extra = O.smoother_metrics(res, res.trajectory)
    with progress.stage("metrics"):
        ev_og = evaluate(drive, og.trajectory)
        ev_sm = evaluate(drive, res.trajectory)
    ref, est_og, _, og_m = ev_og
    if og_m is not None:
        extra["og"] = {k: og_m[k] for k in METRIC_KEYS if k in og_m}
    consistency = O.consistency_warnings(res, ev_og, ev_sm, extra)
    res.report.extend(consistency)
    outputs = write_outputs(drive, res.trajectory, out, label="smoothed", extra_metrics=extra, plots=False,
                            warnings=check_warnings + og.warnings + consistency, evaluated=ev_sm)
    outputs.files.update(O.write_tables(res, out))
    (out / "smoother_report.txt").write_text("\n".join(res.report) + "\n")
    if outputs.metrics is not None:
        (out / "metrics.json").write_text(json.dumps(outputs.metrics, indent=2, default=_default) + "\n")
    return drive, res, outputs


def _default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)
