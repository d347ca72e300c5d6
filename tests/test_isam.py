"""Incremental (iSAM2) smoother: final result == batch, OG special case, robust/GNC handling, fixed lag."""
import gtsam
import numpy as np
import pytest

from factors import se2
from ogfg.og import run_og
from ogfg.sim import simulate
from ogfg.smoother import SmootherOptions, smooth
from ogfg.smoother.isam import IncrementalInfo, default_isam_params, key, smooth_incremental
from ogfg.smoother.problem import multi_key_factor

OG_ONLY = dict(accel=False, motion_prior=False, nhc=False, zupt=False, fix_bias=True, robust="none")


@pytest.fixture(scope="module")
def drift():
    """90 s drift drive with accelerometer (900 keyframes at 10 Hz), slip episodes, stops."""
    r = simulate("drift", "suburbs", seed=0, duration_s=90)
    assert r.drive.imu.accel is not None
    return r.drive, run_og(r.drive)


@pytest.fixture(scope="module")
def gaussian(drift):
    """Batch result, the same batch Gauss-Newton run to convergence, and the options. ``smooth``
    stops at a relative cost decrease of 1e-9, which leaves it up to ~1e-6 m short of its own
    optimum on this drive; the comparison is with the converged optimum (and the default result)."""
    drive, og = drift
    opt = SmootherOptions(robust="none")
    batch = smooth(drive, opt, og=og, covariances=False)
    converged, info = batch.model.problem.solve(batch.state, max_iters=50, step_tol=1e-12, cost_tol=0.0)
    assert info.converged
    return batch, converged, opt


def _pos_diff(a, b):
    return float(np.linalg.norm(a.X[:, :2] - b.X[:, :2], axis=1).max())


def test_final_equals_batch_gaussian(drift, gaussian):
    drive, og = drift
    batch, best, opt = gaussian
    res = smooth_incremental(drive, opt, og=og)
    assert isinstance(res.info, IncrementalInfo) and res.info.converged
    assert res.info.factors_refreshed > 0                      # the online relinearisation did something
    # only what was stale was relinearised at the end: fewer than a full pass over the drive per pass
    n_refreshable = sum(len(g) for g in res.model.problem.groups if g.name in ("wheel", "accel", "nhc", "pose_prior"))
    assert 0 < sum(res.info.final_refreshed) and max(res.info.final_refreshed) < n_refreshable
    d = _pos_diff(res.state, best)
    print(f"iSAM2 vs converged batch {d:.1e} m, vs smooth() {_pos_diff(res.state, batch.state):.1e} m")
    assert d <= 1e-6
    assert _pos_diff(res.state, batch.state) <= 1e-6 + _pos_diff(batch.state, best)
    assert np.abs(se2.wrap(res.state.X[:, 2] - best.X[:, 2])).max() <= 1e-9
    assert np.abs(res.state.B - best.B).max() <= 1e-9
    assert np.abs(res.state.V - best.V).max() <= 1e-6
    assert np.abs(res.trajectory.poses[:, :2] - batch.trajectory.poses[:, :2]).max() <= 1e-6 + _pos_diff(batch.state, best)
    # the online estimate (before the final passes) is a different, worse answer
    assert _pos_diff(res.info.online_state, best) > 1e-4
    assert res.covariances.shape == batch.model.problem.marginal_blocks(batch.state).shape


def test_outputs_and_timings(drift, gaussian):
    drive, og = drift
    *_, opt = gaussian
    res = smooth_incremental(drive, opt, og=og, update_every=25, final_passes=1, covariances=False)
    n_kf = len(res.state)
    assert res.info.updates == int(np.ceil((n_kf - 1) / 25))
    assert len(res.info.update_times_s) == res.info.updates and np.all(res.info.update_times_s > 0)
    assert res.info.update_keyframes[-1] == n_kf
    for k in ("online_s", "final_s", "per_update_ms_first10", "per_update_ms_last10", "total_s"):
        assert res.timings[k] > 0
    assert res.info.iterations == 1 and not res.info.converged  # one pass cannot have converged
    assert any("iSAM2" in line and "NOT converged" in line for line in res.report)
    assert np.all(np.abs(res.state.X[:, 2]) <= np.pi)          # headings wrapped again on output
    assert res.trajectory.meta["estimator"] == "smoother-isam2"


def test_og_special_case_equals_og(drift):
    """Wheel + gyro only with the bias fixed: a tree with zero residual, the result is OG."""
    drive, og = drift
    opt = SmootherOptions(**OG_ONLY)
    for kw in (dict(), dict(update_every=1), dict(fixed_lag_s=3.0)):
        res = smooth_incremental(drive, opt, og=og, covariances=False, **kw)
        assert res.model.problem.layout.blocks == ["X"]
        assert np.abs(res.trajectory.poses[:, :2] - og.trajectory.poses[:, :2]).max() <= 1e-9, kw
        assert np.abs(se2.wrap(res.trajectory.poses[:, 2] - og.trajectory.poses[:, 2])).max() <= 1e-11, kw


def test_cauchy_close_to_batch(drift):
    drive, og = drift
    opt = SmootherOptions(robust="cauchy")
    batch = smooth(drive, opt, og=og, covariances=False)
    res = smooth_incremental(drive, opt, og=og, covariances=False)
    # IRLS converges linearly and the batch stops at its own tolerance (~1e-5 m here): same minimum
    d = _pos_diff(res.state, batch.state)
    print(f"cauchy: iSAM2 vs batch {d:.2e} m after {res.info.iterations} final passes")
    assert d < 1e-3
    assert res.info.converged
    assert np.abs(res.weights["slip"] - batch.weights["slip"]).max() < 1e-3
    assert np.array_equal(res.slip_flags(), batch.slip_flags())
    assert res.slip_flags().any()                              # the drift episodes are flagged


def test_gnc_is_replaced_by_cauchy(drift):
    drive, og = drift
    res = smooth_incremental(drive, SmootherOptions(robust="gnc"), og=og, final_passes=2, covariances=False)
    assert res.info.robust == "cauchy"
    assert res.model.options.robust == "cauchy"
    assert any("GNC" in line and "Cauchy" in line for line in res.report)
    assert "slip" in res.weights and np.all(np.isfinite(res.state.X))


def test_fixed_lag(drift, gaussian):
    drive, og = drift
    *_, opt = gaussian
    # a lag longer than the drive marginalises nothing: the online iSAM2 estimate, update for update
    exact = default_isam_params(wildfire=0.0)      # the fixed-lag default: exact back-substitution
    full = smooth_incremental(drive, opt, og=og, final_passes=0, covariances=False, isam_params=exact)
    long = smooth_incremental(drive, opt, og=og, fixed_lag_s=1000.0, covariances=False)
    assert _pos_diff(long.state, full.state) <= 1e-9
    # a short lag: per keyframe the estimate when it left the window; still close to the smoother
    lag = smooth_incremental(drive, opt, og=og, fixed_lag_s=5.0, covariances=False)
    assert any("fixed-lag" in line for line in lag.report)
    assert lag.trajectory.meta["estimator"] == "smoother-fixed-lag"
    assert 1e-6 < _pos_diff(lag.state, full.state) < 2.0
    # the keyframes of the last 5 s are the smoother's final estimate: those agree best
    t = (lag.stamps - lag.stamps[-1]) * 1e-9
    tail = t > -4.0
    assert np.abs(lag.state.B[tail] - full.state.B[tail]).max() < np.abs(lag.state.B - full.state.B).max()


@pytest.mark.parametrize("n", [4, 5, 6])
def test_multi_key_factor_is_exact(n):
    """The >3-key JacobianFactor built through auxiliary variables is the dense quadratic."""
    rng = np.random.default_rng(n)
    m = 4
    dims = rng.integers(1, 4, n)
    keys = [key("abcdefg"[t], 7) for t in range(n)]
    Js = [rng.normal(size=(m, d)) * 10.0 ** rng.uniform(-2, 6) for d in dims]
    b = rng.normal(size=m)
    f = multi_key_factor(keys, Js, b)
    assert sorted(f.keys()) == sorted(keys)
    xs = [rng.normal(size=d) for d in dims]
    vv = gtsam.VectorValues()
    for k, x in zip(keys, xs):
        vv.insert(int(k), x)
    want = 0.5 * np.sum((sum(J @ x for J, x in zip(Js, xs)) - b) ** 2)
    assert abs(f.error(vv) - want) <= 1e-12 * max(want, 1.0)


def test_bad_arguments(drift):
    drive, og = drift
    with pytest.raises(ValueError, match="update_every"):
        smooth_incremental(drive, SmootherOptions(**OG_ONLY), og=og, update_every=0)
    with pytest.raises(ValueError, match="fixed_lag_s"):
        smooth_incremental(drive, SmootherOptions(**OG_ONLY), og=og, fixed_lag_s=0.0)
