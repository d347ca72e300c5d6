"""Factor-graph odometry: build the wheel+gyro graph from preintegrated OG steps, solve it in Python.

State per keyframe k: pose ``X(k)`` (``gtsam.Pose2``, wheel frame in the odometry frame) and gyro bias
``B(k)`` (1-element Vector, rad/s). Interval i (keyframes i -> i+1) contributes the wheel+gyro factor
on (X(i), X(i+1), B(i)) and a bias random walk B(i) -> B(i+1); X(0) and B(0) get priors.
Optionally, intervals flagged still get a zero-velocity factor and a zero-rate prior on B(i).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np

from factors import motion
from factors.noise import mestimator
from factors.preintegration import Preintegrated, StepNoise, preintegrate
from factors.wheel_gyro import add_wheel_gyro_factors

from .solve import GNInfo, chain_ordering, gauss_newton, run_with_big_stack

X = gtsam.symbol_shorthand.X
B = gtsam.symbol_shorthand.B

__all__ = ["OdometryGraph", "build_odometry_graph", "preintegrate_steps", "gauss_newton", "GNInfo",
           "chain_ordering", "run_with_big_stack", "X", "B"]

#: default bias random-walk density [rad/s/sqrt(s)]
SIGMA_RW = 2e-5
#: default prior sigma on the first bias [rad/s]
PRIOR_BIAS_SIGMA = 2e-3


def preintegrate_steps(steps, kf_index, noise: StepNoise | None = None) -> Preintegrated:
    """Preintegrate :class:`ogfg.og.OdometrySteps` at OG's own bias estimate (``steps.bias`` per stamp),
    so that the preintegrated product is exactly OG's."""
    return preintegrate(steps.d, steps.dtheta_raw, steps.dt, steps.bias, kf_index, noise=noise)


@dataclass
class OdometryGraph:
    """A built graph, its initial values (the dead-reckoning prediction) and bookkeeping."""
    graph: gtsam.NonlinearFactorGraph
    values: gtsam.Values
    n_keyframes: int                                   # K + 1
    first: int = 0                                     # key index of keyframe 0
    wheel_factors: list = field(default_factory=list)  # graph index of interval i's wheel factor
    still: np.ndarray | None = None

    def poses(self, values=None) -> np.ndarray:
        """(K+1, 3) keyframe poses [x, y, theta] from ``values`` (default the initial values)."""
        v = self.values if values is None else values
        return np.array([[p.x(), p.y(), p.theta()] for p in
                         (v.atPose2(X(self.first + k)) for k in range(self.n_keyframes))])

    def biases(self, values=None) -> np.ndarray:
        """(K+1,) keyframe biases [rad/s]."""
        v = self.values if values is None else values
        return np.array([v.atVector(B(self.first + k))[0] for k in range(self.n_keyframes)])


def build_odometry_graph(pre: Preintegrated, x0=(0.0, 0.0, 0.0), *, b0: float | None = None,
                         sigma_rw: float = SIGMA_RW, prior_pose_sigmas=motion.PRIOR_POSE_SIGMAS,
                         prior_bias_sigma: float = PRIOR_BIAS_SIGMA, robust: str | None = None,
                         robust_k: float | None = None, rw_follows_b_ref: bool = False, still=None,
                         zero_velocity_sigmas=motion.ZERO_VELOCITY_SIGMAS, sigma_gyro: float | None = None,
                         first: int = 0) -> OdometryGraph:
    """Wheel+gyro odometry graph of ``pre``, initialised with the preintegrated prediction.

    ``x0`` start pose; ``b0`` bias prior mean (default ``pre.b_ref[0]``); ``sigma_rw`` bias random walk
    [rad/s/sqrt(s)]; ``robust``/``robust_k`` robust loss of the wheel factors (:mod:`factors.noise`);
    ``rw_follows_b_ref``: random-walk means ``b_ref[i+1] - b_ref[i]`` instead of 0 (the odometry-only
    optimum is then exactly OG with OG's time-varying bias); ``still`` (K,) bool: intervals at
    standstill get zero-velocity and zero-rate factors (``sigma_gyro`` default ``pre.noise.sigma_gyro``).
    Bias values start at ``b_ref`` (B(K) at ``b_ref[K-1]``), poses at ``pre.chain(x0)``.
    """
    K = len(pre)
    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    b_init = np.concatenate([pre.b_ref, pre.b_ref[-1:]])
    poses = pre.chain(x0)
    b0 = float(b_init[0] if b0 is None else b0)
    graph.add(motion.prior_pose(X(first), poses[0], prior_pose_sigmas))
    graph.add(motion.prior_bias(B(first), b0, prior_bias_sigma))
    wheel = add_wheel_gyro_factors(graph, pre, X, B, first=first, robust=mestimator(robust, robust_k)
                                   if robust else None)
    deltas = np.diff(b_init) if rw_follows_b_ref else np.zeros(K)
    for i in range(K):
        graph.add(motion.bias_random_walk(B(first + i), B(first + i + 1), sigma_rw, pre.duration[i], deltas[i]))
    if still is not None:
        still = np.asarray(still, dtype=bool)
        if still.shape != (K,):
            raise ValueError(f"build_odometry_graph: still must have shape ({K},), got {still.shape}")
        sg = pre.noise.sigma_gyro if sigma_gyro is None else sigma_gyro
        rates, T = motion.interval_mean_rates(pre.dtheta_raw, pre.dt, pre.kf_index)
        for i in np.flatnonzero(still & (T > 0)):
            graph.add(motion.zero_velocity(X(first + i), X(first + i + 1), zero_velocity_sigmas))
            graph.add(motion.zero_rate(B(first + i), rates[i], T[i], sg))
    for k in range(K + 1):
        values.insert(X(first + k), gtsam.Pose2(poses[k, 0], poses[k, 1], poses[k, 2]))
        values.insert(B(first + k), np.array([b_init[k]]))
    return OdometryGraph(graph, values, K + 1, first, wheel, still)


def native_chain(pre: Preintegrated, poses) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
    """The GTSAM baseline the benchmarks compare with: native ``BetweenFactorPose2`` on the
    preintegrated motions (bias held at ``b_ref``), a tight prior on the first pose, start values
    ``poses`` ((K+1, 3))."""
    X = gtsam.symbol_shorthand.X
    g = gtsam.NonlinearFactorGraph()
    g.add(gtsam.PriorFactorPose2(X(0), gtsam.Pose2(*poses[0]),
                                 gtsam.noiseModel.Diagonal.Sigmas(np.array([1e-4, 1e-4, 1e-5]))))
    for i in range(len(pre)):
        g.add(gtsam.BetweenFactorPose2(X(i), X(i + 1), gtsam.Pose2(*pre.dT[i]),
                                       gtsam.noiseModel.Gaussian.Covariance(pre.cov[i], False)))
    v = gtsam.Values()
    for k, p in enumerate(poses):
        v.insert(X(k), gtsam.Pose2(*p))
    return g, v
