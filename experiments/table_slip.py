"""Slip tables (paper Tables III-IV) on simulated drives: slip statistics, OG with a current and an
old calibration, the slip-aware smoother with/without accelerometer and GNSS, slip-flag scores.

One simulated vehicle (fixed true metres-per-count, the default wheel pose with its 1.7 deg yaw),
realistic GT velocity noise (``ogfg.sim.APPLANIX_GT_NOISE``); routes ``suburbs`` and ``campus``,
scenarios ``nominal`` / ``snow`` / ``drift``, several seeds. Per drive:

* **slip statistics** (Table IV): RMS side and forward slip of the wheel over 0.2 s moving windows,
  ``ogfg.slip.analyse_slip`` with the current calibration;
* **OG current**: OG with the wheel calibrated on this very drive (``ogfg.calibration.calibrate``,
  Cauchy loss); **OG old**: calibrated on another (nominal ``suburbs``) drive of the same vehicle;
* **smoother** (``ogfg.smoother.smooth``, GNC slip prior, current calibration) with the
  accelerometer, without it (``accel=False``: the white-noise-acceleration motion prior gives the
  redundancy), and each with simulated GNSS fixes (1 Hz, ``--gnss-sigma`` m per axis, from GT);
* **slip flags** of each smoother: keyframe intervals (0.1 s) whose slip-prior weight fell below
  0.5 against the simulator's slip labels; precision / recall / F1 pooled over the seeds (counts
  summed), and slip episodes detected.

Errors: the Boreas SE(2) KITTI metric (radar frame, 100-800 m segments) and the ATE after aligning
the first pose, per drive; the tables show the mean over seeds.

    python experiments/table_slip.py [--quick] [--seeds N] [--duration S] [--out DIR]

writes ``OUT/table_slip.md``, ``table_slip.csv`` (means per route and scenario),
``table_slip_runs.csv`` (every drive) and ``table_slip.png`` (default OUT: ``experiments/results``).
"""
from __future__ import annotations

import argparse
import sys
import dataclasses
import time
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parent / "results"
TRUE_MPC = 0.00052209 * (1 + 0.0013)       # the vehicle's true metres per count (as calibration_age.py)
ROUTES = ("suburbs", "campus")
SCENARIOS = ("nominal", "snow", "drift")
SMOOTHERS = {                              # label -> (accel, with GNSS)
    "smoothed accel": (None, False),
    "smoothed no-accel": (False, False),
    "smoothed accel+GNSS": (None, True),
    "smoothed no-accel+GNSS": (False, True),
}
ESTIMATORS = ("OG old", "OG current", *SMOOTHERS)


# ----------------------------------------------------------------------------- helpers

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _tables import md_table, prf, write_csv  # noqa: E402  (shared table helpers)


def sim(scenario, route, seed, duration):
    from ogfg.sim import APPLANIX_GT_NOISE, EncoderParams, simulate
    return simulate(scenario, route, seed, duration_s=duration, gt_noise=APPLANIX_GT_NOISE,
                    encoder=EncoderParams(m_per_count=TRUE_MPC))


def with_calib(drive, calib):
    """The drive with ``calib``'s wheel (radar extrinsic: the drive's; we do not calibrate it)."""
    return dataclasses.replace(drive, calib=dataclasses.replace(calib, T_gt_radar=drive.calib.T_gt_radar))


def errors(drive, traj) -> dict:
    from ogfg.metrics import odometry_metrics
    from ogfg.pipeline import reference_and_estimate
    ref, est, _ = reference_and_estimate(drive, traj)
    m = odometry_metrics(ref, est)
    return {"t": m.t_err_percent, "r": m.r_err_deg_per_100m, "ate": m.ate_rmse_m}


# ----------------------------------------------------------------------------- one drive

def run_drive(route, scenario, seed, duration, old_calib, gnss_sigma) -> dict:
    from ogfg.calibration import calibrate
    from ogfg.og import run_og
    from ogfg.slip import analyse_slip
    from ogfg.smoother import SmootherOptions, smooth
    from ogfg.smoother.job import gnss_from_ground_truth, to_world_of_og
    from ogfg.smoother.outputs import interval_labels

    res = sim(scenario, route, seed, duration)
    raw = res.drive
    cur = calibrate([raw]).calibration
    d_cur, d_old = with_calib(raw, cur), with_calib(raw, old_calib)
    sa = analyse_slip(d_cur)
    row = {"route": route, "scenario": scenario, "seed": seed,
           "length [km]": raw.gt.trajectory.path_length() / 1000, "slip episodes (sim)": len(res.episodes),
           "RMS side slip [m/s]": sa.rms_side, "RMS forward slip [m/s]": sa.rms_forward,
           "slip fraction (>0.1 m/s)": sa.row()["slip_fraction"],
           "current scale err [%]": 100 * (cur.m_per_count / res.truth.calib.m_per_count - 1),
           "old scale err [%]": 100 * (old_calib.m_per_count / res.truth.calib.m_per_count - 1)}
    og_old = run_og(d_old)
    og = run_og(d_cur)
    for name, d, o in (("OG old", d_old, og_old), ("OG current", d_cur, og)):
        e = errors(d, o.trajectory)
        row.update({f"{name} t_err [%]": e["t"], f"{name} r_err [deg/100m]": e["r"], f"{name} ATE [m]": e["ate"]})
    gnss = to_world_of_og(d_cur, og, gnss_from_ground_truth(d_cur, gnss_sigma, seed=1000 + seed))
    for name, (accel, use_gnss) in SMOOTHERS.items():
        t = time.perf_counter()
        sm = smooth(d_cur, SmootherOptions(accel=accel, gnss=gnss if use_gnss else None), og=og, covariances=False)
        dt = time.perf_counter() - t
        e = errors(d_cur, sm.trajectory)
        lab = interval_labels(sm)["flag"]
        fl = sm.slip_flags()
        eps = _runs(lab)
        row.update({f"{name} t_err [%]": e["t"], f"{name} r_err [deg/100m]": e["r"], f"{name} ATE [m]": e["ate"],
                    f"{name} tp": int(np.sum(fl & lab)), f"{name} flagged": int(fl.sum()),
                    f"{name} true": int(lab.sum()), f"{name} episodes": len(eps),
                    f"{name} episodes detected": sum(bool(fl[a:b].any()) for a, b in eps),
                    f"{name} time [s]": dt})
        if use_gnss:
            w = sm.weights.get("gnss")
            row[f"{name} GNSS rejected [%]"] = 100 * float(np.mean(w < 0.5)) if w is not None else float("nan")
    return row


def _runs(mask):
    m = np.concatenate([[0], np.asarray(mask, np.int8), [0]])
    d = np.diff(m)
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def summarise(runs: list[dict]) -> list[dict]:
    """Mean over seeds per (route, scenario); flag counts summed (pooled precision/recall)."""
    out = []
    for route in ROUTES:
        for sc in SCENARIOS:
            rs = [r for r in runs if r["route"] == route and r["scenario"] == sc]
            if not rs:
                continue
            row = {"route": route, "scenario": sc, "seeds": len(rs)}
            for k, v in rs[0].items():
                if k in ("route", "scenario", "seed") or k.endswith((" tp", " flagged", " true", " episodes",
                                                                      " episodes detected")):
                    continue
                row[k] = float(np.mean([r[k] for r in rs]))
            for name in SMOOTHERS:
                tp, fl, tr = (sum(r[f"{name} {k}"] for r in rs) for k in ("tp", "flagged", "true"))
                p, rc, f1 = prf(tp, fl, tr)
                row.update({f"{name} precision": p, f"{name} recall": rc, f"{name} F1": f1,
                            f"{name} flagged": fl, f"{name} true": tr,
                            f"{name} episodes": f"{sum(r[f'{name} episodes detected'] for r in rs)}/"
                                                f"{sum(r[f'{name} episodes'] for r in rs)}"})
            out.append(row)
    return out


def reading_text(summary) -> str:
    """The table's take-aways, with the numbers of this run."""
    drift = [r for r in summary if r["scenario"] == "drift"]
    nom = [r for r in summary if r["scenario"] == "nominal"]
    snow = [r for r in summary if r["scenario"] == "snow"]
    out = []
    if drift:
        out.append("**Drifts**: the smoother with the accelerometer brings OG's "
                   + ", ".join(f"{r['OG current t_err [%]']:.2f} % ({r['route']})" for r in drift)
                   + " down to " + ", ".join(f"{r['smoothed accel t_err [%]']:.3f} %" for r in drift)
                   + " and flags the drifts (F1 " + ", ".join(f"{r['smoothed accel F1']:.2f}" for r in drift)
                   + "). Without the accelerometer (motion prior only) it stays at OG's error and flags nothing:"
                   " a smooth-acceleration prior cannot tell a sideways slide from the wheel's own motion,"
                   " adding 2.5 m GNSS fixes does not rescue it (translation "
                   + ", ".join(f"{r['smoothed no-accel+GNSS t_err [%]']:.2f} %" for r in drift)
                   + ", ATE " + ", ".join(f"{r['smoothed no-accel+GNSS ATE [m]']:.1f} m" for r in drift)
                   + "): a few seconds of slide stay below the fixes' noise, and the smoother bends the heading"
                   " (through the gyro bias) towards the noisy fixes instead; with the accelerometer and GNSS: ATE "
                   + ", ".join(f"{r['smoothed accel+GNSS ATE [m]']:.2f} m" for r in drift) + ".")
    if snow:
        out.append("**Snow** (forward slip ratios of 0.5-3 % over 50-300 m patches, plus wheel spins when pulling"
                   " away): recall is low ("
                   + ", ".join(f"{r['smoothed accel recall']:.2f}" for r in snow)
                   + "); the flags fall mostly on the wheel spins, a few on the patches: the patches' small slip"
                   " ratios stay inside the wheel-distance noise, so the error gains are small ("
                   + ", ".join(f"{r['OG current t_err [%]']:.2f} -> {r['smoothed accel t_err [%]']:.2f} %"
                               for r in snow)
                   + "). GNSS lowers the ATE but raises the rotation error on snow ("
                   + ", ".join(f"{r['smoothed accel r_err [deg/100m]']:.4f} -> "
                               f"{r['smoothed accel+GNSS r_err [deg/100m]']:.4f}" for r in snow) + " deg/100 m).")
    if nom:
        d = max(abs(r["OG old t_err [%]"] - r["OG current t_err [%]"]) for r in nom)
        fa = sum(r[f"{n} flagged"] for r in nom for n in SMOOTHERS)
        out.append(f"**Nominal**: the old calibration changes OG's error by at most {d:.4f} % (same vehicle, no tyre"
                   " change; calibration_age.md covers tyre wear); the smoothers raise " + str(int(fa))
                   + " false slip flags in total; GNSS (" + ", ".join(
                       f"{r['smoothed accel+GNSS ATE [m]']:.2f} m" for r in nom) + " ATE) helps the absolute error.")
    return "\n\n".join(out)


def plot(path, summary):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    labels = [f"{r['route']}\n{r['scenario']}" for r in summary]
    x = np.arange(len(labels))
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.5), gridspec_kw={"width_ratios": [3, 2]})
    w = 0.8 / len(ESTIMATORS)
    for j, name in enumerate(ESTIMATORS):
        axes[0].bar(x + (j - (len(ESTIMATORS) - 1) / 2) * w, [r[f"{name} t_err [%]"] for r in summary], w, label=name)
    axes[0].set_xticks(x, labels, fontsize=8)
    axes[0].set_yscale("log")
    axes[0].set_ylabel("translation error [%] (Boreas SE(2) KITTI)")
    axes[0].grid(axis="y", alpha=0.3, which="both")
    axes[0].legend(fontsize=7, ncol=2)
    slip = [r for r in summary if r["scenario"] != "nominal"]
    xs = np.arange(len(slip))
    w = 0.8 / len(SMOOTHERS)
    for j, name in enumerate(SMOOTHERS):
        v = [np.nan_to_num(r[f"{name} F1"]) for r in slip]
        axes[1].bar(xs + (j - (len(SMOOTHERS) - 1) / 2) * w, v, w, label=name)
    axes[1].set_xticks(xs, [f"{r['route']}\n{r['scenario']}" for r in slip], fontsize=8)
    axes[1].set_ylim(0, 1)
    axes[1].set_ylabel("slip-flag F1 (per 0.1 s interval)")
    axes[1].grid(axis="y", alpha=0.3)
    axes[1].legend(fontsize=7)
    fig.suptitle("Simulated slip: OG (old / current calibration) vs slip-aware smoothers")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv=None):
    from ogfg import progress
    from ogfg.calibration import calibrate
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one seed, 150 s drives (a smoke run)")
    ap.add_argument("--seeds", type=int, default=None, help="seeds per route and scenario (default 3; quick 1)")
    ap.add_argument("--duration", type=float, default=None,
                    help="drive length [s] (default: 600 s suburbs / two campus laps; quick 150 s)")
    ap.add_argument("--gnss-sigma", type=float, default=2.5, help="simulated GNSS noise per axis [m] (default 2.5)")
    ap.add_argument("--out", type=Path, default=OUT, help=f"output folder (default {OUT})")
    args = ap.parse_args(argv)
    progress.set_quiet(True)
    t0 = time.perf_counter()
    n_seeds = args.seeds or (1 if args.quick else 3)
    dur = args.duration or (150.0 if args.quick else None)
    runs = []
    for k in range(1, n_seeds + 1):                       # a loop per simulated drive
        old = calibrate([sim("nominal", "suburbs", 9000 + k, dur).drive]).calibration
        for route in ROUTES:
            for sc in SCENARIOS:
                t = time.perf_counter()
                runs.append(run_drive(route, sc, k, dur, old, args.gnss_sigma))
                print(f"{route} {sc} seed {k}: {time.perf_counter() - t:.1f} s", flush=True)
    summary = summarise(runs)
    args.out.mkdir(parents=True, exist_ok=True)
    write_csv(args.out / "table_slip_runs.csv", runs)
    write_csv(args.out / "table_slip.csv", summary)
    plot(args.out / "table_slip.png", summary)

    slip_cols = ["route", "scenario", "seeds", "length [km]", "slip episodes (sim)", "RMS side slip [m/s]",
                 "RMS forward slip [m/s]", "slip fraction (>0.1 m/s)"]
    t_cols = ["route", "scenario"] + [f"{n} t_err [%]" for n in ESTIMATORS]
    r_cols = ["route", "scenario"] + [f"{n} r_err [deg/100m]" for n in ESTIMATORS]
    a_cols = ["route", "scenario"] + [f"{n} ATE [m]" for n in ESTIMATORS]
    flag_rows = []
    for r in summary:
        for n in SMOOTHERS:
            flag_rows.append({"route": r["route"], "scenario": r["scenario"], "smoother": n,
                              "precision": r[f"{n} precision"], "recall": r[f"{n} recall"], "F1": r[f"{n} F1"],
                              "flagged": r[f"{n} flagged"], "true slip intervals": r[f"{n} true"],
                              "episodes detected": r[f"{n} episodes"]})
    reading = reading_text(summary)
    cmd = "python experiments/table_slip.py" + (" --quick" if args.quick else "") + \
        (f" --seeds {args.seeds}" if args.seeds else "") + (f" --duration {args.duration:g}" if args.duration else "")
    text = f"""# Slip tables (paper Tables III-IV), simulated

Generated by `{cmd}` in {time.perf_counter() - t0:.0f} s: routes {', '.join(ROUTES)}, scenarios
{', '.join(SCENARIOS)}, {n_seeds} seed(s) each ({'%.0f s' % dur if dur else '600 s suburbs / two campus laps'}),
one vehicle (true m_per_count {TRUE_MPC:.9f} m), GT noise `APPLANIX_GT_NOISE`. Means over seeds.

* **OG current**: calibrated on the drive itself; **OG old**: calibrated on a nominal suburbs drive of
  the same vehicle (seed 9000+k). The smoothers use the current calibration.
* **smoothed accel**: `smooth(drive, SmootherOptions())` -- wheel+gyro, accelerometer, NHC, GNC slip prior;
  **no-accel**: `accel=False` (motion prior instead); **+GNSS**: 1 Hz fixes with {args.gnss_sigma:g} m noise
  per axis (`gnss_from_ground_truth` + `to_world_of_og`), robust.
* Errors: Boreas SE(2) KITTI metric (radar frame); ATE after aligning the first pose.

## Table IV: slip statistics (0.2 s windows, current calibration)

{md_table(summary, slip_cols)}

## Table III: translation error [%]

{md_table(summary, t_cols)}

## Rotation error [deg/100 m]

{md_table(summary, r_cols)}

## ATE [m]

{md_table(summary, a_cols)}

## Slip flags (0.1 s keyframe intervals, pooled over seeds)

{md_table(flag_rows)}

Precision is "-" when nothing was flagged; recall and F1 are "-" without true slip (nominal: every
flag is a false alarm, see "flagged").

{reading}

Figure: [table_slip.png](table_slip.png); numbers: [table_slip.csv](table_slip.csv) (means),
[table_slip_runs.csv](table_slip_runs.csv) (every drive).
"""
    (args.out / "table_slip.md").write_text(text)
    print(md_table(summary, slip_cols))
    print()
    print(md_table(summary, t_cols))
    print()
    print(md_table(flag_rows))
    print(f"wrote {args.out / 'table_slip.md'} in {time.perf_counter() - t0:.1f} s")
    return summary, runs


if __name__ == "__main__":
    main()
