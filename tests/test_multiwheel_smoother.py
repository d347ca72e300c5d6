"""Several wheels in the smoother: the rolling-distance math (factors/wheels.py), the contrast factor
with per-wheel slip states (robust prior per wheel), OG as the special case, slip found from the
wheels alone."""
import numpy as np
import pytest
from conftest import check_group_jacobians, perturbed

from factors import se2
from factors.wheels import contrasts, rolling_distances
from ogfg.og import run_og
from ogfg.sim import simulate
from ogfg.sim.vehicle import WheelSetParams
from ogfg.smoother import SmootherOptions, build_model, smooth
from ogfg.smoother.outputs import flag_scores, interval_labels

WHEELS_ONLY = SmootherOptions(accel=False, motion_prior=False)     # two wheels + the gyro, nothing else


@pytest.fixture(scope="module")
def ice_drive():
    """A differential drive, 300 s; one wheel loses grip on ice patches (single-wheel slip)."""
    r = simulate("nominal", "suburbs", 1, duration_s=300, wheels=WheelSetParams("diff_drive", slip=("ice",)))
    return r.drive, run_og(r.drive)


def test_rolling_distance_is_the_arc_and_its_jacobians_are_exact():
    # a circular arc of length L and turn phi: the centre wheel rolls L, one 0.5 m to the left L - 0.5 phi
    L, phi = 2.0, 0.5
    rel = np.array([[L * np.sin(phi) / phi, L * (1 - np.cos(phi)) / phi, phi]])
    G = np.array([[0.0, 0.0, 0.0], [0.0, 0.5, 0.0], [0.3, -0.5, 0.0]])
    d = rolling_distances(np.zeros((1, 3)), rel, G)
    assert np.allclose(d[0], [L, L - 0.5 * phi, L + 0.5 * phi], atol=1e-12)
    assert np.allclose(contrasts(d).sum(axis=1), 0.0)
    rng = np.random.default_rng(0)
    K = 40
    X0 = np.column_stack([rng.normal(0, 10, (K, 2)), rng.uniform(-3, 3, K)])
    step = np.column_stack([rng.uniform(0, 2, K), rng.normal(0, 0.05, K), rng.normal(0, 0.3, K)])
    step[:5, 2] = rng.normal(0, 1e-5, 5)                      # the series branch near phi = 0
    X1 = se2.compose(X0, step)
    G = np.column_stack([rng.normal(0, 1, (4, 2)), rng.uniform(-3, 3, 4)])
    _, J0, J1 = rolling_distances(X0, X1, G, True)
    h = 1e-6
    for which, J in ((0, J0), (1, J1)):
        for c in range(3):
            dv = np.zeros((K, 3))
            dv[:, c] = h
            a, b = ((se2.compose(X0, se2.exp(dv)), X1), (se2.compose(X0, se2.exp(-dv)), X1)) if which == 0 else \
                ((X0, se2.compose(X1, se2.exp(dv))), (X0, se2.compose(X1, se2.exp(-dv))))
            num = (rolling_distances(*a, G) - rolling_distances(*b, G)) / (2 * h)
            assert np.abs(num - J[:, :, c]).max() < 1e-7, (which, c)


def test_multiwheel_factors_jacobians_match_finite_differences(ice_drive):
    drive, og = ice_drive
    model = build_model(drive, og.steps, SmootherOptions(robust="cauchy"))
    assert model.problem.layout.dims["W"] == 2 and "W" in model.problem.layout.offset
    by = {g.name: g for g in model.problem.groups}
    assert [n for n in by if n.startswith("wheels:")] == ["wheels:left", "wheels:right"]
    s = perturbed(model.init)
    check_group_jacobians(by["wheel_contrast"], s, {("X", 0), ("X", 1), ("W", 0)})
    check_group_jacobians(by["wheels:left"], s, {("W", 0)})
    check_group_jacobians(by["wheel"], s, {("X", 0), ("X", 1), ("B", 0), ("U", 0), ("W", 0)})
    # the two contrasts of a pair are each other's negatives: one rank of information, not two
    r = by["wheel_contrast"].evaluate(s, False)
    assert np.allclose(r[:, 0], -r[:, 1], atol=1e-12)
    # without slip states each wheel's contrast is a robust 1-D factor of its own
    m2 = build_model(drive, og.steps, SmootherOptions(robust="cauchy", slip_state=False))
    by2 = {g.name: g for g in m2.problem.groups}
    assert "W" not in m2.problem.layout.offset and by2["wheels:left"].robust is not None
    check_group_jacobians(by2["wheels:right"], perturbed(m2.init), {("X", 0), ("X", 1)})


def test_a_wheels_slip_state_takes_its_slip_out_of_the_distance():
    """One wheel of a pair counts 5 % too much for 2 s (spinning on ice): the contrast says which
    pair is wrong, the accelerometer which wheel; the slipping wheel's slip state takes its excess,
    the other wheel's stays at 0, and the smoothed path follows the good wheel -- the mean wheel no
    longer keeps half of every slip."""
    from ogfg.smoother.outputs import slip_table
    r = simulate("nominal", "suburbs", 3, duration_s=200, wheels=WheelSetParams("diff_drive", slip=("ice",)))
    drive, og = r.drive, run_og(r.drive)
    res = smooth(drive, SmootherOptions(), og=og, covariances=False)
    lab = interval_labels(res)
    ws = res.wheel_slip()
    assert set(ws) == {"left", "right"}
    cols = slip_table(res)
    assert {"slip_left_mps", "slip_right_mps"} <= set(cols)
    fl = res.wheel_flags()
    # where exactly one wheel is flagged, it carries the slip and the other one does not
    only = {n: fl[n] & ~fl[o] for n, o in (("left", "right"), ("right", "left"))}
    for n, o in (("left", "right"), ("right", "left")):
        if only[n].any():
            assert np.median(np.abs(ws[n][only[n]])) > 5 * np.median(np.abs(ws[o][only[n]]))
    assert any(v.any() for v in only.values())
    fs = flag_scores(res.slip_flags(), lab["flag"])
    assert fs["f1"] >= 0.8, fs
    # ... and the distance follows the good wheel: better than the mean wheel alone (0.017 vs 0.022 %;
    # 0.048 % before the gravity-free accelerometer floor, 0.02 -> 0.01, let the mean-wheel smoother
    # lean on the accelerometer too)
    from ogfg.pipeline import evaluate
    mean_only = smooth(drive, SmootherOptions(wheels=False), og=og, covariances=False)
    t_w, t_mean = (evaluate(drive, r.trajectory)[3]["t_err_percent"] for r in (res, mean_only))
    assert t_w <= 0.8 * t_mean, (t_w, t_mean)


def test_og_stays_the_special_case_without_the_wheel_factors(ice_drive):
    drive, og = ice_drive
    res = smooth(drive, SmootherOptions(accel=False, motion_prior=False, fix_bias=True, wheels=False), og=og,
                 covariances=False)
    assert not any(g.name.startswith("wheels:") for g in res.model.problem.groups)
    assert np.abs(res.trajectory.poses[:, :2] - og.trajectory.poses[:, :2]).max() <= 1e-9
    # a one-wheel drive has no contrast factors at all
    one = simulate("nominal", "suburbs", 1, duration_s=60).drive
    m = build_model(one, run_og(one).steps, SmootherOptions())
    assert not any(g.name.startswith("wheels:") for g in m.problem.groups)


def test_single_wheel_slip_is_found_from_two_wheels_and_the_gyro_alone(ice_drive):
    """No accelerometer, no motion prior: the wheel difference against the gyro's yaw is the only
    redundancy, and it exposes a wheel on ice (issue 10: F1 >= 0.8 on the simulator's episodes)."""
    drive, og = ice_drive
    res = smooth(drive, WHEELS_ONLY, og=og, covariances=False)
    assert res.model.redundancy == ["2 wheels"]
    assert "redundancy from: 2 wheels" in res.report[0]
    lab = interval_labels(res)
    fs = flag_scores(res.slip_flags(), lab["flag"])
    assert fs["f1"] >= 0.8 and fs["episodes_detected"] == fs["episodes"] > 0, fs
    assert set(res.wheel_flags()) == {"left", "right"}
    # without the second wheel the same drive has no redundancy and nothing is found
    none = smooth(drive, SmootherOptions(accel=False, motion_prior=False, wheels=False), og=og, covariances=False)
    assert not none.slip_flags().any()


def test_no_false_flags_on_a_slip_free_two_wheel_drive():
    r = simulate("nominal", "campus", 2, duration_s=200, wheels=WheelSetParams("rear_axle"))
    res = smooth(r.drive, WHEELS_ONLY, og=run_og(r.drive), covariances=False)
    assert res.slip_flags().mean() <= 0.01


def test_slip_csv_has_a_flag_per_wheel(ice_drive, tmp_path):
    from ogfg.smoother.outputs import slip_table
    drive, og = ice_drive
    res = smooth(drive, WHEELS_ONLY, og=og, covariances=False)
    cols = slip_table(res)
    assert {"flag_left", "flag_right"} <= set(cols)
    assert np.array_equal(cols["flag"].astype(bool), cols["flag_left"].astype(bool) | cols["flag_right"].astype(bool))


def test_cli_smooth_uses_the_wheels_and_can_leave_them_out(tmp_path):
    import csv

    from ogfg.cli import main
    sim = tmp_path / "sim"
    assert main(["-q", "simulate", "--scenario", "nominal", "--route", "suburbs", "--seed", "1", "--duration", "120",
                 "--wheels", "diff_drive", "--wheel-slip", "ice", "--out", str(sim)]) == 0
    for flag, expect in (([], True), (["--no-wheel-contrasts"], False)):
        out = tmp_path / f"out{len(flag)}"
        assert main(["-q", "smooth", str(sim), "--out", str(out), "--accel", "off", "--no-motion-prior", "--no-plots",
                     *flag]) == 0
        header = next(csv.reader(open(out / "slip.csv")))
        assert ("flag_left" in header) == expect
        assert ("2 wheels" in (out / "smoother_report.txt").read_text()) == expect


def test_per_wheel_slip_states_are_gtsam_variables_and_isam2_agrees():
    """The W(k) block as gtsam sees it: gtsam's LM on ``model.graph()`` (CustomFactors) equals
    ``solve``; iSAM2 (Gaussian, to its end) equals the batch optimum."""
    import gtsam

    from ogfg.smoother import W, build, smooth_incremental, solve
    r = simulate("nominal", "suburbs", 3, duration_s=25, wheels=WheelSetParams("diff_drive", slip=("ice",)))
    drive, og = r.drive, run_og(r.drive)
    opt = SmootherOptions(robust="none")
    m = build(drive, opt, og=og)
    assert "W" in m.problem.layout.offset
    ours = solve(m)
    lm_p = gtsam.LevenbergMarquardtParams()
    lm_p.setRelativeErrorTol(1e-14)
    lm_p.setAbsoluteErrorTol(1e-14)
    lm_p.setMaxIterations(60)
    lm = gtsam.LevenbergMarquardtOptimizer(m.graph(), m.values(), lm_p).optimize()
    n = len(ours.state.X)
    xy = np.array([[lm.atPose2(gtsam.symbol_shorthand.X(k)).x(), lm.atPose2(gtsam.symbol_shorthand.X(k)).y()]
                   for k in range(n)])
    assert np.abs(xy - ours.state.X[:, :2]).max() <= 1e-6
    w_lm = np.array([lm.atVector(W(k)) for k in range(n)])
    assert w_lm.shape == ours.state.W.shape and np.abs(w_lm - ours.state.W).max() <= 1e-6
    inc = smooth_incremental(drive, opt, og=og, covariances=False)
    best, _ = m.problem.solve(ours.state, max_iters=50, step_tol=1e-12, cost_tol=0.0)
    assert np.linalg.norm(inc.state.X[:, :2] - best.X[:, :2], axis=1).max() <= 1e-6
    assert np.abs(inc.state.W - best.W).max() <= 1e-6
