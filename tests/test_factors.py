"""Wheel+gyro CustomFactor, motion factors, robust noise, Python Gauss-Newton and OG exactness."""
import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import B, X

from factors import motion, noise, se2
from factors import preintegration as P
from factors import wheel_gyro as W
from ogfg.graph import build_odometry_graph, chain_ordering, gauss_newton, run_with_big_stack


# ----------------------------------------------------------------------------- helpers

def pose(p):
    return gtsam.Pose2(float(p[0]), float(p[1]), float(p[2]))


def elementary(k, h):
    """Exp(h e_k) exactly (a single tangent component: no sin/cos series involved)."""
    out = np.zeros(3)
    out[k] = h
    return out


def numeric_jacobians(Xi, Xj, db, dT, Jb, h=1e-4):
    """Richardson central differences of factors.wheel_gyro.residual under right perturbations."""
    def res(a, b, c):
        return W.residual(a, b, c, dT, Jb)

    def central(f, hh):
        return np.column_stack([(f(elementary(k, hh)) - f(elementary(k, -hh))) / (2 * hh) for k in range(3)])

    def rich(f):
        return (4 * central(f, h / 2) - central(f, h)) / 3

    Hi = rich(lambda p: res(se2.compose(Xi, p), Xj, db))
    Hj = rich(lambda p: res(Xi, se2.compose(Xj, p), db))
    Hb = rich(lambda p: res(Xi, Xj, db + p[0]))[:, :1]
    return Hi, Hj, Hb


def synthetic_drive(n=10000, hz=100.0, varying=False, seed=0, bias_offset=0.0, gyro_noise=2e-3):
    """Raw OG steps of a curvy 100 s drive with stops (v < 0 clipped), gyro bias 4e-3 rad/s.

    Returns stamps (n+1,) ns, d, dtheta_raw, dt (n,), the OG bias estimate per stamp, still flags,
    the true bias per stamp. ``varying``: true bias drifts and the estimate follows it only while still.
    ``gyro_noise`` white-noise density [rad/s/sqrt(Hz)].
    """
    rng = np.random.default_rng(seed)
    t = np.arange(n + 1) / hz
    v = np.clip(12 * np.sin(2 * np.pi * t / 45) + 4, 0, None)
    w = v * (0.06 * np.sin(2 * np.pi * t / 13) + 0.02 * np.sin(2 * np.pi * t / 5.3))
    b_true = 0.004 + (0.002 * np.sin(2 * np.pi * t / 60) if varying else np.zeros(n + 1))
    wm = w + b_true + rng.normal(0, gyro_noise * np.sqrt(hz), n + 1)
    dt = np.diff(t)
    d = 0.5 * (v[:-1] + v[1:]) * dt
    dth = 0.5 * (wm[:-1] + wm[1:]) * dt
    still = v < 1e-9
    if varying:                     # OG-like: the estimate is updated only at standstill, held otherwise
        idx = np.where(still, np.arange(n + 1), 0)
        np.maximum.accumulate(idx, out=idx)
        b_est = np.where(still[idx], b_true[idx], 0.004)
    else:
        b_est = np.full(n + 1, 0.004)
    return (t * 1e9).round().astype(np.int64), d, dth, dt, b_est + bias_offset, still, b_true


def og_poses(d, dth, dt, b_est):
    b_step = 0.5 * (b_est[:-1] + b_est[1:])
    return se2.accumulate_exp(np.column_stack([d, np.zeros_like(d), dth - b_step * dt]))


# ----------------------------------------------------------------------------- the factor

def test_jacobians_vs_numerical():
    rng = np.random.default_rng(3)
    worst = 0.0
    for trial in range(300):
        Xi = np.array([rng.normal(0, 5), rng.normal(0, 5), rng.uniform(-np.pi, np.pi)])
        dT = np.array([rng.uniform(0.1, 3), rng.normal(0, 0.05), rng.normal(0, 0.2) * (trial % 3 != 0)])
        Jb = np.array([rng.normal(0, 0.05), rng.normal(0, 0.1), -rng.uniform(0.05, 1)])
        db = rng.normal(0, 2e-3) * (trial % 4 != 0)                   # nonzero bias offset mostly
        pert = np.array([rng.normal(0, .1), rng.normal(0, .1), rng.normal(0, .02)]) * 10.0 ** -rng.integers(0, 6)
        if trial % 2 == 0:                                             # near-zero rotation of the error
            pert[2] = rng.choice([0.0, 1e-12, 1e-9, 1e-7, 1.1e-5, 2e-5, 1e-4, 1e-3])
        Xj = se2.compose(se2.compose(Xi, se2.compose(dT, se2.exp(Jb * db))), se2.exp(pert))
        _, Hi, Hj, Hb = W.residual(Xi, Xj, db, dT, Jb, jacobians=True)
        Ni, Nj, Nb = numeric_jacobians(Xi, Xj, db, dT, Jb)
        for A, N in ((Hi, Ni), (Hj, Nj), (Hb, Nb)):
            worst = max(worst, np.abs(A - N).max() / max(1.0, np.abs(N).max()))
    assert worst < 1e-9, worst


def test_custom_factor_wiring_and_zero_error():
    """Through gtsam: linearize gives [H_i H_j H_b] (unit noise), and e = 0 at the prediction."""
    dT = np.array([1.7, 0.03, 0.21])
    Jb = np.array([-0.01, -0.08, -0.1])
    b_ref = 0.004
    f = W.wheel_gyro_factor(X(0), X(1), B(0), dT, Jb, b_ref, np.eye(3))
    Xi = np.array([3.0, -2.0, 0.7])
    for db in (0.0, 3e-3):
        Xj = se2.compose(Xi, se2.compose(dT, se2.exp(Jb * db)))
        v = gtsam.Values()
        v.insert(X(0), pose(Xi))
        v.insert(X(1), pose(Xj))
        v.insert(B(0), np.array([b_ref + db]))
        assert np.abs(f.unwhitenedError(v)).max() < 1e-14
        v.update(X(1), pose(se2.compose(Xj, [0.1, -0.05, 0.02])))
        A, b = f.linearize(v).jacobian()
        e, Hi, Hj, Hb = W.residual(Xi, se2.compose(Xj, [0.1, -0.05, 0.02]), db, dT, Jb, True)
        assert np.allclose(A, np.hstack([Hi, Hj, Hb]), rtol=0, atol=1e-13)
        assert np.allclose(b, -e, atol=1e-15)
        assert np.allclose(f.unwhitenedError(v), e, atol=1e-15)


def test_noise_model_keeps_tiny_correlations():
    """smart=False: a short interval's tiny (abs < 1e-9) off-diagonals are not dropped (notes P1)."""
    pre = P.preintegrate(np.full(2, 0.02), np.full(2, 1e-3), np.full(2, 1e-3), 0.0, [0, 2])
    S = pre.cov[0]
    off = np.abs(S[np.triu_indices(3, 1)])
    assert off.max() < 1e-9 and off.min() > 0
    e = np.array([1e-4, 2e-4, -3e-5])
    exact = e @ np.linalg.solve(S, e)
    assert np.isclose(np.sum(W.noise_model(S).whiten(e) ** 2), exact, rtol=1e-10)
    smart = gtsam.noiseModel.Gaussian.Covariance(S)              # the pitfall: becomes Diagonal
    assert not np.isclose(np.sum(smart.whiten(e) ** 2), exact, rtol=1e-4)


# ----------------------------------------------------------------------------- motion helpers

def test_motion_factors():
    v = gtsam.Values()
    v.insert(X(0), gtsam.Pose2(1, 2, 0.3))
    v.insert(X(1), gtsam.Pose2(1, 2, 0.3))
    v.insert(B(0), np.array([0.004]))
    v.insert(B(1), np.array([0.0041]))
    rw = motion.bias_random_walk(B(0), B(1), 2e-5, 4.0)
    assert np.isclose(rw.noiseModel().sigmas()[0], 4e-5)
    assert np.isclose(rw.error(v), 0.5 * (1e-4 / 4e-5) ** 2)
    assert motion.bias_random_walk(B(0), B(1), 2e-5, 4.0, delta=1e-4).error(v) < 1e-20
    zv = motion.zero_velocity(X(0), X(1))
    assert zv.error(v) == 0.0
    zr = motion.zero_rate(B(0), 0.0045, 9.0, 3e-3)
    assert np.isclose(zr.noiseModel().sigmas()[0], 1e-3)
    assert np.isclose(zr.error(v), 0.5 * (5e-4 / 1e-3) ** 2)
    with pytest.raises(ValueError):
        motion.bias_random_walk(B(0), B(1), 2e-5, 0.0)
    still = np.array([0, 1, 1, 1, 1, 0, 1, 1], bool)       # per stamp (N+1 = 8)
    assert motion.still_intervals(still, [0, 1, 4, 5, 7]).tolist() == [False, True, False, False]
    assert motion.still_intervals(still, [0, 1, 3, 4, 6, 7]).tolist() == [False, True, True, False, True]
    rates, T = motion.interval_mean_rates(np.array([0.1, 0.3, 0.2]), np.array([1.0, 1.0, 2.0]), [0, 2, 3])
    assert np.allclose(rates, [0.2, 0.1]) and np.allclose(T, [2.0, 2.0])
    assert motion.mean_rate(np.array([0.1, 0.3]), np.array([1.0, 1.0])) == (0.2, 2.0)
    pp = motion.prior_pose(X(0), (1, 2, 0.3))
    assert pp.error(v) < 1e-20
    assert motion.prior_bias(B(0), 0.004, 1e-3).error(v) < 1e-20


# ----------------------------------------------------------------------------- robust noise

@pytest.mark.parametrize("name", sorted(noise.DEFAULT_K))
def test_robust_default_constants_give_95_percent_efficiency(name):
    m = noise.mestimator(name)
    r = np.linspace(0, 10, 10001)
    dr = r[1] - r[0]
    w = np.array([m.weight(x) for x in r])
    psi = w * r
    dpsi = np.gradient(psi, dr)
    phi = 2 * np.exp(-r * r / 2) / np.sqrt(2 * np.pi)            # both sides (psi odd, phi even)
    eff = (np.sum(dpsi * phi) * dr) ** 2 / (np.sum(psi ** 2 * phi) * dr)
    assert abs(eff - 0.95) < 2e-3, eff


def test_robust_wrapper_and_weights():
    base = gtsam.noiseModel.Isotropic.Sigma(3, 0.1)
    assert noise.robust(base, "l2") is base and noise.robust(base, "none") is base
    for name in list(noise.DEFAULT_K) + ["Geman-McClure", "HUBER"]:
        assert isinstance(noise.robust(base, name), gtsam.noiseModel.Robust)
    assert isinstance(noise.robust(base, "tls", k=3.0), gtsam.noiseModel.Robust)
    with pytest.raises(ValueError, match="unknown robust"):
        noise.robust(base, "bisquare-ish")
    with pytest.raises(ValueError, match="pass k"):
        noise.robust(base, "l2withdeadzone")
    f = gtsam.BetweenFactorPose2(X(0), X(1), gtsam.Pose2(), noise.robust(base, "cauchy", 2.0))
    v = gtsam.Values()
    v.insert(X(0), gtsam.Pose2())
    v.insert(X(1), gtsam.Pose2(0.3, 0.0, 0.0))                  # whitened residual 3
    assert np.isclose(noise.weight_of(f, v), 1 / (1 + (3 / 2) ** 2))
    g = gtsam.NonlinearFactorGraph()
    g.add(f)
    g.add(gtsam.BetweenFactorPose2(X(0), X(1), gtsam.Pose2(), base))
    assert np.allclose(noise.weights(g, v), [1 / (1 + 2.25), 1.0])
    # on the CustomFactor
    cf = W.wheel_gyro_factor(X(0), X(1), B(0), np.zeros(3), np.array([0, 0, -0.1]), 0.0, np.eye(3) * 0.01,
                             robust=noise.mestimator("huber"))
    v.insert(B(0), np.array([0.0]))
    assert np.isclose(noise.weight_of(cf, v), 1.345 / 3)


# ----------------------------------------------------------------------------- Gauss-Newton + exactness

@pytest.mark.parametrize("varying", [False, True])
def test_graph_reproduces_og_exactly(varying):
    stamps, d, dth, dt, b_est, still, _ = synthetic_drive(varying=varying)
    kf = P.keyframes_by_time(stamps, 0.1)
    pre = P.preintegrate(d, dth, dt, b_est, kf)
    og = og_poses(d, dth, dt, b_est)[kf]
    g = build_odometry_graph(pre, rw_follows_b_ref=varying)
    vals, info = gauss_newton(g.graph, g.values)
    p = g.poses(vals)
    assert info.converged and info.iterations <= 2
    assert np.abs(p[:, :2] - og[:, :2]).max() <= 1e-9
    assert np.abs(se2.wrap(p[:, 2] - og[:, 2])).max() <= 1e-11
    # from a perturbed initialisation (0.1 m / 0.01 rad per pose, bias +1e-4) back to OG
    rng = np.random.default_rng(11)
    v2 = gtsam.Values()
    for k, pk in enumerate(p + rng.normal(0, 1, p.shape) * [0.1, 0.1, 0.01]):
        v2.insert(X(k), pose(pk))
        v2.insert(B(k), np.array([g.biases()[k] + 1e-4]))
    vals2, info2 = gauss_newton(g.graph, v2)
    p2 = g.poses(vals2)
    assert info2.converged
    assert np.abs(p2[:, :2] - og[:, :2]).max() <= 1e-7
    assert np.abs(g.biases(vals2) - g.biases()).max() <= 1e-9


def test_zero_rate_and_velocity_recover_bias():
    """A wrong OG bias (+2e-3 rad/s) is corrected by zero-rate factors at the stops."""
    stamps, d, dth, dt, b_est, still, b_true = synthetic_drive(n=6000, bias_offset=2e-3, seed=2,
                                                               gyro_noise=5e-4)
    kf = P.keyframes_by_time(stamps, 0.1)
    pre = P.preintegrate(d, dth, dt, b_est, kf, P.StepNoise(sigma_gyro=5e-4))
    st = motion.still_intervals(still, kf)
    assert st.sum() > 100
    rates, T = motion.interval_mean_rates(dth, dt, kf)
    data_mean = np.average(rates[st], weights=T[st])           # what the stops say (~ true +- 1.2e-4)
    g = build_odometry_graph(pre, still=st, robust="cauchy")
    vals, info = gauss_newton(g.graph, g.values)
    assert info.converged
    b = g.biases(vals)
    assert np.abs(b - data_mean).max() < 5e-5
    assert np.abs(b - 0.004).max() < 4e-4                       # from 2e-3 off to the true bias
    truth = og_poses(d, dth, dt, b_true)[kf]                    # OG with the true bias
    err_og = np.abs(g.poses()[:, :2] - truth[:, :2]).max()
    err_fg = np.abs(g.poses(vals)[:, :2] - truth[:, :2]).max()
    assert err_fg < 0.2 * err_og
    p = g.poses(vals)
    assert np.abs(p[1:][st] - p[:-1][st]).max() < 1e-3          # zero velocity held at the stops
    w = noise.weights(g.graph, vals, g.wheel_factors)
    # no slip here: Cauchy weights are those of Gaussian residuals (w < 0.5 means > 2.4 sigma)
    assert np.mean(w > 0.5) > 0.98 and w.min() > 0.2


def test_gauss_newton_options():
    stamps, d, dth, dt, b_est, _, _ = synthetic_drive(n=800)
    pre = P.preintegrate(d, dth, dt, b_est, P.keyframes_every_n(len(d), 10))
    g = build_odometry_graph(pre)
    rng = np.random.default_rng(0)
    v = gtsam.Values()
    for k, pk in enumerate(g.poses() + rng.normal(0, 1, (g.n_keyframes, 3)) * [0.5, 0.5, 0.3]):
        v.insert(X(k), pose(pk))
        v.insert(B(k), np.array([0.004]))
    ref, info = gauss_newton(g.graph, v)
    assert info.converged and np.all(np.diff(info.errors) <= 0)  # monotone (step halving)
    keys = [key for k in range(g.n_keyframes) for key in (X(k), B(k))]
    assert chain_ordering(v.keys()).size() == len(keys)
    for kw in (dict(qr=True), dict(ordering="colamd"), dict(big_stack=True), dict(ordering=keys),
               dict(ordering=chain_ordering(v.keys()))):
        out, inf = gauss_newton(g.graph, v, **kw)
        assert inf.converged
        assert np.abs(g.poses(out) - g.poses(ref)).max() < 1e-9
    out, inf = gauss_newton(g.graph, v, max_iters=1)
    assert inf.iterations == 1 and not inf.converged and inf.reason == "max_iters reached"
    # underdetermined (no priors) is reported, not silently "solved"
    bad = gtsam.NonlinearFactorGraph()
    for i in range(1, g.graph.size()):
        f = g.graph.at(i)
        if not isinstance(f, (gtsam.PriorFactorPose2, gtsam.PriorFactorVector)):
            bad.add(f)
    with pytest.raises(RuntimeError, match="ndeterminate"):
        gauss_newton(bad, g.values)
    assert run_with_big_stack(lambda a, b=1: a + b, 2, b=3) == 5
    with pytest.raises(ZeroDivisionError):
        run_with_big_stack(lambda: 1 / 0)


def test_gauss_newton_step_halving():
    """GN on e(x) = x^2 - 1 from x = 0.1 overshoots to 5.05; halving keeps the error monotone."""
    def f(this, v, H):
        x = v.atVector(this.keys()[0])[0]
        if H is not None:
            H[0] = np.array([[2 * x]])
        return np.array([x * x - 1.0])

    g = gtsam.NonlinearFactorGraph()
    g.add(gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(1), [B(0)], f))
    v = gtsam.Values()
    v.insert(B(0), np.array([0.1]))
    out, info = gauss_newton(g, v, abs_tol=1e-20, rel_tol=0.0)
    assert info.halvings > 0 and np.all(np.diff(info.errors) <= 0)
    assert info.converged and abs(out.atVector(B(0))[0] - 1.0) < 1e-10


def test_gauss_newton_qr_fallback():
    """Cholesky rejects a cond-1e9 Jacobian (cond(A^T A) ~ 1e18) as indeterminate; QR solves it."""
    A = np.array([[1.0, 1.0], [1.0, 1.0 + 1e-9]])
    rhs = np.array([1.0, 2.0])

    def f(this, v, H):
        x = v.atVector(this.keys()[0])
        if H is not None:
            H[0] = A.copy()
        return A @ x - rhs

    g = gtsam.NonlinearFactorGraph()
    g.add(gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(2), [B(0)], f))
    v = gtsam.Values()
    v.insert(B(0), np.zeros(2))
    with pytest.raises(RuntimeError, match="ndeterminate"):
        g.linearize(v).eliminateSequential(chain_ordering(v.keys())).optimize()
    out, info = gauss_newton(g, v)
    assert info.qr and info.converged
    assert np.abs(A @ out.atVector(B(0)) - rhs).max() < 1e-6


def test_vectorised_residuals_equal_the_gtsam_factor_math():
    """factors.wheel_gyro.residuals (smoother fast path) == residual (the CustomFactor's math)."""
    from factors import se2, wheel_gyro as W
    rng = np.random.default_rng(11)
    N = 50
    Xi, Xj = rng.normal(size=(N, 3)), rng.normal(size=(N, 3))
    dT = rng.normal(size=(N, 3)) * [1, 0.1, 0.2]
    J_b = rng.normal(size=(N, 3))
    db = rng.normal(0, 1e-3, N)
    db[:5] = 0.0
    e, Hi, Hj, Hphi = W.residuals(Xi, Xj, J_b * db[:, None], dT, jacobians=True)
    for k in range(N):
        e1, Hi1, Hj1, Hb1 = W.residual(Xi[k], Xj[k], db[k], dT[k], J_b[k], jacobians=True)
        assert np.allclose(e[k], e1, atol=1e-12)
        assert np.allclose(Hi[k], Hi1, atol=1e-9) and np.allclose(Hj[k], Hj1, atol=1e-9)
        assert np.allclose(Hphi[k] @ J_b[k], Hb1[:, 0], atol=1e-9)
    # with an extrinsic: numerical Jacobians of the state-frame form
    T = np.array([-0.81, -0.46, 1.6])
    phi = rng.normal(0, 1e-2, (N, 3))
    e, Hi, Hj, Hphi = W.residuals(Xi, Xj, phi, dT, T, jacobians=True)
    h = 1e-6
    for c in range(3):
        d = np.zeros((N, 3))
        d[:, c] = h
        for name, H in (("i", Hi), ("j", Hj), ("phi", Hphi)):
            if name == "i":
                p, m = W.residuals(se2.compose(Xi, se2.exp(d)), Xj, phi, dT, T), W.residuals(se2.compose(Xi, se2.exp(-d)), Xj, phi, dT, T)
            elif name == "j":
                p, m = W.residuals(Xi, se2.compose(Xj, se2.exp(d)), phi, dT, T), W.residuals(Xi, se2.compose(Xj, se2.exp(-d)), phi, dT, T)
            else:
                p, m = W.residuals(Xi, Xj, phi + d, dT, T), W.residuals(Xi, Xj, phi - d, dT, T)
            num = se2.wrap(p - m) / (2 * h)
            assert np.abs(num - H[:, :, c]).max() < 1e-6, (name, c)
