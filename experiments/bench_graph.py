"""Benchmark: batch and incremental (iSAM2) smoothing of a simulated drive, against a native gtsam chain.

    /work/venv/bin/python experiments/bench_graph.py [--duration 1000] [--quick] [--no-100k]

One run prints:

(a) batch ``smooth`` of a ``--duration`` s drift drive (suburbs, seed 0, accelerometer) at 10 Hz
    keyframes with the default options and robust none / cauchy / gnc: total, build and solve
    time, Gauss-Newton iterations (GNC steps); and the native gtsam reference of the same length,
    a ``BetweenFactorPose2`` chain of the same preintegrated wheel+gyro increments (bias fixed:
    the paper's OG, no bias, velocity or slip states) from the DR initialisation, built and solved
    with ``LevenbergMarquardtOptimizer`` and with ``GaussNewtonOptimizer`` -> time ratios; then both
    with a **loop closure** (a ``BetweenFactorPose2`` between keyframes 100 and K - 100): ogfg's
    ``solve(model, extra)`` (GTSAM elimination of the whole system) vs the native chain + the same
    factor under LM;
(b) ``smooth_incremental`` over the same drive: real-time factor (drive duration / wall time) of
    the online part and of the whole call (online + final relinearisation to the batch optimum),
    mean wall time per update in the first / last 10 % of the drive, for update_every 10 (one
    update per second) and 1, and the fixed-lag smoother;
(c) scaling: the same drive at 100 Hz keyframes (100k keyframes) against 10 Hz (10k): batch,
    native chain (LM in a big-stack thread) and iSAM2, with the peak RSS of each case;
and the accuracy of OG, batch and iSAM2 (Boreas-style KITTI translation error vs the simulator's
ground truth), and max |position difference| iSAM2 vs batch.

Every case runs in its own child process (fresh interpreter: timings without warm caches of other
cases, and a per-case peak RSS from ``resource.getrusage``). The drive is simulated in each child
(deterministic). ``--quick``: a 300 s drive and no 100k case, to try the script.
"""
from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


# ----------------------------------------------------------------------------- child cases

def _drive(duration):
    from ogfg.og import run_og
    from ogfg.sim import simulate
    r = simulate("drift", "suburbs", seed=0, duration_s=duration)
    return r.drive, run_og(r.drive)


def _t_err(drive, traj) -> float:
    from ogfg import metrics as M
    from ogfg.pipeline import reference_and_estimate
    ref, est, _ = reference_and_estimate(drive, traj)
    return float(M.odometry_metrics(ref, est).t_err_percent)


def _options(robust, period):
    from ogfg.smoother import SmootherOptions
    return SmootherOptions(keyframe_period_s=period) if robust == "default" else \
        SmootherOptions(robust=robust, keyframe_period_s=period)


def case_og(duration, out):
    drive, og = _drive(duration)
    return {"t_err": _t_err(drive, og.trajectory)}


def _loop(n_kf):
    return 100, n_kf - 101


def case_batch(duration, out, robust="default", period=0.1, covariances=True, loop=False):
    import gtsam

    from ogfg.smoother import build, smooth, solve
    drive, og = _drive(duration)
    t = time.perf_counter()
    if loop:      # the model, and a loop closure consistent with its start values, then the general path
        model = build(drive, _options(robust, period), og=og)
        i, j = _loop(len(model.init.X))
        v = model.values()
        rel = v.atPose2(gtsam.symbol_shorthand.X(i)).between(v.atPose2(gtsam.symbol_shorthand.X(j)))
        extra = gtsam.NonlinearFactorGraph()
        extra.add(gtsam.BetweenFactorPose2(gtsam.symbol_shorthand.X(i), gtsam.symbol_shorthand.X(j), rel,
                                           gtsam.noiseModel.Isotropic.Sigma(3, 0.05)))
        res = solve(model, extra, covariances=covariances)
        res.timings.update(model.timings)
    else:
        res = smooth(drive, _options(robust, period), og=og, covariances=covariances)
    total = time.perf_counter() - t
    np.save(out, res.state.X)
    # the same Gauss-Newton/IRLS run to convergence (smooth() stops at a relative cost decrease of 1e-9)
    conv_m = conv_cost = None
    if robust in ("none", "cauchy") and not loop:
        conv, _ = res.model.problem.solve(res.state, max_iters=100, step_tol=1e-12, cost_tol=0.0)
        np.save(out.replace(".npy", "_conv.npy"), conv.X)
        conv_m = float(np.linalg.norm(conv.X[:, :2] - res.state.X[:, :2], axis=1).max())
        conv_cost = float(res.model.problem.cost(conv))
    return {"total_s": total, "build_s": res.timings["build_s"], "solve_s": res.timings["solve_s"],
            "cov_s": res.timings.get("covariance_s", 0.0), "iters": res.info.iterations,
            "gnc_steps": res.info.gnc_steps, "n_kf": len(res.state), "t_err": _t_err(drive, res.trajectory),
            "to_converged_m": conv_m, "cost": float(res.model.problem.cost(res.state)), "conv_cost": conv_cost}


def native_chain(pre, poses, loop=False):
    """The GTSAM baseline: native ``BetweenFactorPose2`` on the preintegrated motions (bias held at
    ``b_ref``), a tight prior on the first pose, start values ``poses`` ((K+1, 3)); ``loop``: plus the
    loop closure of :func:`case_batch`."""
    import gtsam
    X = gtsam.symbol_shorthand.X
    g = gtsam.NonlinearFactorGraph()
    g.add(gtsam.PriorFactorPose2(X(0), gtsam.Pose2(*poses[0]),
                                 gtsam.noiseModel.Diagonal.Sigmas(np.array([1e-4, 1e-4, 1e-5]))))
    for i in range(len(pre)):
        g.add(gtsam.BetweenFactorPose2(X(i), X(i + 1), gtsam.Pose2(*pre.dT[i]),
                                       gtsam.noiseModel.Gaussian.Covariance(pre.cov[i], False)))
    if loop:
        i, j = _loop(len(poses))
        g.add(gtsam.BetweenFactorPose2(X(i), X(j), gtsam.Pose2(*poses[i]).between(gtsam.Pose2(*poses[j])),
                                       gtsam.noiseModel.Isotropic.Sigma(3, 0.05)))
    v = gtsam.Values()
    for k, p in enumerate(poses):
        v.insert(X(k), gtsam.Pose2(*p))
    return g, v


def case_native(duration, out, period=0.1, loop=False):
    """BetweenFactorPose2 chain of the smoother's preintegrated increments, DR start values."""
    import gtsam

    from factors import preintegration as P
    from ogfg.smoother.bigstack import run_with_big_stack
    drive, og = _drive(duration)
    st = og.steps
    kf = P.keyframes_by_time(st.stamps, period)
    pre = P.preintegrate(st.d, st.dtheta_raw, st.dt, st.bias, kf)
    poses = pre.chain()

    def build():
        return native_chain(pre, poses, loop)

    def timed(kind, solver):
        t = time.perf_counter()
        g, v = build()
        tb = time.perf_counter() - t
        p = gtsam.LevenbergMarquardtParams() if kind == "lm" else gtsam.GaussNewtonParams()
        p.setLinearSolverType(solver)
        opt = gtsam.LevenbergMarquardtOptimizer(g, v, p) if kind == "lm" else gtsam.GaussNewtonOptimizer(g, v, p)
        r = opt.optimize()
        t_all = time.perf_counter() - t
        dr = np.abs(gtsam.utilities.extractPose2(r)[:, :2] - poses[:, :2]).max()
        return {"build_s": tb, "total_s": t_all, "iters": opt.iterations(), "dr_err_m": float(dr), "solver": solver}

    def timed_any(kind):
        """gtsam's default (multifrontal Cholesky); QR when Cholesky declares the chain indeterminate
        (long pure-odometry chains, GTSAM notes P6)."""
        try:
            return timed(kind, "MULTIFRONTAL_CHOLESKY")
        except RuntimeError as e:
            if "ndeterminate" not in str(e):
                raise
            return dict(timed(kind, "MULTIFRONTAL_QR"), cholesky="IndeterminateLinearSystem")

    out_d = {"n_kf": len(poses)}
    for kind in ("lm", "gn"):
        out_d[kind] = run_with_big_stack(timed_any, kind)
    return out_d


def case_isam(duration, out, robust="none", period=0.1, covariances=True, **kw):
    from ogfg.smoother.isam import smooth_incremental
    drive, og = _drive(duration)
    t = time.perf_counter()
    res = smooth_incremental(drive, _options(robust, period), og=og, covariances=covariances, **kw)
    total = time.perf_counter() - t
    np.save(out, res.state.X)
    np.save(str(out).replace(".npy", "_online.npy"), res.info.online_state.X)
    tm = res.timings
    return {"total_s": total, "online_s": tm["online_s"], "final_s": tm["final_s"], "build_s": tm["build_s"],
            "ms_first": tm["per_update_ms_first10"], "ms_last": tm["per_update_ms_last10"],
            "updates": res.info.updates, "refreshed": res.info.factors_refreshed, "passes": res.info.iterations,
            "converged": res.info.converged, "changes": res.info.final_change_m, "n_kf": len(res.state),
            "robust": res.info.robust, "t_err": _t_err(drive, res.trajectory), "cost": float(res.info.costs[-1]),
            "t_err_online": None if kw.get("fixed_lag_s") else _t_err_online(drive, res)}


def _t_err_online(drive, res):
    from ogfg.smoother import dense_trajectory
    return _t_err(drive, dense_trajectory(res.model, res.info.online_state))


CASES = {"og": case_og, "batch": case_batch, "native": case_native, "isam": case_isam}


def child(spec):
    kind = spec.pop("kind")
    out = spec.pop("out")
    duration = spec.pop("duration")
    r = CASES[kind](duration, out, **spec)
    r["rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print("RESULT " + json.dumps(r))


# ----------------------------------------------------------------------------- orchestration

def run(spec, tmp, name):
    spec = dict(spec, out=str(Path(tmp) / f"{name}.npy"))
    t = time.perf_counter()
    p = subprocess.run([sys.executable, __file__, "--child", json.dumps(spec)], capture_output=True, text=True)
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")]
    if p.returncode or not lines:
        print(f"  {name}: FAILED (rc {p.returncode})\n{p.stderr[-2000:]}", flush=True)
        return None
    r = json.loads(lines[-1][7:])
    r["wall_s"] = time.perf_counter() - t
    r["file"] = spec["out"]
    return r


def maxdiff(a, b, converged=False):
    """max |position difference| [m] of two cases' keyframe states (b: its converged batch optimum)."""
    if a is None or b is None:
        return float("nan")
    fb = b["file"].replace(".npy", "_conv.npy") if converged else b["file"]
    if not Path(fb).exists():
        return float("nan")
    return float(np.linalg.norm(np.load(a["file"])[:, :2] - np.load(fb)[:, :2], axis=1).max())


def maxdiff_online(a, b):
    if a is None or b is None:
        return float("nan")
    on = np.load(a["file"].replace(".npy", "_online.npy"))
    return float(np.linalg.norm(on[:, :2] - np.load(b["file"])[:, :2], axis=1).max())


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=1000.0)
    ap.add_argument("--quick", action="store_true", help="300 s drive, no 100k case")
    ap.add_argument("--no-100k", action="store_true", help="skip the 100 Hz keyframe (100k) case")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        child(json.loads(a.child))
        return
    D = 300.0 if a.quick else a.duration
    big = not (a.quick or a.no_100k)
    from importlib.metadata import version
    print(f"bench_graph: {D:g} s drift drive (suburbs, seed 0, accelerometer), gtsam {version('gtsam')}, "
          f"python {sys.version.split()[0]}; every case in a fresh process", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        R = {}

        def go(name, spec):
            R[name] = run(dict(spec, duration=D), tmp, name)
            return R[name]

        # (a) batch + native chain -----------------------------------------------------------------
        print(f"\n(a) batch smoothing, 10 Hz keyframes", flush=True)
        print(f"  {'options':<14}{'total s':>9}{'build s':>9}{'solve s':>9}{'cov s':>8}{'iters':>7}{'GNC':>5}"
              f"{'t_err %':>9}{'RSS MB':>8}{'to optimum m':>14}")
        for rob in ("default", "none", "cauchy", "gnc"):
            r = go(f"batch_{rob}", {"kind": "batch", "robust": rob})
            if r:
                print(f"  {rob + (' (gnc)' if rob == 'default' else ''):<14}{r['total_s']:>9.2f}{r['build_s']:>9.2f}"
                      f"{r['solve_s']:>9.2f}{r['cov_s']:>8.2f}{r['iters']:>7d}{r['gnc_steps']:>5d}{r['t_err']:>9.3f}"
                      f"{r['rss_mb']:>8.0f}{'' if r['to_converged_m'] is None else format(r['to_converged_m'], '.1e'):>14}",
                      flush=True)
        print("  to optimum: max |dp| between smooth()'s result and the same Gauss-Newton/IRLS run to convergence")
        nat = go("native", {"kind": "native"})
        if nat:
            n_kf = nat["n_kf"]
            for k, label in (("lm", "LevenbergMarquardt"), ("gn", "GaussNewton")):
                x = nat[k]
                note = " (Cholesky threw IndeterminateLinearSystem)" if "cholesky" in x else ""
                print(f"  native BetweenFactorPose2 chain, {n_kf} poses, {label:<18}: build {x['build_s']:.2f} s, "
                      f"build+solve {x['total_s']:.2f} s, {x['iters']} iterations, |p - DR| {x['dr_err_m']:.1e} m, "
                      f"{x['solver']}{note}")
            lm = nat["lm"]["total_s"]
            for rob in ("default", "none", "cauchy", "gnc"):
                r = R.get(f"batch_{rob}")
                if r:
                    no_cov = r["total_s"] - (r.get("cov_s") or 0.0)
                    print(f"  ratio smooth({rob}) / native LM: total without covariances {no_cov / lm:.1f}x "
                          f"(with {r['total_s'] / lm:.1f}x), build+solve {(r['build_s'] + r['solve_s']) / lm:.1f}x, "
                          f"solve {r['solve_s'] / lm:.1f}x (target <= 3x)")
        # with a loop closure: ogfg's general path (GTSAM elimination) vs the native chain + the same factor
        bl = go("batch_default_loop", {"kind": "batch", "robust": "default", "loop": True, "covariances": False})
        nl = go("native_loop", {"kind": "native", "loop": True})
        if bl and nl:
            print(f"  with a loop closure (keyframes 100 and K-101): solve(model, extra) default {bl['total_s']:.2f} s "
                  f"({bl['iters']} iterations), native chain + loop LM {nl['lm']['total_s']:.2f} s -> "
                  f"{bl['total_s'] / nl['lm']['total_s']:.1f}x (target <= 5x); without the loop "
                  + (f"{(R['batch_default']['total_s'] - R['batch_default']['cov_s']) / nat['lm']['total_s']:.1f}x"
                     if nat and R.get("batch_default") else "-"), flush=True)

        # (b) iSAM2 ----------------------------------------------------------------------------------
        print(f"\n(b) incremental smoothing (iSAM2, QR), 10 Hz keyframes; RTF = {D:g} s / wall time", flush=True)
        variants = [
            ("isam_none", "none, every 10", {"robust": "none"}, "batch_none"),
            ("isam_default", "default (gnc->cauchy), every 10", {"robust": "default"}, "batch_cauchy"),
            ("isam_none_1", "none, every 1", {"robust": "none", "update_every": 1}, "batch_none"),
            ("isam_lag", "none, fixed lag 10 s", {"robust": "none", "fixed_lag_s": 10.0}, "batch_none"),
        ]
        print(f"  {'variant':<34}{'online s':>9}{'RTF':>7}{'final s':>8}{'passes':>7}{'total s':>8}{'RTF':>6}"
              f"{'ms/upd 1st10%':>14}{'last10%':>8}{'refr':>7}{'|dp| online':>12}{'|dp| final':>11}"
              f"{'t_err %':>8}{'RSS MB':>7}")
        for name, label, spec, ref in variants:
            r = go(name, dict(spec, kind="isam", covariances=False))
            if not r:
                continue
            lag = "fixed_lag_s" in spec
            print(f"  {label:<34}{r['online_s']:>9.2f}{D / r['online_s']:>7.0f}{r['final_s']:>8.2f}{r['passes']:>7d}"
                  f"{r['total_s']:>8.2f}{D / r['total_s']:>6.0f}{r['ms_first']:>14.2f}{r['ms_last']:>8.2f}"
                  f"{r['refreshed']:>7d}{maxdiff_online(r, R.get(ref)) if not lag else maxdiff(r, R.get(ref)):>12.2e}"
                  f"{(maxdiff(r, R.get(ref), converged=True) if not lag else float('nan')):>11.1e}{r['t_err']:>8.3f}"
                  f"{r['rss_mb']:>7.0f}",
                  flush=True)
        print("  |dp| online: max position difference [m] of the estimate before the final relinearisation (fixed lag: "
              "its lagged estimate) to smooth() with the same kernel; |dp| final: of the result to the converged batch "
              "optimum (target <= 1e-6 m); RTF target >= 100x for the total")

        # (c) scaling ----------------------------------------------------------------------------------
        if big:
            print(f"\n(c) scaling: 10 Hz vs 100 Hz keyframes of the same drive (robust none)", flush=True)
            print(f"  {'case':<40}{'keyframes':>10}{'total s':>9}{'detail':>50}{'RSS MB':>8}")

            def row(label, r, detail):
                if r:
                    print(f"  {label:<40}{r.get('n_kf', 0):>10d}{r['total_s']:>9.2f}{detail:>50}{r['rss_mb']:>8.0f}",
                          flush=True)
            b10 = R.get("batch_none")
            row("batch smooth 10 Hz", b10, f"solve {b10['solve_s']:.2f} s, cov {b10['cov_s']:.2f} s" if b10 else "")
            b100 = go("batch_none_100", {"kind": "batch", "robust": "none", "period": 0.01})
            row("batch smooth 100 Hz", b100, f"solve {b100['solve_s']:.2f} s, cov {b100['cov_s']:.2f} s" if b100 else "")
            n100 = go("native_100", {"kind": "native", "period": 0.01})
            if nat:
                row("native chain LM 10 Hz", dict(nat["lm"], n_kf=nat["n_kf"], rss_mb=nat["rss_mb"]),
                    f"{nat['lm']['iters']} it; GN {nat['gn']['total_s']:.2f} s")
            if n100:
                row("native chain LM 100 Hz (512 MB stack)", dict(n100["lm"], n_kf=n100["n_kf"], rss_mb=n100["rss_mb"]),
                    f"{n100['lm']['iters']} it; GN {n100['gn']['total_s']:.2f} s")
            i10 = R.get("isam_none")
            row("iSAM2 10 Hz, update every 1 s", i10, f"online {i10['online_s']:.2f} s, {i10['passes']} passes" if i10 else "")
            i100 = go("isam_none_100", {"kind": "isam", "robust": "none", "period": 0.01, "update_every": 100,
                                        "refresh_window": 1000, "refresh_every": 100, "covariances": False})
            if i100:
                row("iSAM2 100 Hz, update every 1 s", i100,
                    f"online {i100['online_s']:.2f} s ({D / i100['online_s']:.0f}x), {i100['passes']} passes")
                print(f"  iSAM2 100 Hz: ms/update first/last 10 % {i100['ms_first']:.1f} / {i100['ms_last']:.1f}; "
                      f"max |dp| to smooth() {maxdiff(i100, b100):.1e} m, to the converged batch optimum "
                      f"{maxdiff(i100, b100, converged=True):.1e} m (smooth() itself: {b100['to_converged_m']:.1e} m)")
                print(f"  cost (0.5 chi2): iSAM2 {i100['cost']:.9f}, batch run to convergence {b100['conv_cost']:.9f}, "
                      f"smooth() {b100['cost']:.9f} (lower is closer to the optimum)")
            if b10 and b100:
                print(f"  ratios 100k/10k: batch {b100['total_s'] / b10['total_s']:.1f}x"
                      + (f", native LM {n100['lm']['total_s'] / nat['lm']['total_s']:.1f}x" if nat and n100 else "")
                      + (f", iSAM2 {i100['total_s'] / i10['total_s']:.1f}x" if i10 and i100 else ""))

        # accuracy ----------------------------------------------------------------------------------------
        print(f"\naccuracy on the {D:g} s drift drive (KITTI-style translation error vs ground truth, Boreas metric)",
              flush=True)
        og_r = go("og", {"kind": "og"})
        acc = [("OG (wheel + gyro)", og_r and og_r["t_err"])]
        for rob in ("none", "cauchy", "gnc"):
            r = R.get(f"batch_{rob}")
            acc.append((f"batch {rob}", r and r["t_err"]))
        for name, label in (("isam_none", "iSAM2 none"), ("isam_default", "iSAM2 cauchy (default: gnc replaced)"),
                            ("isam_lag", "fixed lag 10 s, none")):
            r = R.get(name)
            acc.append((f"{label} final", r and r["t_err"]))
            if r and r.get("t_err_online") is not None:
                acc.append((f"{label} online (before final passes)", r["t_err_online"]))
        for label, v in acc:
            print(f"  {label:<52}{'-' if v is None else f'{v:.3f} %':>10}")
        for a_, b_, label in (("isam_none", "batch_none", "iSAM2 none vs batch none"),
                              ("isam_default", "batch_cauchy", "iSAM2 cauchy vs batch cauchy")):
            print(f"  {label:<52}{maxdiff(R.get(a_), R.get(b_)):>10.1e} m to smooth(), "
                  f"{maxdiff(R.get(a_), R.get(b_), converged=True):.1e} m to the converged optimum (max |dp|)")


if __name__ == "__main__":
    main()
