"""Several wheels on one rigid body: the rolling distance each wheel's encoder should count between two
keyframe poses, and its Jacobians. Math only (the smoother's factor group lives in
``ogfg.smoother.model``).

Frames and conventions: ``X0``, ``X1`` (K, 3) are planar poses ``[x, y, theta]`` of the body (GT) frame
in the world at keyframes i and i+1; ``G`` (N, 3) the wheels' poses ``T_gt_wheel`` in the body frame
(x along the wheel's rolling direction). Perturbations are on the right (``gtsam.Pose2``):
``X <- X Exp([dx, dy, dtheta])``, so Jacobians are with respect to ``[dx, dy]`` in the body frame and
``dtheta``.

Model: over one keyframe interval the body moves with a constant twist ``xi = Log(X0^-1 X1)`` (the
arc model of OG and of the preintegration); a wheel at ``g`` with rolling direction ``e`` moves with
body velocity ``v + w x g``, so it rolls ``d = e . xi_xy + xi_theta (g x e)`` -- exact for any wheel
position, including wheels ahead of or behind the axle (a skid-steer). A wheel that slides sideways
still counts only its rolling component; a skid-steer's wheels roll as if they sat on its effective
track (``ogfg.sim.vehicle.WheelSetParams``), so ``G`` holds the effective positions for it.
"""
from __future__ import annotations

import numpy as np

from . import se2


def rolling_distances(X0, X1, G, jac: bool = False):
    """Predicted rolling distance (K, N) [m] of each wheel between poses ``X0`` and ``X1``; with
    ``jac``: also d/d(right perturbation of X0) and of X1, each (K, N, 3)."""
    X0, X1, G = np.asarray(X0, float), np.asarray(X1, float), np.asarray(G, float)
    rel = se2.between(X0, X1)
    xi = se2.log(rel)
    e = np.column_stack([np.cos(G[:, 2]), np.sin(G[:, 2])])
    a = np.column_stack([e, G[:, 0] * e[:, 1] - G[:, 1] * e[:, 0]])     # (N, 3): d = a . xi
    d = xi @ a.T
    if not jac:
        return d
    Jinv = se2.right_jacobian_inv(xi)                                    # d xi / d(right perturbation of X1)
    J1 = np.einsum("nj,kji->kni", a, Jinv)
    J0 = -np.einsum("kni,kil->knl", J1, se2.adjoint(se2.inverse(rel)))   # X0 Exp(e): rel Exp(-Ad(rel^-1) e)
    return d, J0, J1


def contrasts(d):
    """Each wheel's distance minus the wheels' mean, (K, N): the part of N wheel distances that the
    mean (OG's virtual wheel) does not carry. With equal noise sigma on every wheel, the N contrasts
    each weighted 1 / sigma carry exactly the information of the N - 1 independent ones (the
    projector I - 11^T / N is idempotent), so they can be N separate 1-D factors."""
    d = np.asarray(d, float)
    return d - d.mean(axis=-1, keepdims=True)
