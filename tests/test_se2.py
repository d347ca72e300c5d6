"""factors.se2 against gtsam.Pose2 (the reference implementation of the same group)."""
import numpy as np
import pytest

from factors import se2

gtsam = pytest.importorskip("gtsam")


def _p(P):
    return np.array([P.x(), P.y(), P.theta()])


@pytest.mark.parametrize("w", [0.0, 1e-9, 1e-7, 3e-5, 0.3, -2.5, 3.1])
def test_exp_log_match_gtsam(w):
    xi = np.array([1.7, -0.4, w])
    assert np.allclose(se2.exp(xi), _p(gtsam.Pose2.Expmap(xi)), atol=1e-9)
    assert np.allclose(se2.log(se2.exp(xi)), xi, atol=1e-12)


def test_group_operations_match_gtsam():
    rng = np.random.default_rng(0)
    A, B = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    C, I, D = se2.compose(A, B), se2.inverse(A), se2.between(A, B)
    for k in range(50):
        Pa, Pb = gtsam.Pose2(*A[k]), gtsam.Pose2(*B[k])
        assert np.allclose(C[k], _p(Pa.compose(Pb)), atol=1e-12)
        assert np.allclose(I[k], _p(Pa.inverse()), atol=1e-12)
        assert np.allclose(D[k], _p(Pa.between(Pb)), atol=1e-12)
        assert np.allclose(se2.adjoint(A[k]), Pa.AdjointMap(), atol=1e-12)


@pytest.mark.parametrize("w", [0.0, 2e-5, 0.7])
def test_right_jacobian_numeric(w):
    xi = np.array([0.9, 0.2, w])
    J = se2.right_jacobian(xi)
    h = 1e-6
    num = np.column_stack([(se2.log(se2.between(se2.exp(xi), se2.exp(xi + h * e)))
                            - se2.log(se2.between(se2.exp(xi), se2.exp(xi - h * e)))) / (2 * h)
                           for e in np.eye(3)])
    assert np.abs(J - num).max() < 1e-6
    if w > 1e-4:
        assert np.allclose(J, gtsam.Pose2.ExpmapDerivative(xi), atol=1e-12)


def test_accumulate_variants_equal_sequential_gtsam_product():
    rng = np.random.default_rng(1)
    n = 2000
    d = rng.uniform(0, 0.2, n)
    dth = rng.normal(0, 0.02, n)
    dth[::7] = 0.0
    start = (10.0, -5.0, 0.4)
    a = se2.accumulate_exp(np.column_stack([d, np.zeros(n), dth]), start)
    b = se2.accumulate_arc(d, dth, start)
    P = gtsam.Pose2(*start)
    for k in range(n):
        P = P.compose(gtsam.Pose2.Expmap(np.array([d[k], 0.0, dth[k]])))
    assert np.allclose(a[-1], _p(P), atol=1e-9)
    assert np.abs(a[:, :2] - b[:, :2]).max() < 1e-10
    assert np.abs(se2.wrap(a[:, 2] - b[:, 2])).max() < 1e-12
    # with a lateral component (the compliance's side slip), also in the large-angle branch
    for scale in (1.0, 30.0):
        lat = rng.normal(0, 0.01, n)
        P = gtsam.Pose2(*start)
        for k in range(0, n, 10):
            P = P.compose(gtsam.Pose2.Expmap(np.array([d[k], lat[k], scale * dth[k]])))
        c = se2.accumulate_arc(d[::10], scale * dth[::10], start, lateral=lat[::10])
        assert np.allclose(c[-1, :2], _p(P)[:2], atol=1e-9) and abs(se2.wrap(c[-1, 2] - _p(P)[2])) < 1e-12
        assert np.abs(c - se2.accumulate_exp(np.column_stack([d, lat, scale * dth])[::10], start))[:, :2].max() < 1e-10


def test_matrix_round_trip():
    T = np.array([[1.0, 2.0, 0.3], [-4.0, 0.5, -3.0]])
    assert np.allclose(se2.from_matrix(se2.to_matrix(T)), T)


def test_right_jacobian_inverse_closed_form():
    rng = np.random.default_rng(4)
    xi = np.vstack([rng.normal(size=(20, 3)), [[0.3, -0.2, 0.0], [1.0, 2.0, 1e-7]]])
    assert np.allclose(se2.right_jacobian_inv(xi) @ se2.right_jacobian(xi), np.eye(3), atol=1e-12)
