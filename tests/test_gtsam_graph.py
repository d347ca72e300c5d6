"""The smoother's graph is GTSAM's: ogfg's factors as CustomFactors (the same numpy math), a user's own
factors in the solve, GTSAM's elimination, gtsam's LM on the same graph gives the same answer."""
import gtsam
import numpy as np
import pytest
from conftest import perturbed
from gtsam.symbol_shorthand import L, X

from factors import se2
from ogfg.og import run_og
from ogfg.sim import simulate
from ogfg.smoother import SmootherOptions, build, smooth, solve
from ogfg.smoother.gtsam_factors import custom_factors, key_pattern
from ogfg.smoother.keys import KEY, state_values

LM_TIGHT = gtsam.LevenbergMarquardtParams()
LM_TIGHT.setRelativeErrorTol(1e-14)
LM_TIGHT.setAbsoluteErrorTol(1e-14)
LM_TIGHT.setMaxIterations(60)


@pytest.fixture(scope="module")
def short_drive():
    """30 s of a drift drive: 300 keyframes, small enough for gtsam's own LM on CustomFactors."""
    r = simulate("drift", "suburbs", seed=3, duration_s=30)
    return r.drive, run_og(r.drive)


def _xy(values, n):
    return np.array([[values.atPose2(X(k)).x(), values.atPose2(X(k)).y()] for k in range(n)])


def test_custom_factors_are_the_vectorised_factors(short_drive):
    """Every group instance as a gtsam CustomFactor: its whitened error and Jacobians (gtsam's
    linearize on a Python-owned Values) equal the vectorised group's, at a perturbed state."""
    drive, og = short_drive
    gt = drive.gt.trajectory
    gnss = (gt.stamps[::200], gt.xy[::200], 2.0)
    m = build(drive, SmootherOptions(robust="cauchy", gnss=gnss), og=og)
    s = perturbed(m.init, slip_sigma=0.05)
    lay = m.problem.layout
    v = state_values(s, lay)
    seen = set()
    for g in m.problem.groups:
        pattern = key_pattern(g, lay, s)
        facs = custom_factors(g, lay, s)
        assert len(facs) == len(g)
        sel = np.arange(0, len(g), max(1, len(g) // 7))
        rw, H = g.subset(sel).whitened(s, True)
        for i, n in enumerate(sel):
            f = facs[n]
            assert list(f.keys()) == [KEY[b](int(g.kf[n]) + off) for b, off in pattern]
            e = f.unwhitenedError(v)
            assert np.allclose(g.sqrt_info[n] @ e, rw[i], rtol=1e-12, atol=1e-12), g.name
            if g.robust is None:                      # robust: gtsam re-weights, checked through the solve
                A, b = f.linearize(v).jacobian()
                want = np.hstack([H[k][i] for k in pattern])
                assert np.allclose(A, want, rtol=1e-10, atol=1e-10 * max(1.0, np.abs(want).max())), g.name
                assert np.allclose(b, -rw[i], atol=1e-12)
        seen.add(g.name)
    assert {"wheel", "accel", "nhc", "slip", "gnss", "bias_rw", "zero_velocity", "pose_prior"} <= seen


def test_gtsam_lm_on_the_graph_equals_solve(short_drive):
    drive, og = short_drive
    m = build(drive, SmootherOptions(robust="none"), og=og)
    ours = solve(m)
    lm = gtsam.LevenbergMarquardtOptimizer(m.graph(), m.values(), LM_TIGHT).optimize()
    n = len(ours.state.X)
    assert np.abs(_xy(lm, n) - ours.state.X[:, :2]).max() <= 1e-6
    assert np.abs(np.array([lm.atVector(KEY["B"](k))[0] for k in range(n)]) - ours.state.B).max() <= 1e-9


def test_loop_closure_and_user_gnss_factor_equal_gtsam_lm(short_drive):
    """A loop closure (BetweenFactorPose2 between keyframes 25 s apart) and the user's own GNSS factor on
    their own key L(0) (a receiver offset): ``solve`` == gtsam LM on the same graph; both move the answer."""
    drive, og = short_drive
    m = build(drive, SmootherOptions(robust="none"), og=og)
    plain = solve(m)
    n = len(plain.state.X)
    i, j = 20, n - 30
    gt = drive.gt.trajectory.interpolate(m.stamps).poses           # GT frame in ENU
    from ogfg.smoother.job import odom_from_enu
    T = odom_from_enu(drive, og)                                    # ENU -> the smoother's world
    G = se2.compose(np.broadcast_to(T, gt.shape), gt)
    rel = gtsam.Pose2(*G[i]).between(gtsam.Pose2(*G[j]))
    extra = gtsam.NonlinearFactorGraph()
    extra.add(gtsam.BetweenFactorPose2(X(i), X(j), rel, gtsam.noiseModel.Isotropic.Sigma(3, 0.02)))
    # GNSS position of keyframe 150 with an unknown receiver offset L(0) (a user variable)
    def gnss(this, values, H):
        p = values.atPose2(this.keys()[0])
        off = values.atVector(this.keys()[1])
        Hp = np.zeros((2, 3), order="F")
        t = np.array([p.x(), p.y()])
        if H is not None:
            c, s_ = np.cos(p.theta()), np.sin(p.theta())
            Hp[:, :2] = [[c, -s_], [s_, c]]
            H[0], H[1] = Hp, np.asfortranarray(np.eye(2))
        return t + off - (G[150, :2] + [0.3, -0.2])
    extra.add(gtsam.CustomFactor(gtsam.noiseModel.Isotropic.Sigma(2, 0.05), [X(150), L(0)], gnss))
    extra.add(gtsam.PriorFactorVector(L(0), np.zeros(2), gtsam.noiseModel.Isotropic.Sigma(2, 1.0)))
    ev = gtsam.Values()
    ev.insert(L(0), np.zeros(2))
    res = solve(m, extra, ev)
    assert any("extra factors: 3" in line for line in res.report)
    full = m.graph()
    full.push_back(extra)
    v0 = m.values()
    v0.insert(ev)
    lm = gtsam.LevenbergMarquardtOptimizer(full, v0, LM_TIGHT).optimize()
    assert np.abs(_xy(lm, n) - res.state.X[:, :2]).max() <= 1e-6
    assert np.abs(lm.atVector(L(0)) - res.state.extra.atVector(L(0))).max() <= 1e-6
    assert np.abs(res.state.X[:, :2] - plain.state.X[:, :2]).max() > 1e-3         # the factors mattered
    got = gtsam.Pose2(*res.state.X[i]).between(gtsam.Pose2(*res.state.X[j]))
    assert np.abs(gtsam.Pose2.Logmap(rel.between(got))).max() < 0.05
    assert res.values().exists(L(0)) and "extra" in res.weights
    # the separator fast path (chain interior by banded Cholesky, gtsam on the 3 touched keyframes +
    # L(0)) is the general path's answer (gtsam eliminates every keyframe)
    assert res.problem.separator() is not None
    gen = solve(m, extra, ev, general=True)
    assert gen.problem.separator() is None
    assert np.abs(gen.state.X[:, :2] - res.state.X[:, :2]).max() <= 1e-9
    assert np.abs(gen.state.extra.atVector(L(0)) - res.state.extra.atVector(L(0))).max() <= 1e-9
    assert np.abs(gen.state.B - res.state.B).max() <= 1e-12


@pytest.fixture(scope="module")
def stop_drive():
    """40 s ending at a standstill: zero-velocity factors on both of the last two keyframes."""
    r = simulate("drift", "suburbs", seed=1, duration_s=40)
    return r.drive, run_og(r.drive)


@pytest.mark.parametrize("robust", ["none", "cauchy", "gnc"])
@pytest.mark.parametrize("which", ["short_drive", "stop_drive"])
def test_general_path_equals_the_banded_fast_path(which, robust, request):
    drive, og = request.getfixturevalue(which)
    m = build(drive, SmootherOptions(robust=robust), og=og)
    if which == "stop_drive":   # a per-keyframe factor on keyframes K-1 and K (once collided in one row)
        K = m.problem.layout.n_kf - 1
        zv = next(g for g in m.problem.groups if g.name == "zero_velocity")
        assert {K - 1, K} <= set(zv.kf.tolist())
    a = solve(m)
    b = solve(m, general=True)
    assert b.problem.general and not a.problem.general
    assert np.abs(a.state.X[:, :2] - b.state.X[:, :2]).max() <= 1e-9
    assert np.abs(a.state.B - b.state.B).max() <= 1e-12
    for order in ("colamd", "metis"):
        c = solve(m, general=True, ordering=order)
        assert np.abs(a.state.X[:, :2] - c.state.X[:, :2]).max() <= 1e-9, order


def test_gnc_rejects_a_wrong_robust_loop_closure(short_drive):
    """User factors take part in GNC: a loop closure 5 m off, with a robust noise model, is rejected
    (weight ~0, the answer of the plain chain); a correct one is kept (weight ~1)."""
    drive, og = short_drive
    m = build(drive, og=og)
    plain = solve(m)
    n = len(plain.state.X)
    i, j = 20, n - 30
    good = gtsam.Pose2(*plain.state.X[i]).between(gtsam.Pose2(*plain.state.X[j]))
    robust = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Cauchy.Create(3.37),
                                            gtsam.noiseModel.Isotropic.Sigma(3, 0.05))
    for rel, keep in ((good, True), (good.compose(gtsam.Pose2(5.0, 0.0, 0.0)), False)):
        extra = gtsam.NonlinearFactorGraph()
        extra.add(gtsam.BetweenFactorPose2(X(i), X(j), rel, robust))
        res = solve(m, extra)
        w = res.weights["extra"][0]
        assert (w > 0.9) if keep else (w < 0.01), w
        assert np.abs(res.state.X[:, :2] - plain.state.X[:, :2]).max() < 0.01


def test_og_special_case_through_the_graph_api(short_drive):
    drive, og = short_drive
    m = build(drive, SmootherOptions(accel=False, motion_prior=False, fix_bias=True), og=og)
    res = solve(m, general=True)
    assert np.abs(res.trajectory.poses[:, :2] - og.trajectory.poses[:, :2]).max() <= 1e-9
    lm = gtsam.LevenbergMarquardtOptimizer(m.graph(), m.values(), LM_TIGHT).optimize()
    assert np.abs(_xy(lm, len(res.state.X)) - res.state.X[:, :2]).max() <= 1e-6


def test_unknown_keys_and_a_failed_line_search_are_reported(short_drive):
    drive, og = short_drive
    m = build(drive, SmootherOptions(robust="none"), og=og)
    extra = gtsam.NonlinearFactorGraph()
    extra.add(gtsam.PriorFactorPose2(X(100000), gtsam.Pose2(), gtsam.noiseModel.Isotropic.Sigma(3, 1.0)))
    with pytest.raises(ValueError, match="neither a smoother variable"):
        solve(m, extra)
    # a factor whose Jacobian has the wrong sign: no Gauss-Newton step descends -> not converged
    def wrong(this, values, H):
        p = values.atPose2(this.keys()[0])
        if H is not None:
            H[0] = -np.asfortranarray(np.eye(3))
        return np.array([p.x() - 1e3, p.y(), p.theta()])
    extra = gtsam.NonlinearFactorGraph()
    extra.add(gtsam.CustomFactor(gtsam.noiseModel.Isotropic.Sigma(3, 0.01), [X(50)], wrong))
    res = solve(m, extra)
    assert res.info.line_search_failed and not res.info.converged
    assert any("not converged" in line for line in res.report)


def test_readme_add_your_own_factor_example_runs():
    """The README's five-line example, executed as written."""
    import re
    from pathlib import Path
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    block = re.search(r"```python\n(# add your own factor.*?)```", text, re.S)
    assert block, "README: the 'add your own factor' example is missing"
    code = block.group(1)
    drive = simulate("drift", "suburbs", seed=1, duration_s=40).drive
    ns = {"drive": drive}
    exec(compile(code, "README.md", "exec"), ns)
    assert ns["result"].info.converged


def test_smooth_is_build_then_solve(short_drive):
    drive, og = short_drive
    a = smooth(drive, og=og)
    b = solve(build(drive, og=og))
    assert np.array_equal(a.state.X, b.state.X)


def test_marginals_with_a_loop_closure_come_from_gtsam(short_drive):
    """With extra factors the pose covariances are GTSAM's marginals of the whole system: a loop closure
    tightens the far keyframe; without extra factors both paths give the block-tridiagonal result."""
    drive, og = short_drive
    m = build(drive, SmootherOptions(robust="none"), og=og)
    a = solve(m, covariances=True)
    n = len(a.state.X)
    extra = gtsam.NonlinearFactorGraph()
    rel = gtsam.Pose2(*a.state.X[0]).between(gtsam.Pose2(*a.state.X[n - 1]))
    extra.add(gtsam.BetweenFactorPose2(X(0), X(n - 1), rel, gtsam.noiseModel.Isotropic.Sigma(3, 0.01)))
    b = solve(m, extra, covariances=True)
    o = m.problem.layout.offset["X"]
    sa, sb = (np.sqrt(r.covariances[-1, o, o] + r.covariances[-1, o + 1, o + 1]) for r in (a, b))
    assert sb < 0.5 * sa
    # the general path's marginals of a pure chain equal the block-tridiagonal ones
    from ogfg.smoother.extra import ExtraFactors
    from ogfg.smoother.problem import Problem
    empty = gtsam.NonlinearFactorGraph()
    empty.add(gtsam.PriorFactorPose2(X(0), gtsam.Pose2(*a.state.X[0]), gtsam.noiseModel.Isotropic.Sigma(3, 1e6)))
    p = Problem(m.problem.layout, m.problem.groups, ExtraFactors(empty, m.problem.layout, None))
    got, want = p.marginal_blocks(a.state), a.covariances
    sd = np.sqrt(np.einsum("kii->ki", want))
    # to 1e-6 of the entry's scale sqrt(C_ii C_jj) (small cross terms differ by rounding from machine to machine)
    assert np.all(np.abs(got - want) <= 1e-6 * sd[:, :, None] * sd[:, None, :] + 1e-15)
