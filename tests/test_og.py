"""OG integration: the paper's equations, the merged time line, the gyro-bias estimator."""
import math

import numpy as np
import pytest

from factors import se2
from ogfg import Calibration, Drive, EncoderData, ImuData
from ogfg.og import BiasParams, estimate_bias, integrate_increments, merged_steps, run_og


def make_drive(t_enc, counts, t_gyro, w, mpc=1e-3):
    enc = EncoderData((np.asarray(t_enc) * 1e9).round().astype(np.int64), counts, "enc")
    g = np.zeros((len(t_gyro), 3))
    g[:, 2] = w
    imu = ImuData((np.asarray(t_gyro) * 1e9).round().astype(np.int64), g, None, "gyro")
    return Drive(enc, imu, Calibration(mpc, (0.0, 0.0, 0.0)))


def paper_og_scalar(t, c, w, mpc, b):
    """Sample-by-sample OG exactly as the paper writes it (scalar math, python loop)."""
    x = y = th = 0.0
    out = [(x, y, th)]
    for i in range(len(t) - 1):
        d = mpc * (c[i + 1] - c[i])
        dth = 0.5 * (w[i] - b + w[i + 1] - b) * (t[i + 1] - t[i])
        if abs(dth) < 1e-12:
            dx, dy = d, 0.0
        else:
            dx, dy = d / dth * math.sin(dth), d / dth * (1.0 - math.cos(dth))
        # p_{i+1} = p_i + R(theta_i) dp  (the p_i term the paper's equation drops)
        x += math.cos(th) * dx - math.sin(th) * dy
        y += math.sin(th) * dx + math.cos(th) * dy
        th += dth
        out.append((x, y, th))
    return np.array(out)


def test_matches_scalar_paper_equations_on_common_time_line():
    rng = np.random.default_rng(1)
    n = 3000
    t = np.arange(n) * 0.01
    speed = 5 + 3 * np.sin(t / 3)
    counts = np.concatenate([[0], np.cumsum(np.round(speed[1:] * 0.01 / 1e-3))]).astype(np.int64)
    w = 0.3 * np.sin(t / 2) + rng.normal(0, 0.01, n) + 0.004
    drive = make_drive(t, counts, t, w)
    res = run_og(drive, BiasParams(fixed=0.004))
    ref = paper_og_scalar(t, counts, w, 1e-3, 0.004)
    assert len(res.trajectory) == n  # same stamps -> the merged time line is the common one
    assert np.abs(res.trajectory.xy - ref[:, :2]).max() < 1e-9
    assert np.abs(se2.wrap(res.trajectory.theta - ref[:, 2])).max() < 1e-12


def test_arc_model_is_exact_on_a_circle():
    # constant speed 10 m/s and yaw rate 0.1 rad/s: a circle of radius 100 m, exact for the arc model
    t_enc = np.arange(0, 30.0001, 0.01)
    t_gyro = np.arange(0, 30.0001, 0.005)
    mpc = 1e-6
    counts = np.round(10 * t_enc / mpc).astype(np.int64)
    drive = make_drive(t_enc, counts, t_gyro, np.full(len(t_gyro), 0.1), mpc)
    res = run_og(drive, BiasParams(fixed=0.0))
    th = 0.1 * res.trajectory.t
    exact = np.column_stack([100 * np.sin(th), 100 * (1 - np.cos(th))])
    assert np.abs(res.trajectory.xy - exact).max() < 1e-6   # counts quantised at 1 um
    assert np.abs(se2.wrap(res.trajectory.theta - th)).max() < 1e-12


def test_merged_time_line_uses_both_streams_and_exact_gyro_integral():
    t_enc = np.arange(0, 10.0001, 0.01)
    t_gyro = np.arange(0, 10.0001, 0.005) + 0.0013
    t_gyro = t_gyro[t_gyro <= 10]
    counts = np.round(2.0 * t_enc / 1e-3).astype(np.int64)
    w = 0.2 * t_gyro  # linear in time: the trapezoid of the piecewise-linear gyro is exact
    drive = make_drive(t_enc, counts, t_gyro, w)
    steps = merged_steps(drive, BiasParams(fixed=0.0))
    assert set(drive.imu.stamps[drive.imu.stamps <= drive.encoder.stamps[-1]]) <= set(steps.stamps)
    ts = steps.stamps * 1e-9
    assert np.allclose(np.cumsum(steps.dtheta), 0.1 * (ts[1:] ** 2 - ts[0] ** 2), atol=1e-12)
    assert steps.d.sum() == pytest.approx(1e-3 * (np.interp(ts[-1], t_enc, counts) - np.interp(ts[0], t_enc, counts)))


def test_bias_initialised_from_first_still_window_and_updated_at_stops():
    rng = np.random.default_rng(2)
    dt = 0.005
    t = np.arange(0, 120, dt)
    # still 0-5 s, drive 5-60 s, still 60-100 s (bias has changed), drive after
    moving = ((t > 5) & (t < 60)) | (t > 100)
    # accelerate / brake at 2 m/s^2 (a physical stop: the detector rejects stops from speed in 0 s)
    speed = np.clip(np.minimum.reduce([2 * (t - 5), 2 * (60 - t)]), 0, 8) + np.clip(2 * (t - 100), 0, 8)
    counts = np.round(np.cumsum(speed) * dt / 1e-3).astype(np.int64)
    true_bias = np.where(t < 30, 0.01, 0.013)
    w = true_bias + rng.normal(0, 0.002, len(t)) + np.where(moving, 0.05 * np.sin(t), 0.0)
    drive = make_drive(t, counts, t, w)
    res = run_og(drive, BiasParams(init_s=2.0, tau_s=5.0))
    b = np.interp(t, res.trajectory.t, res.steps.bias)
    assert abs(b[np.searchsorted(t, 10)] - 0.01) < 5e-4       # from the first 2 s
    assert abs(b[np.searchsorted(t, 50)] - 0.01) < 5e-4       # held while moving
    assert abs(b[np.searchsorted(t, 99)] - 0.013) < 5e-4      # low-pass converged during the stop
    assert abs(b[np.searchsorted(t, 110)] - b[np.searchsorted(t, 101)]) < 1e-6   # held again
    # with the update disabled the bias stays at the initial estimate
    res2 = run_og(drive, BiasParams(update_during_stops=False))
    assert np.ptp(res2.steps.bias) == 0.0


def test_bias_without_stationary_data_warns():
    t = np.arange(0, 20, 0.01)
    counts = np.round(5 * t / 1e-3).astype(np.int64)
    res = run_og(make_drive(t, counts, t, np.full(len(t), 0.01)))
    assert res.warnings and "never stands still" in res.warnings[0]
    assert np.all(res.steps.bias == 0.0)
    b, w = estimate_bias(np.arange(10) * 10**7, np.ones(10), np.zeros(10, bool), BiasParams(fixed=0.5))
    assert np.all(b == 0.5) and not w


def test_rollback_after_stop_still_counts_as_stationary():
    dt = 0.01
    t = np.arange(0, 10, dt)
    counts = np.zeros(len(t), np.int64)
    counts[t > 4] = -4    # rolls back 4 mm after stopping
    w = np.full(len(t), 0.02)
    steps = merged_steps(make_drive(t, counts, t, w), BiasParams())
    assert steps.still.all()
    assert np.allclose(steps.bias, 0.02)


def test_gyro_must_cover_encoder_span():
    t = np.arange(0, 20, 0.01)
    counts = np.arange(len(t), dtype=np.int64)
    drive = make_drive(t, counts, t[t > 5], np.zeros(np.count_nonzero(t > 5)))
    with pytest.raises(ValueError, match="do not cover the encoder span"):
        run_og(drive)


def test_output_at_arbitrary_stamps_interpolates():
    t = np.arange(0, 10.0001, 0.01)
    counts = np.round(3 * t / 1e-4).astype(np.int64)
    drive = make_drive(t, counts, t, np.zeros(len(t)), 1e-4)
    res = run_og(drive, BiasParams(fixed=0.0))
    q = (np.array([0.1234, 5.0, 9.87654]) * 1e9).astype(np.int64)
    tr = res.at(q)
    assert np.allclose(tr.poses[:, 0], 3 * q * 1e-9, atol=1e-4)


def test_integrate_increments_matches_gtsam_pose2_chain():
    gtsam = pytest.importorskip("gtsam")
    rng = np.random.default_rng(3)
    d = rng.uniform(0, 1, 200)
    dth = rng.normal(0, 0.05, 200)
    tr = integrate_increments(np.arange(201) * 10**8, d, dth, start=(1.0, 2.0, 0.3))
    P = gtsam.Pose2(1.0, 2.0, 0.3)
    for k in range(200):
        P = P.compose(gtsam.Pose2.Expmap(np.array([d[k], 0.0, dth[k]])))
    assert np.allclose(tr.poses[-1], [P.x(), P.y(), P.theta()], atol=1e-10)
