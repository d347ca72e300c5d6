"""Wheels table (issue 10): 1 vs 2 vs 4 encoder wheels, with and without the accelerometer, on simulated
drives with single-wheel slip -- translation error and slip-flag scores per case.

Vehicles (``ogfg.sim.vehicle.WheelSetParams``), each ``--duration`` s of the suburbs route, scenario
``nominal`` plus single-wheel slip:

* ``car``: a car's rear axle (rear_left, rear_right), one rear wheel on ice patches and the inner rear
  wheel spinning in turns (``slip=("ice", "inner_spin")``);
* ``diff_drive``: a differential-drive robot (left, right), one wheel on ice;
* ``skid_steer``: a four-wheel skid-steer (front/rear, left/right; effective track chi B, chi = 1.5),
  one wheel on ice and the inner rear wheel spinning.

Wheel sets per vehicle: ``1`` (rear_left / left alone: the paper's OG wheel, no contrast factors),
``2`` (the left/right pair of the rear axle: OG's wheel is their mean, one contrast factor per wheel),
``4`` (skid-steer: all wheels). The wheel poses are the simulator's, for the skid-steer moved onto its
effective track (a wheel rolls as if it sat chi times farther from the centre line: what a calibration
of the rolling speeds finds; ``ogfg.calibration`` with several wheels does it from data).

Estimators: OG on the set's wheel (their mean), and the default smoother (``smooth(drive,
SmootherOptions(accel=...))``: ``accel`` = the drive's accelerometer, ``no accel`` = the wheels and the
gyro only, no motion prior; ``motion prior`` = no accelerometer, the default motion prior, what
``ogfg smooth`` does on a robot without a usable accelerometer). Flags: ``result.slip_flags()`` against the simulator's labels per keyframe
interval (any wheel slipping), pooled over the seeds; episodes: single-wheel slip episodes with a flag.

    python experiments/table_wheels.py [--quick] [--seeds N] [--duration S] [--out DIR]

writes ``OUT/table_wheels.md``, ``table_wheels.csv`` (per case, means over seeds) and
``table_wheels_runs.csv``.
"""
from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _tables import md_table, prf, seeded_run_parser, write_csv  # noqa: E402

OUT = HERE / "results"
IMU_VARIANTS = ("accel", "motion prior", "no accel")
VEHICLES = {          # name -> (layout, single-wheel slip, wheel sets {label: names or None = all})
    "car": ("rear_axle", ("ice", "inner_spin"), {"1": ("rear_left",), "2": ("rear_left", "rear_right")}),
    "diff_drive": ("diff_drive", ("ice",), {"1": ("left",), "2": ("left", "right")}),
    "skid_steer": ("skid_steer", ("ice", "inner_spin"),
                   {"1": ("rear_left",), "2": ("rear_left", "rear_right"), "4": None}),
}


def effective_track(drive, chi: float):
    """The drive with its wheels moved onto the effective track: lateral offsets from the wheels'
    centre (perpendicular to their rolling direction) times ``chi``."""
    from ogfg.drive import WheelCalibration
    G = np.array([drive.calib.wheels[e.name].T_gt_wheel for e in drive.encoders], float)
    c = G[:, :2].mean(axis=0)
    yaw = float(np.mean(G[:, 2]))
    e, n = np.array([np.cos(yaw), np.sin(yaw)]), np.array([-np.sin(yaw), np.cos(yaw)])
    wheels = dict(drive.calib.wheels)
    for enc, g in zip(drive.encoders, G):
        off = g[:2] - c
        p = c + (off @ e) * e + chi * (off @ n) * n
        wheels[enc.name] = WheelCalibration(wheels[enc.name].m_per_count, (float(p[0]), float(p[1]), float(g[2])))
    return dataclasses.replace(drive, calib=dataclasses.replace(drive.calib, wheels=wheels))


def with_wheels(drive, names):
    """The drive seen through the wheels ``names`` only (None: all): OG's wheel their mean; one name:
    a one-wheel drive (no individual wheels, no contrast factors)."""
    from ogfg.readers.wheels import og_wheel
    if names is None:
        names = tuple(e.name for e in drive.encoders)
    encs = [e for e in drive.encoders if e.name in names]
    calibs = {e.name: drive.calib.wheels[e.name] for e in encs}
    enc, mpc, pose, sel, _ = og_wheel(encs, calibs, list(names), drive.sequence, drive.calib.T_gt_wheel)
    if len(names) == 1:
        cal = dataclasses.replace(drive.calib, m_per_count=mpc, T_gt_wheel=pose, wheels={})
        return dataclasses.replace(drive, encoder=enc, calib=cal, encoders=(), og_wheels=())
    cal = dataclasses.replace(drive.calib, m_per_count=mpc, T_gt_wheel=pose, wheels=calibs)
    return dataclasses.replace(drive, encoder=enc, calib=cal, encoders=tuple(encs), og_wheels=tuple(sel))


def run_one(vehicle, seed, duration):
    from ogfg.og import run_og
    from ogfg.pipeline import evaluate
    from ogfg.sim import simulate
    from ogfg.sim.vehicle import SKID_TRACK_SCALE, WheelSetParams
    from ogfg.smoother import SmootherOptions, smooth
    from ogfg.smoother.outputs import flag_scores, interval_labels

    layout, slip, sets = VEHICLES[vehicle]
    res = simulate("nominal", "suburbs", seed, duration_s=duration, wheels=WheelSetParams(layout, slip=slip))
    full = res.drive
    if layout == "skid_steer":
        full = effective_track(full, SKID_TRACK_SCALE)
    rows = []
    for label, names in sets.items():
        d = with_wheels(full, names)
        og = run_og(d)
        t_og = evaluate(d, og.trajectory)[3]["t_err_percent"]
        for acc in IMU_VARIANTS:
            t = time.perf_counter()
            sm = smooth(d, SmootherOptions(accel=None if acc == "accel" else False,
                                           motion_prior=False if acc == "no accel" else None), og=og,
                        covariances=False)
            lab = interval_labels(sm)
            fs = flag_scores(sm.slip_flags(), lab["flag"])
            flags = sm.slip_flags()
            rows.append({"vehicle": vehicle, "wheels": label, "imu": acc, "seed": seed,
                         "OG [%]": t_og, "smoothed [%]": evaluate(d, sm.trajectory)[3]["t_err_percent"],
                         "tp": int(np.sum(flags & lab["flag"])), "n_flagged": int(flags.sum()),
                         "n_true": int(lab["flag"].sum()), "episodes": fs["episodes"],
                         "episodes_detected": fs["episodes_detected"], "redundancy": ", ".join(sm.model.redundancy)
                         or "none", "smooth_s": time.perf_counter() - t})
    return rows


def summarise(runs):
    out = []
    keys = list(dict.fromkeys((r["vehicle"], r["wheels"], r["imu"]) for r in runs))
    for v, w, imu in keys:
        rs = [r for r in runs if (r["vehicle"], r["wheels"], r["imu"]) == (v, w, imu)]
        tp, fl, tr = (sum(r[k] for r in rs) for k in ("tp", "n_flagged", "n_true"))
        p, rc, f1 = prf(tp, fl, tr)
        out.append({"vehicle": v, "wheels": w, "imu": imu, "seeds": len(rs),
                    "OG [%]": float(np.mean([r["OG [%]"] for r in rs])),
                    "smoothed [%]": float(np.mean([r["smoothed [%]"] for r in rs])),
                    "flag P": p, "flag R": rc, "flag F1": f1,
                    "episodes": f"{sum(r['episodes_detected'] for r in rs)}/{sum(r['episodes'] for r in rs)}",
                    "redundancy": rs[0]["redundancy"], "smooth [s]": float(np.mean([r["smooth_s"] for r in rs]))})
    return out


def main(argv=None):
    a = seeded_run_parser(__doc__, "smoke mode: 1 seed, 120 s", 300.0, OUT).parse_args(argv)
    seeds = [1] if a.quick else list(range(1, a.seeds + 1))
    if a.quick:
        a.duration = 120.0
    a.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    runs = []
    for vehicle in VEHICLES:
        for seed in seeds:
            rows = run_one(vehicle, seed, a.duration)
            runs += rows
            for r in rows:
                print(f"  {vehicle:10s} {r['wheels']} wheel(s) {r['imu']:8s} seed {seed}: OG {r['OG [%]']:.3f} % "
                      f"smoothed {r['smoothed [%]']:.3f} %  flags {r['n_flagged']} (true {r['n_true']}, tp {r['tp']})",
                      flush=True)
    rows = summarise(runs)
    cols = ["vehicle", "wheels", "imu", "seeds", "OG [%]", "smoothed [%]", "flag P", "flag R", "flag F1", "episodes",
            "redundancy", "smooth [s]"]
    md = ["# Wheels: 1 vs 2 vs 4, with and without the accelerometer", "",
          f"`python experiments/table_wheels.py{' --quick' if a.quick else ''} --seeds {len(seeds)} "
          f"--duration {a.duration:g}` ({time.perf_counter() - t0:.0f} s). Vehicles, wheel sets and estimators: the "
          "script's docstring. Means over seeds; flags pooled over the seeds' keyframe intervals (labels: any wheel "
          "slipping).", "", md_table(rows, cols), ""]
    (a.out / "table_wheels.md").write_text("\n".join(md))
    write_csv(a.out / "table_wheels.csv", rows)
    write_csv(a.out / "table_wheels_runs.csv", runs)
    print(md_table(rows, cols))
    print(f"wrote {a.out}/table_wheels.md, .csv, _runs.csv in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
