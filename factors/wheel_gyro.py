"""The preintegrated wheel + yaw-gyro factor's residual and Jacobians, vectorised over intervals.

Residual (tangent space, [x m, y m, theta rad], right perturbations like ``gtsam.Pose2``)::

    Z = T_sw^-1 X_i^-1 X_j T_sw            relative motion of the wheel frame (T_sw: wheel in state frame)
    C = dT Exp(phi)                        preintegrated motion with its first-order bias / slip correction
    e = Log(C^-1 Z)

with analytic Jacobians (``Jr`` the right Jacobian of SE(2), ``Ad`` the adjoint)::

    de/dX_j = Jr^-1(e) Ad(T_sw^-1)
    de/dX_i = -Jr^-1(e) Ad(Z^-1) Ad(T_sw^-1)
    de/dphi = -Jr^-1(e) Ad(E^-1) Jr(phi),          E = C^-1 Z

The closed forms of :mod:`factors.se2` are accurate to a few ulps near zero rotation, where gtsam
4.3's own Pose2 Expmap/Logmap derivatives are first order or lose digits. The same function is the
smoother's fast path (all intervals at once) and, called for one interval, the ``gtsam.CustomFactor``
of :mod:`ogfg.smoother.gtsam_factors`.
"""
from __future__ import annotations

import numpy as np

from . import se2


def residuals(Xi, Xj, phi, dT, T_sw=None, jacobians=False):
    """Vectorised wheel+gyro residuals for N intervals at once (the smoother's fast path).

    ``Xi``, ``Xj`` (N, 3): poses of the *state* frame s (e.g. the GT/IMU frame) in the world;
    ``T_sw`` (3,): the wheel frame's pose in s (None: the state is the wheel frame);
    ``phi`` (N, 3): tangent correction of the preintegrated motion, ``J_b (b_i - b_ref) +
    J_slip u_i`` (first order in bias and slip); ``dT`` (N, 3). With
    ``Z = T_sw^-1 X_i^-1 X_j T_sw``, ``C = dT Exp(phi)`` and ``E = C^-1 Z`` the residual is
    ``e = Log(E)`` (N, 3). With ``jacobians``: ``(e, H_i, H_j, H_phi)``, each (N, 3, 3)::

        H_j = Jr^-1(e) Ad(T_sw^-1),  H_i = -Jr^-1(e) Ad(Z^-1) Ad(T_sw^-1),  H_phi = -Jr^-1(e) Ad(E^-1) Jr(phi)

    """
    Xi, Xj = np.asarray(Xi, float), np.asarray(Xj, float)
    phi = np.asarray(phi, float)
    Z = se2.between(Xi, Xj)
    if T_sw is not None:
        T = np.asarray(T_sw, float)
        Z = se2.compose(se2.inverse(T), se2.compose(Z, T))
    C = se2.compose(dT, se2.exp(phi))
    E = se2.compose(se2.inverse(C), Z)
    e = se2.log(E)
    if not jacobians:
        return e
    Jinv = se2.right_jacobian_inv(e)
    AdTi = np.eye(3) if T_sw is None else se2.adjoint(se2.inverse(T))
    Hj = Jinv @ AdTi
    Hi = -Jinv @ se2.adjoint(se2.inverse(Z)) @ AdTi
    Hphi = -Jinv @ se2.adjoint(se2.inverse(E)) @ se2.right_jacobian(phi)
    return e, Hi, Hj, Hphi
