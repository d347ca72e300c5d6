"""Batch smoothing of a whole drive, and the dense (every sample) trajectory it implies."""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from factors import se2

from ..drive import Drive
from .bigstack import BIG_STACK_VARIABLES, run_with_big_stack
from ..og import BiasParams, OGResult, run_og
from ..trajectory import Trajectory
from .model import Model, SmootherOptions, contrast_wheels, build_model, slip_velocity
from .problem import SolveInfo, State


@dataclass
class SmootherResult:
    model: Model
    state: State                       # keyframe estimates
    info: SolveInfo
    trajectory: Trajectory             # dense wheel-frame trajectory (odometry world), like OG's
    og: OGResult
    weights: dict = field(default_factory=dict)     # group name -> (N,) final robust/GNC weights ('extra': the
                                                    # user's factors, in graph order)
    covariances: np.ndarray | None = None           # (K+1, nb, nb) marginals in layout order
    report: list = field(default_factory=list)      # observability / warnings, human readable
    timings: dict = field(default_factory=dict)
    problem: object = None                          # the Problem solved (ogfg's groups + extra factors)

    @property
    def stamps(self):
        return self.model.stamps

    def values(self):
        """The estimate as a ``gtsam.Values`` (smoother keys, :mod:`ogfg.smoother.keys`, and the user's own)."""
        from .keys import state_values
        return state_values(self.state, self.model.problem.layout)

    def keyframe_trajectory(self) -> Trajectory:
        """Keyframe poses of the GT frame (odometry world)."""
        return Trajectory(self.model.stamps, self.state.X, frame="gt", world="odom")

    def block_sigma(self, block: str) -> np.ndarray | None:
        """(K+1, dim) marginal standard deviations of a block, when covariances were computed."""
        L = self.model.problem.layout
        if self.covariances is None or block not in L.offset:
            return None
        o, d = L.offset[block], L.dims[block]
        return np.sqrt(np.stack([self.covariances[:, o + i, o + i] for i in range(d)], axis=1))

    def slip_velocity(self) -> np.ndarray:
        """(K, 2) estimated slip velocity of OG's wheel per interval, wheel frame (forward, lateral)
        [m/s]: the slip state U (zeros without one), its forward part the wheels' mean slip when each
        wheel has its own (:meth:`wheel_slip`)."""
        K = len(self.model.pre)
        L = self.model.problem.layout
        if "U" not in L.offset:
            return np.zeros((K, 2))
        return slip_velocity(self.state, "W" in L.offset)[:K]

    def wheel_slip(self) -> dict:
        """{wheel name: (K,) its forward slip velocity [m/s]} with per-wheel slip states, else {}."""
        if "W" not in self.model.problem.layout.offset:
            return {}
        K = len(self.model.pre)
        names = [w.name for w in contrast_wheels(self.model.drive)]
        return {n: self.state.W[:K, i] for i, n in enumerate(names)}

    def slip_weights(self) -> np.ndarray:
        """(K,) weight of each interval's slip prior (or of its wheel factor without a slip state)."""
        for name in ("slip", "wheel"):
            if name in self.weights:
                return self.weights[name]
        return np.ones(len(self.model.pre))

    def slip_flags(self) -> np.ndarray:
        """(K,) True where the interval's slip residual (or, without a slip state, its robust wheel
        residual), or any individual wheel's contrast (several wheels: :meth:`wheel_flags`), lies beyond
        the factor's 99 % chi-square gate at the solution. With the default tuning this is weight < 0.5
        for Cauchy (k = gate) and weight < 0.25 for GNC-GM at mu = 1."""
        prob = self.model.problem
        out = np.zeros(len(self.model.pre), dtype=bool)
        for name in ("slip", "wheel"):
            g = next((g for g in prob.groups if g.name == name), None)
            if g is not None and (name == "slip" or g.robust is not None or g.gnc):
                out = self._beyond_gate(g)
                break
        for f in self.wheel_flags().values():
            out |= f
        return out

    def wheel_flags(self) -> dict:
        """{wheel name: (K,) bool} of a multi-wheel drive: the wheel's contrast factor (its distance
        minus the wheels' mean, ``model._multiwheel_groups``) beyond its 99 % gate; {} otherwise."""
        return {g.name.split(":", 1)[1]: self._beyond_gate(g) for g in self.model.problem.groups
                if g.name.startswith("wheels:")}

    def _beyond_gate(self, g) -> np.ndarray:
        e = np.linalg.norm(g.whitened(self.state, False)[0], axis=1)
        return e * e > g.chi2

    def slip_kinds(self) -> np.ndarray:
        """(K,) int8 index into :data:`ogfg.drive.SLIP_KINDS` per interval (0 where not flagged): see
        :func:`classify_slip`."""
        rolling, ground = wheel_speeds(self)
        return classify_slip(self.slip_flags(), rolling, ground, self.slip_velocity())

    def standstill_rejected(self) -> np.ndarray:
        """(K,) True where the interval's zero-velocity or zero-rate factor (a detected standstill) lies
        beyond its 99 % gate at the solution: the standstill was probably wrong."""
        K = len(self.model.pre)
        out = np.zeros(K, bool)
        for g in self.model.problem.groups:
            if g.name in ("zero_velocity", "zero_rate"):
                e = np.linalg.norm(g.whitened(self.state, False)[0], axis=1)
                k = np.minimum(g.kf[e * e > g.chi2], K - 1)
                out[k] = True
        return out


LOCK_WHEEL_MPS = 0.1      # a locked wheel rolls slower than this ...
LOCK_GROUND_MPS = 1.0     # ... while the ground under it moves faster than this [m/s]
SPIN_WHEEL_MPS = 0.3      # a spinning wheel rolls faster than this and at least twice the ground speed
LATERAL_MPS = 0.3         # lateral slip: the wheel moves sideways faster than this [m/s] ...
LATERAL_SHARE = 0.3       # ... and at least this share of its forward slip


def wheel_speeds(result: "SmootherResult") -> tuple[np.ndarray, np.ndarray]:
    """(K,) wheel rolling speed (encoder distance / duration) and (K,) the estimated ground speed of the
    wheel point along its rolling axis (state velocity + yaw rate x lever arm), both m/s, per interval."""
    m = result.model
    pre = m.pre
    dist = np.add.reduceat(m.steps.d[m.kf[0]:m.kf[-1]], m.kf[:-1] - m.kf[0])
    rolling = dist / np.maximum(pre.duration, 1e-9)
    if "V" not in m.problem.layout.offset:
        return rolling, np.full(len(pre), np.nan)
    K = len(pre)
    omega = (np.add.reduceat(m.steps.dtheta_raw[m.kf[0]:m.kf[-1]], m.kf[:-1] - m.kf[0])
             / np.maximum(pre.duration, 1e-9)) - result.state.B[:K]
    px, py, yw = m.T_gw
    V = 0.5 * (result.state.V[:K] + result.state.V[1:K + 1])
    v_pt = V + omega[:, None] * np.array([-py, px])
    ground = v_pt @ np.array([np.cos(yw), np.sin(yw)])
    return rolling, ground


def classify_slip(flags, rolling, ground, slip) -> np.ndarray:
    """(K,) int8 index into :data:`ogfg.drive.SLIP_KINDS` for flagged intervals (0 elsewhere): lock
    (wheel < LOCK_WHEEL_MPS while the ground moves > LOCK_GROUND_MPS), spin (wheel > SPIN_WHEEL_MPS and
    at least twice the ground speed), lateral (|u_lat| above LATERAL_MPS and LATERAL_SHARE of |u_long|:
    a drift slows the wheel too), else longitudinal."""
    from ..drive import SLIP_KINDS
    code = {k: i for i, k in enumerate(SLIP_KINDS)}
    aw, ag = np.abs(rolling), np.abs(np.nan_to_num(ground, nan=0.0))
    lat = (np.abs(slip[:, 1]) > LATERAL_MPS) & (np.abs(slip[:, 1]) > LATERAL_SHARE * np.abs(slip[:, 0]))
    out = np.where(lat, code["lateral"], code["longitudinal"])
    out = np.where((aw > SPIN_WHEEL_MPS) & (aw >= 2 * ag), code["spin"], out)
    out = np.where((aw < LOCK_WHEEL_MPS) & (ag > LOCK_GROUND_MPS), code["lock"], out)
    return np.where(flags, out, code["none"]).astype(np.int8)


def observability_report(model: Model) -> list[str]:
    red = model.redundancy
    lines = []
    if not red:
        lines.append("no redundant information (only wheel + gyro): the graph is a tree with zero residual, "
                     "so wheel slip cannot be detected and the result equals OG"
                     + (" up to the zero-rate bias updates at stops" if not model.options.fix_bias else ""))
    else:
        lines.append("redundancy from: " + ", ".join(red) + "; slip is "
                     + ("estimated as a state (robust zero prior)" if "U" in model.problem.layout.offset
                        else "handled by robust wheel factors"))
    if model.still is not None and model.still.any() and not model.options.fix_bias:
        lines.append(f"zero-rate bias information from {int(model.still.sum())} standstill intervals")
    st, al = model.steps.standstill, model.steps.alignment
    if st is not None:
        lines += st.summary()
    if al is not None:
        lines += al.summary()
    return lines + list(model.notes)


def dense_trajectory(model: Model, state: State) -> Trajectory:
    """Wheel-frame poses at every merged-time-line stamp: the OG steps of each interval re-integrated
    with the interval's bias and slip estimates, plus the remaining end mismatch distributed linearly
    in time (tangent space), so keyframe poses are met exactly."""
    st, pre, kf = model.steps, model.pre, model.kf
    K = len(pre)
    s0, s1 = int(kf[0]), int(kf[-1])
    owner = np.repeat(np.arange(K), np.diff(kf))
    b_step = pre.b_lin[s0:s1] + (state.B[owner] - pre.b_ref[owner])
    d = st.d[s0:s1].copy()
    lat = np.zeros_like(d) if st.lateral is None else st.lateral[s0:s1].copy()   # the compliance's side steps
    dt = st.dt[s0:s1]
    if "U" in model.problem.layout.offset:
        u = slip_velocity(state, "W" in model.problem.layout.offset)
        d -= u[owner, 0] * dt
        lat += u[owner, 1] * dt
    xi = np.column_stack([d, lat, st.dtheta_raw[s0:s1] - b_step * dt])
    G = se2.accumulate_exp(xi)                              # global product (one chain)
    T_gw = model.T_gw
    Xw = se2.compose(state.X, T_gw)                         # keyframe wheel poses
    starts = kf[:-1] - s0
    step_idx = np.arange(s1 - s0 + 1)
    own = np.minimum(np.searchsorted(starts, step_idx, side="right") - 1, K - 1)
    P_loc = se2.between(G[starts[own]], G[step_idx])        # product since the interval start
    end = se2.between(G[starts], G[np.append(starts[1:], s1 - s0)])
    e = se2.log(se2.between(se2.compose(Xw[:-1], end), Xw[1:]))   # remaining mismatch per interval
    t = (st.stamps[s0:s1 + 1] - st.stamps[s0]).astype(float)
    tk = (model.stamps - st.stamps[s0]).astype(float)
    alpha = (t - tk[own]) / np.maximum(tk[own + 1] - tk[own], 1.0)
    poses = se2.compose(se2.compose(Xw[own], P_loc), se2.exp(alpha[:, None] * e[own]))
    poses[-1] = Xw[-1]
    return Trajectory(st.stamps[s0:s1 + 1], poses, frame="wheel", world="odom",
                      meta={"sequence": model.drive.sequence, "estimator": "smoother"})


def smooth(drive: Drive, options: SmootherOptions | None = None, og: OGResult | None = None,
           bias_params: BiasParams | None = None, covariances: bool = False) -> SmootherResult:
    """Batch-smooth a drive: :func:`build` then :func:`solve` (OG for the start values and increments,
    then GN/IRLS or GNC)."""
    t0 = time.perf_counter()
    model = build(drive, options, og, bias_params)
    res = solve(model, covariances=covariances)
    res.timings.update(model.timings)
    res.timings["total_s"] = time.perf_counter() - t0
    return res


def build(drive: Drive, options: SmootherOptions | None = None, og: OGResult | None = None,
          bias_params: BiasParams | None = None) -> Model:
    """The drive's factor graph: OG (start values and increments) and every factor group of
    :func:`~ogfg.smoother.model.build_model`. ``model.graph()`` / ``model.values()`` give it as a
    ``gtsam.NonlinearFactorGraph`` of CustomFactors and its ``gtsam.Values`` (keys:
    :mod:`ogfg.smoother.keys`); :func:`solve` optimises it, with any extra gtsam factors."""
    t0 = time.perf_counter()
    og = og or run_og(drive, bias_params)
    t1 = time.perf_counter()
    model = build_model(drive, og.steps, options)
    model.og = og
    model.timings = {"og_s": t1 - t0, "build_s": time.perf_counter() - t1}
    return model


def solve(model: Model, extra=None, extra_values=None, covariances: bool = False, general: bool = False,
          ordering: str = "chain") -> SmootherResult:
    """Optimise ``model`` plus ``extra`` (a ``gtsam.NonlinearFactorGraph`` of any factors on the smoother's
    keys ``X/V/B/A/U(k)`` and on the user's own keys, whose initial values come in ``extra_values``; a
    ``Values`` may also hold smoother keys: those start the optimisation there).

    ogfg's factors are linearised vectorised in numpy and the extra ones by gtsam
    (``graph.linearize``); each Gauss-Newton step eliminates the combined system with GTSAM's sparse
    machinery (``ordering``: 'chain' = the keyframes from last to first, or gtsam's 'colamd' / 'metis';
    multifrontal Cholesky, QR where gtsam finds it indeterminate), or, for a pure chain (no extra
    factors, ``general=False``), with a banded LAPACK Cholesky (the same step, tested equal). Robust
    kernels act on every factor (gtsam's own for extra factors with a ``noiseModel.Robust``); GNC
    (``options.robust='gnc'``) re-weights ogfg's robust groups and every robust extra factor.
    Returns a :class:`SmootherResult` (``result.values()``: the estimate as a gtsam.Values)."""
    from .extra import ExtraFactors, split_values
    from .keys import state_from_values
    from .problem import Problem
    t = time.perf_counter()
    timings = {}
    L = model.problem.layout
    init = model.init
    if extra_values is not None:
        init = state_from_values(_merge(model, extra_values), L, init)
    ex = ExtraFactors(extra, L, split_values(extra_values, L)) if extra is not None and extra.size() else None
    prob = Problem(L, model.problem.groups, ex, general=general, ordering=ordering)
    run = prob.solve_gnc if (any(g.gnc for g in prob.groups) or (ex is not None and ex.robust.any()
                                                                 and model.options.robust == "gnc")) else prob.solve
    if prob.general and L.n_kf > BIG_STACK_VARIABLES:     # gtsam's elimination recurses per variable
        state, info = run_with_big_stack(run, init)
    else:
        state, info = run(init)
    timings["solve_s"] = time.perf_counter() - t
    weights, cov, traj = result_outputs(model, state, covariances, timings, prob)
    if ex is not None:
        weights["extra"] = ex.weights(state)
    report = observability_report(model)
    if ex is not None:
        report.append(f"extra factors: {len(ex)} (keys on {len(ex.own)} smoother variables and "
                      f"{len(ex.user_dims)} of the user's own), GTSAM elimination ({ordering} ordering)")
    if info.line_search_failed:
        report.append("WARNING: Gauss-Newton stopped on a step no line search made descend: not converged")
    return SmootherResult(model, state, info, traj, model.og, weights, cov, report, timings, prob)


def _merge(model: Model, extra_values):
    """The model's initial values with ``extra_values`` on top (smoother keys given there win)."""
    import gtsam

    from .keys import state_values
    v = state_values(model.init, model.problem.layout)
    for k in extra_values.keys():
        if v.exists(k):
            v.erase(k)
    v.insert(extra_values)
    return v


def result_outputs(model: Model, state: State, covariances: bool, timings: dict, prob=None):
    """What every smoother returns besides the state: robust/GNC weights at the solution, the
    optional marginal covariances and the dense trajectory (timings are added to ``timings``)."""
    prob = prob or model.problem
    norms = prob.residual_norms(state)
    weights = {g.name: (g.weights.copy() if g.gnc and g.weights is not None else g.robust_weights(norms[g.name]))
               for g in prob.groups if g.gnc or g.robust is not None}
    cov = None
    if covariances:
        t = time.perf_counter()
        cov = prob.marginal_blocks(state)
        timings["covariance_s"] = time.perf_counter() - t
    t = time.perf_counter()
    traj = dense_trajectory(model, state)
    timings["dense_s"] = time.perf_counter() - t
    return weights, cov, traj
