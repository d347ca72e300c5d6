"""Robustness table (issue "Right on real vehicles"): OG, OG with the true gyro bias and the default
slip-aware smoother on the physics that broke v0.1 on real vehicles.

Scenarios (``ogfg.sim``; every drive is simulated, then run exactly as ``ogfg og`` / ``ogfg smooth``
would: ``run_og`` and ``smooth`` with their defaults and the drive's true calibration -- including the
rear cornering compliance and the gyro's yaw-rate scale, as ``ogfg calibrate`` finds them --, nothing
tuned per scenario):

* ``nominal``, ``snow``, ``drift``, ``locked_drift`` (the rear wheel locks completely for 0.5-2 s in
  handbrake drifts and in straight hard braking on ice), ``wheel_spin`` (the wheel spins while the car
  stands, and on pull-away) — on the ``realistic`` preset: a calibrated Boreas-like car (grades, camber,
  suspension, tyre growth, cornering compliance, a tactical-grade gravity-free IMU, vibration, GT noise);
* ``hilly_nominal``, ``hilly_drift``, ``hilly_locked_drift`` — on the ``consumer`` preset: a consumer
  MEMS IMU whose specific force **includes gravity**, mounted 6 deg nose-up, with gyro scale errors and
  misalignment, vibration and an IMU clock 20 ms late, on hills with grades up to 8 %.

Routes: ``suburbs`` (procedural, ``--duration`` s) and ``replay`` (the real Boreas route of
``../shared/data/boreas``, its real altitude profile, first ``--duration`` s; skipped when absent).

Per drive: OG, **OG with the true bias** (the true bias of the yaw rate OG integrates, per sample: the
reference "OG with a sound bias estimate"), the smoother, slip-flag precision / recall / F1 against the
simulator's labels per keyframe interval (pooled), per slip kind, and the fraction of intervals flagged.
``F1 > 0.1 m/s`` counts as true only the labelled intervals whose mean true slip speed exceeds 0.1 m/s
(``ogfg.slip``'s threshold; an episode's ramps carry labels with slip of a few cm/s that no sensor
here can see), with flags on unlabelled intervals as the false alarms.
Translation errors: the Boreas SE(2) KITTI metric (``ogfg.pipeline.evaluate``).

**OG true stops** is OG's own (the paper's) bias estimator fed the simulator's true standstills instead of
the detector's: OG / OG-true-stops (ratio of the means over seeds) is what standstill detection costs,
OG-true-stops / OG-true what the paper's estimator (2 s window, then a 10 s low-pass during stops)
costs even with perfect stops -- on nominal drives that estimator noise, not a corrupted bias, is the
whole OG/OG-true gap. **bias NEES**: the smoother's mean squared gyro-bias error over its marginal
variance (1: as uncertain as it says; below 1: pessimistic), which says whether the smoothed bias is
at the floor its standstill information allows.

For the slip kinds the target column also gives the slip-free drives' means of the same preset and
route: the level that IMU reaches without any slip (on the consumer MEMS gyro 0.15-0.53 % per drive),
which bounds what removing the slip can give.

Targets (checked in the last columns): OG within 10 % of OG-with-true-bias; smoothed <= 0.3 % wherever
OG >= 1 %; smoothed <= 1.02 x OG on slip-free drives; flag F1 >= 0.9 on locked-wheel drifts and >= 0.8
on wheel spins; <= 1 % of intervals flagged on slip-free drives.

    python experiments/table_robustness.py [--quick] [--seeds N] [--duration S] [--out DIR]

writes ``OUT/table_robustness.md``, ``table_robustness.csv`` (per scenario and route, means over
seeds), ``table_robustness_runs.csv`` (every drive) and ``table_robustness.png``.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _tables import md_table, prf, run_grid, seeded_run_parser, write_csv  # noqa: E402

OUT = HERE / "results"
REPLAY = HERE.parent.parent / "shared" / "data" / "boreas" / "boreas-2021-09-02-11-42"
SCENARIOS = {            # name -> (ogfg.sim scenario, preset, slip-free?)
    "nominal": ("nominal", "realistic", True),
    "snow": ("snow", "realistic", False),
    "drift": ("drift", "realistic", False),
    "locked_drift": ("locked_drift", "realistic", False),
    "wheel_spin": ("wheel_spin", "realistic", False),
    "hilly_nominal": ("nominal", "consumer", True),
    "hilly_drift": ("drift", "consumer", False),
    "hilly_locked_drift": ("locked_drift", "consumer", False),
}
F1_TARGET = {"locked_drift": 0.9, "hilly_locked_drift": 0.9, "wheel_spin": 0.8}
SIGNIFICANT_MPS = 0.1    # true slip speed from which an interval counts in "F1 > 0.1 m/s" (ogfg.slip's threshold)


def og_with_bias(og, stamps, bias):
    """OG's increments re-integrated with the gyro bias ``bias`` given at ``stamps`` (int64 ns)."""
    from factors import se2
    from ogfg.trajectory import Trajectory
    steps = og.steps
    t0 = stamps[0]
    b = np.interp((steps.stamps - t0).astype(float), (np.asarray(stamps, np.int64) - t0).astype(float), bias)
    dtheta = steps.dtheta_raw - 0.5 * (b[:-1] + b[1:]) * steps.dt
    return Trajectory(steps.stamps, se2.accumulate_arc(steps.d, dtheta, lateral=steps.lateral), frame="wheel", world="odom")


def true_yaw_bias(truth, og):
    """(stamps, bias) of the yaw rate OG integrates, from the simulator's truth (levelled when OG levels
    the gyro)."""
    b = np.asarray(truth["gyro_bias"], float)
    al = og.steps.alignment
    b_yaw = (b @ al.R_level_imu.T)[:, 2] if al is not None and al.gyro_levelled else b[:, 2]
    return np.asarray(truth["stamps"], np.int64), b_yaw


def og_true_bias(drive, truth, og):
    """OG with the true bias of the yaw rate OG integrates, per sample."""
    return og_with_bias(og, *true_yaw_bias(truth, og))


def og_true_stops(drive, og):
    """OG's own bias estimator (the paper's: 2 s window, then the low-pass filter during stops) fed the
    simulator's true standstills (vehicle speed and yaw rate exactly 0) instead of the detector's: what
    OG would get if standstill detection were perfect. OG / this isolates what the detector costs."""
    from ogfg.og import BiasParams, estimate_bias
    tr = drive.truth
    ts = np.asarray(tr["stamps"], np.int64)
    still_t = (np.linalg.norm(np.asarray(tr["body_velocity"], float), axis=1) < 1e-6) & \
              (np.abs(np.asarray(tr["yaw_rate"], float)) < 1e-9)
    imu_t = drive.imu.stamps
    j = np.clip(np.searchsorted(ts, imu_t), 0, len(ts) - 1)
    w = og.steps.alignment.yaw_rate if og.steps.alignment is not None else drive.imu.yaw_rate
    bias, _ = estimate_bias(imu_t, w, still_t[j], BiasParams())
    return og_with_bias(og, imu_t, bias)


def bias_nees(sm, truth):
    """Mean over keyframes of the smoother's squared gyro-bias error over its marginal variance (1 when
    its bias is as uncertain as it says; the bias is what limits nominal drives), or None."""
    s = sm.block_sigma("B")
    if s is None:
        return None
    ts, b = true_yaw_bias(truth, sm.og)
    bt = np.interp((sm.stamps - ts[0]).astype(float), (ts - ts[0]).astype(float), b)
    return float(np.mean(((sm.state.B - bt) / s[:, 0]) ** 2))


def run_one(name, route, seed, duration):
    from ogfg.og import run_og
    from ogfg.pipeline import evaluate
    from ogfg.sim import simulate
    from ogfg.smoother import smooth
    from ogfg.smoother.outputs import flag_scores, interval_labels, kind_scores

    scenario, preset, _ = SCENARIOS[name]
    spec = "suburbs" if route == "suburbs" else f"boreas:{REPLAY}"
    res = simulate(scenario, spec, seed, duration_s=duration, preset=preset)
    d = res.drive
    t = time.perf_counter()
    og = run_og(d)
    t_og = time.perf_counter() - t
    t = time.perf_counter()
    sm = smooth(d, og=og, covariances=True)
    t_sm = time.perf_counter() - t
    err = {k: evaluate(d, tr)[3]["t_err_percent"] for k, tr in
           (("OG", og.trajectory), ("OG true bias", og_true_bias(d, d.truth, og)),
                                             ("OG true stops", og_true_stops(d, og)), ("smoothed", sm.trajectory))}
    lab = interval_labels(sm)
    flags = sm.slip_flags()
    fs = flag_scores(flags, lab["flag"])
    big = lab["flag"] & (np.hypot(lab["slip_long"], lab["slip_lat"]) > SIGNIFICANT_MPS)
    ks = kind_scores(sm.slip_kinds(), lab["kind"]) if "kind" in lab else {}
    row = {"scenario": name, "route": route, "seed": seed, "km": d.gt.trajectory.path_length() / 1000,
           "OG [%]": err["OG"], "OG true bias [%]": err["OG true bias"], "OG true stops [%]": err["OG true stops"],
           "smoothed [%]": err["smoothed"], "bias NEES": bias_nees(sm, d.truth),
           "tp": int(np.sum(flags & lab["flag"])), "n_flagged": int(flags.sum()), "n_true": int(lab["flag"].sum()),
           "tp_big": int(np.sum(flags & big)), "n_flagged_clean": int(np.sum(flags & ~lab["flag"])),
           "n_big": int(big.sum()),
           "n_intervals": len(flags), "episodes": fs["episodes"], "episodes_detected": fs["episodes_detected"],
           "og_s": t_og, "smooth_s": t_sm, "accel_used": bool(sm.model.options.accel)}
    for kind in ("lock", "spin", "lateral", "longitudinal"):
        if kind in ks:
            row[f"{kind} tp"] = int(round(ks[kind]["recall"] * ks[kind]["n_true"]))
            row[f"{kind} true"] = ks[kind]["n_true"]
            row[f"{kind} classified"] = ks[kind]["n_classified"]
    return row


def summarise(runs):
    """Means per (scenario, route) with pooled flag scores and the target checks."""
    out = []
    keys = list(dict.fromkeys((r["scenario"], r["route"]) for r in runs))
    floor = {}          # (preset, route) -> means of the slip-free drives: what this IMU gets without slip
    for name, route in keys:
        if SCENARIOS[name][2]:
            rs = [r for r in runs if r["scenario"] == name and r["route"] == route]
            floor[(SCENARIOS[name][1], route)] = tuple(float(np.mean([r[k] for r in rs]))
                                                       for k in ("smoothed [%]", "OG true bias [%]"))
    for name, route in keys:
        rs = [r for r in runs if r["scenario"] == name and r["route"] == route]
        tp, nf, nt = (sum(r[k] for r in rs) for k in ("tp", "n_flagged", "n_true"))
        p, rc, f1 = (None if np.isnan(x) else x for x in prf(tp, nf, nt))
        og, ogt, ogs, sm = (float(np.mean([r[k] for r in rs])) for k in
                            ("OG [%]", "OG true bias [%]", "OG true stops [%]", "smoothed [%]"))
        nees = [r["bias NEES"] for r in rs if r.get("bias NEES") is not None]
        slip_free = SCENARIOS[name][2]
        tpb, nb, nfc = (sum(r[k] for r in rs) for k in ("tp_big", "n_big", "n_flagged_clean"))
        f1b = prf(tpb, tpb + nfc, nb)[2] if nb else None         # flags on slip-free intervals are the false ones
        row = {"scenario": name, "route": route, "preset": SCENARIOS[name][1], "seeds": len(rs),
               "km": float(np.mean([r["km"] for r in rs])), "OG [%]": og, "OG true bias [%]": ogt,
               "OG true stops [%]": ogs, "smoothed [%]": sm, "bias NEES": float(np.mean(nees)) if nees else None,
               "flag P": p, "flag R": rc, "flag F1": f1, "F1 > 0.1 m/s": f1b,
               "flagged [%]": 100 * nf / max(sum(r["n_intervals"] for r in rs), 1),
               "episodes": f"{sum(r['episodes_detected'] for r in rs)}/{sum(r['episodes'] for r in rs)}"}
        for kind in ("lock", "spin"):
            t_ = sum(r.get(f"{kind} true", 0) for r in rs)
            if t_:
                row[f"{kind} recall"] = sum(r.get(f"{kind} tp", 0) for r in rs) / t_
        ratio = lambda a, b: max(r[a] / max(r[b], 1e-9) for r in rs)      # worst over the seeds
        worst_og_ratio = ratio("OG [%]", "OG true bias [%]")
        checks = [f"OG/OG-true {worst_og_ratio:.2f} " + ("ok" if worst_og_ratio <= 1.10 else "MISSED")
                  + f" (true stops/OG-true {ogs / ogt:.2f} of means)",
                  f"detector OG/OG-true-stops {og / ogs:.2f} of means " + ("ok" if og / ogs <= 1.10 else "MISSED")]
        if og >= 1.0:
            fl = floor.get((SCENARIOS[name][1], route))
            checks.append(f"smoothed {sm:.3f} % " + ("ok" if sm <= 0.3 else "MISSED (> 0.3 %)")
                          + (f" (slip-free drives, same IMU and route: smoothed {fl[0]:.3f} %, true-bias OG "
                             f"{fl[1]:.3f} %)" if fl else ""))
        if slip_free:
            worst = max(r["smoothed [%]"] / max(r["OG [%]"], 1e-9) for r in rs)
            checks.append(f"smoothed/OG worst {worst:.2f} " + ("ok" if worst <= 1.02 else "MISSED (> 1.02)")
                          + f" (mean {np.mean([r['smoothed [%]'] / r['OG [%]'] for r in rs]):.2f}; true-bias OG/OG "
                          f"worst {ratio('OG true bias [%]', 'OG [%]'):.2f})")
            checks.append(f"flagged {row['flagged [%]']:.2f} % " + ("ok" if row["flagged [%]"] <= 1.0 else "MISSED"))
        if name in F1_TARGET and row["flag F1"] is not None:
            for lab_, v in (("F1", row["flag F1"]), ("F1>0.1", f1b)):
                checks.append(f"{lab_} {v:.2f} " + ("ok" if v >= F1_TARGET[name] else f"MISSED (< {F1_TARGET[name]})"))
        row["targets"] = "; ".join(checks)
        out.append(row)
    return out


def plot(rows, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from ogfg.plots import COLORS
    labels = [f"{r['scenario']}\n{r['route']}" for r in rows]
    x = np.arange(len(rows))
    fig, ax = plt.subplots(figsize=(max(8, 0.9 * len(rows)), 4.5))
    for i, (k, c, lab) in enumerate((("OG [%]", COLORS["OG"], "OG"), ("OG true bias [%]", "0.6", "OG, true bias"),
                                     ("smoothed [%]", COLORS["smoothed"], "smoothed"))):
        ax.bar(x + (i - 1) * 0.27, [r[k] for r in rows], 0.27, color=c, label=lab)
    ax.set_yscale("log")
    ax.axhline(0.3, color="k", lw=0.7, ls="--", label="0.3 % target (drift kinds)")
    ax.set_xticks(x, labels, fontsize=7, rotation=45, ha="right")
    ax.set_ylabel("translation error [%] (log)")
    ax.set_title("Robustness: OG vs smoothed on real-vehicle physics (means over seeds)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def main(argv=None):
    a = seeded_run_parser(__doc__, "smoke mode: 1 seed, 90 s, suburbs, 4 scenarios", 400.0, OUT).parse_args(argv)
    names = list(SCENARIOS)
    routes = ["suburbs"] + (["replay"] if (REPLAY / "applanix" / "radar_poses.csv").is_file() else [])
    seeds = list(range(1, a.seeds + 1))
    if a.quick:
        names, routes, seeds, a.duration = ["nominal", "locked_drift", "wheel_spin", "hilly_nominal"], ["suburbs"], \
            [1], 90.0
    a.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    runs = run_grid(run_one, names, routes, seeds, a.duration,
                    lambda r: f"OG {r['OG [%]']:.3f} %  OG true bias {r['OG true bias [%]']:.3f} %  smoothed "
                              f"{r['smoothed [%]']:.3f} %  flags {r['n_flagged']} (true {r['n_true']}, tp {r['tp']})")
    rows = summarise(runs)
    cols = ["scenario", "route", "preset", "seeds", "km", "OG [%]", "OG true bias [%]", "OG true stops [%]",
            "smoothed [%]", "bias NEES", "flag P",
            "flag R", "flag F1", "F1 > 0.1 m/s", "lock recall", "spin recall", "flagged [%]", "episodes", "targets"]
    md = ["# Robustness on real-vehicle physics", "",
          f"`python experiments/table_robustness.py{' --quick' if a.quick else ''} --seeds {len(seeds)} "
          f"--duration {a.duration:g}` ({time.perf_counter() - t0:.0f} s). Scenarios and targets: the script's "
          "docstring. Means over seeds; flag scores pooled over the seeds' keyframe intervals.", "",
          md_table(rows, cols), ""]
    (a.out / "table_robustness.md").write_text("\n".join(md))
    write_csv(a.out / "table_robustness.csv", rows)
    write_csv(a.out / "table_robustness_runs.csv", runs)
    plot(rows, a.out / "table_robustness.png")
    print(md_table(rows, cols))
    print(f"wrote {a.out}/table_robustness.md, .csv, _runs.csv, .png in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
