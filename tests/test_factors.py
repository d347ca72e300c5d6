"""Math of the factors: the wheel+gyro residual's Jacobians, robust noise models, noise-model pitfalls."""
import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import X

from factors import noise, se2
from factors import preintegration as P
from factors import wheel_gyro as W


def test_noise_model_keeps_tiny_correlations():
    """smart=False: a short interval's tiny (abs < 1e-9) off-diagonals are not dropped (notes P1) --
    the whitening the smoother's CustomFactors use (SqrtInformation(W, False))."""
    pre = P.preintegrate(np.full(2, 0.02), np.full(2, 1e-3), np.full(2, 1e-3), 0.0, [0, 2])
    S = pre.cov[0]
    off = np.abs(S[np.triu_indices(3, 1)])
    assert off.max() < 1e-9 and off.min() > 0
    e = np.array([1e-4, 2e-4, -3e-5])
    exact = e @ np.linalg.solve(S, e)
    W_ = np.linalg.inv(np.linalg.cholesky(S))
    assert np.isclose(np.sum(gtsam.noiseModel.Gaussian.SqrtInformation(W_, False).whiten(e) ** 2), exact, rtol=1e-10)
    smart = gtsam.noiseModel.Gaussian.Covariance(S)              # the pitfall: becomes Diagonal
    assert not np.isclose(np.sum(smart.whiten(e) ** 2), exact, rtol=1e-4)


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


@pytest.mark.parametrize("name, k", [("cauchy", 2.3849), ("cauchy", 3.03), ("huber", 1.345), ("huber", 2.58),
                                     ("tukey", 4.6851)])
def test_vectorised_kernel_weights_are_gtsams(name, k):
    m = noise.mestimator(name, k)
    e = np.concatenate([[0.0], np.geomspace(1e-6, 1e4, 400)])
    assert np.allclose(noise.kernel_weights(m, e), [m.weight(x) for x in e], rtol=1e-12, atol=1e-15)
    assert np.allclose(noise.kernel_losses(m, e), [m.loss(x) for x in e], rtol=1e-12, atol=1e-15)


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


@pytest.mark.parametrize("near_zero", [False, True])
def test_wheel_residual_jacobians_vs_numerical(near_zero):
    """The wheel+gyro residual's closed-form Jacobians, with and without an extrinsic, against central
    differences; ``near_zero``: the error's rotation near 0 (where gtsam 4.3's Pose2 derivatives are
    inexact), exercising the closed forms' series."""
    rng = np.random.default_rng(11 + near_zero)
    N = 50
    Xi, Xj = rng.normal(size=(N, 3)), rng.normal(size=(N, 3))
    dT = rng.normal(size=(N, 3)) * [1, 0.1, 0.2]
    if near_zero:                          # X_j = X_i dT Exp(small): the error sits near the identity
        Xj = se2.compose(se2.compose(Xi, dT), se2.exp(rng.normal(0, 1e-6, (N, 3))))
    T = np.array([-0.81, -0.46, 1.6])
    phi = rng.normal(0, 1e-2, (N, 3)) * (not near_zero)
    for T_ in (None, T):
        _check_jacobians(Xi, Xj, phi, dT, T_)


def _check_jacobians(Xi, Xj, phi, dT, T):
    N = len(Xi)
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
