"""Wheel calibration from GT **positions** only (GNSS fixes): the paper's stated future work.

For recordings whose ground truth has positions but no velocity or heading (ROS ``NavSatFix``:
``drive.meta["gt_position_only"]``; or any GT, on request), OG dead reckoning is compared with the
fixes over **segments** of ``segment_s`` seconds (default 60 s).

Model. OG (``ogfg.og.run_og`` with the initial calibration, m_per_count ``m0``) gives the wheel
frame's planar trajectory in an odometry frame: positions whose increments scale linearly with
the wheel scale, headings from the gyro alone. Per segment ``k`` (reference time ``t_k``: its middle)
and fix ``j`` at time ``t``:

    dpsi(t)  = eps (theta(t) - theta(t_k)) - db_k (t - t_k)            heading correction [rad]
    c(t)     = sum over OG steps since the segment start of R(dpsi) (dp_OG + C u omega J dp_OG)
                                                                         (wheel displacement, m0)
    q(t)     = lam c(t) - R(theta(t) + dpsi(t) - yaw) p                  GT-frame origin (antenna)
    fix_j   ~= R(phi_k) (q(t) - qc_k) + gc_k + tr_k                       [m, local ENU]

* estimated, shared by all segments: ``lam`` (m_per_count = lam m0), ``p`` = (x, y), the wheel's
  position in the GT frame (so ``-R(-yaw) p`` is the GT origin -- the antenna -- in the wheel
  frame), ``eps``, a gyro scale-factor error (a nuisance with a weak 1 % prior; reported), and
  ``C`` [rad per m/s^2], the rear axle's cornering compliance (a nuisance, as in
  :mod:`ogfg.calibration`: in a turn the wheel slides sideways at ``C u^2 omega``, u omega from OG's
  speed and yaw rate; ``J`` rotates by +90 deg; bounded to C <= 0, weak 1 deg per m/s^2 prior).
  Without it that side slip looks like a forward lever arm ``C E[u^2]`` (-14 cm on the realistic
  preset, ``experiments/results/calibration_coverage.md``);
* nuisance per segment: a rigid SE(2) alignment (``phi_k``, ``tr_k``; ``qc_k``, ``gc_k`` are fixed
  centring constants) and a residual gyro bias ``db_k`` [rad/s] (OG's own bias estimate is kept);
* **not observable, held at the initial value**: the wheel's yaw in the GT frame. A GNSS fix has
  no orientation, so the GT frame of a ``NavSatFix`` recording is *defined* as the antenna with
  axes parallel to the wheel frame (yaw 0, the bag reader's default), and ``p`` is the lever arm
  expressed through that yaw (on a Boreas folder the initial yaw, e.g. the Boreas default 90 deg,
  is used as given). Also not separable: a GNSS latency ``dt`` looks like a forward lever arm of
  ``v dt`` (constant speed), and a constant wheel-yaw misalignment is absorbed by ``phi_k``.
* the lever arm is seen only in **turns** (on a straight line ``R(theta) p`` is a constant that
  ``tr_k`` absorbs); the scale needs **distance**: with white fix noise sigma at ``f`` Hz, one
  straight segment of length L gives about ``sigma sqrt(12 / (f T)) / L`` relative scale error.
* **Which scale**: horizontal distance per count (the fixes are projected to the local ENU plane,
  as OG's positions are planar); the velocity method's scale is the 3-D rolling distance (GT body
  velocities). On a grade g they differ by a factor cos g (-0.125 % at 5 %); the horizontal one is
  what makes OG's planar positions right.

Solver: robust Gauss-Newton on all fixes at once (vectorised; the four local parameters of every
segment are eliminated by a Schur complement, so a step costs O(fixes)). The loss acts on the
2-D residual norm of each fix: first plain least squares, then ``loss`` (default Cauchy) with
scale ``f_scale`` metres (default: 3 x the robust per-axis residual std of the least-squares fit,
``1.4826 median(|r|) / 1.1774 ...``, so it adapts to RTK (cm) and plain GPS (m) alike). Fixes are
thinned to at most ``max_fix_rate_hz`` (10 Hz) first.

Slip check: OG's shape is rigid over a segment unless the wheel slipped (or the fixes jumped), so a
segment whose residual rms stands out from the recording's cleanest segments is named in a warning
(:func:`inconsistent_segments`); ``drop_inconsistent`` refits without them (helps a car's drifts,
hurts a skid-steer whose every turn slides: ``DEVELOPERS.md``).

Standard deviations: a block bootstrap over **segments** (each segment is one block: its
alignment and bias nuisances are its own, so blocks are independent as long as the GT errors
decorrelate within a segment), re-solved per replicate from the solution, then made honest for the
few blocks a drive has (:func:`ogfg.calibration.honest_std`). Formal std (Schur complement,
residual variance) are kept as ``std_formal``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from factors import se2

from .arrays import run_starts
from .calibration import block_variance_shares, calibration_errors, compliance_line, honest_std, written_compliance
from .drive import Calibration, Drive
from .errors import InputError
from .gyro_scale import gyro_scale_verdict, written_gyro_scale

GLOBAL_NAMES = ("scale", "x", "y", "gyro_scale", "compliance")   # lam (relative), p [m], eps (relative), C [rad per m/s^2]
NG = len(GLOBAL_NAMES)
GYRO_SCALE_PRIOR = 0.01        # 1-sigma prior of the gyro scale-factor error eps
COMPLIANCE_PRIOR = np.radians(1.0)   # 1-sigma prior of C [rad per m/s^2] (numerical safety; cars: 0.1-0.5 deg)
HELD = 1e12                    # prior information that holds a global at its prior value
BIAS_PRIOR = 0.01              # rad/s, 1-sigma prior of the per-segment residual bias (numerical safety)
MIN_SEGMENTS = 3
MIN_BOOT_SEGMENTS = 10         # fewer segments: a warning (the std rests on few blocks)
MIN_FIXES_PER_SEGMENT = 10
SLIP_SEGMENT_RATIO = 1.5       # a segment whose fix residual rms exceeds this x the cleanest quarter's ...
SLIP_SEGMENT_MIN_M = 0.1       # ... and that by this much [m] (OG's own model error: ~1 cm on noise-free fixes)
STEP_TOL = np.array([1e-8, 1e-5, 1e-5, 1e-7, 1e-7])
GRID_HZ = 20.0                 # OG is sampled at the fixes and on this grid (perturbation integral)
_J = np.array([[0.0, -1.0], [1.0, 0.0]])


@dataclass
class PositionData:
    """Everything the fit needs, for all drives: a time grid of OG samples cut into segments
    (contiguous, ordered), and the fixes on it. Angles in rad, times in s relative to the
    segment's reference time, positions in m."""
    m0: float                 # m_per_count OG ran with
    yaw: float                # wheel yaw in the GT frame (held)
    dp: np.ndarray            # (G, 2) OG displacement from the previous grid point (0 at segment starts)
    tau_mid: np.ndarray       # (G,) time of the increment's midpoint - t_k
    dth_mid: np.ndarray       # (G,) OG heading at the midpoint - heading at t_k
    lat_acc: np.ndarray       # (G,) u omega over the increment [m/s^2] (OG speed x yaw rate; 0 at segment starts)
    theta: np.ndarray         # (G,) OG heading (unwrapped) at the grid points
    tau: np.ndarray           # (G,)
    dth: np.ndarray           # (G,)
    grid_seg: np.ndarray      # (G,) segment of each grid point
    seg_start: np.ndarray     # (K,) first grid index of each segment
    fix_grid: np.ndarray      # (N,) grid index of each fix
    fix_xy: np.ndarray        # (N, 2) fix minus its segment's centre gc_k
    fix_seg: np.ndarray       # (N,)
    fix_stamps: np.ndarray    # (N,) int64 ns
    seg_fix_start: np.ndarray  # (K,) first fix index of each segment
    seg_drive: np.ndarray     # (K,) drive index
    seg_span: np.ndarray      # (K, 2) int64 ns
    seg_length: np.ndarray    # (K,) OG path length [m] at m0
    seg_turn: np.ndarray      # (K,) total |heading change| [rad]
    qc: np.ndarray = None     # (K, 2) centring constants of q (set by _init_locals)

    @property
    def n_segments(self):
        return len(self.seg_start)


def _og_samples(drive: Drive, stamps_ns, og=None):
    """OG wheel-frame positions and unwrapped heading at ``stamps_ns`` (linear interpolation of
    OG's merged time line)."""
    from .og import run_og
    tr = (og or run_og(drive)).trajectory
    ts = (tr.stamps - tr.stamps[0]).astype(float)
    tq = (np.asarray(stamps_ns, np.int64) - tr.stamps[0]).astype(float)
    th = np.unwrap(tr.poses[:, 2])
    return (np.column_stack([np.interp(tq, ts, tr.poses[:, 0]), np.interp(tq, ts, tr.poses[:, 1])]),
            np.interp(tq, ts, th), (int(tr.stamps[0]), int(tr.stamps[-1])))


def thin_fixes(stamps_ns, max_rate_hz):
    """Indices of the fixes kept at most ``max_rate_hz``: the first fix of every 1/rate bin."""
    if not max_rate_hz:
        return np.arange(len(stamps_ns))
    b = (stamps_ns - stamps_ns[0]) // int(round(1e9 / max_rate_hz))
    return run_starts(b)[1]


def position_data(drives: list[Drive], m0: float, yaw: float, segment_s: float = 60.0,
                  min_length_m: float = 20.0, max_fix_rate_hz: float = 10.0, og_results=None):
    """Segments and fixes of all drives (see the module docstring). Returns (PositionData,
    per-drive info dicts, warnings). InputError names the drive when it has no GT positions or too
    little overlap."""
    if not segment_s >= 5:
        raise InputError(f"calibrate: segment length must be >= 5 s, got {segment_s}")
    parts, info, warnings = [], [], []
    nseg = 0
    for i, d in enumerate(drives):                       # a loop per drive
        if d.gt is None or len(d.gt.trajectory) < 2:
            raise InputError(f"{d.sequence}: calibration from positions needs ground-truth positions "
                             "(GNSS fixes, e.g. --gt-topic with a NavSatFix topic)")
        g = d.gt.trajectory
        og = og_results[i] if og_results is not None else None
        from .og import run_og
        og = og or run_og(d)
        a = max(int(og.trajectory.stamps[0]), int(g.stamps[0]))
        b = min(int(og.trajectory.stamps[-1]), int(g.stamps[-1]))
        if b - a < segment_s * 1e9:
            raise InputError(f"{d.sequence}: wheel/gyro and GT positions overlap for {max(b - a, 0) * 1e-9:.1f} s, "
                             f"less than one segment of {segment_s:.0f} s (lower --segment)")
        sel = np.flatnonzero((g.stamps >= a) & (g.stamps <= b))
        sel = sel[thin_fixes(g.stamps[sel], max_fix_rate_hz)]
        fst, fxy = g.stamps[sel], g.xy[sel]
        k = int((b - a) // int(segment_s * 1e9))
        edges = a + np.round(np.arange(k + 1) * ((b - a) / k)).astype(np.int64)
        grid = np.arange(a, b, int(1e9 / GRID_HZ), dtype=np.int64)
        # every segment gets its own copy of its boundary stamps: it is integrated on its own
        fseg = np.clip(np.searchsorted(edges, fst, side="right") - 1, 0, k - 1)
        gst, gseg = [grid, fst, edges[:-1], edges[1:]], [None, fseg, np.arange(k), np.arange(k)]
        gseg[0] = np.clip(np.searchsorted(edges, grid, side="right") - 1, 0, k - 1)
        gs = np.concatenate(gst)
        gk = np.concatenate(gseg)
        order = np.lexsort((gs, gk))
        gs, gk = gs[order], gk[order]
        keep = np.concatenate([[True], (gs[1:] != gs[:-1]) | (gk[1:] != gk[:-1])])
        gs, gk = gs[keep], gk[keep]
        pos, th, _ = _og_samples(d, gs, og)
        fix_grid = np.searchsorted(gs + gk * (1 << 40), fst + fseg * (1 << 40))    # exact matches
        t_ref = 0.5 * (edges[:-1] + edges[1:])
        tau = (gs - t_ref[gk]) * 1e-9
        th_ref = np.interp(t_ref, gs.astype(float), th)
        dth = th - th_ref[gk]
        first = np.concatenate([[True], gk[1:] != gk[:-1]])
        dp = np.vstack([[0.0, 0.0], np.diff(pos, axis=0)])
        dp[first] = 0.0
        tau_mid = np.concatenate([[0.0], 0.5 * (tau[1:] + tau[:-1])])
        dth_mid = np.concatenate([[0.0], 0.5 * (dth[1:] + dth[:-1])])
        tau_mid[first], dth_mid[first] = tau[first], dth[first]
        # lateral acceleration u omega of every increment (the compliance term): signed OG speed
        # along the mid heading times the OG yaw rate, both averaged over the increment
        h = np.diff(gs) * 1e-9
        h = np.concatenate([[1.0], np.where(first[1:], 1.0, h)])
        th_m = np.concatenate([[0.0], 0.5 * (th[1:] + th[:-1])])
        u = (dp[:, 0] * np.cos(th_m) + dp[:, 1] * np.sin(th_m)) / h
        lat_acc = u * np.concatenate([[0.0], np.diff(th)]) / h
        lat_acc[first] = 0.0
        length = np.bincount(gk, np.linalg.norm(dp, axis=1), minlength=k)
        turn = np.bincount(gk, np.abs(np.concatenate([[0.0], np.diff(th)]) * ~first), minlength=k)
        nfix = np.bincount(fseg, minlength=k)
        ok = (nfix >= MIN_FIXES_PER_SEGMENT) & (length >= min_length_m)
        dropped = int(k - ok.sum())
        info.append({"sequence": d.sequence, "segments": int(ok.sum()), "segments_dropped": dropped,
                     "fixes": int(nfix[ok].sum()), "length_m": float(length[ok].sum())})
        if dropped:
            warnings.append(f"{d.sequence}: {dropped} of {k} segments of {segment_s:.0f} s dropped (fewer than "
                            f"{MIN_FIXES_PER_SEGMENT} fixes or less than {min_length_m:g} m of travel)")
        if not ok.any():
            continue
        # renumber the kept segments globally
        new = np.full(k, -1)
        new[ok] = nseg + np.arange(ok.sum())
        gm, fm = ok[gk], ok[fseg]
        gidx = np.cumsum(gm) - 1                          # old grid index -> new (within the drive)
        parts.append(dict(dp=dp[gm], tau_mid=tau_mid[gm], dth_mid=dth_mid[gm], lat_acc=lat_acc[gm], theta=th[gm], tau=tau[gm],
                          dth=dth[gm], grid_seg=new[gk[gm]], fix_grid=gidx[fix_grid[fm]], fix_xy=fxy[fm],
                          fix_seg=new[fseg[fm]], fix_stamps=fst[fm], seg_drive=np.full(ok.sum(), i),
                          seg_span=np.column_stack([edges[:-1], edges[1:]])[ok], seg_length=length[ok],
                          seg_turn=turn[ok]))
        nseg += int(ok.sum())
    if not parts:
        raise InputError(f"calibrate: no usable segments of {segment_s:.0f} s in {', '.join(d.sequence for d in drives)} "
                         f"(each needs {MIN_FIXES_PER_SEGMENT} fixes and {min_length_m:g} m of travel)")
    goff = np.cumsum([0] + [len(p["dp"]) for p in parts[:-1]])
    cat = {f: np.concatenate([p[f] for p in parts]) for f in parts[0]}
    cat["fix_grid"] = np.concatenate([p["fix_grid"] + o for p, o in zip(parts, goff)])
    K = nseg
    seg_start = np.searchsorted(cat["grid_seg"], np.arange(K))
    seg_fix_start = np.searchsorted(cat["fix_seg"], np.arange(K))
    gc = np.vstack([cat["fix_xy"][cat["fix_seg"] == s].mean(axis=0) for s in range(K)])   # a loop per segment
    cat["fix_xy"] = cat["fix_xy"] - gc[cat["fix_seg"]]
    data = PositionData(m0=float(m0), yaw=float(yaw), seg_start=seg_start, seg_fix_start=seg_fix_start, **cat)
    return data, info, warnings


def keep_segments(data: PositionData, keep) -> PositionData:
    """The segments ``keep`` (K,) bool of ``data``, renumbered (fixes stay centred on their own segment)."""
    import dataclasses
    keep = np.asarray(keep, bool)
    new = np.cumsum(keep) - 1
    gm, fm = keep[data.grid_seg], keep[data.fix_seg]
    gidx = np.cumsum(gm) - 1
    grid = {f: getattr(data, f)[gm] for f in ("dp", "tau_mid", "dth_mid", "lat_acc", "theta", "tau", "dth")}
    fixes = {f: getattr(data, f)[fm] for f in ("fix_xy", "fix_stamps")}
    segs = {f: getattr(data, f)[keep] for f in ("seg_drive", "seg_span", "seg_length", "seg_turn")}
    grid_seg, fix_seg = new[data.grid_seg[gm]], new[data.fix_seg[fm]]
    K = int(keep.sum())
    return dataclasses.replace(data, **grid, **fixes, **segs, grid_seg=grid_seg, fix_seg=fix_seg,
                               fix_grid=gidx[data.fix_grid[fm]], seg_start=np.searchsorted(grid_seg, np.arange(K)),
                               seg_fix_start=np.searchsorted(fix_seg, np.arange(K)), qc=None)


# -- the model -------------------------------------------------------------------------------------

def _rot(a):
    c, s = np.cos(a), np.sin(a)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def model(data: PositionData, g: np.ndarray, L: np.ndarray, jac: bool = True):
    """Residuals (N, 2) [m] of the fixes for globals ``g`` = (lam, px, py, eps, C) and locals ``L``
    (K, 4) = (phi, trx, try, db) per segment; with ``jac`` also d r / d g (N, 2, 5) and
    d r / d L (N, 2, 4)."""
    lam, px, py, eps, C = g
    p = np.array([px, py])
    db_g = L[data.grid_seg, 3]
    dpsi_mid = eps * data.dth_mid - db_g * data.tau_mid
    side = (data.lat_acc[:, None] * data.dp) @ _J.T                 # u omega J dp: sideways per unit C
    Rmid = _rot(dpsi_mid)
    inc = np.einsum("nij,nj->ni", Rmid, data.dp + C * side)
    S = _segment_cumsum(inc, data)
    fg = data.fix_grid
    seg = data.fix_seg
    c = S[fg]
    dpsi = eps * data.dth[fg] - L[seg, 3] * data.tau[fg]
    Rg = _rot(data.theta[fg] + dpsi - data.yaw)                     # GT frame in the odometry frame
    Rp = Rg @ p
    q = lam * c - Rp
    Rphi = _rot(L[seg, 0])
    qq = q - data.qc[seg]
    r = np.einsum("nij,nj->ni", Rphi, qq) + L[seg, 1:3] - data.fix_xy
    if not jac:
        return r
    Jinc = inc @ _J.T                                               # J R dp
    Seps = _segment_cumsum(data.dth_mid[:, None] * Jinc, data)     # d c / d eps
    Sdb = _segment_cumsum(-data.tau_mid[:, None] * Jinc, data)        # d c / d db
    JRp = Rp @ _J.T
    dq = np.empty((len(fg), 2, NG))
    dq[:, :, 0] = c
    dq[:, :, 1:3] = -Rg
    dq[:, :, 3] = lam * Seps[fg] - JRp * data.dth[fg][:, None]
    dq[:, :, 4] = lam * _segment_cumsum(np.einsum("nij,nj->ni", Rmid, side), data)[fg]
    dq_db = lam * Sdb[fg] + JRp * data.tau[fg][:, None]
    Jg = np.einsum("nij,njk->nik", Rphi, dq)
    Jl = np.empty((len(fg), 2, 4))
    Jl[:, :, 0] = np.einsum("nij,nj->ni", Rphi, qq) @ _J.T
    Jl[:, :, 1:3] = np.eye(2)
    Jl[:, :, 3] = np.einsum("nij,nj->ni", Rphi, dq_db)
    return r, Jg, Jl


def _segment_cumsum(x, data):
    """Cumulative sum of ``x`` (G, ...) restarted at every segment (``x`` is zero at segment starts)."""
    C = np.cumsum(x, axis=0)
    return C - C[data.seg_start][data.grid_seg]


def _segment_sum(x, data):
    """Sums of per-fix rows ``x`` (N, ...) over each segment's fixes (fixes are ordered by segment)."""
    return np.add.reduceat(x, data.seg_fix_start, axis=0)


def _init_locals(data: PositionData, g):
    """Per-segment centring constants and the closed-form 2-D Kabsch alignment at globals ``g``
    (residual bias 0)."""
    L = np.zeros((data.n_segments, 4))
    data.qc = np.zeros((data.n_segments, 2))
    q = model(data, g, L, jac=False) + data.fix_xy             # R(0) (q - 0) + 0 = q
    n = np.diff(np.append(data.seg_fix_start, len(q)))
    data.qc = _segment_sum(q, data) / n[:, None]
    qq = q - data.qc[data.fix_seg]
    f = data.fix_xy
    cross = _segment_sum(qq[:, 0] * f[:, 1] - qq[:, 1] * f[:, 0], data)
    dot = _segment_sum(np.sum(qq * f, axis=1), data)
    L[:, 0] = np.arctan2(cross, dot)
    return L


def loss_weights(z, loss):
    """rho'(z) (the IRLS weights), rho(z) and rho''(z) of ``z`` = (|r| / f_scale)^2 (scipy's
    conventions: rho(z) = z for least squares)."""
    if loss == "linear":
        return np.ones_like(z), z, np.zeros_like(z)
    if loss == "huber":
        s = np.sqrt(z)
        big = z > 1
        return (np.where(big, 1.0 / np.maximum(s, 1e-300), 1.0), np.where(big, 2 * s - 1, z),
                np.where(big, -0.5 / np.maximum(z * s, 1e-300), 0.0))
    if loss == "soft_l1":
        return 1.0 / np.sqrt(1 + z), 2 * (np.sqrt(1 + z) - 1), -0.5 * (1 + z) ** -1.5
    if loss == "cauchy":
        return 1.0 / (1 + z), np.log1p(z), -1.0 / (1 + z) ** 2
    raise ValueError(loss)


def _priors(fit_gyro_scale, fit_compliance=True):
    """Diagonal prior information on the globals (lam, px, py, eps, C) and the locals (phi, tr, db)
    (priors at 0; a global not fitted is held at 0)."""
    pg = np.array([0.0, 0.0, 0.0, 1.0 / GYRO_SCALE_PRIOR ** 2 if fit_gyro_scale else HELD,
                   1.0 / COMPLIANCE_PRIOR ** 2 if fit_compliance else HELD])
    pl = np.array([0.0, 0.0, 0.0, 1.0 / BIAS_PRIOR ** 2])
    return pg, pl


def _cost(r, seg_w, data, loss, c, g, L, pg, pl, g0):
    z = np.sum(r * r, axis=1) / c ** 2
    rho = loss_weights(z, loss)[1]
    return float(0.5 * c ** 2 * np.sum(seg_w[data.fix_seg] * rho)
                 + 0.5 * np.sum(pg * (g - g0) ** 2) + 0.5 * np.sum(seg_w[:, None] * pl * L ** 2))


def _reduced_system(data, g, L, seg_w, loss, c, pg, pl, g0, per_segment=False, second_order=False):
    """Robust Gauss-Newton normal equations with the locals eliminated (Schur complement):
    ``S dg = -s``; ``per_segment``: S (K, 4, 4) and s (K, 4) of every segment (their
    ``seg_w``-weighted sums plus the global prior are the totals). ``second_order``: the robust
    cost's own Hessian (with the rho'' r r^T term, clipped at zero along r) instead of the IRLS one
    -- the Newton step then follows the re-weighting too. Also returns what the locals'
    back-substitution needs."""
    r, Jg, Jl = model(data, g, L)
    z = np.sum(r * r, axis=1) / c ** 2
    d1, _, d2 = loss_weights(z, loss)
    sw = seg_w[data.fix_seg]
    W = (d1 * sw)[:, None, None] * np.eye(2)
    if second_order:
        along = np.maximum(d1 + 2 * d2 * z, 0.0)             # curvature along r: rho' + 2 rho'' z >= 0
        W += ((along - d1) * sw / np.maximum(z, 1e-300) / c ** 2)[:, None, None] * np.einsum("na,nb->nab", r, r)
    WJl = np.einsum("nab,nbj->naj", W, Jl)
    Hgg = _segment_sum(np.einsum("nai,nab,nbj->nij", Jg, W, Jg), data)
    bg = _segment_sum(np.einsum("nai,na->ni", Jg, (d1 * sw)[:, None] * r), data)
    Hgl = _segment_sum(np.einsum("nai,naj->nij", Jg, WJl), data)               # (K, 4, 4)
    Hll = _segment_sum(np.einsum("nai,naj->nij", Jl, WJl), data) + seg_w[:, None, None] * np.diag(pl)
    Hll[seg_w == 0] += np.eye(4)                   # segments left out (bootstrap): keep them regular, unmoved
    bl = _segment_sum(np.einsum("nai,na->ni", Jl, (d1 * sw)[:, None] * r), data) + seg_w[:, None] * pl * L
    Hll_inv = np.linalg.inv(Hll)
    A = np.einsum("kij,kjl->kil", Hgl, Hll_inv)                                # Hgl Hll^-1
    S = Hgg - np.einsum("kij,klj->kil", A, Hgl)
    s = bg - np.einsum("kij,kj->ki", A, bl)
    if not per_segment:
        S = S.sum(axis=0) + np.diag(pg)
        s = s.sum(axis=0) + pg * (g - g0)
    return S, s, (Hgl, Hll_inv, bl, r)


def solve(data: PositionData, g0, L0, loss="linear", c=1.0, seg_w=None, fit_gyro_scale=True,
          iterations=100, tol=1e-10, fit_compliance=True):
    """Robust Gauss-Newton (IRLS) from (g0, L0), step halving when the robust cost rises.
    ``seg_w`` (K,) segment multiplicities (bootstrap). Converged when the cost falls by less than
    ``tol`` (relative) or the step is below ``STEP_TOL`` (scale 1e-8, lever arm 1e-5 m, gyro scale
    1e-7). Returns (g, L, converged)."""
    seg_w = np.ones(data.n_segments) if seg_w is None else np.asarray(seg_w, float)
    pg, pl = _priors(fit_gyro_scale, fit_compliance)
    g_prior = np.zeros(NG)
    g, L = np.array(g0, float), np.array(L0, float)
    cost = _cost(model(data, g, L, jac=False), seg_w, data, loss, c, g, L, pg, pl, g_prior)
    for _ in range(iterations):                          # a loop per Gauss-Newton iteration
        S, s, (Hgl, Hll_inv, bl, _) = _reduced_system(data, g, L, seg_w, loss, c, pg, pl, g_prior)
        dg = -np.linalg.solve(S, s)
        dL = -np.einsum("kij,kj->ki", Hll_inv, bl + np.einsum("kji,j->ki", Hgl, dg))
        step = 1.0
        for _ in range(8):                               # step halving
            gn, Ln = g + step * dg, L + step * dL
            cn = _cost(model(data, gn, Ln, jac=False), seg_w, data, loss, c, gn, Ln, pg, pl, g_prior)
            if cn <= cost * (1 + 1e-12):
                break
            step *= 0.5
        else:
            return g, L, True          # no descent along the GN direction: at the minimum
        done = cost - cn <= tol * max(cost, 1e-300) or np.all(np.abs(step * dg) < STEP_TOL)
        g, L, cost = gn, Ln, cn
        if done:
            return g, L, True
    return g, L, False


def bootstrap_replicates(data: PositionData, g, L, loss, c, n_boot=200, seed=0, fit_gyro_scale=True,
                         fit_compliance=True):
    """Segment block-bootstrap replicates (n_boot, 5) of the globals: every replicate draws as many
    segments as there are, with replacement, and takes one Newton step of the robust cost (its
    own Hessian, :func:`_reduced_system` ``second_order``) from the solution (g, L), the locals
    re-optimised through the Schur complement. That step equals a full re-solve to < 1 % of the
    spread (``tests/test_calibration_positions.py``), at the cost of one linearisation for all."""
    K = data.n_segments
    pg, pl = _priors(fit_gyro_scale, fit_compliance)
    Sk, sk, _ = _reduced_system(data, g, L, np.ones(K), loss, c, pg, pl, np.zeros(NG), per_segment=True,
                                second_order=True)
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, K, (n_boot, K))
    M = np.zeros((n_boot, K))
    np.add.at(M, (np.repeat(np.arange(n_boot), K), draws.ravel()), 1.0)
    St = np.einsum("bk,kij->bij", M, Sk) + np.diag(pg)
    st = np.einsum("bk,ki->bi", M, sk) + pg * g
    return g - np.linalg.solve(St, st[..., None])[..., 0], M


def segment_rms(data: PositionData, r) -> np.ndarray:
    """(K,) per-axis rms [m] of each segment's fix residuals ``r`` (N, 2) (:func:`model`)."""
    K = data.n_segments
    return np.sqrt(np.bincount(data.fix_seg, np.sum(r * r, axis=1), K)
                   / np.maximum(np.bincount(data.fix_seg, None, K), 1) / 2)


def inconsistent_segments(data: PositionData, seg_rms, names) -> tuple[np.ndarray, str]:
    """A warning when some segments' fixes do not follow OG within the fixes' noise: their residual
    rms exceeds ``SLIP_SEGMENT_RATIO`` x that of the cleanest quarter of the recording's segments (its noise floor;
    per-segment rms scatter by ~1/sqrt(2 n) for n fixes, 7 % at 60) and ``SLIP_SEGMENT_MIN_M`` above it (a
    10 cm kink in a 600 m segment is 0.02 % of scale). OG's shape is rigid over a
    segment unless the wheel slipped (a locked wheel loses metres, a drift slides sideways) or the
    fixes jump (multipath); either biases the fit (simulated drift drives, ``experiments/
    calibration_slip.py``: scale 0.1-0.6 % off the slip-free distance per count -- within the then
    large 0.2-0.4 % std -- and the lever arm metres off; 0.00-0.05 % without the named segments).
    Returns (mask (K,), message; empty when consistent)."""
    K = len(seg_rms)
    floor = np.zeros(K)
    for d in np.unique(data.seg_drive):               # per recording: each has its own GNSS quality
        m = data.seg_drive == d
        floor[m] = np.quantile(seg_rms[m], 0.25) if m.sum() >= 4 else seg_rms[m].min()
    mask = ((seg_rms > SLIP_SEGMENT_RATIO * floor) & (seg_rms > floor + SLIP_SEGMENT_MIN_M)
            & (np.bincount(data.seg_drive, None)[data.seg_drive] >= 2))
    bad = np.flatnonzero(mask)
    if not len(bad):
        return mask, ""
    start = {d: data.seg_span[data.seg_drive == d, 0].min() for d in np.unique(data.seg_drive[bad])}
    spans = [f"{names[d]} {(a - start[d]) * 1e-9:.0f}-{(b - start[d]) * 1e-9:.0f} s ({seg_rms[k]:.2f} m)"
             for k, d, (a, b) in zip(bad[:6], data.seg_drive[bad[:6]], data.seg_span[bad[:6]])]
    more = f" and {len(bad) - 6} more" if len(bad) > 6 else ""
    return mask, (f"{len(bad)} of {K} segments do not follow OG within the fixes' noise (residual rms up to "
                  f"{seg_rms[bad].max():.2f} m per axis against {floor[bad].min():.2f}-{floor[bad].max():.2f} m on "
                  "the cleanest quarter of their recording): "
                  + ", ".join(spans) + more + ". Wheel slip (a locked or spinning wheel, a drift) or GNSS jumps "
                  "there bias the fit (simulated drifts: scale 0.1-0.6 %, lever arm metres)")


def robust_sigma(r):
    """Per-axis std of 2-D residuals ``r`` (N, 2) from their median norm (Rayleigh: median
    |r| = 1.1774 sigma), insensitive to outliers."""
    return float(np.median(np.linalg.norm(r, axis=1)) / np.sqrt(2 * np.log(2)))


@dataclass
class PositionCalibrationResult:
    """Outcome of :func:`calibrate_positions`. ``std``: the reported (honest, see
    :func:`ogfg.calibration.honest_std`) std of m_per_count [m], x, y [m]; the yaw is not
    estimated (held at the initial value). ``gyro_scale``: the fitted gyro scale-factor error
    (relative, nuisance) and ``gyro_scale_std``; ``compliance``: the fitted rear cornering
    compliance [rad per m/s^2] (nuisance; None when not fitted) and ``compliance_std``."""
    calibration: Calibration
    std: dict
    std_formal: dict
    gyro_scale: float
    gyro_scale_std: float
    residual_rms: float          # m, per axis, all fixes
    residual_sigma: float        # m, robust per-axis std
    f_scale: float
    loss: str
    segment_s: float
    n_segments: int
    n_fixes: int
    sequences: list
    per_drive: list
    std_method: str
    inflation: dict              # per parameter: the small-sample factor of honest_std
    inlier_fraction: float       # fixes within f_scale (robust weight >= 0.5)
    initial: Calibration
    warnings: list = field(default_factory=list)
    replicates: np.ndarray | None = None       # (n_boot, 5) bootstrap replicates of (lam, x, y, eps, C)
    method: str = "positions"
    compliance: float | None = None
    compliance_std: float | None = None
    segment_rms: np.ndarray | None = None      # (K,) per-axis fix residual rms of each fitted segment [m]
    segments_named: int = 0                    # segments inconsistent with the fixes (slip, GNSS jumps), warned
    segments_left_out: int = 0                 # of those, left out of the fit (drop_inconsistent)
    initial_gyro_scale: float = 1.0            # the gyro_scale OG ran with (eps is relative to it)

    @property
    def antenna_in_wheel(self) -> tuple:
        """The GT origin (GNSS antenna) in the wheel frame [m]: -R(-yaw) p."""
        x, y, yaw = self.calibration.T_gt_wheel
        return tuple(float(v) for v in -se2.rotate(-yaw, np.array([x, y])))

    def fit_dict(self) -> dict:
        return {"method": "positions (OG segments vs GT fixes)", "segment_s": self.segment_s,
                "n_segments": self.n_segments, "n_fixes": self.n_fixes, "residual_rms_m": self.residual_rms,
                "residual_sigma_m": self.residual_sigma, "loss": self.loss, "f_scale_m": self.f_scale,
                "inlier_fraction": self.inlier_fraction, "segments_named": self.segments_named,
                "segments_left_out": self.segments_left_out,
                "std_method": self.std_method,
                "std_inflation": self.inflation, "std_formal": self.std_formal,
                "gyro_scale_error": self.gyro_scale, "gyro_scale_error_std": self.gyro_scale_std,
                "rear_compliance_rad_per_mps2": self.compliance, "rear_compliance_std": self.compliance_std,
                "yaw": "not estimated (held at the initial value)", "antenna_in_wheel_m": list(self.antenna_in_wheel),
                "sequences": list(self.sequences), "per_sequence": self.per_drive,
                "initial": self.initial.to_dict(), "warnings": list(self.warnings)}

    def summary(self, truth: Calibration | None = None) -> str:
        c, sd, sf = self.calibration, self.std, self.std_formal
        m = c.m_per_count
        x, y, yaw = c.T_gt_wheel
        ax, ay = self.antenna_in_wheel
        lines = [f"calibration from GT positions: {len(self.sequences)} recording(s), {self.n_segments} segments of "
                 f"~{self.segment_s:.0f} s, {self.n_fixes} fixes, loss {self.loss}"
                 + (f" (f_scale {self.f_scale:.3f} m, {100 * self.inlier_fraction:.1f} % inliers)" if self.loss != "linear" else ""),
                 f"  m_per_count {m:.9g} m  std {sd['m_per_count']:.2e} ({100 * sd['m_per_count'] / m:.4f} %; "
                 f"formal {100 * sf['m_per_count'] / m:.4f} %)",
                 f"  wheel x {x:+.3f} m  y {y:+.3f} m in the GT frame  std {100 * sd['x']:.1f} / {100 * sd['y']:.1f} cm "
                 f"(formal {100 * sf['x']:.1f} / {100 * sf['y']:.1f} cm); GT origin (antenna) in the wheel frame "
                 f"({ax:+.3f}, {ay:+.3f}) m",
                 f"  wheel yaw {np.degrees(yaw):.3f} deg: not observable from positions, held at the initial value",
                 f"  gyro scale error {100 * self.gyro_scale:+.3f} % +- {100 * self.gyro_scale_std:.3f} % "
                 f"({gyro_scale_verdict(self.initial_gyro_scale, c.gyro_scale)})",
                 *compliance_line(self.compliance, self.compliance_std or 0.0, self.calibration.rear_compliance),
                 f"  fix residuals: rms {self.residual_rms:.3f} m, robust sigma {self.residual_sigma:.3f} m per axis   "
                 f"[std: {self.std_method}]"]
        i = self.initial
        lines.append(f"  change from the initial values: scale {100 * (m / i.m_per_count - 1):+.3f} %, "
                     f"x {100 * (x - i.T_gt_wheel[0]):+.1f} cm, y {100 * (y - i.T_gt_wheel[1]):+.1f} cm")
        for p in self.per_drive:
            lines.append(f"  {p['sequence']}: {p['segments']} segments ({p['segments_dropped']} dropped), "
                         f"{p['fixes']} fixes, {p['length_m']:.0f} m")
        if truth is not None:
            e = calibration_errors(c, truth)
            lines.append(f"  vs truth (simulator): scale {e['scale_percent']:+.4f} %, lever arm {e['lever_cm']:.1f} cm "
                         f"(x {e['x_cm']:+.1f}, y {e['y_cm']:+.1f})")
        for w in self.warnings:
            lines.append(f"  warning: {w}")
        return "\n".join(lines)


def auto_segment_s(drives: list[Drive]) -> float:
    """Default segment length: 60 s, shortened (down to 30 s) so that the recordings give at least
    ``MIN_BOOT_SEGMENTS`` segments (more blocks make the bootstrap std more reliable; shorter
    segments lose a little scale information to their alignments)."""
    total = sum(d.duration_s for d in drives)
    return float(np.clip(total / MIN_BOOT_SEGMENTS, 30.0, 60.0))


def calibrate_positions(drives: list[Drive], initial: Calibration | None = None, segment_s: float | None = None,
                        loss: str = "cauchy", f_scale: float | None = None, std_method: str = "bootstrap",
                        n_boot: int = 200, seed: int = 0, fit_gyro_scale: bool = True, min_length_m: float = 20.0,
                        max_fix_rate_hz: float = 10.0, fit_compliance: bool = True,
                        drop_inconsistent: bool = False) -> PositionCalibrationResult:
    """Wheel scale and lever arm from GT positions over one or many drives (module docstring).

    ``initial``: OG runs with its m_per_count, its wheel pose starts the lever arm and its yaw is
    held (default: the first drive's m_per_count and yaw, lever arm 0). ``segment_s``: segment
    length [s] (default :func:`auto_segment_s`). ``f_scale`` [m]: robust
    loss scale (default 3 x the robust residual sigma). ``std_method``: 'bootstrap' (segments as
    blocks, made honest for their number) or 'formal'. ``fit_compliance``: also fit the rear axle's
    cornering compliance C (nuisance, bounded to C <= 0 as in :mod:`ogfg.calibration`: without it
    the side slip in turns, ``C u^2 omega``, looks like a forward lever arm ``C E[u^2]``).
    ``drop_inconsistent``: leave out, and refit without, the segments whose fixes OG cannot follow
    (:func:`inconsistent_segments`: wheel slip or GNSS jumps; always warned about). Off by default: on
    simulated car drifts it takes the scale from 0.25 to 0.05 % off, but on the real Husky bag (a
    skid-steer that slides in every turn, 1 m GPS) it drops the turning segments that carry the lever
    arm, and OG's ATE against the GPS rises from 3.96 to 4.94 m."""
    if not drives:
        raise InputError("calibrate: no drives given")
    if loss not in ("linear", "soft_l1", "huber", "cauchy"):
        raise InputError(f"calibrate: loss must be linear, soft_l1, huber or cauchy, got {loss!r}")
    if f_scale is not None and not f_scale > 0:
        raise InputError(f"calibrate: f_scale must be positive, got {f_scale}")
    if std_method not in ("bootstrap", "formal"):
        raise InputError(f"calibrate: std_method must be 'bootstrap' or 'formal', got {std_method!r}")
    units = {d.encoder.unit for d in drives}
    if len(units) > 1:
        raise InputError("calibrate: the recordings count the wheel in different units ("
                         + ", ".join(f"{d.sequence}: {d.encoder.unit}" for d in drives) + "); one m_per_count cannot fit them all")
    import dataclasses
    from .og import run_og
    segment_s = auto_segment_s(drives) if segment_s is None else float(segment_s)
    d0 = drives[0].calib
    init = initial or Calibration(d0.m_per_count, (0.0, 0.0, d0.T_gt_wheel[2]), d0.T_gt_radar,
                                  notes="the recording's m_per_count and wheel yaw, lever arm 0")
    # OG with the initial scale and rigid tyres: the model adds the compliance C itself
    runs = [dataclasses.replace(d, calib=dataclasses.replace(d.calib, m_per_count=init.m_per_count, rear_compliance=0.0))
            for d in drives]
    ogs = [run_og(d) for d in runs]                           # a loop per drive
    data, info, warnings = position_data(runs, init.m_per_count, init.T_gt_wheel[2], segment_s, min_length_m,
                                         max_fix_rate_hz, ogs)
    K = data.n_segments
    names = [d.sequence for d in drives]
    if K < MIN_SEGMENTS:
        raise InputError(f"calibrate: only {K} usable segment(s) of {segment_s:.0f} s in {', '.join(names)}; need at "
                         f"least {MIN_SEGMENTS} (longer recordings, or a shorter --segment)")
    g0 = np.array([1.0, init.T_gt_wheel[0], init.T_gt_wheel[1], 0.0, 0.0])
    L0 = _init_locals(data, g0)

    def fit(fit_c):
        opts = dict(fit_gyro_scale=fit_gyro_scale, fit_compliance=fit_c)
        g, L, ok = solve(data, g0, L0, "linear", 1.0, **opts)
        sigma = robust_sigma(model(data, g, L, jac=False))
        c = float(f_scale) if f_scale is not None else 3.0 * max(sigma, 1e-3)
        if loss != "linear":
            if loss == "cauchy":                     # non-convex: from the convex Huber solution
                g, L, ok = solve(data, g, L, "huber", c, **opts)
            g, L, ok = solve(data, g, L, loss, c, **opts)
        return g, L, ok, sigma, c

    def fit_bounded(fit_c):
        g, L, ok, sigma, c = fit(fit_c)
        if fit_c and g[4] > 0:                  # inward: a trade-off with the lever arm, held at the bound
            fit_c = False
            g, L, ok, sigma, c = fit(False)
        if not ok or not np.all(np.isfinite(g)) or g[0] <= 0:
            raise InputError(f"calibrate: the position fit did not converge on {', '.join(names)}; check the data or "
                             "--init")
        return g, L, sigma, c, fit_c
    g, L, sigma, c, fit_c = fit_bounded(fit_compliance)
    r = model(data, g, L, jac=False)
    seg_rms = segment_rms(data, r)
    bad, msg = inconsistent_segments(data, seg_rms, names)
    named, left_out = int(bad.sum()), 0
    if bad.any() and drop_inconsistent and int((~bad).sum()) >= MIN_SEGMENTS:
        left_out = int(bad.sum())
        data = keep_segments(data, ~bad)
        K = data.n_segments
        L0 = _init_locals(data, g0)
        g, L, sigma, c, fit_c = fit_bounded(fit_compliance)
        msg += f"; those {left_out} are left out of the fit. Calibrate on slip-free drives"
        r = model(data, g, L, jac=False)
        seg_rms = segment_rms(data, r)
    elif bad.any():
        msg += ("; they are kept, so the result is biased (--drop-slipping-segments / drop_inconsistent=True leaves "
                "them out). Calibrate on slip-free drives" if not drop_inconsistent else
                f"; they are kept (fewer than {MIN_SEGMENTS} would remain), so the result is biased. Calibrate on "
                "slip-free drives")
    if msg:
        warnings.append(msg)
    fit_compliance = fit_c
    rn = np.linalg.norm(r, axis=1)
    pg, pl = _priors(fit_gyro_scale, fit_compliance)
    S, _, _ = _reduced_system(data, g, L, np.ones(K), loss, c, pg, pl, np.zeros(NG))
    w = loss_weights(rn ** 2 / c ** 2, loss)[0]
    dof = max(r.size - NG - 4 * K, 1)
    s2 = float(np.sum(w * rn ** 2) / dof)
    cov_f = np.linalg.inv(S) * s2
    sd_f = np.sqrt(np.diag(cov_f))
    lam = g[0]
    m = lam * init.m_per_count
    conv = np.array([init.m_per_count, 1.0, 1.0, 1.0, 1.0])
    std_formal = dict(zip(("m_per_count", "x", "y"), (float(v) for v in (sd_f * conv)[:3])))
    reps = None
    if std_method == "bootstrap":
        reps, _ = bootstrap_replicates(data, g, L, loss, c, n_boot, seed, fit_gyro_scale, fit_compliance)
        Sk, sk, _ = _reduced_system(data, g, L, np.ones(K), loss, c, pg, pl, np.zeros(NG), per_segment=True)
        sd, k = honest_std(reps, K, block_variance_shares(Sk))               # segments' information
        method = (f"segment block bootstrap ({n_boot} one-step replicates, {K} segments; small-sample factors "
                  f"{k[:3].min():.2f}-{k[:3].max():.2f}, see ogfg.calibration.honest_std)")
        if K < MIN_BOOT_SEGMENTS:
            warnings.append(f"only {K} segments: the std rests on few independent blocks (inflated "
                            f"x{k[:3].min():.2f}-{k[:3].max():.2f})")
    else:
        sd, k = sd_f, np.ones(NG)
        method = "formal (ignores time-correlated GT errors)"
    std = dict(zip(("m_per_count", "x", "y"), (float(v) for v in (sd * conv)[:3])))
    cal = Calibration(m, (float(g[1]), float(g[2]), init.T_gt_wheel[2]), init.T_gt_radar, std=std,
                      notes=f"ogfg calibrate (GT positions): {len(drives)} recording(s) ({', '.join(names)}), {K} "
                            f"segments of ~{segment_s:.0f} s, loss {loss}, fix residual sigma {sigma:.3f} m; wheel yaw "
                            f"held (not observable); std: {method}",
                      rear_compliance=written_compliance(float(g[4]) if fit_compliance else None, float(sd[4])),
                      gyro_scale=written_gyro_scale(drives[0].calib.gyro_scale, 1.0 / (1.0 + float(g[3])),
                                                    float(sd[3])))
    return PositionCalibrationResult(cal, std, std_formal, float(g[3]), float(sd[3]), float(np.sqrt(np.mean(r ** 2))),
                                     sigma, c, loss, float(segment_s), K, len(r), names, info, method,
                                     dict(zip(("m_per_count", "x", "y", "gyro_scale", "compliance"), (float(v) for v in k))),
                                     float(np.mean(rn < c)), init, warnings, reps,
                                     compliance=float(g[4]) if fit_compliance else None,
                                     compliance_std=float(sd[4]) if fit_compliance else None, segment_rms=seg_rms,
                                     segments_named=named, segments_left_out=left_out, initial_gyro_scale=drives[0].calib.gyro_scale)
