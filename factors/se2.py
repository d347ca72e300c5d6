"""Vectorised SE(2) math on numpy arrays: the one source of truth for OG and preintegration.

A planar pose is a row ``[x, y, theta]``: translation in metres and the counter-clockwise
angle of the frame's x axis in radians, i.e. ``T = [[R(theta), t], [0, 1]]`` maps points of the
child frame into the parent frame. Tangent vectors are ``[v_x, v_y, omega]`` with the same
ordering and right-perturbation convention as ``gtsam.Pose2`` (``X <- X * Exp(delta)``).
All functions accept ``(3,)`` or ``(N, 3)`` arrays and broadcast over the leading axis.
"""
from __future__ import annotations

import numpy as np

_SMALL = 1e-6  # |theta| below which the series expansions are used


def wrap(theta):
    """Wrap angles to [-pi, pi) (floor form: 3x faster than ``%`` on large arrays)."""
    theta = np.asarray(theta)
    return theta - (2.0 * np.pi) * np.floor((theta + np.pi) / (2.0 * np.pi))


def _sinc_terms(th):
    """Return (sin(th)/th, (1 - cos(th))/th) with series for small |th|."""
    th = np.asarray(th, dtype=float)
    small = np.abs(th) < _SMALL
    safe = np.where(small, 1.0, th)
    th2 = th * th
    a = np.where(small, 1.0 - th2 / 6.0 + th2 * th2 / 120.0, np.sin(safe) / safe)
    b = np.where(small, th / 2.0 - th * th2 / 24.0, 2.0 * np.sin(0.5 * safe) ** 2 / safe)  # (1-cos)/th, no cancellation
    return a, b


def exp(xi):
    """SE(2) exponential of ``[v_x, v_y, omega]`` (equals ``gtsam.Pose2.Expmap``).

    For ``xi = [d, 0, dtheta]`` this is the paper's arc model:
    ``t = d/dtheta * [sin dtheta, 1 - cos dtheta]`` (``[d, 0]`` as dtheta -> 0).
    """
    xi = np.asarray(xi, dtype=float)
    vx, vy, w = xi[..., 0], xi[..., 1], xi[..., 2]
    a, b = _sinc_terms(w)
    x = a * vx - b * vy
    y = b * vx + a * vy
    return np.stack([x, y, w], axis=-1)


def log(T):
    """SE(2) logarithm (inverse of :func:`exp`; equals ``gtsam.Pose2.Logmap``)."""
    T = np.asarray(T, dtype=float)
    x, y, th = T[..., 0], T[..., 1], wrap(T[..., 2])
    a, b = _sinc_terms(th)
    det = a * a + b * b
    vx = (a * x + b * y) / det
    vy = (-b * x + a * y) / det
    return np.stack([vx, vy, th], axis=-1)


def compose(A, B):
    """Pose product ``A * B``."""
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    c, s = np.cos(A[..., 2]), np.sin(A[..., 2])
    x = A[..., 0] + c * B[..., 0] - s * B[..., 1]
    y = A[..., 1] + s * B[..., 0] + c * B[..., 1]
    return np.stack([x, y, wrap(A[..., 2] + B[..., 2])], axis=-1)


def inverse(A):
    """Pose inverse ``A^-1``."""
    A = np.asarray(A, dtype=float)
    c, s = np.cos(A[..., 2]), np.sin(A[..., 2])
    x = -(c * A[..., 0] + s * A[..., 1])
    y = -(-s * A[..., 0] + c * A[..., 1])
    return np.stack([x, y, wrap(-A[..., 2])], axis=-1)


def between(A, B):
    """Relative pose ``A^-1 * B``."""
    return compose(inverse(A), B)


def rotate(theta, v):
    """Rotate 2-vectors ``v`` (..., 2) by angles ``theta``."""
    c, s = np.cos(theta), np.sin(theta)
    v = np.asarray(v, dtype=float)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def accumulate(steps, start=(0.0, 0.0, 0.0)):
    """Cumulative product ``start * S_0 * S_1 * ... `` of relative poses, vectorised.

    Returns ``(N + 1, 3)`` poses, the first being ``start``. Headings are summed (not wrapped
    until the end), so the result equals the sequential product to rounding error.
    """
    steps = np.asarray(steps, dtype=float).reshape(-1, 3)
    start = np.asarray(start, dtype=float)
    theta = start[2] + np.concatenate([[0.0], np.cumsum(steps[:, 2])])
    dp = rotate(theta[:-1], steps[:, :2])
    xy = start[:2] + np.concatenate([np.zeros((1, 2)), np.cumsum(dp, axis=0)])
    return np.column_stack([xy, wrap(theta)])


def accumulate_exp(xi, start=(0.0, 0.0, 0.0)):
    """``start * Exp(xi_0) * Exp(xi_1) * ...``: OG integration of tangent steps."""
    return accumulate(exp(xi), start)


def accumulate_arc(d, dtheta, start=(0.0, 0.0, 0.0), lateral=None):
    """``start * Exp([d_0, l_0, dth_0]) * Exp([d_1, l_1, dth_1]) ...`` in chord form (fast path for OG;
    ``lateral`` l [m] defaults to 0: the paper's arc model).

    The step moves ``sinc(dth / 2) [d, l]`` rotated to the mid-step heading ``theta_k + dth / 2``
    (``V(dth) = sinc(dth / 2) R(dth / 2)``); one sin/cos pair per step instead of two. Equal to
    :func:`accumulate_exp` to rounding error (tested).
    """
    d = np.asarray(d, dtype=float)
    dth = np.asarray(dtheta, dtype=float)
    start = np.asarray(start, dtype=float)
    theta = np.empty(len(d) + 1)
    theta[0] = start[2]
    np.cumsum(dth, out=theta[1:])
    theta[1:] += start[2]
    half = 0.5 * dth
    h2 = half * half
    if len(half) and float(np.max(h2)) < 2.5e-3:
        # |dth/2| < 0.05 rad (every OG step at >= 100 Hz): the series is exact to < 4e-13 relative
        f = 1.0 - h2 * (1.0 / 6.0 - h2 / 120.0)
    else:
        small = np.abs(half) < _SMALL
        f = np.where(small, 1.0 - h2 / 6.0, np.sin(half) / np.where(small, 1.0, half))
    mid = theta[:-1] + half
    c, s = np.cos(mid), np.sin(mid)
    out = np.empty((len(d) + 1, 3))
    out[0, :2] = start[:2]
    fwd = d * f
    if lateral is None:
        np.cumsum(fwd * c, out=out[1:, 0])
        np.cumsum(fwd * s, out=out[1:, 1])
    else:
        side = np.asarray(lateral, dtype=float) * f
        np.cumsum(fwd * c - side * s, out=out[1:, 0])
        np.cumsum(fwd * s + side * c, out=out[1:, 1])
    out[1:, :2] += start[:2]
    out[:, 2] = wrap(theta)
    return out


def adjoint(T):
    """Adjoint matrix Ad(T) (..., 3, 3) in gtsam's [x, y, theta] ordering."""
    T = np.asarray(T, dtype=float)
    c, s = np.cos(T[..., 2]), np.sin(T[..., 2])
    out = np.zeros(T.shape[:-1] + (3, 3))
    out[..., 0, 0] = c
    out[..., 0, 1] = -s
    out[..., 1, 0] = s
    out[..., 1, 1] = c
    out[..., 0, 2] = T[..., 1]
    out[..., 1, 2] = -T[..., 0]
    out[..., 2, 2] = 1.0
    return out


def right_jacobian(xi):
    """Right Jacobian J_r(xi) of Exp (..., 3, 3): Exp(xi + d) ~= Exp(xi) Exp(J_r d).

    Exact closed form (gtsam's ``Pose2.ExpmapDerivative`` truncates it for tiny angles).
    """
    xi = np.asarray(xi, dtype=float)
    vx, vy, w = xi[..., 0], xi[..., 1], xi[..., 2]
    small = np.abs(w) < 1e-4
    ws = np.where(small, 1.0, w)
    s = np.sin(ws)
    out = np.zeros(xi.shape[:-1] + (3, 3))
    a = np.where(small, 1.0 - w * w / 6.0, s / ws)
    b = np.where(small, w / 2.0 - w ** 3 / 24.0, 2.0 * np.sin(0.5 * ws) ** 2 / ws)
    out[..., 0, 0] = a
    out[..., 0, 1] = b
    out[..., 1, 0] = -b
    out[..., 1, 1] = a
    # derivative of the translation part w.r.t. omega (gtsam's Pose2::ExpmapDerivative)
    w2 = ws * ws
    p = np.where(small, w / 6.0 - w ** 3 / 120.0, (ws - s) / w2)        # (w - sin w) / w^2
    q = np.where(small, 0.5 - w * w / 24.0, 2.0 * np.sin(0.5 * ws) ** 2 / w2)  # (1 - cos w) / w^2
    out[..., 0, 2] = vx * p - vy * q
    out[..., 1, 2] = vx * q + vy * p
    out[..., 2, 2] = 1.0
    return out


def right_jacobian_inv(xi):
    """Inverse of :func:`right_jacobian` in closed form (..., 3, 3): with J_r = [[A, c], [0, 1]]
    and A = [[a, b], [-b, a]], J_r^-1 = [[A^-1, -A^-1 c], [0, 1]] and A^-1 = [[a, -b], [b, a]] / (a^2 + b^2)."""
    J = right_jacobian(xi)
    a, b = J[..., 0, 0], J[..., 0, 1]
    det = a * a + b * b
    ia, ib = a / det, b / det
    out = np.zeros_like(J)
    out[..., 0, 0] = ia
    out[..., 0, 1] = -ib
    out[..., 1, 0] = ib
    out[..., 1, 1] = ia
    c0, c1 = J[..., 0, 2], J[..., 1, 2]
    out[..., 0, 2] = -(ia * c0 - ib * c1)
    out[..., 1, 2] = -(ib * c0 + ia * c1)
    out[..., 2, 2] = 1.0
    return out


def to_matrix(T):
    """Planar poses (..., 3) -> homogeneous 3x3 matrices (..., 3, 3)."""
    T = np.asarray(T, dtype=float)
    c, s = np.cos(T[..., 2]), np.sin(T[..., 2])
    M = np.zeros(T.shape[:-1] + (3, 3))
    M[..., 0, 0] = c
    M[..., 0, 1] = -s
    M[..., 1, 0] = s
    M[..., 1, 1] = c
    M[..., 0, 2] = T[..., 0]
    M[..., 1, 2] = T[..., 1]
    M[..., 2, 2] = 1.0
    return M


def from_matrix(M):
    """Homogeneous 3x3 matrices (..., 3, 3) -> planar poses (..., 3)."""
    M = np.asarray(M, dtype=float)
    return np.stack([M[..., 0, 2], M[..., 1, 2], np.arctan2(M[..., 1, 0], M[..., 0, 0])], axis=-1)
