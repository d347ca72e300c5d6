"""Which physics makes real OG 0.1-0.2 % instead of the simulator's 0.03 %? (issue 8, item 7)

OG (``ogfg.og.run_og``) on nominal drives of the replayed real Boreas route, Boreas SE(2) KITTI
metric, per simulator effect, each switched on alone on top of the ``default`` configuration, then
the ``realistic`` preset (all of them) and the preset with each effect switched off again. Two
calibrations per drive:

* **true**: the simulated vehicle's true calibration (isolates what the physics does to OG);
* **user**: what a user has: ``ogfg.calibration.calibrate`` (defaults) on *another* drive of the same
  car on the same route (seed + 1000; another day: its own draw of the rolling radius, its own GT
  noise; the same gyro, ``ImuParams.hardware_seed``), applied to this one -- twice: **user rigid** without its fitted cornering compliance (the
  paper's OG with rigid tyres: what real Boreas OG is) and **user** with it
  (``Calibration.rear_compliance``: OG adds the wheel's side slip in turns).

**true rigid** is the simulator's true calibration without its compliance: it isolates what the
physics does to the paper's OG; **true** includes it.

    python experiments/sim_realism.py [--seeds 3] [--route boreas:SEQ_DIR] [--duration S] [--quick]

writes ``experiments/results/sim_realism.md`` and ``sim_realism.csv``.
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import time
from pathlib import Path

import numpy as np

from ogfg.calibration import calibrate
from ogfg.metrics import odometry_metrics
from ogfg.og import run_og
from ogfg.pipeline import reference_and_estimate
from ogfg.sim import (APPLANIX_GT_NOISE, EncoderParams, ImuParams, SimConfig, SuspensionParams, TerrainParams,
                      VehicleParams, VibrationParams, simulate)
from ogfg.sim.presets import TACTICAL_IMU

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "experiments" / "results"
BOREAS_SEQ = ROOT.parent / "shared" / "data" / "boreas" / "boreas-2021-09-02-11-42"
CAL_SEED_OFFSET = 1000

_REAL = SimConfig.preset("realistic")
_TACT = {k: v for k, v in TACTICAL_IMU.items() if k not in ("gyro_scale_sigma", "gyro_misalignment_sigma")}
# effect name -> SimConfig fields that switch it on (values as in the realistic preset)
EFFECTS = {
    "grades (real altitude)": {"terrain": TerrainParams(camber=0.0)},
    "grades + 2 % camber": {"terrain": TerrainParams(camber=0.02)},
    "suspension pitch / roll": {"suspension": SuspensionParams()},
    "GT origin 1.6 m up (+ suspension)": {"suspension": SuspensionParams(),
                                          "vehicle": VehicleParams(gt_height_m=1.6)},
    f"cornering compliance {np.degrees(_REAL.vehicle.rear_compliance):.2f} deg/(m/s2)":
        {"vehicle": VehicleParams(rear_compliance=_REAL.vehicle.rear_compliance)},
    "tyre growth k = 2e-3": {"encoder": EncoderParams(tyre_growth=2e-3)},
    "gyro scale 150 ppm + 0.1 mrad axes": {"imu": ImuParams(gyro_scale_sigma=150e-6, gyro_misalignment_sigma=1e-4)},
    "tactical IMU noise / bias": {"imu": ImuParams(**_TACT)},
    "vibration": {"imu": ImuParams(vibration=VibrationParams())},
    "radius spread 0.1 % per day": {"encoder": EncoderParams(m_per_count_rel_std=0.001)},
    "GT velocity noise": {"gt_noise": APPLANIX_GT_NOISE},
}
# the realistic preset without one effect: the fields that take it out again
WITHOUT = {
    "grades + camber": {"terrain": None},
    "suspension": {"suspension": None},
    "cornering compliance": {"vehicle": dataclasses.replace(_REAL.vehicle, rear_compliance=0.0)},
    "tyre growth": {"encoder": dataclasses.replace(_REAL.encoder, tyre_growth=0.0)},
    "gyro scale / axes": {"imu": dataclasses.replace(_REAL.imu, gyro_scale_sigma=0.0, gyro_misalignment_sigma=0.0)},
    "radius spread (0.2 % instead of 0.1 %)": {"encoder": dataclasses.replace(_REAL.encoder, m_per_count_rel_std=0.002)},
    "radius spread (none)": {"encoder": dataclasses.replace(_REAL.encoder, m_per_count_rel_std=0.0)},
    "GT velocity noise": {"gt_noise": SimConfig().gt_noise},
}


def og_error(drive, calib=None):
    """OG t_err [%], r_err [deg/100 m] with ``calib`` (default: the drive's own, the true one)."""
    if calib is not None:
        drive = dataclasses.replace(drive, calib=dataclasses.replace(calib, T_gt_radar=drive.calib.T_gt_radar))
    ref, est, _ = reference_and_estimate(drive, run_og(drive).trajectory)
    m = odometry_metrics(ref, est)
    return m.t_err_percent, m.r_err_deg_per_100m


def run_config(label, cfg: SimConfig, route, seeds, duration):
    rows = []
    for seed in seeds:                        # a loop per simulated drive
        cfg = dataclasses.replace(cfg, imu=dataclasses.replace(cfg.imu, hardware_seed=seed))   # one gyro per car
        res = simulate("nominal", route, seed, duration_s=duration, config=cfg)
        cal_drive = simulate("nominal", route, seed + CAL_SEED_OFFSET, duration_s=duration, config=cfg).drive
        user = calibrate([cal_drive], std_method="formal").calibration
        t_true, r_true = og_error(res.drive)
        t_true_rigid, _ = og_error(res.drive, dataclasses.replace(res.drive.calib, rear_compliance=0.0))
        t_rigid, _ = og_error(res.drive, dataclasses.replace(user, rear_compliance=0.0))
        t_user, r_user = og_error(res.drive, user)
        rows.append({"configuration": label, "seed": seed, "true rigid t_err [%]": t_true_rigid,
                     "true t_err [%]": t_true, "user rigid t_err [%]": t_rigid,
                     "user t_err [%]": t_user, "true r_err [deg/100m]": r_true, "user r_err [deg/100m]": r_user,
                     "user compliance [deg per m/s^2]": float(np.degrees(user.rear_compliance)),
                     "user scale err [%]": 100 * (user.m_per_count / res.truth.calib.m_per_count - 1),
                     "user yaw err [deg]": float(np.degrees(user.T_gt_wheel[2] - res.truth.calib.T_gt_wheel[2])),
                     "length [km]": res.meta["length_m"] / 1000})
    return rows


def summary(rows):
    out = []
    for label in dict.fromkeys(r["configuration"] for r in rows):
        rs = [r for r in rows if r["configuration"] == label]
        s = {"configuration": label, "seeds": len(rs)}
        for k in ("true rigid t_err [%]", "true t_err [%]", "user rigid t_err [%]", "user t_err [%]", "true r_err [deg/100m]",
                  "user r_err [deg/100m]", "user compliance [deg per m/s^2]"):
            s[k] = float(np.mean([r[k] for r in rs]))
        s["user t_err range [%]"] = f"{min(r['user t_err [%]'] for r in rs):.3f}-{max(r['user t_err [%]'] for r in rs):.3f}"
        s["RMS user scale err [%]"] = float(np.sqrt(np.mean([r["user scale err [%]"] ** 2 for r in rs])))
        out.append(s)
    return out


def _fmt(v):
    return f"{v:.4f}" if isinstance(v, float) else str(v)


def table(rows):
    keys = list(rows[0])
    return "\n".join(["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
                     + ["| " + " | ".join(_fmt(r[k]) for k in keys) + " |" for r in rows])


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--route", default=None, help="default: boreas:<the shared real sequence> (else suburbs)")
    ap.add_argument("--duration", type=float, default=None, help="crop the drives to S seconds")
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--quick", action="store_true", help="1 seed, 150 s drives, a few configurations")
    args = ap.parse_args()
    t0 = time.perf_counter()
    route = args.route or (f"boreas:{BOREAS_SEQ}" if (BOREAS_SEQ / "applanix").is_dir() else "suburbs")
    seeds = list(range(1, 2 if args.quick else args.seeds + 1))
    duration = 150.0 if args.quick and args.duration is None else args.duration
    effects = dict(list(EFFECTS.items())[:2]) if args.quick else EFFECTS
    without = dict(list(WITHOUT.items())[:1]) if args.quick else WITHOUT
    rows = run_config("default", SimConfig(), route, seeds, duration)
    for name, fields in effects.items():
        rows += run_config(f"default + {name}", SimConfig(**fields), route, seeds, duration)
    rows += run_config("realistic preset", _REAL, route, seeds, duration)
    for name, fields in without.items():
        rows += run_config(f"realistic - {name}", dataclasses.replace(_REAL, **fields), route, seeds, duration)
    summ = summary(rows)
    args.out.mkdir(parents=True, exist_ok=True)
    with open(args.out / "sim_realism.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    took = time.perf_counter() - t0
    md = [f"# What makes OG 0.1-0.2 %: simulated effects on the replayed Boreas route",
          "", f"Generated by `python experiments/sim_realism.py{' --quick' if args.quick else ''}"
          f"{f' --seeds {args.seeds}' if args.seeds != 3 and not args.quick else ''}` in {took:.0f} s: "
          f"route `{route}`{f', cropped to {duration:.0f} s' if duration else ''}, nominal drives (no slip), "
          f"seeds {seeds}. OG with the simulator's **true** calibration, without (**true rigid**) and with its "
          "cornering compliance, and with a **user** calibration "
          f"(`ogfg.calibration.calibrate` on the same car's drive of seed + {CAL_SEED_OFFSET}), without "
          "(**user rigid**: the paper's OG) and with its fitted rear cornering compliance (**user**), Boreas "
          "SE(2) KITTI metric; means over the seeds.", "", table(summ), "",
          "Per drive: `sim_realism.csv`."]
    (args.out / "sim_realism.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
