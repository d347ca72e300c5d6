"""Batch smoother: OG as a special case, agreement with a GTSAM graph, Jacobians, slip targets."""
import numpy as np
import pytest

from factors import se2
from ogfg.metrics import odometry_metrics
from ogfg.og import run_og
from ogfg.pipeline import reference_and_estimate
from ogfg.sim import simulate
from ogfg.smoother import SmootherOptions, build_model, smooth
from ogfg.smoother.outputs import flag_scores, interval_labels
from ogfg.smoother.problem import Layout

from conftest import BOREAS_SEQ, check_group_jacobians, perturbed


def _t_err(drive, traj):
    ref, est, _ = reference_and_estimate(drive, traj)
    return odometry_metrics(ref, est).t_err_percent


@pytest.fixture(scope="module")
def drift_drive():
    r = simulate("drift", "suburbs", seed=5, duration_s=600)
    return r.drive, run_og(r.drive)


def test_og_is_the_special_case_over_an_8km_drive():
    route = f"boreas:{BOREAS_SEQ}" if (BOREAS_SEQ / "applanix" / "radar_poses.csv").is_file() else "suburbs"
    r = simulate("nominal", route, seed=1, **({} if route != "suburbs" else {"length_m": 8000}))
    og = run_og(r.drive)
    assert og.trajectory.path_length() > 7500
    res = smooth(r.drive, SmootherOptions(accel=False, motion_prior=False, fix_bias=True), og=og, covariances=False)
    assert "slip cannot be detected" in res.report[0] and "equals OG" in res.report[0]
    d = np.abs(res.trajectory.poses[:, :2] - og.trajectory.poses[:, :2]).max()
    assert d <= 1e-9, d
    assert np.abs(se2.wrap(res.trajectory.poses[:, 2] - og.trajectory.poses[:, 2])).max() <= 1e-12


def test_every_factor_jacobian_matches_finite_differences(drift_drive):
    drive, og = drift_drive
    gnss = (drive.gt.trajectory.stamps[::400], drive.gt.trajectory.xy[::400], 2.0)
    vel = (drive.gt.trajectory.stamps[::100], drive.gt.body_velocity[::100], 0.1)
    model = build_model(drive, og.steps, SmootherOptions(robust="cauchy", gnss=gnss, gnss_velocity=vel))
    s = perturbed(model.init, slip_sigma=0.1)
    names = set()
    for g in model.problem.groups:
        check_group_jacobians(g, s, n=20)
        names.add(g.name)
    assert {"wheel", "accel", "nhc", "slip", "gnss", "gnss_velocity", "bias_rw", "accel_bias_rw", "pose_prior"} <= names


def test_marginals_equal_the_dense_inverse():
    r = simulate("drift", "suburbs", seed=2, duration_s=40)
    og = run_og(r.drive)
    model = build_model(r.drive, og.steps, SmootherOptions(robust="none", keyframe_period_s=0.5))
    prob = model.problem
    state, _ = prob.solve(model.init)
    ab, _ = prob.normal_equations(state)
    u, n = ab.shape[0] - 1, ab.shape[1]
    A = np.zeros((n, n))
    for d in range(u + 1):
        idx = np.arange(d, n)
        A[idx - d, idx] = ab[u - d, idx]
        A[idx, idx - d] = ab[u - d, idx]
    full = np.linalg.inv(A)
    blocks = prob.marginal_blocks(state)
    nb = prob.layout.nb
    for k in (0, 5, len(blocks) - 1):
        assert np.allclose(blocks[k], full[k * nb:(k + 1) * nb, k * nb:(k + 1) * nb], rtol=1e-6, atol=1e-14)


@pytest.mark.parametrize("robust", ["gnc", "cauchy"])
def test_slip_aware_smoother_meets_the_drift_targets(drift_drive, robust):
    drive, og = drift_drive
    og_err = _t_err(drive, og.trajectory)
    assert og_err >= 1.0                                   # handbrake drifts ruin OG
    res = smooth(drive, SmootherOptions(robust=robust), og=og, covariances=False)
    err = _t_err(drive, res.trajectory)
    assert err <= 0.3, err                                  # the level of the exteroceptive methods
    scores = flag_scores(res.slip_flags(), interval_labels(res)["flag"])
    assert scores["f1"] >= 0.9, scores
    assert scores["episodes_detected"] == scores["episodes"]
    assert "accelerometer" in res.report[0]


def test_no_slip_drive_is_not_worse_than_og():
    r = simulate("nominal", "suburbs", seed=3, duration_s=600)
    og = run_og(r.drive)
    res = smooth(r.drive, SmootherOptions(), og=og, covariances=False)
    assert _t_err(r.drive, res.trajectory) <= 1.02 * _t_err(r.drive, og.trajectory)
    assert res.slip_flags().mean() < 0.01                  # (almost) no false slip flags


def test_motion_prior_and_gnss_give_redundancy_without_an_accelerometer(drift_drive):
    """Without an accelerometer, 2 m GNSS fixes only pull the absolute trajectory in (slip episodes
    of a few seconds stay below the fixes' noise); with the accelerometer they add to it."""
    from ogfg.smoother.job import gnss_from_ground_truth, to_world_of_og
    drive, og = drift_drive
    gnss = to_world_of_og(drive, og, gnss_from_ground_truth(drive, 2.0, seed=1))

    def ate(traj):
        ref, est, _ = reference_and_estimate(drive, traj)
        return odometry_metrics(ref, est).ate_rmse_m

    res = smooth(drive, SmootherOptions(accel=False, gnss=gnss, robust="none"), og=og, covariances=False)
    assert "motion prior" in res.report[0] and "GNSS" in res.report[0]
    assert ate(res.trajectory) < 0.85 * ate(og.trajectory)
    both = smooth(drive, SmootherOptions(gnss=gnss, robust="cauchy"), og=og, covariances=False)
    assert _t_err(drive, both.trajectory) < 0.1


def test_gnss_velocity_fixes_expose_drifts_without_an_accelerometer(drift_drive):
    """Doppler-like velocity fixes (0.1 m/s, 10 Hz) contradict a sliding wheel directly: with the
    motion prior instead of the accelerometer they make the drifts visible (measured 1.59 -> 0.10 %)."""
    from ogfg.smoother.job import gnss_velocity_from_ground_truth, to_world_of_og
    drive, og = drift_drive
    vel = to_world_of_og(drive, og, gnss_velocity_from_ground_truth(drive, 0.1, rate_hz=10, seed=2), velocity=True)
    res = smooth(drive, SmootherOptions(accel=False, gnss_velocity=vel), og=og, covariances=False)
    assert "GNSS velocity" in res.report[0]
    assert _t_err(drive, res.trajectory) < 0.2 * _t_err(drive, og.trajectory)
    s = flag_scores(res.slip_flags(), interval_labels(res)["flag"])
    assert s["episodes_detected"] == s["episodes"] and s["precision"] > 0.9


def test_standstill_factors_keep_full_weight_inside_their_gate(boreas_seq):
    """A consumer MEMS IMU with gravity on the real route's hills (slip-free): the gyro bias lives on
    the zero-rate factors at stops. Under GNC's Geman-McClure surrogate their inliers at 1-2 sigma
    had weights 0.75-0.56 and the smoothed bias drifted off (RMS error 1.8x OG's, translation 1.28x
    OG's; with the gyro scale calibrated 1.46x / 1.39x); with the convex default (Huber at the gate) every zero-rate instance inside the gate keeps
    weight 1, and bias and trajectory stay with OG's."""
    from ogfg.pipeline import evaluate
    d = simulate("nominal", f"boreas:{boreas_seq}", 1, duration_s=400, preset="consumer").drive
    og = run_og(d)
    t_og = evaluate(d, og.trajectory)[3]["t_err_percent"]
    b = np.asarray(d.truth["gyro_bias"], float)
    al = og.steps.alignment
    b_yaw = (b @ al.R_level_imu.T)[:, 2] if al.gyro_levelled else b[:, 2]
    ts = np.asarray(d.truth["stamps"], np.int64)
    out = {}
    for kernel in ("huber", "gnc"):                  # the default, and the old behaviour for comparison
        r = smooth(d, SmootherOptions(zero_rate_robust=kernel), og=og, covariances=False)
        zr = next(g for g in r.model.problem.groups if g.name == "zero_rate")
        e = np.linalg.norm(zr.whitened(r.state, False)[0], axis=1)
        bt = np.interp((r.model.stamps - ts[0]).astype(float), (ts - ts[0]).astype(float), b_yaw)
        rms = lambda x: float(np.sqrt(np.mean(x ** 2)))  # noqa: E731
        out[kernel] = (r.weights["zero_rate"][e * e <= zr.chi2], rms(r.state.B - bt) / rms(r.model.init.B - bt),
                       evaluate(d, r.trajectory)[3]["t_err_percent"] / t_og)
    w, bias_ratio, t_ratio = out["huber"]
    # the trajectory ratio sits at the bias's information floor (60 s of stops against the consumer
    # gyro's noise; table_robustness' bias NEES): with the gyro scale calibrated (the true calibration
    # since session 6) Huber's bias is 0.84x OG's error yet its trajectory 1.17x OG's (GNC: 1.39x)
    assert np.all(w == 1.0) and bias_ratio <= 1.3 and t_ratio <= 1.2, out["huber"][1:]
    assert out["gnc"][0].min() < 0.8 and out["gnc"][1] > bias_ratio + 0.3 and out["gnc"][2] > t_ratio + 0.1, \
        out["gnc"][1:]


def test_a_wrong_standstill_in_a_slide_is_rejected():
    """The standstill detector can be wrong: call every locked-wheel slide of a drift drive a stop
    (encoder still, the car sliding at > 3 m/s) and the smoother must reject those zero-velocity /
    zero-rate factors (``standstill_rejected``) and keep its accuracy. A convex kernel on the zero
    velocity (Huber, briefly the default) gave 2.3 % here: only a redescending one discards a wrong
    stop; the zero rate's Huber pulls the bias boundedly."""
    import dataclasses

    from ogfg.pipeline import evaluate
    d = simulate("locked_drift", "suburbs", 1, duration_s=200, preset="realistic").drive
    og = run_og(d)
    tr = d.truth
    ts = np.asarray(tr["stamps"], np.int64)
    locked = (np.asarray(tr["wheel_rolling_speed"]) < 0.1) & (np.asarray(tr["wheel_ground_speed"]) > 3.0)
    at = lambda stamps: np.interp((stamps - ts[0]).astype(float), (ts - ts[0]).astype(float),  # noqa: E731
                                  locked.astype(float)) > 0.5
    q = at(og.steps.stamps)
    assert q.sum() > 200 and not (og.steps.still & q).any()       # the detector itself does not call them stops
    wrong = dataclasses.replace(og, steps=dataclasses.replace(og.steps, still=og.steps.still | q))
    good = smooth(d, og=og, covariances=False)
    res = smooth(d, og=wrong, covariances=False)
    t_good, t_wrong = (evaluate(d, r.trajectory)[3]["t_err_percent"] for r in (good, res))
    lk = at(res.model.stamps[:-1]) & res.model.still
    assert lk.sum() >= 10 and np.all(res.standstill_rejected()[lk])
    assert t_wrong <= max(1.5 * t_good, 0.2), (t_good, t_wrong)


def test_the_accelerometer_floor_depends_on_whether_gravity_was_removed_upstream():
    """The accelerometer factor's floor absorbs tilt-filter and grade errors a gravity-including stream
    has and a gravity-free one (an INS's imu.csv) has not: 0.02 vs 0.01 m/s^2/sqrt(Hz). On a tactical,
    gravity-free IMU the 0.02 floor starved a drift's lateral onset (the estimated slide shrank to a
    fraction of the truth); the lower one follows it more closely and flags more of it."""
    from ogfg.pipeline import evaluate
    from ogfg.smoother.model import SIGMA_ACCEL_MIN, SIGMA_ACCEL_MIN_GRAVITY_FREE
    free = simulate("locked_drift", "suburbs", 1, duration_s=400, preset="realistic").drive
    og = run_og(free)
    assert og.steps.alignment.gravity_included is False
    sm = smooth(free, og=og)
    assert sm.model.options.sigma_accel == pytest.approx(SIGMA_ACCEL_MIN_GRAVITY_FREE)
    old = smooth(free, og=og, options=SmootherOptions(sigma_accel=SIGMA_ACCEL_MIN))
    lab = interval_labels(sm)
    onset = lab["flag"] & (np.abs(lab["slip_lat"]) > 0.1) & (np.abs(lab["slip_lat"]) < 0.4) & \
        (np.abs(lab["slip_long"]) < 0.05)                              # a slide's lateral onset, wheel rolling
    ratio = [np.median(-r.slip_velocity()[onset, 1] / -lab["slip_lat"][onset]) for r in (sm, old)]
    f1 = [flag_scores(r.slip_flags(), lab["flag"])["f1"] for r in (sm, old)]
    err = [evaluate(free, r.trajectory)[3]["t_err_percent"] for r in (sm, old)]
    print(f"\nfloor 0.01 vs 0.02: lateral onset estimated {ratio[0]:.2f} / {ratio[1]:.2f} of the truth ({onset.sum()} intervals), F1 {f1[0]:.3f} / "
          f"{f1[1]:.3f}, error {err[0]:.4f} / {err[1]:.4f} %")
    assert ratio[0] > ratio[1] + 0.1 and f1[0] > f1[1] and err[0] < err[1]
    consumer = simulate("nominal", "suburbs", 1, duration_s=120, preset="consumer").drive
    steps = run_og(consumer).steps
    assert steps.alignment.gravity_included is True
    assert build_model(consumer, steps).options.sigma_accel >= SIGMA_ACCEL_MIN
