"""What ``ogfg smooth`` writes besides the OG-style files: slip table, bias, covariances, metrics.

* ``slip.csv``: per keyframe interval ``stamp_ns, t_s, weight, flag, kind, slip_long_mps,
  slip_lat_mps, wheel_speed_mps, ground_speed_mps, standstill, standstill_rejected`` (+ ``true_flag,
  true_slip_long_mps, true_slip_lat_mps, true_kind`` for simulated drives). ``weight`` is the final
  robust/GNC weight of the interval's slip prior (1: consistent, -> 0: slipping); ``flag``: the slip
  residual lies beyond the 99 % chi-square gate (Cauchy weight < 0.5, GNC weight < 0.25); ``kind``:
  lock / spin / lateral / longitudinal (:func:`ogfg.smoother.batch.classify_slip`; empty = none);
  ``wheel_speed_mps``: the encoder's rolling speed, ``ground_speed_mps``: the estimated ground speed
  of the wheel point along its rolling axis; ``standstill``: the detector said parked,
  ``standstill_rejected``: its zero-velocity / zero-rate factor lies beyond its gate at the solution.
* ``bias.csv``: ``stamp_ns, t_s, gyro_bias_rad_s, sigma_rad_s`` (+ ``true_gyro_bias_rad_s``).
* ``pose_covariance.csv``: keyframe poses (GT frame, odometry world) with their marginal covariance
  in the **body tangent space** of the right perturbation (``X Exp(delta)``, gtsam's Pose2 convention):
  ``body_c_xx body_c_xy body_c_xt body_c_yy body_c_yt c_tt`` [m^2, m rad, rad^2] (x, y along the GT
  frame's own axes), and the position covariance rotated into the **world** (odometry) frame,
  ``world_c_xx world_c_xy world_c_yy`` [m^2] (to first order: R Sigma_xy R^T).
* metrics (merged into ``metrics.json``): OG vs smoothed translation/rotation error, RPE over 1 s
  windows inside vs outside true slip, slip-flag precision/recall/F1 per interval and per episode,
  and NEES of the pose covariances against GT.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.stats import chi2

from factors import se2

from ..drive import SLIP_KINDS
from .batch import SmootherResult, wheel_speeds


def interval_labels(result: SmootherResult) -> dict | None:
    """True slip per keyframe interval from the drive's truth (any flagged sample inside, mean
    slip velocities), or None without truth."""
    tr = result.model.drive.truth
    if not tr or "slip_flag" not in tr:
        return None
    ts = np.asarray(tr["stamps"], np.int64)
    st = result.model.stamps
    lo = np.searchsorted(ts, st[:-1], side="left")
    hi = np.searchsorted(ts, st[1:], side="left")
    csum = np.concatenate([[0], np.cumsum(np.asarray(tr["slip_flag"], bool))])
    n = np.maximum(hi - lo, 1)
    out = {"flag": (csum[hi] - csum[lo]) > 0}
    if "slip_kind" in tr:                      # the kind with the most samples in the interval
        kind = np.asarray(tr["slip_kind"], np.int64)
        counts = np.stack([np.diff(np.concatenate([[0], np.cumsum(kind == c)])[np.stack([lo, hi])], axis=0)[0]
                           for c in range(1, len(SLIP_KINDS))], axis=1)
        out["kind"] = np.where(counts.max(axis=1) > 0, 1 + np.argmax(counts, axis=1), 0).astype(np.int8)
    for k in ("slip_long", "slip_lat"):
        c = np.concatenate([[0.0], np.cumsum(np.asarray(tr[k], float))])
        out[k] = (c[hi] - c[lo]) / n
    return out


def slip_table(result: SmootherResult) -> dict:
    K = len(result.model.pre)
    st = result.model.stamps[:-1]
    U = result.slip_velocity()
    w = result.slip_weights()
    rolling, ground = wheel_speeds(result)
    cols = {"stamp_ns": st, "t_s": (st - st[0]) * 1e-9, "weight": w, "flag": result.slip_flags().astype(int),
            "kind": np.array(SLIP_KINDS, dtype=object)[result.slip_kinds()],
            "slip_long_mps": U[:, 0], "slip_lat_mps": U[:, 1], "wheel_speed_mps": rolling,
            "ground_speed_mps": ground, "standstill": result.model.still.astype(int),
            "standstill_rejected": result.standstill_rejected().astype(int)}
    for name, f in result.wheel_flags().items():        # several wheels: each one's slip flag
        cols[f"flag_{name}"] = f.astype(int)
    for name, v in result.wheel_slip().items():          # ... and its slip velocity (per-wheel states)
        cols[f"slip_{name}_mps"] = v
    lab = interval_labels(result)
    if lab is not None:
        cols.update({"true_flag": lab["flag"].astype(int), "true_slip_long_mps": lab["slip_long"],
                     "true_slip_lat_mps": lab["slip_lat"]})
        if "kind" in lab:
            cols["true_kind"] = np.array(SLIP_KINDS, dtype=object)[lab["kind"]]
    return cols


def kind_scores(kinds: np.ndarray, true_kinds: np.ndarray) -> dict:
    """Per true slip kind: how many intervals, the fraction flagged (recall), and precision / recall /
    F1 of the intervals classified as that kind."""
    out = {}
    for c in range(1, len(SLIP_KINDS)):
        truth = true_kinds == c
        det = kinds == c
        if not truth.any() and not det.any():
            continue
        tp = int(np.sum(truth & det))
        p = tp / max(int(det.sum()), 1)
        r = tp / max(int(truth.sum()), 1)
        out[SLIP_KINDS[c]] = {"n_true": int(truth.sum()), "n_classified": int(det.sum()),
                              "flagged": float(np.mean(kinds[truth] > 0)) if truth.any() else None,
                              "precision": p, "recall": r, "f1": 2 * p * r / max(p + r, 1e-12)}
    return out


def flag_scores(flags: np.ndarray, labels: np.ndarray) -> dict:
    """Precision/recall/F1 per interval, and per episode (runs of true labels detected by at least
    one flag; runs of flags touching no true label are false alarms)."""
    flags, labels = np.asarray(flags, bool), np.asarray(labels, bool)
    tp = int(np.sum(flags & labels))
    p = tp / max(int(flags.sum()), 1)
    r = tp / max(int(labels.sum()), 1)
    f1 = 2 * p * r / max(p + r, 1e-12)
    ep = _runs(labels)
    fr = _runs(flags)
    detected = sum(bool(flags[a:b].any()) for a, b in ep)
    false_alarms = sum(not labels[a:b].any() for a, b in fr)
    return {"precision": p, "recall": r, "f1": f1, "n_flagged": int(flags.sum()), "n_true": int(labels.sum()),
            "episodes": len(ep), "episodes_detected": detected, "false_alarm_runs": false_alarms}


def _runs(mask):
    m = np.concatenate([[0], mask.astype(np.int8), [0]])
    d = np.diff(m)
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def rpe_inside_outside(result: SmootherResult, est_wheel, window_s: float = 1.0) -> dict | None:
    """Mean translation RPE [m] over ``window_s`` windows of the GT frame, split by whether the
    window overlaps true slip (simulated drives) ."""
    from ..frames import wheel_to_gt
    drive = result.model.drive
    if drive.gt is None or not drive.truth or "slip_flag" not in drive.truth:
        return None
    g = drive.gt.trajectory
    est = wheel_to_gt(est_wheel, drive.calib)
    t0, t1 = max(g.stamps[0], est.stamps[0]), min(g.stamps[-1], est.stamps[-1])
    w = int(window_s * 1e9)
    a = np.arange(t0, t1 - w, w // 2, dtype=np.int64)
    b = a + w
    G0, G1 = g.interpolate(a).poses, g.interpolate(b).poses
    E0, E1 = est.interpolate(a).poses, est.interpolate(b).poses
    err = np.linalg.norm(se2.between(G0, G1)[:, :2] - se2.between(E0, E1)[:, :2], axis=1)
    ts = np.asarray(drive.truth["stamps"], np.int64)
    csum = np.concatenate([[0], np.cumsum(np.asarray(drive.truth["slip_flag"], bool))])
    inside = (csum[np.searchsorted(ts, b)] - csum[np.searchsorted(ts, a)]) > 0
    return {"rpe_window_s": window_s,
            "rpe_inside_slip_m": float(err[inside].mean()) if inside.any() else None,
            "rpe_outside_slip_m": float(err[~inside].mean()) if (~inside).any() else None,
            "n_windows_inside": int(inside.sum()), "n_windows_outside": int((~inside).sum())}


def nees(result: SmootherResult) -> dict | None:
    """Normalised estimation error squared of the keyframe poses against GT (both anchored at the
    first keyframe, where the smoother's prior fixes the pose); consistent covariances give a mean
    near 3 and ~95 % of the keyframes below chi2_3(0.95) = 7.81."""
    drive = result.model.drive
    if drive.gt is None or result.covariances is None or drive.meta.get("gt_position_only"):
        return None             # position-only GT: its heading is from motion, not an independent pose
    L = result.model.problem.layout
    o = L.offset["X"]
    S = result.covariances[:, o:o + 3, o:o + 3]
    g = drive.gt.trajectory
    st = result.model.stamps
    m = (st >= g.stamps[0]) & (st <= g.stamps[-1])
    if m.sum() < 3:
        return None
    G = g.interpolate(st[m]).poses
    X = result.state.X[m]
    # move the estimate rigidly so that the first usable keyframe coincides with GT
    A = se2.compose(G[0], se2.inverse(X[0]))
    Xa = se2.compose(A, X)
    e = se2.log(se2.between(Xa, G))          # error in the estimate's tangent space
    val = np.einsum("ni,nij,nj->n", e, np.linalg.inv(S[m] + 1e-18 * np.eye(3)), e)
    gate = chi2.ppf(0.95, 3)
    return {"nees_mean": float(np.mean(val)), "nees_median": float(np.median(val)),
            "nees_fraction_below_95pct_gate": float(np.mean(val < gate)), "nees_expected": 3.0,
            "n_keyframes": int(m.sum())}


NEES_HIGH = 9.0        # mean NEES above 3x its expectation (3): the covariances are overconfident
NEES_LOW = 0.3         # below a tenth: uselessly conservative
WORSE_THAN_OG = 1.02   # smoothed error above this x OG's (plus 0.005 % absolute) is reported
UNFLAGGED_TOL = 5e-4   # unflagged windows: smoothed error above 1.05 x OG's + this x the window's distance


def unflagged_rpe(result: SmootherResult, ref, est_og, est_sm) -> dict | None:
    """Mean translation error of the relative motion over windows that touch no flagged interval,
    OG vs smoothed, on the evaluation pair of :func:`ogfg.pipeline.evaluate` (both aligned to ``ref``).
    Windows: 2 s; 20 s when the GT has positions only (GNSS noise)."""
    if ref is None or len(ref) < 10:
        return None
    pos_only = bool(result.model.drive.meta.get("gt_position_only"))
    W = int((20.0 if pos_only else 2.0) * 1e9)
    st = ref.stamps
    a = np.arange(len(st))
    b = np.searchsorted(st, st + W)
    ok = b < len(st)
    a, b = a[ok], b[ok]
    flags = result.slip_flags()
    kf = result.model.stamps
    csum = np.concatenate([[0], np.cumsum(flags)])
    lo = np.clip(np.searchsorted(kf, st[a], side="right") - 1, 0, len(flags))
    hi = np.clip(np.searchsorted(kf, st[b], side="left"), 0, len(flags))
    clean = (csum[hi] - csum[np.minimum(lo, hi)]) == 0
    if clean.sum() < 5:
        return None
    a, b = a[clean], b[clean]

    def err(est):
        if pos_only:
            d_ref = ref.xy[b] - ref.xy[a]
            d_est = est.xy[b] - est.xy[a]
        else:
            d_ref = se2.between(ref.poses[a], ref.poses[b])[:, :2]
            d_est = se2.between(est.poses[a], est.poses[b])[:, :2]
        return float(np.mean(np.linalg.norm(d_ref - d_est, axis=1)))
    seg = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(ref.xy, axis=0), axis=1))])
    return {"window_s": W * 1e-9, "n_windows": int(len(a)), "og_m": err(est_og), "smoothed_m": err(est_sm),
            "mean_distance_m": float(np.mean(seg[b] - seg[a]))}


def consistency_warnings(result: SmootherResult, ev_og, ev_sm, metrics: dict) -> list[str]:
    """Report lines for a result that contradicts itself: smoothed worse than OG (overall, or on the
    windows it did not flag as slipping, where it has no excuse), NEES far from its expectation.
    ``ev_og`` / ``ev_sm``: :func:`ogfg.pipeline.evaluate` of OG and of the smoothed estimate.
    Adds ``rpe_unflagged`` to ``metrics``."""
    out = []
    ref, est_og, _, m_og = ev_og
    _, est_sm, _, m_sm = ev_sm
    if m_og is not None and m_sm is not None:
        a, b = m_og["t_err_percent"], m_sm["t_err_percent"]
        if a is not None and b is not None and b > WORSE_THAN_OG * a + 0.005:
            out.append(f"WARNING: the smoothed trajectory is worse than OG: translation error {b:.3f} % vs {a:.3f} % "
                       "(the same metric on the same reference)")
        r = unflagged_rpe(result, ref, est_og, est_sm)
        if r is not None:
            metrics["rpe_unflagged"] = r
            # tolerance 0.05 % of the distance per window: below it, differences are noise-model details
            # (mm per 20 m), above it the model is wrong (axes, mounting, noise levels: cm to m)
            if r["smoothed_m"] > 1.05 * r["og_m"] + UNFLAGGED_TOL * r["mean_distance_m"]:
                out.append(f"WARNING: on the {r['n_windows']} windows of {r['window_s']:g} s it did not flag as slipping, "
                           f"the smoother's relative-motion error is {r['smoothed_m']:.3f} m vs OG's {r['og_m']:.3f} m: "
                           "its model (noise levels, accelerometer, mounting) does not fit this vehicle")
    n = metrics.get("nees")
    if n is not None:
        v = n["nees_mean"]
        if v > NEES_HIGH:
            out.append(f"WARNING: pose NEES mean {v:.1f} against 3 expected: the pose covariances are overconfident "
                       f"by ~{v / 3:.0f}x (pose_covariance.csv understates the error)")
        elif v < NEES_LOW:
            out.append(f"note: pose NEES mean {v:.2f} against 3 expected: the pose covariances are conservative "
                       f"(~{3 / max(v, 1e-9):.0f}x too large)")
    return out


def write_tables(result: SmootherResult, out_dir) -> dict:
    out = Path(out_dir)
    files = {}
    cols = slip_table(result)
    files["slip_csv"] = _write_csv(out / "slip.csv", cols)
    K = len(result.model.stamps)
    sig = result.block_sigma("B")
    b = {"stamp_ns": result.model.stamps, "t_s": (result.model.stamps - result.model.stamps[0]) * 1e-9,
         "gyro_bias_rad_s": result.state.B,
         "sigma_rad_s": sig[:, 0] if sig is not None else np.full(K, np.nan)}
    tr = result.model.drive.truth
    if tr and "gyro_bias" in tr:
        gb = np.asarray(tr["gyro_bias"])
        gb = gb[:, 2] if gb.ndim == 2 else gb
        b["true_gyro_bias_rad_s"] = np.interp(result.model.stamps.astype(float), np.asarray(tr["stamps"], float), gb)
    files["bias_csv"] = _write_csv(out / "bias.csv", b)
    if result.covariances is not None:
        o = result.model.problem.layout.offset["X"]
        S = result.covariances[:, o:o + 3, o:o + 3]
        X = result.state.X
        c, s_ = np.cos(X[:, 2]), np.sin(X[:, 2])
        R = np.stack([np.stack([c, -s_], -1), np.stack([s_, c], -1)], -2)
        Sw = R @ S[:, :2, :2] @ np.swapaxes(R, 1, 2)             # position covariance in the world frame
        c = {"stamp_ns": result.model.stamps, "x": X[:, 0], "y": X[:, 1], "theta": X[:, 2],
             "body_c_xx": S[:, 0, 0], "body_c_xy": S[:, 0, 1], "body_c_xt": S[:, 0, 2], "body_c_yy": S[:, 1, 1],
             "body_c_yt": S[:, 1, 2], "c_tt": S[:, 2, 2],
             "world_c_xx": Sw[:, 0, 0], "world_c_xy": Sw[:, 0, 1], "world_c_yy": Sw[:, 1, 1]}
        files["pose_covariance_csv"] = _write_csv(out / "pose_covariance.csv", c)
    return files


def _write_csv(path: Path, cols: dict) -> Path:
    names = list(cols)
    arrs = [np.asarray(cols[n]) for n in names]
    with open(path, "w") as f:
        f.write(",".join(names) + "\n")
        for row in zip(*arrs):
            f.write(",".join(str(int(v)) if isinstance(v, (np.integer, int)) else v if isinstance(v, str)
                             else repr(float(v)) for v in row) + "\n")
    return path


def smoother_metrics(result: SmootherResult, est_wheel) -> dict:
    out = {"report": result.report, "timings_s": result.timings, "iterations": result.info.iterations,
           "gnc_steps": result.info.gnc_steps, "n_keyframes": int(len(result.model.stamps)),
           "redundancy": result.model.redundancy}
    lab = interval_labels(result)
    if lab is not None:
        out["slip_flags"] = flag_scores(result.slip_flags(), lab["flag"])
        if "kind" in lab:
            out["slip_kinds"] = kind_scores(result.slip_kinds(), lab["kind"])
    r = rpe_inside_outside(result, est_wheel)
    if r is not None:
        out["rpe"] = r
    n = nees(result)
    if n is not None:
        out["nees"] = n
    return out
