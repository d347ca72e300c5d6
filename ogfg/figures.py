"""The figures of one run (``ogfg og``, ``ogfg smooth``, ``ogfg demo``), from the drive and its
results, drawn with :mod:`ogfg.plots`:

* ``trajectory.png``: OG (and smoothed) vs GT in the evaluation frame (``ogfg.pipeline
  .reference_and_estimate``), true slip episodes (simulator labels) as a band on the GT path,
  flagged keyframe intervals as dots on the smoothed path;
* ``speed.png``: the wheel encoder's rolling speed, the GT ground speed of the wheel point along its
  rolling axis (and the smoothed one), over 0.1 s bins; flagged intervals shaded, true slip as a
  strip along the bottom;
* ``slip.png`` (smoother): slip-prior weight and estimated slip velocity (truth dotted);
* ``bias.png`` (smoother): gyro bias +-3 sigma, OG's estimate and the true bias;
* ``segment_errors.png`` (with GT): error per segment length for OG and smoothed.

Times are seconds since the first encoder sample; speeds m/s (wheel frame: x along the rolling
direction, so a locked wheel's rolling speed drops below the ground speed).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from factors import se2

from . import plots as P
from .drive import Drive
from .trajectory import Trajectory

BIN_S = 0.1           # speed bins [s]
MAX_PLOT_POINTS = 20000


def true_slip_intervals(drive: Drive) -> list[tuple[int, int]]:
    """(start, end) int64 ns of the simulator's slip episodes (``Drive.truth``), or []."""
    tr = drive.truth
    if not tr or "slip_flag" not in tr:
        return []
    st = np.asarray(tr["stamps"], np.int64)
    return [(int(st[a]), int(st[b - 1])) for a, b in P.runs(tr["slip_flag"])]


def flagged_intervals(result) -> list[tuple[int, int]]:
    """(start, end) int64 ns of runs of flagged keyframe intervals (interval i: stamps i..i+1)."""
    st = result.model.stamps
    return [(int(st[a]), int(st[b])) for a, b in P.runs(result.slip_flags())]


def _seconds(intervals, t0) -> list[tuple[float, float]]:
    return [((a - t0) * 1e-9, (b - t0) * 1e-9) for a, b in intervals]


def _forward_speed(traj: Trajectory, edges) -> np.ndarray:
    """Mean speed [m/s] along the trajectory frame's x axis over each bin (chord of the relative pose)."""
    m = (edges >= traj.stamps[0]) & (edges <= traj.stamps[-1])
    v = np.full(len(edges) - 1, np.nan)
    e = edges[m]
    if len(e) >= 2:
        poses = traj.interpolate(e).poses
        ok = m[:-1] & m[1:]
        v[ok] = se2.between(poses[:-1], poses[1:])[:, 0] / (np.diff(e) * 1e-9)
    return v


def speed_series(drive: Drive, smoothed: Trajectory | None = None) -> dict:
    """The speed series of ``speed.png``: label -> (bin centres [s since the first encoder sample],
    speed [m/s]). GT bins are at least two GT sample intervals long (GNSS fixes at a few Hz)."""
    enc = drive.encoder
    t0 = int(enc.stamps[0])

    def bins(step_s):
        edges = np.arange(t0, int(enc.stamps[-1]), int(step_s * 1e9), dtype=np.int64)
        return edges, ((edges[:-1] + edges[1:]) // 2 - t0) * 1e-9

    edges, t = bins(BIN_S)
    c = np.interp((edges - t0).astype(float), (enc.stamps - t0).astype(float), enc.counts.astype(float))
    series = {"wheel encoder (rolling speed)": (t, drive.calib.m_per_count * np.diff(c) / BIN_S)}
    if drive.gt is not None and len(drive.gt.trajectory) > 1:
        g = drive.gt.trajectory
        e_gt, t_gt = bins(max(BIN_S, 2e-9 * float(np.median(np.diff(g.stamps)))))
        wheel_gt = g.compose_right(np.asarray(drive.calib.T_gt_wheel, float), new_frame="wheel")
        series["GT (ground speed of the wheel)"] = (t_gt, _forward_speed(wheel_gt, e_gt))
    if smoothed is not None:
        series["smoothed (ground speed of the wheel)"] = (t, _forward_speed(smoothed, edges))
    return series


def _thin(*arrays):
    n = len(arrays[0])
    k = max(1, n // MAX_PLOT_POINTS)
    return [np.asarray(a)[::k] for a in arrays]


def run_figures(out_dir, drive: Drive, og_traj: Trajectory, metrics: dict | None, result=None) -> dict:
    """Write the figures of a run into ``out_dir``; returns {name: path}. ``og_traj``: OG's
    wheel-frame trajectory; ``result``: the SmootherResult (None for plain OG); ``metrics``: the
    run's metrics dict (smoothed at the top level and OG under ``"og"`` when smoothed)."""
    from .pipeline import reference_and_estimate
    out = Path(out_dir)
    seq = drive.sequence
    t0 = int(drive.encoder.stamps[0])
    true_ns = true_slip_intervals(drive)
    flag_ns = flagged_intervals(result) if result is not None else []
    true_s, flag_s = _seconds(true_ns, t0), _seconds(flag_ns, t0)
    files = {}

    ref, est_og, frame = reference_and_estimate(drive, og_traj)
    estimates = {"OG": est_og}
    if result is not None:
        estimates["smoothed"] = reference_and_estimate(drive, result.trajectory)[1]
    what = " vs ".join(estimates) + (" vs ground truth" if ref is not None else "")
    files["trajectory_png"] = P.plot_trajectories(out / "trajectory.png", ref, estimates,
                                                  title=f"{seq}: {what} ({frame} frame)",
                                                  true_slip=true_ns, flagged=flag_ns)

    series = speed_series(drive, result.trajectory if result is not None else None)
    files["speed_png"] = P.save_figure(out / "speed.png", lambda ax: (
        P.draw_speed(ax, {k: tuple(_thin(*v)) for k, v in series.items()}, flag_s, true_s),
        ax.set_xlabel("time [s]")), figsize=(7.0, 3.2), title=f"{seq}: wheel speed vs ground speed")

    if result is not None:
        from .smoother.outputs import slip_table
        cols = slip_table(result)
        t = (cols["stamp_ns"] - t0) * 1e-9
        truth = None
        if "true_slip_long_mps" in cols:
            truth = (t, cols["true_slip_long_mps"], cols["true_slip_lat_mps"])
        gate_weight = {"gnc": 0.25, "cauchy": 0.5}.get(result.model.options.robust)   # weight at the flag gate

        def slip(a1, a2):
            P.draw_slip_weight(a1, t, cols["weight"], gate_weight, flag_s, true_s)
            P.draw_slip_velocity(a2, t, cols["slip_long_mps"], cols["slip_lat_mps"], truth, flag_s, true_s)
            a2.set_xlabel("time [s]")
        files["slip_png"] = P.save_figure(out / "slip.png", slip, figsize=(7.0, 4.6), nrows=2, sharex=True,
                                          title=f"{seq}: slip weights and estimated slip")

        st = result.model.stamps
        sig = result.block_sigma("B")
        tr = drive.truth
        truth_b = None
        if tr and "gyro_bias" in tr:
            gb = np.asarray(tr["gyro_bias"])
            truth_b = tuple(_thin((np.asarray(tr["stamps"]) - t0) * 1e-9, gb[:, 2] if gb.ndim == 2 else gb))
        steps = result.og.steps
        og_b = tuple(_thin((steps.stamps - t0) * 1e-9, steps.bias))
        files["bias_png"] = P.save_figure(out / "bias.png", lambda ax: P.draw_bias(
            ax, (st - t0) * 1e-9, result.state.B, None if sig is None else sig[:, 0], truth_b, og_b),
            figsize=(7.0, 3.0), title=f"{seq}: gyro bias")

    if metrics is not None:
        seg = {"OG": metrics.get("og", {}), "smoothed": metrics} if result is not None else {"OG": metrics}
        seg = {k: v for k, v in seg.items() if "t_err_per_length" in v}
        files["segments_png"] = P.plot_segment_errors(out / "segment_errors.png", seg,
                                                      title=f"{seq}: error per segment length")
    return files
