"""Preintegration: exact OG product, bias Jacobian vs finite differences, covariance vs Monte Carlo."""
import numpy as np
import pytest

from factors import preintegration as P
from factors import se2


def curvy_steps(n=3000, hz=100.0, seed=0, stops=True):
    """Raw OG steps of a curvy drive with stops: d [m], dtheta_raw [rad], dt [s], bias at stamps."""
    rng = np.random.default_rng(seed)
    t = np.arange(n + 1) / hz
    v = 12 * np.sin(2 * np.pi * t / 25) + (4 if stops else 14)
    v = np.clip(v, 0, None)
    w = v * (0.08 * np.sin(2 * np.pi * t / 7) + 0.03 * np.sin(2 * np.pi * t / 2.1))
    wm = w + 0.004 + rng.normal(0, 2e-3 * np.sqrt(hz), n + 1)
    dt = np.diff(t) * (1 + 0.2 * rng.uniform(-1, 1, n))          # irregular time line
    d = 0.5 * (v[:-1] + v[1:]) * dt
    dth = 0.5 * (wm[:-1] + wm[1:]) * dt
    bias = 0.004 + 1e-3 * np.sin(2 * np.pi * t / 30)
    return d, dth, dt, bias


def xi_of(d, dth, dt, b_step):
    return np.column_stack([d, np.zeros_like(d), dth - b_step * dt])


def random_kf(n, rng, count):
    return np.unique(np.concatenate([[0, n], rng.integers(1, n, count)]))


def test_dT_equals_og_product():
    d, dth, dt, bias = curvy_steps()
    n = len(d)
    rng = np.random.default_rng(1)
    kf = random_kf(n, rng, 300)
    kf = np.unique(np.concatenate([kf, [5, 6, 7]]))              # some one-step intervals
    pre = P.preintegrate(d, dth, dt, bias, kf)
    b_step = 0.5 * (bias[:-1] + bias[1:])
    xi = xi_of(d, dth, dt, b_step)
    ref = np.array([se2.accumulate_exp(xi[a:b])[-1] for a, b in zip(kf[:-1], kf[1:])])
    assert np.abs(pre.dT[:, :2] - ref[:, :2]).max() <= 1e-12
    assert np.abs(se2.wrap(pre.dT[:, 2] - ref[:, 2])).max() <= 1e-12
    # composing the intervals gives OG (bias per stamp -> trapezoid mean, exactly as OdometrySteps.dtheta)
    og = se2.accumulate_exp(xi)
    ch = pre.chain()
    assert np.abs(ch[:, :2] - og[kf, :2]).max() <= 1e-11
    assert np.abs(se2.wrap(ch[:, 2] - og[kf, 2])).max() <= 1e-12


def test_long_interval_and_chunking_agree(monkeypatch):
    d, dth, dt, bias = curvy_steps(n=4000, seed=3)
    kf = np.array([0, 1, 2, 1000, 3999, 4000])
    ref = P.preintegrate(d, dth, dt, bias, kf)
    monkeypatch.setattr(P, "_CHUNK_STEPS", 64)                    # forces many batches and chunks
    small = P.preintegrate(d, dth, dt, bias, kf)
    assert np.allclose(small.dT, ref.dT, rtol=0, atol=1e-12)
    assert np.allclose(small.cov, ref.cov, rtol=1e-12, atol=0)
    assert np.allclose(small.J_b, ref.J_b, rtol=1e-12, atol=0)
    kf2 = P.keyframes_every_n(len(d), 10)
    a = P.preintegrate(d, dth, dt, bias, kf2)
    monkeypatch.setattr(P, "_CHUNK_STEPS", 1 << 18)
    b = P.preintegrate(d, dth, dt, bias, kf2)
    assert np.allclose(a.cov, b.cov, rtol=1e-12, atol=0) and np.array_equal(a.dT, b.dT)


def test_matches_sequential_recursion():
    """Vectorised sums == the sequential S1 recursion (J <- Ad(E^-1) J + Jr b, S <- Ad S Ad^T + Jr Q Jr^T),
    an independent check of the index convention (C_k includes E_k)."""
    d, dth, dt, bias = curvy_steps(n=600, seed=4)
    kf = np.array([0, 1, 37, 200, 600])
    pre = P.preintegrate(d, dth, dt, bias, kf)
    xi = xi_of(d, dth, dt, pre.b_lin)
    q = pre.noise.variances(d, dt, kf)
    for i, (a, b) in enumerate(zip(kf[:-1], kf[1:])):
        J = np.zeros(3)
        S = np.zeros((3, 3))
        for k in range(a, b):
            A = se2.adjoint(se2.inverse(se2.exp(xi[k])))
            Jr = se2.right_jacobian(xi[k])
            J = A @ J + Jr @ np.array([0.0, 0.0, -dt[k]])
            S = A @ S @ A.T + Jr @ np.diag(q[k]) @ Jr.T
        assert np.allclose(pre.J_b[i], J, rtol=1e-12, atol=1e-15)
        assert np.allclose(pre.cov[i], S, rtol=1e-11, atol=1e-20)
    # the other convention (cumulative product excluding E_k) is measurably wrong
    a, b = kf[3], kf[4]
    E = se2.exp(xi[a:b])
    C_ex = se2.accumulate(E)[:-1]
    G = se2.compose(se2.inverse(pre.dT[3]), C_ex)
    Jw = np.einsum("nij,nj->i", se2.adjoint(G) @ se2.right_jacobian(xi[a:b]),
                   np.column_stack([np.zeros((b - a, 2)), -dt[a:b]]))
    assert np.abs(Jw - pre.J_b[3]).max() > 1e-3 * np.abs(pre.J_b[3]).max()


@pytest.mark.parametrize("seed", [0, 1])
def test_bias_jacobian_finite_differences(seed):
    d, dth, dt, bias = curvy_steps(n=3000, seed=seed)
    kf = np.array([0, 1, 10, 100, 1000, 3000])                   # 1 step ... 20 s
    pre = P.preintegrate(d, dth, dt, bias, kf)

    def central(h):
        plus = P.preintegrate(d, dth, dt, pre.b_lin + h, kf).dT
        minus = P.preintegrate(d, dth, dt, pre.b_lin - h, kf).dT
        return (se2.log(se2.between(pre.dT, plus)) - se2.log(se2.between(pre.dT, minus))) / (2 * h)

    # Richardson-extrapolated central differences (h = 1e-3 rad/s): O(h^4) truncation, and large
    # enough that the ~eps/|w| rounding of (1 - cos w)/w in se2.exp stays below 1e-9
    h = 1e-3
    fd = (4 * central(h / 2) - central(h)) / 3
    rel = np.abs(fd - pre.J_b).max(axis=1) / np.abs(pre.J_b).max(axis=1)
    assert rel.max() <= 1e-7, rel
    # the first-order correction predicts the re-preintegrated interval (second order residual)
    db = 2e-4
    exact = P.preintegrate(d, dth, dt, pre.b_lin + db, kf).dT
    pred = pre.predict(pre.b_ref + db)
    err = np.abs(se2.log(se2.between(exact, pred))).max(axis=1)
    # bound: ~ L (db T)^2 (translation), rotation exact
    L, T = pre.distance, pre.duration
    assert np.all(err <= 0.5 * L * (db * T) ** 2 + 1e-12)


def test_covariance_monte_carlo():
    rng = np.random.default_rng(7)
    d, dth, dt, bias = curvy_steps(n=400, seed=2, stops=False)
    sl = slice(100, 160)                                          # 60 steps, a curve
    d, dth, dt = d[sl], dth[sl], dt[sl]
    noise = P.StepNoise(sigma_dist=5e-3, sigma_lat=2e-3, sigma_quant=3e-4, sigma_gyro=5e-3)
    pre = P.preintegrate(d, dth, dt, 0.004, [0, len(d)], noise=noise)
    assert abs(pre.dT[0, 2]) > 0.05 and pre.distance[0] > 5
    xi = xi_of(d, dth, dt, np.full(len(d), 0.004))
    sd = np.sqrt(noise.variances(d, dt, [0, len(d)]))   # quantisation on the first and last step
    M = 20000
    T = np.zeros((M, 3))
    for k in range(len(d)):
        xk = xi[k] + sd[k] * rng.standard_normal((M, 3))
        T = se2.compose(T, se2.exp(xk))
    r = se2.log(se2.between(pre.dT[0], T))
    S_mc = np.cov(r.T)
    L = np.linalg.cholesky(pre.cov[0])
    W = np.linalg.solve(L, np.linalg.solve(L, S_mc).T)           # L^-1 S_mc L^-T, ~ I
    ev = np.linalg.eigvalsh(0.5 * (W + W.T))
    assert np.all(np.abs(ev - 1) < 0.05), ev
    assert np.allclose(np.diag(S_mc), np.diag(pre.cov[0]), rtol=0.04)
    assert np.abs(r.mean(axis=0) / np.sqrt(np.diag(S_mc))).max() < 0.05   # unbiased at first order


def test_one_step_interval():
    d, dth, dt = np.array([1.3, 0.7]), np.array([0.2, -0.1]), np.array([0.1, 0.05])
    pre = P.preintegrate(d, dth, dt, 0.01, [0, 1, 2])
    xi = xi_of(d, dth, dt, np.full(2, 0.01))
    q = pre.noise.variances(d, dt, [0, 1, 2])
    for k in range(2):
        Jr = se2.right_jacobian(xi[k])
        assert np.allclose(pre.dT[k], se2.exp(xi[k]), atol=1e-15)
        assert np.allclose(pre.cov[k], Jr @ np.diag(q[k]) @ Jr.T, rtol=1e-13, atol=0)
        assert np.allclose(pre.J_b[k], -dt[k] * Jr[:, 2], rtol=1e-13)
    assert np.allclose(pre.duration, dt) and np.allclose(pre.b_ref, 0.01)


def test_zero_motion_interval():
    n = 50
    dt = np.full(n, 0.01)
    b = 0.003
    pre = P.preintegrate(np.zeros(n), b * dt, dt, b, [0, 20, n])
    assert np.array_equal(pre.dT, np.zeros((2, 3)))
    nz = np.diff(pre.kf_index)
    T = pre.duration
    assert np.allclose(pre.J_b, np.column_stack([np.zeros(2), np.zeros(2), -T]), atol=1e-16)
    s = pre.noise
    for i in range(2):
        assert np.allclose(pre.cov[i], np.diag([2 * s.sigma_quant ** 2, 2 * s.sigma_quant ** 2,
                                                 s.sigma_gyro ** 2 * T[i]]), rtol=1e-12, atol=0)
    assert np.all(np.linalg.eigvalsh(pre.cov) > 0)


def test_wheel_noise_does_not_depend_on_the_sample_rate():
    """The same 0.1 s intervals of a drive, cut into 10 or 1000 merged steps (a faster gyro adds
    interpolated steps, not independent wheel measurements): the same covariance. The old per-step
    model grew the forward sigma per metre from 0.79 mm to 4.74 mm over this range."""
    from ogfg.og import merged_steps
    from ogfg.sim import simulate
    res = simulate("nominal", "suburbs", seed=2, duration_s=60)
    d = res.drive
    covs = []
    for hz in (100, 10000):
        st = np.arange(d.encoder.stamps[0], d.encoder.stamps[-1], int(1e9 / hz), dtype=np.int64)
        g = np.column_stack([np.interp(st, d.imu.stamps, d.imu.gyro[:, i]) for i in range(3)])
        d2 = type(d)(d.encoder, type(d.imu)(st, g, None, "gyro"), d.calib)
        steps = merged_steps(d2)
        t = (steps.stamps - steps.stamps[0]) * 1e-9
        kf = np.searchsorted(t, np.arange(20.0, 40.0, 0.1))    # the same interval boundaries (to 0.1 ms)
        pre = P.preintegrate(steps.d, steps.dtheta_raw, steps.dt, 0.0, kf)
        assert np.median(pre.n_steps) > (0.5 * hz / 10 if hz > 100 else 9)
        # per metre and per second (the boundaries snap to the nearest merged stamp: lengths differ slightly)
        covs.append((pre.cov[:, 0, 0] - 2 * pre.noise.sigma_quant ** 2) / np.maximum(pre.distance, 1e-9))
        covs.append(pre.cov[:, 2, 2] / pre.duration)
        dist = pre.distance
    moving = dist > 0.5
    assert moving.sum() > 50
    assert np.allclose(covs[2][moving], covs[0][moving], rtol=0.02)     # forward variance per metre
    assert np.allclose(covs[3], covs[1], rtol=1e-6)                      # gyro variance per second


def test_keyframe_helpers():
    assert P.keyframes_every_n(25, 10).tolist() == [0, 10, 20, 25]
    assert P.keyframes_every_n(20, 10).tolist() == [0, 10, 20]
    assert P.keyframes_every_n(3, 1).tolist() == [0, 1, 2, 3]
    # time: irregular stamps (ns), 0.1 s period -> first stamp at or after each multiple
    st = np.array([0, 40, 90, 100, 160, 230, 250], dtype=np.int64) * 1_000_000
    assert P.keyframes_by_time(st, 0.1).tolist() == [0, 3, 5, 6]
    assert P.keyframes_by_time(st, 10.0).tolist() == [0, 6]
    # at given stamps (radar frames): nearest stamp
    assert P.keyframes_at_stamps(st, np.array([41, 95, 240]) * 1_000_000).tolist() == [0, 1, 2, 5, 6]
    # distance, with a stop (no distance) that max_steps splits
    d = np.array([0.4] * 5 + [0.0] * 10 + [0.4] * 5)
    kd = P.keyframes_by_distance(d, 1.0)
    assert kd.tolist() == [0, 3, 5, 18, 20]
    kd2 = P.keyframes_by_distance(d, 1.0, max_steps=4)
    assert np.all(np.diff(kd2) <= 4) and set(kd.tolist()) <= set(kd2.tolist())
    assert np.all(np.diff(kd2) > 0) and kd2[0] == 0 and kd2[-1] == len(d)
    with pytest.raises(ValueError):
        P.keyframes_every_n(10, 0)
    with pytest.raises(ValueError):
        P.keyframes_by_time(st, 0.0)


def test_input_validation():
    d = np.ones(10)
    dt = np.full(10, 0.1)
    with pytest.raises(ValueError, match="strictly increasing"):
        P.preintegrate(d, d * 0, dt, 0.0, [0, 5, 5, 10])
    with pytest.raises(ValueError, match="lie in"):
        P.preintegrate(d, d * 0, dt, 0.0, [0, 11])
    with pytest.raises(ValueError, match="equal length"):
        P.preintegrate(d, d[:-1] * 0, dt, 0.0, [0, 9])
    with pytest.raises(ValueError, match="b_lin"):
        P.preintegrate(d, d * 0, dt, np.zeros(3), [0, 10])
    with pytest.raises(ValueError, match="non-finite"):
        P.preintegrate(d * np.nan, d * 0, dt, 0.0, [0, 10])
    # sub-range of the steps
    pre = P.preintegrate(d, d * 0, dt, 0.0, [2, 4, 7])
    assert np.allclose(pre.dT[:, 0], [2.0, 3.0]) and np.allclose(pre.duration, [0.2, 0.3])


def test_og_steps_convention():
    """b_lin per stamp (OdometrySteps.bias) reproduces OdometrySteps.dtheta exactly."""
    og = pytest.importorskip("ogfg.og")
    d, dth, dt, bias = curvy_steps(n=500, seed=6)
    stamps = np.concatenate([[0], np.cumsum(np.round(dt * 1e9).astype(np.int64))])
    steps = og.OdometrySteps(stamps, d, dth, dt, bias, np.zeros(len(d) + 1, bool))
    kf = P.keyframes_by_time(stamps, 0.1)
    pre = P.preintegrate(steps.d, steps.dtheta_raw, steps.dt, steps.bias, kf)
    ref = se2.accumulate_exp(np.column_stack([d, np.zeros_like(d), steps.dtheta]))
    assert np.abs(pre.chain()[:, :2] - ref[kf, :2]).max() <= 1e-12


def test_slip_velocity_jacobian_finite_differences():
    """J_slip: a constant slip velocity u = (u_long, u_lat) over an interval changes every step to
    [d - u_long dt, u_lat dt, dtheta]; the product must move by Exp(J_slip u) to first order."""
    d, dth, dt, bias = curvy_steps(n=600, seed=3)
    kf = np.array([0, 1, 10, 100, 600])
    pre = P.preintegrate(d, dth, dt, bias, kf)
    b_step = pre.b_lin

    def products(u):
        out = []
        for s, e in zip(kf[:-1], kf[1:]):
            xi = xi_of(d[s:e], dth[s:e], dt[s:e], b_step[s:e])
            xi[:, 0] -= u[0] * dt[s:e]
            xi[:, 1] += u[1] * dt[s:e]
            out.append(se2.accumulate_exp(xi)[-1])
        return np.array(out)

    h = 1e-4
    for c in range(2):
        e = np.zeros(2)
        e[c] = h
        fd = (se2.log(se2.between(pre.dT, products(e))) - se2.log(se2.between(pre.dT, products(-e)))) / (2 * h)
        scale = np.abs(pre.J_slip[:, :, c]).max(axis=1)
        assert (np.abs(fd - pre.J_slip[:, :, c]).max(axis=1) / scale).max() < 1e-6, c
    assert np.all(pre.J_slip[:, 2, :] == 0)
