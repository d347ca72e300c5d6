"""Benchmarks: OG throughput on a synthetic 1-hour drive, and our Boreas metric vs pyboreas.

    /work/venv/bin/python experiments/bench_og.py [--hours 1] [--profile]

1. OG: 200 Hz gyro + 100 Hz encoder built in memory (ogfg.drive classes), ``ogfg.og.run_og`` timed
   best of 3; samples/s = (gyro + encoder samples) / time. Target >= 10 M samples/s.
   ``--profile`` adds a per-stage breakdown (merged time line, stationary mask, bias, increments,
   integration, Trajectory construction).
2. Metric (when pyboreas is importable and ../shared holds the Boreas sequence): a yaw-rate-biased
   prediction scored by ``ogfg.metrics`` and by pyboreas (both its dim-2 and dim-3 passes, as
   ``compute_kitti_metrics`` runs them), core and end to end (file reading included).
"""
from __future__ import annotations

import argparse
import contextlib
import io
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _tables import best_of  # noqa: E402  (shared timer)
from factors import se2  # noqa: E402
from ogfg import Calibration, Drive, EncoderData, ImuData  # noqa: E402
from ogfg import og  # noqa: E402
from ogfg.trajectory import Trajectory  # noqa: E402

SEQ = ROOT.parent / "shared" / "data" / "boreas" / "boreas-2021-09-02-11-42"


def synthetic_drive(hours=1.0, seed=0) -> Drive:
    """City-like drive: speed 0..15 m/s with a 20 s stop every ~3 min, smooth yaw rate, gyro
    noise and a 2e-3 rad/s bias; cumulative integer counts at 100 Hz, gyro at 200 Hz."""
    rng = np.random.default_rng(seed)
    T = hours * 3600.0
    t_enc = np.arange(0.0, T, 0.01)
    t_gyro = np.arange(0.0, T, 0.005)
    phase = t_gyro % 180.0
    speed = np.where(phase < 20.0, 0.0, 8.0 + 6.0 * np.sin(t_gyro / 37.0)) * np.clip((phase - 20.0) / 5.0, 0, 1)
    yaw = 0.15 * np.sin(t_gyro / 11.0) * (speed > 0)
    mpc = 0.00052209
    dist = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * 0.005)])
    counts = np.floor(np.interp(t_enc, t_gyro, dist) / mpc).astype(np.int64)
    gyro = np.zeros((len(t_gyro), 3))
    gyro[:, 2] = yaw + 2e-3 + rng.normal(0, 3e-3, len(t_gyro))
    t0 = 1_630_597_331_000_000_000
    enc = EncoderData(t0 + np.round(t_enc * 1e9).astype(np.int64), counts, "synthetic encoder")
    imu = ImuData(t0 + np.round(t_gyro * 1e9).astype(np.int64), gyro, None, "synthetic gyro")
    return Drive(enc, imu, Calibration(mpc), sequence=f"synthetic-{hours:g}h")


def profile_og(drive: Drive):
    """Per-stage timings of run_og (re-implements its sequence of calls, not its code)."""
    p = og.BiasParams()
    enc, imu = drive.encoder, drive.imu
    rows = []

    def stage(name, fn):
        dt, out = best_of(fn, 3)
        rows.append((name, dt))
        return out

    stage("check_coverage", lambda: og.check_coverage(drive))
    st = stage("union1d time line", lambda: np.union1d(enc.stamps, imu.stamps))
    tf = (st - st[0]).astype(float)
    stage("interp counts + gyro", lambda: (np.interp(tf, (enc.stamps - st[0]).astype(float), enc.counts.astype(float)),
                                           np.interp(tf, (imu.stamps - st[0]).astype(float), imu.yaw_rate)))
    bias_still = stage("bias_and_standstill (detector, IMU alignment, bias)", lambda: og.bias_and_standstill(drive, p))
    stage("estimate_bias", lambda: og.estimate_bias(imu.stamps, imu.yaw_rate, bias_still[1].mask, p))
    steps = stage("merged_steps (all of the above)", lambda: og.merged_steps(drive, p))
    xi = stage("xi column_stack + dtheta", lambda: np.column_stack([steps.d, np.zeros(len(steps)), steps.dtheta]))
    ex = stage("se2.exp", lambda: se2.exp(xi))
    poses = stage("se2.accumulate", lambda: se2.accumulate(ex))
    stage("Trajectory(...) validation", lambda: Trajectory(steps.stamps, poses))
    stage("what-if: union by stable sort", lambda: _union_sorted(enc.stamps, imu.stamps))
    stage("what-if: chord-form integration", lambda: _chord_og(steps.d, steps.dtheta))
    total = best_of(lambda: og.run_og(drive, p), 3)[0]
    print("  run_og stage breakdown (best of 3 each):")
    for name, dt in rows:
        print(f"    {name:34s} {dt * 1e3:8.1f} ms  ({dt / total * 100:5.1f} % of run_og)")
    print(f"    {'run_og total':34s} {total * 1e3:8.1f} ms")
    # what-if: run_og with np.union1d replaced by the sort-based merge (patched for this call only)
    orig = np.union1d
    try:
        np.union1d = _union_sorted
        fixed = best_of(lambda: og.run_og(drive, p), 3)[0]
    finally:
        np.union1d = orig
    n = len(enc) + len(imu)
    print(f"  what-if run_og with a sort-based union: {fixed * 1e3:.1f} ms -> {n / fixed / 1e6:.2f} M samples/s")


def _union_sorted(a, b):
    """Sorted union of two int arrays by one stable sort (timsort merges the two sorted runs) and
    a duplicate mask -- numpy 2.x's np.union1d goes through the hash-based np.unique."""
    s = np.sort(np.concatenate([np.ravel(a), np.ravel(b)]), kind="stable")
    return s[np.concatenate([[True], s[1:] != s[:-1]])]


def _chord_og(d, dtheta, start=(0.0, 0.0, 0.0)):
    """OG arc model in chord form: Exp([d, 0, dth]) moves d*sinc(dth/2) along theta + dth/2, so the
    world increments need one sin/cos pair per step (equal to se2.accumulate_exp to ~1e-10 m)."""
    th = start[2] + np.concatenate([[0.0], np.cumsum(dtheta)])
    h = 0.5 * dtheta
    small = np.abs(h) < 1e-6
    chord = d * np.where(small, 1.0 - h * h / 6.0, np.sin(h) / np.where(small, 1.0, h))
    mid = th[:-1] + h
    x = start[0] + np.concatenate([[0.0], np.cumsum(chord * np.cos(mid))])
    y = start[1] + np.concatenate([[0.0], np.cumsum(chord * np.sin(mid))])
    return np.column_stack([x, y, se2.wrap(th)])


def bench_og(hours: float, profile: bool):
    t = time.perf_counter()
    drive = synthetic_drive(hours)
    n = len(drive.encoder) + len(drive.imu)
    print(f"OG: synthetic {hours:g} h drive, {len(drive.imu)} gyro (200 Hz) + {len(drive.encoder)} "
          f"encoder (100 Hz) samples, built in {time.perf_counter() - t:.2f} s")
    dt, res = best_of(lambda: og.run_og(drive), 3)
    print(f"  run_og best of 3: {dt * 1e3:.1f} ms -> {n / dt / 1e6:.2f} M samples/s "
          f"(target >= 10 M/s: {'met' if n / dt >= 1e7 else 'MISSED'}); "
          f"{len(res.trajectory)} poses, path {res.trajectory.path_length() / 1000:.1f} km")
    import dataclasses
    soft = dataclasses.replace(drive, calib=dataclasses.replace(drive.calib, rear_compliance=np.radians(-0.23)))
    dtc, _ = best_of(lambda: og.run_og(soft), 3)
    print(f"  with a cornering compliance (Calibration.rear_compliance, the sideways step per sample): "
          f"{dtc * 1e3:.1f} ms = {dtc / dt:.2f} x rigid")
    if profile or n / dt < 1e7:
        profile_og(drive)


def bench_metric():
    try:
        import pyboreas  # noqa: F401
        from pyboreas.eval.odometry import eval_odom
        from pyboreas.utils.odometry import calc_sequence_errors, get_stats, read_traj_file_gt
    except ImportError:
        print("metric: pyboreas not importable -- skipped")
        return
    if not (SEQ / "applanix" / "radar_poses.csv").is_file():
        print(f"metric: {SEQ} not found -- skipped")
        return
    from ogfg import metrics as M
    from ogfg.writers import write_leaderboard

    gt = M.leaderboard_gt(SEQ)
    dt_s = np.diff(gt.stamps) * 1e-9
    rot = np.column_stack([np.zeros_like(dt_s), np.zeros_like(dt_s), 1e-3 * dt_s])
    pred = Trajectory(gt.stamps, se2.accumulate(se2.compose(rot, gt.relative_motions()), gt.poses[0]))
    F = np.diag([1.0, -1.0, -1.0, 1.0])
    T_gt = M.devkit_ground_truth(SEQ.parent, SEQ.name)[1]
    T_pred = F @ pred.inverse().matrices4()
    Tg_list, _ = read_traj_file_gt(str(SEQ / "applanix" / "radar_poses.csv"), np.eye(4), 2)

    print(f"metric: {SEQ.name}, 1e-3 rad/s yaw-rate-biased prediction, {len(gt)} frames")
    t_ours, m = best_of(lambda: M.sequence_metrics(T_gt, T_pred), 3)

    def pyb():
        out = []
        for dim in (2, 3):
            err, L = calc_sequence_errors(Tg_list, list(T_pred), 4, dim)
            out.append(get_stats(err, L)[:2])
        return out
    t_pyb, ((t2, r2), (t3, r3)) = best_of(pyb, 1)
    print(f"  core (segments, SE(2) + 3-D): ours {t_ours * 1e3:.1f} ms, pyboreas {t_pyb:.2f} s "
          f"-> {t_pyb / t_ours:.0f}x faster")
    print(f"  SE(2): ours {m.t_err_percent:.9f} %  {m.r_err_deg_per_100m / 100:.12f} deg/m")
    print(f"         pyb  {t2:.9f} %  {r2:.12f} deg/m   (rel. diff {abs(m.t_err_percent - t2) / t2:.1e}, "
          f"{abs(m.r_err_deg_per_100m / 100 - r2) / r2:.1e})")
    print(f"  3-D:   ours {m.devkit_3d_t_err_percent:.9f} %  {m.devkit_3d_r_err_deg_per_m:.12f} deg/m")
    print(f"         pyb  {t3:.9f} %  {r3:.12f} deg/m")

    with tempfile.TemporaryDirectory() as d:
        write_leaderboard(Path(d) / f"{SEQ.name}.txt", pred)
        t_dir, r = best_of(lambda: M.evaluate_directory(d, SEQ.parent), 3)
        buf = io.StringIO()
        t = time.perf_counter()
        with contextlib.redirect_stdout(buf):
            t_eval, r_eval = eval_odom(d, str(SEQ.parent), radar=True)
        t_e2e = time.perf_counter() - t
    mean = r["mean"]
    print(f"  end to end (read files + score): ogfg.metrics.evaluate_directory {t_dir * 1e3:.0f} ms, "
          f"pyboreas eval_odom(radar=True) {t_e2e:.2f} s -> {t_e2e / t_dir:.0f}x faster")
    print(f"    evaluate_directory: SE(2) {mean['t_err_percent']:.6f} % {mean['r_err_deg_per_100m']:.6f} deg/100 m; "
          f"3-D {mean['devkit_3d_t_err_percent']:.9f} % {mean['devkit_3d_r_err_deg_per_m']:.9f} deg/m")
    print(f"    eval_odom returns (3-D): {t_eval:.9f} % {r_eval:.9f} deg/m")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--profile", action="store_true", help="always print the run_og stage breakdown")
    ap.add_argument("--skip-metric", action="store_true")
    a = ap.parse_args(argv)
    bench_og(a.hours, a.profile)
    if not a.skip_metric:
        bench_metric()


if __name__ == "__main__":
    main()
